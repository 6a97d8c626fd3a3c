"""The firmware on the default plant must do at least as well as the paper's hardware (issue bars).

Bars for the paper's controller: reconfiguration RMSE <= 2.17 deg, hinge deviation while moving <= 4 deg,
block-1 drift while reconfiguring <= 3 cm. The fast controller (the default): time to a 1 deg band at most
1.3x the straight line's saturation bound, final RMSE <= 0.5 deg, hinge deviation while moving <= 1 deg,
block-1 drift while reconfiguring <= 1 cm (issue 10; the fast controller holds block 1 where the
reconfiguration began by its pose feedback).
A subset of the paper's set runs here; `htetro demo` runs all of it, `bench/controller_bench.py` the plant
matrix.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from _support import skip_unless_strict
from htetro import _protocol as p
from htetro.sim.bounds import saturation_bound_s
from htetro.sim.config import load_plant_config
from htetro.sim.host import SimHost
from htetro.sim.native_fut import NativeLibraryError, load_library
from htetro.sim.runner import run_scenario
from htetro.sim.scenarios import PAPER_RECONFIG, PAPER_STRAIGHT, PAPER_TURN, RECONFIG_CASES, Scenario
from htetro.sim.world import World

try:
    load_library()
except NativeLibraryError as exc:  # pragma: no cover
    skip_unless_strict(f"native simulator not built: {exc}", module=True)

RMSE_BAR_DEG = 2.17
DEV_BAR_DEG = 4.0
DRIFT_BAR_M = 0.03
FAST_DRIFT_BAR_M = 0.01


@pytest.mark.parametrize("sc", [PAPER_RECONFIG, RECONFIG_CASES[5]], ids=lambda s: s.name)
def test_reconfiguration_meets_the_paper(sc):
    r = run_scenario(sc, controller="paper")
    assert r.ok, r.error
    assert r.rmse_deg is not None and r.rmse_deg <= RMSE_BAR_DEG
    assert r.block1_drift_m is not None and r.block1_drift_m <= DRIFT_BAR_M
    # the firmware's own hinge-by-hinge limit of 0.09 rad/s: a move this size cannot be faster than this
    biggest = max(abs(a - b) for a, b in zip(sc.start_deg, sc.shape_deg, strict=True))
    assert r.reconfig_time_s is not None and r.reconfig_time_s > biggest / 5.16 * 0.9


@pytest.mark.parametrize("sc", [PAPER_TURN, PAPER_STRAIGHT], ids=lambda s: s.name)
@pytest.mark.parametrize("controller", ["paper", "fast"])
def test_locomotion_keeps_the_shape_and_follows_the_command(sc, controller):
    r = run_scenario(sc, controller=controller)
    assert r.ok, r.error
    assert r.max_dev_deg is not None and r.max_dev_deg <= (DEV_BAR_DEG if controller == "paper" else 1.0)
    assert r.rmse_deg is not None and r.rmse_deg <= RMSE_BAR_DEG
    assert r.block1_drift_m is not None and r.block1_drift_m <= DRIFT_BAR_M
    assert r.handbacks == 0
    # the blocks went where the command says: 10 s at 0.045 m/s is 45 cm, at 0.154 rad/s 88 deg
    assert r.path_error_m is not None and r.path_error_m < 0.05
    c1 = r.centres[:, 0, :]
    travelled = float(((c1[-1] - c1[0]) ** 2).sum() ** 0.5)
    if sc is PAPER_STRAIGHT:
        assert travelled == pytest.approx(0.45, abs=0.03)
    else:
        assert travelled < 0.04  # turning about c1: the paper saw c1 move 4 cm


# I->[90,90,90] and the diagonal Z's I->[90,180,90] swing the most mass the farthest: they drifted 1.5 and
# 1.2 cm before block 1 was held in place while reshaping.
@pytest.mark.parametrize("sc", [PAPER_RECONFIG, RECONFIG_CASES[1], RECONFIG_CASES[5],
                                Scenario("reconfig I->Z[90,180,90]", (0.0, 0.0, 0.0), (90.0, 180.0, 90.0))],
                         ids=lambda s: s.name)
def test_fast_reconfiguration_is_near_the_wheels_limit_and_stays_in_place(sc):
    r = run_scenario(sc, controller="fast")
    assert r.ok and r.settled, r.error
    bound = saturation_bound_s(sc.start_deg, sc.shape_deg)
    # no controller beats the bound; the fast one is within 1.3x of it
    assert r.settle_time_s is not None and bound < r.settle_time_s <= 1.3 * bound
    assert r.rmse_deg is not None and r.rmse_deg <= 0.5
    assert r.block1_drift_m is not None and r.block1_drift_m <= FAST_DRIFT_BAR_M


def _time_to_band_s(world: World, host: SimHost, target_deg: tuple[float, float, float]) -> float:
    """Set ``target_deg`` and run to the settled event; the time from the command to the moment every
    hinge (plant truth) entered a 1 deg band around the target for good."""
    target = np.radians(target_deg)
    entered = [math.nan]

    def watch() -> None:
        if not np.all(np.abs(world.plant.theta - target) <= math.radians(1.0)):
            entered[0] = math.nan
        elif math.isnan(entered[0]):
            entered[0] = world.now_s()

    settled = host.settled_count
    t0 = world.now_s()
    world.step_hooks.append(watch)
    host.request(p.SetShape(theta_rad=tuple(float(v) for v in target)))
    host.run(20.0, until=lambda: host.settled_count > settled)
    world.step_hooks.remove(watch)
    assert host.settled_count > settled and not math.isnan(entered[0])
    return entered[0] - t0


def test_fast_reshape_right_after_a_move_and_a_stop_is_as_fast_as_from_rest():
    """[80,22,64] -> [35,20,90] takes more than 4 s, as the AVR bench's run shows: not a detour (the
    straight line is clear) nor a stale reference after the stop, but the change itself. Hinge 1 swings
    the other three blocks around block 1, which the wheels allow at most 45 deg in 4.06 s (the bound);
    the controller takes the same time from rest and right after a move and a stop."""
    shape, new_shape = (80.0, 22.0, 64.0), (35.0, 20.0, 90.0)
    world = World(load_plant_config().replace(start_theta_deg=shape))
    host = SimHost(world)
    host.connect(telemetry_every_cycles=3)
    host.run(1.0)
    _time_to_band_s(world, host, shape)
    host.request(p.SetMotion(v_m_s=0.045, phi_rad=-math.pi / 4, omega_rad_s=0.0))
    host.run(3.0)
    host.request(p.Stop())
    host.run(0.5)
    stopped_deg = tuple(float(v) for v in np.degrees(world.plant.theta))
    after_stop = _time_to_band_s(world, host, new_shape)
    bound = saturation_bound_s(stopped_deg, new_shape)
    assert 4.0 < bound < 4.2
    assert bound < after_stop <= 1.2 * bound
    from_rest = run_scenario(Scenario("reconfig [80,22,64]->[35,20,90]", shape, new_shape), controller="fast")
    assert from_rest.settle_time_s is not None and abs(after_stop - from_rest.settle_time_s) < 0.15


def test_demo_writes_the_report_in_the_issue_schema(tmp_path):
    from htetro.sim import demo

    scen = tmp_path / "s.json"
    scen.write_text(json.dumps([
        {"name": "small", "start_deg": [35, 20, 90], "shape_deg": [40, 20, 90], "motion": None},
        {"name": "move", "start_deg": [40, 20, 90], "shape_deg": [40, 20, 90],
         "motion": {"v": 0.04, "phi": 0.0, "omega": 0.0, "duration_s": 2}},
    ]))
    rc = demo.main(["--out", str(tmp_path / "out"), "--scenarios", str(scen), "--seed", "5"])
    assert rc == 0
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert set(report) == {"cases", "summary"}
    keys = {"name", "final_deg", "rmse_deg", "max_dev_deg", "block1_drift_m", "reconfig_time_s",
            "path_error_m", "settled", "settle_time_s", "motion_start_s", "heading_drift_deg", "handbacks"}
    assert [set(c) for c in report["cases"]] == [keys, keys]
    assert set(report["summary"]) == {"controller", "reconfig_rmse_deg", "locomotion_max_dev_deg",
                                      "block1_drift_max_m", "sim_speed_x_realtime"}
    assert report["cases"][0]["max_dev_deg"] is None and report["cases"][1]["max_dev_deg"] is not None
    md = (tmp_path / "out" / "report.md").read_text()
    assert "paper (hardware)" in md and "2.17" in md
    assert (tmp_path / "out" / "cases.png").stat().st_size > 1000
    assert demo.main(["--out", str(tmp_path / "o2"), "--scenarios", str(tmp_path / "missing.json")]) == 2


def test_demo_writes_trajectories_and_both_controllers_side_by_side(tmp_path):
    from htetro.sim import demo

    scen = tmp_path / "s.json"
    scen.write_text(json.dumps([
        {"name": "small to [40,20,90]", "start_deg": [35, 20, 90], "shape_deg": [40, 20, 90], "motion": None},
        {"name": "move", "start_deg": [40, 20, 90], "shape_deg": [40, 20, 90],
         "motion": {"v": 0.04, "phi": 0.0, "omega": 0.0, "duration_s": 1}},
    ]))
    out = tmp_path / "out"
    assert demo.main(["--out", str(out), "--scenarios", str(scen), "--controller", "both", "--no-plots",
                      "--jobs", "1"]) == 0
    both = json.loads((out / "report.json").read_text())
    assert set(both["controllers"]) == {"paper", "fast"}
    for ctl in ("paper", "fast"):
        report = json.loads((out / ctl / "report.json").read_text())
        assert report["summary"]["controller"] == ctl
        small, move = report["cases"]
        assert small["settled"] is True and small["motion_start_s"] is None and small["handbacks"] == 0
        assert 0 < small["settle_time_s"] <= small["reconfig_time_s"]
        # reconfig_time_s is rounded to 10 ms, motion_start_s to 1 ms: the move starts at the settled event.
        assert move["motion_start_s"] is not None
        assert move["motion_start_s"] >= move["reconfig_time_s"] - 0.005
        lines = (out / ctl / "traj" / "small_to__40_20_90_.csv").read_text().splitlines()
        assert lines[0] == "t_s,x_m,y_m,heading_rad,theta1_deg,theta2_deg,theta3_deg"
        rows = [[float(v) for v in line.split(",")] for line in lines[1:]]
        times = [r[0] for r in rows]
        assert times[0] >= 0 and max(b - a for a, b in itertools.pairwise(times)) <= 0.066
        assert rows[0][4:] == pytest.approx([35, 20, 90], abs=0.2)
        assert rows[-1][4:] == pytest.approx([40, 20, 90], abs=1.0)
        assert (out / ctl / "traj" / "move.csv").exists()
    md = (out / "report.md").read_text()
    assert "| case | figure | paper | fast |" in md and "time to 1 deg" in md
