"""numba kernels of the field's metrics: everything a metric is, numerically, in one module.

- its integer code (``METRIC_*``; ``field.metrics.METRICS`` maps names to these codes);
- its value on a symmetric 6x6 matrix (:func:`matrix_metric`, and :func:`metric_value` on packed
  storage with caller scratch, the best-view and gradient kernels' form);
- its weights (:func:`metric_value_weights`), the derivative with respect to the matrix that the
  trajectory optimizer's and the best view's gradients chain through.

Adding a metric: a code here, its branch in the three functions, and its ``Metric`` entry in
:mod:`field.metrics` (``CONTRIBUTING.md``).

A metric ``F(I)`` of the (packed) information ``I`` is differentiated through a *weight
vector* ``Gw`` (J,) such that ``dF = sum_j Gw[j] dI[j]`` for every symmetric ``dI``
(off-diagonal weights count twice). ``Gw`` comes from an eigendecomposition
``I = sum_i lam_i v_i v_i^T``: ``d logdet = sum_i (1/lam_i) v_i^T dI v_i``,
``d det = sum_i (prod_{m != i} lam_m) v_i^T dI v_i`` (the adjugate: valid for singular ``I``),
``d min_eig = v_min^T dI v_min`` (simple smallest eigenvalue assumed). The position metrics go
through the Schur complement ``S = I_tt - I_tr W``, ``W = I_rr^-1 I_rt``:
``d tr S = <G, dI>`` with ``G = [[I3, -W^T], [-W, W W^T]]``, and for ``f = 1 / tr S^-1``,
``G = [[Q, -Q W^T], [-W Q, W Q W^T]]`` with ``Q = f^2 S^-2``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._k_common import PACK_COL, PACK_DIAG, PACK_ROW
from .tolerances import JACOBI_RTOL, SINGULAR_PIVOT_RTOL

#: Metric codes (the kernels' dispatch; one table for Python: ``field.metrics.METRICS[name].code``).
METRIC_TRACE = 0
METRIC_DET = 1
METRIC_LOGDET = 2
METRIC_MIN_EIG = 3
METRIC_POSITION_TRACE = 4
METRIC_POSITION_MARGINAL = 5
METRIC_POSITION_CRB = 6

#: Packed entry weights in a Frobenius product of symmetric matrices (1 on the diagonal, 2 off it).
PACK_MULT = np.where(PACK_ROW == PACK_COL, 1.0, 2.0)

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


# ----------------------------------------------------------------------------------------------
# Metric weights: dF = sum_j Gw[j] dI[j] (the trajectory optimizer's and best view's gradients)
# ----------------------------------------------------------------------------------------------


@njit(cache=True)
def jacobi_eigh(A, V, lam):
    """Eigendecomposition of symmetric ``A`` (n, n; overwritten) by cyclic Jacobi rotations.

    ``lam`` (n,) eigenvalues (unsorted), ``V`` (n, n) orthonormal eigenvectors in columns.
    """
    n = A.shape[0]
    norm = 0.0
    for i in range(n):
        for j in range(n):
            V[i, j] = 1.0 if i == j else 0.0
            norm += A[i, j] * A[i, j]
    if norm > 0.0:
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
                    cs = 1.0 / math.sqrt(t * t + 1.0)
                    sn = t * cs
                    for k in range(n):
                        akp = A[k, p]
                        akq = A[k, q]
                        A[k, p] = cs * akp - sn * akq
                        A[k, q] = sn * akp + cs * akq
                    for k in range(n):
                        apk = A[p, k]
                        aqk = A[q, k]
                        A[p, k] = cs * apk - sn * aqk
                        A[q, k] = sn * apk + cs * aqk
                    for k in range(n):
                        vkp = V[k, p]
                        vkq = V[k, q]
                        V[k, p] = cs * vkp - sn * vkq
                        V[k, q] = sn * vkp + cs * vkq
    for i in range(n):
        lam[i] = A[i, i]


@njit(cache=True)
def _chol3_solve(A, r0, B, X):
    """Solve ``A[r0:r0+3, r0:r0+3] X = B`` (3x3 SPD block, B (3, k)) by Cholesky; False if not SPD."""
    L = np.zeros((3, 3))
    dmax = max(A[r0, r0], A[r0 + 1, r0 + 1], A[r0 + 2, r0 + 2])
    if not dmax > 0.0:
        return False
    thresh = SINGULAR_PIVOT_RTOL * dmax
    for j in range(3):
        s = A[r0 + j, r0 + j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > thresh:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, 3):
            s = A[r0 + i, r0 + j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    y = np.empty(3)
    for c in range(B.shape[1]):
        for i in range(3):
            s = B[i, c]
            for k in range(i):
                s -= L[i, k] * y[k]
            y[i] = s / L[i, i]
        for i in range(2, -1, -1):
            s = y[i]
            for k in range(i + 1, 3):
                s -= L[k, i] * X[k, c]
            X[i, c] = s / L[i, i]
    return True


@njit(cache=True)
def _position_metric(A, metric, G):
    """Position metric of the symmetric 6x6 ``A`` and its Frobenius weight matrix ``G`` (6x6).

    ``position_marginal = tr S``, ``position_crb = 1 / tr S^-1`` (0, and ``G`` NaN, where
    ``A_rr`` or ``S`` is not positive definite); the same definitions as ``field.kernels``.
    """
    Art = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            Art[i, j] = A[3 + i, j]
    W = np.empty((3, 3))
    S = np.empty((6, 6))
    value = 0.0
    ok = _chol3_solve(A, 3, Art, W)
    if ok:
        for i in range(3):
            for j in range(3):
                s = A[i, j]
                for k in range(3):
                    s -= A[i, 3 + k] * W[k, j]
                S[i, j] = s
        Q = np.zeros((3, 3))
        if metric == METRIC_POSITION_MARGINAL:
            value = S[0, 0] + S[1, 1] + S[2, 2]
            for i in range(3):
                Q[i, i] = 1.0
        else:
            Sinv = np.empty((3, 3))
            eye = np.zeros((3, 3))
            for i in range(3):
                eye[i, i] = 1.0
            ok = _chol3_solve(S, 0, eye, Sinv)
            if ok:
                tr = Sinv[0, 0] + Sinv[1, 1] + Sinv[2, 2]
                value = 1.0 / tr
                f2 = value * value
                for i in range(3):
                    for j in range(3):
                        s = 0.0
                        for k in range(3):
                            s += Sinv[i, k] * Sinv[k, j]
                        Q[i, j] = f2 * s
    if not ok:
        for i in range(6):
            for j in range(6):
                G[i, j] = np.nan
        return 0.0
    # G_tt = Q, G_tr = -Q W^T, G_rt = -W Q, G_rr = W Q W^T
    WQ = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += W[i, k] * Q[k, j]
            WQ[i, j] = s
    for i in range(3):
        for j in range(3):
            G[i, j] = Q[i, j]
            G[3 + i, j] = -WQ[i, j]
            G[j, 3 + i] = -WQ[i, j]
            s = 0.0
            for k in range(3):
                s += WQ[i, k] * W[j, k]
            G[3 + i, 3 + j] = s
    return value


@njit(cache=True)
def metric_value(packed, metric, A, V, lam):
    """The metric of packed information (J,); ``J = 1`` is a trace value. Scratch A, V, lam."""
    J = packed.shape[0]
    if J == 1:
        return packed[0]
    if metric == METRIC_TRACE or metric == METRIC_POSITION_TRACE:
        s = 0.0
        for d in range(6 if metric == METRIC_TRACE else 3):
            s += packed[PACK_DIAG[d]]
        return s
    unpack(packed, A)
    if metric == METRIC_POSITION_MARGINAL or metric == METRIC_POSITION_CRB:
        return _position_metric(A, metric, V)
    if metric == METRIC_LOGDET:
        return logdet_cholesky(A)
    jacobi_eigh(A, V, lam)
    if metric == METRIC_DET:
        s = 1.0
        for i in range(6):
            s *= lam[i]
        return s
    s = lam[0]
    for i in range(1, 6):
        if lam[i] < s:
            s = lam[i]
    return s


@njit(cache=True)
def metric_value_weights(packed, metric, Gw, A, V, lam):
    """Metric value and its weight vector ``Gw`` (J,): ``dF = sum_j Gw[j] dI[j]``.

    ``Gw`` is NaN where the metric is not differentiable in this sense (``logdet = -inf``).
    """
    J = packed.shape[0]
    if J == 1:
        Gw[0] = 1.0
        return packed[0]
    if metric == METRIC_TRACE or metric == METRIC_POSITION_TRACE:
        s = 0.0
        for k in range(21):
            Gw[k] = 0.0
        for d in range(6 if metric == METRIC_TRACE else 3):
            Gw[PACK_DIAG[d]] = 1.0
            s += packed[PACK_DIAG[d]]
        return s
    if metric == METRIC_POSITION_MARGINAL or metric == METRIC_POSITION_CRB:
        unpack(packed, A)
        value = _position_metric(A, metric, V)  # V (6x6 scratch) receives G
        for k in range(21):
            Gw[k] = PACK_MULT[k] * V[PACK_ROW[k], PACK_COL[k]]
        return value
    w = np.empty(6)
    if metric == METRIC_LOGDET:
        unpack(packed, A)
        value = logdet_cholesky(A)
        if not value > -np.inf:
            for k in range(21):
                Gw[k] = np.nan
            return value
        unpack(packed, A)
        jacobi_eigh(A, V, lam)
        for i in range(6):
            w[i] = 1.0 / lam[i]
    else:
        unpack(packed, A)
        jacobi_eigh(A, V, lam)
        if metric == METRIC_DET:
            value = 1.0
            for i in range(6):
                value *= lam[i]
                p = 1.0
                for m in range(6):
                    if m != i:
                        p *= lam[m]
                w[i] = p
        else:
            imin = 0
            for i in range(1, 6):
                if lam[i] < lam[imin]:
                    imin = i
            value = lam[imin]
            for i in range(6):
                w[i] = 1.0 if i == imin else 0.0
    for k in range(21):
        r = PACK_ROW[k]
        col = PACK_COL[k]
        s = 0.0
        for i in range(6):
            s += w[i] * V[r, i] * V[col, i]
        Gw[k] = PACK_MULT[k] * s
    return value
