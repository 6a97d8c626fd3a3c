"""``htetro dash``: the dashboard's HTTP interface against a simulated robot (the firmware's own code
in the twin), then the page itself in a real browser (Debian's chromium driven by playwright): it
shows the state, follows a shape change, and its E-STOP button stops the robot."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from _support import ROOT, import_or_skip, require, sim_available, skip_unless_strict
from htetro import native
from htetro.viz.dash import Dashboard
from htetro.viz.scene import Geometry, Tracker

needs_sim = require(sim_available(), "the simulated robot cannot start (native library not built)")
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
WAIT_S = 20.0
# The dashboard's own process runs the twin in real time: its keepalive must beat the firmware's
# 500 ms host timeout, and a faster clock would leave a loaded machine less wall time to schedule it.
DASH_SIM_SPEED = 1.0


def http(url: str, body: Any = None, content_type: str = "application/json") -> tuple[int, Any]:
    data = None if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode())
    req = urllib.request.Request(url, data=data, headers={"Content-Type": content_type} if data else {})
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # loopback: never a proxy
    try:
        with opener.open(req, timeout=10) as r:
            raw, status, ctype = r.read(), r.status, r.headers.get_content_type()
    except urllib.error.HTTPError as exc:
        raw, status, ctype = exc.read(), exc.code, exc.headers.get_content_type()
    return status, (json.loads(raw) if ctype == "application/json" else raw.decode())


def wait_for(what: str, fn: Any, timeout_s: float = WAIT_S) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = fn()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"{what}: not within {timeout_s:g} s")


@pytest.fixture
def dash() -> Iterator[Dashboard]:
    from htetro import Robot

    robot = Robot.connect("sim", speed=10.0)
    robot.params["host_timeout_ms"] = 5000  # room for a busy machine (the failsafe is on sim time)
    d = Dashboard(robot, "127.0.0.1", 0, tracker=Tracker(Geometry.from_robot(robot)))
    runner = threading.Thread(target=d.run, daemon=True)
    runner.start()
    try:
        yield d
    finally:
        d.close()
        runner.join(timeout=5)
        robot.close()


def state(url: str) -> dict[str, Any]:
    status, frame = http(url + "state")
    return frame if status == 200 else {}


@needs_sim
def test_the_page_and_the_state_are_served(dash: Dashboard) -> None:
    status, page = http(dash.url)
    assert status == 200 and "<svg" in page and 'id="btn-estop"' in page
    assert "http" not in page.replace("http://www.w3.org/2000/svg", "")  # nothing fetched from elsewhere
    frame = wait_for("a frame", lambda: state(dash.url))
    assert frame["state"] == "IDLE" and len(frame["theta_deg"]) == 3
    # The outline is the kinematic core's block poses for the frame's own angles.
    core = native.block_poses(np.radians(np.clip(frame["theta_deg"], 0, 180)))
    centres = np.array(frame["blocks"]).mean(axis=1)
    np.testing.assert_allclose(centres, core[:, :2] + np.array(frame["shown_pose"][:2]), atol=1e-4)
    status, info = http(dash.url + "info")
    assert status == 200 and info["geometry"] == {"block_size_m": 0.25, "hinge_sides": [-1, 1, 1]}
    assert http(dash.url + "nope")[0] == 404


@needs_sim
def test_bad_commands_are_refused_with_the_reason_and_nothing_moves(dash: Dashboard) -> None:
    url = dash.url + "command"
    before = wait_for("a frame", lambda: state(dash.url))
    assert http(url, {"command": "stop"}, content_type="text/plain")[0] == 415  # a cross-site form cannot
    status, answer = http(url, b"{oops")
    assert status == 400 and answer["error"].startswith("not JSON")
    status, answer = http(url, {"command": "dance"})
    assert status == 400 and "unknown command 'dance'" in answer["error"]
    status, answer = http(url, {"command": "shape", "angles_deg": [180, 180, 180]})
    assert status == 400 and "COLLISION" in answer["error"]
    status, answer = http(url, {"command": "move", "v": 5.0, "phi": 0, "omega": 0})
    assert status == 400 and "OUT_OF_RANGE" in answer["error"]
    time.sleep(0.3)
    after = state(dash.url)
    assert after["target_deg"] == before["target_deg"] and after["state"] == "IDLE"
    assert not any(after["wheel_cmd_qpps"])
    status, answer = http(url, {"command": "shape", "angles_deg": [30, 0, 0]})
    assert status == 200 and answer == {"ok": True, "command": "shape", "angles_deg": [30.0, 0.0, 0.0]}
    wait_for("the new target", lambda: state(dash.url)["target_deg"][0] == pytest.approx(30.0))


@needs_sim
def test_server_sent_events_carry_frames_with_the_path_and_events(dash: Dashboard) -> None:
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    with opener.open(dash.url + "events", timeout=10) as stream:
        assert stream.headers.get_content_type() == "text/event-stream"
        http(dash.url + "command", {"command": "move", "v": 0.05, "phi": 0, "omega": 0, "duration_s": 1})
        kinds: dict[str, list[Any]] = {"info": [], "log": [], "message": []}
        event = "message"
        deadline = time.monotonic() + WAIT_S
        path: list[list[float]] = []
        while time.monotonic() < deadline:
            line = stream.readline().decode().rstrip("\n")
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("data: "):
                kinds[event].append(json.loads(line[6:]))
                if event == "message":
                    frame = kinds["message"][-1]
                    path = frame["path_add"] if frame["path_reset"] else path + frame["path_add"]
                event = "message"
            if len(path) >= 3 and any(e["code"] == "command stop" for e in kinds["log"]):
                break
    assert kinds["info"][0]["port"] == "sim"
    assert kinds["message"][0]["path_reset"] and not any(f["path_reset"] for f in kinds["message"][1:])
    assert any(e["code"] == "command move" and e["text"].endswith(": ok") for e in kinds["log"])
    assert any(e["source"] == "firmware" and "LOCOMOTING" in e["text"] for e in kinds["log"])
    xs = [x for x, _ in path]
    assert xs == sorted(xs) and xs[-1] > xs[0]  # block 1 went forward along its x


# ------------------------------------------------------------------------------- in a browser


@pytest.fixture
def dash_process(tmp_path: Path) -> Iterator[str]:
    """``htetro dash`` as a user starts it, on a free port; yields its URL."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "htetro.cli", "--json", "--port", "sim", "--sim-speed", str(DASH_SIM_SPEED),
         "dash", "--listen", "127.0.0.1:0", "--for", "300"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        if not line:
            raise AssertionError(f"htetro dash did not start: {proc.stderr.read() if proc.stderr else ''}")
        yield json.loads(line)["url"]
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _playwright() -> Any:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        skip_unless_strict(f"playwright is not installed ({exc})")
    if not Path(CHROMIUM).is_file():
        skip_unless_strict(f"chromium is not installed at {CHROMIUM} (tools/setup.sh installs it)")
    return sync_playwright


