"""Zones: clean only some rectangles (``--zone``), never enter others (``--no-go``), in the map's frame.

A rectangle is ``X0,Y0,X1,Y1`` in metres, in the map's world frame (the frame of ``origin`` and
``--start``), axis-aligned in that frame. Both options repeat. They may also come from a layer file next
to the map, ``NAME.zones.yaml`` beside ``NAME.yaml`` (read when present; its rectangles are added to the
options')::

    zones:            # optional: when there is any zone, only free cells inside some zone are cleaned
      - [0.5, 0.5, 2.0, 1.5]
    no_go:            # optional: no block may overlap any of these, at any time
      - [2.5, 0.0, 3.0, 3.3]

**No-go** cells are every cell whose square overlaps a no-go rectangle (by any amount): the planner
treats them as obstacles, so every pose and motion keeps the clearance from them, which
:func:`plan_enters` checks on the plan's whole sweep; while running, the executor stops and re-plans
the moment its pose estimate puts a block over one. **Zone** cells are the free cells whose centre lies
inside a zone rectangle: only they are planned for, and coverage figures are shares of them.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .edges import squares_overlap
from .footprint import RobotGeometry
from .mapfile import OCCUPIED, MapError, OccupancyMap, read_yaml_mapping

Rect = tuple[float, float, float, float]
#: At most this many rectangles in all (options and layer file).
MAX_RECTS = 256


@dataclass(frozen=True)
class Zones:
    clean: tuple[Rect, ...] = ()
    no_go: tuple[Rect, ...] = field(default_factory=tuple)

    def __bool__(self) -> bool:
        return bool(self.clean or self.no_go)

    def merged(self, other: Zones) -> Zones:
        return Zones(self.clean + other.clean, self.no_go + other.no_go)


def parse_rect(text: str, what: str = "a rectangle") -> Rect:
    parts = text.split(",")
    if len(parts) != 4:
        raise ValueError(f"{what} is X0,Y0,X1,Y1 (m, map frame), got {text!r}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"{what} is X0,Y0,X1,Y1 (m, map frame), got {text!r}") from None
    return _rect(vals, what)


def _rect(vals: Sequence[object], what: str) -> Rect:
    if len(vals) != 4 or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
        raise ValueError(f"{what} must be four numbers X0, Y0, X1, Y1, got {list(vals)!r}")
    x0, y0, x1, y1 = (float(v) for v in vals)  # type: ignore[arg-type]
    if not all(math.isfinite(v) and abs(v) <= 1e4 for v in (x0, y0, x1, y1)):
        raise ValueError(f"{what}: coordinates must be finite metres within 10 km, got {list(vals)!r}")
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"{what}: need X1 > X0 and Y1 > Y0, got {list(vals)!r}")
    return (x0, y0, x1, y1)


def layer_path(map_yaml: str | Path) -> Path:
    p = Path(map_yaml)
    return p.with_name(p.stem + ".zones.yaml")


def load_layer(map_yaml: str | Path) -> Zones:
    """The layer file next to the map, or no zones when there is none. Raises :class:`MapError`."""
    path = layer_path(map_yaml)
    if not path.exists():
        return Zones()
    meta = read_yaml_mapping(path)
    unknown = sorted(set(meta) - {"zones", "no_go"})
    if unknown:
        raise MapError(f"{path}: unknown key(s) {', '.join(map(str, unknown))} (zones, no_go)")
    out: dict[str, list[Rect]] = {}
    for key in ("zones", "no_go"):
        items = meta.get(key) or []
        if not isinstance(items, list):
            raise MapError(f"{path}: {key} must be a list of [X0, Y0, X1, Y1]")
        try:
            out[key] = [_rect(v if isinstance(v, list) else [v], f"{path}: {key}[{k}]")
                        for k, v in enumerate(items)]
        except ValueError as exc:
            raise MapError(str(exc)) from None
    return Zones(tuple(out["zones"]), tuple(out["no_go"]))


def _cells_world(occ: OccupancyMap) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    jj, ii = np.mgrid[0:occ.height, 0:occ.width]
    pts = np.stack(((ii + 0.5) * occ.resolution_m, (jj + 0.5) * occ.resolution_m), axis=-1)
    w = occ.grid_to_world_many(pts.astype(np.float64))
    return w[..., 0], w[..., 1]


def no_go_mask(occ: OccupancyMap, zones: Zones) -> NDArray[np.bool_]:
    """Cells whose square overlaps some no-go rectangle (any overlap; exact for a map whose yaw is a
    multiple of 90 degrees, the cell's circumscribed circle otherwise)."""
    out = np.zeros((occ.height, occ.width), dtype=bool)
    if not zones.no_go:
        return out
    x, y = _cells_world(occ)
    yaw = occ.origin[2]
    half = occ.resolution_m / 2.0
    square = abs(math.remainder(yaw, math.pi / 2.0)) < 1e-9
    ext = half if square else half * math.sqrt(2.0)
    for x0, y0, x1, y1 in zones.no_go:
        out |= (x + ext > x0) & (x - ext < x1) & (y + ext > y0) & (y - ext < y1)
    return out


def zone_mask(occ: OccupancyMap, zones: Zones) -> NDArray[np.bool_] | None:
    """Free cells whose centre lies in some zone rectangle, or None when no zone is given."""
    if not zones.clean:
        return None
    x, y = _cells_world(occ)
    out = np.zeros((occ.height, occ.width), dtype=bool)
    for x0, y0, x1, y1 in zones.clean:
        out |= (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    return out & occ.free


def apply(occ: OccupancyMap, zones: Zones,
          ) -> tuple[OccupancyMap, NDArray[np.bool_], NDArray[np.bool_] | None]:
    """(the map with no-go cells made obstacles, the no-go mask, the zone mask or None)."""
    if len(zones.clean) + len(zones.no_go) > MAX_RECTS:
        raise MapError(f"more than {MAX_RECTS} zone and no-go rectangles")
    forbidden = no_go_mask(occ, zones)
    state = occ.state.copy()
    value = occ.value.copy()
    state[forbidden] = OCCUPIED
    value[forbidden] = 100
    planned = OccupancyMap(state=state, value=value, resolution_m=occ.resolution_m, origin=occ.origin,
                           source=occ.source)
    return planned, forbidden, zone_mask(planned, zones)


@dataclass(frozen=True)
class BlockWindow:
    """The cells around one block square: rows j0:j1 and columns i0:i1 of the grid, each cell
    centre's offset from the block's centre (dx, dy, m) and the block's heading in the grid (rad)."""

    rows: slice
    cols: slice
    dx: NDArray[np.float64]
    dy: NDArray[np.float64]
    angle_rad: float


def block_windows(occ: OccupancyMap, blocks: NDArray[np.float64], half_m: float) -> Iterator[BlockWindow]:
    """The grid window of every block square (world frame, (n, 3): x, y, heading) that lies on the
    map, wide enough for the square at any heading."""
    res = occ.resolution_m
    g = occ.world_to_grid_many(np.asarray(blocks[:, :2], dtype=np.float64))
    n = math.ceil(half_m * math.sqrt(2.0) / res) + 1
    for (gx, gy), a in zip(g, blocks[:, 2] - occ.origin[2], strict=True):
        ci, cj = int(gx // res), int(gy // res)
        i0, i1 = max(0, ci - n), min(occ.width, ci + n + 1)
        j0, j1 = max(0, cj - n), min(occ.height, cj + n + 1)
        if i0 >= i1 or j0 >= j1:
            continue
        dx, dy = np.meshgrid((np.arange(i0, i1) + 0.5) * res - gx, (np.arange(j0, j1) + 0.5) * res - gy)
        yield BlockWindow(slice(j0, j1), slice(i0, i1), dx, dy, float(a))


def footprint_overlaps(occ: OccupancyMap, forbidden: NDArray[np.bool_], blocks: NDArray[np.float64],
                       half_m: float) -> bool:
    """Does any block square (world frame, (n, 3): x, y, heading) overlap a forbidden cell square?"""
    if not forbidden.any():
        return False
    for w in block_windows(occ, blocks, half_m):
        win = forbidden[w.rows, w.cols]
        if win.any() and (squares_overlap(w.dx, w.dy, math.cos(w.angle_rad), math.sin(w.angle_rad), half_m,
                                          occ.resolution_m / 2.0) & win).any():
            return True
    return False


def plan_enters(occ: OccupancyMap, forbidden: NDArray[np.bool_], steps: Sequence[Any], start: Any,
                geometry: RobotGeometry, sample_m: float = 0.01) -> int:
    """How many samples of the plan's whole sweep (every move every ``sample_m``, every turn and shape
    change at 1 degree) put a block over a forbidden cell: 0 for a plan that keeps out of the no-go."""
    if not forbidden.any():
        return 0
    half = geometry.block_size_m / 2.0
    x, y, h, shape = start.x_m, start.y_m, start.heading_rad, tuple(start.shape_deg)
    bad = 0

    def at(px: float, py: float, ph: float, th: tuple[float, float, float]) -> int:
        b = geometry.blocks(th, ph)
        b[:, 0] += px
        b[:, 1] += py
        return int(footprint_overlaps(occ, forbidden, b, half))

    for st in steps:
        if st.kind == "move":
            n = max(1, math.ceil(math.hypot(st.x_m - x, st.y_m - y) / sample_m))
            bad += sum(at(x + (st.x_m - x) * k / n, y + (st.y_m - y) * k / n, h, shape)
                       for k in range(n + 1))
        elif st.kind == "rotate":
            dh = math.remainder(st.heading_rad - h, 2 * math.pi)
            n = max(1, math.ceil(abs(math.degrees(dh))))
            bad += sum(at(x, y, h + dh * k / n, shape) for k in range(n + 1))
        else:
            span = max(abs(a - b) for a, b in zip(shape, st.shape_deg, strict=True))
            n = max(1, math.ceil(span))
            bad += sum(at(x, y, h, tuple(a + (b - a) * k / n for a, b in zip(shape, st.shape_deg,  # type: ignore[misc]
                                                                                strict=True)))
                       for k in range(n + 1))
            shape = tuple(st.shape_deg)
        x, y, h = st.x_m, st.y_m, st.heading_rad
    return bad
