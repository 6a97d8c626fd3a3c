"""The bounds a shape change's time is measured against (htetro.sim.bounds), and the fast controller
against them on random collision-free straight-line changes (issue 10: "any collision-free
straight-line change", the bench's ``--random-changes``)."""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
import pytest

from _support import load_script, skip_unless_strict
from htetro import native
from htetro.sim.bounds import acceleration_bound_s, saturation_bound_s, unit_wheel_speeds
from htetro.sim.native_fut import NativeLibraryError, load_library
from htetro.sim.runner import run_scenario
from htetro.sim.scenarios import Scenario

try:
    load_library()
except NativeLibraryError as exc:  # pragma: no cover
    skip_unless_strict(f"native simulator not built: {exc}", module=True)

TOP_RAD_S = 5.86
ACCEL_RAD_S2 = 30.0


def controller_bench() -> ModuleType:
    return load_script("bench/controller_bench.py")


def test_a_tiny_change_is_all_ramps_the_motors_allow():
    # 0.5 deg of hinge 3 from I: the wheels' factors hardly change on the way, so the fastest run is
    # the triangle at the acceleration limit, 2 sqrt(d c / A), far above the top-speed bound d c / V.
    d = math.radians(0.5)
    c = float(np.abs(unit_wheel_speeds(np.zeros(3), np.array([0.0, 0.0, 1.0]))).max())
    assert acceleration_bound_s((0, 0, 0), (0, 0, 0.5)) == pytest.approx(2 * math.sqrt(d * c / ACCEL_RAD_S2),
                                                                        rel=1e-3)
    assert saturation_bound_s((0, 0, 0), (0, 0, 0.5)) == pytest.approx(d * c / TOP_RAD_S, rel=1e-3)


def test_a_long_change_takes_the_ramps_longer_than_the_saturation_bound():
    # speeding up and braking at A lose top / A against a run at top speed throughout
    for start, target in [((0, 0, 0), (35, 20, 90)), ((0, 0, 0), (90, 90, 90)), ((80, 22, 64), (35, 20, 90))]:
        extra = acceleration_bound_s(start, target) - saturation_bound_s(start, target)
        assert extra == pytest.approx(TOP_RAD_S / ACCEL_RAD_S2, abs=0.01)
    extra_2a = (acceleration_bound_s((0, 0, 0), (90, 90, 90), motor_accel_rad_s2=2 * ACCEL_RAD_S2)
                - saturation_bound_s((0, 0, 0), (90, 90, 90)))
    assert extra_2a == pytest.approx(TOP_RAD_S / (2 * ACCEL_RAD_S2), abs=0.01)


def test_the_acceleration_bound_is_never_below_the_saturation_bound():
    rng = np.random.default_rng(3)
    for _ in range(8):
        start, target = rng.uniform(0, 180, 3), rng.uniform(0, 180, 3)
        slowest = acceleration_bound_s(start, target, samples=100)
        assert slowest >= saturation_bound_s(start, target, samples=100)
    assert acceleration_bound_s((10, 20, 30), (10, 20, 30)) == 0.0


def test_random_changes_are_clear_straight_lines_of_three_kinds_and_repeat_for_a_seed():
    bench = controller_bench()
    changes = bench.random_changes(12, seed=4)
    assert [sc.name for sc in changes] == [sc.name for sc in bench.random_changes(12, seed=4)]
    assert [sc.name for sc in changes] != [sc.name for sc in bench.random_changes(12, seed=5)]
    assert [sc.name.split(" [")[0] for sc in changes[:3]] == ["from I", "any", "small"]
    for sc in changes:
        a = [math.radians(v) for v in sc.start_deg]
        b = [math.radians(v) for v in sc.shape_deg]
        assert not native.collides(a) and not native.collides(b)
        assert native.plan_path(a, b) == (7,)
        largest = max(abs(x - y) for x, y in zip(sc.start_deg, sc.shape_deg, strict=True))
        assert largest >= 2
        if sc.name.startswith("small"):
            assert largest <= 20
        if sc.name.startswith("from I"):
            assert sc.start_deg == (0.0, 0.0, 0.0)


def _changes() -> list[Scenario]:
    drawn = controller_bench().random_changes(6, seed=1)
    # five of the bench's first draws (the sixth, a 12 s change, is left to the bench) and the change that
    # was farthest over the acceleration-aware bound of the bench's 100 (1.21x: the hinges lagged the
    # reference by about a degree, and their catching up was charged to the reference's speed)
    worst = Scenario("any [64, 122, 80]->[25, 53, 166]", (64.0, 122.0, 80.0), (25.0, 53.0, 166.0))
    return [*drawn[:4], drawn[5], worst]


@pytest.mark.parametrize("sc", _changes(), ids=lambda s: s.name)
def test_fast_on_any_clear_straight_line_change_is_near_what_the_motors_allow(sc):
    r = run_scenario(sc, controller="fast")
    assert r.ok and r.settled, r.error
    assert r.settle_time_s is not None
    assert saturation_bound_s(sc.start_deg, sc.shape_deg) < r.settle_time_s
    assert r.settle_time_s <= 1.2 * acceleration_bound_s(sc.start_deg, sc.shape_deg)
    assert r.rmse_deg is not None and r.rmse_deg <= 0.5
    assert r.block1_drift_m is not None and r.block1_drift_m <= 0.01
