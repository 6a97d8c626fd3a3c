"""What the wheels allow: the time a shape change takes at the motor limit, from the reference model.

``saturation_bound_s(start, target)``: the time the straight line in angle space from ``start`` to
``target`` takes when, at every point of it, the hinges move as fast as the 16 wheels allow with
block 1 held still (RKM then BKM of :mod:`htetro.reference`), every wheel at or under the motor's top
speed, with no acceleration limit: no controller on these wheels can be faster along that line. The
integral runs over ``samples`` points of the line (midpoint rule); 400 resolve it to 0.1 %. This is
issue 10's "straight-line saturation bound".

``acceleration_bound_s(start, target)``: the same line when every wheel's acceleration is limited
too, to the motors' (the Roboclaws' 30 rad/s^2 by default, 0.2 s from rest to top speed): the
time-optimal run along the line from rest to rest under both limits, always at least the saturation
bound. A change long against the ramps takes about top speed / acceleration (0.195 s) longer than the
saturation bound, all of a short one is ramps: 8 deg of hinges whose saturation bound is 0.18 s take
0.37 s at least. For a short change this is the bound the motors leave.
"""

from __future__ import annotations

import numpy as np

from .. import reference as ref

MOTOR_TOP_SPEED_RAD_S = 5.86      # the plant's motor_top_speed_rad_s, the firmware's motor_max_rad_s
MOTOR_ACCEL_RAD_S2 = 30.0         # the plant's motor_accel_limit_rad_s2, the firmware's motor_acc_rads2


def unit_wheel_speeds(theta_rad: np.ndarray, direction: np.ndarray,
                      geom: ref.RefGeometry = ref.DEFAULT) -> np.ndarray:
    """The 16 wheel speeds (rad/s) of hinge rates ``direction`` (rad/s) at shape ``theta_rad``."""
    twists = ref.reconfiguration_twists(theta_rad, direction, geom)
    return np.concatenate([ref.wheel_speeds(t, geom) for t in twists])


def _line(start_deg: tuple[float, float, float] | np.ndarray,
          target_deg: tuple[float, float, float] | np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    a = np.radians(np.asarray(start_deg, dtype=float))
    b = np.radians(np.asarray(target_deg, dtype=float))
    return a, b, float(np.abs(b - a).max())


def saturation_bound_s(start_deg: tuple[float, float, float] | np.ndarray,
                       target_deg: tuple[float, float, float] | np.ndarray,
                       motor_max_rad_s: float = MOTOR_TOP_SPEED_RAD_S,
                       geom: ref.RefGeometry = ref.DEFAULT, samples: int = 400) -> float:
    a, b, length = _line(start_deg, target_deg)
    if length == 0.0:
        return 0.0
    direction = (b - a) / length          # leading hinge at 1 rad/s
    total = 0.0
    for f in (np.arange(samples) + 0.5) / samples:
        peak = float(np.abs(unit_wheel_speeds(a + f * (b - a), direction, geom)).max())
        total += peak / motor_max_rad_s  # seconds per radian of the leading hinge here
    return total * length / samples


def acceleration_bound_s(start_deg: tuple[float, float, float] | np.ndarray,
                         target_deg: tuple[float, float, float] | np.ndarray,
                         motor_max_rad_s: float = MOTOR_TOP_SPEED_RAD_S,
                         motor_accel_rad_s2: float = MOTOR_ACCEL_RAD_S2,
                         geom: ref.RefGeometry = ref.DEFAULT, samples: int = 400) -> float:
    """The fastest run along the straight line from rest to rest with every wheel within the top speed
    and the acceleration limit (phase plane of the leading hinge's rate u over its way s: wheel k turns
    at w_k = c_k(s) u and accelerates at c_k u' + c_k' u^2; the largest u^2 reachable from the start at
    the acceleration limit and still able to brake to the end, on ``samples`` steps)."""
    a, b, length = _line(start_deg, target_deg)
    if length == 0.0:
        return 0.0
    direction = (b - a) / length
    c = np.array([unit_wheel_speeds(a + f * (b - a), direction, geom)
                  for f in np.arange(samples + 1) / samples])   # wheels per unit leading-hinge rate
    ds = length / samples
    dc = np.gradient(c, ds, axis=0)
    mag = np.abs(c)
    sign = np.sign(c)
    # The top speed caps u^2; d(u^2)/ds = 2 u' is capped by every wheel's acceleration: speeding up,
    # c_k u' + c_k' u^2 within the limit in c_k's direction, braking, in the other.
    top = (motor_max_rad_s / mag.max(axis=1)) ** 2
    moving = mag > 1e-9 * mag.max()

    def slope(j: int, x: float, braking: bool) -> float:
        m = moving[j]
        curvature = (1.0 if braking else -1.0) * sign[j][m] * dc[j][m] * x
        return float(np.min(2.0 * np.maximum(motor_accel_rad_s2 + curvature, 0.0) / mag[j][m]))

    up = np.zeros(samples + 1)
    for j in range(samples):
        up[j + 1] = min(top[j + 1], up[j] + ds * slope(j, up[j], False))
    down = np.zeros(samples + 1)
    for j in range(samples, 0, -1):
        down[j - 1] = min(top[j - 1], down[j] + ds * slope(j, down[j], True))
    u = np.sqrt(np.minimum(up, down))
    steps = u[:-1] + u[1:]
    return float(np.sum(2.0 * ds / steps))
