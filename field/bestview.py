"""The best viewing direction at a position (issue 7, part 4).

Under the separable model the information depends on the rotation only through the optical
axis ``z`` (roll about it changes nothing), so "best view at ``t``" is a maximization over
the unit sphere, and "best yaw" one over a circle of axes ``z(yaw) = Rz(yaw) w``.

Quadratic trace (a scalar field, ``trace`` or ``position_trace``, with the quadratic basis, or
``metric="trace"`` on a quadratic info field): ``f(z) = a2 z^T A z + a1 b . z + a0 s`` with ``A`` from the kernel
entries 4..9, ``b`` from 1..3 and ``s`` from 0 (nearest or trilinear kernel values).

- :func:`best_view`: exact. Maximizing a quadratic plus a linear term on the sphere is a
  trust-region subproblem with an equality constraint: eigendecomposition of the 3x3 ``a2 A``
  and the root of a 1-D secular equation (safeguarded Newton), with the "hard case" (the
  linear term orthogonal to the top eigenspace) handled explicitly; any sign of ``a2``.
- :func:`best_yaw`: exact. ``f(yaw)`` is a trigonometric polynomial of degree 2; its
  critical points are the unit-modulus roots of a quartic in ``e^{i yaw}`` (companion matrix),
  Newton-polished; the best of them (and of a few guard samples) is returned.

Any other case (info kernels with ``det``/``logdet``/``min_eig``, harmonic trace):

- :func:`best_view`: evaluate ``n_starts`` Fibonacci directions plus the 6 axis directions,
  run Riemannian gradient ascent (analytic z-gradient, Armijo backtracking along great
  circles, see ``_gradient_kernels.sphere_ascent``) from the best ``n_ascend`` of them, and
  keep the best. The result is a local maximum to within ``BEST_VIEW_ANGLE_TOL`` rad of step
  and never worse than the best start; it is the global maximum when one of the ascended
  starts lies in its basin of attraction (more starts: more certainty).
- :func:`best_yaw`: ``n_yaw`` equally spaced yaws, then golden-section search around the
  best ``n_refine`` local maxima of the samples, down to ``BEST_YAW_TOL`` rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _gradient_kernels as gk
from .gradients import apply_outside, check_field, check_interpolation, field_arrays, metric_code
from .metrics import SCALAR_KERNELS
from .rotations import CAMERA_FORWARD_MOUNT, look_at
from .tolerances import BOUNDS_TOL, ORTHONORMAL_TOL
from .validation import as_points
from .visibility import BASIS_QUADRATIC

__all__ = [
    "BestView",
    "best_view",
    "best_yaw",
    "fibonacci_sphere",
    "BEST_VIEW_ANGLE_TOL",
    "BEST_YAW_TOL",
]

# -- named tolerances and defaults of this module -----------------------------------------------

#: Gradient ascent stops when the attempted great-circle step is below this angle (rad).
BEST_VIEW_ANGLE_TOL = 1e-10
#: Largest great-circle step of the ascent (rad).
BEST_VIEW_MAX_STEP = 0.5
#: Armijo sufficient-increase constant of the ascent.
BEST_VIEW_ARMIJO = 1e-4
#: Accepted steps per ascent at most.
BEST_VIEW_MAX_ITER = 2000
#: Eigenvalues of the 3x3 within this fraction of ``max(|lam|, |b|)`` of the largest count as
#: equal (top eigenspace); a linear term below this fraction of its norm along the top
#: eigenspace counts as zero (hard case).
SPHERE_DEGENERATE_RTOL = 1e-12
#: Relative bracket width at which the secular-equation root is accepted.
SECULAR_ROOT_RTOL = 1e-15
#: Golden-section search of the yaw stops at this bracket width (rad).
BEST_YAW_TOL = 1e-10
#: Exact yaw: a root of the quartic in ``e^{i yaw}`` counts as a critical point if its modulus
#: is within this of 1 (loose on purpose: double roots are only accurate to ~sqrt(eps); the
#: Newton polish and the comparison of values make the result exact).
YAW_UNIT_ROOT_TOL = 1e-4
#: Equally spaced guard yaws of the exact yaw solver, and Newton steps of its polish.
YAW_GUARDS = 16
YAW_NEWTON_STEPS = 4


@dataclass(frozen=True)
class BestView:
    """Best viewing direction per position.

    Attributes
    ----------
    optical_axis : (N, 3) float64, unit, world frame
    rotations : (N, 3, 3) float64, ``R_world_cam = look_at(optical_axis)`` (any roll gives
        the same value)
    value : (N,) float64, the metric there (as :meth:`InformationField.metric`, to rounding)
    """

    optical_axis: np.ndarray
    rotations: np.ndarray
    value: np.ndarray


def fibonacci_sphere(n):
    """``n`` nearly uniform unit vectors (Fibonacci lattice), (n, 3) float64.

    Mean spacing about ``sqrt(4 pi / n)`` rad.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: must be a positive integer, got {n!r}")
    i = np.arange(n, dtype=np.float64) + 0.5
    zc = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - zc * zc))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), zc], axis=1)


