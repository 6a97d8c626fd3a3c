"""Maps the project generates for the coverage benchmark and tests: rooms, a corridor narrower than the
O shape, alcoves, furniture legs, an L-shaped room, and random rooms from a seed.

Every map is a grid of ``FREE``/``OCCUPIED`` cells (row 0 at the bottom) at 5 cm with 10 cm walls, and a
start pose for block 1 in open space. ``write(name, dir)`` saves one as a map_server YAML + PGM.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .mapfile import FREE, OCCUPIED, save_map

RES_M = 0.05
WALL_M = 0.10


@dataclass(frozen=True)
class GeneratedMap:
    name: str
    state: NDArray[np.int8]
    resolution_m: float
    start: tuple[float, float, float]   # block 1 x, y (m, map frame with origin 0) and heading
    note: str

    def save(self, directory: str | Path) -> Path:
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        return save_map(d / f"{self.name}.yaml", self.state, self.resolution_m)


class _Canvas:
    """Draw in metres: everything starts occupied; carve free rectangles, then add obstacles."""

    def __init__(self, width_m: float, height_m: float, res: float = RES_M) -> None:
        self.res = res
        self.w = round(width_m / res)
        self.h = round(height_m / res)
        self.grid = np.full((self.h, self.w), OCCUPIED, dtype=np.int8)

    def _idx(self, x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice]:
        r = self.res
        return (slice(round(y0 / r), round(y1 / r)), slice(round(x0 / r), round(x1 / r)))

    def free(self, x0: float, y0: float, x1: float, y1: float) -> None:
        self.grid[self._idx(x0, y0, x1, y1)] = FREE

    def block(self, x0: float, y0: float, x1: float, y1: float) -> None:
        self.grid[self._idx(x0, y0, x1, y1)] = OCCUPIED


def room(width_m: float = 3.2, height_m: float = 3.1) -> GeneratedMap:
    """A plain rectangular room (3.2 x 3.1 m inside, 9.9 m^2)."""
    w = WALL_M
    c = _Canvas(width_m + 2 * w, height_m + 2 * w)
    c.free(w, w, w + width_m, w + height_m)
    return GeneratedMap("room", c.grid, RES_M, (w + 0.5, w + 0.5, 0.0), f"{width_m} x {height_m} m room")


def two_rooms(corridor_m: float = 0.45) -> GeneratedMap:
    """Two 2.4 x 2.4 m rooms joined by a 1.5 m corridor narrower than the O shape (0.45 m wide)."""
    w = WALL_M
    side, length = 2.4, 1.5
    c = _Canvas(2 * side + length + 2 * w, side + 2 * w)
    c.free(w, w, w + side, w + side)
    c.free(w + side + length, w, w + 2 * side + length, w + side)
    y0 = w + side / 2 - corridor_m / 2
    c.free(w + side, y0, w + side + length, y0 + corridor_m)
    return GeneratedMap("two_rooms", c.grid, RES_M, (w + 0.5, w + 0.5, 0.0),
                        f"two {side} m rooms, {corridor_m} m x {length} m corridor")


def alcoves() -> GeneratedMap:
    """A 3.5 x 2.5 m room with alcoves: open ones in the top wall (0.3, 0.55 and 0.8 m wide, 0.6 m deep)
    and, in the bottom wall, two 0.75 x 0.7 m closets behind 0.45 m necks (narrower than the O shape, and
    too small for the I shape to turn in)."""
    w = WALL_M
    W, H = 3.5, 2.5
    depth = 0.6
    neck, closet = 0.3, 0.8
    c = _Canvas(W + 2 * w, H + 2 * w + depth + neck + closet)
    y0 = w + neck + closet
    c.free(w, y0, w + W, y0 + H)
    for x, width in ((0.3, 0.3), (1.2, 0.55), (2.3, 0.8)):  # open alcoves in the top wall
        c.free(w + x, y0 + H, w + x + width, y0 + H + depth)
    for x in (0.4, 2.2):  # closets behind narrow necks in the bottom wall
        c.free(w + x + 0.15, y0 - neck, w + x + 0.6, y0)
        c.free(w + x - 0.1, w, w + x + 0.85, w + closet)
    return GeneratedMap("alcoves", c.grid, RES_M, (w + 0.6, y0 + 0.6, 0.0),
                        "3.5 x 2.5 m room, open alcoves 0.3-0.8 m wide, two closets behind 0.45 m necks")


def furniture() -> GeneratedMap:
    """A 4 x 3 m room with a table (four 5 cm legs, 1.2 x 0.8 m) and two chairs (four legs each)."""
    w = WALL_M
    W, H = 4.0, 3.0
    c = _Canvas(W + 2 * w, H + 2 * w)
    c.free(w, w, w + W, w + H)

    def legs(x: float, y: float, dx: float, dy: float, leg: float = 0.05) -> None:
        for lx in (x, x + dx - leg):
            for ly in (y, y + dy - leg):
                c.block(w + lx, w + ly, w + lx + leg, w + ly + leg)

    legs(1.4, 1.1, 1.2, 0.8)          # table
    legs(0.8, 1.3, 0.45, 0.45)        # chair left of it
    legs(2.95, 1.3, 0.45, 0.45)       # chair right of it
    c.block(w + W - 0.6, w, w + W, w + 0.4)  # a cabinet in a corner
    return GeneratedMap("furniture", c.grid, RES_M, (w + 0.5, w + 0.5, 0.0),
                        "4 x 3 m room, table and two chairs on 5 cm legs, a cabinet")


def l_room() -> GeneratedMap:
    """An L-shaped room: a 4 x 1.6 m leg and a 1.6 x 2.4 m leg."""
    w = WALL_M
    c = _Canvas(4.0 + 2 * w, 4.0 + 2 * w)
    c.free(w, w, w + 4.0, w + 1.6)
    c.free(w, w, w + 1.6, w + 4.0)
    return GeneratedMap("l_room", c.grid, RES_M, (w + 0.5, w + 0.5, 0.0), "L-shaped room, 1.6 m wide legs")


def random_room(seed: int) -> GeneratedMap:
    """A room from a seed: size, furniture legs, alcoves, an inner wall with a doorway (sometimes
    narrower than the O shape), a pillar. Not in the benchmark: for checking that figures carry over."""
    rng = np.random.default_rng(seed)
    w = WALL_M
    W = float(np.round(rng.uniform(2.5, 4.5), 2))
    H = float(np.round(rng.uniform(2.2, 3.6), 2))
    depth = 0.6
    c = _Canvas(W + 2 * w, H + 2 * w + depth)
    c.free(w, w, w + W, w + H)
    for _ in range(int(rng.integers(0, 3))):  # alcoves in the top wall
        width = float(rng.choice([0.3, 0.4, 0.55, 0.7]))
        x = float(rng.uniform(0.1, max(0.2, W - width - 0.1)))
        c.free(w + x, w + H, w + x + width, w + H + float(rng.uniform(0.3, depth)))
    if rng.random() < 0.6:  # an inner wall with a doorway
        x = float(np.round(rng.uniform(1.6, max(1.7, W - 1.0)), 2))
        door = float(rng.choice([0.45, 0.6, 0.8]))
        y = float(rng.uniform(0.3, max(0.35, H - door - 0.3)))
        c.block(w + x, w, w + x + 0.1, w + H)
        c.free(w + x, w + y, w + x + 0.1, w + y + door)
    for _ in range(int(rng.integers(0, 3))):  # tables / chairs: four legs
        dx, dy = float(rng.uniform(0.4, 1.2)), float(rng.uniform(0.4, 0.9))
        x = float(rng.uniform(0.6, max(0.7, W - dx - 0.3)))
        y = float(rng.uniform(0.9, max(1.0, H - dy - 0.3)))
        for lx in (x, x + dx - 0.05):
            for ly in (y, y + dy - 0.05):
                c.block(w + lx, w + ly, w + lx + 0.05, w + ly + 0.05)
    if rng.random() < 0.4:  # a pillar
        x, y = float(rng.uniform(0.8, W - 0.5)), float(rng.uniform(1.0, H - 0.5))
        c.block(w + x, w + y, w + x + 0.2, w + y + 0.2)
    # the start: the bottom-left corner is kept open
    c.free(w, w, w + 1.5, w + 0.7)
    return GeneratedMap(f"random_{seed}", c.grid, RES_M, (w + 0.45, w + 0.35, 0.0),
                        f"random room seed {seed}, {W} x {H} m")


def hall(width_m: float = 8.0, height_m: float = 5.0, name: str = "hall") -> GeneratedMap:
    """An open hall (8 x 5 m = 40 m^2 by default): the floor the 1.3x time target is stated for."""
    w = WALL_M
    c = _Canvas(width_m + 2 * w, height_m + 2 * w)
    c.free(w, w, w + width_m, w + height_m)
    return GeneratedMap(name, c.grid, RES_M, (w + 0.5, w + 0.5, 0.0),
                        f"{width_m:g} x {height_m:g} m open hall")


def big_hall() -> GeneratedMap:
    """A 20 x 10 m hall (200 m^2) with four 0.4 m pillars: the big-floor planning case."""
    g = hall(20.0, 10.0, "big_hall")
    grid = g.state.copy()
    r = RES_M
    for x, y in ((5.0, 3.0), (15.0, 3.0), (5.0, 7.0), (15.0, 7.0)):
        grid[round((WALL_M + y) / r):round((WALL_M + y + 0.4) / r),
             round((WALL_M + x) / r):round((WALL_M + x + 0.4) / r)] = OCCUPIED
    return GeneratedMap("big_hall", grid, RES_M, g.start, "20 x 10 m hall, four 0.4 m pillars")


def narrow() -> GeneratedMap:
    """Two 2.4 m rooms joined by a 0.30 m corridor: 5 cm wider than the I shape (0.25 m)."""
    g = two_rooms(0.30)
    return GeneratedMap("narrow", g.state, g.resolution_m, g.start,
                        "two 2.4 m rooms, 0.30 m x 1.5 m corridor")


def office() -> GeneratedMap:
    """A 5 x 4 m office: two desks on four 5 cm legs, a round table's centre post, a cabinet."""
    w = WALL_M
    W, H = 5.0, 4.0
    c = _Canvas(W + 2 * w, H + 2 * w)
    c.free(w, w, w + W, w + H)
    for x, y, dx, dy in ((0.4, 2.6, 1.6, 0.8), (2.8, 2.6, 1.6, 0.8)):
        for lx in (x, x + dx - 0.05):
            for ly in (y, y + dy - 0.05):
                c.block(w + lx, w + ly, w + lx + 0.05, w + ly + 0.05)
    yy, xx = np.mgrid[0:c.h, 0:c.w]
    cx, cy = (w + 2.5) / RES_M, (w + 1.2) / RES_M
    c.grid[(xx + 0.5 - cx) ** 2 + (yy + 0.5 - cy) ** 2 <= (0.15 / RES_M) ** 2] = OCCUPIED
    c.block(w + W - 0.5, w, w + W, w + 0.9)
    return GeneratedMap("office", c.grid, RES_M, (w + 0.5, w + 0.5, 0.0),
                        "5 x 4 m office, two desks on legs, a round post, a cabinet")


