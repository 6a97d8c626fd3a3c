#!/usr/bin/env python3
"""Generate tests/vectors/controller_fast.json from the Python reference (htetro.reference).

The native controller tests (tests/native/test_fast_controller.cpp) check the fast controller against
this file rather than against the C++ kinematics it calls itself, and a pytest regenerates it in memory
and fails when it drifts from the committed copy. Two kinds of case, one per line:

- ``wheel_limit``: the controller at rest at ``start_deg`` is sent to ``target_deg`` with feedback off
  and an acceleration too high to bind; its first cycle must command ``wheels_rad_s``: the 16 wheel
  speeds of the unit hinge direction (RKM then BKM of the reference) scaled so the largest is exactly
  ``limit_rad_s`` = motor_max_rad_s * (1 - wheel_margin), block 1 still.
- ``plan``: the path the fast controller must take from ``start_deg`` to ``target_deg``: the corners
  (path.h: bit h set = hinge h at the target) its legs end at, the first clear candidate in the
  controller's order (the direct line, two legs through one corner, hinge by hinge), or ``null`` when
  every candidate is refused (overlap, or a pair closer than ``path_margin_m`` that does not touch where
  the leg starts or ends: docs/state_machine.md). Only cases whose every decision is at least 0.5 mm from
  its threshold are kept, so float32 and float64 cannot decide a sample differently.

Usage: python3 tools/gen_controller_vectors.py [--check]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import random
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "host"))

from htetro import reference as ref  # noqa: E402

OUT_PATH = ROOT / "tests" / "vectors" / "controller_fast.json"
FORMAT = "htetro-controller-fast/1"
SEED = 20261215
MOTOR_MAX_RAD_S = 5.86      # the parameter defaults the native test runs with
WHEEL_MARGIN = 0.08
PATH_STEP_RAD = 0.035
PATH_CLEARANCE_M = ref.PATH_CLEARANCE_M  # path_margin_m's default
ROBUST_M = 0.0005
ORDERS = list(itertools.permutations(range(3)))
# Straight lines that collide (a detour is needed) and ones that do not, found on a 15 deg grid. No pair
# with every candidate colliding turned up in thousands of random grid pairs: refusal is left to the
# native tests' own constructed case.
PLAN_PAIRS_DEG = [
    ((0, 0, 0), (35, 20, 90)), ((0, 0, 0), (90, 90, 90)), ((35, 20, 90), (80, 22, 64)),
    ((60, 165, 75), (15, 165, 0)), ((90, 165, 60), (60, 90, 165)), ((90, 135, 105), (15, 105, 150)),
    ((30, 45, 180), (90, 180, 75)), ((135, 90, 150), (120, 150, 105)), ((45, 75, 180), (135, 150, 90)),
    ((45, 90, 165), (90, 180, 60)), ((45, 45, 180), (90, 180, 90)),
]


def f32(x: float) -> float:
    return float(np.float32(x))


def unit_wheels(theta: np.ndarray, direction: np.ndarray) -> np.ndarray:
    twists = ref.reconfiguration_twists(theta, direction)
    return np.concatenate([ref.wheel_speeds(t) for t in twists])


def wheel_case(rng: random.Random) -> dict[str, Any] | None:
    start = np.array([f32(math.radians(rng.uniform(5, 175))) for _ in range(3)])
    target = np.array([f32(math.radians(rng.uniform(5, 175))) for _ in range(3)])
    length = float(np.abs(target - start).max())
    if length < math.radians(20) or ref.collides(start) or ref.collides(target):
        return None
    clear, closest = plan_clear(start, target, [7])
    if not clear or closest < ROBUST_M:
        return None  # the controller would take a detour (or decide a sample the other way)
    u = unit_wheels(start, (target - start) / length)
    limit = MOTOR_MAX_RAD_S * (1 - WHEEL_MARGIN)
    wheels = u * limit / float(np.abs(u).max())
    return {"kind": "wheel_limit", "start_deg": [round(math.degrees(v), 9) for v in start],
            "target_deg": [round(math.degrees(v), 9) for v in target], "limit_rad_s": round(limit, 9),
            "wheels_rad_s": [round(float(w), 9) for w in wheels]}


def corner(a: np.ndarray, b: np.ndarray, m: int) -> np.ndarray:
    return np.where([(m >> h) & 1 for h in range(3)], b, a)


def candidates() -> list[list[int]]:
    out = [[7]] + [[m, 7] for m in range(1, 7)]
    out += [[1 << o[0], (1 << o[0]) | (1 << o[1]), 7] for o in ORDERS]
    return out


def plan_length(a: np.ndarray, b: np.ndarray, plan: list[int]) -> tuple[float, bool]:
    pts = [a] + [corner(a, b, m) for m in plan]
    legs = [float(np.abs(q - p).max()) for p, q in itertools.pairwise(pts)]
    return sum(legs), any(leg <= 0 for leg in legs)


def plan_clear(a: np.ndarray, b: np.ndarray, plan: list[int]) -> tuple[bool, float]:
    """(every sample clear by the firmware's rule: no overlap, the clearance kept by every pair not touching
    where the leg starts or ends; the smallest distance of any sample's decision from its threshold)."""
    tol = ref.COLLISION_TOLERANCE_M
    closest = math.inf
    for p, q, samples in ref.path_legs(a, b, plan, PATH_STEP_RAD):
        exempt = ref.path_exempt_pairs(p, q, PATH_CLEARANCE_M)
        need = np.where(exempt, -tol, PATH_CLEARANCE_M - tol)
        if samples:
            stops = np.concatenate([ref.pair_gaps(p), ref.pair_gaps(q)])
            closest = min(closest, float(np.min(np.abs(stops - (PATH_CLEARANCE_M - tol)))))
        for x in samples:
            margin = ref.pair_gaps(x) - need
            closest = min(closest, float(np.min(np.abs(margin))))
            if float(np.min(margin)) < 0:
                return False, closest
    return True, closest


def plan_case(a: np.ndarray, b: np.ndarray) -> dict[str, Any] | None:
    order = []
    for k, plan in enumerate(candidates()):
        length, degenerate = plan_length(a, b, plan)
        if degenerate and k != 0:
            continue
        order.append((length, k, plan))
    order.sort(key=lambda t: (t[0], t[1]))
    chosen = None
    for _, _, plan in order:
        ok, closest = plan_clear(a, b, plan)
        if closest < ROBUST_M:
            return None
        if ok:
            chosen = plan
            break
    return {"kind": "plan", "start_deg": [round(math.degrees(v), 9) for v in a],
            "target_deg": [round(math.degrees(v), 9) for v in b], "corners": chosen}


def build() -> list[dict[str, Any]]:
    rng = random.Random(SEED)
    cases: list[dict[str, Any]] = []
    while len(cases) < 12:
        c = wheel_case(rng)
        if c is not None:
            cases.append(c)
    for start, target in PLAN_PAIRS_DEG:
        c = plan_case(np.array([f32(math.radians(v)) for v in start]),
                      np.array([f32(math.radians(v)) for v in target]))
        if c is not None:  # kept only when every sample's decision is robust
            cases.append(c)
    return cases


def render(cases: list[dict[str, Any]]) -> str:
    head = {"format": FORMAT, "generator": "tools/gen_controller_vectors.py",
            "motor_max_rad_s": MOTOR_MAX_RAD_S, "wheel_margin": WHEEL_MARGIN, "path_step_rad": PATH_STEP_RAD,
            "path_margin_m": PATH_CLEARANCE_M}
    return "\n".join([json.dumps(head)] + [json.dumps(c) for c in cases]) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail if the committed file differs")
    ns = ap.parse_args()
    text = render(build())
    if ns.check:
        if OUT_PATH.read_text() != text:
            print(f"{OUT_PATH} is stale: run tools/gen_controller_vectors.py", file=sys.stderr)
            return 1
        return 0
    OUT_PATH.write_text(text)
    print(f"wrote {OUT_PATH}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
