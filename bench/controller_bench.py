"""Both controllers over a matrix of plants the default was not tuned on, several seeds each (JSON).

Plants (issue 10): the default plant; motor gain error 5 % and 10 %; wheel slip 8 %; hinge friction x10
and x0.1; motor time constant 0.2 s; a 2 deg hinge encoder (the firmware told: enc_cpr 180, settle band
2 deg); wheel speed noise 0.2 rad/s; one wheel not driven (block 3 wheel 1, the firmware's map too); the
combination (gain 5 %, slip 8 %, tau 0.2 s, 2 deg encoder, noise 0.2). Scenarios: six reconfigurations
and four locomotion cases of the paper's set. Per plant and controller, from the plant's truth:

- ``settled_share``: runs whose shape the firmware reported settled (within 150 s);
- ``time_over_bound``: time to a 1 deg band over the straight line's saturation bound
  (``htetro.sim.bounds``), median and max over the reconfigurations;
- ``rmse_deg``: final RMSE, mean and max; ``max_dev_moving_deg``: largest hinge deviation while moving;
- ``drift_m``: block 1's largest drift while reconfiguring; ``heading_drift_deg``;
  ``path_error_m``: largest block-centre distance from the commanded rigid motion; ``handbacks``.

Usage: ``python3 bench/controller_bench.py [--seeds 3] [--jobs N] [--quick] [--out FILE] [--plants A,B]
[--controllers fast] [--kind locomotion] [--set fast_kp=5 ...]``; ``--quick`` is two plants, two seeds,
three scenarios; ``--set`` puts a firmware parameter on every run (a gain checked over the matrix).
Prints the JSON (and writes it to ``--out``).

``--random-changes N [--random-seed S]``: instead of the scenarios, N collision-free straight-line
changes drawn at random (issue 10's "any collision-free straight-line change"): a third from the I
shape, a third between any two shapes, a third small (the largest hinge change 2-20 deg) from any
shape; both shapes clear and the straight line between them the path the firmware takes. The fast
controller on the default plant unless ``--plants`` / ``--controllers`` say otherwise, ``--seeds``
seeds each. Per change the time to the 1 deg band over the saturation bound and over the
acceleration-aware bound (``htetro.sim.bounds.acceleration_bound_s``: the motors' acceleration limit
too, which is all of a short change), final RMSE and block-1 drift; per plant their spread, split at a
saturation bound of 1 s.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "host"))

from htetro import native
from htetro.sim.bounds import acceleration_bound_s, saturation_bound_s
from htetro.sim.campaign import Run, default_jobs, execute
from htetro.sim.config import PlantConfig, load_plant_config
from htetro.sim.scenarios import LOCOMOTION_CASES, RECONFIG_CASES, Scenario

ENCODER_2DEG_PARAMS = {"settle_band_rad": math.radians(2.0), "enc_cpr": 180.0}
UNDRIVEN_MAP = [[1, 2, 11, 12], [21, 22, 31, 32], [0, 42, 51, 52], [61, 62, 71, 72]]

# name: (plant overrides, firmware parameters the robot's owner would set for that hardware)
PLANTS: dict[str, tuple[dict[str, Any], dict[str, float]]] = {
    "default": ({}, {}),
    "gain 5%": ({"motor_gain_error_std": 0.05}, {}),
    "gain 10%": ({"motor_gain_error_std": 0.10}, {}),
    "slip 8%": ({"wheel_slip_std": 0.08}, {}),
    "friction x10": ({"hinge_friction": 0.01}, {}),
    "friction x0.1": ({"hinge_friction": 0.0001}, {}),
    "tau 0.2 s": ({"motor_time_constant_s": 0.2}, {}),
    "encoder 2 deg": ({"hinge_encoder_resolution_deg": 2.0, "encoder_counts_per_rev": 180},
                      ENCODER_2DEG_PARAMS),
    "noise 0.2": ({"wheel_speed_noise_std": 0.2}, {}),
    "wheel b3w1 undriven": ({"wheel_map": UNDRIVEN_MAP}, {"wheel_b3w1": 0.0}),
    "combined": ({"motor_gain_error_std": 0.05, "wheel_slip_std": 0.08, "motor_time_constant_s": 0.2,
                  "hinge_encoder_resolution_deg": 2.0, "encoder_counts_per_rev": 180,
                  "wheel_speed_noise_std": 0.2}, ENCODER_2DEG_PARAMS),
    # issue 19's plants: slow motors, a rough floor, both with the harsh plant's errors, and an
    # encoder coarser than the firmware is told (enc_cpr left at 360: it must notice by itself)
    "tau 0.3 s": ({"motor_time_constant_s": 0.3}, {}),
    "noise 0.3": ({"wheel_speed_noise_std": 0.3}, {}),
    "combined tau 0.3": ({"motor_gain_error_std": 0.05, "wheel_slip_std": 0.08, "motor_time_constant_s": 0.3,
                          "wheel_speed_noise_std": 0.2, "hinge_friction": 0.01}, {}),
    "encoder 2 deg untold": ({"hinge_encoder_resolution_deg": 2.0, "encoder_counts_per_rev": 360}, {}),
    "combined encoder untold": ({"motor_gain_error_std": 0.05, "wheel_slip_std": 0.08,
                                 "motor_time_constant_s": 0.2, "hinge_encoder_resolution_deg": 2.0,
                                 "encoder_counts_per_rev": 360, "wheel_speed_noise_std": 0.2}, {}),
}

SCENARIOS: tuple[Scenario, ...] = (RECONFIG_CASES[0], RECONFIG_CASES[1], RECONFIG_CASES[3], RECONFIG_CASES[4],
                                   RECONFIG_CASES[5], RECONFIG_CASES[8], *LOCOMOTION_CASES[:2],
                                   LOCOMOTION_CASES[4], LOCOMOTION_CASES[9])


SHORT_BOUND_S = 1.0  # random changes: "short" below this saturation bound (the ramps are >= 20 % of it)


def random_changes(count: int, seed: int) -> tuple[Scenario, ...]:
    """``count`` collision-free straight-line changes (whole degrees), drawn in turn from I, between any
    two shapes and small from any shape; deterministic for ``seed``."""
    rng = random.Random(seed)
    out: list[Scenario] = []
    while len(out) < count:
        kind = ("from I", "any", "small")[len(out) % 3]
        start = (0, 0, 0) if kind == "from I" else tuple(rng.randint(0, 180) for _ in range(3))
        if kind == "small":
            size = rng.uniform(2.0, 20.0)
            way = [rng.uniform(-1.0, 1.0) for _ in range(3)]
            longest = max(abs(w) for w in way)
            target = tuple(min(180, max(0, round(a + size * w / longest)))
                           for a, w in zip(start, way, strict=True))
        else:
            target = tuple(rng.randint(0, 180) for _ in range(3))
        if max(abs(a - b) for a, b in zip(start, target, strict=True)) < 2:
            continue  # inside the 1 deg band's reach from the start: nothing to time
        a_rad = [math.radians(v) for v in start]
        b_rad = [math.radians(v) for v in target]
        if native.collides(a_rad) or native.collides(b_rad) or native.plan_path(a_rad, b_rad) != (7,):
            continue
        out.append(Scenario(f"{kind} {list(start)}->{list(target)}", _deg3(start), _deg3(target)))
    return tuple(out)


def _deg3(v: tuple[int, ...]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _spread(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"count": 0}
    return {"count": len(values), "median": round(statistics.median(values), 3), "max": round(max(values), 3),
            "over_1_3": sum(v > 1.3 for v in values), "over_1_1": sum(v > 1.1 for v in values)}


def summarise_changes(rows: list[dict[str, Any]], bounds: dict[str, tuple[float, float]]) -> dict[str, Any]:
    """Random changes of one plant and controller: the two ratios' spread (all, short, long), RMSE,
    drift, and the ten changes farthest over each bound."""
    timed = []
    for r in rows:
        sat, acc = bounds[r["scenario"]]
        t = r.get("settle_time_s")
        if r["settled"] and t is not None:
            timed.append({"change": r["scenario"], "seed": r["seed"], "bound_s": round(sat, 3),
                          "acceleration_bound_s": round(acc, 3), "time_s": round(t, 3),
                          "over_bound": round(t / sat, 3), "over_acceleration_bound": round(t / acc, 3)})
    short = [c for c in timed if c["bound_s"] < SHORT_BOUND_S]
    long = [c for c in timed if c["bound_s"] >= SHORT_BOUND_S]
    return {
        "runs": len(rows),
        "settled_share": round(sum(bool(r["settled"]) for r in rows) / len(rows), 3) if rows else None,
        "time_over_bound": {"all": _spread([c["over_bound"] for c in timed]),
                            f"bound < {SHORT_BOUND_S:g} s": _spread([c["over_bound"] for c in short]),
                            f"bound >= {SHORT_BOUND_S:g} s": _spread([c["over_bound"] for c in long])},
        "time_over_acceleration_bound": {
            "all": _spread([c["over_acceleration_bound"] for c in timed]),
            f"bound < {SHORT_BOUND_S:g} s": _spread([c["over_acceleration_bound"] for c in short]),
            f"bound >= {SHORT_BOUND_S:g} s": _spread([c["over_acceleration_bound"] for c in long])},
        "rmse_deg": {"mean": _stat([r["rmse_deg"] for r in rows], "mean", 3),
                     "max": _stat([r["rmse_deg"] for r in rows], "max", 3)},
        "drift_m": _stat([r["block1_drift_m"] for r in rows], "max", 4),
        "not_settled": sorted(f"{r['scenario']} (seed {r['seed']})" for r in rows if not r["settled"]),
        "worst": sorted(timed, key=lambda c: -c["over_bound"])[:10],
        "worst_over_acceleration_bound": sorted(timed, key=lambda c: -c["over_acceleration_bound"])[:10],
    }


def build_runs(plants: list[str], scenarios: tuple[Scenario, ...], seeds: list[int],
               controllers: tuple[str, ...] = ("paper", "fast"),
               settings: dict[str, float] | None = None) -> list[Run]:
    """Every plant x seed x scenario x controller; ``settings``: firmware parameters on top of each
    plant's own (a gain being tried, say)."""
    runs = []
    for name in plants:
        overrides, params = PLANTS[name]
        firmware = {**params, **(settings or {})}
        for seed in seeds:
            cfg: PlantConfig = load_plant_config(seed=seed, **overrides)
            for sc in scenarios:
                for ctl in controllers:
                    runs.append(Run(name, cfg, sc, ctl, params=tuple(firmware.items())))
    return runs