def _positions(field, positions, outside):
    t = as_points(positions, "positions")
    single = np.ndim(positions) == 1
    lo = np.asarray(field.lower, dtype=np.float64)
    hi = np.asarray(field.upper, dtype=np.float64)
    mask = np.any((t < lo - BOUNDS_TOL) | (t > hi + BOUNDS_TOL), axis=1)
    t, nan_mask = apply_outside(field, t, single, mask if mask.any() else None, outside)
    return np.ascontiguousarray(t), single, nan_mask


def _positive_int(value, name):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name}: must be a positive integer, got {value!r}")
    return int(value)


def _is_quadratic_trace(field, metric):
    """The objective is a quadratic form plus a linear term in ``z`` with a closed-form maximum:
    a scalar kernel (trace or position trace) or the 6x6 trace, with the quadratic basis."""
    scalar = field.kernel in SCALAR_KERNELS or metric in (None, "trace")
    return scalar and int(field.visibility.basis_kind) == BASIS_QUADRATIC


def best_view(field, positions, metric=None, interpolation="trilinear", outside="raise", n_starts=128, n_ascend=8,
              method="auto"):  # fmt: skip
    """The optical axis that maximizes ``metric`` at each position.

    Parameters
    ----------
    field : InformationField
    positions : (N, 3) or (3,) float64, world frame, m
    metric : str or None
        A name in :data:`field.metrics.METRICS` that the field answers (None: the field's own).
    interpolation : {"trilinear", "nearest"}
    outside : {"raise", "nan", "clip"}
    n_starts : int
        Fibonacci starting directions of the ascent (the 6 axis directions are added).
    n_ascend : int
        Ascents per position, from the best starting directions. The defaults (128, 8) found
        the grid maximum at every tested position; 64/6 missed it at 1 of 30 positions for the
        very multimodal ``min_eig`` of a degree-5 harmonic cone fit (12 local maxima).
    method : {"auto", "exact", "ascent"}
        ``auto``: ``exact`` for the quadratic trace objective, else ``ascent``. ``exact`` on
        any other objective raises.

    Returns
    -------
    BestView
        ``optical_axis (N, 3)``, ``rotations (N, 3, 3)``, ``value (N,)`` (unbatched for a
        single position).
    """
    check_field(field)
    code = metric_code(field, metric)
    trilinear = check_interpolation(interpolation)
    n_starts = _positive_int(n_starts, "n_starts")
    n_ascend = _positive_int(n_ascend, "n_ascend")
    if method not in ("auto", "exact", "ascent"):
        raise ValueError(f"method: must be 'auto', 'exact' or 'ascent', got {method!r}")
    quad = _is_quadratic_trace(field, metric)
    if method == "exact" and not quad:
        raise ValueError("method: 'exact' needs the quadratic trace objective (quadratic visibility, metric='trace')")
    t, single, nan_mask = _positions(field, positions, outside)
    kernel, lower, vs, shape, kind, L, params, scale = field_arrays(field)
    n = t.shape[0]
    z = np.empty((n, 3))
    value = np.empty(n)
    if quad and method != "ascent":
        gk.for_batch(gk.best_view_quadratic_trace, n)(
            kernel, lower, vs, shape, params, t, trilinear, SPHERE_DEGENERATE_RTOL, SECULAR_ROOT_RTOL, z, value
        )
    else:
        starts = np.ascontiguousarray(np.concatenate([np.vstack([np.eye(3), -np.eye(3)]), fibonacci_sphere(n_starts)]))
        gk.for_batch(gk.best_view_ascent, n)(
            kernel, lower, vs, shape, kind, L, params, scale, t, trilinear, code, starts, n_ascend,
            BEST_VIEW_MAX_ITER, BEST_VIEW_ANGLE_TOL, BEST_VIEW_MAX_STEP, BEST_VIEW_ARMIJO, z, value,
        )  # fmt: skip
    R = look_at(z)
    if nan_mask is not None:
        z[nan_mask] = np.nan
        value[nan_mask] = np.nan
        R[nan_mask] = np.nan
    if single:
        return BestView(z[0], R[0], float(value[0]))
    return BestView(z, R, value)


