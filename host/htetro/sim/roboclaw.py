"""Eight Roboclaw motor controllers in packet-serial multi-unit mode on one bus, byte for byte.

From the packet-serial facts in hardware.md: addresses 0x80..0x87, CRC-16/XMODEM, write commands
answered with 0xFF, read commands (addr, cmd only) answered with data and a CRC over addr, cmd and the
data; a bad packet (bad CRC, unknown command) gets no answer at all, and a gap of more than 10 ms between
bytes of one packet discards it. A reply starts ``roboclaw_reply_latency_s`` after the request's last byte.

Each controller closes the velocity loop of its two motors as the real one does, seen from outside: the
speed follows the command with a first-order response, no faster than the acceleration limit, and never
beyond the motor's top speed; the encoder counts integrate the speed. With a serial timeout set (command
14), a controller that hears no valid packet for that long stops both motors.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .config import PlantConfig


def _xmodem_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return tuple(table)


_XMODEM = _xmodem_table()


def crc16_xmodem(data: bytes | bytearray, crc: int = 0) -> int:
    """CRC-16/XMODEM (poly 0x1021, init 0, not reflected), table-driven: it runs for every packet."""
    table = _XMODEM
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


# Write commands: data bytes between (addr, cmd) and the CRC.
WRITE_DATA_BYTES = {35: 4, 36: 4, 37: 8, 38: 8, 39: 8, 40: 12, 14: 1, 28: 16, 29: 16}
READ_COMMANDS = frozenset({16, 17, 18, 19, 21, 24, 49, 55, 56, 78, 79, 90})


@dataclass
class Controller:
    address: int
    cmd_qpps: list[float] = field(default_factory=lambda: [0.0, 0.0])
    timeout_s: float = 0.0        # 0 = failsafe off (the power-up default)
    last_packet_s: float = 0.0
    failsafe_tripped: bool = False
    pid: list[tuple[int, int, int, int]] = field(
        default_factory=lambda: [(0x00010000, 0x00008000, 0x00004000, 7706)] * 2)
    packets_ok: int = 0


class RoboclawBusEmulator:
    """All controllers on the bus. ``feed`` takes the firmware's bytes with their wire times and calls
    ``reply(data, start_s)`` with the answer, if any; ``step`` moves the motors on."""

    def __init__(self, cfg: PlantConfig, rng: np.random.Generator,
                 reply: Callable[[bytes, float], None]) -> None:
        self.cfg = cfg
        self.rng = rng
        self.reply = reply
        n = cfg.roboclaw_count
        self.controllers = [Controller(cfg.roboclaw_first_address + i) for i in range(n)]
        self.speed_qpps = np.zeros((n, 2))     # actual motor speeds (what the encoders see)
        self.counts = np.zeros((n, 2))         # encoder counts (float, read out as int32)
        self.top_qpps = cfg.motor_top_speed_qpps
        self.accel_qpps_s2 = cfg.motor_accel_limit_rad_s2 * cfg.wheel_counts_per_rev / (2.0 * math.pi)
        self.noise_qpps = cfg.wheel_speed_noise_std * cfg.wheel_counts_per_rev / (2.0 * math.pi)
        self._buf = bytearray()
        self._last_byte_s = -1.0
        self._need = 0  # length of the write packet being assembled
        self.bad_packets = 0
        self.ok_packets = 0
        self.silent: set[int] = set()  # fault injection: addresses whose controller is unplugged
        self.baud_mismatch = False
        self._cmd = np.zeros((n, 2))

    # ---- bytes ----
    def feed(self, data: list[tuple[float, int]]) -> None:
        if self.baud_mismatch:
            return  # framing errors: nothing the controllers could decode
        buf = self._buf
        first = self.cfg.roboclaw_first_address
        count = len(self.controllers)
        gap = self.cfg.roboclaw_gap_discard_s
        for t, byte in data:
            if buf and t - self._last_byte_s > gap:
                buf.clear()
                self._need = 0
            self._last_byte_s = t
            buf.append(byte)
            n = len(buf)
            if n == 1:
                if not first <= byte < first + count or byte in self.silent:
                    buf.clear()  # not a packet start for anyone (still) on this bus
                continue
            if n == 2:
                if byte in READ_COMMANDS:
                    ctrl = self.controllers[buf[0] - first]
                    buf.clear()
                    self._touch(ctrl, t)
                    self._read(ctrl, byte, t)
                    continue
                data_len = WRITE_DATA_BYTES.get(byte)
                if data_len is None:
                    buf.clear()
                    self.bad_packets += 1
                    continue
                self._need = 4 + data_len
                continue
            if n == self._need:
                self._write_packet(bytes(buf), t)
                buf.clear()
                self._need = 0

    def _write_packet(self, packet: bytes, t: float) -> None:
        if crc16_xmodem(packet[:-2]) != (packet[-2] << 8 | packet[-1]):
            self.bad_packets += 1  # silence: the host finds out by its timeout
            return
        ctrl = self.controllers[packet[0] - self.cfg.roboclaw_first_address]
        self._touch(ctrl, t)
        self._write(ctrl, packet[1], packet[2:-2])
        self.reply(b"\xff", t + self.cfg.roboclaw_reply_latency_s)

    def _touch(self, ctrl: Controller, t: float) -> None:
        ctrl.last_packet_s = t
        ctrl.failsafe_tripped = False
        ctrl.packets_ok += 1
        self.ok_packets += 1

    def _write(self, ctrl: Controller, cmd: int, data: bytes) -> None:
        i = ctrl.address - self.cfg.roboclaw_first_address
        if cmd == 35:
            ctrl.cmd_qpps[0] = float(struct.unpack(">i", data)[0])
        elif cmd == 36:
            ctrl.cmd_qpps[1] = float(struct.unpack(">i", data)[0])
        elif cmd == 37:
            m1, m2 = struct.unpack(">ii", data)
            ctrl.cmd_qpps[:] = [float(m1), float(m2)]
        elif cmd in (38, 39):
            _accel, speed = struct.unpack(">Ii", data)
            ctrl.cmd_qpps[cmd - 38] = float(speed)
        elif cmd == 40:
            _accel, m1, m2 = struct.unpack(">Iii", data)
            ctrl.cmd_qpps[:] = [float(m1), float(m2)]
        elif cmd == 14:
            ctrl.timeout_s = data[0] * 0.1
        elif cmd in (28, 29):
            d, p, i_gain, qpps = struct.unpack(">IIII", data)
            ctrl.pid[cmd - 28] = (p, i_gain, d, qpps)
        self._cmd[i] = ctrl.cmd_qpps

    def _read(self, ctrl: Controller, cmd: int, t: float) -> None:
        i = ctrl.address - self.cfg.roboclaw_first_address
        m1, m2 = self.speed_qpps[i].tolist()
        speeds = [round(m1), round(m2)]
        if cmd == 79:  # the firmware's every-cycle read first
            data = struct.pack(">ii", *speeds)
            self._send_read(ctrl.address, cmd, data, t)
            return
        counts = [round(c) & 0xFFFFFFFF for c in self.counts[i].tolist()]
        if cmd in (16, 17):
            ch = cmd - 16
            status = 0x02 if speeds[ch] < 0 else 0x00  # bit 1: direction backwards
            data = struct.pack(">IB", counts[ch], status)
        elif cmd in (18, 19):
            ch = cmd - 18
            data = struct.pack(">IB", abs(speeds[ch]), 1 if speeds[ch] < 0 else 0)
        elif cmd == 78:
            data = struct.pack(">II", *counts)
        elif cmd == 79:
            data = struct.pack(">ii", *speeds)
        elif cmd == 24:
            data = struct.pack(">H", round(self.cfg.roboclaw_battery_v * 10))
        elif cmd == 49:
            data = struct.pack(">hh", *(int(min(750, abs(s) / self.top_qpps * 50)) for s in speeds))
        elif cmd == 90:
            data = struct.pack(">I", 0)
        elif cmd == 21:
            data = self.cfg.roboclaw_version.encode("ascii")[:47] + b"\n\x00"
        else:  # 55, 56: P, I, D, QPPS
            data = struct.pack(">IIII", *ctrl.pid[cmd - 55])
        self._send_read(ctrl.address, cmd, data, t)

    def _send_read(self, address: int, cmd: int, data: bytes, t: float) -> None:
        crc = crc16_xmodem(data, crc16_xmodem(bytes((address, cmd))))
        self.reply(data + crc.to_bytes(2, "big"), t + self.cfg.roboclaw_reply_latency_s)

    # ---- motors ----
    def commanded_qpps(self) -> np.ndarray:
        return self._cmd.copy()

    def step(self, t: float, dt: float) -> None:
        """Velocity loops and failsafe from t - dt to t."""
        for i, ctrl in enumerate(self.controllers):
            if ctrl.timeout_s > 0.0 and not ctrl.failsafe_tripped and t - ctrl.last_packet_s > ctrl.timeout_s:
                ctrl.failsafe_tripped = True
                ctrl.cmd_qpps[:] = [0.0, 0.0]
                self._cmd[i] = 0.0
        if not self._cmd.any() and not self.speed_qpps.any():
            return  # standing still: nothing moves, no noise on a motor held at zero
        top = self.top_qpps
        target = np.minimum(np.maximum(self._cmd, -top), top)
        tau = self.cfg.motor_time_constant_s
        alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
        step_max = self.accel_qpps_s2 * dt
        dv = np.minimum(np.maximum((target - self.speed_qpps) * alpha, -step_max), step_max)
        new = self.speed_qpps + dv
        if self.noise_qpps > 0.0:
            noise = self.rng.normal(0.0, self.noise_qpps, new.shape)
            new = np.where((target == 0.0) & (np.abs(new) < self.noise_qpps), 0.0, new + noise)
        new = np.minimum(np.maximum(new, -top), top)
        self.counts += (self.speed_qpps + new) * (0.5 * dt)
        self.speed_qpps = new
