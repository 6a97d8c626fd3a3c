"""``Robot`` under faults, against the simulated robot: a path refused between cycles, a stop that is
lost, callbacks that send commands, the keepalive period, numbers that do not fit the wire, and a
firmware restart seen only from an unsolicited hello."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from _support import require_sim_module
from htetro import _protocol as p
from htetro._link import FrameDecoder
from htetro.errors import CollisionError, InvalidArgument

sim = require_sim_module()

from htetro import Robot, cli  # noqa: E402
from htetro.errors import StopFailed  # noqa: E402

SPEED = 10.0


@pytest.fixture
def robot() -> Iterator[Robot]:
    r = Robot.connect("sim", speed=SPEED)
    r.params["host_timeout_ms"] = 5000  # room for a starved keepalive on a busy machine
    try:
        yield r
    finally:
        r.close()


# ---- item 5: a path refused between cycles raises CollisionError at once ----


def test_a_path_refused_between_cycles_raises_collision_error_at_once(robot: Robot) -> None:
    # From [45,45,180] the target [90,180,90] is clear, the straight way to it is not; the firmware
    # acks the shape and finds that out while checking the path between control cycles. (The
    # paper's controller, straight line in angle space; the fast one would plan a detour.)
    robot.params["controller"] = 0
    robot.params["simultaneous"] = True
    robot.reconfigure([45, 45, 180], timeout=120)
    t0 = time.monotonic()
    with pytest.raises(CollisionError):
        robot.reconfigure([90, 180, 90], timeout=60)
    assert time.monotonic() - t0 < 10.0  # not the 60 s timeout
    assert any(e.code == "SHAPE_REFUSED" for e in robot.events())


# ---- item 6: a failed stop is not swallowed; the keepalive does not keep a deaf robot alive ----


class DeafToStop:
    """The simulated robot's port, with every stop the host sends lost on the way."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.timeout = inner.timeout
        self._decoder = FrameDecoder()
        self.lost_stops = 0
        self.lose_stops = False

    @property
    def in_waiting(self) -> int:
        return int(self.inner.in_waiting)

    def read(self, size: int = 1) -> bytes:
        return bytes(self.inner.read(size))

    def write(self, data: bytes) -> int:
        frames = self._decoder.feed(data)
        if self.lose_stops and any(mid in (p.MsgId.STOP, p.MsgId.STOP_URGENT) for _seq, mid, _pl in frames):
            self.lost_stops += 1
            return len(data)
        return int(self.inner.write(data) or 0)

    def close(self) -> None:
        self.inner.close()


def _deaf_robot() -> tuple[Robot, DeafToStop]:
    port = DeafToStop(sim.open_sim_port(speed=SPEED, timeout=0.05))
    r = Robot.connect("sim", serial_port=port, speed=SPEED)
    r.params["host_timeout_ms"] = 500
    port.lose_stops = True
    return r, port


def test_a_timed_move_ends_in_the_firmware_though_every_stop_is_lost() -> None:
    r, port = _deaf_robot()
    try:
        r.move(0.05, 0.0, 0.0, duration=0.5)  # returns: the firmware said it ended the move
        assert port.lost_stops == 0  # no stop was needed
        assert any(e.code == "MOTION_ENDED" and e.arg0 == 500 for e in r.events()), r.events()
        t = r.status()
        assert t.state == "IDLE" and not any(t.wheel_cmd_qpps), t
    finally:
        r.close()


def test_a_stop_that_is_lost_raises_and_the_failsafe_stops_the_robot() -> None:
    r, port = _deaf_robot()
    try:
        r.move(0.05, 0.0, 0.0)
        with pytest.raises(StopFailed, match="may still be moving"):
            r.stop()
        assert port.lost_stops >= 2  # it was retried
        # The keepalive is held after the failed stop: the firmware's host timeout (500 ms of
        # simulated time) stops the wheels although the host is still connected.
        deadline = time.monotonic() + 10.0
        t = r.status()
        while time.monotonic() < deadline and (t.state == "LOCOMOTING" or any(t.wheel_cmd_qpps)):
            t = r.status()
        assert t.state != "LOCOMOTING" and not any(t.wheel_cmd_qpps), t
        assert "HOST_TIMEOUT" in t.faults or any(e.code == "HOST_TIMEOUT" for e in r.events())
    finally:
        r.close()


