"""Position and heading feedback on the digital twin (issue 10, item 3), all figures from the plant's truth.

- a 5-minute straight run with the pose sensor at 5 Hz (1 cm, 1 deg, 100 ms latency) and 5 % floor gain
  error ends within 3 cm of the commanded line;
- the external_pose message: fused (and flagged), refused when too old / not finite, an outlier gated;
- the first fix moves the estimate into the sensor's frame;
- the 16-wheel odometry follows the plant when a block-1 wheel is stalled, where integrating the
  commanded twist (or block 1's own wheels) would not (issue 9);
- a stuck hinge encoder is named (HINGEn_DISAGREES) and a clear does not bring it back.

The spread over plants (gain error, slip, noise, latency, sensor rate) is bench/pose_hold.py.
"""

from __future__ import annotations

import math
import time

import pytest

from _support import import_or_skip, skip_unless_strict
from htetro import _protocol as p
from htetro._clock import FirmwareClock
from htetro.errors import InvalidArgument

sim = import_or_skip("htetro.sim", "the simulated robot (htetro.sim) is not available")

try:
    from htetro.sim import open_sim_port

    _probe = open_sim_port(speed=None, timeout=0.01)
    _probe.close()
except Exception as exc:  # the native library is not built
    skip_unless_strict(f"the simulated robot cannot start: {exc}", module=True)

from htetro import Robot  # noqa: E402
from htetro.sim.config import load_plant_config  # noqa: E402
from htetro.sim.host import SimHost, SimHostError  # noqa: E402
from htetro.sim.world import World  # noqa: E402

V_M_S = 0.045                    # the paper's locomotion speed
SENSOR = {"pose_sensor_rate_hz": 5.0, "pose_sensor_noise_m": 0.01, "pose_sensor_noise_deg": 1.0,
          "pose_sensor_latency_s": 0.1}
EXTERNAL = 1 << p.OdomFlag.EXTERNAL
REJECTED = 1 << p.OdomFlag.REJECTED


