"""Coverage planning: a map and the robot's geometry in, a plan of shape changes and moves out (pure).

The planner works on a lattice of configurations: block 1 at a cell centre, a heading that is a
multiple of 90 degrees in the map's frame, and a shape from the library of the chosen ``--shapes`` mode.

**Clear poses.** A configuration is clear at a cell when no non-free cell square (occupied, unknown or
off the map) comes closer than ``clearance`` to a block's square: the clearance is the only margin, and
the check is exact (lattice poses are square to the grid). A move between 4-neighbours sweeps the union
of its two ends' bodies, so a path over clear cells keeps the clearance. Reconfigurations (straight line
in angle space, checked for self-collision as the firmware does) and quarter turns about block 1 are
checked along their whole sweep with ``margin + chord/2`` (:mod:`.footprint`). Lanes may then be moved
off the lattice toward the walls by just under ``resolution - clearance`` (:mod:`.edges`).

**Reachable.** A (configuration, cell) is reachable when it is clear and joined to the start through
clear moves between neighbouring cells, reconfigurations and quarter turns. A free cell is *reachable by
some shape* when its centre lies inside a block of some reachable configuration of the union library
(every shape of every mode); that set is the denominator of the coverage targets.

**Plan.** Lanes are maximal straight runs of reachable poses of one configuration along a row or a column.
A greedy cover picks lanes by new reachable cells per second (trimmed to the part that covers something
new), then orders them by nearest next lane (geodesic distance in the lattice, transitions included), and
joins them by shortest lattice paths, smoothed into straight segments.
"""

from __future__ import annotations

import itertools
import math
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage, signal
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from ..reference import TETROMINOES_DEG
from .edges import LaneGeometry, Nudge, RectChecker, nudge_lanes, nudge_shift, swept_rects
from .footprint import BoolGrid, KernelMaker, RobotGeometry
from .mapfile import FREE, MAX_PLAN_CELLS, OccupancyMap

Shape = tuple[float, float, float]

TETROMINOES: dict[str, Shape] = {
    name: (float(t1), float(t2), float(t3)) for name, (t1, t2, t3) in TETROMINOES_DEG.items()
}
MODES = ("any", "I", "O", "tetrominoes")
_ANGLES = (0.0, 90.0, 180.0)


#: Upper limits of the options (the kernels grow with the clearance; faster than the wheels allow is no plan).
MAX_CLEARANCE_M = 0.30
MAX_SPEED_M_S = 1.0


class PlanError(ValueError):
    """The start is not clear, or nothing can be planned from it (one clear line)."""


def shape_library(mode: str, geometry: RobotGeometry) -> list[Shape]:
    """The shapes a mode may rest in: one fixed shape, the seven tetrominoes, or every self-collision
    free shape with hinge angles of 0, 90 and 180 degrees (``any``: 23 with the default sides)."""
    if mode == "I":
        return [TETROMINOES["I"]]
    if mode == "O":
        return [TETROMINOES["O"]]
    if mode == "tetrominoes":
        return list(TETROMINOES.values())
    if mode == "any":
        out = [t for t in TETROMINOES.values()]
        for a in _ANGLES:
            for b in _ANGLES:
                for c in _ANGLES:
                    t = (a, b, c)
                    if t not in out and not geometry.self_collides(t):
                        out.append(t)
        return out
    raise PlanError(f"unknown shapes mode {mode!r}: choose one of {', '.join(MODES)}")


def union_library(geometry: RobotGeometry) -> list[Shape]:
    seen: list[Shape] = []
    for m in MODES:
        for s in shape_library(m, geometry):
            if s not in seen:
                seen.append(s)
    return seen


@dataclass(frozen=True)
class PlannerOptions:
    clearance_m: float = 0.02
    speed_m_s: float = 0.08          # lane and travel speed of block 1
    turn_rate_rad_s: float = 0.12    # quarter turns about block 1
    hinge_rate_rad_s: float = 0.09   # the firmware's rate_max_rad_s (the paper's 0.09)
    settle_s: float = 1.5            # the firmware's settle time plus the host's round trip
    target_fraction: float = 0.999   # stop when this share of the reachable cells is covered
    min_rate_cells_s: float = 0.01   # ... or when the best next lane covers fewer new cells a second

    def check(self) -> None:
        for name in ("clearance_m", "speed_m_s", "turn_rate_rad_s", "hinge_rate_rad_s", "settle_s",
                     "min_rate_cells_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0) or (name in ("speed_m_s", "turn_rate_rad_s",
                                                             "hinge_rate_rad_s") and v <= 0):
                raise PlanError(f"planner option {name} must be a positive number, got {v!r}")
        if self.clearance_m > MAX_CLEARANCE_M:
            raise PlanError(f"clearance {self.clearance_m:g} m is more than {MAX_CLEARANCE_M:g} m")
        if self.speed_m_s > MAX_SPEED_M_S:
            raise PlanError(f"speed {self.speed_m_s:g} m/s is more than {MAX_SPEED_M_S:g} m/s")


@dataclass(frozen=True)
class Config:
    shape: Shape
    quarter: int  # heading = quarter * 90 deg in the map frame

    @property
    def heading_rad(self) -> float:
        return self.quarter * math.pi / 2.0


@dataclass(frozen=True)
class Step:
    """One thing for the robot to do. Poses are block 1's, in the WORLD frame of the map (m, rad)."""

    kind: str                 # "move", "reconfigure" or "rotate"
    x_m: float                # where block 1 ends (its start is the previous step's end)
    y_m: float
    heading_rad: float
    shape_deg: Shape          # the shape during a move / at the end of a reconfiguration
    purpose: str = "travel"   # "lane" (sweeping), "travel" or "start"
    duration_s: float = 0.0   # the planner's estimate

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "x_m": round(self.x_m, 4), "y_m": round(self.y_m, 4),
                "heading_rad": round(self.heading_rad, 5), "shape_deg": list(self.shape_deg),
                "purpose": self.purpose, "duration_s": round(self.duration_s, 2)}


@dataclass
class Plan:
    steps: list[Step]
    mode: str
    reachable_any: BoolGrid       # free cells reachable by some shape (the targets' denominator)
    reachable_mode: BoolGrid      # free cells this mode's library can reach
    predicted_covered: BoolGrid   # free cells the plan covers if executed exactly
    free: BoolGrid
    cell_area_m2: float
    planning_s: float
    regions: NDArray[np.int32]    # region label per cell (0: not free), 4-connected free space
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.steps)

    def summary(self) -> dict[str, Any]:
        ra = int(self.reachable_any.sum())
        cov = int((self.predicted_covered & self.reachable_any).sum())
        return {
            "mode": self.mode,
            "free_area_m2": round(float(self.free.sum()) * self.cell_area_m2, 3),
            "reachable_area_m2": round(ra * self.cell_area_m2, 3),
            "mode_reachable_area_m2": round(float(self.reachable_mode.sum()) * self.cell_area_m2, 3),
            "predicted_coverage_of_reachable": round(cov / ra, 4) if ra else 0.0,
            "predicted_coverage_of_free": round(
                float(self.predicted_covered.sum()) / max(1, int(self.free.sum())), 4),
            "predicted_time_s": round(self.duration_s, 1),
            "path_length_m": round(self.path_length_m(), 2),
            "shape_changes": sum(1 for s in self.steps if s.kind == "reconfigure"),
            "rotations": sum(1 for s in self.steps if s.kind == "rotate"),
            "steps": len(self.steps),
            "planning_s": round(self.planning_s, 3),
            **self.stats,
        }

    def path_length_m(self) -> float:
        total = 0.0
        prev: tuple[float, float] | None = None
        for s in self.steps:
            if prev is not None and s.kind == "move":
                total += math.hypot(s.x_m - prev[0], s.y_m - prev[1])
            prev = (s.x_m, s.y_m)
        return total


