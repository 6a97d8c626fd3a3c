"""The committed golden vectors are exactly what the reference produces today, and the compiled core (through
htetro.native) agrees with them. The native C++ tests read the same file."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from _support import kinematics_generator
from htetro import native

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "vectors" / "kinematics_golden.json"
# Outputs are stored with 12 significant digits; a libm that differs in the last bit of a double must not
# count as drift, a change of the model (errors of 1e-6 and up) must.
DRIFT_TOL = 1e-9
# float32 core against the double reference, norm-wise per case (see tests/native/test_kinematics.cpp).
F32_REL_TOL = 2e-5


@pytest.fixture(scope="module")
def committed() -> dict[str, Any]:
    return json.loads(GOLDEN.read_text())


def _same_inputs(a: list[float], b: list[float]) -> bool:
    return len(a) == len(b) and all(
        x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b, strict=True)
    )


def test_regenerated_vectors_match_the_committed_file(committed: dict[str, Any]) -> None:
    fresh = kinematics_generator().build()
    assert {k: v for k, v in fresh.items() if k != "cases"} == {
        k: v for k, v in committed.items() if k != "cases"
    }
    assert len(fresh["cases"]) == len(committed["cases"]), "case count drifted: rerun the generator"
    for n, (new, old) in enumerate(zip(fresh["cases"], committed["cases"], strict=True)):
        where = f"case {n} ({old['kind']})"
        assert new["kind"] == old["kind"] and new["status"] == old["status"], where
        assert _same_inputs(new["geom"], old["geom"]) and _same_inputs(new["in"], old["in"]), where
        assert len(new["out"]) == len(old["out"]), where
        np.testing.assert_allclose(new["out"], old["out"], rtol=DRIFT_TOL, atol=DRIFT_TOL, err_msg=where)


def test_vectors_cover_the_edge_cases(committed: dict[str, Any]) -> None:
    cases = committed["cases"]
    lkm = [c for c in cases if c["kind"] == "lkm" and c["status"] == 0]
    omegas = [c["in"][5] for c in lkm]
    assert any(w == 0.0 for w in omegas) and any(w < 0 for w in omegas)
    assert any(0 < abs(w) < 1e-5 for w in omegas), "omega near zero"
    thetas = [t for c in cases if c["kind"] == "poses" for t in c["in"]]
    assert 0.0 in thetas and float(np.float32(math.pi)) in thetas
    hits = [c["out"][0] for c in cases if c["kind"] == "collide" and c["status"] == 0]
    assert 0.0 in hits and 1.0 in hits
    assert sum(c["status"] != 0 for c in cases) >= 10
    assert len(cases) >= 300


def _geom_kwargs(geom: list[float]) -> dict[str, Any]:
    return {
        "block_size_m": geom[0],
        "hinge_sides": tuple(geom[1:4]),
        "wheel_radius_m": geom[4],
        "wheel_distance_m": geom[5],
    }


def _run_native(kind: str, geom: list[float], x: list[float]) -> Any:
    kw = _geom_kwargs(geom)
    if kind == "poses":
        return native.block_poses(x[:3], **kw)
    if kind == "hinges":
        return native.hinge_points(x[:3], **kw)
    if kind == "lkm":
        return native.locomotion_twists(x[:3], x[3], x[4], x[5], **kw)
    if kind == "rkm":
        return native.reconfiguration_twists(x[:3], x[3:6], **kw)
    if kind == "bkm":
        return native.wheel_speeds(x[:3], **kw)
    if kind == "collide":
        return [float(native.collides(x[:3], **kw))]
    if kind == "qpps":
        return [float(native.wheel_rad_s_to_qpps(x[0], x[1], int(x[2])))]
    wheels, factor = native.scale_to_limit(x[:16], x[16])
    return [*wheels, factor]


def test_native_core_agrees_with_every_vector(committed: dict[str, Any]) -> None:
    for n, c in enumerate(committed["cases"]):
        where = f"case {n} ({c['kind']}, in={c['in']})"
        if c["kind"] == "qpps" and int(c["in"][2]) not in (-1, 1):
            # The Python wrapper refuses a bad sign itself; the core's answer (0) is checked in C++.
            assert c["out"] == [0.0], where
            with pytest.raises(ValueError):
                native.wheel_rad_s_to_qpps(c["in"][0], c["in"][1], int(c["in"][2]))
            continue
        if c["status"] != 0:
            with pytest.raises(native.KinematicsError) as err:
                _run_native(c["kind"], c["geom"], c["in"])
            assert err.value.status == c["status"], where
            continue
        got = np.asarray(_run_native(c["kind"], c["geom"], c["in"]), dtype=np.float64).reshape(-1)
        want = np.asarray(c["out"], dtype=np.float64)
        exact = c["kind"] in ("qpps", "collide")
        tol = 0.0 if exact else F32_REL_TOL * (1 + float(np.max(np.abs(want))))
        assert np.max(np.abs(got - want)) <= tol, where