def _rotation_matrix(R, name):
    try:
        M = np.asarray(R, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a (3, 3) rotation matrix, got {type(R).__name__}") from None
    if M.shape != (3, 3) or not np.isfinite(M).all():
        raise ValueError(f"{name}: expected a finite (3, 3) rotation matrix, got shape {M.shape}")
    if np.abs(M.T @ M - np.eye(3)).max() > ORTHONORMAL_TOL or abs(np.linalg.det(M) - 1.0) > ORTHONORMAL_TOL:
        raise ValueError(f"{name}: is not a rotation matrix (orthonormal with det +1 within {ORTHONORMAL_TOL})")
    return M


def pitched_mount(R_body_cam=CAMERA_FORWARD_MOUNT, pitch=0.0):
    """``R_body_cam`` after pitching the body by ``pitch`` about its +y axis (right-handed).

    For the usual body frame (x forward, y left, z up) a positive pitch turns the forward
    axis *down* (REP-103). ``yaw_to_matrix(yaw, pitched_mount(R_body_cam, pitch))`` is then
    ``Rz(yaw) Ry(pitch) R_body_cam``.
    """
    c, s = math.cos(pitch), math.sin(pitch)
    Ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return Ry @ np.asarray(R_body_cam, dtype=np.float64)


def best_yaw(field, positions, metric=None, R_body_cam=CAMERA_FORWARD_MOUNT, pitch=0.0, interpolation="trilinear",
             outside="raise", n_yaw=360, n_refine=3, method="auto", return_value=False):  # fmt: skip
    """The yaw (about world +z) that maximizes ``metric`` for a fixed camera mounting.

    ``R_world_cam(yaw) = Rz(yaw) Ry(pitch) R_body_cam`` (see :func:`pitched_mount`), i.e.
    ``field.rotations.yaw_to_matrix(yaw, pitched_mount(R_body_cam, pitch))``.

    Parameters
    ----------
    field : InformationField
    positions : (N, 3) or (3,) float64, world frame, m
    metric : str or None
        A name in :data:`field.metrics.METRICS` that the field answers (None: the field's own).
    R_body_cam : (3, 3) float64, rotation
    pitch : float, rad
    interpolation : {"trilinear", "nearest"}
    outside : {"raise", "nan", "clip"}
    n_yaw, n_refine : int
        Samples and refined local maxima of the search (not used by the exact solver).
    method : {"auto", "exact", "search"}
        ``auto``: ``exact`` for the quadratic trace objective, else ``search``.
    return_value : bool
        Also return the metric at the best yaw.

    Returns
    -------
    yaw : (N,) float64, rad in [-pi, pi] (a float for a single position); with
        ``return_value``, ``(yaw, value)``.
    """
    check_field(field)
    code = metric_code(field, metric)
    trilinear = check_interpolation(interpolation)
    M = _rotation_matrix(R_body_cam, "R_body_cam")
    try:
        pitch = float(pitch)
    except (TypeError, ValueError):
        raise ValueError(f"pitch: must be a finite number (rad), got {pitch!r}") from None
    if not math.isfinite(pitch):
        raise ValueError(f"pitch: must be a finite number (rad), got {pitch!r}")
    n_yaw = _positive_int(n_yaw, "n_yaw")
    n_refine = _positive_int(n_refine, "n_refine")
    if n_yaw < 3:
        raise ValueError(f"n_yaw: must be at least 3, got {n_yaw}")
    if method not in ("auto", "exact", "search"):
        raise ValueError(f"method: must be 'auto', 'exact' or 'search', got {method!r}")
    quad = _is_quadratic_trace(field, metric)
    if method == "exact" and not quad:
        raise ValueError("method: 'exact' needs the quadratic trace objective (quadratic visibility, metric='trace')")
    w = np.ascontiguousarray(pitched_mount(M, pitch)[:, 2])
    t, single, nan_mask = _positions(field, positions, outside)
    kernel, lower, vs, shape, kind, L, params, scale = field_arrays(field)
    n = t.shape[0]
    yaw = np.empty(n)
    value = np.empty(n)
    if quad and method != "search":
        gk.for_batch(gk.best_yaw_quadratic_trace, n)(
            kernel, lower, vs, shape, params, t, trilinear, w, YAW_GUARDS, YAW_UNIT_ROOT_TOL, YAW_NEWTON_STEPS,
            yaw, value,
        )  # fmt: skip
    else:
        gk.for_batch(gk.best_yaw_search, n)(
            kernel, lower, vs, shape, kind, L, params, scale, t, trilinear, code, w, n_yaw, n_refine, BEST_YAW_TOL,
            yaw, value,
        )  # fmt: skip
    if nan_mask is not None:
        yaw[nan_mask] = np.nan
        value[nan_mask] = np.nan
    if single:
        yaw, value = float(yaw[0]), float(value[0])
    return (yaw, value) if return_value else yaw
