"""To the walls: exact clearance of axis-aligned sweeps against cell squares, and lanes nudged off the
lattice toward the walls.

Lattice poses put block 1 on a cell centre; a block (25 cm, five 5 cm cells) then ends on cell edges, so
next to a wall it either touches the wall (distance 0) or keeps a whole cell (5 cm). With a clearance
between the two (2 cm by default) the lattice leaves a one-cell band along every wall. A lane moved
sideways by just over half a cell keeps just under half a cell (2.4 cm) from the wall, more than the
clearance, and covers that band: the cell centres inside its blocks are those of the next lattice line.
:func:`nudge_lanes` tries such a shift for every lane of a tour (sideways either way, and each end pushed
on along the lane) and keeps it where it covers cells nothing else in the plan does, checked with
:class:`RectChecker` on the whole sweep.

Everything here is in the map's grid frame (metres, the map's lower-left corner at 0, its axes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

BoolGrid = NDArray[np.bool_]
Rects = NDArray[np.float64]  # (n, 4): x0, y0, x1, y1 in grid metres


#: How far past half a cell a nudge goes, and how much short of ``res - clearance`` it must stay.
NUDGE_SPARE_M = 1e-3


def nudge_shift(resolution_m: float, clearance_m: float) -> float | None:
    """The sideways shift of a nudged lane: just over half a cell, the least that takes the next cell
    centres in (a block then stays just under half a cell from a wall a cell away, more than the
    clearance), or None when the clearance allows no such shift (half a cell or more)."""
    shift = resolution_m / 2.0 + NUDGE_SPARE_M
    return shift if shift <= resolution_m - clearance_m - NUDGE_SPARE_M else None


class RectChecker:
    """Is every axis-aligned rectangle at least ``clearance`` from every non-free cell square (cells off
    the map count as non-free)? And which free cells have their centre inside some rectangle?"""

    def __init__(self, free: BoolGrid, resolution_m: float, clearance_m: float) -> None:
        self.free = free
        self.res = resolution_m
        self.c = clearance_m
        self.h, self.w = free.shape

    def _window(self, r: NDArray[np.float64], grow: float) -> tuple[int, int, int, int]:
        res = self.res
        i0 = math.floor((r[0] - grow) / res)
        j0 = math.floor((r[1] - grow) / res)
        i1 = math.ceil((r[2] + grow) / res)
        j1 = math.ceil((r[3] + grow) / res)
        return i0, j0, i1, j1

    def clear(self, rects: Rects) -> bool:
        res, c = self.res, self.c
        for r in rects:
            # the map's outside (x < 0, x > w res, ...) is not free either
            if min(r[0], r[1], self.w * res - r[2], self.h * res - r[3]) < c - 1e-9:
                return False
            i0, j0, i1, j1 = self._window(r, c + 1e-9)
            i0, j0, i1, j1 = max(i0, 0), max(j0, 0), min(i1, self.w), min(j1, self.h)
            win = ~self.free[j0:j1, i0:i1]
            if not win.any():
                continue
            xs = np.arange(i0, i1) * res
            ys = np.arange(j0, j1) * res
            if c > 0:
                dx = np.maximum(np.maximum(xs - r[2], r[0] - (xs + res)), 0.0)
                dy = np.maximum(np.maximum(ys - r[3], r[1] - (ys + res)), 0.0)
                bad = np.hypot(dx[None, :], dy[:, None]) < c - 1e-9
            else:  # no clearance: overlapping is contact, touching is not
                ox = np.minimum(xs + res, r[2]) - np.maximum(xs, r[0])
                oy = np.minimum(ys + res, r[3]) - np.maximum(ys, r[1])
                bad = (ox[None, :] > 1e-9) & (oy[:, None] > 1e-9)
            if (bad & win).any():
                return False
        return True

    def cover(self, rects: Rects) -> tuple[int, int, BoolGrid]:
        """(j0, i0, window): the free cells whose centre lies inside some rectangle, as a window of the
        map from (j0, i0)."""
        res = self.res
        lo = np.floor(rects[:, :2].min(axis=0) / res).astype(int) - 1
        hi = np.ceil(rects[:, 2:].max(axis=0) / res).astype(int) + 1
        i0, j0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
        i1, j1 = min(int(hi[0]), self.w), min(int(hi[1]), self.h)
        out = np.zeros((max(j1 - j0, 0), max(i1 - i0, 0)), dtype=bool)
        if out.size == 0:
            return j0, i0, out
        cx = (np.arange(i0, i1) + 0.5) * res
        cy = (np.arange(j0, j1) + 0.5) * res
        for r in rects:
            inx = (cx >= r[0] - 1e-9) & (cx <= r[2] + 1e-9)
            iny = (cy >= r[1] - 1e-9) & (cy <= r[3] + 1e-9)
            out |= iny[:, None] & inx[None, :]
        out &= self.free[j0:j1, i0:i1]
        return j0, i0, out


def swept_rects(blocks: NDArray[np.float64], half_m: float, a: tuple[float, float],
                b: tuple[float, float]) -> Rects:
    """Rectangles that hold every block (axis-aligned squares, centres relative to block 1) while block 1
    moves straight from a to b: exact for a move along an axis, the bounding box otherwise."""
    x0, x1 = sorted((a[0], b[0]))
    y0, y1 = sorted((a[1], b[1]))
    bx, by = blocks[:, 0], blocks[:, 1]
    return np.stack((x0 + bx - half_m, y0 + by - half_m, x1 + bx + half_m, y1 + by + half_m), axis=1)


@dataclass(frozen=True)
class Nudge:
    """A lane's ends moved off the lattice (grid metres, added to the lattice ends)."""

    start: tuple[float, float]
    end: tuple[float, float]


