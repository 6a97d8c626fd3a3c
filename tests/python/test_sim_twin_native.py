"""The C++ bus peers and exchange loop (htetro.sim.native_twin) against the Python reference emulators:
the same bytes at the same times on every port for a seed, across plants and faults."""

from __future__ import annotations

import io

import numpy as np
import pytest

from htetro import _protocol as p
from htetro.sim.config import load_plant_config
from htetro.sim.host import SimHost
from htetro.sim.native_fut import NativeLibraryError, load_library
from htetro.sim.runner import run_scenario
from htetro.sim.scenarios import Motion, Scenario
from htetro.sim.world import World

try:
    load_library()
except NativeLibraryError as exc:  # pragma: no cover
    pytest.skip(f"native simulator not built: {exc}", allow_module_level=True)

SHORT = Scenario("short", (35.0, 20.0, 90.0), (40.0, 20.0, 90.0), Motion(0.03, 0.3, 0.05, 2.0))

PLANTS = {
    "default": {},
    "rough": {"motor_gain_error_std": 0.08, "wheel_speed_noise_std": 0.3, "wheel_slip_std": 0.1,
              "motor_time_constant_s": 0.15, "hinge_encoder_resolution_deg": 2.0,
              "roboclaw_reply_latency_s": 0.003, "encoder_reply_latency_s": 0.004},
    # encoder counts the firmware is not set up for: it faults, the bytes must still agree
    "quiet-miswired": {"wheel_speed_noise_std": 0.0, "wheel_slip_std": 0.0, "motor_time_constant_s": 0.0,
                     "encoder_counts_per_rev": 4096, "encoder_direction": [1, -1, 1],
                     "encoder_zero_counts": [100, 2000, 4095], "hinge_encoder_resolution_deg": 0.0},
    # the health model: a draining pack, a controller's error word, a jammed wheel, quick heat
    "unhealthy": {"battery_drain_v_per_s": 0.05, "rc_error_address": 0x85, "rc_error_bits": 0x00012000,
                  "rc_error_at_s": 1.5, "wheel_stall": "b2w3", "wheel_stall_at_s": 1.0,
                  "roboclaw_thermal_tau_s": 1.0, "roboclaw_heat_c_per_a2": 3.0,
                  "roboclaw_ispeed_step_qpps": 300.0},
}


def _captured(emulators: str, cfg_changes: dict[str, object], seed: int) -> tuple[str, dict[str, object]]:
    out = io.StringIO()
    res = run_scenario(SHORT, load_plant_config(seed=seed, **cfg_changes), capture=out, emulators=emulators)
    return out.getvalue(), {**res.report(), "ok": res.ok, "error": res.error}


@pytest.mark.parametrize("plant", sorted(PLANTS))
def test_native_buses_give_the_reference_bytes_at_the_reference_times(plant):
    seed = 1 + sorted(PLANTS).index(plant)
    ref, ref_report = _captured("python", PLANTS[plant], seed)
    nat, nat_report = _captured("native", PLANTS[plant], seed)
    assert ref.count("\n") > 5_000  # both buses busy for seconds
    assert ref_report["ok"] == (plant not in ("quiet-miswired", "unhealthy"))
    assert nat == ref
    assert nat_report == ref_report


def _faulted_capture(emulators: str) -> str:
    """Unplugged controllers and encoders, and a baud rate the Roboclaws do not speak, mid-run."""
    out = io.StringIO()
    world = World(load_plant_config(seed=5), capture=out, emulators=emulators)
    host = SimHost(world)
    host.connect(telemetry_every_cycles=1)
    host.run(1.0)
    world.roboclaws.silent.add(0x83)
    world.encoders.silent.add(2)
    host.run(0.7)
    world.roboclaws.silent.clear()
    world.encoders.silent.clear()
    host.run(0.5)
    host.set_param("rc_baud", 38400.0)
    host.request(p.ParamSave(), timeout_s=5.0)
    world.fut.reset("external")  # the new rate is taken at the next begin()
    host.run(0.3)
    host.connect(telemetry_every_cycles=1)
    host.run(0.5)
    states = (host.last_state, host.last_faults, bool(world.roboclaws.baud_mismatch),
              world.roboclaws.bad_packets, world.encoders.bad_frames)
    assert states[2], "the firmware's new rc_baud must leave the controllers deaf"
    world.close()
    return out.getvalue() + f"# {states}\n"


def test_native_buses_follow_the_reference_through_unplugged_devices_and_a_wrong_baud():
    assert _faulted_capture("native") == _faulted_capture("python")


def test_native_buses_move_the_motors_as_the_reference():
    worlds = [World(load_plant_config(seed=9), emulators=e) for e in ("python", "native")]
    try:
        for w in worlds:
            host = SimHost(w)
            host.connect()
            host.run(1.0)
            host.request(p.SetMotion(v_m_s=0.05, phi_rad=0.4, omega_rad_s=0.1))
            host.run(1.5)
        ref, nat = worlds
        assert nat.emulators == "native" and ref.emulators == "python"
        assert np.abs(nat.wheel_speeds_rad_s()).max() > 0.5
        assert np.array_equal(nat.wheel_speeds_rad_s(), ref.wheel_speeds_rad_s())
        assert np.array_equal(nat.roboclaws.counts, ref.roboclaws.counts)
        assert np.array_equal(nat.plant.pose, ref.plant.pose)
        assert nat.roboclaws.ok_packets == ref.roboclaws.ok_packets > 100
        assert nat.encoders.requests_ok == ref.encoders.requests_ok > 10
    finally:
        for w in worlds:
            w.close()


def test_emulator_choice_is_checked():
    with pytest.raises(ValueError, match="emulators='fast'"):
        World(emulators="fast")
    w = World()
    assert w.emulators == "native"  # the default with the native back end
    w.close()


def test_native_plant_fit_matrix_is_the_reference_to_the_bit():
    from htetro.sim.plant import _native_fit_matrix, fit_matrix_python

    rng = np.random.default_rng(0)
    for sides in ((-1, 1, 1), (1, -1, -1), (1, 1, 1)):
        cfg = load_plant_config(hinge_sides=list(sides), block_size_m=0.3, wheel_dist_m=0.11)
        fit = _native_fit_matrix(cfg)
        assert fit is not None
        for _ in range(200):
            th = rng.uniform(-0.5, 3.6, 3).tolist()
            out = np.empty((16, 6))
            fit(out, th)
            assert np.array_equal(out, fit_matrix_python(cfg, th))


def test_native_trace_centres_are_chain_pose_to_the_bit():
    from htetro.sim.plant import chain_centres, chain_pose

    rng = np.random.default_rng(1)
    for sides in ((-1, 1, 1), (1, -1, 1)):
        cfg = load_plant_config(hinge_sides=list(sides))
        poses = rng.uniform(-3, 3, (50, 3))
        thetas = rng.uniform(0, 3.1, (50, 3))
        want = np.array([chain_pose(cfg, p, t).centres for p, t in zip(poses, thetas, strict=True)])
        assert np.array_equal(chain_centres(cfg, poses, thetas), want)
