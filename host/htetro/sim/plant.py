"""The physical robot: four rigid blocks on a floor, three passive hinges, sixteen omni wheels.

State: block 1's pose in the world ``(x, y, psi)`` and the hinge angles ``theta`` (rad), six degrees
of freedom. An omni wheel grips the floor only along its drive direction (the rollers let it slide
across), so each of the 16 wheels gives one equation "the contact point moves along the drive
direction at the rim speed". Sixteen equations, six unknowns: the chain moves with the rates that
minimise the sum of squared slips, plus a hinge-friction term that makes turning a hinge cost as
much as a little slip (``hinge_friction``). A hinge at a mechanical stop cannot be driven through it:
its rate is held at zero and the rest re-solved.

Geometry follows docs/model.md: frame i+1 is frame i turned by ``s_i theta_i`` about the hinge at
``p_i = (a/2, s_i a/2)`` (frame i) = ``q_i = (-a/2, s_i a/2)`` (frame i+1). Wheel k of a block sits at
``(-L,0), (0,L), (L,0), (0,-L)`` driving ``+Y, +X, -Y, -X``.

The plant computes its geometry on its own (no firmware code), so it checks the firmware's kinematics
rather than repeating them.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import ConfigError, PlantConfig

WHEEL_POS_UNIT = np.array([[-1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, -1.0]])  # times L
WHEEL_DIR = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, -1.0], [-1.0, 0.0]])
try:  # np.linalg.solve's own gufunc, without its argument checks (the same LAPACK call, the same numbers)
    from numpy.linalg import _umath_linalg

    def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        out: np.ndarray = _umath_linalg.solve(a, b, signature="dd->d")
        return out
except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    _solve = np.linalg.solve
_RESOLVE_RAD = math.radians(0.1)  # hinge motion after which the plant rebuilds its least-squares fit
_BLOCK_OF_WHEEL = np.repeat(np.arange(4), 4)  # wheel row -> block index (block-major order)
# _HINGE_MASK[w, j]: hinge j (0..2) turns the block carrying wheel row w (blocks after the hinge).
_HINGE_MASK = (_BLOCK_OF_WHEEL[:, None] > np.arange(3)[None, :]).astype(float)


@dataclass(frozen=True)
class ChainPose:
    centres: np.ndarray   # (4, 2) block centres, world, m
    headings: np.ndarray  # (4,) block headings, world, rad
    hinges: np.ndarray    # (3, 2) hinge points, world, m


def _rot(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _chain_lists(cfg: PlantConfig, x: float, y: float, psi: float,
                 theta: tuple[float, float, float] | np.ndarray | list[float],
                 ) -> tuple[list[tuple[float, float]], list[float], list[tuple[float, float]]]:
    """Centres, headings and hinge points as plain floats (the plant's hot path: no small arrays)."""
    half = cfg.block_size_m / 2.0
    centres = [(x, y)]
    headings = [psi]
    hinges = []
    cx, cy, h = x, y, psi
    for i in range(3):
        s = cfg.hinge_sides[i]
        c, sn = math.cos(h), math.sin(h)
        hx = cx + c * half - sn * s * half
        hy = cy + sn * half + c * s * half
        hinges.append((hx, hy))
        h = h + s * float(theta[i])
        c, sn = math.cos(h), math.sin(h)
        # centre = hinge - R(h) q with q = (-a/2, s a/2)
        cx = hx - (c * -half - sn * s * half)
        cy = hy - (sn * -half + c * s * half)
        centres.append((cx, cy))
        headings.append(h)
    return centres, headings, hinges


def chain_pose(cfg: PlantConfig, pose: tuple[float, float, float] | np.ndarray,
               theta_rad: tuple[float, float, float] | np.ndarray) -> ChainPose:
    """Block centres, headings and hinge points in the world for block 1 at ``pose``."""
    centres, headings, hinges = _chain_lists(cfg, float(pose[0]), float(pose[1]), float(pose[2]), theta_rad)
    return ChainPose(np.array(centres), np.array(headings), np.array(hinges))


def wheel_geometry(cfg: PlantConfig, cp: ChainPose) -> tuple[np.ndarray, np.ndarray]:
    """World positions (16, 2) and drive directions (16, 2) of the wheels, block-major."""
    c = np.cos(cp.headings)[_BLOCK_OF_WHEEL]
    s = np.sin(cp.headings)[_BLOCK_OF_WHEEL]
    local_p = np.tile(WHEEL_POS_UNIT * cfg.wheel_dist_m, (4, 1))
    local_d = np.tile(WHEEL_DIR, (4, 1))
    pos = cp.centres[_BLOCK_OF_WHEEL] + np.stack(
        (c * local_p[:, 0] - s * local_p[:, 1], s * local_p[:, 0] + c * local_p[:, 1]), axis=1)
    drive = np.stack((c * local_d[:, 0] - s * local_d[:, 1], s * local_d[:, 0] + c * local_d[:, 1]), axis=1)
    return pos, drive


_WHEELS = ((-1.0, 0.0, 0.0, 1.0), (0.0, 1.0, 1.0, 0.0), (1.0, 0.0, 0.0, -1.0), (0.0, -1.0, -1.0, 0.0))


def _constraint_rows(cfg: PlantConfig, centres: list[tuple[float, float]], headings: list[float],
                     hinges: list[tuple[float, float]]) -> list[list[float]]:
    L = cfg.wheel_dist_m
    sides = cfg.hinge_sides
    x1, y1 = centres[0]
    rows = []
    for i in range(4):
        cx, cy = centres[i]
        c, s = math.cos(headings[i]), math.sin(headings[i])
        for px, py, dx, dy in _WHEELS:
            wx = cx + L * (c * px - s * py)
            wy = cy + L * (s * px + c * py)
            ex = c * dx - s * dy
            ey = s * dx + c * dy
            row = [ex, ey, (wx - x1) * ey - (wy - y1) * ex, 0.0, 0.0, 0.0]
            for j in range(i):
                hx, hy = hinges[j]
                row[3 + j] = sides[j] * ((wx - hx) * ey - (wy - hy) * ex)
            rows.append(row)
    return rows


def _constraint_flat(cfg: PlantConfig, centres: list[tuple[float, float]], headings: list[float],
                     hinges: list[tuple[float, float]]) -> list[float]:
    """_constraint_rows() row after row in one flat list, the four wheels of a block written out
    (the same arithmetic, so the same numbers): the plant's hot path when the hinges move."""
    L = cfg.wheel_dist_m
    sides = cfg.hinge_sides
    x1, y1 = centres[0]
    out: list[float] = []
    for i in range(4):
        cx, cy = centres[i]
        c, s = math.cos(headings[i]), math.sin(headings[i])
        lc, ls = L * c, L * s
        # (position, drive) of the wheels at (-L,0), (0,L), (L,0), (0,-L) driving +Y, +X, -Y, -X.
        for wx, wy, ex, ey in ((cx - lc, cy - ls, -s, c), (cx - ls, cy + lc, c, s),
                               (cx + lc, cy + ls, s, -c), (cx + ls, cy - lc, -c, -s)):
            out += (ex, ey, (wx - x1) * ey - (wy - y1) * ex)
            for j in range(3):
                if j < i:
                    hx, hy = hinges[j]
                    out.append(sides[j] * ((wx - hx) * ey - (wy - hy) * ex))
                else:
                    out.append(0.0)
    return out


def fit_matrix_python(cfg: PlantConfig, th: list[float] | tuple[float, float, float]) -> np.ndarray:
    """The fit matrix A (16, 6) in block 1's frame for hinge angles ``th``: the readable reference of the
    native library's hts_plant_fit_matrix (the same arithmetic, so the same doubles)."""
    return np.fromiter(_constraint_flat(cfg, *_chain_lists(cfg, 0.0, 0.0, 0.0, th)), float, 96).reshape(16, 6)


def chain_centres(cfg: PlantConfig, poses: np.ndarray, thetas_rad: np.ndarray, native: bool = True,
                  ) -> np.ndarray:
    """Block centres (n, 4, 2) of n chain states (poses (n, 3), hinge angles (n, 3)): chain_pose()'s
    centres, by the native library's hts_plant_centres when it is there (the same doubles)."""
    poses = np.ascontiguousarray(poses, dtype=float).reshape(-1, 3)
    thetas_rad = np.ascontiguousarray(thetas_rad, dtype=float).reshape(-1, 3)
    n = len(poses)
    fn = _native_fn("hts_plant_centres") if native else None
    if fn is None or n == 0:
        return np.array([chain_pose(cfg, p, t).centres for p, t in zip(poses, thetas_rad, strict=True)]
                        ).reshape(-1, 4, 2)
    out = np.empty((n, 4, 2))
    fn(cfg.block_size_m, (ctypes.c_int32 * 3)(*cfg.hinge_sides), poses.ctypes.data, thetas_rad.ctypes.data, n,
       out.ctypes.data)
    return out


_NATIVE_SIGS: dict[str, list[Any]] = {
    "hts_plant_fit_matrix": [ctypes.c_double, ctypes.c_double, ctypes.POINTER(ctypes.c_int32),
                             ctypes.POINTER(ctypes.c_double), ctypes.c_void_p],
    "hts_plant_centres": [ctypes.c_double, ctypes.POINTER(ctypes.c_int32), ctypes.c_void_p, ctypes.c_void_p,
                          ctypes.c_size_t, ctypes.c_void_p],
}


def _native_fn(name: str) -> Any:
    """A plant helper of the native library, or None without it (the Python code is the reference)."""
    try:
        from .native_fut import NativeLibraryError, load_library

        lib = load_library()
    except (ImportError, OSError, NativeLibraryError):
        return None
    fn = getattr(lib, name, None)
    if fn is not None and fn.argtypes is None:
        fn.restype = None
        fn.argtypes = _NATIVE_SIGS[name]
    return fn


def _native_fit_matrix(cfg: PlantConfig) -> Callable[[np.ndarray, list[float]], None] | None:
    """hts_plant_fit_matrix bound to this plant's geometry, or None without the native library."""
    fn = _native_fn("hts_plant_fit_matrix")
    if fn is None:
        return None
    dbl = ctypes.c_double
    block, dist = cfg.block_size_m, cfg.wheel_dist_m
    sides = (ctypes.c_int32 * 3)(*cfg.hinge_sides)
    theta = (dbl * 3)()

    def fit(out: np.ndarray, th: list[float]) -> None:
        theta[0], theta[1], theta[2] = th
        fn(block, dist, sides, theta, out.ctypes.data)

    return fit


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def constraint_matrix(cfg: PlantConfig, cp: ChainPose) -> np.ndarray:
    """A (16, 6): rim speed of each wheel (m/s) = A @ (x_dot, y_dot, psi_dot, theta_dot[3])."""
    centres = [(float(a), float(b)) for a, b in cp.centres]
    hinges = [(float(a), float(b)) for a, b in cp.hinges]
    return np.array(_constraint_rows(cfg, centres, [float(h) for h in cp.headings], hinges))


def rigid_wheel_speeds(cfg: PlantConfig, theta_rad: np.ndarray | tuple[float, float, float],
                       v: float, phi: float, omega: float) -> np.ndarray:
    """Wheel speeds (rad/s, (4, 4)) that move the chain as one rigid body with block-1 twist (v, phi, omega)
    in frame 1, hinges fixed: the LKM, from the plant's own geometry."""
    cp = chain_pose(cfg, (0.0, 0.0, 0.0), theta_rad)
    a = constraint_matrix(cfg, cp)
    qdot = np.array([v * math.cos(phi), v * math.sin(phi), omega, 0.0, 0.0, 0.0])
    return (a @ qdot / cfg.wheel_radius_m).reshape(4, 4)


def hinge_wheel_speeds(cfg: PlantConfig, theta_rad: np.ndarray | tuple[float, float, float],
                       hinge: int, rate_rad_s: float) -> np.ndarray:
    """Wheel speeds (rad/s, (4, 4)) that turn only hinge ``hinge`` (0..2), block 1 still: the RKM."""
    cp = chain_pose(cfg, (0.0, 0.0, 0.0), theta_rad)
    a = constraint_matrix(cfg, cp)
    qdot = np.zeros(6)
    qdot[3 + hinge] = rate_rad_s
    return (a @ qdot / cfg.wheel_radius_m).reshape(4, 4)


class Plant:
    """The floor and the chain; ``step`` moves it for one plant period under given wheel speeds."""

    def __init__(self, cfg: PlantConfig, rng: np.random.Generator, native: bool = True) -> None:
        """``native``: the fit matrix by the native library when it is there (the same doubles)."""
        self.cfg = cfg
        self.rng = rng
        self.pose = np.array(cfg.start_pose, dtype=float)
        self.theta = np.radians(np.array(cfg.start_theta_deg, dtype=float))
        # Per-wheel floor gain, fixed for the run (block-major, 16).
        self.gain = 1.0 + rng.normal(0.0, cfg.motor_gain_error_std, 16)
        self._theta_min = math.radians(cfg.theta_min_deg)
        self._theta_max = math.radians(cfg.theta_max_deg)
        self._theta_lo = math.radians(cfg.theta_min_deg + cfg.hinge_limit_margin_deg)
        self._theta_hi = math.radians(cfg.theta_max_deg - cfg.hinge_limit_margin_deg)
        self._friction = np.diag([0.0, 0.0, 0.0, cfg.hinge_friction, cfg.hinge_friction, cfg.hinge_friction])
        # Wheels no motor drives (wheel_map code 0) roll freely: their rows leave the fit.
        self._driven = np.array([c != 0 for row in cfg.wheel_map for c in row])
        self._n_driven = int(self._driven.sum())
        self._native_fit = _native_fit_matrix(cfg) if native else None
        self._check_driven()
        self._gain_of: np.ndarray | None = None
        self._gain_r = self.gain
        self._slip_fit: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (A, body rates, rim)
        self._solver: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._solver_theta = (0.0, 0.0, 0.0)

    @property
    def last_slip_m_s(self) -> float:
        """RMS slip of the wheels (m/s) in the last step's fit, for reports (0 before any motion)."""
        if self._slip_fit is None:
            return 0.0
        a, qdot, rim = self._slip_fit
        resid = a @ qdot - rim
        return float(math.sqrt(float(resid @ resid) / self._n_driven))

    def _check_driven(self) -> None:
        if self._n_driven == 16:
            return
        a = self._fit_matrix(self.theta.tolist())
        if np.linalg.matrix_rank(a[:, :3]) < 3:
            rows = self.cfg.wheel_map
            raise ConfigError(f"wheel_map {[list(r) for r in rows]}: the driven wheels cannot fix block 1's "
                              f"motion (x, y and heading); drive at least three wheels that do")

    def _fit_matrix(self, th: list[float]) -> np.ndarray:
        """A (16, 6) in block 1's frame for hinge angles ``th``, with zero rows for undriven wheels."""
        if self._native_fit is not None:
            a = np.empty((16, 6))
            self._native_fit(a, th)
        else:
            a = fit_matrix_python(self.cfg, th)
        if self._n_driven < 16:
            a[~self._driven] = 0.0
        return a

    def chain(self) -> ChainPose:
        return chain_pose(self.cfg, self.pose, self.theta)

    def set_state(self, pose: tuple[float, float, float], theta_rad: tuple[float, float, float]) -> None:
        self.pose = np.array(pose, dtype=float)
        self.theta = np.array(theta_rad, dtype=float)
        self._solver = None

    def _body_solver(self, th: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, A^T A + F, K) in block 1's frame for hinge angles ``th``, K = (A^T A + F)^-1 A^T.

        In block 1's frame the fit depends on the hinge angles only, so K is reused until a hinge has
        moved more than ``_RESOLVE_RAD``: a 0.1 deg stale K changes the rates by well under 0.1 %."""
        cached = self._solver
        if cached is not None:
            s0, s1, s2 = self._solver_theta
            r = _RESOLVE_RAD
            if abs(th[0] - s0) < r and abs(th[1] - s1) < r and abs(th[2] - s2) < r:
                return cached
        a = self._fit_matrix(th)
        ata = a.T @ a + self._friction
        k = _solve(ata, a.T)
        self._solver = (a, ata, k)
        self._solver_theta = (th[0], th[1], th[2])
        return self._solver

    def rates(self, rim_m_s: np.ndarray) -> np.ndarray:
        """(x_dot, y_dot, psi_dot, theta_dot[3]) that best fit the wheels' rim speeds (16, m/s)."""
        return np.array(self._rates(rim_m_s, self.theta.tolist()))

    def _rates(self, rim_m_s: np.ndarray, th: list[float]) -> list[float]:
        """rates() as plain floats, for hinge angles ``th`` (the plant's own, as a list)."""
        a, ata, k = self._body_solver(th)
        qdot = k @ rim_m_s
        # A hinge at a stop pushed further: hold it and solve again (at most three times).
        lo, hi = self._theta_lo, self._theta_hi
        at_stop = any(t <= lo or t >= hi for t in th)
        free = np.ones(6, dtype=bool) if at_stop else None
        for _ in range(3 if at_stop else 0):
            assert free is not None
            blocked = False
            for j in range(3):
                t = th[j]
                if free[3 + j] and ((t <= lo and qdot[3 + j] < 0.0) or (t >= hi and qdot[3 + j] > 0.0)):
                    free[3 + j] = False
                    blocked = True
            if not blocked:
                break
            idx = np.flatnonzero(free)
            atb = a.T @ rim_m_s
            qdot = np.zeros(6)
            qdot[idx] = np.linalg.solve(ata[np.ix_(idx, idx)], atb[idx])
        self._slip_fit = (a, qdot, rim_m_s)  # the slip is worked out only when someone asks
        # Block 1's velocity from its own frame into the world.
        q = qdot.tolist()
        psi = float(self.pose[2])
        c, s = math.cos(psi), math.sin(psi)
        vx, vy = q[0], q[1]
        q[0] = c * vx - s * vy
        q[1] = s * vx + c * vy
        return q

    def step(self, wheel_rad_s: np.ndarray, dt: float) -> None:
        """Move the plant by ``dt`` with the motors turning at ``wheel_rad_s`` (16, block-major)."""
        cfg = self.cfg
        if self._gain_of is not self.gain:  # gain * radius once per gain array, not once per step
            self._gain_of = self.gain
            self._gain_r = self.gain * cfg.wheel_radius_m
        rim = wheel_rad_s * self._gain_r
        if cfg.wheel_slip_std > 0.0:
            grip = self.rng.normal(0.0, cfg.wheel_slip_std, 16)
            np.abs(grip, out=grip)
            np.subtract(1.0, grip, out=grip)
            rim *= grip
        if self._n_driven < 16:
            rim[~self._driven] = 0.0  # no motor: a speed given for that wheel means nothing
        if not rim.any():
            return
        th = self.theta.tolist()
        q = self._rates(rim, th)
        pose = self.pose
        x, y, psi = pose.tolist()
        pose[0] = x + q[0] * dt
        pose[1] = y + q[1] * dt
        pose[2] = psi + q[2] * dt
        lo, hi = self._theta_min, self._theta_max
        new = [t + r * dt for t, r in zip(th, q[3:], strict=True)]
        self.theta = np.array([lo if t < lo else hi if t > hi else t for t in new])


def rigid_motion(pose0: np.ndarray | tuple[float, float, float], v: float, phi: float, omega: float,
                 t: float) -> np.ndarray:
    """Block 1's pose after ``t`` s of the body twist (v cos phi, v sin phi, omega), frame 1, exactly."""
    x0, y0, h0 = pose0
    vx, vy = v * math.cos(phi), v * math.sin(phi)
    if abs(omega) < 1e-12:
        dx, dy = vx * t, vy * t
    else:
        s, c = math.sin(omega * t), math.cos(omega * t)
        dx = (vx * s - vy * (1.0 - c)) / omega
        dy = (vx * (1.0 - c) + vy * s) / omega
    ch, sh = math.cos(h0), math.sin(h0)
    return np.array([x0 + ch * dx - sh * dy, y0 + sh * dx + ch * dy, h0 + omega * t])
