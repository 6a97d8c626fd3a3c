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


def load_map(yaml_path: str | Path) -> OccupancyMap:
    """Read a map_server YAML and its image. Raises :class:`MapError` with the file and the problem."""
    path = Path(yaml_path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise MapError(f"cannot read map {path}: {exc.strerror or exc}") from None
    meta = _parse_yaml(text, path)
    missing = [k for k in _REQUIRED if k not in meta]
    if missing:
        raise MapError(f"{path}: missing map_server key(s) {', '.join(missing)}")
    res = _number(meta, "resolution", path)
    if res <= 0:
        raise MapError(f"{path}: resolution must be positive, got {res:g}")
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
    image = Path(str(meta["image"]))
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
        with Image.open(image) as img:
            img.load()
            return _pixels(img)
    except FileNotFoundError:
        raise MapError(f"map image {image} not found") from None
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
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
