"""Simulated localization: estimator against the Cramer-Rao bound and against scipy."""

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from field import PinholeCamera, PointCloudInformation
from field.rotations import look_at, so3_exp
from planner.evaluation.localization import (
    FAIL_DIVERGED,
    FAIL_TOO_FEW,
    LocalizationOptions,
    resample_path,
    simulate_localization,
)

CAMERA = PinholeCamera(fx=400.0, fy=400.0, cx=320.0, cy=240.0, width=640, height=480, max_range=20.0)
CRB_RTOL = 0.12  # empirical vs bound: ~1500 trials give ~4% standard error on a variance


def _scene(rng, t, R, n=400):
    """Landmarks spread in front of the camera at 3-7 m."""
    pc = np.stack([rng.uniform(-2.5, 2.5, n), rng.uniform(-1.8, 1.8, n), rng.uniform(3, 7, n)], axis=1)
    return t + pc @ R.T


def _xi_errors(t_est, R_est, t_true, R_true):
    """Camera-centred error xi = [dt, phi]: t_est = t_true + dt, R_est = Exp(phi) R_true."""
    from scipy.spatial.transform import Rotation

    Rd = R_est @ np.swapaxes(R_true, 1, 2)
    phi = Rotation.from_matrix(Rd).as_rotvec()
    return np.concatenate([t_est - t_true, phi], axis=1)


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (100.0, 50.0, 0.0)])
@pytest.mark.slow
def test_estimator_covariance_matches_cramer_rao_bound(offset):
    """The camera-centred FIM bounds the estimator's error wherever the world origin is: the same
    scene 112 m from the origin has the same covariance and the same bound."""
    rng = np.random.default_rng(0)
    t = np.array([1.0, -0.5, 0.3]) + np.array(offset)
    R = look_at([0.2, 1.0, 0.1])
    lm = _scene(rng, t, R)
    Q = 1500
    opts = LocalizationOptions(pixel_noise=0.3, noise_model="bearing", init="truth_noise",
                               init_noise_position=0.02, init_noise_rotation=math.radians(0.5))  # fmt: skip
    res = simulate_localization(np.tile(t, (Q, 1)), np.tile(R, (Q, 1, 1)), lm, CAMERA, opts, seed=1)
    assert res.failure_rate == 0.0
    xi = _xi_errors(res.estimated_positions, res.estimated_rotations, np.tile(t, (Q, 1)), np.tile(R, (Q, 1, 1)))
    cov = np.cov(xi.T)
    fim = PointCloudInformation(lm, sigma=opts.pixel_noise / CAMERA.focal_length).information(t, R, visibility=CAMERA)
    crb = np.linalg.inv(fim)
    np.testing.assert_allclose(np.diag(cov), np.diag(crb), rtol=CRB_RTOL)
    assert np.trace(cov[:3, :3]) == pytest.approx(np.trace(crb[:3, :3]), rel=CRB_RTOL)
    # Unbiased: the mean error is within 4 standard errors of zero.
    assert np.all(np.abs(xi.mean(axis=0)) < 4 * np.sqrt(np.diag(crb) / Q))


def test_batched_solver_matches_scipy_least_squares():
    rng = np.random.default_rng(2)
    t = np.array([0.0, 0.0, 1.0])
    R = look_at([1.0, 0.2, 0.0])
    lm = _scene(rng, t, R, n=60)
    opts = LocalizationOptions(pixel_noise=1.0, init="truth_noise", init_noise_position=0.1,
                               init_noise_rotation=math.radians(3))  # fmt: skip
    res = simulate_localization(np.tile(t, (3, 1)), np.tile(R, (3, 1, 1)), lm, CAMERA, opts, seed=3)
    # Rebuild the same measurements (same seed, same draw order) and solve with scipy.
    rng2 = np.random.default_rng(3)
    pc = np.einsum("ji,mj->mi", R, lm - t)
    uv = np.stack([400 * pc[:, 0] / pc[:, 2] + 320, 400 * pc[:, 1] / pc[:, 2] + 240], axis=1)
    meas = uv[None] + rng2.normal(scale=1.0, size=(3, len(lm), 2))
    t0 = t + rng2.normal(scale=0.1, size=(3, 3))
    R0 = so3_exp(rng2.normal(scale=math.radians(3), size=(3, 3))) @ R
    for q in range(3):
        def resid(x, q=q):
            Rq = so3_exp(x[3:]) @ R0[q]
            tq = t0[q] + x[:3]
            p = np.einsum("ji,mj->mi", Rq, lm - tq)
            return (np.stack([400 * p[:, 0] / p[:, 2] + 320, 400 * p[:, 1] / p[:, 2] + 240], axis=1) - meas[q]).ravel()

        sol = least_squares(resid, np.zeros(6), xtol=1e-14, ftol=1e-14, gtol=1e-14)
        np.testing.assert_allclose(res.estimated_positions[q], t0[q] + sol.x[:3], atol=1e-7)
        np.testing.assert_allclose(res.estimated_rotations[q], so3_exp(sol.x[3:]) @ R0[q], atol=1e-7)


