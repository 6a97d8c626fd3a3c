"""``htetro demo``: the paper's experiments (or a scenario file) on the simulated robot, with a report.

Writes ``DIR/report.json`` (per case: final_deg, rmse_deg, max_dev_deg, block1_drift_m, reconfig_time_s,
path_error_m, settled, settle_time_s, motion_start_s, heading_drift_deg, handbacks; summary: controller,
reconfig_rmse_deg, locomotion_max_dev_deg, block1_drift_max_m, sim_speed_x_realtime), ``DIR/report.md``
(every figure beside the paper's), ``DIR/traj/<case>.csv`` (block 1's true pose and the hinge angles,
``t_s,x_m,y_m,heading_rad,theta1_deg,theta2_deg,theta3_deg``, t from the case's first command, one row
per 40 ms) and PNG plots in the style of the paper's Figs. 7-10. ``--controller both`` does all of that
for each controller in ``DIR/paper`` and ``DIR/fast`` and puts them side by side in ``DIR/report.md``
(``DIR/report.json``: ``{"controllers": {"paper": report, "fast": report}}``). Exit code 0 when every
scenario ran to its end, 1 when one did not, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .campaign import CONTROLLERS, Run, default_jobs, execute
from .config import ConfigError, PlantConfig, load_plant_config, sample_plants
from .plant import chain_pose
from .runner import CaseResult
from .scenarios import (
    PAPER_RECONFIG,
    PAPER_SET,
    PAPER_STRAIGHT,
    PAPER_TURN,
    Scenario,
    ScenarioError,
    load_scenarios,
    sample_scenarios,
)

# docs/model.md "Reported results": what the paper measured on the hardware.
PAPER = {
    "reconfig_final_deg": [37.0, 23.0, 90.0],
    "reconfig_rmse_deg": 2.08,
    "reconfig_overall_rmse_deg": 2.17,
    "block1_drift_m": 0.03,            # up to 2 cm (X) and 3 cm (Y)
    "turn_max_dev_deg": 3.0,
    "turn_c1_moved_m": 0.04,
    "locomotion_max_dev_deg": 4.0,
    "reconfig_time_s": 25.0,
}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="htetro demo", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="The paper's experiments (or a scenario file) on the simulated robot: report.md,\n"
                    "report.json and plots in --out. A reconfiguration's time there is until the firmware\n"
                    "reports the shape settled: the time to the settle band plus settle_ms (1 s).",
        epilog="examples:\n"
               "  htetro demo\n"
               "  htetro demo --controller both --out demo-out\n"
               "  htetro demo --plant my_plant.toml --scenarios cases.json --seed 2 --avr")
    ap.add_argument("--out", default="demo-out", help="output directory (default %(default)s)")
    ap.add_argument("--plant", default=None, help="plant file (TOML) or a sample: "
                    f"{', '.join(sample_plants())} (default: the packaged plant.toml)")
    ap.add_argument("--scenarios", default=None, help="JSON list of scenarios or a sample: "
                    f"{', '.join(sample_scenarios())} (default: the paper's set)")
    ap.add_argument("--seed", type=int, default=None, help="seed for the plant's disturbances")
    ap.add_argument("--avr", action="store_true",
                    help="run firmware.elf in simavr instead of the native build")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    ap.add_argument("--controller", choices=["paper", "fast", "both"], default="fast",
                    help="the firmware's controller (default %(default)s); both: each in DIR/paper and "
                         "DIR/fast, side by side in DIR/report.md")
    ap.add_argument("--jobs", type=int, default=None,
                    help="worker processes (default: all cores; the results are the same for any number)")
    ap.add_argument("--mcap", metavar="DIR", default=None,
                    help="also record each scenario to DIR/NN-name.mcap for Foxglove (needs htetro[viz]); "
                         "DIR/CONTROLLER/NN-name.mcap with --controller both")
    return ap


def _args(args: Sequence[str] | argparse.Namespace | None) -> argparse.Namespace:
    if isinstance(args, argparse.Namespace):
        ns = build_parser().parse_args([])
        for k, v in vars(args).items():
            setattr(ns, k, v)
        return ns
    return build_parser().parse_args(list(args) if args is not None else None)


def summarise(results: list[CaseResult], sim_s: float, wall_s: float) -> dict[str, Any]:
    rec = [r for r in results if r.kind == "reconfiguration" and r.rmse_deg is not None]
    loc = [r for r in results if r.kind == "locomotion" and r.max_dev_deg is not None]
    drifts = [r.block1_drift_m for r in results if r.block1_drift_m is not None]
    squares = [r.rmse_deg ** 2 for r in rec if r.rmse_deg is not None]
    overall = math.sqrt(sum(squares) / len(squares)) if squares else None
    return {
        "reconfig_rmse_deg": None if overall is None else round(overall, 3),
        "locomotion_max_dev_deg": round(max(r.max_dev_deg for r in loc if r.max_dev_deg is not None), 3)
        if loc else None,
        "block1_drift_max_m": round(max(drifts), 4) if drifts else None,
        "sim_speed_x_realtime": round(sim_s / wall_s, 1) if wall_s > 0 else None,
    }


# Writes one scenario to an MCAP file, returns its telemetry frames: htetro.viz.record.record_case,
# handed in by the command line (the simulator does not import the views).
Recorder = Callable[[Path, CaseResult, PlantConfig], int]


def main(args: Sequence[str] | argparse.Namespace | None = None, *, recorder: Recorder | None = None) -> int:
    ns = _args(args)
    if ns.mcap and recorder is None:
        print("htetro demo: --mcap needs the recorder of the views (htetro[viz]), which this caller "
              "did not give; run it as 'htetro demo'", file=sys.stderr)
        return 2
    try:
        cfg = load_plant_config(ns.plant) if ns.seed is None else load_plant_config(ns.plant, seed=ns.seed)
        scenarios = load_scenarios(ns.scenarios) if ns.scenarios else list(PAPER_SET)
    except (ConfigError, ScenarioError) as exc:
        print(f"htetro demo: {exc}", file=sys.stderr)
        return 2
    out = Path(ns.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"htetro demo: cannot create {out}: {exc.strerror}", file=sys.stderr)
        return 2
    backend = "avr" if ns.avr else "native"
    if ns.jobs is not None and ns.jobs < 1:
        print(f"htetro demo: --jobs {ns.jobs}: must be at least 1", file=sys.stderr)
        return 2
    controllers = list(CONTROLLERS) if ns.controller == "both" else [ns.controller]
    reports: dict[str, dict[str, Any]] = {}
    all_ok = True
    for ctl in controllers:
        where = out / ctl if len(controllers) > 1 else out
        try:
            report, results = _run_one_controller(ns, cfg, scenarios, ctl, where, backend, recorder)
        except ImportError as exc:
            print(f"htetro demo: the {backend} back end is not available: {exc}", file=sys.stderr)
            return 2
        except OSError as exc:
            print(f"htetro demo: cannot write {where}: {exc.strerror}", file=sys.stderr)
            return 2
        except _Abort as exc:  # already said why
            return exc.code
        reports[ctl] = report
        all_ok = all_ok and all(r.ok for r in results)
    if len(controllers) > 1:
        (out / "report.json").write_text(json.dumps({"controllers": reports}, indent=2) + "\n")
        (out / "report.md").write_text(render_side_by_side(reports, cfg, backend))
        print(f"htetro demo: both controllers side by side -> {out}/report.md", file=sys.stderr)
    return 0 if all_ok else 1


class _Abort(Exception):
    """The run cannot go on; the reason was printed. ``code`` is the exit code."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


