#!/usr/bin/env python3
"""Generate tests/vectors/kinematics_golden.json from the Python reference (htetro.reference).

The native C++ tests (tests/native/test_kinematics.cpp) check the firmware core against this file, and a
pytest regenerates it in memory and fails when it drifts from the committed copy.

Every input is rounded to float32 before the reference sees it, so both sides compute from identical
numbers. The file is JSON with one case per line (the C++ test reads it line by line):
``{"kind": ..., "geom": [a, s1, s2, s3, r, L], "in": [...], "status": code, "out": [...]}``.
Non-finite inputs are written as NaN / Infinity (accepted by Python's json and by strtod).

Usage: python3 tools/gen_kinematics_vectors.py [--check]
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "host"))

from htetro import reference as ref  # noqa: E402

OUT_PATH = ROOT / "tests" / "vectors" / "kinematics_golden.json"
FORMAT = "htetro-kinematics-golden/1"
SEED = 20210930
STATUS_OK, STATUS_NOT_FINITE, STATUS_OUT_OF_RANGE = 0, 1, 2
DIGITS = 12  # significant digits kept for outputs: far beyond float32, stable across libm versions

Case = dict[str, Any]

GEOMETRIES = [
    ref.RefGeometry(),
    ref.RefGeometry(hinge_sides=(1, 1, 1)),
    ref.RefGeometry(block_size_m=0.2, hinge_sides=(1, -1, -1), wheel_radius_m=0.03, wheel_distance_m=0.08),
]

TETROMINOES_DEG = ref.TETROMINOES_DEG
PAPER_SHAPES_DEG = [(35, 20, 90), (45, 45, 180), (80, 22, 64)]


def f32(x: float) -> float:
    return float(np.float32(x))


def f32s(values: Sequence[float]) -> list[float]:
    return [f32(v) for v in values]


def geom_list(g: ref.RefGeometry) -> list[float]:
    return f32s([g.block_size_m, *g.hinge_sides, g.wheel_radius_m, g.wheel_distance_m])


def geom_of(values: Sequence[float]) -> ref.RefGeometry:
    sides = tuple(int(s) if float(s).is_integer() else 0 for s in values[1:4])
    return ref.RefGeometry(values[0], sides, values[4], values[5])  # type: ignore[arg-type]


def rounded(values: Any) -> list[float]:
    return [float(f"{float(v):.{DIGITS}g}") for v in np.asarray(values, dtype=np.float64).reshape(-1)]


def evaluate(kind: str, geom: list[float], inputs: list[float]) -> tuple[int, list[float]]:
    """Run the reference for one case; errors become the core's status codes."""
    g = geom_of(geom)
    fns: dict[str, Callable[[], Any]] = {
        "poses": lambda: ref.block_poses(inputs[:3], g),
        "hinges": lambda: ref.hinge_points(inputs[:3], g),
        "lkm": lambda: ref.locomotion_twists(inputs[:3], inputs[3], inputs[4], inputs[5], g),
        "rkm": lambda: ref.reconfiguration_twists(inputs[:3], inputs[3:6], g),
        "bkm": lambda: ref.wheel_speeds(inputs[:3], g),
        "collide": lambda: [1.0 if ref.collides(inputs[:3], g) else 0.0],
        "qpps": lambda: [float(ref.wheel_rad_s_to_qpps(inputs[0], inputs[1], int(inputs[2])))],
        "scale": lambda: _scale(inputs),
    }
    try:
        return STATUS_OK, rounded(fns[kind]())
    except ref.InputNotFiniteError:
        return STATUS_NOT_FINITE, []
    except ref.InputOutOfRangeError:
        return STATUS_OUT_OF_RANGE, []


def _scale(inputs: list[float]) -> list[float]:
    wheels, factor = ref.scale_to_limit(inputs[:16], inputs[16])
    return [*wheels, factor]


def case(kind: str, geom: list[float], inputs: Sequence[float]) -> Case:
    ins = f32s(inputs)
    status, out = evaluate(kind, geom, ins)
    return {"kind": kind, "geom": geom, "in": ins, "status": status, "out": out}


def _random_theta(rng: random.Random) -> list[float]:
    # A quarter of the angles sit exactly on a range end, where the shapes of the paper live.
    return [
        rng.choice([0.0, math.pi]) if rng.random() < 0.25 else rng.uniform(0.0, math.pi) for _ in range(3)
    ]


def _omega(rng: random.Random) -> float:
    magnitude = rng.choice([0.0, 1e-9, 1e-6, 1e-4, rng.uniform(1e-3, 1.5)])
    return magnitude * rng.choice([-1.0, 1.0])


def shape_cases(rng: random.Random) -> list[Case]:
    cases: list[Case] = []
    named = [*TETROMINOES_DEG.values(), *PAPER_SHAPES_DEG, (180, 180, 180), (0, 180, 180)]
    for g in GEOMETRIES:
        gl = geom_list(g)
        shapes = [[math.radians(d) for d in deg] for deg in named] + [_random_theta(rng) for _ in range(15)]
        for theta in shapes:
            cases.append(case("poses", gl, theta))
            cases.append(case("hinges", gl, theta))
    return cases


