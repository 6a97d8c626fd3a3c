"""The Roboclaw and hinge-encoder emulators against the packet facts and vectors of docs/hardware.md."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from htetro.sim.config import load_plant_config
from htetro.sim.encoders import EncoderBusEmulator, crc16_modbus, with_crc
from htetro.sim.roboclaw import RoboclawBusEmulator, crc16_xmodem

SPEED_VECTOR = bytes.fromhex("80250000 03E8FFFF FC188290".replace(" ", ""))
TIMEOUT_VECTOR = bytes.fromhex("800E0AB91F")


def timed(data: bytes, t0: float = 0.0, byte_s: float = 10 / 115200) -> list[tuple[float, int]]:
    return [(t0 + (i + 1) * byte_s, b) for i, b in enumerate(data)]


@pytest.fixture
def bus():
    cfg = load_plant_config(wheel_speed_noise_std=0.0)
    replies: list[tuple[bytes, float]] = []
    emu = RoboclawBusEmulator(cfg, np.random.default_rng(0), lambda d, t: replies.append((d, t)))
    return emu, replies, cfg


def test_crc_check_values():
    assert crc16_xmodem(b"123456789") == 0x31C3
    assert crc16_modbus(b"123456789") == 0x4B37
    assert with_crc(bytes.fromhex("010300000001")) == bytes.fromhex("01030000000184 0A".replace(" ", ""))


def test_speed_vector_is_acked_and_sets_both_speeds(bus):
    emu, replies, cfg = bus
    emu.feed(timed(SPEED_VECTOR))
    assert replies == [(b"\xff", pytest.approx(12 * 10 / 115200 + cfg.roboclaw_reply_latency_s))]
    assert emu.commanded_qpps()[0].tolist() == [1000.0, -1000.0]


def test_bad_crc_unknown_command_and_other_bus_bytes_get_silence(bus):
    emu, replies, _ = bus
    bad = bytearray(SPEED_VECTOR)
    bad[-1] ^= 1
    emu.feed(timed(bytes(bad)))
    emu.feed(timed(bytes((0x80, 0x63)), 0.1))      # no such command
    emu.feed(timed(bytes((0x42, 0x10)), 0.2))      # not an address on this bus
    assert replies == []
    assert emu.commanded_qpps()[0].tolist() == [0.0, 0.0]
    # the bus is still in sync: the next good packet works
    emu.feed(timed(SPEED_VECTOR, 0.3))
    assert [d for d, _ in replies] == [b"\xff"]


def test_gap_over_10ms_discards_a_partial_packet(bus):
    emu, replies, _ = bus
    emu.feed(timed(SPEED_VECTOR[:5]))
    emu.feed(timed(SPEED_VECTOR[5:], 0.02))
    assert replies == []
    emu.feed(timed(SPEED_VECTOR, 0.05))
    assert [d for d, _ in replies] == [b"\xff"]


def test_only_the_addressed_controller_answers_a_read(bus):
    emu, replies, _ = bus
    pkt = bytes((0x83, 37)) + struct.pack(">ii", 500, -300)
    emu.feed(timed(pkt + crc16_xmodem(pkt).to_bytes(2, "big")))
    for _ in range(100):
        emu.step(0.0, 0.01)
    replies.clear()
    emu.feed(timed(bytes((0x83, 79)), 1.0))
    (data, _t), = replies
    assert len(data) == 10
    assert crc16_xmodem(bytes((0x83, 79)) + data[:-2]) == int.from_bytes(data[-2:], "big")
    m1, m2 = struct.unpack(">ii", data[:8])
    assert m1 == pytest.approx(500, abs=2) and m2 == pytest.approx(-300, abs=2)
    assert emu.speed_qpps[0].tolist() == [0.0, 0.0]


def test_version_and_timeout_vector(bus):
    emu, replies, cfg = bus
    emu.feed(timed(bytes((0x81, 21))))
    data = replies[-1][0]
    assert data[:-2].endswith(b"\n\x00") and data.startswith(cfg.roboclaw_version.encode())
    assert crc16_xmodem(bytes((0x81, 21)) + data[:-2]) == int.from_bytes(data[-2:], "big")
    emu.feed(timed(TIMEOUT_VECTOR, 0.01))
    assert replies[-1][0] == b"\xff"
    assert emu.controllers[0].timeout_s == pytest.approx(1.0)


def test_velocity_response_first_order_accel_limited_and_saturated(bus):
    emu, _, cfg = bus
    top = cfg.motor_top_speed_qpps
    pkt = bytes((0x80, 37)) + struct.pack(">ii", 100000, 1000)
    emu.feed(timed(pkt + crc16_xmodem(pkt).to_bytes(2, "big")))
    accel = cfg.motor_accel_limit_rad_s2 * cfg.wheel_counts_per_rev / (2 * math.pi)
    emu.step(0.01, 0.01)
    assert emu.speed_qpps[0, 0] == pytest.approx(accel * 0.01)      # acceleration-limited start
    tau = cfg.motor_time_constant_s
    assert emu.speed_qpps[0, 1] == pytest.approx(1000 * (1 - math.exp(-0.01 / tau)))  # first order
    for k in range(200):
        emu.step(0.02 + 0.01 * k, 0.01)
    assert emu.speed_qpps[0, 0] == pytest.approx(top)               # saturated at the top speed
    # encoder counts integrate the speed: about 1000 qpps for ~2 s
    assert 1800 < emu.counts[0, 1] < 2010


def test_serial_timeout_failsafe_stops_the_motors(bus):
    emu, _, _ = bus
    emu.feed(timed(TIMEOUT_VECTOR))                                  # 1.0 s timeout on 0x80
    pkt = bytes((0x80, 37)) + struct.pack(">ii", 2000, 2000)
    emu.feed(timed(pkt + crc16_xmodem(pkt).to_bytes(2, "big"), 0.01))
    t = 0.02
    while t < 0.9:
        emu.step(t, 0.01)
        t += 0.01
    assert emu.speed_qpps[0, 0] > 1900
    while t < 2.0:
        emu.step(t, 0.01)
        t += 0.01
    assert emu.controllers[0].failsafe_tripped
    assert abs(emu.speed_qpps[0, 0]) < 1.0


def test_encoder_reads_quantised_angle_and_checks_frames():
    cfg = load_plant_config(encoder_zero_counts=[10, 0, 0], encoder_direction=[1, -1, 1])
    angles = [math.radians(35.4), math.radians(20.6), math.radians(179.9)]
    replies: list[tuple[bytes, float]] = []
    enc = EncoderBusEmulator(cfg, lambda j: angles[j], lambda d, t: replies.append((d, t)))
    byte_s = 10 / 38400

    def ask(addr: int, t0: float, reg: int = 0, func: int = 3) -> None:
        enc.feed(timed(with_crc(bytes((addr, func)) + reg.to_bytes(2, "big") + b"\x00\x01"), t0, byte_s))

    ask(1, 0.0)
    ask(2, 0.1)
    ask(3, 0.2)
    values = [int.from_bytes(d[3:5], "big") for d, _ in replies]
    assert values == [45, (0 - 21) % 360, 180]
    for d, _ in replies:
        assert d[:3] in (b"\x01\x03\x02", b"\x02\x03\x02", b"\x03\x03\x02")
        assert crc16_modbus(d[:-2]) == int.from_bytes(d[-2:], "little")
    # above 19200 baud a slave keeps the standard's fixed 1.75 ms of silence before it answers
    assert cfg.encoder_reply_latency_s < 0.00175
    assert replies[0][1] == pytest.approx(8 * byte_s + 0.00175)
    replies.clear()
    ask(4, 0.3)                         # no such slave
    frame = bytearray(with_crc(bytes.fromhex("010300000001")))
    frame[3] ^= 0xFF                    # corrupted: bad CRC
    enc.feed(timed(bytes(frame), 0.4, byte_s))
    assert replies == []
    ask(1, 0.5, reg=7)
    ask(1, 0.6, func=4)
    assert [d[1:3] for d, _ in replies] == [b"\x83\x02", b"\x84\x01"]
    # the quantity: 1..125 is a valid request (beyond the one-register map: 02), 0 or over 125 is 03
    replies.clear()
    for t0, count in ((0.62, 2), (0.64, 0), (0.66, 126), (0.68, 125)):
        enc.feed(timed(with_crc(bytes((1, 3, 0, 0)) + count.to_bytes(2, "big")), t0, byte_s))
    assert [d[1:3] for d, _ in replies] == [b"\x83\x02", b"\x83\x03", b"\x83\x03", b"\x83\x02"]
    # a 3.5-character silence inside a frame starts a new frame
    replies.clear()
    req = with_crc(bytes.fromhex("010300000001"))
    enc.feed(timed(req[:3], 0.7, byte_s))
    enc.feed(timed(req, 0.7 + 3 * byte_s + 4 * byte_s, byte_s))
    assert len(replies) == 1 and replies[0][0][:3] == b"\x01\x03\x02"