def _run_one_controller(ns: argparse.Namespace, cfg: PlantConfig, scenarios: list[Scenario], ctl: str,
                        out: Path, backend: str,
                        recorder: Recorder | None) -> tuple[dict[str, Any], list[CaseResult]]:
    """Every scenario under one controller: DIR/report.json, report.md, traj/<case>.csv and the plots."""
    # The sweep's runner: a sweep of one plant and one seed, every case in order whatever finishes first.
    runs = [Run("plant", cfg, sc, ctl, avr=ns.avr) for sc in scenarios]
    done: list[CaseResult | None] = [None] * len(runs)
    wall0 = time.perf_counter()
    for n, (i, outcome) in enumerate(execute(runs, jobs=ns.jobs or default_jobs(), keep_results=True), 1):
        assert outcome.result is not None
        done[i] = outcome.result
        print(f"[{ctl} {n}/{len(scenarios)}] {_line(outcome.result)}", file=sys.stderr)
    wall = time.perf_counter() - wall0
    results = [r for r in done if r is not None]
    mcap = None if not ns.mcap else Path(ns.mcap) / ctl if ns.controller == "both" else Path(ns.mcap)
    if mcap is not None and recorder is not None and not all(
            _record(recorder, mcap, i, r, cfg) for i, r in enumerate(results, 1)):
        raise _Abort(2)
    sim_s = sum(r.sim_s for r in results)
    summary = {"controller": ctl, **summarise(results, sim_s, wall)}
    report: dict[str, Any] = {"cases": [r.report() for r in results], "summary": summary}
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    traj = out / "traj"
    traj.mkdir(exist_ok=True)
    for r in results:
        (traj / f"{traj_file_name(r.name)}.csv").write_text(r.trajectory_csv())
    plots = [] if ns.no_plots else write_plots(out, results, cfg, ctl)
    (out / "report.md").write_text(render_markdown(report, results, cfg, backend, plots, scenarios))
    s = summary
    print(f"htetro demo ({ctl}): {len(results)} scenarios, reconfiguration RMSE {s['reconfig_rmse_deg']} deg "
          f"(paper {PAPER['reconfig_overall_rmse_deg']}), max hinge deviation moving "
          f"{s['locomotion_max_dev_deg']} deg (paper {PAPER['locomotion_max_dev_deg']}), block-1 drift "
          f"{s['block1_drift_max_m']} m, {s['sim_speed_x_realtime']}x real time -> {out}/report.md",
          file=sys.stderr)
    return report, results


