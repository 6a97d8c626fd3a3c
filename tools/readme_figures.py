#!/usr/bin/env python3
"""The README's measured tables, written from the benches' committed JSON (bench/results/).

    python3 tools/readme_figures.py            # rewrite every generated block of README.md
    python3 tools/readme_figures.py --check    # exit 1, naming the blocks, when README.md disagrees

A generated block sits between ``<!-- figures: NAME -->`` and ``<!-- /figures: NAME -->``; everything
between the markers is this script's, never edit it by hand. To refresh the figures, run the bench
that writes the block's JSON (each SOURCES entry says how), commit the JSON, then run this script.
tests/python/test_readme_figures.py fails when README.md and the committed JSON disagree.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "bench" / "results"

# block name -> (JSON file under bench/results, the command that writes it)
SOURCES: dict[str, tuple[str, str]] = {
    "demo": ("demo_both_seed1.json", "htetro demo --controller both --seed 1 --no-plots --out demo-out && "
             "cp demo-out/report.json bench/results/demo_both_seed1.json"),
    "controller-plants": ("controller_plants.json", "python3 bench/controller_bench.py --seeds 3 "
                          "--out bench/results/controller_plants.json"),
    "random-changes": ("random_changes.json", "python3 bench/controller_bench.py --random-changes 100 "
                       "--seeds 3 --out bench/results/random_changes.json"),
    "coverage-twin": ("coverage_twin.json",
                      "python3 bench/coverage_bench.py --twin --maps room,two_rooms,alcoves,furniture,l_room "
                      "> bench/results/coverage_twin.json"),
    "coverage-plans": ("coverage_plans.json", "python3 bench/coverage_bench.py --modes any,I --big "
                       "> bench/results/coverage_plans.json"),
}

MAP_LABELS = {
    "room": "room (10 m²)",
    "two_rooms": "two_rooms (0.45 m corridor)",
    "alcoves": "alcoves (closets behind 0.45 m necks)",
    "furniture": "furniture (legs)",
}
TO_THE_BAND = ("the time from set-shape to every hinge inside the 1 deg band for good (not the settled "
               "report, which comes settle_ms later)")


def _para(text: str) -> str:
    return textwrap.fill(text, width=110, break_on_hyphens=False, break_long_words=False)


def _f(value: float | None, digits: int, scale: float = 1.0) -> str:
    return "-" if value is None else f"{value * scale:.{digits}f}"


def _row(*cells: object) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


_BOUNDS: dict[str, float] = {}


def demo(data: dict[str, Any]) -> str:
    sys.path.insert(0, str(ROOT / "host"))
    from htetro.sim.bounds import saturation_bound_s
    from htetro.sim.scenarios import PAPER_SET

    shapes = {s.name: (s.start_deg, s.shape_deg) for s in PAPER_SET}
    by_ctl = {ctl: {c["name"]: c for c in rep["cases"]} for ctl, rep in data["controllers"].items()}
    fast, paper = by_ctl["fast"], by_ctl["paper"]
    head = ("reconfiguration", "bound s", "fast: to the band s", "x bound", "fast: settled report s",
            "paper: to the band s", "paper: settled report s", "fast: final RMSE deg", "fast: drift cm")
    lines = [_para(f"From `{SOURCES['demo'][1]}`. To the band: from set-shape to every hinge inside the "
                   "1 deg band for good; settled report: when the firmware reports the shape settled, "
                   "settle_ms (1 s) of confirmation later. Bound: the straight line's saturation bound."), "",
             _row(*head), _row(*["---"] * len(head))]
    for name, c in fast.items():
        if name not in shapes or c.get("max_dev_deg") is not None:  # the reconfigurations only
            continue
        if name not in _BOUNDS:  # the same geometry every time: computed once a process
            _BOUNDS[name] = saturation_bound_s(*shapes[name])
        bound = _BOUNDS[name]
        p = paper[name]
        lines.append(_row(name.removeprefix("reconfig "), f"{bound:.2f}", _f(c["settle_time_s"], 2),
                          f"{c['settle_time_s'] / bound:.2f}x", _f(c["reconfig_time_s"], 2),
                          _f(p["settle_time_s"], 1), _f(p["reconfig_time_s"], 1), _f(c["rmse_deg"], 2),
                          _f(c["block1_drift_m"], 1, 100)))
    moving = [c for c in fast.values() if c.get("max_dev_deg") is not None]
    dev, rmse = [c["max_dev_deg"] for c in moving], [c["rmse_deg"] for c in moving]
    lines += ["", _para(f"The fast controller's {len(moving)} locomotion cases: max hinge deviation while "
                        f"moving {min(dev):.2f}-{max(dev):.2f} deg, final RMSE {min(rmse):.2f}-"
                        f"{max(rmse):.2f} deg.")]
    return "\n".join(lines)


def controller_plants(data: dict[str, Any]) -> str:
    runs = sum(r["runs"] for by_ctl in data["results"].values() for r in by_ctl.values())
    seeds = ", ".join(map(str, data["seeds"]))
    head = ("plant", "controller", "settled", "time to the 1 deg band / bound, median (max)",
            "RMSE deg, mean (max)", "max dev moving deg", "drift cm", "heading drift deg", "path error cm",
            "hand-backs")
    lines = [_para(f"From `{SOURCES['controller-plants'][1]}` ({runs} runs, seeds {seeds}). Time / bound: "
                   f"{TO_THE_BAND} over the straight line's saturation bound, median (max) over the "
                   "reconfigurations."), "", _row(*head), _row(*["---"] * len(head))]
    for plant, by_ctl in data["results"].items():
        for ctl, r in by_ctl.items():
            tob, rmse = r["time_over_bound"], r["rmse_deg"]
            lines.append(_row(
                plant, ctl, f"{r['settled_share'] * 100:.0f} %",
                f"{_f(tob['median'], 2)} ({_f(tob['max'], 2)})",
                f"{_f(rmse['mean'], 2)} ({_f(rmse['max'], 2)})", _f(r["max_dev_moving_deg"], 2),
                _f(r["drift_m"], 1, 100), _f(r["heading_drift_deg"], 1), _f(r["path_error_m"], 1, 100),
                r["handbacks"]))
    return "\n".join(lines)


def random_changes(data: dict[str, Any]) -> str:
    (plant, by_ctl), = data["results"].items()
    (ctl, r), = by_ctl.items()
    settled, rmse = round(r["settled_share"] * r["runs"]), r["rmse_deg"]
    head = ("time to the 1 deg band over", "changes", "runs", "median", "max", "over 1.1x", "over 1.3x")
    lines = [_para(f"From `{SOURCES['random-changes'][1]}` ({data['random_changes']} changes x "
                   f"{len(data['seeds'])} seeds = {r['runs']} runs, {ctl} controller, {plant} plant): "
                   f"{settled} of {r['runs']} settled; final RMSE mean {_f(rmse['mean'], 2)}, max "
                   f"{_f(rmse['max'], 2)} deg; block-1 drift at most {_f(r['drift_m'], 1, 100)} cm. Time: "
                   f"{TO_THE_BAND}, over each bound."), "", _row(*head), _row(*["---"] * len(head))]
    for key, name in (("time_over_bound", "saturation bound"),
                      ("time_over_acceleration_bound", "acceleration-aware bound")):
        for part, s in r[key].items():
            lines.append(_row(name, part, s["count"], f"{s['median']:.2f}x", f"{s['max']:.2f}x",
                              s["over_1_1"], s["over_1_3"]))
    return "\n".join(lines)


def coverage_twin(data: dict[str, Any]) -> str:
    rows, modes = data["rows"], list(data["summary"])
    lines = [
        _para(f"From `{SOURCES['coverage-twin'][1]}`. Each cell: coverage of the free area (the report's "
        "coverage_fraction, plant truth), the run's time (the firmware's clock: simulated s on the twin), "
        "wall contacts (any overlap of a block with a non-free cell)."),
        "",
        "| map | free m² | reachable m² | " + " | ".join(modes) + " |",
        "|---|---|---|" + "---|" * len(modes),
    ]
    for name in dict.fromkeys(r["map"] for r in rows):
        mine = {r["mode"]: r for r in rows if r["map"] == name}
        first = next(iter(mine.values()))
        cells = [f"{mine[m]['coverage_of_free'] * 100:.1f} %, {mine[m]['time_s']:.0f} s, "
                 f"{mine[m].get('wall_contacts', '-')}" for m in modes]
        lines.append(f"| {MAP_LABELS.get(name, name)} | {first['free_area_m2']:.2f} | "
                     f"{first['reachable_area_m2']:.2f} | " + " | ".join(cells) + " |")
    means = []
    for m in modes:
        mine_m = [r for r in rows if r["mode"] == m]
        means.append(f"{sum(r['coverage_of_free'] for r in mine_m) / len(mine_m) * 100:.1f} %, "
                     f"{data['summary'][m]['mean_time_s']:.0f} s")
    lines.append("| mean | | | " + " | ".join(means) + " |")
    return "\n".join(lines)


def coverage_plans(data: dict[str, Any]) -> str:
    """The planner's figures: the table bench/coverage_bench.py --markdown prints, from the JSON."""
    bench = _load_bench("coverage_bench.py")
    modes = list(dict.fromkeys(r["mode"] for r in data["rows"]))
    return (_para(f"From `{SOURCES['coverage-plans'][1]}`. Times are the planner's estimates of the run "
                  "on the firmware's clock at the plan's speed (no twin run); coverage is of the free area.")
            + "\n\n" + bench.markdown(data["rows"], modes))


