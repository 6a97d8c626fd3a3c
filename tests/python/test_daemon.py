"""``htetro daemon`` (issue 18 item 1): several clients on one robot at once through
``Robot.connect("daemon://...")``; an e-stop from one while another floods; tokens; the address
rules; the stop when the client that commanded a motion goes away."""

from __future__ import annotations

import io
import itertools
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from _support import ROOT, require_sim_module
from htetro import _protocol as p
from htetro.errors import BusyError, PortError, RequestAborted

sim = require_sim_module()

from htetro import Robot  # noqa: E402
from htetro._daemon import Daemon, DaemonError, check_listen  # noqa: E402
from htetro.cli import SIMULATED_NOTE  # noqa: E402

SPEED = 5.0


@pytest.fixture
def served() -> Iterator[tuple[Daemon, str, io.StringIO]]:
    robot = Robot.connect("sim", speed=SPEED)
    log = io.StringIO()
    daemon = Daemon(robot, ("127.0.0.1", 0), log=log).start()
    try:
        yield daemon, f"daemon://127.0.0.1:{daemon.address[1]}", log
    finally:
        daemon.close()
        robot.close()


def test_several_clients_share_telemetry_and_events_and_each_command_names_its_client(
        served: tuple[Daemon, str, io.StringIO]) -> None:
    daemon, url, log = served
    a = Robot.connect(url + "?client=alpha")
    b = Robot.connect(url + "?client=beta")
    c = Robot.connect(url, telemetry_period_cycles=3)
    try:
        assert a.info.param_count == b.info.param_count == c.info.param_count > 0
        assert len(daemon.clients()) == 3
        cycles = [t.cycle for _, t in zip(range(4), c.telemetry(), strict=False)]
        assert all(later - earlier == 3 for earlier, later in itertools.pairwise(cycles))
        a.move(0.05, 0.0, 0.0, duration=0.3)  # ends in the firmware
        for robot in (b, c):
            deadline = time.monotonic() + 10
            while not any(e.code == "MOTION_ENDED" for e in robot.events()) and time.monotonic() < deadline:
                time.sleep(0.02)
            assert any(e.code == "MOTION_ENDED" for e in robot.events())
            named = [e for e in robot.events() if e.code == "CLIENT_COMMAND"]
            assert named and named[-1].arg1 == 0x11  # set_motion, by client 1
        assert "(alpha," in log.getvalue() and "set_motion -> ack" in log.getvalue()
        b.params["host_timeout_ms"] = 800
        assert a.params["host_timeout_ms"] == 800  # one robot behind both
        assert daemon.robot.keepalive_s == pytest.approx(0.8 / 4 / SPEED)  # the daemon's keepalive follows
    finally:
        for r in (a, b, c):
            r.close()


def test_an_estop_from_one_client_goes_out_while_another_floods_and_aborts_its_request(
        served: tuple[Daemon, str, io.StringIO]) -> None:
    _daemon, url, _log = served
    flooder = Robot.connect(url + "?client=flood")
    saver = Robot.connect(url + "?client=save")
    operator = Robot.connect(url + "?client=operator")
    stop = threading.Event()
    errors: list[BaseException] = []
    done = {"flood": 0, "save": 0}

    def flood() -> None:
        while not stop.is_set():
            try:
                flooder.ping()
                flooder.params.get_value("host_timeout_ms", None)
                done["flood"] += 1
            except RequestAborted as exc:
                errors.append(exc)

    def save() -> None:
        while not stop.is_set():
            try:
                saver.params.save()  # refused BUSY while the robot moves: still a request each time
            except RequestAborted as exc:
                errors.append(exc)
            except BusyError:
                pass
            done["save"] += 1

    threads = [threading.Thread(target=f) for f in (flood, save)]
    try:
        operator.move(0.05, 0.0, 0.0)
        for t in threads:
            t.start()
        time.sleep(0.3)
        t0 = time.monotonic()
        operator.estop()
        took = time.monotonic() - t0
        for robot in (operator, flooder):
            deadline = time.monotonic() + 10
            t = robot.status()
            while (t.state != "ESTOP" or any(t.wheel_cmd_qpps)) and time.monotonic() < deadline:
                t = robot.status()
            assert t.state == "ESTOP" and not any(t.wheel_cmd_qpps), t
        assert took < 5.0  # not behind the floods' queue of 2 s timeouts
        stop.set()
        for t in threads:
            t.join(10)
        assert done["flood"] > 0 and done["save"] > 0
        assert all("e-stop" in str(e) for e in errors)  # an abandoned request says why
    finally:
        stop.set()
        for r in (flooder, saver, operator):
            r.close()