# ----------------------------------------------------------------------------------- the lattice


def _correlate_any(padded: NDArray[np.float64], kernel: BoolGrid, r: int, h: int, w: int) -> BoolGrid:
    """out[y, x] = any(padded[r + y + dy, r + x + dx] for kernel[r + dy, r + dx]) over the h x w interior."""
    if not kernel.any():
        return np.zeros((h, w), dtype=bool)
    full = signal.fftconvolve(padded, kernel[::-1, ::-1].astype(np.float64), mode="valid")
    return np.asarray(full[:h, :w] > 0.5)


def _dilate(cells: BoolGrid, kernel: BoolGrid, r: int) -> BoolGrid:
    """Cells p + d for p in ``cells`` and kernel[r + d]: what a set of poses covers."""
    if not cells.any():
        return np.zeros_like(cells)
    full = signal.fftconvolve(cells.astype(np.float64), kernel.astype(np.float64), mode="full")
    h, w = cells.shape
    return np.asarray(full[r:r + h, r:r + w] > 0.5)


@dataclass(frozen=True)
class Bridge:
    """A straight way between two lattice poses of one configuration with block 1 half a cell off the
    lattice line: how a shape one block wide passes a gap a little wider than a block (a 0.30 m corridor
    at 5 cm cells: 2.5 cm a side), which no lattice pose fits."""

    config: Config
    a: tuple[int, int]              # (j, i) of the two lattice ends, on one row or column
    b: tuple[int, int]
    shift: tuple[float, float]      # block 1's offset from the lattice line while crossing (grid m)


class Lattice:
    """Clear masks, transitions and reachability of a set of shapes on one map (cached by shape)."""

    def __init__(self, occ: OccupancyMap, geometry: RobotGeometry, options: PlannerOptions) -> None:
        options.check()
        if occ.height * occ.width > MAX_PLAN_CELLS:
            raise PlanError(f"the map has {occ.width} x {occ.height} cells, more than the planner's "
                            f"{MAX_PLAN_CELLS} (crop it to the floor: mapfile.crop_to_free)")
        self.map = occ
        self.geometry = geometry
        self.options = options
        self.res = occ.resolution_m
        # The clearance is the only margin: lattice poses are square to the grid, so the body kernel is
        # exact, and a move to a 4-neighbour sweeps exactly the union of its two ends' bodies.
        self.margin = options.clearance_m
        self.kernels = KernelMaker(geometry, self.res, self.margin)
        r = self.kernels.radius
        self.r = r
        self.h, self.w = occ.height, occ.width
        blocked = (occ.state != FREE).astype(np.float64)
        self._padded = np.pad(blocked, r, constant_values=1.0)
        self.free = occ.state == FREE
        self._clear: dict[Config, BoolGrid] = {}
        self._trans: dict[tuple[Config, Config], BoolGrid] = {}
        self._bridges: dict[Config, list[Bridge]] = {}
        self.banned: set[tuple[Shape, Shape]] = set()
        # The exact start pose only has to be free of contact (the clearance is for the plan).
        self.contact_kernels = KernelMaker(geometry, self.res, 0.0)

    def clear(self, c: Config) -> BoolGrid:
        m = self._clear.get(c)
        if m is None:
            m = _correlate_any(self._padded, self.kernels.body(c.shape, c.quarter), self.r, self.h, self.w)
            m = ~m
            self._clear[c] = m
        return m

    def transition(self, a: Config, b: Config) -> BoolGrid:
        """Cells where the robot can go from a to b in place (reconfiguration or a quarter turn)."""
        key = (a, b) if (a.shape, a.quarter) <= (b.shape, b.quarter) else (b, a)
        m = self._trans.get(key)
        if m is None:
            if (a.shape, b.shape) in self.banned or (b.shape, a.shape) in self.banned:
                m = np.zeros((self.h, self.w), dtype=bool)
                self._trans[key] = m
                return m
            if a.quarter == b.quarter:
                k = self.kernels.reconfig_sweep(a.shape, b.shape, a.quarter)
            else:
                lo = a.quarter if (b.quarter - a.quarter) % 4 == 1 else b.quarter
                k = self.kernels.rotation_sweep(a.shape, lo)
            if k is None:
                m = np.zeros((self.h, self.w), dtype=bool)
            else:
                m = ~_correlate_any(self._padded, k, self.r, self.h, self.w) & self.clear(a) & self.clear(b)
            self._trans[key] = m
        return m

    def transition_cost_s(self, a: Config, b: Config) -> float:
        o = self.options
        if a.quarter != b.quarter:
            return (math.pi / 2.0) / o.turn_rate_rad_s + o.settle_s
        span = max(abs(math.radians(x - y)) for x, y in zip(a.shape, b.shape, strict=True))
        return span / o.hinge_rate_rad_s + o.settle_s

    def cover_kernel(self, c: Config) -> BoolGrid:
        return self.kernels.cover(c.shape, c.quarter)

    def bridges(self, c: Config) -> list[Bridge]:
        """The bridges of a configuration one block wide across a lane axis (the I shape along it):
        runs of poses half a cell off a row (column) that are clear and join two lattice poses of that
        row the lattice itself cannot join along it. The half-cell steps on and off are translations
        shorter than a block: they sweep the union of their ends' bodies, both checked."""
        cached = self._bridges.get(c)
        if cached is not None:
            return cached
        out: list[Bridge] = []
        cover = self.cover_kernel(c)
        block_cells = round(self.geometry.block_size_m / self.res)
        clear = self.clear(c)
        for axis in (0, 1):
            across = int((cover.any(axis=1) if axis == 0 else cover.any(axis=0)).sum())
            if across != block_cells:
                continue
            for sign in (1.0, -1.0):
                d = sign * self.res / 2.0
                shift = (0.0, d) if axis == 0 else (d, 0.0)
                body = self.kernels.body_shifted(c.shape, c.quarter, *shift)
                off = ~_correlate_any(self._padded, body, self.r, self.h, self.w)
                ports = off & clear
                lines_off = off if axis == 0 else off.T
                lines_port = ports if axis == 0 else ports.T
                lines_clear = clear if axis == 0 else clear.T
                for line, lo, hi in _all_runs(lines_off):
                    idx = np.flatnonzero(lines_port[line, lo:hi + 1]) + lo
                    for p, q in itertools.pairwise(idx.tolist()):
                        if q - p > 1 and not lines_clear[line, p:q + 1].all():
                            a, b = ((line, p), (line, q)) if axis == 0 else ((p, line), (q, line))
                            out.append(Bridge(c, a, b, shift))
        self._bridges[c] = out
        return out

    def cell_xy(self, j: int, i: int) -> tuple[float, float]:
        return ((i + 0.5) * self.res, (j + 0.5) * self.res)


def transitions_between(shapes: Sequence[Shape]) -> list[tuple[Shape, Shape]]:
    """Shape pairs the planner may change between directly: all pairs of a library of up to seven shapes
    (the tetrominoes), and in bigger libraries the pairs that differ in one hinge, plus every
    tetromino pair (so a bigger library never has fewer ways than the tetrominoes)."""
    out = []
    tetros = set(TETROMINOES.values())
    for i, a in enumerate(shapes):
        for b in shapes[i + 1:]:
            differ = sum(1 for x, y in zip(a, b, strict=True) if x != y)
            if len(shapes) <= 7 or differ == 1 or (a in tetros and b in tetros):
                out.append((a, b))
    return out


@dataclass
class Reach:
    configs: list[Config]
    reach: dict[Config, BoolGrid]
    edges: list[tuple[Config, Config]]


