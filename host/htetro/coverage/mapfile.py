"""ROS ``map_server`` maps: a YAML file naming an image (PGM or PNG) and how to read its pixels.

The keys and their meaning are map_server's (ROS 1 ``map_server`` / ROS 2 ``nav2_map_server``):

- ``image``: the image file, relative to the YAML file unless absolute;
- ``resolution``: metres per pixel;
- ``origin``: ``[x, y, yaw]`` of the lower-left pixel's lower-left corner in the world (yaw in rad,
  counter-clockwise);
- ``negate``: 0 or 1; with 1, white is occupied and black free;
- ``occupied_thresh``, ``free_thresh``: a pixel whose occupancy probability is above the first is
  occupied, below the second free, otherwise unknown;
- ``mode`` (optional): ``trinary`` (default), ``scale`` or ``raw``.

A pixel's value ``v`` is the mean of its channels (in ``trinary`` mode alpha included, in the other modes
left out, as map_server does). Occupancy probability ``p = (255 - v) / 255``, or ``v / 255`` with ``negate``.
``trinary``: ``p > occupied_thresh`` occupied, ``p < free_thresh`` free, else unknown. ``scale``: the same
two ends, in between a grey level (``1 + 98 (p - free) / (occ - free)``) that the coverage planner treats as
unknown, or unknown when the pixel is fully transparent. ``raw``: the value (after ``negate``) is the
occupancy value itself: 0 free, 1..100 compared with the thresholds as percent, anything else unknown.

**Limits** (checked before anything the value implies is allocated; each refused with one line): the
YAML file at most ``MAX_YAML_BYTES`` of UTF-8 text, no anchors or aliases (map_server files have none;
an alias bomb is refused before it is expanded), at most ``MAX_YAML_EVENTS`` parser events; the image at
most ``MAX_IMAGE_PIXELS`` pixels and ``MAX_IMAGE_BYTES`` on disk (read from its header, before decoding);
``resolution`` from ``MIN_RESOLUTION_M`` to ``MAX_RESOLUTION_M``; what the planner works on (the free
cells' bounding box, :func:`crop_to_free`) at most ``MAX_PLAN_CELLS`` cells.

The image's top row is the map's highest ``y``: row 0 of :attr:`OccupancyMap.state` is the bottom row
(map_server's convention), so ``state[j, i]`` is the cell whose centre is at
``origin + R(yaw) ((i + 0.5) res, (j + 0.5) res)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

FREE = 0
OCCUPIED = 100
UNKNOWN = -1
MODES = ("trinary", "scale", "raw")
_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")

MAX_YAML_BYTES = 64 * 1024
MAX_YAML_EVENTS = 2000
MAX_IMAGE_PIXELS = 4096 * 4096
MAX_IMAGE_BYTES = 64 * 1024 * 1024
MIN_RESOLUTION_M = 0.01
MAX_RESOLUTION_M = 0.10
#: 800 m^2 at 5 cm, 128 m^2 at 2 cm: the bench holds 200 m^2 at 5 cm (80,000 cells) to 60 s and 1 GB.
MAX_PLAN_CELLS = 320_000


class MapError(ValueError):
    """A map file that cannot be read or does not follow the map_server format (one clear line)."""


@dataclass(frozen=True)
class OccupancyMap:
    """A map in cells. ``state`` is int8 ``FREE``/``OCCUPIED``/``UNKNOWN``, shape (height, width), row 0 at
    the
    bottom; ``value`` is the map_server occupancy value (0..100, -1 unknown) of every cell."""

    state: NDArray[np.int8]
    value: NDArray[np.int8]
    resolution_m: float
    origin: tuple[float, float, float]
    source: str = ""

    @property
    def height(self) -> int:
        return int(self.state.shape[0])

    @property
    def width(self) -> int:
        return int(self.state.shape[1])

    @property
    def free(self) -> NDArray[np.bool_]:
        return self.state == FREE

    @property
    def occupied(self) -> NDArray[np.bool_]:
        return self.state == OCCUPIED

    @property
    def cell_area_m2(self) -> float:
        return self.resolution_m**2

    # ---- frames: "grid" metres have the lower-left map corner at (0, 0) and the map's axes ----
    def world_to_grid(self, x: float, y: float, heading: float = 0.0) -> tuple[float, float, float]:
        ox, oy, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = x - ox, y - oy
        return (c * dx + s * dy, -s * dx + c * dy, heading - yaw)

    def grid_to_world(self, gx: float, gy: float, heading: float = 0.0) -> tuple[float, float, float]:
        ox, oy, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        return (ox + c * gx - s * gy, oy + s * gx + c * gy, heading + yaw)

    def grid_to_world_many(self, pts: NDArray[np.float64]) -> NDArray[np.float64]:
        ox, oy, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        out = np.empty_like(pts)
        out[..., 0] = ox + c * pts[..., 0] - s * pts[..., 1]
        out[..., 1] = oy + s * pts[..., 0] + c * pts[..., 1]
        return out

    def world_to_grid_many(self, pts: NDArray[np.float64]) -> NDArray[np.float64]:
        ox, oy, yaw = self.origin
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = pts[..., 0] - ox, pts[..., 1] - oy
        out = np.empty_like(pts)
        out[..., 0] = c * dx + s * dy
        out[..., 1] = -s * dx + c * dy
        return out


def _number(meta: dict[str, Any], key: str, path: Path) -> float:
    v = meta[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
        raise MapError(f"{path}: {key} must be a number, got {v!r}")
    return float(v)


def _parse_yaml(text: str, path: Path) -> dict[str, Any]:
    try:
        import yaml
    except ImportError:  # an environment set up before PyYAML became a dependency
        return _parse_flat_yaml(text, path)
    try:
        for n, event in enumerate(yaml.parse(text, Loader=yaml.SafeLoader)):
            if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
                raise MapError(f"{path}: YAML anchors and aliases are not accepted in a map file")
            if n > MAX_YAML_EVENTS:
                raise MapError(f"{path}: more than {MAX_YAML_EVENTS} YAML items; a map file has a few keys")
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise MapError(f"{path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise MapError(f"{path}: expected a YAML mapping of map_server keys")
    return data


def _parse_flat_yaml(text: str, path: Path) -> dict[str, Any]:
    """The flat ``key: value`` subset map_server files use (numbers, strings, one ``[a, b, c]``)."""
    out: dict[str, Any] = {}
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if ":" not in line:
            raise MapError(f"{path}:{n}: expected 'key: value', got {raw.strip()!r}")
        key, val = (part.strip() for part in line.split(":", 1))
        out[key] = _scalar(val)
    return out


def _scalar(val: str) -> Any:
    if val.startswith("[") and val.endswith("]"):
        return [_scalar(v.strip()) for v in val[1:-1].split(",") if v.strip()]
    if len(val) >= 2 and val[0] == val[-1] and val[0] in "'\"":
        return val[1:-1]
    if val.lower() in ("true", "false"):
        return val.lower() == "true"
    for conv in (int, float):
        try:
            return conv(val)
        except ValueError:
            pass
    return val


def _read_yaml_text(path: Path) -> str:
    """The YAML file as text: a regular file of at most MAX_YAML_BYTES, UTF-8, no control characters."""
    try:
        if not path.is_file():
            raise MapError(f"cannot read map {path}: not a regular file" if path.exists()
                           else f"cannot read map {path}: No such file or directory")
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise MapError(f"{path}: {size} bytes is too big for a map YAML (at most {MAX_YAML_BYTES})")
        raw = path.read_bytes()[:MAX_YAML_BYTES + 1]
    except OSError as exc:
        raise MapError(f"cannot read map {path}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise MapError(f"{path}: not a text file (a map YAML is UTF-8 text)") from None
    if any(ord(ch) < 32 and ch not in "\t\n\r" for ch in text):
        raise MapError(f"{path}: not a text file (control characters in a map YAML)")
    return text


def read_yaml_mapping(path: Path) -> dict[str, Any]:
    """A small YAML mapping file read under the limits of a map YAML (size, text, no aliases)."""
    return _parse_yaml(_read_yaml_text(path), path)


def load_map(yaml_path: str | Path) -> OccupancyMap:
    """Read a map_server YAML and its image. Raises :class:`MapError` with the file and the problem."""
    path = Path(yaml_path)
    text = _read_yaml_text(path)
    meta = _parse_yaml(text, path)
    missing = [k for k in _REQUIRED if k not in meta]
    if missing:
        raise MapError(f"{path}: missing map_server key(s) {', '.join(missing)}")
    res = _number(meta, "resolution", path)
    if res <= 0:
        raise MapError(f"{path}: resolution must be positive, got {res:g}")
    if not MIN_RESOLUTION_M <= res <= MAX_RESOLUTION_M:
        raise MapError(f"{path}: resolution {res:g} m is outside {MIN_RESOLUTION_M:g} .. "
                       f"{MAX_RESOLUTION_M:g} m (cells of 1-10 cm for a robot of 25 cm blocks)")
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) == 3):
        raise MapError(f"{path}: origin must be [x, y, yaw], got {origin!r}")
    ox, oy, oyaw = (_number({"origin": v}, "origin", path) for v in origin)
    neg = meta["negate"]
    if neg not in (0, 1, True, False):
        raise MapError(f"{path}: negate must be 0 or 1, got {neg!r}")
    occ_th = _number(meta, "occupied_thresh", path)
    free_th = _number(meta, "free_thresh", path)
    if not (0.0 <= free_th <= occ_th <= 1.0):
        raise MapError(f"{path}: need 0 <= free_thresh <= occupied_thresh <= 1, got {free_th:g} and "
                       f"{occ_th:g}")
    mode = str(meta.get("mode", "trinary")).lower()
    if mode not in MODES:
        raise MapError(f"{path}: mode must be one of {', '.join(MODES)}, got {mode!r}")
    if not isinstance(meta["image"], str) or not meta["image"]:
        raise MapError(f"{path}: image must be a file name, got {meta['image']!r}")
    image = Path(meta["image"])
    if not image.is_absolute():
        image = path.parent / image
    all_mean, colour_mean, alpha = read_image(image)
    # map_server averages every channel in trinary mode, the colour channels alone otherwise.
    pixels = all_mean if mode == "trinary" else colour_mean
    value = interpret(pixels, alpha, negate=bool(neg), occupied_thresh=occ_th, free_thresh=free_th, mode=mode)
    value = np.ascontiguousarray(value[::-1])  # image top row = highest y
    state = np.full(value.shape, UNKNOWN, dtype=np.int8)
    state[value == 0] = FREE
    state[value == 100] = OCCUPIED
    if mode == "raw":
        # raw values between 1 and 99 are probabilities in percent.
        pct = value.astype(np.float64) / 100.0
        mid = (value > 0) & (value < 100)
        state[mid & (pct > occ_th)] = OCCUPIED
        state[mid & (pct < free_th)] = FREE
    return OccupancyMap(state=state, value=value, resolution_m=res, origin=(ox, oy, oyaw), source=str(path))


_Pixels = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]


def read_image(image: Path) -> _Pixels:
    """(mean of every channel, mean of the colour channels, alpha in 0..1 or None) of a PGM/PNG,
    values 0..255."""
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError as exc:  # pragma: no cover - Pillow is a dependency
        raise MapError(f"reading map images needs Pillow: {exc}") from None
    try:
        if image.is_file() and image.stat().st_size > MAX_IMAGE_BYTES:
            raise MapError(f"map image {image}: {image.stat().st_size} bytes, more than {MAX_IMAGE_BYTES}")
        if image.exists() and not image.is_file():
            raise MapError(f"map image {image}: not a regular file")
        with Image.open(image) as img:
            w, h = img.size  # from the header, before any pixel is decoded
            if w * h > MAX_IMAGE_PIXELS:
                raise MapError(f"map image {image}: {w} x {h} pixels is more than {MAX_IMAGE_PIXELS} "
                               f"({math.isqrt(MAX_IMAGE_PIXELS)} x {math.isqrt(MAX_IMAGE_PIXELS)})")
            if w == 0 or h == 0:
                raise MapError(f"map image {image}: empty ({w} x {h} pixels)")
            img.load()
            return _pixels(img)
    except FileNotFoundError:
        raise MapError(f"map image {image} not found") from None
    except Image.DecompressionBombError as exc:  # Pillow's own header check, for the very biggest
        raise MapError(f"map image {image}: more than {MAX_IMAGE_PIXELS} pixels ({exc})") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        if isinstance(exc, MapError):
            raise
        raise MapError(f"map image {image}: cannot decode ({exc})") from None


def _pixels(img: Any) -> _Pixels:
    mode = img.mode
    if mode == "P":
        img = img.convert("RGBA" if "transparency" in img.info else "RGB")
        mode = img.mode
    if mode == "1":
        img = img.convert("L")
        mode = "L"
    arr = np.asarray(img)
    if mode in ("I;16", "I;16B", "I;16L", "I"):
        a = arr.astype(np.float64)
        top = 65535.0 if a.max(initial=0) > 255 else 255.0
        a = a * (255.0 / top)
        return a, a, None
    if mode == "F":
        a = np.clip(arr.astype(np.float64), 0, 255)
        return a, a, None
    a = arr.astype(np.float64)
    if a.ndim == 2:
        return a, a, None
    bands = img.getbands()
    if "A" in bands:
        ai = bands.index("A")
        colour = np.delete(a, ai, axis=2)
        return a.mean(axis=2), colour.mean(axis=2), a[..., ai] / 255.0
    m = a.mean(axis=2)
    return m, m, None


def interpret(pixels: NDArray[np.float64], alpha: NDArray[np.float64] | None, *, negate: bool,
              occupied_thresh: float, free_thresh: float, mode: str = "trinary") -> NDArray[np.int8]:
    """map_server's pixel rule: the occupancy value (0 free, 100 occupied, -1 unknown, 1..99 scaled)."""
    v = pixels.astype(np.float64)
    if negate:
        v = 255.0 - v
    if mode == "raw":
        raw = np.rint(v).astype(np.int64)
        out = np.where(raw <= 100, raw, -1)
        return out.astype(np.int8)
    occ = (255.0 - v) / 255.0
    out = np.full(v.shape, -1, dtype=np.int16)
    if mode == "scale":
        span = max(occupied_thresh - free_thresh, 1e-12)
        grey = 1 + np.floor(98.0 * (occ - free_thresh) / span)
        out = np.clip(grey, 1, 99).astype(np.int16)
        if alpha is not None:  # map_server: a fully transparent pixel between the thresholds is unknown
            out[alpha * 255.0 < 1.0] = -1
    out[occ > occupied_thresh] = 100
    out[occ < free_thresh] = 0
    return out.astype(np.int8)