def _number(page: Any, selector: str) -> float:
    return float(page.text_content(selector))


@needs_sim
def test_the_page_in_a_browser_shows_the_robot_follows_a_shape_and_e_stops_it(
        dash_process: str, tmp_path: Path) -> None:
    sync_playwright = _playwright()
    url = dash_process
    with sync_playwright() as pw:
        browser = pw.chromium.launch_persistent_context(
            str(tmp_path / "profile"), executable_path=CHROMIUM, headless=True, args=CHROMIUM_FLAGS,
            viewport={"width": 1280, "height": 900})
        try:
            page = browser.new_page()
            page.goto(url, wait_until="domcontentloaded")
            # The state within 2 s of the page loading.
            page.wait_for_function("() => document.querySelector('#state').dataset.state === 'IDLE'",
                                   timeout=2000)
            page.wait_for_function("() => document.querySelectorAll('#blocks polygon').length === 4",
                                   timeout=2000)
            assert page.text_content("#conn") == "live"
            assert _number(page, "#h1-target") == pytest.approx(0.0)

            # A shape from the form: the target readout changes, then the measured angle follows it.
            page.fill("#shape-1", "90")
            page.fill("#shape-2", "0")
            page.fill("#shape-3", "0")
            page.click("#btn-shape")
            page.wait_for_function("() => document.querySelector('#h1-target').textContent === '90.0'",
                                   timeout=2000)
            page.wait_for_function(
                "() => Number(document.querySelector('#h1-meas').textContent) >= 10"
                " || ['FAULT', 'ESTOP'].includes(document.querySelector('#state').dataset.state)",
                timeout=WAIT_S * 1000)
            assert page.text_content("#state") == "RECONFIGURING", http(url + "state")
            page.screenshot(path=str(tmp_path / "reconfiguring.png"), full_page=True)

            # E-STOP while the hinge is on its way: the firmware reports ESTOP, every wheel
            # command is zero, and the hinge stays where it was stopped.
            page.click("#btn-estop")
            page.wait_for_function("() => document.querySelector('#state').dataset.state === 'ESTOP'",
                                   timeout=2000)
            status, frame = http(url + "state")
            assert status == 200 and frame["state"] == "ESTOP" and not any(frame["wheel_cmd_qpps"])
            stopped_at = _number(page, "#h1-meas")
            page.wait_for_timeout(2000)
            assert _number(page, "#h1-meas") == pytest.approx(stopped_at, abs=2.0)
            assert stopped_at < 85.0
            assert "estop: ok" in page.text_content("#cmd-result")
            page.screenshot(path=str(tmp_path / "estop.png"), full_page=True)

            # A refused command says why on the page.
            page.click("#btn-clear")
            page.wait_for_function("() => document.querySelector('#state').dataset.state !== 'ESTOP'",
                                   timeout=WAIT_S * 1000)
            for k in (1, 2, 3):
                page.fill(f"#shape-{k}", "180")
            page.click("#btn-shape")
            page.wait_for_function("() => document.querySelector('#cmd-result').className === 'error'",
                                   timeout=WAIT_S * 1000)
            assert "COLLISION" in page.text_content("#cmd-result")
            shots = os.environ.get("HTETRO_SCREENSHOTS")
            if shots:  # for a person to look at
                for name in ("reconfiguring.png", "estop.png"):
                    shutil.copy(tmp_path / name, Path(shots) / name)
        finally:
            browser.close()


