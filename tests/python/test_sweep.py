"""htetro sweep: every combination, the same results serially, with --jobs and on a Dask cluster,
resumable, and one clear line for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from htetro.cli import main as cli_main
from htetro.sim.campaign import Run, run_one
from htetro.sim.config import load_plant_config
from htetro.sim.native_fut import NativeLibraryError, load_library
from htetro.sim.scenarios import parse_scenarios

try:
    load_library()
except NativeLibraryError as exc:  # pragma: no cover
    pytest.skip(f"native simulator not built: {exc}", allow_module_level=True)

CASES = [
    {"name": "nudge", "start_deg": [0, 0, 0], "shape_deg": [4, 0, 0], "motion": None},
    {"name": "move", "start_deg": [35, 20, 90], "shape_deg": [37, 20, 90],
     "motion": {"v": 0.03, "phi": 0.3, "omega": 0.05, "duration_s": 1.0}},
]


@pytest.fixture
def inputs(tmp_path: Path) -> tuple[Path, Path]:
    scen = tmp_path / "cases.json"
    scen.write_text(json.dumps(CASES))
    plants = tmp_path / "plants"
    plants.mkdir()
    default = Path(load_plant_config().source).read_text()
    (plants / "a_default.toml").write_text(default)
    changed = ("wheel_slip_std", "motor_gain_error_std")
    rough = [ln for ln in default.splitlines() if not ln.startswith(changed)]
    (plants / "b_rough.toml").write_text("wheel_slip_std = 0.08\nmotor_gain_error_std = 0.05\n"
                                         + "\n".join(rough))
    return scen, plants


def _sweep(out: Path, scen: Path, plants: Path, *extra: str) -> int:
    return cli_main(["sweep", "--plants", str(plants), "--scenarios", str(scen), "--seeds", "1,7",
                     "--out", str(out), "--no-progress", *extra])


def test_sweep_runs_every_combination_and_writes_the_outputs(tmp_path, inputs):
    scen, plants = inputs
    out = tmp_path / "serial"
    assert _sweep(out, scen, plants, "--jobs", "1") == 0
    rows = json.loads((out / "results.json").read_text())
    assert [(r["plant"], r["scenario"], r["seed"]) for r in rows] == [
        (p, s, seed) for p in ("a_default", "b_rough") for s in ("nudge", "move") for seed in (1, 7)]
    assert all(r["ok"] and r["settled"] for r in rows)
    assert all(r["rmse_deg"] < 1.0 for r in rows)
    moving = [r for r in rows if r["scenario"] == "move"]
    assert all(r["max_dev_deg"] is not None and r["path_error_m"] is not None for r in moving)
    assert rows[0]["rmse_deg"] != rows[1]["rmse_deg"]  # another seed, another run
    csv_lines = (out / "results.csv").read_text().splitlines()
    assert csv_lines[0].startswith("plant,scenario,kind,seed,controller") and len(csv_lines) == 9
    summary = (out / "summary.md").read_text()
    ctl = rows[0]["controller"]  # nothing set: the firmware's own, by name
    assert ctl in ("paper", "fast", "default") and rows[0]["settings"] == ""
    assert f"| a_default | {ctl} | 4 | 4/4 | 100% |" in summary
    assert f"| b_rough | {ctl} | 4 | 4/4 | 100% |" in summary
    assert (out / "spread.png").stat().st_size > 1000 and (out / "time.png").exists()
    # the same results with two worker processes (rows in the sweep's order, not finishing order)
    par = tmp_path / "par"
    assert _sweep(par, scen, plants, "--jobs", "2") == 0
    assert (par / "results.json").read_text() == (out / "results.json").read_text()
    assert (par / "results.csv").read_text() == (out / "results.csv").read_text()
    timing = json.loads((par / "timing.json").read_text())
    assert timing["jobs"] == 2 and timing["ran"] == 8


def test_an_interrupted_sweep_runs_only_what_is_missing(tmp_path, inputs):
    scen, plants = inputs
    out = tmp_path / "resumed"
    assert _sweep(out, scen, plants, "--jobs", "1") == 0
    full = (out / "results.json").read_text()
    log = (out / "runs.jsonl").read_text().splitlines()
    # stopped after three runs, in the middle of writing the fourth
    (out / "runs.jsonl").write_text("\n".join(log[:3]) + "\n" + log[3][:40])
    (out / "results.json").unlink()
    assert _sweep(out, scen, plants, "--jobs", "1") == 0
    timing = json.loads((out / "timing.json").read_text())
    assert (timing["resumed"], timing["ran"]) == (3, 5)
    assert (out / "results.json").read_text() == full
    # again: nothing left to run
    assert _sweep(out, scen, plants, "--jobs", "2") == 0
    assert json.loads((out / "timing.json").read_text())["ran"] == 0
    # a changed setting is another run
    assert _sweep(out, scen, plants, "--jobs", "1", "--set", "settle_ms=800") == 0
    assert json.loads((out / "timing.json").read_text())["ran"] == 8


def test_a_run_is_the_same_wherever_it_runs():
    cfg = load_plant_config(seed=11)
    scenario = parse_scenarios(CASES)[1]
    a = run_one(Run("p", cfg, scenario, "default"))
    b = run_one(Run("p", cfg, scenario, "default"))
    assert a.row == b.row


def test_sweep_on_a_dask_cluster_gives_the_local_results(tmp_path, inputs):
    distributed = pytest.importorskip("distributed")
    scen, plants = inputs
    local = tmp_path / "local"
    assert _sweep(local, scen, plants, "--jobs", "1") == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        remote = tmp_path / "remote"
        assert _sweep(remote, scen, plants, "--cluster", cluster.scheduler_address) == 0
    assert (remote / "results.json").read_text() == (local / "results.json").read_text()
    assert json.loads((remote / "timing.json").read_text())["cluster"] == cluster.scheduler_address


@pytest.mark.parametrize(("args", "message"), [
    (["--seeds", "x"], "--seeds 'x': expected N"),
    (["--seeds", "0"], "--seeds 0: a count of seeds must be 1.."),
    (["--seeds", "3,3"], "a seed is given twice"),
    (["--set", "settle_ms"], "--set 'settle_ms': expected NAME=VALUE"),
    (["--set", "settle_ms=soon"], "is not a number"),
    (["--set", "no_such_param=1"], "--set no_such_param=1: no firmware parameter 'no_such_param'"),
    (["--set", "settle_ms=999999"], "--set settle_ms=999999:"),
    (["--plants", "/nonexistent/plants"], "--plants /nonexistent/plants: no such file or directory"),
    (["--jobs", "0"], "--jobs 0: must be at least 1"),
])
def test_bad_input_is_one_clear_line_and_nothing_runs(tmp_path, inputs, capsys, args, message):
    scen, _ = inputs
    out = tmp_path / "bad"
    rc = cli_main(["sweep", "--scenarios", str(scen), "--out", str(out), "--no-progress", *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("htetro sweep: ") and message in err[0]
    assert not (out / "runs.jsonl").exists()


def test_controller_choice_needs_the_firmware_parameter(tmp_path, inputs, capsys):
    scen, _ = inputs
    from htetro.sim.campaign import CampaignError, check_settings

    try:
        check_settings({"controller": 1.0}, load_plant_config())
    except CampaignError as exc:  # a firmware without the paper/fast choice: said so, before any run
        assert "--controller" in str(exc) and "no firmware parameter 'controller'" in str(exc)
        rc = cli_main(["sweep", "--scenarios", str(scen), "--out", str(tmp_path / "c"),
                       "--controller", "both", "--no-progress"])
        assert rc == 2 and "--controller" in capsys.readouterr().err
    else:  # a firmware with it: both controllers run, each labelled
        rc = cli_main(["sweep", "--scenarios", str(scen), "--out", str(tmp_path / "c"),
                       "--controller", "both", "--no-progress", "--jobs", "2"])
        rows = json.loads((tmp_path / "c" / "results.json").read_text())
        assert rc == 0 and [r["controller"] for r in rows] == ["paper", "fast"] * 2
        assert rows[0]["settings"] == "controller=0" and rows[1]["settings"] == "controller=1"


def test_time_against_the_saturation_bound_comes_from_the_bounds_model(tmp_path, inputs, monkeypatch):
    import sys
    import types

    from htetro.sim import sweep

    fake = types.ModuleType("htetro.sim.bounds")
    calls = []

    def saturation_bound_s(start_deg, target_deg, motor_max_rad_s=5.86):
        calls.append((start_deg, target_deg))
        return 0.5 * max(abs(b - a) for a, b in zip(start_deg, target_deg, strict=True))

    fake.saturation_bound_s = saturation_bound_s  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "htetro.sim.bounds", fake)
    import htetro.sim

    monkeypatch.setattr(htetro.sim, "bounds", fake, raising=False)  # the real one may be imported already
    sweep._bound.cache_clear()
    scen, plants = inputs
    out = tmp_path / "bound"
    assert _sweep(out, scen, plants, "--jobs", "1") == 0
    sweep._bound.cache_clear()
    rows = json.loads((out / "results.json").read_text())
    nudge = [r for r in rows if r["scenario"] == "nudge"]
    assert nudge, rows  # not vacuous
    assert all(r["bound_s"] == 2.0 for r in nudge)
    assert all(r["time_vs_bound"] == round(r["reconfig_time_s"] / 2.0, 3) for r in nudge)
    assert len(calls) == 2  # one per shape change, not one per run
    assert "The saturation bound needs" not in (out / "summary.md").read_text()
