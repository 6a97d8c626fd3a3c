"""The urgent lane and timed moves on the simulated robot, through ``Robot`` (the code users run):
an e-stop does not wait behind a request in flight, that request is abandoned with a clear error and
nothing of it follows the e-stop on the wire; a timed move ends in the firmware with no host."""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Any

import pytest

from _support import require_sim_module
from htetro import _protocol as p
from htetro.errors import InvalidArgument, OutOfRangeError
from htetro.linkcore import FrameDecoder, RequestAborted

sim = require_sim_module()

from htetro import Robot  # noqa: E402
from htetro.sim.host import SimHost, SimHostError  # noqa: E402
from htetro.sim.world import World  # noqa: E402

SPEED = 10.0


class SwallowsSaves:
    """The simulated robot's port with every param_save lost on the way (a save that is never
    answered), recording the ids of the frames that did go out, in order."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.timeout = inner.timeout
        self._decoder = FrameDecoder()
        self.sent: list[int] = []
        self.swallow = False

    @property
    def in_waiting(self) -> int:
        return int(self.inner.in_waiting)

    def read(self, size: int = 1) -> bytes:
        return bytes(self.inner.read(size))

    def write(self, data: bytes) -> int:
        ids = [mid for _seq, mid, _pl in self._decoder.feed(data)]
        self.sent += ids
        if self.swallow and p.ParamSave.ID in ids:
            return len(data)
        return int(self.inner.write(data) or 0)

    def close(self) -> None:
        self.inner.close()


def test_an_estop_goes_out_past_an_unanswered_request_which_is_aborted() -> None:
    port = SwallowsSaves(sim.open_sim_port(speed=SPEED, timeout=0.05))
    robot = Robot.connect("sim", serial_port=port, speed=SPEED)
    try:
        robot.params["host_timeout_ms"] = 5000
        robot.move(0.05, 0.0, 0.0)
        port.swallow = True
        outcome: list[BaseException | None] = []

        def save() -> None:
            try:
                robot._session.request(p.ParamSave(), timeout_s=30.0)
                outcome.append(None)
            except BaseException as exc:  # the test looks at what it was
                outcome.append(exc)

        saver = threading.Thread(target=save)
        saver.start()
        while p.ParamSave.ID not in port.sent:
            time.sleep(0.005)
        done = threading.Event()

        def estop() -> None:
            robot.estop()
            done.set()

        estopper = threading.Thread(target=estop)
        estopper.start()
        # Before the urgent lane the e-stop queued behind the save's 30 s of retries.
        assert done.wait(10.0), "the e-stop waited behind the request in flight"
        saver.join(10.0)
        assert len(outcome) == 1 and isinstance(outcome[0], RequestAborted), outcome
        assert "e-stop" in str(outcome[0])
        # No copy of the abandoned save went out after the e-stop.
        after = port.sent[port.sent.index(p.EstopUrgent.ID):]
        assert p.ParamSave.ID not in after, port.sent
        t = robot.status()
        assert t.state == "ESTOP" and not any(t.wheel_cmd_qpps), t
        port.swallow = False
        robot.params.save()  # the main lane works on after the abort
    finally:
        robot.close()


def test_a_stop_goes_out_past_an_unanswered_request_too() -> None:
    port = SwallowsSaves(sim.open_sim_port(speed=SPEED, timeout=0.05))
    robot = Robot.connect("sim", serial_port=port, speed=SPEED)
    try:
        robot.params["host_timeout_ms"] = 5000
        robot.move(0.05, 0.0, 0.0)
        port.swallow = True
        outcome: list[BaseException] = []

        def save() -> None:
            try:
                robot.params.save()
            except BaseException as exc:  # the test looks at what it was
                outcome.append(exc)

        saver = threading.Thread(target=save)
        saver.start()
        while p.ParamSave.ID not in port.sent:
            time.sleep(0.005)
        robot.stop()  # before the urgent lane: behind the save's 2 s of retries, then its own
        saver.join(10)
        assert outcome and isinstance(outcome[0], RequestAborted)
        t = robot.status()
        assert t.state == "IDLE" and not any(t.wheel_cmd_qpps), t
    finally:
        robot.close()


def _host(**params: float) -> SimHost:
    world = World()
    host = SimHost(world)
    host.connect(telemetry_every_cycles=1)
    for name, value in params.items():
        host.set_param(name, value)
    host.run(1.0)
    return host


def test_a_timed_move_stops_in_the_firmware_at_its_end_with_the_host_gone() -> None:
    host = _host(host_timeout_ms=5000)  # the failsafe far away: only the move's own end stops it
    world = host.world
    host.request(p.SetMotion(v_m_s=0.05, phi_rad=0.0, omega_rad_s=0.0, duration_ms=400))
    t0 = world.now_s()
    world.run_until(t0 + 0.3)  # no heartbeat, no stop: the host is gone
    assert host.core.take_output() == b""
    samples = host.log.telemetry
    assert samples[-1].msg.state == p.RobotState.LOCOMOTING and any(samples[-1].msg.wheel_cmd_qpps)
    world.run_until(t0 + 0.6)
    last = host.log.telemetry[-1].msg
    assert last.state == p.RobotState.IDLE and not any(last.wheel_cmd_qpps)
    ended = [e for _, e in host.log.events if e.code == p.EventCode.MOTION_ENDED]
    assert [e.arg0 for e in ended] == [400]
    assert not any(e.code == p.EventCode.HOST_TIMEOUT for _, e in host.log.events)
    stopped_at = next(s.t_s for s in host.log.telemetry if s.t_s > t0 and s.msg.state == p.RobotState.IDLE)
    assert 0.4 <= stopped_at - t0 <= 0.4 + 0.1


def test_the_firmware_refuses_an_absurd_duration_and_nothing_moves() -> None:
    host = _host()
    with pytest.raises(SimHostError, match="set_motion refused"):
        host.request(p.SetMotion(v_m_s=0.05, phi_rad=0.0, omega_rad_s=0.0, duration_ms=1_800_001))
    host.run(0.2)
    assert host.last_state == p.RobotState.IDLE


def test_robot_move_refuses_an_absurd_duration_in_one_line_before_sending() -> None:
    with Robot.connect("sim", speed=SPEED) as robot:
        for bad in (1e308, 1801.0, -1.0, float("nan")):
            with pytest.raises(InvalidArgument) as info:
                robot.move(0.05, 0.0, 0.0, duration=bad)
            assert "\n" not in str(info.value) and "duration" in str(info.value)
        assert robot.status().state == "IDLE"


def test_a_timed_move_survives_a_shape_sent_meanwhile() -> None:
    # Issue 18: a timed move never ended if a shape was sent during it (the host's timer was
    # cancelled). The end is the firmware's now: a new shape does not take it away.
    host = _host(host_timeout_ms=5000)
    host.request(p.SetMotion(v_m_s=0.03, phi_rad=0.0, omega_rad_s=0.0, duration_ms=500))
    host.run(0.2)
    with contextlib.suppress(SimHostError):  # refused while moving is fine too: the move must end
        host.request(p.SetShape(theta_rad=(0.0, 0.0, 0.1)))
    host.run(1.5)
    assert host.last_state in (p.RobotState.IDLE, p.RobotState.RECONFIGURING)
    last = host.log.telemetry[-1].msg
    assert last.block1_twist_cmd == pytest.approx((0.0, 0.0, 0.0))
    assert any(e.code == p.EventCode.MOTION_ENDED for _, e in host.log.events)


def test_out_of_range_is_the_nack_the_robot_raises() -> None:
    with Robot.connect("sim", speed=SPEED) as robot, pytest.raises(OutOfRangeError):
        robot._session.request(p.SetMotion(v_m_s=0.0, duration_ms=2_000_000))


# ---- issue 18 item 5: threads that fail loudly ----


def test_a_failing_event_callback_is_logged_removed_and_raised_to_the_next_wait(
        caplog: pytest.LogCaptureFixture) -> None:
    from htetro.errors import CallbackFailed

    with Robot.connect("sim", speed=SPEED) as robot:
        calls: list[str] = []
        good: list[str] = []

        def bad(e: Any) -> None:
            calls.append(e.code)
            raise ValueError("a bug in the user's callback")

        robot.on_event(bad)
        robot.on_event(lambda e: good.append(e.code))
        with caplog.at_level("ERROR", logger="htetro.events"):
            robot.estop()
            deadline = time.monotonic() + 10
            while not calls and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.1)
            with pytest.raises(CallbackFailed, match="a bug in the user's callback"):
                robot.status()
        assert any("on_event callback" in r.getMessage() and r.exc_info for r in caplog.records)
        robot.status()  # said once: the robot goes on
        robot.clear()
        deadline = time.monotonic() + 10
        while "FAULTS_CLEARED" not in good and time.monotonic() < deadline:
            time.sleep(0.01)
        assert "FAULTS_CLEARED" in good  # the other callback still runs
        assert "FAULTS_CLEARED" not in calls  # the failed one was removed


def test_a_failing_link_listener_is_logged_and_stops_every_later_request(
        caplog: pytest.LogCaptureFixture) -> None:
    from htetro.errors import PortError

    with Robot.connect("sim", speed=SPEED) as robot:
        link = robot._session.link

        def broken(msg: p.Message) -> None:
            raise RuntimeError("listener bug")

        with caplog.at_level("ERROR", logger="htetro.link"):
            link.add_listener(broken)
            deadline = time.monotonic() + 10
            while link.listener_error is None and time.monotonic() < deadline:
                time.sleep(0.01)
        assert any("listener" in r.getMessage() and r.exc_info for r in caplog.records)
        with pytest.raises(PortError, match="listener bug"):
            robot.ping()
        with pytest.raises(PortError, match="listener bug"):
            robot.status()
