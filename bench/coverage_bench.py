"""Coverage benchmark: maps x shape modes, time against two references; prints JSON.

    python3 bench/coverage_bench.py                  # plans of the benchmark maps and the new ones
    python3 bench/coverage_bench.py --big            # and the 200 m^2 hall
    python3 bench/coverage_bench.py --twin           # and runs every plan on the twin (plant truth)
    python3 bench/coverage_bench.py --random 8       # random rooms (seeds 1..8) instead
    python3 bench/coverage_bench.py --markdown       # the README's table too (on stderr)

Per map and mode: ``coverage_of_free`` (the report's ``coverage_fraction``), ``coverage_of_reachable``
(of the free area some shape can reach from the start, htetro/coverage/planner.py), ``time_s`` (the
planner's estimate; measured on the twin with ``--twin``), and the two references: ``bound_s`` = free area
/ (1.0 m x speed) (the I shape's swath sideways, no overlap, no travel) and ``boustrophedon`` = the best
fixed-shape boustrophedon of bench/boustrophedon.py on the same map (every shape of the ``any`` library,
both headings, both lane directions; its own time and coverage). ``planning_cpu_s`` and
``planning_peak_rss_mb`` are the plan's, measured in a fresh process (one core, process time; the peak
resident memory of the whole process, interpreter and libraries included). The summary checks the
issue's targets: time <= 1.3 x bound on the open hall, time <= the boustrophedon's on every map,
coverage of the free area >= 97 %, 40 m^2 planned in <= 10 s and 300 MB, 200 m^2 in <= 60 s and 1 GB.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "host"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import boustrophedon  # bench/boustrophedon.py

from htetro.coverage import maps
from htetro.coverage.mapfile import crop_to_free, load_map
from htetro.coverage.planner import MODES, Planner, Start

SPEED_M_S = 0.08
NEW_MAPS = ["hall", "office", "round_room", "diagonal", "narrow"]


def _generated(name: str) -> maps.GeneratedMap:
    if name.startswith("random_"):
        return maps.random_room(int(name.split("_", 1)[1]))
    return maps.EXAMPLES[name]()


def plan_in_this_process(name: str, modes: list[str], work: Path) -> dict[str, Any]:
    """Plans one map in every mode (the first mode's cost is the cold one: kernels included), then the
    boustrophedon reference. Returns rows and the reference."""
    g = _generated(name)
    occ = crop_to_free(load_map(g.save(work)))
    planner = Planner(occ)
    rows = []
    for mode in modes:
        c0 = time.process_time()
        plan = planner.plan(Start(*g.start), mode)
        cpu = time.process_time() - c0
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        s = plan.summary()
        rows.append({
            "map": g.name, "mode": mode, "free_area_m2": s["free_area_m2"],
            "reachable_area_m2": s["reachable_area_m2"],
            "coverage_of_reachable": s["predicted_coverage_of_reachable"],
            "coverage_of_free": s["predicted_coverage_of_free"],
            "time_s": s["predicted_time_s"], "path_length_m": s["path_length_m"],
            "shape_changes": s["shape_changes"], "rotations": s["rotations"], "tour": s.get("tour"),
            "planning_cpu_s": round(cpu, 2), "planning_peak_rss_mb": round(peak, 1), "source": "plan",
        })
    c0 = time.process_time()
    best, runs = boustrophedon.best(occ, g.start, speed_m_s=SPEED_M_S)
    ref = {"boustrophedon": None if best is None else best.to_dict(),
           "boustrophedon_cpu_s": round(time.process_time() - c0, 2), "boustrophedon_runs": len(runs),
           "bound_s": round(boustrophedon.lower_bound_s(float(occ.free.sum()) * occ.cell_area_m2,
                                                         SPEED_M_S), 1)}
    for r in rows:
        r.update(ref)
        r["time_vs_bound"] = round(r["time_s"] / ref["bound_s"], 3)
        if best is not None:
            r["time_vs_boustrophedon"] = round(r["time_s"] / best.time_s, 3)
    return {"rows": rows}


def _child(name: str, modes: list[str], work: Path) -> list[dict[str, Any]]:
    """The same in a fresh process, so that its peak memory is this map's alone."""
    out = subprocess.run([sys.executable, __file__, "--one", name, "--modes", ",".join(modes),
                          "--out", str(work)], capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"coverage_bench: planning {name} failed: {out.stderr.strip().splitlines()[-1:]}")
    rows: list[dict[str, Any]] = json.loads(out.stdout)["rows"]
    return rows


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
    ap.add_argument("--big", action="store_true", help="the 200 m^2 hall too")
    ap.add_argument("--maps", default=None, help="comma-separated map names instead")
    ap.add_argument("--seed", type=int, default=1, help="twin plant seed")
    ap.add_argument("--plant", default=None, help="twin plant file")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--out", default=None, help="keep the maps and the twin runs' outputs here")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)  # the child process of one map
    args = ap.parse_args(argv)
    modes = args.modes.split(",")
    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="htetro-cover-"))
    if args.one:
        print(json.dumps(plan_in_this_process(args.one, modes, work / "maps")))
        return 0
    if args.maps:
        names = args.maps.split(",")
    elif args.random:
        names = [f"random_{s}" for s in range(1, args.random + 1)]
    else:
        names = list(maps.BENCHMARK) + NEW_MAPS + (["big_hall"] if args.big else [])
    rows: list[dict[str, Any]] = []
    for name in names:
        for row in _child(name, modes, work):
            if args.twin:
                g = _generated(name)
                rep = _twin(work / "maps" / f"{g.name}.yaml", g.start, row["mode"],
                            work / f"{g.name}-{row['mode']}", args.seed, args.plant)
                row.update({"source": "twin", "coverage_of_reachable": rep["coverage_of_reachable"],
                            "coverage_of_free": rep["coverage_fraction"], "planned_time_s": row["time_s"],
                            "time_s": rep["time_s"], "path_length_m": rep["path_length_m"],
                            "shape_changes": rep["shape_changes"], "wall_contacts": rep["wall_contacts"],
                            "replans": rep["replans"], "finished": rep["finished"]})
                row["time_vs_bound"] = round(row["time_s"] / row["bound_s"], 3)
                if row.get("boustrophedon"):
                    row["time_vs_boustrophedon"] = round(row["time_s"] / row["boustrophedon"]["time_s"], 3)
            rows.append(row)
            print(json.dumps(row), file=sys.stderr)
    summary: dict[str, Any] = {}
    for mode in modes:
        mine = [r for r in rows if r["mode"] == mode]
        summary[mode] = {
            "mean_coverage_of_free": round(sum(r["coverage_of_free"] for r in mine) / len(mine), 4),
            "mean_coverage_of_reachable": round(sum(r["coverage_of_reachable"] for r in mine) / len(mine), 4),
            "mean_time_s": round(sum(r["time_s"] for r in mine) / len(mine), 1),
            "min_coverage_of_free": min(r["coverage_of_free"] for r in mine),
            "max_wall_contacts": max((r.get("wall_contacts") or 0) for r in mine) if args.twin else None,
        }
    print(json.dumps({"rows": rows, "summary": summary, "checks": checks(rows)}, indent=1))
    if args.markdown:
        print(markdown(rows, modes), file=sys.stderr)
    return 0


