"""The frame format against an independent implementation, and what a damaged frame does.

Expected bytes come from code that is not the codec's: a hand-written COBS and bitwise CRC here, and
the PyPI ``cobs`` and ``crccheck`` packages. The mutation test damages every shared vector by
single-byte insertions, deletions and substitutions at every place and checks that no damaged copy
decodes as a frame (the full census of all 256 byte values: bench/framing_census.py).
"""

from __future__ import annotations

import binascii
import json
import threading
from pathlib import Path

import pytest
from cobs import cobs as pypi_cobs
from crccheck.crc import Crc16Genibus

from _support import load_script
from htetro import _protocol as p
from htetro._link import FrameDecoder, FrameError, Link, cobs_decode, decode_frame, encode_frame, frame_crc

ROOT = Path(__file__).resolve().parents[2]
VECTORS = json.loads((ROOT / "protocol" / "vectors" / "frames.json").read_text())["vectors"]


def reference_crc(data: bytes) -> int:
    """CRC-16/GENIBUS bit by bit: poly 0x1021, MSB first, init 0xFFFF, final XOR 0xFFFF."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc ^ 0xFFFF


def reference_cobs(data: bytes) -> bytes:
    """COBS as Cheshire and Baker describe it: each zero becomes the distance to the next one."""
    out = bytearray()
    for chunk in data.split(b"\x00"):
        while len(chunk) >= 254:
            out += b"\xff" + chunk[:254]
            chunk = chunk[254:]
        out += bytes([len(chunk) + 1]) + chunk
    return bytes(out)


def reference_frame(seq: int, msg_id: int, payload: bytes) -> bytes:
    raw = bytes([len(payload), seq, msg_id]) + payload
    crc = reference_crc(raw)
    return reference_cobs(raw + crc.to_bytes(2, "big")) + b"\x00"


def test_the_reference_crc_and_cobs_agree_with_the_catalogue_and_the_pypi_packages() -> None:
    assert reference_crc(b"123456789") == 0xD64E == Crc16Genibus.calc(b"123456789")  # catalogue check
    assert frame_crc(b"123456789") == 0xD64E
    for sample in (b"", b"\x00", b"\x11\x00\x00\x22", bytes(range(256)), b"\x01" * 300):
        assert reference_cobs(sample) == pypi_cobs.encode(sample)


@pytest.mark.parametrize("vec", VECTORS, ids=lambda v: v["name"])
def test_vector_frames_equal_an_independent_encoding(vec: dict) -> None:
    payload = bytes.fromhex(vec["payload"])
    raw = bytes([len(payload), vec["seq"], vec["id"]]) + payload
    by_packages = pypi_cobs.encode(raw + Crc16Genibus.calc(raw).to_bytes(2, "big")) + b"\x00"
    want = reference_frame(vec["seq"], vec["id"], payload)
    assert by_packages == want
    assert bytes.fromhex(vec["frame"]) == want
    assert encode_frame(vec["seq"], p.decode_payload(vec["id"], payload)) == want


def test_no_single_byte_insertion_deletion_or_substitution_of_a_vector_decodes_as_a_frame() -> None:
    # Every vector, every place, the byte values where framing breaks if anywhere (0x00, the small
    # COBS codes, 0xFF, the frame's own neighbouring bytes): the host's decoder accepts no damaged
    # frame. All 256 values at every place (>250,000 frames, a minute): bench/framing_census.py.
    census = load_script("bench/framing_census.py")
    counts = census.census(census.quick_bytes)
    print(f"\nmutation census (quick): {json.dumps(counts)}")
    assert counts["mutations"] > 10_000
    assert counts["refused_cobs"] and counts["refused_length"] and counts["refused_crc"]  # each check works
    assert counts["accepted"] == 0, counts


def test_the_census_counts_a_damaged_frame_the_decoder_would_accept() -> None:
    # The census cannot pass by never looking: with a decoder that ignores the CRC, substituted
    # payload bytes decode as other frames and are counted.
    census = load_script("bench/framing_census.py")

    def no_crc_check(piece: bytes) -> tuple[int, int, bytes]:
        raw = cobs_decode(piece)
        if len(raw) < 5:
            raise FrameError("short")
        return raw[1], raw[2], raw[3:-2]

    census.decode_frame = no_crc_check
    assert census.census(census.quick_bytes)["accepted"] > 0


def test_version_1_framing_accepted_a_frame_one_byte_longer() -> None:
    # Why the framing changed: without a final XOR, CRC(frame + crc) is 0, so a 0x01 inserted before
    # the delimiter decodes as the same frame plus a 0x00 and passes. The new check refuses it.
    raw = bytes([7, p.MsgId.STOP])
    crc = binascii.crc_hqx(raw, 0xFFFF)
    longer = raw + crc.to_bytes(2, "big") + b"\x00"
    assert binascii.crc_hqx(longer[:-2], 0xFFFF) == int.from_bytes(longer[-2:], "big")  # v1: passes
    wire = bytearray(encode_frame(7, p.Stop()))
    wire.insert(len(wire) - 1, 0x01)
    with pytest.raises(FrameError):
        decode_frame(bytes(wire[:-1]))


class DamagingPort:
    """A firmware stand-in behind a line that adds a 0x01 before the delimiter of the first copy of
    every command; it runs each command it decodes once per new sequence number and acks it."""

    def __init__(self) -> None:
        self.timeout = 0.02
        self._rx = bytearray()
        self._cond = threading.Condition()
        self._decoder = FrameDecoder()
        self.copies: dict[int, int] = {}
        self.executed: list[int] = []
        self._last_seq: int | None = None
        self._tx_seq = 0

    def write(self, data: bytes) -> int:
        first = decode_frame(data.strip(b"\x00"))[0]  # the link may send a 0x00 first
        self.copies[first] = self.copies.get(first, 0) + 1
        if self.copies[first] == 1:
            data = data[:-1] + b"\x01\x00"  # damaged on the way
        for seq_no, msg_id, _payload in self._decoder.feed(data):
            if seq_no != self._last_seq:
                self.executed.append(seq_no)
                self._last_seq = seq_no
            ack = encode_frame(self._tx_seq, p.Ack(re_seq=seq_no, msg_id=msg_id))
            self._tx_seq = (self._tx_seq + 1) & 0xFF
            with self._cond:
                self._rx += ack
                self._cond.notify_all()
        return len(data)

    def read(self, size: int = 1) -> bytes:
        with self._cond:
            if not self._rx:
                self._cond.wait(self.timeout)
            out = bytes(self._rx[:size])
            del self._rx[:size]
            return out

    def close(self) -> None:
        pass


def test_a_damaged_copy_is_dropped_and_the_retransmission_runs_the_command_once() -> None:
    port = DamagingPort()
    link = Link(port, rto_min_s=0.01)
    try:
        reply = link.request(p.SetShape(theta_rad=(0.1, 0.2, 0.3)), timeout_s=2.0)
        assert isinstance(reply, p.Ack)
        seq = reply.re_seq
        assert port.copies[seq] == 2  # the damaged copy went unanswered, the retransmission did not
        assert port.executed == [seq]
        assert port._decoder.errors == 1
    finally:
        link.close()


def test_the_native_vector_tests_report_every_assertion_without_hanging() -> None:
    # Issue 13 item 5: an INFO() whose expression asserted (the old JSON reader's operator[]) re-entered
    # doctest's reporter under its lock: with --success (or any failure in that loop) the run hung for
    # good, deaf to SIGTERM. The reader is nlohmann::json now and every INFO names a value made before.
    import subprocess

    from _support import skip_unless_strict

    binary = ROOT / "build" / "native" / "htetro_tests"
    if not binary.exists():
        skip_unless_strict(f"{binary} not built (`make native`)")
    try:
        result = subprocess.run([str(binary), "-tc=protocol vectors*", "--success"], capture_output=True,
                                text=True, timeout=120, check=False)
    except subprocess.TimeoutExpired:  # subprocess.run has killed it (SIGKILL)
        pytest.fail("the native protocol vector tests hung with --success")
    assert result.returncode == 0, result.stdout[-2000:]
    assert "Status: SUCCESS!" in result.stdout
