"""numba kernels for the OMPL callback path: the camera poses along one edge in one call.

They reproduce :meth:`planner.spaces.SE3Space._interp_rows` / ``XYZYawSpace._interp_rows``
followed by ``poses`` exactly (tested), without the dozen small numpy temporaries.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["edge_poses_se3", "edge_poses_yaw"]

_PI = math.pi
_TWO_PI = 2.0 * math.pi


@njit(cache=True)
def _wrap(a):
    return (a + _PI) % _TWO_PI - _PI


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
        c = math.cos(yaw)
        s = math.sin(yaw)
        for k in range(3):
            R[i, 0, k] = c * R_body_cam[0, k] - s * R_body_cam[1, k]
            R[i, 1, k] = s * R_body_cam[0, k] + c * R_body_cam[1, k]
            R[i, 2, k] = R_body_cam[2, k]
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
