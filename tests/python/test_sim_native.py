"""The simulated board (hts_* C API via NativeFirmware) running the real firmware core."""

from __future__ import annotations

import pytest

from _support import skip_unless_strict
from htetro import _protocol as p
from htetro._link import FrameDecoder, encode_frame
from htetro.sim.native_fut import NativeFirmware, NativeLibraryError, load_library

try:
    load_library()
except NativeLibraryError as exc:  # pragma: no cover - only without `make native`
    skip_unless_strict(f"native simulator not built: {exc}", module=True)

import itertools

from _support import check_host_link_loss_stops_the_wheels, check_saved_parameter_survives_a_reset
from htetro.sim.fut import FirmwareUnderTest
from htetro.sim.host import SimHost, SimHostError
from htetro.sim.world import World

HOST_BYTE_S = 10 / 250000


def run_to(fut: NativeFirmware, t_s: float, port: int = 0) -> list[tuple[float, int]]:
    """Advance to t_s (advance stops at every burst end) and collect what the port sent."""
    got: list[tuple[float, int]] = []
    for _ in range(100000):
        reached = fut.advance(t_s)
        got += fut.read(port)
        if reached >= t_s - 1e-6:
            return got
    raise AssertionError("advance made no progress")


def frames(data: list[tuple[float, int]]) -> list[p.Message]:
    return [p.decode_payload(mid, pl) for _, mid, pl in FrameDecoder().feed(bytes(b for _, b in data))]


def test_implements_the_protocol_and_opens_the_ports_at_the_parameter_bauds():
    fut = NativeFirmware()
    assert isinstance(fut, FirmwareUnderTest)
    assert [fut.baud(i) for i in range(3)] == [250000, 115200, 38400]
    with pytest.raises(ValueError, match="no such port 3"):
        fut.read(3)
    fut.close()


def test_boot_hello_is_paced_and_advance_stops_when_the_burst_ends():
    fut = NativeFirmware()
    reached = fut.advance(0.5)
    sent = fut.read(0)
    assert sent, "the firmware says hello at boot"
    assert 0.0 < reached < 0.5
    # advance returned at the end of the first burst on some port: exactly at a byte's stop bit
    ends = [t for t, _ in sent] + [t for t, _ in fut.read(1)] + [t for t, _ in fut.read(2)]
    assert min(abs(reached - t) for t in ends) < 1e-9
    sent += run_to(fut, 0.5)
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(sent)]
    assert min(gaps) == pytest.approx(HOST_BYTE_S, rel=1e-6)  # back to back at 250000 baud, 10 bits
    assert isinstance(frames(sent)[0], p.Hello)
    fut.close()


def test_host_bytes_arrive_paced_and_the_answer_follows_the_last_one():
    fut = NativeFirmware()
    run_to(fut, 0.3)
    request = encode_frame(7, p.HelloReq(protocol_hash=p.PROTOCOL_HASH))
    t0 = fut.now_s() + 0.01
    fut.write(0, request, t0)
    got = run_to(fut, t0 + 0.1)
    hellos = [m for m in frames(got) if isinstance(m, p.Hello) and m.re_seq == 7]
    assert hellos
    first_reply_byte = got[0][0]
    assert first_reply_byte >= t0 + (len(request) + 1) * HOST_BYTE_S - 1e-9
    fut.close()


def test_saved_parameters_survive_a_reset_and_the_cause_is_reported():
    world = World()
    host = SimHost(world)
    hello = host.connect(telemetry_every_cycles=0)
    assert hello.reset_cause == p.ResetCause.POWER_ON
    assert world.fut.eeprom() == b"\xff" * len(world.fut.eeprom())  # blank at first power-up
    check_saved_parameter_survives_a_reset(world, host, save_timeout_s=2.0)  # SimHost's default
    world.close()


def test_host_link_loss_stops_the_wheels_within_the_timeout():
    world = World(trace_every=1)
    check_host_link_loss_stops_the_wheels(world)
    world.close()


def test_an_unplugged_roboclaw_or_encoder_is_named_in_the_faults_and_the_wheels_stop():
    world = World()
    host = SimHost(world)
    host.connect(telemetry_every_cycles=1)
    host.run(1.0)
    assert host.last_state == p.RobotState.IDLE
    world.roboclaws.silent.add(0x83)
    host.run(1.0)
    assert host.last_faults & (1 << p.FaultBit.ROBOCLAW_83_MISSING)
    assert not host.last_faults & (1 << p.FaultBit.ROBOCLAW_82_MISSING)
    world.roboclaws.silent.clear()
    world.encoders.silent.add(2)
    host.run(1.0)
    assert host.last_faults & (1 << p.FaultBit.HINGE2_STALE)
    assert host.last_state == p.RobotState.FAULT
    assert abs(world.wheel_speeds_rad_s()).max() == 0.0
    with pytest.raises(SimHostError, match="set_shape refused"):
        host.request(p.SetShape(theta_rad=(0.1, 0.0, 0.0)))
    world.close()
