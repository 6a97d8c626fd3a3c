"""The native back end of the twin: the firmware core compiled for the host, via the hts_* C API."""

from __future__ import annotations

import contextlib
import ctypes
import os
from pathlib import Path

from .fut import PORT_NAMES

RESET_CAUSES = {"power_on": 0, "external": 1, "brown_out": 2, "watchdog": 3, "software": 4}
_READ_CHUNK = 4096
_PORTS = (0, 1, 2)
_NOTHING: tuple[bytes, list[float]] = (b"", [])  # a port with no new bytes (never appended to)


class NativeLibraryError(RuntimeError):
    """The shared library is missing or lacks the simulator API."""


def _library_path() -> Path:
    env = os.environ.get("HTETRO_NATIVE_LIB")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent.parent / "_native" / "libhtetro_native.so"


_lib: ctypes.CDLL | None = None


def load_library() -> ctypes.CDLL:
    global _lib
    if _lib is not None:
        return _lib
    path = _library_path()
    if not path.exists():
        raise NativeLibraryError(f"{path} not found: build it with `make native`")
    lib = ctypes.CDLL(str(path))
    if not hasattr(lib, "hts_create"):
        raise NativeLibraryError(f"{path} has no simulator API (hts_create): rebuild with `make native`")
    if not hasattr(lib, "hts_advance_take"):
        raise NativeLibraryError(f"{path} is older than this package (no hts_advance_take): rebuild with "
                                 "`make native`")
    p = ctypes.c_void_p
    u8, u32, dbl, sz = ctypes.c_uint8, ctypes.c_uint32, ctypes.c_double, ctypes.c_size_t
    sigs: dict[str, tuple[type | None, list[type]]] = {
        "hts_create": (p, [u32]),
        "hts_destroy": (None, [p]),
        "hts_now_us": (dbl, [p]),
        "hts_advance": (dbl, [p, dbl]),
        "hts_read_tx": (ctypes.c_int64, [p, u8, ctypes.POINTER(u8), ctypes.POINTER(dbl), sz]),
        "hts_tx_ready": (u32, [p]),
        "hts_advance_read": (dbl, [p, dbl, ctypes.POINTER(u8), ctypes.POINTER(dbl), ctypes.POINTER(u8), sz,
                                   ctypes.POINTER(ctypes.c_int64)]),
        "hts_advance_take": (dbl, [p, dbl, ctypes.POINTER(u8), ctypes.POINTER(dbl), sz,
                                   ctypes.POINTER(ctypes.c_int64)]),
        "hts_read_all": (ctypes.c_int64,
                         [p, ctypes.POINTER(u8), ctypes.POINTER(dbl), ctypes.POINTER(u8), sz]),
        "hts_write_rx": (ctypes.c_int, [p, u8, ctypes.c_char_p, sz, dbl]),
        "hts_baud": (u32, [p, u8]),
        "hts_rx_overruns": (u32, [p, u8]),
        "hts_reset": (ctypes.c_int, [p, u8]),
        "hts_reset_cause": (u8, [p]),
        "hts_reset_count": (u32, [p]),
        "hts_eeprom_size": (u32, [p]),
        "hts_eeprom_get": (sz, [p, ctypes.POINTER(u8), sz]),
        "hts_eeprom_set": (ctypes.c_int, [p, ctypes.c_char_p, sz]),
        "hts_eeprom_writes": (u32, [p]),
        "hts_hinge_check": (u8, [p, ctypes.POINTER(ctypes.c_float)]),
        "hts_motor_lag": (ctypes.c_uint32, [p, ctypes.POINTER(ctypes.c_float)]),
    }
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args
    _lib = lib
    return lib


def _check_port(port: int) -> None:
    if port not in (0, 1, 2):
        raise ValueError(f"no such port {port}: expected 0 ({PORT_NAMES[0]}), 1 ({PORT_NAMES[1]}) "
                         f"or 2 ({PORT_NAMES[2]})")


