"""Intel HEX images for the ATmega2560: read, check, and tell a Mega 2560 image from another chip's.

Used by ``htetro flash`` to refuse a corrupt or wrong-chip image with one clear line before avrdude
runs, and by the simulator to load the stk500v2 bootloader.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from .errors import HtetroError

FLASH_BYTES = 256 * 1024
BOOT_SECTION_START = 0x3E000  # BOOTSZ=00 as the Mega 2560 ships: the stk500v2 bootloader's 8 KB
VECTORS_2560 = 57             # interrupt vectors of the ATmega2560 (4-byte JMP each)
# "htetro-chip:", the device name avr-gcc built for, NUL: firmware/arduino/chip_marker.cpp
CHIP_MARKER = b"htetro-chip:"
CHIP = "atmega2560"


class HexFileError(HtetroError):
    """The file is not a valid Intel HEX image, or not one for the ATmega2560's application section."""


@dataclass(frozen=True)
class HexImage:
    segments: list[tuple[int, bytes]]  # (byte address, data), sorted, merged where contiguous
    start: int                         # lowest address

    @property
    def end(self) -> int:
        return max(a + len(d) for a, d in self.segments)

    @property
    def size(self) -> int:
        return sum(len(d) for _, d in self.segments)

    def flat(self, fill: int = 0xFF) -> bytes:
        """The bytes from ``start`` to ``end``, gaps filled (erased flash reads 0xFF)."""
        out = bytearray([fill]) * (self.end - self.start)
        for a, d in self.segments:
            out[a - self.start:a - self.start + len(d)] = d
        return bytes(out)

    def word(self, addr: int) -> int | None:
        for a, d in self.segments:
            if a <= addr and addr + 2 <= a + len(d):
                return d[addr - a] | d[addr - a + 1] << 8
        return None


def read_hex(path: str | os.PathLike[str]) -> HexImage:
    """Parse an Intel HEX file (record types 00-05); every line's checksum is checked."""
    name = Path(path).name
    try:
        text = Path(path).read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise HexFileError(f"{name}: cannot read it as an Intel HEX text file ({exc})") from None
    chunks: dict[int, int] = {}
    base = 0
    ended = False
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        if ended:
            raise HexFileError(f"{name}:{lineno}: data after the end-of-file record")
        if not line.startswith(":") or len(line) < 11 or len(line) % 2 == 0:
            raise HexFileError(f"{name}:{lineno}: not an Intel HEX record")
        try:
            rec = bytes.fromhex(line[1:])
        except ValueError:
            raise HexFileError(f"{name}:{lineno}: not hexadecimal") from None
        count, addr, kind = rec[0], rec[1] << 8 | rec[2], rec[3]
        if len(rec) != count + 5:
            raise HexFileError(f"{name}:{lineno}: record length {count} does not match the line")
        if sum(rec) & 0xFF:
            raise HexFileError(f"{name}:{lineno}: checksum mismatch (the file is corrupt)")
        data = rec[4:4 + count]
        if kind == 0:
            for i, b in enumerate(data):
                chunks[base + addr + i] = b
        elif kind == 1:
            ended = True
        elif kind == 2:
            base = (data[0] << 8 | data[1]) << 4
        elif kind == 4:
            base = (data[0] << 8 | data[1]) << 16
        elif kind not in (3, 5):
            raise HexFileError(f"{name}:{lineno}: unknown record type {kind:02x}")
    if not ended:
        raise HexFileError(f"{name}: no end-of-file record (the file is truncated)")
    if not chunks:
        raise HexFileError(f"{name}: holds no data")
    segments: list[tuple[int, bytes]] = []
    run_start, run = -1, bytearray()
    for a in sorted(chunks):
        if run and a == run_start + len(run):
            run.append(chunks[a])
        else:
            if run:
                segments.append((run_start, bytes(run)))
            run_start, run = a, bytearray([chunks[a]])
    segments.append((run_start, bytes(run)))
    return HexImage(segments, segments[0][0])


def _is_jmp(word: int | None) -> bool:
    return word is not None and (word & 0xFE0E) == 0x940C   # JMP k (32-bit), as avr-gcc's vectors


def check_mega2560_application(image: HexImage, name: str) -> None:
    """Refuse what would not run as a Mega 2560 application behind the stk500v2 bootloader."""
    if image.start != 0:
        raise HexFileError(f"{name}: starts at 0x{image.start:05x}, an application starts at 0 "
                           "(the reset vector)")
    if image.end > BOOT_SECTION_START:
        raise HexFileError(f"{name}: {image.end} bytes reach into the bootloader's section at "
                           f"0x{BOOT_SECTION_START:05x} (the application has {BOOT_SECTION_START} bytes)")
    vectors = next((i for i in range(VECTORS_2560) if not _is_jmp(image.word(4 * i))), VECTORS_2560)
    if vectors < VECTORS_2560:
        hint = f"; it has {vectors} interrupt vectors" if vectors else ""
        raise HexFileError(f"{name}: not an ATmega2560 image: the 2560's {VECTORS_2560} interrupt vectors "
                           f"(JMP each) are not there{hint}, so it was built for another chip")
    chip = chip_of(image)
    if chip is None:
        raise HexFileError(f"{name}: no htetro chip marker ({CHIP_MARKER.decode()}...): not an htetro "
                           "firmware image, or one built before the marker; rebuild it (make avr)")
    if chip != CHIP:
        raise HexFileError(f"{name}: built for the {chip}, not the ATmega2560 of the Mega 2560 "
                           "(same vector count, half the flash)")


def chip_of(image: HexImage) -> str | None:
    """The device name the image's chip marker names (an htetro build embeds it), or None."""
    flat = image.flat()
    at = flat.find(CHIP_MARKER)
    if at < 0:
        return None
    end = flat.find(b"\0", at, at + 64)
    raw = flat[at + len(CHIP_MARKER):end if end >= 0 else at + 64]
    return raw.decode("ascii", "replace")
