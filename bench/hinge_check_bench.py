"""The hinge encoder cross-check (firmware/core/hinge_check.h) in the twin: false alarms across plants, and
how soon a stuck encoder is named.

Healthy runs (native twin, the fast controller, shape held and morph on the move as by default): from the
I shape to a shape, then moves (straight, sideways, turning, an arc, the top speed, a morph on the move);
per run the largest ratio of a hinge's disagreement to its allowance (sampled every 0.2 s) and whether
HINGEn_DISAGREES was raised. A ratio under 1 is no alarm; the margin to 1 says how far it holds.

Stuck runs (python emulators, the fault injection ``encoders.stuck``): the robot moves, and after 3 s one
hinge's encoder keeps reporting a fixed angle (its reading then, or that plus an offset); figures: the
time to HINGEn_DISAGREES (or none), and how far the true hinge had gone from its target by then.

Trust runs (issue 22, ``--trust`` for these only): the false alarms over random collision-free changes
(controller_bench's ``random_changes``) on each plant, both controllers, counted as the changes that end
with a HINGEn_DISAGREES; and how soon an encoder frozen during a reshape is named (the python
emulators' ``encoders.stuck``, from the I shape to [35,20,90] and to [90,90,90], frozen 0.5 s and 1.5 s
into the reshape), with the hinge's rate by the plant's truth when it froze and how far it went on.

Prints JSON. Usage: ``python3 bench/hinge_check_bench.py [--seeds 2] [--quick] [--duration-scale 1]
[--plants NAME ...] [--trust] [--changes 16]``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "host"))

from htetro import _protocol as p
from htetro.sim.campaign import execute
from htetro.sim.config import load_plant_config
from htetro.sim.host import SimHost
from htetro.sim.world import World

sys.path.insert(0, str(Path(__file__).resolve().parent))
from controller_bench import PLANTS as MATRIX
from controller_bench import build_runs, random_changes

# The plant matrix is controller_bench's (one definition), plus the combined plant at 10 % gain error:
# the check's allowance must hold on the harshest floor too.
COMBINED_OVERRIDES, COMBINED_PARAMS = MATRIX["combined"]
PLANTS: dict[str, tuple[dict[str, Any], dict[str, float]]] = {
    **MATRIX,
    "combined, gain 10%": ({**COMBINED_OVERRIDES, "motor_gain_error_std": 0.10}, COMBINED_PARAMS),
}
# name: (shape deg, (V, phi, omega), seconds, shape set on the move after half of it or None)
MOVES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float], float,
                       tuple[float, float, float] | None]] = {
    "straight [80,22,64] V 0.05": ((80, 22, 64), (0.05, 0.0, 0.0), 12.0, None),
    "sideways [35,20,90] V 0.04": ((35, 20, 90), (0.04, math.pi / 2, 0.0), 12.0, None),
    "turn [45,45,180] w 0.154": ((45, 45, 180), (0.0, 0.0, 0.154), 12.0, None),
    "arc S": ((0, 90, 180), (0.03, math.pi / 4, 0.05), 12.0, None),
    "top speed Z V 0.2": ((90, 180, 90), (0.2, 0.5, 0.0), 8.0, None),
    "morph on the move [90,90,90]": ((0, 0, 0), (0.05, 0.0, 0.0), 12.0, (90, 90, 90)),
}
DISAGREES = [1 << (p.FaultBit.HINGE1_DISAGREES + j) for j in range(3)]


def _ratio(world: World) -> tuple[float, float]:
    """(the largest disagreement over its allowance, the largest disagreement in rad)."""
    _, d, allow = world.fut.hinge_check()
    return max(abs(d[j]) / allow[j] for j in range(3) if allow[j] > 0), max(abs(x) for x in d)


def _start(world: World, params: dict[str, float], shape: tuple[float, float, float]) -> SimHost:
    """Connect, set the plant's firmware parameters, reach ``shape`` and report it settled."""
    host = SimHost(world)
    host.connect(telemetry_every_cycles=15)
    for k, val in params.items():
        host.set_param(k, val)
    host.run(2.0)
    if host.last_state == p.RobotState.FAULT:  # new encoder settings read as a jump: cleared once
        host.request(p.ClearFault())
        host.run(2.0)
    settled0 = host.settled_count
    host.request(p.SetShape(theta_rad=tuple(math.radians(x) for x in shape)))
    host.run(60.0, until=lambda: host.settled_count > settled0)
    return host


