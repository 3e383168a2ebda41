"""numba kernels of the field: building (accumulating) the voxel kernels from landmarks."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._k_bases import basis_values
from ._k_common import FASTMATH, MIN_D2, trace_weight

# ----------------------------------------------------------------------------------------------
# Build / update
# ----------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _bucket_coord(x, origin, cell):
    if not cell < np.inf:
        return 0
    g = (x - origin) / cell
    if g < -1e9:
        return -1000000000
    if g > 1e9:
        return 1000000000
    return int(math.floor(g))


@njit(cache=True, inline="always")
def _gap2(c, lo, width):
    """Squared distance from ``c`` to the interval ``[lo, lo + width]``."""
    if c < lo:
        return (lo - c) * (lo - c)
    if c > lo + width:
        return (c - lo - width) * (c - lo - width)
    return 0.0


@njit(cache=True)
def voxel_landmark_ranges(tx, ty, tz, bstart, bdims, borigin, bcell, reach, rmax2, ranges):
    """Index ranges ``[lo, hi)`` of the bucketed landmarks that can lie within range of ``t``.

    Landmarks are sorted by bucket (cubes of edge ``bcell``); the buckets within ``reach`` cells
    whose box is closer than ``sqrt(rmax2)`` to ``t`` are kept. Writes ``ranges`` ((R, 2) int64)
    and returns how many. With an infinite range there is one bucket holding every landmark.
    """
    bx = _bucket_coord(tx, borigin[0], bcell)
    by = _bucket_coord(ty, borigin[1], bcell)
    bz = _bucket_coord(tz, borigin[2], bcell)
    finite = bcell < np.inf
    count = 0
    for ix in range(max(bx - reach, 0), min(bx + reach, bdims[0] - 1) + 1):
        for iy in range(max(by - reach, 0), min(by + reach, bdims[1] - 1) + 1):
            for iz in range(max(bz - reach, 0), min(bz + reach, bdims[2] - 1) + 1):
                b = (ix * bdims[1] + iy) * bdims[2] + iz
                lo = bstart[b]
                hi = bstart[b + 1]
                if hi <= lo:
                    continue
                if finite:
                    d2 = _gap2(tx, borigin[0] + ix * bcell, bcell)
                    d2 += _gap2(ty, borigin[1] + iy * bcell, bcell)
                    d2 += _gap2(tz, borigin[2] + iz * bcell, bcell)
                    if d2 > rmax2:
                        continue
                ranges[count, 0] = lo
                ranges[count, 1] = hi
                count += 1
    return count


#: The unmasked accumulation's mask arguments ``(run_start, runs, masked)``.
NO_MASK = (np.zeros(1, dtype=np.int64), np.zeros((1, 2), dtype=np.int64), False)


@njit(cache=True, inline="always")
def _is_candidate(lm, nrm, i, tx, ty, tz, rmin2, rmax2, cull):
    dx = lm[0, i] - tx
    dy = lm[1, i] - ty
    dz = lm[2, i] - tz
    n2 = dx * dx + dy * dy + dz * dz
    if n2 < rmin2 or n2 > rmax2 or n2 < MIN_D2:
        return False
    if cull and nrm[0, i] * dx + nrm[1, i] * dy + nrm[2, i] * dz >= 0.0:
        return False
    return True


@njit(cache=True, parallel=True)
def candidate_counts(centers, lm, rmin2, rmax2, bstart, bdims, borigin, bcell, reach, nrm, cull):
    """(V,) int64: per voxel, the landmarks that would add to it (in range, facing it with ``cull``)."""
    V = centers.shape[0]
    out = np.zeros(V, dtype=np.int64)
    for v in prange(V):
        ranges = np.empty(((2 * reach + 1) ** 3, 2), dtype=np.int64)
        tx = centers[v, 0]
        ty = centers[v, 1]
        tz = centers[v, 2]
        n_ranges = voxel_landmark_ranges(tx, ty, tz, bstart, bdims, borigin, bcell, reach, rmax2, ranges)
        c = 0
        for rr in range(n_ranges):
            for i in range(ranges[rr, 0], ranges[rr, 1]):
                if _is_candidate(lm, nrm, i, tx, ty, tz, rmin2, rmax2, cull):
                    c += 1
        out[v] = c
    return out


@njit(cache=True, parallel=True)
def candidate_pairs(centers, lm, rmin2, rmax2, bstart, bdims, borigin, bcell, reach, nrm, cull, pair_start, pair_idx):
    """Fill ``pair_idx`` ((P,) int64): per voxel ``v``, from ``pair_start[v]``, the (bucket-sorted)
    indices of the landmarks :func:`candidate_counts` counts, in increasing order."""
    V = centers.shape[0]
    for v in prange(V):
        ranges = np.empty(((2 * reach + 1) ** 3, 2), dtype=np.int64)
        tx = centers[v, 0]
        ty = centers[v, 1]
        tz = centers[v, 2]
        n_ranges = voxel_landmark_ranges(tx, ty, tz, bstart, bdims, borigin, bcell, reach, rmax2, ranges)
        c = pair_start[v]
        for rr in range(n_ranges):
            for i in range(ranges[rr, 0], ranges[rr, 1]):
                if _is_candidate(lm, nrm, i, tx, ty, tz, rmin2, rmax2, cull):
                    pair_idx[c] = i
                    c += 1


@njit(cache=True, inline="always")
def _voxel_runs(ranges, n_ranges, pair_idx, visible, j0, j1, runs, base, write):
    """Runs of voxel: its bucket ranges minus the hidden pairs ``pair_idx[j]`` (``~visible[j]``,
    ``j0 <= j < j1``, increasing). Writes them from ``runs[base]`` if ``write``; returns how many."""
    count = 0
    j = j0
    for rr in range(n_ranges):
        cur = ranges[rr, 0]
        hi = ranges[rr, 1]
        while j < j1 and pair_idx[j] < hi:
            if not visible[j]:
                h = pair_idx[j]
                if h > cur:
                    if write:
                        runs[base + count, 0] = cur
                        runs[base + count, 1] = h
                    count += 1
                cur = h + 1
            j += 1
        if hi > cur:
            if write:
                runs[base + count, 0] = cur
                runs[base + count, 1] = hi
            count += 1
    return count


@njit(cache=True, parallel=True)
def mask_runs(centers, pair_start, pair_idx, visible, rmax2, bstart, bdims, borigin, bcell, reach):
    """The occlusion mask as index runs for the accumulate kernels.

    centers : (V, 3); pair_start : (V + 1,) int64 and pair_idx : (P,) int64 from
    :func:`candidate_pairs`; visible : (P,) bool, the line of sight of each pair. Returns
    ``run_start`` ((V + 1,) int64) and ``runs`` ((R, 2) int64): voxel ``v``'s bucket ranges with
    its hidden landmarks cut out. A voxel that sees all its landmarks gets exactly its bucket
    ranges, so its kernel is bit-identical to the unmasked build's.
    """
    V = centers.shape[0]
    counts = np.zeros(V, dtype=np.int64)
    dummy = np.zeros((1, 2), dtype=np.int64)
    for v in prange(V):
        ranges = np.empty(((2 * reach + 1) ** 3, 2), dtype=np.int64)
        n_ranges = voxel_landmark_ranges(centers[v, 0], centers[v, 1], centers[v, 2], bstart, bdims, borigin, bcell,
                                         reach, rmax2, ranges)  # fmt: skip
        counts[v] = _voxel_runs(ranges, n_ranges, pair_idx, visible, pair_start[v], pair_start[v + 1], dummy, 0, False)
    run_start = np.zeros(V + 1, dtype=np.int64)
    for v in range(V):
        run_start[v + 1] = run_start[v] + counts[v]
    runs = np.empty((max(run_start[V], 1), 2), dtype=np.int64)
    for v in prange(V):
        ranges = np.empty(((2 * reach + 1) ** 3, 2), dtype=np.int64)
        n_ranges = voxel_landmark_ranges(centers[v, 0], centers[v, 1], centers[v, 2], bstart, bdims, borigin, bcell,
                                         reach, rmax2, ranges)  # fmt: skip
        _voxel_runs(ranges, n_ranges, pair_idx, visible, pair_start[v], pair_start[v + 1], runs, run_start[v], True)
    return run_start, runs


@njit(cache=True, inline="always")
def ranges_capacity(reach, run_start, v, masked):
    """Rows of a voxel's ``ranges`` scratch: its bucket ranges, or its mask runs if more."""
    nb = (2 * reach + 1) ** 3
    if masked:
        return max(nb, run_start[v + 1] - run_start[v])
    return nb


