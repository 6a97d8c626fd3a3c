#!/usr/bin/env python3
"""Flash and static SRAM of an AVR firmware ELF, checked against the budgets.

Prints one JSON object on stdout or to --out (and, with --human, a one-line summary on
stderr); exits 1 when static SRAM (.data + .bss + .noinit) or flash (.text + .data: the
data initialisers live in flash) exceed their limits, or when the PROGMEM tables (which
the linker puts first, before __ctors_start) end past the 64 KiB that pgm_read_* (LPM
with the 16-bit Z pointer) reaches; 2 when the file is not an ELF.
Reads the ELF section and symbol tables itself: no binutils needed.
"""

from __future__ import annotations

import argparse
import configparser
import json
import shutil
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

SRAM_PLAN = Path(__file__).resolve().parents[1] / "firmware/arduino/sram.ini"


def sram_plan(path: Path = SRAM_PLAN) -> dict[str, int]:
    """The SRAM plan's figures (firmware/arduino/sram.ini, which the link and pio read too)."""
    parser = configparser.ConfigParser()
    if not parser.read(path):
        raise OSError(f"cannot read the SRAM plan {path}")
    return {key: int(value, 0) for key, value in parser["htetro_sram"].items()}


SRAM_LIMIT_BYTES = sram_plan()["static_budget_bytes"]
# Half the 256 KB, and inside the 128 KiB an indirect call reaches without EIND trampolines.
# Code past 64 KiB is fine on the Mega: only the PROGMEM tables must sit below it (checked).
FLASH_LIMIT_BYTES = 128 * 1024
PROGMEM_REACH_BYTES = 64 * 1024
_PROGMEM_END_SYMBOL = "__ctors_start"  # avr-libc's linker script: .progmem* ends here

_RAM_SECTIONS = (".data", ".bss", ".noinit")
_FLASH_SECTIONS = (".text", ".data")
_SHT_SYMTAB = 2
_STT_OBJECT = 1


@dataclass(frozen=True)
class Section:
    name: str
    size: int
    kind: int
    offset: int
    link: int
    entsize: int


class ElfError(ValueError):
    """The file is not a 32-bit little-endian ELF with a section table."""


def _sections(data: bytes) -> list[Section]:
    if data[:4] != b"\x7fELF" or data[4] != 1 or data[5] != 1:
        raise ElfError("not a 32-bit little-endian ELF file")
    shoff, = struct.unpack_from("<I", data, 0x20)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x2E)
    if shoff == 0 or shnum == 0:
        raise ElfError("ELF file has no section table")
    raw = [struct.unpack_from("<IIIIIIIIII", data, shoff + i * shentsize) for i in range(shnum)]
    names_off = raw[shstrndx][4]

    def name_at(off: int) -> str:
        end = data.index(b"\0", names_off + off)
        return data[names_off + off:end].decode("ascii", "replace")

    return [Section(name_at(r[0]), r[5], r[1], r[4], r[6], r[9]) for r in raw]


