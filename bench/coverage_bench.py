"""Coverage benchmark: the project's maps x the shape modes (any, I, O, tetrominoes); prints JSON.

    python3 bench/coverage_bench.py                  # plans: coverage, predicted time, planning CPU time
    python3 bench/coverage_bench.py --twin           # and runs every plan on the twin (plant truth)
    python3 bench/coverage_bench.py --random 8       # random rooms (seeds 1..8) instead of the benchmark
    python3 bench/coverage_bench.py --markdown       # the README's table too (on stderr)

Per map and mode: ``coverage_of_reachable`` (share of the free area some shape can reach from the start,
see htetro/coverage/planner.py), ``coverage_of_free``, ``time_s`` (the planner's estimate; measured on the
twin with ``--twin``), ``shape_changes``, ``wall_contacts`` (twin only), ``planning_cpu_s`` (one core,
process time, the first plan of a map including its kernels). The summary has the averages per mode and
the checks of the issue's targets.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "host"))

from htetro.coverage import maps
from htetro.coverage.mapfile import load_map
from htetro.coverage.planner import MODES, Planner, Start


def _twin(yaml: Path, start: tuple[float, float, float], mode: str, out: Path, seed: int,
          plant: str | None) -> dict[str, Any]:
    from htetro.coverage import cli

    args = ["--map", str(yaml), "--start", ",".join(f"{v:g}" for v in start), "--out", str(out),
            "--shapes", mode, "--seed", str(seed)]
    if plant:
        args += ["--plant", plant]
    cli.main(args)
    rep: dict[str, Any] = json.loads((out / "report.json").read_text())
    return rep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--twin", action="store_true", help="run every plan on the twin too")
    ap.add_argument("--random", type=int, default=0, help="N random rooms (seeds 1..N) instead")
    ap.add_argument("--seed", type=int, default=1, help="twin plant seed")
    ap.add_argument("--plant", default=None, help="twin plant file")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--out", default=None, help="keep the twin runs' outputs here")
    args = ap.parse_args(argv)
    gens = [maps.random_room(s) for s in range(1, args.random + 1)] if args.random else maps.benchmark_maps()
    modes = args.modes.split(",")
    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="htetro-cover-"))
    rows: list[dict[str, Any]] = []
    for g in gens:
        yaml = g.save(work / "maps")
        occ = load_map(yaml)
        planner = Planner(occ)
        for mode in modes:
            c0 = time.process_time()
            plan = planner.plan(Start(*g.start), mode)
            cpu = time.process_time() - c0
            s = plan.summary()
            row: dict[str, Any] = {
                "map": g.name, "mode": mode, "free_area_m2": s["free_area_m2"],
                "reachable_area_m2": s["reachable_area_m2"],
                "coverage_of_reachable": s["predicted_coverage_of_reachable"],
                "coverage_of_free": s["predicted_coverage_of_free"],
                "time_s": s["predicted_time_s"], "path_length_m": s["path_length_m"],
                "shape_changes": s["shape_changes"], "rotations": s["rotations"],
                "planning_cpu_s": round(cpu, 2), "source": "plan",
            }
            if args.twin:
                rep = _twin(yaml, g.start, mode, work / f"{g.name}-{mode}", args.seed, args.plant)
                row.update({"source": "twin", "coverage_of_reachable": rep["coverage_of_reachable"],
                            "coverage_of_free": rep["coverage_fraction"], "time_s": rep["time_s"],
                            "path_length_m": rep["path_length_m"], "shape_changes": rep["shape_changes"],
                            "wall_contacts": rep["wall_contacts"], "replans": rep["replans"],
                            "finished": rep["finished"], "planned_time_s": s["predicted_time_s"],
                            "planned_coverage_of_reachable": s["predicted_coverage_of_reachable"]})
            rows.append(row)
            print(json.dumps(row), file=sys.stderr)
    summary: dict[str, Any] = {}
    for mode in modes:
        mine = [r for r in rows if r["mode"] == mode]
        summary[mode] = {
            "mean_coverage_of_reachable": round(sum(r["coverage_of_reachable"] for r in mine) / len(mine), 4),
            "mean_coverage_of_free": round(sum(r["coverage_of_free"] for r in mine) / len(mine), 4),
            "mean_time_s": round(sum(r["time_s"] for r in mine) / len(mine), 1),
            "min_coverage_of_reachable": min(r["coverage_of_reachable"] for r in mine),
            "max_wall_contacts": max((r.get("wall_contacts") or 0) for r in mine) if args.twin else None,
        }
    checks: dict[str, Any] = {}
    if "any" in summary:
        anyr = [r for r in rows if r["mode"] == "any"]
        checks["any_at_least_95pc_everywhere"] = all(r["coverage_of_reachable"] >= 0.95 for r in anyr)
        if args.twin:
            checks["any_zero_contacts_everywhere"] = all(r.get("wall_contacts") == 0 for r in anyr)
        if "tetrominoes" in summary:
            a, t = summary["any"], summary["tetrominoes"]
            checks["any_beats_tetrominoes_on_average"] = (
                a["mean_coverage_of_reachable"] > t["mean_coverage_of_reachable"]
                or a["mean_time_s"] < t["mean_time_s"])
        room = [r for r in anyr if r["map"] == "room"]
        if room:
            checks["room_planning_cpu_s"] = room[0]["planning_cpu_s"]
    print(json.dumps({"rows": rows, "summary": summary, "checks": checks}, indent=1))
    if args.markdown:
        print(markdown(rows, modes), file=sys.stderr)
    return 0


def markdown(rows: list[dict[str, Any]], modes: list[str]) -> str:
    head = "| map | free m² | reachable m² | " + " | ".join(modes) + " |"
    sep = "|---|---|---|" + "---|" * len(modes)
    lines = [head, sep]
    for name in dict.fromkeys(r["map"] for r in rows):
        mine = {r["mode"]: r for r in rows if r["map"] == name}
        first = next(iter(mine.values()))
        cells = []
        for m in modes:
            r = mine[m]
            c = f"{r['coverage_of_reachable'] * 100:.1f} %, {r['time_s']:.0f} s"
            if "wall_contacts" in r:
                c += f", {r['wall_contacts']} contacts"
            cells.append(c)
        lines.append(f"| {name} | {first['free_area_m2']:.2f} | {first['reachable_area_m2']:.2f} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
