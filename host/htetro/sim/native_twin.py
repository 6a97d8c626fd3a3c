"""The twin's buses in C++ (``hts_twin_*``, firmware/native/twin_api.h): the 8 Roboclaws, the 3 hinge
encoders and the world's exchange loop, for the native back end.

:mod:`.roboclaw` and :mod:`.encoders` stay the readable reference; this is the same behaviour,
operation for operation, so a run gives the same bytes at the same times for a seed (the bus captures
of both are compared in tests/python/test_sim_twin_native.py). The plant and the host stay in Python.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from .config import PlantConfig, stalled_motor
from .native_fut import NativeFirmware, load_library
from .roboclaw import motor_constants

DONE, PLANT, HOST, STUCK = 0, 1, 2, 3
HOST_BUFFER_BYTES = 1 << 16  # far more than one exchange can bring (the board's take is 4096 bytes)
_CAPTURE_CHUNK = 4096
_CONFIG_COUNT = 36


class TwinIo(ctypes.Structure):
    """hts_twin_io: one hts_twin_run call's inputs and outputs."""

    _fields_ = [("until_s", ctypes.c_double), ("next_plant_s", ctypes.c_double),
                ("theta_rad", ctypes.c_double * 3), ("host_data", ctypes.POINTER(ctypes.c_uint8)),
                ("host_times_s", ctypes.POINTER(ctypes.c_double)), ("host_max", ctypes.c_int64),
                ("whole_frames", ctypes.c_int64),
                ("host_count", ctypes.c_int64), ("now_s", ctypes.c_double)]


class NativeTwinUnavailable(RuntimeError):
    """The shared library has no hts_twin_* API (an older build), or the back end is not native."""


def _lib() -> ctypes.CDLL:
    lib = load_library()
    if not hasattr(lib, "hts_twin_create"):
        raise NativeTwinUnavailable("the native library has no hts_twin_* API: rebuild with `make native`")
    if getattr(lib, "_htetro_twin_sigs", False):
        return lib
    p, dbl, u8, u32, i64 = ctypes.c_void_p, ctypes.c_double, ctypes.c_uint8, ctypes.c_uint32, ctypes.c_int64
    pd, pu8 = ctypes.POINTER(dbl), ctypes.POINTER(u8)
    sigs: dict[str, tuple[Any, list[Any]]] = {
        "hts_twin_create": (p, [p, pd, ctypes.c_size_t, ctypes.c_char_p, ctypes.c_int]),
        "hts_twin_destroy": (None, [p]),
        "hts_twin_run": (ctypes.c_int, [p, ctypes.POINTER(TwinIo)]),
        "hts_twin_motor_prepare": (ctypes.c_int, [p, dbl]),
        "hts_twin_motor_step": (None, [p, dbl, pd]),
        "hts_twin_speeds": (pd, [p]),
        "hts_twin_counts": (pd, [p]),
        "hts_twin_set_silent": (None, [p, u32, u32]),
        "hts_twin_counter": (u32, [p, ctypes.c_int]),
        "hts_twin_capture_take": (i64, [p, pd, pu8, pu8, pu8, ctypes.c_size_t]),
    }
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args
    lib._htetro_twin_sigs = True  # type: ignore[attr-defined]
    return lib


def available(fut: object) -> bool:
    """True when ``fut`` is the native back end and its library has the C++ twin."""
    if not isinstance(fut, NativeFirmware):
        return False
    try:
        _lib()
    except (NativeTwinUnavailable, OSError):
        return False
    return True


def _config(cfg: PlantConfig) -> list[float]:
    top, accel, noise = motor_constants(cfg)
    out = [float(cfg.roboclaw_first_address), float(cfg.roboclaw_count), float(cfg.roboclaw_baud),
           cfg.roboclaw_reply_latency_s, cfg.roboclaw_gap_discard_s, top, accel, noise,
           cfg.motor_time_constant_s, cfg.roboclaw_battery_v, float(cfg.encoder_baud),
           *(float(a) for a in cfg.encoder_addresses), float(cfg.encoder_register),
           float(cfg.encoder_counts_per_rev), cfg.hinge_encoder_resolution_deg,
           *(float(z) for z in cfg.encoder_zero_counts), *(float(d) for d in cfg.encoder_direction),
           cfg.encoder_reply_latency_s]
    stall = stalled_motor(cfg)
    stall_index = float(stall[0] * 2 + stall[1]) if stall is not None else -1.0
    out += [cfg.battery_drain_v_per_s, float(cfg.rc_error_address), float(cfg.rc_error_bits),
            cfg.rc_error_at_s, stall_index, cfg.wheel_stall_at_s,
            cfg.motor_free_current_a, cfg.motor_stall_current_a, cfg.roboclaw_ambient_c,
            cfg.roboclaw_heat_c_per_a2, cfg.roboclaw_thermal_tau_s, cfg.roboclaw_ispeed_step_qpps]
    assert len(out) == _CONFIG_COUNT
    return out


