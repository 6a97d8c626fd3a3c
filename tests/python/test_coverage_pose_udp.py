"""``--pose udp:PORT``: JSON-line poses from a localisation system, forwarded with ``Robot.send_pose`` at the
time they were measured; bad lines are counted, not fatal; and a whole twin run fed by a fake localiser
that reads the twin's truth."""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from htetro.coverage import cli as cover_cli
from htetro.coverage.mapfile import save_map
from htetro.coverage.maps import WALL_M, _Canvas
from htetro.coverage.udp_pose import UdpPoseForwarder, parse_line, parse_spec

W = WALL_M


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("spec,message", [("tcp:5000", "udp:PORT"), ("udp:x", "whole number"),
                                          ("udp:70000", "0 .. 65535")])
def test_bad_specs(spec: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_spec(spec)
    assert parse_spec("udp:5005") == ("0.0.0.0", 5005)
    assert parse_spec("udp:127.0.0.1:5005") == ("127.0.0.1", 5005)


@pytest.mark.parametrize("line", ['[1, 2]', '{"x": 1, "y": 2}', '{"x": 1, "y": 2, "heading": "n"}',
                                  '{"x": 1, "y": NaN, "heading": 0}',
                                  '{"t": true, "x": 1, "y": 2, "heading": 0}', 'not json'])
def test_bad_lines_are_refused(line: str) -> None:
    with pytest.raises(ValueError):
        parse_line(line)


def test_the_measurement_time_is_mapped_onto_the_host_clock() -> None:
    sent: list[tuple[float, float, float, float]] = []
    fwd = UdpPoseForwarder("udp:127.0.0.1:0", lambda x, y, h, taken_at: sent.append((x, y, h, taken_at)))
    try:
        # the localiser's clock is 1000 s ahead of ours; packets take 30 ms, one only 10 ms
        fwd.handle('{"t": 1000.00, "x": 1.0, "y": 2.0, "heading": 0.1}', arrival=0.03)
        fwd.handle('{"t": 1000.10, "x": 1.1, "y": 2.0, "heading": 0.1}', arrival=0.11)
        fwd.handle('{"t": 1000.20, "x": 1.2, "y": 2.0, "heading": 0.1}', arrival=0.23)
        fwd.handle('{"x": 1.3, "y": 2.0, "heading": 0.1}', arrival=0.30)   # no t: arrival time
        fwd.handle('{"x": 1.3}', arrival=0.31)
    finally:
        fwd.close()
    assert [s[0] for s in sent] == [1.0, 1.1, 1.2, 1.3]
    assert sent[0][3] == pytest.approx(0.03)          # the first packet: its own delay
    assert sent[2][3] == pytest.approx(0.21)          # later: the fastest packet's offset (10 ms)
    assert sent[3][3] == pytest.approx(0.30)
    assert (fwd.received, fwd.forwarded, fwd.rejected) == (5, 4, 1)


def test_datagrams_over_a_socket_and_a_refusing_robot() -> None:
    got: list[tuple[float, ...]] = []

    def send(x: float, y: float, h: float, taken_at: float) -> None:
        if x < 0:
            raise RuntimeError("OUT_OF_RANGE")
        got.append((x, y, h))

    port = _free_port()
    with UdpPoseForwarder(f"udp:127.0.0.1:{port}", send) as fwd, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto(b'{"x": 0.5, "y": 0.6, "heading": 0.0}\n{"x": 0.7, "y": 0.6, "heading": 0.0}',
                  ("127.0.0.1", port))
        tx.sendto(b'{"x": -1, "y": 0, "heading": 0}', ("127.0.0.1", port))
        tx.sendto(b"\xff\xfe garbage", ("127.0.0.1", port))
        deadline = time.monotonic() + 5.0
        while fwd.received < 4 and time.monotonic() < deadline:
            time.sleep(0.02)
    assert got == [(0.5, 0.6, 0.0), (0.7, 0.6, 0.0)]
    assert (fwd.received, fwd.forwarded, fwd.rejected) == (4, 2, 2)


def test_a_twin_run_fed_by_a_fake_localiser_from_the_truth(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    from htetro.sim import port as sim_port

    ports: list[Any] = []
    real_init = sim_port.SimSerialPort.__init__

    def init(self: Any, *a: Any, **k: Any) -> None:
        real_init(self, *a, **k)
        ports.append(self)

    monkeypatch.setattr(sim_port.SimSerialPort, "__init__", init)
    udp = _free_port()
    stop = threading.Event()
    rng = np.random.default_rng(5)

    def localiser() -> None:  # 20 Hz, 1 cm / 0.5 deg noise, the plant's true pose
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            while not stop.is_set():
                if ports:
                    x, y, h = ports[0].world.plant.pose.tolist()
                    line = {"t": time.monotonic(), "x": x + rng.normal(0, 0.01),
                            "y": y + rng.normal(0, 0.01), "heading": h + math.radians(rng.normal(0, 0.5))}
                    tx.sendto(json.dumps(line).encode(), ("127.0.0.1", udp))
                time.sleep(0.05)

    c = _Canvas(1.5 + 2 * W, 1.2 + 2 * W)
    c.free(W, W, W + 1.5, W + 1.2)
    yaml = save_map(tmp_path / "small.yaml", c.grid, 0.05)
    out = tmp_path / "out"
    th = threading.Thread(target=localiser, daemon=True)
    th.start()
    try:
        rc = cover_cli.main(["--map", str(yaml), "--start", f"{W + 0.3},{W + 0.3},0", "--out", str(out),
                             "--shapes", "I", "--seed", "3", "--pose", f"udp:127.0.0.1:{udp}",
                             "--sim-speed", "1"])
    finally:
        stop.set()
        th.join(timeout=2.0)
    rep = json.loads((out / "report.json").read_text())
    assert rc == 0, rep.get("error")
    assert rep["pose_feedback"].startswith("odometry fused with poses from udp:")
    fig = rep["pose_udp"]
    # in real time; the firmware refuses a pose older than its short history (a busy host's late ones)
    assert fig["forwarded"] > 50 and fig["forwarded"] >= 0.5 * fig["received"], fig["last_error"]
    assert rep["finished"] and rep["coverage_of_reachable"] >= 0.9
