#!/usr/bin/env python3
"""Mutation census of the host framing: every shared frame vector damaged by every single-byte
insertion, deletion and substitution, decoded by the host's own decoder; prints JSON.

    python3 bench/framing_census.py            # all 256 byte values at every place (~1 min, >250,000 frames)
    python3 bench/framing_census.py --quick    # the byte values the test suite uses (a few seconds)

Figures: ``mutations``; ``accepted`` (damaged frames that decoded as another frame: must be 0);
``refused_cobs``, ``refused_length``, ``refused_crc`` (where each damaged frame was refused), and
``reached_crc`` against what an ideal 16-bit check would let through (``reached_crc / 65536``).
tests/python/test_protocol_framing.py runs the ``--quick`` census (special bytes and the frame's
own neighbouring bytes at every place) and asserts no damaged frame is accepted.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "host"))

from htetro import _protocol as p  # noqa: E402
from htetro._link import FrameError, cobs_decode, decode_frame, encode_frame, frame_crc  # noqa: E402

VECTORS = json.loads((ROOT / "protocol" / "vectors" / "frames.json").read_text())["vectors"]
# The byte values where framing breaks if anywhere: the delimiter, the smallest COBS codes, the
# largest, the high bit's edges.
SPECIAL_BYTES = (0x00, 0x01, 0x02, 0x03, 0x7F, 0x80, 0xFE, 0xFF)
Values = Callable[[bytes, int], Iterable[int]]


def all_bytes(_wire: bytes, _at: int) -> Iterable[int]:
    return range(256)


def quick_bytes(wire: bytes, at: int) -> Iterable[int]:
    """The special bytes and the frame's own bytes around the place (a copy of a neighbour is what a
    line that doubles or shifts a byte makes), each once."""
    near = [wire[i] for i in (at - 1, at, at + 1) if 0 <= i < len(wire)]
    return dict.fromkeys((*SPECIAL_BYTES, *near, *((b ^ 1) for b in near)))


def mutations(wire: bytes, values: Values = all_bytes) -> Iterator[tuple[str, bytes]]:
    """Single-byte insertions, deletions and substitutions of a frame (delimiter included)."""
    for i in range(len(wire) + 1):
        for b in values(wire, i):
            yield "insert", wire[:i] + bytes([b]) + wire[i:]
    for i in range(len(wire)):
        yield "delete", wire[:i] + wire[i + 1 :]
        for b in values(wire, i):
            if b != wire[i]:
                yield "substitute", wire[:i] + bytes([b]) + wire[i + 1 :]


def stage_of(encoded: bytes) -> str:
    """How far one damaged frame (without its delimiter) got through the checks."""
    try:
        raw = cobs_decode(encoded)
    except FrameError:
        return "cobs"
    if len(raw) < p.FRAME_HEADER_BYTES + p.FRAME_CRC_BYTES or raw[0] != len(raw) - 5:
        return "length"
    return "crc" if frame_crc(raw[:-2]) != int.from_bytes(raw[-2:], "big") else "accepted"


def census(values: Values = all_bytes) -> dict[str, int]:
    """Counts over all vectors: mutations, damaged frames accepted as something else, and at which
    check each damaged frame was refused."""
    counts = {"mutations": 0, "accepted": 0, "refused_cobs": 0, "refused_length": 0, "refused_crc": 0}
    for vec in VECTORS:
        original = (vec["seq"], vec["id"], bytes.fromhex(vec["payload"]))
        wire = encode_frame(vec["seq"], p.decode_payload(vec["id"], original[2]))
        for _kind, damaged in mutations(wire, values):
            counts["mutations"] += 1
            # A trailing 0x00 ends the stream, so a deleted delimiter is judged like a cut line.
            for piece in (damaged + b"\x00").split(b"\x00"):
                if not piece:
                    continue
                try:
                    frame = decode_frame(piece)
                except FrameError:
                    counts["refused_" + stage_of(piece)] += 1
                    continue
                # A 0x00 inserted before or after the frame leaves it intact: that copy is the original.
                counts["accepted"] += frame != original
    counts["reached_crc"] = counts["refused_crc"] + counts["accepted"]
    return counts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="only the byte values the test suite uses")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    counts = census(quick_bytes if args.quick else all_bytes)
    print(json.dumps({"byte_values": "quick" if args.quick else "all", "vectors": len(VECTORS), **counts,
                      "ideal_16_bit_check_lets_through": round(counts["reached_crc"] / 65536, 2),
                      "wall_s": round(time.perf_counter() - t0, 1)}, indent=1))
    return 0 if counts["accepted"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