def reachable(lat: Lattice, shapes: Sequence[Shape], seeds: dict[Config, BoolGrid]) -> Reach:
    """Flood the lattice from the seed cells: translations within a clear mask, transitions between
    configurations where :meth:`Lattice.transition` allows them."""
    configs = [Config(s, q) for s in shapes for q in range(4)]
    edges: list[tuple[Config, Config]] = []
    for sa, sb in transitions_between(list(shapes)):
        for q in range(4):
            edges.append((Config(sa, q), Config(sb, q)))
    for sh in shapes:
        for q in range(4):
            edges.append((Config(sh, q), Config(sh, (q + 1) % 4)))
    labels: dict[Config, tuple[NDArray[np.int32], int]] = {}
    for c in configs:
        lab, n = ndimage.label(lat.clear(c))
        lab = lab.astype(np.int32)
        bridges = lat.bridges(c)
        if bridges:  # components a bridge joins are one
            lab = _merged(lab, n, [(int(lab[br.a]), int(lab[br.b])) for br in bridges])
        labels[c] = (lab, n)
    reach = {c: np.zeros((lat.h, lat.w), dtype=bool) for c in configs}
    done = {c: np.zeros(labels[c][1] + 1, dtype=bool) for c in configs}
    todo: deque[tuple[Config, BoolGrid]] = deque(
        (c, m & lat.clear(c)) for c, m in seeds.items() if c in reach)
    adj: dict[Config, list[Config]] = {c: [] for c in configs}
    for a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    while todo:
        c, seed = todo.popleft()
        lab, _ = labels[c]
        comps = np.unique(lab[seed])
        comps = comps[(comps > 0) & ~done[c][comps]]
        if comps.size == 0:
            continue
        done[c][comps] = True
        grown = np.isin(lab, comps)
        reach[c] |= grown
        for b in adj[c]:
            t = lat.transition(c, b) & grown
            if t.any():
                todo.append((b, t))
    return Reach(configs, reach, edges)


def _merged(lab: NDArray[np.int32], n: int, pairs: list[tuple[int, int]]) -> NDArray[np.int32]:
    """Component labels with each pair of components made one (union-find)."""
    root = list(range(n + 1))

    def find(x: int) -> int:
        while root[x] != x:
            x = root[x]
        return x

    for a, b in pairs:
        ra, rb = find(a), find(b)
        if ra != rb:
            root[max(ra, rb)] = min(ra, rb)
    return np.array([find(x) for x in range(n + 1)], dtype=np.int32)[lab]


def covered_by(lat: Lattice, reach: Reach) -> BoolGrid:
    out = np.zeros((lat.h, lat.w), dtype=bool)
    for c in reach.configs:
        m = reach.reach[c]
        if m.any():
            out |= _dilate(m, lat.cover_kernel(c), lat.r)
            for br in lat.bridges(c):
                if m[br.a] and m[br.b]:
                    _paint(out, bridge_cover(lat, br))
    return out & lat.free


def bridge_cover(lat: Lattice, br: Bridge) -> tuple[int, int, BoolGrid]:
    """What crossing a bridge covers (a window of the map, as edges.RectChecker.cover)."""
    half = lat.geometry.block_size_m / 2.0
    blocks = lat.geometry.blocks(br.config.shape, br.config.heading_rad)[:, :2]
    a, b = lat.cell_xy(*br.a), lat.cell_xy(*br.b)
    sa = (a[0] + br.shift[0], a[1] + br.shift[1])
    sb = (b[0] + br.shift[0], b[1] + br.shift[1])
    return RectChecker(lat.free, lat.res, lat.options.clearance_m).cover(swept_rects(blocks, half, sa, sb))


def _paint(out: BoolGrid, window: tuple[int, int, BoolGrid]) -> None:
    j0, i0, m = window
    out[j0:j0 + m.shape[0], i0:i0 + m.shape[1]] |= m


# ------------------------------------------------------------------------------------ the lanes


@dataclass
class Lane:
    config: Config
    axis: int          # 0: along x (a row), 1: along y (a column)
    line: int          # the row (axis 0) or column (axis 1) index
    lo: int            # first and last cell along the line (inclusive)
    hi: int

    def cells(self) -> list[tuple[int, int]]:
        """From lo to hi (a lane with lo > hi is swept backwards)."""
        step = 1 if self.hi >= self.lo else -1
        if self.axis == 0:
            return [(self.line, i) for i in range(self.lo, self.hi + step, step)]
        return [(j, self.line) for j in range(self.lo, self.hi + step, step)]


def _all_runs(mask: NDArray[np.bool_]) -> list[tuple[int, int, int]]:
    """(row, first, last) of every run of True cells along the rows of a 2D mask, row by row."""
    z = np.zeros((mask.shape[0], 1), dtype=np.int8)
    d = np.diff(np.concatenate((z, mask.astype(np.int8), z), axis=1), axis=1)
    rs, starts = np.nonzero(d == 1)   # both in row-major order: the k-th start goes with the k-th end
    _, ends = np.nonzero(d == -1)
    return list(zip(rs.tolist(), starts.tolist(), (ends - 1).tolist(), strict=True))


class _LaneSet:
    """Every candidate lane of some configurations, with vectorised gains over a target mask.

    A lane's swept cells are approximated row by row of the cover kernel by one interval (exact for the
    kernels' rows without gaps, which is all but a few shapes); gains are counted with prefix sums."""

    def __init__(self, lat: Lattice, reach: Reach, configs: Iterable[Config]) -> None:
        self.lat = lat
        self.lanes: list[Lane] = []
        rows: list[tuple[int, int, int, int, int]] = []  # (kernel id, axis, line, lo, hi)
        self.kernel_rows: list[NDArray[np.int64]] = []    # per kernel id: (K, 3) of (offset, lo, hi)
        kid: dict[tuple[Config, int], int] = {}
        r = lat.r
        for c in configs:
            m = reach.reach[c]
            if not m.any():
                continue
            cov = lat.cover_kernel(c)
            for axis in (0, 1):
                k = cov if axis == 0 else cov.T  # in (perpendicular offset, along offset) order
                spec = []
                for off in range(-r, r + 1):
                    row = np.flatnonzero(k[off + r])
                    if row.size:
                        spec.append((off, int(row[0]) - r, int(row[-1]) - r))
                kid[(c, axis)] = len(self.kernel_rows)
                self.kernel_rows.append(np.array(spec, dtype=np.int64))
                lines = m if axis == 0 else m.T
                for line, lo, hi in _all_runs(lines):
                    self.lanes.append(Lane(c, axis, line, lo, hi))
                    rows.append((kid[(c, axis)], axis, line, lo, hi))
        self.table = np.array(rows, dtype=np.int64).reshape(-1, 5)

    def ends(self, graph: _Graph) -> NDArray[np.int64]:
        """Graph nodes of both ends of every lane (computed once)."""
        cached: NDArray[np.int64] | None = getattr(self, "_ends", None)
        if cached is None:
            cached = np.zeros((len(self.lanes), 2), dtype=np.int64)
            for k, ln in enumerate(self.lanes):
                cells = ln.cells()
                cached[k, 0] = graph.node(ln.config, *cells[0])
                cached[k, 1] = graph.node(ln.config, *cells[-1])
            self._ends = cached
        return cached

    def gains(self, target: BoolGrid) -> NDArray[np.float64]:
        """New target cells each whole lane would sweep (interval approximation)."""
        out = np.zeros(len(self.lanes))
        if not len(self.lanes):
            return out
        # prefix sums along x (for axis-0 lanes) and along y (axis-1), padded for out-of-range offsets.
        pad = self.lat.r + 1
        t = np.pad(target.astype(np.int32), pad)
        px = np.concatenate((np.zeros((t.shape[0], 1), np.int32), np.cumsum(t, axis=1)), axis=1)
        py = np.concatenate((np.zeros((t.shape[1], 1), np.int32), np.cumsum(t.T, axis=1)), axis=1)
        for k, spec in enumerate(self.kernel_rows):
            sel = np.flatnonzero(self.table[:, 0] == k)
            if sel.size == 0:
                continue
            axis = int(self.table[sel[0], 1])
            pref = px if axis == 0 else py
            line = self.table[sel, 2][:, None] + spec[None, :, 0] + pad
            lo = self.table[sel, 3][:, None] + spec[None, :, 1] + pad
            hi = self.table[sel, 4][:, None] + spec[None, :, 2] + pad
            lo = np.clip(lo, 0, pref.shape[1] - 1)
            hi = np.clip(hi + 1, 0, pref.shape[1] - 1)
            out[sel] = (pref[line, hi] - pref[line, lo]).sum(axis=1)
        return out

    def trim(self, lane: Lane, target: BoolGrid) -> Lane | None:
        """The part of a lane from the first to the last pose that covers a target cell."""
        lane = _sorted(lane)
        k = self.lat.cover_kernel(lane.config)
        r = self.lat.r
        n = lane.hi - lane.lo + 1
        # the target around the lane, rows across it: t[a, b] = target at (line + a - r, lo + b - r)
        t = _window(target if lane.axis == 0 else target.T, lane.line - r, lane.lo - r, 2 * r + 1, n + 2 * r)
        kk = k if lane.axis == 0 else k.T
        useful = np.zeros(n, dtype=bool)  # poses whose footprint holds a target cell
        for a, b in zip(*np.nonzero(kk), strict=True):
            useful |= t[a, b:b + n]
        idx = np.flatnonzero(useful)
        if idx.size == 0:
            return None
        return Lane(lane.config, lane.axis, lane.line, lane.lo + int(idx[0]), lane.lo + int(idx[-1]))


