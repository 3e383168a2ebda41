"""Harmonic (Legendre / spherical-harmonic) visibility: fits, exactness, equivalences."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from field import HarmonicVisibility, InformationField, PointCloudInformation, QuadraticVisibility
from field.kernels import real_sph_harm
from field.rotations import so3_exp

C = np.linspace(-1.0, 1.0, 4001)


@given(half_fov=st.floats(0.1, 3.0), b=st.floats(0.05, 1.0), r=st.floats(0.05, 1.0))
@settings(max_examples=30, deadline=None)
def test_from_quadratic_is_exact(half_fov, b, r):
    q = QuadraticVisibility.from_fov(half_fov, b, r)
    h = HarmonicVisibility.from_quadratic(q)
    assert h.degree == 2 and h.n_basis == 9
    np.testing.assert_allclose(h(C), q(C), atol=1e-12 * max(1.0, b / r))
    np.testing.assert_allclose(h.power_coefficients, q.power_coefficients, atol=1e-12 * max(1.0, b / r))


def test_l2_field_reproduces_quadratic_field():
    rng = np.random.default_rng(0)
    lm = rng.uniform(-1, 3, (80, 3))
    q = QuadraticVisibility.from_fov(np.pi / 4, 0.9, 0.9)
    fq = InformationField.build(lm, (0, 0, 0), (2, 2, 1), 0.3, q, kernel="info")
    fh = InformationField.build(lm, (0, 0, 0), (2, 2, 1), 0.3, HarmonicVisibility.from_quadratic(q), kernel="info")
    t = rng.uniform(0, [2, 2, 1], (300, 3))
    R = so3_exp(rng.normal(size=(300, 3)))
    for interp in ("nearest", "trilinear"):
        I_q, I_h = fq.information(t, R, interp), fh.information(t, R, interp)
        assert np.abs(I_q - I_h).max() <= 1e-12 * np.abs(I_q).max()


def test_spherical_harmonics_addition_theorem():
    """sum_m Y_lm(a) Y_lm(b) = (2l + 1) / (4 pi) P_l(a . b), checked against scipy's Legendre."""
    from scipy.special import eval_legendre

    rng = np.random.default_rng(1)
    L = 10
    out_a = np.empty((L + 1) ** 2)
    out_b = np.empty((L + 1) ** 2)
    for _ in range(20):
        a, b = rng.normal(size=(2, 3))
        a /= np.linalg.norm(a)
        b /= np.linalg.norm(b)
        real_sph_harm(L, *a, out_a)
        real_sph_harm(L, *b, out_b)
        for l in range(L + 1):
            sl = slice(l * l, (l + 1) ** 2)
            assert np.dot(out_a[sl], out_b[sl]) == pytest.approx((2 * l + 1) / (4 * math.pi) * eval_legendre(l, a @ b),
                                                                 abs=1e-12)  # fmt: skip


@pytest.mark.slow
def test_spherical_harmonics_orthonormal():
    """Monte Carlo-free check: quadrature on a fine Fibonacci sphere gives the identity Gram matrix."""
    n = 40000
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    phi = math.pi * (3 - math.sqrt(5)) * i
    pts = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    L = 4
    Y = np.empty((n, (L + 1) ** 2))
    for k in range(n):  # test-only reference loop
        real_sph_harm(L, *pts[k], Y[k])
    gram = Y.T @ Y * (4 * math.pi / n)
    np.testing.assert_allclose(gram, np.eye((L + 1) ** 2), atol=2e-3)


@pytest.mark.slow
def test_cone_fit_improves_with_degree_and_nonnegative_is_nonnegative():
    step = (C >= math.cos(math.pi / 4)).astype(float)
    errs = []
    for L in range(2, 11):
        h = HarmonicVisibility.fit_cone(math.pi / 4, degree=L)
        errs.append(np.sqrt(np.mean((h(C) - step) ** 2)))
        hn = HarmonicVisibility.fit_cone(math.pi / 4, degree=L, nonnegative=True)
        assert hn(C).min() >= -1e-12
        assert h.n_basis == (L + 1) ** 2
    assert all(b <= a + 1e-12 for a, b in zip(errs, errs[1:]))
    assert errs[-1] < 0.6 * errs[0]
    # A sigmoid is smooth: the fit converges fast (RMS 0.009 at L=8, 0.0019 at L=12 measured).
    theta = np.arccos(C)
    target = 1 / (1 + np.exp(8.0 * (theta - math.pi / 4)))
    rms = [np.sqrt(np.mean((HarmonicVisibility.fit_sigmoid(math.pi / 4, L, sharpness=8.0)(C) - target) ** 2))
           for L in (4, 8, 12)]  # fmt: skip
    assert rms[0] > rms[1] > rms[2] and rms[2] < 0.003


def test_harmonic_field_exact_at_centers_against_pointcloud():
    rng = np.random.default_rng(2)
    lm = rng.uniform(-1, 3, (60, 3))
    h = HarmonicVisibility.fit_cone(0.7, degree=8, nonnegative=True)
    f = InformationField.build(lm, (0, 0, 0), (2, 1, 1), 0.5, h, kernel="info", sigma=0.2)
    c = f.voxel_centers
    R = so3_exp(rng.normal(size=(len(c), 3)))
    ref = PointCloudInformation(lm, sigma=0.2).information(c, R, visibility=h)
    assert np.abs(f.information(c, R) - ref).max() <= 1e-9 * np.abs(ref).max()


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: HarmonicVisibility(()), "legendre"),
        (lambda: HarmonicVisibility((1.0, float("nan"))), "legendre"),
        (lambda: HarmonicVisibility.fit_cone(0.0, 4), "half_fov"),
        (lambda: HarmonicVisibility.fit_cone(1.0, -1), "degree"),
        (lambda: HarmonicVisibility.fit_cone(1.0, 2.5), "degree"),
        (lambda: HarmonicVisibility.fit_cone(1.0, 99), "degree"),
        (lambda: HarmonicVisibility.fit_sigmoid(1.0, 4, sharpness=0.0), "sharpness"),
        (lambda: HarmonicVisibility.from_quadratic("q"), "quadratic"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_sph_norm_table_covers_every_supported_degree():
    from field.harmonic import MAX_HARMONIC_DEGREE
    from field.kernels import SPH_MAX_DEGREE, SPH_NORM

    assert SPH_MAX_DEGREE == MAX_HARMONIC_DEGREE and SPH_NORM.shape == ((SPH_MAX_DEGREE + 1) ** 2,)
    l, m = 5, 3  # sqrt(2 (2l+1)/(4 pi) (l-m)!/(l+m)!) by hand: (2)! / (8)! = 2 / 40320
    assert SPH_NORM[l * l + l + m] == pytest.approx(math.sqrt(2 * 11 / (4 * math.pi) * 2 / 40320), rel=1e-15)
