"""htetro.native (the firmware's float32 core) against the double-precision reference, and the physical
invariants the controller relies on, checked with finite differences of block_poses."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _support import kinematics_generator
from htetro import native
from htetro import reference as ref

PI32 = float(np.float32(math.pi))
# Norm-wise tolerance of the float32 core against the double reference (as the native golden test).
F32_REL_TOL = 2e-5
PROPERTY = settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
LIGHT = settings(max_examples=200, deadline=None)
INVARIANT = settings(max_examples=120, deadline=None)

SIDES = st.sampled_from([(-1, 1, 1), (1, 1, 1), (1, -1, -1), (-1, -1, 1)])
ANGLE = st.one_of(st.just(0.0), st.just(math.pi), st.just(PI32), st.floats(0.0, math.pi))
THETA = st.tuples(ANGLE, ANGLE, ANGLE)
OMEGA = st.one_of(
    st.just(0.0),
    st.floats(-1e-6, 1e-6),
    st.sampled_from([1e-9, -1e-9, 1e-30, -1e-30]),
    st.floats(-2.0, 2.0),
)
SPEED = st.floats(-0.5, 0.5)
PHI = st.floats(-math.pi, math.pi)
RATE = st.one_of(st.just(0.0), st.floats(-0.2, 0.2))


def f32(values: Any) -> Any:
    return np.asarray(values, dtype=np.float32).astype(np.float64)


def close(got: Any, want: Any) -> bool:
    got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
    return bool(np.max(np.abs(got - want)) <= F32_REL_TOL * (1 + np.max(np.abs(want))))


def geometry(sides: tuple[int, int, int]) -> tuple[dict[str, Any], ref.RefGeometry]:
    return {"hinge_sides": sides}, ref.RefGeometry(hinge_sides=sides)


# ---------------------------------------------------------------- native against the reference


@PROPERTY
@given(theta=THETA, sides=SIDES)
def test_poses_and_hinges_match_reference(theta: tuple[float, ...], sides: tuple[int, int, int]) -> None:
    kw, g = geometry(sides)
    th = f32(theta)
    assert close(native.block_poses(th, **kw), ref.block_poses(th, g))
    assert close(native.hinge_points(th, **kw), ref.hinge_points(th, g))


@PROPERTY
@given(theta=THETA, v=SPEED, phi=PHI, omega=OMEGA, sides=SIDES)
def test_locomotion_matches_reference(
    theta: tuple[float, ...], v: float, phi: float, omega: float, sides: tuple[int, int, int]
) -> None:
    kw, g = geometry(sides)
    th, (v32, phi32, w32) = f32(theta), f32([v, phi, omega])
    want = ref.locomotion_twists(th, v32, phi32, w32, g)  # ICC form, or eq. 8 when omega is exactly 0
    assert close(native.locomotion_twists(th, v32, phi32, w32, **kw), want)


@PROPERTY
@given(theta=THETA, rates=st.tuples(RATE, RATE, RATE), sides=SIDES)
def test_reconfiguration_matches_reference(
    theta: tuple[float, ...], rates: tuple[float, ...], sides: tuple[int, int, int]
) -> None:
    kw, g = geometry(sides)
    th, r = f32(theta), f32(rates)
    assert close(native.reconfiguration_twists(th, r, **kw), ref.reconfiguration_twists(th, r, g))


@LIGHT
@given(
    twist=st.tuples(SPEED, SPEED, st.floats(-2.0, 2.0)),
    radius=st.floats(0.01, 0.1),
    distance=st.floats(0.03, 0.2),
)
def test_wheel_speeds_match_reference(twist: tuple[float, ...], radius: float, distance: float) -> None:
    t, (r32, l32) = f32(twist), f32([radius, distance])
    g = ref.RefGeometry(wheel_radius_m=r32, wheel_distance_m=l32)
    assert close(native.wheel_speeds(t, wheel_radius_m=r32, wheel_distance_m=l32), ref.wheel_speeds(t, g))


@LIGHT
@given(
    wheels=st.lists(st.floats(-30.0, 30.0), min_size=16, max_size=16),
    limit=st.floats(0.1, 20.0),
)
def test_scale_to_limit_matches_reference_and_keeps_ratios(wheels: list[float], limit: float) -> None:
    w, lim = f32(wheels), float(f32(limit))
    scaled, factor = native.scale_to_limit(w, lim)
    want, want_factor = ref.scale_to_limit(w, lim)
    assert factor == pytest.approx(want_factor, rel=1e-6)
    assert close(scaled, want)
    assert np.all(np.abs(scaled) <= lim)
    if factor < 1:
        assert float(np.max(np.abs(scaled))) == pytest.approx(lim, rel=1e-6)


@LIGHT
@given(rate=st.floats(-15.0, 15.0), sign=st.sampled_from([-1, 1]))
def test_qpps_matches_reference(rate: float, sign: int) -> None:
    r = float(f32(rate))
    # float32 may round a value within a few 1e-3 counts of .5 the other way: one count either side.
    assert abs(native.wheel_rad_s_to_qpps(r, 8256.0, sign) - ref.wheel_rad_s_to_qpps(r, 8256.0, sign)) <= 1


# ---------------------------------------------------------------- invariants from finite differences


def _se2(pose: Any) -> Any:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([[c, -s, pose[0]], [s, c, pose[1]], [0.0, 0.0, 1.0]])


def _se2_exp(vx: float, vy: float, omega: float, t: float) -> Any:
    """Pose after moving for time t with the constant body twist (vx, vy, omega): the SE(2) exponential."""
    angle = omega * t
    if abs(angle) < 1e-9:
        a, b = t, 0.5 * omega * t * t  # series of sin(wt)/w and (1 - cos(wt))/w
    else:
        a, b = math.sin(angle) / omega, (1 - math.cos(angle)) / omega
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, a * vx - b * vy], [s, c, b * vx + a * vy], [0.0, 0.0, 1.0]])


def test_se2_exp_matches_the_matrix_exponential() -> None:
    for vx, vy, w, t in [(0.1, -0.2, 0.7, 0.3), (0.3, 0.1, 0.0, 0.5), (-0.1, 0.05, -1e-12, 2.0)]:
        xi = np.array([[0.0, -w, vx], [w, 0.0, vy], [0.0, 0.0, 0.0]])
        assert np.allclose(_se2_exp(vx, vy, w, t), scipy.linalg.expm(t * xi), atol=1e-12)


def _in_frame1(twist: Any, heading: float) -> Any:
    c, s = math.cos(heading), math.sin(heading)
    return np.array([c * twist[0] - s * twist[1], s * twist[0] + c * twist[1], twist[2]])


@INVARIANT
@given(theta=THETA, v=SPEED, phi=PHI, omega=OMEGA, sides=SIDES)
def test_locomotion_is_the_rigid_motion_of_block_1(
    theta: tuple[float, ...], v: float, phi: float, omega: float, sides: tuple[int, int, int]
) -> None:
    """Move the whole chain (as block_poses gives it) rigidly with block 1's twist for +-dt: the centred
    difference of every block's pose is that block's LKM twist, and distances between blocks stay put."""
    kw: dict[str, Any] = {"hinge_sides": sides}
    th, (v32, phi32, w32) = f32(theta), f32([v, phi, omega])
    poses = native.block_poses(th, **kw).astype(np.float64)
    twists = native.locomotion_twists(th, v32, phi32, w32, **kw).astype(np.float64)
    vx, vy = v32 * math.cos(phi32), v32 * math.sin(phi32)
    dt = 1e-3
    moved = {sign: _se2_exp(vx, vy, w32, sign * dt) for sign in (1, -1)}
    for i in range(4):
        start = _se2(poses[i])
        ahead, back = moved[1] @ start, moved[-1] @ start
        velocity = (ahead[:2, 2] - back[:2, 2]) / (2 * dt)
        relative = back[:2, :2].T @ ahead[:2, :2]  # the turn between the two, free of angle wrapping
        turn = math.atan2(relative[1, 0], relative[0, 0]) / (2 * dt)
        fd = np.array([velocity[0], velocity[1], turn])
        assert np.allclose(_in_frame1(twists[i], poses[i, 2]), fd, atol=1e-5), i
    # The blocks' own velocities keep every pairwise distance: d/dt |c_i - c_k|^2 = 0.
    vel = np.array([_in_frame1(twists[i], poses[i, 2])[:2] for i in range(4)])
    for i in range(4):
        for k in range(i + 1, 4):
            rate = float((poses[i, :2] - poses[k, :2]) @ (vel[i] - vel[k]))
            assert abs(rate) <= 1e-5 * (1 + abs(v32) + abs(w32))
    assert np.allclose(twists[:, 2], w32)  # headings change equally


INTERIOR = st.floats(0.02, math.pi - 0.02)


@INVARIANT
@given(
    theta=st.tuples(INTERIOR, INTERIOR, INTERIOR),
    rates=st.tuples(RATE, RATE, RATE),
    hinge=st.sampled_from([0, 1, 2, None]),
    sides=SIDES,
)
def test_reconfiguration_twists_are_the_derivative_of_block_poses(
    theta: tuple[float, ...], rates: tuple[float, ...], hinge: int | None, sides: tuple[int, int, int]
) -> None:
    """Centred differences of block_poses at theta +- rates*dt equal the RKM twists; with one hinge moving,
    block 1 and that hinge's point stay still (None: all three hinges move at once)."""
    kw: dict[str, Any] = {"hinge_sides": sides}
    r = f32(rates if hinge is None else [rates[j] if j == hinge else 0.0 for j in range(3)])
    if float(np.max(np.abs(r))) < 1e-6:  # nothing (measurable) moves: give the hinge a rate
        r[hinge if hinge is not None else 0] = 0.05
    th = f32(theta)
    dt = 1e-2 / float(np.max(np.abs(r)))  # the fastest hinge moves 0.01 rad each way
    twists = native.reconfiguration_twists(th, r, **kw).astype(np.float64)
    poses = native.block_poses(th, **kw).astype(np.float64)
    ahead = native.block_poses(th + r * dt, **kw).astype(np.float64)
    back = native.block_poses(th - r * dt, **kw).astype(np.float64)
    fd = (ahead - back) / (2 * dt)
    scale = 1 + float(np.max(np.abs(twists)))
    for i in range(4):
        # float32 poses over a 0.02 rad step: noise ~1e-5, truncation ~(0.01 rad)^2 relative.
        assert np.allclose(_in_frame1(twists[i], poses[i, 2]), fd[i], atol=2e-4 * scale), i
    assert np.all(twists[0] == 0.0)  # block 1 never moves
    if hinge is not None:
        h_ahead = native.hinge_points(th + r * dt, **kw)[hinge]
        h_back = native.hinge_points(th - r * dt, **kw)[hinge]
        assert np.allclose(h_ahead, h_back, atol=1e-6)  # the moving hinge stays where it is
        # ...and the RKM twist of the block just after it gives that point zero velocity.
        h = native.hinge_points(th, **kw)[hinge].astype(np.float64)
        after = _in_frame1(twists[hinge + 1], poses[hinge + 1, 2])
        offset = h - poses[hinge + 1, :2]
        v_hinge = after[:2] + after[2] * np.array([-offset[1], offset[0]])
        assert np.allclose(v_hinge, 0.0, atol=1e-6)
        assert np.all(twists[: hinge + 1] == 0.0)  # blocks up to the hinge stay still