def motion_cases(rng: random.Random) -> list[Case]:
    cases: list[Case] = []
    for g in GEOMETRIES:
        gl = geom_list(g)
        for _ in range(30):
            motion = [rng.uniform(-0.3, 0.3), rng.uniform(-math.pi, math.pi), _omega(rng)]
            cases.append(case("lkm", gl, _random_theta(rng) + motion))
        for _ in range(25):
            rates = [rng.uniform(-0.1, 0.1) for _ in range(3)]
            if rng.random() < 0.5:  # the paper's mode: one hinge at a time
                keep = rng.randrange(3)
                rates = [r if j == keep else 0.0 for j, r in enumerate(rates)]
            cases.append(case("rkm", gl, _random_theta(rng) + rates))
        for _ in range(10):
            twist = [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-1.5, 1.5)]
            cases.append(case("bkm", gl, twist))
    # The paper's locomotion tests.
    cases.append(
        case("lkm", geom_list(GEOMETRIES[0]), [math.radians(d) for d in (45, 45, 180)] + [0, 0, 0.154])
    )
    cases.append(
        case("lkm", geom_list(GEOMETRIES[0]), [math.radians(d) for d in (80, 22, 64)] + [0.045, -0.785, 0])
    )
    return cases


def collision_cases(rng: random.Random) -> list[Case]:
    cases: list[Case] = []
    folded = [(0, 180, 180), (180, 0, 180), (180, 180, 180), (90, 90, 90), (150, 150, 0), (0, 150, 150)]
    for g in GEOMETRIES:
        gl = geom_list(g)
        named = [*TETROMINOES_DEG.values(), *PAPER_SHAPES_DEG, *folded]
        for deg in named:
            cases.append(case("collide", gl, [math.radians(d) for d in deg]))
        added = 0
        while added < 20:
            theta = f32s(_random_theta(rng))
            depth = float(np.max(ref.pair_penetrations(theta, g)))
            # Shapes within 1 mm of the touching threshold are left to the dedicated touch cases: there,
            # float32 rounding of the poses may legitimately decide either way.
            if abs(depth - ref.COLLISION_TOLERANCE_M) > 1e-3:
                cases.append(case("collide", gl, theta))
                added += 1
    return cases


def wheel_cases(rng: random.Random) -> list[Case]:
    cases: list[Case] = []
    gl = geom_list(GEOMETRIES[0])
    added = 0
    while added < 30:
        rate, sign = f32(rng.uniform(-12.0, 12.0)), rng.choice([-1, 1])
        exact = sign * rate * 8256.0 / (2 * math.pi)
        if abs(abs(exact - math.trunc(exact)) - 0.5) > 0.01:  # no ties that float32 may round either way
            cases.append(case("qpps", gl, [rate, 8256.0, sign]))
            added += 1
    for extra in ([0.0, 8256.0, 1], [5.86, 8256.0, 0], [1e9, 8256.0, 1], [-1e9, 8256.0, 1], [1.0, 0.0, 1]):
        cases.append(case("qpps", gl, extra))
    for limit in (5.86, 20.0, 0.5):
        cases.append(case("scale", gl, [rng.uniform(-9.0, 9.0) for _ in range(16)] + [limit]))
    cases.append(case("scale", gl, [1.0] * 16 + [-1.0]))
    return cases


def error_cases() -> list[Case]:
    nan, inf = float("nan"), float("inf")
    g = geom_list(GEOMETRIES[0])
    half = [0.5, 0.5, 0.5]
    bad_geoms = [
        [0.25, 0.0, 1.0, 1.0, 0.028, 0.095],
        [0.0, -1.0, 1.0, 1.0, 0.028, 0.095],
        [0.25, -1.0, 1.0, 1.0, inf, 0.095],
        [0.25, -1.0, 1.0, 1.0, 0.028, -0.095],
    ]
    cases = [
        case("poses", g, [0.5, nan, 0.5]),
        case("poses", g, [-0.01, 0.5, 0.5]),
        case("poses", g, [0.5, 0.5, math.pi + 0.01]),
        case("hinges", g, [inf, 0.5, 0.5]),
        case("lkm", g, [*half, nan, 0.0, 0.1]),
        case("lkm", g, [*half, 0.1, inf, 0.1]),
        case("lkm", g, [*half, 0.1, 0.0, -inf]),
        case("lkm", g, [0.5, 4.0, 0.5, 0.1, 0.0, 0.1]),
        case("rkm", g, [*half, 0.1, nan, 0.0]),
        case("rkm", g, [0.5, 0.5, -1.0, 0.1, 0.0, 0.0]),
        case("bkm", g, [0.1, inf, 0.0]),
        case("collide", g, [0.5, nan, 0.5]),
        case("collide", g, [0.5, 0.5, 3.3]),
    ]
    for bad in bad_geoms:
        cases.append(case("poses", f32s(bad), half))
        cases.append(case("bkm", f32s(bad), [0.1, 0.0, 0.0]))
    return cases


def build() -> dict[str, Any]:
    rng = random.Random(SEED)
    cases = shape_cases(rng) + motion_cases(rng) + collision_cases(rng) + wheel_cases(rng) + error_cases()
    return {
        "format": FORMAT,
        "generator": "tools/gen_kinematics_vectors.py",
        "collision_tolerance_m": ref.COLLISION_TOLERANCE_M,
        "cases": cases,
    }


def render(doc: dict[str, Any]) -> str:
    head = {k: v for k, v in doc.items() if k != "cases"}
    lines = [json.dumps(head)[:-1] + ', "cases": [']
    body = [json.dumps(c) for c in doc["cases"]]
    lines += [line + ("," if k + 1 < len(body) else "") for k, line in enumerate(body)]
    lines.append("]}")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if the committed file differs")
    args = parser.parse_args()
    text = render(build())
    if args.check:
        same = OUT_PATH.is_file() and OUT_PATH.read_text() == text
        print("up to date" if same else f"{OUT_PATH} is stale: run {Path(__file__).name}")
        return 0 if same else 1
    OUT_PATH.parent.mkdir(parents=True, exist_ok=True)
    OUT_PATH.write_text(text)
    print(f"wrote {len(build()['cases'])} cases to {OUT_PATH.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