def test_the_robot_stops_when_the_client_that_moved_it_goes_away(
        served: tuple[Daemon, str, io.StringIO]) -> None:
    _daemon, url, log = served
    watcher = Robot.connect(url)
    mover = Robot.connect(url + "?client=mover")
    try:
        mover.move(0.05, 0.0, 0.0)
        assert watcher.status().state in ("LOCOMOTING", "RECONFIGURING", "IDLE")
        mover.close()
        deadline = time.monotonic() + 10
        t = watcher.status()
        while (t.state == "LOCOMOTING" or any(t.wheel_cmd_qpps)) and time.monotonic() < deadline:
            t = watcher.status()
        assert t.state != "LOCOMOTING" and not any(t.wheel_cmd_qpps)
        assert "its client is gone" in log.getvalue()
    finally:
        watcher.close()


def test_a_token_is_required_when_given(tmp_path: Path) -> None:
    robot = Robot.connect("sim", speed=SPEED)
    daemon = Daemon(robot, ("127.0.0.1", 0), token="s3cret", log=io.StringIO()).start()
    url = f"daemon://127.0.0.1:{daemon.address[1]}"
    try:
        with pytest.raises(PortError, match="token") as info:
            Robot.connect(url)
        assert "\n" not in str(info.value)
        with pytest.raises(PortError, match="token"):
            Robot.connect(url + "?token=wrong")
        with Robot.connect(url + "?token=s3cret") as ok:
            assert ok.status().state
        os.environ["HTETRO_TOKEN"] = "s3cret"
        try:
            with Robot.connect(url) as ok:
                assert ok.ping() >= 0
        finally:
            del os.environ["HTETRO_TOKEN"]
    finally:
        daemon.close()
        robot.close()


def test_a_web_page_or_a_stranger_is_refused(served: tuple[Daemon, str, io.StringIO]) -> None:
    daemon, _url, _log = served
    port = daemon.address[1]
    with socket.create_connection(("127.0.0.1", port)) as s:  # a browser's request, rebinding or not
        s.sendall(b"POST /htetro HTTP/1.1\r\nHost: evil.example\r\nOrigin: http://evil.example\r\n\r\n")
        assert s.recv(100).startswith(b"HTTP/1.1 403")
    with socket.create_connection(("127.0.0.1", port)) as s:
        s.sendall(b'{"hello": "world"}\n')
        answer = json.loads(s.recv(1000).split(b"\n")[0])
        assert answer["ok"] is False
    assert daemon.clients() == []


def test_listening_beyond_this_machine_needs_a_token() -> None:
    with pytest.raises(DaemonError, match="needs --token-file"):
        check_listen("0.0.0.0", None)
    with pytest.raises(DaemonError):
        check_listen("192.168.1.20", None)
    check_listen("0.0.0.0", "token")
    check_listen("127.0.0.1", None)
    check_listen("::1", None)
    check_listen("localhost", None)