def _window(grid: BoolGrid, j0: int, i0: int, h: int, w: int) -> BoolGrid:
    """grid[j0:j0 + h, i0:i0 + w], False outside the grid."""
    out = np.zeros((h, w), dtype=bool)
    gh, gw = grid.shape
    a0, a1 = max(j0, 0), min(j0 + h, gh)
    b0, b1 = max(i0, 0), min(i0 + w, gw)
    if a0 < a1 and b0 < b1:
        out[a0 - j0:a1 - j0, b0 - i0:b1 - i0] = grid[a0:a1, b0:b1]
    return out


def _stamp(lat: Lattice, c: Config, jj: NDArray[np.int64], ii: NDArray[np.int64], out: BoolGrid) -> None:
    """Marks in ``out`` the cells the poses (jj, ii) of configuration c cover (free or not)."""
    dj, di = np.nonzero(lat.cover_kernel(c))
    y = (jj[:, None] + dj[None, :] - lat.r).ravel()
    x = (ii[:, None] + di[None, :] - lat.r).ravel()
    ok = (y >= 0) & (y < lat.h) & (x >= 0) & (x < lat.w)
    out[y[ok], x[ok]] = True


def _lane_cover(lat: Lattice, lane: Lane) -> BoolGrid:
    lane = _sorted(lane)
    along = np.arange(lane.lo, lane.hi + 1)
    across = np.full(along.size, lane.line)
    out = np.zeros((lat.h, lat.w), dtype=bool)
    if lane.axis == 0:
        _stamp(lat, lane.config, across, along, out)
    else:
        _stamp(lat, lane.config, along, across, out)
    return out & lat.free


# ------------------------------------------------------------------------------ travel and order


#: Inside a region where a transition is clear, the graph keeps it on every third cell of each axis
#: (a shape change or a turn at most a cell or two from the best place); on the region's border, and so
#: in every narrow place, on every cell. A fifth of the edges on an open floor.
TRANSITION_STRIDE = 3


def _thin(t: BoolGrid) -> BoolGrid:
    if not t.any():
        return t
    inner = ndimage.binary_erosion(t, structure=np.ones((3, 3), dtype=bool))
    jj, ii = np.ogrid[: t.shape[0], : t.shape[1]]
    on_grid = (jj % TRANSITION_STRIDE == 0) & (ii % TRANSITION_STRIDE == 0)
    return np.asarray(t & (~inner | on_grid))


class _Graph:
    """The reachable lattice as one graph, node = (configuration, cell), for shortest times. Moves are
    between 4-neighbours (each sweeps the union of its two ends' bodies), transitions in place."""

    def __init__(self, lat: Lattice, reach: Reach, configs: Sequence[Config]) -> None:
        self.lat = lat
        self.configs = [c for c in configs if reach.reach[c].any()]
        self.cindex = {c: k for k, c in enumerate(self.configs)}
        n_cells = lat.h * lat.w
        self.n_cells = n_cells
        cell_s = lat.res / lat.options.speed_m_s
        # Compressed numbering: only reachable (config, cell) pairs are nodes.
        full = np.full(len(self.configs) * n_cells, -1, dtype=np.int32)
        flat = np.concatenate([reach.reach[c].reshape(-1) for c in self.configs]) if self.configs else \
            np.zeros(0, bool)
        self.full_of = np.flatnonzero(flat)
        full[self.full_of] = np.arange(self.full_of.size, dtype=np.int32)
        self.node_of = full
        self.full_of = self.full_of.astype(np.int32)
        self.bridge_at: dict[tuple[int, int], Bridge] = {}
        # Edges by configuration: the moves between 4-neighbours, the transitions (thinned, _thin) to
        # other configurations, the bridges. Counted first, then written straight into the CSR arrays
        # (a big floor has tens of millions of edges: no COO copy of them).
        in_lib = set(self.configs)
        touching: dict[Config, list[tuple[Config, Config]]] = {c: [] for c in self.configs}
        for ea, eb in reach.edges:
            if ea in in_lib and eb in in_lib:
                touching[ea].append((ea, eb))
                touching[eb].append((ea, eb))
        thin: dict[tuple[Config, Config], NDArray[np.int64]] = {}
        for ea, eb in {e for es in touching.values() for e in es}:
            t = _thin(lat.transition(ea, eb) & reach.reach[ea] & reach.reach[eb])
            thin[(ea, eb)] = np.flatnonzero(t.reshape(-1))
        bridges = {c: [br for br in lat.bridges(c) if reach.reach[c][br.a] and reach.reach[c][br.b]]
                   for c in self.configs}
        n = self.full_of.size
        sizes = np.zeros(len(self.configs), dtype=np.int64)
        for k, c in enumerate(self.configs):
            m = reach.reach[c]
            sizes[k] = 2 * (int((m[:, :-1] & m[:, 1:]).sum()) + int((m[:-1, :] & m[1:, :]).sum()))
            sizes[k] += sum(thin[e].size for e in touching[c]) + 2 * len(bridges[c])
        nnz = int(sizes.sum())
        indices = np.empty(nnz, dtype=np.int32)
        data = np.empty(nnz, dtype=np.float64)
        indptr = np.zeros(n + 1, dtype=np.int64)
        idx = np.arange(n_cells).reshape(lat.h, lat.w)
        at = 0
        for k, c in enumerate(self.configs):
            m = reach.reach[c]
            base = k * n_cells
            src: list[NDArray[np.int32]] = []
            dst: list[NDArray[np.int32]] = []
            val: list[NDArray[np.float64]] = []
            for dj, di in ((0, 1), (1, 0)):
                ok = m[: lat.h - dj, : lat.w - di] & m[dj:, di:]
                ia = full[idx[: lat.h - dj, : lat.w - di][ok] + base]
                ib = full[idx[dj:, di:][ok] + base]
                src += [ia, ib]
                dst += [ib, ia]
                val += [np.full(ia.size, cell_s)] * 2
            for ea, eb in touching[c]:
                cells = thin[(ea, eb)]
                other = eb if ea == c else ea
                src.append(full[cells + base])
                dst.append(full[cells + self.cindex[other] * n_cells])
                val.append(np.full(cells.size, lat.transition_cost_s(ea, eb)))
            for br in bridges[c]:  # a straight crossing half a cell off the lattice (Lattice.bridges)
                na, nb = self.node(c, *br.a), self.node(c, *br.b)
                span = abs(br.a[0] - br.b[0]) + abs(br.a[1] - br.b[1]) + 1  # + the steps off and on
                src.append(np.array([na, nb], dtype=np.int32))
                dst.append(np.array([nb, na], dtype=np.int32))
                val.append(np.full(2, span * cell_s))
                self.bridge_at[(na, nb)] = self.bridge_at[(nb, na)] = br
            if not src:
                continue
            s_ = np.concatenate(src)
            order = np.argsort(s_, kind="stable")
            count = s_.size
            indices[at:at + count] = np.concatenate(dst)[order]
            data[at:at + count] = np.concatenate(val)[order]
            first = int(np.searchsorted(self.full_of, base))  # this configuration's nodes: contiguous
            last = int(np.searchsorted(self.full_of, base + n_cells))
            indptr[1 + first:1 + last] += np.bincount(s_ - first, minlength=last - first)
            at += count
        assert at == nnz
        np.cumsum(indptr, out=indptr)
        self.matrix = csr_matrix((data, indices, indptr), shape=(n, n))

    def node(self, c: Config, j: int, i: int) -> int:
        n = int(self.node_of[self.cindex[c] * self.n_cells + j * self.lat.w + i])
        if n < 0:
            raise PlanError("internal: a pose that is not reachable")
        return n

    def nodes_of(self, c: Config, j: NDArray[np.int64], i: NDArray[np.int64]) -> NDArray[np.int64]:
        return np.asarray(self.node_of[self.cindex[c] * self.n_cells + j * self.lat.w + i])

    def unpack(self, node: int) -> tuple[Config, int, int]:
        k, cell = divmod(int(self.full_of[int(node)]), self.n_cells)
        j, i = divmod(cell, self.lat.w)
        return self.configs[k], j, i

    def from_node(self, src: int, limit_s: float = np.inf) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
        """Shortest times from ``src`` (inf beyond ``limit_s``). The matrix holds both directions of
        every edge, so the directed search gives the same as an undirected one without converting it."""
        d, pred = dijkstra(self.matrix, directed=True, indices=src, return_predecessors=True, limit=limit_s)
        return d, pred

    def path(self, pred: NDArray[np.int32], src: int, dst: int) -> list[int]:
        out = [dst]
        while out[-1] != src:
            p = int(pred[out[-1]])
            if p < 0:
                raise PlanError("internal: no lattice path between two reachable poses")
            out.append(p)
        return out[::-1]


