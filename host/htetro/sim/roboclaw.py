"""Eight Roboclaw motor controllers in packet-serial multi-unit mode on one bus, byte for byte.

From the packet-serial facts in docs/hardware.md: addresses 0x80..0x87, CRC-16/XMODEM, write commands
answered with 0xFF, read commands (addr, cmd only) answered with data and a CRC over addr, cmd and the
data; a bad packet (bad CRC, unknown command) gets no answer at all, and a gap of more than 10 ms between
bytes of one packet discards it. A reply starts ``roboclaw_reply_latency_s`` after the request's last byte.

Each controller closes the velocity loop of its two motors as the real one does, seen from outside: the
speed follows the command with a first-order response, no faster than the acceleration limit, and never
beyond the motor's top speed; the encoder counts integrate the speed. With a serial timeout set (command
14), a controller that hears no valid packet for that long stops both motors.
"""

from __future__ import annotations

import binascii
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .config import PlantConfig, stalled_motor


def crc16_xmodem(data: bytes | bytearray, crc: int = 0) -> int:
    """CRC-16/XMODEM (poly 0x1021, init 0, not reflected; ``crc`` carries on from earlier bytes).

    That is the standard library's CRC-CCITT (binascii.crc_hqx) started at 0: C speed for a CRC
    that runs on every packet."""
    return binascii.crc_hqx(data, crc)


_PACK_II = struct.Struct(">ii").pack

# Write commands: data bytes between (addr, cmd) and the CRC.
WRITE_DATA_BYTES = {35: 4, 36: 4, 37: 8, 38: 8, 39: 8, 40: 12, 14: 1, 20: 0, 28: 16, 29: 16}
READ_COMMANDS = frozenset({15, 16, 17, 18, 19, 21, 24, 25, 30, 31, 47, 48, 49, 55, 56, 73, 78, 79, 82, 90,
                           108})
# Commands 30/31: pulses counted in the last 1/300 s, times 300 (Basicmicro's manual): steps of 300.
RAW_SPEED_STEP_QPPS = 300
AVERAGE_SPEED_TAU_S = 1.0   # command 108: "average speed over the last second", as a 1 s first-order mean
BUFFER_EMPTY = 0x80         # command 47: no buffered command waiting
VERSION_MAX_BYTES = 48      # the manual's limit for command 21, line feed and NUL included


