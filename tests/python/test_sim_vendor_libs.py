"""The twin's emulators pinned to outside code (issue 22 item 2): Basicmicro's own ``basicmicro`` library
drives the Roboclaw emulator and ``minimalmodbus`` the hinge encoders, command by command, through a
serial-port stand-in that hands their bytes to the emulator at wire times. Whatever the libraries
decode is what a real unit's bytes would give them; the values are checked against the emulator's
state (its plant)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from _support import import_or_skip
from htetro.sim.config import PlantConfig, load_plant_config
from htetro.sim.encoders import EncoderBusEmulator
from htetro.sim.roboclaw import RAW_SPEED_STEP_QPPS, RoboclawBusEmulator

basicmicro = import_or_skip("basicmicro", "Basicmicro's library is a dev extra (pip install -e '.[dev]')")
minimalmodbus = import_or_skip("minimalmodbus", "minimalmodbus is a dev extra (pip install -e '.[dev]')")


class EmulatorPort:
    """Enough of a pyserial port for both libraries: bytes written reach ``feed`` one character time
    apart on a virtual clock, and the emulator's answers are what ``read`` returns."""

    def __init__(self, baud: int, feed: Callable[[bytes, list[float]], None]) -> None:
        self.baudrate = baud
        self.port = "emulator"
        self.is_open = True
        self.timeout = 0.05
        self.t_s = 1.0
        self._feed = feed
        self._rx = bytearray()

    def answer(self, data: bytes, start_s: float) -> None:
        self._rx += data
        self.t_s = max(self.t_s, start_s) + len(data) * 10.0 / self.baudrate

    def write(self, data: bytes) -> int:
        byte_s = 10.0 / self.baudrate
        times = [self.t_s + (k + 1) * byte_s for k in range(len(data))]
        self.t_s = times[-1]
        self._feed(bytes(data), times)
        return len(data)

    def read(self, n: int = 1) -> bytes:
        out, self._rx = bytes(self._rx[:n]), self._rx[n:]
        return out

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    def pause(self, s: float) -> None:
        self.t_s += s

    def reset_input_buffer(self) -> None:
        self._rx.clear()

    flushInput = reset_input_buffer

    def reset_output_buffer(self) -> None:
        pass

    def flush(self) -> None:
        pass

    def open(self) -> None:
        self.is_open = True

    def close(self) -> None:
        self.is_open = False


def _roboclaws(cfg: PlantConfig) -> tuple[RoboclawBusEmulator, EmulatorPort, object]:
    port = EmulatorPort(cfg.roboclaw_baud, lambda d, t: emu.feed_bytes(d, t))
    emu = RoboclawBusEmulator(cfg, np.random.default_rng(1), port.answer)
    lib = basicmicro.Basicmicro("emulator", cfg.roboclaw_baud)
    lib._port = port  # the library's own serial object, replaced by the stand-in
    lib._connected = True
    return emu, port, lib


def _run(emu: RoboclawBusEmulator, port: EmulatorPort, seconds: float, dt: float = 0.01) -> None:
    t = port.t_s
    for _ in range(round(seconds / dt)):
        t += dt
        emu.step(t, dt)
    port.t_s = t


def _s32(u: int) -> int:
    return (u ^ 0x80000000) - 0x80000000


