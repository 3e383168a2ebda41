"""numba kernels of :mod:`field.gradients` and :mod:`field.bestview`. No validation here.

Self-contained on purpose: numba's on-disk cache does not notice when a jitted function of
*another* module changes, so these kernels call nothing jitted from :mod:`field.kernels`
(which is under active performance work). They re-implement the few pieces they need with
the same conventions, and the tests check them against the field's own queries:

- Kernel storage is viewed as ``(V, K, J)``: ``J = 1`` for a trace kernel (``(V, K)``
  reshaped), ``J = 21`` for an info kernel (packed symmetric 6x6, upper triangle row-major).
- Trilinear interpolation between voxel centers exactly as ``kernels._trilinear_axis``:
  ``g = (x - lower) / vs - 0.5``; ``g <= 0`` and ``g >= n - 1`` are clamped (constant there);
  inside, the lower corner is ``floor(g)`` (capped at ``n - 2``) and the fraction ``g - i``.
- Query coefficients ``c(z)``: quadratic (``basis 0``) or real spherical harmonics scaled by
  ``h_l`` (``basis 1``; the per-(l, m) normalization times ``h_l`` arrives as ``scale``).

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
import types

import numpy as np
from numba import njit, prange

from .tolerances import JACOBI_RTOL, SINGULAR_PIVOT_RTOL

_FM = {"reassoc", "contract", "nsz", "arcp"}  # fast math without nnan/ninf: NaN/inf stay meaningful

# Metric codes of these kernels (mapped from metric names in Python; see gradients._METRIC_CODES).
M_TRACE = 0
M_DET = 1
M_LOGDET = 2
M_MIN_EIG = 3
M_POSITION_TRACE = 4
M_POSITION_MARGINAL = 5
M_POSITION_CRB = 6

# Packed (row, col) of the 21 upper-triangle entries, row-major, and the weight of an entry in
# a Frobenius product of symmetric matrices (1 on the diagonal, 2 off it).
PACK_ROW = np.array([i for i in range(6) for j in range(i, 6)], dtype=np.int64)
PACK_COL = np.array([j for i in range(6) for j in range(i, 6)], dtype=np.int64)
PACK_MULT = np.where(PACK_ROW == PACK_COL, 1.0, 2.0)
PACK_DIAG = np.array([k for k in range(21) if PACK_ROW[k] == PACK_COL[k]], dtype=np.int64)

#: Poses per parallel work item (scratch arrays are allocated once per chunk).
CHUNK = 256

#: Exact yaw: polynomial coefficients below this fraction of the trigonometric coefficients'
#: size count as zero (the quartic's degree drops), and a Newton polish step longer than
#: ``YAW_NEWTON_MAX_STEP`` rad is not taken (the root was not near a critical point).
YAW_LEADING_COEFF_RTOL = 1e-15
YAW_NEWTON_MAX_STEP = 0.1


# ----------------------------------------------------------------------------------------------
# Grid: interpolation weights and their derivatives
# ----------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def axis_weights(x, lo, vs, n, trilinear):
    """One axis: ``(i, f, df, count)``: lower corner index, fraction, ``d f / d x`` (1/m), and
    the number of corners (1 or 2) that take part.

    Nearest: the voxel containing ``x`` (clamped), ``f = df = 0``, one corner. Trilinear: as
    ``kernels._trilinear_axis``; ``df = 1/vs`` strictly inside ``0 < g < n - 1`` and 0 in the
    clamped border half-voxels. At an interior cell face (``g`` an integer) the cell above is
    used, so the gradient there is the one-sided derivative from the +x side.
    """
    if not trilinear:
        i = int(math.floor((x - lo) / vs))
        if i < 0:
            i = 0
        elif i > n - 1:
            i = n - 1
        return i, 0.0, 0.0, 1
    if n == 1:
        return 0, 0.0, 0.0, 1
    g = (x - lo) / vs - 0.5
    if g <= 0.0:
        return 0, 0.0, 0.0, 2
    if g >= n - 1:
        return n - 2, 1.0, 0.0, 2
    i = int(math.floor(g))
    if i > n - 2:
        i = n - 2
    return i, g - i, 1.0 / vs, 2


@njit(cache=True, inline="always")
def corner_weight(c, f, df):
    """Weight of corner ``c`` (0 or 1) along one axis and its derivative."""
    if c == 1:
        return f, df
    return 1.0 - f, -df


# ----------------------------------------------------------------------------------------------
# Query coefficients c(z) and their Jacobian dc/dz (ambient, as polynomials in z)
# ----------------------------------------------------------------------------------------------


@njit(cache=True)
def coeffs_grad(kind, L, params, scale, x, y, z, c, dc):
    """``c[k] = c_k(z)`` (K,) and ``dc[a, k] = d c_k / d z_a`` (3, K).

    ``c`` is differentiated as the polynomial in ``(x, y, z)`` that the recurrences evaluate;
    any polynomial extension off the unit sphere has the same tangential derivative, which
    is all a rotation gradient uses.
    """
    K = c.shape[0]
    for a in range(3):
        for k in range(K):
            dc[a, k] = 0.0
    if kind == 0:
        a0 = params[0]
        a1 = params[1]
        a2 = params[2]
        c[0] = a0
        c[1] = a1 * x
        c[2] = a1 * y
        c[3] = a1 * z
        c[4] = a2 * x * x
        c[5] = 2.0 * a2 * x * y
        c[6] = 2.0 * a2 * x * z
        c[7] = a2 * y * y
        c[8] = 2.0 * a2 * y * z
        c[9] = a2 * z * z
        dc[0, 1] = a1
        dc[1, 2] = a1
        dc[2, 3] = a1
        dc[0, 4] = 2.0 * a2 * x
        dc[0, 5] = 2.0 * a2 * y
        dc[1, 5] = 2.0 * a2 * x
        dc[0, 6] = 2.0 * a2 * z
        dc[2, 6] = 2.0 * a2 * x
        dc[1, 7] = 2.0 * a2 * y
        dc[1, 8] = 2.0 * a2 * z
        dc[2, 8] = 2.0 * a2 * y
        dc[2, 9] = 2.0 * a2 * z
        return
    # Real spherical harmonics (no Condon-Shortley phase), the recurrence of
    # kernels.real_sph_harm: Y = scale * P_l^m(z)/sin^m * Re/Im (x + i y)^m, differentiated.
    cm = 1.0  # Re (x + i y)^m
    sm = 0.0  # Im (x + i y)^m
    cp = 0.0  # Re (x + i y)^(m-1)
    sp = 0.0  # Im (x + i y)^(m-1)
    pmm = 1.0
    for m in range(L + 1):
        if m > 0:
            pmm *= 2.0 * m - 1.0
            cp = cm
            sp = sm
            c_new = cm * x - sm * y
            sm = cm * y + sm * x
            cm = c_new
        # d/dx (x+iy)^m = m (x+iy)^(m-1), d/dy = i m (x+iy)^(m-1)
        dcm_x = m * cp
        dcm_y = -m * sp
        dsm_x = m * sp
        dsm_y = m * cp
        p_lm2 = 0.0
        p_lm1 = pmm
        d_lm2 = 0.0
        d_lm1 = 0.0
        for l in range(m, L + 1):
            if l == m:
                p = pmm
                dp = 0.0
            elif l == m + 1:
                p = z * (2.0 * m + 1.0) * pmm
                dp = (2.0 * m + 1.0) * pmm
            else:
                p = (z * (2.0 * l - 1.0) * p_lm1 - (l + m - 1.0) * p_lm2) / (l - m)
                dp = ((2.0 * l - 1.0) * (p_lm1 + z * d_lm1) - (l + m - 1.0) * d_lm2) / (l - m)
            if l > m:
                p_lm2 = p_lm1
                p_lm1 = p
                d_lm2 = d_lm1
                d_lm1 = dp
            else:
                p_lm2 = 0.0
                p_lm1 = p
                d_lm2 = 0.0
                d_lm1 = dp
            if m == 0:
                k = l * l + l
                s = scale[k]
                c[k] = s * p
                dc[2, k] = s * dp
            else:
                k = l * l + l + m
                s = scale[k]
                c[k] = s * p * cm
                dc[0, k] = s * p * dcm_x
                dc[1, k] = s * p * dcm_y
                dc[2, k] = s * dp * cm
                k = l * l + l - m
                s = scale[k]
                c[k] = s * p * sm
                dc[0, k] = s * p * dsm_x
                dc[1, k] = s * p * dsm_y
                dc[2, k] = s * dp * sm


# ----------------------------------------------------------------------------------------------
# Small symmetric matrices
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
def logdet_cholesky(A):
    """``log det A`` (A 6x6 symmetric, overwritten); ``-inf`` if not positive definite.

    Same rule as ``kernels.logdet_cholesky``: a pivot at or below
    ``SINGULAR_PIVOT_RTOL * max(diag A)`` counts as singular.
    """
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
def unpack(packed, A):
    for k in range(21):
        A[PACK_ROW[k], PACK_COL[k]] = packed[k]
        A[PACK_COL[k], PACK_ROW[k]] = packed[k]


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
        if metric == M_POSITION_MARGINAL:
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
    if metric == M_TRACE or metric == M_POSITION_TRACE:
        s = 0.0
        for d in range(6 if metric == M_TRACE else 3):
            s += packed[PACK_DIAG[d]]
        return s
    unpack(packed, A)
    if metric == M_POSITION_MARGINAL or metric == M_POSITION_CRB:
        return _position_metric(A, metric, V)
    if metric == M_LOGDET:
        return logdet_cholesky(A)
    jacobi_eigh(A, V, lam)
    if metric == M_DET:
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
    if metric == M_TRACE or metric == M_POSITION_TRACE:
        s = 0.0
        for k in range(21):
            Gw[k] = 0.0
        for d in range(6 if metric == M_TRACE else 3):
            Gw[PACK_DIAG[d]] = 1.0
            s += packed[PACK_DIAG[d]]
        return s
    if metric == M_POSITION_MARGINAL or metric == M_POSITION_CRB:
        unpack(packed, A)
        value = _position_metric(A, metric, V)  # V (6x6 scratch) receives G
        for k in range(21):
            Gw[k] = PACK_MULT[k] * V[PACK_ROW[k], PACK_COL[k]]
        return value
    w = np.empty(6)
    if metric == M_LOGDET:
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
        if metric == M_DET:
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


# ----------------------------------------------------------------------------------------------
# Gradient query
# ----------------------------------------------------------------------------------------------


@njit(cache=True, parallel=True, fastmath=_FM)
def gradient_query(kernel, lower, vs, shape, kind, L, params, scale, positions, rotations, trilinear, metric,
                   value, d_position, d_rotation):  # fmt: skip
    """Metric value and analytic gradients per pose.

    kernel : (V, K, J); positions : (N, 3); rotations : (N, 3, 3) R_world_cam.
    value : (N,); d_position : (N, 3) (per m); d_rotation : (N, 3) (per rad, left/world
    perturbation ``R' = Exp(phi) R``): ``d_rotation = z x dF/dz``.
    """
    N = positions.shape[0]
    K = kernel.shape[1]
    J = kernel.shape[2]
    nx = shape[0]
    ny = shape[1]
    nz = shape[2]
    n_chunks = (N + CHUNK - 1) // CHUNK
    for ch in prange(n_chunks):
        c = np.empty(K)
        dc = np.empty((3, K))
        corner_w = np.empty(8)
        corner_row = np.empty(8, dtype=np.int64)
        packed = np.empty(J)
        dpacked = np.empty((3, J))
        Gw = np.empty(J)
        s = np.empty(K)
        A = np.empty((6, 6))
        Vm = np.empty((6, 6))
        lam = np.empty(6)
        for q in range(ch * CHUNK, min(N, (ch + 1) * CHUNK)):
            zx = rotations[q, 0, 2]
            zy = rotations[q, 1, 2]
            zz = rotations[q, 2, 2]
            coeffs_grad(kind, L, params, scale, zx, zy, zz, c, dc)
            ix, fx, dfx, cnx = axis_weights(positions[q, 0], lower[0], vs, nx, trilinear)
            iy, fy, dfy, cny = axis_weights(positions[q, 1], lower[1], vs, ny, trilinear)
            iz, fz, dfz, cnz = axis_weights(positions[q, 2], lower[2], vs, nz, trilinear)
            for j in range(J):
                packed[j] = 0.0
                dpacked[0, j] = 0.0
                dpacked[1, j] = 0.0
                dpacked[2, j] = 0.0
            n_corners = 0
            for cx in range(cnx):
                wx, gx = corner_weight(cx, fx, dfx)
                for cy in range(cny):
                    wy, gy = corner_weight(cy, fy, dfy)
                    for cz in range(cnz):
                        wz, gz = corner_weight(cz, fz, dfz)
                        w = wx * wy * wz
                        w0 = gx * wy * wz
                        w1 = wx * gy * wz
                        w2 = wx * wy * gz
                        if w == 0.0 and w0 == 0.0 and w1 == 0.0 and w2 == 0.0:
                            continue
                        row = ((ix + cx) * ny + iy + cy) * nz + iz + cz
                        for j in range(J):
                            acc = 0.0
                            for k in range(K):
                                acc += c[k] * kernel[row, k, j]
                            packed[j] += w * acc
                            dpacked[0, j] += w0 * acc
                            dpacked[1, j] += w1 * acc
                            dpacked[2, j] += w2 * acc
                        corner_w[n_corners] = w
                        corner_row[n_corners] = row
                        n_corners += 1
            val = metric_value_weights(packed, metric, Gw, A, Vm, lam)
            value[q] = val
            for a in range(3):
                acc = 0.0
                for j in range(J):
                    acc += Gw[j] * dpacked[a, j]
                d_position[q, a] = acc
            # s_k = sum_j Gw_j kernel_k,j (interpolated); dF/dz_a = sum_k dc[a, k] s_k
            for k in range(K):
                s[k] = 0.0
            for n_c in range(n_corners):
                w = corner_w[n_c]
                if w == 0.0:
                    continue
                row = corner_row[n_c]
                for k in range(K):
                    acc = 0.0
                    for j in range(J):
                        acc += Gw[j] * kernel[row, k, j]
                    s[k] += w * acc
            g0 = 0.0
            g1 = 0.0
            g2 = 0.0
            for k in range(K):
                g0 += dc[0, k] * s[k]
                g1 += dc[1, k] * s[k]
                g2 += dc[2, k] * s[k]
            d_rotation[q, 0] = zy * g2 - zz * g1
            d_rotation[q, 1] = zz * g0 - zx * g2
            d_rotation[q, 2] = zx * g1 - zy * g0


# ----------------------------------------------------------------------------------------------
# Best view: objective at a fixed position
# ----------------------------------------------------------------------------------------------


@njit(cache=True)
def interpolate_kernel(kernel, lower, vs, shape, x, y, z, trilinear, kp):
    """``kp`` (K, J): the kernel interpolated (or nearest) at position ``(x, y, z)``."""
    K = kernel.shape[1]
    J = kernel.shape[2]
    nx = shape[0]
    ny = shape[1]
    nz = shape[2]
    ix, fx, dfx, cnx = axis_weights(x, lower[0], vs, nx, trilinear)
    iy, fy, dfy, cny = axis_weights(y, lower[1], vs, ny, trilinear)
    iz, fz, dfz, cnz = axis_weights(z, lower[2], vs, nz, trilinear)
    for k in range(K):
        for j in range(J):
            kp[k, j] = 0.0
    for cx in range(cnx):
        wx, _ = corner_weight(cx, fx, dfx)
        for cy in range(cny):
            wy, _ = corner_weight(cy, fy, dfy)
            for cz in range(cnz):
                wz, _ = corner_weight(cz, fz, dfz)
                w = wx * wy * wz
                if w == 0.0:
                    continue
                row = ((ix + cx) * ny + iy + cy) * nz + iz + cz
                for k in range(K):
                    for j in range(J):
                        kp[k, j] += w * kernel[row, k, j]


@njit(cache=True, inline="always")
def _contract(kp, c, packed):
    """``packed[j] = sum_k c[k] kp[k, j]`` for the interpolated kernel ``kp`` (K, J)."""
    for j in range(kp.shape[1]):
        acc = 0.0
        for k in range(kp.shape[0]):
            acc += c[k] * kp[k, j]
        packed[j] = acc


@njit(cache=True)
def objective(kp, kind, L, params, scale, metric, zx, zy, zz, c, dc, packed, A, V, lam):
    """Metric at optical axis ``z`` for the fixed interpolated kernel ``kp`` (K, J)."""
    coeffs_grad(kind, L, params, scale, zx, zy, zz, c, dc)
    _contract(kp, c, packed)
    return metric_value(packed, metric, A, V, lam)


@njit(cache=True)
def objective_grad(kp, kind, L, params, scale, metric, zx, zy, zz, c, dc, packed, Gw, A, V, lam, g):
    """Metric at ``z`` and its ambient z-gradient ``g`` (3,) (NaN where undefined)."""
    K = kp.shape[0]
    J = kp.shape[1]
    coeffs_grad(kind, L, params, scale, zx, zy, zz, c, dc)
    _contract(kp, c, packed)
    val = metric_value_weights(packed, metric, Gw, A, V, lam)
    g[0] = 0.0
    g[1] = 0.0
    g[2] = 0.0
    for k in range(K):
        sk = 0.0
        for j in range(J):
            sk += Gw[j] * kp[k, j]
        g[0] += dc[0, k] * sk
        g[1] += dc[1, k] * sk
        g[2] += dc[2, k] * sk
    return val


@njit(cache=True)
def sphere_ascent(kp, kind, L, params, scale, metric, z0, max_iter, angle_tol, max_step, armijo, out_z,
                  c, dc, packed, Gw, A, V, lam):  # fmt: skip
    """Riemannian gradient ascent on the unit sphere from ``z0``; writes ``out_z``, returns F.

    Step: along the great circle in the direction of the tangential gradient ``g``, angle
    ``theta = alpha |g|`` (at most ``max_step``), accepted when the Armijo condition
    ``F(z') >= F(z) + armijo * theta * |g|`` holds; ``alpha`` halves on rejection; after an
    accepted step the next trial ``alpha`` is the Barzilai-Borwein step ``s.s / s.y`` (``s``
    the step, ``y`` the decrease of the tangential gradient), or twice the last one if
    ``s.y <= 0``. Stops when the attempted angle drops below ``angle_tol`` (rad), when
    the gradient vanishes or is undefined, or after ``max_iter`` accepted steps.
    """
    g = np.empty(3)
    zx = z0[0]
    zy = z0[1]
    zz = z0[2]
    F = objective_grad(kp, kind, L, params, scale, metric, zx, zy, zz, c, dc, packed, Gw, A, V, lam, g)
    theta = max_step
    alpha = -1.0
    if F > -np.inf:
        for _it in range(max_iter):
            gd = g[0] * zx + g[1] * zy + g[2] * zz
            tx = g[0] - gd * zx
            ty = g[1] - gd * zy
            tz = g[2] - gd * zz
            gn = math.sqrt(tx * tx + ty * ty + tz * tz)
            if not gn > 0.0 or not math.isfinite(gn):
                break
            if alpha < 0.0:
                alpha = max_step / gn
            ux = tx / gn
            uy = ty / gn
            uz = tz / gn
            accepted = False
            while True:
                theta = alpha * gn
                if theta > max_step:
                    theta = max_step
                    alpha = theta / gn
                if theta < angle_tol:
                    break
                ct = math.cos(theta)
                st = math.sin(theta)
                nx_ = ct * zx + st * ux
                ny_ = ct * zy + st * uy
                nz_ = ct * zz + st * uz
                r = 1.0 / math.sqrt(nx_ * nx_ + ny_ * ny_ + nz_ * nz_)
                nx_ *= r
                ny_ *= r
                nz_ *= r
                Fn = objective(kp, kind, L, params, scale, metric, nx_, ny_, nz_, c, dc, packed, A, V, lam)
                if Fn >= F + armijo * theta * gn:
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                break
            sx = nx_ - zx
            sy = ny_ - zy
            sz = nz_ - zz
            zx = nx_
            zy = ny_
            zz = nz_
            F = objective_grad(kp, kind, L, params, scale, metric, zx, zy, zz, c, dc, packed, Gw, A, V, lam, g)
            # Barzilai-Borwein trial step from the change of the tangential gradient.
            gd = g[0] * zx + g[1] * zy + g[2] * zz
            yx = tx - (g[0] - gd * zx)
            yy = ty - (g[1] - gd * zy)
            yz = tz - (g[2] - gd * zz)
            sty = sx * yx + sy * yy + sz * yz
            if sty > 0.0:
                alpha = (sx * sx + sy * sy + sz * sz) / sty
            else:
                alpha *= 2.0
    out_z[0] = zx
    out_z[1] = zy
    out_z[2] = zz
    return F


@njit(cache=True, parallel=True)
def best_view_ascent(kernel, lower, vs, shape, kind, L, params, scale, positions, trilinear, metric, starts,
                     n_ascend, max_iter, angle_tol, max_step, armijo, out_z, out_value):  # fmt: skip
    """Best optical axis per position: evaluate ``starts`` (S, 3), ascend from the best
    ``n_ascend`` of them, keep the best result (never worse than the best start)."""
    N = positions.shape[0]
    K = kernel.shape[1]
    J = kernel.shape[2]
    S = starts.shape[0]
    n_chunks = (N + CHUNK - 1) // CHUNK
    for ch in prange(n_chunks):
        kp = np.empty((K, J))
        c = np.empty(K)
        dc = np.empty((3, K))
        packed = np.empty(J)
        Gw = np.empty(J)
        A = np.empty((6, 6))
        V = np.empty((6, 6))
        lam = np.empty(6)
        vals = np.empty(S)
        zb = np.empty(3)
        for q in range(ch * CHUNK, min(N, (ch + 1) * CHUNK)):
            interpolate_kernel(kernel, lower, vs, shape, positions[q, 0], positions[q, 1], positions[q, 2],
                               trilinear, kp)  # fmt: skip
            for i in range(S):
                v = objective(kp, kind, L, params, scale, metric, starts[i, 0], starts[i, 1], starts[i, 2],
                              c, dc, packed, A, V, lam)  # fmt: skip
                vals[i] = v if v == v else -np.inf
            order = np.argsort(-vals)
            best = vals[order[0]]
            out_z[q, 0] = starts[order[0], 0]
            out_z[q, 1] = starts[order[0], 1]
            out_z[q, 2] = starts[order[0], 2]
            for r in range(min(n_ascend, S)):
                i = order[r]
                F = sphere_ascent(kp, kind, L, params, scale, metric, starts[i], max_iter, angle_tol, max_step,
                                  armijo, zb, c, dc, packed, Gw, A, V, lam)  # fmt: skip
                if F > best:
                    best = F
                    out_z[q, 0] = zb[0]
                    out_z[q, 1] = zb[1]
                    out_z[q, 2] = zb[2]
            out_value[q] = best


# ----------------------------------------------------------------------------------------------
# Best view: exact solution for a quadratic trace objective
# ----------------------------------------------------------------------------------------------


@njit(cache=True)
def trace_moments(kp, out):
    """Trace-contract an interpolated kernel (K, J) into (K,) scalar coefficients."""
    K = kp.shape[0]
    J = kp.shape[1]
    for k in range(K):
        if J == 1:
            out[k] = kp[k, 0]
        else:
            s = 0.0
            for d in range(6):
                s += kp[k, PACK_DIAG[d]]
            out[k] = s


@njit(cache=True)
def sphere_quadratic_max(Q, q, degenerate_rtol, root_rtol, z):
    """Global maximizer of ``z^T Q z + q . z`` over ``|z| = 1`` (Q 3x3 symmetric); writes z.

    Eigen-coordinates ``Q = U diag(lam) U^T`` (``lam_1`` largest), ``beta = U^T q / 2``. The
    maximizer solves ``(mu I - Q) z = q / 2`` with ``mu = lam_1 + delta``, ``delta >= 0``:
    ``z_i = beta_i / (g_i + delta)``, ``g_i = lam_1 - lam_i``. ``delta`` is the root of the
    secular equation ``sum_i beta_i^2 / (g_i + delta)^2 = 1`` in ``[|beta_top|, |beta|]``
    (safeguarded Newton on ``1/|z(delta)| - 1``, the Moré-Sorensen form). Eigenvalues within
    ``degenerate_rtol`` of ``lam_1`` form the top eigenspace ("top"). Hard case: ``beta_top``
    (negligibly) zero and ``sum_{non-top} beta_i^2 / g_i^2 <= 1``: ``delta = 0`` and the
    missing length goes along the top eigenspace (then the maximizer is not unique).
    """
    A = np.empty((3, 3))
    U = np.empty((3, 3))
    lam = np.empty(3)
    for i in range(3):
        for j in range(3):
            A[i, j] = Q[i, j]
    jacobi_eigh(A, U, lam)
    top = 0
    for i in range(1, 3):
        if lam[i] > lam[top]:
            top = i
    lam1 = lam[top]
    beta = np.empty(3)
    bn2 = 0.0
    for i in range(3):
        beta[i] = 0.5 * (U[0, i] * q[0] + U[1, i] * q[1] + U[2, i] * q[2])
        bn2 += beta[i] * beta[i]
    bnorm = math.sqrt(bn2)
    lscale = max(abs(lam[0]), abs(lam[1]), abs(lam[2]))
    tol = degenerate_rtol * max(lscale, bnorm)
    is_top = np.zeros(3, dtype=np.bool_)
    gap = np.empty(3)
    bt2 = 0.0
    for i in range(3):
        gap[i] = lam1 - lam[i]
        if gap[i] <= tol:
            is_top[i] = True
            gap[i] = 0.0
            bt2 += beta[i] * beta[i]
    btop = math.sqrt(bt2)
    coef = np.zeros(3)
    if bnorm == 0.0:
        coef[top] = 1.0
    else:
        r0 = 0.0
        for i in range(3):
            if not is_top[i]:
                r0 += (beta[i] / gap[i]) ** 2
        if btop <= degenerate_rtol * bnorm and r0 <= 1.0:
            # hard case
            for i in range(3):
                if not is_top[i]:
                    coef[i] = beta[i] / gap[i]
            tau = math.sqrt(max(0.0, 1.0 - r0))
            if btop > 0.0:
                for i in range(3):
                    if is_top[i]:
                        coef[i] = tau * beta[i] / btop
            else:
                coef[top] = tau
        else:
            lo = btop
            hi = bnorm
            d = hi
            for _it in range(200):
                phi = 0.0
                dphi = 0.0
                for i in range(3):
                    if beta[i] == 0.0:
                        continue
                    e = gap[i] + d
                    t2 = beta[i] * beta[i] / (e * e)
                    phi += t2
                    dphi -= 2.0 * t2 / e
                psi = 1.0 / math.sqrt(phi) - 1.0
                if psi == 0.0:
                    break
                if psi < 0.0:
                    lo = d
                else:
                    hi = d
                if hi - lo <= root_rtol * hi:
                    break
                dpsi = -0.5 * dphi / (phi * math.sqrt(phi))
                dn = d - psi / dpsi if dpsi > 0.0 else -1.0
                if not (dn > lo and dn < hi):
                    dn = math.sqrt(lo * hi) if lo > 0.0 else 0.5 * (lo + hi)
                d = dn
            for i in range(3):
                coef[i] = beta[i] / (gap[i] + d) if beta[i] != 0.0 else 0.0
    n2 = 0.0
    for a in range(3):
        z[a] = U[a, 0] * coef[0] + U[a, 1] * coef[1] + U[a, 2] * coef[2]
        n2 += z[a] * z[a]
    r = 1.0 / math.sqrt(n2)
    for a in range(3):
        z[a] *= r


@njit(cache=True)
def quadratic_form(kt, params, Q, q):
    """Split the quadratic trace objective ``a0 k0 + a1 b.z + a2 z^T A z`` into Q, q; returns
    the constant ``a0 k0``."""
    a0 = params[0]
    a1 = params[1]
    a2 = params[2]
    Q[0, 0] = a2 * kt[4]
    Q[0, 1] = a2 * kt[5]
    Q[0, 2] = a2 * kt[6]
    Q[1, 1] = a2 * kt[7]
    Q[1, 2] = a2 * kt[8]
    Q[2, 2] = a2 * kt[9]
    Q[1, 0] = Q[0, 1]
    Q[2, 0] = Q[0, 2]
    Q[2, 1] = Q[1, 2]
    q[0] = a1 * kt[1]
    q[1] = a1 * kt[2]
    q[2] = a1 * kt[3]
    return a0 * kt[0]


@njit(cache=True, parallel=True)
def best_view_quadratic_trace(kernel, lower, vs, shape, params, positions, trilinear, degenerate_rtol, root_rtol,
                              out_z, out_value):  # fmt: skip
    """Exact best optical axis of the quadratic trace objective per position."""
    N = positions.shape[0]
    K = kernel.shape[1]
    J = kernel.shape[2]
    n_chunks = (N + CHUNK - 1) // CHUNK
    for ch in prange(n_chunks):
        kp = np.empty((K, J))
        kt = np.empty(K)
        Q = np.empty((3, 3))
        qv = np.empty(3)
        z = np.empty(3)
        for p in range(ch * CHUNK, min(N, (ch + 1) * CHUNK)):
            interpolate_kernel(kernel, lower, vs, shape, positions[p, 0], positions[p, 1], positions[p, 2],
                               trilinear, kp)  # fmt: skip
            trace_moments(kp, kt)
            const = quadratic_form(kt, params, Q, qv)
            sphere_quadratic_max(Q, qv, degenerate_rtol, root_rtol, z)
            val = const
            for a in range(3):
                val += qv[a] * z[a]
                for b in range(3):
                    val += z[a] * Q[a, b] * z[b]
                out_z[p, a] = z[a]
            out_value[p] = val


# ----------------------------------------------------------------------------------------------
# Best yaw
# ----------------------------------------------------------------------------------------------


@njit(cache=True)
def _trig_eval(A0, A1, B1, A2, B2, t):
    return A0 + A1 * math.cos(t) + B1 * math.sin(t) + A2 * math.cos(2.0 * t) + B2 * math.sin(2.0 * t)


@njit(cache=True, inline="always")
def _trig_derivatives(A1, B1, A2, B2, t):
    c1 = math.cos(t)
    s1 = math.sin(t)
    c2 = math.cos(2.0 * t)
    s2 = math.sin(2.0 * t)
    return -A1 * s1 + B1 * c1 - 2.0 * A2 * s2 + 2.0 * B2 * c2, -A1 * c1 - B1 * s1 - 4.0 * A2 * c2 - 4.0 * B2 * s2


@njit(cache=True, parallel=True)
def best_yaw_quadratic_trace(kernel, lower, vs, shape, params, positions, trilinear, w, n_guard, unit_tol,
                             newton_iter, out_yaw, out_value):  # fmt: skip
    """Exact best yaw of the quadratic trace objective, optical axis ``z = Rz(yaw) w``.

    ``f(yaw) = A0 + A1 cos + B1 sin + A2 cos 2yaw + B2 sin 2yaw``. Its critical points are
    the unit-modulus roots of ``w^2 f'(yaw)``, a degree-4 polynomial in ``e^{i yaw}``
    (companion-matrix roots via ``np.roots``), each polished by Newton steps on ``f'``; the
    best of them and of ``n_guard`` equally spaced yaws (a guard against ill-conditioned,
    e.g. double, roots) is returned.
    """
    N = positions.shape[0]
    K = kernel.shape[1]
    J = kernel.shape[2]
    n_chunks = (N + CHUNK - 1) // CHUNK
    wx = w[0]
    wy = w[1]
    wz = w[2]
    for ch in prange(n_chunks):
        kp = np.empty((K, J))
        kt = np.empty(K)
        Q = np.empty((3, 3))
        qv = np.empty(3)
        poly = np.empty(5, dtype=np.complex128)
        for p in range(ch * CHUNK, min(N, (ch + 1) * CHUNK)):
            interpolate_kernel(kernel, lower, vs, shape, positions[p, 0], positions[p, 1], positions[p, 2],
                               trilinear, kp)  # fmt: skip
            trace_moments(kp, kt)
            const = quadratic_form(kt, params, Q, qv)
            # z = p0 + cos * a + sin * b
            p0 = (0.0, 0.0, wz)
            av = (wx, wy, 0.0)
            bv = (-wy, wx, 0.0)
            Qp0 = np.zeros(3)
            Qa = np.zeros(3)
            Qb = np.zeros(3)
            for i in range(3):
                for j in range(3):
                    Qp0[i] += Q[i, j] * p0[j]
                    Qa[i] += Q[i, j] * av[j]
                    Qb[i] += Q[i, j] * bv[j]
            p0Qp0 = 0.0
            aQa = 0.0
            bQb = 0.0
            aQb = 0.0
            aQp0 = 0.0
            bQp0 = 0.0
            qp0 = 0.0
            qa = 0.0
            qb = 0.0
            for i in range(3):
                p0Qp0 += p0[i] * Qp0[i]
                aQa += av[i] * Qa[i]
                bQb += bv[i] * Qb[i]
                aQb += av[i] * Qb[i]
                aQp0 += av[i] * Qp0[i]
                bQp0 += bv[i] * Qp0[i]
                qp0 += qv[i] * p0[i]
                qa += qv[i] * av[i]
                qb += qv[i] * bv[i]
            A0 = const + p0Qp0 + qp0 + 0.5 * (aQa + bQb)
            A1 = 2.0 * aQp0 + qa
            B1 = 2.0 * bQp0 + qb
            A2 = 0.5 * (aQa - bQb)
            B2 = aQb
            best_t = 0.0
            best_f = -np.inf
            for gi in range(n_guard):
                t = -math.pi + 2.0 * math.pi * gi / n_guard
                f = _trig_eval(A0, A1, B1, A2, B2, t)
                if f > best_f:
                    best_f = f
                    best_t = t
            # f'(t) = sum_k d_k e^{ikt}: d_2 = B2 + i A2, d_1 = (B1 + i A1) / 2, d_0 = 0
            poly[0] = complex(B2, A2)
            poly[1] = complex(0.5 * B1, 0.5 * A1)
            poly[2] = 0.0
            poly[3] = complex(0.5 * B1, -0.5 * A1)
            poly[4] = complex(B2, -A2)
            scale = abs(A1) + abs(B1) + abs(A2) + abs(B2)
            if scale > 0.0:
                # strip leading zeros (np.roots needs a non-zero leading coefficient)
                start = 0
                while start < 4 and abs(poly[start]) <= YAW_LEADING_COEFF_RTOL * scale:
                    start += 1
                if start < 4:
                    roots = np.roots(poly[start:])
                    for r in roots:
                        mod = abs(r)
                        if abs(mod - 1.0) > unit_tol:
                            continue
                        t = math.atan2(r.imag, r.real)
                        for _it in range(newton_iter):
                            d1, d2 = _trig_derivatives(A1, B1, A2, B2, t)
                            if d2 == 0.0:
                                break
                            step = d1 / d2
                            if abs(step) > YAW_NEWTON_MAX_STEP:
                                break
                            t -= step
                        f = _trig_eval(A0, A1, B1, A2, B2, t)
                        if f > best_f:
                            best_f = f
                            best_t = t
            best_t = math.atan2(math.sin(best_t), math.cos(best_t))
            out_yaw[p] = best_t
            out_value[p] = best_f


@njit(cache=True, inline="always")
def _yaw_objective(kp, kind, L, params, scale, metric, w, t, c, dc, packed, A, V, lam):
    ct = math.cos(t)
    st = math.sin(t)
    return objective(kp, kind, L, params, scale, metric, ct * w[0] - st * w[1], st * w[0] + ct * w[1], w[2],
                     c, dc, packed, A, V, lam)  # fmt: skip


@njit(cache=True, parallel=True)
def best_yaw_search(kernel, lower, vs, shape, kind, L, params, scale, positions, trilinear, metric, w, n_yaw,
                    n_refine, yaw_tol, out_yaw, out_value):  # fmt: skip
    """Best yaw of any objective: ``n_yaw`` equally spaced yaws, then golden-section search on
    ``[t_i - h, t_i + h]`` (``h = 2 pi / n_yaw``) around the best ``n_refine`` local maxima of
    the samples, down to a bracket of ``yaw_tol`` rad. The best value seen is kept, so the
    result is never worse than the best sample."""
    N = positions.shape[0]
    K = kernel.shape[1]
    J = kernel.shape[2]
    n_chunks = (N + CHUNK - 1) // CHUNK
    h = 2.0 * math.pi / n_yaw
    invphi = (math.sqrt(5.0) - 1.0) / 2.0
    for ch in prange(n_chunks):
        kp = np.empty((K, J))
        c = np.empty(K)
        dc = np.empty((3, K))
        packed = np.empty(J)
        A = np.empty((6, 6))
        V = np.empty((6, 6))
        lam = np.empty(6)
        vals = np.empty(n_yaw)
        keys = np.empty(n_yaw)
        for p in range(ch * CHUNK, min(N, (ch + 1) * CHUNK)):
            interpolate_kernel(kernel, lower, vs, shape, positions[p, 0], positions[p, 1], positions[p, 2],
                               trilinear, kp)  # fmt: skip
            for i in range(n_yaw):
                v = _yaw_objective(kp, kind, L, params, scale, metric, w, -math.pi + h * i, c, dc, packed, A, V, lam)
                vals[i] = v if v == v else -np.inf
            # local maxima of the cyclic samples first, by value
            for i in range(n_yaw):
                left = vals[(i - 1) % n_yaw]
                right = vals[(i + 1) % n_yaw]
                is_peak = vals[i] >= left and vals[i] >= right
                keys[i] = -vals[i] if is_peak else np.inf
            order = np.argsort(keys)
            i0 = np.argmax(vals)
            best_t = -math.pi + h * i0
            best_f = vals[i0]
            for r in range(min(n_refine, n_yaw)):
                i = order[r]
                if keys[i] == np.inf:
                    break
                a = -math.pi + h * (i - 1)
                b = -math.pi + h * (i + 1)
                x1 = b - invphi * (b - a)
                x2 = a + invphi * (b - a)
                f1 = _yaw_objective(kp, kind, L, params, scale, metric, w, x1, c, dc, packed, A, V, lam)
                f2 = _yaw_objective(kp, kind, L, params, scale, metric, w, x2, c, dc, packed, A, V, lam)
                while b - a > yaw_tol:
                    if f1 >= f2:
                        if f1 > best_f:
                            best_f = f1
                            best_t = x1
                        b = x2
                        x2 = x1
                        f2 = f1
                        x1 = b - invphi * (b - a)
                        f1 = _yaw_objective(kp, kind, L, params, scale, metric, w, x1, c, dc, packed, A, V, lam)
                    else:
                        if f2 > best_f:
                            best_f = f2
                            best_t = x2
                        a = x1
                        x1 = x2
                        f1 = f2
                        x2 = a + invphi * (b - a)
                        f2 = _yaw_objective(kp, kind, L, params, scale, metric, w, x2, c, dc, packed, A, V, lam)
                for x, f in ((x1, f1), (x2, f2)):
                    if f > best_f:
                        best_f = f
                        best_t = x
            out_yaw[p] = math.atan2(math.sin(best_t), math.cos(best_t))
            out_value[p] = best_f


# ----------------------------------------------------------------------------------------------
# Serial twins for small batches
# ----------------------------------------------------------------------------------------------

#: Batches smaller than this run the serial twin (waking the thread pool costs microseconds).
PARALLEL_MIN_BATCH = 512


def _serial_twin(dispatcher):
    """A ``parallel=False`` copy of a parallel kernel with its own cache entry (compiled lazily)."""
    f = dispatcher.py_func
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_serial", f.__defaults__, f.__closure__)
    g.__qualname__ = f.__qualname__ + "_serial"
    options = {k: v for k, v in dispatcher.targetoptions.items() if k not in ("parallel", "nopython")}
    # ``cache`` is not among ``targetoptions`` (njit turns it into enable_caching()): without
    # passing it again the twin would recompile in every process.
    return njit(cache=True, **options)(g)


_PARALLEL = (gradient_query, best_view_ascent, best_view_quadratic_trace, best_yaw_quadratic_trace, best_yaw_search)
_SERIAL = {k: _serial_twin(k) for k in _PARALLEL}


def for_batch(kernel, n):
    """``kernel`` for large batches, its serial twin below :data:`PARALLEL_MIN_BATCH`."""
    return _SERIAL[kernel] if n < PARALLEL_MIN_BATCH else kernel
