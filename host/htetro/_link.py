"""The link driven by threads and the wall clock: a reader thread feeds the port's bytes to the
:class:`~htetro.linkcore.LinkCore` (framing, sequence numbers, retransmission, reply matching) and hands
reports to listeners; callers wait for their answers on the core's timers.

Wire format: ``COBS(length, seq, msg_id, payload..., crc_hi, crc_lo) 0x00`` (protocol/README.md).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

from . import _protocol as p
from .errors import PortError
from .linkcore import (
    DELIMITER,
    FRAME_OVERHEAD,
    MAX_ENCODED,
    Exchange,
    FrameDecoder,
    FrameError,
    LinkCore,
    LinkStats,
    RequestAborted,
    cobs_decode,
    cobs_encode,
    decode_frame,
    encode_frame,
    frame_crc,
    reply_matches,
)

__all__ = ["DELIMITER", "FRAME_OVERHEAD", "MAX_ENCODED", "FrameDecoder", "FrameError", "Link", "LinkStats",
           "RequestAborted", "SerialLike", "cobs_decode", "cobs_encode", "decode_frame", "encode_frame",
           "frame_crc", "open_port", "reply_matches"]

log = logging.getLogger("htetro.link")


class SerialLike(Protocol):
    """What the link needs of a port: pyserial's Serial, a URL handler, or the simulated robot."""

    timeout: float | None

    def read(self, size: int = 1) -> bytes: ...
    def write(self, data: bytes) -> int | None: ...
    def close(self) -> None: ...


Listener = Callable[[p.Message], None]


class Link:
    """One session over one port. ``request`` is thread-safe and waits for the answer; ``urgent``
    sends an e-stop at once, ahead of (and aborting) the request in flight.

    Commands are sent one at a time (stop-and-wait), by the rules of :class:`~htetro.linkcore.LinkCore`.
    """

    def __init__(self, port: SerialLike, *, rto_min_s: float = 0.025, rto_max_s: float = 1.0) -> None:
        self._port = port
        self._core = LinkCore(rto_min_s=rto_min_s, rto_max_s=rto_max_s)
        self._cond = threading.Condition()  # guards the core
        self._listeners: list[Listener] = []
        self._listeners_lock = threading.Lock()
        self._request_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._closed = threading.Event()
        self._error: BaseException | None = None
        self.listener_error: BaseException | None = None
        self._thread = threading.Thread(target=self._reader, name="htetro-link-reader", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------------------------ public

    @property
    def stats(self) -> LinkStats:
        return self._core.stats

    def add_listener(self, fn: Listener) -> None:
        with self._listeners_lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: Listener) -> None:
        with self._listeners_lock, contextlib.suppress(ValueError):
            self._listeners.remove(fn)

    def send_raw(self, data: bytes) -> None:
        with self._write_lock:
            self._write(data)

    def request(self, msg: p.Message, *, timeout_s: float = 2.0) -> p.Message:
        """Send a command or query and return its answer (ack, param_value, hello...).

        Raises the NackError subclass for the firmware's reason, LinkTimeout, or RequestAborted if an
        e-stop went out before the answer came.
        """
        with self._request_lock:
            self.check_alive()
            with self._cond:
                exchange = self._core.start(msg, time.monotonic(), timeout_s)
            try:
                return self._complete(exchange)
            finally:
                with self._cond:
                    self._core.abandon(exchange)

    def urgent(self, msg: p.Message, *, timeout_s: float = 2.0) -> p.Message:
        """Send an urgent-lane message (an ``estop_urgent``) now, without waiting for the request in
        flight, which is aborted; returns its ack. Sent while the port is open, whatever else failed."""
        if self._closed.is_set():
            raise PortError("link closed")
        with self._cond:
            exchange = self._core.start_urgent(msg, time.monotonic(), timeout_s)
            self._cond.notify_all()  # the aborted request's caller stops waiting at once
        try:
            return self._complete(exchange)
        finally:
            with self._cond:
                self._core.abandon(exchange)

    def close(self) -> None:
        self._closed.set()
        with contextlib.suppress(Exception):
            self._port.close()
        with self._cond:
            self._core.fail(PortError("link closed"))
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)

    @property
    def rto_s(self) -> float:
        return self._core.rto_s

    def keepalive_wait_s(self, period_s: float) -> float:
        """Seconds until a heartbeat is due: ``period_s`` after the last frame sent."""
        with self._cond:
            return self._core.keepalive_due_s(period_s) - time.monotonic()

    def check_alive(self) -> None:
        """Raise PortError if the port failed, the link was closed or a listener failed."""
        if self._error is not None:
            raise PortError(f"port failed: {self._error}")
        if self._closed.is_set():
            raise PortError("link closed")
        if self.listener_error is not None:
            raise PortError(f"the link's report listener failed: {self.listener_error!r}")

    # ----------------------------------------------------------------------------------- private

    def _complete(self, exchange: Exchange) -> p.Message:
        """Write what the core queued, then wait on its timers until ``exchange`` has ended."""
        while True:
            self._flush()
            with self._cond:
                self._core.poll(time.monotonic())
                if exchange.done:
                    break
                if self._core.has_output:
                    continue
                due = self._core.next_deadline_s()
                wait = 0.05 if due is None else max(0.0, due - time.monotonic())
                self._cond.wait(wait)
        self._flush()  # a retransmission queued by another waiter's poll
        return exchange.result()

    def _flush(self) -> None:
        # Taken and written under one lock, so frames reach the wire in the order the core queued them:
        # an aborted request's last copy is always before the e-stop that aborted it.
        with self._write_lock:
            with self._cond:
                out = self._core.take_output()
            if out:
                self._write(out)

    def _write(self, data: bytes) -> None:
        try:
            self._port.write(data)
        except Exception as exc:  # pyserial raises SerialException, sockets OSError
            raise PortError(f"write failed: {exc}") from exc

    def _reader(self) -> None:
        while not self._closed.is_set():
            try:
                waiting = getattr(self._port, "in_waiting", 0)
                data = self._port.read(max(1, min(int(waiting), 4096)))
            except Exception as exc:
                if not self._closed.is_set():
                    with self._cond:
                        said = self._core.unframed_text()
                        self._error = exc if said is None else PortError(f"{exc} (the far end said: {said})")
                        self._core.fail(PortError(f"port failed: {self._error}"))
                        self._cond.notify_all()
                return
            if not data:
                continue
            with self._cond:
                reports = self._core.receive(data, time.monotonic())
                self._cond.notify_all()
            for msg in reports:
                self._deliver(msg)

    def _deliver(self, msg: p.Message) -> None:
        with self._listeners_lock:
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(msg)
            except Exception as exc:
                # A listener's bug must not kill the reader, nor pass unseen: it is logged, that
                # listener is dropped, and every later request or wait on the link raises it.
                log.error("htetro link: report listener %r failed; it is removed", fn, exc_info=exc)
                self.remove_listener(fn)
                self.listener_error = exc


def open_port(url: str, *, baudrate: int) -> SerialLike:
    """Open a pyserial URL or a device path (exclusively for a real device)."""
    import serial

    real = "://" not in url
    try:
        opts: dict[str, Any] = {"baudrate": baudrate, "timeout": 0.05}
        if real:
            opts["exclusive"] = True
        port = serial.serial_for_url(url, **opts)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise PortError(f"cannot open {url}: {exc}") from exc
    return port  # type: ignore[no-any-return]
