"""Reference kinematics of hTetro in double precision, written from the paper's equations as stated.

This module is the independent check on the firmware core (``firmware/core/kinematics.*``); it shares no
code with it and deliberately follows the paper's own formulation rather than the core's:

* geometry: homogeneous transforms ``T_i`` (eq. 5) multiplied along the chain (eq. 4);
* LKM, ``omega != 0``: the instantaneous centre of curvature (eqs. 1-6) with the frame-``i`` conversion the
  paper's eq. 6 leaves out (subtract the block heading ``psi_i``);
* LKM, ``omega == 0``: eq. 8, the inverse transforms applied to block 1's velocity;
* RKM: eqs. 9-11 for one hinge at a time (rotation about the hinge point), summed over the hinges;
* BKM: the matrix of eq. 7;
* self-collision: penetration depth of two squares by the separating axis theorem.

Conventions are those of the model description: frame ``i`` at the centre of block ``i``, hinge ``i`` at
``(a/2, s_i a/2)`` in frame ``i`` and ``(-a/2, s_i a/2)`` in frame ``i+1``, twists ``(vx, vy, omega)`` in each
block's own frame, headings not wrapped.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "COLLISION_TOLERANCE_M",
    "PATH_CANDIDATES",
    "PATH_CLEARANCE_M",
    "TETROMINOES_DEG",
    "THETA_TOLERANCE_RAD",
    "InputNotFiniteError",
    "InputOutOfRangeError",
    "RefGeometry",
    "block_poses",
    "collides",
    "hinge_points",
    "locomotion_twists",
    "pair_gaps",
    "pair_penetrations",
    "path_clear",
    "path_exempt_pairs",
    "path_legs",
    "path_length",
    "plan_path",
    "reconfiguration_twists",
    "sample_clear",
    "wheel_rad_s_to_qpps",
    "wheel_speeds",
]

#: Hinge angles may leave [0, pi] by this much (float32 pi is 8.7e-8 above pi).
THETA_TOLERANCE_RAD = 1e-5
#: The seven tetrominoes as hinge angles (theta1, theta2, theta3) in degrees (docs/model.md).
TETROMINOES_DEG: dict[str, tuple[int, int, int]] = {
    "I": (0, 0, 0),
    "L": (0, 0, 180),
    "S": (0, 90, 180),
    "O": (0, 180, 0),
    "Z": (90, 180, 90),
    "J": (180, 90, 180),
    "T": (180, 180, 90),
}
#: Blocks overlapping by no more than this penetration depth only touch.
COLLISION_TOLERANCE_M = 1e-4
#: The non-adjacent block pairs that can overlap (0-based): (1,3), (1,4), (2,4).
COLLISION_PAIRS = ((0, 2), (0, 3), (1, 3))

Array = NDArray[np.float64]


class InputNotFiniteError(ValueError):
    """An input holds NaN or infinity (the core's ``Status::kNotFinite``)."""


class InputOutOfRangeError(ValueError):
    """An angle or geometry parameter is outside its range (the core's ``Status::kOutOfRange``)."""


@dataclass(frozen=True)
class RefGeometry:
    """Model constants; defaults are the robot's nominal values."""

    block_size_m: float = 0.25
    hinge_sides: tuple[int, int, int] = (-1, 1, 1)
    wheel_radius_m: float = 0.028
    wheel_distance_m: float = 0.095

    def check(self) -> None:
        values = (self.block_size_m, self.wheel_radius_m, self.wheel_distance_m)
        if not all(math.isfinite(v) for v in values):
            raise InputNotFiniteError(f"geometry has a non-finite value: {values}")
        if not all(v > 0 for v in values):
            raise InputOutOfRangeError(f"block size, wheel radius and distance must be > 0: {values}")
        if len(self.hinge_sides) != 3 or any(s not in (-1, 1) for s in self.hinge_sides):
            raise InputOutOfRangeError(f"hinge sides must be three of -1/+1: {self.hinge_sides}")


DEFAULT = RefGeometry()


def _finite_vector(values: ArrayLike, n: int, name: str) -> Array:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"{name} must hold {n} numbers, got shape {np.shape(values)}")
    if not np.all(np.isfinite(arr)):
        raise InputNotFiniteError(f"{name} is not finite: {arr}")
    return arr


