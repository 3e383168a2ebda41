"""numba kernels of the trajectory optimizer's per-sample cost terms (:class:`planner.trajectory.optimize.TrajectoryCost`).

Each kernel returns its term's value and accumulates ``d term / d sample`` into a caller's
array (``gY (S, 4)``: x, y, z, yaw; or ``(S, 3)``), which the spline's adjoint then maps to the
control points. One pass over the samples instead of a dozen numpy temporaries: a cost
evaluation has only ~100-300 samples, where numpy's per-call overhead dominated. No validation
here; ``tests/planner/test_trajectory.py`` pins every kernel to a numpy reference and to
central finite differences.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from field.kernel_api import (
    FASTMATH,
    axis_weights,
    corner_weight,
    gradient_pose,
    gradient_scratch,
    spec_basis,
    spec_grid,
)
from scenes.kernels import distance_at

from ._spline_kernels import spline_adjoint, spline_apply

__all__ = ["collision_terms", "information_terms", "limit_term", "third_differences", "third_differences_adjoint",
           "field_given", "fused_cost", "FUSED_TERMS"]


@njit(cache=True)
def information_terms(m, dp, dyaw, threshold, scale, cap, w_info, w_min, w_gain, tau, gY):
    """The information terms at S samples of the metric ``m (S,)`` with gradients ``dp (S, 3)``,
    ``dyaw (S,)`` (non-finite entries count as 0).

    Deficit ``delta = clip((threshold - m) / scale, 0, cap)`` (``cap`` where ``m`` is not finite):

    - ``information = w_info * mean(delta^2)`` (the threshold potential);
    - ``min_information = w_min * tau * log sum exp(delta / tau)`` (a soft maximum of the deficits);
    - ``information_gain = -w_gain * mean(log(1 + max(m, 0) / scale))`` (finite ``m > 0`` only).

    A zero weight skips its term (value 0, no gradient; the optimizer's weights are >= 0, a test uses a negative one). Returns ``(information,
    min_information, information_gain)``; adds ``d / d(x, y, z, yaw)`` into ``gY (S, 4)``.
    """
    S = m.shape[0]
    delta = np.empty(S)
    ddm = np.empty(S)  # d delta / d m
    zmax = -np.inf
    for s in range(S):
        raw = (threshold - m[s]) / scale
        if not math.isfinite(raw):
            delta[s], ddm[s] = cap, 0.0
        elif raw <= 0.0:
            delta[s], ddm[s] = 0.0, 0.0
        elif raw >= cap:
            delta[s], ddm[s] = cap, 0.0
        else:
            delta[s], ddm[s] = raw, -1.0 / scale
        if delta[s] / tau > zmax:
            zmax = delta[s] / tau
    info = 0.0
    lse_sum = 0.0
    gain = 0.0
    ez = np.empty(S)  # exp(delta / tau - zmax), for the sum and the gradient
    for s in range(S):
        info += delta[s] * delta[s]
        if w_min != 0.0:
            ez[s] = math.exp(delta[s] / tau - zmax)
            lse_sum += ez[s]
        ms = m[s]
        if w_gain != 0.0 and math.isfinite(ms) and ms > 0.0:
            gain += math.log1p(ms / scale)
    minfo = w_min * tau * (zmax + math.log(lse_sum)) if w_min != 0.0 else 0.0
    for s in range(S):
        g = w_info / S * 2.0 * delta[s] * ddm[s] if w_info != 0.0 else 0.0
        if w_min != 0.0:
            g += w_min * ez[s] / lse_sum * ddm[s]
        ms = m[s]
        if w_gain != 0.0 and math.isfinite(ms) and ms > 0.0:
            g -= w_gain / S / (1.0 + ms / scale) / scale
        if g != 0.0:
            for a in range(3):
                if math.isfinite(dp[s, a]):
                    gY[s, a] += g * dp[s, a]
            if math.isfinite(dyaw[s]):
                gY[s, 3] += g * dyaw[s]
    return (w_info * info / S if w_info != 0.0 else 0.0), minfo, (-w_gain * gain / S if w_gain != 0.0 else 0.0)


@njit(cache=True)
def collision_terms(d, gd, P, radius, lower, upper, w, use_sdf, gY):
    """``w * (sum max(radius - d, 0)^2 + sum of the squared excursions of P (S, >= 3: x, y, z read) beyond
    lower / upper (3,))``; ``d (S,)``, ``gd (S, 3)``: the distance field's values and gradients
    (read only when ``use_sdf``). Adds ``d / d(x, y, z)`` into ``gY[:, :3]``; returns the value."""
    val = 0.0
    for s in range(P.shape[0]):
        if use_sdf:
            e = radius - d[s]
            if e > 0.0:
                val += e * e
                for a in range(3):
                    gY[s, a] -= 2.0 * w * e * gd[s, a]
        for a in range(3):
            lo = lower[a] - P[s, a]
            hi = P[s, a] - upper[a]
            if lo > 0.0:
                val += lo * lo
                gY[s, a] -= 2.0 * w * lo
            if hi > 0.0:
                val += hi * hi
                gY[s, a] += 2.0 * w * hi
    return w * val


@njit(cache=True)
def limit_term(V, inv_hk, lim, wl, Gs):
    """One limit: ``wl * sum max(|V_s inv_hk|^2 / lim^2 - 1, 0)^2`` for the spline's u-derivative
    ``V (S, 3)`` scaled to time by ``inv_hk = 1 / h^k``; writes ``d / d V`` into ``Gs (S, 3)``
    (overwritten); returns the value."""
    val = 0.0
    c = wl * 4.0 / (lim * lim) * inv_hk
    for s in range(V.shape[0]):
        v0, v1, v2 = V[s, 0] * inv_hk, V[s, 1] * inv_hk, V[s, 2] * inv_hk
        e = (v0 * v0 + v1 * v1 + v2 * v2) / (lim * lim) - 1.0
        if e > 0.0:
            val += e * e
            Gs[s, 0], Gs[s, 1], Gs[s, 2] = c * e * v0, c * e * v1, c * e * v2
        else:
            Gs[s, 0], Gs[s, 1], Gs[s, 2] = 0.0, 0.0, 0.0
    return wl * val


@njit(cache=True)
def third_differences(C, out):
    """``out[i] = -C[i] + 3 C[i + 1] - 3 C[i + 2] + C[i + 3]``: C (n, D), out (n - 3, D)."""
    for i in range(C.shape[0] - 3):
        for d in range(C.shape[1]):
            out[i, d] = -C[i, d] + 3.0 * C[i + 1, d] - 3.0 * C[i + 2, d] + C[i + 3, d]


@njit(cache=True)
def third_differences_adjoint(J, k, G, col0, ncol):
    """``G[:, col0:col0 + ncol] += k * D3^T J[:, col0:col0 + ncol]`` (the transpose of
    :func:`third_differences`): J (n - 3, D), G (n, D)."""
    for i in range(J.shape[0]):
        for d in range(col0, col0 + ncol):
            v = k * J[i, d]
            G[i, d] -= v
            G[i + 1, d] += 3.0 * v
            G[i + 2, d] -= 3.0 * v
            G[i + 3, d] += v


# ----------------------------------------------------------------------------------------------
# the whole cost in one call
# ----------------------------------------------------------------------------------------------
#: Layout of :func:`fused_cost`'s packed arguments (the indices the caller fills). The field is
#: described by its kernel spec (``field.kernel_api.SPEC_*``: grid, box, basis, metric), read
#: with ``spec_grid`` / ``spec_basis``; only the trajectory's own quantities are packed here.
VEC_START, VEC_GOAL = 0, 1  # rows of ``ends (2, 4)``: x, y, z, yaw
BOX_LO, BOX_HI = 0, 1  # rows of ``box (2, 3)``: the planning bounds
(S_H, S_K_POS, S_K_YAW, S_SDF_PITCH, S_THRESHOLD, S_SCALE, S_CAP, S_W_INFO, S_W_MIN, S_W_GAIN, S_TAU,
 S_RADIUS, S_W_COLLISION, S_W_LIMIT, S_VMAX, S_AMAX) = range(16)  # fmt: skip
N_SCALARS = 16
I_USE_SDF, I_INFO = range(2)  # entries of ``flags (2,)``
#: ``flags[I_INFO]``: no information terms, the metric from the field (its general path, computed
#: by :func:`field_given` into ``given``), given by the caller (``given (S, 5)``), or from the
#: field's yaw table (``kernel`` is then :func:`field.yaw_table.yaw_table`'s ``(V, 2 D + 1, 1)``).
INFO_NONE, INFO_FIELD, INFO_GIVEN, INFO_YAW = 0, 1, 2, 3
N_FLAGS = 2
#: The order of :func:`fused_cost`'s term values (:attr:`planner.trajectory.optimize.TrajectoryCost.TERMS`).
FUSED_TERMS = ("smoothness", "yaw_smoothness", "information", "min_information", "information_gain", "collision",
               "limits")  # fmt: skip


@njit(cache=True, inline="always")
def _in_field_box(Y, s, lo, hi):
    """Sample ``s``'s position clipped into the field's box ``lo, hi (3,)`` (``outside="clip"``: 3 scalars)."""
    return (min(max(Y[s, 0], lo[0]), hi[0]),
            min(max(Y[s, 1], lo[1]), hi[1]),
            min(max(Y[s, 2], lo[2]), hi[2]))  # fmt: skip


@njit(cache=True, fastmath=FASTMATH)
def _field_samples(Y, cam_z, kernel, spec, m, dp, dyaw):
    """The metric ``m (S,)`` and its gradients ``dp (S, 3)``, ``dyaw (S,)`` at the samples
    ``Y (S, 4)`` of :func:`fused_cost` (positions clipped into the field's box) from the field's
    kernel ``(V, K, J)`` and its kernel spec (``field.kernel_api.gradient_pose``); ``cam_z (3,)``:
    the camera's optical axis in the body frame.

    Serial on purpose: a one-chunk ``prange`` version ran 2x faster in a tight loop, but inside
    L-BFGS-B (idle numba workers to wake between calls) the whole evaluation was slower
    (105 vs 77 us, room) and it stalled for milliseconds when other threads held the cores.
    """
    S = Y.shape[0]
    c, dc, corner_w, corner_row, packed, dpacked, Gw, s_, A, Vm, lam = gradient_scratch(kernel.shape[1], kernel.shape[2])
    bx, by, bz = cam_z[0], cam_z[1], cam_z[2]
    lo, hi, vs, fshape, trilinear = spec_grid(spec, 0)
    kind, L, metric, params, fscale = spec_basis(spec, 0)
    for s in range(S):
        p0, p1, p2 = _in_field_box(Y, s, lo, hi)
        cy = math.cos(Y[s, 3])
        sy = math.sin(Y[s, 3])
        m[s], dp[s, 0], dp[s, 1], dp[s, 2], _r0, _r1, dyaw[s] = gradient_pose(
            kernel, lo, vs, fshape, kind, L, params, fscale, p0, p1, p2, cy * bx - sy * by, sy * bx + cy * by, bz,
            trilinear, metric, c, dc, corner_w, corner_row, packed, dpacked, Gw, s_, A, Vm, lam)  # fmt: skip


@njit(cache=True, fastmath=FASTMATH)
def _yaw_samples(Y, table, spec, m, dp, dyaw):
    """:func:`_field_samples` from a yaw table ``table (V, 2 D + 1, 1)`` on the grid of the
    field's kernel spec: per voxel the metric as a trigonometric polynomial in the body yaw,
    ``sum_j table[v, j] phi_j(yaw)`` with ``phi = (1, cos yaw, sin yaw, ..., cos D yaw, sin D yaw)``
    (see :func:`field.yaw_table.yaw_table`).

    The trilinear sums of the field's scalar path (``field.kernel_api.scalar_corner_sums``,
    the same corner weights) with two contractions per corner, ``t = phi . T[row]`` and
    ``u = phi' . T[row]``: value and position gradient from ``t``, the yaw derivative
    ``sum_c w_c u_c`` from ``u``, all in scalars (the shared helper's accumulation of the
    interpolated row into an array took 25 % longer here: 16-20 vs 13 us, 102 samples, room).
    """
    S = Y.shape[0]
    M = table.shape[1]
    D = (M - 1) // 2
    T = table.reshape(table.shape[0], M)
    phi = np.empty(M)
    dphi = np.empty(M)
    lo, hi, vs, fshape, trilinear = spec_grid(spec, 0)
    ny = fshape[1]
    nz = fshape[2]
    phi[0] = 1.0
    dphi[0] = 0.0
    for s in range(S):
        p0, p1, p2 = _in_field_box(Y, s, lo, hi)
        c1 = math.cos(Y[s, 3])
        s1 = math.sin(Y[s, 3])
        cm = 1.0
        sm = 0.0
        for j in range(1, D + 1):  # cos / sin of j yaw by the angle-addition recurrence
            cm, sm = cm * c1 - sm * s1, sm * c1 + cm * s1
            phi[2 * j - 1] = cm
            phi[2 * j] = sm
            dphi[2 * j - 1] = -j * sm
            dphi[2 * j] = j * cm
        ix, fx, dfx, cnx = axis_weights(p0, lo[0], vs, fshape[0], trilinear)
        iy, fy, dfy, cny = axis_weights(p1, lo[1], vs, ny, trilinear)
        iz, fz, dfz, cnz = axis_weights(p2, lo[2], vs, nz, trilinear)
        val = 0.0
        d0 = 0.0
        d1 = 0.0
        d2 = 0.0
        dy = 0.0
        for cx in range(cnx):
            wx, gx = corner_weight(cx, fx, dfx)
            for cy in range(cny):
                wy, gy = corner_weight(cy, fy, dfy)
                row0 = ((ix + cx) * ny + iy + cy) * nz + iz
                for cz in range(cnz):
                    wz, gz = corner_weight(cz, fz, dfz)
                    t = 0.0
                    u = 0.0
                    for j in range(M):
                        v = T[row0 + cz, j]
                        t += phi[j] * v
                        u += dphi[j] * v
                    w = wx * wy * wz
                    val += w * t
                    d0 += gx * wy * wz * t
                    d1 += wx * gy * wz * t
                    d2 += wx * wy * gz * t
                    dy += w * u
        m[s] = val
        dp[s, 0] = d0
        dp[s, 1] = d1
        dp[s, 2] = d2
        dyaw[s] = dy


@njit(cache=True, inline="always")
def _basis_dot(W, order, s, C, j, a):
    """Sample ``s``'s row of the basis of derivative ``order`` times column ``a`` of the control
    points ``C[j:j + 4]`` (the row's four non-zeros)."""
    return W[order, s, 0] * C[j, a] + W[order, s, 1] * C[j + 1, a] + W[order, s, 2] * C[j + 2, a] + W[order, s, 3] * C[j + 3, a]


@njit(cache=True, fastmath=FASTMATH)
def _samples_and_limits(W, first, C, h, vmax, amax, wl, Y, G3):
    """One pass over the samples: ``Y (S, 4) = W[0] C`` (the pose samples) and both limit terms
    of :func:`limit_term` (speed from ``W[1]``, acceleration from ``W[2]``, scaled to time by
    ``1 / h``, ``1 / h^2``), whose gradient is added into ``G3 (n, 3)`` (the adjoint of the
    spline, applied per sample: no ``(S, 3)`` temporaries). Returns the limits' value."""
    val = 0.0
    inv = (1.0 / h, 1.0 / (h * h))
    lim = (vmax, amax)
    for s in range(first.shape[0]):
        j = first[s]
        for a in range(4):
            Y[s, a] = _basis_dot(W, 0, s, C, j, a)
        for order in range(1, 3):
            ih = inv[order - 1]
            L2 = lim[order - 1] * lim[order - 1]
            v0 = _basis_dot(W, order, s, C, j, 0) * ih
            v1 = _basis_dot(W, order, s, C, j, 1) * ih
            v2 = _basis_dot(W, order, s, C, j, 2) * ih
            e = (v0 * v0 + v1 * v1 + v2 * v2) / L2 - 1.0
            if e > 0.0:
                val += e * e
                c = wl * 4.0 / L2 * ih * e
                for k in range(4):
                    wk = W[order, s, k] * c
                    G3[j + k, 0] += wk * v0
                    G3[j + k, 1] += wk * v1
                    G3[j + k, 2] += wk * v2
    return wl * val


@njit(cache=True)
def _control_points(x, ends):
    """``C (n, 4)``: the first and last three rows the start and goal pose ``ends (2, 4)``, the
    rows between them the interior control points ``x (4 (n - 6),)``."""
    n = x.shape[0] // 4 + 6
    C = np.empty((n, 4))
    for i in range(3):
        for a in range(4):
            C[i, a] = ends[VEC_START, a]
            C[n - 3 + i, a] = ends[VEC_GOAL, a]
    for i in range(n - 6):
        for a in range(4):
            C[3 + i, a] = x[4 * i + a]
    return C


@njit(cache=True, fastmath=FASTMATH)
def field_given(x, ends, W, first, box, scal, flags, kernel, spec, cam_z):
    """``given (S, 5)`` for :func:`fused_cost` with ``INFO_FIELD``: the metric and its gradients
    ``(m, d_x, d_y, d_z, d_yaw)`` at the samples from the field's general path
    (:func:`_field_samples`, ``field.kernel_api.gradient_pose``); the arguments as
    :func:`fused_cost`'s. NaN where ``x`` is not finite.

    A kernel of its own, called before :func:`fused_cost`: linked into that kernel, the general
    path made its compile take 25-28 s instead of 7 s (room, 2-core VM), which every first
    optimization paid even with a yaw table (the examples' fields), which does not use it.
    """
    S = first.shape[0]
    given = np.empty((S, 5))
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            given[:] = np.nan
            return given
    Y = np.empty((S, 4))
    spline_apply(W[0], first, _control_points(x, ends), Y)
    m = np.empty(S)
    dp = np.empty((S, 3))
    dyaw = np.empty(S)
    _field_samples(Y, cam_z, kernel, spec, m, dp, dyaw)
    given[:, 0] = m
    given[:, 1:4] = dp
    given[:, 4] = dyaw
    return given


@njit(cache=True, fastmath=FASTMATH)
def fused_cost(x, ends, W, first, box, scal, flags, kernel, spec, cam_z, sdf_lower, sdf_values, given):
    """Every term of :class:`planner.trajectory.optimize.TrajectoryCost` in one call.

    x : (4 (n - 6),) the interior control points; ``ends (2, 4)``: the start and goal pose (the
    first and last three control points); ``W (3, S, 4)``, ``first (S,)``: the spline's basis
    rows of derivative order 0, 1, 2 at the cost samples; ``box (2, 3)``: the planning bounds
    (rows ``BOX_*``); ``scal (N_SCALARS,)`` and ``flags (N_FLAGS,)``: the scalars and switches
    (``S_*``, ``I_*``); ``kernel, spec``: the field's :class:`field.kernel_api.KernelSpec`
    (``kernel (V, K, J)``, or its yaw table with ``INFO_YAW``; ``spec`` its float64 spec array);
    ``cam_z (3,)``: the camera's optical axis in the body frame; ``sdf_lower (3,)``,
    ``sdf_values (nx, ny, nz)``: the distance field's lower corner and node values;
    ``given (S, 5)``: with ``flags[I_INFO]`` ``INFO_GIVEN`` or ``INFO_FIELD`` the metric and its
    gradients ``(m, d_x, d_y, d_z, d_yaw)`` at the samples, computed by the caller (the
    point-cloud backend; for the field's general path :func:`field_given`), else unused.

    With ``INFO_YAW`` the metric and its gradient at each sample come from the yaw table
    (:func:`_yaw_samples`, positions clipped into the field's box, as ``outside="clip"``); the distance from
    :func:`scenes.kernels.distance_at`; the per-sample terms from the kernels above. Returns
    ``(terms (7,) in FUSED_TERMS order, gradient (4 (n - 6),))``; both NaN where ``x`` is not
    finite (the grid lookups need finite positions).

    Fast math: how LLVM reassociates the sums here follows the argument list too (a list of 11
    arrays instead of these 13 changed the smoothness sums in the last bit, which L-BFGS-B
    amplified to 1e-5 in the control points); after changing it, run
    ``python -m benchmarks.identical_output``.
    """
    nv = x.shape[0]
    n = nv // 4 + 6
    terms = np.zeros(7)
    grad = np.empty(nv)
    for i in range(nv):
        if not math.isfinite(x[i]):
            terms[:] = np.nan
            grad[:] = np.nan
            return terms, grad
    C = _control_points(x, ends)
    G = np.zeros((n, 4))
    # smoothness (the jerk in u per segment is constant)
    J = np.empty((n - 3, 4))
    third_differences(C, J)
    sp = 0.0
    sy = 0.0
    for i in range(n - 3):
        sp += J[i, 0] * J[i, 0] + J[i, 1] * J[i, 1] + J[i, 2] * J[i, 2]
        sy += J[i, 3] * J[i, 3]
    terms[0] = scal[S_K_POS] * sp
    terms[1] = scal[S_K_YAW] * sy
    third_differences_adjoint(J, 2.0 * scal[S_K_POS], G, 0, 3)
    third_differences_adjoint(J, 2.0 * scal[S_K_YAW], G, 3, 1)
    # samples and the limits
    S = first.shape[0]
    Y = np.empty((S, 4))
    G3 = np.zeros((n, 3))
    terms[6] = _samples_and_limits(W, first, C, scal[S_H], scal[S_VMAX], scal[S_AMAX], scal[S_W_LIMIT], Y, G3)
    gY = np.zeros((S, 4))
    if flags[I_INFO] != INFO_NONE:
        if flags[I_INFO] == INFO_YAW:
            m = np.empty(S)
            dp = np.empty((S, 3))
            dyaw = np.empty(S)
            _yaw_samples(Y, kernel, spec, m, dp, dyaw)
        else:  # INFO_GIVEN, INFO_FIELD (given by field_given)
            m = np.ascontiguousarray(given[:, 0])
            dp = np.ascontiguousarray(given[:, 1:4])
            dyaw = np.ascontiguousarray(given[:, 4])
        v = information_terms(m, dp, dyaw, scal[S_THRESHOLD], scal[S_SCALE], scal[S_CAP], scal[S_W_INFO],
                              scal[S_W_MIN], scal[S_W_GAIN], scal[S_TAU], gY)  # fmt: skip
        terms[2], terms[3], terms[4] = v[0], v[1], v[2]
    if scal[S_W_COLLISION] > 0.0:
        use_sdf = flags[I_USE_SDF] != 0
        d = np.empty(S if use_sdf else 0)
        gd = np.empty((S if use_sdf else 0, 3))
        if use_sdf:
            slo = sdf_lower
            for s in range(S):
                d[s], gd[s, 0], gd[s, 1], gd[s, 2] = distance_at(sdf_values, slo, scal[S_SDF_PITCH], Y[s, 0], Y[s, 1],
                                                                 Y[s, 2])  # fmt: skip
        terms[5] = collision_terms(d, gd, Y, scal[S_RADIUS], box[BOX_LO], box[BOX_HI], scal[S_W_COLLISION], use_sdf,
                                   gY)  # fmt: skip
    spline_adjoint(W[0], first, gY, G)
    for i in range(n - 6):
        for a in range(3):
            grad[4 * i + a] = G[3 + i, a] + G3[3 + i, a]
        grad[4 * i + 3] = G[3 + i, 3]
    return terms, grad
