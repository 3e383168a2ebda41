"""numba kernels of the field: grid lookups, batched queries and the one-pose query of fused callers."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._k_bases import query_coeffs
from ._k_common import FASTMATH, PACK_COL, PACK_ROW
from ._k_metrics import packed_metric_into

# ----------------------------------------------------------------------------------------------
# Grid lookups
# ----------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _nearest_index(x, lo, vs, n):
    i = int(math.floor((x - lo) / vs))
    if i < 0:
        i = 0
    elif i > n - 1:
        i = n - 1
    return i


@njit(cache=True, inline="always")
def trilinear_axis(x, lo, vs, n):
    """Lower corner index and fraction along one axis, interpolating between voxel centers."""
    g = (x - lo) / vs - 0.5
    if n == 1:
        return 0, 0.0
    if g <= 0.0:
        return 0, 0.0
    if g >= n - 1:
        return n - 2, 1.0
    i = int(math.floor(g))
    if i > n - 2:
        i = n - 2
    return i, g - i


# ----------------------------------------------------------------------------------------------
# Queries
# ----------------------------------------------------------------------------------------------


#: Poses per parallel work item of the query kernels (scratch arrays are allocated per chunk).
QUERY_CHUNK = 2048

#: Query kernels take ``order``: an (N,) int64 permutation to visit the poses in (voxel order,
#: so that neighbouring queries share cached kernels), or an empty array for the given order.
NO_ORDER = np.zeros(0, dtype=np.int64)


@njit(cache=True)
def voxel_order(positions, lower, vs, shape):
    """Counting sort of the poses by nearest voxel: (N,) int64 permutation, O(N + V)."""
    N = positions.shape[0]
    nx = shape[0]
    ny = shape[1]
    nz = shape[2]
    counts = np.zeros(nx * ny * nz + 1, dtype=np.int64)
    ids = np.empty(N, dtype=np.int64)
    for q in range(N):
        ix = _nearest_index(positions[q, 0], lower[0], vs, nx)
        iy = _nearest_index(positions[q, 1], lower[1], vs, ny)
        iz = _nearest_index(positions[q, 2], lower[2], vs, nz)
        v = (ix * ny + iy) * nz + iz
        ids[q] = v
        counts[v + 1] += 1
    for v in range(1, counts.shape[0]):
        counts[v] += counts[v - 1]
    order = np.empty(N, dtype=np.int64)
    for q in range(N):
        v = ids[q]
        order[counts[v]] = q
        counts[v] += 1
    return order


@njit(cache=True, inline="always")
def _quadratic_trace_row(kernel, row, a0, a1, a2, zx, zy, zz):
    lin = zx * kernel[row, 1] + zy * kernel[row, 2] + zz * kernel[row, 3]
    quad = (
        zx * (zx * kernel[row, 4] + 2.0 * (zy * kernel[row, 5] + zz * kernel[row, 6]))
        + zy * (zy * kernel[row, 7] + 2.0 * zz * kernel[row, 8])
        + zz * zz * kernel[row, 9]
    )
    return a0 * kernel[row, 0] + a1 * lin + a2 * quad


@njit(cache=True, inline="always")
def _trace_quadratic_point(kernel, lx, ly, lz, vs, inv_vs, nx, ny, nz, a0, a1, a2, x, y, z, zx, zy, zz, trilinear):
    """Quadratic-basis trace at position ``(x, y, z)`` for the optical axis ``(zx, zy, zz)``."""
    if not trilinear:
        ix = min(max(int((x - lx) * inv_vs), 0), nx - 1)
        iy = min(max(int((y - ly) * inv_vs), 0), ny - 1)
        iz = min(max(int((z - lz) * inv_vs), 0), nz - 1)
        return _quadratic_trace_row(kernel, (ix * ny + iy) * nz + iz, a0, a1, a2, zx, zy, zz)
    ix, fx = trilinear_axis(x, lx, vs, nx)
    iy, fy = trilinear_axis(y, ly, vs, ny)
    iz, fz = trilinear_axis(z, lz, vs, nz)
    # Interpolate the 10 kernel numbers, then contract once (the query is linear).
    k0 = 0.0
    k1 = 0.0
    k2 = 0.0
    k3 = 0.0
    k4 = 0.0
    k5 = 0.0
    k6 = 0.0
    k7 = 0.0
    k8 = 0.0
    k9 = 0.0
    dz_ = 1 if iz + 1 < nz else 0
    dy_ = nz if iy + 1 < ny else 0
    dx_ = ny * nz if ix + 1 < nx else 0
    base = (ix * ny + iy) * nz + iz
    for corner in range(8):
        cx = corner >> 2
        cy = (corner >> 1) & 1
        cz = corner & 1
        w = (fx if cx else 1.0 - fx) * (fy if cy else 1.0 - fy) * (fz if cz else 1.0 - fz)
        row = base + cx * dx_ + cy * dy_ + cz * dz_
        k0 += w * kernel[row, 0]
        k1 += w * kernel[row, 1]
        k2 += w * kernel[row, 2]
        k3 += w * kernel[row, 3]
        k4 += w * kernel[row, 4]
        k5 += w * kernel[row, 5]
        k6 += w * kernel[row, 6]
        k7 += w * kernel[row, 7]
        k8 += w * kernel[row, 8]
        k9 += w * kernel[row, 9]
    lin = zx * k1 + zy * k2 + zz * k3
    quad = zx * (zx * k4 + 2.0 * (zy * k5 + zz * k6)) + zy * (zy * k7 + 2.0 * zz * k8) + zz * zz * k9
    return a0 * k0 + a1 * lin + a2 * quad


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def query_trace_quadratic(kernel, lower, vs, shape, params, positions, rotations, trilinear, order, out):
    """Trace query specialised for the quadratic basis (no scratch arrays). kernel : (V, 10)."""
    N = positions.shape[0]
    nx = shape[0]
    ny = shape[1]
    nz = shape[2]
    a0 = params[0]
    a1 = params[1]
    a2 = params[2]
    inv_vs = 1.0 / vs
    lx = lower[0]
    ly = lower[1]
    lz = lower[2]
    n_chunks = (N + QUERY_CHUNK - 1) // QUERY_CHUNK
    has_order = order.shape[0] > 0
    for ch in prange(n_chunks):
        for jq in range(ch * QUERY_CHUNK, min(N, (ch + 1) * QUERY_CHUNK)):
            q = order[jq] if has_order else jq
            out[q] = _trace_quadratic_point(
                kernel, lx, ly, lz, vs, inv_vs, nx, ny, nz, a0, a1, a2,
                positions[q, 0], positions[q, 1], positions[q, 2],
                rotations[q, 0, 2], rotations[q, 1, 2], rotations[q, 2, 2], trilinear,
            )  # fmt: skip


@njit(cache=True, inline="always")
def _trace_point(kernel, lower, vs, nx, ny, nz, K, c, x, y, z, trilinear):
    """Trace at ``(x, y, z)`` from the query coefficients ``c (K,)``, any basis."""
    if not trilinear:
        ix = _nearest_index(x, lower[0], vs, nx)
        iy = _nearest_index(y, lower[1], vs, ny)
        iz = _nearest_index(z, lower[2], vs, nz)
        row = (ix * ny + iy) * nz + iz
        s = 0.0
        for k in range(K):
            s += c[k] * kernel[row, k]
        return s
    ix, fx = trilinear_axis(x, lower[0], vs, nx)
    iy, fy = trilinear_axis(y, lower[1], vs, ny)
    iz, fz = trilinear_axis(z, lower[2], vs, nz)
    total = 0.0
    for cx in range(2):
        wx = fx if cx == 1 else 1.0 - fx
        if wx == 0.0:
            continue
        for cy in range(2):
            wy = fy if cy == 1 else 1.0 - fy
            if wy == 0.0:
                continue
            for cz in range(2):
                wz = fz if cz == 1 else 1.0 - fz
                if wz == 0.0:
                    continue
                row = ((ix + cx) * ny + iy + cy) * nz + iz + cz
                s = 0.0
                for k in range(K):
                    s += c[k] * kernel[row, k]
                total += wx * wy * wz * s
    return total


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def query_trace(kernel, lower, vs, shape, kind, L, params, positions, rotations, trilinear, order, out):
    """Trace of the approximated information, any basis. kernel : (V, K); out : (N,)."""
    N = positions.shape[0]
    K = kernel.shape[1]
    nx = shape[0]
    ny = shape[1]
    nz = shape[2]
    n_chunks = (N + QUERY_CHUNK - 1) // QUERY_CHUNK
    has_order = order.shape[0] > 0
    for ch in prange(n_chunks):
        c = np.empty(K)
        for jq in range(ch * QUERY_CHUNK, min(N, (ch + 1) * QUERY_CHUNK)):
            q = order[jq] if has_order else jq
            query_coeffs(kind, L, params, rotations[q, 0, 2], rotations[q, 1, 2], rotations[q, 2, 2], c)
            out[q] = _trace_point(kernel, lower, vs, nx, ny, nz, K, c, positions[q, 0], positions[q, 1],
                                  positions[q, 2], trilinear)  # fmt: skip


@njit(cache=True, inline="always")
def _contract_info_point(flat, lower, vs, shape, K, c, x, y, z, trilinear, tmp, packed):
    """``packed (21,) = sum_k c_k K_k`` at ``(x, y, z)``, nearest or trilinear.

    ``flat`` is the info kernel viewed as ``(V, K * 21)``. Trilinear interpolation first blends
    the 8 corner rows into ``tmp`` (``K * 21`` contiguous numbers: one simple loop that
    vectorizes), then contracts once with ``c``: the same multiply-adds as contracting every
    corner, about 1.8x faster.
    """
    nx = shape[0]
    ny = shape[1]
    nz = shape[2]
    KJ = K * 21
    if not trilinear:
        ix = _nearest_index(x, lower[0], vs, nx)
        iy = _nearest_index(y, lower[1], vs, ny)
        iz = _nearest_index(z, lower[2], vs, nz)
        row = (ix * ny + iy) * nz + iz
        for t in range(KJ):
            tmp[t] = flat[row, t]
    else:
        ix, fx = trilinear_axis(x, lower[0], vs, nx)
        iy, fy = trilinear_axis(y, lower[1], vs, ny)
        iz, fz = trilinear_axis(z, lower[2], vs, nz)
        dz_ = 1 if iz + 1 < nz else 0
        dy_ = nz if iy + 1 < ny else 0
        dx_ = ny * nz if ix + 1 < nx else 0
        r00 = (ix * ny + iy) * nz + iz
        r01 = r00 + dy_
        r10 = r00 + dx_
        r11 = r10 + dy_
        w00 = (1.0 - fx) * (1.0 - fy)
        w01 = (1.0 - fx) * fy
        w10 = fx * (1.0 - fy)
        w11 = fx * fy
        gz = 1.0 - fz
        for t in range(KJ):
            tmp[t] = (
                w00 * (gz * flat[r00, t] + fz * flat[r00 + dz_, t])
                + w01 * (gz * flat[r01, t] + fz * flat[r01 + dz_, t])
                + w10 * (gz * flat[r10, t] + fz * flat[r10 + dz_, t])
                + w11 * (gz * flat[r11, t] + fz * flat[r11 + dz_, t])
            )
    for j in range(21):
        packed[j] = 0.0
    for k in range(K):
        ck = c[k]
        off = k * 21
        for j in range(21):
            packed[j] += ck * tmp[off + j]


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def query_info(kernel, lower, vs, shape, kind, L, params, positions, rotations, trilinear, order, out):
    """Approximated information matrices. kernel : (V, K, 21); out : (N, 6, 6)."""
    N = positions.shape[0]
    K = kernel.shape[1]
    flat = kernel.reshape(kernel.shape[0], K * 21)
    n_chunks = (N + QUERY_CHUNK - 1) // QUERY_CHUNK
    has_order = order.shape[0] > 0
    for ch in prange(n_chunks):
        c = np.empty(K)
        packed = np.empty(21)
        tmp = np.empty(K * 21)
        for jq in range(ch * QUERY_CHUNK, min(N, (ch + 1) * QUERY_CHUNK)):
            q = order[jq] if has_order else jq
            query_coeffs(kind, L, params, rotations[q, 0, 2], rotations[q, 1, 2], rotations[q, 2, 2], c)
            _contract_info_point(
                flat, lower, vs, shape, K, c, positions[q, 0], positions[q, 1], positions[q, 2], trilinear, tmp, packed
            )
            for k in range(21):
                out[q, PACK_ROW[k], PACK_COL[k]] = packed[k]
                out[q, PACK_COL[k], PACK_ROW[k]] = packed[k]


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def query_info_metric(kernel, lower, vs, shape, kind, L, params, positions, rotations, trilinear, metric, order, out):
    """A metric of the approximated information matrices. out : (N,)."""
    N = positions.shape[0]
    K = kernel.shape[1]
    flat = kernel.reshape(kernel.shape[0], K * 21)
    n_chunks = (N + QUERY_CHUNK - 1) // QUERY_CHUNK
    has_order = order.shape[0] > 0
    for ch in prange(n_chunks):
        c = np.empty(K)
        packed = np.empty(21)
        tmp = np.empty(K * 21)
        A = np.empty((6, 6))
        for jq in range(ch * QUERY_CHUNK, min(N, (ch + 1) * QUERY_CHUNK)):
            q = order[jq] if has_order else jq
            query_coeffs(kind, L, params, rotations[q, 0, 2], rotations[q, 1, 2], rotations[q, 2, 2], c)
            _contract_info_point(
                flat, lower, vs, shape, K, c, positions[q, 0], positions[q, 1], positions[q, 2], trilinear, tmp, packed
            )
            out[q] = packed_metric_into(packed, metric, A)


# ----------------------------------------------------------------------------------------------
# One pose at a time, for fused callers (the planner's edge-cost kernels)
# ----------------------------------------------------------------------------------------------

#: :func:`points_metric` modes.
POINT_TRACE_QUADRATIC = 0
POINT_TRACE = 1
POINT_INFO = 2

# Layout of a field's kernel spec: one float64 array describing a field to a numba kernel, built
# by :func:`field.field.kernel_spec` (the one place that fills it); slot by slot:
#: ``spec[SPEC_MODE]``: the :func:`points_metric` mode (``POINT_TRACE_QUADRATIC``, ``POINT_TRACE``, ``POINT_INFO``).
SPEC_MODE = 0
#: ``spec[SPEC_KIND]``: the basis kind (``field.visibility.BASIS_QUADRATIC`` 0, ``BASIS_HARMONIC`` 1).
SPEC_KIND = 1
#: ``spec[SPEC_L]``: the visibility's degree ``L`` (the harmonic degree; 2 for the quadratic basis).
SPEC_L = 2
#: ``spec[SPEC_K]``: ``K``, the query coefficients (basis functions) per voxel.
SPEC_K = 3
#: ``spec[SPEC_J]``: ``J``, the numbers per coefficient: 1 (trace kernels), 21 (info: packed 6x6).
SPEC_J = 4
#: ``spec[SPEC_LX : SPEC_LX + 3]``: the grid's lower corner x, y, z (m).
SPEC_LX = 5
#: ``spec[SPEC_UX : SPEC_UX + 3]``: the grid's upper corner x, y, z (m), ``lower + shape * voxel_size``.
SPEC_UX = 8
#: ``spec[SPEC_VS]``: the voxel size (m).
SPEC_VS = 11
#: ``spec[SPEC_NX : SPEC_NX + 3]``: the grid's shape nx, ny, nz (voxels; row ``(ix * ny + iy) * nz + iz``).
SPEC_NX = 12
#: ``spec[SPEC_TRI]``: 1 for trilinear interpolation between voxel centers, 0 for the nearest voxel.
SPEC_TRI = 15
#: ``spec[SPEC_METRIC]``: the metric code (``field.metrics.METRICS[name].code``).
SPEC_METRIC = 16
#: ``spec[SPEC_NPARAMS]``: ``P``, the number of the visibility's query parameters.
SPEC_NPARAMS = 17
#: ``spec[SPEC_PARAMS : SPEC_PARAMS + P]``: the visibility's query parameters
#: (``visibility.query_params()``); then ``spec[SPEC_PARAMS + P : SPEC_PARAMS + P + K]``: the
#: per-coefficient scales of the gradient kernels (1 for the quadratic basis, ``h_l`` times the
#: harmonic normalization for the harmonic one: :func:`field._k_bases.harmonic_scale`). The
#: spec's length is ``SPEC_PARAMS + P + K``.
SPEC_PARAMS = 18


@njit(cache=True, inline="always")
def spec_grid(spec, o):
    """The grid of the kernel spec ``spec[o:]``: ``(lower (3,) view, upper (3,) view, voxel size,
    (nx, ny, nz), trilinear)``."""
    return (spec[o + SPEC_LX : o + SPEC_LX + 3], spec[o + SPEC_UX : o + SPEC_UX + 3], spec[o + SPEC_VS],
            (int(spec[o + SPEC_NX]), int(spec[o + SPEC_NX + 1]), int(spec[o + SPEC_NX + 2])),
            spec[o + SPEC_TRI] != 0.0)  # fmt: skip


@njit(cache=True, inline="always")
def spec_basis(spec, o):
    """The basis and metric of the kernel spec ``spec[o:]``: ``(kind, L, metric code,
    params (P,) view, scale (K,) view)``."""
    p0 = o + SPEC_PARAMS
    p1 = p0 + int(spec[o + SPEC_NPARAMS])
    return (int(spec[o + SPEC_KIND]), int(spec[o + SPEC_L]), int(spec[o + SPEC_METRIC]), spec[p0:p1],
            spec[p1 : p1 + int(spec[o + SPEC_K])])  # fmt: skip


@njit(cache=True, inline="always")
def _points_grid(spec, o):
    """``(K, lower (3,) view, vs, nx, ny, nz, trilinear, params view)`` of the kernel spec ``spec[o:]``."""
    return (int(spec[o + SPEC_K]), spec[o + SPEC_LX : o + SPEC_LX + 3], spec[o + SPEC_VS], int(spec[o + SPEC_NX]),
            int(spec[o + SPEC_NX + 1]), int(spec[o + SPEC_NX + 2]), spec[o + SPEC_TRI] != 0.0,
            spec[o + SPEC_PARAMS :])  # fmt: skip


@njit(cache=True, fastmath=FASTMATH)
def points_trace_quadratic(data, spec, o, P, Z, n, out):
    """:func:`points_metric` of a ``POINT_TRACE_QUADRATIC`` spec (the same arguments): a kernel
    of its own, so that a fused caller that knows the mode compiles only this path."""
    _k, lower, vs, nx, ny, nz, tri, params = _points_grid(spec, o)
    inv_vs = 1.0 / vs
    for i in range(n):
        out[i] = _trace_quadratic_point(
            data, lower[0], lower[1], lower[2], vs, inv_vs, nx, ny, nz, params[0], params[1], params[2],
            P[i, 0], P[i, 1], P[i, 2], Z[i, 0], Z[i, 1], Z[i, 2], tri,
        )  # fmt: skip


@njit(cache=True, fastmath=FASTMATH)
def points_trace(data, spec, o, P, Z, n, out):
    """:func:`points_metric` of a ``POINT_TRACE`` spec (any basis; the same arguments)."""
    K, lower, vs, nx, ny, nz, tri, params = _points_grid(spec, o)
    kind = int(spec[o + SPEC_KIND])
    L = int(spec[o + SPEC_L])
    c = np.empty(K)
    for i in range(n):
        query_coeffs(kind, L, params, Z[i, 0], Z[i, 1], Z[i, 2], c)
        out[i] = _trace_point(data, lower, vs, nx, ny, nz, K, c, P[i, 0], P[i, 1], P[i, 2], tri)


@njit(cache=True, fastmath=FASTMATH)
def points_info(data, spec, o, P, Z, n, out):
    """:func:`points_metric` of a ``POINT_INFO`` spec (the spec's metric of the interpolated
    information; the same arguments)."""
    K, lower, vs, nx, ny, nz, tri, params = _points_grid(spec, o)
    kind = int(spec[o + SPEC_KIND])
    L = int(spec[o + SPEC_L])
    metric = int(spec[o + SPEC_METRIC])
    c = np.empty(K)
    tmp = np.empty(K * 21)
    packed = np.empty(21)
    A = np.empty((6, 6))
    for i in range(n):
        query_coeffs(kind, L, params, Z[i, 0], Z[i, 1], Z[i, 2], c)
        _contract_info_point(data, lower, vs, (nx, ny, nz), K, c, P[i, 0], P[i, 1], P[i, 2], tri, tmp, packed)
        out[i] = packed_metric_into(packed, metric, A)


@njit(cache=True, fastmath=FASTMATH)
def points_metric(data, spec, o, P, Z, n, out):
    """Metric of the field at the poses ``P[i]`` (position, m) / ``Z[i]`` (optical axis),
    ``i < n``, into ``out[:n]``; ``spec[o:]`` is a kernel spec (``SPEC_*``).

    ``data`` is the kernel as ``(V, C)`` (the info kernel flattened to ``(V, K * 21)``).
    Positions are clamped into the grid (the ``outside="clip"`` semantics). The arithmetic of
    the batched query kernels (tested equal); serial, with the mode switch outside the pose
    loop, for fused callers such as the planner's one-call edge costs.

    The switch runs :func:`points_trace_quadratic`, :func:`points_trace` or :func:`points_info`;
    compiling it compiles all three (and every metric). A caller that knows the mode when it
    picks its kernel calls the one it needs instead (the planner's edge costs,
    ``planner.sampling._kernels.edge_cost_kernel``): compiling that one compiles only its path.
    """
    mode = int(spec[o + SPEC_MODE])
    if mode == POINT_TRACE_QUADRATIC:
        points_trace_quadratic(data, spec, o, P, Z, n, out)
    elif mode == POINT_TRACE:
        points_trace(data, spec, o, P, Z, n, out)
    else:
        points_info(data, spec, o, P, Z, n, out)

