"""numba kernels of the field and the point cloud. No validation here: callers validate.

Conventions (see ``docs`` / the math notes):

- A landmark ``p`` seen from camera position ``t``: ``d = p - t``, ``n = |d|``, ``u = d / n``.
- Per-landmark information, order ``[translation, rotation]``. Camera-centred (the default):
  the camera turns about its own centre with world-aligned axes, ``M = [-I3, [d]x]``;
  the paper's global form turns it about the world origin, ``M = [-I3, [p]x]``. Both are
  ``I_i = (1 / (sigma^2 n^2)) M^T (I3 - u u^T) M``, and both are the global formula below
  with the landmark and the camera expressed relative to an *origin* ``o``: ``o = t`` for the
  centred form (so the information depends on ``d`` only), ``o = 0`` for the global one::

      I_i = (1 / (sigma^2 n^2)) (G(q) - m m^T / n^2),   q = p - o,  s = t - o,  m = [s - q, q x s],
      G(q) = M^T M = [[I3, -[q]x], [[q]x, |q|^2 I3 - q q^T]]

  Traces (times ``sigma^2``): centred ``2 / n^2 + 2``; global ``(2 + |p|^2 + (u . p)^2) / n^2``;
  the translation block ``2 / n^2`` in both (``TRACE_*`` weight kinds).

- Packed symmetric 6x6: the 21 entries of the upper triangle, row-major
  (``(0,0), (0,1), ..., (0,5), (1,1), ..., (5,5)``).
- Quadratic basis ``B(u)`` (10): ``1, ux, uy, uz, ux^2, ux uy, ux uz, uy^2, uy uz, uz^2``, and
  the matching query coefficients ``c(z)`` so that ``sum_k c_k(z) B_k(u) = a0 + a1 c + a2 c^2``.
- Harmonic basis: real spherical harmonics ``Y_lm(u)``, ``l = 0..L``, index ``l^2 + l + m``;
  query coefficients ``c_lm(z) = h_l Y_lm(z)`` with ``h_l = g_l 4 pi / (2l + 1)``.
"""

from __future__ import annotations

import math
import types

import numpy as np
from numba import njit, prange

from .tolerances import JACOBI_RTOL, MIN_LANDMARK_DISTANCE, SINGULAR_PIVOT_RTOL

_FM = {"reassoc", "contract", "nsz", "arcp"}  # fast math without nnan/ninf: NaN/inf stay meaningful
_MIN_D2 = MIN_LANDMARK_DISTANCE * MIN_LANDMARK_DISTANCE

# Packed index of (row, col), row <= col, and its inverse.
PACK_ROW = np.array([i for i in range(6) for j in range(i, 6)], dtype=np.int64)
PACK_COL = np.array([j for i in range(6) for j in range(i, 6)], dtype=np.int64)
UNPACK = np.zeros((6, 6), dtype=np.int64)
for _k in range(21):
    UNPACK[PACK_ROW[_k], PACK_COL[_k]] = _k
    UNPACK[PACK_COL[_k], PACK_ROW[_k]] = _k
PACK_DIAG = np.array([UNPACK[i, i] for i in range(6)], dtype=np.int64)

METRIC_TRACE = 0
METRIC_DET = 1
METRIC_LOGDET = 2
METRIC_MIN_EIG = 3
METRIC_POSITION_TRACE = 4
METRIC_POSITION_MARGINAL = 5
METRIC_POSITION_CRB = 6

#: Per-landmark weight of a scalar (trace-type) kernel: the trace of the centred information,
#: the trace of the global (paper) information, or the trace of the translation block.
TRACE_CENTRED = 0
TRACE_GLOBAL = 1
TRACE_POSITION = 2


# ----------------------------------------------------------------------------------------------
# Per-landmark pieces
# ----------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def landmark_g_packed(px, py, pz, out):
    """Packed ``G(p) = M^T M`` (21,) of a landmark at world ``p``."""
    pp = px * px + py * py + pz * pz
    # rows 0..2: [I3 | -[p]x]
    out[0] = 1.0
    out[1] = 0.0
    out[2] = 0.0
    out[3] = 0.0
    out[4] = pz
    out[5] = -py
    out[6] = 1.0
    out[7] = 0.0
    out[8] = -pz
    out[9] = 0.0
    out[10] = px
    out[11] = 1.0
    out[12] = py
    out[13] = -px
    out[14] = 0.0
    # rows 3..5: |p|^2 I - p p^T
    out[15] = pp - px * px
    out[16] = -px * py
    out[17] = -px * pz
    out[18] = pp - py * py
    out[19] = -py * pz
    out[20] = pp - pz * pz


@njit(cache=True, inline="always")
def landmark_info_packed(px, py, pz, tx, ty, tz, inv_sigma2, out):
    """Packed per-landmark information (21,) seen from ``t``; returns ``n^2``.

    The caller handles ``n^2 < MIN_LANDMARK_DISTANCE^2`` (undefined bearing).
    """
    dx = px - tx
    dy = py - ty
    dz = pz - tz
    n2 = dx * dx + dy * dy + dz * dz
    inv_n2 = 1.0 / n2
    s = inv_sigma2 * inv_n2
    m0 = -dx
    m1 = -dy
    m2 = -dz
    m3 = py * tz - pz * ty
    m4 = pz * tx - px * tz
    m5 = px * ty - py * tx
    landmark_g_packed(px, py, pz, out)
    m = (m0, m1, m2, m3, m4, m5)
    k = 0
    for i in range(6):
        mi = m[i] * inv_n2
        for j in range(i, 6):
            out[k] = s * (out[k] - mi * m[j])
            k += 1
    return n2


@njit(cache=True, inline="always")
def trace_weight(wkind, inv_n2, pp, dp):
    """``sigma^2`` times a landmark's scalar kernel weight (see ``TRACE_*``).

    ``inv_n2 = 1 / |d|^2``; ``pp = |p|^2`` and ``dp = d . p`` (world ``p``) are read only by
    the global form: ``(2 + |p|^2 + (u . p)^2) / n^2``. Centred: ``2 / n^2 + 2``. Translation
    block: ``2 / n^2``.
    """
    if wkind == TRACE_CENTRED:
        return 2.0 * inv_n2 + 2.0
    if wkind == TRACE_POSITION:
        return 2.0 * inv_n2
    return (2.0 + pp + dp * dp * inv_n2) * inv_n2


# ----------------------------------------------------------------------------------------------
# Bases and query coefficients
# ----------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def quadratic_basis(ux, uy, uz, out):
    out[0] = 1.0
    out[1] = ux
    out[2] = uy
    out[3] = uz
    out[4] = ux * ux
    out[5] = ux * uy
    out[6] = ux * uz
    out[7] = uy * uy
    out[8] = uy * uz
    out[9] = uz * uz


@njit(cache=True, inline="always")
def quadratic_coeffs(params, zx, zy, zz, out):
    a0 = params[0]
    a1 = params[1]
    a2 = params[2]
    out[0] = a0
    out[1] = a1 * zx
    out[2] = a1 * zy
    out[3] = a1 * zz
    out[4] = a2 * zx * zx
    out[5] = 2.0 * a2 * zx * zy
    out[6] = 2.0 * a2 * zx * zz
    out[7] = a2 * zy * zy
    out[8] = 2.0 * a2 * zy * zz
    out[9] = a2 * zz * zz


