"""numba kernels of the field: shared conventions, packing, metric codes and per-landmark pieces.

No kernel module validates its input: callers validate. The kernels are split by concept
(``_k_common``, ``_k_bases``, ``_k_build``, ``_k_build_info_quadratic``, ``_k_query``, ``_k_metrics``,
``_k_pointcloud``, ``_k_poses``) and re-exported by :mod:`field.kernels`; calls between them are
safe under the cache policy of :mod:`field._numba_cache`.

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

import types

import numpy as np
from numba import njit

from .tolerances import MIN_LANDMARK_DISTANCE

#: Fast math without nnan / ninf: NaN and inf stay meaningful (every fast-math kernel of the field).
FASTMATH = {"reassoc", "contract", "nsz", "arcp"}
#: Squared distance below which a landmark is ignored (it sits on the camera centre).
MIN_D2 = MIN_LANDMARK_DISTANCE * MIN_LANDMARK_DISTANCE

# Packed index of (row, col), row <= col, and its inverse.
PACK_ROW = np.array([i for i in range(6) for j in range(i, 6)], dtype=np.int64)
PACK_COL = np.array([j for i in range(6) for j in range(i, 6)], dtype=np.int64)
UNPACK = np.zeros((6, 6), dtype=np.int64)
for _k in range(21):
    UNPACK[PACK_ROW[_k], PACK_COL[_k]] = _k
    UNPACK[PACK_COL[_k], PACK_ROW[_k]] = _k
PACK_DIAG = np.array([UNPACK[i, i] for i in range(6)], dtype=np.int64)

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
    rot, glob = trace_weight_coeffs(wkind)
    return trace_weight_from(rot, glob, inv_n2, pp, dp)


@njit(cache=True, inline="always")
def trace_weight_coeffs(wkind):
    """``(rot, glob)`` of :func:`trace_weight_from` for a ``TRACE_*`` kind. Hot loops take these
    once, outside the pair loop, so that the loop has no branch and vectorizes."""
    return (2.0 if wkind == TRACE_CENTRED else 0.0), (1.0 if wkind == TRACE_GLOBAL else 0.0)


@njit(cache=True, inline="always")
def trace_weight_from(rot, glob, inv_n2, pp, dp):
    """:func:`trace_weight` from its coefficients: ``2 / n^2 + rot + glob (|p|^2 + (u . p)^2) / n^2``."""
    return 2.0 * inv_n2 + rot + glob * (pp + dp * dp * inv_n2) * inv_n2


# ----------------------------------------------------------------------------------------------
# Serial twins for small batches (one mechanism for field.kernels and field._gradient_kernels)
# ----------------------------------------------------------------------------------------------

#: Batches smaller than this run the serial twin of a parallel query / metric kernel
#: (:data:`field.kernels.for_batch`): waking the thread pool costs microseconds, which is what a
#: single-pose query from an OMPL callback must not pay.
PARALLEL_MIN_BATCH = 1024
#: The same for the gradient and best-view kernels (:data:`field._gradient_kernels.for_batch`):
#: each pose costs far more there (Jacobians, ascents, root finding), so the pool pays off sooner.
GRADIENT_PARALLEL_MIN_BATCH = 512


def serial_twin(dispatcher, cache=True):
    """A serial (``parallel=False``) copy of a parallel kernel, with its own cache entry (``cache``).

    It divides as its parallel original does, with numba's ``numpy`` error model (``1 / 0`` is
    ``inf``): the default ``python`` model raises ZeroDivisionError, and its per-division checks
    kept the landmark loops from vectorizing (the point cloud's twin: 9.7 us a pose, now 2.0).
    """
    f = dispatcher.py_func
    g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_serial", f.__defaults__, f.__closure__)
    g.__qualname__ = f.__qualname__ + "_serial"
    options = {k: v for k, v in dispatcher.targetoptions.items() if k not in ("parallel", "nopython")}
    options.setdefault("error_model", "numpy")
    return njit(cache=cache, **options)(g)


class SerialTwins:
    """Parallel kernels and their serial twins; :meth:`for_batch` picks one by batch size."""

    def __init__(self, kernels, min_batch):
        self.min_batch = int(min_batch)
        self.serial = {k: serial_twin(k) for k in kernels}

    def for_batch(self, kernel, n):
        """``kernel`` itself for large batches, its serial twin below ``min_batch``."""
        return self.serial[kernel] if n < self.min_batch else kernel
