"""Camera-centred information (issue 12): independent computations, the global form through
``A``, and invariance of every metric, best view and gradient under rigid motions of the world."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from field import (
    METRICS,
    HarmonicVisibility,
    InformationField,
    PointCloudInformation,
    QuadraticVisibility,
    best_view,
    best_yaw,
    field_gradient,
    global_to_centred,
    metric_of_matrices,
)
from field.rotations import look_at, so3_exp

# Tolerances of this module (named, in one place).
INDEPENDENT_RTOL = 1e-9  # the bar: field / point cloud vs an independent computation
INVARIANCE_RTOL = 1e-9  # metrics of a rigidly moved world (relative to the largest value)
ROUNDING_RTOL = 1e-12  # algebraic identities (congruence by A)
AXIS_ATOL = 1e-6  # best-view directions of the moved world
HYP = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])

VIS = QuadraticVisibility.from_fov(half_fov=np.pi / 4, boundary_value=0.9, boundary_to_center_ratio=0.9)
HARM = HarmonicVisibility.fit_cone(0.8, 4)
SIGMA = 0.01


def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def jacobian_information(p, t, R, sigma):
    """``J^T J / sigma^2`` from the bearing Jacobian ``J = (1/n)(I - f f^T) R^T [-I3, [p - t]x]``.

    Written from the notes' formula with the camera's rotation in it (the result must not
    depend on it): an independent computation of the centred information.
    """
    d = p - t
    n = np.linalg.norm(d)
    f = R.T @ d / n
    J = (np.eye(3) - np.outer(f, f)) @ R.T @ np.hstack([-np.eye(3), skew(d)]) / n
    return J.T @ J / sigma**2


def independent_sum(landmarks, t, R, vis, sigma, max_range=np.inf, normals=None):
    """Brute-force ``sum_i v(z . u_i) I_i`` (numpy, a loop over landmarks for clarity)."""
    total = np.zeros((6, 6))
    z = R[:, 2]
    for i, p in enumerate(landmarks):
        d = p - t
        n = np.linalg.norm(d)
        if n > max_range:
            continue
        if normals is not None and normals[i] @ (t - p) <= 0.0:
            continue
        c = z @ d / n
        total += vis(c) * jacobian_information(p, t, R, sigma)
    return total


def independent_metric(info, metric):
    """Metrics by numpy linear algebra (eigenvalues, explicit Schur complement and inverse)."""
    if metric == "trace":
        return np.trace(info)
    if metric == "position_trace":
        return np.trace(info[:3, :3])
    if metric == "det":
        return np.linalg.det(info)
    if metric == "logdet":  # -inf unless positive definite
        return np.linalg.slogdet(info)[1] if np.linalg.eigvalsh(info)[0] > 0 else -np.inf
    if metric == "min_eig":
        return np.linalg.eigvalsh(info)[0]
    if np.linalg.eigvalsh(info[3:, 3:])[0] <= 0:
        return 0.0  # rotation block not positive definite: no position marginal
    S = info[:3, :3] - info[:3, 3:] @ np.linalg.solve(info[3:, 3:], info[3:, :3])
    if metric == "position_marginal":
        return np.trace(S)
    return 1.0 / np.trace(np.linalg.inv(S)) if np.linalg.eigvalsh(S)[0] > 0 else 0.0  # position_crb


def scene(seed, n=150, lo=(0.0, 0.0, 0.0), hi=(3.0, 2.0, 1.5)):
    rng = np.random.default_rng(seed)
    return rng, rng.uniform(np.array(lo) - 1.0, np.array(hi) + 1.0, (n, 3))


def rel(a, b):
    """Largest difference relative to the largest finite |b|; equal infinities count as equal."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    same = a == b
    if not np.all(np.isfinite(a) | same) or not np.all(np.isfinite(b) | same):
        return np.inf
    diff = np.abs(np.where(same, 0.0, a) - np.where(same, 0.0, b))
    scale = np.max(np.abs(np.where(np.isfinite(b), b, 0.0)))
    return float(np.max(diff) / max(scale, 1e-300))