# ---------------------------------------------------------------- self-collision

# The named shapes the golden vectors are generated over, from the generator itself.
_GEN = kinematics_generator()
TETROMINOES_DEG: dict[str, tuple[int, int, int]] = _GEN.TETROMINOES_DEG
PAPER_SHAPES_DEG: list[tuple[int, int, int]] = _GEN.PAPER_SHAPES_DEG


@pytest.mark.parametrize("deg", [*TETROMINOES_DEG.values(), *PAPER_SHAPES_DEG])
def test_tetrominoes_and_paper_shapes_are_collision_free(deg: tuple[int, int, int]) -> None:
    assert not native.collides(np.radians(deg))


@pytest.mark.parametrize(
    ("deg", "sides"),
    [
        ((0, 180, 180), (-1, 1, 1)),  # block 4 folded back onto block 2
        ((0, 180, 90), (-1, 1, 1)),  # block 4 onto block 1
        ((90, 180, 180), (-1, 1, 1)),
        ((0, 150, 180), (-1, 1, 1)),  # partly folded: a real overlap, not a stack
        ((180, 180, 0), (1, 1, 1)),  # block 3 onto block 1 when all hinges are on one side
    ],
)
def test_folding_a_block_onto_another_is_caught(
    deg: tuple[int, int, int], sides: tuple[int, int, int]
) -> None:
    assert native.collides(np.radians(deg), hinge_sides=sides)


