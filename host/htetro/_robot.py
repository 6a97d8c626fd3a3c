"""``htetro.Robot``: the robot as a Python object over the host link.

    with Robot.connect("/dev/ttyACM0") as robot:      # or "socket://127.0.0.1:5760", "loop://", "sim"
        print(robot.info)
        robot.reconfigure([35, 20, 90])               # degrees; waits until settled
        robot.move(0.045, -math.pi / 4, 0.0, duration=10)
        for t in robot.telemetry():
            print(t.state, t.theta_deg)

The pieces: :mod:`._session` (handshake, keepalive, restart detection), :mod:`._waiter` (telemetry
and events as they arrive, waits over both, the callback thread), :mod:`._params` (the parameter
table) and :mod:`._reports` (the report types). A background thread reads every frame, a second
keeps the firmware's host-timeout failsafe fed while the robot object is open, a third runs
:meth:`Robot.on_event` callbacks. Every method is safe to call from several threads.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from . import _ports
from . import _protocol as p
from ._checks import finite_f32, seconds
from ._daemon_port import DAEMON_SCHEME, open_daemon_port, route_to_daemon
from ._link import Link, LinkStats, SerialLike, open_port
from ._params import Params, ParamSpec
from ._reports import Event, RobotInfo, Telemetry
from ._scan import ScanReport
from ._scan import scan as _scan_buses
from ._session import Session, expect, keepalive_period_s
from ._waiter import Reports
from .errors import (
    FaultError,
    HtetroError,
    InvalidArgument,
    PortError,
    SettleTimeout,
    StopFailed,
    nack_error,
)

__all__ = ["DEFAULT_BAUD", "Event", "ParamSpec", "Robot", "RobotInfo", "StopFailed", "Telemetry",
           "default_port"]

DEFAULT_BAUD = 250000
_STOPPED_STATES = ("FAULT", "ESTOP")
_SETTLED_STATES = ("IDLE", "LOCOMOTING")
_TARGET_MATCH_RAD = 1e-4  # float32 round trip of a target angle
_BOOT_WAIT_REAL_S = 2.5  # the Mega's bootloader runs ~1-2 s after the DTR reset
_FALLBACK_HOST_TIMEOUT_MS = 500.0  # the firmware's default, if the parameter cannot be read
_HOST_TIMEOUT_PARAM = "host_timeout_ms"
MAX_MOVE_S = 1800.0  # the firmware's longest timed move (kMaxMotionDurationMs, firmware/core/constants.h)
_MOTION_END_GRACE_S = 1.0  # how long past a timed move's end its MOTION_ENDED event may take


def default_port() -> str:
    """``$HTETRO_PORT``, else the one Mega on USB (never the simulated robot: ask for "sim")."""
    return _ports.default_port()


def _open_sim(options: dict[str, Any]) -> SerialLike:
    try:
        from .sim import open_sim_port
    except ImportError as exc:
        raise PortError(f"the simulated robot is not available: {exc}") from exc
    options.setdefault("timeout", 0.05)
    try:
        return open_sim_port(**options)  # type: ignore[no-any-return]
    except (OSError, ValueError) as exc:
        raise PortError(f"cannot start the simulated robot: {exc}") from exc


class Robot:
    """A connected robot. Use :meth:`connect`; close it (or use ``with``) when done."""

    def __init__(self, session: Session, *, sim_speed: float = 1.0, derive_keepalive: bool = False) -> None:
        self._session = session
        self._reports = Reports(session.link.check_alive)
        self._reports.clock.rate = sim_speed  # firmware seconds per host second
        self._sim_speed = sim_speed
        self._derive_keepalive = derive_keepalive
        session.link.add_listener(self._reports.on_message)
        self.params = Params(session.request, lambda: session.info.param_count, on_set=self._param_set,
                             table_hash=lambda: session.info.param_table_hash)

    # ------------------------------------------------------------------------------- connecting

    @classmethod
    def connect(
        cls,
        port: str | None = None,
        *,
        baudrate: int = DEFAULT_BAUD,
        timeout_s: float = 5.0,
        boot_wait_s: float | None = None,
        keepalive_s: float | None = None,
        telemetry_period_cycles: int = 1,
        wait_ready: bool = True,
        serial_port: SerialLike | None = None,
        **sim_options: Any,
    ) -> Robot:
        """Open ``port`` (a device, any pyserial URL, "sim", or ``daemon://HOST:PORT`` for a robot that
        ``htetro daemon`` serves to several clients), say hello, subscribe to telemetry.

        On a real serial device (and over ``rfc2217://``) the Mega resets when the port opens (DTR):
        we wait up to ``boot_wait_s`` (default 2.5 s) for its boot hello before talking, then ask for
        a hello with retries until ``timeout_s``; with ``wait_ready`` also until the firmware has left BOOT.
        ``keepalive_s`` defaults to a quarter of the firmware's ``host_timeout_ms`` (and follows it
        when it is set through ``params``). ``sim_options`` go to the simulated robot (``port="sim"``;
        ``speed`` is its clock ratio, which the derived keepalive period takes into account).
        """
        name = port if port is not None else default_port()
        sim_speed = 1.0
        if name == "sim":
            speed = sim_options.get("speed", 1.0)
            sim_speed = float(speed) if speed else 1.0
        name = route_to_daemon(name) if serial_port is None else name
        if serial_port is None and name.startswith(DAEMON_SCHEME):
            serial_port = open_daemon_port(name)
        elif serial_port is None:
            serial_port = _open_sim(sim_options) if name == "sim" else open_port(name, baudrate=baudrate)
        # A serial device, or a remote one over RFC 2217 (which opens with DTR: the board resets)
        real_device = name != "sim" and ("://" not in name or name.startswith("rfc2217://"))
        if boot_wait_s is None:
            boot_wait_s = _BOOT_WAIT_REAL_S if real_device else 0.0
        derive = keepalive_s is None
        initial_keepalive = keepalive_s if keepalive_s is not None else keepalive_period_s(
            _FALLBACK_HOST_TIMEOUT_MS, sim_speed)
        session = Session(Link(serial_port), name, keepalive_s=initial_keepalive)
        robot = cls(session, sim_speed=sim_speed, derive_keepalive=derive)
        try:
            session.handshake(timeout_s, boot_wait_s)
            session.subscribe_telemetry(telemetry_period_cycles)
            if derive:
                robot._follow_host_timeout(robot.params.get_value(_HOST_TIMEOUT_PARAM, None))
            session.start_keepalive()
            if wait_ready and telemetry_period_cycles > 0:
                robot._wait_out_boot(timeout_s)
        except BaseException:
            robot.close()
            raise
        return robot

    def _wait_out_boot(self, timeout_s: float) -> None:
        # Commands are refused (BUSY) while the firmware probes its buses after a reset.
        deadline = time.monotonic() + timeout_s
        with self._reports.subscribe() as sub:
            while time.monotonic() < deadline:
                t = self._reports.latest
                if t is not None and t.state != "BOOT":
                    return
                try:
                    t = sub.next_telemetry(min(deadline, time.monotonic() + 0.25), "")
                except TimeoutError:
                    continue
                if t.state != "BOOT":
                    return

    # -------------------------------------------------------------------------------- properties

    @property
    def info(self) -> RobotInfo:
        return self._session.info

    @property
    def link_stats(self) -> LinkStats:
        return self._session.link.stats

    @property
    def link(self) -> Link:
        """The link under the robot, for a process that relays it to others (``htetro daemon``)."""
        return self._session.link

    @property
    def resets_seen(self) -> int:
        """Boot hellos received while connected (the firmware restarted under us)."""
        return self._session.resets_seen

    @property
    def keepalive_s(self) -> float:
        """Wall seconds between the heartbeats that keep the firmware's host timeout fed."""
        return self._session.keepalive_s

    @property
    def keepalive_error(self) -> HtetroError | None:
        """The last keepalive failure (None once a heartbeat got through again)."""
        return self._session.keepalive_error

    def refresh_info(self) -> RobotInfo:
        return self._session.refresh_info()

    def ping(self) -> float:
        """One heartbeat round trip, in seconds."""
        t0 = time.perf_counter()
        self._session.request(p.HostHeartbeat())
        return time.perf_counter() - t0

    def scan(self) -> ScanReport:
        """Every Roboclaw address 0x80..0x87 and every hinge encoder, scanned by the firmware on its
        buses (refused while the robot moves): who answers, its version, battery, error bits, temperature
        and currents, each encoder's reading. ``.to_dict()`` for JSON, ``.text()`` to read."""
        return _scan_buses(self._session)

    # ---------------------------------------------------------------------------------- commands

    def reconfigure(
        self,
        angles_deg: Sequence[float],
        wait: bool = True,
        timeout: float = 120.0,
        progress: Callable[[Telemetry], None] | None = None,
    ) -> Telemetry | None:
        """Drive the hinges to ``angles_deg`` (three angles, degrees).

        Raises CollisionError / OutOfRangeError (nothing moved) if the firmware refuses the shape,
        at once or -- for a path it checks between control cycles -- as soon as it reports the
        refusal. With ``wait`` returns the telemetry frame in which the shape had settled, calling
        ``progress(telemetry)`` on each frame meanwhile; raises FaultError if the robot faults and
        SettleTimeout after ``timeout`` seconds.
        """
        angles = list(angles_deg)
        if len(angles) != 3:
            raise InvalidArgument(f"a shape is three hinge angles, got {len(angles)}")
        angles = [finite_f32(f"hinge {i + 1} angle", a) for i, a in enumerate(angles)]
        rad = tuple(math.radians(a) for a in angles)
        seconds("timeout", timeout)
        if not wait:
            self._motion_command(p.SetShape(theta_rad=rad))
            return None
        with self._reports.subscribe(with_events=True) as sub:
            self._motion_command(p.SetShape(theta_rad=rad))
            deadline = time.monotonic() + timeout
            while True:
                r = sub.next(deadline, f"shape {angles} not settled within {timeout:g} s", SettleTimeout)
                if isinstance(r, Event):
                    if r.code == "SHAPE_REFUSED":
                        raise nack_error(p.SetShape.NAME, r.arg0)
                    continue
                if r.state in _STOPPED_STATES:
                    raise FaultError(r.state, r.faults)
                if progress is not None:
                    progress(r)
                on_target = all(abs(math.radians(a) - b) < _TARGET_MATCH_RAD
                                for a, b in zip(r.target_deg, rad, strict=True))
                if on_target and r.state in _SETTLED_STATES:
                    return r

    def move(self, v: float, phi: float, omega: float, duration: float | None = None, *,
             wait: bool = True) -> None:
        """Move as a rigid body: ``v`` m/s along ``phi`` rad (block 1's frame), turning at ``omega``
        rad/s. With ``duration`` (s, at most 1800) the firmware stops by itself when it has run that
        long (on its own clock, host or no host) and this waits for it (``wait=False``: returns once
        the move is accepted); raises FaultError if it faults. Should the firmware's word that it
        ended not come, or the wait be interrupted, a stop is sent: StopFailed if it was refused or
        lost (the robot may still be moving)."""
        values = (finite_f32("v", v), finite_f32("phi", phi), finite_f32("omega", omega))
        if duration is None:
            self._motion_command(p.SetMotion(v_m_s=values[0], phi_rad=values[1], omega_rad_s=values[2],
                                             duration_ms=0))
            return
        seconds("duration", duration)
        if duration > MAX_MOVE_S:
            raise InvalidArgument(f"duration must be at most {MAX_MOVE_S:g} s (the firmware's longest "
                                  f"timed move), got {duration!r}")
        duration_ms = max(1, round(duration * 1000))
        if not wait:
            self._motion_command(p.SetMotion(v_m_s=values[0], phi_rad=values[1], omega_rad_s=values[2],
                                             duration_ms=duration_ms))
            return
        with self._reports.subscribe(with_events=True) as sub:
            self._motion_command(p.SetMotion(v_m_s=values[0], phi_rad=values[1], omega_rad_s=values[2],
                                             duration_ms=duration_ms))
            ended = False
            try:
                deadline = time.monotonic() + duration / self._sim_speed + _MOTION_END_GRACE_S
                while not ended:
                    try:
                        r = sub.next(deadline, "")
                    except TimeoutError:
                        break
                    if isinstance(r, Event):
                        ended = r.code == "MOTION_ENDED" and r.arg0 == duration_ms
                    elif r.state in _STOPPED_STATES:
                        raise FaultError(r.state, r.faults)
            finally:
                if not ended:
                    self.stop()  # raises StopFailed; a fault raised above is chained to it

    def stop(self) -> None:
        """Stop moving and reconfiguring; hold the present shape. Sent at once on the urgent lane
        like :meth:`estop` (the request in flight is abandoned: RequestAborted). The keepalive is
        held while the stop is sent and retried, and stays held if it fails, so a robot that did
        not hear the stop is stopped by its own host-timeout failsafe. Raises StopFailed (the
        robot may still be moving) if the stop was refused or never answered."""
        self._session.suspend_keepalive()
        try:
            self._session.urgent(p.StopUrgent())  # never behind another request
        except PortError:
            raise
        except HtetroError as exc:
            raise StopFailed(f"stop failed: {exc}; the robot may still be moving (its host-timeout "
                             "failsafe stops it once the heartbeats have stopped)") from exc
        self._session.resume_keepalive()

    def estop(self) -> None:
        """Emergency stop: every wheel to zero, state ESTOP until :meth:`clear`. Sent on the urgent
        lane at once, whatever else is in flight: a request waiting for its answer (from any thread)
        is abandoned and raises RequestAborted."""
        self._session.urgent(p.EstopUrgent())

    def clear(self) -> None:
        """Leave FAULT / ESTOP (refused while a fault is still active)."""
        self._session.request(p.ClearFault())
        self._session.resume_keepalive()

    def reset_pose(self, x: float = 0.0, y: float = 0.0, heading: float = 0.0) -> None:
        """Set block 1's odometry pose: ``x``, ``y`` in m and ``heading`` in rad (odometry frame).
        The firmware integrates on from it; telemetry after the ack reports it."""
        self._session.request(p.ResetPose(x_m=finite_f32("x", x), y_m=finite_f32("y", y),
                                          heading_rad=finite_f32("heading", heading)))

    def send_pose(self, x: float, y: float, heading: float, *, taken_at: float | None = None,
                  time_us: int | None = None) -> None:
        """Hand the firmware a pose of block 1 from a localisation system (x, y in m, heading in rad,
        its world frame), to fuse with odometry; call it at a few Hz. ``taken_at`` is when it was
        measured on this host's ``time.monotonic()`` clock (default: now), converted to the firmware's
        clock from the telemetry timestamps; or give the firmware's ``time_us`` yourself. The first
        pose (or the first after 2 s without one) is taken whole, later ones are blended and gated
        (parameters pose_noise_m, pose_noise_rad, odom_drift_m, odom_drift_rad, pose_gate_m,
        pose_gate_rad). Raises CommandRefused (OUT_OF_RANGE)
        for a pose older than the firmware's history (8 control cycles), BUSY before odometry runs."""
        values = (finite_f32("x", x), finite_f32("y", y), finite_f32("heading", heading))
        if time_us is None:
            when = time.monotonic() if taken_at is None else float(taken_at)
            if not math.isfinite(when):
                raise InvalidArgument(f"taken_at must be a finite monotonic time, got {taken_at!r}")
            try:
                time_us = self._reports.clock.firmware_us(when)
            except LookupError:
                raise InvalidArgument("no telemetry yet: the firmware's clock is unknown; "
                                      "pass time_us") from None
        elif isinstance(time_us, bool) or not isinstance(time_us, int) or not 0 <= time_us < 1 << 32:
            raise InvalidArgument(f"time_us must be a whole number in 0 .. 2**32-1, got {time_us!r}")
        self._session.request(p.ExternalPose(x_m=values[0], y_m=values[1], heading_rad=values[2],
                                             time_us=time_us))

    @property
    def pose(self) -> tuple[float, float, float] | None:
        """Block 1's latest odometry pose (x m, y m, heading rad) from telemetry; None before any
        telemetry or while the firmware marks odometry invalid."""
        t = self._reports.latest
        return None if t is None else t.pose

    # ----------------------------------------------------------------------------------- reports

    def status(self, timeout: float = 2.0) -> Telemetry:
        """The next telemetry frame (the robot's present state)."""
        seconds("timeout", timeout)
        with self._reports.subscribe() as sub:
            return sub.next_telemetry(time.monotonic() + timeout, f"no telemetry within {timeout:g} s")

    def latest(self) -> Telemetry | None:
        """The last telemetry frame received, without waiting."""
        return self._reports.latest

    def telemetry(self, timeout: float = 2.0, every: int = 1) -> Iterator[Telemetry]:
        """Every telemetry frame from now on (every ``every``-th); raises LinkTimeout if none comes
        for ``timeout`` seconds. Stop iterating (break) to unsubscribe."""
        seconds("timeout", timeout)
        if not (isinstance(every, int) and every >= 1):
            raise InvalidArgument(f"every must be a whole number >= 1, got {every!r}")
        return self._reports.stream(timeout, every)

    def events(self) -> list[Event]:
        """Events received so far (most recent last, at most 200)."""
        return self._reports.events()

    def on_event(self, fn: Callable[[Event], None]) -> None:
        """Call ``fn(event)`` for every event from now on, on the robot's own callback thread (in
        order, one at a time), so ``fn`` may send commands and wait for their answers."""
        self._reports.on_event(fn)

    # ------------------------------------------------------------------------------------ closing

    def close(self) -> None:
        self._reports.close()
        self._session.close()

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        latest = self._reports.latest
        return f"<Robot {self._session.port_name} {latest.state if latest else '?'}>"

    # ------------------------------------------------------------------------------------ private

    def _motion_command(self, msg: p.Message) -> None:
        reply = self._session.request(msg)
        expect(reply, p.Ack)
        self._session.resume_keepalive()  # a motion the host asked for again: keep it alive

    def _param_set(self, name: str, value: float | int | bool) -> None:
        if name == _HOST_TIMEOUT_PARAM:
            self._follow_host_timeout(float(value))

    def _follow_host_timeout(self, host_timeout_ms: float | None) -> None:
        if self._derive_keepalive and host_timeout_ms is not None:
            self._session.keepalive_s = keepalive_period_s(float(host_timeout_ms), self._sim_speed)
