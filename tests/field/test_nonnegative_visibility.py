"""Non-negative visibility models by construction (Lukacs sum of squares) and what they buy:
PSD field matrices, finite matrix metrics that agree with the point cloud, in every example.

Each test also fails with the signed default (``field.visibility.nonnegative: false``): no
certificate, negative values behind the camera, indefinite field matrices, ``-inf`` log-dets.
"""

from __future__ import annotations

import dataclasses
import glob
import json
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.polynomial import legendre as npleg

from field import METRICS, HarmonicVisibility, InformationField, PointCloudInformation, QuadraticVisibility
from field.gradients import field_gradient
from field.limits import MAX_HALF_FOV, MIN_HALF_FOV
from field.metrics import metric_of_matrices
from field.nonnegative import LukacsCertificate, gram_sizes, interval_minimum
from field.rotations import look_at, so3_exp
from field.tolerances import FIELD_VS_POINTCLOUD_RTOL, SOS_CERTIFICATE_RTOL
from field.visibility import check_nonnegative, visibility_from_dict
from scenes import (
    EXAMPLES_DIR,
    build_field,
    build_world,
    field_max_range,
    field_normals,
    field_visibility,
    load_scenario,
    scenario_from_dict,
)
from tests.scenes.test_scenes_scenario import MINIMAL

# Tolerances of this module (named, in one place).
GRID_MIN = -1e-12  # the dense-grid minimum of a certified model
PSD_RTOL = 1e-9  # smallest eigenvalue >= -PSD_RTOL * largest, per matrix
#: Rounding of an eigenvalue that is zero in exact arithmetic (a voxel that sees one or two
#: landmarks has a rank-deficient matrix): its computed value carries the absolute rounding of
#: the field's stored sums, so it is compared with the field's largest eigenvalue too (colmap_room:
#: a voxel with one landmark in range has eigenvalues 3.0e-4, 3.0e-4 and four of |x| <= 1.4e-11).
PSD_FIELD_ATOL = 1e-12
FD_STEP = 1e-6  # central differences: m for positions, rad for rotations
FD_RTOL = 1e-5  # analytic gradient vs central differences, relative to the case's largest entry
VALUE_RTOL = 1e-8  # field metric vs the point cloud's at the same (blended) matrices
DENSE = np.linspace(-1.0, 1.0, 10_001)
HYP = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
EXAMPLES = sorted(glob.glob(os.path.join(EXAMPLES_DIR, "*.yaml")))

#: The default model of a scenario (cone camera, half FoV 45 deg) and the harmonic one the
#: examples use, with the scenario's defaults.
DEFAULT = field_visibility(scenario_from_dict(MINIMAL))
DEFAULT_HARMONIC = field_visibility(scenario_from_dict({**MINIMAL, "field": {"visibility": {"model": "harmonic"}}}))


def sos_values(cert, c):
    """The certificate's polynomial at ``c``, evaluated from its factors directly: ``w1 |F1^T b(c)|^2
    + w2 |F2^T b(c)|^2`` with the orthonormal Legendre basis ``b`` (independent of the Gram tensors)."""
    c = np.asarray(c, dtype=np.float64)
    d = cert.degree
    n1, n2 = gram_sizes(d)
    w1, w2 = (np.ones_like(c), 1.0 - c * c) if d % 2 == 0 else (1.0 + c, 1.0 - c)
    out = np.zeros_like(c)
    for F, n, w in ((cert.factors[0], n1, w1), (cert.factors[1], n2, w2)):
        if n == 0:
            continue
        B = npleg.legvander(c, n - 1) * np.sqrt((2 * np.arange(n) + 1) / 2.0)
        out += w * np.sum((B @ np.array(F)) ** 2, axis=1)
    return out


def assert_certified(model):
    """The certificate holds: it reconstructs the coefficients, its sum of squares equals the model,
    and a dense grid of 10,001 cosines agrees (minimum >= GRID_MIN)."""
    assert check_nonnegative(model) <= SOS_CERTIFICATE_RTOL * max(1.0, np.abs(model.legendre).max())
    cert = model.certificate
    np.testing.assert_allclose(cert.legendre(), model.legendre, rtol=0, atol=SOS_CERTIFICATE_RTOL * max(
        1.0, np.abs(model.legendre).max()))  # fmt: skip
    v = model(DENSE)
    np.testing.assert_allclose(sos_values(cert, DENSE), v, rtol=0, atol=1e-12 * max(1.0, np.abs(v).max()))
    assert v.min() >= GRID_MIN
    assert interval_minimum(model.legendre) >= GRID_MIN