def test_a_block_folded_exactly_onto_another_is_caught_in_every_geometry() -> None:
    """Every 45-degree shape in which two non-adjacent block centres coincide must be flagged."""
    grid = np.radians(np.arange(0, 181, 45))
    found = 0
    for sides in [(-1, 1, 1), (1, 1, 1), (1, -1, -1)]:
        for theta in [(a, b, c) for a in grid for b in grid for c in grid]:
            poses = native.block_poses(theta, hinge_sides=sides)
            stacked = any(np.hypot(*(poses[i, :2] - poses[k, :2])) < 1e-6 for i, k in ref.COLLISION_PAIRS)
            if stacked:
                found += 1
                assert native.collides(theta, hinge_sides=sides), (sides, np.degrees(theta))
    assert found > 5


def _clip_area(square_a: Any, square_b: Any) -> float:
    """Area of the intersection of two convex polygons (Sutherland-Hodgman), a check independent of the
    separating-axis code in the core and the reference."""
    poly = [tuple(p) for p in square_a]
    for k in range(len(square_b)):
        e0, e1 = np.array(square_b[k]), np.array(square_b[(k + 1) % len(square_b)])
        normal = np.array([-(e1 - e0)[1], (e1 - e0)[0]])  # counter-clockwise square: inside is left

        def inside(p: Any, e0: Any = e0, normal: Any = normal) -> float:
            return float((np.array(p) - e0) @ normal)

        out = []
        for j, cur in enumerate(poly):
            prev = poly[j - 1]
            dc, dp = inside(cur), inside(prev)
            if (dc >= 0) != (dp >= 0):
                t = dp / (dp - dc)
                out.append(tuple(np.array(prev) + t * (np.array(cur) - np.array(prev))))
            if dc >= 0:
                out.append(cur)
        poly = out
        if not poly:
            return 0.0
    xy = np.array(poly)
    return 0.5 * abs(float(xy[:, 0] @ np.roll(xy[:, 1], -1) - xy[:, 1] @ np.roll(xy[:, 0], -1)))


