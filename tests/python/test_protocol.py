"""The Python codec and framing against the shared vectors, known COBS/CRC values, and hypothesis."""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from htetro import _protocol as p
from htetro._link import (
    FRAME_OVERHEAD,
    FrameDecoder,
    FrameError,
    cobs_decode,
    cobs_encode,
    decode_frame,
    encode_frame,
    frame_crc,
)

ROOT = Path(__file__).resolve().parents[2]
VECTORS = json.loads((ROOT / "protocol" / "vectors" / "frames.json").read_text())


def test_regenerating_the_generated_files_changes_nothing() -> None:
    result = subprocess.run([sys.executable, str(ROOT / "protocol" / "generate.py"), "--check"],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr


def test_hash_ignores_docs_but_not_the_wire() -> None:
    sys.path.insert(0, str(ROOT / "protocol"))
    try:
        import generate
    finally:
        sys.path.pop(0)
    d = json.loads((ROOT / "protocol" / "htetro.json").read_text())
    h = generate.protocol_hash(d)
    assert h == p.PROTOCOL_HASH == VECTORS["protocol_hash"]
    d["messages"][1]["doc"] = "reworded"
    assert generate.protocol_hash(d) == h
    d["messages"][1]["fields"][0]["type"] = "i32"
    assert generate.protocol_hash(d) != h


@pytest.mark.parametrize("vec", VECTORS["vectors"], ids=lambda v: v["name"])
def test_vectors_decode_and_encode(vec: dict) -> None:
    cls = p.MESSAGES[vec["id"]]
    assert vec["message"] == cls.NAME
    payload = bytes.fromhex(vec["payload"])
    msg = p.decode_payload(vec["id"], payload)
    for name, want in vec["fields"].items():
        got = getattr(msg, name)
        assert (list(got) if isinstance(got, tuple) else got) == want, name
    built = cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in vec["fields"].items()})
    assert built.encode() == payload
    frame = bytes.fromhex(vec["frame"])
    assert encode_frame(vec["seq"], msg) == frame
    assert frame[-1] == 0 and 0 not in frame[:-1]
    assert decode_frame(frame[:-1]) == (vec["seq"], vec["id"], payload)


def test_payload_of_the_wrong_length_is_refused() -> None:
    good = p.SetShape(theta_rad=(1.0, 2.0, 3.0)).encode()
    with pytest.raises(p.ProtocolError):
        p.SetShape.decode(good[:-1])
    with pytest.raises(p.ProtocolError):
        p.SetShape.decode(good + b"\0")
    with pytest.raises(p.ProtocolError):
        p.decode_payload(0x7E, b"")


def test_known_cobs_and_crc_values() -> None:
    # Examples from the COBS paper (Cheshire & Baker) and the CRC catalogue's check value.
    assert cobs_encode(b"\x00") == b"\x01\x01"
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_encode(b"\x11\x00\x00\x00") == b"\x02\x11\x01\x01\x01"
    assert cobs_encode(bytes(range(1, 255))) == b"\xff" + bytes(range(1, 255)) + b"\x01"
    assert frame_crc(b"123456789") == 0xD64E  # CRC-16/GENIBUS


def test_frame_overhead_and_limits() -> None:
    assert FRAME_OVERHEAD == 7  # COBS code, length, seq, id, CRC x2, delimiter
    assert p.Telemetry.FORMAT.size <= p.MAX_PAYLOAD
    # The firmware's TX ring (256 bytes) must hold one telemetry frame plus the largest reply.
    largest_reply = max(c.FORMAT.size for c in p.MESSAGES.values() if c.KIND == "reply")
    assert p.encoded_frame_bytes(p.Telemetry.FORMAT.size) + p.encoded_frame_bytes(largest_reply) <= 256


def test_enum_names_and_fault_masks() -> None:
    mask = (1 << p.FaultBit.ROBOCLAW_83_MISSING) | (1 << 31)
    assert p.flag_names(p.FaultBit, mask) == ["ROBOCLAW_83_MISSING", "BIT31"]
    assert p.enum_name("RobotState", 5) == "ESTOP"
    assert p.enum_name("RobotState", 99) == "RobotState(99)"
    assert "DTR" in p.describe("ResetCause", p.ResetCause.EXTERNAL)



