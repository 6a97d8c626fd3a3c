#!/usr/bin/env python3
"""Generate tests/vectors/path_clearance.json from the Python reference (htetro.reference).

The firmware's path check (firmware/core/path.{h,cpp}, collision.cpp) and the host's (htetro.native,
which the coverage planner asks) must keep the same rule: every sample clear of overlap, and every pair of
blocks at least ``path_margin_m`` apart unless that pair is closer than that where the leg starts or ends.
The native test (tests/native/test_path_clearance.cpp) and the pytest (tests/python/test_path_clearance.py)
both read this file; the pytest also regenerates it in memory and fails when it drifts. Cases, one a line:

- ``gaps``: ``theta_deg`` -> ``gaps_m``, the pairs' (1,3), (1,4), (2,4) gaps (reference.pair_gaps);
- ``plan``: from ``start_deg`` to ``target_deg`` with ``clearance_m`` and ``mode`` (``planned``: the
  fast controller's thirteen candidates; ``straight``: the direct line only; ``hinge_by_hinge``: the
  paper's path in ``order``), the ``corners`` the chosen path's legs end at, or ``null`` when refused.

Sets: every ordered pair of the seven tetrominoes and the demo's shape changes, each in the three modes
at the default clearance; shape changes where the clearance changes the outcome (found by a random search
of the reference, listed below), at 0 and at the default. A case is kept only when every decision the
check takes on the way (each sample checked, each stop's exemption) is at least ``ROBUST_M`` from its
threshold, so float32 and float64 cannot decide differently.

Usage: python3 tools/gen_path_vectors.py [--check]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "host"))

from htetro import reference as ref  # noqa: E402
from htetro.sim.scenarios import PAPER_SET  # noqa: E402

OUT_PATH = ROOT / "tests" / "vectors" / "path_clearance.json"
FORMAT = "htetro-path-clearance/1"
PATH_STEP_RAD = 0.035
PAPER_ORDER = (0, 1, 2)
ROBUST_M = 5e-5
# Shape changes (deg) whose outcome the 1 cm clearance changes: the straight line passes within 1 cm of a
# contact that neither end has, so the fast controller takes a detour and the straight-only modes refuse.
MARGIN_PAIRS_DEG = [
    ((60, 165, 75), (120, 90, 150)), ((76.0, 99.7, 148.8), (52.7, 149.0, 72.7)),
    ((123.2, 164.5, 62.4), (15.3, 99.7, 143.5)), ((85.2, 160.3, 79.2), (88.4, 92.1, 148.4)),
    ((111.0, 140.4, 102.9), (40.0, 79.7, 149.4)),
]
GAP_SHAPES_DEG = [(30, 60, 90), (120, 150, 100), (170, 10, 170), (90, 90, 90), (45, 135, 45)]


def f32(x: float) -> float:
    return float(np.float32(x))


def rad(deg: Sequence[float]) -> np.ndarray:
    return np.array([f32(math.radians(v)) for v in deg])


def mode_kwargs(mode: str) -> dict[str, Any]:
    if mode == "straight":
        return {"straight_only": True}
    if mode == "hinge_by_hinge":
        return {"hinge_order": PAPER_ORDER}
    return {}


def robust(a: np.ndarray, b: np.ndarray, clearance_m: float, mode: str,
           chosen: tuple[int, ...] | None) -> bool:
    """Every decision the check takes before it settles on ``chosen`` is far from its threshold."""
    tol = ref.COLLISION_TOLERANCE_M
    kw = mode_kwargs(mode)
    if "hinge_order" in kw:
        o = PAPER_ORDER
        candidates: list[tuple[int, ...]] = [(1 << o[0], (1 << o[0]) | (1 << o[1]), 7)]
    elif kw:
        candidates = [(7,)]
    else:
        order = []
        for k, corners in enumerate(ref.PATH_CANDIDATES):
            length, degenerate = ref.path_length(a, b, corners)
            if not (degenerate and corners != (7,)):
                order.append((length, k, corners))
        candidates = [c for _, _, c in sorted(order)]
    for corners in candidates:
        clear = True
        for p, q, samples in ref.path_legs(a, b, corners, PATH_STEP_RAD):
            if clearance_m > 0 and samples:
                stop_gaps = np.concatenate([ref.pair_gaps(p), ref.pair_gaps(q)])
                if np.min(np.abs(stop_gaps - (clearance_m - tol))) < ROBUST_M:
                    return False
            exempt = ref.path_exempt_pairs(p, q, clearance_m)
            need = np.where(exempt, -tol, clearance_m - tol)
            for x in samples:
                margin = ref.pair_gaps(x) - need
                if np.min(np.abs(margin)) < ROBUST_M:
                    return False
                if np.min(margin) < 0:
                    clear = False  # this candidate ends here
                    break
            if not clear:
                break
        if clear:
            return corners == chosen
    return chosen is None


def plan_case(start_deg: Sequence[float], target_deg: Sequence[float], clearance_m: float,
              mode: str) -> dict[str, Any] | None:
    a, b = rad(start_deg), rad(target_deg)
    if ref.collides(b):
        corners = None
    else:
        corners = ref.plan_path(a, b, step_rad=PATH_STEP_RAD, clearance_m=clearance_m, **mode_kwargs(mode))
        if not robust(a, b, clearance_m, mode, corners):
            return None
    case: dict[str, Any] = {"kind": "plan", "start_deg": list(start_deg), "target_deg": list(target_deg),
                            "clearance_m": clearance_m, "mode": mode}
    if mode == "hinge_by_hinge":
        case["order"] = list(PAPER_ORDER)
    case["corners"] = None if corners is None else list(corners)
    return case


def build() -> tuple[list[dict[str, Any]], int]:
    cases: list[dict[str, Any]] = []
    dropped = 0
    shapes = list(ref.TETROMINOES_DEG.values()) + GAP_SHAPES_DEG
    for theta in shapes:
        gaps = ref.pair_gaps(rad(theta))
        cases.append({"kind": "gaps", "theta_deg": list(theta), "gaps_m": [round(float(g), 9) for g in gaps]})
    tet = list(ref.TETROMINOES_DEG.values())
    changes = [(a, b) for a in tet for b in tet if a != b]
    changes += [(s.start_deg, s.shape_deg) for s in PAPER_SET if s.start_deg != s.shape_deg]
    for a, b in changes:
        for mode in ("planned", "straight", "hinge_by_hinge"):
            c = plan_case(a, b, ref.PATH_CLEARANCE_M, mode)
            if c is None:
                dropped += 1
            else:
                cases.append(c)
    for a, b in MARGIN_PAIRS_DEG:
        for clearance in (0.0, ref.PATH_CLEARANCE_M):
            for mode in ("planned", "straight"):
                c = plan_case(a, b, clearance, mode)
                if c is None:
                    dropped += 1
                else:
                    cases.append(c)
    return cases, dropped


def render(cases: list[dict[str, Any]]) -> str:
    head = {"format": FORMAT, "generator": "tools/gen_path_vectors.py", "path_step_rad": PATH_STEP_RAD,
            "default_clearance_m": ref.PATH_CLEARANCE_M, "tolerance_m": ref.COLLISION_TOLERANCE_M}
    return "\n".join([json.dumps(head)] + [json.dumps(c) for c in cases]) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail if the committed file differs")
    ns = ap.parse_args()
    cases, dropped = build()
    text = render(cases)
    if ns.check:
        if OUT_PATH.read_text() != text:
            print(f"{OUT_PATH} is stale: run tools/gen_path_vectors.py", file=sys.stderr)
            return 1
        return 0
    OUT_PATH.write_text(text)
    print(f"wrote {OUT_PATH}: {len(cases)} cases ({dropped} left out as not robust in float32)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
