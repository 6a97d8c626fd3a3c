"""``htetro sweep``: every combination of plants x scenarios x seeds x controllers on the twin.

    htetro sweep --plants plants/ --scenarios cases.json --seeds 5 --controller both --out sweep-out
    htetro sweep --seeds 1,4,9 --set settle_ms=500 --jobs 2
    htetro sweep --cluster tcp://scheduler:8786 ...      # pip install 'htetro[cluster]'

Writes, in ``--out``: ``results.csv`` and ``results.json`` (one row per run, in the sweep's order
whatever order the runs finished in), ``summary.md`` (per plant and controller: settled share, time
against the saturation bound, RMSE, max deviation, drift, path error, each with its spread over the
runs), ``runs.jsonl`` (every finished run as it finishes, with its CPU time: what makes a sweep
resumable) and a few plots. Started again with the same ``--out``, a sweep runs only what is missing
(or what changed: a run is named by its plant, scenario, seed and settings).

Each run's randomness comes only from its plant and seed, so the results are the same for any
``--jobs`` and on a cluster. Exit code 0 when every run ended as it should, 1 when one did not, 2 on
bad input.
"""

from __future__ import annotations

import argparse
import csv
import functools
import io
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from .campaign import (
    CONTROLLERS,
    CampaignError,
    Outcome,
    Run,
    check_settings,
    default_controller,
    default_jobs,
    execute,
    parse_settings,
)
from .config import ConfigError, PlantConfig, load_plant_config, plant_file, sample_plants
from .scenarios import PAPER_SET, Scenario, ScenarioError, load_scenarios, sample_scenarios

RESULT_COLUMNS = ("plant", "scenario", "kind", "seed", "controller", "settings", "ok", "settled", "error",
                  "rmse_deg", "final_deg", "reconfig_time_s", "bound_s", "time_vs_bound", "block1_drift_m",
                  "max_dev_deg", "path_error_m", "handbacks", "start_deg", "target_deg", "sim_s")
MAX_SEEDS = 100_000


# ------------------------------------------------------------------------------------------- input

def parse_seeds(text: str) -> list[int]:
    """``N`` (seeds 1..N), a list ``1,4,9`` and ranges ``3-7`` (``7-7`` or ``7,`` for seed 7 alone)."""
    text = text.strip()
    if text.isdigit():
        n = int(text)
        if not 1 <= n <= MAX_SEEDS:
            raise CampaignError(f"--seeds {text}: a count of seeds must be 1..{MAX_SEEDS}")
        return list(range(1, n + 1))
    seeds: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        lo, sep, hi = part.partition("-")
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise CampaignError(f"--seeds {text!r}: expected N, a list 1,4,9 or a range 3-7")
        a, b = int(lo), int(hi) if sep else int(lo)
        if b < a or b - a >= MAX_SEEDS:
            raise CampaignError(f"--seeds {text!r}: range {part} is empty or too long")
        seeds += range(a, b + 1)
    if not seeds:
        raise CampaignError(f"--seeds {text!r}: no seed")
    if len(set(seeds)) != len(seeds):
        raise CampaignError(f"--seeds {text!r}: a seed is given twice")
    return seeds


def load_plants(spec: str | None) -> list[tuple[str, PlantConfig]]:
    """(name, config) of a plant file, or of every ``*.toml`` in a directory (sorted by name)."""
    if spec is None:
        return [("plant", load_plant_config())]
    path = plant_file(spec)
    if path.is_dir():
        files = sorted(path.glob("*.toml"))
        if not files:
            raise CampaignError(f"--plants {spec}: no *.toml plant file in this directory")
    elif path.exists():
        files = [path]
    else:
        raise CampaignError(f"--plants {spec}: no such file or directory")
    return [(f.stem, load_plant_config(f)) for f in files]


def controllers_of(choice: str | None) -> list[str]:
    if choice is None:
        return ["default"]
    return list(CONTROLLERS) if choice == "both" else [choice]