def _shape(theta_rad: ArrayLike, geom: RefGeometry) -> Array:
    geom.check()
    theta = _finite_vector(theta_rad, 3, "theta_rad")
    if np.any(theta < -THETA_TOLERANCE_RAD) or np.any(theta > math.pi + THETA_TOLERANCE_RAD):
        raise InputOutOfRangeError(f"hinge angles must lie in [0, pi]: {theta}")
    return theta


def _rot(angle: float) -> Array:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _hinge_transform(theta: float, side: int, a: float) -> Array:
    """Eq. 5: frame i+1 in frame i, turned by s*theta with the hinge corner kept in place."""
    phi = side * theta
    p = np.array([a / 2, side * a / 2])
    q = np.array([-a / 2, side * a / 2])
    t = np.eye(3)
    t[:2, :2] = _rot(phi)
    t[:2, 2] = p - _rot(phi) @ q
    return t


def _frames(theta: Array, geom: RefGeometry) -> list[Array]:
    """Eq. 4: ``1T_i`` for i = 1..4 as 3x3 homogeneous matrices."""
    frames = [np.eye(3)]
    for j in range(3):
        frames.append(frames[-1] @ _hinge_transform(theta[j], geom.hinge_sides[j], geom.block_size_m))
    return frames


def block_poses(theta_rad: ArrayLike, geom: RefGeometry = DEFAULT) -> Array:
    """4 x (x_m, y_m, heading_rad) in frame 1; heading = sum_{k<i} s_k theta_k (not wrapped)."""
    theta = _shape(theta_rad, geom)
    out = np.zeros((4, 3))
    for i, frame in enumerate(_frames(theta, geom)):
        heading = sum(geom.hinge_sides[k] * theta[k] for k in range(i))
        out[i] = (frame[0, 2], frame[1, 2], heading)
    return out


def hinge_points(theta_rad: ArrayLike, geom: RefGeometry = DEFAULT) -> Array:
    """3 x (x_m, y_m): hinge i at ``1T_i p_i``."""
    theta = _shape(theta_rad, geom)
    frames = _frames(theta, geom)
    a = geom.block_size_m
    return np.array([(frames[j] @ np.array([a / 2, geom.hinge_sides[j] * a / 2, 1.0]))[:2] for j in range(3)])


def _polar_twist(speed: float, direction_frame1: float, heading: float, omega: float) -> Array:
    """(|V|, direction in frame 1) -> (vx, vy, omega) in the block's frame: the model's eq. 6 fix."""
    phi_i = direction_frame1 - heading
    return np.array([speed * math.cos(phi_i), speed * math.sin(phi_i), omega])


def locomotion_twists(
    theta_rad: ArrayLike, v_m_s: float, phi_rad: float, omega_rad_s: float, geom: RefGeometry = DEFAULT
) -> Array:
    """LKM: block 1's twist (V, phi, omega) in frame 1 -> 4 x (vx, vy, omega), each in its own frame."""
    theta = _shape(theta_rad, geom)
    v, phi, omega = _finite_vector([v_m_s, phi_rad, omega_rad_s], 3, "(v, phi, omega)")
    poses = block_poses(theta, geom)
    if v < 0:  # the ICC form takes |V| along phi; a negative speed is |V| along phi + pi
        v, phi = -v, phi + math.pi
    out = np.zeros((4, 3))
    if omega == 0.0:
        # Eq. 8: the velocity (V cos phi, V sin phi, 0) carried back through the inverse transforms;
        # with a zero third component only their rotation parts act.
        frames = _frames(theta, geom)
        vel1 = np.array([v * math.cos(phi), v * math.sin(phi), 0.0])
        for i in range(4):
            out[i] = np.linalg.inv(frames[i]) @ vel1
        return out
    # Eqs. 1-6: every block turns at omega about the ICC of block 1.
    sign = math.copysign(1.0, omega)
    radius = v / abs(omega)
    ang_r = phi + sign * math.pi / 2
    icc = radius * np.array([math.cos(ang_r), math.sin(ang_r)])
    for i in range(4):
        to_icc = icc - poses[i, :2]
        speed = float(np.hypot(*to_icc)) * abs(omega)
        direction = math.atan2(to_icc[1], to_icc[0]) - sign * math.pi / 2
        out[i] = _polar_twist(speed, direction, poses[i, 2], omega)
    return out


