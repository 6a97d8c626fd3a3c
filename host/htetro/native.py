"""The firmware's kinematic core, compiled for this machine and called through ctypes.

Everything is in SI units and radians. Twists are ``(vx_m_s, vy_m_s, omega_rad_s)`` in each block's own
frame; poses ``(x_m, y_m, heading_rad)`` are in frame 1 (block 1's frame). The computation is the firmware's
own float32 code, so results carry float32 rounding.

Geometry is given per call as keyword arguments (defaults are the robot's nominal values)::

    from htetro import native
    native.block_poses([0, 1.5708, 3.1416])
    native.locomotion_twists([0.785, 0.785, 3.1416], v=0.0, phi=0.0, omega=0.154, hinge_sides=(1, 1, 1))

Bad input raises :class:`KinematicsError` (a ``ValueError``) naming the core's status, e.g.
``out_of_range`` for an angle outside [0, pi] or ``not_finite`` for NaN.

The library is ``htetro/_native/libhtetro_native.so`` (built by ``make native``) unless the environment
variable ``HTETRO_NATIVE_LIB`` names another file.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_BLOCK_SIZE_M",
    "DEFAULT_HINGE_SIDES",
    "DEFAULT_PATH_MARGIN_M",
    "DEFAULT_PATH_STEP_RAD",
    "DEFAULT_WHEEL_DISTANCE_M",
    "DEFAULT_WHEEL_RADIUS_M",
    "ENCODER_COUNTS_PER_REV",
    "KinematicsError",
    "NativeLibraryError",
    "block_poses",
    "collides",
    "hinge_points",
    "library_path",
    "load_library",
    "locomotion_twists",
    "pair_gaps",
    "plan_path",
    "reconfiguration_twists",
    "scale_to_limit",
    "wheel_rad_s_to_qpps",
    "wheel_speeds",
]

DEFAULT_BLOCK_SIZE_M = 0.25
DEFAULT_HINGE_SIDES: tuple[int, int, int] = (-1, 1, 1)
DEFAULT_WHEEL_RADIUS_M = 0.028
DEFAULT_WHEEL_DISTANCE_M = 0.095
ENCODER_COUNTS_PER_REV = 8256.0
#: The path check's defaults (parameters path_margin_m and path_step_rad).
DEFAULT_PATH_MARGIN_M = 0.01
DEFAULT_PATH_STEP_RAD = 0.035

#: Names of the core's Status codes (firmware/core/status.h).
STATUS_NAMES = {
    0: "ok",
    1: "not_finite",
    2: "out_of_range",
    3: "collision",
    4: "busy",
    5: "faulted",
    6: "no_such_item",
    7: "storage_corrupt",
    8: "bad_length",
}

_ENV_VAR = "HTETRO_NATIVE_LIB"
_F32 = NDArray[np.float32]
_FloatPtr = ctypes.POINTER(ctypes.c_float)


class KinematicsError(ValueError):
    """The core rejected its input; ``status`` is the code and ``status_name`` its name."""

    def __init__(self, function: str, status: int) -> None:
        self.status = status
        self.status_name = STATUS_NAMES.get(status, f"status_{status}")
        super().__init__(f"{function}: {self.status_name} (status {status})")


class NativeLibraryError(OSError):
    """The compiled core could not be found or is not the expected library."""


_DEFAULT_LIBRARY = Path(__file__).resolve().parent / "_native" / "libhtetro_native.so"


def library_path() -> Path:
    """The shared library that :func:`load_library` opens."""
    override = os.environ.get(_ENV_VAR)
    return Path(override) if override else _DEFAULT_LIBRARY


# The library opened last and the value of $HTETRO_NATIVE_LIB it was chosen by. load_library() runs on
# every call: building and hashing a Path each time was ~40 % of a block_poses() call (the coverage
# planner makes thousands), so a call only compares the variable's raw value with the one seen last.
_opened: tuple[str | None, ctypes.CDLL] | None = None


def _open(path: Path) -> ctypes.CDLL:
    if not path.is_file():
        raise NativeLibraryError(
            f"native kinematics library not found at {path}: run `make native` (or set {_ENV_VAR})"
        )
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        raise NativeLibraryError(f"cannot load {path}: {exc}; rebuild it with `make native`") from exc
    if not hasattr(lib, "htk_block_poses"):
        raise NativeLibraryError(f"{path} has no htk_* kinematics functions; rebuild it with `make native`")
    _declare(lib)
    return lib


def load_library() -> ctypes.CDLL:
    """Open (once per value of ``$HTETRO_NATIVE_LIB``) and return the compiled core."""
    global _opened
    override = os.environ.get(_ENV_VAR) or None
    opened = _opened
    if opened is not None and opened[0] == override:
        return opened[1]
    lib = _open(Path(override) if override else _DEFAULT_LIBRARY)
    _opened = (override, lib)
    return lib


def _declare(lib: ctypes.CDLL) -> None:
    u8, f, i8 = ctypes.c_uint8, ctypes.c_float, ctypes.c_int8
    p = _FloatPtr
    signatures: dict[str, tuple[type, list[type]]] = {
        "htk_check_geometry": (u8, [p]),
        "htk_block_poses": (u8, [p, p, p]),
        "htk_hinge_points": (u8, [p, p, p]),
        "htk_locomotion_twists": (u8, [p, p, f, f, f, p]),
        "htk_reconfiguration_twists": (u8, [p, p, p, p]),
        "htk_wheel_speeds": (u8, [p, p, p]),
        "htk_all_wheel_speeds": (u8, [p, p, p]),
        "htk_scale_to_limit": (f, [p, f]),
        "htk_wheel_rad_s_to_qpps": (ctypes.c_int32, [f, f, i8]),
        "htk_collides": (u8, [p, p, ctypes.POINTER(u8)]),
        "htk_pair_gaps": (u8, [p, p, p]),
        "htk_plan_path": (u8, [p, p, p, f, f, u8, ctypes.POINTER(u8), ctypes.POINTER(u8),
                               ctypes.POINTER(u8)]),
    }
    for name, (restype, argtypes) in signatures.items():
        fn = getattr(lib, name)
        fn.restype = restype
        fn.argtypes = argtypes


def _vector(values: ArrayLike, n: int, name: str) -> _F32:
    arr = np.ascontiguousarray(np.asarray(values, dtype=np.float64).reshape(-1), dtype=np.float32)
    if arr.shape != (n,):
        raise ValueError(f"{name} must hold {n} numbers, got shape {np.shape(values)}")
    return arr


def _ptr(arr: _F32) -> ctypes._Pointer[ctypes.c_float]:
    return arr.ctypes.data_as(_FloatPtr)


def _geometry(
    block_size_m: float, hinge_sides: Sequence[int], wheel_radius_m: float, wheel_distance_m: float
) -> _F32:
    sides = list(hinge_sides)
    if len(sides) != 3:
        raise ValueError(f"hinge_sides must hold three values of -1/+1, got {hinge_sides!r}")
    return _vector([block_size_m, *sides, wheel_radius_m, wheel_distance_m], 6, "geometry")


def _check(function: str, status: int) -> None:
    if status != 0:
        raise KinematicsError(function, status)


class _Geom:
    """Keyword defaults shared by the public functions (kept in one place)."""

    a = DEFAULT_BLOCK_SIZE_M
    s = DEFAULT_HINGE_SIDES
    r = DEFAULT_WHEEL_RADIUS_M
    ell = DEFAULT_WHEEL_DISTANCE_M


def block_poses(
    theta: ArrayLike,
    *,
    block_size_m: float = _Geom.a,
    hinge_sides: Sequence[int] = _Geom.s,
    wheel_radius_m: float = _Geom.r,
    wheel_distance_m: float = _Geom.ell,
) -> _F32:
    """Block centres and headings in frame 1: a (4, 3) array of (x_m, y_m, heading_rad)."""
    geom = _geometry(block_size_m, hinge_sides, wheel_radius_m, wheel_distance_m)
    th = _vector(theta, 3, "theta")
    out = np.zeros(12, dtype=np.float32)
    _check("block_poses", load_library().htk_block_poses(_ptr(geom), _ptr(th), _ptr(out)))
    return out.reshape(4, 3)


def hinge_points(
    theta: ArrayLike,
    *,
    block_size_m: float = _Geom.a,
    hinge_sides: Sequence[int] = _Geom.s,
    wheel_radius_m: float = _Geom.r,
    wheel_distance_m: float = _Geom.ell,
) -> _F32:
    """The three hinge points in frame 1: a (3, 2) array of (x_m, y_m)."""
    geom = _geometry(block_size_m, hinge_sides, wheel_radius_m, wheel_distance_m)
    th = _vector(theta, 3, "theta")
    out = np.zeros(6, dtype=np.float32)
    _check("hinge_points", load_library().htk_hinge_points(_ptr(geom), _ptr(th), _ptr(out)))
    return out.reshape(3, 2)


def locomotion_twists(
    theta: ArrayLike,
    v: float,
    phi: float,
    omega: float,
    *,
    block_size_m: float = _Geom.a,
    hinge_sides: Sequence[int] = _Geom.s,
    wheel_radius_m: float = _Geom.r,
    wheel_distance_m: float = _Geom.ell,
) -> _F32:
    """LKM: block 1's speed v (m/s) along phi (rad, frame 1) turning at omega (rad/s) -> (4, 3) twists."""
    geom = _geometry(block_size_m, hinge_sides, wheel_radius_m, wheel_distance_m)
    th = _vector(theta, 3, "theta")
    out = np.zeros(12, dtype=np.float32)
    status = load_library().htk_locomotion_twists(
        _ptr(geom), _ptr(th), float(v), float(phi), float(omega), _ptr(out)
    )
    _check("locomotion_twists", status)
    return out.reshape(4, 3)