def _corners(pose: Any, a: float = 0.25) -> Any:
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * a / 2
    return (_se2(pose) @ np.column_stack([local, np.ones(4)]).T).T[:, :2]


@settings(max_examples=300, deadline=None)
@given(theta=THETA, sides=SIDES)
def test_collision_agrees_with_reference_and_with_polygon_clipping(
    theta: tuple[float, ...], sides: tuple[int, int, int]
) -> None:
    kw, g = geometry(sides)
    th = f32(theta)
    depth = float(np.max(ref.pair_penetrations(th, g)))
    hit = native.collides(th, **kw)
    if abs(depth - ref.COLLISION_TOLERANCE_M) > 1e-5:  # float32 may decide either way right at the line
        assert hit == ref.collides(th, g)
    poses = ref.block_poses(th, g)
    area = max(_clip_area(_corners(poses[i]), _corners(poses[k])) for i, k in ref.COLLISION_PAIRS)
    if depth > 2 * ref.COLLISION_TOLERANCE_M:
        assert hit and area > 1e-6
    if depth < 0:
        assert not hit and area < 1e-9


# ---------------------------------------------------------------- bad input


NAN, INF = float("nan"), float("inf")


@pytest.mark.parametrize(
    ("call", "status"),
    [
        (lambda: native.block_poses([0.1, NAN, 0.1]), "not_finite"),
        (lambda: native.block_poses([0.1, 0.1, -0.01]), "out_of_range"),
        (lambda: native.block_poses([0.1, 0.1, math.pi + 1e-3]), "out_of_range"),
        (lambda: native.hinge_points([INF, 0.1, 0.1]), "not_finite"),
        (lambda: native.locomotion_twists([0.1] * 3, NAN, 0.0, 0.1), "not_finite"),
        (lambda: native.locomotion_twists([0.1] * 3, 0.1, 0.0, -INF), "not_finite"),
        (lambda: native.locomotion_twists([0.1] * 3, 1e300, 0.0, 0.1), "not_finite"),  # overflows float32
        (lambda: native.reconfiguration_twists([0.1] * 3, [0.0, INF, 0.0]), "not_finite"),
        (lambda: native.reconfiguration_twists([4.0, 0.1, 0.1], [0.0, 0.1, 0.0]), "out_of_range"),
        (lambda: native.wheel_speeds([0.1, NAN, 0.0]), "not_finite"),
        (lambda: native.wheel_speeds([0.1, 0.0, 0.0], wheel_radius_m=0.0), "out_of_range"),
        (lambda: native.collides([0.1, 0.1, 3.3]), "out_of_range"),
        (lambda: native.block_poses([0.1] * 3, hinge_sides=(1, 0, 1)), "out_of_range"),
        (lambda: native.block_poses([0.1] * 3, hinge_sides=(1, 2, 1)), "out_of_range"),
        (lambda: native.block_poses([0.1] * 3, block_size_m=-0.25), "out_of_range"),
        (lambda: native.block_poses([0.1] * 3, wheel_distance_m=NAN), "not_finite"),
        (lambda: native.locomotion_twists([0.1] * 3, 3e38, math.pi / 2, 3e38), "out_of_range"),  # overflows
        (lambda: native.reconfiguration_twists([0.1] * 3, [3e38, -3e38, 0.0]), "out_of_range"),
    ],
)
def test_bad_input_raises_a_named_status(call: Any, status: str) -> None:
    with pytest.raises(native.KinematicsError) as err:
        call()
    assert err.value.status_name == status
    assert isinstance(err.value, ValueError)
    assert status in str(err.value)


