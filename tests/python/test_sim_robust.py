"""Both controllers on a harsh plant the defaults were not tuned on (issue 10).

The plant: motor gain error 5 %, wheel slip 8 %, motor time constant 0.2 s, 2 deg hinge encoders (the
firmware told: enc_cpr 180, settle band 2 deg), wheel speed noise 0.2 rad/s: the "combined" plant of
bench/controller_bench.py, which runs the whole matrix. Two short reconfigurations, one seed: cheap.
"""

from __future__ import annotations

import math

import pytest

from _support import skip_unless_strict
from htetro.sim.config import load_plant_config
from htetro.sim.native_fut import NativeLibraryError, load_library
from htetro.sim.runner import run_scenario
from htetro.sim.scenarios import RECONFIG_CASES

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
