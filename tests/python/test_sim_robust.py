"""Both controllers on a harsh plant the defaults were not tuned on (issue 10).

The plant: motor gain error 5 %, wheel slip 8 %, motor time constant 0.2 s, 2 deg hinge encoders (the
firmware told: enc_cpr 180, settle band 2 deg), wheel speed noise 0.2 rad/s: the "combined" plant of
bench/controller_bench.py, which runs the whole matrix. Two short reconfigurations and two locomotion
cases, one seed each: cheap.
"""

from __future__ import annotations

import math

import pytest

from _support import skip_unless_strict
from htetro.sim.config import load_plant_config
from htetro.sim.native_fut import NativeLibraryError, load_library
from htetro.sim.runner import run_scenario
from htetro.sim.scenarios import LOCOMOTION_CASES, RECONFIG_CASES

try:
    load_library()
except NativeLibraryError as exc:  # pragma: no cover
    skip_unless_strict(f"native simulator not built: {exc}", module=True)

HARSH = {"motor_gain_error_std": 0.05, "wheel_slip_std": 0.08, "motor_time_constant_s": 0.2,
         "hinge_encoder_resolution_deg": 2.0, "encoder_counts_per_rev": 180, "wheel_speed_noise_std": 0.2}
ENCODER_2DEG = {"settle_band_rad": math.radians(2.0), "enc_cpr": 180.0}


@pytest.mark.parametrize("sc", [RECONFIG_CASES[0], RECONFIG_CASES[3]], ids=lambda s: s.name)
def test_paper_settles_on_the_harsh_plant(sc):
    # A hinge already on its way used to be sent back to its start whenever an earlier, settled one
    # slipped out of the band: the two chased each other (not settled in 150 s, or 28 deg off).
    r = run_scenario(sc, load_plant_config(seed=1, **HARSH), params=ENCODER_2DEG, controller="paper")
    assert r.ok, r.error
    assert r.rmse_deg is not None and r.rmse_deg <= 2.17


# The cases the fast controller deviated most in before its feedback ran on the hinge estimate (4.7 and
# 3.8 deg: it saw the hinges only in 2 deg steps, a cycle late, and chattered at higher gains).
@pytest.mark.parametrize(("sc", "seed"), [(LOCOMOTION_CASES[4], 2), (LOCOMOTION_CASES[1], 3)],
                         ids=["turn [90,90,90] seed 2", "straight [80,22,64] seed 3"])
def test_fast_holds_the_shape_within_3_deg_while_moving_on_the_harsh_plant(sc, seed):
    r = run_scenario(sc, load_plant_config(seed=seed, **HARSH), params=ENCODER_2DEG, controller="fast")
    assert r.ok and r.settled, r.error
    assert r.max_dev_deg is not None and r.max_dev_deg <= 3.0
    assert r.handbacks == 0
