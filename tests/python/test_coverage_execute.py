"""Running a coverage plan: the pose fusion, re-planning after a deviation or a refused step (on a
kinematic stand-in for the Robot API), and one whole ``htetro cover`` run on the twin."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from htetro.coverage import cli as cover_cli
from htetro.coverage.execute import Executor, FusedPose, OdometryPose
from htetro.coverage.mapfile import save_map
from htetro.coverage.maps import WALL_M, _Canvas
from htetro.coverage.planner import Planner, Start
from htetro.coverage.report import TRAJECTORY_HEADER
from htetro.errors import CollisionError

W = WALL_M


class _Fixes:
    def __init__(self) -> None:
        self.items: list[tuple[float, tuple[float, float, float]]] = []

    def latest(self, now_s: float) -> tuple[float, tuple[float, float, float]] | None:
        ok = [f for f in self.items if f[0] + 0.1 <= now_s]
        return ok[-1] if ok else None


def test_fused_pose_takes_out_odometry_drift_and_latency() -> None:
    fixes = _Fixes()
    fused = FusedPose(fixes, gain=0.3)
    # truth drives along x at 0.1 m/s far from the origin; odometry drifts 5 % long and 0.2 deg/s
    for k in range(400):
        t = k * 0.066
        true = (5.0 + 0.1 * t, 3.0, 0.0)
        odom = (5.0 + 0.105 * t, 3.0 + 0.002 * t, math.radians(0.2) * t)
        if k % 3 == 0:
            fixes.items.append((t, true))
        fused.update(t + 0.0, odom)
    p = fused.pose()
    assert p is not None
    t = 399 * 0.066
    assert math.hypot(p[0] - (5.0 + 0.1 * t), p[1] - 3.0) < 0.01
    assert abs(p[2]) < math.radians(1.0)


def test_a_heading_fix_turns_the_estimate_about_the_robot_not_the_origin() -> None:
    fixes = _Fixes()
    fused = FusedPose(fixes, gain=0.5)
    fixes.items.append((0.0, (8.0, 0.0, 0.0)))
    fused.update(0.2, (8.0, 0.0, 0.0))
    fixes.items.append((0.2, (8.0, 0.0, math.radians(2.0))))
    fused.update(0.4, (8.0, 0.0, 0.0))
    p = fused.pose()
    assert p is not None
    assert math.hypot(p[0] - 8.0, p[1]) < 1e-6  # half of 2 deg at 8 m would be 14 cm sideways
    assert p[2] == pytest.approx(math.radians(1.0))


class FakeRobot:
    """The part of the Robot API the executor uses, on a perfect kinematic robot with 66 ms frames."""

    def __init__(self, start: tuple[float, float, float], refuse: int = 0,
                 shove_at_s: float | None = None) -> None:
        self.x, self.y, self.h = start
        self.theta = (0.0, 0.0, 0.0)
        self.t = 0.0
        self.cmd = (0.0, 0.0, 0.0)
        self.refuse = refuse
        self.shove_at_s = shove_at_s
        self.reconfigures: list[tuple[float, ...]] = []
        self._latest: Any = None

    def _frame(self) -> Any:
        dt = 0.066
        v, phi, om = self.cmd
        a = self.h + phi
        self.x += v * math.cos(a) * dt
        self.y += v * math.sin(a) * dt
        self.h += om * dt
        self.t += dt
        if self.shove_at_s is not None and self.t >= self.shove_at_s and v > 0.05:  # while driving
            self.shove_at_s = None
            # pushed 9 cm across its way, to the side of the middle of the room (a bump, not into a wall)
            nx, ny = -math.sin(a), math.cos(a)
            if nx * (1.1 - self.x) + ny * (2.0 - self.y) < 0:
                nx, ny = -nx, -ny
            self.x += 0.09 * nx
            self.y += 0.09 * ny
        self._latest = SimpleNamespace(time_s=self.t, pose=(self.x, self.y, self.h), theta_deg=self.theta,
                                       state="IDLE", faults=[])
        return self._latest

    def status(self) -> Any:
        return self._frame()

    def latest(self) -> Any:
        return self._latest

    def telemetry(self, timeout: float = 2.0) -> Any:
        while True:
            yield self._frame()

    def move(self, v: float, phi: float, omega: float) -> None:
        self.cmd = (v, phi, omega)

    def stop(self) -> None:
        self.cmd = (0.0, 0.0, 0.0)

    def clear(self) -> None:
        pass

    def reconfigure(self, angles: list[float], wait: bool = True, timeout: float = 0.0,
                    progress: Any = None) -> Any:
        if self.refuse:
            self.refuse -= 1
            raise CollisionError("set_shape", 3)
        self.reconfigures.append(tuple(angles))
        self.theta = tuple(float(a) for a in angles)  # type: ignore[assignment]
        self.t += 10.0
        return self._frame()


def _room_with_closet() -> Any:
    neck, closet = 0.3, 0.8
    c = _Canvas(2.0 + 2 * W, 1.3 + 2 * W + neck + closet)
    y0 = W + neck + closet
    c.free(W, y0, W + 2.0, y0 + 1.3)
    c.free(W + 0.55, y0 - neck, W + 1.0, y0)
    c.free(W + 0.3, W, W + 1.25, W + closet)
    from htetro.coverage.mapfile import FREE, OccupancyMap

    return OccupancyMap(c.grid, np.where(c.grid == FREE, 0, 100).astype(np.int8), 0.05, (0.0, 0.0, 0.0))


def test_executor_replans_after_a_shove_and_after_a_refused_shape() -> None:
    occ = _room_with_closet()
    start = (W + 0.4, W + 1.1 + 0.35, 0.0)
    planner = Planner(occ)
    robot = FakeRobot(start, refuse=1, shove_at_s=20.0)
    ex = Executor(robot, planner, "any", OdometryPose())
    res = ex.run(Start(*start))
    assert res.finished, res.error
    assert res.replans >= 2
    assert any("refused" in r for r in res.replan_reasons)
    assert any("off the segment" in r for r in res.replan_reasons)
    first = planner.plan(Start(*start), "any")
    assert res.believed_covered is not None
    cov = (res.believed_covered & first.reachable_any).sum() / first.reachable_any.sum()
    assert cov >= 0.95


def test_cover_on_the_twin_writes_the_report_trajectory_and_picture(tmp_path: Path) -> None:
    c = _Canvas(1.5 + 2 * W, 1.2 + 2 * W)
    c.free(W, W, W + 1.5, W + 1.2)
    yaml = save_map(tmp_path / "small.yaml", c.grid, 0.05)
    out = tmp_path / "out"
    rc = cover_cli.main(["--map", str(yaml), "--start", f"{W + 0.3},{W + 0.3},0", "--out", str(out),
                         "--shapes", "any", "--seed", "4"])
    rep = json.loads((out / "report.json").read_text())
    assert rc == 0, rep.get("error")
    assert rep["finished"] and rep["wall_contacts"] == 0
    assert rep["coverage_of_reachable"] >= 0.95
    for key in ("coverage_fraction", "free_area_m2", "covered_area_m2", "time_s", "path_length_m",
                "shape_changes", "wall_contacts", "regions"):
        assert key in rep
    assert rep["covered_area_m2"] == pytest.approx(rep["coverage_fraction"] * rep["free_area_m2"], abs=0.01)
    with (out / "trajectory.csv").open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == TRAJECTORY_HEADER
    assert len(rows) > 100 and float(rows[-1][0]) == pytest.approx(rep["time_s"], abs=1.0)
    assert (out / "coverage.png").stat().st_size > 10_000


def test_cover_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cover_cli.main(["--map", str(tmp_path / "none.yaml"), "--start", "0,0,0", "--out",
                           str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot read map" in err[0]
    c = _Canvas(1.0, 1.0)
    c.free(0.1, 0.1, 0.9, 0.9)
    yaml = save_map(tmp_path / "tiny.yaml", c.grid, 0.05)
    assert cover_cli.main(["--map", str(yaml), "--start", "0.05,0.05,0", "--out", str(tmp_path / "o"),
                           "--plan-only"]) == 2
    assert "overlaps an obstacle" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cover_cli.main(["--map", str(yaml), "--start", "1,2", "--out", str(tmp_path / "o")])