def round_room(radius_m: float = 1.8) -> GeneratedMap:
    """A round room with a round table (0.5 m) in the middle: curved walls on a square grid."""
    w = WALL_M
    size = 2 * (radius_m + w)
    c = _Canvas(size, size)
    yy, xx = np.mgrid[0:c.h, 0:c.w]
    d = np.hypot((xx + 0.5) * RES_M - size / 2, (yy + 0.5) * RES_M - size / 2)
    c.grid[(d <= radius_m) & (d > 0.25)] = FREE
    return GeneratedMap("round_room", c.grid, RES_M, (size / 2 - 0.5, size / 2 - 1.2, 0.0),
                        f"round room r {radius_m:g} m, a 0.5 m round table")


def diagonal(angle_deg: float = 30.0) -> GeneratedMap:
    """A 3.5 x 2.5 m room turned by 30 degrees on the grid: every wall is diagonal to the cells."""
    w = WALL_M
    W, H = 3.5, 2.5
    a = np.radians(angle_deg)
    size = (W + H) + 2 * w
    c = _Canvas(size, size)
    yy, xx = np.mgrid[0:c.h, 0:c.w]
    px, py = (xx + 0.5) * RES_M - size / 2, (yy + 0.5) * RES_M - size / 2
    u = np.cos(a) * px + np.sin(a) * py
    v = -np.sin(a) * px + np.cos(a) * py
    c.grid[(np.abs(u) < W / 2) & (np.abs(v) < H / 2)] = FREE
    return GeneratedMap("diagonal", c.grid, RES_M, (size / 2, size / 2, 0.0),
                        f"{W:g} x {H:g} m room turned {angle_deg:g} deg on the grid")


BENCHMARK: dict[str, Callable[[], GeneratedMap]] = {
    "room": room,
    "two_rooms": two_rooms,
    "alcoves": alcoves,
    "furniture": furniture,
    "l_room": l_room,
}


#: Maps that do not take part in the benchmark table but test what it claims carries over.
NEW_MAPS: dict[str, Callable[[], GeneratedMap]] = {
    "hall": hall,
    "office": office,
    "round_room": round_room,
    "diagonal": diagonal,
    "narrow": narrow,
}

#: Every map ``htetro cover --example NAME`` can write (the benchmark's, the new ones, the big hall).
EXAMPLES: dict[str, Callable[[], GeneratedMap]] = {**BENCHMARK, **NEW_MAPS, "big_hall": big_hall}


def benchmark_maps() -> list[GeneratedMap]:
    return [f() for f in BENCHMARK.values()]


def start_text(m: GeneratedMap) -> str:
    x, y, h = m.start
    return f"{x:g},{y:g},{h:g}"

