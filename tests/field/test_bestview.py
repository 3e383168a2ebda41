"""Best view direction and best yaw at a position (issue 7, part 4), against dense grid search."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from field import HarmonicVisibility, InformationField, QuadraticVisibility
from field import _gradient_kernels as gk
from field.bestview import (
    SECULAR_ROOT_RTOL,
    SPHERE_DEGENERATE_RTOL,
    BestView,
    best_view,
    best_yaw,
    fibonacci_sphere,
    pitched_mount,
)
from field.rotations import CAMERA_FORWARD_MOUNT, look_at, so3_exp, yaw_to_matrix

# Tolerances and grid sizes of this test module (named, in one place).
GRID_N = 20_000  # Fibonacci directions of the reference grid search on the sphere
GRID_SPACING = math.sqrt(4 * math.pi / GRID_N)  # its mean spacing, rad (~1.4 deg)
YAW_GRID_N = 3_600  # yaws of the reference grid search (0.1 deg)
VALUE_RTOL = 1e-10  # best value >= grid max - VALUE_RTOL * |grid max|; reported value vs metric()
DIRECTION_TOL = 2.0 * GRID_SPACING  # agreement with the grid argmax where the maximum is unique, rad
YAW_DIRECTION_TOL = 2.0 * (2 * math.pi / YAW_GRID_N)
UNIQUE_SEPARATION = math.radians(10.0)  # "unique": nothing this far from the argmax comes within
UNIQUE_MARGIN = 1e-3  # ... this fraction of the maximum
HYP = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])

VIS_Q = QuadraticVisibility.from_fov(half_fov=np.pi / 4, boundary_value=0.9, boundary_to_center_ratio=0.9)
VIS_Q_NEG = QuadraticVisibility(a2=-0.8, a1=0.6, a0=0.5)  # opposite sign of a2
VIS_H = HarmonicVisibility.fit_cone(np.pi / 4, degree=5)
LOWER, UPPER, VOXEL = (0.0, 0.0, 0.0), (2.0, 2.0, 1.0), 0.25

GRID = fibonacci_sphere(GRID_N)
GRID_R = look_at(GRID)
YAWS = np.linspace(-math.pi, math.pi, YAW_GRID_N, endpoint=False)


def landmarks(seed, m=60):
    rng = np.random.default_rng(seed)
    return rng.uniform((-1.0, -1.0, -1.0), (3.0, 3.0, 2.0), (m, 3))


_FIELDS = {}


def build(vis, kernel, seed=0):
    key = (repr(vis), kernel, seed)
    if key not in _FIELDS:
        _FIELDS[key] = InformationField.build(landmarks(seed), LOWER, UPPER, VOXEL, vis, kernel=kernel, sigma=0.5)
    return _FIELDS[key]


def angle(a, b):
    return float(np.arccos(np.clip(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0)))


def check_against_sphere_grid(f, t, bv, metric, interpolation):
    """Value >= grid max, value consistent with metric(), direction = grid argmax if unique."""
    n_unique = 0
    for i in range(t.shape[0]):
        vals = f.metric(np.repeat(t[i : i + 1], GRID_N, axis=0), GRID_R, metric, interpolation)
        gmax = vals.max()
        tol = VALUE_RTOL * abs(gmax)
        assert bv.value[i] >= gmax - tol, (i, bv.value[i], gmax)
        assert f.metric(t[i], bv.rotations[i], metric, interpolation) == pytest.approx(bv.value[i], rel=VALUE_RTOL)
        np.testing.assert_allclose(bv.rotations[i][:, 2], bv.optical_axis[i], atol=1e-12)
        arg = GRID[np.argmax(vals)]
        far = GRID @ arg < math.cos(UNIQUE_SEPARATION)
        if vals[far].max() < gmax - UNIQUE_MARGIN * abs(gmax):
            n_unique += 1
            assert angle(bv.optical_axis[i], arg) <= DIRECTION_TOL, (i, math.degrees(angle(bv.optical_axis[i], arg)))
    return n_unique


# --------------------------------------------------------------------------------------------
# the sphere-constrained quadratic (trust-region subproblem) on its own
# --------------------------------------------------------------------------------------------


def sphere_max(Q, q):
    z = np.empty(3)
    gk.sphere_quadratic_max(np.ascontiguousarray(Q, float), np.ascontiguousarray(q, float),
                            SPHERE_DEGENERATE_RTOL, SECULAR_ROOT_RTOL, z)  # fmt: skip
    return z


def quad_values(Q, q, Z):
    return np.einsum("ni,ij,nj->n", Z, Q, Z) + Z @ q


def assert_sphere_max(Q, q, unique=True):
    z = sphere_max(Q, q)
    assert abs(np.linalg.norm(z) - 1.0) < 1e-12
    vals = quad_values(Q, q, GRID)
    f = quad_values(Q, q, z[None])[0]
    scale = np.abs(Q).max() + np.abs(q).max()
    assert f >= vals.max() - 1e-12 * scale
    # stationarity on the sphere: the gradient 2 Q z + q is parallel to z
    g = 2 * Q @ z + q
    assert np.linalg.norm(g - (g @ z) * z) <= 1e-9 * scale
    if unique:
        assert angle(z, GRID[np.argmax(vals)]) <= DIRECTION_TOL
    return z


@given(seed=st.integers(0, 2**31), sign=st.sampled_from([-1.0, 1.0]), lin=st.sampled_from([0.0, 1e-3, 0.3, 3.0]))
@HYP
def test_property_sphere_quadratic_max(seed, sign, lin):
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(3, 3))
    Q = sign * (B @ B.T)
    q = lin * rng.normal(size=3)
    assert_sphere_max(Q, q, unique=False)


def test_sphere_quadratic_hard_and_degenerate_cases():
    U = so3_exp(np.array([0.3, -0.5, 0.9]))
    D = np.diag([3.0, 1.0, -1.0])
    Q = U @ D @ U.T
    # hard case: linear term orthogonal to the top eigenvector and short: two maximizers +-
    q = U @ np.array([0.0, 1.0, 0.5])
    z = assert_sphere_max(Q, q, unique=False)
    rest = np.array([0.0, 0.5 / 2.0, 0.25 / 4.0])  # beta_i / gap_i, beta = U^T q / 2, gap = lam_1 - lam_i
    np.testing.assert_allclose(np.abs(U.T @ z), [math.sqrt(1 - rest @ rest), rest[1], rest[2]], atol=1e-12)
    # near-hard case: tiny component along the top eigenvector picks the sign
    for eps in (1e-9, -1e-9, 1e-14):
        z = assert_sphere_max(Q, U @ np.array([eps, 1.0, 0.5]), unique=False)
        assert np.sign((U.T @ z)[0]) == np.sign(eps)
    # orthogonal but long linear term: not the hard case (delta > 0)
    assert_sphere_max(Q, U @ np.array([0.0, 9.0, 0.5]))
    # no linear term: the top eigenvector; a2 < 0 flips which one
    z = assert_sphere_max(Q, np.zeros(3), unique=False)
    assert abs(abs(z @ U[:, 0]) - 1) < 1e-12
    z = assert_sphere_max(-Q, np.zeros(3), unique=False)
    assert abs(abs(z @ U[:, 2]) - 1) < 1e-12
    # repeated top eigenvalue, linear term inside / outside the top eigenspace
    Q2 = U @ np.diag([2.0, 2.0, -1.0]) @ U.T
    assert_sphere_max(Q2, U @ np.array([0.3, 0.4, 0.0]))
    assert_sphere_max(Q2, U @ np.array([0.0, 0.0, 1.0]), unique=False)
    # no quadratic term: z = q / |q|
    q = np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(assert_sphere_max(np.zeros((3, 3)), q), q / np.linalg.norm(q), atol=1e-14)
    # nothing at all: any unit vector
    assert abs(np.linalg.norm(sphere_max(np.zeros((3, 3)), np.zeros(3))) - 1) < 1e-12


# --------------------------------------------------------------------------------------------
# best view on fields
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "vis,kernel,interpolation",
    [(VIS_Q, "trace", "trilinear"), (VIS_Q, "trace", "nearest"), (VIS_Q_NEG, "trace", "trilinear"),
     (VIS_Q, "info", "trilinear")],  # fmt: skip
)
def test_best_view_exact_quadratic_trace(vis, kernel, interpolation):
    f = build(vis, kernel)
    rng = np.random.default_rng(21)
    t = rng.uniform(f.lower, f.upper, (6, 3))
    bv = best_view(f, t, "trace", interpolation=interpolation)
    assert isinstance(bv, BestView) and bv.optical_axis.shape == (6, 3) and bv.rotations.shape == (6, 3, 3)
    assert check_against_sphere_grid(f, t, bv, "trace", interpolation) >= 3
    # the generic ascent finds the same optimum
    asc = best_view(f, t, "trace", interpolation=interpolation, method="ascent")
    np.testing.assert_allclose(asc.value, bv.value, rtol=1e-10)


@pytest.mark.parametrize(
    "vis,metric",
    [(VIS_H, "trace"), (VIS_Q, "det"), (VIS_Q, "logdet"), (VIS_Q, "min_eig"), (VIS_H, "logdet"), (VIS_H, "min_eig")],
)
@pytest.mark.slow
def test_best_view_ascent(vis, metric):
    kernel = "trace" if metric == "trace" else "info"
    f = build(vis, kernel)
    rng = np.random.default_rng(22)
    t = rng.uniform(f.lower, f.upper, (5, 3))
    bv = best_view(f, t, metric)
    check_against_sphere_grid(f, t, bv, metric, "trilinear")


def test_best_view_single_and_outside():
    f = build(VIS_Q, "trace")
    one = best_view(f, [0.9, 0.9, 0.5])
    assert one.optical_axis.shape == (3,) and one.rotations.shape == (3, 3) and isinstance(one.value, float)
    with pytest.raises(ValueError, match=r"positions\[1\]"):
        best_view(f, [[0.9, 0.9, 0.5], [0.9, 0.9, 5.0]])
    bv = best_view(f, [[0.9, 0.9, 0.5], [0.9, 0.9, 5.0]], outside="nan")
    assert np.isfinite(bv.value[0]) and np.isnan(bv.value[1]) and np.isnan(bv.optical_axis[1]).all()
    clip = best_view(f, [[0.9, 0.9, 5.0]], outside="clip")
    assert clip.value[0] == pytest.approx(best_view(f, [[0.9, 0.9, 1.0]]).value[0], rel=1e-14)


@pytest.mark.slow
def test_best_view_parallel_batch_matches_serial():
    f = build(VIS_Q, "info")
    rng = np.random.default_rng(23)
    n = gk.PARALLEL_MIN_BATCH + 10
    t = rng.uniform(f.lower, f.upper, (n, 3))
    for metric in ("trace", "logdet"):
        big = best_view(f, t, metric)
        small = best_view(f, t[:20], metric)
        np.testing.assert_allclose(small.value, big.value[:20], rtol=1e-13)


def test_best_view_bad_input():
    ft = build(VIS_Q, "trace")
    fh = build(VIS_H, "trace")
    p = [0.9, 0.9, 0.5]
    with pytest.raises(ValueError, match="metric"):
        best_view(ft, p, "min_eig")
    with pytest.raises(ValueError, match="method"):
        best_view(fh, p, "trace", method="exact")
    with pytest.raises(ValueError, match="method"):
        best_view(ft, p, method="newton")
    with pytest.raises(ValueError, match="n_starts"):
        best_view(ft, p, n_starts=0)
    with pytest.raises(ValueError, match="positions"):
        best_view(ft, [[0.0, 0.0]])
    with pytest.raises(ValueError, match="interpolation"):
        best_view(ft, p, interpolation="cubic")


# --------------------------------------------------------------------------------------------
# best yaw
# --------------------------------------------------------------------------------------------


def check_against_yaw_grid(f, t, yaw, value, metric, R_body_cam, interpolation="trilinear"):
    n_unique = 0
    for i in range(t.shape[0]):
        R = yaw_to_matrix(YAWS, R_body_cam)
        vals = f.metric(np.repeat(t[i : i + 1], YAW_GRID_N, axis=0), R, metric, interpolation)
        gmax = vals.max()
        assert value[i] >= gmax - VALUE_RTOL * abs(gmax), (i, value[i], gmax)
        assert f.metric(t[i], yaw_to_matrix(yaw[i], R_body_cam), metric, interpolation) == pytest.approx(
            value[i], rel=VALUE_RTOL
        )
        arg = YAWS[np.argmax(vals)]
        dist = np.abs(np.angle(np.exp(1j * (YAWS - arg))))
        if vals[dist > UNIQUE_SEPARATION].max() < gmax - UNIQUE_MARGIN * abs(gmax):
            n_unique += 1
            assert abs(np.angle(np.exp(1j * (yaw[i] - arg)))) <= YAW_DIRECTION_TOL
    return n_unique


@pytest.mark.parametrize(
    "vis,kernel,metric,pitch",
    [(VIS_Q, "trace", "trace", 0.0), (VIS_Q, "trace", "trace", 0.4), (VIS_Q_NEG, "trace", "trace", -0.3),
     (VIS_Q, "info", "trace", 0.0), (VIS_H, "trace", "trace", 0.2), (VIS_Q, "info", "logdet", 0.0),
     (VIS_H, "info", "min_eig", 0.3)],  # fmt: skip
)
def test_best_yaw(vis, kernel, metric, pitch):
    f = build(vis, kernel)
    rng = np.random.default_rng(31)
    t = rng.uniform(f.lower, f.upper, (6, 3))
    yaw, value = best_yaw(f, t, metric, pitch=pitch, return_value=True)
    assert yaw.shape == (6,) and np.all(np.abs(yaw) <= math.pi)
    check_against_yaw_grid(f, t, yaw, value, metric, pitched_mount(CAMERA_FORWARD_MOUNT, pitch))
    if vis is not VIS_H and metric == "trace":  # exact and search agree
        y2, v2 = best_yaw(f, t, metric, pitch=pitch, method="search", return_value=True)
        np.testing.assert_allclose(v2, value, rtol=1e-12)


def test_best_yaw_other_mount_and_pitch_convention():
    f = build(VIS_Q, "trace")
    rng = np.random.default_rng(32)
    mount = so3_exp(np.array([0.4, 1.1, -0.2]))
    t = rng.uniform(f.lower, f.upper, (5, 3))
    yaw, value = best_yaw(f, t, R_body_cam=mount, return_value=True)
    check_against_yaw_grid(f, t, yaw, value, "trace", mount)
    # positive pitch turns the forward camera's axis down (body x forward, z up)
    assert pitched_mount(CAMERA_FORWARD_MOUNT, 0.3)[2, 2] < 0


def test_best_yaw_degenerate_objective():
    # a camera looking straight up: the yaw changes nothing; any yaw is best
    f = build(VIS_Q, "trace")
    up = look_at(np.array([0.0, 0.0, 1.0]))
    yaw, value = best_yaw(f, [[0.9, 0.9, 0.5]], R_body_cam=up, return_value=True)
    assert value[0] == pytest.approx(f.metric([0.9, 0.9, 0.5], up, "trace", "trilinear"), rel=1e-12)


def test_best_yaw_bad_input():
    f = build(VIS_Q, "trace")
    p = [0.9, 0.9, 0.5]
    with pytest.raises(ValueError, match="R_body_cam"):
        best_yaw(f, p, R_body_cam=2 * np.eye(3))
    with pytest.raises(ValueError, match="pitch"):
        best_yaw(f, p, pitch=float("nan"))
    with pytest.raises(ValueError, match="metric"):
        best_yaw(f, p, "det")
    with pytest.raises(ValueError, match="n_yaw"):
        best_yaw(f, p, n_yaw=2)
    single = best_yaw(f, p)
    assert isinstance(single, float)