def _largest_ram_symbols(data: bytes, sections: list[Section], count: int) -> list[dict[str, object]]:
    ram_index = {i for i, s in enumerate(sections) if s.name in _RAM_SECTIONS}
    symtab = next((s for s in sections if s.kind == _SHT_SYMTAB), None)
    if symtab is None or symtab.entsize == 0:
        return []
    strtab = sections[symtab.link]
    found: list[dict[str, object]] = []
    for i in range(symtab.size // symtab.entsize):
        name_off, _value, size, info, _other, shndx = struct.unpack_from(
            "<IIIBBH", data, symtab.offset + i * symtab.entsize)
        if shndx in ram_index and size > 0 and (info & 0xF) == _STT_OBJECT:
            start = strtab.offset + name_off
            name = data[start:data.index(b"\0", start)].decode("ascii", "replace")
            found.append({"symbol": name, "bytes": size, "section": sections[shndx].name})
    found.sort(key=lambda s: -int(str(s["bytes"])))
    return _demangled(found[:count])


def _demangled(symbols: list[dict[str, object]]) -> list[dict[str, object]]:
    """C++ names made readable when a c++filt is installed; left as they are otherwise."""
    tool = shutil.which("avr-c++filt") or shutil.which("c++filt")
    if tool is None or not symbols:
        return symbols
    names = "\n".join(str(s["symbol"]) for s in symbols) + "\n"
    try:
        out = subprocess.run([tool], input=names, capture_output=True, text=True, check=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return symbols
    readable = out.stdout.splitlines()
    if len(readable) != len(symbols):
        return symbols
    return [{**s, "symbol": r} for s, r in zip(symbols, readable, strict=True)]


def _symbol_value(data: bytes, sections: list[Section], wanted: str) -> int | None:
    symtab = next((s for s in sections if s.kind == _SHT_SYMTAB), None)
    if symtab is None or symtab.entsize == 0:
        return None
    strtab = sections[symtab.link]
    key = wanted.encode("ascii") + b"\0"
    for i in range(symtab.size // symtab.entsize):
        name_off, value, _size, _info, _other, _shndx = struct.unpack_from(
            "<IIIBBH", data, symtab.offset + i * symtab.entsize)
        start = strtab.offset + name_off
        if data[start:start + len(key)] == key:
            return int(value)
    return None


def report(elf: Path, sram_limit: int = SRAM_LIMIT_BYTES, flash_limit: int = FLASH_LIMIT_BYTES,
           top: int = 8) -> dict[str, object]:
    """Sizes of `elf` and whether they are within the limits."""
    data = elf.read_bytes()
    sections = _sections(data)
    by_name = {s.name: s.size for s in sections}
    flash = sum(by_name.get(n, 0) for n in _FLASH_SECTIONS)
    sram = sum(by_name.get(n, 0) for n in _RAM_SECTIONS)
    progmem_end = _symbol_value(data, sections, _PROGMEM_END_SYMBOL)
    progmem_ok = progmem_end is None or progmem_end <= PROGMEM_REACH_BYTES
    return {
        "elf": elf.name,
        "flash_bytes": flash,
        "flash_limit_bytes": flash_limit,
        "sram_static_bytes": sram,
        "sram_limit_bytes": sram_limit,
        "sections": {n: by_name.get(n, 0) for n in (".text", ".data", ".bss", ".noinit", ".eeprom")},
        "progmem_end_bytes": progmem_end,
        "progmem_reach_bytes": PROGMEM_REACH_BYTES,
        "largest_ram_symbols": _largest_ram_symbols(data, sections, top),
        "ok": flash <= flash_limit and sram <= sram_limit and progmem_ok,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("elf", type=Path)
    parser.add_argument("--sram-limit", type=int, default=SRAM_LIMIT_BYTES)
    parser.add_argument("--flash-limit", type=int, default=FLASH_LIMIT_BYTES)
    parser.add_argument("--top", type=int, default=8, help="largest RAM symbols to list")
    parser.add_argument("--human", action="store_true", help="also print a summary line on stderr")
    parser.add_argument("--out", type=Path, help="write the JSON to this file instead of stdout")
    args = parser.parse_args(argv)
    try:
        r = report(args.elf, args.sram_limit, args.flash_limit, args.top)
    except (OSError, ElfError, struct.error, IndexError, ValueError) as exc:
        print(f"size_report: {args.elf}: {exc}", file=sys.stderr)
        return 2
    if args.out is not None:
        args.out.write_text(json.dumps(r, indent=2) + "\n")
    else:
        print(json.dumps(r))
    flash, sram = int(str(r["flash_bytes"])), int(str(r["sram_static_bytes"]))
    line = (f"{r['elf']}: flash {flash} B ({100.0 * flash / args.flash_limit:.1f}% of {args.flash_limit}), "
            f"static SRAM {sram} B ({100.0 * sram / args.sram_limit:.1f}% of {args.sram_limit}, the static "
            f"budget of firmware/arduino/sram.ini)")
    if args.human or not r["ok"]:
        print(line + ("" if r["ok"] else "  OVER BUDGET"), file=sys.stderr)
    return 0 if r["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
