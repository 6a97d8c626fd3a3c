"""The simavr back end of the twin: the real ``firmware.elf`` on an emulated ATmega2560.

:class:`AvrFirmware` implements :class:`htetro.sim.fut.FirmwareUnderTest` through the ``htsa_*`` C API
of ``libhtetro_simavr.so`` (``firmware/simavr/harness.c``, built by ``make native`` when libsimavr is
installed). Simulated time is the AVR's cycle count: seconds = cycles / 16 MHz. Beyond the interface
it exposes what only the binary can show, for the tests and ``bench/avr_bench.py``: the reset cause
the chip saw, UART counters (bytes the real 2-byte RX FIFO would have lost), SRAM, the lowest stack
pointer, and a function profiler by ELF symbol.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path

from .._hexfile import BOOT_SECTION_START, HexFileError, read_hex
from .fut import PORT_NAMES

# The 2560 has no software reset: a firmware reboots through its watchdog, so "software" is not here.
RESET_CAUSES = {"power_on": 0, "external": 1, "brown_out": 2, "watchdog": 3}
DEFAULT_HZ = 16_000_000
STANDARD_BAUDS = (2400, 4800, 9600, 14400, 19200, 28800, 38400, 57600, 76800, 115200, 230400, 250000,
                  460800, 500000, 1000000, 2000000)
BAUD_TOLERANCE = 0.025  # what an 8N1 link between two UARTs tolerates in total
_READ_CHUNK = 4096
_STAT_NAMES = ("rx_dropped_uart_off", "rx_hw_overruns", "rx_held_by_xoff", "tx_bytes", "rx_bytes")
_ADVANCE_ERRORS = {-1: "crashed", -2: "stopped for good", -3: "stopped"}


class AvrLibraryError(RuntimeError):
    """libhtetro_simavr.so is missing (libsimavr was not found at build time) or incomplete."""


class AvrFirmwareError(RuntimeError):
    """The emulated core stopped: illegal instruction, jump out of flash, or sleep with interrupts off."""


def repo_root() -> Path:
    return Path(__file__).resolve().parents[3]


def default_elf_path() -> Path:
    """$HTETRO_AVR_ELF, else the source tree's build/avr/firmware.elf, else the one a wheel carries."""
    env = os.environ.get("HTETRO_AVR_ELF")
    if env:
        return Path(env)
    built = repo_root() / "build" / "avr" / "firmware.elf"
    packaged = Path(__file__).resolve().parent.parent / "firmware" / "firmware.elf"
    return packaged if not built.exists() and packaged.exists() else built


# The Arduino Mega's stk500v2 bootloader as Debian's arduino-core-avr ships it (also in the Arduino IDE's
# hardware/arduino/avr); HTETRO_BOOTLOADER_HEX names another one.
_BOOTLOADER_DIRS = ("/usr/share/arduino/hardware/arduino/avr",
                    "/usr/local/share/arduino/hardware/arduino/avr",
                    "/opt/arduino/hardware/arduino/avr")
_BOOTLOADER_FILE = "bootloaders/stk500v2/stk500boot_v2_mega2560.hex"


def default_bootloader_path() -> Path:
    env = os.environ.get("HTETRO_BOOTLOADER_HEX")
    if env:
        return Path(env)
    for d in _BOOTLOADER_DIRS:
        if (Path(d) / _BOOTLOADER_FILE).is_file():
            return Path(d) / _BOOTLOADER_FILE
    raise FileNotFoundError(f"no {Path(_BOOTLOADER_FILE).name}: install arduino-core-avr or set "
                            "HTETRO_BOOTLOADER_HEX")


def library_path() -> Path:
    env = os.environ.get("HTETRO_SIMAVR_LIB")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent.parent / "_native" / "libhtetro_simavr.so"


_lib: ctypes.CDLL | None = None