def test_basicmicro_reads_what_a_unit_reports_command_by_command() -> None:
    cfg = load_plant_config(wheel_speed_noise_std=0.0, rc_error_address=0x81, rc_error_bits=0x00010040,
                            rc_error_at_s=0.0)
    emu, port, lib = _roboclaws(cfg)
    a = 0x80
    assert lib.ReadVersion(a) == (True, cfg.roboclaw_version + "\n")               # 21: text, LF
    assert lib.ReadMainBatteryVoltage(a) == (True, 74)                             # 24
    assert lib.ReadLogicBatteryVoltage(a) == (True, 74)                            # 25
    assert lib.ReadError(a) == (True, 0)                                           # 90
    assert lib.ReadError(0x81) == (True, 0x00010040)
    assert lib.ReadTemp(a) == (True, 250)                                          # 82
    assert lib.ReadBuffers(a) == (True, 0x80, 0x80)                                # 47: both empty
    assert lib.SpeedM1M2(a, 3000, -2000) is True                                   # 37
    _run(emu, port, 1.5)
    m1, m2 = emu.speed_qpps[0].tolist()
    ok, s1, status1 = lib.ReadSpeedM1(a)                                           # 18: signed + direction
    assert ok and _s32(s1) == round(m1) and status1 == 0
    ok, s2, status2 = lib.ReadSpeedM2(a)                                           # 19
    assert ok and _s32(s2) == round(m2) < 0 and status2 == 1
    ok, i1, i2 = lib.GetISpeeds(a)                                                 # 79
    assert ok and (_s32(i1), _s32(i2)) == (round(m1), round(m2))
    ok, r1, _d1 = lib.ReadISpeedM1(a)                                               # 30: steps of 300
    assert ok and _s32(r1) % RAW_SPEED_STEP_QPPS == 0 and abs(_s32(r1) - m1) <= RAW_SPEED_STEP_QPPS / 2
    ok, r2, d2 = lib.ReadISpeedM2(a)                                               # 31
    assert ok and _s32(r2) < 0 and d2 == 1
    ok, v1, v2 = lib.GetSpeeds(a)                                                  # 108: last second's mean
    assert ok and 0.6 * m1 < _s32(v1) < m1 and m2 < _s32(v2) < 0.6 * m2
    ok, c1, c2 = lib.ReadCurrents(a)                                               # 49
    want = [round(x * 100) for x in emu.currents_a(0)]
    assert ok and [c1, c2] == want and 0 < c1 < 100
    ok, p1, p2 = lib.ReadPWMs(a)                                                   # 48
    assert ok and p1 > 0 and (p2 - 0x10000 if p2 >= 0x8000 else p2) < 0
    ok, e1, e2 = lib.GetEncoders(a)                                               # 78
    assert ok and e1 > 0 and _s32(e2) < 0
    status = lib.GetStatus(a)                                                      # 73
    assert status[0] and status[5] == 74 and status[6] == 74 and status[3] == round(emu.temp_c[0] * 10) > 250
    assert (status[11], status[12]) == (e1, e2) and (_s32(status[13]), _s32(status[14])) == (3000, -2000)
    assert lib.ResetEncoders(a) is True                                            # 20
    ok, e1, e2 = lib.GetEncoders(a)
    assert ok and (e1, e2) == (0, 0)
    assert lib.SetTimeout(a, 0.7) is True                                          # 14
    assert lib.GetTimeout(a) == (True, 0.7)                                        # 15


def test_command_79_quantised_as_the_vendor_documents_when_the_plant_says_so() -> None:
    cfg = load_plant_config(wheel_speed_noise_std=0.0, roboclaw_ispeed_step_qpps=300.0)
    emu, port, lib = _roboclaws(cfg)
    assert lib.SpeedM1M2(0x80, 1234, -777) is True
    _run(emu, port, 1.0)
    ok, i1, i2 = lib.GetISpeeds(0x80)
    assert ok and (_s32(i1), _s32(i2)) == (1200, -900)  # steps of 300 counts/s


def test_the_version_fits_the_48_bytes_basicmicro_reads() -> None:
    cfg = load_plant_config(roboclaw_version="X" * 60)
    _emu, _port, lib = _roboclaws(cfg)
    ok, text = lib.ReadVersion(0x80)
    assert ok and text == "X" * 46 + "\n"  # 46 characters, the line feed and the NUL: 48 bytes


def _encoders(cfg: PlantConfig, angles_deg: list[float]) -> tuple[EmulatorPort, list[object]]:
    port = EmulatorPort(cfg.encoder_baud, lambda d, t: emu.feed_bytes(d, t))
    emu = EncoderBusEmulator(cfg, lambda j: math.radians(angles_deg[j]), port.answer)
    instruments = []
    for address in cfg.encoder_addresses:
        inst = minimalmodbus.Instrument(port, address)
        inst.serial.baudrate = cfg.encoder_baud
        instruments.append(inst)
    return port, instruments


def test_minimalmodbus_reads_each_hinge_encoder_and_gets_the_standards_exceptions() -> None:
    cfg = load_plant_config(encoder_zero_counts=[10, 0, 0], encoder_direction=[1, -1, 1])
    port, (e1, e2, e3) = _encoders(cfg, [35.4, 20.6, 179.9])
    assert e1.read_register(0, functioncode=3) == 45
    port.pause(0.01)
    assert e2.read_register(0, functioncode=3) == (0 - 21) % 360
    port.pause(0.01)
    assert e3.read_register(0, functioncode=3) == 180
    port.pause(0.01)
    with pytest.raises(minimalmodbus.IllegalRequestError):  # exception 02: beyond the one register
        e1.read_registers(0, 2, functioncode=3)
    port.pause(0.01)
    with pytest.raises(minimalmodbus.IllegalRequestError):  # exception 02: another register
        e1.read_register(5, functioncode=3)
    port.pause(0.01)
    with pytest.raises(minimalmodbus.IllegalRequestError):  # exception 01: only function 03
        e1.read_register(0, functioncode=4)