def reconfiguration_twists(
    theta: ArrayLike,
    theta_rates: ArrayLike,
    *,
    block_size_m: float = _Geom.a,
    hinge_sides: Sequence[int] = _Geom.s,
    wheel_radius_m: float = _Geom.r,
    wheel_distance_m: float = _Geom.ell,
) -> _F32:
    """RKM: hinge rates (rad/s, all three superposed) -> (4, 3) twists with block 1 still."""
    geom = _geometry(block_size_m, hinge_sides, wheel_radius_m, wheel_distance_m)
    th = _vector(theta, 3, "theta")
    rates = _vector(theta_rates, 3, "theta_rates")
    out = np.zeros(12, dtype=np.float32)
    status = load_library().htk_reconfiguration_twists(_ptr(geom), _ptr(th), _ptr(rates), _ptr(out))
    _check("reconfiguration_twists", status)
    return out.reshape(4, 3)


def wheel_speeds(
    twist: ArrayLike,
    *,
    block_size_m: float = _Geom.a,
    hinge_sides: Sequence[int] = _Geom.s,
    wheel_radius_m: float = _Geom.r,
    wheel_distance_m: float = _Geom.ell,
) -> _F32:
    """BKM: one block's twist (vx, vy, omega) in its frame -> its 4 wheel speeds (rad/s).

    A (4, 3) array of twists gives all 16 wheels as a (4, 4) array, one row per block.
    """
    geom = _geometry(block_size_m, hinge_sides, wheel_radius_m, wheel_distance_m)
    lib = load_library()
    if np.shape(twist) == (4, 3):
        t = _vector(twist, 12, "twists")
        out = np.zeros(16, dtype=np.float32)
        _check("wheel_speeds", lib.htk_all_wheel_speeds(_ptr(geom), _ptr(t), _ptr(out)))
        return out.reshape(4, 4)
    t = _vector(twist, 3, "twist")
    out = np.zeros(4, dtype=np.float32)
    _check("wheel_speeds", lib.htk_wheel_speeds(_ptr(geom), _ptr(t), _ptr(out)))
    return out


