"""Narrow passages at the default clearance: two rooms joined by a 0.30 m corridor (5 cm wider than the I
shape) are both covered, the plan crosses half a cell off the lattice keeping the clearance, and on the
twin the crossing is held by the pose feedback without touching a wall. A corridor as wide as the I shape
is not passed, and the report says why."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from htetro.coverage import cli as cover_cli
from htetro.coverage import maps
from htetro.coverage.edges import why_unreached
from htetro.coverage.mapfile import FREE, OccupancyMap, save_map
from htetro.coverage.maps import RES_M, WALL_M, _Canvas
from htetro.coverage.planner import Planner, PlannerOptions, Start
from test_coverage_planner import _check_plan_clearance, _map

W = WALL_M


def _rooms(corridor_m: float, side: float = 1.2, length: float = 0.8) -> tuple[_Canvas, float]:
    c = _Canvas(2 * side + length + 2 * W, side + 2 * W)
    c.free(W, W, W + side, W + side)
    c.free(W + side + length, W, W + 2 * side + length, W + side)
    y0 = W + side / 2 - corridor_m / 2
    c.free(W + side, y0, W + side + length, y0 + corridor_m)
    return c, W + side + length


def _occ(g: maps.GeneratedMap) -> OccupancyMap:
    s = g.state.copy()
    return OccupancyMap(state=s, value=np.where(s == FREE, 0, 100).astype(np.int8),
                        resolution_m=g.resolution_m, origin=(0.0, 0.0, 0.0))


def test_a_030_m_corridor_is_passed_at_the_default_clearance() -> None:
    """Before: only the first room was reachable (3.69 of 8.45 m^2 on the issue's map, 44 % here)."""
    g = maps.narrow()
    occ = _occ(g)
    start = Start(*g.start)
    plan = Planner(occ, options=PlannerOptions()).plan(start, "any")
    s = plan.summary()
    assert s["predicted_coverage_of_free"] >= 0.97, s
    right = np.zeros_like(occ.free)
    right[:, round((W + 2.4 + 1.5) / RES_M):] = True
    right &= occ.free
    assert (plan.predicted_covered & right).sum() >= 0.97 * right.sum()
    corridor = np.zeros_like(occ.free)
    corridor[:, round((W + 2.4) / RES_M):round((W + 2.4 + 1.5) / RES_M)] = True
    corridor &= occ.free
    assert (plan.predicted_covered & corridor).sum() >= 0.9 * corridor.sum()
    # the crossing is half a cell off the lattice (no lattice pose fits), and keeps the clearance
    def off_lattice(y: float) -> bool:  # lattice poses have block 1 on a cell centre
        return abs(((y / RES_M) % 1.0) - 0.5) > 0.25

    crossings = [(a, b) for a, b in zip(plan.steps, plan.steps[1:], strict=False)
                 if a.kind == b.kind == "move" and off_lattice(a.y_m) and off_lattice(b.y_m)
                 and min(a.x_m, b.x_m) < W + 2.6 and max(a.x_m, b.x_m) > W + 3.6]
    assert crossings
    _check_plan_clearance(occ, plan, 0.02, start)


def test_a_corridor_as_wide_as_the_I_shape_is_not_passed_and_the_report_says_why() -> None:
    c, right_x = _rooms(0.25, side=1.6)
    occ = _map(c)
    plan = Planner(occ).plan(Start(W + 0.4, W + 0.4, 0.0), "any")
    right = np.zeros_like(occ.free)
    right[:, round(right_x / RES_M):] = True
    right &= occ.free
    assert (plan.predicted_covered & right).sum() == 0
    why = why_unreached(occ.free, RES_M, 0.02, 0.25, plan.reachable_any, plan.predicted_covered)
    assert (why["not_connected"] & right).sum() == right.sum()


def test_the_twin_crosses_the_corridor_held_by_the_pose_feedback(tmp_path: Path) -> None:
    """The I shape crosses the 0.30 m corridor (2.5 cm a side) on the twin with the fused pose feedback:
    while any block is inside the corridor, no block overlaps its walls (plant truth)."""
    c, right_x = _rooms(0.30, side=1.2, length=0.6)
    yaml = save_map(tmp_path / "narrow.yaml", c.grid, RES_M)
    out = tmp_path / "out"
    rc = cover_cli.main(["--map", str(yaml), "--start", f"{W + 0.3},{W + 0.3},0", "--out", str(out),
                         "--shapes", "I", "--seed", "2"])
    rep = json.loads((out / "report.json").read_text())
    assert rc == 0, rep.get("error")
    assert rep["finished"] and rep["coverage_fraction"] >= 0.9, rep
    traj = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    x, y, h = traj[:, 1], traj[:, 2], traj[:, 3]
    assert (x > right_x + 0.3).any()  # block 1 got into the far room
    x0, x1 = W + 1.2, W + 1.8            # the corridor
    y0, y1 = W + 0.6 - 0.15, W + 0.6 + 0.15
    half = 0.125
    far = x + 0.75 * np.cos(h)  # the I's last block (the I along x, either way)
    inside = (np.abs(np.sin(h)) < 0.1) & (np.maximum(x, far) + half > x0) & (np.minimum(x, far) - half < x1)
    assert inside.sum() > 20
    lo = y[inside] - half - y0
    hi = y1 - (y[inside] + half)
    assert lo.min() > 0 and hi.min() > 0, (lo.min(), hi.min())
