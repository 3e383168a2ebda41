"""numba kernels of the collision pre-pass: points against solid boxes.

No validation here: callers validate. Boxes are given as arrays (``geometry.BoxArrays``):
``centers (B, 3)`` m, ``rotations (B, 3, 3)`` (``R_world_box``), ``half (B, 3)`` m.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["points_vs_boxes"]


@njit(cache=True)
def points_vs_boxes(points, centers, rotations, half, tol, inside, dist):
    """For each point: strictly inside some box, and the distance to the nearest box.

    ``inside[i]``: ``|R_b^T (p_i - c_b)| < half_b - tol`` on all three axes for some box ``b``.
    ``dist[i]``: ``min_b |max(|R_b^T (p_i - c_b)| - half_b, 0)|`` (m), the exact Euclidean
    distance to the nearest solid box (0 on or inside one); ``inf`` without boxes.

    points : (N, 3) float64; inside : (N,) bool, dist : (N,) float64 (outputs).
    """
    B = centers.shape[0]
    for i in range(points.shape[0]):
        ins = False
        best = math.inf
        for b in range(B):
            d0 = points[i, 0] - centers[b, 0]
            d1 = points[i, 1] - centers[b, 1]
            d2 = points[i, 2] - centers[b, 2]
            # local coordinates R^T d (exact for an identity rotation: 1 * x + 0 * y + 0 * z = x)
            l0 = abs(rotations[b, 0, 0] * d0 + rotations[b, 1, 0] * d1 + rotations[b, 2, 0] * d2)
            l1 = abs(rotations[b, 0, 1] * d0 + rotations[b, 1, 1] * d1 + rotations[b, 2, 1] * d2)
            l2 = abs(rotations[b, 0, 2] * d0 + rotations[b, 1, 2] * d1 + rotations[b, 2, 2] * d2)
            if l0 < half[b, 0] - tol and l1 < half[b, 1] - tol and l2 < half[b, 2] - tol:
                ins = True
            e0 = max(l0 - half[b, 0], 0.0)
            e1 = max(l1 - half[b, 1], 0.0)
            e2 = max(l2 - half[b, 2], 0.0)
            s = e0 * e0 + e1 * e1 + e2 * e2
            if s < best:
                best = s
        inside[i] = ins
        dist[i] = math.sqrt(best)