@dataclass
class LaneGeometry:
    """What :func:`nudge_lanes` needs to know of one lane of the tour."""

    blocks: NDArray[np.float64]        # (4, 2+) block centres relative to block 1, grid frame
    start: tuple[float, float]         # block 1 at the lane's first and last lattice pose (grid metres)
    end: tuple[float, float]
    along: tuple[float, float]         # unit vector of the sweep (for a one-pose lane: the lane's axis)
    cover: tuple[int, int, BoolGrid]   # what the lattice lane covers (window as RectChecker.cover)


def nudge_lanes(lanes: Sequence[LaneGeometry], others: NDArray[np.int32], checker: RectChecker,
                half_m: float) -> tuple[list[Nudge | None], NDArray[np.int32]]:
    """For each lane in order, the nudge (or None) that covers the most cells nothing else covers; counts
    of covering items per cell are kept up to date (``others`` counts every lane and travel of the plan,
    each once). Returns the nudges and the final counts."""
    count = others.copy()
    out: list[Nudge | None] = []
    shift = nudge_shift(checker.res, checker.c)
    if shift is None:
        return [None] * len(lanes), count
    for ln in lanes:
        ux, uy = ln.along
        px, py = -uy, ux
        j0, i0, base = ln.cover
        win = count[j0:j0 + base.shape[0], i0:i0 + base.shape[1]]
        win -= base.astype(np.int32)  # the counts without this lane
        best_gain = int((base & (win == 0)).sum())
        best: tuple[Nudge, tuple[int, int, BoolGrid]] | None = None
        for side in (0.0, 1.0, -1.0):
            for e0 in (0.0, shift):
                for e1 in (0.0, shift):
                    if side == 0.0 and e0 == 0.0 and e1 == 0.0:
                        continue
                    s = (ln.start[0] + side * shift * px - e0 * ux, ln.start[1] + side * shift * py - e0 * uy)
                    e = (ln.end[0] + side * shift * px + e1 * ux, ln.end[1] + side * shift * py + e1 * uy)
                    lane = swept_rects(ln.blocks, half_m, s, e)
                    cov = checker.cover(lane)
                    cj, ci, cm = cov
                    region = count[cj:cj + cm.shape[0], ci:ci + cm.shape[1]]
                    gain = int((cm & (region == 0)).sum())
                    if gain <= best_gain:
                        continue
                    if not checker.clear(np.concatenate((
                            swept_rects(ln.blocks, half_m, ln.start, s), lane,
                            swept_rects(ln.blocks, half_m, e, ln.end)))):
                        continue
                    best_gain, best = gain, (Nudge((s[0] - ln.start[0], s[1] - ln.start[1]),
                                                   (e[0] - ln.end[0], e[1] - ln.end[1])), cov)
        if best is None:
            win += base.astype(np.int32)
            out.append(None)
            continue
        nudge, (cj, ci, cm) = best
        count[cj:cj + cm.shape[0], ci:ci + cm.shape[1]] += cm.astype(np.int32)
        out.append(nudge)
    return out, count


#: Overlaps thinner than this (m) are rounding, not contact.
OVERLAP_EPS_M = 1e-6


