"""Rotation conventions of the whole project, in one place.

Internal quaternion order is **scalar first**: ``q = (w, x, y, z)`` (pytransform3d's order).
Every other order is converted at the boundary with the named helpers below:

- OMPL's ``SO3StateSpace`` state stores ``x, y, z, w``: :func:`wxyz_to_xyzw` / :func:`xyzw_to_wxyz`.
- scipy's ``Rotation.from_quat`` / ``as_quat`` is scalar last by default: the same helpers.

Rotation matrices are ``R_world_cam`` (camera-to-world): column 2 is the camera's optical
axis expressed in the world frame.

All functions are batch-first: ``(N, 4)`` quaternions, ``(N, 3, 3)`` matrices; a single
``(4,)`` / ``(3, 3)`` input returns a single output.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "quat_wxyz_to_matrix",
    "matrix_to_quat_wxyz",
    "wxyz_to_xyzw",
    "xyzw_to_wxyz",
    "yaw_to_matrix",
    "so3_exp",
    "look_at",
    "CAMERA_FORWARD_MOUNT",
]

#: ``R_body_cam`` of a forward-looking camera on a body whose x axis points forward and z axis
#: up: the camera's optical axis (+z_cam) is the body's +x, image x (+x_cam) is the body's -y and
#: image y (+y_cam) is the body's -z.
CAMERA_FORWARD_MOUNT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def wxyz_to_xyzw(q_wxyz):
    """Reorder ``(..., 4)`` quaternions from scalar-first to scalar-last (OMPL, scipy)."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    return q[..., [1, 2, 3, 0]]


def xyzw_to_wxyz(q_xyzw):
    """Reorder ``(..., 4)`` quaternions from scalar-last (OMPL, scipy) to scalar-first."""
    q = np.asarray(q_xyzw, dtype=np.float64)
    return q[..., [3, 0, 1, 2]]


