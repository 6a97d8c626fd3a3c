#!/usr/bin/env python3
"""Costs of the live views and recordings, as JSON.

- ``topics_us_per_frame``: one telemetry frame onto every Foxglove topic (the mapping, the kinematic
  core's block poses, encoding) with an MCAP file as the sink, and with no sink at all;
- ``mcap_bytes_per_frame`` and ``mcap_mb_per_hour`` at the firmware's 15 telemetry frames a second;
- ``dash_publish_us_per_frame`` and ``dash_frame_bytes``: the dashboard's share of a frame, and one
  server-sent frame's size;
- ``sse_latency_ms``: a frame published to the dashboard until a client has read it (p50, p95);
- ``bridge_latency_ms``: a frame published by the bridge until a Foxglove WebSocket client has it.

    .venv/bin/python bench/viz_bench.py [--frames N]   # needs the [viz] extra
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import struct
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "host"))

from htetro.viz.dash import Dashboard, frame_of
from htetro.viz.replay import RecordedFrame
from htetro.viz.scene import Tracker

FRAME_RATE_HZ = 1 / 0.066


def synthetic(n: int) -> list[RecordedFrame]:
    """A robot bending hinge 1 while driving a slow arc: every number changes every frame."""
    out = []
    for k in range(n):
        t = k * 0.066
        theta = (min(90.0, 5.0 * t), 20.0 + 10.0 * math.sin(t / 3), 90.0)
        pose = (0.05 * t * math.cos(0.01 * t), 0.05 * t * math.sin(0.01 * t), 0.01 * t)
        out.append(RecordedFrame(
            time_s=t, cycle=k, state="LOCOMOTING", faults=[], theta_deg=theta, target_deg=(90.0, 20.0, 90.0),
            wheel_cmd_qpps=tuple(range(100, 116)), wheel_meas_qpps=tuple(range(98, 114)),
            buses={"roboclaw": {"transactions": 10 * k, "crc_errors": 0, "timeouts": 0},
                   "encoder": {"transactions": 3 * k, "crc_errors": 0, "timeouts": 0}},
            link={"rx_frames": k, "rx_errors": 0, "rx_duplicates": 0, "tx_frames": k, "tx_dropped": 0,
                  "rx_overruns": 0},
            overruns=0, loop_last_us=900, loop_max_us=1200, block1_twist_cmd=(0.05, 0.0, 0.01), pose=pose,
            odom_flags=["VALID"]))
    return out


def bench_topics(frames: list[RecordedFrame], tmp: Path) -> dict[str, Any]:
    from foxglove import Context, open_mcap

    from htetro.viz.topics import Topics

    out: dict[str, Any] = {}
    for sink in ("mcap", "none"):
        ctx = Context()
        path = tmp / f"bench-{sink}.mcap"
        writer = open_mcap(path, context=ctx) if sink == "mcap" else None
        topics = Topics(ctx, Tracker())
        t0 = time.perf_counter()
        for k, f in enumerate(frames):
            topics.telemetry(f, 1_700_000_000_000_000_000 + round(k * 0.066e9))
        dt = time.perf_counter() - t0
        if writer is not None:
            writer.close()
            size = path.stat().st_size
            out["mcap_bytes_per_frame"] = round(size / len(frames), 1)
            out["mcap_mb_per_hour"] = round(size / len(frames) * FRAME_RATE_HZ * 3600 / 1e6, 1)
        out[f"topics_us_per_frame_{sink}_sink"] = round(dt / len(frames) * 1e6, 1)
    return out


def bench_dash(frames: list[RecordedFrame]) -> dict[str, Any]:
    dash = Dashboard(None, "127.0.0.1", 0, info={"recording": "bench"})
    try:
        t0 = time.perf_counter()
        for f in frames:
            dash.publish(f)
        publish_us = (time.perf_counter() - t0) / len(frames) * 1e6
        pl = dash.tracker.update(frames[-1].theta_deg, frames[-1].pose)
        frame_bytes = len(json.dumps(frame_of(frames[-1], pl, 0.25)))
        latencies = _sse_latencies(dash, frames[:200])
    finally:
        dash.close()
    return {"dash_publish_us_per_frame": round(publish_us, 1), "dash_frame_bytes": frame_bytes,
            "sse_latency_ms": _pct(latencies)}


def _sse_latencies(dash: Dashboard, frames: list[RecordedFrame]) -> list[float]:
    sent: dict[int, float] = {}
    got: list[float] = []
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    stream = opener.open(dash.url + "events", timeout=10)
    ready = threading.Event()

    def read() -> None:
        ready.set()
        for raw in stream:
            line = raw.decode()
            if line.startswith("data: ") and '"cycle"' in line:
                cycle = json.loads(line[6:])["cycle"]
                if cycle in sent:
                    got.append((time.perf_counter() - sent[cycle]) * 1e3)
                if cycle == frames[-1].cycle:
                    return

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    ready.wait()
    time.sleep(0.2)
    for f in frames:  # slower than the dashboard's 20 Hz cap, so no frame is skipped by design
        sent[f.cycle] = time.perf_counter()
        dash.publish(f)
        time.sleep(0.06)
    reader.join(timeout=5)
    stream.close()
    return got


def bench_bridge(n: int) -> dict[str, Any]:
    from websockets.sync.client import connect

    from htetro import Robot
    from htetro.viz.bridge import Bridge
    from htetro.viz.topics import STATE_TOPIC

    robot = Robot.connect("sim")
    bridge = Bridge(robot, "127.0.0.1", 0)
    runner = threading.Thread(target=bridge.run, daemon=True)
    runner.start()
    latencies: list[float] = []
    try:
        with connect(bridge.url, subprotocols=["foxglove.sdk.v1"], proxy=None) as ws:  # type: ignore[list-item]
            channel = None
            while channel is None:
                msg = json.loads(ws.recv())
                if msg["op"] == "advertise":
                    channel = next((c["id"] for c in msg["channels"] if c["topic"] == STATE_TOPIC), None)
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel}]}))
            while len(latencies) < n:
                m = ws.recv()
                if isinstance(m, bytes) and m[0] == 1:
                    (log_time,) = struct.unpack_from("<Q", m, 5)
                    latencies.append((time.time_ns() - log_time) / 1e6)
    finally:
        bridge.close()
        runner.join(timeout=5)
        robot.close()
    return {"bridge_latency_ms": _pct(latencies), "bridge_frames": len(latencies)}


def _pct(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    values = sorted(values)
    p95 = values[int(0.95 * (len(values) - 1))]
    return {"p50": round(statistics.median(values), 2), "p95": round(p95, 2), "n": len(values)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000, help="synthetic frames for the mapping figures")
    ap.add_argument("--bridge-frames", type=int, default=60, help="live frames for the bridge latency")
    ns = ap.parse_args()
    frames = synthetic(ns.frames)
    with tempfile.TemporaryDirectory() as tmp:
        result = {"frames": ns.frames, **bench_topics(frames, Path(tmp)), **bench_dash(frames),
                  **bench_bridge(ns.bridge_frames)}
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
