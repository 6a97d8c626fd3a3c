#!/usr/bin/env python3
"""Host-link figures over a TCP socket to the simulated robot (the firmware's own link code), as JSON.

    PYTHONPATH=host python3 bench/link_bench.py [--seconds 5] [--pings 200] [--port socket://HOST:PORT]
                                                [--startup-timeout 180]

Without --port it starts ``htetro sim serve`` on a port the server picks, waits for its ready line
(simulated time follows the wall clock; the serial line inside runs at the firmware's 250000 baud) and
stops it afterwards.

- frame overhead: bytes a frame adds to its payload on the wire;
- command round trip: host_heartbeat -> ack, as seen by htetro.Robot (min / median / p95 / max);
- telemetry: subscribed every control cycle at several control periods (loop_period_ms); a rate is
  "sustained without loss" when every cycle number arrived and the firmware dropped no report.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import queue
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "host"))

from htetro import Robot  # noqa: E402
from htetro import _protocol as p  # noqa: E402
from htetro._link import FRAME_OVERHEAD  # noqa: E402

PERIODS_MS = (66, 33, 20, 15, 12, 10)


# `htetro sim serve` prints this once it listens (htetro/sim/serve.py); the URL follows it.
READY_MARK = " on socket://"
STARTUP_TIMEOUT_S = 180.0  # generous: a loaded machine takes long to import and build the twin


def wait_until_ready(proc: subprocess.Popen[str], timeout_s: float) -> str:
    """The socket:// URL from the server's ready line on stderr. Exits with one clear line when the
    server dies first or says nothing within ``timeout_s``; stderr is drained afterwards too."""
    lines: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=pump, name="sim-serve-stderr", daemon=True).start()
    said: list[str] = []
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=left)
        except queue.Empty:
            break
        if line is None:
            proc.wait()
            raise SystemExit(f"link_bench: 'htetro sim serve' exited (code {proc.returncode}) before it "
                             f"was ready: {''.join(said).strip() or 'no output'}")
        said.append(line)
        if READY_MARK in line:
            return "socket://" + line.split(READY_MARK, 1)[1].split()[0]
    proc.kill()
    proc.wait()
    raise SystemExit(f"link_bench: 'htetro sim serve' was not ready within {timeout_s:.0f} s "
                     f"(raise --startup-timeout on a loaded machine): {''.join(said).strip() or 'no output'}")


def start_server(timeout_s: float = STARTUP_TIMEOUT_S) -> tuple[subprocess.Popen[str], str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "host"))
    proc = subprocess.Popen(  # port 0: the server picks a free one and names it in its ready line
        [sys.executable, "-m", "htetro.cli", "sim", "serve", "--listen", "127.0.0.1:0"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    return proc, wait_until_ready(proc, timeout_s)


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def round_trips(robot: Robot, n: int) -> dict[str, Any]:
    rtts = []
    for _ in range(n):
        t0 = time.perf_counter()
        robot.ping()
        rtts.append((time.perf_counter() - t0) * 1e3)
    return {
        "count": n,
        "min_ms": round(min(rtts), 3),
        "median_ms": round(statistics.median(rtts), 3),
        "p95_ms": round(pct(rtts, 0.95), 3),
        "max_ms": round(max(rtts), 3),
        "retransmits": robot.link_stats.retransmits,
    }


def round_trips_sim_time(n: int, avr: bool) -> dict[str, Any]:
    """host_heartbeat -> ack in the firmware's own (simulated) time: both frames' wire time at the
    line's baud rate plus the firmware's reaction, without any host or socket scheduling."""
    from htetro._link import FrameDecoder, encode_frame
    from htetro.sim.world import World

    world = World(avr=avr)
    try:
        world.run_until(1.5)  # past boot and the bus probes
        world.take_host()
        dec = FrameDecoder()
        rtts = []
        for k in range(n):
            seq = (k + 1) & 0xFF
            got: list[bool] = []

            def acked(seq: int = seq, got: list[bool] = got) -> bool:
                for _s, mid, payload in dec.feed(world.take_host()):
                    if mid == p.Ack.ID and payload[0] == seq:
                        got.append(True)
                return bool(got)

            t0 = world.now_s()
            world.write_host(encode_frame(seq, p.HostHeartbeat()))
            world.run_until(t0 + 0.2, stop=acked)
            if got:
                rtts.append((world.now_s() - t0) * 1e3)
            world.run_until(world.now_s() + 0.003 * (k % 7))  # vary the phase against the loop
        return {
            "firmware": "avr (simavr)" if avr else "native",
            "count": len(rtts),
            "min_ms": round(min(rtts), 3),
            "median_ms": round(statistics.median(rtts), 3),
            "p95_ms": round(pct(rtts, 0.95), 3),
            "max_ms": round(max(rtts), 3),
            "request_wire_ms": round(len(encode_frame(1, p.HostHeartbeat())) * 10 / 250000 * 1e3, 3),
        }
    finally:
        world.close()


def telemetry_at(robot: Robot, period_ms: int, seconds: float) -> dict[str, Any]:
    robot.params["loop_period_ms"] = period_ms
    it = robot.telemetry(timeout=5.0)
    first = next(it)
    cycles = [first.cycle]
    dropped0 = first.link["tx_dropped"]
    last = first
    end = time.monotonic() + seconds
    t0 = time.monotonic()
    for t in it:
        cycles.append(t.cycle)
        last = t
        if time.monotonic() >= end:
            break
    wall = time.monotonic() - t0
    it.close()
    expected = cycles[-1] - cycles[0] + 1
    missing = expected - len(set(cycles))
    fw_dropped = last.link["tx_dropped"] - dropped0
    rate = (len(cycles) - 1) / wall if wall > 0 else 0.0
    frame_bytes = p.encoded_frame_bytes(p.Telemetry.FORMAT.size)
    return {
        "loop_period_ms": period_ms,
        "frames": len(cycles),
        "rate_hz": round(rate, 2),
        "missing_cycles": missing,
        "firmware_dropped": fw_dropped,
        "wire_bytes_per_s": round(rate * frame_bytes),
        "lossless": missing == 0 and fw_dropped == 0,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", default=None, help="socket://HOST:PORT of a running 'htetro sim serve'")
    ap.add_argument("--seconds", type=float, default=5.0, help="per telemetry rate")
    ap.add_argument("--pings", type=int, default=200)
    ap.add_argument("--startup-timeout", type=float, default=STARTUP_TIMEOUT_S,
                    help="seconds to wait for the started server's ready line")
    args = ap.parse_args()
    proc = None
    url = args.port
    if url is None:
        proc, url = start_server(args.startup_timeout)
    try:
        robot = Robot.connect(url, timeout_s=10.0)
        try:
            rtt = round_trips(robot, args.pings)
            rates = [telemetry_at(robot, ms, args.seconds) for ms in PERIODS_MS]
            robot.params["loop_period_ms"] = 66
            stats = robot.link_stats
        finally:
            robot.close()
    finally:
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=10)
    # The same round trip in process (no socket bridge): the link itself plus the 250000 baud line.
    local = Robot.connect("sim", timeout_s=10.0)
    try:
        rtt_in_process = round_trips(local, args.pings)
    finally:
        local.close()
    sim_time = [round_trips_sim_time(args.pings, avr=False)]
    with contextlib.suppress(Exception):  # the simavr back end is optional
        sim_time.append(round_trips_sim_time(min(args.pings, 50), avr=True))
    lossless = [r for r in rates if r["lossless"]]
    best = max(lossless, key=lambda r: r["rate_hz"]) if lossless else None
    out = {
        "link": url if args.port else "socket to 'htetro sim serve' (native firmware, 250000 baud line)",
        "frame_overhead_bytes": FRAME_OVERHEAD,
        "telemetry_frame_bytes": p.encoded_frame_bytes(p.Telemetry.FORMAT.size),
        "command_round_trip": rtt,
        "command_round_trip_in_process_sim": rtt_in_process,
        "command_round_trip_firmware_time": sim_time,
        "telemetry": rates,
        "max_lossless_telemetry_hz": best["rate_hz"] if best else 0.0,
        "host_link_stats": {
            "tx_frames": stats.tx_frames, "rx_frames": stats.rx_frames, "rx_errors": stats.rx_errors,
            "rx_lost": stats.rx_lost, "retransmits": stats.retransmits,
        },
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