def test_the_cli_refuses_a_public_address_without_a_token_in_one_line() -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "host"))
    out = subprocess.run([sys.executable, "-m", "htetro.cli", "--port", "sim", "daemon", "--listen",
                          "0.0.0.0:0"], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode != 0
    lines = [ln for ln in out.stderr.splitlines() if ln.strip() and ln != SIMULATED_NOTE]
    assert len(lines) == 1 and "--token-file" in lines[0], out.stderr


def test_the_cli_daemon_serves_the_cli(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "host"))
    token = tmp_path / "token"
    token.write_text("t0ken\n")
    proc = subprocess.Popen([sys.executable, "-m", "htetro.cli", "--port", "sim", "--sim-speed", "5",
                             "daemon", "--listen", "127.0.0.1:0", "--token-file", str(token)],
                            env=env, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        if line.rstrip("\n") == SIMULATED_NOTE:  # --port sim says so first
            line = proc.stderr.readline()
        assert "daemon://" in line and "token required" in line, line
        url = line.split(" on ", 1)[1].split()[0]
        run = subprocess.run([sys.executable, "-m", "htetro.cli", "--json", "--port", url, "status"],
                             env=dict(env, HTETRO_TOKEN="t0ken"), capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        assert json.loads(run.stdout)["state"]
    finally:
        proc.terminate()
        proc.wait(20)


def test_a_port_that_a_daemon_serves_is_reached_through_it(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    robot = Robot.connect("sim", speed=SPEED)
    log = io.StringIO()
    daemon = Daemon(robot, ("127.0.0.1", 0), log=log, announce_port="loop://").start()
    try:
        # "loop://" is pyserial's echo port: opened directly it would never answer a hello.
        with Robot.connect("loop://", timeout_s=5.0) as client:
            assert client.status().state
        assert "connected" in log.getvalue()
    finally:
        daemon.close()
        robot.close()
    assert list(tmp_path.rglob("*.json")) == []  # the daemon said it no longer serves it


def test_a_bug_in_a_daemon_thread_stops_the_daemon_loudly(monkeypatch: pytest.MonkeyPatch) -> None:
    robot = Robot.connect("sim", speed=SPEED)
    log = io.StringIO()
    daemon = Daemon(robot, ("127.0.0.1", 0), log=log)
    errors: list[BaseException] = []

    def serve() -> None:
        try:
            daemon.serve_forever()
        except DaemonError as exc:
            errors.append(exc)

    served = threading.Thread(target=serve)
    served.start()
    client = None
    try:
        deadline = time.monotonic() + 10
        while client is None and time.monotonic() < deadline:
            try:
                client = Robot.connect(daemon.url, timeout_s=5.0)
            except PortError:
                time.sleep(0.05)
        assert client is not None

        def broken(job: object) -> None:
            raise RuntimeError("a bug in running a command")

        monkeypatch.setattr(daemon, "_run", broken)
        with pytest.raises(Exception):  # noqa: B017 - never answered: the daemon is gone
            client._session.request(p.Stop(), timeout_s=0.5)
        served.join(10)
        assert errors and "a bug in running a command" in str(errors[0])
        assert "Traceback" in log.getvalue() and "htetro-daemon-jobs" in log.getvalue()
    finally:
        if client is not None:
            client.close()
        daemon.close()
        robot.close()


def test_a_bug_in_serving_one_client_drops_it_and_the_others_go_on(
        served: tuple[Daemon, str, io.StringIO], monkeypatch: pytest.MonkeyPatch) -> None:
    daemon, url, log = served
    other = Robot.connect(url + "?client=other")
    original = daemon._on_frame

    def on_frame(client: object, seq: int, mid: int, payload: bytes) -> None:
        if getattr(client, "name", "") == "victim" and mid == p.SetShape.ID:
            raise ValueError("a bug for this client")
        original(client, seq, mid, payload)  # type: ignore[arg-type]

    monkeypatch.setattr(daemon, "_on_frame", on_frame)
    victim = Robot.connect(url + "?client=victim")
    try:
        with pytest.raises(PortError):
            victim.reconfigure([0, 0, 10], wait=False)
        # The victim may see its connection end before the daemon's thread has written the log.
        deadline = time.monotonic() + 10.0
        while "a bug for this client" not in log.getvalue() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert "a bug for this client" in log.getvalue()
        assert other.ping() >= 0 and other.status().state
    finally:
        victim.close()
        other.close()
