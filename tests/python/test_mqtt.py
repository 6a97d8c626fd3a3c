"""``htetro mqtt``: the robot (the twin, the firmware's own code) on a real Mosquitto broker that the
test starts on a free loopback port, seen and commanded by a paho-mqtt client as Home Assistant
would: discovery of a vacuum and its sensors, the state, commands with the robot's checks, e-stop,
a coverage started and stopped, availability."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from _support import ROOT, import_or_skip, require, sim_available, skip_unless_strict

paho = import_or_skip("paho.mqtt.client", "paho-mqtt (the [mqtt] extra) is not installed")

from htetro.cli import main  # noqa: E402
from htetro.mqtt import CoverageJob, MqttError, MqttLink, parse_broker  # noqa: E402

needs_sim = require(sim_available(), "the simulated robot cannot start (native library not built)")
WAIT_S = 20.0
MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def broker(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A mosquitto of the test's own, on a free loopback port; yields its mqtt:// URL."""
    if not Path(MOSQUITTO).is_file():
        skip_unless_strict("mosquitto is not installed (tools/setup.sh installs Debian's)")
    port = free_port()
    conf = tmp_path_factory.mktemp("mosquitto") / "mosquitto.conf"
    conf.write_text(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\n")
    proc = subprocess.Popen([MOSQUITTO, "-c", str(conf)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + WAIT_S
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    err = proc.stderr.read().decode() if proc.stderr else ""
                    raise AssertionError(f"mosquitto did not start: {err}") from None
                time.sleep(0.05)
        yield f"mqtt://127.0.0.1:{port}"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


class Watcher:
    """A paho client subscribed to everything: the last message of each topic, and all of them."""

    def __init__(self, url: str) -> None:
        b = parse_broker(url)
        self.cond = threading.Condition()
        self.last: dict[str, bytes] = {}
        self.all: list[tuple[str, bytes]] = []
        self.client = paho.Client(paho.CallbackAPIVersion.VERSION2, client_id=f"watcher-{time.time_ns()}")
        self.client.on_message = self._on_message
        self.client.connect(b.host, b.port)
        self.client.subscribe([("#", 1)])
        self.client.loop_start()

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        with self.cond:
            self.last[msg.topic] = msg.payload
            self.all.append((msg.topic, msg.payload))
            self.cond.notify_all()

    def mark(self) -> int:
        with self.cond:
            return len(self.all)

    def wait(self, what: str, pred: Callable[[str, bytes], bool], since: int = 0,
             timeout_s: float = WAIT_S) -> tuple[str, bytes]:
        deadline = time.monotonic() + timeout_s
        i = since
        with self.cond:
            while True:
                while i < len(self.all):
                    topic, payload = self.all[i]
                    i += 1
                    if pred(topic, payload):
                        return topic, payload
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no {what} within {timeout_s:g} s")
                self.cond.wait(left)

    def state(self, pred: Callable[[dict[str, Any]], bool], base: str, since: int = 0,
              timeout_s: float = WAIT_S) -> dict[str, Any]:
        _, payload = self.wait(f"state on {base}", lambda t, p: t == f"{base}/state" and pred(json.loads(p)),
                               since, timeout_s)
        return json.loads(payload)  # type: ignore[no-any-return]

    def result(self, command: str | None, base: str, since: int) -> dict[str, Any]:
        _, payload = self.wait(f"result of {command}", lambda t, p: t == f"{base}/result"
                               and json.loads(p)["command"] == command, since)
        return json.loads(payload)  # type: ignore[no-any-return]

    def send(self, topic: str, payload: str | dict[str, Any]) -> None:
        text = payload if isinstance(payload, str) else json.dumps(payload)
        self.client.publish(topic, text, qos=1).wait_for_publish(5)

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


@pytest.fixture
def robot() -> Iterator[Any]:
    from htetro import Robot

    r = Robot.connect("sim", speed=10.0)
    r.params["host_timeout_ms"] = 5000  # room for a busy machine (the failsafe is on sim time)
    try:
        yield r
    finally:
        r.close()


@pytest.fixture
def watcher(broker: str) -> Iterator[Watcher]:
    w = Watcher(broker)
    try:
        yield w
    finally:
        w.close()


def running(link: MqttLink) -> threading.Thread:
    runner = threading.Thread(target=link.run, daemon=True)
    runner.start()
    return runner


@needs_sim
def test_home_assistant_discovers_a_vacuum_and_its_sensors(broker: str, robot: Any, watcher: Watcher) -> None:
    with MqttLink(robot, broker, robot_id="hall") as link:
        runner = running(link)
        state = watcher.state(lambda s: s["robot_state"] == "IDLE", "htetro/hall")
        assert state["state"] == "idle" and isinstance(state["faults"], list) and len(state["theta_deg"]) == 3
        # the twin's 2S pack at 7.4 V, once the firmware has read it (its health round, ~1.6 s)
        charged = watcher.state(lambda s: s["battery_level"] is not None, "htetro/hall")
        assert charged["battery_level"] == pytest.approx(44.4, abs=2.0)
        assert state["coverage"]["running"] is False and state["telemetry"] is True
        vacuum = json.loads(watcher.last["homeassistant/vacuum/htetro_hall/vacuum/config"])
        assert vacuum["schema"] == "state" and vacuum["state_topic"] == "htetro/hall/state"
        assert vacuum["command_topic"] == "htetro/hall/command"
        assert {"start", "stop", "status", "send_command"} <= set(vacuum["supported_features"])
        assert vacuum["availability_topic"] == "htetro/hall/availability"
        device = vacuum["device"]["identifiers"]
        for kind, key in (("sensor", "battery"), ("sensor", "shape"), ("sensor", "faults"),
                          ("sensor", "coverage"), ("sensor", "robot_state"), ("binary_sensor", "problem"),
                          ("button", "estop")):
            config = json.loads(watcher.last[f"homeassistant/{kind}/htetro_hall/{key}/config"])
            assert config["device"]["identifiers"] == device and config["unique_id"] == f"htetro_hall_{key}"
        battery = json.loads(watcher.last["homeassistant/sensor/htetro_hall/battery/config"])
        assert battery["device_class"] == "battery" and battery["unit_of_measurement"] == "%"
        assert watcher.last["htetro/hall/availability"] == b"online"
        # Home Assistant restarts: it says so, and gets the discovery again
        since = watcher.mark()
        watcher.send("homeassistant/status", "online")
        watcher.wait("discovery again", lambda t, p: t == "homeassistant/vacuum/htetro_hall/vacuum/config",
                     since)
    runner.join(5)
    assert watcher.wait("offline", lambda t, p: t == "htetro/hall/availability" and p == b"offline")


@needs_sim
def test_commands_go_through_the_robots_checks_and_estop_is_obeyed(broker: str, robot: Any,
                                                                    watcher: Watcher) -> None:
    base = "htetro/lab"
    with MqttLink(robot, broker, robot_id="lab") as link:
        running(link)
        watcher.state(lambda s: s["robot_state"] == "IDLE", base)
        since = watcher.mark()
        watcher.send(f"{base}/send_command", {"command": "shape", "angles_deg": [180, 180, 180]})
        refused = watcher.result("shape", base, since)
        assert refused["ok"] is False and "COLLISION" in refused["error"]
        since = watcher.mark()
        watcher.send(f"{base}/send_command", "{not json")
        assert "not JSON" in watcher.result(None, base, since)["error"]
        since = watcher.mark()
        watcher.send(f"{base}/command", "return_to_base")
        assert "not something this robot does" in watcher.result("return_to_base", base, since)["error"]
        since = watcher.mark()
        watcher.send(f"{base}/command", "start")
        assert "no coverage configured" in watcher.result("start", base, since)["error"]
        assert robot.status().target_deg[0] == pytest.approx(0.0)  # nothing refused changed anything

        since = watcher.mark()
        watcher.send(f"{base}/send_command", {"command": "shape", "angles_deg": [40, 0, 0]})
        assert watcher.result("shape", base, since)["ok"] is True
        moving = watcher.state(lambda s: s["robot_state"] == "RECONFIGURING", base, since)
        assert moving["state"] == "cleaning" and moving["target_deg"][0] == pytest.approx(40.0)
        since = watcher.mark()
        watcher.send(f"{base}/command", "estop")  # Home Assistant's E-stop button
        stopped = watcher.state(lambda s: s["robot_state"] == "ESTOP", base, since)
        assert stopped["state"] == "error"
        assert not any(robot.status().wheel_cmd_qpps)
        watcher.wait("the firmware's event", lambda t, p: t == f"{base}/event"
                     and json.loads(p).get("source") == "firmware", since)


@needs_sim
def test_a_read_only_link_publishes_and_takes_no_command(broker: str, robot: Any, watcher: Watcher) -> None:
    base = "htetro/watch"
    with MqttLink(robot, broker, robot_id="watch", read_only=True) as link:
        running(link)
        watcher.state(lambda s: s["robot_state"] == "IDLE", base)
        since = watcher.mark()
        watcher.send(f"{base}/send_command", {"command": "shape", "angles_deg": [40, 0, 0]})
        assert "read-only" in watcher.result("shape", base, since)["error"]
        time.sleep(0.3)
        assert robot.status().target_deg[0] == pytest.approx(0.0)


@needs_sim
def test_a_coverage_starts_reports_progress_and_stops(broker: str, robot: Any, watcher: Watcher,
                                                     tmp_path: Path) -> None:
    from htetro.coverage import maps

    room = maps.room(1.6, 1.4)
    yaml = room.save(tmp_path)
    base = "htetro/cover"
    job = CoverageJob(robot, yaml, room.start, shapes="I")  # one shape: the quickest plan
    with MqttLink(robot, broker, robot_id="cover", coverage=job) as link:
        running(link)
        watcher.state(lambda s: s["robot_state"] == "IDLE", base)
        since = watcher.mark()
        watcher.send(f"{base}/command", "start")
        assert watcher.result("start", base, since)["ok"] is True
        started = watcher.state(lambda s: s["coverage"]["running"], base, since)
        assert started["state"] == "cleaning"
        # the plan takes a few seconds on an idle machine, many more on a loaded one
        progress = watcher.state(lambda s: (s["coverage"]["steps"] or 0) > 0, base, since, timeout_s=120)
        assert progress["coverage"]["fraction"] is not None
        since = watcher.mark()
        watcher.send(f"{base}/send_command", {"command": "move", "v": 0.05, "phi": 0, "omega": 0})
        assert "coverage is running" in watcher.result("move", base, since)["error"]
        since = watcher.mark()
        watcher.send(f"{base}/command", "stop")
        ended = watcher.state(lambda s: not s["coverage"]["running"], base, since)
        assert ended["coverage"]["error"] == "stopped" and ended["coverage"]["finished"] is False
        deadline = time.monotonic() + WAIT_S
        while any(robot.status().wheel_cmd_qpps):
            assert time.monotonic() < deadline, "the wheels did not stop after the coverage was stopped"
        time.sleep(1.0)  # a coverage that ran on would command the wheels again
        assert not any(robot.status().wheel_cmd_qpps)


def test_bad_broker_addresses_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    for url in ("http://127.0.0.1:1883", "mqtt://", "mqtt://host:99999", "127.0.0.1:1883"):
        with pytest.raises(MqttError):
            parse_broker(url)
    assert main(["--port", "sim", "mqtt", "--mqtt", "tcp://127.0.0.1:1883"]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "want mqtt://HOST:PORT" in err[0]


@needs_sim
def test_the_command_line_serves_the_robot_on_the_broker(broker: str, watcher: Watcher,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--json", "--port", "sim", "--sim-speed", "5", "mqtt", "--mqtt", broker, "--id", "cli",
                 "--for", "1.5"]) == 0
    out = json.loads(capsys.readouterr().out.splitlines()[0])
    assert out["base"] == "htetro/cli" and out["simulated"] is True
    assert json.loads(watcher.last["htetro/cli/state"])["robot_state"] in ("IDLE", "BOOT")
    assert watcher.last["htetro/cli/availability"] == b"offline"  # closed at the end
    # no broker there: one line, exit 1
    assert main(["--port", "sim", "mqtt", "--mqtt", f"mqtt://127.0.0.1:{free_port()}", "--for", "1"]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("htetro: error")]
    assert len(err) == 1 and "cannot reach the MQTT broker" in err[0]


def test_the_battery_level_is_the_lipo_packs_charge_from_the_lowest_roboclaws_voltage() -> None:
    from types import SimpleNamespace

    from htetro.mqtt import battery_level_of

    assert battery_level_of(SimpleNamespace(battery_v=0.0)) is None  # no reading yet
    assert battery_level_of(SimpleNamespace(battery_v=8.4)) == 100.0  # 2S full
    assert battery_level_of(SimpleNamespace(battery_v=6.6)) == 0.0  # 2S empty
    assert battery_level_of(SimpleNamespace(battery_v=7.5)) == 50.0
    assert battery_level_of(SimpleNamespace(battery_v=11.25)) == 50.0  # 3S, the paper's pack
    assert battery_level_of(SimpleNamespace(battery_v=6.0)) == 0.0  # 2S below empty


@needs_sim
def test_the_daemon_puts_the_robot_on_the_broker_as_one_of_its_clients(broker: str, watcher: Watcher) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "host"))
    proc = subprocess.Popen([sys.executable, "-m", "htetro.cli", "--port", "sim", "--sim-speed", "5",
                             "daemon", "--listen", "127.0.0.1:0", "--mqtt", broker, "--mqtt-id", "viad"],
                            env=env, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        watcher.wait("the vacuum's discovery", lambda t, p: t.startswith("homeassistant/vacuum/")
                     and "viad" in t and t.endswith("/config"))
        state = watcher.state(lambda st: st["robot_state"] in ("IDLE", "BOOT"), "htetro/viad")
        assert state["robot_state"]
        mark = watcher.mark()
        watcher.send("htetro/viad/command", {"command": "stop"})
        assert watcher.result("stop", "htetro/viad", mark)["ok"] is True
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
    assert "client 1 (mqtt" in err, err  # the daemon's log names the MQTT link as its client


@needs_sim
def test_a_telemetry_gap_is_published_and_the_link_goes_on(broker: str, robot: Any, watcher: Watcher) -> None:
    from htetro.errors import LinkTimeout

    class GappyRobot:
        def __init__(self, robot: Any) -> None:
            self._robot = robot
            self.gaps = 0

        def __getattr__(self, name: str) -> Any:
            return getattr(self._robot, name)

        def telemetry(self, timeout: float = 2.0, every: int = 1) -> Any:
            for n, t in enumerate(self._robot.telemetry(timeout=timeout, every=every), start=1):
                yield t
                if n == 5 and self.gaps == 0:
                    self.gaps += 1
                    time.sleep(timeout)
                    raise LinkTimeout(f"no telemetry within {timeout:g} s")

    base = "htetro/gappy"
    gappy = GappyRobot(robot)
    with MqttLink(gappy, broker, robot_id="gappy") as link:
        since = watcher.mark()
        runner = threading.Thread(target=link.run, kwargs={"duration_s": 4.0, "gap_s": 0.5}, daemon=True)
        runner.start()
        gap = watcher.state(lambda s: not s["telemetry"], base, since)
        assert gap["robot_state"] == "no telemetry" and gap["state"] == "error"
        again = watcher.state(lambda s: s["telemetry"] and s["robot_state"] == "IDLE", base, since)
        assert again["state"] == "idle"
        runner.join(10)
        assert not runner.is_alive() and gappy.gaps == 1


@needs_sim
def test_a_link_that_dies_is_offline_by_the_brokers_will(broker: str, watcher: Watcher) -> None:
    import os
    import sys

    from _support import ROOT

    proc = subprocess.Popen([sys.executable, "-m", "htetro.cli", "--port", "sim", "mqtt", "--mqtt", broker,
                             "--id", "doomed"], cwd=ROOT, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        watcher.wait("online", lambda t, p: t == "htetro/doomed/availability" and p == b"online")
        since = watcher.mark()
        proc.kill()  # no goodbye: the broker's will says it
        watcher.wait("offline", lambda t, p: t == "htetro/doomed/availability" and p == b"offline", since)
    finally:
        proc.kill()
        proc.wait(timeout=10)