@needs_sim
def test_the_outline_uses_the_robots_own_block_size() -> None:
    from htetro import Robot

    with Robot.connect("sim", speed=10.0) as robot:
        robot.params["host_timeout_ms"] = 5000
        robot.params["block_size_m"] = 0.3
        geometry = Geometry.from_robot(robot)
        assert geometry == Geometry(0.3, (-1, 1, 1))
        with Dashboard(robot, "127.0.0.1", 0, tracker=Tracker(geometry)) as d:
            d.publish(robot.status())
            frame = state(d.url)
    corners = np.array(frame["blocks"][1])
    assert np.linalg.norm(corners[1] - corners[0]) == pytest.approx(0.3, abs=1e-5)
    core = native.block_poses(np.radians(frame["theta_deg"]), block_size_m=0.3, hinge_sides=(-1, 1, 1))
    np.testing.assert_allclose(np.array(frame["blocks"]).mean(axis=1), core[:, :2], atol=1e-4)


# ------------------------------------------------------------------------ who may use the dashboard


def raw(url: str, method: str = "GET", path: str = "/state", body: Any = None,
        headers: dict[str, str] | None = None) -> tuple[int, dict[str, str], bytes]:
    """One request with exactly these headers (Host included, as a browser or an attacker sends it)."""
    import http.client
    from urllib.parse import urlsplit

    parts = urlsplit(url)
    conn = http.client.HTTPConnection(str(parts.hostname), parts.port, timeout=10)
    data = None if body is None else json.dumps(body).encode()
    hdrs = {"Host": f"{parts.hostname}:{parts.port}", **(headers or {})}
    if data is not None:
        hdrs.setdefault("Content-Type", "application/json")
    try:
        conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
        for k, v in hdrs.items():
            conn.putheader(k, v)
        if data is not None:
            conn.putheader("Content-Length", str(len(data)))
        conn.endheaders(data)
        r = conn.getresponse()
        return r.status, dict(r.getheaders()), r.read()
    finally:
        conn.close()


@needs_sim
def test_a_rebound_host_and_a_foreign_origin_are_refused_and_run_nothing(dash: Dashboard) -> None:
    before = wait_for("a frame", lambda: state(dash.url))
    shape = {"command": "shape", "angles_deg": [40, 0, 0]}
    # DNS rebinding: evil.example resolves to 127.0.0.1, the browser sends its own name as Host.
    status, _, body = raw(dash.url, "POST", "/command", shape, {"Host": "evil.example:80"})
    assert status == 403 and b"Host 'evil.example:80' is not this server" in body
    assert raw(dash.url, "GET", "/", headers={"Host": "evil.example"})[0] == 403
    # A page of another local port: the browser says where it comes from.
    for origin in ("http://127.0.0.1:3000", "http://evil.example", "null"):
        status, _, body = raw(dash.url, "POST", "/command", shape, {"Origin": origin})
        assert status == 403 and b"may not use this server" in body, origin
    time.sleep(0.3)
    assert state(dash.url)["target_deg"] == before["target_deg"]
    # The dashboard's own page may.
    own = dash.url.rstrip("/")
    status, _, body = raw(dash.url, "POST", "/command", shape, {"Origin": own})
    assert status == 200 and json.loads(body)["ok"]
    wait_for("the new target", lambda: state(dash.url)["target_deg"][0] == pytest.approx(40.0))


