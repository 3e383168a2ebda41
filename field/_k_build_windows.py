"""numba kernels of the per-landmark matchable windows (:mod:`field.windows`): which landmarks
count from a camera centre. No validation here: :class:`field.windows.LandmarkWindows` validates."""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def in_window(tx, ty, tz, lm, i, lo2, hi2, axis, cos_max):
    """Whether landmark ``i`` (column of ``lm`` (3, M)) counts from the camera centre ``t``:
    ``lo2[i] <= |t - p|^2 <= hi2[i]`` and ``(t - p) . axis[:, i] >= cos_max[i] |t - p|``."""
    dx = tx - lm[0, i]
    dy = ty - lm[1, i]
    dz = tz - lm[2, i]
    d2 = dx * dx + dy * dy + dz * dz
    if d2 < lo2[i] or d2 > hi2[i]:
        return False
    c = dx * axis[0, i] + dy * axis[1, i] + dz * axis[2, i]
    return c >= cos_max[i] * np.sqrt(d2)


@njit(cache=True, parallel=True)
def window_pairs(centers, lm, pair_start, pair_idx, lo2, hi2, axis, cos_max, visible):
    """``visible[j] &= in_window(centre b, landmark pair_idx[j])`` for the pairs of each centre
    ``b`` (``pair_start[b] <= j < pair_start[b + 1]``); the windows in ``lm``'s order."""
    B = centers.shape[0]
    for b in prange(B):
        tx = centers[b, 0]
        ty = centers[b, 1]
        tz = centers[b, 2]
        for j in range(pair_start[b], pair_start[b + 1]):
            if visible[j] and not in_window(tx, ty, tz, lm, pair_idx[j], lo2, hi2, axis, cos_max):
                visible[j] = False


@njit(cache=True, parallel=True)
def window_mask(t, lm, lo2, hi2, axis, cos_max, out):
    """``out[q, i] = in_window(t[q], landmark i)`` ((N, M) uint8)."""
    N = t.shape[0]
    M = lm.shape[1]
    for q in prange(N):
        for i in range(M):
            out[q, i] = 1 if in_window(t[q, 0], t[q, 1], t[q, 2], lm, i, lo2, hi2, axis, cos_max) else 0