def test_wrong_shapes_raise_value_error() -> None:
    with pytest.raises(ValueError, match="theta"):
        native.block_poses([0.1, 0.2])
    with pytest.raises(ValueError, match="hinge_sides"):
        native.block_poses([0.1] * 3, hinge_sides=(1, 1))
    with pytest.raises(ValueError, match="sign"):
        native.wheel_rad_s_to_qpps(1.0, 8256.0, 0)


def test_reference_rejects_the_same_inputs() -> None:
    with pytest.raises(ref.InputNotFiniteError):
        ref.block_poses([0.1, NAN, 0.1])
    with pytest.raises(ref.InputOutOfRangeError):
        ref.locomotion_twists([0.1, 0.1, 3.3], 0.1, 0.0, 0.0)
    ref.block_poses([PI32, 0.0, PI32])  # float32(pi) is within the tolerance on both sides
    native.block_poses([PI32, 0.0, PI32])


def test_missing_library_names_the_build_command(monkeypatch: pytest.MonkeyPatch, tmp_path: Any) -> None:
    monkeypatch.setenv("HTETRO_NATIVE_LIB", str(tmp_path / "nope.so"))
    with pytest.raises(native.NativeLibraryError, match="make native"):
        native.block_poses([0.0, 0.0, 0.0])


def test_the_library_path_is_resolved_once_per_value_of_the_variable(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Any
) -> None:
    built = native.library_path()
    resolved: list[str] = []
    real_path = native.Path

    def counting_path(*parts: Any) -> Any:
        resolved.append(str(parts[0]))
        return real_path(*parts)

    monkeypatch.setattr(native, "Path", counting_path)
    monkeypatch.setenv("HTETRO_NATIVE_LIB", str(built))
    for _ in range(50):
        native.block_poses([0.0, 1.5708, 3.1416])
    assert resolved == [str(built)]  # the first call after the change, then never again
    monkeypatch.setenv("HTETRO_NATIVE_LIB", str(tmp_path / "other.so"))  # a new value is honoured
    with pytest.raises(native.NativeLibraryError, match=r"other\.so"):
        native.block_poses([0.0, 0.0, 0.0])
    monkeypatch.delenv("HTETRO_NATIVE_LIB")  # and unset it is the built one again
    assert native.block_poses([0.0, 0.0, 0.0]).shape == (4, 3)


def test_sixteen_wheels_at_once_match_per_block_calls() -> None:
    twists = native.locomotion_twists(np.radians([45, 45, 180]), 0.0, 0.0, 0.154)
    all16 = native.wheel_speeds(twists)
    assert all16.shape == (4, 4)
    for i in range(4):
        assert np.array_equal(all16[i], native.wheel_speeds(twists[i]))