@needs_sim
def test_a_dashboard_beyond_loopback_needs_a_token(tmp_path: Path) -> None:
    from htetro import Robot
    from htetro._access import Access, AccessError

    token = "a-long-secret-0123456789"
    with Robot.connect("sim", speed=10.0) as robot:
        robot.params["host_timeout_ms"] = 5000
        with pytest.raises(AccessError, match="--token-file"):
            Dashboard(robot, "0.0.0.0", 0)
        with Dashboard(robot, "0.0.0.0", 0, access=Access("0.0.0.0", token=token)) as d:
            d.publish(robot.status())
            url = f"http://127.0.0.1:{d.httpd.server_address[1]}/"
            assert raw(url, path="/state")[0] == 401
            assert raw(url, "POST", "/command", {"command": "stop"})[0] == 401
            status, headers, _ = raw(url, path=f"/?token={token}")
            assert status == 200
            cookie = headers["Set-Cookie"].split(";")[0]
            assert raw(url, path="/state", headers={"Cookie": cookie})[0] == 200
            status, _, body = raw(url, "POST", "/command", {"command": "stop"},
                                  {"Authorization": f"Bearer {token}"})
            assert status == 200 and json.loads(body)["ok"]


@needs_sim
def test_a_read_only_dashboard_shows_the_robot_and_takes_no_command() -> None:
    from htetro import Robot
    from htetro._access import Access

    with Robot.connect("sim", speed=10.0) as robot:
        robot.params["host_timeout_ms"] = 5000
        with Dashboard(robot, "127.0.0.1", 0, access=Access("127.0.0.1", read_only=True)) as d:
            d.publish(robot.status())
            assert http(d.url + "state")[0] == 200 and http(d.url + "info")[1]["read_only"] is True
            status, answer = http(d.url + "command", {"command": "shape", "angles_deg": [40, 0, 0]})
            assert status == 403 and "read-only" in answer["error"]
            time.sleep(0.3)
            assert robot.status().target_deg[0] == pytest.approx(0.0)


@needs_sim
def test_requests_are_bounded_in_size_time_and_number(dash: Dashboard,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    import socket

    from htetro.viz import dash as dash_mod

    assert raw(dash.url, path="/state?" + "x" * 3000)[0] == 414
    status, _, _ = raw(dash.url, "POST", "/command", {"command": "stop", "pad": "x" * 5000})
    assert status == 400
    host, port = dash.httpd.server_address[:2]
    clients = [socket.create_connection((str(host), port), timeout=5) for _ in range(dash_mod.MAX_CLIENTS)]
    try:
        time.sleep(0.3)
        with socket.create_connection((str(host), port), timeout=5) as extra:
            answer = extra.recv(100)
            assert answer.startswith(b"HTTP/1.1 503"), answer
    finally:
        for c in clients:
            c.close()
    wait_for("a free slot again", lambda: state(dash.url))
    monkeypatch.setattr(dash_mod._Handler, "timeout", 0.5)
    with socket.create_connection((str(host), port), timeout=8) as silent:
        silent.sendall(b"GET /state HTTP/1.1\r\n")  # and never the rest of the head
        assert silent.recv(100) == b""  # dropped after 0.5 s (else recv would time out: TimeoutError)
    wait_for("a free slot again", lambda: state(dash.url))


class GappyRobot:
    """A robot whose telemetry stops for a while (a loaded machine, a dropped line), then resumes."""

    def __init__(self, robot: Any, gap_after: int) -> None:
        self._robot = robot
        self._gap_after = gap_after
        self.gaps = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._robot, name)

    def telemetry(self, timeout: float = 2.0, every: int = 1) -> Any:
        from htetro.errors import LinkTimeout

        for n, t in enumerate(self._robot.telemetry(timeout=timeout, every=every), start=1):
            yield t
            if n == self._gap_after and self.gaps == 0:
                self.gaps += 1
                time.sleep(timeout)
                raise LinkTimeout(f"no telemetry within {timeout:g} s")