# --------------------------------------------------------------------------------------------
# 1. The default is camera-centred: field and point cloud equal an independent computation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("vis", [VIS, HARM], ids=["quadratic", "harmonic"])
@pytest.mark.parametrize("cull", [False, True])
def test_field_and_pointcloud_equal_independent_centred_information(vis, cull):
    rng, lm = scene(1, 80)
    normals = None
    if cull:
        normals = rng.normal(size=lm.shape)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    lo, hi = (0.0, 0.0, 0.0), (3.0, 2.0, 1.5)
    info = InformationField.build(lm, lo, hi, 0.5, vis, kernel="info", sigma=SIGMA, max_range=2.5, normals=normals)
    trace = InformationField.build(lm, lo, hi, 0.5, vis, kernel="trace", sigma=SIGMA, max_range=2.5, normals=normals)
    pos = InformationField.build(lm, lo, hi, 0.5, vis, kernel="position_trace", sigma=SIGMA, max_range=2.5,
                                 normals=normals)  # fmt: skip
    assert info.perturbation == trace.perturbation == "centred"
    pc = PointCloudInformation(lm, sigma=SIGMA, normals=normals)
    centers = info.voxel_centers[rng.choice(info.n_voxels, 12, replace=False)]
    R = look_at(rng.normal(size=(12, 3)))
    vfun = np.vectorize(lambda c: float(vis.power_coefficients @ c ** np.arange(len(vis.power_coefficients))))
    ref = np.stack([independent_sum(lm, centers[q], R[q], vfun, SIGMA, 2.5, normals) for q in range(12)])
    assert rel(info.information(centers, R), ref) < INDEPENDENT_RTOL
    assert rel(pc.information(centers, R, vis, max_range=2.5), ref) < INDEPENDENT_RTOL
    for m in METRICS:
        exp = np.array([independent_metric(r, m) for r in ref])
        assert rel(info.metric(centers, R, m), exp) < INDEPENDENT_RTOL, m
        assert rel(pc.metric(centers, R, vis, m, max_range=2.5), exp) < INDEPENDENT_RTOL, m
    assert rel(trace.metric(centers, R), np.trace(ref, axis1=1, axis2=2)) < INDEPENDENT_RTOL
    assert rel(pos.metric(centers, R), np.trace(ref[:, :3, :3], axis1=1, axis2=2)) < INDEPENDENT_RTOL


def test_centred_trace_closed_form_golden():
    # The notes: tr(I_i) = (2 / n^2 + 2) / sigma^2, whatever the origin; tr(I_tt) = 2 / (sigma^2 n^2).
    ones = QuadraticVisibility(a2=0.0, a1=0.0, a0=1.0)
    for t in (np.zeros(3), np.array([100.0, 50.0, 0.0])):
        pc = PointCloudInformation([t + [0.0, 0.0, 2.0]], sigma=0.5)
        assert pc.metric(t, np.eye(3), ones, "trace") == pytest.approx((2 / 4 + 2) / 0.25, rel=1e-14)
        assert pc.metric(t, np.eye(3), ones, "position_trace") == pytest.approx(2 / (4 * 0.25), rel=1e-14)


def test_add_remove_and_float32_keep_the_centred_form():
    rng, lm = scene(2, 60)
    f = InformationField.build(lm[:40], (0, 0, 0), (3, 2, 1.5), 0.5, VIS, kernel="info", sigma=SIGMA)
    f.add_landmarks(lm[40:])
    full = InformationField.build(lm, (0, 0, 0), (3, 2, 1.5), 0.5, VIS, kernel="info", sigma=SIGMA)
    assert rel(f.kernel_data, full.kernel_data) < ROUNDING_RTOL * 100
    f.remove_landmarks(lm[40:])
    part = InformationField.build(lm[:40], (0, 0, 0), (3, 2, 1.5), 0.5, VIS, kernel="info", sigma=SIGMA)
    assert rel(f.kernel_data, part.kernel_data) < ROUNDING_RTOL * 100


