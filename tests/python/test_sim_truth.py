"""``htetro sim serve --truth FILE``: the plant's truth as CSV, a row per control cycle."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _support import skip_unless_strict
from htetro import _protocol as p
from htetro.sim.config import load_plant_config
from htetro.sim.host import SimHost
from htetro.sim.native_fut import NativeLibraryError, load_library
from htetro.sim.truth import HEADER, TruthRecorder
from htetro.sim.world import World

try:
    load_library()
except NativeLibraryError as exc:  # pragma: no cover
    skip_unless_strict(f"native simulator not built: {exc}", module=True)

PERIOD_S = 0.066


@pytest.mark.parametrize("emulators", ["python", "native"])
def test_a_row_per_control_cycle_with_the_plants_truth(emulators: str) -> None:
    world = World(load_plant_config(seed=2), emulators=emulators)
    host = SimHost(world)
    host.connect()
    out = io.StringIO()
    host.run(0.5)
    rec = TruthRecorder(world, out)
    host.request(p.SetShape(theta_rad=[math.radians(30.0), 0.0, 0.0]))
    host.run(3.0)
    rec.close()
    lines = out.getvalue().splitlines()
    assert lines[0] == HEADER
    rows = np.array([[float(v) for v in r] for r in csv.reader(lines[1:])])
    # one row per 66 ms cycle of the 3 s (one more or less at either end)
    assert abs(len(rows) - 3.0 / PERIOD_S) <= 2
    dt = np.diff(rows[:, 0])
    assert rows[0, 0] < 2 * PERIOD_S and abs(float(np.median(dt)) - PERIOD_S) < 0.021
    # the last row is the plant's state now, in the file's units
    last = rows[-1]
    assert last[1:4] == pytest.approx(world.plant.pose.tolist(), abs=1e-5)
    assert last[4:7] == pytest.approx(np.degrees(world.plant.theta).tolist(), abs=1e-3)
    assert last[4] > 5.0  # hinge 1 went from 0 towards its 30 deg target, and the file saw it


def test_sim_serve_writes_the_truth_file_while_running_and_on_exit(tmp_path: Path) -> None:
    from htetro.cli import main

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    truth = tmp_path / "truth.csv"
    host_dir = Path(__file__).resolve().parents[2] / "host"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(host_dir), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-m", "htetro.cli", "sim", "serve", "--listen", f"127.0.0.1:{port}",
           "--truth", str(truth)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        time.sleep(0.3)  # the probe's connection has left the server (one client at a time)
        url = f"socket://127.0.0.1:{port}"
        ok = False
        for _ in range(5):  # a busy machine may still hold the probe's client
            ok = main(["--port", url, "--json", "status"]) == 0
            if ok:
                break
            time.sleep(0.5)
        assert ok
        time.sleep(2.5)
        # flushed while running: rows are there before the server stops
        running = truth.read_text().splitlines()
        assert running[0] == HEADER and len(running) > 10
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert proc.returncode == 0
    final = truth.read_text().splitlines()
    assert final[0] == HEADER and len(final) >= len(running)
    assert final[-1].count(",") == 6 and final[-1] == final[-1].strip()  # the last row is whole
    times = [float(r.split(",")[0]) for r in final[1:]]
    assert times == sorted(times) and times[0] >= 0.0
    json.dumps(final)  # plain text