#: Largest degree :func:`real_sph_harm` has normalizations for (``harmonic.MAX_HARMONIC_DEGREE``).
SPH_MAX_DEGREE = 20


def _sph_norms(lmax):
    """``SPH_NORM[l*l + l + m]`` (``m >= 0``): ``sqrt((2l+1)/(4 pi) (l-m)!/(l+m)!)``, times
    ``sqrt(2)`` for ``m > 0``; the ratio by repeated division, as the kernel computed it inline."""
    out = np.zeros((lmax + 1) ** 2)
    for l in range(lmax + 1):
        for m in range(l + 1):
            ratio = 1.0
            for k in range(l - m + 1, l + m + 1):
                ratio /= k
            norm = math.sqrt((2.0 * l + 1.0) / (4.0 * math.pi) * ratio)
            if m > 0:
                norm *= math.sqrt(2.0)
            out[l * l + l + m] = norm
    return out


#: Normalizations of the real spherical harmonics, precomputed (a table lookup per ``(l, m)``
#: instead of a factorial loop and a square root in every call).
SPH_NORM = _sph_norms(SPH_MAX_DEGREE)


@njit(cache=True)
def real_sph_harm(L, x, y, z, out):
    """Real orthonormal spherical harmonics ``Y_lm`` of the unit vector ``(x, y, z)``.

    ``out[l*l + l + m]`` for ``l = 0..L <= SPH_MAX_DEGREE``, ``m = -l..l``. Condon-Shortley phase excluded
    (it cancels in every product ``Y_lm(z) Y_lm(u)`` the field uses). Recurrences on the
    Cartesian coordinates, so no trigonometric function is evaluated.
    """
    # Associated Legendre P_l^m(cos theta) / sin^m(theta) times (x + i y)^m, i.e. we carry
    # the solid-harmonic form: P_lm(z) * r_xy^m with cos/sin(m phi) r_xy^m = Re/Im (x+iy)^m.
    # Start with m = l diagonal.
    cm = 1.0  # Re (x + i y)^m
    sm = 0.0  # Im (x + i y)^m
    pmm = 1.0  # P_m^m / sin^m = (2m-1)!!
    for m in range(L + 1):
        if m > 0:
            pmm *= 2.0 * m - 1.0
            c_new = cm * x - sm * y
            sm = cm * y + sm * x
            cm = c_new
        # P_l^m for l = m, m+1, ... (divided by sin^m)
        p_lm2 = 0.0
        p_lm1 = pmm
        for l in range(m, L + 1):
            if l == m:
                p = pmm
            elif l == m + 1:
                p = z * (2.0 * m + 1.0) * pmm
            else:
                p = (z * (2.0 * l - 1.0) * p_lm1 - (l + m - 1.0) * p_lm2) / (l - m)
            if l > m:
                p_lm2 = p_lm1
                p_lm1 = p
            else:
                p_lm2 = 0.0
                p_lm1 = p
            norm = SPH_NORM[l * l + l + m]
            if m == 0:
                out[l * l + l] = norm * p
            else:
                out[l * l + l + m] = norm * p * cm
                out[l * l + l - m] = norm * p * sm


@njit(cache=True, inline="always")
def basis_values(kind, L, ux, uy, uz, out):
    if kind == 0:
        quadratic_basis(ux, uy, uz, out)
    else:
        real_sph_harm(L, ux, uy, uz, out)


@njit(cache=True, inline="always")
def query_coeffs(kind, L, params, zx, zy, zz, out):
    if kind == 0:
        quadratic_coeffs(params, zx, zy, zz, out)
    else:
        real_sph_harm(L, zx, zy, zz, out)
        for l in range(L + 1):
            h = params[l]
            for k in range(l * l, (l + 1) * (l + 1)):
                out[k] *= h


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


@njit(cache=True, parallel=True, fastmath=_FM)
def accumulate_trace_quadratic(kernel, centers, lm, lm_pp, sign, inv_sigma2, wkind, rmin2, rmax2, bstart, bdims,
                               borigin, bcell, reach, nrm, cull):
    """``kernel[v, :] += sign * sum_i w_i B(u_i)`` for the quadratic basis.

    kernel : (V, 10) float64; centers : (V, 3); lm : (3, M) SoA landmarks; lm_pp : (M,) |p|^2.
    wkind : ``TRACE_*``, the weight ``w_i`` (:func:`trace_weight`).
    nrm : (3, M) SoA landmark normals; cull : bool. With ``cull`` a landmark counts at a voxel
    only if it faces the voxel center, ``n . (c - p) > 0`` (back-face culling; every
    accumulate kernel takes these two arguments).
    Written as a branch-free reduction over landmarks so that LLVM vectorizes it.
    """
    V = centers.shape[0]
    px_a = lm[0]
    py_a = lm[1]
    pz_a = lm[2]
    for v in prange(V):
        ranges = np.empty(((2 * reach + 1) ** 3, 2), dtype=np.int64)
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
                ok = (n2 >= rmin2) & (n2 <= rmax2) & (n2 >= _MIN_D2)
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


@njit(cache=True, parallel=True, fastmath=_FM)
def accumulate_trace_generic(kernel, centers, lm, lm_pp, sign, inv_sigma2, wkind, rmin2, rmax2, kind, L, bstart,
                             bdims, borigin, bcell, reach, nrm, cull):
    """``kernel[v, :] += sign * sum_i w_i B(u_i)`` for any basis. kernel : (V, K)."""
    V = centers.shape[0]
    K = kernel.shape[1]
    for v in prange(V):
        ranges = np.empty(((2 * reach + 1) ** 3, 2), dtype=np.int64)
        tx = centers[v, 0]
        ty = centers[v, 1]
        tz = centers[v, 2]
        acc = np.zeros(K)
        b = np.empty(K)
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
                if n2 < rmin2 or n2 > rmax2 or n2 < _MIN_D2:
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


@njit(cache=True, parallel=True, fastmath=_FM)
def accumulate_info(kernel, centers, lm, sign, inv_sigma2, centred, rmin2, rmax2, kind, L, bstart, bdims, borigin,
                    bcell, reach, nrm, cull):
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
        ranges = np.empty(((2 * reach + 1) ** 3, 2), dtype=np.int64)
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
        n_ranges = voxel_landmark_ranges(tx, ty, tz, bstart, bdims, borigin, bcell, reach, rmax2, ranges)
        for rr in range(n_ranges):
            for i in range(ranges[rr, 0], ranges[rr, 1]):
                dx = lm[0, i] - tx
                dy = lm[1, i] - ty
                dz = lm[2, i] - tz
                n2 = dx * dx + dy * dy + dz * dz
                if n2 < rmin2 or n2 > rmax2 or n2 < _MIN_D2:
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


