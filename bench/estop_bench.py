#!/usr/bin/env python3
"""E-stop latency under contention, as JSON: from ``Robot.estop()`` to the first telemetry frame that
shows ESTOP with every wheel commanded zero, while two other clients flood the link with requests and
a parameter save is in flight.

    PYTHONPATH=host python3 bench/estop_bench.py [--trials 20] [--port sim] [--flooders 2] [--daemon]

``--port sim`` (the default) is the twin in this process at real time (its clock follows the wall
clock, its serial line runs at the firmware's 250000 baud); any other port (``socket://...``,
``daemon://...``, a device) is used as given. Each flooder is a client of its own when the port is a
daemon (``daemon://``), else a thread sharing the one ``Robot``. ``--daemon`` puts an ``htetro daemon``
(in this process, on a loopback port) in front of ``--port`` and makes every client, the one that
e-stops included, a client of its own over TCP. Each trial: move, wait for the wheels
to turn, start the save and the floods, e-stop at a phase of the control cycle spread evenly over
the trials, time the telemetry, clear.

The target is one control cycle plus the wire time of the e-stop and of one telemetry frame
(<= 0.1 s on the twin): the firmware runs the e-stop when its frame arrives and reports it in the next
cycle's telemetry.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import threading
import time
from collections.abc import Generator
from pathlib import Path
from typing import Any, cast

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "host"))

from htetro import Robot  # noqa: E402
from htetro import _protocol as p  # noqa: E402
from htetro._reports import Telemetry  # noqa: E402
from htetro.errors import HtetroError  # noqa: E402

BAUD = 250000
TWIN_TARGET_S = 0.1


def wire_s(payload_bytes: int) -> float:
    return p.encoded_frame_bytes(payload_bytes) * 10 / BAUD


class Flood:
    """Clients that keep the link busy: heartbeats and parameter reads back to back, and one that
    saves the parameters over and over (a save is in flight most of the time)."""

    def __init__(self, clients: list[Robot], saver: Robot) -> None:
        self.stop = threading.Event()
        self.requests = 0
        self.errors = 0
        self._threads = [threading.Thread(target=self._flood, args=(c,), daemon=True) for c in clients]
        self._threads.append(threading.Thread(target=self._save, args=(saver,), daemon=True))

    def start(self) -> None:
        for t in self._threads:
            t.start()

    def join(self) -> None:
        self.stop.set()
        for t in self._threads:
            t.join(10.0)

    def _flood(self, robot: Robot) -> None:
        while not self.stop.is_set():
            try:
                robot.ping()
                robot.params.get_value("host_timeout_ms", None)
                self.requests += 2
            except HtetroError:
                self.errors += 1  # an abandoned request (the e-stop went first) is expected

    def _save(self, robot: Robot) -> None:
        while not self.stop.is_set():
            try:
                robot.params.save()
                self.requests += 1
            except HtetroError:
                self.errors += 1


def trial(robot: Robot, flood_clients: list[Robot], saver: Robot, phase: float, timeout_s: float) -> float:
    robot.clear()
    robot.move(0.05, 0.0, 0.0)
    for t in robot.telemetry(timeout=5.0):
        if t.state == "LOCOMOTING" and any(t.wheel_cmd_qpps):
            break
    flood = Flood(flood_clients, saver)
    flood.start()
    time.sleep(0.15)  # the floods and a save under way
    frames = cast(Generator[Telemetry, None, None], robot.telemetry(timeout=timeout_s))
    next(frames)  # subscribed before the e-stop
    # At a spread of phases of the control cycle (not always just after a telemetry frame).
    time.sleep(phase * robot.info.control_period_s)
    t0 = time.monotonic()
    robot.estop()
    try:
        for t in frames:
            if t.state == "ESTOP" and not any(t.wheel_cmd_qpps):
                return t.received_s - t0
    finally:
        frames.close()
        flood.join()
    raise AssertionError("unreachable")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--port", default="sim")
    ap.add_argument("--flooders", type=int, default=2)
    ap.add_argument("--daemon", action="store_true", help="serve --port through an htetro daemon")
    ns = ap.parse_args(argv)
    opts: dict[str, Any] = {"speed": 1.0} if ns.port == "sim" else {}
    served = None
    daemon = None
    port = ns.port
    if ns.daemon:
        from htetro._daemon import Daemon

        served = Robot.connect(ns.port, **opts)
        daemon = Daemon(served, ("127.0.0.1", 0), log=open(os.devnull, "w")).start()  # noqa: SIM115
        port, opts = f"daemon://127.0.0.1:{daemon.address[1]}", {}
    robot = Robot.connect(port, **opts)
    extra: list[Robot] = []
    try:
        robot.params["host_timeout_ms"] = 2000
        if port.startswith("daemon://"):
            extra = [Robot.connect(port) for _ in range(ns.flooders + 1)]
            clients, saver = extra[:-1], extra[-1]
        else:
            clients, saver = [robot] * ns.flooders, robot
        period_s = robot.info.control_period_s
        latencies = [trial(robot, clients, saver, i / ns.trials, 5.0) for i in range(ns.trials)]
        robot.clear()
        target_s = period_s + wire_s(0) + wire_s(p.Telemetry.FORMAT.size)
        report = {
            "bench": "estop",
            "port": ns.port,
            "through_daemon": port.startswith("daemon://"),
            "trials": ns.trials,
            "flooding_clients": ns.flooders,
            "param_save_in_flight": True,
            "control_period_s": round(period_s, 4),
            "target_s": round(target_s, 4),
            "median_s": round(statistics.median(latencies), 4),
            "max_s": round(max(latencies), 4),
            "min_s": round(min(latencies), 4),
            "within_target": max(latencies) <= target_s,
            "within_twin_target_0_1_s": max(latencies) <= TWIN_TARGET_S,
            "aborted_requests": robot.link_stats.aborted,
            "urgent_frames": robot.link_stats.urgent_frames,
        }
    finally:
        for r in extra:
            r.close()
        robot.close()
        if daemon is not None and served is not None:
            daemon.close()
            served.close()
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
