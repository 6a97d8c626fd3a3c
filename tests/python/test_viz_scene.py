"""The views' shared pieces: the blocks placed on the floor from the kinematic core, block 1's path,
and the command parser that stands between a view and ``Robot``."""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
import pytest

from htetro import native
from htetro.errors import InvalidArgument
from htetro.viz.commands import CommandRefused, Commands
from htetro.viz.scene import Geometry, Path, Tracker, place

PAPER_SHAPE_RAD = np.radians([35.0, 20.0, 90.0])


@pytest.mark.parametrize("geometry", [Geometry(), Geometry(0.3, (1, 1, 1)), Geometry(0.2, (-1, -1, 1))])
def test_blocks_are_the_cores_poses_carried_to_block_1s_pose(geometry: Geometry) -> None:
    pose = (0.4, -0.2, 0.7)
    pl = place(PAPER_SHAPE_RAD, pose, geometry)
    core = native.block_poses(PAPER_SHAPE_RAD, block_size_m=geometry.block_size_m,
                              hinge_sides=geometry.hinge_sides)
    np.testing.assert_allclose(pl.relative, core, atol=1e-7)
    np.testing.assert_allclose(pl.world[0], pose, atol=1e-9)
    # A rigid motion: distances between block centres and relative headings are kept.
    for i in range(4):
        for j in range(4):
            assert math.dist(pl.world[i][:2], pl.world[j][:2]) == pytest.approx(
                math.dist(core[i][:2], core[j][:2]), abs=1e-6)
    np.testing.assert_allclose(pl.world[:, 2] - pl.world[0, 2], core[:, 2] - core[0, 2], atol=1e-6)


def test_outlines_are_squares_that_meet_at_the_cores_hinge_points() -> None:
    geometry = Geometry()
    pl = place(PAPER_SHAPE_RAD, (1.0, 2.0, -0.4), geometry)
    outlines = pl.outlines(geometry.block_size_m)
    for corners, (x, y, _) in zip(outlines, pl.world, strict=True):
        sides = [math.dist(corners[k], corners[(k + 1) % 4]) for k in range(4)]
        assert sides == pytest.approx([geometry.block_size_m] * 4, abs=1e-9)
        assert np.mean(corners, axis=0) == pytest.approx([x, y], abs=1e-9)
    for k, hinge in enumerate(pl.hinges_world):  # hinge k joins blocks k and k+1 at a corner of each
        for block in (k, k + 1):
            assert min(math.dist(hinge, c) for c in outlines[block]) < 1e-5


def test_an_invalid_pose_keeps_the_last_one_and_angles_past_an_end_stop_are_drawn_at_it() -> None:
    tracker = Tracker()
    tracker.update([10.0, 20.0, 30.0], (0.5, 0.0, 0.0))
    pl = tracker.update([-3.0, 20.0, 190.0], None)
    assert not pl.pose_valid
    assert pl.block1_pose == (0.5, 0.0, 0.0)
    assert pl.drawn_theta_rad == pytest.approx((0.0, math.radians(20.0), math.pi))


def test_the_path_takes_a_point_per_step_and_hands_out_only_new_ones() -> None:
    path = Path(min_step_m=0.01, max_points=4)
    assert path.add(0.0, 0.0)
    assert not path.add(0.005, 0.0)  # under the step: odometry noise, not motion
    for k in range(1, 6):
        assert path.add(0.02 * k, 0.0)
    assert path.count == 6
    assert len(path.points()) == 4  # the oldest fell out
    points, nxt = path.since(5)
    assert points == [(pytest.approx(0.1), 0.0)] and nxt == 6
    assert path.since(6) == ([], 6)


