"""numba kernels of the trajectory optimizer's per-sample cost terms (:class:`planner.trajectory.TrajectoryCost`).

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

__all__ = ["collision_terms", "information_terms", "limit_term", "third_differences", "third_differences_adjoint"]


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
    for s in range(S):
        info += delta[s] * delta[s]
        if w_min != 0.0:
            lse_sum += math.exp(delta[s] / tau - zmax)
        ms = m[s]
        if w_gain != 0.0 and math.isfinite(ms) and ms > 0.0:
            gain += math.log1p(ms / scale)
    minfo = w_min * tau * (zmax + math.log(lse_sum)) if w_min != 0.0 else 0.0
    for s in range(S):
        g = w_info / S * 2.0 * delta[s] * ddm[s] if w_info != 0.0 else 0.0
        if w_min != 0.0:
            g += w_min * math.exp(delta[s] / tau - zmax) / lse_sum * ddm[s]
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
    """``w * (sum max(radius - d, 0)^2 + sum of the squared excursions of P (S, 3) beyond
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
