"""The firmware's core stays portable: what a board needs lives in firmware/arduino/."""

from __future__ import annotations

import re
from pathlib import Path

CORE = Path(__file__).resolve().parents[2] / "firmware" / "core"
# The one header that maps flash tables onto avr-libc's PROGMEM (and onto nothing elsewhere).
FLASH_MAP = "progmem.h"

BOARD_INCLUDE = re.compile(r'#\s*include\s*[<"](Arduino\.h|avr/[^>"]+|util/[^>"]+)[>"]')
INLINE_ASM = re.compile(r"\b(asm|__asm__)\b\s*(volatile\s*)?\(")
AVR_TEST = re.compile(r"\b__AVR(_[A-Za-z0-9_]+)?__\b")


def _code(path: Path) -> str:
    """The file without its comments, so prose may name what the code may not use."""
    text = path.read_text(encoding="utf-8")
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def _core_files() -> list[Path]:
    files = sorted([*CORE.glob("*.h"), *CORE.glob("*.cpp")])
    assert len(files) > 20, "the core's sources were not found"
    return files


def test_core_includes_no_board_header() -> None:
    offenders = [p.name for p in _core_files() if p.name != FLASH_MAP and BOARD_INCLUDE.search(_code(p))]
    assert offenders == [], f"board headers in the portable core: {offenders}"


def test_core_has_no_inline_assembly_or_avr_branches() -> None:
    asm = [p.name for p in _core_files() if INLINE_ASM.search(_code(p))]
    avr = [p.name for p in _core_files() if p.name != FLASH_MAP and AVR_TEST.search(_code(p))]
    assert asm == [], f"inline assembly in the portable core (it belongs in firmware/arduino/): {asm}"
    assert avr == [], f"AVR-only branches in the portable core: {avr}"


def test_layout_check_sees_what_it_forbids(tmp_path: Path) -> None:
    sample = tmp_path / "x.cpp"
    sample.write_text(
        '// asm("nop") in prose is fine\n#include <avr/io.h>\nvoid f() { asm volatile("nop"); }\n'
    )
    code = _code(sample)
    assert BOARD_INCLUDE.search(code) and INLINE_ASM.search(code)
    sample.write_text('// #include <Arduino.h> and asm("nop") in a comment only\nint g();\n')
    code = _code(sample)
    assert not BOARD_INCLUDE.search(code) and not INLINE_ASM.search(code)