@njit(cache=True, parallel=True, fastmath=_FM)
def accumulate_info_quadratic(kernel, centers, lm, sign, inv_sigma2, centred, rmin2, rmax2, bstart, bdims, borigin,
                              bcell, reach, nrm, cull):
    """:func:`accumulate_info` for the quadratic basis with one accumulator per distinct monomial.

    The 10 x 16 products ``B_k(u) r_j(u, n)`` of the quadratic basis and the moments are
    monomials of ``u`` of degree <= 4 weighted by 1, 1/n or 1/n^2, and only 85 of them are
    distinct; accumulating those (scalars, a branch-free loop that vectorizes) instead of
    160 products halves the work per landmark-voxel pair. The moments are assembled from
    them once per voxel. (Unrolled code: written by a small generator over the monomials.)
    """
    V = centers.shape[0]
    for v in prange(V):
        ranges = np.empty(((2 * reach + 1) ** 3, 2), dtype=np.int64)
        tx = centers[v, 0]
        ty = centers[v, 1]
        tz = centers[v, 2]
        s_w2_000 = 0.0
        s_w1_100 = 0.0
        s_w1_010 = 0.0
        s_w1_001 = 0.0
        s_w0_200 = 0.0
        s_w0_110 = 0.0
        s_w0_101 = 0.0
        s_w0_020 = 0.0
        s_w0_011 = 0.0
        s_w0_002 = 0.0
        s_w2_200 = 0.0
        s_w2_110 = 0.0
        s_w2_101 = 0.0
        s_w2_020 = 0.0
        s_w2_011 = 0.0
        s_w2_002 = 0.0
        s_w2_100 = 0.0
        s_w1_200 = 0.0
        s_w1_110 = 0.0
        s_w1_101 = 0.0
        s_w0_300 = 0.0
        s_w0_210 = 0.0
        s_w0_201 = 0.0
        s_w0_120 = 0.0
        s_w0_111 = 0.0
        s_w0_102 = 0.0
        s_w2_300 = 0.0
        s_w2_210 = 0.0
        s_w2_201 = 0.0
        s_w2_120 = 0.0
        s_w2_111 = 0.0
        s_w2_102 = 0.0
        s_w2_010 = 0.0
        s_w1_020 = 0.0
        s_w1_011 = 0.0
        s_w0_030 = 0.0
        s_w0_021 = 0.0
        s_w0_012 = 0.0
        s_w2_030 = 0.0
        s_w2_021 = 0.0
        s_w2_012 = 0.0
        s_w2_001 = 0.0
        s_w1_002 = 0.0
        s_w0_003 = 0.0
        s_w2_003 = 0.0
        s_w1_300 = 0.0
        s_w1_210 = 0.0
        s_w1_201 = 0.0
        s_w0_400 = 0.0
        s_w0_310 = 0.0
        s_w0_301 = 0.0
        s_w0_220 = 0.0
        s_w0_211 = 0.0
        s_w0_202 = 0.0
        s_w2_400 = 0.0
        s_w2_310 = 0.0
        s_w2_301 = 0.0
        s_w2_220 = 0.0
        s_w2_211 = 0.0
        s_w2_202 = 0.0
        s_w1_120 = 0.0
        s_w1_111 = 0.0
        s_w0_130 = 0.0
        s_w0_121 = 0.0
        s_w0_112 = 0.0
        s_w2_130 = 0.0
        s_w2_121 = 0.0
        s_w2_112 = 0.0
        s_w1_102 = 0.0
        s_w0_103 = 0.0
        s_w2_103 = 0.0
        s_w1_030 = 0.0
        s_w1_021 = 0.0
        s_w0_040 = 0.0
        s_w0_031 = 0.0
        s_w0_022 = 0.0
        s_w2_040 = 0.0
        s_w2_031 = 0.0
        s_w2_022 = 0.0
        s_w1_012 = 0.0
        s_w0_013 = 0.0
        s_w2_013 = 0.0
        s_w1_003 = 0.0
        s_w0_004 = 0.0
        s_w2_004 = 0.0
        n_ranges = voxel_landmark_ranges(tx, ty, tz, bstart, bdims, borigin, bcell, reach, rmax2, ranges)
        for rr in range(n_ranges):
            for i in range(ranges[rr, 0], ranges[rr, 1]):
                dx = lm[0, i] - tx
                dy = lm[1, i] - ty
                dz = lm[2, i] - tz
                n2 = dx * dx + dy * dy + dz * dz
                ok = (n2 >= rmin2) & (n2 <= rmax2) & (n2 >= _MIN_D2)
                if cull:  # loop-invariant: LLVM unswitches the loop, no cost without normals
                    ok = ok & (nrm[0, i] * dx + nrm[1, i] * dy + nrm[2, i] * dz < 0.0)
                n2s = n2 if ok else 1.0
                w2 = 1.0 / n2s
                w1 = math.sqrt(w2)
                ux = dx * w1
                uy = dy * w1
                uz = dz * w1
                w2 = w2 if ok else 0.0
                w1 = w1 if ok else 0.0
                w0 = 1.0 if ok else 0.0
                m001 = uz
                m010 = uy
                m100 = ux
                m002 = m001 * uz
                m011 = m001 * uy
                m020 = m010 * uy
                m101 = m001 * ux
                m110 = m010 * ux
                m200 = m100 * ux
                m003 = m002 * uz
                m012 = m002 * uy
                m021 = m011 * uy
                m030 = m020 * uy
                m102 = m002 * ux
                m111 = m011 * ux
                m120 = m020 * ux
                m201 = m101 * ux
                m210 = m110 * ux
                m300 = m200 * ux
                m004 = m003 * uz
                m013 = m003 * uy
                m022 = m012 * uy
                m031 = m021 * uy
                m040 = m030 * uy
                m103 = m003 * ux
                m112 = m012 * ux
                m121 = m021 * ux
                m130 = m030 * ux
                m202 = m102 * ux
                m211 = m111 * ux
                m220 = m120 * ux
                m301 = m201 * ux
                m310 = m210 * ux
                m400 = m300 * ux
                s_w2_000 += w2
                s_w1_100 += w1 * m100
                s_w1_010 += w1 * m010
                s_w1_001 += w1 * m001
                s_w0_200 += w0 * m200
                s_w0_110 += w0 * m110
                s_w0_101 += w0 * m101
                s_w0_020 += w0 * m020
                s_w0_011 += w0 * m011
                s_w0_002 += w0 * m002
                s_w2_200 += w2 * m200
                s_w2_110 += w2 * m110
                s_w2_101 += w2 * m101
                s_w2_020 += w2 * m020
                s_w2_011 += w2 * m011
                s_w2_002 += w2 * m002
                s_w2_100 += w2 * m100
                s_w1_200 += w1 * m200
                s_w1_110 += w1 * m110
                s_w1_101 += w1 * m101
                s_w0_300 += w0 * m300
                s_w0_210 += w0 * m210
                s_w0_201 += w0 * m201
                s_w0_120 += w0 * m120
                s_w0_111 += w0 * m111
                s_w0_102 += w0 * m102
                s_w2_300 += w2 * m300
                s_w2_210 += w2 * m210
                s_w2_201 += w2 * m201
                s_w2_120 += w2 * m120
                s_w2_111 += w2 * m111
                s_w2_102 += w2 * m102
                s_w2_010 += w2 * m010
                s_w1_020 += w1 * m020
                s_w1_011 += w1 * m011
                s_w0_030 += w0 * m030
                s_w0_021 += w0 * m021
                s_w0_012 += w0 * m012
                s_w2_030 += w2 * m030
                s_w2_021 += w2 * m021
                s_w2_012 += w2 * m012
                s_w2_001 += w2 * m001
                s_w1_002 += w1 * m002
                s_w0_003 += w0 * m003
                s_w2_003 += w2 * m003
                s_w1_300 += w1 * m300
                s_w1_210 += w1 * m210
                s_w1_201 += w1 * m201
                s_w0_400 += w0 * m400
                s_w0_310 += w0 * m310
                s_w0_301 += w0 * m301
                s_w0_220 += w0 * m220
                s_w0_211 += w0 * m211
                s_w0_202 += w0 * m202
                s_w2_400 += w2 * m400
                s_w2_310 += w2 * m310
                s_w2_301 += w2 * m301
                s_w2_220 += w2 * m220
                s_w2_211 += w2 * m211
                s_w2_202 += w2 * m202
                s_w1_120 += w1 * m120
                s_w1_111 += w1 * m111
                s_w0_130 += w0 * m130
                s_w0_121 += w0 * m121
                s_w0_112 += w0 * m112
                s_w2_130 += w2 * m130
                s_w2_121 += w2 * m121
                s_w2_112 += w2 * m112
                s_w1_102 += w1 * m102
                s_w0_103 += w0 * m103
                s_w2_103 += w2 * m103
                s_w1_030 += w1 * m030
                s_w1_021 += w1 * m021
                s_w0_040 += w0 * m040
                s_w0_031 += w0 * m031
                s_w0_022 += w0 * m022
                s_w2_040 += w2 * m040
                s_w2_031 += w2 * m031
                s_w2_022 += w2 * m022
                s_w1_012 += w1 * m012
                s_w0_013 += w0 * m013
                s_w2_013 += w2 * m013
                s_w1_003 += w1 * m003
                s_w0_004 += w0 * m004
                s_w2_004 += w2 * m004
        mom = np.empty((10, 16))
        mom[0, 0] = s_w2_000
        mom[0, 1] = s_w1_100
        mom[0, 2] = s_w1_010
        mom[0, 3] = s_w1_001
        mom[0, 4] = s_w0_200
        mom[0, 5] = s_w0_110
        mom[0, 6] = s_w0_101
        mom[0, 7] = s_w0_020
        mom[0, 8] = s_w0_011
        mom[0, 9] = s_w0_002
        mom[0, 10] = s_w2_200
        mom[0, 11] = s_w2_110
        mom[0, 12] = s_w2_101
        mom[0, 13] = s_w2_020
        mom[0, 14] = s_w2_011
        mom[0, 15] = s_w2_002
        mom[1, 0] = s_w2_100
        mom[1, 1] = s_w1_200
        mom[1, 2] = s_w1_110
        mom[1, 3] = s_w1_101
        mom[1, 4] = s_w0_300
        mom[1, 5] = s_w0_210
        mom[1, 6] = s_w0_201
        mom[1, 7] = s_w0_120
        mom[1, 8] = s_w0_111
        mom[1, 9] = s_w0_102
        mom[1, 10] = s_w2_300
        mom[1, 11] = s_w2_210
        mom[1, 12] = s_w2_201
        mom[1, 13] = s_w2_120
        mom[1, 14] = s_w2_111
        mom[1, 15] = s_w2_102
        mom[2, 0] = s_w2_010
        mom[2, 1] = s_w1_110
        mom[2, 2] = s_w1_020
        mom[2, 3] = s_w1_011
        mom[2, 4] = s_w0_210
        mom[2, 5] = s_w0_120
        mom[2, 6] = s_w0_111
        mom[2, 7] = s_w0_030
        mom[2, 8] = s_w0_021
        mom[2, 9] = s_w0_012
        mom[2, 10] = s_w2_210
        mom[2, 11] = s_w2_120
        mom[2, 12] = s_w2_111
        mom[2, 13] = s_w2_030
        mom[2, 14] = s_w2_021
        mom[2, 15] = s_w2_012
        mom[3, 0] = s_w2_001
        mom[3, 1] = s_w1_101
        mom[3, 2] = s_w1_011
        mom[3, 3] = s_w1_002
        mom[3, 4] = s_w0_201
        mom[3, 5] = s_w0_111
        mom[3, 6] = s_w0_102
        mom[3, 7] = s_w0_021
        mom[3, 8] = s_w0_012
        mom[3, 9] = s_w0_003
        mom[3, 10] = s_w2_201
        mom[3, 11] = s_w2_111
        mom[3, 12] = s_w2_102
        mom[3, 13] = s_w2_021
        mom[3, 14] = s_w2_012
        mom[3, 15] = s_w2_003
        mom[4, 0] = s_w2_200
        mom[4, 1] = s_w1_300
        mom[4, 2] = s_w1_210
        mom[4, 3] = s_w1_201
        mom[4, 4] = s_w0_400
        mom[4, 5] = s_w0_310
        mom[4, 6] = s_w0_301
        mom[4, 7] = s_w0_220
        mom[4, 8] = s_w0_211
        mom[4, 9] = s_w0_202
        mom[4, 10] = s_w2_400
        mom[4, 11] = s_w2_310
        mom[4, 12] = s_w2_301
        mom[4, 13] = s_w2_220
        mom[4, 14] = s_w2_211
        mom[4, 15] = s_w2_202
        mom[5, 0] = s_w2_110
        mom[5, 1] = s_w1_210
        mom[5, 2] = s_w1_120
        mom[5, 3] = s_w1_111
        mom[5, 4] = s_w0_310
        mom[5, 5] = s_w0_220
        mom[5, 6] = s_w0_211
        mom[5, 7] = s_w0_130
        mom[5, 8] = s_w0_121
        mom[5, 9] = s_w0_112
        mom[5, 10] = s_w2_310
        mom[5, 11] = s_w2_220
        mom[5, 12] = s_w2_211
        mom[5, 13] = s_w2_130
        mom[5, 14] = s_w2_121
        mom[5, 15] = s_w2_112
        mom[6, 0] = s_w2_101
        mom[6, 1] = s_w1_201
        mom[6, 2] = s_w1_111
        mom[6, 3] = s_w1_102
        mom[6, 4] = s_w0_301
        mom[6, 5] = s_w0_211
        mom[6, 6] = s_w0_202
        mom[6, 7] = s_w0_121
        mom[6, 8] = s_w0_112
        mom[6, 9] = s_w0_103
        mom[6, 10] = s_w2_301
        mom[6, 11] = s_w2_211
        mom[6, 12] = s_w2_202
        mom[6, 13] = s_w2_121
        mom[6, 14] = s_w2_112
        mom[6, 15] = s_w2_103
        mom[7, 0] = s_w2_020
        mom[7, 1] = s_w1_120
        mom[7, 2] = s_w1_030
        mom[7, 3] = s_w1_021
        mom[7, 4] = s_w0_220
        mom[7, 5] = s_w0_130
        mom[7, 6] = s_w0_121
        mom[7, 7] = s_w0_040
        mom[7, 8] = s_w0_031
        mom[7, 9] = s_w0_022
        mom[7, 10] = s_w2_220
        mom[7, 11] = s_w2_130
        mom[7, 12] = s_w2_121
        mom[7, 13] = s_w2_040
        mom[7, 14] = s_w2_031
        mom[7, 15] = s_w2_022
        mom[8, 0] = s_w2_011
        mom[8, 1] = s_w1_111
        mom[8, 2] = s_w1_021
        mom[8, 3] = s_w1_012
        mom[8, 4] = s_w0_211
        mom[8, 5] = s_w0_121
        mom[8, 6] = s_w0_112
        mom[8, 7] = s_w0_031
        mom[8, 8] = s_w0_022
        mom[8, 9] = s_w0_013
        mom[8, 10] = s_w2_211
        mom[8, 11] = s_w2_121
        mom[8, 12] = s_w2_112
        mom[8, 13] = s_w2_031
        mom[8, 14] = s_w2_022
        mom[8, 15] = s_w2_013
        mom[9, 0] = s_w2_002
        mom[9, 1] = s_w1_102
        mom[9, 2] = s_w1_012
        mom[9, 3] = s_w1_003
        mom[9, 4] = s_w0_202
        mom[9, 5] = s_w0_112
        mom[9, 6] = s_w0_103
        mom[9, 7] = s_w0_022
        mom[9, 8] = s_w0_013
        mom[9, 9] = s_w0_004
        mom[9, 10] = s_w2_202
        mom[9, 11] = s_w2_112
        mom[9, 12] = s_w2_103
        mom[9, 13] = s_w2_022
        mom[9, 14] = s_w2_013
        mom[9, 15] = s_w2_004
        out = np.empty(21)
        ox, oy, oz = (0.0, 0.0, 0.0) if centred else (tx, ty, tz)
        for k in range(10):
            moments_to_packed(mom, k, ox, oy, oz, inv_sigma2, out)
            for j in range(21):
                kernel[v, k, j] += sign * out[j]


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
def _trilinear_axis(x, lo, vs, n):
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
    ix, fx = _trilinear_axis(x, lx, vs, nx)
    iy, fy = _trilinear_axis(y, ly, vs, ny)
    iz, fz = _trilinear_axis(z, lz, vs, nz)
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


