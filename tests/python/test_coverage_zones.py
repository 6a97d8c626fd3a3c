"""Zones: ``--zone`` (clean only there) and ``--no-go`` (never enter), repeatable, in the map's frame, also
from a layer file next to the map; no block overlaps a no-go on the plan's whole sweep, and a run stops
and re-plans the moment its pose puts a block over one."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from htetro.coverage import cli, maps
from htetro.coverage import zones as Z
from htetro.coverage.execute import Executor, OdometryPose
from htetro.coverage.footprint import RobotGeometry
from htetro.coverage.mapfile import FREE, OccupancyMap, save_map
from htetro.coverage.planner import Planner, Start
from test_coverage_execute import FakeRobot
from test_coverage_planner import _check_plan_clearance

W = maps.WALL_M
NO_GO = (1.5, 0.0, 2.0, 3.3)  # a strip across the room (x 1.5 .. 2.0), world frame


def _room() -> OccupancyMap:
    g = maps.room()
    s = g.state.copy()
    return OccupancyMap(state=s, value=np.where(s == FREE, 0, 100).astype(np.int8), resolution_m=0.05,
                        origin=(0.0, 0.0, 0.0))


def _cover(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    try:
        code = cli.main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


def test_no_block_overlaps_a_no_go_on_the_whole_sweep() -> None:
    occ, forbidden, zone = Z.apply(_room(), Z.Zones(no_go=(NO_GO,)))
    assert zone is None and forbidden.sum() == 10 * 66  # x 1.5-2.0: 10 columns of every row of the map
    g = maps.room()
    start = Start(*g.start)
    plan = Planner(occ).plan(start, "any")
    assert Z.plan_enters(occ, forbidden, plan.steps, start, RobotGeometry()) == 0
    _check_plan_clearance(occ, plan, 0.02, start)  # the no-go is kept at the clearance, like a wall
    assert not (plan.predicted_covered & forbidden).any()
    # the strip splits the room: only the side of the start is cleaned, all of it
    left = np.zeros_like(forbidden)
    left[:, :round(1.5 / 0.05)] = True
    left &= occ.free
    assert (plan.predicted_covered & left).sum() >= 0.97 * left.sum()


def test_plan_enters_counts_a_sweep_over_a_no_go() -> None:
    occ, forbidden, _ = Z.apply(_room(), Z.Zones(no_go=(NO_GO,)))
    from htetro.coverage.planner import Step

    across = [Step("move", 3.0, 0.6, 0.0, (0.0, 0.0, 0.0))]
    assert Z.plan_enters(occ, forbidden, across, Start(0.6, 0.6, 0.0), RobotGeometry()) > 0


def test_zones_clean_only_inside_them_and_cost_less() -> None:
    room = _room()
    g = maps.room()
    whole = Planner(room).plan(Start(*g.start), "any")
    occ, _, zone = Z.apply(room, Z.Zones(clean=((0.1, 0.1, 1.6, 1.6), (2.2, 2.2, 3.3, 3.2))))
    assert zone is not None
    plan = Planner(occ, targets=zone).plan(Start(*g.start), "any")
    assert (plan.predicted_covered & zone).sum() >= 0.97 * zone.sum()
    assert plan.duration_s < 0.7 * whole.duration_s


def test_the_cli_takes_zones_options_and_the_layer_file(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    yaml = maps.room().save(tmp_path)
    (tmp_path / "room.zones.yaml").write_text("no_go:\n  - [1.5, 0.0, 2.0, 3.3]\n")
    code, err = _cover(["--map", str(yaml), "--start", "0.6,0.6,0", "--out", str(tmp_path / "o"),
                        "--plan-only", "--zone", "0.1,0.1,1.4,3.2", "--zone", "2.5,0.1,3.3,3.2"], capsys)
    assert code == 0, err
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["no_go"] == [list(NO_GO)] and len(rep["zones"]) == 2
    assert rep["plan_no_go_overlaps"] == 0
    # the first zone whole; the second, beyond the strip, cannot be reached from the start
    assert rep["coverage_fraction"] == pytest.approx(1.3 / (1.3 + 0.8), abs=0.03)
    assert rep["zone_free_area_m2"] == pytest.approx((1.3 * 3.1) + (0.8 * 3.1), abs=0.1)


@pytest.mark.parametrize("args,message", [
    (["--no-go", "1,2,3"], "X0,Y0,X1,Y1"),
    (["--zone", "2,2,1,3"], "X1 > X0"),
    (["--zone", "nan,0,1,1"], "finite"),
    (["--zone", "10,10,11,11"], "no free cell of the map lies in any --zone"),
])
def test_bad_zones_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str],
                                message: str) -> None:
    yaml = maps.room().save(tmp_path)
    code, err = _cover(["--map", str(yaml), "--start", "0.6,0.6,0", "--out", str(tmp_path / "o"),
                        "--plan-only", *args], capsys)
    assert code == 2 and len(err) == 1 and message in err[0], err


@pytest.mark.parametrize("text,message", [
    ("no_go: [[1, 2, 3]]\n", "four numbers"),
    ("nogo: []\n", "unknown key"),
    ("zones: 3\n", "must be a list"),
    ("a: &x [1]\nzones: *x\n", "anchors and aliases"),
])
def test_a_bad_layer_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str,
                                      message: str) -> None:
    yaml = maps.room().save(tmp_path)
    (tmp_path / "room.zones.yaml").write_text(text)
    code, err = _cover(["--map", str(yaml), "--start", "0.6,0.6,0", "--out", str(tmp_path / "o"),
                        "--plan-only"], capsys)
    assert code == 2 and len(err) == 1 and message in err[0], err


class _Pushed(FakeRobot):
    """Carried once, 15 s in, to where the I shape's last block is over the no-go strip (x 1.5 .. 2)."""

    done = False

    def _frame(self) -> Any:
        if not self.done and self.t >= 15.0:
            self.done = True
            self.x, self.h = 1.0, 0.0
        return super()._frame()


def test_a_run_stops_and_replans_when_a_block_is_over_a_no_go() -> None:
    occ, forbidden, _ = Z.apply(_room(), Z.Zones(no_go=(NO_GO,)))
    start = (0.6, 0.6, 0.0)
    robot = _Pushed(start)
    ex = Executor(robot, Planner(occ), "I", OdometryPose(), forbidden=forbidden)
    res = ex.run(Start(*start))
    assert res.no_go_stops >= 1
    assert any("no-go" in r for r in res.replan_reasons), res.replan_reasons
    assert res.finished, res.error


def test_save_map_with_zones_next_to_it(tmp_path: Path) -> None:
    y = save_map(tmp_path / "m.yaml", maps.room().state, 0.05)
    assert Z.layer_path(y) == tmp_path / "m.zones.yaml"
    assert not Z.load_layer(y)
