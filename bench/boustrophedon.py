"""A fixed-shape boustrophedon: the reference the coverage planner's time is measured against.

One shape, one heading, lanes along one axis of the map one swath apart (the swath: how wide the shape's
cover is across the lanes; the I shape sideways sweeps four blocks, 1 m), each line's free runs swept in
turn, back and forth, joined by the shortest grid path. An omni robot needs no turn at a lane's end, so
the time is path length / speed. The pose check is the planner's own (the clearance as the only margin,
exact against cell squares); what it covers is the cells whose centre a block passes over.

``best(occ, start, ...)`` runs every shape of the ``any`` library at both lane directions and both
headings that differ (a quarter turn) and returns each one's time and coverage, and the best: the
fastest of those whose coverage is within 2 points of the highest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage, signal
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from htetro.coverage.edges import LaneGeometry, RectChecker, nudge_lanes, nudge_shift, swept_rects
from htetro.coverage.footprint import KernelMaker, RobotGeometry
from htetro.coverage.mapfile import FREE, OccupancyMap
from htetro.coverage.planner import PlannerOptions, shape_library

_DEFAULTS = PlannerOptions()
TURN_RATE_RAD_S = _DEFAULTS.turn_rate_rad_s
HINGE_RATE_RAD_S = _DEFAULTS.hinge_rate_rad_s
SETTLE_S = _DEFAULTS.settle_s


@dataclass
class Boustrophedon:
    shape: tuple[float, float, float]
    quarter: int
    axis: int              # 0: lanes along x, 1: along y
    swath_m: float
    time_s: float
    path_m: float
    coverage_of_free: float

    def to_dict(self) -> dict[str, Any]:
        return {"shape": list(self.shape), "heading_deg": self.quarter * 90, "lanes_along": "xy"[self.axis],
                "swath_m": round(self.swath_m, 3), "time_s": round(self.time_s, 1),
                "path_m": round(self.path_m, 2), "coverage_of_free": round(self.coverage_of_free, 4)}


def _any(padded: NDArray[np.float64], kernel: NDArray[np.bool_], h: int, w: int) -> NDArray[np.bool_]:
    full = signal.fftconvolve(padded, kernel[::-1, ::-1].astype(np.float64), mode="valid")
    return np.asarray(full[:h, :w] > 0.5)


def _grid_graph(mask: NDArray[np.bool_]) -> tuple[Any, NDArray[np.int64]]:
    h, w = mask.shape
    idx = np.full(mask.shape, -1, dtype=np.int64)
    idx[mask] = np.arange(int(mask.sum()))
    rows, cols = [], []
    for dj, di in ((0, 1), (1, 0)):
        ok = mask[: h - dj, : w - di] & mask[dj:, di:]
        a = idx[: h - dj, : w - di][ok]
        b = idx[dj:, di:][ok]
        rows += [a, b]
        cols += [b, a]
    r = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    c = np.concatenate(cols) if cols else np.zeros(0, np.int64)
    n = int(mask.sum())
    return coo_matrix((np.ones(r.size), (r, c)), shape=(n, n)).tocsr(), idx


def plan_one(occ: OccupancyMap, start: tuple[float, float, float], shape: tuple[float, float, float],
             quarter: int, axis: int, clearance_m: float = 0.02, speed_m_s: float = 0.08,
             geometry: RobotGeometry | None = None,
             start_shape: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Boustrophedon | None:
    """The boustrophedon of one shape at one heading with lanes along one axis, from the start pose
    (block 1 x, y, heading, world frame) and shape: the time counts getting there (the move to the
    nearest clear cell, a quarter turn, the shape change, at the planner's default rates)."""
    geometry = geometry or RobotGeometry()
    res = occ.resolution_m
    km = KernelMaker(geometry, res, clearance_m)
    r = km.radius
    h, w = occ.height, occ.width
    free = occ.state == FREE
    padded = np.pad((~free).astype(np.float64), r, constant_values=1.0)
    clear = ~_any(padded, km.body(shape, quarter), h, w)
    if not clear.any():
        return None
    # the component the robot is in: the one nearest the start
    lab, _ = ndimage.label(clear)
    gx, gy, start_heading = occ.world_to_grid(*start)
    jj, ii = np.nonzero(clear)
    k = int(np.argmin(np.hypot((ii + 0.5) * res - gx, (jj + 0.5) * res - gy)))
    comp = lab == lab[jj[k], ii[k]]
    cover = km.cover(shape, quarter)
    width = int((cover.any(axis=1) if axis == 0 else cover.any(axis=0)).sum())
    lines_mask = comp if axis == 0 else comp.T
    lines = np.flatnonzero(lines_mask.any(axis=1))
    # lanes one swath apart; the first and last are moved toward the wall by the planner's own nudge
    # (edges.nudge_lanes), so the lines after the first start where its nudged cover ends
    first, last = int(lines[0]), int(lines[-1])
    phase = first - 1 if nudge_shift(res, clearance_m) is not None else first
    chosen = sorted({first, last} | set(range(phase + width, last, width)))
    segments: list[list[tuple[int, int]]] = []
    for n, line in enumerate(chosen):
        row = lines_mask[line]
        d = np.diff(np.concatenate(([0], row.astype(np.int8), [0])))
        runs = list(zip(np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist(), strict=True))
        if n % 2:
            runs = [(b, a) for a, b in reversed(runs)]
        for a, b in runs:
            ends = [(line, a), (line, b)] if axis == 0 else [(a, line), (b, line)]
            segments.append(ends)
    graph, idx = _grid_graph(comp)
    flat = np.flatnonzero(comp.ravel())
    # from the start: to the nearest clear cell, a quarter turn when the heading differs, the shape change
    start_s = math.hypot((ii[k] + 0.5) * res - gx, (jj[k] + 0.5) * res - gy) / speed_m_s
    if quarter % 2 != round(start_heading / (math.pi / 2.0)) % 2:
        start_s += (math.pi / 2.0) / TURN_RATE_RAD_S + SETTLE_S
    span = max(abs(math.radians(a - b)) for a, b in zip(shape, start_shape, strict=True))
    if span > 0:
        start_s += span / HINGE_RATE_RAD_S + SETTLE_S
    poses = np.zeros_like(comp)  # the travels' poses
    lane_ends: list[tuple[tuple[int, int], tuple[int, int]]] = []
    lane_cells = 0.0
    travel_cells = 0.0
    cur: tuple[int, int] | None = (int(jj[k]), int(ii[k]))  # the travel to the first lane counts too
    for (j0, i0), (j1, i1) in segments:
        if cur is not None and cur != (j0, i0):
            src = int(idx[cur])
            dist, pred = dijkstra(graph, directed=True, indices=src, return_predecessors=True,
                                  unweighted=True)
            a, b = int(idx[j0, i0]), int(idx[j1, i1])
            if dist[b] < dist[a]:  # enter the segment at its nearer end
                (j0, i0), (j1, i1) = (j1, i1), (j0, i0)
                a = b
            travel_cells += float(dist[a])
            node = a
            while node != src and node >= 0:
                poses.ravel()[flat[node]] = True
                node = int(pred[node])
        lane_ends.append(((j0, i0), (j1, i1)))
        lane_cells += abs(j1 - j0) + abs(i1 - i0)
        cur = (j1, i1)
    # what the travels cover (once), and each lane (once): the counts edges.nudge_lanes keeps
    counts = (np.asarray(signal.fftconvolve(poses.astype(np.float64), cover.astype(np.float64),
                                            mode="full")[r:r + h, r:r + w] > 0.5) & free).astype(np.int32)
    checker = RectChecker(free, res, clearance_m)
    half = geometry.block_size_m / 2.0
    blocks = geometry.blocks(shape, quarter * math.pi / 2.0)[:, :2]
    lanes = []
    for (j0, i0), (j1, i1) in lane_ends:
        p0, p1 = ((i0 + 0.5) * res, (j0 + 0.5) * res), ((i1 + 0.5) * res, (j1 + 0.5) * res)
        sign = 1.0 if (i1 - i0) + (j1 - j0) >= 0 else -1.0
        along = (sign, 0.0) if axis == 0 else (0.0, sign)
        cov = checker.cover(swept_rects(blocks, half, p0, p1))
        cj, ci, m = cov
        counts[cj:cj + m.shape[0], ci:ci + m.shape[1]] += m.astype(np.int32)
        lanes.append(LaneGeometry(blocks, p0, p1, along, cov))
    # each lane moved to the walls where that covers more, as the planner does
    nudges, counts = nudge_lanes(lanes, counts, checker, half)
    for ln, nd in zip(lanes, nudges, strict=True):  # a nudged lane: off the lattice and back
        if nd is not None:
            length = math.hypot(ln.end[0] - ln.start[0], ln.end[1] - ln.start[1])
            moved = math.hypot(ln.end[0] + nd.end[0] - ln.start[0] - nd.start[0],
                               ln.end[1] + nd.end[1] - ln.start[1] - nd.start[1])
            lane_cells += (math.hypot(*nd.start) + moved + math.hypot(*nd.end) - length) / res
    covered = (counts > 0) & free
    path_m = (lane_cells + travel_cells) * res
    return Boustrophedon(shape, quarter, axis, width * res, start_s + path_m / speed_m_s, path_m,
                         float(covered.sum()) / max(1, int(free.sum())))


def best(occ: OccupancyMap, start: tuple[float, float, float], clearance_m: float = 0.02,
         speed_m_s: float = 0.08) -> tuple[Boustrophedon | None, list[Boustrophedon]]:
    geometry = RobotGeometry()
    runs = []
    for shape in shape_library("any", geometry):
        for quarter in (0, 1):
            for axis in (0, 1):
                b = plan_one(occ, start, shape, quarter, axis, clearance_m, speed_m_s, geometry)
                if b is not None:
                    runs.append(b)
    if not runs:
        return None, runs
    top = max(b.coverage_of_free for b in runs)
    good = [b for b in runs if b.coverage_of_free >= top - 0.02]
    return min(good, key=lambda b: b.time_s), runs


def lower_bound_s(free_area_m2: float, speed_m_s: float = 0.08, swath_m: float = 1.0) -> float:
    """Free area / (swath x speed): no overlap, no travel (the issue's reference, 1.0 m: the I sideways)."""
    return free_area_m2 / (swath_m * speed_m_s) if swath_m > 0 else math.inf