class NativeFirmware:
    """One simulated board running one firmware instance (FirmwareUnderTest)."""

    def __init__(self, poll_quantum_us: int = 25, eeprom: bytes | None = None) -> None:
        self._lib = load_library()
        self._h = self._lib.hts_create(poll_quantum_us)
        if not self._h:
            raise NativeLibraryError("hts_create failed")
        self._data = (ctypes.c_uint8 * _READ_CHUNK)()
        self._times = (ctypes.c_double * _READ_CHUNK)()
        self._ports = (ctypes.c_uint8 * _READ_CHUNK)()
        self._count = ctypes.c_int64(0)
        self._counts = (ctypes.c_int64 * 3)()
        self._data_view = memoryview(self._data)
        self._advance_take = self._lib.hts_advance_take
        self._write_rx = self._lib.hts_write_rx
        self._baud = self._lib.hts_baud
        if eeprom is not None:
            self.set_eeprom(eeprom)
            self.reset("power_on")

    def _handle(self) -> int:
        if not self._h:
            raise RuntimeError("the simulated board is closed")
        return self._h

    def now_s(self) -> float:
        return float(self._lib.hts_now_us(self._handle())) * 1e-6

    def advance(self, until_s: float) -> float:
        return float(self._lib.hts_advance(self._handle(), until_s * 1e6)) * 1e-6

    def read(self, port: int) -> list[tuple[float, int]]:
        _check_port(port)
        out: list[tuple[float, int]] = []
        while True:
            n = self._lib.hts_read_tx(self._handle(), port, self._data, self._times, _READ_CHUNK)
            if n <= 0:
                return out
            data = ctypes.string_at(self._data, n)
            times = self._times[:n]
            out.extend(zip([t * 1e-6 for t in times], data, strict=True))
            if n < _READ_CHUNK:
                return out

    def read_all(self) -> list[list[tuple[float, int]]]:
        """read() of the three ports in one call (an optional extra of this back end)."""
        out: list[list[tuple[float, int]]] = [[], [], []]
        while True:
            n = self._lib.hts_read_all(self._handle(), self._data, self._times, self._ports, _READ_CHUNK)
            if n <= 0:
                return out
            for k, part in enumerate(self._split(n)):
                out[k] += part
            if n < _READ_CHUNK:
                return out

    def advance_read(self, until_s: float) -> tuple[float, list[list[tuple[float, int]]] | None]:
        """advance() then read_all() in one call; None instead of three empty lists when nothing came."""
        n = self._count
        reached = self._lib.hts_advance_read(self._handle(), until_s * 1e6, self._data, self._times,
                                             self._ports, _READ_CHUNK, ctypes.byref(n))
        if n.value <= 0:
            return reached * 1e-6, None
        out = self._split(n.value)
        if n.value == _READ_CHUNK:  # more waiting than one chunk holds
            for k, more in enumerate(self.read_all()):
                out[k] += more
        return reached * 1e-6, out

    def advance_take(self, until_s: float) -> tuple[float, list[tuple[bytes, list[float]]] | None]:
        """advance() then every port's new bytes, as ``(data, finish times in s)`` per port, in one C call;
        None instead of three empty parts when nothing came (an optional extra of this back end: the
        twin's hot path, free of per-byte Python objects)."""
        counts = self._counts
        reached = self._advance_take(self._h or self._handle(), until_s, self._data, self._times, _READ_CHUNK,
                                     counts)
        n0, n1, n2 = counts
        n = n0 + n1 + n2
        if n <= 0:
            return reached, None
        data = self._data_view[:n].tobytes()
        times = self._times[:n]
        if n1 == n:  # the usual case: only the Roboclaw bus spoke
            out = [_NOTHING, (data, times), _NOTHING]
        else:
            a, b = n0, n0 + n1
            out = [(data[:a], times[:a]) if n0 else _NOTHING, (data[a:b], times[a:b]) if n1 else _NOTHING,
                   (data[b:], times[b:]) if n2 else _NOTHING]
        if n == _READ_CHUNK:  # more waiting than one chunk holds
            for k, more in enumerate(self.read_all()):
                if more:
                    out[k] = (out[k][0] + bytes(x for _, x in more), out[k][1] + [t for t, _ in more])
        return reached, out

    def _split(self, n: int) -> list[list[tuple[float, int]]]:
        # hts_read_all stores the ports one after another: cut at the counts, no per-byte dispatch.
        data = ctypes.string_at(self._data, n)
        ports = ctypes.string_at(self._ports, n)
        times = self._times[:n]
        out: list[list[tuple[float, int]]] = []
        start = 0
        for port in range(3):
            end = start + ports.count(port)
            out.append(list(zip([t * 1e-6 for t in times[start:end]], data[start:end], strict=True))
                       if end > start else [])
            start = end
        return out

    def tx_ready(self) -> int:
        """Bit p set: port p has bytes for read(p) (an optional extra of this back end)."""
        return int(self._lib.hts_tx_ready(self._handle()))

    def write(self, port: int, data: bytes, start_s: float) -> None:
        if port not in _PORTS:
            _check_port(port)
        if not data:
            return
        rc = self._write_rx(self._h or self._handle(), port, data if type(data) is bytes else bytes(data),
                            len(data), start_s * 1e6)
        if rc == -2:
            return  # the firmware has not enabled this UART: the bytes are lost, as on the board
        if rc != 0:
            raise RuntimeError(f"hts_write_rx failed ({rc})")

    def baud(self, port: int) -> int:
        if port not in _PORTS:
            _check_port(port)
        return int(self._baud(self._handle(), port))

    def rx_overruns(self, port: int) -> int:
        _check_port(port)
        return int(self._lib.hts_rx_overruns(self._handle(), port))

    def reset(self, cause: str = "power_on") -> None:
        code = RESET_CAUSES.get(cause)
        if code is None:
            raise ValueError(f"unknown reset cause {cause!r}: expected one of {', '.join(RESET_CAUSES)}")
        self._lib.hts_reset(self._handle(), code)

    def reset_cause(self) -> str:
        code = int(self._lib.hts_reset_cause(self._handle()))
        return next((k for k, v in RESET_CAUSES.items() if v == code), "unknown")

    def reset_count(self) -> int:
        return int(self._lib.hts_reset_count(self._handle()))

    def eeprom(self) -> bytes:
        size = int(self._lib.hts_eeprom_size(self._handle()))
        buf = (ctypes.c_uint8 * size)()
        n = self._lib.hts_eeprom_get(self._handle(), buf, size)
        return bytes(buf[:n])

    def set_eeprom(self, image: bytes) -> None:
        if self._lib.hts_eeprom_set(self._handle(), bytes(image), len(image)) != 0:
            raise ValueError(f"EEPROM image of {len(image)} bytes does not fit "
                             f"{self._lib.hts_eeprom_size(self._handle())} bytes")

    def eeprom_writes(self) -> int:
        return int(self._lib.hts_eeprom_writes(self._handle()))

    def hinge_check(self) -> tuple[int, list[float], list[float]]:
        """The encoder cross-check's state (firmware/core/hinge_check.h): (distrusted mask, each hinge's
        disagreement in rad, the disagreement it may have now in rad)."""
        out = (ctypes.c_float * 6)()
        mask = int(self._lib.hts_hinge_check(self._handle(), out))
        return mask, [float(v) for v in out[:3]], [float(v) for v in out[3:]]

    def motor_lag(self) -> tuple[float, float, float, int]:
        """The motors' lag as the fast controller estimates it (firmware/core/motor_lag.h):
        (persistence per cycle, the disturbance counter's engagement 0..1, its gain now, fits taken)."""
        out = (ctypes.c_float * 3)()
        fits = int(self._lib.hts_motor_lag(self._handle(), out))
        return float(out[0]), float(out[1]), float(out[2]), fits

    def close(self) -> None:
        if self._h:
            self._lib.hts_destroy(self._h)
            self._h = 0

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()
