"""numba kernels of the field: scalar metrics of packed symmetric 6x6 information matrices."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._k_common import (
    METRIC_DET,
    METRIC_LOGDET,
    METRIC_MIN_EIG,
    METRIC_POSITION_MARGINAL,
    METRIC_POSITION_TRACE,
    METRIC_TRACE,
    PACK_COL,
    PACK_ROW,
)
from .tolerances import JACOBI_RTOL, SINGULAR_PIVOT_RTOL

# ----------------------------------------------------------------------------------------------
# Metrics on packed symmetric 6x6 matrices
# ----------------------------------------------------------------------------------------------


@njit(cache=True)
def unpack(packed, A):
    k = 0
    for i in range(6):
        for j in range(i, 6):
            A[i, j] = packed[k]
            A[j, i] = packed[k]
            k += 1


@njit(cache=True)
def logdet_cholesky(A):
    """``log det A`` for symmetric ``A`` (6x6, overwritten); ``-inf`` if not positive definite."""
    n = A.shape[0]
    dmax = 0.0
    for i in range(n):
        if A[i, i] > dmax:
            dmax = A[i, i]
    if not dmax > 0.0:
        return -np.inf
    thresh = SINGULAR_PIVOT_RTOL * dmax
    total = 0.0
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not s > thresh:
            return -np.inf
        d = math.sqrt(s)
        A[j, j] = d
        total += 2.0 * math.log(d)
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / d
    return total


@njit(cache=True)
def det_lu(A):
    """Determinant by Gaussian elimination with partial pivoting (A overwritten)."""
    n = A.shape[0]
    det = 1.0
    for j in range(n):
        p = j
        best = abs(A[j, j])
        for i in range(j + 1, n):
            if abs(A[i, j]) > best:
                best = abs(A[i, j])
                p = i
        if best == 0.0:
            return 0.0
        if p != j:
            for k in range(n):
                tmp = A[j, k]
                A[j, k] = A[p, k]
                A[p, k] = tmp
            det = -det
        det *= A[j, j]
        for i in range(j + 1, n):
            f = A[i, j] / A[j, j]
            for k in range(j + 1, n):
                A[i, k] -= f * A[j, k]
    return det


@njit(cache=True)
def min_eig_jacobi(A):
    """Smallest eigenvalue of symmetric ``A`` (overwritten) by cyclic Jacobi rotations."""
    n = A.shape[0]
    norm = 0.0
    for i in range(n):
        for j in range(n):
            norm += A[i, j] * A[i, j]
    if norm == 0.0:
        return 0.0
    for _sweep in range(100):
        off = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                off += A[i, j] * A[i, j]
        if off <= JACOBI_RTOL * JACOBI_RTOL * norm:
            break
        for p in range(n):
            for q in range(p + 1, n):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):
                    akp = A[k, p]
                    akq = A[k, q]
                    A[k, p] = c * akp - s * akq
                    A[k, q] = s * akp + c * akq
                for k in range(n):
                    apk = A[p, k]
                    aqk = A[q, k]
                    A[p, k] = c * apk - s * aqk
                    A[q, k] = s * apk + c * aqk
    m = A[0, 0]
    for i in range(1, n):
        if A[i, i] < m:
            m = A[i, i]
    return m


@njit(cache=True)
def packed_metric(packed, metric):
    return packed_metric_into(packed, metric, np.empty((6, 6)))


@njit(cache=True)
def position_schur(A, S):
    """Position marginal ``S = A_tt - A_tr A_rr^-1 A_rt`` (3x3, into ``S``) of symmetric ``A`` (6x6, kept).

    Returns False (``S`` undefined) if the rotation block ``A_rr`` is not positive definite
    (a Cholesky pivot at or below ``SINGULAR_PIVOT_RTOL * max(diag A_rr)``).
    """
    # Cholesky of A_rr into Lr (lower), then X = Lr^-1 A_rt and S = A_tt - X^T X.
    Lr = np.zeros((3, 3))
    dmax = max(A[3, 3], A[4, 4], A[5, 5])
    if not dmax > 0.0:
        return False
    thresh = SINGULAR_PIVOT_RTOL * dmax
    for j in range(3):
        s = A[3 + j, 3 + j]
        for k in range(j):
            s -= Lr[j, k] * Lr[j, k]
        if not s > thresh:
            return False
        d = math.sqrt(s)
        Lr[j, j] = d
        for i in range(j + 1, 3):
            s = A[3 + i, 3 + j]
            for k in range(j):
                s -= Lr[i, k] * Lr[j, k]
            Lr[i, j] = s / d
    X = np.empty((3, 3))
    for c in range(3):  # forward substitution, column c of A_rt
        for i in range(3):
            s = A[3 + i, c]
            for k in range(i):
                s -= Lr[i, k] * X[k, c]
            X[i, c] = s / Lr[i, i]
    for i in range(3):
        for j in range(3):
            s = A[i, j]
            for k in range(3):
                s -= X[k, i] * X[k, j]
            S[i, j] = s
    return True


@njit(cache=True)
def inverse_trace_spd3(S):
    """``tr(S^-1)`` of a symmetric 3x3 ``S``; ``inf`` if it is not positive definite."""
    dmax = max(S[0, 0], S[1, 1], S[2, 2])
    if not dmax > 0.0:
        return np.inf
    thresh = SINGULAR_PIVOT_RTOL * dmax
    L = np.zeros((3, 3))
    for j in range(3):
        s = S[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > thresh:
            return np.inf
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, 3):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    # tr(S^-1) = ||L^-1||_F^2; columns of L^-1 by forward substitution
    total = 0.0
    y = np.empty(3)
    for c in range(3):
        for i in range(3):
            s = 1.0 if i == c else 0.0
            for k in range(i):
                s -= L[i, k] * y[k]
            y[i] = s / L[i, i]
            total += y[i] * y[i]
    return total


@njit(cache=True)
def matrix_metric(A, metric):
    """Metric of a symmetric 6x6 ``A`` (may be overwritten). The one place metric codes are evaluated."""
    if metric == METRIC_TRACE:
        return A[0, 0] + A[1, 1] + A[2, 2] + A[3, 3] + A[4, 4] + A[5, 5]
    if metric == METRIC_POSITION_TRACE:
        return A[0, 0] + A[1, 1] + A[2, 2]
    if metric == METRIC_DET:
        return det_lu(A)
    if metric == METRIC_LOGDET:
        return logdet_cholesky(A)
    if metric == METRIC_MIN_EIG:
        return min_eig_jacobi(A)
    S = np.empty((3, 3))
    if not position_schur(A, S):
        return 0.0
    if metric == METRIC_POSITION_MARGINAL:
        return S[0, 0] + S[1, 1] + S[2, 2]
    return 1.0 / inverse_trace_spd3(S)  # METRIC_POSITION_CRB; 0 where S is singular


@njit(cache=True)
def packed_metric_into(packed, metric, A):
    """Metric of a packed symmetric 6x6 using the scratch matrix ``A`` (6, 6)."""
    if metric == METRIC_TRACE:
        return packed[0] + packed[6] + packed[11] + packed[15] + packed[18] + packed[20]
    if metric == METRIC_POSITION_TRACE:
        return packed[0] + packed[6] + packed[11]
    unpack(packed, A)
    return matrix_metric(A, metric)


@njit(cache=True, parallel=True)
def matrices_metric(mats, metric, out):
    """A metric of (N, 6, 6) symmetric matrices."""
    for q in prange(mats.shape[0]):
        out[q] = matrix_metric(mats[q].copy(), metric)



@njit(cache=True, parallel=True)
def unpack_many(packed, out):
    for q in prange(packed.shape[0]):
        for k in range(21):
            out[q, PACK_ROW[k], PACK_COL[k]] = packed[q, k]
            out[q, PACK_COL[k], PACK_ROW[k]] = packed[q, k]


@njit(cache=True, parallel=True)
def packed_metric_many(packed, metric, out):
    for q in prange(packed.shape[0]):
        out[q] = packed_metric(packed[q], metric)