# --------------------------------------------------------------------------------------------
# 2. The paper's global form, an explicit option, through A = [[I3, [t]x], [0, I3]]
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kernel", ["info", "trace"])
def test_global_option_is_the_congruence_of_the_centred_form(kernel):
    rng, lm = scene(3, 70)
    kw = dict(lower=(0, 0, 0), upper=(3, 2, 1.5), voxel_size=0.5, visibility=VIS, sigma=SIGMA)
    fc = InformationField.build(lm, kernel="info", **kw)
    fg = InformationField.build(lm, kernel=kernel, perturbation="global", **kw)
    assert fg.perturbation == "global"
    centers = fc.voxel_centers[:20]
    R = look_at(rng.normal(size=(20, 3)))
    pcg = PointCloudInformation(lm, sigma=SIGMA, perturbation="global")
    Ig = pcg.information(centers, R, VIS)
    # the global point cloud equals the paper's M = [-I3, [p]x] directly
    for q in (0, 7):
        ref = sum(VIS.power_coefficients @ ((R[q][:, 2] @ (p - centers[q]) / np.linalg.norm(p - centers[q]))
                                            ** np.arange(3)) * _global_info(p, centers[q], SIGMA) for p in lm)
        assert rel(Ig[q], ref) < INDEPENDENT_RTOL
    assert rel(global_to_centred(Ig, centers), fc.information(centers, R)) < ROUNDING_RTOL * 1e3
    if kernel == "info":
        assert rel(global_to_centred(fg.information(centers, R), centers), fc.information(centers, R)) < 1e-11
    else:
        assert rel(fg.metric(centers, R), np.trace(Ig, axis1=1, axis2=2)) < INDEPENDENT_RTOL
    # det / logdet agree (det A = 1); trace does not
    assert rel(metric_of_matrices(Ig, "logdet"), fc.metric(centers, R, "logdet")) < 1e-9
    assert rel(metric_of_matrices(Ig, "trace"), fc.metric(centers, R, "trace")) > 1e-3


def _global_info(p, t, sigma):
    d = p - t
    n = np.linalg.norm(d)
    u = d / n
    M = np.hstack([-np.eye(3), skew(p)])
    return M.T @ (np.eye(3) - np.outer(u, u)) @ M / (sigma**2 * n**2)


def test_global_trace_depends_on_the_origin_and_centred_does_not():
    """The issue's finding, pinned: translating the world changes the global trace (and can flip
    the best of four headings); the centred trace does not move."""
    rng, lm = scene(4, 200, hi=(5.0, 5.0, 3.0))
    t = np.tile([1.0, 1.0, 1.5], (4, 1))
    yaws = np.radians([0.0, 90.0, 180.0, 270.0])
    R = look_at(np.stack([np.cos(yaws), np.sin(yaws), np.zeros(4)], axis=1))
    shift = np.array([-2.5, -2.5, -1.5])  # origin at the room's centre instead of its corner
    for pert, moves in (("centred", False), ("global", True)):
        a = PointCloudInformation(lm, sigma=SIGMA, perturbation=pert).metric(t, R, VIS, "trace")
        b = PointCloudInformation(lm + shift, sigma=SIGMA, perturbation=pert).metric(t + shift, R, VIS, "trace")
        assert (rel(a, b) > 1e-3) == moves, pert


# --------------------------------------------------------------------------------------------
# 3. Invariance under rigid motions (hypothesis)
# --------------------------------------------------------------------------------------------


def _rotation(rv):
    return so3_exp(np.asarray(rv, dtype=float))


vec3 = st.tuples(*[st.floats(-200.0, 200.0, allow_nan=False)] * 3)
rotvec = st.tuples(*[st.floats(-3.0, 3.0, allow_nan=False)] * 3)


@HYP
@given(seed=st.integers(0, 2**16), s=vec3, rv=rotvec)
def test_pointcloud_metrics_invariant_under_rigid_motion(seed, s, rv):
    rng, lm = scene(seed, 60)
    Q, s = _rotation(rv), np.asarray(s)
    t = rng.uniform(0, 2, (8, 3))
    R = look_at(rng.normal(size=(8, 3)))
    a = PointCloudInformation(lm, sigma=SIGMA)
    b = PointCloudInformation(lm @ Q.T + s, sigma=SIGMA)
    Ia = a.information(t, R, VIS)
    Ib = b.information(t @ Q.T + s, Q @ R, VIS)
    B = np.kron(np.eye(2), Q)
    assert rel(Ib, B @ Ia @ B.T) < INVARIANCE_RTOL
    for m in METRICS:
        va, vb = a.metric(t, R, VIS, m), b.metric(t @ Q.T + s, Q @ R, VIS, m)
        assert rel(vb, va) < INVARIANCE_RTOL, m


def _rot90(k):
    c, si = [1, 0, -1, 0][k % 4], [0, 1, 0, -1][k % 4]
    return np.array([[c, -si, 0.0], [si, c, 0.0], [0.0, 0.0, 1.0]])


