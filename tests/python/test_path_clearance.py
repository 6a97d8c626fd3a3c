"""The path check's clearance (``path_margin_m``): the shared vectors tests/vectors/path_clearance.json (from
the Python reference, read also by tests/native/test_path_clearance.cpp) against the firmware's own check
through ``htetro.native`` (what the coverage planner asks), the tetrominoes and demo changes still allowed,
and a grazing path refused with the usual collision error."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from htetro import native
from htetro import reference as ref
from htetro.coverage.footprint import RobotGeometry
from htetro.sim.scenarios import PAPER_SET

ROOT = Path(__file__).resolve().parents[2]
VECTORS = ROOT / "tests" / "vectors" / "path_clearance.json"


def _cases(kind: str) -> list[dict[str, Any]]:
    lines = VECTORS.read_text().splitlines()
    return [c for c in (json.loads(line) for line in lines[1:]) if c["kind"] == kind]


def _rad(deg: list[float]) -> np.ndarray:
    return np.radians(np.asarray(deg, dtype=np.float64))


def test_the_committed_path_vectors_are_the_reference_s() -> None:
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "gen_path_vectors.py"), "--check"],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr


def test_the_defaults_are_the_vectors_and_the_reference_s() -> None:
    head = json.loads(VECTORS.read_text().splitlines()[0])
    assert head["default_clearance_m"] == ref.PATH_CLEARANCE_M == native.DEFAULT_PATH_MARGIN_M
    assert head["path_step_rad"] == native.DEFAULT_PATH_STEP_RAD
    assert head["tolerance_m"] == ref.COLLISION_TOLERANCE_M


def test_the_firmware_s_gaps_and_paths_are_the_vectors() -> None:
    for c in _cases("gaps"):
        assert native.pair_gaps(_rad(c["theta_deg"])) == pytest.approx(c["gaps_m"], abs=2e-6), c
    plans = _cases("plan")
    assert sum(c["corners"] is None for c in plans) > 10
    assert any(c["corners"] is not None and len(c["corners"]) > 1 for c in plans)
    for c in plans:
        got = native.plan_path(_rad(c["start_deg"]), _rad(c["target_deg"]), mode=c["mode"],
                               margin_m=c["clearance_m"], hinge_order=c.get("order", (0, 1, 2)))
        want = None if c["corners"] is None else tuple(c["corners"])
        assert got == want, c


def test_the_margin_changes_the_outcome_of_a_grazing_line_only() -> None:
    # The vectors' margin cases: clear at margin 0; at 1 cm the straight line passes too close to a contact
    # neither end has, so the fast controller detours and a straight-only mode refuses.
    by_key: dict[tuple[Any, ...], dict[float, Any]] = {}
    for c in _cases("plan"):
        key = (tuple(c["start_deg"]), tuple(c["target_deg"]), c["mode"])
        by_key.setdefault(key, {})[c["clearance_m"]] = c["corners"]
    pairs = [v for v in by_key.values() if 0.0 in v]
    assert len(pairs) >= 8
    for v in pairs:
        assert v[0.0] == [7]
        assert v[ref.PATH_CLEARANCE_M] != [7]


def test_every_tetromino_and_demo_change_keeps_its_path_under_the_margin() -> None:
    shapes = list(ref.TETROMINOES_DEG.values())
    changes = [(a, b) for a in shapes for b in shapes if a != b]
    changes += [(s.start_deg, s.shape_deg) for s in PAPER_SET]
    for a, b in changes:
        for mode in ("planned", "straight", "hinge_by_hinge"):
            without = native.plan_path(_rad(list(a)), _rad(list(b)), mode=mode, margin_m=0.0)
            with_margin = native.plan_path(_rad(list(a)), _rad(list(b)), mode=mode)
            # The margin refuses nothing any mode took before (contact pairs at the ends are exempt).
            assert (with_margin is None) == (without is None), (a, b, mode)
        assert native.plan_path(_rad(list(a)), _rad(list(b))) is not None, (a, b)


def test_the_coverage_planner_sweeps_only_what_the_firmware_takes_straight() -> None:
    a, b = (60.0, 165.0, 75.0), (120.0, 90.0, 150.0)  # the line grazes a contact: refused at 1 cm
    assert not RobotGeometry().straight_change_clear(a, b)
    assert RobotGeometry(path_margin_m=0.0).straight_change_clear(a, b)
    assert RobotGeometry().straight_change_clear((0.0, 0.0, 0.0), ref.TETROMINOES_DEG["O"])


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ValueError, match="mode"):
        native.plan_path([0, 0, 0], [0.1, 0, 0], mode="sideways")
    with pytest.raises(ValueError, match="hinge_order"):
        native.plan_path([0, 0, 0], [0.1, 0, 0], hinge_order=(0, 0, 1))
    with pytest.raises(native.KinematicsError, match="out_of_range"):
        native.plan_path([0, 0, 0], [0.1, 0, 0], margin_m=-0.01)
    with pytest.raises(native.KinematicsError, match="not_finite"):
        native.plan_path([0, 0, math.nan], [0.1, 0, 0])
    with pytest.raises(native.KinematicsError, match="out_of_range"):
        native.pair_gaps([0, 0, 4.0])


def test_a_grazing_straight_line_is_refused_with_a_collision_error_and_taken_at_margin_0() -> None:
    from _support import import_or_skip

    sim = import_or_skip("htetro.sim", "the simulated robot (htetro.sim) is not available")
    from htetro import Robot
    from htetro.errors import CollisionError

    del sim
    with Robot.connect("sim", speed=20.0) as robot:
        robot.params["host_timeout_ms"] = 5000  # room for a starved keepalive on a busy machine
        robot.params["controller"] = 0  # paper, all hinges at once: the straight line or nothing
        robot.params["simultaneous"] = True
        robot.params["rate_max_rad_s"] = 0.5
        robot.reconfigure([60, 165, 75], timeout=120)
        with pytest.raises(CollisionError):
            robot.reconfigure([120, 90, 150], timeout=60)
        assert any(e.code == "SHAPE_REFUSED" for e in robot.events())
        robot.params["path_margin_m"] = 0.0  # overlap only: the line is clear
        robot.reconfigure([120, 90, 150], timeout=120)
