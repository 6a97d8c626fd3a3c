"""The outputs of ``htetro cover``: ``report.json``, ``trajectory.csv`` and ``coverage.png``."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .footprint import RobotGeometry
from .mapfile import OccupancyMap

TRAJECTORY_HEADER = ["t_s", "x_m", "y_m", "heading_rad", "theta1_deg", "theta2_deg", "theta3_deg"]


def write_json(path: Path, report: dict[str, Any]) -> None:
    path.write_text(json.dumps(report, indent=2) + "\n")


def write_trajectory(path: Path, rows: Sequence[Sequence[float]]) -> None:
    """Block 1's pose and the hinge angles, one row per sample (the plant's truth on the twin)."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRAJECTORY_HEADER)
        for r in rows:
            w.writerow([f"{r[0]:.3f}", f"{r[1]:.4f}", f"{r[2]:.4f}", f"{r[3]:.5f}",
                        f"{r[4]:.2f}", f"{r[5]:.2f}", f"{r[6]:.2f}"])


def plot_coverage(path: Path, occ: OccupancyMap, covered: NDArray[np.bool_], reachable: NDArray[np.bool_],
                  path_xy: NDArray[np.float64] | None = None,
                  outlines: Sequence[tuple[float, float, float, tuple[float, float, float]]] = (),
                  geometry: RobotGeometry | None = None, contacts: NDArray[np.bool_] | None = None,
                  title: str = "") -> None:
    """The map (walls black, unknown grey), covered cells green, reachable but missed cells orange, free
    cells no shape can reach pale, the path of block 1 and a few robot outlines (world frame)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    geometry = geometry or RobotGeometry()
    img = np.ones((occ.height, occ.width, 3))
    img[occ.state == -1] = (0.6, 0.6, 0.6)
    img[occ.occupied] = (0.0, 0.0, 0.0)
    free = occ.free
    img[free & ~reachable] = (0.93, 0.88, 0.80)
    img[free & reachable & ~covered] = (1.0, 0.55, 0.1)
    img[free & covered] = (0.55, 0.85, 0.55)
    if contacts is not None:
        img[contacts] = (0.9, 0.0, 0.0)
    res = occ.resolution_m
    ox, oy, yaw = occ.origin
    fig, ax = plt.subplots(figsize=(8, 8 * occ.height / max(occ.width, 1) + 0.6))
    # The image is drawn in the map's own (grid) frame; lines are taken there from the world.
    ax.imshow(img, origin="lower", extent=(0, occ.width * res, 0, occ.height * res), interpolation="nearest")

    def to_grid(pts: NDArray[np.float64]) -> NDArray[np.float64]:
        return occ.world_to_grid_many(pts)

    if path_xy is not None and len(path_xy):
        g = to_grid(np.asarray(path_xy, dtype=np.float64))
        ax.plot(g[:, 0], g[:, 1], "-", color="tab:blue", lw=0.8, label="block 1 path")
    for x, y, h, theta in outlines:
        blocks = geometry.blocks(theta, h)
        blocks[:, 0] += x
        blocks[:, 1] += y
        for quad in geometry.corners(blocks):
            ax.add_patch(Polygon(to_grid(quad), closed=True, fill=False, ec="tab:purple", lw=0.8))
    ax.set_xlabel(f"x (m, map frame; origin {ox:g}, {oy:g}, yaw {math.degrees(yaw):g} deg)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
