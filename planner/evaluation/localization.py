"""Simulated visual localization along a path: does the camera really localize?

For every pose of a path, the landmarks that a pinhole camera really sees (image bounds,
distance range, occlusion by the scene) are measured with noise, and the pose is estimated
by nonlinear least squares (Levenberg-Marquardt on the reprojection error) from a perturbed
initial guess. Translation and rotation errors are recorded; a pose with fewer than
``min_landmarks`` visible landmarks, or whose estimate diverges, is a localization failure.

The solver is batched: all poses whose initial guesses are known are solved together, with
per-pose damping, in vectorized numpy. With ``init="previous"`` (a tracking camera: each pose
starts from the previous estimate) the poses are inherently sequential and are solved one
after the other.

Noise models:

- ``pixel``: isotropic Gaussian noise of ``pixel_noise`` px on the image coordinates.
- ``bearing``: isotropic Gaussian noise of ``pixel_noise / f`` rad on the tangent plane of the
  unit bearing, which is exactly the model of the Fisher information in :mod:`field`; with it the
  estimator's covariance approaches the inverse FIM (the Cramer-Rao bound) as noise shrinks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from dataclasses import field as dc_field

import numpy as np

from field import PinholeCamera
from field.rotations import so3_exp
from field.validation import as_points, as_poses

__all__ = [
    "LocalizationOptions",
    "LocalizationResult",
    "simulate_localization",
    "resample_path",
    "pose_errors",
    "NOISE_MODELS",
    "INIT_MODES",
    "localization_chunk",
    "localization_bytes",
]

NOISE_MODELS = ("pixel", "bearing")
INIT_MODES = ("previous", "truth_noise")

#: Levenberg-Marquardt settings (dimensionless unless stated).
LM_INITIAL_DAMPING = 1e-3
LM_DAMPING_UP = 10.0
LM_DAMPING_DOWN = 0.3
LM_STEP_TOL = 1e-10  # |delta| below which a pose has converged
MIN_DEPTH = 1e-6  # m: a landmark at or behind this depth during the solve marks divergence

# Failure codes.
OK = 0
FAIL_TOO_FEW = 1
FAIL_DIVERGED = 2
FAILURE_NAMES = {OK: "ok", FAIL_TOO_FEW: "too_few_landmarks", FAIL_DIVERGED: "diverged"}


@dataclass(frozen=True)
class LocalizationOptions:
    """Settings of the localization simulation.

    Attributes
    ----------
    pixel_noise : float, px (> 0)
        Measurement noise standard deviation (bearing model: divided by the focal length).
    noise_model : {"pixel", "bearing"}
    min_landmarks : int (>= 3)
        Fewer visible landmarks than this is a failure.
    init : {"previous", "truth_noise"}
        Initial guess: the previous pose's estimate (truth plus noise for the first pose and
        after a failure), or the true pose plus noise.
    init_noise_position : float, m
        Standard deviation per axis of the initial-guess position noise.
    init_noise_rotation : float, rad
        Standard deviation per axis of the initial-guess rotation noise (rotation vector).
    max_iterations : int
        Levenberg-Marquardt iterations.
    divergence_position : float, m
        A final position error above this is a failure ("diverged").
    divergence_rotation : float, rad
        A final rotation error above this is a failure ("diverged").
    """

    pixel_noise: float = 1.0
    noise_model: str = "pixel"
    min_landmarks: int = 6
    init: str = "previous"
    init_noise_position: float = 0.05
    init_noise_rotation: float = math.radians(2.0)
    max_iterations: int = 30
    divergence_position: float = 0.5
    divergence_rotation: float = math.radians(10.0)

    def __post_init__(self):
        checks = [
            ("pixel_noise", self.pixel_noise > 0),
            ("noise_model", self.noise_model in NOISE_MODELS),
            ("min_landmarks", isinstance(self.min_landmarks, int) and self.min_landmarks >= 3),
            ("init", self.init in INIT_MODES),
            ("init_noise_position", self.init_noise_position >= 0),
            ("init_noise_rotation", self.init_noise_rotation >= 0),
            ("max_iterations", isinstance(self.max_iterations, int) and self.max_iterations >= 1),
            ("divergence_position", self.divergence_position > 0),
            ("divergence_rotation", self.divergence_rotation > 0),
        ]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"localization.{name}: invalid value {getattr(self, name)!r}")


@dataclass
class LocalizationResult:
    """Per-pose outcome of :func:`simulate_localization`.

    Attributes
    ----------
    position_error : (K,) float64, m (NaN where too few landmarks were visible)
    rotation_error : (K,) float64, rad (NaN likewise)
    n_visible : (K,) int64
    status : (K,) int64, see ``FAILURE_NAMES``
    estimated_positions : (K, 3) float64 (NaN where no estimate)
    estimated_rotations : (K, 3, 3) float64
    seed : int or None
    options : LocalizationOptions
    """

    position_error: np.ndarray
    rotation_error: np.ndarray
    n_visible: np.ndarray
    status: np.ndarray
    estimated_positions: np.ndarray
    estimated_rotations: np.ndarray
    seed: int | None = None
    options: LocalizationOptions = dc_field(default_factory=LocalizationOptions)

    @property
    def success(self):
        """(K,) bool: poses localized without failure."""
        return self.status == OK

    @property
    def failure_rate(self):
        return float(np.mean(~self.success)) if self.status.size else float("nan")

    def _ok(self, values):
        v = values[self.success]
        return v if v.size else np.array([np.nan])

    @property
    def median_position_error(self):
        return float(np.median(self._ok(self.position_error)))

    @property
    def p90_position_error(self):
        return float(np.percentile(self._ok(self.position_error), 90))

    @property
    def median_rotation_error(self):
        return float(np.median(self._ok(self.rotation_error)))

    @property
    def p90_rotation_error(self):
        return float(np.percentile(self._ok(self.rotation_error), 90))

    def summary(self):
        """Plain dict of the headline numbers (JSON-ready)."""
        return {
            "poses": int(self.status.size),
            "failure_rate": self.failure_rate,
            "failures": {FAILURE_NAMES[c]: int(np.sum(self.status == c)) for c in (FAIL_TOO_FEW, FAIL_DIVERGED)},
            "median_position_error_m": self.median_position_error,
            "p90_position_error_m": self.p90_position_error,
            "median_rotation_error_deg": math.degrees(self.median_rotation_error),
            "p90_rotation_error_deg": math.degrees(self.p90_rotation_error),
            "mean_visible": float(np.mean(self.n_visible)) if self.n_visible.size else float("nan"),
            "seed": self.seed,
        }


# ------------------------------------------------------------------------------------------------
# Path helpers
# ------------------------------------------------------------------------------------------------


def resample_path(positions, rotations, spacing):
    """Poses every ``spacing`` m along a piecewise-linear path (rotations by slerp).

    Parameters
    ----------
    positions : (K, 3) float64, m
    rotations : (K, 3, 3) float64, ``R_world_cam``
    spacing : float, m (> 0)

    Returns
    -------
    positions : (S, 3) float64, rotations : (S, 3, 3) float64 (includes both ends)
    """
    from scipy.spatial.transform import Rotation, Slerp

    t, R, _, _ = as_poses(positions, rotations)
    if not spacing > 0:
        raise ValueError(f"spacing: must be > 0 m, got {spacing!r}")
    if t.shape[0] == 1:
        return t.copy(), R.copy()
    seg = np.linalg.norm(np.diff(t, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    n = max(int(math.ceil(total / spacing)), 1)
    q = np.linspace(0.0, total, n + 1)
    out_t = np.stack([np.interp(q, s, t[:, a]) for a in range(3)], axis=1)
    # Slerp needs strictly increasing keys: drop zero-length segments.
    keep = np.concatenate([[True], seg > 1e-12])
    keys = s[keep]
    if keys.size == 1:
        return out_t, np.broadcast_to(R[0], (q.size, 3, 3)).copy()
    slerp = Slerp(keys, Rotation.from_matrix(R[keep]))
    return out_t, slerp(np.clip(q, keys[0], keys[-1])).as_matrix()


def pose_errors(t_est, R_est, t_true, R_true):
    """Position error (m) and rotation angle error (rad), batched: (K,), (K,)."""
    dpos = np.linalg.norm(t_est - t_true, axis=-1)
    Rd = np.einsum("kij,kjl->kil", R_est, np.swapaxes(R_true, -1, -2))
    cos = np.clip((np.trace(Rd, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    return dpos, np.arccos(cos)


# ------------------------------------------------------------------------------------------------
# Simulation
# ------------------------------------------------------------------------------------------------


def visible_landmarks(positions, rotations, landmarks, camera, visible_mask=None):
    """(K, M) bool: landmarks inside the image and range at each pose, minus occluded ones."""
    d = landmarks[None, :, :] - positions[:, None, :]  # (K, M, 3) world
    pc = np.einsum("kji,kmj->kmi", rotations, d)  # R^T d: camera frame
    z = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.fx * pc[..., 0] / z + camera.cx
        v = camera.fy * pc[..., 1] / z + camera.cy
    n = np.linalg.norm(d, axis=-1)
    hi = math.inf if camera.max_range is None else camera.max_range
    vis = (z > MIN_DEPTH) & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    vis &= (n >= camera.min_range) & (n <= hi)
    if visible_mask is not None:
        vis &= np.asarray(visible_mask, dtype=bool)
    return vis


def localization_chunk(n_landmarks):
    """Poses per chunk of :func:`simulate_localization`: ``LOCALIZATION_CHUNK_PAIRS // M`` (at
    least 1), so that one chunk's pose-landmark arrays stay under a constant whatever the number
    of poses."""
    from ..limits import LOCALIZATION_CHUNK_PAIRS

    return max(1, LOCALIZATION_CHUNK_PAIRS // max(int(n_landmarks), 1))


def localization_bytes(n_poses, n_landmarks, noise_model="pixel", occlusion=False, init="truth_noise"):
    """Estimated peak working bytes of :func:`simulate_localization` over ``n_poses`` poses and
    ``n_landmarks`` landmarks (``occlusion``: with an occlusion object's ray casting per chunk;
    ``init``: ``truth_noise`` solves a chunk's poses together, ``previous`` one pose at a time).

    The per-pose results (:data:`POSE_BYTES` each), and for one chunk of ``localization_chunk(M)``
    poses times M landmarks the arrays it keeps (:data:`PAIR_KEEP_BYTES` per pose-landmark pair)
    plus the largest of its phases (visibility and measurements :data:`PAIR_PHASE_BYTES`, ray
    casting :data:`OCCLUSION_PAIR_BYTES`) plus the solver's :data:`SOLVE_PAIR_BYTES` per pair it
    solves at once (all visible). The bearing model adds its ``BEARING_*`` bytes. Tested against
    tracemalloc's measured peak (at least it, at most 4 times it; the Embree ray engine)."""
    K, M = int(n_poses), int(n_landmarks)
    pairs = min(K, localization_chunk(M)) * M
    solved = pairs if init == "truth_noise" else min(K, 1) * M
    bearing = noise_model == "bearing"
    keep = PAIR_KEEP_BYTES + (BEARING_KEEP_BYTES if bearing else 0)
    phase = max(BEARING_PHASE_BYTES if bearing else PAIR_PHASE_BYTES, OCCLUSION_PAIR_BYTES if occlusion else 0)
    solve = SOLVE_PAIR_BYTES + (BEARING_SOLVE_BYTES if bearing else 0)
    return K * POSE_BYTES + pairs * (keep + phase) + solved * solve


#: Bytes per pose of the simulation's per-pose arrays: true, perturbed and estimated positions
#: and rotations (4 x (24 + 72)), errors, counts, status and masks (~10 x 8), the caller's
#: resampled path (96) and the slerp's temporaries (~100).
POSE_BYTES = 4 * 96 + 80 + 96 + 104
#: Bytes per pose-landmark pair a chunk keeps: the visibility mask (1) and the pixel
#: measurements (16).
PAIR_KEEP_BYTES = 1 + 16
#: The bearing model keeps (., 3) bearings and their (., 3, 2) tangent bases instead of pixels.
BEARING_KEEP_BYTES = 24 + 48 - 16
#: Bytes per pair of the largest transient phase of a chunk (pixel model): the visibility test's
#: (., 3) offsets and camera-frame points, u, v, range and boolean masks (24 + 24 + 3 x 8 + 8), or
#: the measurement's offsets, camera points, pixels, their temporaries and noise (24 + 24 + 5 x 16).
PAIR_PHASE_BYTES = 128
#: The bearing model's measurement phase: offsets, camera points, unit bearings (3 x 24), the
#: tangent basis with its cross-product temporaries (48 + 3 x 24), noise (16), noisy bearings and
#: their tangent basis (24 + 48 + 3 x 24) and norms.
BEARING_PHASE_BYTES = 3 * 24 + 48 + 72 + 16 + 24 + 48 + 72 + 32
#: Bytes per pair the solver holds for the poses it solves at once: gathered landmarks,
#: measurements, order and mask (24 + 16 + 8 + 1 + 7), and per cost evaluation (current and
#: trial, so twice) offsets, camera points, the (3, 3) cross matrix, the (3, 6) point Jacobian
#: and its two halves, the (2, 3) projection Jacobian, residuals and the (2, 6) Jacobian with
#: its temporaries (24 + 24 + 72 + 144 + 144 + 48 + 16 + 3 x 96).
SOLVE_PAIR_BYTES = 56 + 2 * (24 + 24 + 72 + 144 + 144 + 48 + 16 + 3 * 96)
#: The bearing model's solver adds the gathered tangent bases (48), and per cost evaluation the
#: bearings, norms and the (3, 3) projector (2 x (24 + 8 + 72)).
BEARING_SOLVE_BYTES = 48 + 2 * (24 + 8 + 72)
#: Bytes per pair of the occlusion test (:meth:`scenes.occlusion.Occlusion.visible` on a chunk):
#: offsets, range, near-mask, the division's temporaries and directions (24 + 8 + 1 + 8 + 24 +
#: 24), origins and the selected copies of origins and directions (3 x 24), hit distances and
#: the comparison (8 + 8 + 1), and the Embree intersector's copies: unit directions, float32
#: rays, hit locations and indices, their offsets (~330).
OCCLUSION_PAIR_BYTES = 512


def simulate_localization(positions, rotations, landmarks, camera, options=None, rng=None, visible_mask=None,
                          seed=None, occlusion=None):  # fmt: skip
    """Localize a camera at every pose of a path against noisy landmark measurements.

    The poses are processed in chunks of :func:`localization_chunk` poses (the random draws are
    the same as one batch's), so the working memory is bounded by :func:`localization_bytes`
    whatever the number of poses.

    Parameters
    ----------
    positions : (K, 3) float64, world, m: the true camera positions
    rotations : (K, 3, 3) float64: the true ``R_world_cam``
    landmarks : (M, 3) float64, world, m
    camera : field.PinholeCamera
    options : LocalizationOptions
    rng : numpy.random.Generator (or pass ``seed``)
    visible_mask : (K, M) bool, optional: occlusion (False: hidden by the scene)
    seed : int, optional: recorded in the result; used to make ``rng`` if ``rng`` is None
    occlusion : scenes.occlusion.Occlusion, optional: occlusion by the scene, tested chunk by
        chunk (``occlusion.visible(positions, landmarks)``; the same as passing its whole mask)

    Returns
    -------
    LocalizationResult
    """
    import copy

    opts = options or LocalizationOptions()
    if not isinstance(camera, PinholeCamera):
        raise ValueError(f"camera: must be a field.PinholeCamera, got {type(camera).__name__}")
    if rng is None:
        if seed is None:
            raise ValueError("rng: pass a numpy Generator or a seed (the simulation is random)")
        rng = np.random.default_rng(seed)
    t_true, R_true, single, _ = as_poses(positions, rotations)
    lm = as_points(landmarks, "landmarks")
    K, M = t_true.shape[0], lm.shape[0]
    if visible_mask is not None and np.shape(visible_mask) != (K, M):
        raise ValueError(f"visible_mask: expected shape ({K}, {M}), got {np.shape(visible_mask)}")
    if visible_mask is not None and occlusion is not None:
        raise ValueError("occlusion: pass either visible_mask or occlusion, not both")
    step = localization_chunk(M)

    # Measurements are drawn for every pose before the initial guesses (so results do not depend
    # on the init mode): a copy of the generator draws them chunk by chunk, the generator itself
    # skips past them (the same draws) and then draws the initial-guess perturbations.
    rng_meas = copy.deepcopy(rng)
    for lo in range(0, K, step):
        rng.standard_normal(size=(min(K, lo + step) - lo, M, 2))
    t0, R0 = _perturb(t_true, R_true, opts, rng)

    t_est = np.full((K, 3), np.nan)
    R_est = np.full((K, 3, 3), np.nan)
    status = np.full(K, OK, dtype=np.int64)
    n_vis = np.zeros(K, dtype=np.int64)
    prev_ok = False
    for lo in range(0, K, step):
        hi = min(K, lo + step)
        mask = visible_mask[lo:hi] if visible_mask is not None else None
        if occlusion is not None:
            mask = occlusion.visible(t_true[lo:hi], lm)
        vis = visible_landmarks(t_true[lo:hi], R_true[lo:hi], lm, camera, mask)
        n_vis[lo:hi] = vis.sum(axis=1)
        meas, dirs = _measure(t_true[lo:hi], R_true[lo:hi], lm, camera, opts, rng_meas)
        solvable = n_vis[lo:hi] >= opts.min_landmarks
        status[lo:hi][~solvable] = FAIL_TOO_FEW
        if opts.init == "truth_noise":
            idx = np.flatnonzero(solvable)
            if idx.size:
                di = None if dirs is None else dirs[idx]
                te, Re, ok = _solve(t0[lo + idx], R0[lo + idx], lm, vis[idx], meas[idx], di, camera, opts)
                t_est[lo + idx], R_est[lo + idx] = te, Re
                status[lo + idx[~ok]] = FAIL_DIVERGED
            continue
        for j in range(hi - lo):  # tracking: each pose starts from the previous estimate
            k = lo + j
            if not solvable[j]:
                prev_ok = False
                continue
            ti, Ri = (t_est[k - 1 : k], R_est[k - 1 : k]) if prev_ok else (t0[k : k + 1], R0[k : k + 1])
            dk = None if dirs is None else dirs[j : j + 1]
            te, Re, ok = _solve(ti, Ri, lm, vis[j : j + 1], meas[j : j + 1], dk, camera, opts)
            t_est[k], R_est[k] = te[0], Re[0]
            if not ok[0]:
                status[k] = FAIL_DIVERGED
            prev_ok = bool(ok[0])

    pos_err = np.full(K, np.nan)
    rot_err = np.full(K, np.nan)
    has = status != FAIL_TOO_FEW
    if has.any():
        pos_err[has], rot_err[has] = pose_errors(t_est[has], R_est[has], t_true[has], R_true[has])
    diverged = has & ((pos_err > opts.divergence_position) | (rot_err > opts.divergence_rotation))
    status[diverged] = FAIL_DIVERGED
    return LocalizationResult(pos_err, rot_err, n_vis, status, t_est, R_est, seed, opts)


def _measure(t, R, lm, camera, opts, rng):
    """Noisy measurements of every landmark at every pose: pixels (K, M, 2) or bearings (K, M, 3)."""
    d = lm[None, :, :] - t[:, None, :]
    pc = np.einsum("kji,kmj->kmi", R, d)
    K, M = pc.shape[:2]
    if opts.noise_model == "pixel":
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([camera.fx * pc[..., 0] / pc[..., 2] + camera.cx,
                           camera.fy * pc[..., 1] / pc[..., 2] + camera.cy], axis=-1)  # fmt: skip
        return uv + rng.normal(scale=opts.pixel_noise, size=(K, M, 2)), None
    sigma = opts.pixel_noise / camera.focal_length
    f = pc / np.linalg.norm(pc, axis=-1, keepdims=True)
    E = _tangent_basis(f)  # (K, M, 3, 2)
    noisy = f + sigma * np.einsum("kmij,kmj->kmi", E, rng.normal(size=(K, M, 2)))
    noisy /= np.linalg.norm(noisy, axis=-1, keepdims=True)
    return noisy, _tangent_basis(noisy)


def _tangent_basis(f):
    """(..., 3, 2) orthonormal basis of the plane orthogonal to unit vectors f (..., 3)."""
    a = np.where(np.abs(f[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    e1 = np.cross(f, a)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(f, e1)
    return np.stack([e1, e2], axis=-1)


def _perturb(t, R, opts, rng):
    K = t.shape[0]
    dt = rng.normal(scale=opts.init_noise_position, size=(K, 3))
    dphi = rng.normal(scale=opts.init_noise_rotation, size=(K, 3))
    return t + dt, so3_exp(dphi) @ R


def _residuals_and_jacobians(t, R, P, mask, meas, dirs, camera, opts):
    """Masked residuals (Q, L, 2) and Jacobians (Q, L, 2, 6) w.r.t. the camera-centred perturbation
    ``(Exp(dphi) R, t + dt)``, ``xi = [dt, dphi]`` (the convention of :mod:`field`)."""
    d = P - t[:, None, :]
    pc = np.einsum("qji,qlj->qli", R, d)  # camera frame
    x, y, z = pc[..., 0], pc[..., 1], pc[..., 2]
    zs = np.where(mask, z, 1.0)
    # d p_c / d xi = R^T [-I, [p - t]x]  (camera-centred, translation first)
    Px = np.zeros(P.shape + (3,))
    Px[..., 0, 1], Px[..., 0, 2] = -d[..., 2], d[..., 1]
    Px[..., 1, 0], Px[..., 1, 2] = d[..., 2], -d[..., 0]
    Px[..., 2, 0], Px[..., 2, 1] = -d[..., 1], d[..., 0]
    Rt = np.swapaxes(R, 1, 2)[:, None, :, :]  # (Q, 1, 3, 3)
    dpc = np.concatenate([np.broadcast_to(-Rt, Px.shape), Rt @ Px], axis=-1)  # (Q, L, 3, 6)
    if opts.noise_model == "pixel":
        r = np.stack([camera.fx * x / zs + camera.cx, camera.fy * y / zs + camera.cy], axis=-1) - meas
        Jp = np.zeros(P.shape[:2] + (2, 3))
        Jp[..., 0, 0] = camera.fx / zs
        Jp[..., 0, 2] = -camera.fx * x / zs**2
        Jp[..., 1, 1] = camera.fy / zs
        Jp[..., 1, 2] = -camera.fy * y / zs**2
        scale = 1.0 / opts.pixel_noise
    else:
        n = np.linalg.norm(pc, axis=-1)
        n = np.where(mask, n, 1.0)
        f = pc / n[..., None]
        Et = np.swapaxes(dirs, -1, -2)  # (Q, L, 2, 3)
        r = np.einsum("qlij,qlj->qli", Et, f - meas)
        proj = np.eye(3) - f[..., :, None] * f[..., None, :]
        Jp = Et @ proj / n[..., None, None]
        scale = camera.focal_length / opts.pixel_noise
    J = (Jp @ dpc) * scale
    r = r * scale
    m = mask[..., None]
    r = np.where(m, r, 0.0)
    J = np.where(m[..., None], J, 0.0)
    behind = np.any(mask & (z <= MIN_DEPTH), axis=1)
    return r, J, behind


def _solve(t0, R0, lm, vis, meas, dirs, camera, opts):
    """Batched Levenberg-Marquardt over Q poses. Returns estimates and a convergence flag."""
    Q = t0.shape[0]
    L = int(vis.sum(axis=1).max())
    order = np.argsort(~vis, axis=1, kind="stable")[:, :L]  # visible landmarks first
    mask = np.take_along_axis(vis, order, axis=1)
    P = lm[order]  # (Q, L, 3)
    mq = np.take_along_axis(meas, order[..., None], axis=1)
    dq = None if dirs is None else np.take_along_axis(dirs, order[..., None, None], axis=1)
    t, R = t0.copy(), R0.copy()
    lam = np.full(Q, LM_INITIAL_DAMPING)
    r, J, behind = _residuals_and_jacobians(t, R, P, mask, mq, dq, camera, opts)
    cost = np.sum(r**2, axis=(1, 2))
    done = np.zeros(Q, dtype=bool)
    for _ in range(opts.max_iterations):
        H = np.einsum("qlai,qlaj->qij", J, J)
        g = np.einsum("qlai,qla->qi", J, r)
        A = H + lam[:, None, None] * (np.eye(6) * np.maximum(np.diagonal(H, axis1=1, axis2=2), 1e-12)[:, None, :])
        try:
            delta = -np.linalg.solve(A, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            delta = -np.linalg.lstsq(A.reshape(-1, 6), g.reshape(-1), rcond=None)[0].reshape(Q, 6)
        t_new = t + delta[:, :3]
        R_new = so3_exp(delta[:, 3:]) @ R
        r_new, J_new, behind_new = _residuals_and_jacobians(t_new, R_new, P, mask, mq, dq, camera, opts)
        cost_new = np.sum(r_new**2, axis=(1, 2))
        accept = (cost_new < cost) & ~behind_new & ~done
        t[accept], R[accept] = t_new[accept], R_new[accept]
        r[accept], J[accept], cost[accept] = r_new[accept], J_new[accept], cost_new[accept]
        lam = np.where(accept, lam * LM_DAMPING_DOWN, lam * LM_DAMPING_UP)
        done |= np.linalg.norm(delta, axis=1) < LM_STEP_TOL
        if done.all():
            break
    _, _, behind = _residuals_and_jacobians(t, R, P, mask, mq, dq, camera, opts)
    return t, R, np.isfinite(cost) & ~behind
