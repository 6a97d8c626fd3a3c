"""A move begun right after the first pose fixes waits for the estimate's heading (issue 19 item 3):
with move_wait_rad set, the robot stands until the fused heading's std is at most that, at most
move_wait_max_s, says how long it waited (MOVE_WAITED) and then anchors the line, so the first fixes'
heading error does not stay in the line for the whole move. Off (0, the default), it sets off at once."""

from __future__ import annotations

import math

from htetro import _protocol as p
from htetro.sim.config import load_plant_config
from htetro.sim.host import SimHost
from htetro.sim.world import World

SENSOR = {"pose_sensor_rate_hz": 5.0, "pose_sensor_noise_m": 0.01, "pose_sensor_noise_deg": 1.0,
          "pose_sensor_latency_s": 0.1}


def _start_move(params: dict[str, float]) -> tuple[World, SimHost, float]:
    world = World(load_plant_config().replace(**SENSOR))
    host = SimHost(world)
    host.connect(telemetry_every_cycles=0)
    for name, value in params.items():
        host.set_param(name, value)
    host.run(1.0)                                                  # a few fixes: the estimate still unsure
    x0 = float(world.plant.pose[0])
    host.request(p.SetMotion(v_m_s=0.045, phi_rad=0.0, omega_rad_s=0.0))
    return world, host, x0


def _waits(host: SimHost) -> list[p.Event]:
    return [e for _, e in host.log.events if e.code == p.EventCode.MOVE_WAITED]


def test_a_move_waits_standing_for_a_sure_heading_and_says_how_long() -> None:
    world, host, x0 = _start_move({"move_wait_rad": math.radians(0.1), "move_wait_max_s": 40.0})
    try:
        host.run(5.0)
        assert abs(float(world.plant.pose[0]) - x0) < 0.005           # standing while it waits
        assert _waits(host) == []
        host.run(40.0, until=lambda: bool(_waits(host)))
        (waited,) = _waits(host)
        assert 5000 < waited.arg0 <= 40000                              # ms: ~100 fixes of 1 deg at 5 Hz
        host.run(2.0)
        assert float(world.plant.pose[0]) - x0 > 0.05                   # and then it moves
    finally:
        world.close()


def test_the_wait_is_bounded_and_off_by_default() -> None:
    world, host, x0 = _start_move({"move_wait_rad": math.radians(0.01), "move_wait_max_s": 3.0})
    try:
        host.run(5.0)
        (waited,) = _waits(host)
        assert 2900 <= waited.arg0 <= 3100                              # the bound, not the (unreachable) std
    finally:
        world.close()
    world, host, x0 = _start_move({})
    try:
        host.run(2.0)
        assert float(world.plant.pose[0]) - x0 > 0.05 and _waits(host) == []
    finally:
        world.close()