def _moved_fields(seed, k, s, kernel, vis):
    """A field and the same world rotated by k * 90 deg about z and translated by s (the box too)."""
    rng, lm = scene(seed, 90)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([3.0, 2.0, 1.5])
    Q = _rot90(k)
    corners = np.stack([lo, hi]) @ Q.T + s
    f = InformationField.build(lm, lo, hi, 0.5, vis, kernel=kernel, sigma=SIGMA, max_range=2.0)
    g = InformationField.build(lm @ Q.T + s, corners.min(0), corners.max(0), 0.5, vis, kernel=kernel, sigma=SIGMA,
                               max_range=2.0)  # fmt: skip
    return rng, f, g, Q


@HYP
@given(seed=st.integers(0, 2**16), k=st.integers(0, 3), s=vec3,
       kernel=st.sampled_from(["trace", "position_trace", "info"]))  # fmt: skip
def test_field_metrics_invariant_under_translation_and_quarter_turns(seed, k, s, kernel):
    rng, f, g, Q = _moved_fields(seed, k, np.asarray(s), kernel, VIS)
    # arbitrary positions inside the box (trilinear), not only voxel centres: the grid moves along
    t = rng.uniform(f.lower, f.upper, (30, 3))
    R = look_at(rng.normal(size=(30, 3)))
    tb = t @ Q.T + np.asarray(s)
    metrics = [m for m in METRICS if kernel in METRICS[m].kernels]
    for m in metrics:
        for interp in ("nearest", "trilinear"):
            va = f.metric(t, R, m, interp)
            vb = g.metric(tb, Q @ R, m, interp, outside="clip")
            scale = np.max(np.abs(va))
            if interp == "nearest":  # a position on a voxel face may round to the other voxel
                ok = np.abs(vb - va) <= INVARIANCE_RTOL * scale
                assert ok.mean() > 0.9, (m, interp)
            else:
                assert np.max(np.abs(vb - va)) <= INVARIANCE_RTOL * scale, (m, interp)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_best_views_and_gradients_rotate_with_the_world(k):
    s = np.array([100.0, 50.0, -3.0])
    for kernel, metric in (("trace", "trace"), ("info", "logdet"), ("info", "position_crb")):
        rng, f, g, Q = _moved_fields(7 + k, k, s, kernel, VIS)
        t = rng.uniform(f.lower + 0.3, f.upper - 0.3, (10, 3))
        tb = t @ Q.T + s
        bv_a = best_view(f, t, metric)
        bv_b = best_view(g, tb, metric)
        assert rel(bv_b.value, bv_a.value) < 1e-7, metric
        assert np.max(np.abs(bv_b.optical_axis - bv_a.optical_axis @ Q.T)) < AXIS_ATOL * 1e3, metric
        ya, va = best_yaw(f, t, metric, return_value=True)
        yb, vb = best_yaw(g, tb, metric, return_value=True)
        assert rel(vb, va) < 1e-7, metric
        turn = np.angle(np.exp(1j * (yb - ya - k * np.pi / 2)))  # the best yaw turns with the world
        assert np.max(np.abs(turn)) < AXIS_ATOL * 1e3, metric
        R = look_at(rng.normal(size=(10, 3)))
        ga = field_gradient(f, t, R, metric)
        gb = field_gradient(g, tb, Q @ R, metric)
        assert rel(gb.value, ga.value) < INVARIANCE_RTOL
        scale = max(np.abs(ga.d_position).max(), 1e-300)
        assert np.max(np.abs(gb.d_position - ga.d_position @ Q.T)) <= 1e-8 * scale
        scale = max(np.abs(ga.d_rotation).max(), 1e-300)
        assert np.max(np.abs(gb.d_rotation - ga.d_rotation @ Q.T)) <= 1e-8 * scale


# --------------------------------------------------------------------------------------------
# 4. The position metrics and their gradients
# --------------------------------------------------------------------------------------------


def test_position_metrics_match_numpy_and_are_zero_when_singular():
    rng = np.random.default_rng(5)
    for _ in range(20):
        X = rng.normal(size=(6, 6))
        A = X @ X.T + 0.1 * np.eye(6)
        for m in ("position_trace", "position_marginal", "position_crb"):
            assert metric_of_matrices(A, m) == pytest.approx(independent_metric(A, m), rel=1e-12)
        # the CRB identity: tr S^-1 = tr (A^-1)_tt
        assert 1 / metric_of_matrices(A, "position_crb") == pytest.approx(np.trace(np.linalg.inv(A)[:3, :3]), rel=1e-12)
    one = PointCloudInformation([[0.0, 0.0, 2.0]], sigma=1.0).information(np.zeros(3), np.eye(3),
                                                                        QuadraticVisibility(0.0, 0.0, 1.0))
    # one landmark: rank 2, the rotation block is singular; no position information with rotation unknown
    assert metric_of_matrices(one, "position_marginal") == 0.0
    assert metric_of_matrices(one, "position_crb") == 0.0


