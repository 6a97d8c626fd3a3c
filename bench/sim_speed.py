"""Simulated seconds per second of the digital twin over the paper's scenario set; prints JSON.

    python3 bench/sim_speed.py [--quick] [--avr] [--plant FILE] [--emulators both|native|python]

``x_realtime_cpu`` divides by this process's CPU time (what one core delivers, whatever else the
machine runs); ``x_realtime_wall`` by the wall clock. ``--quick`` runs one case of each kind.
``--emulators``: the buses' peers, the exchange loop and the plant's geometry in C++ (``native``, the
default of the twin), the readable Python reference of all three (``python``, the twin before the C++
port), or ``both`` (the default: each case run with one then the other, so both see the same machine
load; ``speedup`` is their CPU ratio).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "host"))

from htetro.sim.config import load_plant_config
from htetro.sim.runner import run_scenario
from htetro.sim.scenarios import PAPER_RECONFIG, PAPER_SET, PAPER_TURN

TARGET_X = 300


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--avr", action="store_true")
    ap.add_argument("--plant", default=None)
    ap.add_argument("--emulators", choices=("both", "native", "python"), default="both")
    args = ap.parse_args(argv)
    cfg = load_plant_config(args.plant)
    cases = (PAPER_RECONFIG, PAPER_TURN) if args.quick else PAPER_SET
    both = ["python", "native"] if args.emulators == "both" else [args.emulators]
    kinds = ["python"] if args.avr else both
    totals = {k: {"sim_s": 0.0, "cpu_s": 0.0, "wall_s": 0.0} for k in kinds}
    rows: dict[str, list[dict[str, Any]]] = {k: [] for k in kinds}
    for sc in cases:
        for kind in kinds:
            cpu0, wall0 = time.process_time(), time.perf_counter()
            res = run_scenario(sc, cfg, avr=args.avr, emulators=kind)
            cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
            tot = totals[kind]
            tot["sim_s"] += res.sim_s
            tot["cpu_s"] += cpu
            tot["wall_s"] += wall
            rows[kind].append({"name": sc.name, "sim_s": round(res.sim_s, 2), "cpu_s": round(cpu, 3),
                               "x_realtime_cpu": round(res.sim_s / cpu, 1) if cpu > 0 else None,
                               "ok": res.ok})
    runs = {}
    for kind in kinds:
        tot = totals[kind]
        runs[kind] = {"cases": rows[kind], "sim_s": round(tot["sim_s"], 2), "cpu_s": round(tot["cpu_s"], 3),
                      "wall_s": round(tot["wall_s"], 3),
                      "x_realtime_cpu": round(tot["sim_s"] / tot["cpu_s"], 1),
                      "x_realtime_wall": round(tot["sim_s"] / tot["wall_s"], 1)}
    main_kind = kinds[-1]
    out: dict[str, Any] = {"backend": "avr" if args.avr else "native", "emulators": main_kind,
                           "x_realtime_cpu": runs[main_kind]["x_realtime_cpu"],
                           "x_realtime_wall": runs[main_kind]["x_realtime_wall"], "target_x": TARGET_X}
    if len(kinds) == 2:
        out["x_realtime_cpu_python_reference"] = runs["python"]["x_realtime_cpu"]
        out["speedup"] = round(runs["python"]["cpu_s"] / runs["native"]["cpu_s"], 2)
    out["runs"] = runs
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
