"""numba kernels of :mod:`field.gradients`: interpolation weights, query-coefficient Jacobians and
the gradient query (the metrics' weights come from :mod:`field._k_metrics`). No validation here.


They share the packing, metric codes and metric kernels of :mod:`field.kernels` (safe under the
cache policy of :mod:`field._numba_cache`), and follow its conventions (the tests check them
against the field's own queries):

- Kernel storage is viewed as ``(V, K, J)``: ``J = 1`` for a trace kernel (``(V, K)``
  reshaped), ``J = 21`` for an info kernel (packed symmetric 6x6, upper triangle row-major).
- Trilinear interpolation between voxel centers exactly as ``kernels.trilinear_axis``:
  ``g = (x - lower) / vs - 0.5``; ``g <= 0`` and ``g >= n - 1`` are clamped (constant there);
  inside, the lower corner is ``floor(g)`` (capped at ``n - 2``) and the fraction ``g - i``.
- Query coefficients ``c(z)``: quadratic (``basis 0``) or real spherical harmonics scaled by
  ``h_l`` (``basis 1``; the per-(l, m) normalization times ``h_l`` arrives as ``scale``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._k_bases import BASIS_QUADRATIC
from ._k_common import FASTMATH
from ._k_metrics import metric_value_weights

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
    ``kernels.trilinear_axis``; ``df = 1/vs`` strictly inside ``0 < g < n - 1`` and 0 in the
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


@njit(cache=True, inline="always")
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
    if kind == BASIS_QUADRATIC:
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
# Gradient query
# ----------------------------------------------------------------------------------------------


@njit(cache=True, fastmath=FASTMATH, inline="always")
def _axis_cross(dc, s, zx, zy, zz):
    """``d_rotation = z x dF/dz`` with ``dF/dz_a = sum_k dc[a, k] s[k]`` (3 scalars)."""
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    for k in range(s.shape[0]):
        g0 += dc[0, k] * s[k]
        g1 += dc[1, k] * s[k]
        g2 += dc[2, k] * s[k]
    return zy * g2 - zz * g1, zz * g0 - zx * g2, zx * g1 - zy * g0


@njit(cache=True)
def gradient_scratch(K, J):
    """The scratch arrays of :func:`gradient_pose` for ``K`` coefficients and ``J`` packed entries."""
    return (np.empty(K), np.empty((3, K)), np.empty(8), np.empty(8, dtype=np.int64), np.empty(J), np.empty((3, J)),
            np.empty(J), np.empty(K), np.empty((6, 6)), np.empty((6, 6)), np.empty(6))  # fmt: skip


@njit(cache=True, fastmath=FASTMATH, inline="always")
def scalar_corner_sums(kernel, lower, vs, shape, px, py, pz, trilinear, c, kin):
    """The trilinear sums of :func:`gradient_pose` for a scalar kernel (``J = 1``: the metric is
    the interpolated value itself, ``Gw = 1``) with coefficients ``c (K,)`` already computed.
    Per corner one dot product ``t_c = c . kernel[row_c]`` and one accumulation
    ``kin += w_c kernel[row_c]``; returns ``(value = sum_c w_c t_c, d_position (3 scalars:
    sum_c (d w_c / d x_a) t_c))`` and leaves the interpolated kernel in ``kin (K,)`` (the caller
    contracts it with ``dc/dz``, or with ``dc/dyaw`` for the trajectory optimizer's yaw table,
    :mod:`planner.trajectory._cost_kernels`). 2 K multiply-adds a corner instead of the general path's 4 K;
    the same sums in another order (equal to rounding; the tests compare both with the field's
    queries and finite differences)."""
    K = kernel.shape[1]
    ny = shape[1]
    nz = shape[2]
    ix, fx, dfx, cnx = axis_weights(px, lower[0], vs, shape[0], trilinear)
    iy, fy, dfy, cny = axis_weights(py, lower[1], vs, ny, trilinear)
    iz, fz, dfz, cnz = axis_weights(pz, lower[2], vs, nz, trilinear)
    for k in range(K):
        kin[k] = 0.0
    val = 0.0
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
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
                t = 0.0
                for k in range(K):
                    v = kernel[row, k, 0]
                    t += c[k] * v
                    kin[k] += w * v
                val += w * t
                d0 += w0 * t
                d1 += w1 * t
                d2 += w2 * t
    return val, d0, d1, d2


@njit(cache=True, fastmath=FASTMATH, inline="always")
def gradient_pose(kernel, lower, vs, shape, kind, L, params, scale, px, py, pz, zx, zy, zz, trilinear, metric,
                  c, dc, corner_w, corner_row, packed, dpacked, Gw, s, A, Vm, lam):  # fmt: skip
    """One pose of :func:`gradient_query`: position ``(px, py, pz)``, optical axis ``(zx, zy, zz)``
    (``R_world_cam[:, 2]``; the metric depends on the rotation only through it). Returns
    ``(value, d_position x, y, z, d_rotation x, y, z)`` (scalars: no array views in the caller's
    loop, whose reference counting cost more than the arithmetic). The scratch arrays come
    from :func:`gradient_scratch` (the kernel's K and J). Also the trajectory optimizer's fused
    cost (:mod:`planner.trajectory._cost_kernels`) calls it, one pose at a time.
    """
    K = kernel.shape[1]
    J = kernel.shape[2]
    ny = shape[1]
    nz = shape[2]
    coeffs_grad(kind, L, params, scale, zx, zy, zz, c, dc)
    if J == 1:
        val, d0, d1, d2 = scalar_corner_sums(kernel, lower, vs, shape, px, py, pz, trilinear, c, s)
        return (val, d0, d1, d2) + _axis_cross(dc, s, zx, zy, zz)
    ix, fx, dfx, cnx = axis_weights(px, lower[0], vs, shape[0], trilinear)
    iy, fy, dfy, cny = axis_weights(py, lower[1], vs, ny, trilinear)
    iz, fz, dfz, cnz = axis_weights(pz, lower[2], vs, nz, trilinear)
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
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
    for j in range(J):
        d0 += Gw[j] * dpacked[0, j]
        d1 += Gw[j] * dpacked[1, j]
        d2 += Gw[j] * dpacked[2, j]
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
    return (val, d0, d1, d2) + _axis_cross(dc, s, zx, zy, zz)


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def gradient_query(kernel, lower, vs, shape, kind, L, params, scale, positions, rotations, trilinear, metric,
                   value, d_position, d_rotation):  # fmt: skip
    """Metric value and analytic gradients per pose (:func:`gradient_pose` each).

    kernel : (V, K, J); positions : (N, 3); rotations : (N, 3, 3) R_world_cam.
    value : (N,); d_position : (N, 3) (per m); d_rotation : (N, 3) (per rad, left/world
    perturbation ``R' = Exp(phi) R``): ``d_rotation = z x dF/dz``.
    """
    N = positions.shape[0]
    n_chunks = (N + CHUNK - 1) // CHUNK
    for ch in prange(n_chunks):
        c, dc, corner_w, corner_row, packed, dpacked, Gw, s, A, Vm, lam = gradient_scratch(kernel.shape[1], kernel.shape[2])
        for q in range(ch * CHUNK, min(N, (ch + 1) * CHUNK)):
            (value[q], d_position[q, 0], d_position[q, 1], d_position[q, 2], d_rotation[q, 0], d_rotation[q, 1],
             d_rotation[q, 2]) = gradient_pose(kernel, lower, vs, shape, kind, L, params, scale, positions[q, 0],
                                               positions[q, 1], positions[q, 2], rotations[q, 0, 2], rotations[q, 1, 2],
                                               rotations[q, 2, 2], trilinear, metric, c, dc, corner_w, corner_row,
                                               packed, dpacked, Gw, s, A, Vm, lam)  # fmt: skip