def _setting(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not sep or not name or not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"expected NAME=NUMBER (a firmware parameter), got {text!r}")
    return name, number


def _names(known: list[str], what: str) -> Callable[[str], list[str]]:
    def parse(text: str) -> list[str]:
        names = [n.strip() for n in text.split(",") if n.strip()]
        unknown = [n for n in names if n not in known]
        if unknown or not names:
            raise argparse.ArgumentTypeError(f"unknown {what} {', '.join(unknown) or text!r}; "
                                             f"known: {', '.join(known)}")
        return names
    return parse


def _stat(values: list[float], how: str, nd: int) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return None
    out = {"max": max(vals), "mean": statistics.fmean(vals), "median": statistics.median(vals)}[how]
    return round(out, nd)


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    rec = [r for r in rows if r["kind"] == "reconfiguration"]
    loc = [r for r in rows if r["kind"] == "locomotion"]
    ratios = []
    for r in rec:
        bound = saturation_bound_s(r["start_deg"], r["target_deg"])
        if bound > 0 and r.get("settle_time_s") is not None and r["settled"]:
            ratios.append(r["settle_time_s"] / bound)
    return {
        "runs": len(rows),
        "settled_share": round(sum(bool(r["settled"]) for r in rows) / len(rows), 3),
        "time_over_bound": {"median": _stat(ratios, "median", 2), "max": _stat(ratios, "max", 2)},
        "rmse_deg": {"mean": _stat([r["rmse_deg"] for r in rows], "mean", 2),
                     "max": _stat([r["rmse_deg"] for r in rows], "max", 2)},
        "max_dev_moving_deg": _stat([r["max_dev_deg"] for r in loc], "max", 2),
        "drift_m": _stat([r["block1_drift_m"] for r in rows], "max", 4),
        "heading_drift_deg": _stat([r["heading_drift_deg"] for r in rows], "max", 2),
        "path_error_m": _stat([r["path_error_m"] for r in loc], "max", 4),
        "handbacks": sum(int(r.get("handbacks") or 0) for r in rows),
        "not_settled": sorted({f"{r['scenario']} (seed {r['seed']})" for r in rows if not r["settled"]}),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=None)
    ap.add_argument("--plants", type=_names(list(PLANTS), "plant"), default=None,
                    help="comma-separated plant names (default: all)")
    ap.add_argument("--controllers", type=_names(["paper", "fast"], "controller"), default=None,
                    help="paper, fast or both (default)")
    ap.add_argument("--kind", choices=("reconfiguration", "locomotion"), default=None,
                    help="only the reconfigurations or only the locomotion cases")
    ap.add_argument("--set", type=_setting, action="append", default=[], metavar="NAME=NUMBER",
                    help="a firmware parameter for every run, on top of the plant's (repeatable)")
    ap.add_argument("--random-changes", type=int, default=0, metavar="N",
                    help="N random collision-free straight-line changes instead of the scenarios")
    ap.add_argument("--random-seed", type=int, default=1, help="draws of --random-changes (default 1)")
    ns = ap.parse_args()
    changes = ns.random_changes > 0
    plants = ns.plants or (["default", "combined"] if ns.quick else ["default"] if changes else list(PLANTS))
    seeds = list(range(1, (2 if ns.quick else ns.seeds) + 1))
    scenarios = SCENARIOS[:2] + SCENARIOS[6:7] if ns.quick else SCENARIOS
    if changes:
        scenarios = random_changes(ns.random_changes, ns.random_seed)
    if ns.kind:
        scenarios = tuple(sc for sc in scenarios if sc.kind == ns.kind)
    controllers = tuple(ns.controllers or (("fast",) if changes else ("paper", "fast")))
    settings = dict(ns.set)
    runs = build_runs(plants, scenarios, seeds, controllers, settings)
    rows: list[dict[str, Any] | None] = [None] * len(runs)
    wall0, cpu_s = time.perf_counter(), 0.0
    for n, (i, outcome) in enumerate(execute(runs, jobs=ns.jobs or default_jobs()), 1):
        rows[i] = outcome.row
        cpu_s += outcome.cpu_s
        print(f"\r{n}/{len(runs)}", end="", file=sys.stderr)
    print(file=sys.stderr)
    bounds = {sc.name: (saturation_bound_s(sc.start_deg, sc.shape_deg),
                        acceleration_bound_s(sc.start_deg, sc.shape_deg))
              for sc in scenarios} if changes else {}
    table: dict[str, dict[str, Any]] = {}
    for name in plants:
        table[name] = {}
        for ctl in controllers:
            sel = [r for r in rows if r is not None and r["plant"] == name and r["controller"] == ctl]
            table[name][ctl] = summarise_changes(sel, bounds) if changes else summarise(sel)
    result = {"seeds": seeds, "scenarios": [sc.name for sc in scenarios], "settings": settings,
              **({"random_changes": ns.random_changes, "random_seed": ns.random_seed} if changes else {}),
              "plants": {n: {"plant": PLANTS[n][0], "firmware": PLANTS[n][1]} for n in plants},
              "results": table, "wall_s": round(time.perf_counter() - wall0, 1), "cpu_s": round(cpu_s, 1)}
    text = json.dumps(result, indent=1)
    if ns.out:
        Path(ns.out).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
