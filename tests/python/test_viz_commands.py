"""A view's commands (``htetro.viz.commands``) against a robot that records what it is told: timed
moves end on time whatever comes between (a shape, a refused shape, another timed move), absurd
durations are refused before anything moves, a stop never waits behind a slow move and is the last
word when the two cross, and an unexpected failure is told and logged, never lost."""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import pytest

from htetro.errors import InvalidArgument
from htetro.viz.commands import MAX_MOVE_S, CommandRefused, Commands


class RecordingRobot:
    """Records (time, command, args) of every call, like the robot's link would see them."""

    def __init__(self) -> None:
        self.calls: list[tuple[float, str, tuple[Any, ...]]] = []
        self.lock = threading.Lock()
        self.move_gate: threading.Event | None = None  # set: moves block until it is set
        self.refuse_shape = False
        self.fail_reset: Exception | None = None

    def _log(self, name: str, *args: Any) -> None:
        with self.lock:
            self.calls.append((time.monotonic(), name, args))

    def names(self) -> list[str]:
        with self.lock:
            return [c[1] for c in self.calls]

    def move(self, v: float, phi: float, omega: float, duration: float | None = None, *,
             wait: bool = True) -> None:
        assert duration is None or not wait  # a view never blocks on a timed move
        if self.move_gate is not None:
            self.move_gate.wait(10)
        self._log("move", v, phi, omega, duration)

    def reconfigure(self, angles: list[float], wait: bool = True) -> None:
        if self.refuse_shape:
            raise InvalidArgument("set_shape refused: COLLISION (the blocks would overlap)")
        self._log("shape", *angles)

    def stop(self) -> None:
        self._log("stop")

    def estop(self) -> None:
        self._log("estop")

    def clear(self) -> None:
        self._log("clear")

    def reset_pose(self, x: float, y: float, heading: float) -> None:
        if self.fail_reset is not None:
            raise self.fail_reset
        self._log("reset_pose", x, y, heading)


def wait_until(what: str, fn: Any, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not fn():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout_s:g} s")
        time.sleep(0.005)


@pytest.fixture
def robot() -> RecordingRobot:
    return RecordingRobot()


@pytest.fixture
def commands(robot: RecordingRobot) -> Any:
    c = Commands(robot)
    yield c
    c.close()


def move(duration_s: float | None = None, v: float = 0.05) -> dict[str, Any]:
    req: dict[str, Any] = {"command": "move", "v": v, "phi": 0, "omega": 0}
    if duration_s is not None:
        req["duration_s"] = duration_s
    return req


def test_a_timed_move_ends_on_time_though_a_shape_is_sent_during_it(robot: RecordingRobot,
                                                                      commands: Commands) -> None:
    start = time.monotonic()
    commands.run(move(0.3))
    commands.run({"command": "shape", "angles_deg": [30, 0, 0]})  # the robot morphs on the move
    wait_until("the stop at the move's end", lambda: "stop" in robot.names())
    stopped_at = next(t for t, name, _ in robot.calls if name == "stop")
    assert 0.28 <= stopped_at - start <= 10.0  # on time; the upper bound is only for a loaded machine
    assert robot.names() == ["move", "shape", "stop"]


def test_the_robot_is_told_the_duration_so_it_ends_the_move_if_the_host_dies(
        robot: RecordingRobot, commands: Commands) -> None:
    commands.run(move(0.3))
    commands.run(move(None))
    assert [c[2][3] for c in robot.calls if c[1] == "move"] == [0.3, None]


def test_a_refused_shape_leaves_the_timed_move_to_end_on_time(robot: RecordingRobot,
                                                             commands: Commands) -> None:
    commands.run(move(0.2))
    robot.refuse_shape = True
    with pytest.raises(CommandRefused, match="COLLISION"):
        commands.run({"command": "shape", "angles_deg": [180, 180, 180]})
    wait_until("the stop at the move's end", lambda: "stop" in robot.names())


def test_a_second_timed_move_is_not_cut_short_by_the_first_ones_timer(robot: RecordingRobot,
                                                                       commands: Commands) -> None:
    commands.run(move(0.2))
    time.sleep(0.1)
    second = time.monotonic()
    commands.run(move(0.6, v=0.03))
    time.sleep(0.35)  # past the first move's end
    assert robot.names() == ["move", "move"]  # the first timer stopped nothing
    wait_until("the second move's stop", lambda: "stop" in robot.names())
    stopped_at = next(t for t, name, _ in robot.calls if name == "stop")
    assert stopped_at - second >= 0.58
    time.sleep(0.2)
    assert robot.names().count("stop") == 1


def test_a_move_without_duration_ends_the_timed_one_and_runs_on(robot: RecordingRobot,
                                                                commands: Commands) -> None:
    commands.run(move(0.1))
    commands.run(move(None))
    time.sleep(0.3)
    assert robot.names() == ["move", "move"]


@pytest.mark.parametrize("duration", [1e308, 10**400, MAX_MOVE_S + 1, 0, -1, float("inf"), "10", True])
def test_an_absurd_duration_is_refused_in_one_line_and_nothing_moves(
        robot: RecordingRobot, commands: Commands, duration: Any) -> None:
    with pytest.raises(CommandRefused) as refused:
        commands.run(move(1.0) | {"duration_s": duration})
    assert "duration_s" in str(refused.value) and "\n" not in str(refused.value)
    assert robot.names() == []


def test_stop_does_not_wait_behind_a_slow_move_and_is_the_last_word(robot: RecordingRobot,
                                                                    commands: Commands) -> None:
    robot.move_gate = threading.Event()
    mover = threading.Thread(target=commands.run, args=(move(5.0),))
    mover.start()
    time.sleep(0.1)  # the move is on its way (its answer has not come)
    commands.run({"command": "stop"})
    assert robot.names() == ["stop"]  # done while the move is still on its way: not behind it
    robot.move_gate.set()  # the move's send returns after the stop went out
    mover.join(5)
    assert robot.names() == ["stop", "move", "stop"]  # stopped again: the link may have reordered
    time.sleep(0.1)
    assert robot.names()[-1] == "stop"


def test_estop_ends_a_timed_move_and_its_timer(robot: RecordingRobot, commands: Commands) -> None:
    commands.run(move(0.15))
    commands.run({"command": "estop"})
    time.sleep(0.3)
    assert robot.names() == ["move", "estop"]


def test_a_read_only_view_refuses_every_command(robot: RecordingRobot) -> None:
    c = Commands(robot, read_only=True)
    for req in (move(1.0), {"command": "stop"}, {"command": "shape", "angles_deg": [0, 0, 0]}):
        with pytest.raises(CommandRefused, match="read-only"):
            c.run(req)
    assert robot.names() == []


def test_an_unexpected_failure_is_told_logged_and_raised(robot: RecordingRobot,
                                                         caplog: pytest.LogCaptureFixture) -> None:
    told: list[tuple[str, str]] = []
    c = Commands(robot, on_done=lambda req, outcome: told.append((str(req["command"]), outcome)))
    robot.fail_reset = RuntimeError("a bug")
    with caplog.at_level(logging.ERROR, logger="htetro.viz"), pytest.raises(RuntimeError):
        c.run({"command": "reset_pose"})
    assert told == [("reset_pose", "failed: RuntimeError: a bug")]
    assert isinstance(c.error, RuntimeError) and "a bug" in caplog.text
