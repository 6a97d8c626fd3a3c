"""``htetro.Robot``: the robot as a Python object over the host link.

    with Robot.connect("/dev/ttyACM0") as robot:      # or "socket://127.0.0.1:5760", "loop://", "sim"
        print(robot.info)
        robot.reconfigure([35, 20, 90])               # degrees; waits until settled
        robot.move(0.045, -math.pi / 4, 0.0, duration=10)
        for t in robot.telemetry():
            print(t.state, t.theta_deg)

A background thread reads every frame; a second one keeps the firmware's host-timeout failsafe fed
while the robot object is open. Every method is safe to call from several threads.
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, MutableMapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from . import _protocol as p
from ._link import Link, LinkStats, SerialLike, open_port
from .errors import (
    FaultError,
    HtetroError,
    InvalidArgument,
    LinkTimeout,
    NoSuchParameter,
    OutOfRangeError,
    PortError,
    ProtocolMismatch,
    SettleTimeout,
)

DEFAULT_BAUD = 250000
_STOPPED_STATES = ("FAULT", "ESTOP")
_SETTLED_STATES = ("IDLE", "LOCOMOTING")
_TARGET_MATCH_RAD = 1e-4  # float32 round trip of a target angle
_BOOT_WAIT_REAL_S = 2.5  # the Mega's bootloader runs ~1-2 s after the DTR reset


def default_port() -> str:
    return os.environ.get("HTETRO_PORT", "sim")


# ------------------------------------------------------------------------------------- reports


@dataclass(frozen=True)
class Telemetry:
    """One control cycle as the firmware reported it (angles in degrees here)."""

    time_s: float
    cycle: int
    state: str
    faults: list[str]
    theta_deg: tuple[float, float, float]
    target_deg: tuple[float, float, float]
    block1_twist_cmd: tuple[float, float, float]  # vx m/s, vy m/s, omega rad/s in block 1's frame
    wheel_cmd_qpps: tuple[int, ...]
    wheel_meas_qpps: tuple[int, ...]
    loop_last_us: int
    loop_max_us: int
    overruns: int
    buses: dict[str, dict[str, int]]
    link: dict[str, int]
    # Block 1's wheel odometry (x m, y m, heading rad in the odometry frame); None when the
    # firmware marks it invalid (stale or missing wheel readings this cycle, or a block-1
    # wheel not driven). odom_flags names the OdomFlag bits set (e.g. GAP: motion was missed).
    pose: tuple[float, float, float] | None = None
    odom_flags: list[str] = field(default_factory=list)
    received_s: float = 0.0  # host monotonic clock
    raw: p.Telemetry | None = field(default=None, repr=False, compare=False)

    @classmethod
    def from_message(cls, m: p.Telemetry, received_s: float = 0.0) -> Telemetry:
        buses = {
            b.name.lower(): {
                "transactions": m.bus_transactions[b.value],
                "crc_errors": m.bus_crc_errors[b.value],
                "timeouts": m.bus_timeouts[b.value],
            }
            for b in p.BusIndex
        }
        link = {
            "rx_frames": m.link_rx_frames,
            "rx_errors": m.link_rx_errors,
            "rx_duplicates": m.link_rx_duplicates,
            "tx_frames": m.link_tx_frames,
            "tx_dropped": m.link_tx_dropped,
            "rx_overruns": m.link_rx_overruns,
        }
        deg = tuple(math.degrees(a) for a in m.theta_rad)
        target = tuple(math.degrees(a) for a in m.theta_target_rad)
        return cls(
            time_s=m.time_us / 1e6,
            cycle=m.cycle,
            state=str(p.enum_name("RobotState", m.state)),
            faults=p.flag_names(p.FaultBit, m.faults),
            theta_deg=deg,  # type: ignore[arg-type]
            target_deg=target,  # type: ignore[arg-type]
            block1_twist_cmd=tuple(m.block1_twist_cmd),  # type: ignore[arg-type]
            wheel_cmd_qpps=tuple(m.wheel_cmd_qpps),
            wheel_meas_qpps=tuple(m.wheel_meas_qpps),
            loop_last_us=m.loop_last_us,
            loop_max_us=m.loop_max_us,
            overruns=m.overruns,
            buses=buses,
            link=link,
            pose=_pose_of(m),
            odom_flags=p.flag_names(p.OdomFlag, m.odom_flags),
            received_s=received_s,
            raw=m,
        )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("raw", None)
        return d


def _pose_of(m: p.Telemetry) -> tuple[float, float, float] | None:
    if not m.odom_flags & (1 << p.OdomFlag.VALID):
        return None
    return (m.odom_x_m, m.odom_y_m, m.odom_heading_rad)


@dataclass(frozen=True)
class Event:
    time_s: float
    code: str
    level: str
    arg0: int
    arg1: int
    text: str

    def __str__(self) -> str:
        return f"[{self.level}] {self.code}: {self.summary()}"

    def summary(self) -> str:
        """The event's arguments in words (enum names where the definition says what they are)."""
        name = p.enum_name
        if self.code == "STATE_CHANGED":
            return f"{name('RobotState', self.arg1)} -> {name('RobotState', self.arg0)}"
        if self.code == "FAULT_RAISED":
            bit = p.FaultBit(self.arg0).name if self.arg0 in p.FaultBit._value2member_map_ else self.arg0
            return f"{bit} (detail {self.arg1})"
        if self.code in ("PARAMS_DEFAULTED", "SHAPE_REFUSED"):
            return f"{name('NackReason', self.arg0)}"
        if self.code == "FAULTS_CLEARED":
            return ", ".join(p.flag_names(p.FaultBit, self.arg0 & 0xFFFFFFFF)) or "none"
        if self.code == "BOOTED":
            return f"reset cause {name('ResetCause', self.arg0)}"
        return f"{self.text} [{self.arg0}, {self.arg1}]"