def healthy(plant: str, move: str, seed: int, scale: float = 1.0) -> dict[str, Any]:
    overrides, params = PLANTS[plant]
    shape, (v, phi, w), seconds, morph = MOVES[move]
    seconds *= scale
    world = World(load_plant_config(seed=seed, start_theta_deg=shape, **overrides))
    try:
        host = _start(world, params, shape)
        host.request(p.SetMotion(v_m_s=v, phi_rad=phi, omega_rad_s=w))
        worst, worst_rad, t, locomoting = 0.0, 0.0, 0.0, 0.0
        while t < seconds and host.last_state != p.RobotState.FAULT:
            if morph is not None and t >= seconds / 2:
                host.request(p.SetShape(theta_rad=tuple(math.radians(x) for x in morph)))
                morph = None
            host.run(0.2)
            t += 0.2
            if host.last_state == p.RobotState.LOCOMOTING:
                locomoting += 0.2
                ratio, rad = _ratio(world)
                worst, worst_rad = max(worst, ratio), max(worst_rad, rad)
        return {"ratio": worst, "rad": worst_rad, "alarm": any(host.last_faults & b for b in DISAGREES),
                "fault": host.last_state == p.RobotState.FAULT, "locomoting_s": round(locomoting, 1)}
    finally:
        world.close()


def stuck(hinge: int, offset_deg: float, seed: int, plant: str = "default") -> dict[str, Any]:
    overrides, params = PLANTS[plant]
    target = (80.0, 22.0, 64.0)
    world = World(load_plant_config(seed=seed, start_theta_deg=target, **overrides), emulators="python")
    try:
        host = _start(world, params, target)
        host.request(p.SetMotion(v_m_s=0.05, phi_rad=0.0, omega_rad_s=0.0))
        host.run(3.0)
        reading = math.degrees(float(world.plant.theta[hinge]))
        world.encoders.stuck = {hinge: reading + offset_deg}
        t0 = world.now_s()
        worst = 0.0

        def named() -> bool:
            nonlocal worst
            worst = max(worst, abs(math.degrees(float(world.plant.theta[hinge])) - target[hinge]))
            return bool(host.last_faults & DISAGREES[hinge])

        host.run(20.0, until=named)
        hit = bool(host.last_faults & DISAGREES[hinge])
        return {"named": hit, "after_s": round(world.now_s() - t0, 2) if hit else None,
                "hinge_off_target_deg": round(worst, 2), "state": int(host.last_state or 0)}
    finally:
        world.close()


def false_alarms(plant: str, controller: str, changes: int, draw: int) -> dict[str, Any]:
    """Random changes on ``plant``: how many end with a HINGEn_DISAGREES (none of them is a fault)."""
    runs = build_runs([plant], random_changes(changes, draw), [1], (controller,))
    alarms, unsettled = 0, 0
    disagree_mask = sum(DISAGREES)
    for _, outcome in execute(runs, jobs=1):
        row = outcome.row
        found = re.search(r"faults 0x([0-9a-f]+)", row["error"] or "")
        faults = int(found[1], 16) if found else 0
        alarms += bool(faults & disagree_mask)
        unsettled += not row["settled"]
    return {"changes": len(runs), "false_alarms": alarms, "not_settled": unsettled}


def reshape_frozen(hinge: int, target: tuple[float, float, float], after_s: float, plant: str = "default",
                   seed: int = 1) -> dict[str, Any]:
    """Hinge ``hinge``'s encoder frozen ``after_s`` into a reshape from I: seconds until named."""
    overrides, params = PLANTS[plant]
    world = World(load_plant_config(seed=seed, **overrides), emulators="python")
    try:
        host = SimHost(world)
        host.connect(telemetry_every_cycles=1)
        for k, val in params.items():
            host.set_param(k, val)
        host.run(1.5)
        host.request(p.SetShape(theta_rad=tuple(math.radians(x) for x in target)))
        host.run(after_s - 0.066)
        before = float(world.plant.theta[hinge])
        host.run(0.066)
        frozen_at = float(world.plant.theta[hinge])
        rate = math.degrees(frozen_at - before) / 0.066
        world.encoders.stuck = {hinge: math.degrees(frozen_at)}
        t0 = world.now_s()
        host.run(10.0, until=lambda: bool(host.last_faults & DISAGREES[hinge]))
        hit = bool(host.last_faults & DISAGREES[hinge])
        return {"named": hit, "after_s": round(world.now_s() - t0, 3) if hit else None,
                "rate_deg_s": round(rate, 1),
                "went_on_deg": round(abs(math.degrees(float(world.plant.theta[hinge]) - frozen_at)), 1)}
    finally:
        world.close()


