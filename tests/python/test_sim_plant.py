"""Physics invariants of the plant and the plant file."""

from __future__ import annotations

import math

import numpy as np
import pytest

from htetro.sim.config import DEFAULT_PLANT_FILE, ConfigError, load_plant_config
from htetro.sim.plant import Plant, chain_pose, hinge_wheel_speeds, rigid_motion, rigid_wheel_speeds

CFG = load_plant_config()
IDEAL = CFG.replace(wheel_slip_std=0.0, motor_gain_error_std=0.0, wheel_speed_noise_std=0.0,
                    hinge_friction=0.0)


def run(plant: Plant, speeds, seconds: float, dt: float = 0.01) -> None:
    for _ in range(round(seconds / dt)):
        plant.step(speeds(plant).ravel() if callable(speeds) else speeds.ravel(), dt)


def test_plant_file_has_every_required_key_documented():
    text = DEFAULT_PLANT_FILE.read_text()
    for key in ("seed", "motor_gain_error_std", "wheel_speed_noise_std", "wheel_slip_std",
                "motor_time_constant_s", "hinge_friction", "hinge_encoder_resolution_deg"):
        assert f"\n{key} = " in text
    assert CFG.block_size_m == 0.25 and CFG.wheel_radius_m == 0.028


def test_bad_plant_files_give_specific_errors(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("seed = 2\nwheel_slip_std = 3.0\n")
    with pytest.raises(ConfigError, match="wheel_slip_std"):
        load_plant_config(f)
    f.write_text("sead = 2\n")
    with pytest.raises(ConfigError, match=r"unknown key.*sead"):
        load_plant_config(f)
    f.write_text("hinge_sides = [1, 0, 1]\n")
    with pytest.raises(ConfigError, match="hinge_sides"):
        load_plant_config(f)
    with pytest.raises(ConfigError, match="not found"):
        load_plant_config(tmp_path / "missing.toml")
    f.write_text("seed = 7\n")
    assert load_plant_config(f).seed == 7 and load_plant_config(f).wheel_slip_std == CFG.wheel_slip_std


def test_geometry_matches_the_model_conventions():
    a = CFG.block_size_m
    straight = chain_pose(CFG, (0, 0, 0), (0, 0, 0))
    assert np.allclose(straight.centres, [[0, 0], [a, 0], [2 * a, 0], [3 * a, 0]])
    corner = chain_pose(CFG, (0, 0, 0), (0, math.pi / 2, 0))   # hinge 2, side +1: t = (a, a)
    assert np.allclose(corner.centres[2] - corner.centres[1], [a, a])
    folded = chain_pose(CFG, (0, 0, 0), (math.pi, 0, 0))       # side -1: block 2 folded under block 1
    assert np.allclose(folded.centres[1], [0, -a])


def test_bkm_rows_of_the_model_for_the_straight_chain():
    L, r = CFG.wheel_dist_m, CFG.wheel_radius_m
    bkm = np.array([[0, 1, -L], [1, 0, -L], [0, -1, -L], [-1, 0, -L]]) / r
    v, phi, w = 0.05, 0.4, 0.12
    speeds = rigid_wheel_speeds(CFG, (0, 0, 0), v, phi, w)
    for i in range(4):
        vc = np.array([v * math.cos(phi), v * math.sin(phi) + w * i * CFG.block_size_m])
        assert np.allclose(speeds[i], bkm @ np.array([vc[0], vc[1], w]))


@pytest.mark.parametrize("shape_deg", [(35, 20, 90), (45, 45, 180), (80, 22, 64)])
def test_locomotion_wheel_speeds_keep_the_shape_and_follow_the_rigid_motion(shape_deg):
    th = np.radians(shape_deg)
    v, phi, w = 0.045, -math.pi / 4, 0.154
    plant = Plant(IDEAL, np.random.default_rng(0))
    plant.set_state((0, 0, 0), th)
    # The wheels are commanded from the present pose each step, as the controller does.
    run(plant, lambda p: rigid_wheel_speeds(IDEAL, p.theta, v, phi, w), 10.0, dt=0.005)
    assert np.degrees(np.abs(plant.theta - th)).max() < 1e-6
    expected = rigid_motion((0, 0, 0), v, phi, w, 10.0)
    assert np.allclose(plant.pose, expected, atol=5e-4)


def test_straight_motion_without_slip_covers_v_times_t():
    plant = Plant(IDEAL, np.random.default_rng(0))
    plant.set_state((0, 0, 0), np.radians((80, 22, 64)))
    run(plant, rigid_wheel_speeds(IDEAL, plant.theta, 0.045, -math.pi / 4, 0.0), 10.0)
    assert np.hypot(*plant.pose[:2]) == pytest.approx(0.45, rel=1e-9)
    assert math.atan2(plant.pose[1], plant.pose[0]) == pytest.approx(-math.pi / 4)


@pytest.mark.parametrize("hinge", [0, 1, 2])
def test_reconfiguration_speeds_move_only_the_intended_hinge(hinge):
    th0 = np.radians((35.0, 20.0, 90.0))
    plant = Plant(IDEAL, np.random.default_rng(0))
    plant.set_state((0, 0, 0), th0)
    run(plant, lambda p: hinge_wheel_speeds(IDEAL, p.theta, hinge, 0.09), 2.0, dt=0.005)
    moved = plant.theta - th0
    assert moved[hinge] == pytest.approx(0.18, rel=1e-6)
    assert np.abs(np.delete(moved, hinge)).max() < 1e-9
    assert np.abs(plant.pose).max() < 1e-9          # block 1 stays put


def test_hinge_friction_makes_the_wheels_slip_a_little():
    rubbing = IDEAL.replace(hinge_friction=CFG.hinge_friction)
    plant = Plant(rubbing, np.random.default_rng(0))
    th0 = np.radians((35.0, 20.0, 90.0))
    plant.set_state((0, 0, 0), th0)
    run(plant, lambda p: hinge_wheel_speeds(rubbing, p.theta, 1, 0.09), 2.0, dt=0.005)
    assert 0.8 * 0.18 < plant.theta[1] - th0[1] < 0.18
    assert plant.last_slip_m_s > 0.0


def test_hinge_stops_at_its_mechanical_limit_and_block1_barely_moves():
    plant = Plant(IDEAL, np.random.default_rng(0))
    plant.set_state((0, 0, 0), np.radians((2.0, 30.0, 30.0)))
    speeds = hinge_wheel_speeds(IDEAL, plant.theta, 0, -0.5)
    run(plant, speeds, 1.0)
    assert plant.theta[0] == pytest.approx(0.0, abs=1e-12)
    assert plant.last_slip_m_s > 0.0               # the wheels now fight the stop and slip


def test_disturbances_are_seeded_and_make_an_open_loop_shape_drift():
    def drift(seed: int) -> np.ndarray:
        plant = Plant(CFG.replace(seed=seed), np.random.default_rng(seed))
        th = np.radians((45.0, 45.0, 180.0))
        plant.set_state((0, 0, 0), th)
        run(plant, lambda p: rigid_wheel_speeds(CFG, p.theta, 0.0, 0.0, 0.154), 10.0)
        return np.degrees(plant.theta - th)

    a, b, c = drift(1), drift(1), drift(2)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert 0.01 < np.abs(a).max() < 20.0


def test_wheel_map_code_0_is_a_free_rolling_wheel():
    # As the firmware's wheel map: 0 = no motor drives that wheel. It rolls freely, so whatever
    # "speed" is given for it, the other 15 wheels alone decide the motion.
    free = IDEAL.replace(wheel_map=((0, 2, 11, 12), (21, 22, 31, 32), (41, 42, 51, 52), (61, 62, 71, 72)))
    th = np.radians([40.0, 30.0, 70.0])
    v, phi, w = 0.05, 0.4, 0.1
    speeds = rigid_wheel_speeds(IDEAL, th, v, phi, w).ravel()
    speeds[0] += 5.0  # nonsense on the undriven wheel
    plant = Plant(free, np.random.default_rng(0))
    plant.set_state((0.0, 0.0, 0.0), tuple(th))
    run(plant, speeds, 1.0)
    assert np.abs(plant.theta - th).max() < 1e-9
    assert plant.pose == pytest.approx(rigid_motion((0.0, 0.0, 0.0), v, phi, w, 1.0), abs=1e-4)
    assert plant.last_slip_m_s < 1e-9
    # The same nonsense on a driven wheel fights the others: slip, and the chain bends.
    driven = Plant(IDEAL, np.random.default_rng(0))
    driven.set_state((0.0, 0.0, 0.0), tuple(th))
    run(driven, speeds, 1.0)
    assert driven.last_slip_m_s > 1e-3
    assert np.abs(driven.theta - th).max() > 1e-3


def test_wheel_map_needs_enough_driven_wheels():
    only_two = [[1, 2, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]
    cfg = load_plant_config(wheel_map=only_two)  # a valid map...
    with pytest.raises(ConfigError, match="cannot fix block 1's motion"):
        Plant(cfg, np.random.default_rng(0))    # ...but a plant it cannot move
    with pytest.raises(ConfigError, match=r"wheel_map\[0\]\[0\] = 3"):
        load_plant_config(wheel_map=[[3, 2, 11, 12], [21, 22, 31, 32], [41, 42, 51, 52], [61, 62, 71, 72]])


def test_world_gives_an_undriven_wheel_no_speed():
    from htetro.sim.world import World

    cfg = CFG.replace(wheel_map=((1, 2, 11, 12), (21, 0, 31, 32), (41, 42, 51, 52), (61, 62, 71, 72)))
    world = World(cfg)
    try:
        world.roboclaws.speed_qpps[:] = 1000.0
        speeds = world.wheel_speeds_rad_s()
        assert speeds[5] == 0.0
        assert np.count_nonzero(speeds) == 15
    finally:
        world.close()