# --------------------------------------------------------------------------------------------
# 1. The certificate
# --------------------------------------------------------------------------------------------


def test_the_scenario_default_models_are_certified():
    assert isinstance(DEFAULT, QuadraticVisibility) and isinstance(DEFAULT_HARMONIC, HarmonicVisibility)
    assert_certified(DEFAULT)
    assert_certified(DEFAULT_HARMONIC)


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: os.path.basename(p))
@pytest.mark.slow
def test_every_example_model_is_certified(path):
    assert_certified(field_visibility(load_scenario(path, world_only=True)))


@given(half_fov=st.floats(MIN_HALF_FOV, MAX_HALF_FOV), b=st.floats(0.01, 1.0), r=st.floats(0.01, 1.0))
@HYP
@pytest.mark.slow
def test_property_quadratic_certificate(half_fov, b, r):
    q = QuadraticVisibility.from_fov(half_fov, b, r, nonnegative=True)
    assert_certified(q)
    signed = QuadraticVisibility.from_fov(half_fov, b, r)
    if interval_minimum(signed.legendre) >= 1e-6:  # already non-negative with a margin: the same quadratic
        np.testing.assert_allclose(q.power_coefficients, signed.power_coefficients, atol=1e-6)


@given(half_fov=st.floats(0.2, 2.6), degree=st.integers(1, 12))
@HYP
@pytest.mark.slow
def test_property_harmonic_certificate(half_fov, degree):
    h = HarmonicVisibility.fit_cone(half_fov, degree=degree, nonnegative=True)
    assert h.degree == degree and h.certificate.degree == degree
    assert_certified(h)


@pytest.mark.parametrize("degree", range(0, 21))
def test_harmonic_certificate_every_degree(degree):
    h = HarmonicVisibility.fit_cone(math.pi / 4, degree=degree, nonnegative=True)
    assert_certified(h)
    # the constraint costs fit quality only where the signed fit goes negative
    signed = HarmonicVisibility.fit_cone(math.pi / 4, degree=degree)
    step = (DENSE >= math.cos(math.pi / 4)).astype(float)
    rms, rms_signed = (float(np.sqrt(np.mean((m(DENSE) - step) ** 2))) for m in (h, signed))
    assert rms_signed <= rms + 1e-12 and rms <= 1.25 * rms_signed


def test_the_nonnegative_fit_is_optimal_among_certified_polynomials():
    """No other certified polynomial of the degree fits the cone better: random feasible
    perturbations of the Gram factors never lower the residual (a check of the solver)."""
    h = HarmonicVisibility.fit_cone(math.pi / 4, degree=6, nonnegative=True)
    step = (np.linspace(-1, 1, 8001) >= math.cos(math.pi / 4)).astype(float)
    x = np.linspace(-1, 1, 8001)
    best = np.sum((h(x) - step) ** 2)
    rng = np.random.default_rng(0)
    for _ in range(50):
        F = [np.array(f) + 1e-3 * rng.normal(size=np.shape(f)) for f in h.certificate.factors]
        other = LukacsCertificate(6, tuple(F))
        assert np.sum((npleg.legval(x, other.legendre()) - step) ** 2) >= best * (1 - 1e-9)


def test_a_tampered_certificate_is_refused():
    q = DEFAULT
    d = q.to_dict()
    d["certificate"]["factors"][0][0][0] *= 1.01
    with pytest.raises(ValueError, match=r"^certificate: does not reconstruct the model's coefficients"):
        visibility_from_dict(d)
    d = DEFAULT_HARMONIC.to_dict()
    d["certificate"]["degree"] = 5
    with pytest.raises(ValueError, match=r"^certificate\.factors\[0\]: a degree-5 certificate needs a 3x3 matrix"):
        visibility_from_dict(d)
    with pytest.raises(ValueError, match=r"^visibility: the quadratic model carries no certificate"):
        check_nonnegative(QuadraticVisibility.from_fov(math.pi / 4, 0.6, 0.6))


