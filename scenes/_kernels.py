"""numba kernels of the collision pre-pass (points against solid boxes) and the distance field's query.

No validation here: callers validate. Other packages import them from :mod:`scenes.kernels`.
Boxes are given as arrays (``geometry.BoxArrays``): ``centers (B, 3)`` m, ``rotations (B, 3, 3)``
(``R_world_box``), ``half (B, 3)`` m.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["points_vs_boxes", "distance_at", "trilinear_distance"]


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


@njit(cache=True, inline="always")
def _axis_cell(x, lo, pitch, n):
    """One axis of :func:`distance_at`: ``(lower node index, fraction, inside)``."""
    u = (x - lo) / pitch
    ins = u >= 0.0 and u <= n - 1
    if u < 0.0:
        u = 0.0
    elif u > n - 1:
        u = n - 1.0
    k = int(math.floor(u))
    if k > n - 2:
        k = n - 2
    return k, u - k, ins


@njit(cache=True, inline="always")
def distance_at(values, lower, pitch, px, py, pz):
    """Trilinear value and gradient of a node grid ``values (nx, ny, nz)`` at one point (m):
    ``(d, d_x, d_y, d_z)`` (see :func:`trilinear_distance`). Also called per sample by the
    trajectory optimizer's fused cost (:mod:`planner.trajectory._cost_kernels`)."""
    nx, ny, nz = values.shape
    x0, fx, inx = _axis_cell(px, lower[0], pitch, nx)
    y0, fy, iny = _axis_cell(py, lower[1], pitch, ny)
    z0, fz, inz = _axis_cell(pz, lower[2], pitch, nz)
    # along z, then y, then x (the same order as DistanceField's numpy reference)
    c00 = values[x0, y0, z0] * (1 - fz) + values[x0, y0, z0 + 1] * fz
    c01 = values[x0, y0 + 1, z0] * (1 - fz) + values[x0, y0 + 1, z0 + 1] * fz
    c10 = values[x0 + 1, y0, z0] * (1 - fz) + values[x0 + 1, y0, z0 + 1] * fz
    c11 = values[x0 + 1, y0 + 1, z0] * (1 - fz) + values[x0 + 1, y0 + 1, z0 + 1] * fz
    d00 = values[x0, y0, z0 + 1] - values[x0, y0, z0]
    d01 = values[x0, y0 + 1, z0 + 1] - values[x0, y0 + 1, z0]
    d10 = values[x0 + 1, y0, z0 + 1] - values[x0 + 1, y0, z0]
    d11 = values[x0 + 1, y0 + 1, z0 + 1] - values[x0 + 1, y0 + 1, z0]
    c0 = c00 * (1 - fy) + c01 * fy
    c1 = c10 * (1 - fy) + c11 * fy
    d = c0 * (1 - fx) + c1 * fx
    gx = c1 - c0
    gy = (c01 - c00) * (1 - fx) + (c11 - c10) * fx
    gz = (d00 * (1 - fy) + d01 * fy) * (1 - fx) + (d10 * (1 - fy) + d11 * fy) * fx
    return d, (gx / pitch if inx else 0.0), (gy / pitch if iny else 0.0), (gz / pitch if inz else 0.0)


@njit(cache=True)
def trilinear_distance(values, lower, pitch, points, dist, grad):
    """Trilinear value and gradient of a node grid ``values (nx, ny, nz)`` at ``points (N, 3)`` m.

    Nodes at ``lower + i * pitch``. Per axis the parameter is clamped into the grid; on an axis
    where the point lies outside the grid the gradient component is 0 (the clamped value is
    constant there). On a cell face the cell below is used except on the last face (one-sided).
    dist : (N,) m; grad : (N, 3) m per m (outputs).
    """
    for i in range(points.shape[0]):
        dist[i], grad[i, 0], grad[i, 1], grad[i, 2] = distance_at(values, lower, pitch, points[i, 0], points[i, 1],
                                                                  points[i, 2])  # fmt: skip


#: Per-pose outcome codes of :func:`motion_prepass` (``code[i]``), also the index into ``counts``.
PREPASS_OUT_OF_BOUNDS, PREPASS_INSIDE_SOLID, PREPASS_HIT, PREPASS_FREE, PREPASS_UNDECIDED = 0, 1, 2, 3, 4