def save_map(yaml_path: str | Path, state: NDArray[np.int8], resolution_m: float,
             origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Path:
    """Write ``state`` (row 0 at the bottom) as a map_server map: ``NAME.yaml`` + ``NAME.pgm``, the way
    map_saver does (free 254, occupied 0, unknown 205; thresholds 0.65 / 0.196, negate 0)."""
    path = Path(yaml_path)
    img = np.full(state.shape, 205, dtype=np.uint8)
    img[state == FREE] = 254
    img[state == OCCUPIED] = 0
    pgm = path.with_suffix(".pgm")
    h = len(img)
    w = len(img[0]) if h else 0
    pgm.write_bytes(f"P5\n# htetro coverage map\n{w} {h}\n255\n".encode() + img[::-1].tobytes())
    ox, oy, oyaw = origin
    path.write_text(
        f"image: {pgm.name}\nresolution: {resolution_m:g}\norigin: [{ox:g}, {oy:g}, {oyaw:g}]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    return path


def crop_to_free(occ: OccupancyMap, border_cells: int = 1) -> OccupancyMap:
    """The map cut to the bounding box of its free cells plus ``border_cells`` (a SLAM map is mostly
    unknown around the explored floor; nothing outside the box can be entered). The origin moves so that
    every cell keeps its place in the world. Raises :class:`MapError` when there is no free cell or the
    box has more than ``MAX_PLAN_CELLS`` cells."""
    rows = np.flatnonzero(occ.free.any(axis=1))
    cols = np.flatnonzero(occ.free.any(axis=0))
    where = occ.source or "the map"
    if rows.size == 0:
        raise MapError(f"{where}: no free cell (nothing to clean)")
    j0 = max(0, int(rows[0]) - border_cells)
    j1 = min(occ.height, int(rows[-1]) + 1 + border_cells)
    i0 = max(0, int(cols[0]) - border_cells)
    i1 = min(occ.width, int(cols[-1]) + 1 + border_cells)
    cells = (j1 - j0) * (i1 - i0)
    if cells > MAX_PLAN_CELLS:
        raise MapError(f"{where}: the free floor spans {i1 - i0} x {j1 - j0} cells, more than the planner's "
                       f"{MAX_PLAN_CELLS} (coarser cells, or a map of one floor at a time)")
    if (j0, i0, j1, i1) == (0, 0, occ.height, occ.width):
        return occ
    ox, oy, yaw = occ.origin
    gx, gy = i0 * occ.resolution_m, j0 * occ.resolution_m
    c, s = math.cos(yaw), math.sin(yaw)
    origin = (ox + c * gx - s * gy, oy + s * gx + c * gy, yaw)
    return OccupancyMap(state=np.ascontiguousarray(occ.state[j0:j1, i0:i1]),
                        value=np.ascontiguousarray(occ.value[j0:j1, i0:i1]),
                        resolution_m=occ.resolution_m, origin=origin, source=occ.source)