@njit(cache=True, parallel=True, fastmath=_FM)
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
    ix, fx = _trilinear_axis(x, lower[0], vs, nx)
    iy, fy = _trilinear_axis(y, lower[1], vs, ny)
    iz, fz = _trilinear_axis(z, lower[2], vs, nz)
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


@njit(cache=True, parallel=True, fastmath=_FM)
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
        ix, fx = _trilinear_axis(x, lower[0], vs, nx)
        iy, fy = _trilinear_axis(y, lower[1], vs, ny)
        iz, fz = _trilinear_axis(z, lower[2], vs, nz)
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


@njit(cache=True, parallel=True, fastmath=_FM)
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


@njit(cache=True, parallel=True, fastmath=_FM)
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

#: ``point_metric`` modes.
POINT_TRACE_QUADRATIC = 0
POINT_TRACE = 1
POINT_INFO = 2

#: Layout of a point-query spec (float64): mode, basis kind, degree L, coefficients K,
#: lower corner x y z (m), voxel size (m), nx ny nz, trilinear (0/1), metric code, then the
#: visibility's query parameters.
SPEC_MODE, SPEC_KIND, SPEC_L, SPEC_K, SPEC_LX, SPEC_VS, SPEC_NX, SPEC_TRI, SPEC_METRIC, SPEC_PARAMS = (
    0, 1, 2, 3, 4, 7, 8, 11, 12, 13
)