def scale_to_limit(wheels_rad_s: ArrayLike, limit_rad_s: float) -> tuple[_F32, float]:
    """All 16 wheel speeds scaled by one factor so none exceeds the limit: (scaled, factor).

    The factor is 1 when none exceeds it; 0 (all wheels stopped) for a non-finite speed or a limit that is
    not a positive finite number.
    """
    w = _vector(wheels_rad_s, 16, "wheels_rad_s").copy()
    factor = load_library().htk_scale_to_limit(_ptr(w), float(limit_rad_s))
    return w, float(factor)


def wheel_rad_s_to_qpps(
    rate_rad_s: float, counts_per_rev: float = ENCODER_COUNTS_PER_REV, sign: int = 1
) -> int:
    """Wheel rad/s -> Roboclaw encoder counts per second, with the motor's wiring sign (+1 or -1)."""
    if sign not in (-1, 1):
        raise ValueError(f"sign must be +1 or -1, got {sign!r}")
    return int(load_library().htk_wheel_rad_s_to_qpps(float(rate_rad_s), float(counts_per_rev), sign))


def collides(
    theta: ArrayLike,
    *,
    block_size_m: float = _Geom.a,
    hinge_sides: Sequence[int] = _Geom.s,
    wheel_radius_m: float = _Geom.r,
    wheel_distance_m: float = _Geom.ell,
) -> bool:
    """True when blocks (1,3), (1,4) or (2,4) overlap (touching is not overlap)."""
    geom = _geometry(block_size_m, hinge_sides, wheel_radius_m, wheel_distance_m)
    th = _vector(theta, 3, "theta")
    hit = ctypes.c_uint8(0)
    _check("collides", load_library().htk_collides(_ptr(geom), _ptr(th), ctypes.byref(hit)))
    return bool(hit.value)