def _pose_cover(lat: Lattice, poses: list[tuple[Config, int, int]]) -> BoolGrid:
    by_config: dict[Config, list[tuple[int, int]]] = {}
    for c, j, i in poses:
        by_config.setdefault(c, []).append((j, i))
    out = np.zeros((lat.h, lat.w), dtype=bool)
    for c, cells in by_config.items():
        a = np.array(cells, dtype=np.int64)
        _stamp(lat, c, a[:, 0], a[:, 1], out)
    return out & lat.free


#: Travel searches look this far (s) first; only when no lane is worth it within, the whole lattice.
TRAVEL_LIMIT_S = 30.0


@dataclass
class Tour:
    legs: list[tuple[Lane, list[int]]]   # (lane in sweep direction, travel nodes to its start)
    end: int                             # the graph node where the last lane ends
    remaining: BoolGrid                  # target cells the tour leaves


def _travel_cover(lat: Lattice, graph: _Graph, nodes: list[int]) -> BoolGrid:
    out = _pose_cover(lat, [graph.unpack(n) for n in nodes])
    for a, b in itertools.pairwise(nodes):
        br = graph.bridge_at.get((a, b))
        if br is not None:
            _paint(out, bridge_cover(lat, br))
    return out & lat.free


def greedy_tour(lat: Lattice, graph: _Graph, ls: _LaneSet, target: BoolGrid, start: int,
                allowed: NDArray[np.bool_] | None = None) -> Tour:
    """From where the robot is, again and again the lane with the most new target cells per second of
    travel to it plus sweeping it; travel is the lattice's shortest time (transitions included) and what
    the travel itself covers is counted too. ``allowed`` restricts the lanes (a boustrophedon's lines)."""
    o = lat.options
    remaining = target.copy()
    total = int(target.sum())
    out: list[tuple[Lane, list[int]]] = []
    if total == 0 or not ls.lanes:
        return Tour(out, start, remaining)
    cell_s = lat.res / o.speed_m_s
    tab = ls.table
    ends = ls.ends(graph)
    lengths = (tab[:, 4] - tab[:, 3] + 1) * cell_s
    ok = np.ones(len(ls.lanes), dtype=bool) if allowed is None else allowed
    cur = start
    while remaining.sum() > (1.0 - o.target_fraction) * total:
        gains = ls.gains(remaining)
        gains[~ok] = 0.0
        if not (gains > 0).any():
            break
        best: tuple[float, Lane, list[int]] | None = None
        for limit in (TRAVEL_LIMIT_S, np.inf):
            d, pred = graph.from_node(cur, limit)
            travel = np.minimum(d[ends[:, 0]], d[ends[:, 1]])
            score = np.where(np.isfinite(travel) & (gains > 0), gains / (travel + lengths + 1.0), -1.0)
            order = np.argsort(-score)[:25]
            for k in order:
                if score[k] <= 0:
                    break
                t = ls.trim(ls.lanes[k], remaining)
                if t is None:
                    continue
                cells = t.cells()
                a = graph.node(t.config, *cells[0])
                b = graph.node(t.config, *cells[-1])
                if d[b] < d[a]:
                    a, b = b, a
                if not np.isfinite(d[a]):
                    continue
                new = int((_lane_cover(lat, t) & remaining).sum())
                sc = new / (d[a] + len(cells) * cell_s + 1.0)
                if new > 0 and (best is None or sc > best[0]):
                    best = (sc, t, [a, b])
            if best is not None and best[0] >= o.min_rate_cells_s:
                break
        if best is None or best[0] < o.min_rate_cells_s:
            break
        _, lane, (a, b) = best
        travel_nodes = graph.path(pred, cur, a)
        if graph.unpack(a)[1:] != lane.cells()[0]:
            lane = Lane(lane.config, lane.axis, lane.line, lane.hi, lane.lo)  # reversed sweep
        swept = _lane_cover(lat, _sorted(lane))
        travel_cover = _travel_cover(lat, graph, travel_nodes)
        remaining &= ~(swept | travel_cover)
        out.append((lane, travel_nodes))
        cur = b
    return Tour(out, cur, remaining)