def checks(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The issue's targets, each with the maps where it does not hold."""
    anyr = [r for r in rows if r["mode"] == "any"]
    out: dict[str, Any] = {}
    if not anyr:
        return out
    out["coverage_of_free_below_97pc"] = [r["map"] for r in anyr if r["coverage_of_free"] < 0.97]
    out["slower_than_boustrophedon"] = [r["map"] for r in anyr if r.get("time_vs_boustrophedon", 0) > 1.0]
    hall = [r for r in anyr if r["map"] == "hall"]
    if hall:
        out["hall_time_vs_bound"] = hall[0]["time_vs_bound"]
        out["hall_within_1.3x_bound"] = hall[0]["time_vs_bound"] <= 1.3
        out["hall_planning_cpu_s"] = hall[0]["planning_cpu_s"]
        out["hall_planning_peak_rss_mb"] = hall[0]["planning_peak_rss_mb"]
    big = [r for r in anyr if r["map"] == "big_hall"]
    if big:
        out["big_hall_planning_cpu_s"] = big[0]["planning_cpu_s"]
        out["big_hall_planning_peak_rss_mb"] = big[0]["planning_peak_rss_mb"]
    if any("wall_contacts" in r for r in anyr):
        out["any_zero_contacts_everywhere"] = all(r.get("wall_contacts") == 0 for r in anyr)
    return out


def markdown(rows: list[dict[str, Any]], modes: list[str]) -> str:
    head = ("| map | free m² | bound s | boustrophedon (shape, swath): s, cover | "
            + " | ".join(modes) + " | plan CPU s, peak MB (any) |")
    sep = "|---|---|---|---|" + "---|" * len(modes) + "---|"
    lines = [head, sep]
    for name in dict.fromkeys(r["map"] for r in rows):
        mine = {r["mode"]: r for r in rows if r["map"] == name}
        first = next(iter(mine.values()))
        b = first.get("boustrophedon")
        ref = (f"{b['shape']} {b['swath_m']:g} m: {b['time_s']:.0f} s, {b['coverage_of_free'] * 100:.1f} %"
               if b else "none")
        cells = []
        for m in modes:
            r = mine[m]
            c = (f"{r['coverage_of_free'] * 100:.1f} %, {r['time_s']:.0f} s ({r['time_vs_bound']:.2f}x bound"
                 + (f", {r['time_vs_boustrophedon']:.2f}x b." if "time_vs_boustrophedon" in r else "") + ")")
            if "wall_contacts" in r:
                c += f", {r['wall_contacts']} contacts"
            cells.append(c)
        cost = mine.get("any", first)
        lines.append(f"| {name} | {first['free_area_m2']:.2f} | {first['bound_s']:.0f} | {ref} | "
                     + " | ".join(cells)
                     + f" | {cost['planning_cpu_s']:.1f}, {cost['planning_peak_rss_mb']:.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
