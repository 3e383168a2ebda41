"""numba kernels of the trajectory optimizer's uniform cubic B-spline (:mod:`planner.trajectory.optimize`).

A sample's basis row has four consecutive non-zeros: ``weights (S, 4)`` at control points
``first[s] .. first[s] + 3``. No validation here: :class:`planner.trajectory.optimize.BSpline` builds
the arrays.
"""

from __future__ import annotations

from numba import njit

__all__ = ["spline_apply", "spline_adjoint"]


@njit(cache=True)
def spline_apply(weights, first, C, out):
    """``out[s] = sum_k weights[s, k] * C[first[s] + k]``: C (n, D), out (S, D)."""
    D = C.shape[1]
    for s in range(weights.shape[0]):
        j = first[s]
        for d in range(D):
            out[s, d] = (weights[s, 0] * C[j, d] + weights[s, 1] * C[j + 1, d] + weights[s, 2] * C[j + 2, d]
                         + weights[s, 3] * C[j + 3, d])  # fmt: skip


@njit(cache=True)
def spline_adjoint(weights, first, G_samples, G):
    """The transpose, accumulated: ``G[first[s] + k] += weights[s, k] * G_samples[s]``: G_samples (S, D), G (n, D)."""
    D = G.shape[1]
    for s in range(weights.shape[0]):
        j = first[s]
        for k in range(4):
            w = weights[s, k]
            for d in range(D):
                G[j + k, d] += w * G_samples[s, d]