@dataclass(frozen=True)
class RobotInfo:
    port: str
    firmware_version: str
    protocol_hash: int
    build_id: int
    param_table_hash: int
    reset_cause: str
    state: str
    param_count: int
    max_payload: int
    control_period_s: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class ParamSpec:
    name: str
    index: int
    type: str  # FLOAT, INT or BOOL
    unit: str
    min: float
    max: float
    default: float | int | bool
    value: float | int | bool

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _f32(value: float) -> float:
    """The shortest decimal that is the same float32 (0.09, not 0.09000000357627869)."""
    return float(f"{value:.7g}") if math.isfinite(value) else value


def _typed(type_code: int, value: float) -> float | int | bool:
    if type_code == p.ParamType.INT:
        return round(value)
    if type_code == p.ParamType.BOOL:
        return value != 0.0
    return _f32(value)


class Params(MutableMapping[str, float | int | bool]):
    """The firmware's parameter table by name. Reads and writes go to the robot each time;
    ``set`` returns the value now in force, as the firmware answered it. ``specs()`` / ``info()``
    describe the table as read once (``specs(refresh=True)`` after a reset or load)."""

    def __init__(self, robot: Robot) -> None:
        self._robot = robot
        self._specs: dict[str, ParamSpec] | None = None
        self._lock = threading.Lock()

    def specs(self, refresh: bool = False) -> dict[str, ParamSpec]:
        with self._lock:
            if self._specs is None or refresh:
                specs: dict[str, ParamSpec] = {}
                count = self._robot.info.param_count
                for i in range(count):
                    m = self._robot._request(p.ParamInfoReq(index=i))
                    assert isinstance(m, p.ParamInfo)
                    specs[m.name] = ParamSpec(
                        name=m.name, index=i, type=p.ParamType(m.type).name, unit=m.unit,
                        min=_f32(m.min_value), max=_f32(m.max_value),
                        default=_typed(m.type, m.default_value),
                        value=_typed(m.type, m.value),
                    )
                self._specs = specs
            return self._specs

    def info(self, name: str) -> ParamSpec:
        try:
            return self.specs()[name]
        except KeyError:
            raise NoSuchParameter("param", p.NackReason.NO_SUCH_ITEM) from None

    def __getitem__(self, name: str) -> float | int | bool:
        spec = self._spec(name)
        m = self._robot._request(p.ParamGet(index=spec.index))
        assert isinstance(m, p.ParamValue)
        return _typed(m.type, m.value)

    def set(self, name: str, value: float | int | bool) -> float | int | bool:
        spec = self._spec(name)
        v = float(value)
        if not math.isfinite(v):
            raise InvalidArgument(f"parameter {name}: {value!r} is not a finite number")
        try:
            m = self._robot._request(p.ParamSet(index=spec.index, value=v))
        except OutOfRangeError as exc:
            exc.args = (f"{name} = {value} refused: allowed {spec.min:g} .. {spec.max:g} {spec.unit}",)
            raise
        assert isinstance(m, p.ParamValue)
        in_force = _typed(m.type, m.value)
        with self._lock:
            if self._specs is not None:
                self._specs[name] = replace(spec, value=in_force)
        return in_force

    def __setitem__(self, name: str, value: float | int | bool) -> None:
        self.set(name, value)

    def __delitem__(self, name: str) -> None:
        raise TypeError("parameters cannot be deleted; use reset() for the defaults")

    def __iter__(self) -> Iterator[str]:
        return iter(self.specs())

    def __len__(self) -> int:
        return len(self.specs())

    def save(self) -> None:
        self._robot._request(p.ParamSave())

    def load(self) -> None:
        self._robot._request(p.ParamLoad())

    def reset(self) -> None:
        self._robot._request(p.ParamReset())

    def _spec(self, name: str) -> ParamSpec:
        specs = self.specs()
        if name not in specs:
            close = [n for n in specs if name.lower() in n.lower()][:3]
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            err = NoSuchParameter("param", p.NackReason.NO_SUCH_ITEM)
            err.args = (f"no parameter named {name!r}{hint}",)
            raise err
        return specs[name]