def test_every_core_status_is_a_nack_reason_of_the_same_number_and_name() -> None:
    import re

    status_h = (ROOT / "firmware" / "core" / "status.h").read_text()
    codes = re.findall(r"\bk([A-Z][A-Za-z]*) = (\d+)", status_h)
    assert len(codes) >= 9
    for camel, value in codes:
        if camel == "Ok":
            continue
        upper = re.sub(r"(?<!^)(?=[A-Z])", "_", camel).upper()
        assert p.NackReason[upper] == int(value), camel
        assert int(value) < 32  # 32.. belong to the protocol


def test_decoder_resynchronises_after_garbage_and_oversize() -> None:
    good = encode_frame(9, p.Stop())
    dec = FrameDecoder()
    frames = dec.feed(b"\x55" * 1000 + b"\x00" + b"\x01\x02\x03\x00" + good)
    assert frames == [(9, p.MsgId.STOP, b"")]
    assert dec.errors == 2


def test_bad_crc_and_truncated_frames_raise_frame_error() -> None:
    frame = bytearray(encode_frame(1, p.SetMotion(v_m_s=0.1)))
    frame[3] ^= 0x10
    with pytest.raises(FrameError):
        decode_frame(bytes(frame[:-1]))
    with pytest.raises(FrameError):
        decode_frame(b"\x02\x01")


def _message_strategy() -> st.SearchStrategy[p.Message]:
    f32 = st.floats(width=32, allow_nan=False)
    return st.one_of(
        st.builds(p.SetShape, theta_rad=st.tuples(f32, f32, f32)),
        st.builds(p.SetMotion, v_m_s=f32, phi_rad=f32, omega_rad_s=f32),
        st.builds(p.ParamSet, index=st.integers(0, 255), value=f32),
        st.builds(p.Ack, re_seq=st.integers(0, 255), msg_id=st.integers(0, 255)),
        st.builds(p.Event, time_us=st.integers(0, 2**32 - 1), code=st.integers(0, 255),
                  level=st.integers(0, 255), arg0=st.integers(-(2**31), 2**31 - 1),
                  arg1=st.integers(-(2**31), 2**31 - 1)),
        st.builds(p.Telemetry, wheel_cmd_qpps=st.tuples(*[st.integers(-32768, 32767)] * 16)),
    )


@settings(max_examples=300, deadline=None)
@given(msg=_message_strategy(), seq=st.integers(0, 255))
def test_round_trip_any_message(msg: p.Message, seq: int) -> None:
    s, i, payload = decode_frame(encode_frame(seq, msg)[:-1])
    assert (s, i) == (seq, msg.ID)
    assert p.decode_payload(i, payload) == msg


@settings(max_examples=500, deadline=None)
@given(data=st.binary(max_size=600))
def test_decoder_never_raises_on_any_bytes(data: bytes) -> None:
    dec = FrameDecoder()
    for seq, msg_id, payload in dec.feed(data):
        assert 0 <= seq <= 255 and 0 <= msg_id <= 255 and len(payload) <= p.MAX_PAYLOAD
    # ... and a good frame after the noise is always found (after a delimiter)
    assert dec.feed(b"\x00" + encode_frame(3, p.Stop()))[-1] == (3, p.MsgId.STOP, b"")


@settings(max_examples=300, deadline=None)
@given(msgs=st.lists(_message_strategy(), min_size=1, max_size=6), cut=st.integers(0, 10_000),
       flip=st.integers(0, 7))
def test_damaged_stream_yields_only_frames_that_were_sent(msgs: list[p.Message], cut: int, flip: int) -> None:
    frames = [encode_frame(k, m) for k, m in enumerate(msgs)]
    stream = bytearray(b"".join(frames))
    at = cut % len(stream)
    stream[at] ^= 1 << flip
    sent = {(k, m.ID, m.encode()) for k, m in enumerate(msgs)}
    got = FrameDecoder().feed(bytes(stream))
    assert all(g in sent for g in got)
    assert len(got) >= len(msgs) - 2  # one flipped bit costs at most the frame(s) around it


def test_cobs_decode_rejects_a_code_past_the_end() -> None:
    with pytest.raises(FrameError):
        cobs_decode(b"\x05\x01")
    assert cobs_decode(cobs_encode(b"\x00\x00")) == b"\x00\x00"


def test_floats_travel_as_float32() -> None:
    m = p.SetMotion(v_m_s=0.1)
    back = p.SetMotion.decode(m.encode())
    assert isinstance(back, p.SetMotion)
    assert back.v_m_s == struct.unpack("<f", struct.pack("<f", 0.1))[0]
    assert math.isclose(back.v_m_s, 0.1, rel_tol=1e-7)