def _wrap(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


def line_errors(world: World, pose0: tuple[float, float, float], v: float, phi: float,
                t_s: float) -> tuple[float, float]:
    """(distance of block 1 from the commanded straight line, along-track error) after t_s of motion."""
    x0, y0, h0 = pose0
    direction = h0 + phi
    x, y, _ = (float(c) for c in world.plant.pose)
    dx, dy = x - x0, y - y0
    along = math.cos(direction) * dx + math.sin(direction) * dy
    cross = -math.sin(direction) * dx + math.cos(direction) * dy
    return abs(cross), along - v * t_s


def straight_run(duration_s: float, *, still_s: float = 20.0, **plant: float) -> dict[str, float]:
    world = World(load_plant_config().replace(**{**SENSOR, "motor_gain_error_std": 0.05, **plant}))
    try:
        host = SimHost(world)
        host.connect(telemetry_every_cycles=15)
        # The shape held while moving (the default paper controller lets 5 % gain error bend it into
        # hand-backs, which stop the motion and are another item of the issue).
        host.set_param("move_correct", 1)
        host.set_param("simultaneous", 1)
        host.run(still_s)  # the sensor's fixes average while the robot stands
        pose0 = tuple(float(c) for c in world.plant.pose)
        host.request(p.SetMotion(v_m_s=V_M_S, phi_rad=0.0, omega_rad_s=0.0))
        t0 = world.now_s()
        host.run(duration_s)
        cross, along = line_errors(world, pose0, V_M_S, 0.0, world.now_s() - t0)
        host.request(p.Stop())
        return {"cross_m": cross, "along_m": along, "sent": host.poses_sent,
                "refused": len(host.poses_refused), "faults": host.last_faults}
    finally:
        world.close()


def test_five_minute_straight_run_with_the_pose_sensor_ends_within_3_cm_of_the_line() -> None:
    r = straight_run(300.0)
    # Measured: 1.0 cm across, 0.2 cm along (seed 1); bench/pose_hold.py has the spread.
    assert r["cross_m"] <= 0.03, r
    assert abs(r["along_m"]) <= 0.03, r
    assert r["sent"] >= 5 * 300 and r["refused"] <= 5, r


def _connected(emulators: str | None = None, **plant: object) -> tuple[World, SimHost]:
    world = World(load_plant_config().replace(**plant), emulators=emulators)
    host = SimHost(world)
    host.connect(telemetry_every_cycles=1)
    host.run(1.0)
    return world, host


def test_external_pose_is_fused_at_its_time_refused_when_old_or_not_finite_and_gated() -> None:
    world, host = _connected(start_pose=(2.0, -1.0, 0.5))
    try:
        t = host.log.telemetry[-1].msg
        assert t.odom_flags & EXTERNAL == 0
        now_us = host.clock.firmware_us(world.now_s())
        # The first fix is taken whole: the estimate jumps to the localisation frame.
        host.request(p.ExternalPose(x_m=2.0, y_m=-1.0, heading_rad=0.5, time_us=now_us - 100_000))
        host.run(0.2)
        t = host.log.telemetry[-1].msg
        assert t.odom_flags & EXTERNAL
        assert math.hypot(t.odom_x_m - 2.0, t.odom_y_m + 1.0) < 1e-3
        assert abs(_wrap(t.odom_heading_rad - 0.5)) < 1e-3
        # Older than the history (7 cycles, 0.46 s), or later than now: refused, named.
        with pytest.raises(SimHostError, match="outside its limits"):
            host.request(p.ExternalPose(x_m=2.0, y_m=-1.0, heading_rad=0.5,
                                        time_us=host.clock.firmware_us(world.now_s()) - 1_000_000))
        with pytest.raises(SimHostError, match="outside its limits"):
            host.request(p.ExternalPose(x_m=2.0, y_m=-1.0, heading_rad=0.5,
                                        time_us=host.clock.firmware_us(world.now_s()) + 1_000_000))
        with pytest.raises(SimHostError, match="NaN or infinity"):
            host.request(p.ExternalPose(x_m=math.nan, y_m=-1.0, heading_rad=0.5,
                                        time_us=host.clock.firmware_us(world.now_s())))
        # An outlier 2 m off (past pose_gate_m) is heard and flagged, and moves nothing.
        before = host.log.telemetry[-1].msg
        host.request(p.ExternalPose(x_m=4.0, y_m=-1.0, heading_rad=0.5,
                                    time_us=host.clock.firmware_us(world.now_s())))
        host.run(0.2)
        t = host.log.telemetry[-1].msg
        assert t.odom_flags & REJECTED
        assert math.hypot(t.odom_x_m - before.odom_x_m, t.odom_y_m - before.odom_y_m) < 1e-3
        # A fix 1 cm off while standing is blended in, not taken whole (the filter averages).
        host.request(p.ExternalPose(x_m=2.01, y_m=-1.0, heading_rad=0.5,
                                    time_us=host.clock.firmware_us(world.now_s())))
        host.run(0.2)
        t = host.log.telemetry[-1].msg
        assert t.odom_flags & REJECTED == 0
        assert 2.0 < t.odom_x_m < 2.01
    finally:
        world.close()


def test_the_twin_forwards_its_sensor_and_the_estimate_joins_the_plant_frame() -> None:
    # Odometry starts at (0, 0, 0); the robot stands at (1.5, 0.7, -1.0) in the sensor's frame.
    world, host = _connected(**SENSOR, start_pose=(1.5, 0.7, -1.0))
    try:
        host.run(5.0)
        assert host.poses_sent >= 20
        t = host.log.telemetry[-1].msg
        x, y, h = (float(c) for c in world.plant.pose)
        assert math.hypot(t.odom_x_m - x, t.odom_y_m - y) < 0.01
        assert abs(_wrap(t.odom_heading_rad - h)) < math.radians(1.0)
        assert t.odom_flags & EXTERNAL
    finally:
        world.close()


def test_a_stalled_block1_wheel_the_chain_odometry_follows_the_plant_the_command_does_not() -> None:
    # Issue 9: a stalled wheel makes the robot leave the commanded line; an odometry that integrated
    # the command (or trusted block 1's own four wheels) would say it is still on it.
    world = World(load_plant_config().replace(start_theta_deg=(0.0, 0.0, 0.0)), emulators="python")
    try:
        host = SimHost(world)
        host.connect(telemetry_every_cycles=1)
        host.set_param("hold_kp", 0)   # open loop: the odometry itself is under test
        host.run(1.0)
        host.request(p.ResetPose(x_m=0.0, y_m=0.0, heading_rad=0.0))
        x0, y0, h0 = (float(c) for c in world.plant.pose)
        world.roboclaws.stalled.add((0, 1))  # block 1 wheel 2 (drives +x): controller 0x80, M2
        host.request(p.SetMotion(v_m_s=V_M_S, phi_rad=0.0, omega_rad_s=0.0))
        t0 = world.now_s()
        host.run(20.0)
        t_move = world.now_s() - t0
        t = host.log.telemetry[-1].msg
        x, y, h = (float(c) for c in world.plant.pose)
        c0, s0 = math.cos(h0), math.sin(h0)
        tx, ty = c0 * (x - x0) + s0 * (y - y0), -s0 * (x - x0) + c0 * (y - y0)
        odo_err = math.hypot(t.odom_x_m - tx, t.odom_y_m - ty)
        command_err = math.hypot(V_M_S * t_move - tx, ty)
        heading_err = abs(_wrap(t.odom_heading_rad - (h - h0)))
        assert command_err > 0.05, (tx, ty)        # the stall really moved the robot off the command
        assert odo_err < 0.2 * command_err, (odo_err, command_err)
        assert heading_err < math.radians(2.0)
    finally:
        world.close()


def test_a_stuck_hinge_encoder_is_named_and_a_clear_does_not_trust_it_again() -> None:
    world, host = _connected(emulators="python")
    try:
        world.encoders.stuck = {0: 0.0}  # hinge 1's encoder keeps saying 0 deg
        host.request(p.SetShape(theta_rad=(math.radians(40.0), 0.0, 0.0)))
        host.run(20.0, until=lambda: host.last_faults & (1 << p.FaultBit.HINGE1_DISAGREES) != 0)
        assert host.last_faults & (1 << p.FaultBit.HINGE1_DISAGREES), hex(host.last_faults)
        assert host.last_state == p.RobotState.FAULT
        with pytest.raises(SimHostError, match="FAULT or ESTOP"):
            host.request(p.ClearFault())
        host.run(0.5)
        assert host.last_state == p.RobotState.FAULT
    finally:
        world.close()


def _moving(shape_deg: tuple[float, float, float], v: float, phi: float, omega: float,
            emulators: str | None = None, **plant: object) -> tuple[World, SimHost]:
    """The robot in ``shape_deg`` (settled), then moving with (v, phi, omega)."""
    world, host = _connected(emulators=emulators, start_theta_deg=shape_deg, **plant)
    settled0 = host.settled_count
    host.request(p.SetShape(theta_rad=tuple(math.radians(x) for x in shape_deg)))
    host.run(20.0, until=lambda: host.settled_count > settled0)
    host.request(p.SetMotion(v_m_s=v, phi_rad=phi, omega_rad_s=omega))
    host.run(1.0)
    assert host.last_state == p.RobotState.LOCOMOTING
    return world, host


def test_an_encoder_stuck_during_a_move_is_named_and_a_clear_does_not_trust_it_again() -> None:
    # Issue 10: the cross-check ran only while reconfiguring. Moving with the shape held, the encoder of
    # hinge 2 keeps reporting 3 deg off: the feedback chases it, the wheels turn the hinge on and on
    # while the reading stays. Named within a few seconds, the wheels stop, and `clear` does not trust it.
    world, host = _moving((80.0, 22.0, 64.0), 0.05, 0.0, 0.0, emulators="python")
    disagrees = 1 << p.FaultBit.HINGE2_DISAGREES
    try:
        host.run(2.0)
        assert host.last_faults & disagrees == 0
        world.encoders.stuck = {1: math.degrees(float(world.plant.theta[1])) + 3.0}
        t0 = world.now_s()
        host.run(10.0, until=lambda: host.last_faults & disagrees != 0)
        assert host.last_faults & disagrees, hex(host.last_faults)
        assert world.now_s() - t0 < 5.0
        assert host.last_state == p.RobotState.FAULT
        with pytest.raises(SimHostError, match="FAULT or ESTOP"):
            host.request(p.ClearFault())
        host.run(0.5)
        assert host.last_state == p.RobotState.FAULT
    finally:
        world.close()


@pytest.mark.parametrize("plant", [
    {"motor_gain_error_std": 0.10},
    {"hinge_friction": 0.01},
    {"motor_gain_error_std": 0.10, "wheel_slip_std": 0.08, "motor_time_constant_s": 0.2,
     "wheel_speed_noise_std": 0.2},
], ids=["gain 10%", "friction x10", "gain 10% slip 8% tau 0.2 noise 0.2"])
def test_healthy_encoders_are_not_distrusted_while_moving_on_harsh_floors(plant: dict[str, float]) -> None:
    # The floor pulls the held chain and the feedback's answer shows as hinge rates in the wheels the
    # encoders never see: inside the allowance (bench/hinge_check_bench.py: worst 0.9 of it, long moves).
    mask = sum(1 << (p.FaultBit.HINGE1_DISAGREES + j) for j in range(3))
    for shape, (v, phi, omega) in (((45.0, 45.0, 180.0), (0.0, 0.0, 0.154)),
                                   ((0.0, 90.0, 180.0), (0.03, math.pi / 4, 0.05))):
        world, host = _moving(shape, v, phi, omega, **plant)
        try:
            host.run(12.0)
            assert host.last_faults & mask == 0, (shape, hex(host.last_faults))
            assert host.last_state == p.RobotState.LOCOMOTING
        finally:
            world.close()


def test_firmware_clock_maps_host_time_through_the_wrap_and_a_restart() -> None:
    clock = FirmwareClock(rate=2.0)
    with pytest.raises(LookupError):
        clock.firmware_us(0.0)
    # Firmware time = 2 host - 16 s; two frames arriving 3 ms and 1 ms (host) after their stamps.
    clock.observe(10.003, 4_000_000)
    clock.observe(10.501, 5_000_000)
    # The least delayed frame sets the offset; its 1 ms (2 ms of firmware time) stays in the answer.
    assert clock.firmware_us(11.0) == pytest.approx(5_998_000, abs=2)
    # Across the firmware's 32-bit wrap (at 4294.967296 s) the answer wraps with it.
    clock.observe(2147.001, 4_278_000_000)
    clock.observe(2157.001, 4_298_000_000 - (1 << 32))
    assert clock.firmware_us(2158.0) == pytest.approx(4_299_998_000 - (1 << 32), abs=2)
    # A restart (time back by less than half a wrap) starts afresh.
    clock.observe(3000.0, 100_000)
    assert clock.firmware_us(3000.5) == pytest.approx(1_100_000, abs=2)
    with pytest.raises(ValueError):
        FirmwareClock(rate=0.0)


def test_robot_send_pose_is_fused_and_bad_arguments_are_refused_on_the_host() -> None:
    with Robot.connect("sim", speed=10.0, keepalive_s=0.01) as robot:
        robot.status()
        with pytest.raises(InvalidArgument):
            robot.send_pose(math.nan, 0.0, 0.0)
        with pytest.raises(InvalidArgument):
            robot.send_pose(0.0, 0.0, 0.0, time_us=-1)
        robot.send_pose(0.4, -0.2, 0.3, taken_at=time.monotonic() - 0.005)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            t = robot.status()
            if "EXTERNAL" in t.odom_flags:
                break
        assert "EXTERNAL" in t.odom_flags, t.odom_flags
        assert t.pose is not None
        assert t.pose[0] == pytest.approx(0.4, abs=1e-3) and t.pose[1] == pytest.approx(-0.2, abs=1e-3)