@njit(cache=True, fastmath=_FM)
def points_metric(data, spec, o, P, Z, n, out):
    """Metric of the field at the poses ``P[i]`` (position, m) / ``Z[i]`` (optical axis),
    ``i < n``, into ``out[:n]``; ``spec[o:]`` is a point-query spec.

    ``data`` is the kernel as ``(V, C)`` (the info kernel flattened to ``(V, K * 21)``).
    Positions are clamped into the grid (the ``outside="clip"`` semantics). The arithmetic of
    the batched query kernels (tested equal); serial, with the mode switch outside the pose
    loop, for fused callers such as the planner's one-call edge costs.
    """
    mode = int(spec[o + SPEC_MODE])
    K = int(spec[o + SPEC_K])
    lower = spec[o + SPEC_LX : o + SPEC_LX + 3]
    vs = spec[o + SPEC_VS]
    nx = int(spec[o + SPEC_NX])
    ny = int(spec[o + SPEC_NX + 1])
    nz = int(spec[o + SPEC_NX + 2])
    tri = spec[o + SPEC_TRI] != 0.0
    params = spec[o + SPEC_PARAMS :]
    if mode == POINT_TRACE_QUADRATIC:
        inv_vs = 1.0 / vs
        for i in range(n):
            out[i] = _trace_quadratic_point(
                data, lower[0], lower[1], lower[2], vs, inv_vs, nx, ny, nz, params[0], params[1], params[2],
                P[i, 0], P[i, 1], P[i, 2], Z[i, 0], Z[i, 1], Z[i, 2], tri,
            )  # fmt: skip
        return
    kind = int(spec[o + SPEC_KIND])
    L = int(spec[o + SPEC_L])
    c = np.empty(K)
    if mode == POINT_TRACE:
        for i in range(n):
            query_coeffs(kind, L, params, Z[i, 0], Z[i, 1], Z[i, 2], c)
            out[i] = _trace_point(data, lower, vs, nx, ny, nz, K, c, P[i, 0], P[i, 1], P[i, 2], tri)
        return
    metric = int(spec[o + SPEC_METRIC])
    tmp = np.empty(K * 21)
    packed = np.empty(21)
    A = np.empty((6, 6))
    for i in range(n):
        query_coeffs(kind, L, params, Z[i, 0], Z[i, 1], Z[i, 2], c)
        _contract_info_point(data, lower, vs, (nx, ny, nz), K, c, P[i, 0], P[i, 1], P[i, 2], tri, tmp, packed)
        out[i] = packed_metric_into(packed, metric, A)


# ----------------------------------------------------------------------------------------------
# Metrics on packed symmetric 6x6 matrices
# ----------------------------------------------------------------------------------------------


@njit(cache=True)
def _unpack(packed, A):
    k = 0
    for i in range(6):
        for j in range(i, 6):
            A[i, j] = packed[k]
            A[j, i] = packed[k]
            k += 1


@njit(cache=True)
def logdet_cholesky(A):
    """``log det A`` for symmetric ``A`` (6x6, overwritten); ``-inf`` if not positive definite."""
    n = A.shape[0]
    dmax = 0.0
    for i in range(n):
        if A[i, i] > dmax:
            dmax = A[i, i]
    if not dmax > 0.0:
        return -np.inf
    thresh = SINGULAR_PIVOT_RTOL * dmax
    total = 0.0
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not s > thresh:
            return -np.inf
        d = math.sqrt(s)
        A[j, j] = d
        total += 2.0 * math.log(d)
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / d
    return total


@njit(cache=True)
def det_lu(A):
    """Determinant by Gaussian elimination with partial pivoting (A overwritten)."""
    n = A.shape[0]
    det = 1.0
    for j in range(n):
        p = j
        best = abs(A[j, j])
        for i in range(j + 1, n):
            if abs(A[i, j]) > best:
                best = abs(A[i, j])
                p = i
        if best == 0.0:
            return 0.0
        if p != j:
            for k in range(n):
                tmp = A[j, k]
                A[j, k] = A[p, k]
                A[p, k] = tmp
            det = -det
        det *= A[j, j]
        for i in range(j + 1, n):
            f = A[i, j] / A[j, j]
            for k in range(j + 1, n):
                A[i, k] -= f * A[j, k]
    return det


