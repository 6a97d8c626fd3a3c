"""Three absolute hinge encoders answering Modbus RTU on one bus (docs/hardware.md "Hinge encoders").

Function 0x03 (read holding registers) of the position register, one register: request
``addr 03 reg_hi reg_lo 00 01 crc_lo crc_hi``, reply ``addr 03 02 val_hi val_lo crc_lo crc_hi``,
CRC-16/MODBUS sent low byte first. A frame ends with 3.5 characters of silence; a gap that long inside
a frame starts a new one. A bad CRC or another slave's address: no answer. A wrong function, count or
register: a Modbus exception (function | 0x80), checked in the standard's order: code 1 for a function
other than 0x03, 3 for a quantity outside 1..125, 2 for a register range outside the map (one register).
A reply starts no sooner than the frame's end plus its silence (3.5 characters; a fixed 1.75 ms above
19200 baud, as the standard sets it) and ``encoder_reply_latency_s``. The value is the hinge's true angle at
the moment the request ends, quantised to ``hinge_encoder_resolution_deg``, in counts of
``encoder_counts_per_rev`` with the model's zero offset and direction.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from .config import PlantConfig


def _modbus_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_MODBUS = _modbus_table()


def crc16_modbus(data: bytes | bytearray) -> int:
    """CRC-16/MODBUS (reflected poly 0xA001, init 0xFFFF), table-driven: it runs for every frame."""
    table = _MODBUS
    crc = 0xFFFF
    for byte in data:
        crc = (crc >> 8) ^ table[(crc ^ byte) & 0xFF]
    return crc


_GAP_MARGIN_S = 1e-8  # far above the ns rounding of wire times, far below any frame gap
FIXED_SILENCE_S = 0.00175      # Modbus over serial line: the inter-frame silence above 19200 baud
FIXED_SILENCE_ABOVE_BAUD = 19200
MAX_READ_QUANTITY = 125        # function 0x03: 1..125 registers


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
        # the slave's own wait before it answers: the frame's end is only known after the silence
        silence_s = FIXED_SILENCE_S if cfg.encoder_baud > FIXED_SILENCE_ABOVE_BAUD else self._frame_gap_s
        latency_s = cfg.encoder_reply_latency_s
        self._reply_after_s = silence_s if silence_s > latency_s else latency_s
        self._buf = bytearray()
        self._last_byte_s = -1.0
        self.baud_mismatch = False
        self.requests_ok = 0
        self.bad_frames = 0
        self.silent: set[int] = set()  # fault injection: addresses whose encoder is unplugged
        # Fault injection: hinge 0..2 -> the angle (deg) its encoder keeps reporting (a slipped or
        # seized shaft coupling: the encoder answers, the hinge turns, the reading stays).
        self.stuck: dict[int, float] = {}
        # Fault injection: hinge 0..2 -> degrees added to its reading from now on (a coupling that
        # slipped: the reading jumps once and stays off by that much).
        self.offset_deg: dict[int, float] = {}

    def counts(self, hinge: int) -> int:
        cfg = self.cfg
        deg = self.stuck[hinge] if hinge in self.stuck else math.degrees(self.angle_rad(hinge))
        deg += self.offset_deg.get(hinge, 0.0)
        res = cfg.hinge_encoder_resolution_deg
        if res > 0.0:
            deg = math.floor(deg / res + 0.5) * res
        raw = round(deg * cfg.encoder_counts_per_rev / 360.0)
        signed = cfg.encoder_zero_counts[hinge] + cfg.encoder_direction[hinge] * raw
        return signed % cfg.encoder_counts_per_rev

    def feed(self, data: list[tuple[float, int]]) -> None:
        """The firmware's bytes as (time the byte finished on the wire, byte) pairs."""
        if data:
            self.feed_bytes(bytes(b for _, b in data), [t for t, _ in data])

    def feed_bytes(self, data: bytes, times: Sequence[float]) -> None:
        """The firmware's bytes and the time each finished on the wire."""
        if self.baud_mismatch:
            return
        buf = self._buf
        char_s, frame_gap_s = self._char_s, self._frame_gap_s
        n = len(data)
        if not buf and n == self.REQUEST_BYTES and n > 1:
            # The usual case, one whole request back to back. Bytes on a line are at least a character
            # apart (to the ns), so a span this short leaves no room for a frame gap between two.
            t = times[-1]
            if t - times[0] < (n - 1) * char_s + frame_gap_s - _GAP_MARGIN_S:
                self._last_byte_s = t
                self._answer(data, t)
                return
        for t, byte in zip(times, data, strict=True):
            # The byte's start bit came one character before its stop bit finished at t.
            if buf and (t - char_s) - self._last_byte_s >= frame_gap_s:
                self.bad_frames += 1
                buf.clear()
            self._last_byte_s = t
            buf.append(byte)
            if len(buf) == self.REQUEST_BYTES:
                frame = bytes(buf)
                buf.clear()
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
        at = t + self._reply_after_s
        if func != 0x03:
            self.reply(with_crc(bytes((addr, (func | 0x80) & 0xFF, 0x01))), at)
        elif not 1 <= count <= MAX_READ_QUANTITY:
            self.reply(with_crc(bytes((addr, 0x83, 0x03))), at)
        elif reg != self.cfg.encoder_register or count != 1:
            self.reply(with_crc(bytes((addr, 0x83, 0x02))), at)
        else:
            self.requests_ok += 1
            value = self.counts(hinge)
            self.reply(with_crc(bytes((addr, 0x03, 0x02)) + value.to_bytes(2, "big")), at)
