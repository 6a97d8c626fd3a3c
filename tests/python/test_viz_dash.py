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

from _support import ROOT, require, sim_available, skip_unless_strict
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
