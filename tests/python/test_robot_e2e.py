"""``htetro.Robot`` end to end against the firmware's own code: the core (link, controller, drivers)
compiled natively and run by the digital twin (htetro.sim) with emulated Roboclaws, encoders and plant.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from _support import import_or_skip, skip_unless_strict
from htetro import _protocol as p
from htetro._link import FrameDecoder, encode_frame
from htetro.errors import CollisionError, FaultedError, OutOfRangeError, ProtocolMismatch

sim = import_or_skip("htetro.sim", "the simulated robot (htetro.sim) is not available")

try:
    from htetro.sim import open_sim_port

    _probe = open_sim_port(speed=None, timeout=0.01)
    _probe.close()
except Exception as exc:  # the native library is not built
    skip_unless_strict(f"the simulated robot cannot start: {exc}", module=True)

from htetro import Robot  # noqa: E402

SPEED = 10.0  # simulated seconds per wall second (faster starves the keepalive on a busy machine)
KEEPALIVE_S = 0.1 / SPEED  # well inside the firmware's 500 ms host timeout, in simulated time


def connect(**kw: Any) -> Robot:
    return Robot.connect("sim", speed=SPEED, keepalive_s=KEEPALIVE_S, **kw)


@pytest.fixture
def robot() -> Iterator[Robot]:
    r = connect()
    # The keepalive runs on the wall clock and the firmware's failsafe on simulated time: on a busy
    # machine a 10x simulation can outrun a starved thread, so give the failsafe room in these tests.
    r.params["host_timeout_ms"] = 5000
    try:
        yield r
    finally:
        r.close()


def test_connect_says_hello_with_our_protocol(robot: Robot) -> None:
    info = robot.info
    assert info.protocol_hash == p.PROTOCOL_HASH
    assert info.reset_cause == "POWER_ON"
    assert info.param_count > 0
    assert info.control_period_s == pytest.approx(0.066)
    assert robot.status().state == "IDLE"


def test_reconfigure_reaches_the_papers_shape(robot: Robot) -> None:
    frames = []
    t = robot.reconfigure([35, 20, 90], timeout=60, progress=frames.append)
    assert t is not None and t.state == "IDLE"
    for got, want in zip(t.theta_deg, (35, 20, 90), strict=True):
        assert abs(got - want) <= 2.0  # encoder resolution 1 deg, settle band 1.5 deg
    assert any(f.state == "RECONFIGURING" for f in frames)
    assert not [f for f in t.faults if f != "PARAMS_DEFAULTED"]


def test_a_colliding_shape_is_refused_and_nothing_moves(robot: Robot) -> None:
    before = robot.status()
    with pytest.raises(CollisionError) as info:
        robot.reconfigure([180, 180, 180])
    assert info.value.reason == p.NackReason.COLLISION
    after = robot.status()
    assert after.state == "IDLE"
    assert after.target_deg == before.target_deg
    assert all(w == 0 for w in after.wheel_cmd_qpps)


def test_bad_angles_are_refused_before_sending(robot: Robot) -> None:
    with pytest.raises(ValueError):
        robot.reconfigure([1, 2])
    with pytest.raises(ValueError):
        robot.reconfigure([math.nan, 0, 0])


def test_params_are_typed_and_every_set_answers_the_value_in_force(robot: Robot) -> None:
    assert isinstance(robot.params["loop_period_ms"], int)
    assert robot.params["loop_period_ms"] == 66
    assert isinstance(robot.params["simultaneous"], bool)
    rate = robot.params["rate_max_rad_s"]
    assert isinstance(rate, float) and rate == pytest.approx(0.09)
    assert robot.params.set("rate_max_rad_s", 0.12) == pytest.approx(0.12)
    assert robot.params["rate_max_rad_s"] == pytest.approx(0.12)
    with pytest.raises(OutOfRangeError, match="allowed"):
        robot.params["rate_max_rad_s"] = 99
    assert robot.params["rate_max_rad_s"] == pytest.approx(0.12)
    robot.params.reset()
    assert robot.params["rate_max_rad_s"] == pytest.approx(0.09)
    with pytest.raises(KeyError):
        robot.params["no_such_param"]
    spec = robot.params.info("rate_max_rad_s")
    assert spec.unit == "rad/s" and spec.min < spec.default < spec.max


def test_estop_zeroes_the_wheels_refuses_motion_until_cleared(robot: Robot) -> None:
    robot.estop()
    t = robot.status()
    assert t.state == "ESTOP"
    assert all(w == 0 for w in t.wheel_cmd_qpps)
    with pytest.raises(FaultedError):
        robot.move(0.05, 0.0, 0.0)
    robot.clear()
    deadline = time.monotonic() + 5
    while robot.status().state != "IDLE" and time.monotonic() < deadline:
        pass
    assert robot.status().state == "IDLE"


def test_move_for_a_duration_then_stops(robot: Robot) -> None:
    robot.move(0.05, 0.0, 0.0, duration=0.3)  # on the robot's clock: the firmware ends it
    t = robot.status()
    assert t.state == "IDLE"
    assert all(w == 0 for w in t.wheel_cmd_qpps)


def test_a_timed_move_not_waited_for_is_ended_by_the_firmware(robot: Robot) -> None:
    robot.move(0.05, 0.0, 0.0, duration=0.5, wait=False)  # returns once accepted
    moving = robot.status()
    assert any(w != 0 for w in moving.wheel_cmd_qpps)
    ended = [e for e in _events_until(robot, "MOTION_ENDED", 30.0) if e.code == "MOTION_ENDED"]
    assert ended and ended[0].arg0 == 500
    t = robot.status()
    assert all(w == 0 for w in t.wheel_cmd_qpps)


def _events_until(robot: Robot, code: str, timeout_s: float) -> list[Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        seen = robot.events()
        if any(e.code == code for e in seen):
            return seen
        time.sleep(0.02)
    return robot.events()


def test_telemetry_every_cycle_without_loss(robot: Robot) -> None:
    cycles = []
    for t in robot.telemetry():
        cycles.append(t.cycle)
        if len(cycles) == 60:
            break
    assert cycles == list(range(cycles[0], cycles[0] + 60))
    assert robot.link_stats.rx_lost == 0


class LossyPort:
    """Wraps the sim's port and throws away the first answer to each command (the host must
    retransmit and the firmware must answer the duplicate without running it twice)."""

    def __init__(self, inner: Any, mangle_hello: bool = False) -> None:
        self.inner = inner
        self.timeout = inner.timeout
        self.dec = FrameDecoder()
        self.dropped: set[int] = set()
        self.mangle_hello = mangle_hello
        self.pending = bytearray()

    @property
    def in_waiting(self) -> int:
        return self.inner.in_waiting

    def read(self, size: int = 1) -> bytes:
        data = self.inner.read(size)
        out = bytearray()
        for seq, mid, payload in self.dec.feed(data):
            msg = p.decode_payload(mid, payload)
            if self.mangle_hello and isinstance(msg, p.Hello):
                msg.protocol_hash ^= 0x5A5A
            elif isinstance(msg, p.Ack | p.ParamValue) and msg.re_seq not in self.dropped:
                self.dropped.add(msg.re_seq)
                continue
            out += encode_frame(seq, msg)
        return bytes(out)

    def write(self, data: bytes) -> int:
        return self.inner.write(data)

    def close(self) -> None:
        self.inner.close()


def test_lost_acks_are_recovered_by_retransmission_not_by_running_twice() -> None:
    port = LossyPort(open_sim_port(speed=SPEED, timeout=0.05))
    r = Robot.connect("sim", serial_port=port, keepalive_s=KEEPALIVE_S)
    try:
        r.params.set("rate_max_rad_s", 0.1)
        r.stop()
        t = r.status()
        assert r.link_stats.retransmits >= 2
        assert t.link["rx_duplicates"] >= 2
        assert r.params["rate_max_rad_s"] == pytest.approx(0.1)
    finally:
        r.close()


def test_a_firmware_with_another_protocol_is_refused_clearly() -> None:
    port = LossyPort(open_sim_port(speed=SPEED, timeout=0.05), mangle_hello=True)
    with pytest.raises(ProtocolMismatch, match="protocol mismatch"):
        Robot.connect("sim", serial_port=port, keepalive_s=KEEPALIVE_S)


def test_when_the_host_goes_quiet_the_firmware_stops_the_robot() -> None:
    r = Robot.connect("sim", speed=SPEED, keepalive_s=1000.0)  # no keepalive: a hung host
    try:
        timeout_s = r.params["host_timeout_ms"] / 1000.0
        r.move(0.05, 0.0, 0.0)  # the host's last frame
        t0 = r.status()
        assert t0.state == "LOCOMOTING" and any(w != 0 for w in t0.wheel_cmd_qpps)
        # On the firmware's clock (telemetry needs no frame from the host), however fast the twin runs
        # against the wall: moving until host_timeout_ms (500) has passed, then stopped.
        for t in r.telemetry(timeout=30.0):
            if "HOST_LINK_TIMEOUT" in t.faults or t.time_s - t0.time_s > 10 * timeout_s:
                break
            assert any(w != 0 for w in t.wheel_cmd_qpps), f"stopped {t.time_s - t0.time_s:.3f} s in"
        assert "HOST_LINK_TIMEOUT" in t.faults, f"still {t.state} {t.time_s - t0.time_s:.1f} s in"
        assert t.time_s - t0.time_s <= timeout_s + 0.066 + 1e-3  # the host timeout and a cycle at most
        assert all(w == 0 for w in r.status().wheel_cmd_qpps)
    finally:
        r.close()


def test_a_shape_that_does_not_settle_in_time_raises_settle_timeout(robot: Robot) -> None:
    from htetro.errors import SettleTimeout

    # The paper controller at its slowest hinge rate needs 1571 simulated s for 90 deg, so the 2 s
    # wait ends first however fast the twin runs (it would have to run ~800x real time, not 10x).
    robot.params["controller"] = 0
    robot.params["rate_max_rad_s"] = robot.params.info("rate_max_rad_s").min
    with pytest.raises(SettleTimeout, match="not settled"):
        robot.reconfigure([90, 0, 0], timeout=2.0)
    assert robot.status().state == "RECONFIGURING"  # it keeps going
    robot.stop()


def test_the_avr_build_of_the_link_speaks_the_same_protocol() -> None:
    """The same session against firmware.elf on an emulated ATmega2560 (avr-gcc's code, 16-bit ints)."""
    from htetro.sim import avr_fut as avr

    elf = avr.default_elf_path()
    if not avr.simavr_available() or not Path(elf).is_file():
        skip_unless_strict("simavr harness or build/avr/firmware.elf not built")
    r = Robot.connect("sim", avr=True, speed=2.0, keepalive_s=0.05, timeout_s=20)
    try:
        assert r.info.protocol_hash == p.PROTOCOL_HASH
        assert r.params["loop_period_ms"] == 66
        assert r.params.set("rate_max_rad_s", 0.1) == pytest.approx(0.1)
        with pytest.raises(CollisionError):
            r.reconfigure([180, 180, 180])
        frames = []
        for t in r.telemetry():
            frames.append(t.cycle)
            if len(frames) == 5:
                break
        assert frames == list(range(frames[0], frames[0] + 5))
    finally:
        r.close()


class MegaAfterDtrReset:
    """The port of a Mega that has just been reset by the DTR pulse: for ``boot_s`` the bootloader
    owns the line (bytes sent are lost, it may print noise), then the firmware starts."""

    def __init__(self, boot_s: float) -> None:
        self.timeout = 0.05
        self.opened = time.monotonic()
        self.boot_s = boot_s
        self.inner: Any = None
        self.written_during_boot = 0

    def _firmware(self) -> Any:
        if self.inner is None and time.monotonic() - self.opened >= self.boot_s:
            self.inner = open_sim_port(speed=SPEED, timeout=self.timeout)
        return self.inner

    @property
    def in_waiting(self) -> int:
        fw = self._firmware()
        return fw.in_waiting if fw is not None else 0

    def read(self, size: int = 1) -> bytes:
        fw = self._firmware()
        if fw is None:
            time.sleep(self.timeout)
            return b"\x1b\x01"  # bootloader noise
        return bytes(fw.read(size))

    def write(self, data: bytes) -> int:
        fw = self._firmware()
        if fw is None:
            self.written_during_boot += len(data)
            return len(data)
        return int(fw.write(data))

    def close(self) -> None:
        if self.inner is not None:
            self.inner.close()


def test_connect_waits_out_the_dtr_reset_before_talking() -> None:
    port = MegaAfterDtrReset(boot_s=0.6)
    t0 = time.monotonic()
    # A fallback far longer than the boot: going on at the hello is told from waiting the fallback
    # out by a margin no loaded machine eats up.
    r = Robot.connect("/dev/ttyACM0", serial_port=port, keepalive_s=KEEPALIVE_S, boot_wait_s=60.0)
    try:
        took = time.monotonic() - t0
        # it waited for the boot hello, and went on when it came (not after the 60 s fallback)
        assert 0.6 <= took < 30.0
        assert port.written_during_boot == 0  # nothing was sent into the bootloader
        assert r.info.protocol_hash == p.PROTOCOL_HASH
        assert r.status().state == "IDLE"
    finally:
        r.close()