def _boustrophedon_lanes(lat: Lattice, ls: _LaneSet, reach: Reach,
                         ) -> list[tuple[str, NDArray[np.bool_]]]:
    """Per lane direction, the lanes of a boustrophedon: the configuration whose swept width across
    that direction is the widest (the I shape sideways: four blocks, 1 m), on lines one swath apart
    from its first reachable line, and its last line."""
    out = []
    for axis in (0, 1):
        best: tuple[int, int, Config] | None = None
        for c in reach.configs:
            m = reach.reach[c]
            if not m.any():
                continue
            cov = lat.cover_kernel(c)
            width = int((cov.any(axis=1) if axis == 0 else cov.any(axis=0)).sum())  # rows / columns
            key = (width, int(m.sum()), c)
            if best is None or key[:2] > best[:2]:
                best = key
        if best is None:
            continue
        width, _, c = best
        m = reach.reach[c]
        lines = np.flatnonzero(m.any(axis=1) if axis == 0 else m.any(axis=0))
        # The first lane is nudged a cell toward the wall where the clearance allows (.edges): the
        # next lines are one swath from where its cover then ends.
        first, last = int(lines[0]), int(lines[-1])
        phase = first - 1 if nudge_shift(lat.res, lat.options.clearance_m) is not None else first
        chosen = {first, last} | set(range(phase + width, last, max(1, width)))
        tab = ls.table
        cfg_ok = np.array([ln.config == c for ln in ls.lanes], dtype=bool)
        allowed = cfg_ok & (tab[:, 1] == axis) & np.isin(tab[:, 2], sorted(chosen))
        if allowed.any():
            name = f"boustrophedon {'x' if axis == 0 else 'y'} {list(c.shape)} q{c.quarter} {width} cells"
            out.append((name, allowed))
    return out


def _nudged(lat: Lattice, graph: _Graph, tour: list[tuple[Lane, list[int]]], already: BoolGrid,
            ) -> tuple[list[Nudge | None], NDArray[np.int32]]:
    """The tour's lanes moved off the lattice toward the walls where that covers more (:mod:`.edges`),
    and per cell how many of the plan's items (lanes, travels, what was covered before) cover it."""
    checker = RectChecker(lat.free, lat.res, lat.options.clearance_m)
    half = lat.geometry.block_size_m / 2.0
    count = already.astype(np.int32)
    for _, travel in tour:
        count += _travel_cover(lat, graph, travel).astype(np.int32)
    lanes: list[LaneGeometry] = []
    for lane, _ in tour:
        cells = lane.cells()
        blocks = lat.geometry.blocks(lane.config.shape, lane.config.heading_rad)[:, :2]
        a, b = lat.cell_xy(*cells[0]), lat.cell_xy(*cells[-1])
        sign = 1.0 if lane.hi >= lane.lo else -1.0
        along = (sign, 0.0) if lane.axis == 0 else (0.0, sign)
        cover = checker.cover(swept_rects(blocks, half, a, b))
        j0, i0, m = cover
        count[j0:j0 + m.shape[0], i0:i0 + m.shape[1]] += m.astype(np.int32)
        lanes.append(LaneGeometry(blocks, a, b, along, cover))
    return nudge_lanes(lanes, count, checker, half)


def _sorted(lane: Lane) -> Lane:
    return lane if lane.lo <= lane.hi else Lane(lane.config, lane.axis, lane.line, lane.hi, lane.lo)


# ------------------------------------------------------------------------------------ the steps


def _straight_clear(mask: BoolGrid, a: tuple[int, int], b: tuple[int, int]) -> bool:
    """The axis-parallel segment a-b (cell indices) runs over clear cells only."""
    (j0, i0), (j1, i1) = a, b
    if j0 == j1:
        lo, hi = sorted((i0, i1))
        return bool(mask[j0, lo:hi + 1].all())
    if i0 == i1:
        lo, hi = sorted((j0, j1))
        return bool(mask[lo:hi + 1, i0].all())
    return False


def _smooth(cells: list[tuple[int, int]], mask: BoolGrid) -> list[tuple[int, int]]:
    """A 4-connected cell path as few axis-parallel segments: from each corner, the furthest later cell
    reachable by one straight segment or by an L (two segments) over clear cells."""
    if len(cells) <= 2:
        return cells
    out = [cells[0]]
    k = 0
    n = len(cells)
    while k < n - 1:
        a = cells[k]
        step: list[tuple[int, int]] = [cells[k + 1]]
        for m in range(n - 1, k, -1):
            b = cells[m]
            if _straight_clear(mask, a, b):
                step = [b]
                break
            c1, c2 = (a[0], b[1]), (b[0], a[1])
            if _straight_clear(mask, a, c1) and _straight_clear(mask, c1, b):
                step = [c1, b]
                break
            if _straight_clear(mask, a, c2) and _straight_clear(mask, c2, b):
                step = [c2, b]
                break
        out.extend(step)
        k = cells.index(step[-1], k + 1)
    return out


class _StepWriter:
    def __init__(self, lat: Lattice, occ: OccupancyMap) -> None:
        self.lat = lat
        self.occ = occ
        self.steps: list[Step] = []
        self.poses: list[tuple[Config, int, int]] = []
        self.extra_cover = np.zeros((lat.h, lat.w), dtype=bool)  # off the lattice: bridges

    def world(self, j: int, i: int, quarter: int) -> tuple[float, float, float]:
        gx, gy = self.lat.cell_xy(j, i)
        return self.occ.grid_to_world(gx, gy, quarter * math.pi / 2.0)

    def move(self, c: Config, cells: list[tuple[int, int]], purpose: str, mask: BoolGrid) -> None:
        pts = _smooth(cells, mask) if purpose == "travel" else [cells[0], cells[-1]]
        o = self.lat.options
        for a, b in itertools.pairwise(pts):
            x, y, hd = self.world(b[0], b[1], c.quarter)
            dist = math.hypot(b[0] - a[0], b[1] - a[1]) * self.lat.res
            self.steps.append(Step("move", x, y, hd, c.shape, purpose, dist / o.speed_m_s))
        self.poses.extend((c, j, i) for j, i in cells)

    def bridge(self, br: Bridge, a: tuple[int, int], b: tuple[int, int]) -> None:
        """Across a bridge from lattice cell a to b: half a cell sideways, along, and back."""
        ax, ay = self.lat.cell_xy(*a)
        bx, by = self.lat.cell_xy(*b)
        dx, dy = br.shift
        c = br.config
        o = self.lat.options
        prev = (ax, ay)
        for x, y in ((ax + dx, ay + dy), (bx + dx, by + dy), (bx, by)):
            wx, wy, hd = self.occ.grid_to_world(x, y, c.heading_rad)
            dist = math.hypot(x - prev[0], y - prev[1])
            self.steps.append(Step("move", wx, wy, hd, c.shape, "travel", dist / o.speed_m_s))
            prev = (x, y)
        self.poses.append((c, *b))
        _paint(self.extra_cover, bridge_cover(self.lat, br))

    def nudged_lane(self, c: Config, cells: list[tuple[int, int]], nudge: Nudge) -> None:
        """A lane off the lattice: from its first lattice pose to the nudged start, the lane, and back to
        its last lattice pose (where the next travel begins)."""
        sx, sy = self.lat.cell_xy(*cells[0])
        ex, ey = self.lat.cell_xy(*cells[-1])
        prev = (sx, sy)
        o = self.lat.options
        for x, y, purpose in ((sx + nudge.start[0], sy + nudge.start[1], "travel"),
                              (ex + nudge.end[0], ey + nudge.end[1], "lane"), (ex, ey, "travel")):
            dist = math.hypot(x - prev[0], y - prev[1])
            if dist < 1e-6:
                continue
            wx, wy, hd = self.occ.grid_to_world(x, y, c.heading_rad)
            self.steps.append(Step("move", wx, wy, hd, c.shape, purpose, dist / o.speed_m_s))
            prev = (x, y)
        self.poses.append((c, *cells[-1]))

    def transition(self, a: Config, b: Config, j: int, i: int, purpose: str = "travel") -> None:
        x, y, hd = self.world(j, i, b.quarter)
        kind = "rotate" if a.quarter != b.quarter else "reconfigure"
        self.steps.append(Step(kind, x, y, hd, b.shape, purpose, self.lat.transition_cost_s(a, b)))
        self.poses.append((b, j, i))

    def nodes(self, graph: _Graph, nodes: list[int], purpose: str = "travel") -> None:
        """Lattice nodes as steps: runs in one configuration become moves, changes transitions."""
        run: list[tuple[int, int]] = []
        run_c: Config | None = None
        prev: int | None = None
        for n in nodes:
            c, j, i = graph.unpack(n)
            br = graph.bridge_at.get((prev, n)) if prev is not None else None
            prev = n
            if br is not None and run_c is not None:
                if len(run) > 1:
                    self.move(run_c, run, purpose, graph_mask(graph, run_c))
                self.bridge(br, run[-1], (j, i))
                run = [(j, i)]
                continue
            if run_c is None or c == run_c:
                run.append((j, i))
                run_c = c
                continue
            if len(run) > 1:
                self.move(run_c, run, purpose, graph_mask(graph, run_c))
            self.transition(run_c, c, j, i, purpose)
            run, run_c = [(j, i)], c
        if run_c is not None and len(run) > 1:
            self.move(run_c, run, purpose, graph_mask(graph, run_c))


