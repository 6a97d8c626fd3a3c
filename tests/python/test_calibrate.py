"""``htetro calibrate hinges --here A B C``: the encoder zeros from the robot placed at known angles, checked
against the simulated plant's truth (offset and reversed encoders, a folded robot)."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from typing import Any

import pytest

from _support import require, sim_available
from htetro import Robot
from htetro import _calibrate as cal
from htetro.cli import SIMULATED_NOTE, main

SIM = ["--port", "sim", "--sim-speed", "10"]
needs_sim = require(sim_available(), "the simulated robot cannot start")


def test_the_zero_makes_the_raw_count_read_the_placed_angle() -> None:
    # The firmware: angle = dir * (raw - zero) steps. Raw 50 with zero 20 reads 30 deg (cpr 360).
    for direction in (1, -1):
        for cpr in (360, 4096):
            step = 360.0 / cpr
            raw, zero = 50, 20
            reading = ((direction * (raw - zero)) % cpr) * step
            new = cal.zero_for(reading, 12.0, zero, direction, cpr)
            assert ((direction * (raw - new)) % cpr) * step == pytest.approx(12.0, abs=step)


def _robot(**plant: Any) -> Iterator[tuple[Any, Any]]:
    from htetro.sim.config import load_plant_config
    from htetro.sim.port import SimSerialPort

    port = SimSerialPort(cfg=load_plant_config(seed=1).replace(**plant), speed=10.0, timeout=0.05)
    robot = Robot.connect("sim", serial_port=port, speed=10.0)
    try:
        yield robot, port.world
    finally:
        robot.close()


@needs_sim
@pytest.mark.parametrize(("zeros", "dirs", "placed", "then"), [
    ((40, 300, 17), (1, 1, 1), (20.0, 45.0, 70.0), (90.0, 90.0, 90.0)),
    ((200, 5, 355), (-1, 1, -1), (90.0, 180.0, 90.0), (80.0, 160.0, 80.0)),   # reversed, folded (Z)
], ids=["offset", "reversed-folded"])
def test_here_zeros_make_the_shapes_right_in_the_plants_truth(
        zeros: tuple[int, int, int], dirs: tuple[int, int, int], placed: tuple[float, float, float],
        then: tuple[float, float, float]) -> None:
    for robot, world in _robot(encoder_zero_counts=zeros, encoder_direction=dirs, start_theta_deg=placed):
        for j, d in enumerate(dirs):
            robot.params.set(f"enc{j + 1}_dir", d)   # the direction is known (cabling); the zero is not
        for _ in range(5):
            robot.status()
        robot.clear()   # the new directions restarted the readings (HINGEn_STALE latched meanwhile)
        before = robot.status().theta_deg
        assert max(abs(before[j] - placed[j]) for j in range(3)) > 5.0    # wrong before
        found = cal.zeros_here(robot, placed)
        changes = cal.proposed(found)
        assert set(changes) == {f"enc{j + 1}_zero" for j in range(3)}
        assert changes == {f"enc{j + 1}_zero": zeros[j] for j in range(3)}   # the plant's own offsets
        assert cal.apply(robot, changes) == sorted(changes)
        robot.status()
        after = robot.status().theta_deg
        assert max(abs(after[j] - placed[j]) for j in range(3)) <= 1.0
        assert cal.proposed(cal.zeros_here(robot, placed)) == {}    # a second run changes nothing
        robot.reconfigure(then, timeout=60.0)
        truth = [math.degrees(float(t)) for t in world.plant.theta]
        assert max(abs(truth[j] - then[j]) for j in range(3)) < 2.0, truth


@needs_sim
def test_cli_here_on_a_calibrated_robot_proposes_nothing(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*SIM, "--json", "calibrate", "hinges", "--here", "0", "0", "0"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["proposed"] == {} and not out["applied"] and len(out["hinges"]) == 3


@needs_sim
@pytest.mark.parametrize(("argv", "says"), [
    (["calibrate", "hinges"], "usage: htetro calibrate hinges --here"),
    (["calibrate", "hinges", "--here", "0", "0", "400"], "outside"),
])
def test_cli_calibrate_refuses_with_one_line(argv: list[str], says: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*SIM, *argv]) == 1
    err = capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if ln != SIMULATED_NOTE]
    assert "Traceback" not in err and says in err and len(lines) == 1
