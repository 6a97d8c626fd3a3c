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


def unreached_report(occ: OccupancyMap, reasons: dict[str, NDArray[np.bool_]], places: int = 5,
                     ) -> dict[str, Any]:
    """Per reason (:data:`.edges.REASONS`): cells, area and the centres (world frame) of the biggest
    patches, so that a user can find them on the map."""
    from scipy import ndimage

    from .edges import REASONS

    out: dict[str, Any] = {}
    for name, mask in reasons.items():
        n = int(mask.sum())
        entry: dict[str, Any] = {"why": REASONS[name], "cells": n, "area_m2": round(n * occ.cell_area_m2, 4)}
        if n:
            lab, _ = ndimage.label(mask, structure=np.ones((3, 3)))
            sizes = np.bincount(lab.ravel())[1:]
            where = []
            for idx in np.argsort(-sizes)[:places]:
                jj, ii = np.nonzero(lab == idx + 1)
                gx, gy = (ii.mean() + 0.5) * occ.resolution_m, (jj.mean() + 0.5) * occ.resolution_m
                x, y, _ = occ.grid_to_world(float(gx), float(gy))
                where.append({"x_m": round(x, 3), "y_m": round(y, 3), "cells": int(sizes[idx])})
            entry["largest_patches"] = where
        out[name] = entry
    return out


def write_trajectory(path: Path, rows: Sequence[Sequence[float]]) -> None:
    """Block 1's pose and the hinge angles, one row per sample (the plant's truth on the twin)."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRAJECTORY_HEADER)
        for r in rows:
            w.writerow([f"{r[0]:.3f}", f"{r[1]:.4f}", f"{r[2]:.4f}", f"{r[3]:.5f}",
                        f"{r[4]:.2f}", f"{r[5]:.2f}", f"{r[6]:.2f}"])


#: Colours of coverage.png (RGB 0..1) and their legend labels.
COLOURS = {
    "covered": ((0.55, 0.85, 0.55), "covered"),
    "missed": ((1.0, 0.55, 0.1), "not covered, some shape can reach it"),
    "unreachable": ((0.80, 0.62, 0.90), "not covered, no shape can reach it (report: unreached)"),
    "occupied": ((0.0, 0.0, 0.0), "wall / obstacle"),
    "unknown": ((0.6, 0.6, 0.6), "unknown"),
    "contact": ((0.9, 0.0, 0.0), "wall contact"),
    "no_go": ((0.35, 0.0, 0.35), "no-go zone"),
}


def plot_coverage(path: Path, occ: OccupancyMap, covered: NDArray[np.bool_], reachable: NDArray[np.bool_],
                  path_xy: NDArray[np.float64] | None = None,
                  outlines: Sequence[tuple[float, float, float, tuple[float, float, float]]] = (),
                  geometry: RobotGeometry | None = None, contacts: NDArray[np.bool_] | None = None,
                  title: str = "",
                  footprints: Sequence[tuple[float, float, float, tuple[float, float, float]]] = (),
                  no_go: NDArray[np.bool_] | None = None) -> None:
    """The map (walls black, unknown grey), covered cells green, free cells left uncovered marked (orange
    where some shape can reach them, violet where none can), the path of block 1, the robot's footprint
    along the way (faint, ``footprints``) and a few outlines where it changes shape or heading, with a
    legend (world frame)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Polygon

    geometry = geometry or RobotGeometry()
    img = np.ones((occ.height, occ.width, 3))
    img[occ.state == -1] = COLOURS["unknown"][0]
    img[occ.occupied] = COLOURS["occupied"][0]
    free = occ.free
    img[free & ~reachable & ~covered] = COLOURS["unreachable"][0]
    img[free & reachable & ~covered] = COLOURS["missed"][0]
    img[free & covered] = COLOURS["covered"][0]
    shown = ["covered", "missed", "unreachable", "occupied"]
    if (occ.state == -1).any():
        shown.append("unknown")
    if no_go is not None and no_go.any():
        img[no_go] = COLOURS["no_go"][0]
        shown.append("no_go")
    if contacts is not None:
        img[contacts] = COLOURS["contact"][0]
        shown.append("contact")
    res = occ.resolution_m
    ox, oy, yaw = occ.origin
    fig, ax = plt.subplots(figsize=(8, 8 * occ.height / max(occ.width, 1) + 1.6))
    # The image is drawn in the map's own (grid) frame; lines are taken there from the world.
    ax.imshow(img, origin="lower", extent=(0, occ.width * res, 0, occ.height * res), interpolation="nearest")

    def to_grid(pts: NDArray[np.float64]) -> NDArray[np.float64]:
        return occ.world_to_grid_many(pts)

    def outline(x: float, y: float, h: float, theta: tuple[float, float, float], **style: Any) -> None:
        blocks = geometry.blocks(theta, h)
        blocks[:, 0] += x
        blocks[:, 1] += y
        for quad in geometry.corners(blocks):
            ax.add_patch(Polygon(to_grid(quad), closed=True, fill=False, **style))

    for x, y, h, theta in footprints:
        outline(x, y, h, theta, ec="tab:cyan", lw=0.4, alpha=0.5)
    handles: list[Any] = [Patch(fc=COLOURS[k][0], ec="0.3", lw=0.5, label=COLOURS[k][1]) for k in shown]
    if path_xy is not None and len(path_xy):
        g = to_grid(np.asarray(path_xy, dtype=np.float64))
        ax.plot(g[:, 0], g[:, 1], "-", color="tab:blue", lw=0.8)
        handles.append(Line2D([], [], color="tab:blue", lw=0.8, label="block 1 path"))
    if footprints:
        handles.append(Patch(fill=False, ec="tab:cyan", lw=0.6, label="footprint along the way"))
    for x, y, h, theta in outlines:
        outline(x, y, h, theta, ec="tab:purple", lw=0.8)
    if outlines:
        handles.append(Patch(fill=False, ec="tab:purple", lw=0.8, label="start, shape and heading changes"))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2, fontsize=7,
              frameon=False)
    ax.set_xlabel(f"x (m, map frame; origin {ox:g}, {oy:g}, yaw {math.degrees(yaw):g} deg)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
