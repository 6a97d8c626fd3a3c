"""The robot's footprint on a map grid, from the firmware's own kinematics (:mod:`htetro.native`).

A shape is three hinge angles; :func:`htetro.native.block_poses` places the four blocks in block 1's
frame. On the grid, block 1 sits at a cell centre and the kernels below are indexed by the cell offset
from it, ``kernel[R + dy, R + dx]``:

- the **cover** kernel: offsets whose cell centre lies inside a block's square (what a pose covers);
- the **body** kernel: offsets whose cell (a square of the map resolution) comes closer than ``margin``
  to a block's square (what must be free for the pose to be clear): exact for blocks square to the grid
  (every lattice pose: the lattice's headings are the map's axes and its hinge angles 0, 90, 180), with
  the cell's half diagonal otherwise (the sweeps of turns and shape changes).

Swept kernels are unions of body kernels over a motion (a reconfiguration along the straight line in
angle space, or a rotation about block 1), sampled finely enough that no point of the robot is further
than ``chord`` from a sample; the chord is added to the margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from .. import native

BoolGrid = NDArray[np.bool_]

#: Largest distance any point of the robot moves between two samples of a swept motion (m).
SWEEP_CHORD_M = 0.02


@dataclass(frozen=True)
class RobotGeometry:
    """What the footprint depends on: the block size and the hinge sides (the firmware's parameters)."""

    block_size_m: float = native.DEFAULT_BLOCK_SIZE_M
    hinge_sides: tuple[int, int, int] = native.DEFAULT_HINGE_SIDES
    path_margin_m: float = native.DEFAULT_PATH_MARGIN_M

    def blocks(self, theta_deg: tuple[float, float, float], heading_rad: float = 0.0) -> NDArray[np.float64]:
        """(4, 3) block centres and headings relative to block 1, turned by ``heading_rad``."""
        bp = native.block_poses(np.radians(theta_deg), block_size_m=self.block_size_m,
                                hinge_sides=self.hinge_sides).astype(np.float64)
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        out = np.empty_like(bp)
        out[:, 0] = c * bp[:, 0] - s * bp[:, 1]
        out[:, 1] = s * bp[:, 0] + c * bp[:, 1]
        out[:, 2] = bp[:, 2] + heading_rad
        return out

    def self_collides(self, theta_deg: tuple[float, float, float]) -> bool:
        return native.collides(np.radians(theta_deg), block_size_m=self.block_size_m,
                               hinge_sides=self.hinge_sides)

    def straight_change_clear(self, a_deg: tuple[float, float, float],
                              b_deg: tuple[float, float, float]) -> bool:
        """The firmware's path check accepts the straight line in angle space from a to b (no overlap and
        ``path_margin_m`` kept, docs/state_machine.md "Path check"): the only change the planner sweeps."""
        return native.plan_path(np.radians(a_deg), np.radians(b_deg), mode="straight",
                                margin_m=self.path_margin_m, block_size_m=self.block_size_m,
                                hinge_sides=self.hinge_sides) == (7,)

    def reach_m(self) -> float:
        """An upper bound of any block corner's distance from block 1's centre, in any shape."""
        return self.block_size_m * (3.0 + math.sqrt(0.5))

    def corners(self, blocks: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 4, 2) corners of each block square (for drawing outlines)."""
        h = self.block_size_m / 2.0
        unit = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        c, s = np.cos(blocks[:, 2]), np.sin(blocks[:, 2])
        x = blocks[:, None, 0] + c[:, None] * unit[None, :, 0] - s[:, None] * unit[None, :, 1]
        y = blocks[:, None, 1] + s[:, None] * unit[None, :, 0] + c[:, None] * unit[None, :, 1]
        return np.stack((x, y), axis=-1)


def square_distance(px: NDArray[np.float64], py: NDArray[np.float64], blocks: NDArray[np.float64],
                    half_m: float) -> NDArray[np.float64]:
    """Distance of every point to the nearest block square (0 inside); points (...), blocks (n, 3)."""
    dx = px[..., None] - blocks[:, 0]
    dy = py[..., None] - blocks[:, 1]
    c, s = np.cos(blocks[:, 2]), np.sin(blocks[:, 2])
    lx = np.abs(c * dx + s * dy) - half_m
    ly = np.abs(-s * dx + c * dy) - half_m
    d = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
    return np.asarray(d.min(axis=-1))


def inside_any(px: NDArray[np.float64], py: NDArray[np.float64], blocks: NDArray[np.float64],
               half_m: float) -> NDArray[np.bool_]:
    """True where a point lies inside (or on the edge of) some block square."""
    dx = px[..., None] - blocks[:, 0]
    dy = py[..., None] - blocks[:, 1]
    c, s = np.cos(blocks[:, 2]), np.sin(blocks[:, 2])
    lx = np.abs(c * dx + s * dy)
    ly = np.abs(-s * dx + c * dy)
    return np.asarray(((lx <= half_m + 1e-9) & (ly <= half_m + 1e-9)).any(axis=-1))


class KernelMaker:
    """Kernels for one grid resolution, body margin and geometry (cached per shape and motion)."""

    def __init__(self, geometry: RobotGeometry, resolution_m: float, margin_m: float) -> None:
        self.geometry = geometry
        self.res = resolution_m
        self.margin = margin_m
        # The body kernel must reach the furthest corner plus the margin plus a cell's half diagonal.
        self.radius = math.ceil((geometry.reach_m() + margin_m + SWEEP_CHORD_M) / resolution_m + 1)
        r = self.radius
        ax = np.arange(-r, r + 1, dtype=np.float64) * resolution_m
        self._px, self._py = np.meshgrid(ax, ax)
        self._half = geometry.block_size_m / 2.0
        self._cell_half_diag = resolution_m / math.sqrt(2.0)
        self._cover0 = lru_cache(maxsize=None)(self._cover)
        self._body0 = lru_cache(maxsize=None)(self._body)
        self._reconfig0 = lru_cache(maxsize=None)(self._reconfig_sweep)
        self._rotation0 = lru_cache(maxsize=None)(self._rotation_sweep)

    # Kernels are made for heading 0 and turned by quarter turns: np.rot90(k, -1) turns the (row = y,
    # column = x) array by +90 degrees about the centre cell, exactly.
    def cover(self, theta_deg: tuple[float, float, float], quarter: int) -> BoolGrid:
        return np.rot90(self._cover0(theta_deg, 0), -(quarter % 4))

    def body(self, theta_deg: tuple[float, float, float], quarter: int) -> BoolGrid:
        return np.rot90(self._body0(theta_deg, 0), -(quarter % 4))

    def reconfig_sweep(self, a_deg: tuple[float, float, float], b_deg: tuple[float, float, float],
                       quarter: int) -> BoolGrid | None:
        key = (a_deg, b_deg) if a_deg <= b_deg else (b_deg, a_deg)
        k = self._reconfig0(*key, 0)
        return None if k is None else np.rot90(k, -(quarter % 4))

    def rotation_sweep(self, theta_deg: tuple[float, float, float], quarter: int) -> BoolGrid:
        """From heading ``quarter`` to ``quarter + 1`` (the same cells as the way back)."""
        return np.rot90(self._rotation0(theta_deg, 0.0, math.pi / 2.0), -(quarter % 4))

    def start_sweep(self, a_deg: tuple[float, float, float], b_deg: tuple[float, float, float],
                    heading_rad: float) -> BoolGrid | None:
        """A reconfiguration at any heading (the start pose): not cached, not turned."""
        return self._reconfig_sweep(a_deg, b_deg, 0, heading_rad)

    def start_rotation(self, theta_deg: tuple[float, float, float], from_rad: float,
                       to_rad: float) -> BoolGrid:
        return self._rotation_sweep(theta_deg, from_rad, to_rad)

    def body_shifted(self, theta_deg: tuple[float, float, float], quarter: int, dx_m: float,
                     dy_m: float) -> BoolGrid:
        """The body kernel with block 1 moved (dx, dy) off its cell centre (exact: square to the grid)."""
        blocks = self.geometry.blocks(theta_deg, quarter * math.pi / 2.0)
        blocks[:, 0] += dx_m
        blocks[:, 1] += dy_m
        return self._mask(blocks)

    def body_at(self, theta_deg: tuple[float, float, float], heading_rad: float) -> BoolGrid:
        return self._mask(self.geometry.blocks(theta_deg, heading_rad))

    def _cover(self, theta_deg: tuple[float, float, float], quarter: int) -> BoolGrid:
        blocks = self.geometry.blocks(theta_deg, quarter * math.pi / 2.0)
        return inside_any(self._px, self._py, blocks, self._half)

    def _mask(self, blocks: NDArray[np.float64], extra_m: float = 0.0) -> BoolGrid:
        """Offsets whose cell comes within margin (+ extra) of a block. For blocks square to the grid the
        cell's extent is exact (the block grown by half a cell); otherwise its half diagonal."""
        # Blocks that stay put during a sweep (before the moving hinge) need one look, not one a sample.
        blocks = np.unique(np.round(blocks, 6), axis=0)
        quarter = blocks[:, 2] / (math.pi / 2.0)
        square = bool(np.all(np.abs(quarter - np.round(quarter)) < 1e-6))
        half = self._half + (self.res / 2.0 if square else 0.0)
        limit = self.margin + extra_m + (0.0 if square else self._cell_half_diag)
        r = self.radius
        # Each block only looks at a window of the kernel around it.
        win = math.ceil((half * math.sqrt(2.0) + limit) / self.res) + 1
        offs = np.arange(-win, win + 1)
        ci = np.rint(blocks[:, 0] / self.res).astype(np.int64)
        cj = np.rint(blocks[:, 1] / self.res).astype(np.int64)
        ii = ci[:, None, None] + offs[None, None, :]
        jj = cj[:, None, None] + offs[None, :, None]
        ii, jj = np.broadcast_arrays(ii, jj)
        px = ii * self.res
        py = jj * self.res
        dx = px - blocks[:, 0, None, None]
        dy = py - blocks[:, 1, None, None]
        c = np.cos(blocks[:, 2])[:, None, None]
        s = np.sin(blocks[:, 2])[:, None, None]
        lx = np.abs(c * dx + s * dy) - half
        ly = np.abs(-s * dx + c * dy) - half
        dist = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
        # Square to the grid the distance is exact and a cell exactly ``margin`` away is clear (with no
        # margin, a cell that only touches the block); otherwise the half diagonal makes it an upper bound.
        overlapping = (lx < -1e-9) & (ly < -1e-9)
        hit = (dist < limit - 1e-9) | overlapping if square else dist <= limit + 1e-9
        hit &= (np.abs(ii) <= r) & (np.abs(jj) <= r)
        out = np.zeros((2 * r + 1, 2 * r + 1), dtype=bool)
        out[jj[hit] + r, ii[hit] + r] = True
        return out

    def _body(self, theta_deg: tuple[float, float, float], quarter: int) -> BoolGrid:
        return self._mask(self.geometry.blocks(theta_deg, quarter * math.pi / 2.0))

    def _reconfig_sweep(self, a_deg: tuple[float, float, float], b_deg: tuple[float, float, float],
                        quarter: int, heading_rad: float | None = None) -> BoolGrid | None:
        """Body kernel swept along the straight line in angle space from a to b; None if the firmware's
        path check would not take that line (a self-collision or a pair within the path margin) or a finer
        sample of it self-collides."""
        if not self.geometry.straight_change_clear(a_deg, b_deg):
            return None
        reach = self.geometry.reach_m()
        span = max(abs(math.radians(x - y)) for x, y in zip(a_deg, b_deg, strict=True))
        n = max(1, math.ceil(span * reach / SWEEP_CHORD_M))
        heading = quarter * math.pi / 2.0 if heading_rad is None else heading_rad
        blocks = []
        for k in range(n + 1):
            f = k / n
            th = tuple(x + (y - x) * f for x, y in zip(a_deg, b_deg, strict=True))
            if self.geometry.self_collides(th):  # type: ignore[arg-type]
                return None
            blocks.append(self.geometry.blocks(th, heading))  # type: ignore[arg-type]
        return self._mask(np.concatenate(blocks), SWEEP_CHORD_M / 2.0)

    def _rotation_sweep(self, theta_deg: tuple[float, float, float], from_rad: float,
                        to_rad: float) -> BoolGrid:
        """Body kernel swept while the shape turns about block 1 from one heading to another."""
        reach = self.geometry.reach_m()
        n = max(1, math.ceil(abs(to_rad - from_rad) * reach / SWEEP_CHORD_M))
        step = (to_rad - from_rad) / n
        blocks = [self.geometry.blocks(theta_deg, from_rad + step * k) for k in range(n + 1)]
        return self._mask(np.concatenate(blocks), SWEEP_CHORD_M / 2.0)
