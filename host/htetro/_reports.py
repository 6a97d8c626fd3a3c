"""What the robot reports, as host-side values: a telemetry frame, an event, who the firmware is.

Angles are degrees here (the wire carries radians); enum fields are names. Each report keeps the
decoded message it came from in ``raw`` where one exists.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from . import _protocol as p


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
    # Device health: the lowest main battery voltage the Roboclaws read (V, 0.0 before a reading), the
    # addresses of the Roboclaws reporting error bits, and the wheel WHEEL_STALLED names ("b2w1").
    battery_v: float = 0.0
    roboclaw_errors: list[int] = field(default_factory=list)
    stalled_wheel: str | None = None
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
            battery_v=round(m.battery_dv * 0.1, 1),
            roboclaw_errors=[0x80 + c for c in range(8) if m.rc_error_mask >> c & 1],
            stalled_wheel=f"b{m.stalled_wheel // 10}w{m.stalled_wheel % 10}" if m.stalled_wheel else None,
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


# Command 90's error bits (the low 16 of the status word), as Basicmicro's manual names them.
ROBOCLAW_ERROR_BITS = {
    0x0001: "E-stop", 0x0002: "temperature error", 0x0004: "temperature 2 error",
    0x0008: "main voltage high", 0x0010: "logic voltage high", 0x0020: "logic voltage low",
    0x0040: "M1 driver fault", 0x0080: "M2 driver fault", 0x0100: "M1 speed error",
    0x0200: "M2 speed error", 0x0400: "M1 position error", 0x0800: "M2 position error",
    0x1000: "M1 current error", 0x2000: "M2 current error",
}


def roboclaw_error_names(bits: int) -> list[str]:
    """The names of a command-90 error word's error bits (unknown ones in hex)."""
    return [ROBOCLAW_ERROR_BITS.get(1 << i, f"0x{1 << i:04x}") for i in range(16) if bits >> i & 1]


def _fault_detail(bit: str | int, detail: int) -> str:
    """FAULT_RAISED's arg1 in words, for the faults that name a device."""
    address, low = detail >> 16, detail & 0xFFFF
    if bit == "ROBOCLAW_ERROR":
        return f"Roboclaw 0x{address:02x}: {', '.join(roboclaw_error_names(low)) or 'no error bits'}"
    if bit == "BATTERY_LOW":
        return f"battery {low / 100:.1f} V at Roboclaw 0x{address:02x}"
    if bit == "WHEEL_STALLED":
        return f"wheel b{detail // 10}w{detail % 10}"
    return f"detail {detail}"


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
            bit: str | int = self.arg0
            if self.arg0 in {b.value for b in p.FaultBit}:
                bit = p.FaultBit(self.arg0).name
            return f"{bit} ({_fault_detail(bit, self.arg1)})"
        if self.code == "BATTERY_WARNING":
            return f"battery {self.arg0 / 1000:.1f} V at Roboclaw 0x{self.arg1:02x}, driving on"
        if self.code in ("PARAMS_DEFAULTED", "SHAPE_REFUSED"):
            return f"{name('NackReason', self.arg0)}"
        if self.code == "PARAMS_MERGED":
            return f"saved by another parameter table: {self.arg0} values reset to default, {self.arg1} new"
        if self.code == "FAULTS_CLEARED":
            return ", ".join(p.flag_names(p.FaultBit, self.arg0 & 0xFFFFFFFF)) or "none"
        if self.code == "BOOTED":
            return f"reset cause {name('ResetCause', self.arg0)}"
        return f"{self.text} [{self.arg0}, {self.arg1}]"

    @classmethod
    def from_message(cls, m: p.Event) -> Event:
        return cls(
            time_s=m.time_us / 1e6,
            code=str(p.enum_name("EventCode", m.code)),
            level=str(p.enum_name("EventLevel", m.level)),
            arg0=m.arg0,
            arg1=m.arg1,
            text=p.describe("EventCode", m.code),
        )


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

    @classmethod
    def from_hello(cls, h: p.Hello, port: str) -> RobotInfo:
        return cls(
            port=port,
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

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
