"""Device health on the twin (issue 22 items 1 and 2): a draining pack, a controller reporting error bits,
a jammed wheel, each injected by a plant key and seen by the firmware through the Roboclaws' own reports
(commands 90, 24, 49, 82), checked against the plant's truth."""

from __future__ import annotations

import json

import pytest

from _support import skip_unless_strict
from htetro import _protocol as p
from htetro._reports import Event, Telemetry
from htetro.sim.config import ConfigError, load_plant_config
from htetro.sim.host import SimHost, SimHostError
from htetro.sim.native_fut import NativeLibraryError, load_library
from htetro.sim.world import World

try:
    load_library()
except NativeLibraryError as exc:  # pragma: no cover
    skip_unless_strict(f"native simulator not built: {exc}", module=True)

BOOT_S = 1.0


def _robot(emulators: str = "native", **plant: object) -> tuple[World, SimHost]:
    world = World(load_plant_config(seed=5, **plant), emulators=emulators)
    host = SimHost(world)
    host.connect()
    host.run(BOOT_S)
    return world, host


def _fault_on(host: SimHost, bit: p.FaultBit) -> bool:
    return bool(host.last_faults >> bit & 1)


def _events(host: SimHost, code: p.EventCode) -> list[tuple[float, p.Event]]:
    return [(t, e) for t, e in host.log.events if e.code == code]


def _drive(host: SimHost) -> None:
    host.request(p.SetMotion(v_m_s=0.04, phi_rad=0.0, omega_rad_s=0.0))


@pytest.mark.parametrize("emulators", ["python", "native"])
def test_a_controllers_error_bits_are_a_fault_within_a_second_named_with_its_address(emulators: str) -> None:
    at_s = 2.0
    world, host = _robot(emulators, rc_error_address=0x83, rc_error_bits=0x00000040, rc_error_at_s=at_s)
    _drive(host)
    host.run(at_s - world.now_s(), until=lambda: _fault_on(host, p.FaultBit.ROBOCLAW_ERROR))
    assert not _fault_on(host, p.FaultBit.ROBOCLAW_ERROR)  # no false alarm before the error
    assert host.last_state == p.RobotState.LOCOMOTING
    host.run(2.0, until=lambda: _fault_on(host, p.FaultBit.ROBOCLAW_ERROR))
    detect_s = world.now_s() - at_s
    assert _fault_on(host, p.FaultBit.ROBOCLAW_ERROR) and detect_s < 1.0
    host.run(0.3)
    assert host.last_state == p.RobotState.FAULT
    assert abs(world.roboclaws.speed_qpps).max() < 1.0  # the plant's wheels stand still
    t = Telemetry.from_message(host.log.telemetry[-1].msg)
    assert t.roboclaw_errors == [0x83]
    raised = [Event.from_message(e) for _, e in _events(host, p.EventCode.FAULT_RAISED)
              if e.arg0 == p.FaultBit.ROBOCLAW_ERROR]
    assert raised and "Roboclaw 0x83: M1 driver fault" in raised[0].summary()
    # the controller still reports the bits: clear is refused, the robot stays safe
    with pytest.raises(SimHostError, match="FAULT"):
        host.request(p.ClearFault())


def test_a_draining_pack_warns_then_stops_the_robot_below_battery_stop_v() -> None:
    # 7.4 V draining 0.25 V/s: below battery_warn_v 7.0 at 1.6 s, below battery_stop_v 6.6 at 3.2 s
    world, host = _robot(battery_drain_v_per_s=0.25)
    _drive(host)
    host.run(3.0 - world.now_s())
    warnings = _events(host, p.EventCode.BATTERY_WARNING)
    assert len(warnings) == 1  # once, no chatter
    t_warn, warning = warnings[0]
    assert 1.6 <= t_warn < 1.6 + 2.0  # each controller's battery is read every 24 cycles (1.6 s)
    assert 6.5 <= warning.arg0 / 1000 < 7.0 and 0x80 <= warning.arg1 <= 0x87
    assert host.last_state == p.RobotState.LOCOMOTING  # a warning only: driving on
    host.run(3.0, until=lambda: _fault_on(host, p.FaultBit.BATTERY_LOW))
    assert _fault_on(host, p.FaultBit.BATTERY_LOW)
    assert world.now_s() >= 3.2
    host.run(0.3)
    assert host.last_state == p.RobotState.FAULT
    t = Telemetry.from_message(host.log.telemetry[-1].msg)
    assert t.battery_v < 6.6 and json.loads(json.dumps(t.to_dict()))["battery_v"] == t.battery_v
    with pytest.raises(SimHostError, match="FAULT"):  # the pack is still low
        host.request(p.ClearFault())


def test_a_jammed_wheel_is_named_and_the_wheels_stop() -> None:
    at_s = 2.0
    world, host = _robot(wheel_stall="b3w2", wheel_stall_at_s=at_s)
    _drive(host)
    host.run(at_s - world.now_s())
    assert host.last_state == p.RobotState.LOCOMOTING and not _fault_on(host, p.FaultBit.WHEEL_STALLED)
    host.run(2.0, until=lambda: _fault_on(host, p.FaultBit.WHEEL_STALLED))
    detect_s = world.now_s() - at_s
    assert _fault_on(host, p.FaultBit.WHEEL_STALLED)
    assert 0.5 <= detect_s < 0.8  # stall_ms 500 plus a cycle or two
    host.run(0.3)
    t = Telemetry.from_message(host.log.telemetry[-1].msg)
    assert t.stalled_wheel == "b3w2"
    assert host.last_state == p.RobotState.FAULT
    assert abs(world.roboclaws.speed_qpps).max() < 1.0


def test_driving_on_a_healthy_plant_raises_no_health_fault() -> None:
    _world, host = _robot()
    _drive(host)
    host.run(6.0)
    for bit in (p.FaultBit.ROBOCLAW_ERROR, p.FaultBit.BATTERY_LOW, p.FaultBit.WHEEL_STALLED):
        assert not _fault_on(host, bit)
    assert host.last_state == p.RobotState.LOCOMOTING
    t = Telemetry.from_message(host.log.telemetry[-1].msg)
    assert t.battery_v == 7.4 and t.roboclaw_errors == [] and t.stalled_wheel is None
    assert not _events(host, p.EventCode.BATTERY_WARNING)


def test_the_emulators_currents_and_temperature_follow_the_load() -> None:
    world, host = _robot(emulators="python", wheel_stall="b1w1", wheel_stall_at_s=0.0,
                         roboclaw_thermal_tau_s=2.0)
    rc = world.roboclaws
    assert rc.currents_a(0) == [0.0, 0.0]  # at rest
    idle_c = rc.temp_c[0]
    assert idle_c == pytest.approx(25.0)
    host.request(p.SetMotion(v_m_s=0.04, phi_rad=0.785, omega_rad_s=0.0))  # diagonal: every wheel turns
    host.run(0.3)
    jammed, free = rc.currents_a(0)
    assert jammed > 1.0 > free > 0.0  # b1w1 (0x80 M1) jammed: its PID pushes current into a still motor
    assert rc.temp_c[0] > rc.temp_c[1] > idle_c - 1e-9


def test_bad_fault_injection_keys_are_refused_with_one_line() -> None:
    with pytest.raises(ConfigError, match="wheel_stall"):
        load_plant_config(wheel_stall="b5w1")
    with pytest.raises(ConfigError, match="rc_error_address"):
        load_plant_config(rc_error_address=0x90)
