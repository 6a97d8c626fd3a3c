"""An encoder coarser than the firmware is told (issue 19 item 2): a 2 deg encoder whose counts are
1/360 of a turn, with enc_cpr left at 360, reads only every second count. The firmware notices it from
the readings' changes, says so once per hinge (ENCODER_STEP_MISMATCH with the step it measured) and
keeps the hinge estimate inside the encoder's true 2 deg cell (tests/native/test_encoder_step.cpp); an
encoder as told raises nothing."""

from __future__ import annotations

import math

from htetro import _protocol as p
from htetro.sim.config import load_plant_config
from htetro.sim.host import SimHost
from htetro.sim.world import World


def _reshape(plant: dict[str, float]) -> tuple[SimHost, World]:
    world = World(load_plant_config().replace(**plant))
    host = SimHost(world)
    host.connect(telemetry_every_cycles=1)
    host.run(1.0)
    host.request(p.SetShape(theta_rad=tuple(math.radians(v) for v in (35.0, 20.0, 90.0))))
    host.run(8.0)
    return host, world


def _mismatches(host: SimHost) -> list[p.Event]:
    return [e for _, e in host.log.events if e.code == p.EventCode.ENCODER_STEP_MISMATCH]


def test_a_coarser_encoder_than_told_is_reported_once_per_hinge_with_its_step() -> None:
    host, world = _reshape({"hinge_encoder_resolution_deg": 2.0, "encoder_counts_per_rev": 360})
    try:
        found = _mismatches(host)
        assert sorted(e.arg0 for e in found) == [1, 2, 3]          # every hinge moved, each told once
        assert all(e.arg1 == 2 and e.level == p.EventLevel.WARNING for e in found)
        assert host.settled_count >= 1                               # and the reshape went on to settle
    finally:
        world.close()


def test_an_encoder_as_told_raises_no_mismatch() -> None:
    host, world = _reshape({})
    try:
        assert _mismatches(host) == []
    finally:
        world.close()