def _load_bench(name: str) -> Any:
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"_bench_{name[:-3]}", ROOT / "bench" / name)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


RENDER: dict[str, Callable[[dict[str, Any]], str]] = {
    "demo": demo,
    "controller-plants": controller_plants,
    "random-changes": random_changes,
    "coverage-twin": coverage_twin,
    "coverage-plans": coverage_plans,
}


def render(results: Path = RESULTS) -> dict[str, str]:
    """Every block's text, from the JSON under ``results``."""
    return {name: RENDER[name](json.loads((results / SOURCES[name][0]).read_text(encoding="utf-8")))
            for name in SOURCES}


def _block(name: str) -> re.Pattern[str]:
    return re.compile(rf"(<!-- figures: {re.escape(name)} -->\n)(.*?)(<!-- /figures: {re.escape(name)} -->)",
                      re.DOTALL)


def update(readme: str, blocks: dict[str, str]) -> tuple[str, list[str]]:
    """``readme`` with every block replaced, and the names of the blocks it lacks."""
    missing = []
    for name, text in blocks.items():
        pattern = _block(name)
        if not pattern.search(readme):
            missing.append(name)
            continue
        readme = pattern.sub(lambda m, text=text: m.group(1) + text + "\n" + m.group(3), readme)
    return readme, missing


def disagreements(readme: str, blocks: dict[str, str]) -> list[str]:
    """The blocks of ``readme`` that are missing or differ from ``blocks``."""
    wanted, missing = update(readme, blocks)
    found = list(missing)
    for name in blocks:
        if name in missing:
            continue
        have, want = _block(name).search(readme), _block(name).search(wanted)
        if have is None or want is None or have.group(2) != want.group(2):
            found.append(name)
    return found


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 when README.md disagrees")
    args = ap.parse_args(argv)
    readme = README.read_text(encoding="utf-8")
    blocks = render()
    if args.check:
        bad = disagreements(readme, blocks)
        for name in bad:
            print(f"README.md: block {name} disagrees with bench/results/{SOURCES[name][0]} "
                  f"(run python3 tools/readme_figures.py)", file=sys.stderr)
        return 1 if bad else 0
    new, missing = update(readme, blocks)
    if missing:
        print(f"README.md has no markers for {', '.join(missing)}", file=sys.stderr)
        return 1
    README.write_text(new, encoding="utf-8")
    print(f"README.md: {len(blocks)} blocks written from bench/results/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
