"""numba kernels of the exact point-cloud information (sums over landmarks)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._k_common import FASTMATH, MIN_D2, landmark_info_packed, trace_weight_coeffs, trace_weight_from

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
def _masked_trace_weight(rot, glob, ok, n2, dx, dy, dz, px, py, pz, pp):
    """:func:`trace_weight_from` of one landmark if ``ok``, else 0, without a branch (vectorizes)."""
    n2s = n2 if ok else 1.0
    inv_n2 = 1.0 / n2s
    w = trace_weight_from(rot, glob, inv_n2, pp, dx * px + dy * py + dz * pz)
    return w if ok else 0.0


@njit(cache=True, parallel=True, fastmath=FASTMATH)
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
    rot, glob = trace_weight_coeffs(wkind)  # once: the landmark loops stay branch-free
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
                ok = inside & (n2 >= rmin2) & (n2 <= rmax2) & (n2 >= MIN_D2)
                if use_mask:
                    ok = ok & (mask[q, i] != 0)
                s += _masked_trace_weight(rot, glob, ok, n2, dx, dy, dz, px, py, pz, lm_pp[i])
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
                ok = inside & (n2 >= rmin2) & (n2 <= rmax2) & (n2 >= MIN_D2)
                if use_mask:
                    ok = ok & (mask[q, i] != 0)
                s += _masked_trace_weight(rot, glob, ok, n2, dx, dy, dz, px, py, pz, lm_pp[i])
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
                ok = (n2 >= rmin2) & (n2 <= rmax2) & (n2 >= MIN_D2)
                if use_mask:
                    ok = ok & (mask[q, i] != 0)
                n2s = n2 if ok else 1.0
                inv_n2 = 1.0 / n2s
                c = (zx * dx + zy * dy + zz * dz) * math.sqrt(inv_n2)
                dp = dx * px + dy * py + dz * pz
                w = ((p2 * c + p1) * c + p0) * trace_weight_from(rot, glob, inv_n2, lm_pp[i], dp)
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
                ok = (n2 >= rmin2) & (n2 <= rmax2) & (n2 >= MIN_D2)
                if use_mask:
                    ok = ok & (mask[q, i] != 0)
                n2s = n2 if ok else 1.0
                inv_n2 = 1.0 / n2s
                c = (zx * dx + zy * dy + zz * dz) * math.sqrt(inv_n2)
                vis = poly[deg]
                for k in range(deg - 1, -1, -1):
                    vis = vis * c + poly[k]
                dp = dx * px + dy * py + dz * pz
                w = vis * trace_weight_from(rot, glob, inv_n2, lm_pp[i], dp)
                s += w if ok else 0.0
        out[q] = s * inv_sigma2


@njit(cache=True, parallel=True, fastmath=FASTMATH)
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
            if n2 < rmin2 or n2 > rmax2 or n2 < MIN_D2:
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