@njit(cache=True)
def motion_prepass(points, use_bounds, bounds, bounds_tol, centers, rotations, half, tol, use_grid, grid, grid_lo, grid_pitch,
                   lower_slack, upper_slack, hit_below, free_above, code, counts):
    """The collision pre-pass of :meth:`scenes.collision.CollisionChecker.is_valid_many` for a
    sphere or capsule robot without mesh solids, in one call; the same decisions as its numpy path.

    Per point, in order: outside ``[bounds[0] - bounds_tol, bounds[1] + bounds_tol]`` (when
    ``use_bounds``; ``bounds`` (2, 3) m) -> ``PREPASS_OUT_OF_BOUNDS``; strictly inside a box (as
    :func:`points_vs_boxes` with ``tol``) -> ``PREPASS_INSIDE_SOLID``; then a lower and an upper
    bound of the distance to the surface: the exact box distance (``use_grid`` False) or the node
    grid ``grid`` (nodes ``grid_lo + i * grid_pitch``, nearest node, ``-lower_slack`` /
    ``+upper_slack``; outside the grid ``(-inf, inf)``); ``upper < hit_below`` ->
    ``PREPASS_HIT``, else ``lower > free_above`` -> ``PREPASS_FREE``, else ``PREPASS_UNDECIDED``.

    points : (N, 3) float64 m; code : (N,) int8 and counts : (5,) int64 (outputs, ``counts[c]``
    the number of points with code ``c``).
    """
    for c in range(counts.shape[0]):
        counts[c] = 0
    B = centers.shape[0]
    lo0, lo1, lo2 = bounds[0, 0] - bounds_tol, bounds[0, 1] - bounds_tol, bounds[0, 2] - bounds_tol
    hi0, hi1, hi2 = bounds[1, 0] + bounds_tol, bounds[1, 1] + bounds_tol, bounds[1, 2] + bounds_tol
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        if use_bounds and not (lo0 <= px <= hi0 and lo1 <= py <= hi1 and lo2 <= pz <= hi2):
            code[i] = PREPASS_OUT_OF_BOUNDS
            counts[PREPASS_OUT_OF_BOUNDS] += 1
            continue
        ins = False
        best = math.inf
        for b in range(B):  # the arithmetic of points_vs_boxes, operation by operation
            d0 = px - centers[b, 0]
            d1 = py - centers[b, 1]
            d2 = pz - centers[b, 2]
            l0 = abs(rotations[b, 0, 0] * d0 + rotations[b, 1, 0] * d1 + rotations[b, 2, 0] * d2)
            l1 = abs(rotations[b, 0, 1] * d0 + rotations[b, 1, 1] * d1 + rotations[b, 2, 1] * d2)
            l2 = abs(rotations[b, 0, 2] * d0 + rotations[b, 1, 2] * d1 + rotations[b, 2, 2] * d2)
            if l0 < half[b, 0] - tol and l1 < half[b, 1] - tol and l2 < half[b, 2] - tol:
                ins = True
                break  # inside decides the pose; its distance is not used
            e0 = max(l0 - half[b, 0], 0.0)
            e1 = max(l1 - half[b, 1], 0.0)
            e2 = max(l2 - half[b, 2], 0.0)
            s = e0 * e0 + e1 * e1 + e2 * e2
            if s < best:
                best = s
        if ins:
            code[i] = PREPASS_INSIDE_SOLID
            counts[PREPASS_INSIDE_SOLID] += 1
            continue
        if use_grid:
            lower = -math.inf
            upper = math.inf
            ux = np.rint((px - grid_lo[0]) / grid_pitch)
            uy = np.rint((py - grid_lo[1]) / grid_pitch)
            uz = np.rint((pz - grid_lo[2]) / grid_pitch)
            if (0.0 <= ux < grid.shape[0] and 0.0 <= uy < grid.shape[1] and 0.0 <= uz < grid.shape[2]):
                d = grid[int(ux), int(uy), int(uz)]
                lower = d - lower_slack
                upper = d + upper_slack
        else:
            lower = upper = math.sqrt(best)
        if upper < hit_below:
            c = PREPASS_HIT
        elif lower > free_above:
            c = PREPASS_FREE
        else:
            c = PREPASS_UNDECIDED
        code[i] = c
        counts[c] += 1