# ---------------------------------------------------------------------------------------- robot


class Robot:
    """A connected robot. Use :meth:`connect`; close it (or use ``with``) when done."""

    def __init__(self, link: Link, port_name: str, *, keepalive_s: float = 0.2,
                 request_timeout_s: float = 2.0) -> None:
        self._link = link
        self._port_name = port_name
        self._request_timeout_s = request_timeout_s
        self._keepalive_s = keepalive_s
        self._info: RobotInfo | None = None
        self._latest: Telemetry | None = None
        self._latest_heartbeat: p.Heartbeat | None = None
        self._cond = threading.Condition()
        self._subscribers: list[queue.Queue[Telemetry]] = []
        self._events: deque[Event] = deque(maxlen=200)
        self._event_listeners: list[Callable[[Event], None]] = []
        self._boot_hello = threading.Event()
        self._resets = 0
        self._resubscribe = threading.Event()
        self._telemetry_period = 1
        self._closed = threading.Event()
        self.keepalive_error: HtetroError | None = None
        self.params = Params(self)
        link.add_listener(self._on_report)
        self._keepalive = threading.Thread(target=self._keepalive_loop, name="htetro-keepalive", daemon=True)

    # ------------------------------------------------------------------------------- connecting

    @classmethod
    def connect(
        cls,
        port: str | None = None,
        *,
        baudrate: int = DEFAULT_BAUD,
        timeout_s: float = 5.0,
        boot_wait_s: float | None = None,
        keepalive_s: float = 0.2,
        telemetry_period_cycles: int = 1,
        wait_ready: bool = True,
        serial_port: SerialLike | None = None,
        **sim_options: Any,
    ) -> Robot:
        """Open ``port`` (a device, any pyserial URL, or "sim"), say hello, subscribe to telemetry.

        On a real serial device the Mega resets when the port opens (DTR): we wait up to
        ``boot_wait_s`` (default 2.5 s) for its boot hello before talking, then ask for a hello with
        retries until ``timeout_s``; with ``wait_ready`` also until the firmware has left BOOT.
        ``sim_options`` go to the simulated robot (``port="sim"``).
        """
        name = port if port is not None else default_port()
        if serial_port is None:
            if name == "sim":
                sim_options.setdefault("timeout", 0.05)
            serial_port = open_port(name, baudrate=baudrate, **sim_options)
        real_device = name != "sim" and "://" not in name
        if boot_wait_s is None:
            boot_wait_s = _BOOT_WAIT_REAL_S if real_device else 0.0
        link = Link(serial_port)
        robot = cls(link, name, keepalive_s=keepalive_s)
        try:
            robot._handshake(timeout_s, boot_wait_s)
            robot._telemetry_period = telemetry_period_cycles
            robot._request(p.TelemetrySubscribe(period_cycles=telemetry_period_cycles))
            robot._keepalive.start()
            if wait_ready and telemetry_period_cycles > 0:
                robot._wait_out_boot(timeout_s)
        except BaseException:
            robot.close()
            raise
        return robot

    def _wait_out_boot(self, timeout_s: float) -> None:
        # Commands are refused (BUSY) while the firmware probes its buses after a reset.
        sub = self._subscribe()
        try:
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                try:
                    t = sub.get(timeout=max(0.0, min(0.25, deadline - time.monotonic())))
                except queue.Empty:
                    continue
                if t.state != "BOOT":
                    return
        finally:
            self._unsubscribe(sub)

    def _handshake(self, timeout_s: float, boot_wait_s: float) -> None:
        if boot_wait_s > 0:
            self._boot_hello.wait(boot_wait_s)
        try:
            hello = self._link.request(p.HelloReq(protocol_hash=p.PROTOCOL_HASH), timeout_s=timeout_s)
        except LinkTimeout:
            raise LinkTimeout(
                f"no hello from the firmware on {self._port_name} within {timeout_s:g} s: is it the "
                "robot's port, at the right baud rate, with the htetro firmware flashed?"
            ) from None
        assert isinstance(hello, p.Hello)
        if hello.protocol_hash != p.PROTOCOL_HASH:
            raise ProtocolMismatch(p.PROTOCOL_HASH, hello.protocol_hash)
        self._info = self._info_from(hello)

    def _info_from(self, h: p.Hello) -> RobotInfo:
        return RobotInfo(
            port=self._port_name,
            firmware_version=".".join(str(v) for v in h.fw_version),
            protocol_hash=h.protocol_hash,
            build_id=h.build_id,
            param_table_hash=h.param_table_hash,
            reset_cause=str(p.enum_name("ResetCause", h.reset_cause)),
            state=str(p.enum_name("RobotState", h.state)),
            param_count=h.param_count,
            max_payload=h.max_payload,
            control_period_s=h.control_period_us / 1e6,
        )

    # -------------------------------------------------------------------------------- properties

    @property
    def info(self) -> RobotInfo:
        assert self._info is not None
        return self._info

    @property
    def link_stats(self) -> LinkStats:
        return self._link.stats

    @property
    def resets_seen(self) -> int:
        """Boot hellos received while connected (the firmware restarted under us)."""
        return self._resets

    def refresh_info(self) -> RobotInfo:
        hello = self._request(p.HelloReq(protocol_hash=p.PROTOCOL_HASH))
        assert isinstance(hello, p.Hello)
        self._info = self._info_from(hello)
        self._request(p.TelemetrySubscribe(period_cycles=self._telemetry_period))  # hello resets it
        return self._info

    # ---------------------------------------------------------------------------------- commands

    def reconfigure(
        self,
        angles_deg: Sequence[float],
        wait: bool = True,
        timeout: float = 120.0,
        progress: Callable[[Telemetry], None] | None = None,
    ) -> Telemetry | None:
        """Drive the hinges to ``angles_deg`` (three angles, degrees).

        Raises CollisionError / OutOfRangeError (nothing moved) if the firmware refuses the shape.
        With ``wait`` returns the telemetry frame in which the shape had settled, calling
        ``progress(telemetry)`` on each frame meanwhile; raises FaultError if the robot faults and
        SettleTimeout after ``timeout`` seconds.
        """
        angles = [float(a) for a in angles_deg]
        if len(angles) != 3:
            raise InvalidArgument(f"a shape is three hinge angles, got {len(angles)}")
        if not all(math.isfinite(a) for a in angles):
            raise InvalidArgument(f"hinge angles must be finite numbers, got {angles}")
        rad = tuple(math.radians(a) for a in angles)
        sub = self._subscribe() if wait else None
        try:
            self._request(p.SetShape(theta_rad=rad))
            if sub is None:
                return None
            deadline = time.monotonic() + timeout
            while True:
                t = self._next(sub, deadline, f"shape {angles} not settled within {timeout:g} s",
                               SettleTimeout)
                if t.state in _STOPPED_STATES:
                    raise FaultError(t.state, t.faults)
                if progress is not None:
                    progress(t)
                on_target = all(
                    abs(math.radians(a) - b) < _TARGET_MATCH_RAD
                    for a, b in zip(t.target_deg, rad, strict=True)
                )
                if on_target and t.state in _SETTLED_STATES:
                    return t
        finally:
            if sub is not None:
                self._unsubscribe(sub)

    def move(self, v: float, phi: float, omega: float, duration: float | None = None) -> None:
        """Move as a rigid body: ``v`` m/s along ``phi`` rad (block 1's frame), turning at ``omega``
        rad/s. With ``duration`` (s) wait that long, then stop; raises FaultError if it faults."""
        values = (float(v), float(phi), float(omega))
        if not all(math.isfinite(x) for x in values):
            raise InvalidArgument(f"v, phi and omega must be finite numbers, got {values}")
        if duration is not None and not (math.isfinite(duration) and duration >= 0):
            raise InvalidArgument(f"duration must be a non-negative number of seconds, got {duration}")
        self._request(p.SetMotion(v_m_s=values[0], phi_rad=values[1], omega_rad_s=values[2]))
        if duration is None:
            return
        sub = self._subscribe()
        try:
            end = time.monotonic() + duration
            while time.monotonic() < end:
                try:
                    t = sub.get(timeout=max(0.0, min(0.5, end - time.monotonic())))
                except queue.Empty:
                    continue
                if t.state in _STOPPED_STATES:
                    raise FaultError(t.state, t.faults)
        finally:
            self._unsubscribe(sub)
            with contextlib.suppress(HtetroError):
                self.stop()

    def stop(self) -> None:
        """Stop moving and reconfiguring; hold the present shape."""
        self._request(p.Stop())

    def estop(self) -> None:
        """Emergency stop: every wheel to zero, state ESTOP until :meth:`clear`."""
        self._request(p.Estop())

    def clear(self) -> None:
        """Leave FAULT / ESTOP (refused while a fault is still active)."""
        self._request(p.ClearFault())

    def reset_pose(self, x: float = 0.0, y: float = 0.0, heading: float = 0.0) -> None:
        """Set block 1's odometry pose: ``x``, ``y`` in m and ``heading`` in rad (odometry frame).
        The firmware integrates on from it; telemetry after the ack reports it."""
        values = (float(x), float(y), float(heading))
        if not all(math.isfinite(v) for v in values):
            raise InvalidArgument(f"x, y and heading must be finite numbers, got {values}")
        self._request(p.ResetPose(x_m=values[0], y_m=values[1], heading_rad=values[2]))

    @property
    def pose(self) -> tuple[float, float, float] | None:
        """Block 1's latest odometry pose (x m, y m, heading rad) from telemetry; None before any
        telemetry or while the firmware marks odometry invalid."""
        t = self._latest
        return None if t is None else t.pose

    # ----------------------------------------------------------------------------------- reports

    def status(self, timeout: float = 2.0) -> Telemetry:
        """The next telemetry frame (the robot's present state)."""
        sub = self._subscribe()
        try:
            return self._next(sub, time.monotonic() + timeout, f"no telemetry within {timeout:g} s")
        finally:
            self._unsubscribe(sub)

    def latest(self) -> Telemetry | None:
        """The last telemetry frame received, without waiting."""
        return self._latest

    def telemetry(self, timeout: float = 2.0, every: int = 1) -> Iterator[Telemetry]:
        """Every telemetry frame from now on (every ``every``-th); raises LinkTimeout if none comes
        for ``timeout`` seconds. Stop iterating (break) to unsubscribe."""
        sub = self._subscribe()
        try:
            n = 0
            while True:
                t = self._next(sub, time.monotonic() + timeout, f"no telemetry within {timeout:g} s")
                if n % every == 0:
                    yield t
                n += 1
        finally:
            self._unsubscribe(sub)

    def events(self) -> list[Event]:
        """Events received so far (most recent last, at most 200)."""
        return list(self._events)

    def on_event(self, fn: Callable[[Event], None]) -> None:
        self._event_listeners.append(fn)

    # ------------------------------------------------------------------------------------ closing

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        if self._keepalive.is_alive():
            self._keepalive.join(timeout=2.0)
        self._link.close()

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = self._latest.state if self._latest else "?"
        return f"<Robot {self._port_name} {state}>"

    # ------------------------------------------------------------------------------------ private

    def _request(self, msg: p.Message) -> p.Message:
        if self._closed.is_set():
            raise PortError("the robot connection is closed")
        return self._link.request(msg, timeout_s=self._request_timeout_s)

    def _subscribe(self) -> queue.Queue[Telemetry]:
        q: queue.Queue[Telemetry] = queue.Queue(maxsize=10000)
        with self._cond:
            self._subscribers.append(q)
        return q

    def _unsubscribe(self, q: queue.Queue[Telemetry]) -> None:
        with self._cond, contextlib.suppress(ValueError):
            self._subscribers.remove(q)

    def _next(self, q: queue.Queue[Telemetry], deadline: float, what: str,
              timeout_error: type[HtetroError] = LinkTimeout) -> Telemetry:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise timeout_error(what)
            try:
                return q.get(timeout=min(left, 0.25))
            except queue.Empty:
                if self._closed.is_set():
                    raise PortError("the robot connection is closed") from None
                self._link._check_alive()

    def _on_report(self, msg: p.Message) -> None:
        now = time.monotonic()
        if isinstance(msg, p.Telemetry):
            t = Telemetry.from_message(msg, now)
            with self._cond:
                self._latest = t
                subs = list(self._subscribers)
            for q in subs:
                with contextlib.suppress(queue.Full):
                    q.put_nowait(t)
        elif isinstance(msg, p.Heartbeat):
            self._latest_heartbeat = msg
        elif isinstance(msg, p.Event):
            e = Event(
                time_s=msg.time_us / 1e6,
                code=str(p.enum_name("EventCode", msg.code)),
                level=str(p.enum_name("EventLevel", msg.level)),
                arg0=msg.arg0,
                arg1=msg.arg1,
                text=p.describe("EventCode", msg.code),
            )
            self._events.append(e)
            for fn in list(self._event_listeners):
                with contextlib.suppress(Exception):
                    fn(e)
        elif isinstance(msg, p.Hello) and msg.re_seq == 0:
            self._boot_hello.set()
            if self._info is not None:
                self._resets += 1
                self._resubscribe.set()  # the firmware restarted: a new session is needed

    def _keepalive_loop(self) -> None:
        # Keeps the firmware's host-timeout failsafe from stopping the robot while we are connected,
        # and re-opens the session if the firmware restarted under us.
        while not self._closed.wait(self._keepalive_s):
            try:
                if self._resubscribe.is_set():
                    self._resubscribe.clear()
                    self.refresh_info()
                else:
                    self._request(p.HostHeartbeat())
                self.keepalive_error = None
            except HtetroError as exc:
                self.keepalive_error = exc