def trust(plants: list[str], changes: int) -> dict[str, Any]:
    out: dict[str, Any] = {"false_alarms": {}, "frozen_in_a_reshape": {}}
    for plant in plants:
        for controller in ("fast", "paper"):
            n = changes if controller == "fast" else max(changes // 2, 1)
            runs = [false_alarms(plant, controller, n, draw) for draw in (1, 2)]
            out["false_alarms"][f"{plant}, {controller}"] = {
                k: sum(r[k] for r in runs) for k in ("changes", "false_alarms", "not_settled")}
            print(plant, controller, out["false_alarms"][f"{plant}, {controller}"], file=sys.stderr,
                  flush=True)
    times = []
    for target in ((35.0, 20.0, 90.0), (90.0, 90.0, 90.0)):
        for hinge in range(3):
            for after in (0.5, 1.5):
                r = reshape_frozen(hinge, target, after)
                out["frozen_in_a_reshape"][f"I->{list(target)} hinge {hinge + 1} at {after:g} s"] = r
                if r["named"]:
                    times.append(r["after_s"])
    out["frozen_named_s"] = {"max": max(times, default=None), "median": sorted(times)[len(times) // 2]
                             if times else None, "named": len(times),
                             "runs": len(out["frozen_in_a_reshape"])}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="default and combined plants only, no stuck runs")
    ap.add_argument("--duration-scale", type=float, default=1.0, help="longer moves (the morph at half)")
    ap.add_argument("--plants", nargs="*", choices=list(PLANTS), help="these plants only")
    ap.add_argument("--trust", action="store_true", help="the trust runs only (false alarms, frozen times)")
    ap.add_argument("--changes", type=int, default=16, help="random changes per draw (two draws), trust runs")
    ns = ap.parse_args()
    t0 = time.monotonic()
    if ns.trust:
        result = trust([n for n in (ns.plants or list(MATRIX)) if n in MATRIX], ns.changes)
        result["wall_s"] = round(time.monotonic() - t0, 1)
        print(json.dumps(result, indent=1))
        return 0
    plants = ns.plants or (["default", "combined"] if ns.quick else list(PLANTS))
    out: dict[str, Any] = {"healthy": {}, "stuck": {}}
    for plant in plants:
        runs = [healthy(plant, m, s, ns.duration_scale) for m in MOVES for s in range(1, ns.seeds + 1)]
        out["healthy"][plant] = {"worst_ratio": round(max(r["ratio"] for r in runs), 3),
                                 "alarms": sum(r["alarm"] for r in runs), "runs": len(runs),
                                 "worst_disagreement_rad": round(max(r["rad"] for r in runs), 3),
                                 "ended_in_fault": sum(r["fault"] for r in runs),
                                 "locomoting_s": min(r["locomoting_s"] for r in runs),
                                 "per_move": {m: round(max(r["ratio"] for r, mm in
                                                           zip(runs, [x for x in MOVES for _ in
                                                                      range(ns.seeds)], strict=True)
                                                           if mm == m), 3) for m in MOVES}}
        print(plant, out["healthy"][plant], file=sys.stderr, flush=True)
    if not ns.quick:
        for hinge in range(3):
            for off in (0.0, 2.0, 5.0):
                out["stuck"][f"hinge {hinge + 1} +{off:g} deg"] = stuck(hinge, off, 1)
                print(hinge, off, out["stuck"][f"hinge {hinge + 1} +{off:g} deg"], file=sys.stderr,
                      flush=True)
    out["wall_s"] = round(time.monotonic() - t0, 1)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