@njit(cache=True, inline="always")
def copy_mask_runs(runs, r0, r1, ranges):
    """Copy the runs ``runs[r0:r1]`` into ``ranges``; returns how many."""
    for r in range(r0, r1):
        ranges[r - r0, 0] = runs[r, 0]
        ranges[r - r0, 1] = runs[r, 1]
    return r1 - r0


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def accumulate_trace_quadratic_voxel(kernel, v, centers, px_a, py_a, pz_a, lm_pp, sign, inv_sigma2, wkind, rmin2,
                                     rmax2, bstart, bdims, borigin, bcell, reach, nrm, cull, run_start, runs, masked):
    """Voxel ``v`` of :func:`accumulate_trace_quadratic` (``px_a, py_a, pz_a``: the landmarks'
    coordinate rows): the loop body of the parallel kernel as a kernel of its own (numba's parfor
    passes on it inline took most of that kernel's compile time). The ``numpy`` error model, as
    the body of a parallel loop has (no division check: the landmark loop vectorizes)."""
    ranges = np.empty((ranges_capacity(reach, run_start, v, masked), 2), dtype=np.int64)
    tx = centers[v, 0]
    ty = centers[v, 1]
    tz = centers[v, 2]
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    s4 = 0.0
    s5 = 0.0
    s6 = 0.0
    s7 = 0.0
    s8 = 0.0
    s9 = 0.0
    if masked:  # the occlusion mask's runs of this voxel (bucket ranges minus hidden landmarks)
        n_ranges = copy_mask_runs(runs, run_start[v], run_start[v + 1], ranges)
    else:
        n_ranges = voxel_landmark_ranges(tx, ty, tz, bstart, bdims, borigin, bcell, reach, rmax2, ranges)
    for rr in range(n_ranges):
        for i in range(ranges[rr, 0], ranges[rr, 1]):
            px = px_a[i]
            py = py_a[i]
            pz = pz_a[i]
            dx = px - tx
            dy = py - ty
            dz = pz - tz
            n2 = dx * dx + dy * dy + dz * dz
            ok = (n2 >= rmin2) & (n2 <= rmax2) & (n2 >= MIN_D2)
            if cull:  # loop-invariant: LLVM unswitches the loop, no cost without normals
                ok = ok & (nrm[0, i] * dx + nrm[1, i] * dy + nrm[2, i] * dz < 0.0)
            n2s = n2 if ok else 1.0
            inv_n2 = 1.0 / n2s
            dp = dx * px + dy * py + dz * pz
            w = trace_weight(wkind, inv_n2, lm_pp[i], dp) * inv_sigma2
            w = w if ok else 0.0
            inv_n = math.sqrt(inv_n2)
            wx = w * dx * inv_n
            wy = w * dy * inv_n
            wz = w * dz * inv_n
            s0 += w
            s1 += wx
            s2 += wy
            s3 += wz
            s4 += wx * dx * inv_n
            s5 += wx * dy * inv_n
            s6 += wx * dz * inv_n
            s7 += wy * dy * inv_n
            s8 += wy * dz * inv_n
            s9 += wz * dz * inv_n
    kernel[v, 0] += sign * s0
    kernel[v, 1] += sign * s1
    kernel[v, 2] += sign * s2
    kernel[v, 3] += sign * s3
    kernel[v, 4] += sign * s4
    kernel[v, 5] += sign * s5
    kernel[v, 6] += sign * s6
    kernel[v, 7] += sign * s7
    kernel[v, 8] += sign * s8
    kernel[v, 9] += sign * s9


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def accumulate_trace_quadratic(kernel, centers, lm, lm_pp, sign, inv_sigma2, wkind, rmin2, rmax2, bstart, bdims,
                               borigin, bcell, reach, nrm, cull, run_start,
                               runs, masked):
    """``kernel[v, :] += sign * sum_i w_i B(u_i)`` for the quadratic basis.

    kernel : (V, 10) float64; centers : (V, 3); lm : (3, M) SoA landmarks; lm_pp : (M,) |p|^2.
    wkind : ``TRACE_*``, the weight ``w_i`` (:func:`trace_weight`).
    nrm : (3, M) SoA landmark normals; cull : bool. With ``cull`` a landmark counts at a voxel
    only if it faces the voxel center, ``n . (c - p) > 0`` (back-face culling; every
    accumulate kernel takes these two arguments).
    run_start : (V + 1,) int64, runs : (R, 2) int64, masked : bool. With ``masked`` voxel ``v``
    visits the landmark index ranges ``runs[run_start[v]:run_start[v + 1]]`` instead of its
    bucket ranges: the occlusion mask (:func:`mask_runs`; every accumulate kernel takes these
    three arguments, :data:`NO_MASK` when unmasked).
    Written as a branch-free reduction over landmarks so that LLVM vectorizes it.
    """
    V = centers.shape[0]
    px_a = lm[0]
    py_a = lm[1]
    pz_a = lm[2]
    for v in prange(V):
        accumulate_trace_quadratic_voxel(kernel, v, centers, px_a, py_a, pz_a, lm_pp, sign, inv_sigma2, wkind, rmin2,
                                         rmax2, bstart, bdims, borigin, bcell, reach, nrm, cull, run_start, runs,
                                         masked)  # fmt: skip


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def accumulate_trace_generic(kernel, centers, lm, lm_pp, sign, inv_sigma2, wkind, rmin2, rmax2, kind, L, bstart,
                             bdims, borigin, bcell, reach, nrm, cull, run_start, runs, masked):
    """``kernel[v, :] += sign * sum_i w_i B(u_i)`` for any basis. kernel : (V, K)."""
    V = centers.shape[0]
    K = kernel.shape[1]
    for v in prange(V):
        ranges = np.empty((ranges_capacity(reach, run_start, v, masked), 2), dtype=np.int64)
        tx = centers[v, 0]
        ty = centers[v, 1]
        tz = centers[v, 2]
        acc = np.zeros(K)
        b = np.empty(K)
        if masked:  # the occlusion mask's runs of this voxel (bucket ranges minus hidden landmarks)
            n_ranges = copy_mask_runs(runs, run_start[v], run_start[v + 1], ranges)
        else:
            n_ranges = voxel_landmark_ranges(tx, ty, tz, bstart, bdims, borigin, bcell, reach, rmax2, ranges)
        for rr in range(n_ranges):
            for i in range(ranges[rr, 0], ranges[rr, 1]):
                px = lm[0, i]
                py = lm[1, i]
                pz = lm[2, i]
                dx = px - tx
                dy = py - ty
                dz = pz - tz
                n2 = dx * dx + dy * dy + dz * dz
                if n2 < rmin2 or n2 > rmax2 or n2 < MIN_D2:
                    continue
                if cull and nrm[0, i] * dx + nrm[1, i] * dy + nrm[2, i] * dz >= 0.0:
                    continue
                inv_n2 = 1.0 / n2
                w = trace_weight(wkind, inv_n2, lm_pp[i], dx * px + dy * py + dz * pz) * inv_sigma2
                inv_n = math.sqrt(inv_n2)
                basis_values(kind, L, dx * inv_n, dy * inv_n, dz * inv_n, b)
                for k in range(K):
                    acc[k] += w * b[k]
        for k in range(K):
            kernel[v, k] += sign * acc[k]