@njit(cache=True)
def min_eig_jacobi(A):
    """Smallest eigenvalue of symmetric ``A`` (overwritten) by cyclic Jacobi rotations."""
    n = A.shape[0]
    norm = 0.0
    for i in range(n):
        for j in range(n):
            norm += A[i, j] * A[i, j]
    if norm == 0.0:
        return 0.0
    for _sweep in range(100):
        off = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                off += A[i, j] * A[i, j]
        if off <= JACOBI_RTOL * JACOBI_RTOL * norm:
            break
        for p in range(n):
            for q in range(p + 1, n):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):
                    akp = A[k, p]
                    akq = A[k, q]
                    A[k, p] = c * akp - s * akq
                    A[k, q] = s * akp + c * akq
                for k in range(n):
                    apk = A[p, k]
                    aqk = A[q, k]
                    A[p, k] = c * apk - s * aqk
                    A[q, k] = s * apk + c * aqk
    m = A[0, 0]
    for i in range(1, n):
        if A[i, i] < m:
            m = A[i, i]
    return m


@njit(cache=True)
def packed_metric(packed, metric):
    return packed_metric_into(packed, metric, np.empty((6, 6)))


@njit(cache=True)
def position_schur(A, S):
    """Position marginal ``S = A_tt - A_tr A_rr^-1 A_rt`` (3x3, into ``S``) of symmetric ``A`` (6x6, kept).

    Returns False (``S`` undefined) if the rotation block ``A_rr`` is not positive definite
    (a Cholesky pivot at or below ``SINGULAR_PIVOT_RTOL * max(diag A_rr)``).
    """
    # Cholesky of A_rr into Lr (lower), then X = Lr^-1 A_rt and S = A_tt - X^T X.
    Lr = np.zeros((3, 3))
    dmax = max(A[3, 3], A[4, 4], A[5, 5])
    if not dmax > 0.0:
        return False
    thresh = SINGULAR_PIVOT_RTOL * dmax
    for j in range(3):
        s = A[3 + j, 3 + j]
        for k in range(j):
            s -= Lr[j, k] * Lr[j, k]
        if not s > thresh:
            return False
        d = math.sqrt(s)
        Lr[j, j] = d
        for i in range(j + 1, 3):
            s = A[3 + i, 3 + j]
            for k in range(j):
                s -= Lr[i, k] * Lr[j, k]
            Lr[i, j] = s / d
    X = np.empty((3, 3))
    for c in range(3):  # forward substitution, column c of A_rt
        for i in range(3):
            s = A[3 + i, c]
            for k in range(i):
                s -= Lr[i, k] * X[k, c]
            X[i, c] = s / Lr[i, i]
    for i in range(3):
        for j in range(3):
            s = A[i, j]
            for k in range(3):
                s -= X[k, i] * X[k, j]
            S[i, j] = s
    return True


@njit(cache=True)
def inverse_trace_spd3(S):
    """``tr(S^-1)`` of a symmetric 3x3 ``S``; ``inf`` if it is not positive definite."""
    dmax = max(S[0, 0], S[1, 1], S[2, 2])
    if not dmax > 0.0:
        return np.inf
    thresh = SINGULAR_PIVOT_RTOL * dmax
    L = np.zeros((3, 3))
    for j in range(3):
        s = S[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > thresh:
            return np.inf
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, 3):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    # tr(S^-1) = ||L^-1||_F^2; columns of L^-1 by forward substitution
    total = 0.0
    y = np.empty(3)
    for c in range(3):
        for i in range(3):
            s = 1.0 if i == c else 0.0
            for k in range(i):
                s -= L[i, k] * y[k]
            y[i] = s / L[i, i]
            total += y[i] * y[i]
    return total


@njit(cache=True)
def matrix_metric(A, metric):
    """Metric of a symmetric 6x6 ``A`` (may be overwritten). The one place metric codes are evaluated."""
    if metric == METRIC_TRACE:
        return A[0, 0] + A[1, 1] + A[2, 2] + A[3, 3] + A[4, 4] + A[5, 5]
    if metric == METRIC_POSITION_TRACE:
        return A[0, 0] + A[1, 1] + A[2, 2]
    if metric == METRIC_DET:
        return det_lu(A)
    if metric == METRIC_LOGDET:
        return logdet_cholesky(A)
    if metric == METRIC_MIN_EIG:
        return min_eig_jacobi(A)
    S = np.empty((3, 3))
    if not position_schur(A, S):
        return 0.0
    if metric == METRIC_POSITION_MARGINAL:
        return S[0, 0] + S[1, 1] + S[2, 2]
    return 1.0 / inverse_trace_spd3(S)  # METRIC_POSITION_CRB; 0 where S is singular


@njit(cache=True)
def packed_metric_into(packed, metric, A):
    """Metric of a packed symmetric 6x6 using the scratch matrix ``A`` (6, 6)."""
    if metric == METRIC_TRACE:
        return packed[0] + packed[6] + packed[11] + packed[15] + packed[18] + packed[20]
    if metric == METRIC_POSITION_TRACE:
        return packed[0] + packed[6] + packed[11]
    _unpack(packed, A)
    return matrix_metric(A, metric)


@njit(cache=True, parallel=True)
def matrices_metric(mats, metric, out):
    """A metric of (N, 6, 6) symmetric matrices."""
    for q in prange(mats.shape[0]):
        out[q] = matrix_metric(mats[q].copy(), metric)


# ----------------------------------------------------------------------------------------------
# Point cloud (exact sums)
# ----------------------------------------------------------------------------------------------

VIS_SMOOTH = 0
VIS_CONE = 1
VIS_PINHOLE = 2


@njit(cache=True, inline="always")
def _pc_weight(vis_kind, vis_params, poly, R, q, dx, dy, dz, n2):
    """Visibility weight of one landmark (0 if invisible). Camera frame from ``R[q]``."""
    zx = R[q, 0, 2]
    zy = R[q, 1, 2]
    zz = R[q, 2, 2]
    zd = zx * dx + zy * dy + zz * dz
    if vis_kind == VIS_CONE:
        cos_a = vis_params[0]
        # c = zd / n >= cos_a, without a square root.
        if cos_a >= 0.0:
            if zd < 0.0 or zd * zd < cos_a * cos_a * n2:
                return 0.0
        else:
            if zd < 0.0 and zd * zd > cos_a * cos_a * n2:
                return 0.0
        return 1.0
    if vis_kind == VIS_PINHOLE:
        if zd <= 0.0:
            return 0.0
        xc = R[q, 0, 0] * dx + R[q, 1, 0] * dy + R[q, 2, 0] * dz
        yc = R[q, 0, 1] * dx + R[q, 1, 1] * dy + R[q, 2, 1] * dz
        u = vis_params[0] * xc / zd + vis_params[2]
        v = vis_params[1] * yc / zd + vis_params[3]
        if u < 0.0 or u >= vis_params[4] or v < 0.0 or v >= vis_params[5]:
            return 0.0
        return 1.0
    # smooth polynomial v(c), Horner in increasing-power coefficients
    c = zd / math.sqrt(n2)
    s = 0.0
    for k in range(poly.shape[0] - 1, -1, -1):
        s = s * c + poly[k]
    return s


@njit(cache=True, inline="always")
def _masked_trace_weight(wkind, ok, n2, dx, dy, dz, px, py, pz, pp):
    """:func:`trace_weight` of one landmark if ``ok``, else 0, without a branch (vectorizes)."""
    n2s = n2 if ok else 1.0
    inv_n2 = 1.0 / n2s
    w = trace_weight(wkind, inv_n2, pp, dx * px + dy * py + dz * pz)
    return w if ok else 0.0


