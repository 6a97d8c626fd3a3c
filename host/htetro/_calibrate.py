"""``htetro calibrate hinges --here A B C``: the hinge encoders' zeros from the robot placed at known angles.

The firmware turns a raw count into an angle as ``dir * (raw - zero)`` steps of ``2 pi / enc_cpr``, wrapped
into [-90, 270) deg. A reading ``theta`` under the zero in force therefore came from
``raw = zero + dir * theta / step`` (mod ``enc_cpr``), and the zero that makes that raw count read the
placed angle ``A`` is ``zero + dir * (theta - A) / step`` (mod ``enc_cpr``). The direction is kept: it cannot
be told from one pose (``encN_dir`` is set on its own, e.g. after turning a hinge by hand and watching
``htetro status``). With ``--apply`` the three zeros are set together (all or nothing) and saved; the
encoders are then trusted afresh (a HINGEn_DISAGREES is lifted by the recalibration).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import asdict, dataclass
from typing import Any

from ._param_file import apply_values
from .errors import HtetroError

HINGES = 3
STATUS_FRAMES_TO_READ = 5  # telemetry frames: a few cycles for the readings to come back
ANGLE_MIN_DEG = -90.0   # the firmware's wrap window starts here (EncoderConfig::angle_min_rad)


class CalibrationError(HtetroError):
    """The robot cannot be calibrated now (a hinge without a good reading, an angle out of reach)."""


@dataclass(frozen=True)
class HingeZero:
    hinge: int                 # 1..3
    reading_deg: float         # what the encoder reads now, under the zero in force
    placed_deg: float          # where the user placed the hinge
    zero_counts: int           # encN_zero in force
    new_zero_counts: int       # encN_zero that makes the reading the placed angle
    direction: int             # encN_dir (kept)


def zero_for(reading_deg: float, placed_deg: float, zero: int, direction: int, cpr: int) -> int:
    """The zero count that turns the raw count behind `reading_deg` into `placed_deg`."""
    step_deg = 360.0 / cpr
    shift = round((reading_deg - placed_deg) / step_deg)
    return (zero + direction * shift) % cpr


def zeros_here(robot: Any, placed_deg: tuple[float, float, float]) -> list[HingeZero]:
    for j, a in enumerate(placed_deg):
        if not math.isfinite(a) or not ANGLE_MIN_DEG <= a < ANGLE_MIN_DEG + 360.0:
            raise CalibrationError(f"hinge {j + 1}: {a} deg is outside [{ANGLE_MIN_DEG:g}, "
                                   f"{ANGLE_MIN_DEG + 360:g}) deg")
    status = robot.status()
    stale = [f for f in status.faults if f.startswith("HINGE") and f.endswith("_STALE")]
    if stale:
        # Latched when the encoder settings last changed (their readings start afresh): a clear lifts
        # them once the readings are back, and fails if they are not.
        with contextlib.suppress(HtetroError):
            robot.clear()
        status = robot.status()
        stale = [f for f in status.faults if f.startswith("HINGE") and f.endswith("_STALE")]
    if stale:
        raise CalibrationError(f"no good reading from every encoder ({', '.join(stale)}): "
                               "check `htetro scan` first")
    params = robot.params
    cpr = int(params["enc_cpr"])
    out = []
    for j in range(HINGES):
        zero, direction = int(params[f"enc{j + 1}_zero"]), int(params[f"enc{j + 1}_dir"])
        reading = float(status.theta_deg[j])
        new_zero = zero_for(reading, placed_deg[j], zero, direction, cpr)
        out.append(HingeZero(hinge=j + 1, reading_deg=round(reading, 3), placed_deg=placed_deg[j],
                             zero_counts=zero, new_zero_counts=new_zero, direction=direction))
    return out


def proposed(zeros: list[HingeZero]) -> dict[str, int]:
    """The parameters that must change: exactly those whose zero moves."""
    return {f"enc{z.hinge}_zero": z.new_zero_counts for z in zeros if z.new_zero_counts != z.zero_counts}


def apply(robot: Any, changes: dict[str, int]) -> list[str]:
    """Set the zeros (all or nothing) and save them. New encoder settings restart the readings, which
    latches HINGEn_STALE for a few cycles: cleared once the readings are back (refused if they are not)."""
    written = apply_values(robot, dict(changes))
    if written:
        robot.params.save()
        _clear_when_read(robot)
    return written


def _clear_when_read(robot: Any) -> None:
    for _ in range(STATUS_FRAMES_TO_READ):
        status = robot.status()
    if status.state == "FAULT":
        with contextlib.suppress(HtetroError):
            robot.clear()


def report(zeros: list[HingeZero], changes: dict[str, int], applied: bool) -> dict[str, Any]:
    return {"hinges": [asdict(z) for z in zeros], "proposed": changes, "applied": applied}


def text(zeros: list[HingeZero], changes: dict[str, int], applied: bool) -> str:
    lines = [f"hinge {z.hinge}: reads {z.reading_deg:.1f} deg, placed at {z.placed_deg:g} deg: "
             f"enc{z.hinge}_zero {z.zero_counts} -> {z.new_zero_counts} "
             f"(enc{z.hinge}_dir {z.direction:+d} kept)" for z in zeros]
    if not changes:
        lines.append("the zeros in force already read the placed angles: nothing to change")
    elif applied:
        lines.append(f"set and saved: {', '.join(f'{k}={v}' for k, v in changes.items())}")
    else:
        lines.append("not applied: run again with --apply to set and save "
                     + ", ".join(f"{k}={v}" for k, v in changes.items()))
    return "\n".join(lines)
