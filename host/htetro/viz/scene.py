"""The robot on the floor, from one telemetry frame: where each block is, its outline, the path so far.

Every block pose comes from the firmware's own kinematic core (:mod:`htetro.native`), with the
geometry the robot itself reports in its parameter table, so what a view draws is what the
controller computes. Block 1's pose on the floor is the firmware's wheel odometry.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import native

HINGE_NAMES = ("hinge1", "hinge2", "hinge3")
BLOCK_NAMES = ("block1", "block2", "block3", "block4")
ODOM_FRAME = "odom"
PATH_MIN_STEP_M = 0.005   # a new path point once block 1 has moved this far (odometry noise is below)
PATH_MAX_POINTS = 5000    # about 25 m of path at the minimum step


@dataclass(frozen=True)
class Geometry:
    """The shape parameters the block poses depend on (the robot's own values)."""

    block_size_m: float = native.DEFAULT_BLOCK_SIZE_M
    hinge_sides: tuple[int, int, int] = native.DEFAULT_HINGE_SIDES

    @classmethod
    def from_robot(cls, robot: Any) -> Geometry:
        """Read ``block_size_m`` and ``hinge1..3_side`` from the robot's parameter table."""
        params = robot.params
        sides = tuple(int(params[f"hinge{k}_side"]) for k in (1, 2, 3))
        return cls(block_size_m=float(params["block_size_m"]), hinge_sides=sides)  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, Any]:
        return {"block_size_m": self.block_size_m, "hinge_sides": list(self.hinge_sides)}


@dataclass(frozen=True)
class Placement:
    """The four blocks placed on the floor for one frame."""

    block1_pose: tuple[float, float, float]      # odometry frame: x m, y m, heading rad
    relative: np.ndarray                         # (4, 3) block poses in block 1's frame (the core's)
    world: np.ndarray                            # (4, 3) block poses in the odometry frame
    hinges: np.ndarray                           # (3, 2) hinge points in block 1's frame (the core's)
    hinges_world: np.ndarray                     # (3, 2) hinge points in the odometry frame
    drawn_theta_rad: tuple[float, float, float]  # the angles drawn (clipped into the core's range)
    pose_valid: bool                             # False: odometry invalid this frame, last pose kept

    def outlines(self, block_size_m: float) -> np.ndarray:
        """(4, 4, 2): each block's corners in the odometry frame, counter-clockwise."""
        half = block_size_m / 2
        square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
        out = np.empty((4, 4, 2))
        for i, (x, y, heading) in enumerate(self.world):
            c, s = math.cos(heading), math.sin(heading)
            out[i] = square @ np.array([[c, s], [-s, c]]) + (x, y)
        return out


def _compose(pose: Sequence[float], rel: np.ndarray) -> np.ndarray:
    """Poses given in block 1's frame, expressed in the frame where block 1 sits at ``pose``."""
    x, y, heading = pose
    c, s = math.cos(heading), math.sin(heading)
    out = np.empty((len(rel), 3))
    out[:, 0] = x + c * rel[:, 0] - s * rel[:, 1]
    out[:, 1] = y + s * rel[:, 0] + c * rel[:, 1]
    out[:, 2] = heading + rel[:, 2]
    return out


def _core_poses(drawn: tuple[float, float, float], geometry: Geometry) -> tuple[np.ndarray, np.ndarray]:
    size, sides = geometry.block_size_m, geometry.hinge_sides
    rel = native.block_poses(drawn, block_size_m=size, hinge_sides=sides).astype(np.float64)
    hinges = native.hinge_points(drawn, block_size_m=size, hinge_sides=sides).astype(np.float64)
    return rel, hinges


def place(theta_rad: Sequence[float], pose: Sequence[float] | None, geometry: Geometry,
          last_pose: Sequence[float] = (0.0, 0.0, 0.0),
          core: tuple[np.ndarray, np.ndarray] | None = None) -> Placement:
    """Blocks on the floor for hinge angles ``theta_rad`` with block 1 at ``pose`` (odometry);
    ``pose=None`` (odometry invalid) keeps ``last_pose``. Angles outside the core's [0, pi] (an
    encoder reading past an end stop) are drawn at the end stop. ``core``: the core's (block
    poses, hinge points) for these angles when the caller has them already."""
    drawn = tuple(min(max(float(a), 0.0), math.pi) if math.isfinite(a) else 0.0 for a in theta_rad)
    rel, hinges = core if core is not None else _core_poses(drawn, geometry)  # type: ignore[arg-type]
    valid = pose is not None
    p1 = tuple(float(v) for v in (pose if pose is not None else last_pose))
    world = _compose(p1, rel)
    hinges_world = _compose(p1, np.column_stack([hinges, np.zeros(3)]))[:, :2]
    return Placement(p1, rel, world, hinges, hinges_world, drawn, valid)  # type: ignore[arg-type]


class Path:
    """Block 1's path on the floor: a point each time it moved ``min_step_m``, numbered so a view
    can ask for the points it has not seen yet. Thread-safe."""

    def __init__(self, min_step_m: float = PATH_MIN_STEP_M, max_points: int = PATH_MAX_POINTS) -> None:
        self.min_step_m = min_step_m
        self._points: deque[tuple[int, float, float]] = deque(maxlen=max_points)
        self._count = 0
        self._lock = threading.Lock()

    def add(self, x: float, y: float) -> bool:
        """Record block 1 at (x, y); True when that made a new point."""
        with self._lock:
            if self._points:
                _, lx, ly = self._points[-1]
                if math.hypot(x - lx, y - ly) < self.min_step_m:
                    return False
            self._points.append((self._count, x, y))
            self._count += 1
            return True

    def clear(self) -> None:
        with self._lock:
            self._points.clear()

    @property
    def count(self) -> int:
        """Points ever added (the next point's number)."""
        return self._count

    def points(self, since: int = 0) -> list[tuple[float, float]]:
        """The points numbered ``since`` and later that are still kept."""
        return self.since(since)[0]

    def since(self, n: int) -> tuple[list[tuple[float, float]], int]:
        """(the kept points numbered ``n`` and later, the number the next point will get)."""
        with self._lock:
            return [(x, y) for k, x, y in self._points if k >= n], self._count


class Tracker:
    """Follows a stream of telemetry frames: places the blocks for each, keeps the last valid pose
    (odometry can be invalid for a frame) and block 1's path."""

    def __init__(self, geometry: Geometry | None = None, path: Path | None = None) -> None:
        self.geometry = geometry if geometry is not None else Geometry()
        self.path = path if path is not None else Path()
        self._last_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.placement: Placement | None = None
        self._core: tuple[tuple[float, ...], tuple[np.ndarray, np.ndarray]] | None = None

    def update(self, theta_deg: Sequence[float], pose: Sequence[float] | None) -> Placement:
        theta = [math.radians(a) for a in theta_deg]
        # The shape changes only while reconfiguring: the core's poses of an unchanged shape are kept.
        key = tuple(theta_deg)
        placement = place(theta, pose, self.geometry, self._last_pose,
                          core=self._core[1] if self._core is not None and self._core[0] == key else None)
        if self._core is None or self._core[0] != key:
            self._core = (key, (placement.relative, placement.hinges))
        if placement.pose_valid:
            self._last_pose = placement.block1_pose
            self.path.add(*placement.block1_pose[:2])
        self.placement = placement
        return placement
