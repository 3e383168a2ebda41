"""numba kernels of the tiled field's queries: every pose of a batch answered in one call from a
pool of resident blocks (:class:`field.tiled.TiledField`).

The pool is one ``(1 + S * R, C)`` array: row 0 is zeros (the blocks not stored), then ``S``
slots of ``R = bx * by * bz`` rows, one resident block each (row ``(lx * by + ly) * bz + lz`` of
its slot holds the block's local voxel ``(lx, ly, lz)``; a block at the grid's upper edge fills
only part of its slot). ``slot`` (one int per block of the grid, x slowest) gives a block's slot,
or :data:`ZERO_BLOCK` for a block not stored. The caller makes every block a pose reads resident
before the call (:func:`mark_blocks` names them, with a one-voxel margin); the kernels do not check.

Each pose's voxel indices and weights are computed from the global grid (``lower``, the voxel
size, ``shape``), with the arithmetic of the dense field's query kernels (:mod:`field._k_query`)
and of its gradient kernel (:mod:`field._k_gradient`): only the row a corner is read from
differs, so the answers are the dense field's, bit for bit (tested).

``grid`` (int64): ``nx, ny, nz, bx, by, bz, nbx, nby, nbz, R``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._k_bases import query_coeffs
from ._k_common import FASTMATH, GRADIENT_PARALLEL_MIN_BATCH, PACK_COL, PACK_ROW, PARALLEL_MIN_BATCH, SerialTwins
from ._k_gradient import CHUNK as GRADIENT_CHUNK
from ._k_gradient import axis_weights, coeffs_grad, corner_weight, gradient_scratch
from ._k_metrics import metric_value_weights, packed_metric_into
from ._k_query import QUERY_CHUNK, trilinear_axis

#: ``slot[b]`` of a block that is not stored: its voxels read as zeros (the pool's row 0).
ZERO_BLOCK = -1
#: ``slot[b]`` of a stored block that is not resident.
ABSENT = -2


@njit(cache=True, inline="always")
def _nearest_floor(x, lo, vs, n):
    i = int(math.floor((x - lo) / vs))
    if i < 0:
        i = 0
    elif i > n - 1:
        i = n - 1
    return i


@njit(cache=True, inline="always")
def _axis(x, lo, vs, inv_vs, n, trilinear, truncate):
    """``(i0, f, i1)``: the voxel indices a query reads along one axis (``i1 == i0`` when one) and
    the trilinear fraction, as the dense kernels compute them (``truncate``: the quadratic trace
    kernel's nearest voxel, ``int((x - lo) / vs)`` through ``inv_vs``)."""
    if not trilinear:
        if truncate:
            i = min(max(int((x - lo) * inv_vs), 0), n - 1)
        else:
            i = _nearest_floor(x, lo, vs, n)
        return i, 0.0, i
    i, f = trilinear_axis(x, lo, vs, n)
    return i, f, (i + 1 if i + 1 < n else i)


@njit(cache=True, inline="always")
def _rows(slot, grid, ix0, ix1, iy0, iy1, iz0, iz1, rows):
    """The pool rows of the 8 corners ``(ix{cx}, iy{cy}, iz{cz})``, corner ``(cx << 2) | (cy << 1) | cz``."""
    bx = grid[3]
    by = grid[4]
    bz = grid[5]
    nby = grid[7]
    nbz = grid[8]
    R = grid[9]
    for corner in range(8):
        ix = ix1 if corner >> 2 else ix0
        iy = iy1 if (corner >> 1) & 1 else iy0
        iz = iz1 if corner & 1 else iz0
        kx = ix // bx
        ky = iy // by
        kz = iz // bz
        s = slot[(kx * nby + ky) * nbz + kz]
        if s < 0:
            rows[corner] = 0
        else:
            rows[corner] = 1 + s * R + ((ix - kx * bx) * by + (iy - ky * by)) * bz + (iz - kz * bz)


@njit(cache=True, inline="always")
def _pose_rows(slot, grid, lower, vs, inv_vs, x, y, z, trilinear, truncate, rows):
    """Fills ``rows (8,)`` for the position ``(x, y, z)``; returns the fractions ``(fx, fy, fz)``."""
    ix0, fx, ix1 = _axis(x, lower[0], vs, inv_vs, grid[0], trilinear, truncate)
    iy0, fy, iy1 = _axis(y, lower[1], vs, inv_vs, grid[1], trilinear, truncate)
    iz0, fz, iz1 = _axis(z, lower[2], vs, inv_vs, grid[2], trilinear, truncate)
    _rows(slot, grid, ix0, ix1, iy0, iy1, iz0, iz1, rows)
    return fx, fy, fz


@njit(cache=True, inline="always")
def _block_span(x, lo, vs, inv_vs, n, b, trilinear, truncate):
    """The first and last block along one axis a query at ``x`` can read: the blocks of the voxels
    it reads, one voxel more on each side (a kernel compiled with fast-math may round a voxel
    coordinate on a voxel face to either side)."""
    i0, f, i1 = _axis(x, lo, vs, inv_vs, n, trilinear, truncate)
    return max(i0 - 1, 0) // b, min(i1 + 1, n - 1) // b


@njit(cache=True, inline="always")
def _mark_pose(x, y, z, lower, vs, inv_vs, grid, trilinear, truncate, mark):
    """Marks the blocks a query at ``(x, y, z)`` can read; returns the block of its first voxel."""
    bx0, bx1 = _block_span(x, lower[0], vs, inv_vs, grid[0], grid[3], trilinear, truncate)
    by0, by1 = _block_span(y, lower[1], vs, inv_vs, grid[1], grid[4], trilinear, truncate)
    bz0, bz1 = _block_span(z, lower[2], vs, inv_vs, grid[2], grid[5], trilinear, truncate)
    nby = grid[7]
    nbz = grid[8]
    for kx in range(bx0, bx1 + 1):
        for ky in range(by0, by1 + 1):
            for kz in range(bz0, bz1 + 1):
                mark[(kx * nby + ky) * nbz + kz] = True
    ix0, f, ix1 = _axis(x, lower[0], vs, inv_vs, grid[0], trilinear, truncate)
    iy0, f, iy1 = _axis(y, lower[1], vs, inv_vs, grid[1], trilinear, truncate)
    iz0, f, iz1 = _axis(z, lower[2], vs, inv_vs, grid[2], trilinear, truncate)
    return ((ix0 // grid[3]) * nby + iy0 // grid[4]) * nbz + iz0 // grid[5]


def blocks_per_group(block_voxels):
    """The most blocks the poses of one block can mark (:func:`pose_blocks`; a pose reads 2 voxels
    along an axis, marked with one more on each side): 3 per axis (4 for blocks of one voxel)."""
    return int(np.prod([3 if b >= 2 else 4 for b in block_voxels]))


@njit(cache=True)
def pose_blocks(positions, lower, vs, grid, trilinear, truncate, home, mark):
    """``home[q]``: the flat block of pose ``q``'s first voxel; ``mark[b] = True`` for every block
    a pose can read (the poses of one ``home`` block: at most :func:`blocks_per_group`)."""
    inv_vs = 1.0 / vs
    for q in range(positions.shape[0]):
        home[q] = _mark_pose(positions[q, 0], positions[q, 1], positions[q, 2], lower, vs, inv_vs, grid, trilinear,
                             truncate, mark)  # fmt: skip


@njit(cache=True)
def mark_blocks(positions, idx, lower, vs, grid, trilinear, truncate, mark):
    """``mark[b] = True`` for every block the poses ``idx`` can read."""
    inv_vs = 1.0 / vs
    for j in range(idx.shape[0]):
        q = idx[j]
        _mark_pose(positions[q, 0], positions[q, 1], positions[q, 2], lower, vs, inv_vs, grid, trilinear, truncate,
                   mark)  # fmt: skip


# ----------------------------------------------------------------------------------------------
# metric and information queries (the arithmetic of field._k_query)
# ----------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _quadratic_row(pool, row, a0, a1, a2, zx, zy, zz):
    lin = zx * pool[row, 1] + zy * pool[row, 2] + zz * pool[row, 3]
    quad = (
        zx * (zx * pool[row, 4] + 2.0 * (zy * pool[row, 5] + zz * pool[row, 6]))
        + zy * (zy * pool[row, 7] + 2.0 * zz * pool[row, 8])
        + zz * zz * pool[row, 9]
    )
    return a0 * pool[row, 0] + a1 * lin + a2 * quad


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def tiled_trace_quadratic(pool, slot, lower, vs, grid, params, positions, rotations, trilinear, idx, out):
    """``out[q]`` for ``q`` in ``idx``: the quadratic-basis trace (``query_trace_quadratic``)."""
    N = idx.shape[0]
    a0 = params[0]
    a1 = params[1]
    a2 = params[2]
    inv_vs = 1.0 / vs
    n_chunks = (N + QUERY_CHUNK - 1) // QUERY_CHUNK
    for ch in prange(n_chunks):
        rows = np.empty(8, dtype=np.int64)
        for jq in range(ch * QUERY_CHUNK, min(N, (ch + 1) * QUERY_CHUNK)):
            q = idx[jq]
            fx, fy, fz = _pose_rows(slot, grid, lower, vs, inv_vs, positions[q, 0], positions[q, 1],
                                    positions[q, 2], trilinear, True, rows)  # fmt: skip
            zx = rotations[q, 0, 2]
            zy = rotations[q, 1, 2]
            zz = rotations[q, 2, 2]
            if not trilinear:
                out[q] = _quadratic_row(pool, rows[0], a0, a1, a2, zx, zy, zz)
                continue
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
            for corner in range(8):
                cx = corner >> 2
                cy = (corner >> 1) & 1
                cz = corner & 1
                w = (fx if cx else 1.0 - fx) * (fy if cy else 1.0 - fy) * (fz if cz else 1.0 - fz)
                row = rows[corner]
                k0 += w * pool[row, 0]
                k1 += w * pool[row, 1]
                k2 += w * pool[row, 2]
                k3 += w * pool[row, 3]
                k4 += w * pool[row, 4]
                k5 += w * pool[row, 5]
                k6 += w * pool[row, 6]
                k7 += w * pool[row, 7]
                k8 += w * pool[row, 8]
                k9 += w * pool[row, 9]
            lin = zx * k1 + zy * k2 + zz * k3
            quad = zx * (zx * k4 + 2.0 * (zy * k5 + zz * k6)) + zy * (zy * k7 + 2.0 * zz * k8) + zz * zz * k9
            out[q] = a0 * k0 + a1 * lin + a2 * quad


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def tiled_trace(pool, slot, lower, vs, grid, kind, L, params, positions, rotations, trilinear, idx, out):
    """``out[q]`` for ``q`` in ``idx``: the trace, any basis (``query_trace``)."""
    N = idx.shape[0]
    K = pool.shape[1]
    inv_vs = 1.0 / vs
    n_chunks = (N + QUERY_CHUNK - 1) // QUERY_CHUNK
    for ch in prange(n_chunks):
        c = np.empty(K)
        rows = np.empty(8, dtype=np.int64)
        for jq in range(ch * QUERY_CHUNK, min(N, (ch + 1) * QUERY_CHUNK)):
            q = idx[jq]
            query_coeffs(kind, L, params, rotations[q, 0, 2], rotations[q, 1, 2], rotations[q, 2, 2], c)
            fx, fy, fz = _pose_rows(slot, grid, lower, vs, inv_vs, positions[q, 0], positions[q, 1],
                                    positions[q, 2], trilinear, False, rows)  # fmt: skip
            if not trilinear:
                row = rows[0]
                s = 0.0
                for k in range(K):
                    s += c[k] * pool[row, k]
                out[q] = s
                continue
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
                        row = rows[(cx << 2) | (cy << 1) | cz]
                        s = 0.0
                        for k in range(K):
                            s += c[k] * pool[row, k]
                        total += wx * wy * wz * s
            out[q] = total


@njit(cache=True, inline="always")
def _contract_info(pool, rows, fx, fy, fz, K, c, trilinear, tmp, packed):
    """``packed (21,) = sum_k c_k K_k`` from the corner rows (``_contract_info_point``'s arithmetic)."""
    KJ = K * 21
    if not trilinear:
        row = rows[0]
        for t in range(KJ):
            tmp[t] = pool[row, t]
    else:
        r000 = rows[0]
        r001 = rows[1]
        r010 = rows[2]
        r011 = rows[3]
        r100 = rows[4]
        r101 = rows[5]
        r110 = rows[6]
        r111 = rows[7]
        w00 = (1.0 - fx) * (1.0 - fy)
        w01 = (1.0 - fx) * fy
        w10 = fx * (1.0 - fy)
        w11 = fx * fy
        gz = 1.0 - fz
        for t in range(KJ):
            tmp[t] = (
                w00 * (gz * pool[r000, t] + fz * pool[r001, t])
                + w01 * (gz * pool[r010, t] + fz * pool[r011, t])
                + w10 * (gz * pool[r100, t] + fz * pool[r101, t])
                + w11 * (gz * pool[r110, t] + fz * pool[r111, t])
            )
    for j in range(21):
        packed[j] = 0.0
    for k in range(K):
        ck = c[k]
        off = k * 21
        for j in range(21):
            packed[j] += ck * tmp[off + j]


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def tiled_info(pool, slot, lower, vs, grid, kind, L, params, positions, rotations, trilinear, idx, out):
    """``out[q] (6, 6)`` for ``q`` in ``idx``: the information (``query_info``); pool rows ``K * 21``."""
    N = idx.shape[0]
    K = pool.shape[1] // 21
    inv_vs = 1.0 / vs
    n_chunks = (N + QUERY_CHUNK - 1) // QUERY_CHUNK
    for ch in prange(n_chunks):
        c = np.empty(K)
        packed = np.empty(21)
        tmp = np.empty(K * 21)
        rows = np.empty(8, dtype=np.int64)
        for jq in range(ch * QUERY_CHUNK, min(N, (ch + 1) * QUERY_CHUNK)):
            q = idx[jq]
            query_coeffs(kind, L, params, rotations[q, 0, 2], rotations[q, 1, 2], rotations[q, 2, 2], c)
            fx, fy, fz = _pose_rows(slot, grid, lower, vs, inv_vs, positions[q, 0], positions[q, 1],
                                    positions[q, 2], trilinear, False, rows)  # fmt: skip
            _contract_info(pool, rows, fx, fy, fz, K, c, trilinear, tmp, packed)
            for k in range(21):
                out[q, PACK_ROW[k], PACK_COL[k]] = packed[k]
                out[q, PACK_COL[k], PACK_ROW[k]] = packed[k]


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def tiled_info_metric(pool, slot, lower, vs, grid, kind, L, params, positions, rotations, trilinear, metric, idx,
                      out):  # fmt: skip
    """``out[q]`` for ``q`` in ``idx``: a metric of the information (``query_info_metric``)."""
    N = idx.shape[0]
    K = pool.shape[1] // 21
    inv_vs = 1.0 / vs
    n_chunks = (N + QUERY_CHUNK - 1) // QUERY_CHUNK
    for ch in prange(n_chunks):
        c = np.empty(K)
        packed = np.empty(21)
        tmp = np.empty(K * 21)
        A = np.empty((6, 6))
        rows = np.empty(8, dtype=np.int64)
        for jq in range(ch * QUERY_CHUNK, min(N, (ch + 1) * QUERY_CHUNK)):
            q = idx[jq]
            query_coeffs(kind, L, params, rotations[q, 0, 2], rotations[q, 1, 2], rotations[q, 2, 2], c)
            fx, fy, fz = _pose_rows(slot, grid, lower, vs, inv_vs, positions[q, 0], positions[q, 1],
                                    positions[q, 2], trilinear, False, rows)  # fmt: skip
            _contract_info(pool, rows, fx, fy, fz, K, c, trilinear, tmp, packed)
            out[q] = packed_metric_into(packed, metric, A)


# ----------------------------------------------------------------------------------------------
# the gradient query (the arithmetic of field._k_gradient.gradient_pose)
# ----------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _row_of(slot, grid, ix, iy, iz):
    """The pool row of the global voxel ``(ix, iy, iz)``."""
    bx = grid[3]
    by = grid[4]
    bz = grid[5]
    kx = ix // bx
    ky = iy // by
    kz = iz // bz
    s = slot[(kx * grid[7] + ky) * grid[8] + kz]
    if s < 0:
        return 0
    return 1 + s * grid[9] + ((ix - kx * bx) * by + (iy - ky * by)) * bz + (iz - kz * bz)


@njit(cache=True, fastmath=FASTMATH, inline="always")
def _axis_cross(dc, s, zx, zy, zz):
    """``d_rotation = z x dF/dz`` with ``dF/dz_a = sum_k dc[a, k] s[k]`` (3 scalars)."""
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    for k in range(s.shape[0]):
        g0 += dc[0, k] * s[k]
        g1 += dc[1, k] * s[k]
        g2 += dc[2, k] * s[k]
    return zy * g2 - zz * g1, zz * g0 - zx * g2, zx * g1 - zy * g0


@njit(cache=True, fastmath=FASTMATH, inline="always")
def _gradient_pose(pool, slot, grid, J, lower, vs, kind, L, params, scale, px, py, pz, zx, zy, zz, trilinear, metric,
                   c, dc, corner_w, corner_row, packed, dpacked, Gw, s, A, Vm, lam):  # fmt: skip
    """One pose: ``(value, d_position x, y, z, d_rotation x, y, z)`` as ``gradient_pose`` computes
    them (``pool`` rows ``K * J``, entry ``k * J + j``)."""
    K = s.shape[0]
    coeffs_grad(kind, L, params, scale, zx, zy, zz, c, dc)
    ix, fx, dfx, cnx = axis_weights(px, lower[0], vs, grid[0], trilinear)
    iy, fy, dfy, cny = axis_weights(py, lower[1], vs, grid[1], trilinear)
    iz, fz, dfz, cnz = axis_weights(pz, lower[2], vs, grid[2], trilinear)
    if J == 1:
        for k in range(K):
            s[k] = 0.0
        val = 0.0
        d0 = 0.0
        d1 = 0.0
        d2 = 0.0
        for cx in range(cnx):
            wx, gx = corner_weight(cx, fx, dfx)
            for cy in range(cny):
                wy, gy = corner_weight(cy, fy, dfy)
                for cz in range(cnz):
                    wz, gz = corner_weight(cz, fz, dfz)
                    w = wx * wy * wz
                    w0 = gx * wy * wz
                    w1 = wx * gy * wz
                    w2 = wx * wy * gz
                    if w == 0.0 and w0 == 0.0 and w1 == 0.0 and w2 == 0.0:
                        continue
                    row = _row_of(slot, grid, ix + cx, iy + cy, iz + cz)
                    t = 0.0
                    for k in range(K):
                        v = pool[row, k]
                        t += c[k] * v
                        s[k] += w * v
                    val += w * t
                    d0 += w0 * t
                    d1 += w1 * t
                    d2 += w2 * t
        return (val, d0, d1, d2) + _axis_cross(dc, s, zx, zy, zz)
    for j in range(J):
        packed[j] = 0.0
        dpacked[0, j] = 0.0
        dpacked[1, j] = 0.0
        dpacked[2, j] = 0.0
    n_corners = 0
    for cx in range(cnx):
        wx, gx = corner_weight(cx, fx, dfx)
        for cy in range(cny):
            wy, gy = corner_weight(cy, fy, dfy)
            for cz in range(cnz):
                wz, gz = corner_weight(cz, fz, dfz)
                w = wx * wy * wz
                w0 = gx * wy * wz
                w1 = wx * gy * wz
                w2 = wx * wy * gz
                if w == 0.0 and w0 == 0.0 and w1 == 0.0 and w2 == 0.0:
                    continue
                row = _row_of(slot, grid, ix + cx, iy + cy, iz + cz)
                for j in range(J):
                    acc = 0.0
                    for k in range(K):
                        acc += c[k] * pool[row, k * J + j]
                    packed[j] += w * acc
                    dpacked[0, j] += w0 * acc
                    dpacked[1, j] += w1 * acc
                    dpacked[2, j] += w2 * acc
                corner_w[n_corners] = w
                corner_row[n_corners] = row
                n_corners += 1
    val = metric_value_weights(packed, metric, Gw, A, Vm, lam)
    d0 = 0.0
    d1 = 0.0
    d2 = 0.0
    for j in range(J):
        d0 += Gw[j] * dpacked[0, j]
        d1 += Gw[j] * dpacked[1, j]
        d2 += Gw[j] * dpacked[2, j]
    for k in range(K):
        s[k] = 0.0
    for n_c in range(n_corners):
        w = corner_w[n_c]
        if w == 0.0:
            continue
        row = corner_row[n_c]
        for k in range(K):
            acc = 0.0
            for j in range(J):
                acc += Gw[j] * pool[row, k * J + j]
            s[k] += w * acc
    return (val, d0, d1, d2) + _axis_cross(dc, s, zx, zy, zz)


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def tiled_gradient(pool, slot, lower, vs, grid, J, kind, L, params, scale, positions, rotations, trilinear, metric, idx,
                   value, d_position, d_rotation):  # fmt: skip
    """Metric value and analytic gradients (``gradient_query``) for the poses ``idx``."""
    N = idx.shape[0]
    K = pool.shape[1] // J
    n_chunks = (N + GRADIENT_CHUNK - 1) // GRADIENT_CHUNK
    for ch in prange(n_chunks):
        c, dc, corner_w, corner_row, packed, dpacked, Gw, s, A, Vm, lam = gradient_scratch(K, J)
        for jq in range(ch * GRADIENT_CHUNK, min(N, (ch + 1) * GRADIENT_CHUNK)):
            q = idx[jq]
            (value[q], d_position[q, 0], d_position[q, 1], d_position[q, 2], d_rotation[q, 0], d_rotation[q, 1],
             d_rotation[q, 2]) = _gradient_pose(pool, slot, grid, J, lower, vs, kind, L, params, scale,
                                                positions[q, 0], positions[q, 1], positions[q, 2], rotations[q, 0, 2],
                                                rotations[q, 1, 2], rotations[q, 2, 2], trilinear, metric, c, dc,
                                                corner_w, corner_row, packed, dpacked, Gw, s, A, Vm, lam)  # fmt: skip


_TWINS = SerialTwins((tiled_trace_quadratic, tiled_trace, tiled_info, tiled_info_metric), PARALLEL_MIN_BATCH)
_GRADIENT_TWINS = SerialTwins((tiled_gradient,), GRADIENT_PARALLEL_MIN_BATCH)


def for_batch(kernel, n):
    """``kernel`` for batches of at least its parallel threshold (the dense field's:
    ``PARALLEL_MIN_BATCH``, ``GRADIENT_PARALLEL_MIN_BATCH`` for the gradient), else its serial twin."""
    if kernel is tiled_gradient:
        return _GRADIENT_TWINS.for_batch(kernel, n)
    return _TWINS.for_batch(kernel, n)