@njit(cache=True, parallel=True, fastmath=_FM)
def pointcloud_trace(lm, lm_pp, positions, R, inv_sigma2, wkind, rmin2, rmax2, vis_kind, vis_params, poly, mask,
                     use_mask, out):
    """``sum_i v_i w_i`` per pose, ``w_i`` the ``TRACE_*`` weight ``wkind``. lm : (3, M); mask : (N, M) uint8
    (used if use_mask).

    Branch-free: every landmark is evaluated and its weight selected to 0 when invisible, so
    the loop over landmarks vectorizes (about 14x faster than testing and skipping, since the
    trace of one landmark costs only a few operations). One loop per visibility kind.
    """
    N = positions.shape[0]
    M = lm.shape[1]
    px_a = lm[0]
    py_a = lm[1]
    pz_a = lm[2]
    cos_a = vis_params[0]
    c2 = cos_a * cos_a
    narrow = cos_a >= 0.0  # half-FoV below 90 deg
    for q in prange(N):
        tx = positions[q, 0]
        ty = positions[q, 1]
        tz = positions[q, 2]
        zx = R[q, 0, 2]
        zy = R[q, 1, 2]
        zz = R[q, 2, 2]
        s = 0.0
        if vis_kind == VIS_CONE:
            for i in range(M):
                px = px_a[i]
                py = py_a[i]
                pz = pz_a[i]
                dx = px - tx
                dy = py - ty
                dz = pz - tz
                n2 = dx * dx + dy * dy + dz * dz
                zd = zx * dx + zy * dy + zz * dz
                front = zd >= 0.0
                # c >= cos_a without a square root; branch-free in the sign of cos_a
                inside = (narrow & front & (zd * zd >= c2 * n2)) | (~narrow & (front | (zd * zd <= c2 * n2)))
                ok = inside & (n2 >= rmin2) & (n2 <= rmax2) & (n2 >= _MIN_D2)
                if use_mask:
                    ok = ok & (mask[q, i] != 0)
                s += _masked_trace_weight(wkind, ok, n2, dx, dy, dz, px, py, pz, lm_pp[i])
        elif vis_kind == VIS_PINHOLE:
            xx = R[q, 0, 0]
            xy = R[q, 1, 0]
            xz = R[q, 2, 0]
            yx = R[q, 0, 1]
            yy = R[q, 1, 1]
            yz = R[q, 2, 1]
            for i in range(M):
                px = px_a[i]
                py = py_a[i]
                pz = pz_a[i]
                dx = px - tx
                dy = py - ty
                dz = pz - tz
                n2 = dx * dx + dy * dy + dz * dz
                zd = zx * dx + zy * dy + zz * dz
                front = zd > 0.0
                inv_z = 1.0 / (zd if front else 1.0)
                u = vis_params[0] * (xx * dx + xy * dy + xz * dz) * inv_z + vis_params[2]
                v = vis_params[1] * (yx * dx + yy * dy + yz * dz) * inv_z + vis_params[3]
                inside = front & (u >= 0.0) & (u < vis_params[4]) & (v >= 0.0) & (v < vis_params[5])
                ok = inside & (n2 >= rmin2) & (n2 <= rmax2) & (n2 >= _MIN_D2)
                if use_mask:
                    ok = ok & (mask[q, i] != 0)
                s += _masked_trace_weight(wkind, ok, n2, dx, dy, dz, px, py, pz, lm_pp[i])
        elif poly.shape[0] <= 3:
            # quadratic model: Horner written out so that the loop vectorizes
            p0 = poly[0]
            p1 = poly[1] if poly.shape[0] > 1 else 0.0
            p2 = poly[2] if poly.shape[0] > 2 else 0.0
            for i in range(M):
                px = px_a[i]
                py = py_a[i]
                pz = pz_a[i]
                dx = px - tx
                dy = py - ty
                dz = pz - tz
                n2 = dx * dx + dy * dy + dz * dz
                ok = (n2 >= rmin2) & (n2 <= rmax2) & (n2 >= _MIN_D2)
                if use_mask:
                    ok = ok & (mask[q, i] != 0)
                n2s = n2 if ok else 1.0
                inv_n2 = 1.0 / n2s
                c = (zx * dx + zy * dy + zz * dz) * math.sqrt(inv_n2)
                dp = dx * px + dy * py + dz * pz
                w = ((p2 * c + p1) * c + p0) * trace_weight(wkind, inv_n2, lm_pp[i], dp)
                s += w if ok else 0.0
        else:
            deg = poly.shape[0] - 1
            for i in range(M):
                px = px_a[i]
                py = py_a[i]
                pz = pz_a[i]
                dx = px - tx
                dy = py - ty
                dz = pz - tz
                n2 = dx * dx + dy * dy + dz * dz
                ok = (n2 >= rmin2) & (n2 <= rmax2) & (n2 >= _MIN_D2)
                if use_mask:
                    ok = ok & (mask[q, i] != 0)
                n2s = n2 if ok else 1.0
                inv_n2 = 1.0 / n2s
                c = (zx * dx + zy * dy + zz * dz) * math.sqrt(inv_n2)
                vis = poly[deg]
                for k in range(deg - 1, -1, -1):
                    vis = vis * c + poly[k]
                dp = dx * px + dy * py + dz * pz
                w = vis * trace_weight(wkind, inv_n2, lm_pp[i], dp)
                s += w if ok else 0.0
        out[q] = s * inv_sigma2


@njit(cache=True, parallel=True, fastmath=_FM)
def pointcloud_info(lm, positions, R, inv_sigma2, centred, rmin2, rmax2, vis_kind, vis_params, poly, mask, use_mask,
                    out):
    """``sum_i v_i I_i`` per pose, packed. out : (N, 21). centred : bool (else the global form)."""
    N = positions.shape[0]
    M = lm.shape[1]
    for q in prange(N):
        tx = positions[q, 0]
        ty = positions[q, 1]
        tz = positions[q, 2]
        acc = np.zeros(21)
        info = np.empty(21)
        for i in range(M):
            if use_mask and mask[q, i] == 0:
                continue
            px = lm[0, i]
            py = lm[1, i]
            pz = lm[2, i]
            dx = px - tx
            dy = py - ty
            dz = pz - tz
            n2 = dx * dx + dy * dy + dz * dz
            if n2 < rmin2 or n2 > rmax2 or n2 < _MIN_D2:
                continue
            w = _pc_weight(vis_kind, vis_params, poly, R, q, dx, dy, dz, n2)
            if w == 0.0:
                continue
            if centred:
                landmark_info_packed(dx, dy, dz, 0.0, 0.0, 0.0, inv_sigma2, info)
            else:
                landmark_info_packed(px, py, pz, tx, ty, tz, inv_sigma2, info)
            for j in range(21):
                acc[j] += w * info[j]
        for j in range(21):
            out[q, j] = acc[j]


@njit(cache=True, parallel=True)
def unpack_many(packed, out):
    for q in prange(packed.shape[0]):
        for k in range(21):
            out[q, PACK_ROW[k], PACK_COL[k]] = packed[q, k]
            out[q, PACK_COL[k], PACK_ROW[k]] = packed[q, k]


@njit(cache=True, parallel=True)
def packed_metric_many(packed, metric, out):
    for q in prange(packed.shape[0]):
        out[q] = packed_metric(packed[q], metric)