@njit(cache=True, inline="always")
def moments_to_packed(acc, k, tx, ty, tz, inv_sigma2, out):
    """Packed information (21,) of basis row ``k`` from its 16 moments ``acc[k]``, relative to origin ``t``.

    ``t`` is the voxel center for the global form and ``0`` for the centred one (whose
    information depends on ``d`` only). With ``d = p - t = n u`` and ``t`` fixed per voxel,
    ``p = d + t`` and ``m = [-d, d x t]``,
    so every entry of ``sum_i B_k(u_i) I_i`` is a linear combination of the moments
    ``A0 = sum B/n^2``, ``A1 = sum B u/n``, ``A2 = sum B u u^T``, ``C = sum B u u^T/n^2``
    (``acc[k, 0]``, ``acc[k, 1:4]``, ``acc[k, 4:10]``, ``acc[k, 10:16]``
    3x3 packed xx, xy, xz,
    yy, yz, zz)::

        TT = A0 I - C
        TR = -[A1]x - A0 [t]x + C [t]x
        RR = (tr A2 + 2 A1.t + A0 |t|^2) I - (A2 + A1 t^T + t A1^T + A0 t t^T) + [t]x C [t]x

    times ``1/sigma^2``, written out in scalars (no temporaries). This needs 16 accumulators
    per basis function instead of 21.
    """
    A0 = acc[k, 0]
    a1x = acc[k, 1]
    a1y = acc[k, 2]
    a1z = acc[k, 3]
    xx = acc[k, 4]
    xy = acc[k, 5]
    xz = acc[k, 6]
    yy = acc[k, 7]
    yz = acc[k, 8]
    zz = acc[k, 9]
    cxx = acc[k, 10]
    cxy = acc[k, 11]
    cxz = acc[k, 12]
    cyy = acc[k, 13]
    cyz = acc[k, 14]
    czz = acc[k, 15]
    # T = [t]x; CT = C T
    # T = [[0,-tz,ty],[tz,0,-tx],[-ty,tx,0]]
    ct00 = cxy * tz - cxz * ty
    ct01 = -cxx * tz + cxz * tx
    ct02 = cxx * ty - cxy * tx
    ct10 = cyy * tz - cyz * ty
    ct11 = -cxy * tz + cyz * tx
    ct12 = cxy * ty - cyy * tx
    ct20 = cyz * tz - czz * ty
    ct21 = -cxz * tz + czz * tx
    ct22 = cxz * ty - cyz * tx
    # TCT = T @ CT (symmetric)
    tct00 = -tz * ct10 + ty * ct20
    tct01 = -tz * ct11 + ty * ct21
    tct02 = -tz * ct12 + ty * ct22
    tct11 = tz * ct01 - tx * ct21
    tct12 = tz * ct02 - tx * ct22
    tct22 = -ty * ct02 + tx * ct12
    diag = xx + yy + zz + 2.0 * (a1x * tx + a1y * ty + a1z * tz) + A0 * (tx * tx + ty * ty + tz * tz)
    s = inv_sigma2
    # TT = A0 I - C
    out[0] = s * (A0 - cxx)
    out[1] = -s * cxy
    out[2] = -s * cxz
    out[6] = s * (A0 - cyy)
    out[7] = -s * cyz
    out[11] = s * (A0 - czz)
    # TR = -[A1]x - A0 T + C T ; [A1]x = [[0,-a1z,a1y],[a1z,0,-a1x],[-a1y,a1x,0]]
    out[3] = s * (0.0 + ct00)
    out[4] = s * (a1z + A0 * tz + ct01)
    out[5] = s * (-a1y - A0 * ty + ct02)
    out[8] = s * (-a1z - A0 * tz + ct10)
    out[9] = s * (0.0 + ct11)
    out[10] = s * (a1x + A0 * tx + ct12)
    out[12] = s * (a1y + A0 * ty + ct20)
    out[13] = s * (-a1x - A0 * tx + ct21)
    out[14] = s * (0.0 + ct22)
    # RR = diag I - (A2 + A1 t^T + t A1^T + A0 t t^T) + TCT
    out[15] = s * (diag - (xx + 2 * a1x * tx + A0 * tx * tx) + tct00)
    out[16] = s * (-(xy + a1x * ty + tx * a1y + A0 * tx * ty) + tct01)
    out[17] = s * (-(xz + a1x * tz + tx * a1z + A0 * tx * tz) + tct02)
    out[18] = s * (diag - (yy + 2 * a1y * ty + A0 * ty * ty) + tct11)
    out[19] = s * (-(yz + a1y * tz + ty * a1z + A0 * ty * tz) + tct12)
    out[20] = s * (diag - (zz + 2 * a1z * tz + A0 * tz * tz) + tct22)