def test_failures_too_few_and_diverged():
    rng = np.random.default_rng(4)
    t = np.zeros(3)
    R = look_at([1.0, 0.0, 0.0])
    lm = _scene(rng, t, R, n=50)
    # Looking away from every landmark: too few.
    R_away = look_at([-1.0, 0.0, 0.0])
    # An absurd initial guess with a tight divergence threshold: diverged.
    opts = LocalizationOptions(init="truth_noise", init_noise_position=3.0, init_noise_rotation=1.0,
                               divergence_position=1e-3, max_iterations=3)  # fmt: skip
    res = simulate_localization(np.stack([t, t]), np.stack([R_away, R]), lm, CAMERA, opts, seed=5)
    assert res.status[0] == FAIL_TOO_FEW and np.isnan(res.position_error[0])
    assert res.status[1] == FAIL_DIVERGED
    assert res.failure_rate == 1.0


def test_tracking_mode_and_occlusion_mask():
    rng = np.random.default_rng(6)
    t = np.stack([np.zeros(3), [0.1, 0.0, 0.0], [0.2, 0.0, 0.0]])
    R = np.stack([look_at([0.0, 1.0, 0.0])] * 3)
    lm = _scene(rng, t[0], R[0], n=80)
    mask = np.ones((3, 80), dtype=bool)
    mask[1] = False  # everything occluded at the middle pose
    res = simulate_localization(t, R, lm, CAMERA, LocalizationOptions(init="previous"), seed=7, visible_mask=mask)
    assert list(res.status) == [0, FAIL_TOO_FEW, 0]
    assert res.n_visible[1] == 0 and res.n_visible[0] == 80
    assert np.all(res.position_error[[0, 2]] < 0.05)
    s = res.summary()
    assert s["failure_rate"] == pytest.approx(1 / 3) and s["failures"]["too_few_landmarks"] == 1


def test_reproducible_and_validated():
    rng = np.random.default_rng(8)
    t = np.zeros((4, 3))
    R = np.stack([look_at([0.0, 0.0, 1.0])] * 4)
    lm = _scene(rng, t[0], R[0], n=40)
    a = simulate_localization(t, R, lm, CAMERA, seed=11)
    b = simulate_localization(t, R, lm, CAMERA, seed=11)
    np.testing.assert_array_equal(a.position_error, b.position_error)
    with pytest.raises(ValueError, match="rng"):
        simulate_localization(t, R, lm, CAMERA)
    with pytest.raises(ValueError, match="localization.pixel_noise"):
        LocalizationOptions(pixel_noise=0.0)
    with pytest.raises(ValueError, match="camera"):
        simulate_localization(t, R, lm, "pinhole", seed=1)


def test_resample_path():
    t = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 2.0, 0]])
    R = np.stack([np.eye(3), so3_exp([0, 0, 1.0]), so3_exp([0, 0, 2.0])])
    ts, Rs = resample_path(t, R, 0.25)
    assert ts.shape == (13, 3) and Rs.shape == (13, 3, 3)
    np.testing.assert_allclose(ts[0], t[0])
    np.testing.assert_allclose(ts[-1], t[-1])
    np.testing.assert_allclose(np.linalg.norm(np.diff(ts, axis=0), axis=1), 0.25, atol=1e-12)
    np.testing.assert_allclose(Rs[4], R[1], atol=1e-12)  # at the corner
    np.testing.assert_allclose(Rs[2], so3_exp([0, 0, 0.5]), atol=1e-12)  # slerp halfway