def traj_file_name(case_name: str) -> str:
    """A case's trajectory file name (without .csv): every character outside [A-Za-z0-9._-] becomes _."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", case_name)


def render_side_by_side(reports: dict[str, dict[str, Any]], cfg: PlantConfig, backend: str) -> str:
    """report.md of --controller both: every case's figures under each controller, in one table."""
    names = list(reports)
    cases = {n: {c["name"]: c for c in reports[n]["cases"]} for n in names}
    order = [c["name"] for c in reports[names[0]]["cases"]]
    figures = (("settled", "settled", None), ("settle_time_s", "time to 1 deg s", 2),
               ("rmse_deg", "RMSE deg", 2),
               ("max_dev_deg", "max dev moving deg", 2), ("block1_drift_m", "drift cm", None),
               ("heading_drift_deg", "heading drift deg", 2), ("handbacks", "hand-backs", None))
    lines = ["# hTetro digital twin: the controllers side by side", "",
             f"Firmware back end: **{backend}**. Plant: `{Path(cfg.source).name}`, seed {cfg.seed}. Each "
             f"controller's own report (plots, trajectories in `traj/`) is in its directory: "
             + ", ".join(f"[`{n}/`]({n}/report.md)" for n in names) + ". Figures from the plant's truth; "
             "time to 1 deg: set-shape to every hinge inside 1 deg of its target for good.", "",
             "## Summary", "", "| figure | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for key in ("reconfig_rmse_deg", "locomotion_max_dev_deg", "block1_drift_max_m"):
        lines.append(f"| {key} | " + " | ".join(str(reports[n]["summary"].get(key)) for n in names) + " |")
    lines += ["", "## Cases", "", "| case | figure | " + " | ".join(names) + " |",
              "|---|---|" + "---|" * len(names)]
    for case in order:
        for key, label, nd in figures:
            vals = []
            for n in names:
                v = cases[n].get(case, {}).get(key)
                if key == "block1_drift_m" and v is not None:
                    vals.append(_fmt(v * 100, 1))
                elif nd is not None and isinstance(v, (int, float)) and not isinstance(v, bool):
                    vals.append(_fmt(float(v), nd))
                else:
                    vals.append("-" if v is None else str(v))
            lines.append(f"| {case if key == 'settled' else ''} | {label} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def _record(record_case: Recorder, out: Path, i: int, res: CaseResult, cfg: PlantConfig) -> bool:
    """One scenario to ``out/NN-name.mcap`` (same topics as ``htetro bridge``, on simulated time)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"{i:02d}-{''.join(c if c.isalnum() else '-' for c in res.name).strip('-')}.mcap"
        frames = record_case(path, res, cfg)
    except OSError as exc:
        print(f"htetro demo: cannot record to {out}: {exc}", file=sys.stderr)
        return False
    print(f"    recorded {frames} frames -> {path}", file=sys.stderr)
    return True


def _fmt(x: float | None, nd: int = 2) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def _line(r: CaseResult) -> str:
    bits = [r.name, f"final {[round(v, 1) for v in r.final_deg] if r.final_deg else None}",
            f"rmse {_fmt(r.rmse_deg)} deg", f"drift {_fmt(r.block1_drift_m, 3)} m",
            f"t {_fmt(r.reconfig_time_s, 1)} s"]
    if r.max_dev_deg is not None:
        bits += [f"max dev {_fmt(r.max_dev_deg)} deg", f"path error {_fmt(r.path_error_m, 3)} m"]
    if not r.ok:
        bits.append(f"FAILED: {r.error}")
    return ", ".join(bits)


def render_markdown(report: dict[str, Any], results: list[CaseResult], cfg: PlantConfig, backend: str,
                    plots: list[tuple[str, str]], scenarios: list[Scenario]) -> str:
    s = report["summary"]
    by_name = {r.name: r for r in results}
    first = by_name.get(PAPER_RECONFIG.name)
    turn = by_name.get(PAPER_TURN.name)
    straight = by_name.get(PAPER_STRAIGHT.name)
    lines = [
        "# hTetro digital twin: the paper's experiments",
        "",
        f"Firmware back end: **{backend}**. Plant: `{Path(cfg.source).name}`, seed {cfg.seed}; motor gain "
        f"error std {cfg.motor_gain_error_std}, speed noise std {cfg.wheel_speed_noise_std} rad/s, slip std "
        f"{cfg.wheel_slip_std}, hinge friction {cfg.hinge_friction}, encoder resolution "
        f"{cfg.hinge_encoder_resolution_deg} deg. Figures are from the plant's true state.",
        "",
        "## Beside the paper",
        "",
        "| test | paper (hardware) | twin |",
        "|---|---|---|",
    ]
    if first is not None:
        lines.append(f"| reconfigure I to [35,20,90] | ended at [37,23,90], RMSE 2.08 deg | ended at "
                     f"{[round(v, 1) for v in first.final_deg or []]}, RMSE {_fmt(first.rmse_deg)} deg |")
        lines.append(f"| one reconfiguration (Fig. 6) | about 25 s | {_fmt(first.reconfig_time_s, 1)} s |")
    lines.append(f"| reconfiguration cases | overall RMSE 2.17 deg (10 cases) | overall RMSE "
                 f"{_fmt(s['reconfig_rmse_deg'])} deg "
                 f"({sum(r.kind == 'reconfiguration' for r in results)} cases) |")
    drift_cm = None if s["block1_drift_max_m"] is None else s["block1_drift_max_m"] * 100
    lines.append(f"| block 1 drift while reconfiguring | up to 2 cm (X) and 3 cm (Y) | up to "
                 f"{_fmt(drift_cm, 1)} cm |")
    if turn is not None:
        c1 = _c1_moved(turn)
        lines.append(f"| [45,45,180], V=0, w=0.154 rad/s | max hinge deviation 3 deg, c1 moved 4 cm | max "
                     f"deviation {_fmt(turn.max_dev_deg)} deg, c1 moved {_fmt(c1 * 100, 1)} cm, path error "
                     f"{_fmt((turn.path_error_m or 0) * 100, 1)} cm |")
    if straight is not None:
        lines.append(f"| [80,22,64], V=0.045, phi=-pi/4 | straight path, minor deviation | max deviation "
                     f"{_fmt(straight.max_dev_deg)} deg, path error "
                     f"{_fmt((straight.path_error_m or 0) * 100, 1)} cm |")
    lines.append(f"| locomotion cases | max hinge deviation 4 deg (10 cases) | max deviation "
                 f"{_fmt(s['locomotion_max_dev_deg'])} deg "
                 f"({sum(r.kind == 'locomotion' for r in results)} cases) |")
    lines += ["", f"Simulation speed: {s['sim_speed_x_realtime']}x real time "
              f"({sum(r.sim_s for r in results):.0f} simulated seconds).", "", "## Cases", "",
              "Time: set-shape to the firmware reporting the shape settled (the time to the settle band "
              "plus settle_ms); report.json's settle_time_s is the time to the 1 deg band.", "",
              "| case | target deg | final deg | RMSE deg | max dev deg | block-1 drift cm | "
              "time to settled s | path error cm | note |", "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        note = "ok" if r.ok else f"FAILED: {r.error}"
        if r.handbacks:
            note += f"; {r.handbacks} hand-back(s) to reconfiguration"
        lines.append(f"| {r.name} | {[round(v) for v in r.target_deg]} | "
                     f"{[round(v, 1) for v in r.final_deg or []]} | {_fmt(r.rmse_deg)} | "
                     f"{_fmt(r.max_dev_deg)} | "
                     f"{_fmt(None if r.block1_drift_m is None else r.block1_drift_m * 100, 1)} | "
                     f"{_fmt(r.reconfig_time_s, 1)} | "
                     f"{_fmt(None if r.path_error_m is None else r.path_error_m * 100, 1)} | {note} |")
    if plots:
        lines += ["", "## Figures", ""]
        for file, caption in plots:
            lines += [f"![{caption}]({file})", "", f"*{caption}*", ""]
    lines += ["", "Scenarios run:", "", "```json", json.dumps([sc.to_json() for sc in scenarios], indent=1),
              "```", ""]
    return "\n".join(lines)


def _c1_moved(r: CaseResult) -> float:
    if r.t_motion_s is None or not len(r.t_s):
        return 0.0
    sel = (r.t_s >= r.t_motion_s) & (r.t_s <= (r.t_motion_end_s or r.t_s[-1]))
    c1 = r.centres[sel, 0, :]
    return float(np.hypot(*(c1 - c1[0]).T).max()) if len(c1) else 0.0


# ------------------------------------------------------------------------------------------ plots

def write_plots(out: Path, results: list[CaseResult], cfg: PlantConfig,
                controller: str = "paper") -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_name = {r.name: r for r in results}
    made: list[tuple[str, str]] = []
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:red"]

    first = by_name.get(PAPER_RECONFIG.name)
    if first is not None and len(first.t_s):
        start = np.array(PAPER_RECONFIG.start_deg)
        target = np.array(PAPER_RECONFIG.shape_deg)
        # paper: one hinge at a time, a panel each; fast: all hinges together on the straight line in
        # angle space (this case's line is collision-free), one panel
        one_at_a_time = controller == "paper"
        fig, axes_grid = plt.subplots(1, 3 if one_at_a_time else 1, figsize=(13, 4.4) if one_at_a_time
                                      else (7, 4.8), squeeze=False)
        axes = list(axes_grid[0])
        moving = _moving_hinge(first)
        for j, ax in enumerate(axes):
            # expected: block 1 fixed; paper: only hinge j turns; fast: all three along the line
            lo = np.concatenate([target[:j], start[j:]]) if one_at_a_time else start
            hi = np.concatenate([target[:j + 1], start[j + 1:]]) if one_at_a_time else target
            pose0 = first.centres[0, 0, 0], first.centres[0, 0, 1], 0.0
            path = np.array([chain_pose(cfg, pose0, np.radians(lo + (hi - lo) * f)).centres
                             for f in np.linspace(0, 1, 60)])
            sel = moving == j if one_at_a_time else np.ones(len(first.t_s), dtype=bool)
            for b in range(4):
                ax.plot(path[:, b, 0], path[:, b, 1], color="gold", lw=4, alpha=0.7,
                        label="expected" if b == 0 else None)
                ax.plot(first.centres[sel, b, 0], first.centres[sel, b, 1], color="tab:blue", lw=1.5,
                        label="traced" if b == 0 else None)
                ax.annotate(f"c{b + 1}", path[-1, b], fontsize=8)
            _draw_blocks(ax, cfg, (pose0[0], pose0[1], 0.0), np.radians(hi), "0.6")
            ax.set_title(f"({'abc'[j]}) reconfiguration through hinge {j + 1}" if one_at_a_time
                         else "all three hinges together (fast controller)")
            ax.set_aspect("equal")
            ax.grid(alpha=0.3)
            ax.set_xlabel("x (m)")
        axes[0].set_ylabel("y (m)")
        axes[0].legend(loc="best", fontsize=8)
        fig.suptitle(f"Fig. 7 style: I -> [35,20,90]; final {[round(v, 1) for v in first.final_deg or []]}, "
                     f"RMSE {_fmt(first.rmse_deg)} deg (paper: [37,23,90], 2.08 deg),"
                     f"{' ' if one_at_a_time else chr(10)}block-1 drift "
                     f"{_fmt((first.block1_drift_m or 0) * 100, 1)} cm (paper: 2-3 cm)", fontsize=10)
        fig.tight_layout()
        fig.savefig(out / "fig7_reconfiguration.png", dpi=110)
        plt.close(fig)
        made.append(("fig7_reconfiguration.png", "Block-centre paths while reconfiguring to [35,20,90], "
                     "traced (blue) over expected (yellow), like the paper's Fig. 7"))

        fig, ax = plt.subplots(figsize=(7, 3.6))
        t0 = first.t_cmd_s
        for j in range(3):
            ax.plot(first.t_s - t0, first.theta_deg[:, j], color=colors[j], label=f"theta{j + 1} (true)")
            if len(first.tlm_t_s):
                ax.step(first.tlm_t_s - t0, first.tlm_theta_deg[:, j], color=colors[j], lw=0.8, ls=":",
                        where="post", label=f"theta{j + 1} (encoder)")
            ax.axhline(target[j], color=colors[j], lw=0.5, ls="--")
        ax.set_xlim(0, None)
        ax.set_xlabel("time since set-shape (s)")
        ax.set_ylabel("hinge angle (deg)")
        ax.set_title("Hinge angles while reconfiguring to [35,20,90] (paper: about 25 s)", fontsize=10)
        ax.legend(fontsize=7, ncol=2)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / "fig6_reconfiguration_angles.png", dpi=110)
        plt.close(fig)
        made.append(("fig6_reconfiguration_angles.png", "Hinge angles over time during the reconfiguration "
                     "of Figs. 6-7"))

    for sc, fname, label, paper in ((PAPER_TURN, "fig8_turn.png", "Fig. 8 style", "c1 moved 4 cm"),
                                    (PAPER_STRAIGHT, "fig10_straight.png", "Fig. 10 style", "straight path")):
        r = by_name.get(sc.name)
        if r is None or r.expected_centres is None or r.t_motion_s is None:
            continue
        sel = (r.t_s >= r.t_motion_s) & (r.t_s <= (r.t_motion_end_s or r.t_s[-1]))
        fig, ax = plt.subplots(figsize=(6.4, 5.6))
        for b in range(4):
            exp = r.expected_centres[sel, b, :]
            ax.plot(exp[:, 0], exp[:, 1], color="gold", lw=4, alpha=0.7, label="expected" if b == 0 else None)
            ax.plot(r.centres[sel, b, 0], r.centres[sel, b, 1], color="tab:blue", lw=1.5,
                    label="traced" if b == 0 else None)
            ax.annotate(f"c{b + 1}", r.centres[sel, b, :][0], fontsize=8)
        k0 = int(np.argmax(sel))
        th0 = np.radians(r.theta_deg[k0])
        c0 = r.centres[k0]
        _draw_blocks(ax, cfg, (c0[0, 0], c0[0, 1], float(r.poses[k0, 2])), th0, "0.7")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        m = sc.motion
        assert m is not None
        ax.set_title(f"{label}: {list(sc.shape_deg)}, V={m.v}, phi={m.phi:.3f}, w={m.omega} for "
                     f"{m.duration_s:g} s\nmax hinge deviation {_fmt(r.max_dev_deg)} deg, path error "
                     f"{_fmt((r.path_error_m or 0) * 100, 1)} cm (paper: {paper})", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        fig.tight_layout()
        fig.savefig(out / fname, dpi=110)
        plt.close(fig)
        made.append((fname, f"Block-centre paths, traced (blue) over the commanded rigid motion (yellow): "
                     f"{sc.name}"))

    pair = [by_name.get(PAPER_TURN.name), by_name.get(PAPER_STRAIGHT.name)]
    if all(r is not None and r.t_motion_s is not None for r in pair):
        fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
        for ax, r, tag in zip(axes, pair, "ab", strict=True):
            assert r is not None and r.t_motion_s is not None
            t0 = r.t_motion_s
            sel = (r.tlm_t_s >= t0) & (r.tlm_t_s <= (r.t_motion_end_s or r.tlm_t_s[-1]))
            tsel = (r.t_s >= t0) & (r.t_s <= (r.t_motion_end_s or r.t_s[-1]))
            for j in range(3):
                ax.step(r.tlm_t_s[sel] - t0, r.tlm_theta_deg[sel, j] - r.target_deg[j], where="post",
                        color=colors[j], label=f"theta{j + 1} encoder")
                ax.plot(r.t_s[tsel] - t0, r.theta_deg[tsel, j] - r.target_deg[j], color=colors[j], lw=0.6,
                        alpha=0.6, label=f"theta{j + 1} true")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylim(-4.5, 4.5)
            ax.set_title(f"({tag}) {r.name}: max deviation {_fmt(r.max_dev_deg)} deg", fontsize=9)
            ax.set_xlabel("time (s)")
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("hinge angle - target (deg)")
        axes[0].legend(fontsize=7, ncol=3)
        fig.suptitle("Fig. 9 style: hinge angles while moving "
                     "(paper: max deviation 3 deg, 4 deg over 10 cases)",
                     fontsize=10)
        fig.tight_layout()
        fig.savefig(out / "fig9_hinges_moving.png", dpi=110)
        plt.close(fig)
        made.append(("fig9_hinges_moving.png", "Hinge angles read by the firmware from the encoders during "
                     "the "
                     "two sample locomotion cases, like the paper's Fig. 9"))

    rec = [r for r in results if r.rmse_deg is not None and r.kind == "reconfiguration"]
    loc = [r for r in results if r.max_dev_deg is not None]
    if rec or loc:
        fig, axes = plt.subplots(1, 2, figsize=(12, 4))
        if rec:
            axes[0].barh([r.name for r in rec], [r.rmse_deg or 0 for r in rec], color="tab:blue")
            axes[0].axvline(PAPER["reconfig_overall_rmse_deg"], color="tab:red", ls="--",
                            label="paper 2.17 deg")
            axes[0].set_xlabel("RMSE after settling (deg)")
            axes[0].legend(fontsize=8)
        if loc:
            axes[1].barh([r.name for r in loc], [r.max_dev_deg or 0 for r in loc], color="tab:green")
            axes[1].axvline(PAPER["locomotion_max_dev_deg"], color="tab:red", ls="--", label="paper 4 deg")
            axes[1].set_xlabel("max hinge deviation while moving (deg)")
            axes[1].legend(fontsize=8)
        for ax in axes:
            ax.tick_params(axis="y", labelsize=7)
            ax.grid(alpha=0.3, axis="x")
        fig.tight_layout()
        fig.savefig(out / "cases.png", dpi=110)
        plt.close(fig)
        made.append(("cases.png", "Every case against the paper's bars"))
    return made


def _draw_blocks(ax: Any, cfg: PlantConfig, pose: tuple[float, float, float], theta_rad: np.ndarray,
                 color: str) -> None:
    cp = chain_pose(cfg, pose, theta_rad)
    half = cfg.block_size_m / 2
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half], [-half, -half]])
    for i in range(4):
        c, s = math.cos(cp.headings[i]), math.sin(cp.headings[i])
        pts = corners @ np.array([[c, s], [-s, c]]) + cp.centres[i]
        ax.plot(pts[:, 0], pts[:, 1], color=color, lw=0.8)


def _moving_hinge(r: CaseResult) -> np.ndarray:
    """Per trace sample, the hinge turning fastest (the paper moves one at a time); -1 when none moves."""
    d = np.abs(np.diff(r.theta_deg, axis=0, prepend=r.theta_deg[:1]))
    out = np.argmax(d, axis=1)
    out[d.max(axis=1) < 0.05] = -1  # deg per sample: noise, not a hinge being driven
    return out


if __name__ == "__main__":
    raise SystemExit(main())
