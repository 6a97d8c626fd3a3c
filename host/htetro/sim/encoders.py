"""Three absolute hinge encoders answering Modbus RTU on one bus (hardware.md "Hinge encoders").

Function 0x03 (read holding registers) of the position register, one register: request
``addr 03 reg_hi reg_lo 00 01 crc_lo crc_hi``, reply ``addr 03 02 val_hi val_lo crc_lo crc_hi``,
CRC-16/MODBUS sent low byte first. A frame ends with 3.5 characters of silence; a gap that long inside
a frame starts a new one. A bad CRC or another slave's address: no answer. A wrong function, register
or count: a Modbus exception (function | 0x80, code 1, 2 or 3). The value is the hinge's true angle at
the moment the request ends, quantised to ``hinge_encoder_resolution_deg``, in counts of
``encoder_counts_per_rev`` with the model's zero offset and direction.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from .config import PlantConfig


def crc16_modbus(data: bytes | bytearray) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def with_crc(frame: bytes) -> bytes:
    return frame + crc16_modbus(frame).to_bytes(2, "little")


class EncoderBusEmulator:
    """``feed`` takes the firmware's bytes with their wire times; ``reply(data, start_s)`` answers."""

    REQUEST_BYTES = 8

    def __init__(self, cfg: PlantConfig, angle_rad: Callable[[int], float],
                 reply: Callable[[bytes, float], None]) -> None:
        self.cfg = cfg
        self.angle_rad = angle_rad  # true angle of hinge 0..2 now
        self.reply = reply
        self._char_s = 10.0 / cfg.encoder_baud
        self._frame_gap_s = 3.5 * self._char_s
        self._buf = bytearray()
        self._last_byte_s = -1.0
        self.baud_mismatch = False
        self.requests_ok = 0
        self.bad_frames = 0
        self.silent: set[int] = set()  # fault injection: addresses whose encoder is unplugged

    def counts(self, hinge: int) -> int:
        cfg = self.cfg
        deg = math.degrees(self.angle_rad(hinge))
        res = cfg.hinge_encoder_resolution_deg
        if res > 0.0:
            deg = math.floor(deg / res + 0.5) * res
        raw = round(deg * cfg.encoder_counts_per_rev / 360.0)
        signed = cfg.encoder_zero_counts[hinge] + cfg.encoder_direction[hinge] * raw
        return signed % cfg.encoder_counts_per_rev

    def feed(self, data: list[tuple[float, int]]) -> None:
        for t, byte in data:
            if self.baud_mismatch:
                continue
            # The byte's start bit came one character before its stop bit finished at t.
            if self._buf and (t - self._char_s) - self._last_byte_s >= self._frame_gap_s:
                self.bad_frames += 1
                self._buf.clear()
            self._last_byte_s = t
            self._buf.append(byte)
            if len(self._buf) == self.REQUEST_BYTES:
                frame = bytes(self._buf)
                self._buf.clear()
                self._answer(frame, t)

    def _answer(self, frame: bytes, t: float) -> None:
        if crc16_modbus(frame[:-2]) != int.from_bytes(frame[-2:], "little"):
            self.bad_frames += 1
            return
        addr, func = frame[0], frame[1]
        if addr not in self.cfg.encoder_addresses or addr in self.silent:
            return  # another slave's request (or broadcast 0), or an unplugged one: no answer
        hinge = self.cfg.encoder_addresses.index(addr)
        reg = int.from_bytes(frame[2:4], "big")
        count = int.from_bytes(frame[4:6], "big")
        at = t + self.cfg.encoder_reply_latency_s
        if func != 0x03:
            self.reply(with_crc(bytes((addr, func | 0x80, 0x01))), at)
        elif reg != self.cfg.encoder_register:
            self.reply(with_crc(bytes((addr, 0x83, 0x02))), at)
        elif count != 1:
            self.reply(with_crc(bytes((addr, 0x83, 0x03))), at)
        else:
            self.requests_ok += 1
            value = self.counts(hinge)
            self.reply(with_crc(bytes((addr, 0x03, 0x02)) + value.to_bytes(2, "big")), at)