#: Basis sizes above this accumulate the moments by blocked matrix products (BLAS) instead of a
#: per-pair loop (faster for the harmonic bases, slower for the 10-function quadratic one).
INFO_GEMM_MIN_BASIS = 16
#: Landmarks per block of the blocked accumulation.
INFO_BLOCK = 128


@njit(cache=True, inline="always")
def _moment_row(dx, dy, dz, inv_n2, inv_n, r, n):
    ux = dx * inv_n
    uy = dy * inv_n
    uz = dz * inv_n
    r[n, 0] = inv_n2
    r[n, 1] = ux * inv_n
    r[n, 2] = uy * inv_n
    r[n, 3] = uz * inv_n
    r[n, 4] = ux * ux
    r[n, 5] = ux * uy
    r[n, 6] = ux * uz
    r[n, 7] = uy * uy
    r[n, 8] = uy * uz
    r[n, 9] = uz * uz
    for j in range(6):
        r[n, 10 + j] = r[n, 4 + j] * inv_n2


@njit(cache=True, parallel=True, fastmath=FASTMATH)
def accumulate_info(kernel, centers, lm, sign, inv_sigma2, centred, rmin2, rmax2, kind, L, bstart, bdims, borigin,
                    bcell, reach, nrm, cull, run_start, runs, masked):
    """``kernel[v, k, :] += sign * sum_i B_k(u_i) I_i`` (packed 21). kernel : (V, K, 21).

    centred : bool, the camera-centred information (else the paper's global form).

    Accumulates 16 moments per basis function (see :func:`moments_to_packed`) and turns
    them into the 21 packed entries once per voxel. Landmarks out of range are skipped before
    any moment is formed, so the cost follows the pairs in range.
    """
    V = centers.shape[0]
    K = kernel.shape[1]
    blocked = K > INFO_GEMM_MIN_BASIS
    for v in prange(V):
        ranges = np.empty((ranges_capacity(reach, run_start, v, masked), 2), dtype=np.int64)
        tx = centers[v, 0]
        ty = centers[v, 1]
        tz = centers[v, 2]
        acc = np.zeros((K, 16))
        b = np.empty(K)
        out = np.empty(21)
        if blocked:
            B = np.zeros((K, INFO_BLOCK))
            r = np.zeros((INFO_BLOCK, 16))
        else:
            B = np.zeros((1, 1))
            r = np.zeros((1, 16))
        n = 0
        if masked:  # the occlusion mask's runs of this voxel (bucket ranges minus hidden landmarks)
            n_ranges = copy_mask_runs(runs, run_start[v], run_start[v + 1], ranges)
        else:
            n_ranges = voxel_landmark_ranges(tx, ty, tz, bstart, bdims, borigin, bcell, reach, rmax2, ranges)
        for rr in range(n_ranges):
            for i in range(ranges[rr, 0], ranges[rr, 1]):
                dx = lm[0, i] - tx
                dy = lm[1, i] - ty
                dz = lm[2, i] - tz
                n2 = dx * dx + dy * dy + dz * dz
                if n2 < rmin2 or n2 > rmax2 or n2 < MIN_D2:
                    continue
                if cull and nrm[0, i] * dx + nrm[1, i] * dy + nrm[2, i] * dz >= 0.0:
                    continue
                inv_n2 = 1.0 / n2
                inv_n = math.sqrt(inv_n2)
                basis_values(kind, L, dx * inv_n, dy * inv_n, dz * inv_n, b)
                if blocked:
                    for k in range(K):
                        B[k, n] = b[k]
                    _moment_row(dx, dy, dz, inv_n2, inv_n, r, n)
                    n += 1
                    if n == INFO_BLOCK:
                        acc += B @ r
                        n = 0
                else:
                    _moment_row(dx, dy, dz, inv_n2, inv_n, r, 0)
                    for k in range(K):
                        bk = b[k]
                        for j in range(16):
                            acc[k, j] += bk * r[0, j]
        if blocked and n > 0:
            for k in range(K):
                for j in range(n, INFO_BLOCK):
                    B[k, j] = 0.0
            acc += B @ r
        ox, oy, oz = (0.0, 0.0, 0.0) if centred else (tx, ty, tz)
        for k in range(K):
            moments_to_packed(acc, k, ox, oy, oz, inv_sigma2, out)
            for j in range(21):
                kernel[v, k, j] += sign * out[j]