@pytest.mark.parametrize("metric", ["position_trace", "position_marginal", "position_crb"])
def test_position_metric_gradients_match_central_differences(metric):
    rng, lm = scene(6, 120)
    vis = HarmonicVisibility.fit_cone(0.8, 4, nonnegative=True)  # positive definite blocks: differentiable
    f = InformationField.build(lm, (0, 0, 0), (3, 2, 1.5), 0.25, vis, kernel="info", sigma=SIGMA)
    t = rng.uniform(f.lower + 0.3, f.upper - 0.3, (6, 3))
    R = look_at(rng.normal(size=(6, 3)))
    g = field_gradient(f, t, R, metric)
    h = 1e-6
    for q in range(6):
        for a in range(3):
            e = np.zeros(3)
            e[a] = h
            fd_t = (f.metric(t[q] + e, R[q], metric, "trilinear") - f.metric(t[q] - e, R[q], metric, "trilinear")) / (2 * h)
            fd_r = (f.metric(t[q], so3_exp(e) @ R[q], metric, "trilinear")
                    - f.metric(t[q], so3_exp(-e) @ R[q], metric, "trilinear")) / (2 * h)  # fmt: skip
            assert fd_t == pytest.approx(g.d_position[q, a], rel=1e-5, abs=1e-7 * abs(g.value[q]))
            assert fd_r == pytest.approx(g.d_rotation[q, a], rel=1e-5, abs=1e-7 * abs(g.value[q]))


def test_position_trace_kernel_answers_only_its_metric():
    _, lm = scene(8, 30)
    f = InformationField.build(lm, (0, 0, 0), (3, 2, 1.5), 0.5, VIS, kernel="position_trace", sigma=SIGMA)
    assert f.numbers_per_voxel == 10
    with pytest.raises(ValueError, match="metric: 'trace' is not answered by this field's 'position_trace'"):
        f.metric(np.ones(3), np.eye(3), "trace")
    with pytest.raises(ValueError, match="needs the full information"):
        f.metric(np.ones(3), np.eye(3), "position_crb")
    with pytest.raises(ValueError, match="perturbation: must be one of"):
        InformationField.build(lm, (0, 0, 0), (3, 2, 1.5), 0.5, VIS, perturbation="left")


# --------------------------------------------------------------------------------------------
# 5. Saved fields record the convention; a v1 file is read as global, with a warning
# --------------------------------------------------------------------------------------------


def test_saved_field_records_perturbation_and_v1_loads_as_global(tmp_path):
    import json

    _, lm = scene(9, 40)
    for pert in ("centred", "global"):
        f = InformationField.build(lm, (0, 0, 0), (3, 2, 1.5), 0.5, VIS, kernel="trace", sigma=SIGMA,
                                   perturbation=pert)  # fmt: skip
        f.save(tmp_path / f"{pert}.npz")
        g = InformationField.load(tmp_path / f"{pert}.npz")
        assert g.perturbation == pert
        np.testing.assert_array_equal(g.kernel_data, f.kernel_data)
    # a v1 file: the old format, written before the convention existed
    fg = InformationField.build(lm, (0, 0, 0), (3, 2, 1.5), 0.5, VIS, kernel="trace", sigma=SIGMA,
                                perturbation="global")  # fmt: skip
    with np.load(tmp_path / "global.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(str(arrays["meta"]))
    meta["version"] = 1
    del meta["perturbation"]
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "v1.npz", **arrays)
    with pytest.warns(UserWarning, match="v1 field file.*perturbation='global'"):
        old = InformationField.load(tmp_path / "v1.npz")
    assert old.perturbation == "global"
    t = np.array([[1.0, 1.0, 1.0]])
    assert old.metric(t, np.eye(3)[None]) == pytest.approx(fg.metric(t, np.eye(3)[None]), rel=1e-15)
    meta["version"] = 2
    meta["perturbation"] = "sideways"
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="perturbation.*sideways"):
        InformationField.load(tmp_path / "bad.npz")
    assert math.isfinite(old.metric(t, np.eye(3)[None])[0])
