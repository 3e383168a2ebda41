"""The information field (issue 2): formulas against independent computations, invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from field import (
    ConeVisibility,
    HarmonicVisibility,
    InformationField,
    PinholeCamera,
    PointCloudInformation,
    QuadraticVisibility,
    metric_of_matrices,
)
from field.rotations import look_at, so3_exp
from field.tolerances import FIELD_VS_POINTCLOUD_RTOL

# Tolerances of this test module (named, in one place).
FD_STEP = 1e-6  # central-difference step of the pose perturbation
FD_RTOL = 1e-6  # finite-difference Jacobian vs analytic information, relative to its max entry
ROUNDING_RTOL = 1e-12  # pure re-summation / algebraic identities
FLOAT32_RTOL = 1e-6  # float32 storage vs float64
HYP = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])

VIS = QuadraticVisibility.from_fov(half_fov=np.pi / 4, boundary_value=0.9, boundary_to_center_ratio=0.9)
ONES = QuadraticVisibility(a2=0.0, a1=0.0, a0=1.0)  # every landmark fully visible


def random_rotations(rng, n):
    return so3_exp(rng.normal(size=(n, 3)) * 2.0)


def rel_err(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(np.max(np.abs(b)), 1e-300)


# --------------------------------------------------------------------------------------------
# Independent references
# --------------------------------------------------------------------------------------------


def se3_left_perturb(xi, R, t):
    """``Exp(xi) T`` with ``xi = [rho, phi]`` (translation first), full SE(3) exponential."""
    rho, phi = xi[:3], xi[3:]
    dR = so3_exp(phi)
    theta = np.linalg.norm(phi)
    K = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
    if theta < 1e-12:
        V = np.eye(3) + 0.5 * K
    else:
        V = np.eye(3) + (1 - np.cos(theta)) / theta**2 * K + (theta - np.sin(theta)) / theta**3 * K @ K
    return dR @ R, dR @ t + V @ rho


def centred_perturb(xi, R, t):
    """``(Exp(phi) R, t + rho)``: the camera turns about its own centre (world-aligned axes)."""
    return so3_exp(xi[3:]) @ R, t + xi[:3]


PERTURB = {"centred": centred_perturb, "global": se3_left_perturb}


def bearing(p, R, t):
    pc = R.T @ (p - t)
    return pc / np.linalg.norm(pc)


def fd_information(p, R, t, sigma, perturbation="centred"):
    """``J^T J / sigma^2`` with ``J`` from central differences of the bearing."""
    J = np.zeros((3, 6))
    perturb = PERTURB[perturbation]
    for k in range(6):
        e = np.zeros(6)
        e[k] = FD_STEP
        Rp, tp = perturb(e, R, t)
        Rm, tm = perturb(-e, R, t)
        J[:, k] = (bearing(p, Rp, tp) - bearing(p, Rm, tm)) / (2 * FD_STEP)
    return J.T @ J / sigma**2


def numpy_information(p, t, sigma, perturbation="centred"):
    """The notes' closed form ``M^T (I - u u^T) M / (sigma^2 n^2)``, written independently:
    ``M = [-I3, [p - t]x]`` (centred) or ``[-I3, [p]x]`` (global)."""
    d = p - t
    n = np.linalg.norm(d)
    u = d / n
    q = d if perturbation == "centred" else p
    P = np.array([[0, -q[2], q[1]], [q[2], 0, -q[0]], [-q[1], q[0], 0]])
    M = np.hstack([-np.eye(3), P])
    return M.T @ (np.eye(3) - np.outer(u, u)) @ M / (sigma**2 * n**2)


def numpy_pointcloud(landmarks, t, R, sigma, weight_fn, perturbation="centred"):
    """Brute-force sum with a numpy weight per landmark."""
    total = np.zeros((6, 6))
    for p in landmarks:  # reference implementation: clarity over speed
        w = weight_fn(p, t, R)
        if w != 0.0:
            total += w * numpy_information(p, t, sigma, perturbation)
    return total


# --------------------------------------------------------------------------------------------
# 1. Per-landmark information
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("perturbation", ["centred", "global"])
def test_per_landmark_information_matches_finite_differences(perturbation):
    rng = np.random.default_rng(1)
    for _ in range(20):
        p = rng.uniform(-3, 3, 3)
        t = rng.uniform(-3, 3, 3)
        R = random_rotations(rng, 1)[0]
        sigma = rng.uniform(0.1, 2.0)
        I_fd = fd_information(p, R, t, sigma, perturbation)
        pc = PointCloudInformation(p[None], sigma=sigma, perturbation=perturbation)
        I = pc.information(t, R, visibility=ONES)
        assert rel_err(I, I_fd) < FD_RTOL
        assert rel_err(I, numpy_information(p, t, sigma, perturbation)) < ROUNDING_RTOL


def test_per_landmark_information_golden():
    # Landmark 2 m straight ahead of a camera at the origin, sigma = 1: tr = (2 + 4 + 4) / 4.
    pc = PointCloudInformation([[0.0, 0.0, 2.0]], sigma=1.0)
    I = pc.information(np.zeros(3), np.eye(3), visibility=ONES)
    expected = np.zeros((6, 6))
    expected[0, 0] = expected[1, 1] = 0.25  # translation across the bearing: 1 / n^2
    expected[3, 3] = expected[4, 4] = 1.0  # rotation about x, y: |p|^2 / n^2
    expected[0, 4] = expected[4, 0] = 0.5  # -[p]x couples x-translation and y-rotation
    expected[1, 3] = expected[3, 1] = -0.5
    np.testing.assert_allclose(I, expected, atol=1e-15)
    assert pc.metric(np.zeros(3), np.eye(3), visibility=ONES, metric="trace") == pytest.approx(2.5, rel=1e-15)


@pytest.mark.parametrize("perturbation", ["centred", "global"])
def test_trace_closed_form(perturbation):
    rng = np.random.default_rng(2)
    p = rng.uniform(-3, 3, (50, 3))
    t = rng.uniform(-3, 3, 3)
    pc = PointCloudInformation(p, sigma=0.7, perturbation=perturbation)
    for i in range(len(p)):
        single = PointCloudInformation(p[i][None], sigma=0.7, perturbation=perturbation)
        n2 = np.sum((p[i] - t) ** 2)
        if perturbation == "global":
            closed = (2 + 2 * p[i] @ p[i] - np.sum(np.cross(p[i], t) ** 2) / n2) / (0.7**2 * n2)
        else:  # the notes' tr(I_i) = (2 / n^2 + 2) / sigma^2
            closed = (2 / n2 + 2) / 0.7**2
        assert single.metric(t, np.eye(3), visibility=ONES) == pytest.approx(closed, rel=1e-12)
        position = 2 / (0.7**2 * n2)  # tr(I_tt), the same in both perturbations
        assert single.metric(t, np.eye(3), visibility=ONES, metric="position_trace") == pytest.approx(position, rel=1e-12)
    for metric in ("trace", "position_trace"):
        assert pc.metric(t, np.eye(3), visibility=ONES, metric=metric) == pytest.approx(
            metric_of_matrices(pc.information(t, np.eye(3), visibility=ONES), metric), rel=ROUNDING_RTOL
        )


# --------------------------------------------------------------------------------------------
# Visibility models
# --------------------------------------------------------------------------------------------


@given(
    half_fov=st.floats(0.05, math.pi - 0.05),
    b=st.floats(0.05, 5.0),
    r=st.floats(0.05, 1.0),
)
@HYP
def test_quadratic_from_fov_defining_properties(half_fov, b, r):
    v = QuadraticVisibility.from_fov(half_fov, b, r)
    assert v(-1.0) == pytest.approx(0.0, abs=1e-9 * b / r)
    assert v(math.cos(half_fov)) == pytest.approx(b, rel=1e-9)
    assert v(1.0) == pytest.approx(b / r, rel=1e-9)


def test_quadratic_from_fov_by_hand():
    # half_fov = 60 deg (cos = 1/2), b = r = 0.9: v(-1)=0, v(1/2)=0.9, v(1)=1.
    # a2 - a1 + a0 = 0 and a2 + a1 + a0 = 1 give a1 = 1/2, a2 + a0 = 1/2;
    # a2/4 + 1/4 + a0 = 0.9 gives a2 = -0.2, a0 = 0.7.
    v = QuadraticVisibility.from_fov(math.pi / 3, 0.9, 0.9)
    np.testing.assert_allclose(v.coefficients, (-0.2, 0.5, 0.7), atol=1e-14)
    # half_fov = 90 deg, b = r = 0.5: v(c) = 0.5 + 0.5 c.
    np.testing.assert_allclose(QuadraticVisibility.from_fov(math.pi / 2, 0.5, 0.5).coefficients, (0, 0.5, 0.5),
                               atol=1e-15)  # fmt: skip
    np.testing.assert_allclose(v(np.array([[-1.0, 0.5], [1.0, 0.0]])), [[0.0, 0.9], [1.0, 0.7]], atol=1e-14)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"half_fov": 0.0}, "half_fov"),
        ({"half_fov": math.pi}, "half_fov"),
        ({"half_fov": -1}, "half_fov"),
        ({"half_fov": float("nan")}, "half_fov"),
        ({"half_fov": 1.0, "boundary_value": 0.0}, "boundary_value"),
        ({"half_fov": 1.0, "boundary_value": -1.0}, "boundary_value"),
        ({"half_fov": 1.0, "boundary_to_center_ratio": 0.0}, "boundary_to_center_ratio"),
        ({"half_fov": 1.0, "boundary_to_center_ratio": 1.5}, "boundary_to_center_ratio"),
        ({"half_fov": 1.0, "boundary_value": float("inf")}, "boundary_value"),
    ],
)
def test_quadratic_from_fov_rejects_impossible_settings(kwargs, name):
    with pytest.raises(ValueError, match=name):
        QuadraticVisibility.from_fov(**kwargs)


def test_exact_visibility_models_against_numpy():
    rng = np.random.default_rng(3)
    lm = rng.uniform(-4, 4, (300, 3))
    cone = ConeVisibility(half_fov=0.6, min_range=0.5, max_range=5.0)
    cam = PinholeCamera(fx=300, fy=310, cx=320, cy=240, width=640, height=480, min_range=0.3, max_range=6.0)
    pc = PointCloudInformation(lm, sigma=0.01)
    t = rng.uniform(-1, 1, (5, 3))
    R = random_rotations(rng, 5)

    def cone_w(p, tq, Rq):
        d = p - tq
        n = np.linalg.norm(d)
        return float(d @ Rq[:, 2] / n >= math.cos(0.6) and 0.5 <= n <= 5.0)

    def pin_w(p, tq, Rq):
        pc_ = Rq.T @ (p - tq)
        n = np.linalg.norm(pc_)
        if pc_[2] <= 0 or not 0.3 <= n <= 6.0:
            return 0.0
        u = 300 * pc_[0] / pc_[2] + 320
        v = 310 * pc_[1] / pc_[2] + 240
        return float(0 <= u < 640 and 0 <= v < 480)

    I_cone = pc.information(t, R, visibility=cone)
    I_pin = pc.information(t, R, visibility=cam)
    for q in range(5):
        np.testing.assert_allclose(I_cone[q], numpy_pointcloud(lm, t[q], R[q], 0.01, cone_w), rtol=1e-10, atol=1e-6)
        np.testing.assert_allclose(I_pin[q], numpy_pointcloud(lm, t[q], R[q], 0.01, pin_w), rtol=1e-10, atol=1e-6)
    assert np.all(pc.metric(t, R, visibility=cone) > 0)


def test_visible_mask_drops_landmarks():
    rng = np.random.default_rng(4)
    lm = rng.uniform(-2, 2, (40, 3))
    pc = PointCloudInformation(lm)
    t = np.array([[3.0, 0, 0], [0, 3.0, 0]])
    R = np.stack([np.eye(3)] * 2)
    mask = rng.random((2, 40)) < 0.5
    I = pc.information(t, R, visibility=ONES, visible_mask=mask)
    for q in range(2):
        ref = PointCloudInformation(lm[mask[q]]).information(t[q], R[q], visibility=ONES)
        np.testing.assert_allclose(I[q], ref, rtol=1e-12)
    with pytest.raises(ValueError, match="visible_mask"):
        pc.information(t, R, visibility=ONES, visible_mask=mask[:, :5])


# --------------------------------------------------------------------------------------------
# 2. Field equals the point cloud at voxel centers
# --------------------------------------------------------------------------------------------


def _scene(seed, n_landmarks=120):
    rng = np.random.default_rng(seed)
    lm = rng.uniform([-1, -1, -1], [3, 3, 2], (n_landmarks, 3))
    return rng, lm


@pytest.mark.parametrize("kernel", ["trace", "info"])
@pytest.mark.parametrize("vis", [VIS, HarmonicVisibility.fit_cone(np.pi / 4, degree=5)], ids=["quadratic", "harmonic5"])
def test_field_equals_pointcloud_at_voxel_centers(kernel, vis):
    rng, lm = _scene(5)
    f = InformationField.build(lm, (0, 0, 0), (2, 2, 1), 0.25, vis, kernel=kernel, sigma=0.3, min_range=0.2,
                               max_range=2.5)  # fmt: skip
    centers = f.voxel_centers
    R = random_rotations(rng, len(centers))
    pc = PointCloudInformation(lm, sigma=0.3)
    tr_pc = pc.metric(centers, R, visibility=vis, min_range=0.2, max_range=2.5)
    assert rel_err(f.metric(centers, R, "trace"), tr_pc) < FIELD_VS_POINTCLOUD_RTOL
    if kernel == "info":
        I_pc = pc.information(centers, R, visibility=vis, min_range=0.2, max_range=2.5)
        assert rel_err(f.information(centers, R), I_pc) < FIELD_VS_POINTCLOUD_RTOL
        for name in ("logdet", "min_eig", "det"):
            np.testing.assert_allclose(
                f.metric(centers, R, name), metric_of_matrices(I_pc, name), rtol=1e-7, atol=1e-9 * np.abs(I_pc).max()
            )


@given(seed=st.integers(0, 2**31), n=st.integers(1, 60), vs=st.floats(0.2, 0.7), kernel=st.sampled_from(["trace", "info"]))
@HYP
def test_property_field_equals_pointcloud(seed, n, vs, kernel):
    rng, lm = _scene(seed, n)
    f = InformationField.build(lm, (0, 0, 0), (1.5, 1.0, 1.2), vs, VIS, kernel=kernel, sigma=1.0)
    centers = f.voxel_centers
    R = random_rotations(rng, len(centers))
    pc = PointCloudInformation(lm)
    ref = pc.information(centers, R, visibility=VIS) if kernel == "info" else pc.metric(centers, R, visibility=VIS)
    got = f.information(centers, R) if kernel == "info" else f.metric(centers, R)
    assert rel_err(got, ref) < FIELD_VS_POINTCLOUD_RTOL


def test_metrics_match_numpy():
    rng, lm = _scene(6)
    f = InformationField.build(lm, (0, 0, 0), (2, 2, 1), 0.5, VIS, kernel="info")
    t = rng.uniform(0, [2, 2, 1], (200, 3))
    R = random_rotations(rng, 200)
    I = f.information(t, R, interpolation="trilinear")
    eig = np.linalg.eigvalsh(I)
    np.testing.assert_allclose(f.metric(t, R, "trace", "trilinear"), np.trace(I, axis1=1, axis2=2), rtol=1e-12)
    np.testing.assert_allclose(f.metric(t, R, "min_eig", "trilinear"), eig[:, 0], rtol=1e-8, atol=1e-12 * eig.max())
    np.testing.assert_allclose(f.metric(t, R, "det", "trilinear"), np.linalg.det(I), rtol=1e-8)
    sign, logdet = np.linalg.slogdet(I)
    ld = f.metric(t, R, "logdet", "trilinear")
    pd = eig[:, 0] > 1e-9 * eig[:, -1]
    np.testing.assert_allclose(ld[pd], logdet[pd], rtol=1e-9)
    assert np.all(np.isneginf(ld[~pd])) and not np.isnan(ld).any()


# --------------------------------------------------------------------------------------------
# 3. Trace kernel equals the trace of the info kernel; roll invariance
# --------------------------------------------------------------------------------------------


@given(seed=st.integers(0, 2**31), roll=st.floats(-math.pi, math.pi), interp=st.sampled_from(["nearest", "trilinear"]))
@HYP
@pytest.mark.slow
def test_property_trace_kernel_and_roll(seed, roll, interp):
    rng, lm = _scene(seed, 40)
    ft = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.34, VIS, kernel="trace")
    fi = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.34, VIS, kernel="info")
    t = rng.uniform(0, 1, (30, 3))
    R = random_rotations(rng, 30)
    tr_i = np.trace(fi.information(t, R, interpolation=interp), axis1=1, axis2=2)
    assert rel_err(ft.metric(t, R, "trace", interp), tr_i) < ROUNDING_RTOL * 100
    R_roll = R @ so3_exp(np.array([0.0, 0.0, roll]))  # roll about the camera's own optical axis
    np.testing.assert_allclose(R_roll[:, :, 2], R[:, :, 2], atol=1e-12)
    assert rel_err(fi.information(t, R_roll, interpolation=interp), fi.information(t, R, interpolation=interp)) < 1e-11
    assert rel_err(ft.metric(t, R_roll, "trace", interp), ft.metric(t, R, "trace", interp)) < 1e-11


# --------------------------------------------------------------------------------------------
# 4. add / remove landmarks; batch equals incremental
# --------------------------------------------------------------------------------------------


@given(seed=st.integers(0, 2**31), kernel=st.sampled_from(["trace", "info"]), k=st.integers(1, 20))
@HYP
@pytest.mark.slow
def test_property_add_remove_and_incremental(seed, kernel, k):
    rng, lm = _scene(seed, 50)
    extra = rng.uniform(-1, 3, (k, 3))
    f = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.34, VIS, kernel=kernel)
    original = f.kernel_data.copy()
    scale = np.abs(original).max()
    f.add_landmarks(extra)
    assert f.landmarks.shape[0] == 50 + k
    assert np.abs(f.kernel_data - original).max() > 0
    f.remove_landmarks(extra[::-1])
    assert np.abs(f.kernel_data - original).max() <= 1e-12 * scale
    np.testing.assert_array_equal(f.landmarks, lm)
    # Batch build equals incremental build.
    g = InformationField.build(lm[:10], (0, 0, 0), (1, 1, 1), 0.34, VIS, kernel=kernel)
    g.add_landmarks(lm[10:30])
    g.add_landmarks(lm[30:])
    assert np.abs(g.kernel_data - original).max() <= 1e-12 * scale


def test_remove_unknown_landmark_raises():
    _, lm = _scene(7, 10)
    f = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.5, VIS)
    with pytest.raises(ValueError, match=r"points\[1\]"):
        f.remove_landmarks([lm[0], lm[0] + 0.1])
    f.add_landmarks(lm[:1])  # duplicate landmark: may be removed twice, not three times
    f.remove_landmarks(np.stack([lm[0], lm[0]]))
    with pytest.raises(ValueError, match="points"):
        f.remove_landmarks(lm[:1])


# --------------------------------------------------------------------------------------------
# 5. Interpolation
# --------------------------------------------------------------------------------------------


@given(seed=st.integers(0, 2**31), kernel=st.sampled_from(["trace", "info"]))
@HYP
def test_property_trilinear_equals_nearest_at_centers_and_is_continuous(seed, kernel):
    rng, lm = _scene(seed, 30)
    f = InformationField.build(lm, (0, 0, 0), (1.2, 0.8, 0.8), 0.4, VIS, kernel=kernel)
    c = f.voxel_centers
    R = random_rotations(rng, len(c))
    metric = "trace" if kernel == "trace" else "logdet"
    np.testing.assert_allclose(f.metric(c, R, metric, "trilinear"), f.metric(c, R, metric, "nearest"), rtol=1e-12)
    # Continuity: on both sides of every interior voxel face the values agree to O(eps).
    eps = 1e-9
    R1 = random_rotations(rng, 1)[0]
    faces = np.array([[0.4, 0.3, 0.5], [0.8, 0.55, 0.2], [0.6, 0.4, 0.4]])
    for axis in range(3):
        for face in faces:
            a, b = face.copy(), face.copy()
            a[axis] -= eps
            b[axis] += eps
            va = f.metric(a, R1, "trace", "trilinear")
            vb = f.metric(b, R1, "trace", "trilinear")
            assert abs(va - vb) <= 1e-6 * max(abs(va), 1e-12)
    # Nearest is piecewise constant and jumps at faces; trilinear is linear between centers.
    x0, x1 = c[0], c[1]  # neighbours along z
    mid = 0.5 * (x0 + x1)
    vm = f.metric(mid, R1, "trace", "trilinear")
    assert vm == pytest.approx(0.5 * (f.metric(x0, R1, "trace") + f.metric(x1, R1, "trace")), rel=1e-12)


# --------------------------------------------------------------------------------------------
# 6. Storage and persistence
# --------------------------------------------------------------------------------------------


def test_storage_sizes():
    _, lm = _scene(8, 20)
    ft = InformationField.build(lm, (0, 0, 0), (5, 5, 3), 0.5, VIS, kernel="trace")
    fi = InformationField.build(lm, (0, 0, 0), (5, 5, 3), 0.5, VIS, kernel="info")
    assert ft.shape == (10, 10, 6) and ft.n_voxels == 600
    assert ft.numbers_per_voxel == 10 and fi.numbers_per_voxel == 210
    assert ft.nbytes == 600 * 10 * 8 and fi.nbytes == 600 * 210 * 8
    h = HarmonicVisibility.fit_cone(np.pi / 4, degree=4)
    fh = InformationField.build(lm, (0, 0, 0), (5, 5, 3), 0.5, h, kernel="info")
    assert fh.numbers_per_voxel == 25 * 21
    assert ft.voxel_centers.shape == (600, 3)
    np.testing.assert_allclose(ft.voxel_centers[0], [0.25, 0.25, 0.25])
    np.testing.assert_allclose(ft.voxel_centers[1], [0.25, 0.25, 0.75])  # z fastest
    # Requested upper rounded up to whole voxels.
    g = InformationField.build(lm, (0, 0, 0), (1.1, 1, 1), 0.5, VIS)
    assert g.shape == (3, 2, 2) and np.allclose(g.upper, [1.5, 1, 1])


@pytest.mark.parametrize("kernel", ["trace", "info"])
@pytest.mark.parametrize("vis", [VIS, HarmonicVisibility.fit_cone(1.0, degree=3)], ids=["quadratic", "harmonic"])
def test_save_load_round_trip(tmp_path, kernel, vis):
    rng, lm = _scene(9, 30)
    f = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.34, vis, kernel=kernel, sigma=0.2, min_range=0.1,
                               max_range=3.0)  # fmt: skip
    path = tmp_path / "f.npz"
    f.save(path)
    g = InformationField.load(path)
    np.testing.assert_array_equal(g.kernel_data, f.kernel_data)
    np.testing.assert_array_equal(g.landmarks, f.landmarks)
    assert (g.shape, g.kernel, g.visibility, g.sigma, g.min_range, g.max_range) == (
        f.shape, f.kernel, f.visibility, f.sigma, f.min_range, f.max_range)  # fmt: skip
    t = rng.uniform(0, 1, (20, 3))
    R = random_rotations(rng, 20)
    np.testing.assert_array_equal(g.metric(t, R, "trace", "trilinear"), f.metric(t, R, "trace", "trilinear"))
    assert not list(tmp_path.glob(".field-*")), "temp file left behind"


def test_load_rejects_other_files(tmp_path):
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="path"):
        InformationField.load(tmp_path / "x.npz")


def test_float32_storage():
    rng, lm = _scene(10, 60)
    f64 = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.25, VIS, kernel="info")
    f32 = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.25, VIS, kernel="info", dtype=np.float32)
    assert f32.nbytes * 2 == f64.nbytes and f32.dtype == np.float32
    t = rng.uniform(0, 1, (100, 3))
    R = random_rotations(rng, 100)
    assert rel_err(f32.metric(t, R, "trace", "trilinear"), f64.metric(t, R, "trace", "trilinear")) < FLOAT32_RTOL
    assert rel_err(f32.information(t, R), f64.information(t, R)) < FLOAT32_RTOL


# --------------------------------------------------------------------------------------------
# 7. Metric errors and singular matrices
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("metric", ["det", "logdet", "min_eig"])
def test_trace_field_rejects_matrix_metrics(metric):
    _, lm = _scene(11, 10)
    f = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.5, VIS, kernel="trace")
    with pytest.raises(ValueError, match="needs the full information"):
        f.metric(np.full(3, 0.5), np.eye(3), metric=metric)
    with pytest.raises(ValueError, match="info"):
        f.information(np.full(3, 0.5), np.eye(3))


def test_unknown_metric():
    _, lm = _scene(11, 10)
    f = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.5, VIS, kernel="info")
    with pytest.raises(ValueError, match="metric: unknown metric 'volume'"):
        f.metric(np.full(3, 0.5), np.eye(3), metric="volume")


def test_logdet_singular_is_minus_inf():
    # One landmark gives rank-2 information: logdet -inf, det ~ 0, min_eig ~ 0, never NaN.
    f = InformationField.build([[0.5, 0.5, 3.0]], (0, 0, 0), (1, 1, 1), 0.5, ONES, kernel="info")
    c = f.voxel_centers
    R = np.broadcast_to(np.eye(3), (len(c), 3, 3))
    ld = f.metric(c, R, "logdet")
    assert np.all(np.isneginf(ld))
    assert np.all(np.abs(f.metric(c, R, "det")) < 1e-12)
    assert np.all(np.abs(f.metric(c, R, "min_eig")) < 1e-12)
    assert np.isneginf(metric_of_matrices(np.zeros((6, 6)), "logdet"))
    assert metric_of_matrices(np.diag([1.0, 2, 3, 4, 5, 6]), "logdet") == pytest.approx(math.log(720))
    assert np.isneginf(metric_of_matrices(np.diag([1.0, 2, 3, 4, 5, -6]), "logdet"))


# --------------------------------------------------------------------------------------------
# 8. Bad input
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_field():
    _, lm = _scene(12, 10)
    return InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.5, VIS, kernel="info")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"landmarks": np.zeros((0, 3))}, "landmarks: is empty"),
        ({"landmarks": np.zeros((4, 2))}, r"landmarks: expected shape \(M, 3\)"),
        ({"landmarks": [[0, 0, np.nan]]}, r"landmarks\[0\]: is not finite"),
        ({"voxel_size": 0.0}, "voxel_size"),
        ({"voxel_size": -1.0}, "voxel_size"),
        ({"lower": (0, 0, 1)}, "upper: must exceed lower"),
        ({"upper": (1, 1)}, "upper: expected 3 numbers"),
        ({"kernel": "full"}, "kernel"),
        ({"sigma": 0.0}, "sigma"),
        ({"min_range": -1.0}, "min_range"),
        ({"max_range": 0.0}, "max_range"),
        ({"visibility": ConeVisibility(half_fov=1.0)}, "visibility: must be a separable model"),
        ({"dtype": np.int32}, "dtype"),
    ],
)
def test_build_bad_input(kwargs, match):
    args = {"landmarks": [[0.0, 0.0, 2.0]], "lower": (0, 0, 0), "upper": (1, 1, 1), "voxel_size": 0.5,
            "visibility": VIS}  # fmt: skip
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        InformationField.build(**args)


def test_query_bad_input(small_field):
    f = small_field
    t = np.full((2, 3), 0.5)
    R = np.stack([np.eye(3)] * 2)
    with pytest.raises(ValueError, match=r"positions: expected shape \(N, 3\)"):
        f.metric(np.zeros((2, 2)), R)
    with pytest.raises(ValueError, match=r"rotations: expected shape \(2, 3, 3\)"):
        f.metric(t, R[:1])
    bad = t.copy()
    bad[1, 2] = np.inf
    with pytest.raises(ValueError, match=r"positions\[1\]: is not finite"):
        f.metric(bad, R)
    Rb = R.copy()
    Rb[1] *= 1.01
    with pytest.raises(ValueError, match=r"rotations\[1\]: is not a rotation matrix"):
        f.metric(t, Rb)
    with pytest.raises(ValueError, match="rotations: is not a rotation matrix"):
        f.metric(t[0], np.diag([1.0, 1.0, -1.0]))  # reflection
    with pytest.raises(ValueError, match="interpolation"):
        f.metric(t, R, interpolation="cubic")
    with pytest.raises(ValueError, match="outside"):
        f.metric(t, R, outside="ignore")


def test_outside_policies(small_field):
    f = small_field
    t = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]])
    R = np.stack([np.eye(3)] * 2)
    with pytest.raises(ValueError, match=r"positions\[1\]: \[1.5, 0.5, 0.5\] lies outside the field"):
        f.metric(t, R)
    nan = f.metric(t, R, outside="nan")
    assert np.isfinite(nan[0]) and np.isnan(nan[1])
    assert np.isnan(f.information(t, R, outside="nan")[1]).all()
    clip = f.metric(t, R, outside="clip")
    assert clip[1] == f.metric([1.0, 0.5, 0.5], np.eye(3))
    # The boundary itself is inside.
    assert np.isfinite(f.metric(f.upper, np.eye(3)))


def test_single_pose_shapes(small_field):
    f = small_field
    assert isinstance(f.metric([0.5, 0.5, 0.5], np.eye(3)), float)
    assert f.information([0.5, 0.5, 0.5], np.eye(3)).shape == (6, 6)
    assert f.metric(np.full((4, 3), 0.5), np.stack([np.eye(3)] * 4)).shape == (4,)


def test_field_owns_its_visibility():
    """Two fields with different models coexist: no global or class-level visibility state."""
    _, lm = _scene(13, 30)
    a = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.5, VIS)
    vis_b = QuadraticVisibility.from_fov(np.pi / 6, 0.5, 0.5)
    b = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.5, vis_b)
    R = look_at([1.0, 0.3, 0.2])
    va = a.metric([0.5, 0.5, 0.5], R)
    b.metric([0.5, 0.5, 0.5], R)
    assert a.metric([0.5, 0.5, 0.5], R) == va
    assert a.visibility is VIS and b.visibility is vis_b


# --------------------------------------------------------------------------------------------
# Parallel kernels and their serial twins (batches above and below PARALLEL_MIN_BATCH)
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_parallel_and_serial_kernels_agree():
    from field.kernels import PARALLEL_MIN_BATCH

    rng, lm = _scene(21, 150)
    n = PARALLEL_MIN_BATCH + 37
    t = rng.uniform(0, [2, 2, 1], (n, 3))
    R = random_rotations(rng, n)
    fi = InformationField.build(lm, (0, 0, 0), (2, 2, 1), 0.25, VIS, kernel="info")
    ft = InformationField.build(lm, (0, 0, 0), (2, 2, 1), 0.25, VIS, kernel="trace")
    pc = PointCloudInformation(lm, sigma=0.5)
    cone = ConeVisibility(half_fov=0.8, max_range=2.5)
    cam = PinholeCamera(fx=300, fy=300, cx=320, cy=240, width=640, height=480)
    mask = rng.random((n, len(lm))) < 0.7
    for interp in ("nearest", "trilinear"):
        big = ft.metric(t, R, "trace", interp)
        small = np.concatenate([ft.metric(t[i : i + 100], R[i : i + 100], "trace", interp) for i in range(0, n, 100)])
        np.testing.assert_allclose(big, small, rtol=1e-13)
        bigi = fi.metric(t, R, "logdet", interp)
        smalli = np.concatenate([fi.metric(t[i : i + 100], R[i : i + 100], "logdet", interp) for i in range(0, n, 100)])
        np.testing.assert_allclose(bigi, smalli, rtol=1e-12)
    for vis in (cone, cam, VIS):
        tr = pc.metric(t, R, visibility=vis, visible_mask=mask)  # branch-free trace kernel
        tr_info = np.trace(pc.information(t, R, visibility=vis, visible_mask=mask), axis1=1, axis2=2)
        np.testing.assert_allclose(tr, tr_info, rtol=1e-11, atol=1e-12 * np.abs(tr_info).max())
        tr_small = pc.metric(t[:50], R[:50], visibility=vis, visible_mask=mask[:50])
        np.testing.assert_allclose(tr[:50], tr_small, rtol=1e-13)


@given(seed=st.integers(0, 2**31), max_range=st.floats(0.2, 3.0), kernel=st.sampled_from(["trace", "info"]))
@HYP
@pytest.mark.slow
def test_property_max_range_buckets_match_pointcloud(seed, max_range, kernel):
    """Range culling by landmark buckets never drops a landmark in range (nor keeps one outside)."""
    rng = np.random.default_rng(seed)
    lm = rng.uniform([-0.5, -0.5, -0.5], [3.5, 2.5, 1.5], (80, 3))
    f = InformationField.build(lm, (0, 0, 0), (3, 2, 1), 0.25, VIS, kernel=kernel, max_range=max_range)
    c = f.voxel_centers
    R = random_rotations(rng, len(c))
    pc = PointCloudInformation(lm)
    ref = pc.metric(c, R, visibility=VIS, max_range=max_range)
    got = f.metric(c, R, "trace")
    assert np.abs(got - ref).max() <= FIELD_VS_POINTCLOUD_RTOL * max(np.abs(ref).max(), 1e-300)
    extra = rng.uniform(-0.5, 3.5, (5, 3))
    before = f.kernel_data.copy()
    f.add_landmarks(extra)
    f.remove_landmarks(extra)
    assert np.abs(f.kernel_data - before).max() <= 1e-12 * max(np.abs(before).max(), 1e-300)


@pytest.mark.parametrize("max_range", [None, 1.5])
def test_quadratic_info_kernel_equals_generic_moments_kernel(max_range):
    """The unrolled 85-monomial quadratic info kernel equals the generic 16-moment kernel."""
    from field import kernels
    from field._k_build import NO_MASK
    from field.field import landmark_buckets

    rng = np.random.default_rng(31)
    pts = rng.uniform(-1, 4, (700, 3))
    centers = rng.uniform(0, 3, (300, 3))
    lm, _, buckets, nrm = landmark_buckets(pts, max_range)
    r2 = np.inf if max_range is None else max_range**2
    for centred in (True, False):
        a = np.zeros((300, 10, 21))
        b = np.zeros((300, 10, 21))
        kernels.accumulate_info(a, centers, lm, 1.0, 3.0, centred, 0.04, r2, 0, 2, *buckets, nrm, False, *NO_MASK)
        kernels.accumulate_info_quadratic(b, centers, lm, 1.0, 3.0, centred, 0.04, r2, *buckets, nrm, False, *NO_MASK)
        assert np.abs(a - b).max() <= ROUNDING_RTOL * 100 * np.abs(a).max()


@pytest.mark.parametrize("kernel, vis", [("trace", VIS), ("info", VIS), ("trace", HarmonicVisibility.fit_cone(0.8, 4)),
                                         ("info", HarmonicVisibility.fit_cone(0.8, 3))])  # fmt: skip
@pytest.mark.slow
def test_unchecked_metric_function_equals_metric_with_clip(kernel, vis):
    from field.kernels import PARALLEL_MIN_BATCH

    rng, lm = _scene(41, 60)
    f = InformationField.build(lm, (0, 0, 0), (2, 2, 1), 0.25, vis, kernel=kernel)
    metrics = ["trace"] if kernel == "trace" else ["trace", "logdet", "min_eig", "det"]
    for n in (7, PARALLEL_MIN_BATCH + 5):  # serial twin and parallel kernel
        t = rng.uniform(-0.5, [2.5, 2.5, 1.5], (n, 3))  # some positions outside the box
        R = random_rotations(rng, n)
        for metric in metrics:
            for interp in ("nearest", "trilinear"):
                fn = f.unchecked_metric_function(metric, interp)
                ref = f.metric(t, R, metric, interp, outside="clip")
                scale = np.abs(ref[np.isfinite(ref)]).max()
                np.testing.assert_allclose(fn(t, R), ref, rtol=1e-12, atol=1e-12 * scale)
    with pytest.raises(ValueError, match="interpolation"):
        f.unchecked_metric_function("trace", "cubic")
    if kernel == "trace":
        with pytest.raises(ValueError, match="needs the full information"):
            f.unchecked_metric_function("logdet")