def motor_constants(cfg: PlantConfig) -> tuple[float, float, float]:
    """(top speed qpps, acceleration limit qpps/s, speed noise std qpps) of the plant's motors: one
    definition for this emulator and the C++ one (firmware/native/twin_buses.h)."""
    accel = cfg.motor_accel_limit_rad_s2 * cfg.wheel_counts_per_rev / (2.0 * math.pi)
    noise = cfg.wheel_speed_noise_std * cfg.wheel_counts_per_rev / (2.0 * math.pi)
    return cfg.motor_top_speed_qpps, accel, noise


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
        self.top_qpps, self.accel_qpps_s2, self.noise_qpps = motor_constants(cfg)
        self._buf = bytearray()
        self._last_byte_s = -1.0
        self._need = 0  # length of the write packet being assembled
        self.bad_packets = 0
        self.ok_packets = 0
        self.silent: set[int] = set()  # fault injection: addresses whose controller is unplugged
        # Fault injection: motors (controller index, channel 0/1) whose gearbox is jammed: the motor
        # and its encoder stand still whatever is commanded (reference emulators only).
        self.stalled: set[tuple[int, int]] = set()
        self.baud_mismatch = False
        self._cmd = np.zeros((n, 2))
        self._latency_s = cfg.roboclaw_reply_latency_s
        self._alpha_dt = -1.0  # the step the first-order factor below was worked out for
        self._alpha = 1.0
        self._crc_head: dict[int, int] = {}  # CRC of (address, command), where every read reply starts
        # Board temperatures (deg C), moved on towards the load's heat at every plant step.
        self.temp_c = [cfg.roboclaw_ambient_c] * n
        self.average_qpps = np.zeros((n, 2))  # command 108
        self._heat_t = 0.0
        self._stall = stalled_motor(cfg)  # plant key wheel_stall: (controller, channel) from wheel_stall_at_s
        # Control cycles seen on the bus: every cycle the firmware sends each answering controller one
        # command 37, so a 37 to a controller that already had one since the last mark starts a cycle.
        self.speed_cycles = 0
        self._speeds_mask = 0

    # ---- bytes ----
    def feed(self, data: list[tuple[float, int]]) -> None:
        """The firmware's bytes as (time the byte finished on the wire, byte) pairs."""
        if data:
            self.feed_bytes(bytes(b for _, b in data), [t for t, _ in data])

    def feed_bytes(self, data: bytes, times: Sequence[float]) -> None:
        """The firmware's bytes and the time each finished on the wire (non-decreasing)."""
        if self.baud_mismatch or not data:
            return  # framing errors: nothing the controllers could decode
        buf = self._buf
        gap = self.cfg.roboclaw_gap_discard_s
        if times[-1] - times[0] > gap or (buf and times[0] - self._last_byte_s > gap):
            self._feed_each(data, times)  # a gap somewhere: byte by byte
            return
        # No gap that discards anything: a write packet's body is taken in one slice.
        self._last_byte_s = times[-1]
        n = len(data)
        if not buf and n >= 2:  # the usual case: exactly one whole packet
            first = self.cfg.roboclaw_first_address
            addr, cmd = data[0], data[1]
            if first <= addr < first + len(self.controllers) and addr not in self.silent:
                if n == 2 and cmd in READ_COMMANDS:
                    ctrl = self.controllers[addr - first]
                    self._touch(ctrl, times[1])
                    self._read(ctrl, cmd, times[1])
                    return
                if n == 4 + WRITE_DATA_BYTES.get(cmd, -9):
                    self._write_packet(data, times[-1])
                    return
        i = 0
        while i < n:
            have = len(buf)
            if have < 2:
                self._header_byte(data[i], times[i])
                i += 1
                continue
            end = min(n, i + self._need - have)
            buf += data[i:end]
            i = end
            if len(buf) == self._need:
                self._write_packet(bytes(buf), times[i - 1])
                buf.clear()
                self._need = 0

    def _feed_each(self, data: bytes, times: Sequence[float]) -> None:
        buf = self._buf
        gap = self.cfg.roboclaw_gap_discard_s
        for t, byte in zip(times, data, strict=True):
            if buf and t - self._last_byte_s > gap:
                buf.clear()
                self._need = 0
            self._last_byte_s = t
            if len(buf) < 2:
                self._header_byte(byte, t)
                continue
            buf.append(byte)
            if len(buf) == self._need:
                self._write_packet(bytes(buf), t)
                buf.clear()
                self._need = 0

    def _header_byte(self, byte: int, t: float) -> None:
        """The address or the command byte of a packet."""
        buf = self._buf
        first = self.cfg.roboclaw_first_address
        if not buf:
            if first <= byte < first + len(self.controllers) and byte not in self.silent:
                buf.append(byte)  # anything else is not a packet start for anyone (still) on this bus
            return
        if byte in READ_COMMANDS:
            ctrl = self.controllers[buf[0] - first]
            buf.clear()
            self._touch(ctrl, t)
            self._read(ctrl, byte, t)
            return
        data_len = WRITE_DATA_BYTES.get(byte)
        if data_len is None:
            buf.clear()
            self.bad_packets += 1
            return
        buf.append(byte)
        self._need = 4 + data_len

    def _write_packet(self, packet: bytes, t: float) -> None:
        if crc16_xmodem(packet[:-2]) != (packet[-2] << 8 | packet[-1]):
            self.bad_packets += 1  # silence: the host finds out by its timeout
            return
        ctrl = self.controllers[packet[0] - self.cfg.roboclaw_first_address]
        self._touch(ctrl, t)
        self._write(ctrl, packet[1], packet[2:-2])
        self.reply(b"\xff", t + self._latency_s)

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
            bit = 1 << i
            if self._speeds_mask == 0 or self._speeds_mask & bit:
                self.speed_cycles += 1
                self._speeds_mask = 0
            self._speeds_mask |= bit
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
        elif cmd == 20:
            self.counts[i] = 0.0
        self._cmd[i] = ctrl.cmd_qpps

    def _read(self, ctrl: Controller, cmd: int, t: float) -> None:
        i = ctrl.address - self.cfg.roboclaw_first_address
        m1, m2 = self.speed_qpps[i].tolist()
        speeds = [round(m1), round(m2)]
        if cmd == 79:  # the firmware's every-cycle read first
            step = self.cfg.roboclaw_ispeed_step_qpps
            if step > 0.0:  # pulses in the last 1/300 s, times 300
                speeds = [int(step * round(m1 / step)), int(step * round(m2 / step))]
            self._send_read(ctrl.address, cmd, _PACK_II(*speeds), t)
            return
        counts = [round(c) & 0xFFFFFFFF for c in self.counts[i].tolist()]
        if cmd in (16, 17):
            ch = cmd - 16
            status = 0x02 if speeds[ch] < 0 else 0x00  # bit 1: direction backwards
            data = struct.pack(">IB", counts[ch], status)
        elif cmd in (18, 19):
            ch = cmd - 18
            # signed, as Basicmicro's libraries read it, and the direction byte (1 = backwards) after it
            data = struct.pack(">iB", speeds[ch], 1 if speeds[ch] < 0 else 0)
        elif cmd == 78:
            data = struct.pack(">II", *counts)
        elif cmd == 79:
            data = struct.pack(">ii", *speeds)
        elif cmd == 24:
            data = struct.pack(">H", round(self.battery_v(t) * 10))
        elif cmd == 49:
            data = struct.pack(">hh", *(min(32767, round(a * 100)) for a in self.currents_a(i)))
        elif cmd == 82:
            data = struct.pack(">H", min(65535, max(0, round(self.temp_c[i] * 10))))
        elif cmd == 90:
            cfg = self.cfg
            errored = ctrl.address == cfg.rc_error_address and t >= cfg.rc_error_at_s
            data = struct.pack(">I", cfg.rc_error_bits if errored else 0)
        elif cmd == 21:
            data = self.cfg.roboclaw_version.encode("ascii")[:VERSION_MAX_BYTES - 2] + b"\n\x00"
        elif cmd == 15:
            data = struct.pack(">B", round(ctrl.timeout_s * 10))
        elif cmd == 25:  # logic battery: powered from the main pack (no separate logic supply)
            data = struct.pack(">H", round(self.battery_v(t) * 10))
        elif cmd in (30, 31):
            ch = cmd - 30
            raw = RAW_SPEED_STEP_QPPS * round(float(self.speed_qpps[i, ch]) / RAW_SPEED_STEP_QPPS)
            data = struct.pack(">iB", raw, 1 if raw < 0 else 0)
        elif cmd == 47:
            data = struct.pack(">BB", BUFFER_EMPTY, BUFFER_EMPTY)
        elif cmd == 48:
            data = struct.pack(">hh", *self.pwms(i))
        elif cmd == 108:
            data = struct.pack(">ii", *(round(a) for a in self.average_qpps[i].tolist()))
        elif cmd == 73:
            data = self._status(ctrl, i, t, speeds, counts)
        else:  # 55, 56: P, I, D, QPPS
            data = struct.pack(">IIII", *ctrl.pid[cmd - 55])
        self._send_read(ctrl.address, cmd, data, t)

    def _send_read(self, address: int, cmd: int, data: bytes, t: float) -> None:
        key = address << 8 | cmd
        start = self._crc_head.get(key)
        if start is None:
            start = self._crc_head[key] = crc16_xmodem(bytes((address, cmd)))
        crc = crc16_xmodem(data, start)
        self.reply(data + crc.to_bytes(2, "big"), t + self._latency_s)

    def _status(self, ctrl: Controller, i: int, t: float, speeds: list[int], counts: list[int]) -> bytes:
        """Command 73, in the order Basicmicro's library reads it: tick, status word, temperatures 1 and 2,
        main and logic battery, PWMs, currents, encoders, speed set-points, speeds, speed and position
        errors."""
        cfg = self.cfg
        errored = ctrl.address == cfg.rc_error_address and t >= cfg.rc_error_at_s
        temp = min(65535, max(0, round(self.temp_c[i] * 10)))
        battery = round(self.battery_v(t) * 10)
        currents = [min(32767, round(a * 100)) for a in self.currents_a(i)]
        setpoints = [round(c) for c in self._cmd[i].tolist()]
        errors = [min(65535, abs(s - v)) for s, v in zip(setpoints, speeds, strict=True)]
        return struct.pack(">IIHHHHhhhhIIiiiiHHHH", round(t * 1000) & 0xFFFFFFFF,
                           cfg.rc_error_bits if errored else 0, temp, temp, battery, battery, *self.pwms(i),
                           *currents, *counts, *setpoints, *speeds, *errors, 0, 0)

    def pwms(self, i: int) -> list[int]:
        """Controller i's motor duty cycles (command 48, +-32767): what the speed takes plus what the
        speed error pushes, as the currents (an assumed model, not the unit's PID)."""
        top = self.top_qpps
        out = []
        for ch in range(2):
            s = float(self.speed_qpps[i, ch])
            cmd = float(self._cmd[i, ch])
            target = -top if cmd < -top else top if cmd > top else cmd
            duty = (s + 4.0 * (target - s)) / top
            duty = -1.0 if duty < -1.0 else 1.0 if duty > 1.0 else duty
            out.append(round(duty * 32767))
        return out

    # ---- health: battery, currents, temperature ----
    def battery_v(self, t: float) -> float:
        """The pack's voltage at t: roboclaw_battery_v drained at battery_drain_v_per_s."""
        v = self.cfg.roboclaw_battery_v - self.cfg.battery_drain_v_per_s * t
        return v if v > 0.0 else 0.0

    def currents_a(self, i: int) -> list[float]:
        """Controller i's motor currents: the free current at speed plus the stall current times the
        speed error as a share of a quarter of top speed (a jammed motor draws the stall current)."""
        cfg = self.cfg
        top = self.top_qpps
        out = []
        for ch in range(2):
            s = float(self.speed_qpps[i, ch])
            cmd = float(self._cmd[i, ch])
            target = -top if cmd < -top else top if cmd > top else cmd
            err = abs(target - s) * 4.0 / top
            load = err if err < 1.0 else 1.0
            out.append(cfg.motor_free_current_a * abs(s) / top + cfg.motor_stall_current_a * load)
        return out

    def _heat(self, t: float) -> None:
        """Board temperatures from the last plant step to t: first order towards ambient + heat * sum I^2."""
        elapsed = t - self._heat_t
        self._heat_t = t
        if elapsed <= 0.0:
            return
        cfg = self.cfg
        k = 1.0 - math.exp(-elapsed / cfg.roboclaw_thermal_tau_s)
        k_avg = 1.0 - math.exp(-elapsed / AVERAGE_SPEED_TAU_S)
        for i in range(len(self.controllers)):
            a1, a2 = self.currents_a(i)
            target = cfg.roboclaw_ambient_c + cfg.roboclaw_heat_c_per_a2 * (a1 * a1 + a2 * a2)
            self.temp_c[i] = self.temp_c[i] + (target - self.temp_c[i]) * k
            for ch in range(2):
                avg = float(self.average_qpps[i, ch])
                self.average_qpps[i, ch] = avg + (float(self.speed_qpps[i, ch]) - avg) * k_avg

    # ---- motors ----
    def commanded_qpps(self) -> np.ndarray:
        return self._cmd.copy()

    def step(self, t: float, dt: float) -> None:
        """Velocity loops and failsafe from t - dt to t."""
        self._heat(t)
        for i, ctrl in enumerate(self.controllers):
            if ctrl.timeout_s > 0.0 and not ctrl.failsafe_tripped and t - ctrl.last_packet_s > ctrl.timeout_s:
                ctrl.failsafe_tripped = True
                ctrl.cmd_qpps[:] = [0.0, 0.0]
                self._cmd[i] = 0.0
        if not self._cmd.any() and not self.speed_qpps.any():
            return  # standing still: nothing moves, no noise on a motor held at zero
        # Sixteen motors: plain floats beat a score of tiny numpy calls (same arithmetic, same numbers).
        if dt != self._alpha_dt:
            tau = self.cfg.motor_time_constant_s
            self._alpha = 1.0 if tau <= 0.0 else 1.0 - math.exp(-dt / tau)
            self._alpha_dt = dt
        alpha = self._alpha
        top = self.top_qpps
        step_max = self.accel_qpps_s2 * dt
        noise_std = self.noise_qpps
        shape = self.speed_qpps.shape
        noise = self.rng.normal(0.0, noise_std, shape).ravel().tolist() if noise_std > 0.0 else None
        speed = self.speed_qpps.ravel().tolist()
        new = []
        for k, cmd in enumerate(self._cmd.ravel().tolist()):
            target = -top if cmd < -top else top if cmd > top else cmd
            s = speed[k]
            dv = (target - s) * alpha
            v = s + (-step_max if dv < -step_max else step_max if dv > step_max else dv)
            if noise is not None:
                v = 0.0 if target == 0.0 and abs(v) < noise_std else v + noise[k]
            new.append(-top if v < -top else top if v > top else v)
        for index, channel in self.stalled:
            new[index * 2 + channel] = 0.0
        if self._stall is not None and t >= self.cfg.wheel_stall_at_s:
            new[self._stall[0] * 2 + self._stall[1]] = 0.0
        half_dt = 0.5 * dt
        counts = self.counts.ravel().tolist()
        self.counts = np.array([c + (s + v) * half_dt for c, s, v in zip(counts, speed, new, strict=True)]
                               ).reshape(shape)
        self.speed_qpps = np.array(new).reshape(shape)
