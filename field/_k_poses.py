"""numba kernels of pose validation (they return a code; the caller raises)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._k_query import QUERY_CHUNK

# ----------------------------------------------------------------------------------------------
# Validation helper (returns a code; the caller raises)
# ----------------------------------------------------------------------------------------------

POSE_OK = 0
POSE_NONFINITE_POSITION = 1
POSE_NONFINITE_ROTATION = 2
POSE_NOT_ORTHONORMAL = 3


@njit(cache=True, inline="always")
def _pose_code(positions, rotations, q, tol):
    for a in range(3):
        if not math.isfinite(positions[q, a]):
            return POSE_NONFINITE_POSITION
    for a in range(3):
        for b in range(3):
            if not math.isfinite(rotations[q, a, b]):
                return POSE_NONFINITE_ROTATION
    for a in range(3):
        for b in range(a, 3):
            s = rotations[q, 0, a] * rotations[q, 0, b] + rotations[q, 1, a] * rotations[q, 1, b]
            s += rotations[q, 2, a] * rotations[q, 2, b]
            target = 1.0 if a == b else 0.0
            if abs(s - target) > tol:
                return POSE_NOT_ORTHONORMAL
    r00 = rotations[q, 0, 0]
    r01 = rotations[q, 0, 1]
    r02 = rotations[q, 0, 2]
    r10 = rotations[q, 1, 0]
    r11 = rotations[q, 1, 1]
    r12 = rotations[q, 1, 2]
    r20 = rotations[q, 2, 0]
    r21 = rotations[q, 2, 1]
    r22 = rotations[q, 2, 2]
    det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
    if abs(det - 1.0) > tol:
        return POSE_NOT_ORTHONORMAL
    return POSE_OK


@njit(cache=True)
def check_poses_serial(positions, rotations, tol):
    """Index of the first bad pose and its problem code, or ``(-1, POSE_OK)`` (small batches)."""
    for q in range(positions.shape[0]):
        code = _pose_code(positions, rotations, q, tol)
        if code != POSE_OK:
            return q, code
    return -1, POSE_OK


@njit(cache=True, parallel=True, fastmath={"contract", "reassoc", "nsz", "arcp"})
def scan_poses(positions, rotations, tol, lower, upper, bounds_tol, outside):
    """One branch-free pass over a batch: is any pose bad, and which lie outside the box.

    Returns ``(any_bad, n_outside)``; ``outside[q]`` is set for every pose. A NaN or inf
    anywhere makes the deviation NaN, which fails the ``dev <= tol`` test, so non-finite
    input is caught without a per-entry branch. Callers locate a bad pose with
    :func:`check_poses_serial`.
    """
    N = positions.shape[0]
    n_chunks = (N + QUERY_CHUNK - 1) // QUERY_CHUNK
    bad = np.zeros(n_chunks, dtype=np.int64)
    n_out = np.zeros(n_chunks, dtype=np.int64)
    lx = lower[0] - bounds_tol
    ly = lower[1] - bounds_tol
    lz = lower[2] - bounds_tol
    ux = upper[0] + bounds_tol
    uy = upper[1] + bounds_tol
    uz = upper[2] + bounds_tol
    for ch in prange(n_chunks):
        nb = 0
        no = 0
        for q in range(ch * QUERY_CHUNK, min(N, (ch + 1) * QUERY_CHUNK)):
            r00 = rotations[q, 0, 0]
            r01 = rotations[q, 0, 1]
            r02 = rotations[q, 0, 2]
            r10 = rotations[q, 1, 0]
            r11 = rotations[q, 1, 1]
            r12 = rotations[q, 1, 2]
            r20 = rotations[q, 2, 0]
            r21 = rotations[q, 2, 1]
            r22 = rotations[q, 2, 2]
            e0 = abs(r00 * r00 + r10 * r10 + r20 * r20 - 1.0)
            e1 = abs(r01 * r01 + r11 * r11 + r21 * r21 - 1.0)
            e2 = abs(r02 * r02 + r12 * r12 + r22 * r22 - 1.0)
            e3 = abs(r00 * r01 + r10 * r11 + r20 * r21)
            e4 = abs(r00 * r02 + r10 * r12 + r20 * r22)
            e5 = abs(r01 * r02 + r11 * r12 + r21 * r22)
            det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
            e6 = abs(det - 1.0)
            x = positions[q, 0]
            y = positions[q, 1]
            z = positions[q, 2]
            e7 = abs(x - x) + abs(y - y) + abs(z - z)  # NaN for NaN or inf
            dev = max(max(max(e0, e1), max(e2, e3)), max(max(e4, e5), e6)) + e7
            nb += 0 if dev <= tol else 1
            o = (x < lx) | (x > ux) | (y < ly) | (y > uy) | (z < lz) | (z > uz)
            outside[q] = o
            no += 1 if o else 0
        bad[ch] = nb
        n_out[ch] = no
    return bad.sum() > 0, n_out.sum()