def build_runs(plants: Sequence[tuple[str, PlantConfig]], scenarios: Sequence[Scenario], seeds: Sequence[int],
               controllers: Sequence[str], settings: dict[str, float], set_controller: bool = True,
               ) -> list[Run]:
    params = tuple(sorted(settings.items()))
    return [Run(name, cfg.replace(seed=seed), sc, ctl, params, set_controller=set_controller)
            for name, cfg in plants for sc in scenarios for seed in seeds for ctl in controllers]


# ------------------------------------------------------------------------------------------ bounds

def saturation_bound_s(run: Run) -> float | None:
    """The time the shape change takes at the motor limit (htetro.sim.bounds), when that is there."""
    sc = run.scenario
    return _bound(tuple(sc.start_deg), tuple(sc.shape_deg), run.plant.motor_top_speed_rad_s)


@functools.lru_cache(maxsize=4096)
def _bound(start_deg: tuple[float, ...], target_deg: tuple[float, ...],
           motor_max_rad_s: float) -> float | None:
    """One bound per shape change and motor, however many seeds and controllers ran it."""
    try:
        from . import bounds  # type: ignore[attr-defined,unused-ignore]
    except ImportError:
        return None
    fn = getattr(bounds, "saturation_bound_s", None)
    if fn is None:
        return None
    value = fn(start_deg, target_deg, motor_max_rad_s=motor_max_rad_s)
    return None if value is None else float(value)


def with_bound(row: dict[str, Any], run: Run) -> dict[str, Any]:
    bound = saturation_bound_s(run)
    t = row.get("reconfig_time_s")
    row["bound_s"] = None if bound is None else round(bound, 3)
    row["time_vs_bound"] = round(t / bound, 3) if bound and t is not None and row.get("settled") else None
    return row


# ----------------------------------------------------------------------------------------- running

class Progress:
    """A one-line progress bar on stderr (a line per tenth when stderr is not a terminal)."""

    def __init__(self, total: int, done: int, out: TextIO = sys.stderr) -> None:
        self.total, self.done, self.out = total, done, out
        self.t0 = time.perf_counter()
        self.started_at = done
        self.tty = out.isatty()
        self._last_tenth = -1
        self.show()

    def step(self, label: str = "") -> None:
        self.done += 1
        self.show(label)

    def show(self, label: str = "") -> None:
        if self.total == 0:
            return
        frac = self.done / self.total
        width = 30
        bar = "#" * round(frac * width) + "." * (width - round(frac * width))
        ran = self.done - self.started_at
        el = time.perf_counter() - self.t0
        eta = el / ran * (self.total - self.done) if ran else math.nan
        text = f"[{bar}] {self.done}/{self.total} runs" + ("" if math.isnan(eta) else f", {eta:.0f} s left")
        if self.tty:
            self.out.write(f"\r{text}  {label[:40]:<40}")
            if self.done == self.total:
                self.out.write("\n")
        elif int(frac * 10) != self._last_tenth or self.done == self.total:
            self._last_tenth = int(frac * 10)
            self.out.write(text + "\n")
        self.out.flush()


def read_done(path: Path) -> dict[str, dict[str, Any]]:
    """The runs a previous start finished (runs.jsonl), by key; a torn last line is ignored."""
    done: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # the line being written when the sweep was stopped
        if isinstance(rec, dict) and isinstance(rec.get("row"), dict) and "key" in rec["row"]:
            done[rec["row"]["key"]] = rec
    return done


