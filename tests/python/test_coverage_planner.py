"""The coverage planner: every planned pose and motion keeps the clearance (checked here independently of
the planner's kernels), a corridor narrower than the O shape, the shape libraries, re-planning."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from htetro import native
from htetro.coverage.mapfile import FREE, OccupancyMap
from htetro.coverage.maps import RES_M, WALL_M, _Canvas
from htetro.coverage.planner import Plan, PlanError, Planner, PlannerOptions, Start, shape_library

A = native.DEFAULT_BLOCK_SIZE_M
W = WALL_M


def _map(c: _Canvas) -> OccupancyMap:
    state = c.grid.copy()
    return OccupancyMap(state=state, value=np.where(state == FREE, 0, 100).astype(np.int8),
                        resolution_m=RES_M, origin=(0.0, 0.0, 0.0))


@cache
def two_small_rooms(corridor_m: float = 0.45) -> OccupancyMap:
    """Two 1.6 m rooms joined by a 0.8 m corridor narrower than the O shape."""
    side, length = 1.6, 0.8
    c = _Canvas(2 * side + length + 2 * W, side + 2 * W)
    c.free(W, W, W + side, W + side)
    c.free(W + side + length, W, W + 2 * side + length, W + side)
    y0 = W + side / 2 - corridor_m / 2
    c.free(W + side, y0, W + side + length, y0 + corridor_m)
    return _map(c)


@cache
def closet_room() -> OccupancyMap:
    """A 2 x 1.5 m room with a 0.9 x 0.7 m closet behind a 0.35 m neck (0.3 m long)."""
    neck, closet = 0.3, 0.7
    c = _Canvas(2.0 + 2 * W, 1.5 + 2 * W + neck + closet)
    y0 = W + neck + closet
    c.free(W, y0, W + 2.0, y0 + 1.5)
    c.free(W + 0.55, y0 - neck, W + 0.9, y0)
    c.free(W + 0.3, W, W + 1.2, W + closet)
    return _map(c)


@cache
def _planner(name: str) -> Planner:
    occ = two_small_rooms() if name == "two" else closet_room()
    return Planner(occ, options=PlannerOptions(clearance_m=0.02))


@cache
def _plan(name: str, mode: str) -> Plan:
    start = Start(W + 0.4, W + 0.4, 0.0) if name == "two" else Start(W + 0.4, W + 1.1 + 0.4, 0.0)
    return _planner(name).plan(start, mode)


def _blocks(theta_deg: tuple[float, float, float], x: float, y: float, h: float) -> np.ndarray:
    bp = native.block_poses(np.radians(theta_deg)).astype(float)
    c, s = math.cos(h), math.sin(h)
    out = np.empty_like(bp)
    out[:, 0] = x + c * bp[:, 0] - s * bp[:, 1]
    out[:, 1] = y + s * bp[:, 0] + c * bp[:, 1]
    out[:, 2] = bp[:, 2] + h
    return out


def _clearance(occ: OccupancyMap, blocks: np.ndarray) -> float:
    """Smallest distance between a block square and a non-free cell square (0 when they overlap), from
    points along the block edges (2.5 mm apart) to the axis-aligned cell boxes."""
    t = np.linspace(-0.5, 0.5, 101) * A
    half = A / 2
    edge = np.concatenate([np.stack((t, np.full_like(t, s * half)), 1) for s in (-1, 1)]
                          + [np.stack((np.full_like(t, s * half), t), 1) for s in (-1, 1)])
    res = occ.resolution_m
    jj, ii = np.nonzero(occ.state != FREE)
    lo_x, lo_y = ii * res, jj * res
    best = math.inf
    for bx, by, bh in blocks:
        c, s = math.cos(bh), math.sin(bh)
        px = bx + c * edge[:, 0] - s * edge[:, 1]
        py = by + s * edge[:, 0] + c * edge[:, 1]
        near = (np.abs(lo_x + res / 2 - bx) < 0.6) & (np.abs(lo_y + res / 2 - by) < 0.6)
        if not near.any():
            continue
        x0, y0 = lo_x[near][None, :], lo_y[near][None, :]
        dx = np.maximum(np.maximum(x0 - px[:, None], 0), px[:, None] - (x0 + res))
        dy = np.maximum(np.maximum(y0 - py[:, None], 0), py[:, None] - (y0 + res))
        best = min(best, float(np.hypot(dx, dy).min()))
        # a cell wholly inside the block: its centre lies inside the square
        cx, cy = x0 + res / 2 - bx, y0 + res / 2 - by
        lx, ly = c * cx + s * cy, -s * cx + c * cy
        if ((np.abs(lx) < half) & (np.abs(ly) < half)).any():
            return 0.0
    return best


def _check_plan_clearance(occ: OccupancyMap, plan: Plan, clearance: float, start: Start) -> None:
    x, y, h, shape = start.x_m, start.y_m, start.heading_rad, tuple(start.shape_deg)
    tol = 0.003  # the edge sampling
    for st in plan.steps:
        need = 0.0 if st.purpose == "start" else clearance - tol
        if st.kind == "move":
            n = max(1, int(math.hypot(st.x_m - x, st.y_m - y) / 0.01))
            for k in range(n + 1):
                f = k / n
                d = _clearance(occ, _blocks(shape, x + (st.x_m - x) * f, y + (st.y_m - y) * f, h))
                assert d >= need, f"{st} at {f:.2f}: {d:.3f} m from an obstacle"
        elif st.kind == "reconfigure":
            for f in np.linspace(0, 1, 31):
                th = tuple(a + (b - a) * f for a, b in zip(shape, st.shape_deg, strict=True))
                assert not native.collides(np.radians(th))
                d = _clearance(occ, _blocks(th, x, y, h))  # type: ignore[arg-type]
                assert d >= need, f"{st} at {f:.2f}: {d:.3f} m"
            shape = st.shape_deg
        elif st.kind == "rotate":
            dh = math.remainder(st.heading_rad - h, 2 * math.pi)
            for f in np.linspace(0, 1, 31):
                d = _clearance(occ, _blocks(shape, x, y, h + dh * f))
                assert d >= need, f"{st} at {f:.2f}: {d:.3f} m"
        x, y, h = st.x_m, st.y_m, st.heading_rad


@pytest.mark.parametrize("name, mode", [("two", "any"), ("closet", "any"), ("closet", "tetrominoes")])
def test_every_pose_and_motion_of_a_plan_keeps_the_clearance(name: str, mode: str) -> None:
    plan = _plan(name, mode)
    start = Start(W + 0.4, W + 0.4, 0.0) if name == "two" else Start(W + 0.4, W + 1.1 + 0.4, 0.0)
    _check_plan_clearance(_planner(name).map, plan, 0.02, start)
    # and the plan covers what the mode can reach
    s = plan.summary()
    assert s["predicted_coverage_of_reachable"] >= 0.95 or mode != "any"


def test_a_corridor_narrower_than_the_O_shape_any_covers_both_rooms_O_only_one() -> None:
    occ = two_small_rooms()
    left = np.zeros(occ.state.shape, dtype=bool)
    left[:, : int((W + 1.6) / RES_M)] = True
    right = np.zeros_like(left)
    right[:, int((W + 1.6 + 0.8) / RES_M):] = True
    any_plan, o_plan = _plan("two", "any"), _plan("two", "O")
    reach = any_plan.reachable_any
    for room in (left, right):
        assert (any_plan.predicted_covered & reach & room).sum() >= 0.95 * (reach & room).sum()
    assert (o_plan.predicted_covered & right).sum() == 0
    assert (o_plan.predicted_covered & left & reach).sum() >= 0.95 * (left & reach).sum()
    # O cannot pass 0.45 m: its reachable share is one room
    assert o_plan.summary()["mode_reachable_area_m2"] < 0.6 * any_plan.summary()["reachable_area_m2"]


def test_any_reaches_into_a_closet_the_tetrominoes_cannot_fill() -> None:
    anyp, tet = _plan("closet", "any"), _plan("closet", "tetrominoes")
    key = "predicted_coverage_of_reachable"
    assert anyp.summary()[key] > tet.summary()[key]
    assert anyp.reachable_mode.sum() > tet.reachable_mode.sum()
    # the union library is the same for both: the denominators agree
    assert (anyp.reachable_any == tet.reachable_any).all()


def test_shape_libraries() -> None:
    lib = shape_library("any", _planner("two").geometry)
    assert len(lib) == 23 and all(not native.collides(np.radians(s)) for s in lib)
    assert set(shape_library("tetrominoes", _planner("two").geometry)) <= set(lib)
    assert shape_library("O", _planner("two").geometry) == [(0.0, 180.0, 0.0)]
    with pytest.raises(PlanError, match="unknown shapes mode"):
        shape_library("hexomino", _planner("two").geometry)


def test_replanning_what_is_left_and_a_refused_change() -> None:
    p = _planner("closet")
    start = Start(W + 0.4, W + 1.1 + 0.4, 0.0)
    first = _plan("closet", "any")
    rest = p.plan(start, "any", covered=first.predicted_covered)
    assert rest.duration_s < 0.2 * first.duration_s
    changes = {(a.shape_deg, b.shape_deg) for a, b in zip(first.steps, first.steps[1:], strict=False)
               if b.kind == "reconfigure" and a.shape_deg != b.shape_deg}
    assert changes
    a, b = sorted(changes)[0]
    p2 = Planner(p.map, options=p.options)
    p2.ban(a, b)
    again = p2.plan(start, "any")
    pairs = {(x.shape_deg, y.shape_deg) for x, y in zip(again.steps, again.steps[1:], strict=False)
             if y.kind == "reconfigure"}
    assert (a, b) not in pairs and (b, a) not in pairs


def test_a_start_that_is_not_clear_or_off_the_map_is_refused() -> None:
    p = _planner("two")
    with pytest.raises(PlanError, match="overlaps an obstacle"):
        p.plan(Start(0.05, 0.05, 0.0), "I")
    with pytest.raises(PlanError, match="outside the map"):
        p.plan(Start(-3.0, 0.5, 0.0), "I")
    with pytest.raises(PlanError, match="self-collides"):
        p.plan(Start(W + 0.4, W + 0.4, 0.0, (180.0, 180.0, 180.0)), "I")


def test_a_start_off_the_axes_turns_first() -> None:
    p = _planner("two")
    plan = p.plan(Start(W + 0.6, W + 0.6, 0.3), "I")
    assert plan.steps[1].kind == "rotate" and plan.steps[1].purpose == "start"
    _check_plan_clearance(p.map, plan, 0.02, Start(W + 0.6, W + 0.6, 0.3))