def _one_hinge_twists(theta: Array, j: int, rate: float, geom: RefGeometry) -> Array:
    """Eqs. 9-11: hinge j (0-based) moves; blocks j+1.. turn about h_j at w = s_j rate, others still."""
    out = np.zeros((4, 3))
    if rate == 0.0:
        return out
    omega = geom.hinge_sides[j] * rate
    poses = block_poses(theta, geom)
    hinge = hinge_points(theta, geom)[j]
    for i in range(j + 1, 4):
        to_hinge = hinge - poses[i, :2]
        speed = float(np.hypot(*to_hinge)) * abs(omega)
        direction = math.atan2(to_hinge[1], to_hinge[0]) - math.copysign(math.pi / 2, omega)
        out[i] = _polar_twist(speed, direction, poses[i, 2], omega)
    return out


def reconfiguration_twists(
    theta_rad: ArrayLike, theta_rates_rad_s: ArrayLike, geom: RefGeometry = DEFAULT
) -> Array:
    """RKM: hinge rates -> 4 x (vx, vy, omega) in each block's frame; block 1 still; hinges superposed."""
    theta = _shape(theta_rad, geom)
    rates = _finite_vector(theta_rates_rad_s, 3, "theta_rates_rad_s")
    return sum((_one_hinge_twists(theta, j, float(rates[j]), geom) for j in range(3)), np.zeros((4, 3)))


def wheel_speeds(twist: Sequence[float] | ArrayLike, geom: RefGeometry = DEFAULT) -> Array:
    """BKM, eq. 7: (vx, vy, omega) of one block in its frame -> 4 wheel speeds in rad/s."""
    geom.check()
    t = _finite_vector(twist, 3, "twist")
    ell = geom.wheel_distance_m
    m = np.array([[0, 1, -ell], [1, 0, -ell], [0, -1, -ell], [-1, 0, -ell]], dtype=np.float64)
    return (m @ t) / geom.wheel_radius_m


def wheel_rad_s_to_qpps(rate_rad_s: float, counts_per_rev: float = 8256.0, sign: int = 1) -> int:
    """Roboclaw QPPS: rate * counts / (2 pi) * sign, rounded half away from zero, saturated to int32."""
    if (
        sign not in (-1, 1)
        or not math.isfinite(rate_rad_s)
        or not (math.isfinite(counts_per_rev) and counts_per_rev > 0)
    ):
        return 0
    qpps = sign * rate_rad_s * counts_per_rev / (2 * math.pi)
    rounded = math.floor(abs(qpps) + 0.5) * (1 if qpps >= 0 else -1)
    return int(max(-(2**31), min(2**31 - 1, rounded)))


def scale_to_limit(wheels_rad_s: ArrayLike, limit_rad_s: float) -> tuple[Array, float]:
    """One common factor for all wheels when any exceeds the limit; (scaled wheels, factor)."""
    w = np.asarray(wheels_rad_s, dtype=np.float64).reshape(-1)
    if not (math.isfinite(limit_rad_s) and limit_rad_s > 0) or not np.all(np.isfinite(w)):
        return np.zeros_like(w), 0.0
    peak = float(np.max(np.abs(w))) if w.size else 0.0
    if peak <= limit_rad_s:
        return w.copy(), 1.0
    factor = limit_rad_s / peak
    return w * factor, factor