def test_saved_fields_record_the_model_and_older_files_still_load(tmp_path):
    rng = np.random.default_rng(3)
    lm = rng.uniform(-1, 3, (40, 3))
    for vis in (DEFAULT, DEFAULT_HARMONIC, QuadraticVisibility.from_fov(math.pi / 4, 0.6, 0.6)):
        f = InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.5, vis, kernel="info", sigma=0.1)
        f.save(tmp_path / "f.npz")
        g = InformationField.load(tmp_path / "f.npz")
        assert g.visibility == vis and (g.visibility.certificate is None) == (vis.certificate is None)
    # an older file: the same model without its certificate record loads as the signed-form model
    with np.load(tmp_path / "f.npz") as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    meta["visibility"] = {k: v for k, v in DEFAULT.to_dict().items() if k != "certificate"}
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "old.npz", **arrays)
    old = InformationField.load(tmp_path / "old.npz")
    assert old.visibility.certificate is None and old.visibility.coefficients == DEFAULT.coefficients
    # a tampered certificate in a file is refused, naming it
    meta["visibility"] = DEFAULT.to_dict()
    meta["visibility"]["certificate"]["factors"][1][0][0] += 0.5
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match=r"meta\.visibility: not a valid visibility model \(ValueError: certificate"):
        InformationField.load(tmp_path / "bad.npz")


# --------------------------------------------------------------------------------------------
# 2. PSD fields and metrics against the point cloud with the same model
# --------------------------------------------------------------------------------------------


def min_eig_ratio(I):
    """``(N,)``: smallest eigenvalue over the largest absolute one of each symmetric matrix."""
    w = np.linalg.eigvalsh(0.5 * (I + np.swapaxes(I, -1, -2)))
    top = np.maximum(np.abs(w).max(axis=-1), 1e-300)
    return w[..., 0] / top


_WORLDS = {}


def example_field(path):
    """The example's world and its field with the ``info`` kernel, at its own voxel size and its default model."""
    if path not in _WORLDS:
        s = load_scenario(path, world_only=True)
        w = build_world(s)
        s = dataclasses.replace(s, field=dataclasses.replace(s.field, kernel="info"))
        _WORLDS[path] = (s, w, build_field(s, w))
    return _WORLDS[path]


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: os.path.basename(p))
@pytest.mark.slow
def test_example_field_matrices_are_psd_at_random_poses(path):
    s, w, f = example_field(path)
    rng = np.random.default_rng(7)
    lo, hi = w.bounds
    t = rng.uniform(lo, hi, (2000, 3))
    R = so3_exp(rng.normal(size=(2000, 3)) * 2.0)
    I = f.information(t, R, interpolation="trilinear")
    assert np.abs(I).max() > 0
    assert min_eig_ratio(I).min() >= -PSD_RTOL


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: os.path.basename(p))
@pytest.mark.slow
def test_no_example_voxel_matrix_is_indefinite(path):
    """Every voxel of the example's field, at 6 optical axes each (the 6 axis directions; the
    field matrix depends on the axis only), and the exact point-cloud sum with the same model
    at a subset of the voxel centres: no matrix indefinite beyond rounding."""
    s, w, f = example_field(path)
    centers = f.voxel_centers
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    Rs = look_at(axes)
    eig = np.stack([np.linalg.eigvalsh(f.information(centers, np.broadcast_to(R, (len(centers), 3, 3))))
                    for R in Rs])  # (6, V, 6)
    top = np.abs(eig).max(axis=-1)
    slack = PSD_RTOL * top + PSD_FIELD_ATOL * top.max()
    bad = eig[..., 0] < -slack
    assert not bad.any(), (int(bad.sum()), float((eig[..., 0] / np.maximum(top, 1e-300)).min()))
    rng = np.random.default_rng(1)
    sub = centers[rng.choice(len(centers), size=min(300, len(centers)), replace=False)]
    R = so3_exp(rng.normal(size=(len(sub), 3)) * 2.0)
    pc = PointCloudInformation(w.landmarks, sigma=w.camera_sigma, normals=field_normals(s, w),
                               perturbation=s.field.perturbation)  # fmt: skip
    I_pc = pc.information(sub, R, visibility=f.visibility, min_range=s.camera.min_range, max_range=field_max_range(s))
    np.testing.assert_allclose(f.information(sub, R), I_pc, rtol=0, atol=FIELD_VS_POINTCLOUD_RTOL * np.abs(I_pc).max())
    assert min_eig_ratio(I_pc).min() >= -PSD_RTOL


