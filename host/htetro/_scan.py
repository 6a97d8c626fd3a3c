"""``Robot.scan()``: every Roboclaw address and every hinge encoder, through the firmware's bus scan.

The buses are the firmware's: it reads each Roboclaw's version (command 21), error word (90), battery
(24), currents (49) and temperature (82) on the bus when asked (``scan_req``, asked again until done),
and answers for each hinge encoder from its latest Modbus reading.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any

from . import _protocol as p
from ._session import Session, expect
from .errors import LinkTimeout

ROBOCLAW_DEVICES = 8        # devices 0..7: the Roboclaws at 0x80 + device
ENCODER_DEVICES = (8, 9, 10)  # hinge encoders 1..3
_POLL_S = 0.02
_DEVICE_TIMEOUT_S = 3.0

# What to check for a device that did not answer (docs/hardware.md "Wiring").
ROBOCLAW_MISSING_HINT = ("check its power, its address ({address:#04x}, set in Motion Studio), multi-unit "
                         "mode on every Roboclaw sharing the bus, the 1-4.7 kOhm pull-up on RX1 (pin 19) and "
                         "its baud rate (rc_baud)")
ENCODER_MISSING_HINT = ("check its power, its Modbus address ({address}, enc{hinge}_addr), its baud rate "
                        "(enc_baud) and line format, and the TX2/RX2 wiring (a shared line needs tri-state "
                        "or open-drain outputs with a pull-up, or RS-485)")


@dataclass(frozen=True)
class RoboclawScan:
    address: int
    present: bool
    version: str | None = None
    battery_v: float | None = None
    error: int | None = None        # the error bits of command 90 (0: none)
    temp_c: float | None = None
    currents_a: list[float] | None = None


@dataclass(frozen=True)
class EncoderScan:
    address: int
    present: bool
    angle_deg: float | None = None


@dataclass(frozen=True)
class ScanReport:
    roboclaws: list[RoboclawScan]
    encoders: list[EncoderScan]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def text(self) -> str:
        """Readable, with what to check for each device that did not answer."""
        lines = ["Roboclaws (packet serial, Serial1)"]
        for r in self.roboclaws:
            if not r.present:
                hint = ROBOCLAW_MISSING_HINT.format(address=r.address)
                lines.append(f"  {r.address:#04x}  MISSING  {hint}")
                continue
            currents = " ".join(f"M{i + 1} {a:.1f} A" for i, a in enumerate(r.currents_a or []))
            errors = "none" if not r.error else f"{r.error:#06x}"
            lines.append(f"  {r.address:#04x}  present  {r.version}  battery {r.battery_v:.1f} V  "
                         f"errors {errors}  {r.temp_c:.0f} C  {currents}")
        lines.append("Hinge encoders (Modbus RTU, Serial2)")
        for hinge, e in enumerate(self.encoders, start=1):
            if not e.present:
                lines.append(f"  hinge {hinge} at {e.address:<3}  MISSING  "
                             + ENCODER_MISSING_HINT.format(address=e.address, hinge=hinge))
                continue
            lines.append(f"  hinge {hinge} at {e.address:<3}  present  {e.angle_deg:.1f} deg")
        return "\n".join(lines)


def _scan_device(session: Session, device: int) -> p.ScanResult:
    deadline = time.monotonic() + _DEVICE_TIMEOUT_S
    while True:
        result = expect(session.request(p.ScanReq(device=device)), p.ScanResult)
        if result.done:
            return result
        if time.monotonic() > deadline:
            raise LinkTimeout(f"the firmware's scan of device {device} did not finish within "
                              f"{_DEVICE_TIMEOUT_S:g} s")
        time.sleep(_POLL_S)


def _text(raw: Any) -> str:
    if isinstance(raw, bytes | bytearray):
        return bytes(raw).split(b"\0", 1)[0].decode("ascii", "replace")
    return str(raw).split("\0", 1)[0]


def scan(session: Session) -> ScanReport:
    roboclaws = []
    for device in range(ROBOCLAW_DEVICES):
        r = _scan_device(session, device)
        if not r.present:
            roboclaws.append(RoboclawScan(address=r.address, present=False))
            continue
        v = expect(session.request(p.ScanVersionReq(device=device)), p.ScanVersion)
        roboclaws.append(RoboclawScan(
            address=r.address, present=True, version=_text(v.text), battery_v=round(r.battery_dv * 0.1, 1),
            error=r.error_bits, temp_c=float(r.temp_c),
            currents_a=[round(c * 0.1, 1) for c in r.current_da]))
    encoders = []
    for device in ENCODER_DEVICES:
        r = _scan_device(session, device)
        angle = round(math.degrees(r.angle_rad), 2) if r.present else None
        encoders.append(EncoderScan(address=r.address, present=bool(r.present), angle_deg=angle))
    return ScanReport(roboclaws=roboclaws, encoders=encoders)
