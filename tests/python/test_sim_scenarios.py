"""The built-in scenario set (the paper's) and the scenario file loader."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from htetro.reference import collides
from htetro.sim.scenarios import (
    LOCOMOTION_CASES,
    PAPER_RECONFIG,
    PAPER_STRAIGHT,
    PAPER_TURN,
    RECONFIG_CASES,
    ScenarioError,
    load_scenarios,
    parse_scenarios,
)


def test_the_paper_set():
    assert len(RECONFIG_CASES) == 10 and len(LOCOMOTION_CASES) == 10
    assert (PAPER_RECONFIG.start_deg, PAPER_RECONFIG.shape_deg) == ((0, 0, 0), (35, 20, 90))
    assert PAPER_TURN.shape_deg == (45, 45, 180) and PAPER_TURN.motion is not None
    assert (PAPER_TURN.motion.v, PAPER_TURN.motion.omega, PAPER_TURN.motion.duration_s) == (0.0, 0.154, 10.0)
    assert PAPER_STRAIGHT.shape_deg == (80, 22, 64) and PAPER_STRAIGHT.motion is not None
    m = PAPER_STRAIGHT.motion
    assert (m.v, m.phi, m.omega, m.duration_s) == (0.045, -math.pi / 4, 0.0, 10.0)
    assert len({sc.name for sc in RECONFIG_CASES + LOCOMOTION_CASES}) == 20


@pytest.mark.parametrize("sc", RECONFIG_CASES + LOCOMOTION_CASES, ids=lambda s: s.name)
def test_every_case_and_its_hinge_by_hinge_path_is_collision_free(sc):
    cur = np.array(sc.start_deg, dtype=float)
    for j in range(3):
        for v in np.linspace(cur[j], sc.shape_deg[j], 61):
            probe = cur.copy()
            probe[j] = v
            assert not collides(np.radians(probe)), f"{sc.name}: collides at {probe}"
        cur[j] = sc.shape_deg[j]


def test_a_file_round_trips(tmp_path):
    f = tmp_path / "s.json"
    f.write_text(json.dumps([sc.to_json() for sc in (PAPER_RECONFIG, PAPER_TURN)]))
    assert load_scenarios(f) == [PAPER_RECONFIG, PAPER_TURN]


@pytest.mark.parametrize(("data", "message"), [
    ({}, "non-empty JSON list"),
    ([], "non-empty JSON list"),
    ([1], "scenario 0: expected an object"),
    ([{"name": "a", "start_deg": [0, 0, 0]}], "missing field 'shape_deg'"),
    ([{"name": "a", "start_deg": [0, 0], "shape_deg": [0, 0, 0]}], "start_deg must be a list of three"),
    ([{"name": "a", "start_deg": [0, 0, 0], "shape_deg": [0, 200, 0]}], r"shape_deg\[1\] = 200"),
    ([{"name": "a", "start_deg": [0, 0, 0], "shape_deg": [0, "x", 0]}], "finite number"),
    ([{"name": "a", "start_deg": [0, 0, 0], "shape_deg": [0, 0, 0], "speed": 1}], "unknown field"),
    ([{"name": "a", "start_deg": [0, 0, 0], "shape_deg": [0, 0, 0], "motion": {"v": 0.1}}],
     "missing phi, omega, duration_s"),
    ([{"name": "a", "start_deg": [0, 0, 0], "shape_deg": [0, 0, 0],
       "motion": {"v": 5, "phi": 0, "omega": 0, "duration_s": 1}}], r"motion.v = 5"),
    ([{"name": "a", "start_deg": [0, 0, 0], "shape_deg": [0, 0, 0], "motion": None}] * 2, "duplicate name"),
    ([{"name": "", "start_deg": [0, 0, 0], "shape_deg": [0, 0, 0]}], "non-empty string"),
])
def test_bad_scenarios_are_refused_with_the_reason(data, message):
    with pytest.raises(ScenarioError, match=message):
        parse_scenarios(data, "s.json")


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenarios(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text("[{,]")
    with pytest.raises(ScenarioError, match="not valid JSON"):
        load_scenarios(bad)