def _cell_corners(field, t):
    """The 8 voxel centres around each position and their trilinear weights: (N, 8, 3), (N, 8)."""
    g = (t - field.lower) / field.voxel_size - 0.5
    i0 = np.floor(g).astype(int)
    fr = g - i0
    corners, weights = [], []
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                d = np.array([dx, dy, dz])
                corners.append(field.lower + (i0 + d + 0.5) * field.voxel_size)
                weights.append(np.prod(np.where(d == 1, fr, 1.0 - fr), axis=1))
    return np.stack(corners, axis=1), np.stack(weights, axis=1)


def pointcloud_blend(pc, field, vis, t, R, metric=None):
    """A metric of the point cloud's information with model ``vis`` at the 8 voxel centres
    around ``t``, blended with the trilinear weights: what the field must answer (independent
    of its kernels). ``metric=None``: the blended (N, 6, 6) matrices."""
    corners, weights = _cell_corners(field, t)
    n = len(t)
    I = pc.information(corners.reshape(-1, 3), np.repeat(R, 8, axis=0), visibility=vis).reshape(n, 8, 6, 6)
    I = np.einsum("nk,nkij->nij", weights, I)
    return I if metric is None else metric_of_matrices(I, metric)


@pytest.mark.parametrize("vis", [DEFAULT, DEFAULT_HARMONIC], ids=["quadratic", "harmonic6"])
@pytest.mark.parametrize("metric", list(METRICS))
def test_every_metric_value_and_gradient_against_the_pointcloud(vis, metric):
    rng = np.random.default_rng(11)
    lm = rng.uniform((-1.0, -1.0, -1.0), (3.0, 3.0, 2.0), (60, 3))
    f = InformationField.build(lm, (0, 0, 0), (2.0, 2.0, 1.0), 0.25, vis, kernel="info", sigma=0.5)
    pc = PointCloudInformation(lm, sigma=0.5)
    shape = np.array(f.shape)
    cell = rng.integers(0, shape - 1, size=(30, 3))
    t = f.lower + (cell + 0.5 + rng.uniform(0.15, 0.85, (30, 3))) * f.voxel_size  # inside cells, off the faces
    R = so3_exp(rng.normal(size=(30, 3)) * 2.0)
    assert min_eig_ratio(pointcloud_blend(pc, f, vis, t, R)).min() >= -PSD_RTOL
    ref = pointcloud_blend(pc, f, vis, t, R, metric)
    assert np.all(np.isfinite(ref))  # PSD, and positive definite with enough landmarks: every metric is meaningful
    if metric != "logdet":
        assert np.all(ref > 0)
    got = f.metric(t, R, metric=metric, interpolation="trilinear")
    np.testing.assert_allclose(got, ref, rtol=VALUE_RTOL)
    g = field_gradient(f, t, R, metric=metric)
    np.testing.assert_allclose(g.value, ref, rtol=VALUE_RTOL)
    h = FD_STEP
    dpos = np.stack([(pointcloud_blend(pc, f, vis, t + h * e, R, metric)
                      - pointcloud_blend(pc, f, vis, t - h * e, R, metric)) / (2 * h) for e in np.eye(3)], axis=1)
    drot = np.stack([(pointcloud_blend(pc, f, vis, t, so3_exp(h * e) @ R, metric)
                      - pointcloud_blend(pc, f, vis, t, so3_exp(-h * e) @ R, metric)) / (2 * h) for e in np.eye(3)],
                    axis=1)  # fmt: skip
    scale = max(np.abs(dpos).max(), np.abs(drot).max())
    assert np.abs(g.d_position - dpos).max() <= FD_RTOL * scale
    assert np.abs(g.d_rotation - drot).max() <= FD_RTOL * scale
