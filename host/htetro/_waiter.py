"""The robot's reports on the host: the latest telemetry, the event log, subscriptions that wait over
telemetry and events together, and the thread that runs the user's event callbacks.

The link's reader thread calls :meth:`Reports.on_message`; it only converts and queues, so a slow or
blocking callback (one that sends a command and waits for its answer, say) cannot stall the reader
that must deliver that answer. Callbacks run one at a time, in order, on ``htetro-events``.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from types import TracebackType

from . import _protocol as p
from ._clock import FirmwareClock
from ._reports import Event, Telemetry
from .errors import CallbackFailed, HtetroError, LinkTimeout, PortError

log = logging.getLogger("htetro.events")

EVENT_LOG_SIZE = 200
SUBSCRIPTION_DEPTH = 10000  # reports a subscriber may fall behind by before the oldest are dropped
_POLL_S = 0.25  # how often a waiter looks at the port's health while nothing arrives

Report = Telemetry | Event
EventCallback = Callable[[Event], None]


class Subscription:
    """Reports from the moment of subscribing, in arrival order. Use as a context manager (or call
    :meth:`close`) so the hub stops queueing for it."""

    def __init__(self, reports: Reports, with_events: bool) -> None:
        self._reports = reports
        self.with_events = with_events
        self._queue: queue.Queue[Report] = queue.Queue(maxsize=SUBSCRIPTION_DEPTH)
        self.dropped = 0

    def offer(self, report: Report) -> None:
        try:
            self._queue.put_nowait(report)
        except queue.Full:
            self.dropped += 1

    def next(self, deadline: float, what: str,
             timeout_error: type[HtetroError] = LinkTimeout) -> Report:
        """The next report; ``timeout_error(what)`` at ``deadline`` (monotonic), PortError as soon as
        the port fails or the robot is closed."""
        self._reports.check_alive()
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise timeout_error(what)
            try:
                return self._queue.get(timeout=min(left, _POLL_S))
            except queue.Empty:
                self._reports.check_alive()

    def next_telemetry(self, deadline: float, what: str,
                       timeout_error: type[HtetroError] = LinkTimeout) -> Telemetry:
        while True:
            report = self.next(deadline, what, timeout_error)
            if isinstance(report, Telemetry):
                return report

    def close(self) -> None:
        self._reports.unsubscribe(self)

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class Reports:
    """Telemetry and events as they arrive, for any number of subscribers and callbacks."""

    def __init__(self, check_alive: Callable[[], None]) -> None:
        self._check_alive = check_alive
        self._lock = threading.Lock()
        self._subscriptions: list[Subscription] = []
        self._latest: Telemetry | None = None
        self._events: deque[Event] = deque(maxlen=EVENT_LOG_SIZE)
        self._callbacks: list[EventCallback] = []
        self._callback_queue: queue.Queue[Event | None] = queue.Queue()
        self._dispatcher: threading.Thread | None = None
        self._closed = threading.Event()
        self.callback_error: BaseException | None = None  # the last callback failure
        self._callback_unreported: BaseException | None = None
        self.clock = FirmwareClock()  # the firmware's time_us from the host's monotonic clock

    # ---- fed by the link's reader thread ----
    def on_message(self, msg: p.Message) -> None:
        report: Report
        if isinstance(msg, p.Telemetry):
            now = time.monotonic()
            report = Telemetry.from_message(msg, now)
            with self._lock:
                self._latest = report
                self.clock.observe(now, msg.time_us)
        elif isinstance(msg, p.Event):
            report = Event.from_message(msg)
            with self._lock:
                self._events.append(report)
                has_callbacks = bool(self._callbacks)
            if has_callbacks:
                self._callback_queue.put(report)
        else:
            return
        with self._lock:
            subs = [s for s in self._subscriptions if s.with_events or isinstance(report, Telemetry)]
        for s in subs:
            s.offer(report)

    # ---- used by the robot ----
    def subscribe(self, with_events: bool = False) -> Subscription:
        sub = Subscription(self, with_events)
        with self._lock:
            self._subscriptions.append(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        with self._lock, contextlib.suppress(ValueError):
            self._subscriptions.remove(sub)

    def stream(self, timeout_s: float, every: int = 1) -> Iterator[Telemetry]:
        with self.subscribe() as sub:
            n = 0
            while True:
                t = sub.next_telemetry(time.monotonic() + timeout_s, f"no telemetry within {timeout_s:g} s")
                if n % every == 0:
                    yield t
                n += 1

    @property
    def latest(self) -> Telemetry | None:
        return self._latest

    def events(self) -> list[Event]:
        with self._lock:
            return list(self._events)

    def on_event(self, fn: EventCallback) -> None:
        with self._lock:
            self._callbacks.append(fn)
            if self._dispatcher is None and not self._closed.is_set():
                self._dispatcher = threading.Thread(target=self._dispatch, name="htetro-events", daemon=True)
                self._dispatcher.start()

    def check_alive(self) -> None:
        if self._closed.is_set():
            raise PortError("the robot connection is closed")
        self._check_alive()
        failed, self._callback_unreported = self._callback_unreported, None
        if failed is not None:  # said once, to the next wait; the other callbacks run on
            raise CallbackFailed(f"an on_event callback failed and was removed: {failed!r}") from failed

    def close(self, timeout_s: float = 2.0) -> None:
        self._closed.set()
        self._callback_queue.put(None)
        d = self._dispatcher
        if d is not None and d is not threading.current_thread():
            d.join(timeout=timeout_s)

    def _dispatch(self) -> None:
        while True:
            event = self._callback_queue.get()
            if event is None:
                return
            with self._lock:
                callbacks = list(self._callbacks)
            for fn in callbacks:
                try:
                    fn(event)
                except Exception as exc:
                    # A callback's bug must not stop the others, nor pass unseen: it is logged with
                    # its traceback, that callback gets no more events, and the robot's next wait
                    # raises it (CallbackFailed) to the code that registered it.
                    log.error("htetro: on_event callback %r failed; it is removed", fn, exc_info=exc)
                    with self._lock, contextlib.suppress(ValueError):
                        self._callbacks.remove(fn)
                    self.callback_error = self._callback_unreported = exc