# ----------------------------------------------------------------------------------------------
# Validation helper (returns a code; the caller raises)
# ----------------------------------------------------------------------------------------------

POSE_OK = 0
POSE_NONFINITE_POSITION = 1
POSE_NONFINITE_ROTATION = 2
POSE_NOT_ORTHONORMAL = 3


@njit(cache=True, inline="always")
def _pose_code(positions, rotations, q, tol):
    for a in range(3):
        if not math.isfinite(positions[q, a]):
            return POSE_NONFINITE_POSITION
    for a in range(3):
        for b in range(3):
            if not math.isfinite(rotations[q, a, b]):
                return POSE_NONFINITE_ROTATION
    for a in range(3):
        for b in range(a, 3):
            s = rotations[q, 0, a] * rotations[q, 0, b] + rotations[q, 1, a] * rotations[q, 1, b]
            s += rotations[q, 2, a] * rotations[q, 2, b]
            target = 1.0 if a == b else 0.0
            if abs(s - target) > tol:
                return POSE_NOT_ORTHONORMAL
    r00 = rotations[q, 0, 0]
    r01 = rotations[q, 0, 1]
    r02 = rotations[q, 0, 2]
    r10 = rotations[q, 1, 0]
    r11 = rotations[q, 1, 1]
    r12 = rotations[q, 1, 2]
    r20 = rotations[q, 2, 0]
    r21 = rotations[q, 2, 1]
    r22 = rotations[q, 2, 2]
    det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
    if abs(det - 1.0) > tol:
        return POSE_NOT_ORTHONORMAL
    return POSE_OK


@njit(cache=True)
def check_poses_serial(positions, rotations, tol):
    """Index of the first bad pose and its problem code, or ``(-1, POSE_OK)`` (small batches)."""
    for q in range(positions.shape[0]):
        code = _pose_code(positions, rotations, q, tol)
        if code != POSE_OK:
            return q, code
    return -1, POSE_OK


@njit(cache=True, parallel=True)
def check_poses_parallel(positions, rotations, tol):
    """As :func:`check_poses_serial`, parallel over chunks (large batches)."""
    N = positions.shape[0]
    n_chunks = (N + QUERY_CHUNK - 1) // QUERY_CHUNK
    first = np.full(n_chunks, -1, dtype=np.int64)
    codes = np.zeros(n_chunks, dtype=np.int64)
    for ch in prange(n_chunks):
        for q in range(ch * QUERY_CHUNK, min(N, (ch + 1) * QUERY_CHUNK)):
            code = _pose_code(positions, rotations, q, tol)
            if code != POSE_OK:
                first[ch] = q
                codes[ch] = code
                break
    for ch in range(n_chunks):
        if first[ch] >= 0:
            return first[ch], codes[ch]
    return -1, POSE_OK


@njit(cache=True, parallel=True, fastmath={"contract", "reassoc", "nsz", "arcp"})
def scan_poses(positions, rotations, tol, lower, upper, bounds_tol, outside):
    """One branch-free pass over a batch: is any pose bad, and which lie outside the box.

    Returns ``(any_bad, n_outside)``; ``outside[q]`` is set for every pose. A NaN or inf
    anywhere makes the deviation NaN, which fails the ``dev <= tol`` test, so non-finite
    input is caught without a per-entry branch. Callers locate a bad pose with
    :func:`check_poses_serial`.
    """
    N = positions.shape[0]
    n_chunks = (N + QUERY_CHUNK - 1) // QUERY_CHUNK
    bad = np.zeros(n_chunks, dtype=np.int64)
    n_out = np.zeros(n_chunks, dtype=np.int64)
    lx = lower[0] - bounds_tol
    ly = lower[1] - bounds_tol
    lz = lower[2] - bounds_tol
    ux = upper[0] + bounds_tol
    uy = upper[1] + bounds_tol
    uz = upper[2] + bounds_tol
    for ch in prange(n_chunks):
        nb = 0
        no = 0
        for q in range(ch * QUERY_CHUNK, min(N, (ch + 1) * QUERY_CHUNK)):
            r00 = rotations[q, 0, 0]
            r01 = rotations[q, 0, 1]
            r02 = rotations[q, 0, 2]
            r10 = rotations[q, 1, 0]
            r11 = rotations[q, 1, 1]
            r12 = rotations[q, 1, 2]
            r20 = rotations[q, 2, 0]
            r21 = rotations[q, 2, 1]
            r22 = rotations[q, 2, 2]
            e0 = abs(r00 * r00 + r10 * r10 + r20 * r20 - 1.0)
            e1 = abs(r01 * r01 + r11 * r11 + r21 * r21 - 1.0)
            e2 = abs(r02 * r02 + r12 * r12 + r22 * r22 - 1.0)
            e3 = abs(r00 * r01 + r10 * r11 + r20 * r21)
            e4 = abs(r00 * r02 + r10 * r12 + r20 * r22)
            e5 = abs(r01 * r02 + r11 * r12 + r21 * r22)
            det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
            e6 = abs(det - 1.0)
            x = positions[q, 0]
            y = positions[q, 1]
            z = positions[q, 2]
            e7 = abs(x - x) + abs(y - y) + abs(z - z)  # NaN for NaN or inf
            dev = max(max(max(e0, e1), max(e2, e3)), max(max(e4, e5), e6)) + e7
            nb += 0 if dev <= tol else 1
            o = (x < lx) | (x > ux) | (y < ly) | (y > uy) | (z < lz) | (z > uz)
            outside[q] = o
            no += 1 if o else 0
        bad[ch] = nb
        n_out[ch] = no
    return bad.sum() > 0, n_out.sum()


@njit(cache=True)
def outside_mask(positions, lower, upper, tol, out):
    """out[q] = True if position q lies outside [lower - tol, upper + tol]; returns the count."""
    count = 0
    for q in range(positions.shape[0]):
        o = False
        for a in range(3):
            x = positions[q, a]
            if x < lower[a] - tol or x > upper[a] + tol:
                o = True
        out[q] = o
        if o:
            count += 1
    return count


# ----------------------------------------------------------------------------------------------
# Serial twins for small batches
# ----------------------------------------------------------------------------------------------

#: Batches smaller than this run the serial twin of a parallel kernel: waking the thread pool
#: costs microseconds, which is what a single-pose query from an OMPL callback must not pay.
PARALLEL_MIN_BATCH = 1024


def _serial_twin(dispatcher):
    """A serial (``parallel=False``) copy of a parallel kernel, with its own cache entry."""
    f = dispatcher.py_func
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_serial", f.__defaults__, f.__closure__)
    g.__qualname__ = f.__qualname__ + "_serial"
    options = {k: v for k, v in dispatcher.targetoptions.items() if k not in ("parallel", "nopython")}
    return njit(cache=True, **options)(g)


_PARALLEL_KERNELS = (
    query_trace_quadratic,
    query_trace,
    query_info,
    query_info_metric,
    scan_poses,
    pointcloud_trace,
    pointcloud_info,
    unpack_many,
    packed_metric_many,
    matrices_metric,
)
_SERIAL = {k: _serial_twin(k) for k in _PARALLEL_KERNELS}


def for_batch(kernel, n):
    """``kernel`` itself for large batches, its serial twin below :data:`PARALLEL_MIN_BATCH`."""
    return _SERIAL[kernel] if n < PARALLEL_MIN_BATCH else kernel