def load_library() -> ctypes.CDLL:
    global _lib
    if _lib is not None:
        return _lib
    path = library_path()
    if not path.exists():
        raise AvrLibraryError(f"{path} not found: install simavr and libsimavr-dev, then `make native`")
    lib = ctypes.CDLL(str(path))
    p = ctypes.c_void_p
    u8, u16, u32, u64, sz = ctypes.c_uint8, ctypes.c_uint16, ctypes.c_uint32, ctypes.c_uint64, ctypes.c_size_t
    i64, cint = ctypes.c_int64, ctypes.c_int
    pu8, pu64 = ctypes.POINTER(u8), ctypes.POINTER(u64)
    sigs: dict[str, tuple[type | None, list[type]]] = {
        "htsa_open": (p, [ctypes.c_char_p, u32, ctypes.c_char_p, sz]),
        "htsa_close": (None, [p]),
        "htsa_now": (u64, [p]),
        "htsa_frequency": (u32, [p]),
        "htsa_advance": (cint, [p, u64, pu64]),
        "htsa_read_tx": (i64, [p, u8, pu8, pu64, sz]),
        "htsa_write_rx": (cint, [p, u8, ctypes.c_char_p, sz, u64]),
        "htsa_baud": (u32, [p, u8]),
        "htsa_byte_cycles": (u32, [p, u8]),
        "htsa_stat": (u64, [p, u8, u8]),
        "htsa_reset": (cint, [p, u8]),
        "htsa_reset_cause": (u8, [p]),
        "htsa_reset_count": (u32, [p]),
        "htsa_watchdog_resets": (u32, [p]),
        "htsa_eeprom_size": (u32, [p]),
        "htsa_eeprom_get": (sz, [p, pu8, sz]),
        "htsa_eeprom_set": (cint, [p, ctypes.c_char_p, sz]),
        "htsa_data_read": (cint, [p, u32, pu8, sz]),
        "htsa_ramend": (u32, [p]),
        "htsa_pc": (u32, [p]),
        "htsa_sp": (u16, [p]),
        "htsa_sp_min": (u16, [p]),
        "htsa_sp_min_clear": (None, [p]),
        "htsa_state": (cint, [p]),
        "htsa_error": (ctypes.c_char_p, [p]),
        "htsa_hang_main_loop": (cint, [p, u32]),
        "htsa_profile_add": (cint, [p, u32]),
        "htsa_profile_take": (i64, [p, cint, pu64, pu64, sz]),
        "htsa_profile_calls": (u64, [p, cint]),
        "htsa_load_bootloader": (cint, [p, u32, ctypes.c_char_p, sz]),
        "htsa_bootloader_pc": (u32, [p]),
        "htsa_flash_read": (cint, [p, u32, pu8, sz]),
    }
    for name, (res, args) in sigs.items():
        try:
            fn = getattr(lib, name)
        except AttributeError as exc:
            raise AvrLibraryError(f"{path} lacks {name}: rebuild with `make native`") from exc
        fn.restype = res
        fn.argtypes = args
    _lib = lib
    return lib


def simavr_available() -> bool:
    try:
        load_library()
    except (AvrLibraryError, OSError):
        return False
    return True


# ---- a small ELF32 reader: section sizes and the symbol table (enough for an AVR ELF) ----

EM_AVR = 83


@dataclass(frozen=True)
class ElfSymbol:
    name: str
    value: int
    size: int
    kind: int  # STT_* (0 notype, 1 object, 2 func)


@dataclass(frozen=True)
class ElfInfo:
    sections: dict[str, tuple[int, int]]  # name -> (address, size)
    symbols: dict[str, ElfSymbol]

    def section_size(self, name: str) -> int:
        return self.sections.get(name, (0, 0))[1]

    @property
    def flash_bytes(self) -> int:
        """What goes into flash: code and constants, plus the initial values of .data."""
        return self.section_size(".text") + self.section_size(".data")

    @property
    def static_sram_bytes(self) -> int:
        return self.section_size(".data") + self.section_size(".bss") + self.section_size(".noinit")

    def find(self, *parts: str) -> ElfSymbol | None:
        """The first symbol whose (mangled) name is exactly parts[0], or contains every part."""
        if len(parts) == 1 and parts[0] in self.symbols:
            return self.symbols[parts[0]]
        for name, sym in sorted(self.symbols.items()):
            if all(p in name for p in parts):
                return sym
        return None


