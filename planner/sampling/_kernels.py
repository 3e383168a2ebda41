"""numba kernels for the OMPL callback path: the camera poses along one edge in one call.

They reproduce :meth:`planner.sampling.spaces.SE3Space.interp_rows` / ``XYZYawSpace.interp_rows``
followed by ``poses`` exactly (tested), without the dozen small numpy temporaries.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from field.kernel_api import (
    POINT_INFO,
    POINT_TRACE,
    POINT_TRACE_QUADRATIC,
    SPEC_MODE,
    points_info,
    points_metric,
    points_trace,
    points_trace_quadratic,
    trilinear_axis,
)

__all__ = ["edge_poses_se3", "edge_poses_yaw", "table_yaw", "edge_poses_table_yaw", "table_axis",
           "look_at_rows", "edge_poses_table_axis", "threshold_cost", "edge_cost_yaw", "edge_cost_se3",
           "edge_cost_kernel"]

_PI = math.pi
_TWO_PI = 2.0 * math.pi
#: Orientation tables: interpolation fractions (in voxels) this close to 0 or 1 are snapped.
_SNAP = 1e-9
#: Fast math without nnan / ninf (NaN and -inf metrics keep their meaning in the shaping).
_FM = {"reassoc", "contract", "nsz", "arcp"}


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


@njit(cache=True, inline="always")
def _slerp_weights(t, theta, s):
    """Weights of the two unit quaternions at ``t`` on their arc (angle ``theta``,
    ``s = sin(theta)``); linear where the arc is shorter than rounding."""
    if s < 1e-9:
        return 1.0 - t, t
    return math.sin((1.0 - t) * theta) / s, math.sin(t * theta) / s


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
        wa, wb = _slerp_weights(t, theta, s)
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
    i, f = trilinear_axis(x, lo, vs, n)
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


@njit(cache=True, inline="always")
def _threshold_one(x, threshold, scale, cap):
    if not x >= -1e300:  # NaN or -inf
        x = -1e300
    d = (threshold - x) / scale
    if d < 0.0:
        d = 0.0
    elif d > cap:
        d = cap
    return d * d


@njit(cache=True)
def threshold_cost(m, threshold, scale, cap):
    """``min(max(threshold - m, 0) / scale, cap) ** 2`` per sample; NaN and ``-inf`` cost ``cap**2``.

    The threshold shaping of :class:`planner.sampling.objective.ThresholdShaping` in one call (a numpy
    expression on the ~10 samples of an edge costs several microseconds of small temporaries).
    """
    out = np.empty(m.shape[0])
    for i in range(m.shape[0]):
        out[i] = _threshold_one(m[i], threshold, scale, cap)
    return out


# -- fused edge costs: poses, field metric, shaping and trapezoid in one call -------------------

#: Shaping codes of the fused edge-cost kernels.
SHAPING_THRESHOLD = 0
SHAPING_INVERSE = 1

#: Layout of the planner part of a fused edge-cost config (float64), followed at ``CFG_SIZE`` by
#: the field's kernel spec (``field.kernel_api.KernelSpec.spec``, read by ``points_metric``):
#: weights, sampling steps (m, rad), shaping code and parameters, the divisor OMPL's costs are
#: scaled by, and the camera's optical axis in the body frame (``R_body_cam[:, 2]``).
(CFG_LW, CFG_IW, CFG_STEP_M, CFG_STEP_RAD, CFG_SHAPING, CFG_THRESHOLD, CFG_SCALE, CFG_CAP, CFG_EPS,
 CFG_COST_SCALE, CFG_AXIS) = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10)
CFG_SIZE = 13


@njit(cache=True, inline="always")
def _shaped(m, cfg):
    if cfg[CFG_SHAPING] == SHAPING_THRESHOLD:
        return _threshold_one(m, cfg[CFG_THRESHOLD], cfg[CFG_SCALE], cfg[CFG_CAP])
    if not m > 0.0:  # NaN and negative values count as no information
        m = 0.0
    return 1.0 / (m + cfg[CFG_EPS])


@njit(cache=True, inline="always")
def _segments(length, angle, cfg):
    return max(1, math.ceil(length / cfg[CFG_STEP_M]), math.ceil(angle / cfg[CFG_STEP_RAD]))


@njit(cache=True, inline="always")
def _integrate(m, n, length, cost, cfg):
    """The field metric ``m (n + 1,)`` at the sampled poses (overwritten), shaped, trapezoid
    over the edge; the weighted, scaled edge cost."""
    total = 0.0
    for i in range(n + 1):
        m[i] = _shaped(m[i], cfg)
        total += m[i]
    info = (total - 0.5 * (m[0] + m[n])) * (length / n)
    return (cost + cfg[CFG_IW] * info) / cfg[CFG_COST_SCALE]


@njit(cache=True, inline="always")
def _translation(a, b):
    """``dx, dy, dz`` and the length of the translation ``a -> b`` (no underflow for tiny
    motions, as ``math.dist``)."""
    dx = b[0] - a[0]
    dy = b[1] - a[1]
    dz = b[2] - a[2]
    return dx, dy, dz, math.hypot(math.hypot(dx, dy), dz)


#: ``mode`` of :func:`_edge_cost_kernels` for the kernels that read the metric's mode from the spec.
MODE_ANY = -1


def _edge_cost_kernels(mode):
    """``(edge_cost_yaw, edge_cost_se3)`` whose field metric is the ``points_*`` kernel of
    ``mode`` (``field.kernel_api.POINT_*``, a compile-time constant: numba prunes the other
    branches of the metric's switch before typing, so a kernel compiles only its mode's path), or
    :func:`field.kernel_api.points_metric` (the mode read from the spec) for :data:`MODE_ANY`.

    The kernels are closures over the integer ``mode`` only (numba's cache keys a closure on its
    cell contents: one cache entry per mode; a jitted function in a cell would be pickled with
    a per-process id and never hit the cache, so the kernels they call are module globals).
    """

    @njit(cache=True, fastmath=_FM)
    def edge_cost_yaw(a, b, cfg, data):
        """Cost of the xyz+yaw motion ``a -> b`` (coords tuples ``(x, y, z, yaw)``), divided by
        ``cfg[CFG_COST_SCALE]``: :meth:`planner.sampling.objective.EdgeEvaluator.edge_cost` in one call.

        The ``n + 1`` poses of :func:`edge_poses_yaw` (the yaw's cosine and sine by the rotation
        recurrence, equal to rounding), the field metric at each
        (:func:`field.kernel_api.points_metric`), the shaping, and the trapezoid rule.
        """
        dx, dy, dz, length = _translation(a, b)
        cost = cfg[CFG_LW] * length
        if cfg[CFG_IW] == 0.0 or length == 0.0:
            return cost / cfg[CFG_COST_SCALE]
        d = _wrap(b[3] - a[3])
        n = _segments(length, abs(d), cfg)
        bx, by, bz = cfg[CFG_AXIS], cfg[CFG_AXIS + 1], cfg[CFG_AXIS + 2]
        cy = math.cos(a[3])
        sy = math.sin(a[3])
        c_step = math.cos(d / n)
        s_step = math.sin(d / n)
        P = np.empty((n + 1, 3))
        Z = np.empty((n + 1, 3))
        for i in range(n + 1):
            t = i / n
            P[i, 0] = a[0] + t * dx
            P[i, 1] = a[1] + t * dy
            P[i, 2] = a[2] + t * dz
            Z[i, 0] = cy * bx - sy * by
            Z[i, 1] = sy * bx + cy * by
            Z[i, 2] = bz
            cy, sy = cy * c_step - sy * s_step, sy * c_step + cy * s_step
        m = np.empty(n + 1)
        if mode == POINT_TRACE_QUADRATIC:  # mode: a constant, numba prunes the other branches
            points_trace_quadratic(data, cfg, CFG_SIZE, P, Z, n + 1, m)
        elif mode == POINT_TRACE:
            points_trace(data, cfg, CFG_SIZE, P, Z, n + 1, m)
        elif mode == POINT_INFO:
            points_info(data, cfg, CFG_SIZE, P, Z, n + 1, m)
        else:
            points_metric(data, cfg, CFG_SIZE, P, Z, n + 1, m)
        return _integrate(m, n, length, cost, cfg)

    @njit(cache=True, fastmath=_FM)
    def edge_cost_se3(a, b, cfg, data):
        """Cost of the SE(3) motion ``a -> b`` (coords tuples ``x y z qx qy qz qw``), divided by
        ``cfg[CFG_COST_SCALE]``: the poses of :func:`edge_poses_se3` (shortest-arc slerp), the
        field metric at each, the shaping, and the trapezoid rule, in one call."""
        dx, dy, dz, length = _translation(a, b)
        cost = cfg[CFG_LW] * length
        if cfg[CFG_IW] == 0.0 or length == 0.0:
            return cost / cfg[CFG_COST_SCALE]
        qa0, qa1, qa2, qa3 = a[3], a[4], a[5], a[6]
        qb0, qb1, qb2, qb3 = b[3], b[4], b[5], b[6]
        d = qa0 * qb0 + qa1 * qb1 + qa2 * qb2 + qa3 * qb3
        n = _segments(length, 2.0 * math.acos(min(abs(d), 1.0)), cfg)
        if d < 0.0:
            qb0, qb1, qb2, qb3 = -qb0, -qb1, -qb2, -qb3
            d = -d
        d = min(max(d, 0.0), 1.0)
        theta = math.acos(d)
        s = math.sin(theta)
        bx, by, bz = cfg[CFG_AXIS], cfg[CFG_AXIS + 1], cfg[CFG_AXIS + 2]
        P = np.empty((n + 1, 3))
        Z = np.empty((n + 1, 3))
        for i in range(n + 1):
            t = i / n
            wa, wb = _slerp_weights(t, theta, s)
            x = wa * qa0 + wb * qb0
            y = wa * qa1 + wb * qb1
            z = wa * qa2 + wb * qb2
            w = wa * qa3 + wb * qb3
            nrm2 = x * x + y * y + z * z + w * w
            P[i, 0] = a[0] + t * dx
            P[i, 1] = a[1] + t * dy
            P[i, 2] = a[2] + t * dz
            # optical axis R_world_body @ R_body_cam[:, 2] (the unnormalized quaternion's rotation / |q|^2)
            Z[i, 0] = ((nrm2 - 2 * (y * y + z * z)) * bx + 2 * (x * y - w * z) * by + 2 * (x * z + w * y) * bz) / nrm2
            Z[i, 1] = (2 * (x * y + w * z) * bx + (nrm2 - 2 * (x * x + z * z)) * by + 2 * (y * z - w * x) * bz) / nrm2
            Z[i, 2] = (2 * (x * z - w * y) * bx + 2 * (y * z + w * x) * by + (nrm2 - 2 * (x * x + y * y)) * bz) / nrm2
        m = np.empty(n + 1)
        if mode == POINT_TRACE_QUADRATIC:  # mode: a constant, numba prunes the other branches
            points_trace_quadratic(data, cfg, CFG_SIZE, P, Z, n + 1, m)
        elif mode == POINT_TRACE:
            points_trace(data, cfg, CFG_SIZE, P, Z, n + 1, m)
        elif mode == POINT_INFO:
            points_info(data, cfg, CFG_SIZE, P, Z, n + 1, m)
        else:
            points_metric(data, cfg, CFG_SIZE, P, Z, n + 1, m)
        return _integrate(m, n, length, cost, cfg)

    return edge_cost_yaw, edge_cost_se3


edge_cost_yaw, edge_cost_se3 = _edge_cost_kernels(MODE_ANY)
_BY_MODE = {m: _edge_cost_kernels(m) for m in (POINT_TRACE_QUADRATIC, POINT_TRACE, POINT_INFO)}


def edge_cost_kernel(kernel, spec):
    """The fused edge-cost ``kernel`` (:func:`edge_cost_yaw` or :func:`edge_cost_se3`) for the
    field of the kernel spec ``spec`` (``field.kernel_api.KernelSpec.spec``): the same values,
    compiled for the spec's mode only (a first plan compiles one metric path, not all of them)."""
    mode = float(spec[SPEC_MODE])
    pair = _BY_MODE.get(int(mode)) if math.isfinite(mode) and mode == int(mode) else None
    if pair is None:
        raise ValueError(f"spec[SPEC_MODE]: must be one of {sorted(_BY_MODE)}, got {mode!r}")
    if kernel is edge_cost_yaw:
        return pair[0]
    if kernel is edge_cost_se3:
        return pair[1]
    raise ValueError(f"kernel: expected edge_cost_yaw or edge_cost_se3, got {kernel!r}")


