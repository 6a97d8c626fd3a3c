"""The physical robot: four rigid blocks on a floor, three passive hinges, sixteen omni wheels.

State: block 1's pose in the world ``(x, y, psi)`` and the hinge angles ``theta`` (rad), six degrees
of freedom. An omni wheel grips the floor only along its drive direction (the rollers let it slide
across), so each of the 16 wheels gives one equation "the contact point moves along the drive
direction at the rim speed". Sixteen equations, six unknowns: the chain moves with the rates that
minimise the sum of squared slips, plus a hinge-friction term that makes turning a hinge cost as
much as a little slip (``hinge_friction``). A hinge at a mechanical stop cannot be driven through it:
its rate is held at zero and the rest re-solved.

Geometry follows model.md: frame i+1 is frame i turned by ``s_i theta_i`` about the hinge at
``p_i = (a/2, s_i a/2)`` (frame i) = ``q_i = (-a/2, s_i a/2)`` (frame i+1). Wheel k of a block sits at
``(-L,0), (0,L), (L,0), (0,-L)`` driving ``+Y, +X, -Y, -X``.

The plant computes its geometry on its own (no firmware code), so it checks the firmware's kinematics
rather than repeating them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import PlantConfig

WHEEL_POS_UNIT = np.array([[-1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, -1.0]])  # times L
WHEEL_DIR = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, -1.0], [-1.0, 0.0]])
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


def chain_pose(cfg: PlantConfig, pose: tuple[float, float, float] | np.ndarray,
               theta_rad: tuple[float, float, float] | np.ndarray) -> ChainPose:
    """Block centres, headings and hinge points in the world for block 1 at ``pose``."""
    half = cfg.block_size_m / 2.0
    centres = np.empty((4, 2))
    headings = np.empty(4)
    hinges = np.empty((3, 2))
    centres[0] = (pose[0], pose[1])
    headings[0] = pose[2]
    for i in range(3):
        s = cfg.hinge_sides[i]
        h = centres[i] + _rot(headings[i]) @ np.array([half, s * half])
        hinges[i] = h
        headings[i + 1] = headings[i] + s * theta_rad[i]
        centres[i + 1] = h - _rot(headings[i + 1]) @ np.array([-half, s * half])
    return ChainPose(centres, headings, hinges)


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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def constraint_matrix(cfg: PlantConfig, cp: ChainPose) -> np.ndarray:
    """A (16, 6): rim speed of each wheel (m/s) = A @ (x_dot, y_dot, psi_dot, theta_dot[3])."""
    pos, drive = wheel_geometry(cfg, cp)
    a = np.empty((16, 6))
    a[:, 0] = drive[:, 0]
    a[:, 1] = drive[:, 1]
    a[:, 2] = _cross(pos - cp.centres[0], drive)
    sides = np.asarray(cfg.hinge_sides, dtype=float)
    for j in range(3):
        a[:, 3 + j] = sides[j] * _cross(pos - cp.hinges[j], drive) * _HINGE_MASK[:, j]
    return a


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

    def __init__(self, cfg: PlantConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.pose = np.array(cfg.start_pose, dtype=float)
        self.theta = np.radians(np.array(cfg.start_theta_deg, dtype=float))
        # Per-wheel floor gain, fixed for the run (block-major, 16).
        self.gain = 1.0 + rng.normal(0.0, cfg.motor_gain_error_std, 16)
        self._theta_lo = math.radians(cfg.theta_min_deg + cfg.hinge_limit_margin_deg)
        self._theta_hi = math.radians(cfg.theta_max_deg - cfg.hinge_limit_margin_deg)
        self._friction = np.diag([0.0, 0.0, 0.0, cfg.hinge_friction, cfg.hinge_friction, cfg.hinge_friction])
        self.last_slip_m_s = 0.0  # rms residual of the last step, for reports

    def chain(self) -> ChainPose:
        return chain_pose(self.cfg, self.pose, self.theta)

    def set_state(self, pose: tuple[float, float, float], theta_rad: tuple[float, float, float]) -> None:
        self.pose = np.array(pose, dtype=float)
        self.theta = np.array(theta_rad, dtype=float)

    def rates(self, rim_m_s: np.ndarray) -> np.ndarray:
        """(x_dot, y_dot, psi_dot, theta_dot[3]) that best fit the wheels' rim speeds (16, m/s)."""
        a = constraint_matrix(self.cfg, self.chain())
        ata = a.T @ a + self._friction
        atb = a.T @ rim_m_s
        free = np.ones(6, dtype=bool)
        qdot = np.linalg.solve(ata, atb)
        # A hinge at a stop pushed further: hold it and solve again (at most three times).
        for _ in range(3):
            blocked = False
            for j in range(3):
                t = self.theta[j]
                if free[3 + j] and ((t <= self._theta_lo and qdot[3 + j] < 0.0)
                                    or (t >= self._theta_hi and qdot[3 + j] > 0.0)):
                    free[3 + j] = False
                    blocked = True
            if not blocked:
                break
            idx = np.flatnonzero(free)
            qdot = np.zeros(6)
            qdot[idx] = np.linalg.solve(ata[np.ix_(idx, idx)], atb[idx])
        resid = a @ qdot - rim_m_s
        self.last_slip_m_s = float(math.sqrt(float(resid @ resid) / 16.0))
        return qdot

    def step(self, wheel_rad_s: np.ndarray, dt: float) -> None:
        """Move the plant by ``dt`` with the motors turning at ``wheel_rad_s`` (16, block-major)."""
        cfg = self.cfg
        rim = wheel_rad_s * (self.gain * cfg.wheel_radius_m)
        if cfg.wheel_slip_std > 0.0:
            rim = rim * (1.0 - np.abs(self.rng.normal(0.0, cfg.wheel_slip_std, 16)))
        if not rim.any():
            return
        qdot = self.rates(rim)
        self.pose += qdot[:3] * dt
        self.theta = np.clip(self.theta + qdot[3:] * dt, math.radians(cfg.theta_min_deg),
                             math.radians(cfg.theta_max_deg))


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
