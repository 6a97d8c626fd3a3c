"""Memory of ``htetro monitor`` over a long simulated run, with and without --plot (JSON on stdout).

    .venv/bin/python bench/monitor_memory.py [--seconds 20] [--sim-speed 20]

Runs the real CLI in this process against the simulated robot (every telemetry frame, one per 66 ms
control cycle of simulated time) and samples Python's traced memory (tracemalloc) while it runs,
counting only what the host side holds: allocations made in the simulator's own modules
(``htetro/sim``, which keeps a trace of its plant) and by imports are left out.
Without --plot nothing is kept per frame, so memory stays flat; with --plot every row is kept for
the figure (what the monitor did before, plot or not). The growth is given per frame and per hour
of a real robot (15.15 frames a second).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
import tracemalloc
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "host"))

from htetro import cli

FRAMES_PER_HOUR = 3600 / 0.066


def measure(seconds: float, speed: float, plot: bool) -> dict[str, Any]:
    frames = [0]
    real_telemetry = cli._monitor_row

    def counting_row(t: Any, t0: float) -> list[Any]:
        frames[0] += 1
        return real_telemetry(t, t0)

    cli._monitor_row = counting_row  # type: ignore[assignment]
    samples: list[tuple[int, int]] = []
    done = threading.Event()
    host_only = [tracemalloc.Filter(False, "*/htetro/sim/*"), tracemalloc.Filter(False, "<frozen importlib*"),
                 tracemalloc.Filter(False, tracemalloc.__file__)]

    def sample() -> None:
        while not done.wait(1.0):
            n = frames[0]
            snap = tracemalloc.take_snapshot().filter_traces(host_only)
            samples.append((n, sum(t.size for t in snap.traces)))

    with tempfile.TemporaryDirectory() as tmp:
        argv = ["--port", "sim", "--sim-speed", str(speed), "monitor", "--quiet", "--for", str(seconds)]
        if plot:
            argv += ["--plot", str(Path(tmp) / "plot.png")]
        tracemalloc.start(1)
        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        t0 = time.monotonic()
        try:
            code = cli.main(argv)
        finally:
            done.set()
            sampler.join()
            tracemalloc.stop()
            cli._monitor_row = real_telemetry  # type: ignore[assignment]
    # growth between the first and the last sample that saw frames (start-up excluded)
    # (the end of streaming: the first sample that saw the last frame, before any plotting)
    seen = [s for s in samples if s[0] > 0]
    first = seen[len(seen) // 10]
    last = next(s for s in seen if s[0] == seen[-1][0])
    per_frame = (last[1] - first[1]) / max(1, last[0] - first[0])
    return {
        "plot": plot,
        "exit_code": code,
        "wall_s": round(time.monotonic() - t0, 1),
        "frames": frames[0],
        "host_bytes_at_first_sample": first[1],
        "host_bytes_at_last_sample": last[1],
        "growth_bytes_per_frame": round(per_frame, 1),
        "growth_mb_per_robot_hour": round(per_frame * FRAMES_PER_HOUR / 1e6, 2),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="wall seconds of each run")
    ap.add_argument("--sim-speed", type=float, default=20.0)
    a = ap.parse_args()
    runs = [measure(a.seconds, a.sim_speed, plot=False), measure(a.seconds, a.sim_speed, plot=True)]
    print(json.dumps({"bench": "monitor_memory", "sim_speed": a.sim_speed, "runs": runs}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