def squares_overlap(dx: NDArray[np.float64], dy: NDArray[np.float64], c: float, s: float, half_m: float,
                    cell_half_m: float) -> NDArray[np.bool_]:
    """Where an axis-aligned cell square (centre at dx, dy from a block's centre, half side
    ``cell_half_m``) and the block's square (half side ``half_m``, turned by the angle of cos c, sin s)
    overlap: the separating-axis test on the four axes of the two squares."""
    ac, as_ = abs(c), abs(s)
    block_x = half_m * (ac + as_)  # the block's half extent along the map's axes
    cell_u = cell_half_m * (ac + as_)  # the cell's half extent along the block's axes
    eps = OVERLAP_EPS_M
    return ((np.abs(dx) < block_x + cell_half_m - eps) & (np.abs(dy) < block_x + cell_half_m - eps)
            & (np.abs(c * dx + s * dy) < half_m + cell_u - eps)
            & (np.abs(-s * dx + c * dy) < half_m + cell_u - eps))


# ------------------------------------------------------------------------------ what no shape reaches

#: Why a free cell is not covered, most basic reason first (the report's ``unreached``).
REASONS = {
    "near_obstacle": "its centre is closer than the clearance to an obstacle: no block can hold it",
    "no_block_fits": "no block (a square of the block size, in the map's axes) fits over it at the clearance",
    "not_connected": "a lone block fits, but no shape of the robot gets a block there from the start",
    "left_by_plan": "some shape can reach it; the plan (or the run) left it",
}


def _offset_any(padded: NDArray[np.bool_], kernel: NDArray[np.bool_], r: int, h: int, w: int) -> BoolGrid:
    """out[j, i] = any(padded[r + j + dj, r + i + di] for kernel[r + dj, r + di])."""
    out = np.zeros((h, w), dtype=bool)
    for dj, di in zip(*np.nonzero(kernel), strict=True):
        out |= padded[dj:dj + h, di:di + w]
    return out


def _spread(cells: BoolGrid, kernel: NDArray[np.bool_], r: int) -> BoolGrid:
    """Cells p + d for p in ``cells`` and kernel[r + d]."""
    h, w = cells.shape
    padded = np.zeros((h + 2 * r, w + 2 * r), dtype=bool)
    for dj, di in zip(*np.nonzero(kernel), strict=True):
        padded[dj:dj + h, di:di + w] |= cells
    return padded[r:r + h, r:r + w]


def why_unreached(free: BoolGrid, resolution_m: float, clearance_m: float, block_size_m: float,
                  reachable: BoolGrid, covered: BoolGrid) -> dict[str, BoolGrid]:
    """The free cells not covered, each under its most basic reason (:data:`REASONS`)."""
    res, c = resolution_m, clearance_m
    h, w = free.shape
    half = block_size_m / 2.0
    r = math.ceil((half + c) / res) + 2
    padded = np.pad(~free, r, constant_values=True)
    # centres within the clearance of a non-free cell square (or the map's edge)
    offs = np.arange(-r, r + 1)
    di, dj = np.meshgrid(offs, offs)
    gap = np.hypot(np.maximum(np.abs(di) * res - res / 2, 0.0), np.maximum(np.abs(dj) * res - res / 2, 0.0))
    near = _offset_any(padded, gap < c - 1e-9, r, h, w) & free
    # a lone block: block 1's place on a cell centre, or nudged as edges.nudge_lanes does
    shift = nudge_shift(res, c)
    shifts = (0.0,) if shift is None else (-shift, 0.0, shift)
    fits = np.zeros((h, w), dtype=bool)
    for sx in shifts:
        for sy in shifts:
            lx = np.abs(di * res - sx) - half - res / 2  # the cell square against the block square
            ly = np.abs(dj * res - sy) - half - res / 2
            d = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
            body = (d < c - 1e-9) | ((lx < -1e-9) & (ly < -1e-9))
            cover = (np.abs(di * res - sx) <= half + 1e-9) & (np.abs(dj * res - sy) <= half + 1e-9)
            clear = ~_offset_any(padded, body, r, h, w) & free
            fits |= _spread(clear, cover, r)
    missed = free & ~covered
    out = {"near_obstacle": missed & near}
    out["no_block_fits"] = missed & ~near & ~fits
    out["not_connected"] = missed & ~near & fits & ~reachable
    out["left_by_plan"] = missed & ~near & fits & reachable
    return out