class _RecordingRobot:
    """Stands in for Robot where only the parsing in front of it is tested: it records each call,
    and refuses like Robot does (InvalidArgument) where asked to."""

    def __init__(self, refuse: str | None = None) -> None:
        self.calls: list[tuple[str, tuple[Any, ...]]] = []
        self.refuse = refuse
        self.stopped = threading.Event()

    def _call(self, name: str, *args: Any) -> None:
        if name == self.refuse:
            raise InvalidArgument(f"{name}: refused for the test")
        self.calls.append((name, args))
        if name == "stop":
            self.stopped.set()

    def reconfigure(self, angles: list[float], wait: bool = True) -> None:
        self._call("reconfigure", angles, wait)

    def move(self, v: float, phi: float, omega: float, duration: float | None = None, *,
             wait: bool = True) -> None:
        assert duration is None or not wait  # a view never blocks on a timed move
        self._call("move", v, phi, omega)

    def stop(self) -> None:
        self._call("stop")

    def estop(self) -> None:
        self._call("estop")

    def clear(self) -> None:
        self._call("clear")

    def reset_pose(self, x: float, y: float, heading: float) -> None:
        self._call("reset_pose", x, y, heading)


@pytest.mark.parametrize("request_, why", [
    ("estop", "JSON object"),
    ({"command": "fly"}, "unknown command 'fly'"),
    ({}, "unknown command None"),
    ({"command": "shape"}, "three hinge angles"),
    ({"command": "shape", "angles_deg": [1, 2]}, "three hinge angles"),
    ({"command": "shape", "angles_deg": [1, 2, "3"]}, "must be a number"),
    ({"command": "shape", "angles_deg": [1, 2, True]}, "must be a number"),
    ({"command": "shape", "angles_deg": [1, 2, float("nan")]}, "finite"),
    ({"command": "move", "v": 0.1, "phi": 0}, "needs 'omega'"),
    ({"command": "move", "v": 10**400, "phi": 0, "omega": 0}, "too large"),
    ({"command": "move", "v": 0.1, "phi": 0, "omega": 0, "duration_s": -1}, "more than 0 and at most"),
])
def test_a_malformed_command_is_refused_before_it_reaches_the_robot(request_: Any, why: str) -> None:
    robot = _RecordingRobot()
    outcomes: list[str] = []
    cmds = Commands(robot, on_done=lambda req, outcome: outcomes.append(outcome))
    with pytest.raises(CommandRefused, match=why):
        cmds.run(request_)
    assert robot.calls == []
    # on_done hears of every command given as an object, and only of those
    assert len(outcomes) == (1 if isinstance(request_, dict) else 0)
    assert all(o.startswith("refused") for o in outcomes)


def test_commands_reach_the_robot_and_its_refusal_comes_back_as_the_reason() -> None:
    robot = _RecordingRobot(refuse="reset_pose")
    cmds = Commands(robot)
    assert cmds.run({"command": "shape", "angles_deg": [35, 20, 90]}) == {
        "ok": True, "command": "shape", "angles_deg": [35.0, 20.0, 90.0]}
    cmds.run({"command": "estop"})
    assert robot.calls == [("reconfigure", ([35.0, 20.0, 90.0], False)), ("estop", ())]
    with pytest.raises(CommandRefused, match="refused for the test"):
        cmds.run({"command": "reset_pose", "x": 1})


def test_a_timed_move_stops_by_itself_and_a_new_command_cancels_the_stop() -> None:
    robot = _RecordingRobot()
    cmds = Commands(robot)
    cmds.run({"command": "move", "v": 0.05, "phi": 0, "omega": 0, "duration_s": 0.05})
    assert robot.stopped.wait(5.0)
    assert robot.calls == [("move", (0.05, 0.0, 0.0)), ("stop", ())]
    robot.stopped.clear()
    cmds.run({"command": "move", "v": 0.05, "phi": 0, "omega": 0, "duration_s": 0.2})
    cmds.run({"command": "move", "v": 0.02, "phi": 0, "omega": 0})  # no duration: keeps moving
    assert not robot.stopped.wait(0.5)
    cmds.close()