def _square_axes(heading: float) -> Array:
    return np.array([[math.cos(heading), math.sin(heading)], [-math.sin(heading), math.cos(heading)]])


def _penetration(pose_a: Array, pose_b: Array, half: float) -> float:
    """Smallest overlap of the two squares' shadows over the four edge normals (<= 0: apart or touching)."""
    ax_a, ax_b = _square_axes(pose_a[2]), _square_axes(pose_b[2])
    d = pose_b[:2] - pose_a[:2]
    depths = []
    for n in np.vstack([ax_a, ax_b]):
        r_a = half * float(np.sum(np.abs(ax_a @ n)))
        r_b = half * float(np.sum(np.abs(ax_b @ n)))
        depths.append(r_a + r_b - abs(float(d @ n)))
    return min(depths)


def pair_penetrations(theta_rad: ArrayLike, geom: RefGeometry = DEFAULT) -> Array:
    """Penetration depth (m) of the pairs (1,3), (1,4), (2,4); positive means their interiors overlap."""
    poses = block_poses(theta_rad, geom)
    half = geom.block_size_m / 2
    return np.array([_penetration(poses[i], poses[k], half) for i, k in COLLISION_PAIRS])


def collides(theta_rad: ArrayLike, geom: RefGeometry = DEFAULT) -> bool:
    """True when some non-adjacent pair overlaps by more than :data:`COLLISION_TOLERANCE_M`."""
    return bool(np.max(pair_penetrations(theta_rad, geom)) > COLLISION_TOLERANCE_M)


#: Default of the firmware's ``path_clearance_m``: the gap a path keeps between two blocks (m).
PATH_CLEARANCE_M = 0.01
#: The path candidates in the firmware's order (``path.h``): the direct line, two legs through one corner
#: (bit h of a corner: hinge h at the target), hinge by hinge in each of the six orders. Ties in length
#: go to the earlier candidate.
PATH_CANDIDATES: tuple[tuple[int, ...], ...] = (
    (7,),
    *((m, 7) for m in range(1, 7)),
    *((1 << o[0], (1 << o[0]) | (1 << o[1]), 7)
      for o in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))),
)


def pair_gaps(theta_rad: ArrayLike, geom: RefGeometry = DEFAULT) -> Array:
    """Gap (m) between the blocks of the pairs (1,3), (1,4), (2,4) on the best of their four edge normals.

    0 means touching, negative an overlap (minus its depth). The gap is never more than the pair's distance
    (a lower bound of it: two corners facing each other diagonally are ``sqrt 2`` times further apart).
    """
    return -pair_penetrations(theta_rad, geom)


def path_exempt_pairs(start_rad: ArrayLike, target_rad: ArrayLike, clearance_m: float = PATH_CLEARANCE_M,
                      geom: RefGeometry = DEFAULT) -> tuple[bool, bool, bool]:
    """Which pairs the clearance does not apply to on a leg from start to target (the shapes the robot
    stands at): those already closer than the clearance at one of them (a tetromino's own contacts),
    checked for overlap only. The same rule as the firmware's path check (``path.h``)."""
    limit = clearance_m - COLLISION_TOLERANCE_M
    near = np.minimum(pair_gaps(start_rad, geom), pair_gaps(target_rad, geom)) < limit
    return (bool(near[0]), bool(near[1]), bool(near[2]))


def sample_clear(theta_rad: ArrayLike, exempt: Sequence[bool], clearance_m: float = PATH_CLEARANCE_M,
                 geom: RefGeometry = DEFAULT) -> bool:
    """A path sample is clear when no pair overlaps and every pair not ``exempt`` keeps the clearance."""
    gaps = pair_gaps(theta_rad, geom)
    for gap, free in zip(gaps, exempt, strict=True):
        need = -COLLISION_TOLERANCE_M if free else clearance_m - COLLISION_TOLERANCE_M
        if gap < need:
            return False
    return True


