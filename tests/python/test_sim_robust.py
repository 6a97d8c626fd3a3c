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
from htetro import _protocol as p
from htetro.sim.config import load_plant_config
from htetro.sim.host import SimHost
from htetro.sim.native_fut import NativeLibraryError, load_library
from htetro.sim.runner import run_scenario
from htetro.sim.scenarios import LOCOMOTION_CASES, RECONFIG_CASES
from htetro.sim.world import World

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
# 3.8 deg: it saw the hinges only in 2 deg steps, a cycle late, and chattered at higher gains), and the
# one it deviated most in before the motors' lag was estimated and the disturbance counter came in on
# the slow motors (3.39 deg: speed-noise bursts that outlive the 0.2 s motor lag).
@pytest.mark.parametrize(("sc", "seed"), [(LOCOMOTION_CASES[4], 2), (LOCOMOTION_CASES[1], 3),
                                          (LOCOMOTION_CASES[4], 3)],
                         ids=["turn [90,90,90] seed 2", "straight [80,22,64] seed 3",
                              "turn [90,90,90] seed 3"])
def test_fast_holds_the_shape_within_3_deg_while_moving_on_the_harsh_plant(sc, seed):
    r = run_scenario(sc, load_plant_config(seed=seed, **HARSH), params=ENCODER_2DEG, controller="fast")
    assert r.ok and r.settled, r.error
    assert r.max_dev_deg is not None and r.max_dev_deg <= 3.0
    assert r.handbacks == 0


def _motor_lag_after_a_move(seed: int, params: dict[str, float], **plant: object) -> tuple[float, float, int]:
    """(persistence per cycle, the disturbance counter's engagement, fits) the firmware's online motor-lag
    estimate (firmware/core/motor_lag.h) ends with after reaching [90,90,90] from I and turning in it."""
    world = World(load_plant_config(seed=seed, **plant))  # type: ignore[arg-type]
    try:
        host = SimHost(world)
        host.connect(telemetry_every_cycles=15)
        for name, value in params.items():
            host.set_param(name, value)
        host.run(2.0)  # booted (new encoder settings read as a jump: cleared once)
        if host.last_state == p.RobotState.FAULT:
            host.request(p.ClearFault())
            host.run(2.0)
        settled0 = host.settled_count
        host.request(p.SetShape(theta_rad=tuple(math.radians(x) for x in (90.0, 90.0, 90.0))))
        host.run(30.0, until=lambda: host.settled_count > settled0)
        assert host.settled_count > settled0
        host.request(p.SetMotion(v_m_s=0.0, phi_rad=0.0, omega_rad_s=-0.1))
        host.run(4.0)
        rho, engaged, _gain, fits = world.fut.motor_lag()
        return rho, engaged, fits
    finally:
        world.close()


# The estimate must tell the motors apart whatever else is wrong with the plant: quick motors (0.05 s)
# with speed noise, a large gain error, slip or a wheel not driven keep the counter off (it made the
# speed-noise plant worse); slow motors (0.2 s, alone or with everything else) get it.
@pytest.mark.parametrize(("plant", "slow"), [
    ({}, False),
    ({"wheel_speed_noise_std": 0.3}, False),
    ({"motor_gain_error_std": 0.10, "wheel_slip_std": 0.12}, False),
    ({"motor_time_constant_s": 0.2}, True),
    ({"motor_time_constant_s": 0.3}, True),
    (HARSH, True),
], ids=["default", "noise 0.3", "gain 10 % slip 12 %", "tau 0.2 s", "tau 0.3 s", "harsh"])
def test_the_motor_lag_estimate_engages_the_counter_only_on_slow_motors(plant, slow):
    params = ENCODER_2DEG if "hinge_encoder_resolution_deg" in plant else {}
    rho, engaged, fits = _motor_lag_after_a_move(2, params, **plant)
    assert fits >= 1
    if slow:  # lag_engage_s 0.19 s: persistence 0.707 at 66 ms
        assert rho >= 0.71 and engaged > 0.0
    else:
        assert rho <= 0.68 and engaged == 0.0
