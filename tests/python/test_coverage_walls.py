"""To the walls: the footprint is checked exactly against cell squares with the clearance as the only
margin, lanes along walls keep exactly that clearance and clean the cells next to the wall, wall contact
counts any overlap, and the report says why a free cell is left."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from htetro import native
from htetro.coverage import maps
from htetro.coverage.edges import RectChecker, squares_overlap, why_unreached
from htetro.coverage.mapfile import FREE, OCCUPIED, OccupancyMap
from htetro.coverage.maps import RES_M, WALL_M, _Canvas
from htetro.coverage.planner import Plan, Planner, PlannerOptions, Start
from test_coverage_planner import _check_plan_clearance, _clearance, _map

A = native.DEFAULT_BLOCK_SIZE_M
W = WALL_M


def _occ(g: maps.GeneratedMap) -> OccupancyMap:
    s = g.state.copy()
    return OccupancyMap(state=s, value=np.where(s == FREE, 0, 100).astype(np.int8),
                        resolution_m=g.resolution_m, origin=(0.0, 0.0, 0.0))


@cache
def _plan(name: str, mode: str = "any", clearance: float = 0.02) -> tuple[OccupancyMap, Plan, Start]:
    g = maps.EXAMPLES[name]() if name in maps.EXAMPLES else maps.random_room(int(name.split("_")[1]))
    occ = _occ(g)
    start = Start(*g.start)
    return occ, Planner(occ, options=PlannerOptions(clearance_m=clearance)).plan(start, mode), start


def test_a_one_cell_band_along_the_walls_is_cleaned() -> None:
    """Before: a pose was clear only with the clearance plus half a cell, a block never came nearer than
    a whole cell to a wall, and a 3.2 x 3.1 m room was 93.8 % covered."""
    occ, plan, start = _plan("room")
    free = occ.free
    band = free & ~np.pad(free[1:-1, 1:-1] & free[2:, 1:-1] & free[:-2, 1:-1] & free[1:-1, 2:]
                          & free[1:-1, :-2], 1)
    assert band.sum() > 200
    assert (plan.predicted_covered & band).sum() >= 0.97 * band.sum()
    assert plan.summary()["predicted_coverage_of_free"] >= 0.99
    _check_plan_clearance(occ, plan, 0.02, start)


def _min_clearance(occ: OccupancyMap, plan: Plan, start: Start) -> float:
    x, y, h, shape = start.x_m, start.y_m, start.heading_rad, start.shape_deg
    best = math.inf
    for st in plan.steps:
        if st.kind == "move" and st.purpose == "lane":
            bp = native.block_poses(np.radians(shape)).astype(float)
            c, s = math.cos(h), math.sin(h)
            for fx, fy in ((x, y), (st.x_m, st.y_m)):
                blocks = np.stack((fx + c * bp[:, 0] - s * bp[:, 1], fy + s * bp[:, 0] + c * bp[:, 1],
                                   bp[:, 2] + h), axis=1)
                best = min(best, _clearance(occ, blocks))
        x, y, h = st.x_m, st.y_m, st.heading_rad
        shape = st.shape_deg
    return best


@pytest.mark.parametrize("clearance", [0.0, 0.01, 0.02])
def test_lanes_come_within_half_a_cell_of_the_walls_keeping_the_clearance(clearance: float) -> None:
    """Half a cell (2.5 cm) is as near as a block must come for the cells along the wall to count as
    cleaned; the lanes come that near and never nearer than the clearance."""
    occ, plan, start = _plan("room", "I", clearance)
    _check_plan_clearance(occ, plan, clearance, start)
    got = _min_clearance(occ, plan, start)
    assert clearance - 0.003 <= got < RES_M / 2, got


@pytest.mark.parametrize("name", ["room", "l_room", "furniture", "office", "alcoves", "two_rooms",
                                  "round_room", "random_1", "random_2", "random_4"])
def test_97_percent_of_the_free_floor_where_the_geometry_allows(name: str) -> None:
    occ, plan, start = _plan(name)
    s = plan.summary()
    assert s["predicted_coverage_of_free"] >= 0.97, s
    _check_plan_clearance(occ, plan, 0.02, start)


def test_walls_at_30_degrees_to_the_cells_are_where_97_percent_does_not_hold() -> None:
    """The lattice's headings are the map's axes: a square block cannot fill the corners of a room
    turned 30 degrees on the grid (its staircase walls stay out of reach) -- 96-97 %, and the report
    names those cells."""
    occ, plan, _ = _plan("diagonal")
    s = plan.summary()
    assert 0.95 <= s["predicted_coverage_of_free"] < 0.975, s
    why = why_unreached(occ.free, RES_M, 0.02, A, plan.reachable_any, plan.predicted_covered)
    left = int((occ.free & ~plan.predicted_covered).sum())
    assert left == sum(int(m.sum()) for m in why.values())
    assert why["left_by_plan"].sum() <= 0.2 * left


def test_the_rect_check_is_exact_against_cell_squares() -> None:
    free = np.ones((10, 10), dtype=bool)
    free[:, 0] = False  # a wall: cells x in [0, 0.05)
    chk = RectChecker(free, 0.05, 0.02)
    assert chk.clear(np.array([[0.07, 0.1, 0.2, 0.2]]))         # 2 cm from the wall: kept
    assert not chk.clear(np.array([[0.0699, 0.1, 0.2, 0.2]]))   # 1.99 cm: not
    assert not chk.clear(np.array([[0.3, 0.1, 0.4999, 0.2]]))   # within 2 cm of the map's edge
    corner = np.ones((10, 10), dtype=bool)
    corner[0, 0] = False  # a single cell: a corner 2 cm away diagonally is clear, 1.4 cm is not
    chk = RectChecker(corner, 0.05, 0.02)
    assert chk.clear(np.array([[0.05 + 0.0142, 0.05 + 0.0142, 0.2, 0.2]]))
    assert not chk.clear(np.array([[0.05 + 0.01, 0.05 + 0.01, 0.2, 0.2]]))
    touch = RectChecker(free, 0.05, 0.0)
    assert touch.clear(np.array([[0.05, 0.1, 0.2, 0.2]]))       # touching is not contact
    assert not touch.clear(np.array([[0.0499, 0.1, 0.2, 0.2]]))


def test_wall_contact_counts_any_overlap() -> None:
    """A block 1 cm into a wall cell: the cell's centre is outside the block (the old rule saw no
    contact), the squares overlap."""
    res, half = 0.05, A / 2
    dx = np.array([half + res / 2 - 0.01, half + res / 2, half + res / 2 + 0.01])
    hit = squares_overlap(dx, np.zeros(3), 1.0, 0.0, half, res / 2)
    assert hit.tolist() == [True, False, False]
    assert not (np.abs(dx[0]) <= half)  # the old centre-inside rule missed it
    # turned 45 degrees: the corner pokes into a cell whose centre is 3 cm off the block
    c = s = math.sqrt(0.5)
    tip = half * math.sqrt(2.0)
    assert squares_overlap(np.array([tip + res / 2 - 0.005]), np.array([0.0]), c, s, half, res / 2)[0]
    assert not squares_overlap(np.array([tip + res / 2 + 0.001]), np.array([0.0]), c, s, half, res / 2)[0]


def test_the_report_says_why_free_cells_are_left() -> None:
    c = _Canvas(3.0 + 2 * W, 2.0 + 2 * W)
    c.free(W, W, W + 2.0, W + 2.0)                       # the room
    c.free(W + 2.0, W + 0.8, W + 2.1, W + 1.0)           # a 10 cm slot into the wall: no block fits
    c.free(W + 2.2, W + 0.2, W + 2.9, W + 1.8)           # a closed room beside it: not connected
    occ = _map(c)
    plan = Planner(occ).plan(Start(W + 0.5, W + 0.5, 0.0), "any")
    why = why_unreached(occ.free, RES_M, 0.02, A, plan.reachable_any, plan.predicted_covered)
    slot = np.zeros_like(occ.free)
    rows = slice(round((W + 0.8) / RES_M), round((W + 1.0) / RES_M))
    slot[rows, round((W + 2.0) / RES_M):round((W + 2.1) / RES_M)] = True
    closed = np.zeros_like(occ.free)
    closed[:, round((W + 2.2) / RES_M):] = True
    closed &= occ.free
    assert (why["no_block_fits"] & slot).sum() == slot.sum()
    assert (why["not_connected"] & closed).sum() == closed.sum()
    assert why["left_by_plan"].sum() <= 0.01 * occ.free.sum()
    # at 2 cm cells and 3 cm clearance the cells by the wall have their centres 1 cm from it
    fine = np.full((60, 60), OCCUPIED, dtype=np.int8)
    fine[5:55, 5:55] = FREE
    free = fine == FREE
    why = why_unreached(free, 0.02, 0.03, A, free, np.zeros_like(free))
    assert why["near_obstacle"][5, 20] and not why["near_obstacle"][6, 20]