def path_legs(start_rad: ArrayLike, target_rad: ArrayLike, corners: Sequence[int],
              step_rad: float) -> list[tuple[Array, Array, list[Array]]]:
    """Each leg of a path as (its start, its end, the firmware's samples on it: every ``step_rad`` of its
    leading hinge, the end included, the start excluded)."""
    a = _finite_vector(start_rad, 3, "start_rad")
    b = _finite_vector(target_rad, 3, "target_rad")
    points = [a] + [np.where([(m >> h) & 1 for h in range(3)], b, a) for m in corners]
    out: list[tuple[Array, Array, list[Array]]] = []
    for p, q in itertools.pairwise(points):
        n = math.ceil(float(np.abs(q - p).max()) / step_rad)
        out.append((p, q, [q if k == n else p + (q - p) * (k / n) for k in range(1, n + 1)]))
    return out


def path_clear(start_rad: ArrayLike, target_rad: ArrayLike, corners: Sequence[int], *,
               step_rad: float = 0.035, clearance_m: float = PATH_CLEARANCE_M,
               geom: RefGeometry = DEFAULT) -> bool:
    """Every sample of the path is clear; the pairs exempt from the clearance are chosen per leg, from
    the shapes the leg starts and ends at (where the robot stands still)."""
    for p, q, samples in path_legs(start_rad, target_rad, corners, step_rad):
        exempt = path_exempt_pairs(p, q, clearance_m, geom)
        if not all(sample_clear(x, exempt, clearance_m, geom) for x in samples):
            return False
    return True


def path_length(start_rad: ArrayLike, target_rad: ArrayLike, corners: Sequence[int]) -> tuple[float, bool]:
    """(sum over the legs of the largest hinge change, whether some leg does not move)."""
    a = _finite_vector(start_rad, 3, "start_rad")
    b = _finite_vector(target_rad, 3, "target_rad")
    points = [a] + [np.where([(m >> h) & 1 for h in range(3)], b, a) for m in corners]
    legs = [float(np.abs(q - p).max()) for p, q in itertools.pairwise(points)]
    return sum(legs), any(leg <= 0 for leg in legs)


def plan_path(start_rad: ArrayLike, target_rad: ArrayLike, *, step_rad: float = 0.035,
              clearance_m: float = PATH_CLEARANCE_M, hinge_order: Sequence[int] | None = None,
              straight_only: bool = False, geom: RefGeometry = DEFAULT) -> tuple[int, ...] | None:
    """The path the firmware takes from start to target, as the corners its legs end at; None when it
    refuses the shape change (the path check's ``kCollision``).

    By default the fast controller's choice: the shortest of :data:`PATH_CANDIDATES` whose every sample is
    clear (a candidate with a leg that does not move is skipped, except the direct line). ``straight_only``:
    the direct line or nothing (the paper's simultaneous mode, a morph on the move); ``hinge_order`` (0-based
    hinges, e.g. ``(0, 1, 2)``): the paper's hinge-by-hinge path in that order or nothing."""
    if hinge_order is not None:
        o = list(hinge_order)
        candidates: Sequence[tuple[int, ...]] = [(1 << o[0], (1 << o[0]) | (1 << o[1]), 7)]
    elif straight_only:
        candidates = [(7,)]
    else:
        candidates = PATH_CANDIDATES
    order = []
    for k, corners in enumerate(candidates):
        length, degenerate = path_length(start_rad, target_rad, corners)
        if degenerate and hinge_order is None and corners != (7,):
            continue
        order.append((length, k, corners))
    for _, _, corners in sorted(order):
        if path_clear(start_rad, target_rad, corners, step_rad=step_rad, clearance_m=clearance_m, geom=geom):
            return corners
    return None
