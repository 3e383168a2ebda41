"""Input validation shared by the public entry points of ``field``.

The numba kernels trust their inputs; everything that reaches them passes through here.
Errors are ``ValueError`` naming the offending argument and, for batches, the first bad index.
"""

from __future__ import annotations

import math

import numpy as np

from . import kernels
from .limits import MAX_COORDINATE, MAX_RANGE, MAX_SIGMA, MIN_RANGE, MIN_SIGMA, MIN_VOXEL_SIZE
from .tolerances import BOUNDS_TOL, NORMAL_TOL, ORTHONORMAL_TOL

_NO_BOX = np.array([-np.inf, -np.inf, -np.inf]), np.array([np.inf, np.inf, np.inf])

__all__ = ["as_points", "as_poses", "as_bounds", "positive_number", "optional_range", "apply_outside_policy",
           "check_outside_policy", "OUTSIDE_POLICIES", "check_sigma", "check_voxel_size"]

_POSE_PROBLEMS = {
    kernels.POSE_NONFINITE_POSITION: ("positions", "is not finite"),
    kernels.POSE_NONFINITE_ROTATION: ("rotations", "is not finite"),
    kernels.POSE_NOT_ORTHONORMAL: (
        "rotations",
        f"is not a rotation matrix (orthonormal with det +1 within {ORTHONORMAL_TOL})",
    ),
}


