"""Block-1 wheel odometry on the digital twin: the firmware's pose estimate against the plant's true pose.

The plant (htetro.sim) moves the robot from the wheel speeds the emulated Roboclaws receive, with the
per-motor gain errors, speed noise and slip of host/htetro/data/plant.toml; the firmware only sees the
speeds the Roboclaws measure. Figures with the default plant and seed (measured when this was
written): the paper's straight line [80,22,64] V=0.045 phi=-pi/4 for 10 s ends 8.8 mm off after
0.44 m (2.0 %), heading 1.0 deg off; the turn [45,45,180] omega=0.154 for 10 s (88 deg) ends 3.2 mm
and 1.3 deg off. Seeds 1..5 stay within 12.3 mm (2.8 %) and 2.5 deg. The bounds below leave about
3x margin over the default figures: 4 % of the distance plus 1 cm, and 4 deg.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from _support import import_or_skip, require, skip_unless_strict
from htetro import _protocol as p

sim = import_or_skip("htetro.sim", "the simulated robot (htetro.sim) is not available")

try:
    from htetro.sim import open_sim_port

    _probe = open_sim_port(speed=None, timeout=0.01)
    _probe.close()
except Exception as exc:  # the native library is not built
    skip_unless_strict(f"the simulated robot cannot start: {exc}", module=True)

from htetro import Robot  # noqa: E402
from htetro.sim.config import load_plant_config  # noqa: E402
from htetro.sim.host import SimHost  # noqa: E402
from htetro.sim.world import World  # noqa: E402

POSITION_FRACTION = 0.04  # of the distance block 1 travelled
POSITION_FLOOR_M = 0.01
HEADING_BOUND_RAD = math.radians(4.0)
VALID = 1 << p.OdomFlag.VALID
GAP = 1 << p.OdomFlag.GAP


@dataclass
class Run:
    travelled_m: float          # path length of block 1's true centre while moving
    final_error_m: float        # odometry vs truth after the stop
    final_heading_error_rad: float
    worst_error_m: float        # over every valid telemetry frame while moving
    worst_heading_error_rad: float
    flags_after_reset: set[int]
    turned_rad: float           # true heading change


def _wrap(a: float) -> float:
    return math.remainder(a, 2 * math.pi)


def drive(shape_deg: tuple[float, float, float], v: float, phi: float, omega: float,
          duration_s: float, *, avr: bool = False) -> Run:
    """Settle at the shape, reset the pose, move, stop; compare the telemetry pose with the plant."""
    world = World(load_plant_config().replace(start_theta_deg=shape_deg), avr=avr)
    try:
        host = SimHost(world)
        host.connect(telemetry_every_cycles=1)
        host.run(1.0)
        settled = host.settled_count
        host.request(p.SetShape(theta_rad=tuple(math.radians(a) for a in shape_deg)))
        host.run(30.0, until=lambda: host.settled_count > settled)
        assert host.settled_count > settled, "the shape did not settle"
        host.request(p.ResetPose(x_m=0.0, y_m=0.0, heading_rad=0.0))
        # The odometry frame is block 1's true pose at the reset.
        x0, y0, h0 = (float(v) for v in world.plant.pose)
        c0, s0 = math.cos(h0), math.sin(h0)

        def truth() -> tuple[float, float, float]:
            x, y, h = (float(v) for v in world.plant.pose)
            return (c0 * (x - x0) + s0 * (y - y0), -s0 * (x - x0) + c0 * (y - y0), h - h0)

        first = len(host.log.telemetry)
        seen = [first]
        worst = [0.0, 0.0]
        travelled = [0.0]
        last_xy = [world.plant.pose[:2].copy()]

        def watch() -> None:  # after every plant step
            xy = world.plant.pose[:2].copy()
            travelled[0] += float(np.hypot(*(xy - last_xy[0])))
            last_xy[0] = xy
            if len(host.log.telemetry) == seen[0]:
                return
            seen[0] = len(host.log.telemetry)
            m = host.log.telemetry[-1].msg
            if m.odom_flags & VALID:
                tx, ty, th = truth()
                worst[0] = max(worst[0], math.hypot(m.odom_x_m - tx, m.odom_y_m - ty))
                worst[1] = max(worst[1], abs(_wrap(m.odom_heading_rad - th)))

        world.step_hooks.append(watch)
        host.request(p.SetMotion(v_m_s=v, phi_rad=phi, omega_rad_s=omega))
        host.run(duration_s)
        host.request(p.Stop())
        host.run(0.5)
        world.step_hooks.remove(watch)
        m = host.log.telemetry[-1].msg
        tx, ty, th = truth()
        return Run(
            travelled_m=travelled[0],
            final_error_m=math.hypot(m.odom_x_m - tx, m.odom_y_m - ty),
            final_heading_error_rad=abs(_wrap(m.odom_heading_rad - th)),
            worst_error_m=worst[0],
            worst_heading_error_rad=worst[1],
            flags_after_reset={s.msg.odom_flags for s in host.log.telemetry[first + 2:]},
            turned_rad=th,
        )
    finally:
        world.close()


def check(run: Run) -> None:
    bound_m = POSITION_FRACTION * run.travelled_m + POSITION_FLOOR_M
    assert run.flags_after_reset == {VALID}, "odometry skipped cycles on a healthy bus"
    assert run.final_error_m <= bound_m
    assert run.worst_error_m <= bound_m
    assert run.final_heading_error_rad <= HEADING_BOUND_RAD
    assert run.worst_heading_error_rad <= HEADING_BOUND_RAD


def test_the_papers_straight_line_is_tracked_within_a_few_percent() -> None:
    run = drive((80.0, 22.0, 64.0), 0.045, -math.pi / 4, 0.0, 10.0)
    assert run.travelled_m == pytest.approx(0.45, abs=0.03)  # the plant really moved
    check(run)


def test_the_papers_turn_is_tracked_within_a_few_degrees() -> None:
    run = drive((45.0, 45.0, 180.0), 0.0, 0.0, 0.154, 10.0)
    assert run.turned_rad == pytest.approx(1.54, abs=0.1)
    check(run)


def _avr_ready() -> bool:
    from htetro.sim.avr_fut import default_elf_path, simavr_available

    return bool(simavr_available()) and default_elf_path().exists()


@require(_avr_ready(), "simavr harness or build/avr/firmware.elf not built")
def test_the_avr_binary_tracks_the_straight_line_too() -> None:
    # The same float code compiled by avr-gcc (32-bit double, avr-libc sinf/cosf), 5 s of the line.
    run = drive((80.0, 22.0, 64.0), 0.045, -math.pi / 4, 0.0, 5.0, avr=True)
    assert run.travelled_m == pytest.approx(0.225, abs=0.02)
    check(run)


# ------------------------------------------------------------------------- Robot end to end

SPEED = 10.0  # simulated seconds per wall second
KEEPALIVE_S = 0.1 / SPEED


@pytest.fixture
def robot() -> Iterator[Robot]:
    r = Robot.connect("sim", speed=SPEED, keepalive_s=KEEPALIVE_S)
    r.params["host_timeout_ms"] = 5000  # room for a starved keepalive thread on a busy machine
    try:
        yield r
    finally:
        r.close()


def fresh_pose(robot: Robot) -> tuple[float, float, float]:
    """The pose of a telemetry frame sent after this call (two frames: the first may predate it)."""
    robot.status()
    pose = robot.status().pose
    assert pose is not None, "odometry invalid on a healthy simulated robot"
    return pose


def test_robot_pose_moves_with_the_robot_and_resets(robot: Robot) -> None:
    start = fresh_pose(robot)
    robot.move(0.05, 0.0, 0.0, duration=4.0)  # 4 seconds of the robot's clock along block 1's x
    time.sleep(0.05)
    x, y, heading = fresh_pose(robot)
    assert x - start[0] == pytest.approx(0.2, abs=0.03)
    assert abs(y - start[1]) < 0.02
    assert abs(_wrap(heading - start[2])) < math.radians(4)
    assert robot.pose is not None

    robot.reset_pose(1.0, -2.0, math.pi / 2)
    x, y, heading = fresh_pose(robot)
    assert (x, y, heading) == pytest.approx((1.0, -2.0, math.pi / 2), abs=1e-4)

    robot.reset_pose()  # defaults: the origin
    assert fresh_pose(robot) == pytest.approx((0.0, 0.0, 0.0), abs=1e-4)


def test_reset_pose_refuses_non_finite_values(robot: Robot) -> None:
    from htetro.errors import InvalidArgument

    with pytest.raises(InvalidArgument):
        robot.reset_pose(math.nan, 0.0, 0.0)
    with pytest.raises(InvalidArgument):
        robot.reset_pose(0.0, 0.0, math.inf)


# ------------------------------------------------------------------------- command line

CLI_SIM = ["--port", "sim", "--sim-speed", "10"]


def test_cli_status_prints_the_pose_line(capsys: pytest.CaptureFixture[str]) -> None:
    from htetro.cli import main

    assert main([*CLI_SIM, "status"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("pose")]
    assert len(lines) == 1
    assert "x 0.000 m" in lines[0] and "heading 0.0 deg" in lines[0]


def test_cli_reset_pose_acks_with_and_without_values(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from htetro.cli import main

    assert main([*CLI_SIM, "--json", "reset-pose", "1.5", "-2", "0.25"]) == 0
    out = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert out["ok"] is True and out["pose"] == [1.5, -2.0, 0.25]
    assert main([*CLI_SIM, "reset-pose"]) == 0
    assert "reset_pose: ok" in capsys.readouterr().out
    with pytest.raises(SystemExit) as refused:  # a usage error, refused before connecting
        main([*CLI_SIM, "reset-pose", "nan", "0", "0"])
    assert refused.value.code == 2


def test_an_unplugged_block1_roboclaw_stops_integration_and_leaves_a_gap() -> None:
    world = World(load_plant_config())
    try:
        host = SimHost(world)
        host.connect(telemetry_every_cycles=1)
        host.run(1.0)
        host.request(p.ResetPose(x_m=0.0, y_m=0.0, heading_rad=0.0))
        host.run(0.3)
        assert host.log.telemetry[-1].msg.odom_flags == VALID
        world.roboclaws.silent.add(0x81)  # block 1's wheels 3 and 4
        n = len(host.log.telemetry)
        host.run(1.0)
        after = [s.msg for s in host.log.telemetry[n:]]
        assert after[-1].odom_flags & VALID == 0
        assert after[-1].odom_flags & GAP
        # Skipped cycles hold the pose: every invalid frame reports the same one.
        held = {(m.odom_x_m, m.odom_y_m, m.odom_heading_rad) for m in after if not m.odom_flags & VALID}
        assert len(held) == 1
        world.roboclaws.silent.clear()
        host.run(0.5)
        host.request(p.ClearFault())
        host.run(0.5)
        assert host.log.telemetry[-1].msg.odom_flags == VALID | GAP  # tracking again, the gap remembered
        host.request(p.ResetPose(x_m=0.0, y_m=0.0, heading_rad=0.0))
        host.run(0.2)
        assert host.log.telemetry[-1].msg.odom_flags == VALID
    finally:
        world.close()