class _Counters:
    def __init__(self, twin: NativeTwin, names: dict[str, int]) -> None:
        self._twin = twin
        self._names = names

    def __getattr__(self, name: str) -> int:
        idx = self.__dict__.get("_names", {}).get(name)
        if idx is None:
            raise AttributeError(name)
        return int(self._twin.lib.hts_twin_counter(self._twin.handle(), idx))


class NativeRoboclaws(_Counters):
    """What the world and tests use of :class:`.roboclaw.RoboclawBusEmulator`: ``speed_qpps``,
    ``counts`` (views of the C++ state), ``silent`` (addresses), the packet counters."""

    def __init__(self, twin: NativeTwin, n: int) -> None:
        super().__init__(twin, {"bad_packets": 0, "ok_packets": 1, "baud_mismatch": 4, "speed_cycles": 6})
        self.silent: set[int] = set()
        lib, h = twin.lib, twin.handle()
        self.speed_qpps = np.ctypeslib.as_array(lib.hts_twin_speeds(h), shape=(8, 2))[:n]
        self.counts = np.ctypeslib.as_array(lib.hts_twin_counts(h), shape=(8, 2))[:n]


class NativeEncoders(_Counters):
    """What tests use of :class:`.encoders.EncoderBusEmulator`: ``silent`` (addresses), the counters."""

    def __init__(self, twin: NativeTwin) -> None:
        super().__init__(twin, {"requests_ok": 2, "bad_frames": 3, "baud_mismatch": 5})
        self.silent: set[int] = set()


class NativeTwin:
    """The C++ peers of one NativeFirmware's buses; the world drives it (World(emulators="native"))."""

    def __init__(self, fut: NativeFirmware, cfg: PlantConfig, capture: bool = False) -> None:
        self.lib = _lib()
        self.fut = fut
        self.cfg = cfg
        conf = (ctypes.c_double * _CONFIG_COUNT)(*_config(cfg))
        self._h = self.lib.hts_twin_create(fut._handle(), conf, _CONFIG_COUNT,
                                           cfg.roboclaw_version.encode("ascii", "replace"), int(capture))
        if not self._h:
            raise NativeTwinUnavailable("hts_twin_create refused the plant configuration")
        self.h = self._h  # for the hot path (handle() checks it is still open)
        self.roboclaws = NativeRoboclaws(self, cfg.roboclaw_count)
        self.encoders = NativeEncoders(self)
        self._first = cfg.roboclaw_first_address
        self._enc_addresses = cfg.encoder_addresses
        self._masks = (0, 0)
        self.host_data = (ctypes.c_uint8 * HOST_BUFFER_BYTES)()
        self.host_view = memoryview(self.host_data)
        self.host_times = (ctypes.c_double * HOST_BUFFER_BYTES)()
        self.io = TwinIo(host_data=self.host_data, host_times_s=self.host_times, host_max=HOST_BUFFER_BYTES)
        self.io_ref = ctypes.byref(self.io)
        self.run = self.lib.hts_twin_run
        self.prepare = self.lib.hts_twin_motor_prepare
        self.step = self.lib.hts_twin_motor_step
        self.noise_count = 2 * cfg.roboclaw_count
        self.noise_buf = (ctypes.c_double * 16)()

    def handle(self) -> int:
        if not self._h:
            raise RuntimeError("the native twin is closed")
        return int(self._h)

    def sync_silent(self) -> None:
        """Pushes the fault-injection sets (addresses) to C++ as masks, when they changed."""
        if not self.roboclaws.silent and not self.encoders.silent and self._masks == (0, 0):
            return
        rc = sum(1 << (a - self._first) for a in self.roboclaws.silent if 0 <= a - self._first < 32)
        enc = sum(1 << j for j, a in enumerate(self._enc_addresses) if a in self.encoders.silent)
        if (rc, enc) != self._masks:
            self._masks = (rc, enc)
            self.lib.hts_twin_set_silent(self._h, rc, enc)

    def capture_take(self) -> list[tuple[float, int, int, int]]:
        """(time, port, direction 0 from / 1 to the firmware, byte) recorded since the last take."""
        t = (ctypes.c_double * _CAPTURE_CHUNK)()
        port = (ctypes.c_uint8 * _CAPTURE_CHUNK)()
        direction = (ctypes.c_uint8 * _CAPTURE_CHUNK)()
        data = (ctypes.c_uint8 * _CAPTURE_CHUNK)()
        out: list[tuple[float, int, int, int]] = []
        while True:
            n = self.lib.hts_twin_capture_take(self._h, t, port, direction, data, _CAPTURE_CHUNK)
            out += zip(t[:n], port[:n], direction[:n], data[:n], strict=True)
            if n < _CAPTURE_CHUNK:
                return out

    def close(self) -> None:
        if self._h:
            self.lib.hts_twin_destroy(self._h)
            self._h = None
