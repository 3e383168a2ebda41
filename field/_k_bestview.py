"""numba kernels of :mod:`field.bestview`: best view by sphere ascent, exact best view and best yaw
of a quadratic trace field, yaw search. No validation here (conventions: :mod:`field._k_gradient`)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._k_common import PACK_DIAG
from ._k_gradient import (
    CHUNK,
    YAW_LEADING_COEFF_RTOL,
    YAW_NEWTON_MAX_STEP,
    axis_weights,
    coeffs_grad,
    corner_weight,
)
from ._k_metrics import jacobi_eigh, metric_value, metric_value_weights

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