def test_the_cli_exits_non_zero_saying_the_robot_may_still_be_moving(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    r, _port = _deaf_robot()
    monkeypatch.setattr(cli, "_connect", lambda args: r)
    try:
        r.move(0.05, 0.0, 0.0)
        assert cli.main(["--port", "sim", "stop"]) == 1
        err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
        assert len(err) == 1 and "may still be moving" in err[0], err
    finally:
        r.close()


# ---- item 11: callbacks on their own thread; keepalive from host_timeout_ms ----


def test_an_event_callback_can_send_a_command(robot: Robot) -> None:
    answered = threading.Event()
    got: dict[str, Any] = {}

    def on_event(e: Any) -> None:
        if e.code == "STATE_CHANGED" and "value" not in got:
            got["value"] = robot.params["settle_ms"]  # a request, answered through the reader
            got["thread"] = threading.current_thread().name
            answered.set()

    robot.on_event(on_event)
    robot.estop()
    assert answered.wait(10.0), "the callback's request never got its answer"
    assert got["value"] == robot.params["settle_ms"]
    assert got["thread"] == "htetro-events"
    robot.clear()


def test_the_keepalive_period_follows_host_timeout_ms() -> None:
    r = Robot.connect("sim", speed=SPEED)
    try:
        assert r.keepalive_s == pytest.approx(0.5 / 4 / SPEED)  # the firmware's default 500 ms
        r.params["host_timeout_ms"] = 400
        assert r.keepalive_s == pytest.approx(0.4 / 4 / SPEED)
        r.params["host_timeout_ms"] = 2000
        assert r.keepalive_s == pytest.approx(2.0 / 4 / SPEED)
    finally:
        r.close()


def test_an_explicit_keepalive_period_is_kept() -> None:
    r = Robot.connect("sim", speed=SPEED, keepalive_s=0.01)
    try:
        r.params["host_timeout_ms"] = 3000
        assert r.keepalive_s == 0.01
    finally:
        r.close()


# ---- numbers that do not fit the wire are refused before sending ----


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 1e39, 1e300, -1e39])
def test_numbers_that_do_not_fit_the_wire_are_refused_before_sending(robot: Robot, bad: float) -> None:
    sent = robot.link_stats.tx_frames
    with pytest.raises(InvalidArgument):
        robot.move(bad, 0.0, 0.0)
    with pytest.raises(InvalidArgument):
        robot.reset_pose(0.0, bad, 0.0)
    with pytest.raises(InvalidArgument):
        robot.reconfigure([bad, 20, 90])
    with pytest.raises(InvalidArgument):
        robot.params["settle_band_rad"] = bad
    with pytest.raises(InvalidArgument):
        robot.move(0.0, 0.0, 0.0, duration=abs(bad) if bad == bad else bad)  # beyond 1e7 s, or NaN
    with pytest.raises(InvalidArgument):
        robot.status(timeout=-abs(bad))
    with pytest.raises(InvalidArgument):
        robot.reconfigure([35, 20, 90], timeout=abs(bad) if bad == bad else bad)
    # only heartbeats went out meanwhile
    assert robot.link_stats.tx_frames - sent < 20


# ---- item 3 on the robot: only an unsolicited hello is a restart ----


def test_hellos_that_answer_requests_are_never_counted_as_restarts(robot: Robot) -> None:
    # hello + subscribe + stop: 3 requests a turn, so 256 turns put a hello on every seq value
    for _ in range(256):
        robot.refresh_info()
        robot.stop()
    assert robot.resets_seen == 0


def test_a_firmware_restart_is_counted_once_and_the_session_reopened() -> None:
    port = sim.open_sim_port(speed=SPEED, timeout=0.05)
    r = Robot.connect("sim", serial_port=port, speed=SPEED)
    try:
        port.world.fut.reset("external")
        deadline = time.monotonic() + 20.0
        while r.resets_seen == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert r.resets_seen == 1
        while r.info.reset_cause != "EXTERNAL" and time.monotonic() < deadline:
            time.sleep(0.05)
        assert r.info.reset_cause == "EXTERNAL"  # the keepalive said hello again
        first = r.status(timeout=5.0)
        assert r.status(timeout=5.0).cycle > first.cycle  # and subscribed again
    finally:
        r.close()