def read_elf(path: str | os.PathLike[str]) -> ElfInfo:
    data = Path(path).read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 1 or data[5] != 1:
        raise ValueError(f"{path}: not a little-endian 32-bit ELF (an AVR firmware is one)")
    machine, = struct.unpack_from("<H", data, 0x12)
    if machine != EM_AVR:
        raise ValueError(f"{path}: an ELF for machine {machine}, not for the AVR ({EM_AVR})")
    shoff, = struct.unpack_from("<I", data, 0x20)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x2E)
    heads = [struct.unpack_from("<IIIIIIIIII", data, shoff + i * shentsize) for i in range(shnum)]
    names_off = heads[shstrndx][4]

    def cstr(off: int) -> str:
        end = data.index(b"\0", off)
        return data[off:end].decode("ascii", "replace")

    sections: dict[str, tuple[int, int]] = {}
    symbols: dict[str, ElfSymbol] = {}
    for h in heads:
        name = cstr(names_off + h[0])
        sections[name] = (h[3], h[5])
        if h[1] == 2:  # SHT_SYMTAB
            strtab_off = heads[h[6]][4]
            for k in range(h[5] // 16):
                entry = h[4] + k * 16
                st_name, value, size, info, _other, _shndx = struct.unpack_from("<IIIBBH", data, entry)
                if st_name:
                    symbols[cstr(strtab_off + st_name)] = ElfSymbol(cstr(strtab_off + st_name), value, size,
                                                                     info & 0xF)
    return ElfInfo(sections, symbols)


def _check_port(port: int) -> None:
    if port not in (0, 1, 2):
        raise ValueError(f"no such port {port}: expected 0 ({PORT_NAMES[0]}), 1 ({PORT_NAMES[1]}) "
                         f"or 2 ({PORT_NAMES[2]})")


# SRAM addresses are offset by this in the ELF's address space (avr-gcc's linker convention).
ELF_SRAM_OFFSET = 0x800000


class AvrFirmware:
    """``firmware.elf`` on one emulated ATmega2560 at 16 MHz (FirmwareUnderTest)."""

    def __init__(self, elf_path: str | os.PathLike[str] | None = None, *, freq_hz: int = DEFAULT_HZ,
                 eeprom: bytes | None = None, bootloader: str | os.PathLike[str] | None = None,
                 erased: bool = False) -> None:
        """``bootloader``: an Intel HEX bootloader for the boot section (BOOTRST programmed, so every
        reset starts it, as on an Arduino Mega); ``erased``: no application, the flash is blank
        (``elf_path`` is then only the ELF whose symbols the measurements use, if it exists)."""
        self.elf_path = Path(elf_path) if elf_path is not None else default_elf_path()
        if not erased and not self.elf_path.exists():
            raise FileNotFoundError(f"{self.elf_path} not found: build the firmware with `make avr`")
        self.elf = read_elf(self.elf_path) if self.elf_path.exists() else ElfInfo({}, {})
        self._lib = load_library()
        err = ctypes.create_string_buffer(512)
        self._h = self._lib.htsa_open(None if erased else str(self.elf_path).encode(), freq_hz, err, len(err))
        if not self._h:
            raise AvrLibraryError(f"cannot load {self.elf_path}: {err.value.decode(errors='replace')}")
        self.freq_hz = int(self._lib.htsa_frequency(self._h))
        self._data = (ctypes.c_uint8 * _READ_CHUNK)()
        self._times = (ctypes.c_uint64 * _READ_CHUNK)()
        self.bootloader_path = Path(bootloader) if bootloader is not None else None
        if self.bootloader_path is not None:
            try:
                image = read_hex(self.bootloader_path)
                if image.start < BOOT_SECTION_START:
                    raise HexFileError(f"{self.bootloader_path.name} starts at 0x{image.start:05x}, below "
                                       f"the boot section (0x{BOOT_SECTION_START:05x}): not a bootloader")
            except HexFileError:
                self.close()
                raise
            data = image.flat()
            if self._lib.htsa_load_bootloader(self._h, image.start, data, len(data)) != 0:
                self.close()
                raise AvrLibraryError(f"cannot load the bootloader {self.bootloader_path}")
        if eeprom is not None:
            self.set_eeprom(eeprom)
            self.reset("power_on")

    def _handle(self) -> int:
        if not self._h:
            raise RuntimeError("the emulated board is closed")
        return int(self._h)

    def _cycles(self, t_s: float) -> int:
        # Rounded up, so that after advance(t) now_s() >= t holds in floating point too.
        cycles = max(0, math.ceil(t_s * self.freq_hz - 1e-6))
        while cycles / self.freq_hz < t_s:
            cycles += 1
        return cycles

    # ---- FirmwareUnderTest ----

    def now_cycles(self) -> int:
        return int(self._lib.htsa_now(self._handle()))

    def now_s(self) -> float:
        return self.now_cycles() / self.freq_hz

    def advance(self, until_s: float) -> float:
        reached = ctypes.c_uint64(0)
        rc = self._lib.htsa_advance(self._handle(), self._cycles(until_s), ctypes.byref(reached))
        if rc < 0:
            msg = self._lib.htsa_error(self._handle()).decode(errors="replace")
            raise AvrFirmwareError(f"{self.elf_path.name}: {_ADVANCE_ERRORS.get(rc, 'failed')}: {msg}")
        return reached.value / self.freq_hz

    def read_cycles(self, port: int) -> list[tuple[int, int]]:
        """As :meth:`read`, with the finish time in CPU cycles."""
        _check_port(port)
        out: list[tuple[int, int]] = []
        while True:
            n = self._lib.htsa_read_tx(self._handle(), port, self._data, self._times, _READ_CHUNK)
            if n <= 0:
                return out
            out.extend(zip(self._times[:n], ctypes.string_at(self._data, n), strict=True))
            if n < _READ_CHUNK:
                return out

    def read(self, port: int) -> list[tuple[float, int]]:
        return [(c / self.freq_hz, b) for c, b in self.read_cycles(port)]

    def write(self, port: int, data: bytes, start_s: float) -> None:
        _check_port(port)
        if not data:
            return
        rc = self._lib.htsa_write_rx(self._handle(), port, bytes(data), len(data), self._cycles(start_s))
        if rc == -2:
            return  # the firmware has not enabled this UART's receiver: the bytes are lost, as on the board
        if rc != 0:
            raise RuntimeError(f"htsa_write_rx failed ({rc})")

    def baud(self, port: int) -> int:
        """The standard rate the firmware's UART setting serves: the divisor is rounded, so 115200 at
        16 MHz is really 117647 (+2.1%, which a UART tolerates); :meth:`actual_baud` has the exact rate.
        0 while the UART is off."""
        actual = self.actual_baud(port)
        nearest = min(STANDARD_BAUDS, key=lambda b: abs(b - actual))
        return nearest if actual and abs(actual - nearest) <= BAUD_TOLERANCE * nearest else actual

    def actual_baud(self, port: int) -> int:
        _check_port(port)
        return int(self._lib.htsa_baud(self._handle(), port))

    def reset(self, cause: str = "power_on") -> None:
        code = RESET_CAUSES.get(cause)
        if code is None:
            hint = " (the ATmega2560 reboots through its watchdog)" if cause == "software" else ""
            known = ", ".join(RESET_CAUSES)
            raise ValueError(f"unknown reset cause {cause!r}{hint}: expected one of {known}")
        self._lib.htsa_reset(self._handle(), code)

    def eeprom(self) -> bytes:
        size = int(self._lib.htsa_eeprom_size(self._handle()))
        buf = (ctypes.c_uint8 * size)()
        n = self._lib.htsa_eeprom_get(self._handle(), buf, size)
        return bytes(buf[:n])

    def close(self) -> None:
        if self._h:
            self._lib.htsa_close(self._h)
            self._h = 0

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()

    def __enter__(self) -> AvrFirmware:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- what the emulated chip adds ----

    def set_eeprom(self, image: bytes) -> None:
        if self._lib.htsa_eeprom_set(self._handle(), bytes(image), len(image)) != 0:
            raise ValueError(f"EEPROM image of {len(image)} bytes does not fit "
                             f"{self._lib.htsa_eeprom_size(self._handle())} bytes")

    @property
    def bootloader_address(self) -> int:
        """Byte address of the bootloader the reset vector points at; 0 without one."""
        return int(self._lib.htsa_bootloader_pc(self._handle()))

    def read_flash(self, addr: int, n: int) -> bytes:
        buf = (ctypes.c_uint8 * n)()
        if self._lib.htsa_flash_read(self._handle(), addr, buf, n) != 0:
            raise ValueError(f"flash 0x{addr:05x}+{n} is outside the 256 KB")
        return bytes(buf)

    def reset_cause(self) -> str:
        code = int(self._lib.htsa_reset_cause(self._handle()))
        return next((k for k, v in RESET_CAUSES.items() if v == code), "unknown")

    def reset_count(self) -> int:
        return int(self._lib.htsa_reset_count(self._handle()))

    def watchdog_resets(self) -> int:
        """Resets the emulated watchdog made on its own (a main loop that stopped feeding it)."""
        return int(self._lib.htsa_watchdog_resets(self._handle()))

    def byte_cycles(self, port: int) -> int:
        _check_port(port)
        return int(self._lib.htsa_byte_cycles(self._handle(), port))

    def uart_stats(self, port: int) -> dict[str, int]:
        _check_port(port)
        return {name: int(self._lib.htsa_stat(self._handle(), port, i)) for i, name in enumerate(_STAT_NAMES)}

    def read_sram(self, addr: int, n: int) -> bytes:
        """Data space (registers, I/O, SRAM) at addr; ELF addresses (0x80xxxx) are accepted too."""
        if addr >= ELF_SRAM_OFFSET:
            addr -= ELF_SRAM_OFFSET
        buf = (ctypes.c_uint8 * n)()
        if self._lib.htsa_data_read(self._handle(), addr, buf, n) != 0:
            raise ValueError(f"data space 0x{addr:04x}+{n} is outside 0..0x{self.ramend:04x}")
        return bytes(buf)

    def read_symbol(self, name: str) -> bytes:
        sym = self.elf.symbols.get(name)
        if sym is None or sym.size == 0:
            raise KeyError(f"{self.elf_path.name} has no data symbol {name!r}")
        return self.read_sram(sym.value, sym.size)

    @property
    def ramend(self) -> int:
        return int(self._lib.htsa_ramend(self._handle()))

    def pc(self) -> int:
        return int(self._lib.htsa_pc(self._handle()))

    def sp(self) -> int:
        return int(self._lib.htsa_sp(self._handle()))

    def sp_min(self) -> int:
        """Lowest stack pointer since the last reset: the deepest the stack has been."""
        return int(self._lib.htsa_sp_min(self._handle()))

    def clear_sp_min(self) -> None:
        self._lib.htsa_sp_min_clear(self._handle())

    def hang_main_loop(self) -> None:
        """Make the main loop hang, as a firmware bug would: the PC goes to avr-libc's
        ``__stop_program`` (a jump to itself) from a point in the main line with interrupts enabled,
        so the ISRs go on but nothing feeds the watchdog. Its reset ends the hang."""
        sym = self.elf.symbols.get("__stop_program")
        if sym is None:
            raise KeyError(f"{self.elf_path.name} has no __stop_program (avr-libc's endless loop)")
        rc = int(self._lib.htsa_hang_main_loop(self._handle(), sym.value))
        if rc != 0:
            msg = self._lib.htsa_error(self._handle()).decode(errors="replace")
            raise AvrFirmwareError(f"could not hang the main loop ({rc}): {msg}")

    def profile(self, address: int) -> int:
        """Start timing every call of the function at this byte address; returns a profile slot."""
        slot = int(self._lib.htsa_profile_add(self._handle(), address))
        if slot < 0:
            raise RuntimeError("all profiler slots are in use")
        return slot

    def profile_symbol(self, *name_parts: str) -> int:
        sym = self.elf.find(*name_parts)
        if sym is None or sym.kind != 2:
            raise KeyError(f"{self.elf_path.name} has no function matching {name_parts}")
        return self.profile(sym.value)

    def profile_take(self, slot: int) -> list[tuple[int, int]]:
        """Calls completed since the last take: (start cycle, cycles taken, interrupts included).

        Every call is kept however long the run, so figures over the list are exact."""
        out: list[tuple[int, int]] = []
        starts = (ctypes.c_uint64 * _READ_CHUNK)()
        cycles = (ctypes.c_uint64 * _READ_CHUNK)()
        while True:
            n = int(self._lib.htsa_profile_take(self._handle(), slot, starts, cycles, _READ_CHUNK))
            if n == -2:
                raise MemoryError(f"profiler slot {slot} lost a record: out of memory")
            if n < 0:
                raise ValueError(f"no profiler slot {slot}")
            out.extend(zip(starts[:n], cycles[:n], strict=True))
            if n < _READ_CHUNK:
                return out

    def profile_calls(self, slot: int) -> int:
        return int(self._lib.htsa_profile_calls(self._handle(), slot))