def graph_mask(graph: _Graph, c: Config) -> BoolGrid:
    return graph_masks_cache(graph)[c]


def graph_masks_cache(graph: _Graph) -> dict[Config, BoolGrid]:
    cache: dict[Config, BoolGrid] | None = getattr(graph, "_masks", None)
    if cache is None:
        cache = {}
        setattr(graph, "_masks", cache)  # noqa: B010
    return cache


# ---------------------------------------------------------------------------------- entry point


@dataclass(frozen=True)
class Start:
    """Block 1's pose in the world frame of the map and the robot's present shape."""

    x_m: float
    y_m: float
    heading_rad: float
    shape_deg: Shape = (0.0, 0.0, 0.0)


class Planner:
    """Plans coverage on one map; keeps its kernels and clear masks between calls (re-planning)."""

    def __init__(self, occ: OccupancyMap, geometry: RobotGeometry | None = None,
                 options: PlannerOptions | None = None,
                 progress: Callable[[str], None] | None = None, targets: BoolGrid | None = None) -> None:
        """``progress`` is told, in a few words, each stage of planning as it starts (for a big floor
        that takes a while). ``targets``: the only cells to clean (the zones; default all)."""
        self.progress = progress or (lambda _msg: None)
        self.targets = targets
        self.map = occ
        self.geometry = geometry or RobotGeometry()
        self.options = options or PlannerOptions()
        self.lattice = Lattice(occ, self.geometry, self.options)
        # the last start's way onto the lattice (the libraries of one plan() share it)
        self._entry_cache: tuple[Any, Any] | None = None

    def ban(self, a_deg: Sequence[float], b_deg: Sequence[float]) -> None:
        """Never plan the change between these two shapes again (the robot refused it)."""
        lat = self.lattice
        a, b = self.snap(a_deg), self.snap(b_deg)
        lat.banned.add((a, b))
        for key in [k for k in lat._trans if {k[0].shape, k[1].shape} == {a, b}]:
            del lat._trans[key]

    def snap(self, theta_deg: Sequence[float], within_deg: float = 3.0) -> Shape:
        """A measured shape as the library shape it is within ``within_deg`` of (else as measured)."""
        shape = tuple(float(v) for v in theta_deg)
        for s in union_library(self.geometry):
            if max(abs(a - b) for a, b in zip(s, shape, strict=True)) <= within_deg:
                return s
        return shape  # type: ignore[return-value]

    def plan(self, start: Start, mode: str = "any", covered: BoolGrid | None = None,
             escape: bool = False) -> Plan:
        """A plan from ``start`` for the ``mode``'s library, leaving out cells in ``covered``. With
        ``escape`` (re-planning after the robot went astray) a start that touches an obstacle is
        accepted: the plan's first move takes block 1 to the nearest cell it can work from.

        The greedy tour is short-sighted (a cheap shape change can lure it into a worse tour), so a
        library is also planned restricted to the smaller modes it contains (``any`` -> tetrominoes, I,
        O; ``tetrominoes`` -> I, O) and the best plan is kept: the most coverage (to 0.5 %), then the
        shortest time. The library itself is also planned as boustrophedons of its widest swath along
        either axis (the I shape sideways: 1 m), whose leftovers the greedy tour fills; the smaller
        modes get the greedy tour alone (their widest swath is in the library)."""
        t0 = time.perf_counter()
        subs = {"any": ["any", "tetrominoes", "I", "O"], "tetrominoes": ["tetrominoes", "I", "O"]}
        best: Plan | None = None
        error: PlanError | None = None
        for sub in subs.get(mode, [mode]):
            try:
                cand = self._plan_library(start, mode, shape_library(sub, self.geometry), covered, escape,
                                          sweeps=sub == mode)
            except PlanError as exc:
                error = error or exc
                if sub == mode and not isinstance(exc, _NoEntry):
                    raise
                continue
            if best is None or _better(cand, best):
                cand.stats["library"] = sub
                best = cand
        if best is None:
            assert error is not None
            raise error
        best.planning_s = time.perf_counter() - t0
        return best

    def _plan_library(self, start: Start, mode: str, lib: list[Shape], covered: BoolGrid | None,
                      escape: bool, sweeps: bool = True) -> Plan:
        t0 = time.perf_counter()
        lat = self.lattice
        occ = self.map
        union = union_library(self.geometry)
        key = (start, escape)
        if self._entry_cache is None or self._entry_cache[0] != key:
            self._entry_cache = (key, self._entry(start, union, escape))
        head, entry = self._entry_cache[1]
        self.progress(f"{len(lib)} shape(s): what every shape can reach from the start")
        sj, si, q0, start_steps = head
        # Reachable by some shape (union library) and by this mode's library, from the same entry.
        seeds_union = {Config(s, q0): _cell_mask(lat, sj, si) for s in entry}
        reach_union = reachable(lat, union, seeds_union)
        entry_mode = [s for s in entry if s in lib]
        if not entry_mode:
            raise _NoEntry(
                f"from the start, the robot cannot take any shape of the {mode!r} library "
                f"({', '.join(str(list(s)) for s in lib)}) without touching an obstacle")
        seeds_mode = {Config(s, q0): _cell_mask(lat, sj, si) for s in entry_mode}
        reach_mode = reachable(lat, lib, seeds_mode)
        reachable_any = covered_by(lat, reach_union)
        reachable_mode = covered_by(lat, reach_mode)
        already = np.zeros_like(lat.free) if covered is None else covered.copy()
        target = reachable_mode & ~already
        if self.targets is not None:
            target &= self.targets
        configs = [c for c in reach_mode.configs if reach_mode.reach[c].any()]
        graph = _Graph(lat, reach_mode, configs)
        masks = graph_masks_cache(graph)
        for c in configs:
            masks[c] = reach_mode.reach[c]
        first = _first_config(self._start_shape, entry_mode, q0)
        cur = graph.node(first, sj, si)
        lanes = _LaneSet(lat, reach_mode, configs)
        regions, _ = ndimage.label(lat.free)
        # Candidate tours: the greedy one, and for each lane direction a boustrophedon of the widest
        # swath (its lanes first, then the greedy fills what it left); the best is kept.
        say = self.progress
        say(f"{len(lib)} shape(s): {len(configs)} configurations, {graph.full_of.size} poses, "
            f"{len(lanes.lanes)} lanes; the greedy tour")
        tours = [("greedy", greedy_tour(lat, graph, lanes, target, cur))]
        for name, allowed in _boustrophedon_lanes(lat, lanes, reach_mode) if sweeps else []:
            say(f"{len(lib)} shape(s): the {name}")
            sweep = greedy_tour(lat, graph, lanes, target, cur, allowed)
            rest = greedy_tour(lat, graph, lanes, sweep.remaining, sweep.end)
            tours.append((name, Tour(sweep.legs + rest.legs, rest.end, rest.remaining)))
        best: Plan | None = None
        for name, tour in tours:
            writer = _StepWriter(lat, occ)
            writer.steps.extend(start_steps)
            if first.shape != self._start_shape:
                x, y, hd = writer.world(sj, si, q0)
                span = max(abs(math.radians(a - b)) for a, b in zip(first.shape, self._start_shape,
                                                                    strict=True))
                o = self.options
                writer.steps.append(Step("reconfigure", x, y, hd, first.shape, "start",
                                         span / o.hinge_rate_rad_s + o.settle_s))
            writer.poses.append((first, sj, si))
            nudges, counts = _nudged(lat, graph, tour.legs, already)
            for (lane, travel), nudge in zip(tour.legs, nudges, strict=True):
                writer.nodes(graph, travel)
                cells = lane.cells()
                if nudge is not None:
                    writer.nudged_lane(lane.config, cells, nudge)
                elif len(cells) > 1:
                    writer.move(lane.config, cells, "lane", reach_mode.reach[lane.config])
            predicted = counts > 0
            predicted |= _pose_cover(lat, writer.poses) | writer.extra_cover
            predicted &= lat.free
            predicted |= already & lat.free
            cand = Plan(steps=writer.steps, mode=mode, reachable_any=reachable_any,
                        reachable_mode=reachable_mode, predicted_covered=predicted, free=lat.free.copy(),
                        cell_area_m2=occ.cell_area_m2, planning_s=time.perf_counter() - t0,
                        regions=regions.astype(np.int32),
                        stats={"lanes": len(tour.legs), "library_shapes": len(lib), "tour": name,
                               "nudged_lanes": sum(1 for n in nudges if n is not None)})
            if best is None or _better(cand, best):
                best = cand
        assert best is not None
        return best

    def _entry(self, start: Start, union: list[Shape], escape: bool = False,
               ) -> tuple[tuple[int, int, int, list[Step]], list[Shape]]:
        """From the exact start onto the lattice: a straight move of block 1 to a nearby cell centre (its
        own cell when that is clear; the start pose and the move only have to be free of contact), a turn
        to the nearest quarter heading, then the library shapes reachable in place from the start shape.
        Every motion is checked with its swept footprint."""
        lat = self.lattice
        occ = self.map
        gx, gy, gh = occ.world_to_grid(start.x_m, start.y_m, start.heading_rad)
        i0, j0 = math.floor(gx / lat.res), math.floor(gy / lat.res)
        if not (0 <= i0 < lat.w and 0 <= j0 < lat.h):
            raise PlanError(f"the start ({start.x_m:g}, {start.y_m:g}) is outside the map")
        shape = self.snap(start.shape_deg)
        if self.geometry.self_collides(shape):
            raise PlanError(f"the robot's shape {list(shape)} deg self-collides")
        contact = lat.contact_kernels.body_at(shape, gh)
        touching = not self._clear_at(contact, j0, i0)
        if touching and not escape:
            raise PlanError(
                f"the start pose ({start.x_m:g}, {start.y_m:g}, {start.heading_rad:g} rad) in shape "
                f"{list(shape)} deg overlaps an obstacle of the map")
        q0 = round(gh / (math.pi / 2.0)) % 4
        target_h = q0 * math.pi / 2.0
        dh = math.remainder(target_h - gh, 2 * math.pi)
        o = self.options
        km = lat.kernels
        # Where the lattice takes over (the quarter heading) the clearance holds; the short moves and the
        # turn that get there from an arbitrary start only have to be free of contact.
        body = km.body(shape, q0)
        rot = (lat.contact_kernels.start_rotation(shape, gh, gh + dh) if abs(dh) > math.radians(0.5)
               else None)
        last_error = "no cell near the start is clear of obstacles by the clearance"
        # Candidate cells by distance from block 1; the first whose move, turn and a shape change work.
        # A robot found overlapping an obstacle (pushed, or into a no-go) may have to go further.
        span = 4 if not touching else max(4, math.ceil(self.geometry.reach_m() / lat.res))
        cand = [(math.hypot((i + 0.5) * lat.res - gx, (j + 0.5) * lat.res - gy), j, i)
                for j in range(j0 - span, j0 + span + 1) for i in range(i0 - span, i0 + span + 1)
                if 0 <= i < lat.w and 0 <= j < lat.h]
        for dist, j, i in sorted(cand):
            cx, cy = lat.cell_xy(j, i)
            if not touching and not self._move_clear(contact, gx, gy, cx, cy):
                continue
            if not self._clear_at(body, j, i):
                continue
            if rot is not None and not self._clear_at(rot, j, i):
                last_error = (f"the robot cannot turn from its start heading to the map's axes "
                              f"({math.degrees(dh):+.1f} deg) in shape {list(shape)} without touching "
                              "an obstacle")
                continue
            entry = []
            for s in union:
                if s == shape:
                    ok = self._clear_at(km.body(s, q0), j, i)
                else:
                    k = km.start_sweep(shape, s, target_h)
                    ok = k is not None and self._clear_at(k, j, i)
                if ok:
                    entry.append(s)
            if not entry:
                last_error = (f"no shape of the library can be reached from {list(shape)} deg near the "
                              "start without touching an obstacle (move the robot to open space)")
                continue
            steps: list[Step] = []
            wx, wy, _ = occ.grid_to_world(cx, cy)
            if dist > 1e-3:
                steps.append(Step("move", wx, wy, start.heading_rad, shape, "start", dist / o.speed_m_s))
            if rot is not None:
                steps.append(Step("rotate", wx, wy, occ.grid_to_world(0, 0, target_h)[2], shape, "start",
                                  abs(dh) / o.turn_rate_rad_s + o.settle_s))
            self._start_shape = shape
            return (j, i, q0, steps), entry
        raise PlanError(last_error)

    def _move_clear(self, kernel: BoolGrid, gx: float, gy: float, cx: float, cy: float) -> bool:
        lat = self.lattice
        n = math.ceil(math.hypot(cx - gx, cy - gy) / (lat.res / 4)) + 1
        for k in range(n + 1):
            x = gx + (cx - gx) * k / n
            y = gy + (cy - gy) * k / n
            if not self._clear_at(kernel, math.floor(y / lat.res), math.floor(x / lat.res)):
                return False
        return True

    def _clear_at(self, kernel: BoolGrid, j: int, i: int) -> bool:
        lat = self.lattice
        r = lat.r
        rk = kernel.shape[0] // 2  # (a kernel of another margin may be smaller than the padding)
        if rk > r or not (0 <= j < lat.h and 0 <= i < lat.w):
            return False
        win = lat._padded[j + r - rk: j + r + rk + 1, i + r - rk: i + r + rk + 1]
        return not bool((win[kernel] > 0.5).any())


class _NoEntry(PlanError):
    """No shape of the library can be taken at the start."""


def _better(a: Plan, b: Plan) -> bool:
    ca = float((a.predicted_covered & a.reachable_any).sum())
    cb = float((b.predicted_covered & b.reachable_any).sum())
    n = max(1.0, float(a.reachable_any.sum()))
    if abs(ca - cb) / n > 0.005:
        return ca > cb
    return a.duration_s < b.duration_s


def _cell_mask(lat: Lattice, j: int, i: int) -> BoolGrid:
    m = np.zeros((lat.h, lat.w), dtype=bool)
    m[j, i] = True
    return m


def _first_config(shape: Shape, entry: list[Shape], q0: int) -> Config:
    if shape in entry:
        return Config(shape, q0)  # type: ignore[arg-type]
    # the entry shape closest in angle space
    best = min(entry, key=lambda s: max(abs(a - b) for a, b in zip(s, shape, strict=True)))
    return Config(best, q0)


__all__ = ["MODES", "TETROMINOES", "Config", "Plan", "PlanError", "Planner", "PlannerOptions", "Start",
           "Step", "shape_library"]
