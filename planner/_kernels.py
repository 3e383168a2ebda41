"""numba kernels for the OMPL callback path: the camera poses along one edge in one call.

They reproduce :meth:`planner.spaces.SE3Space._interp_rows` / ``XYZYawSpace._interp_rows``
followed by ``poses`` exactly (tested), without the dozen small numpy temporaries.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["edge_poses_se3", "edge_poses_yaw", "table_yaw", "edge_poses_table_yaw", "table_axis",
           "look_at_rows", "edge_poses_table_axis"]

_PI = math.pi
_TWO_PI = 2.0 * math.pi
#: Orientation tables: interpolation fractions (in voxels) this close to 0 or 1 are snapped.
_SNAP = 1e-9


@njit(cache=True)
def _wrap(a):
    return (a + _PI) % _TWO_PI - _PI


@njit(cache=True, inline="always")
def _yaw_rotation(yaw, R_body_cam, R, i):
    """``R[i] = Rz(yaw) @ R_body_cam`` (camera attitude of a level body at ``yaw``)."""
    c = math.cos(yaw)
    s = math.sin(yaw)
    for k in range(3):
        R[i, 0, k] = c * R_body_cam[0, k] - s * R_body_cam[1, k]
        R[i, 1, k] = s * R_body_cam[0, k] + c * R_body_cam[1, k]
        R[i, 2, k] = R_body_cam[2, k]


@njit(cache=True)
def edge_poses_yaw(a, b, n, R_body_cam):
    """Poses at ``t = i / n, i = 0..n`` of the xyz+yaw motion ``a -> b`` (coords ``(4,)``).

    Returns positions ``(n + 1, 3)`` m and ``R_world_cam (n + 1, 3, 3)``.
    """
    P = np.empty((n + 1, 3))
    R = np.empty((n + 1, 3, 3))
    d = _wrap(b[3] - a[3])
    for i in range(n + 1):
        t = i / n
        for k in range(3):
            P[i, k] = a[k] + t * (b[k] - a[k])
        yaw = _wrap(a[3] + t * d)
        _yaw_rotation(yaw, R_body_cam, R, i)
    return P, R


@njit(cache=True)
def edge_poses_se3(a, b, n, R_body_cam):
    """Poses at ``t = i / n, i = 0..n`` of the SE3 motion ``a -> b`` (coords ``x y z qx qy qz qw``).

    Shortest-arc slerp of the attitude. Returns positions ``(n + 1, 3)`` m and
    ``R_world_cam (n + 1, 3, 3)``.
    """
    P = np.empty((n + 1, 3))
    R = np.empty((n + 1, 3, 3))
    qa = a[3:7]
    qb = b[3:7].copy()
    d = qa[0] * qb[0] + qa[1] * qb[1] + qa[2] * qb[2] + qa[3] * qb[3]
    if d < 0.0:
        qb = -qb
        d = -d
    d = min(max(d, 0.0), 1.0)
    theta = math.acos(d)
    s = math.sin(theta)
    Rb = np.empty((3, 3))
    for i in range(n + 1):
        t = i / n
        for k in range(3):
            P[i, k] = a[k] + t * (b[k] - a[k])
        if s < 1e-9:
            wa = 1.0 - t
            wb = t
        else:
            wa = math.sin((1.0 - t) * theta) / s
            wb = math.sin(t * theta) / s
        x = wa * qa[0] + wb * qb[0]
        y = wa * qa[1] + wb * qb[1]
        z = wa * qa[2] + wb * qb[2]
        w = wa * qa[3] + wb * qb[3]
        nrm = math.sqrt(x * x + y * y + z * z + w * w)
        x /= nrm
        y /= nrm
        z /= nrm
        w /= nrm
        Rb[0, 0] = 1 - 2 * (y * y + z * z)
        Rb[0, 1] = 2 * (x * y - w * z)
        Rb[0, 2] = 2 * (x * z + w * y)
        Rb[1, 0] = 2 * (x * y + w * z)
        Rb[1, 1] = 1 - 2 * (x * x + z * z)
        Rb[1, 2] = 2 * (y * z - w * x)
        Rb[2, 0] = 2 * (x * z - w * y)
        Rb[2, 1] = 2 * (y * z + w * x)
        Rb[2, 2] = 1 - 2 * (x * x + y * y)
        for r in range(3):
            for c in range(3):
                R[i, r, c] = Rb[r, 0] * R_body_cam[0, c] + Rb[r, 1] * R_body_cam[1, c] + Rb[r, 2] * R_body_cam[2, c]
    return P, R


# -- orientation tables (best yaw / best view at voxel centers, interpolated) -----------------


@njit(cache=True, inline="always")
def _axis(x, lo, vs, n):
    """Lower corner index and fraction along one axis between voxel centers (the field's
    trilinear convention: clamped to the first / last center; fractions within ``_SNAP`` of
    0 or 1 are snapped)."""
    g = (x - lo) / vs - 0.5
    if n == 1 or g <= 0.0:
        return 0, 0.0
    if g >= n - 1:
        return n - 2, 1.0
    i = int(math.floor(g))
    if i > n - 2:
        i = n - 2
    f = g - i
    # a position at a voxel center up to rounding takes that center's entry exactly
    if f < _SNAP:
        f = 0.0
    elif f > 1.0 - _SNAP:
        f = 1.0
    return i, f


@njit(cache=True, inline="always")
def _table_vector(table, lo, vs, shape, px, py, pz, out):
    """Trilinear interpolation of the ``(nx, ny, nz, K)`` table at one position into ``out (K,)``."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    ix, fx = _axis(px, lo[0], vs, nx)
    iy, fy = _axis(py, lo[1], vs, ny)
    iz, fz = _axis(pz, lo[2], vs, nz)
    K = out.shape[0]
    for k in range(K):
        out[k] = 0.0
    for cx in range(2):
        wx = fx if cx else 1.0 - fx
        jx = min(ix + cx, nx - 1)
        for cy in range(2):
            wy = fy if cy else 1.0 - fy
            jy = min(iy + cy, ny - 1)
            for cz in range(2):
                w = wx * wy * (fz if cz else 1.0 - fz)
                if w == 0.0:
                    continue
                jz = min(iz + cz, nz - 1)
                for k in range(K):
                    out[k] += w * table[jx, jy, jz, k]