def run_sweep(runs: Sequence[Run], out: Path, jobs: int = 1, cluster: str | None = None,
              progress: bool = True) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Runs what ``out/runs.jsonl`` does not have yet, then writes every output file. Returns the rows
    (in ``runs`` order) and the timing."""
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / "runs.jsonl"
    done = read_done(log_path)
    todo = [r for r in runs if r.key() not in done]
    bar = Progress(len(runs), len(runs) - len(todo)) if progress else None
    wall0 = time.perf_counter()
    cpu_s = 0.0
    with open(log_path, "a") as log:
        if log.tell() > 0 and not log_path.read_bytes().endswith(b"\n"):
            log.write("\n")  # end the line a stopped sweep tore, so the next record starts clean
        for i, outcome in execute(todo, jobs=jobs, cluster=cluster):
            rec = _record(outcome)
            log.write(json.dumps(rec) + "\n")
            log.flush()
            done[outcome.row["key"]] = rec
            cpu_s += outcome.cpu_s
            if bar is not None:
                bar.step(todo[i].scenario.name)
    wall = time.perf_counter() - wall0
    rows = [with_bound(dict(done[r.key()]["row"]), r) for r in runs]
    sim_s = sum(float(done[r.key()]["row"].get("sim_s") or 0.0) for r in todo)
    timing = {"runs": len(runs), "ran": len(todo), "resumed": len(runs) - len(todo),
              "jobs": jobs if cluster is None else None, "cluster": cluster, "wall_s": round(wall, 3),
              "cpu_s_workers": round(cpu_s, 3), "sim_s": round(sim_s, 2),
              "runs_per_hour": round(len(todo) / wall * 3600, 1) if todo and wall > 0 else None,
              "x_realtime_wall": round(sim_s / wall, 1) if todo and wall > 0 else None,
              "x_realtime_cpu": round(sim_s / cpu_s, 1) if cpu_s > 0 else None}
    write_outputs(out, rows, timing)
    return rows, timing


def _record(outcome: Outcome) -> dict[str, Any]:
    return {"row": outcome.row, "cpu_s": round(outcome.cpu_s, 4), "wall_s": round(outcome.wall_s, 4)}


# ----------------------------------------------------------------------------------------- outputs

def write_outputs(out: Path, rows: list[dict[str, Any]], timing: dict[str, Any]) -> None:
    (out / "results.json").write_text(json.dumps(rows, indent=1) + "\n")
    (out / "results.csv").write_text(results_csv(rows))
    (out / "timing.json").write_text(json.dumps(timing, indent=2) + "\n")
    plots = write_plots(out, rows)
    (out / "summary.md").write_text(render_summary(rows, plots))


def results_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    extra = sorted({k for r in rows for k in r} - set(RESULT_COLUMNS) - {"key"})
    w = csv.writer(buf, lineterminator="\n")
    cols = [*RESULT_COLUMNS, *extra]
    w.writerow(cols)
    for r in rows:
        w.writerow([_csv_cell(r.get(c)) for c in cols])
    return buf.getvalue()


def _csv_cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, list):
        return " ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v)
    return v


def _spread(values: Sequence[float | None], nd: int, scale: float = 1.0) -> str:
    """mean ± std [min, max] of the values that exist."""
    vals = [v * scale for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return "-"
    a = np.array(vals)
    if len(a) == 1:
        return f"{a[0]:.{nd}f}"
    return f"{a.mean():.{nd}f} ± {a.std(ddof=1):.{nd}f} [{a.min():.{nd}f}, {a.max():.{nd}f}]"


def groups(rows: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    out: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault((r["plant"], r["controller"]), []).append(r)
    return out


def render_summary(rows: list[dict[str, Any]], plots: list[tuple[str, str]]) -> str:
    seeds = sorted({r["seed"] for r in rows})
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    lines = ["# Sweep summary", "",
             f"{len(rows)} runs: {len(groups(rows))} plant/controller pairs x {len(scen)} scenarios x "
             f"{len(seeds)} seeds ({', '.join(map(str, seeds[:12]))}{', ...' if len(seeds) > 12 else ''}). "
             "Figures are from the plant's true state; each cell is mean ± std [min, max] over the runs "
             "(scenarios x seeds) that have the figure. A reconfiguration's time is until the firmware "
             "reported the shape settled: the time to the settle band plus the settle confirmation "
             "(settle_ms, 1 s by default), as reconfig_time_s in results.csv.", "",
             "| plant | controller | runs | ok | settled | time to settled / saturation bound | RMSE deg "
             "| max dev deg (moving) | block-1 drift cm | path error cm |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for (plant, ctl), rs in groups(rows).items():
        n = len(rs)
        settled = sum(1 for r in rs if r.get("settled"))
        ok = sum(1 for r in rs if r.get("ok"))
        lines.append(
            f"| {plant} | {ctl} | {n} | {ok}/{n} | {settled / n:.0%} | "
            f"{_spread([r.get('time_vs_bound') for r in rs], 2)} | "
            f"{_spread([r.get('rmse_deg') for r in rs], 2)} | "
            f"{_spread([r.get('max_dev_deg') for r in rs], 2)} | "
            f"{_spread([r.get('block1_drift_m') for r in rs], 1, 100.0)} | "
            f"{_spread([r.get('path_error_m') for r in rs], 1, 100.0)} |")
    if all(r.get("bound_s") is None for r in rows):
        lines += ["", "The saturation bound needs `htetro.sim.bounds` (not in this build): that column is "
                  "empty."]
    lines += ["", "## Per scenario", "", "| plant | controller | scenario | settled | time to settled s | "
              "RMSE deg | max dev deg | path error cm |", "|---|---|---|---|---|---|---|---|"]
    for (plant, ctl), rs in groups(rows).items():
        for name in scen:
            sr = [r for r in rs if r["scenario"] == name]
            if not sr:
                continue
            lines.append(f"| {plant} | {ctl} | {name} | {sum(1 for r in sr if r.get('settled'))}/{len(sr)} | "
                         f"{_spread([r.get('reconfig_time_s') for r in sr], 1)} | "
                         f"{_spread([r.get('rmse_deg') for r in sr], 2)} | "
                         f"{_spread([r.get('max_dev_deg') for r in sr], 2)} | "
                         f"{_spread([r.get('path_error_m') for r in sr], 1, 100.0)} |")
    failed = [r for r in rows if not r.get("ok")]
    if failed:
        lines += ["", "## Runs that did not end as they should", ""]
        lines += [f"- {r['plant']} / {r['controller']} / {r['scenario']} / seed {r['seed']}: {r.get('error')}"
                  for r in failed[:50]]
        if len(failed) > 50:
            lines.append(f"- ... and {len(failed) - 50} more (results.csv)")
    if plots:
        lines += ["", "## Figures", ""]
        lines += [f"![{caption}]({file})\n\n{caption}\n" for file, caption in plots]
    return "\n".join(lines) + "\n"


def write_plots(out: Path, rows: list[dict[str, Any]]) -> list[tuple[str, str]]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - matplotlib is a dependency
        return []
    made: list[tuple[str, str]] = []
    gs = groups(rows)
    labels = [f"{p}\n{c}" for p, c in gs]
    metrics = (("rmse_deg", "RMSE after settling (deg)", 1.0),
               ("max_dev_deg", "max hinge deviation moving (deg)", 1.0),
               ("path_error_m", "path error (cm)", 100.0), ("block1_drift_m", "block-1 drift (cm)", 100.0))
    fig, axes = plt.subplots(1, len(metrics), figsize=(4 * len(metrics), 3.8))
    for ax, (key, title, scale) in zip(axes, metrics, strict=True):
        data = [[r[key] * scale for r in rs if r.get(key) is not None] for rs in gs.values()]
        pos = [i for i, d in enumerate(data) if d]
        if pos:
            ax.boxplot([data[i] for i in pos], positions=pos, widths=0.6)
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, fontsize=7)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(out / "spread.png", dpi=100)
    plt.close(fig)
    made.append(("spread.png", "Spread of each figure over scenarios and seeds, per plant and controller"))

    timed = [r for r in rows if r.get("bound_s") and r.get("reconfig_time_s") is not None]
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    for (p, c), rs in gs.items():
        pts = [(r["bound_s"], r["reconfig_time_s"]) for r in rs if r in timed]
        if not pts:
            pts = [(abs(np.subtract(r["target_deg"], r["start_deg"])).sum(), r["reconfig_time_s"]) for r in rs
                   if r.get("reconfig_time_s") is not None]
        if pts:
            x, y = zip(*pts, strict=True)
            ax.scatter(x, y, s=12, label=f"{p} / {c}")
    ax.set_xlabel("saturation bound (s)" if timed else "total hinge travel (deg)")
    ax.set_ylabel("reconfiguration time (s)")
    if timed:
        top = max(r["bound_s"] for r in timed)
        ax.plot([0, top], [0, top], color="k", lw=0.6, ls="--", label="the bound")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "time.png", dpi=100)
    plt.close(fig)
    made.append(("time.png", "Reconfiguration time of every run against " +
                 ("its saturation bound" if timed else "the hinges' total travel")))
    return made


# --------------------------------------------------------------------------------------------- CLI

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="htetro sweep", description=__doc__.splitlines()[0].replace("``", ""),
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="examples:\n" + "\n".join(__doc__.splitlines()[2:5]))
    ap.add_argument("--plants", default=None, help="plant file (TOML), a directory of them or a sample: "
                    f"{', '.join(sample_plants())} (default: the packaged plant.toml)")
    ap.add_argument("--scenarios", default=None, help="JSON list of scenarios or a sample: "
                    f"{', '.join(sample_scenarios())} (default: the paper's set)")
    ap.add_argument("--seeds", default="1", help="N (seeds 1..N), a list 1,4,9 or a range 3-7 (default 1)")
    ap.add_argument("--controller", choices=["paper", "fast", "both"], default=None,
                    help="the firmware's controller parameter (default: not set; rows name the firmware's "
                    "own)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a firmware parameter for every run (repeatable)")
    ap.add_argument("--out", default="sweep-out", help="output directory (default %(default)s)")
    ap.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    ap.add_argument("--cluster", default=None, metavar="ADDRESS",
                    help="run on this Dask scheduler (tcp://host:8786) instead of local workers")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ns = build_parser().parse_args(list(argv) if argv is not None else None)
    try:
        if ns.jobs is not None and ns.jobs < 1:
            raise CampaignError(f"--jobs {ns.jobs}: must be at least 1")
        plants = load_plants(ns.plants)
        scenarios = load_scenarios(ns.scenarios) if ns.scenarios else list(PAPER_SET)
        seeds = parse_seeds(ns.seeds)
        settings = parse_settings(ns.set)
        controllers = controllers_of(ns.controller)
        probe = dict(settings)
        for ctl in controllers:  # every setting a run will make, checked once before the first run
            if ctl in CONTROLLERS:
                check_settings({**probe, "controller": float(CONTROLLERS.index(ctl))}, plants[0][1])
        set_controller = controllers != ["default"]
        if not set_controller:
            check_settings(probe, plants[0][1])
            controllers = [default_controller(plants[0][1])]  # named, though nothing is set
        runs = build_runs(plants, scenarios, seeds, controllers, settings, set_controller)
        out = Path(ns.out)
        jobs = ns.jobs if ns.jobs is not None else default_jobs()
        print(f"htetro sweep: {len(runs)} runs ({len(plants)} plants x {len(scenarios)} scenarios x "
              f"{len(seeds)} seeds x {len(controllers)} controllers) -> {out}"
              + (f" on {ns.cluster}" if ns.cluster else f", {jobs} jobs"), file=sys.stderr)
        rows, timing = run_sweep(runs, out, jobs=jobs, cluster=ns.cluster, progress=not ns.no_progress)
    except (CampaignError, ConfigError, ScenarioError) as exc:
        print(f"htetro sweep: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"htetro sweep: {exc}", file=sys.stderr)
        return 2
    bad = sum(1 for r in rows if not r.get("ok"))
    print(f"htetro sweep: {len(rows)} runs ({timing['resumed']} from before), {bad} not ok, "
          f"{timing['wall_s']:.1f} s -> {out}/summary.md", file=sys.stderr)
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
