"""How a sweep scales with worker processes; prints JSON.

    python3 bench/sweep_scaling.py [--jobs 2] [--seeds 1] [--rounds 2] [--quick]

Runs the same sweep (the paper's scenario set x ``--seeds``) with 1 job and with ``--jobs`` jobs,
alternating, ``--rounds`` times, and reports for each:

- ``throughput_ratio_wall``: runs per wall-clock second with N jobs over with 1 job. On a machine
  other work shares, this is what those others left over, not what the sweep can do;
- ``cpu_per_run_ratio``: CPU seconds per run with 1 job over with N jobs (1.0: the workers do not
  slow each other down: no shared lock, no fight for memory);
- ``busy_share``: of N jobs x the sweep's wall time, the share the workers spent inside runs (pool
  start-up, hand-over and the tail where one worker waits for the last run are the rest);
- ``throughput_ratio_cpu_fair``: N x cpu_per_run_ratio x busy_share / busy_share of 1 job: the
  throughput ratio on N otherwise idle cores, from what was measured.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "host"))

from htetro.sim.campaign import Run, execute
from htetro.sim.config import load_plant_config
from htetro.sim.scenarios import LOCOMOTION_CASES, PAPER_SET, RECONFIG_CASES


def measure(runs: list[Run], jobs: int) -> dict[str, float]:
    wall0 = time.perf_counter()
    cpu = run_wall = 0.0
    for _i, outcome in execute(runs, jobs=jobs):
        cpu += outcome.cpu_s
        run_wall += outcome.wall_s
    wall = time.perf_counter() - wall0
    return {"jobs": jobs, "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
            "runs_per_s": round(len(runs) / wall, 4), "cpu_per_run_s": round(cpu / len(runs), 4),
            "busy_share": round(run_wall / (jobs * wall), 4)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="four reconfigurations and two motions only")
    args = ap.parse_args(argv)
    cases = (RECONFIG_CASES[:4] + LOCOMOTION_CASES[:2]) if args.quick else PAPER_SET
    cfg = load_plant_config()
    seeds = range(1, args.seeds + 1)
    runs = [Run("plant", cfg.replace(seed=s), sc, "default") for s in seeds for sc in cases]
    rounds: list[dict[str, Any]] = []
    for _ in range(args.rounds):
        one = measure(runs, 1)
        many = measure(runs, args.jobs)
        rounds.append({
            "one": one, "many": many,
            "throughput_ratio_wall": round(many["runs_per_s"] / one["runs_per_s"], 3),
            "cpu_per_run_ratio": round(one["cpu_per_run_s"] / many["cpu_per_run_s"], 3),
            "throughput_ratio_cpu_fair": round(args.jobs * one["cpu_per_run_s"] / many["cpu_per_run_s"]
                                               * many["busy_share"] / one["busy_share"], 3),
        })
    out = {"runs": len(runs), "jobs": args.jobs, "rounds": rounds,
           "throughput_ratio_wall_median": statistics.median(r["throughput_ratio_wall"] for r in rounds),
           "throughput_ratio_cpu_fair_median": statistics.median(r["throughput_ratio_cpu_fair"]
                                                                 for r in rounds),
           "target_ratio": 1.8}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
