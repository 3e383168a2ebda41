"""Analytic pose gradients of the field's metrics (issue 7, part 3), against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from field import HarmonicVisibility, InformationField, QuadraticVisibility, kernels
from field import _gradient_kernels as gk
from field.gradients import Gradient, axis_gradient, field_gradient, gradient_evaluator
from field.kernels import harmonic_scale
from field.rotations import so3_exp

# Tolerances of this test module (named, in one place).
FD_STEP = 1e-6  # central-difference step: m for positions, rad for rotations
FD_RTOL = 1e-6  # |analytic - central difference| relative to the largest gradient entry of the case
VALUE_RTOL = 1e-12  # gradient's value vs InformationField.metric (same sums, other order)
COEFF_RTOL = 1e-12  # re-implemented basis coefficients vs field.kernels
COEFF_FD_RTOL = 1e-7  # basis-coefficient Jacobian vs central differences
HYP = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])

VIS_Q = QuadraticVisibility.from_fov(half_fov=np.pi / 4, boundary_value=0.9, boundary_to_center_ratio=0.9)
VIS_H = HarmonicVisibility.fit_cone(np.pi / 4, degree=5)
LOWER, UPPER, VOXEL = (0.0, 0.0, 0.0), (2.0, 2.0, 1.0), 0.25
MATRIX_METRICS = ("trace", "det", "logdet", "min_eig")


def landmarks(seed, m=60):
    rng = np.random.default_rng(seed)
    return rng.uniform((-1.0, -1.0, -1.0), (3.0, 3.0, 2.0), (m, 3))


_FIELDS = {}


def build(vis_name, kernel, seed=0):
    key = (vis_name, kernel, seed)
    if key not in _FIELDS:
        vis = VIS_Q if vis_name == "quadratic" else VIS_H
        _FIELDS[key] = InformationField.build(landmarks(seed), LOWER, UPPER, VOXEL, vis, kernel=kernel, sigma=0.5)
    return _FIELDS[key]


def interior_positions(field, rng, n, margin=0.15):
    """Positions strictly between voxel centers, at least ``margin`` voxels from any center plane
    (so that a central difference never crosses a cell face or a clamped border)."""
    shape = np.array(field.shape)
    cell = rng.integers(0, shape - 1, size=(n, 3))
    frac = rng.uniform(margin, 1.0 - margin, size=(n, 3))
    return field.lower + (cell + 0.5 + frac) * field.voxel_size


def random_rotations(rng, n):
    return so3_exp(rng.normal(size=(n, 3)) * 2.0)


def fd_gradients(field, t, R, metric, interpolation="trilinear"):
    """Central differences in position (world axes) and left rotation ``Exp(phi) R``."""

    def F(tt, RR):
        return field.metric(tt, RR, metric=metric, interpolation=interpolation)

    h = FD_STEP
    dpos = np.stack([(F(t + h * e, R) - F(t - h * e, R)) / (2 * h) for e in np.eye(3)], axis=1)
    drot = np.stack([(F(t, so3_exp(h * e) @ R) - F(t, so3_exp(-h * e) @ R)) / (2 * h) for e in np.eye(3)], axis=1)
    return dpos, drot


def assert_close_rel(actual, expected, rtol, scale=None):
    actual = np.asarray(actual)
    expected = np.asarray(expected)
    s = np.max(np.abs(expected)) if scale is None else scale
    assert np.max(np.abs(actual - expected)) <= rtol * max(s, 1e-300), (np.max(np.abs(actual - expected)), s)


CASES = [("quadratic", "trace", "trace"), ("harmonic", "trace", "trace")] + [
    (v, "info", m) for v in ("quadratic", "harmonic") for m in MATRIX_METRICS
]


# --------------------------------------------------------------------------------------------
# basis coefficients and their Jacobian
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("L", [0, 1, 2, 5, 8])
def test_harmonic_coefficients_and_jacobian(L):
    rng = np.random.default_rng(L)
    params = rng.normal(size=L + 1)
    scale = harmonic_scale(params, L)
    K = (L + 1) ** 2
    ref = np.empty(K)
    c = np.empty(K)
    dc = np.empty((3, K))
    for z in rng.normal(size=(10, 3)):
        z /= np.linalg.norm(z)
        gk.coeffs_grad(1, L, params, scale, z[0], z[1], z[2], c, dc)
        kernels.query_coeffs(1, L, params, z[0], z[1], z[2], ref)
        assert_close_rel(c, ref, COEFF_RTOL)
        # Jacobian of the same polynomial, by central differences (ambient, off the sphere too)
        fd = np.empty((3, K))
        a, b = np.empty(K), np.empty(K)
        for ax in range(3):
            e = np.zeros(3)
            e[ax] = 1e-6
            kernels.query_coeffs(1, L, params, *(z + e), a)
            kernels.query_coeffs(1, L, params, *(z - e), b)
            fd[ax] = (a - b) / 2e-6
        assert_close_rel(dc, fd, COEFF_FD_RTOL, scale=np.abs(fd).max() + np.abs(ref).max())


def test_quadratic_coefficients_and_jacobian():
    rng = np.random.default_rng(3)
    params = np.array([0.3, -0.7, 1.9])
    c, ref, dc = np.empty(10), np.empty(10), np.empty((3, 10))
    for z in rng.normal(size=(10, 3)):
        gk.coeffs_grad(0, 2, params, np.ones(10), z[0], z[1], z[2], c, dc)
        kernels.quadratic_coeffs(params, z[0], z[1], z[2], ref)
        assert_close_rel(c, ref, COEFF_RTOL)
        fd = np.empty((3, 10))
        a, b = np.empty(10), np.empty(10)
        for ax in range(3):
            e = np.zeros(3)
            e[ax] = 1e-6
            kernels.quadratic_coeffs(params, *(z + e), a)
            kernels.quadratic_coeffs(params, *(z - e), b)
            fd[ax] = (a - b) / 2e-6
        assert_close_rel(dc, fd, COEFF_FD_RTOL, scale=np.abs(fd).max())


# --------------------------------------------------------------------------------------------
# gradients vs central finite differences
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("vis_name,kernel,metric", CASES)
def test_gradient_matches_finite_differences(vis_name, kernel, metric):
    f = build(vis_name, kernel)
    rng = np.random.default_rng(11)
    t = interior_positions(f, rng, 40)
    R = random_rotations(rng, 40)
    g = field_gradient(f, t, R, metric=metric)
    ref = f.metric(t, R, metric=metric, interpolation="trilinear")
    ok = np.isfinite(ref)
    if metric == "logdet":  # negative lobes of the visibility can make I indefinite: -inf, NaN gradient
        assert np.all(np.isnan(g.d_position[~ok])) and np.all(np.isnan(g.d_rotation[~ok]))
        assert ok.sum() >= 10
    else:
        assert ok.all()
    t, R = t[ok], R[ok]
    assert_close_rel(g.value[ok], ref[ok], VALUE_RTOL)
    dpos, drot = fd_gradients(f, t, R, metric)
    assert_close_rel(g.d_position[ok], dpos, FD_RTOL)
    assert_close_rel(g.d_rotation[ok], drot, FD_RTOL)
    # left perturbation: roll about the optical axis changes nothing
    z = R[:, :, 2]
    assert np.abs(np.einsum("ij,ij->i", g.d_rotation[ok], z)).max() <= 1e-12 * np.abs(drot).max()


@pytest.mark.parametrize("vis_name,kernel,metric", [("quadratic", "trace", "trace"), ("harmonic", "info", "min_eig")])
def test_nearest_gradient(vis_name, kernel, metric):
    f = build(vis_name, kernel)
    rng = np.random.default_rng(5)
    t = interior_positions(f, rng, 20)
    R = random_rotations(rng, 20)
    g = field_gradient(f, t, R, metric=metric, interpolation="nearest")
    np.testing.assert_array_equal(g.d_position, 0.0)
    assert_close_rel(g.value, f.metric(t, R, metric=metric, interpolation="nearest"), VALUE_RTOL)
    _, drot = fd_gradients(f, t, R, metric, interpolation="nearest")
    assert_close_rel(g.d_rotation, drot, FD_RTOL)


def test_axis_gradient_is_tangential_z_gradient():
    f = build("quadratic", "trace")
    rng = np.random.default_rng(2)
    t = interior_positions(f, rng, 10)
    R = random_rotations(rng, 10)
    g = field_gradient(f, t, R)
    ga = axis_gradient(g.d_rotation, R)
    # moving z along a tangent u by angle h: R' = Exp(h z x u) R
    for i in range(10):
        z = R[i, :, 2]
        u = np.cross(z, rng.normal(size=3))
        u /= np.linalg.norm(u)
        axis = np.cross(z, u)
        h = FD_STEP
        fd = (f.metric(t[i], so3_exp(h * axis) @ R[i], "trace", "trilinear")
              - f.metric(t[i], so3_exp(-h * axis) @ R[i], "trace", "trilinear")) / (2 * h)  # fmt: skip
        assert ga[i] @ u == pytest.approx(fd, rel=FD_RTOL, abs=FD_RTOL * np.abs(ga).max())
        assert abs(ga[i] @ z) <= 1e-12 * np.abs(ga).max()


# --------------------------------------------------------------------------------------------
# conventions at cell faces, borders, outside
# --------------------------------------------------------------------------------------------


def test_cell_face_uses_the_cell_above_and_borders_are_flat():
    f = build("quadratic", "trace")
    rng = np.random.default_rng(4)
    R = random_rotations(rng, 1)[0]
    vs = f.voxel_size
    # x exactly on the plane of voxel centers i = 3 (an interior cell face of the interpolant)
    face = np.array([f.lower[0] + 3.5 * vs, 0.9, 0.4])
    g = field_gradient(f, face, R)
    h = 1e-7
    plus = (f.metric(face + [h, 0, 0], R, "trace", "trilinear") - f.metric(face, R, "trace", "trilinear")) / h
    minus = (f.metric(face, R, "trace", "trilinear") - f.metric(face - [h, 0, 0], R, "trace", "trilinear")) / h
    assert g.d_position[0] == pytest.approx(plus, rel=1e-5)
    assert abs(plus - minus) > 1e-3 * abs(plus)  # the gradient does jump there
    # border half-voxel (below the first center along z): constant along z
    border = np.array([0.9, 0.9, f.lower[2] + 0.2 * vs])
    g = field_gradient(f, border, R)
    assert g.d_position[2] == 0.0
    assert g.d_position[0] != 0.0


def test_outside_policies():
    f = build("quadratic", "trace")
    R = np.eye(3)
    t = np.array([[0.9, 0.9, 0.5], [2.5, 0.9, 0.5]])
    with pytest.raises(ValueError, match=r"positions\[1\]"):
        field_gradient(f, t, np.stack([R, R]))
    g = field_gradient(f, t, np.stack([R, R]), outside="nan")
    assert np.isfinite(g.value[0]) and np.isnan(g.value[1]) and np.isnan(g.d_position[1]).all()
    g = field_gradient(f, t, np.stack([R, R]), outside="clip")
    assert g.d_position[1, 0] == 0.0  # clipped along x: constant there
    assert g.value[1] == pytest.approx(f.metric([2.0, 0.9, 0.5], R, "trace", "trilinear"), rel=VALUE_RTOL)


def test_single_pose_and_parallel_batch():
    f = build("harmonic", "info")
    rng = np.random.default_rng(9)
    n = gk.PARALLEL_MIN_BATCH + 100
    t = rng.uniform(f.lower, f.upper, (n, 3))
    R = random_rotations(rng, n)
    g = field_gradient(f, t, R, metric="det")  # parallel kernel
    small = field_gradient(f, t[:50], R[:50], metric="det")  # serial twin
    np.testing.assert_allclose(small.value, g.value[:50], rtol=1e-13)
    np.testing.assert_allclose(small.d_position, g.d_position[:50], rtol=1e-12, atol=1e-12 * np.abs(g.d_position).max())
    np.testing.assert_allclose(small.d_rotation, g.d_rotation[:50], rtol=1e-12, atol=1e-12 * np.abs(g.d_rotation).max())
    one = field_gradient(f, t[0], R[0], metric="det")
    assert isinstance(one, Gradient) and isinstance(one.value, float)
    assert one.d_position.shape == (3,) and one.d_rotation.shape == (3,)
    assert one.value == pytest.approx(g.value[0], rel=1e-13)


def test_prepared_evaluator_equals_field_gradient_and_validates():
    f = build("harmonic", "info")
    rng = np.random.default_rng(11)
    t = rng.uniform(f.lower - 0.3, f.upper + 0.3, (40, 3))  # some outside: clipped
    R = random_rotations(rng, 40)
    ev = gradient_evaluator(f, "logdet", outside="clip")
    for _ in range(2):  # the prepared arrays are reused
        a, b = ev(t, R), field_gradient(f, t, R, "logdet", outside="clip")
        for name in ("value", "d_position", "d_rotation"):  # bitwise (NaN where logdet is -inf)
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    with pytest.raises(ValueError, match=r"positions\["):
        gradient_evaluator(f, "logdet")(t, R)  # outside="raise" by default
    with pytest.raises(ValueError, match="rotations"):
        ev(t, R[:, :2])
    with pytest.raises(ValueError, match="outside"):
        gradient_evaluator(f, "logdet", outside="wrap")
    with pytest.raises(ValueError, match="metric"):
        gradient_evaluator(build("quadratic", "trace"), "logdet")


def test_bad_input():
    ft = build("quadratic", "trace")
    R = np.eye(3)
    t = np.array([0.9, 0.9, 0.5])
    with pytest.raises(ValueError, match="metric"):
        field_gradient(ft, t, R, metric="logdet")  # trace field answers only trace
    with pytest.raises(ValueError, match="metric"):
        field_gradient(ft, t, R, metric="volume")
    with pytest.raises(ValueError, match="interpolation"):
        field_gradient(ft, t, R, interpolation="cubic")
    with pytest.raises(ValueError, match="outside"):
        field_gradient(ft, t, R, outside="wrap")
    with pytest.raises(ValueError, match="rotations"):
        field_gradient(ft, t, 2.0 * R)
    with pytest.raises(ValueError, match="positions"):
        field_gradient(ft, [np.nan, 0.0, 0.0], R)
    with pytest.raises(ValueError, match="field"):
        field_gradient("not a field", t, R)


# --------------------------------------------------------------------------------------------
# property: directional derivative along a random pose perturbation
# --------------------------------------------------------------------------------------------


@given(
    seed=st.integers(0, 2**31),
    case=st.sampled_from(CASES),
    step=st.sampled_from([1e-5, 1e-6]),
)
@HYP
def test_property_directional_derivative(seed, case, step):
    vis_name, kernel, metric = case
    f = build(vis_name, kernel)
    rng = np.random.default_rng(seed)
    t = interior_positions(f, rng, 1)[0]
    R = random_rotations(rng, 1)[0]
    v = rng.normal(size=3)
    w = rng.normal(size=3)
    g = field_gradient(f, t, R, metric=metric)
    if not math.isfinite(g.value):
        assert metric == "logdet" and np.isnan(g.d_position).all()
        return
    Fp = f.metric(t + step * v, so3_exp(step * w) @ R, metric, "trilinear")
    Fm = f.metric(t - step * v, so3_exp(-step * w) @ R, metric, "trilinear")
    fd = (Fp - Fm) / (2 * step)
    analytic = g.d_position @ v + g.d_rotation @ w
    scale = np.abs(g.d_position).sum() * np.abs(v).max() + np.abs(g.d_rotation).sum() * np.abs(w).max()
    assert abs(analytic - fd) <= 1e-5 * max(scale, 1e-300)


def test_float32_field():
    lm = landmarks(0)
    f32 = InformationField.build(lm, LOWER, UPPER, VOXEL, VIS_Q, kernel="info", sigma=0.5, dtype=np.float32)
    f64 = build("quadratic", "info")
    rng = np.random.default_rng(12)
    t = interior_positions(f64, rng, 10)
    R = random_rotations(rng, 10)
    g32 = field_gradient(f32, t, R, metric="logdet")
    g64 = field_gradient(f64, t, R, metric="logdet")
    assert_close_rel(g32.value, f32.metric(t, R, "logdet", "trilinear"), VALUE_RTOL)
    assert_close_rel(g32.d_position, g64.d_position, 1e-5)
    assert_close_rel(g32.d_rotation, g64.d_rotation, 1e-5)
