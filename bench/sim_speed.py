"""Simulated seconds per second of the digital twin over the paper's scenario set; prints JSON.

    python3 bench/sim_speed.py [--quick] [--avr] [--plant FILE]

``x_realtime_cpu`` divides by this process's CPU time (what one core delivers, whatever else the
machine runs); ``x_realtime_wall`` by the wall clock. ``--quick`` runs one case of each kind.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "host"))

from htetro.sim.config import load_plant_config
from htetro.sim.runner import run_scenario
from htetro.sim.scenarios import PAPER_RECONFIG, PAPER_SET, PAPER_TURN


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--avr", action="store_true")
    ap.add_argument("--plant", default=None)
    args = ap.parse_args(argv)
    cfg = load_plant_config(args.plant)
    cases = (PAPER_RECONFIG, PAPER_TURN) if args.quick else PAPER_SET
    rows = []
    sim_total = cpu_total = wall_total = 0.0
    for sc in cases:
        cpu0, wall0 = time.process_time(), time.perf_counter()
        res = run_scenario(sc, cfg, avr=args.avr)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        sim_total += res.sim_s
        cpu_total += cpu
        wall_total += wall
        rows.append({"name": sc.name, "sim_s": round(res.sim_s, 2), "cpu_s": round(cpu, 3),
                     "x_realtime_cpu": round(res.sim_s / cpu, 1) if cpu > 0 else None, "ok": res.ok})
    out = {"backend": "avr" if args.avr else "native", "cases": rows, "sim_s": round(sim_total, 2),
           "cpu_s": round(cpu_total, 3), "wall_s": round(wall_total, 3),
           "x_realtime_cpu": round(sim_total / cpu_total, 1),
           "x_realtime_wall": round(sim_total / wall_total, 1),
           "target_x": 100}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