@njit(cache=True)
def table_yaw(positions, table, lo, vs, shape):
    """Yaw ``(N,)`` rad: ``atan2`` of the interpolated ``(cos, sin)`` table at ``positions (N, 3)``."""
    N = positions.shape[0]
    out = np.empty(N)
    v = np.empty(2)
    for q in range(N):
        _table_vector(table, lo, vs, shape, positions[q, 0], positions[q, 1], positions[q, 2], v)
        out[q] = math.atan2(v[1], v[0])
    return out


@njit(cache=True)
def edge_poses_table_yaw(a, b, n, R_body_cam, table, lo, vs, shape):
    """Poses at ``t = i / n`` of the straight motion ``a -> b`` (positions ``(3,)``) with the
    yaw of the ``(cos, sin)`` table at each sample. Returns positions ``(n + 1, 3)`` and
    ``R_world_cam (n + 1, 3, 3)``."""
    P = np.empty((n + 1, 3))
    R = np.empty((n + 1, 3, 3))
    v = np.empty(2)
    for i in range(n + 1):
        t = i / n
        for k in range(3):
            P[i, k] = a[k] + t * (b[k] - a[k])
        _table_vector(table, lo, vs, shape, P[i, 0], P[i, 1], P[i, 2], v)
        yaw = math.atan2(v[1], v[0])
        _yaw_rotation(yaw, R_body_cam, R, i)
    return P, R


@njit(cache=True)
def table_axis(positions, table, lo, vs, shape):
    """Unit optical axes ``(N, 3)``: the interpolated axis table at ``positions``, normalized
    (``+x`` where the interpolated vector vanishes)."""
    N = positions.shape[0]
    out = np.empty((N, 3))
    v = np.empty(3)
    for q in range(N):
        _table_vector(table, lo, vs, shape, positions[q, 0], positions[q, 1], positions[q, 2], v)
        nrm = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if nrm < 1e-12:
            v[0], v[1], v[2] = 1.0, 0.0, 0.0
            nrm = 1.0
        for k in range(3):
            out[q, k] = v[k] / nrm
    return out


@njit(cache=True)
def look_at_rows(z):
    """``R_world_cam (N, 3, 3)`` for unit optical axes ``z (N, 3)``; the same frames as
    :func:`field.rotations.look_at` with ``up = +z`` (tested)."""
    N = z.shape[0]
    R = np.empty((N, 3, 3))
    for q in range(N):
        zx, zy, zz = z[q, 0], z[q, 1], z[q, 2]
        # x = z cross up, up = (0, 0, 1)
        xx, xy, xz = zy, -zx, 0.0
        nx = math.sqrt(xx * xx + xy * xy)
        if nx < 1e-9:
            if abs(zx) < 0.9:  # z cross (1, 0, 0)
                xx, xy, xz = 0.0, zz, -zy
            else:  # z cross (0, 1, 0)
                xx, xy, xz = -zz, 0.0, zx
            nx = math.sqrt(xx * xx + xy * xy + xz * xz)
        xx /= nx
        xy /= nx
        xz /= nx
        yx = zy * xz - zz * xy
        yy = zz * xx - zx * xz
        yz = zx * xy - zy * xx
        R[q, 0, 0], R[q, 1, 0], R[q, 2, 0] = xx, xy, xz
        R[q, 0, 1], R[q, 1, 1], R[q, 2, 1] = yx, yy, yz
        R[q, 0, 2], R[q, 1, 2], R[q, 2, 2] = zx, zy, zz
    return R


@njit(cache=True)
def edge_poses_table_axis(a, b, n, table, lo, vs, shape):
    """Poses at ``t = i / n`` of the straight motion ``a -> b`` with the camera looking along
    the interpolated optical-axis table. Returns positions ``(n + 1, 3)``, ``R_world_cam``."""
    P = np.empty((n + 1, 3))
    for i in range(n + 1):
        t = i / n
        for k in range(3):
            P[i, k] = a[k] + t * (b[k] - a[k])
    return P, look_at_rows(table_axis(P, table, lo, vs, shape))


@njit(cache=True)
def threshold_cost(m, threshold, scale, cap):
    """``min(max(threshold - m, 0) / scale, cap) ** 2`` per sample; NaN and ``-inf`` cost ``cap**2``.

    The threshold shaping of :class:`planner.objective.ThresholdShaping` in one call (a numpy
    expression on the ~10 samples of an edge costs several microseconds of small temporaries).
    """
    out = np.empty(m.shape[0])
    for i in range(m.shape[0]):
        x = m[i]
        if not x >= -1e300:  # NaN or -inf
            x = -1e300
        d = (threshold - x) / scale
        if d < 0.0:
            d = 0.0
        elif d > cap:
            d = cap
        out[i] = d * d
    return out