@needs_sim
def test_a_telemetry_gap_is_shown_and_the_dashboard_goes_on() -> None:
    from htetro import Robot

    with Robot.connect("sim", speed=10.0) as real:
        real.params["host_timeout_ms"] = 5000
        robot = GappyRobot(real, gap_after=5)
        with Dashboard(robot, "127.0.0.1", 0) as d:
            opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
            stream = opener.open(d.url + "events", timeout=10)
            published: list[int] = []
            runner = threading.Thread(target=lambda: published.append(d.run(duration_s=3.0, gap_s=0.5)))
            runner.start()
            told: list[bool] = []  # what the page hears: "event: telemetry", false then true
            deadline = time.monotonic() + WAIT_S
            event = ""
            while told != [False, True] and time.monotonic() < deadline:
                line = stream.readline().decode().rstrip("\n")
                if line.startswith("event: "):
                    event = line[7:]
                elif line.startswith("data: ") and event == "telemetry":
                    told.append(json.loads(line[6:])["telemetry"])
                elif not line:
                    event = ""
            stream.close()
            assert told == [False, True]
            wait_for("the gap told", lambda: any(ev.get("code") == "telemetry" and not ev["telemetry"]
                                                 for _, ev in list(d.hub.events)))
            assert http(d.url + "command", {"command": "estop"})[0] == 200  # the E-STOP works throughout
            wait_for("telemetry again", lambda: d.hub.telemetry_ok and any(
                ev.get("code") == "telemetry" and ev["telemetry"] for _, ev in list(d.hub.events)))
            runner.join(10)
            assert not runner.is_alive() and published and published[0] > 5
            assert state(d.url)["state"] == "ESTOP"


@pytest.mark.parametrize("view", ["dash", "bridge"])
def test_a_view_beyond_loopback_without_a_token_does_not_start(
        view: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from htetro.cli import main

    if view == "bridge":
        import_or_skip("foxglove", "foxglove-sdk (the [viz] extra) is not installed")
    code = main(["--port", "sim", view, "--listen", "0.0.0.0:0", "--for", "1"])
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 1 and len(lines) == 1 and "--token-file" in lines[0], lines
    short = tmp_path / "token"
    short.write_text("abc\n")
    code = main(["--port", "sim", view, "--listen", "0.0.0.0:0", "--token-file", str(short), "--for", "1"])
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 1 and len(lines) == 1 and "at least 16 characters" in lines[0], lines


@needs_sim
def test_the_dashboard_connects_again_when_the_robots_link_fails(tmp_path: Path) -> None:
    """``htetro dash`` over socket:// to a simulated robot served by another process: that process
    ends (the link fails), the dashboard stays up and answers; a robot served again on the same
    address is connected again and its telemetry shown."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}

    def serve() -> subprocess.Popen[bytes]:
        proc = subprocess.Popen([sys.executable, "-m", "htetro.cli", "sim", "serve", "--listen",
                                 f"127.0.0.1:{port}", "--realtime"], cwd=ROOT, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + WAIT_S
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                return proc
            except OSError:
                assert time.monotonic() < deadline, "sim serve did not start"
                time.sleep(0.1)

    robot_proc = serve()
    dash = subprocess.Popen([sys.executable, "-m", "htetro.cli", "--json", "--port", f"socket://127.0.0.1:{port}",
                             "dash", "--listen", "127.0.0.1:0", "--for", "120"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert dash.stdout is not None and dash.stderr is not None
        line = dash.stdout.readline()
        assert line, dash.stderr.read()
        url = json.loads(line)["url"]
        first = wait_for("telemetry", lambda: state(url).get("cycle"))
        robot_proc.kill()
        robot_proc.wait(10)
        errors = []
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:  # the dashboard is up, E-STOP says why it cannot act
            status, answer = http(url + "command", {"command": "estop"})
            if status == 400:
                errors.append(answer["error"])
                break
            time.sleep(0.2)
        assert errors, "the E-STOP of a dashboard without its robot never said so"
        assert http(url)[0] == 200
        robot_proc = serve()
        wait_for("the new robot's telemetry", lambda: 0 < (state(url).get("cycle") or 0) < first
                 or (state(url).get("cycle") or 0) > first + 200, timeout_s=60)
        status, answer = http(url + "command", {"command": "stop"})
        assert status == 200 and answer["ok"], answer
    finally:
        dash.terminate()
        try:
            dash.wait(timeout=10)
        except subprocess.TimeoutExpired:
            dash.kill()
            dash.wait()
        robot_proc.kill()
        robot_proc.wait(10)
    err = dash.stderr.read() if dash.stderr else ""
    assert "the robot's link failed" in err and "connected again" in err, err