@njit(cache=True)
def motion_samples_yaw(a, b, step_m, step_rad, lo, hi):
    """The samples ``t = i / n, i = 1..n`` of the xyz+yaw motion ``a -> b`` (coords tuples
    ``(x, y, z, yaw)``) that :meth:`planner.sampling.validity.Validity.motion_valid` checks, in
    one call: ``n`` from ``XYZYawSpace.segment_counts`` and the samples from ``interp_rows``,
    the same floating-point operations in the same order (no fast math), so the same values.

    Returns positions ``(n, 3)`` m and yaws ``(n,)`` rad; both empty (length 0) when an end
    is not finite or a sample lies outside ``[lo, hi]`` (the bounds with their tolerance
    already applied): such a motion is invalid.
    """
    for k in range(4):
        if not (math.isfinite(a[k]) and math.isfinite(b[k])):
            return np.empty((0, 3)), np.empty(0)
    dx = b[0] - a[0]
    dy = b[1] - a[1]
    dz = b[2] - a[2]
    dp = math.sqrt(dx * dx + dy * dy + dz * dz)
    d = _wrap(b[3] - a[3])
    n = max(math.ceil(dp / step_m), math.ceil(abs(d) / step_rad), 1)
    P = np.empty((n, 3))
    Y = np.empty(n)
    for i in range(1, n + 1):
        t = i / n
        for k in range(3):
            x = a[k] + t * (b[k] - a[k])
            if not (x >= lo[k] and x <= hi[k]):
                return np.empty((0, 3)), np.empty(0)
            P[i - 1, k] = x
        Y[i - 1] = _wrap(a[3] + t * d)
    return P, Y
