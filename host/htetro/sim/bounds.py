"""What the wheels allow: the time a shape change takes at the motor limit, from the reference model.

``saturation_bound_s(start, target)``: the time the straight line in angle space from ``start`` to
``target`` takes when, at every point of it, the hinges move as fast as the 16 wheels allow with
block 1 held still (RKM then BKM of :mod:`htetro.reference`), every wheel at or under the motor's top
speed, with no acceleration limit: no controller on these wheels can be faster along that line. The
integral runs over ``samples`` points of the line (midpoint rule); 400 resolve it to 0.1 %.
"""

from __future__ import annotations

import numpy as np

from .. import reference as ref


def unit_wheel_speeds(theta_rad: np.ndarray, direction: np.ndarray,
                      geom: ref.RefGeometry = ref.DEFAULT) -> np.ndarray:
    """The 16 wheel speeds (rad/s) of hinge rates ``direction`` (rad/s) at shape ``theta_rad``."""
    twists = ref.reconfiguration_twists(theta_rad, direction, geom)
    return np.concatenate([ref.wheel_speeds(t, geom) for t in twists])


def saturation_bound_s(start_deg: tuple[float, float, float] | np.ndarray,
                       target_deg: tuple[float, float, float] | np.ndarray, motor_max_rad_s: float = 5.86,
                       geom: ref.RefGeometry = ref.DEFAULT, samples: int = 400) -> float:
    a = np.radians(np.asarray(start_deg, dtype=float))
    b = np.radians(np.asarray(target_deg, dtype=float))
    length = float(np.abs(b - a).max())
    if length == 0.0:
        return 0.0
    direction = (b - a) / length          # leading hinge at 1 rad/s
    total = 0.0
    for f in (np.arange(samples) + 0.5) / samples:
        peak = float(np.abs(unit_wheel_speeds(a + f * (b - a), direction, geom)).max())
        total += peak / motor_max_rad_s  # seconds per radian of the leading hinge here
    return total * length / samples