def quat_wxyz_to_matrix(q_wxyz):
    """Rotation matrices from unit quaternions.

    Parameters
    ----------
    q_wxyz : (N, 4) or (4,) float64
        Scalar-first quaternions. They are normalized here; a zero quaternion raises.

    Returns
    -------
    R : (N, 3, 3) or (3, 3) float64
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    if q.shape[-1] != 4 or q.ndim != 2:
        raise ValueError(f"q_wxyz: expected shape (N, 4) or (4,), got {np.shape(q_wxyz)}")
    norm = np.linalg.norm(q, axis=1)
    if not np.all(np.isfinite(norm)) or np.any(norm < 1e-12):
        raise ValueError("q_wxyz: quaternions must be finite and non-zero")
    w, x, y, z = (q / norm[:, None]).T
    R = np.empty((q.shape[0], 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - w * z)
    R[:, 0, 2] = 2 * (x * z + w * y)
    R[:, 1, 0] = 2 * (x * y + w * z)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - w * x)
    R[:, 2, 0] = 2 * (x * z - w * y)
    R[:, 2, 1] = 2 * (y * z + w * x)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R[0] if single else R


def matrix_to_quat_wxyz(R):
    """Unit quaternions (scalar first, ``w >= 0``) from rotation matrices.

    Parameters
    ----------
    R : (N, 3, 3) or (3, 3) float64

    Returns
    -------
    q_wxyz : (N, 4) or (4,) float64
    """
    R = np.asarray(R, dtype=np.float64)
    single = R.ndim == 2
    R = R.reshape(-1, 3, 3)
    n = R.shape[0]
    tr = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    # Shepperd's method: pick the largest of (w, x, y, z) to divide by, vectorized.
    diag = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    which = np.argmax(diag, axis=1)
    q = np.empty((n, 4))
    m = which == 0
    s = np.sqrt(np.maximum(1.0 + tr[m], 0.0)) * 2
    q[m] = np.stack(
        [0.25 * s, (R[m, 2, 1] - R[m, 1, 2]) / s, (R[m, 0, 2] - R[m, 2, 0]) / s, (R[m, 1, 0] - R[m, 0, 1]) / s],
        axis=1,
    )
    m = which == 1
    s = np.sqrt(np.maximum(1.0 + R[m, 0, 0] - R[m, 1, 1] - R[m, 2, 2], 0.0)) * 2
    q[m] = np.stack(
        [(R[m, 2, 1] - R[m, 1, 2]) / s, 0.25 * s, (R[m, 0, 1] + R[m, 1, 0]) / s, (R[m, 0, 2] + R[m, 2, 0]) / s],
        axis=1,
    )
    m = which == 2
    s = np.sqrt(np.maximum(1.0 + R[m, 1, 1] - R[m, 0, 0] - R[m, 2, 2], 0.0)) * 2
    q[m] = np.stack(
        [(R[m, 0, 2] - R[m, 2, 0]) / s, (R[m, 0, 1] + R[m, 1, 0]) / s, 0.25 * s, (R[m, 1, 2] + R[m, 2, 1]) / s],
        axis=1,
    )
    m = which == 3
    s = np.sqrt(np.maximum(1.0 + R[m, 2, 2] - R[m, 0, 0] - R[m, 1, 1], 0.0)) * 2
    q[m] = np.stack(
        [(R[m, 1, 0] - R[m, 0, 1]) / s, (R[m, 0, 2] + R[m, 2, 0]) / s, (R[m, 1, 2] + R[m, 2, 1]) / s, 0.25 * s],
        axis=1,
    )
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q[0] if single else q


def yaw_to_matrix(yaw, R_body_cam=CAMERA_FORWARD_MOUNT):
    """``R_world_cam`` of a camera mounted on a body rotated by ``yaw`` about world +z.

    Parameters
    ----------
    yaw : (N,) or scalar float64, radians
    R_body_cam : (3, 3) float64
        Camera mounting in the body frame (default: forward-looking camera).

    Returns
    -------
    R_world_cam : (N, 3, 3) or (3, 3) float64
    """
    yaw_arr = np.asarray(yaw, dtype=np.float64)
    single = yaw_arr.ndim == 0
    yaw_arr = np.atleast_1d(yaw_arr)
    c, s = np.cos(yaw_arr), np.sin(yaw_arr)
    R_world_body = np.zeros((yaw_arr.size, 3, 3))
    R_world_body[:, 0, 0] = c
    R_world_body[:, 0, 1] = -s
    R_world_body[:, 1, 0] = s
    R_world_body[:, 1, 1] = c
    R_world_body[:, 2, 2] = 1.0
    R = R_world_body @ np.asarray(R_body_cam, dtype=np.float64)
    return R[0] if single else R


def so3_exp(phi):
    """Rotation matrices ``Exp(phi)`` of rotation vectors (Rodrigues).

    Parameters
    ----------
    phi : (N, 3) or (3,) float64, radians

    Returns
    -------
    R : (N, 3, 3) or (3, 3) float64
    """
    phi = np.asarray(phi, dtype=np.float64)
    single = phi.ndim == 1
    phi = np.atleast_2d(phi)
    theta = np.linalg.norm(phi, axis=1)
    K = np.zeros((phi.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2] = -phi[:, 2], phi[:, 1]
    K[:, 1, 0], K[:, 1, 2] = phi[:, 2], -phi[:, 0]
    K[:, 2, 0], K[:, 2, 1] = -phi[:, 1], phi[:, 0]
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    R = np.eye(3)[None] + a[:, None, None] * K + b[:, None, None] * (K @ K)
    return R[0] if single else R


def look_at(optical_axis_world, up_world=(0.0, 0.0, 1.0)):
    """``R_world_cam`` whose optical axis (+z_cam) points along ``optical_axis_world``.

    The image's +y axis points as close to ``-up_world`` as possible (image rows go down).

    Parameters
    ----------
    optical_axis_world : (N, 3) or (3,) float64, need not be normalized
    up_world : (3,) float64

    Returns
    -------
    R_world_cam : (N, 3, 3) or (3, 3) float64
    """
    z = np.asarray(optical_axis_world, dtype=np.float64)
    single = z.ndim == 1
    z = np.atleast_2d(z)
    z = z / np.linalg.norm(z, axis=1, keepdims=True)
    up = np.broadcast_to(np.asarray(up_world, dtype=np.float64), z.shape)
    x = np.cross(z, up)  # image x: right when up is up
    bad = np.linalg.norm(x, axis=1) < 1e-9
    if np.any(bad):
        alt = np.where(np.abs(z[bad, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        x[bad] = np.cross(z[bad], alt)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=2)
    return R[0] if single else R