def as_points(points, name="landmarks", allow_empty=False):
    """``(M, 3) float64`` C-contiguous copy-or-view of ``points``; validates shape, finiteness and
    that every coordinate lies within ``+-MAX_COORDINATE`` m (:mod:`field.limits`)."""
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected an (M, 3) array of numbers, got {type(points).__name__}") from None
    if arr.ndim == 1 and arr.shape == (3,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (M, 3), got {arr.shape}")
    if arr.shape[0] == 0 and not allow_empty:
        raise ValueError(f"{name}: is empty; at least one point is required")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{name}[{i}]: is not finite, got {arr[i].tolist()}")
    _check_coordinates(arr, name)
    return np.ascontiguousarray(arr)


def _check_coordinates(arr, name, single=False):
    far = np.abs(arr).max(axis=-1) > MAX_COORDINATE if arr.size else np.zeros(0, bool)
    if np.any(far):
        if single:
            raise ValueError(f"{name}: coordinates must be within +-{MAX_COORDINATE} m, got {arr.tolist()}")
        i = int(np.argmax(far))
        raise ValueError(f"{name}[{i}]: coordinates must be within +-{MAX_COORDINATE} m, got {arr[i].tolist()}")


def as_normals(normals, n_points, name="normals"):
    """``(M, 3) float64`` unit landmark normals matching ``n_points`` landmarks, or None.

    Each row must be finite with a norm within :data:`NORMAL_TOL` of 1 (the surface normal the
    landmark lies on, pointing to the side it is seen from)."""
    if normals is None:
        return None
    arr = as_points(normals, name)
    if arr.shape[0] != n_points:
        raise ValueError(f"{name}: expected {n_points} rows (one per landmark), got {arr.shape[0]}")
    norm = np.linalg.norm(arr, axis=1)
    bad = np.abs(norm - 1.0) > NORMAL_TOL
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{name}[{i}]: must be a unit vector, got {arr[i].tolist()} (norm {norm[i]:.6g})")
    return arr


def as_poses(positions, rotations, box=None):
    """Validate a batch (or a single pose) of camera poses.

    Parameters
    ----------
    positions : (N, 3) or (3,) float64, world frame, m
    rotations : (N, 3, 3) or (3, 3) float64, ``R_world_cam``

    box : ((3,), (3,)) float64 or None
        If given, also report which positions lie outside ``[lower, upper]`` (within
        ``BOUNDS_TOL``), in the same pass over the batch.

    Returns
    -------
    positions : (N, 3) float64, C-contiguous
    rotations : (N, 3, 3) float64, C-contiguous
    single : bool
        True if a single pose was given (results are returned without the batch axis).
    outside : (N,) bool or None
        The outside mask, or None if every position is inside (always None without ``box``).
    """
    try:
        t = np.asarray(positions, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"positions: expected an (N, 3) array of numbers, got {type(positions).__name__}") from None
    try:
        R = np.asarray(rotations, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"rotations: expected an (N, 3, 3) array of numbers, got {type(rotations).__name__}") from None
    single = t.ndim == 1
    if single:
        if t.shape != (3,):
            raise ValueError(f"positions: expected shape (3,) or (N, 3), got {t.shape}")
        if R.shape != (3, 3):
            raise ValueError(f"rotations: expected shape (3, 3) for a single position, got {R.shape}")
        t = t[None, :]
        R = R[None, :, :]
    else:
        if t.ndim != 2 or t.shape[1] != 3:
            raise ValueError(f"positions: expected shape (N, 3) or (3,), got {t.shape}")
        if R.shape != (t.shape[0], 3, 3):
            raise ValueError(f"rotations: expected shape ({t.shape[0]}, 3, 3) to match positions, got {R.shape}")
    t = np.ascontiguousarray(t)
    R = np.ascontiguousarray(R)
    if box is None:
        lower, upper = _NO_BOX
    else:
        lower, upper = box
    outside = np.empty(t.shape[0], dtype=np.bool_)
    any_bad, n_outside = kernels.for_batch(kernels.scan_poses, t.shape[0])(t, R, ORTHONORMAL_TOL, lower, upper, BOUNDS_TOL, outside)
    if any_bad:
        idx, code = kernels.check_poses_serial(t, R, ORTHONORMAL_TOL)
        name, problem = _POSE_PROBLEMS[code]
        value = t[idx] if name == "positions" else R[idx]
        where = f"{name}" if single else f"{name}[{idx}]"
        raise ValueError(f"{where}: {problem}, got {np.array2string(value, precision=6)}")
    return t, R, single, (outside if (box is not None and n_outside) else None)


def as_bounds(lower, upper):
    """``(3,) float64`` lower and upper corners with ``lower < upper`` on every axis."""
    lo = _vec3(lower, "lower")
    hi = _vec3(upper, "upper")
    if not np.all(lo < hi):
        axis = int(np.argmax(~(lo < hi)))
        raise ValueError(f"upper: must exceed lower on every axis; axis {axis}: lower={lo[axis]}, upper={hi[axis]}")
    return lo, hi


def _vec3(value, name):
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected 3 numbers, got {value!r}") from None
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected 3 numbers, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: must be finite, got {arr.tolist()}")
    _check_coordinates(arr, name, single=True)
    return arr.copy()


def positive_number(value, name):
    """``float(value)`` if finite and > 0, else ``ValueError`` naming ``name``."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number > 0, got {value!r}") from None
    if not (math.isfinite(out) and out > 0.0):
        raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")
    return out


def check_sigma(sigma, name="sigma"):
    """The bearing noise ``float(sigma)`` (rad) within ``[MIN_SIGMA, MAX_SIGMA]``
    (:mod:`field.limits`: the information ``1 / sigma^2`` finite and normal), else ``ValueError``."""
    value = positive_number(sigma, name)
    if not MIN_SIGMA <= value <= MAX_SIGMA:
        raise ValueError(f"{name}: must be in [{MIN_SIGMA:g}, {MAX_SIGMA:g}] rad (1 / sigma^2 finite and normal), "
                         f"got {sigma!r}")
    return value


def check_voxel_size(voxel_size, name="voxel_size"):
    """``float(voxel_size)`` (m), finite and at least ``MIN_VOXEL_SIZE``, else ``ValueError``."""
    value = positive_number(voxel_size, name)
    if value < MIN_VOXEL_SIZE:
        raise ValueError(f"{name}: must be >= {MIN_VOXEL_SIZE} m, got {voxel_size!r}")
    return value


def optional_range(min_range, max_range):
    """``(min_range, max_range)`` as floats, ``max_range = inf`` for None; validates order and the
    ranges ``min_range in [0, MAX_RANGE]``, ``max_range in [MIN_RANGE, MAX_RANGE]`` (m)."""
    try:
        lo = float(min_range)
    except (TypeError, ValueError):
        raise ValueError(f"min_range: must be a number >= 0 (m), got {min_range!r}") from None
    if not (math.isfinite(lo) and lo >= 0.0):
        raise ValueError(f"min_range: must be a finite number >= 0 (m), got {min_range!r}")
    if lo > MAX_RANGE:
        raise ValueError(f"min_range: must be in [0, {MAX_RANGE}] m, got {min_range!r}")
    if max_range is None:
        return lo, math.inf
    try:
        hi = float(max_range)
    except (TypeError, ValueError):
        raise ValueError(f"max_range: must be a number (m) or None, got {max_range!r}") from None
    if math.isnan(hi) or hi <= lo:
        raise ValueError(f"max_range: must be > min_range={lo} (m) or None, got {max_range!r}")
    if not MIN_RANGE <= hi <= MAX_RANGE:
        raise ValueError(f"max_range: must be in [{MIN_RANGE}, {MAX_RANGE}] m or None, got {max_range!r}")
    return lo, hi


#: What a query outside the field's box does: ``raise`` a ValueError, ``nan`` results, or
#: ``clip`` the position into the box.
OUTSIDE_POLICIES = ("raise", "nan", "clip")


def check_outside_policy(outside):
    if outside not in OUTSIDE_POLICIES:
        raise ValueError(f"outside: must be one of {OUTSIDE_POLICIES}, got {outside!r}")


def apply_outside_policy(t, single, mask, outside, lower, upper):
    """Apply an outside policy to validated positions.

    Parameters
    ----------
    t : (N, 3) float64; single : bool; mask : (N,) bool or None (True: outside the box)
    outside : one of :data:`OUTSIDE_POLICIES`
    lower, upper : (3,) float64, the box

    Returns
    -------
    positions : (N, 3) float64 (clipped into the box where needed)
    nan_mask : (N,) bool or None, the results to set to NaN (policy ``nan``)
    """
    check_outside_policy(outside)
    if mask is None:
        return t, None
    if outside == "raise":
        i = int(np.argmax(mask))
        where = "positions" if single else f"positions[{i}]"
        raise ValueError(
            f"{where}: {t[i].tolist()} lies outside the field [{np.asarray(lower).tolist()}, "
            f"{np.asarray(upper).tolist()}] (pass outside='clip' or outside='nan' to allow it)"
        )
    return np.clip(t, lower, upper), (mask if outside == "nan" else None)
