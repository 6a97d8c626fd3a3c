"""Encoder trust in the twin (issue 22, item 8; firmware/core/hinge_check.h), against the plant's truth:

- an encoder that jumps +30 deg and stays (a slipped coupling) is not trusted again after ``clear``: no shape
  is reported settled on it until it is recalibrated, and then the shape is right in the plant's truth;
- an encoder that freezes during a reshape is named within half a second or so;
- the stiff-hinge plant (``hinge_friction`` x10) raises no false HINGEn_DISAGREES over random changes.

The spread over plants and the detection times are bench/hinge_check_bench.py's.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from _support import import_or_skip, skip_unless_strict
from htetro import _protocol as p

sim = import_or_skip("htetro.sim", "the simulated robot (htetro.sim) is not available")
try:
    from htetro.sim import open_sim_port

    _probe = open_sim_port(speed=None, timeout=0.01)
    _probe.close()
except Exception as exc:  # the native library is not built
    skip_unless_strict(f"the simulated robot cannot start: {exc}", module=True)

from htetro.sim.campaign import execute  # noqa: E402
from htetro.sim.config import load_plant_config  # noqa: E402
from htetro.sim.host import SimHost, SimHostError  # noqa: E402
from htetro.sim.world import World  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from controller_bench import build_runs, random_changes  # noqa: E402

DISAGREES = [1 << (p.FaultBit.HINGE1_DISAGREES + j) for j in range(3)]
IMPLAUSIBLE = [1 << (p.FaultBit.HINGE1_IMPLAUSIBLE + j) for j in range(3)]


def _rad(deg: tuple[float, float, float]) -> tuple[float, float, float]:
    return (math.radians(deg[0]), math.radians(deg[1]), math.radians(deg[2]))


def _connected(**plant: object) -> tuple[World, SimHost]:
    world = World(load_plant_config(seed=1).replace(**plant), emulators="python")
    host = SimHost(world)
    host.connect(telemetry_every_cycles=1)
    host.run(1.5)
    return world, host


def test_a_jumped_encoder_is_not_trusted_after_clear_until_recalibrated() -> None:
    world, host = _connected()
    try:
        world.encoders.offset_deg = {0: 30.0}   # hinge 1's coupling slips: its reading +30 deg from now on
        host.run(1.0)
        assert host.last_faults & IMPLAUSIBLE[0], hex(host.last_faults)
        assert host.last_faults & DISAGREES[0], hex(host.last_faults)   # the wheels saw no turn
        with pytest.raises(SimHostError, match="FAULT or ESTOP"):
            host.request(p.ClearFault())                          # the disagreement stays
        host.run(0.5)
        assert host.last_state == p.RobotState.FAULT
        settled0 = host.settled_count
        with pytest.raises(SimHostError):
            host.request(p.SetShape(theta_rad=_rad((35.0, 20.0, 90.0))))
        host.run(3.0)
        assert host.settled_count == settled0
        # Recalibrated (the zero where the reading now is 0 deg): trusted again, the shape right in truth.
        counts = round(30.0 * world.cfg.encoder_counts_per_rev / 360.0)
        host.set_param("enc1_zero", counts)
        host.run(0.5)
        host.request(p.ClearFault())
        host.run(0.5)
        assert host.last_state == p.RobotState.IDLE
        host.request(p.SetShape(theta_rad=_rad((35.0, 20.0, 90.0))))
        host.run(30.0, until=lambda: host.settled_count > settled0)
        assert host.settled_count > settled0
        truth = [math.degrees(float(t)) for t in world.plant.theta]
        assert abs(truth[0] - 35.0) < 2.0, truth
    finally:
        world.close()


@pytest.mark.parametrize("hinge", [0, 2])
def test_an_encoder_frozen_during_a_reshape_is_named_within_half_a_second(hinge: int) -> None:
    world, host = _connected()
    try:
        host.request(p.SetShape(theta_rad=_rad((35.0, 20.0, 90.0))))
        host.run(0.5)
        world.encoders.stuck = {hinge: math.degrees(float(world.plant.theta[hinge]))}
        t0 = world.now_s()
        host.run(5.0, until=lambda: bool(host.last_faults & DISAGREES[hinge]))
        assert host.last_faults & DISAGREES[hinge], hex(host.last_faults)
        # Measured 0.51 s (hinge 1, 10 deg/s there) and 0.31 s (hinge 3, 25 deg/s): hinge_check_bench.py.
        assert world.now_s() - t0 <= 0.6
        assert host.last_state == p.RobotState.FAULT
    finally:
        world.close()


def test_the_stiff_hinge_plant_raises_no_false_disagreement() -> None:
    # Before: 2 of these 16 changes (random seed 2) ended in HINGE2/3_DISAGREES, the robot in FAULT.
    runs = build_runs(["friction x10"], random_changes(16, 2), [1], ("fast",))
    rows = [outcome.row for _, outcome in execute(runs, jobs=1)]
    faulted = [(r["scenario"], r["error"]) for r in rows if not r["settled"]]
    assert not faulted
