"""One session with the firmware over a :class:`~htetro._link.Link`: the handshake, the keepalive that
feeds the firmware's host-timeout failsafe, and the detection of a firmware restart under us.

The keepalive period is the caller's, or a quarter of the firmware's ``host_timeout_ms`` (scaled by
the clock ratio of a simulated robot), so four heartbeats in a row must be lost before the firmware
stops the robot. The keepalive can be suspended: while a stop is being retried (and after it failed)
no heartbeat may keep a robot alive that did not hear the stop.
"""

from __future__ import annotations

import logging
import threading
from typing import Protocol, TypeVar

from . import _protocol as p
from ._link import Link
from ._reports import RobotInfo
from .errors import HtetroError, LinkTimeout, PortError, ProtocolMismatch, UnexpectedReply


class Requester(Protocol):
    """Send a request, wait for its answer (up to `timeout_s`, or the session's own timeout)."""

    def __call__(self, msg: p.Message, timeout_s: float | None = None) -> p.Message: ...


M = TypeVar("M", bound=p.Message)

log = logging.getLogger("htetro.session")

KEEPALIVE_PER_HOST_TIMEOUT = 4  # heartbeats per host-timeout period
KEEPALIVE_MIN_S = 0.005


def expect(reply: p.Message, cls: type[M]) -> M:
    """``reply`` as ``cls``; UnexpectedReply if the firmware answered with something else."""
    if not isinstance(reply, cls):
        raise UnexpectedReply(f"expected {cls.NAME}, the firmware answered {reply.NAME}")
    return reply


def keepalive_period_s(host_timeout_ms: float, sim_speed: float = 1.0) -> float:
    """Wall seconds between heartbeats for a firmware host timeout (firmware seconds) and a clock
    ratio (firmware seconds per wall second; 1 for a real robot)."""
    return max(KEEPALIVE_MIN_S, host_timeout_ms / 1000.0 / KEEPALIVE_PER_HOST_TIMEOUT / sim_speed)


class Session:
    def __init__(self, link: Link, port_name: str, *, keepalive_s: float,
                 request_timeout_s: float = 2.0) -> None:
        self.link = link
        self.port_name = port_name
        self.request_timeout_s = request_timeout_s
        self.keepalive_s = keepalive_s
        self.keepalive_error: HtetroError | None = None
        self.telemetry_period = 1
        self._info: RobotInfo | None = None
        self._boot_hello = threading.Event()
        self._resets = 0
        self._resubscribe = threading.Event()
        self._closed = threading.Event()
        self._keepalive_on = threading.Event()
        self._keepalive_on.set()
        self._thread = threading.Thread(target=self._keepalive_loop, name="htetro-keepalive", daemon=True)
        link.add_listener(self.on_message)

    # ---- requests ----
    def request(self, msg: p.Message, timeout_s: float | None = None) -> p.Message:
        if self._closed.is_set():
            raise PortError("the robot connection is closed")
        return self.link.request(msg, timeout_s=self.request_timeout_s if timeout_s is None else timeout_s)

    def urgent(self, msg: p.Message) -> p.Message:
        """An urgent-lane message (the e-stop): out at once, ahead of any request in flight."""
        return self.link.urgent(msg, timeout_s=self.request_timeout_s)

    # ---- handshake ----
    def handshake(self, timeout_s: float, boot_wait_s: float) -> RobotInfo:
        """Wait up to ``boot_wait_s`` for a boot hello, then ask for a hello (retrying until
        ``timeout_s``) and check the protocol."""
        if boot_wait_s > 0:
            self._boot_hello.wait(boot_wait_s)
        try:
            reply = self.link.request(p.HelloReq(protocol_hash=p.PROTOCOL_HASH), timeout_s=timeout_s)
        except LinkTimeout:
            raise LinkTimeout(
                f"no hello from the firmware on {self.port_name} within {timeout_s:g} s: is it the "
                "robot's port, at the right baud rate, with the htetro firmware flashed?"
            ) from None
        hello = expect(reply, p.Hello)
        if hello.protocol_hash != p.PROTOCOL_HASH:
            raise ProtocolMismatch(p.PROTOCOL_HASH, hello.protocol_hash)
        self._info = RobotInfo.from_hello(hello, self.port_name)
        return self._info

    def subscribe_telemetry(self, period_cycles: int) -> None:
        self.request(p.TelemetrySubscribe(period_cycles=period_cycles))
        self.telemetry_period = period_cycles

    def refresh_info(self) -> RobotInfo:
        """Hello again (a hello resets the firmware's session, so subscribe again too)."""
        hello = expect(self.request(p.HelloReq(protocol_hash=p.PROTOCOL_HASH)), p.Hello)
        self._info = RobotInfo.from_hello(hello, self.port_name)
        self.subscribe_telemetry(self.telemetry_period)
        return self._info

    @property
    def info(self) -> RobotInfo:
        if self._info is None:
            raise PortError("not connected: no hello from the firmware yet")
        return self._info

    @property
    def resets_seen(self) -> int:
        return self._resets

    # ---- reset detection (on the link's reader thread) ----
    def on_message(self, msg: p.Message) -> None:
        # The link passes on only unsolicited hellos (re_seq 0, never a host seq): a boot.
        if isinstance(msg, p.Hello) and msg.re_seq == 0:
            self._boot_hello.set()
            if self._info is not None:
                self._resets += 1
                self._resubscribe.set()  # the firmware restarted: a new session is needed

    # ---- keepalive ----
    def start_keepalive(self) -> None:
        self._thread.start()

    def suspend_keepalive(self) -> None:
        self._keepalive_on.clear()

    def resume_keepalive(self) -> None:
        self._keepalive_on.set()

    @property
    def keepalive_running(self) -> bool:
        return self._keepalive_on.is_set()

    def _keepalive_loop(self) -> None:
        # A heartbeat is due keepalive_s after the last frame the link sent: commands feed the
        # firmware's host timeout as well as heartbeats do (the schedule is the link core's).
        while not self._closed.is_set():
            wait = self.link.keepalive_wait_s(self.keepalive_s)
            if not self._keepalive_on.is_set():
                wait = self.keepalive_s
            if wait > 0:
                self._closed.wait(wait)
                continue
            try:
                if self._resubscribe.is_set():
                    self._resubscribe.clear()
                    self.refresh_info()
                else:
                    self.request(p.HostHeartbeat())
                if self.keepalive_error is not None:
                    log.warning("htetro: the keepalive got through again")
                self.keepalive_error = None
            except HtetroError as exc:
                if self.keepalive_error is None:  # said once per outage, not every period
                    log.warning("htetro: keepalive failed: %s (the firmware stops a motion after "
                                "host_timeout_ms without a frame)", exc)
                self.keepalive_error = exc
                self._closed.wait(self.keepalive_s)

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.link.close()