def pair_gaps(
    theta: ArrayLike,
    *,
    block_size_m: float = _Geom.a,
    hinge_sides: Sequence[int] = _Geom.s,
    wheel_radius_m: float = _Geom.r,
    wheel_distance_m: float = _Geom.ell,
) -> _F32:
    """Gaps (m) of the block pairs (1,3), (1,4), (2,4) on the best of their edge normals (0 touching,
    negative an overlap): what the firmware's path check compares with ``path_margin_m``."""
    geom = _geometry(block_size_m, hinge_sides, wheel_radius_m, wheel_distance_m)
    th = _vector(theta, 3, "theta")
    out = np.zeros(3, dtype=np.float32)
    _check("pair_gaps", load_library().htk_pair_gaps(_ptr(geom), _ptr(th), _ptr(out)))
    return out


def plan_path(
    start: ArrayLike,
    target: ArrayLike,
    *,
    mode: str = "planned",
    margin_m: float = DEFAULT_PATH_MARGIN_M,
    step_rad: float = DEFAULT_PATH_STEP_RAD,
    hinge_order: Sequence[int] = (0, 1, 2),
    block_size_m: float = _Geom.a,
    hinge_sides: Sequence[int] = _Geom.s,
    wheel_radius_m: float = _Geom.r,
    wheel_distance_m: float = _Geom.ell,
) -> tuple[int, ...] | None:
    """The path the firmware's path check takes from ``start`` to ``target`` (radians), as the corners its
    legs end at (bit h of a corner: hinge h at the target; ``(7,)`` is the straight line), or None when
    the firmware refuses the change (a colliding target, or no candidate clear of overlap and of the
    clearance ``margin_m``: docs/state_machine.md "Path check").

    ``mode``: ``planned`` (the fast controller: the straight line, else a detour), ``straight`` (the
    straight line or nothing: paper's simultaneous mode, a morph on the move) or ``hinge_by_hinge``
    (the paper's path in ``hinge_order``, 0-based)."""
    modes = {"hinge_by_hinge": 0, "straight": 1, "planned": 2}
    if mode not in modes:
        raise ValueError(f"mode must be one of {sorted(modes)}, got {mode!r}")
    order = list(hinge_order)
    if sorted(order) != [0, 1, 2]:
        raise ValueError(f"hinge_order must be a permutation of 0, 1, 2, got {hinge_order!r}")
    geom = _geometry(block_size_m, hinge_sides, wheel_radius_m, wheel_distance_m)
    a = _vector(start, 3, "start")
    b = _vector(target, 3, "target")
    order_arr = (ctypes.c_uint8 * 3)(*order)
    corners = (ctypes.c_uint8 * 3)()
    legs = ctypes.c_uint8(0)
    status = load_library().htk_plan_path(_ptr(geom), _ptr(a), _ptr(b), float(step_rad), float(margin_m),
                                          modes[mode], order_arr, corners, ctypes.byref(legs))
    if status == 3:  # collision: the firmware refuses this change
        return None
    _check("plan_path", status)
    return tuple(int(corners[k]) for k in range(legs.value))
