"""The voxels of a build in blocks of bounded candidate pairs, with the landmarks a line of sight
hides, or a matchable window excludes, cut out of each voxel's bucket ranges.

One loop for the dense build (:meth:`field.InformationField.build` with an occluder or windows)
and the tiled build's blocks (:func:`field.build_tiled`), so both accumulate the same pairs in
the same sub-blocks: the same numbers, bit for bit.
"""

from __future__ import annotations

import numpy as np

from ._k_build import candidate_counts, candidate_pairs, mask_runs
from ._k_build_windows import window_pairs
from .limits import OCCLUSION_BLOCK_PAIRS

__all__ = ["masked_blocks"]


def masked_blocks(centers, lm, rmin2, rmax2, buckets, nrm, cull, occluder=None, win=None):
    """Yield ``(b0, b1, centers[b0:b1], (run_start, runs))`` for consecutive blocks of voxels.

    Each block is the largest run of voxels from ``b0`` with at most
    :data:`field.limits.OCCLUSION_BLOCK_PAIRS` candidate pairs (landmarks in range and facing
    the voxel; one voxel at least). Its pairs' visibility comes from ``occluder(centers (B, 3),
    points (3, L), pair_start (B + 1,), pair_idx (P,)) -> (P,) bool`` (None: all visible), then
    ``win`` (``LandmarkWindows.kernel_args`` in the bucket order, or None) clears the pairs outside
    their windows; the masks are the bucket ranges with the hidden landmarks cut out
    (:func:`field._k_build.mask_runs`), the accumulate kernels' trailing arguments.

    Parameters
    ----------
    centers : (V, 3) float64, voxel centres (m)
    lm : (L, 3) float64, landmarks in the buckets' order (m)
    rmin2, rmax2 : float, squared range limits (m^2)
    buckets : tuple, the kernels' bucket arguments
    nrm : (L, 3) float64 normals; cull : bool, back-face culling
    """
    counts = candidate_counts(centers, lm, rmin2, rmax2, *buckets, nrm, cull)
    points = np.ascontiguousarray(lm.T)
    V = centers.shape[0]
    cum = np.concatenate([[0], np.cumsum(counts)])
    b0 = 0
    while b0 < V:
        b1 = int(np.searchsorted(cum, cum[b0] + OCCLUSION_BLOCK_PAIRS, side="right")) - 1
        b1 = min(max(b1, b0 + 1), V)
        c = np.ascontiguousarray(centers[b0:b1])
        pair_start = (cum[b0 : b1 + 1] - cum[b0]).astype(np.int64)
        pair_idx = np.empty(int(pair_start[-1]), dtype=np.int64)
        candidate_pairs(c, lm, rmin2, rmax2, *buckets, nrm, cull, pair_start, pair_idx)
        if occluder is None:
            visible = np.ones(pair_idx.shape[0], dtype=np.bool_)
        else:
            visible = np.asarray(occluder(c, points, pair_start, pair_idx))
            if visible.shape != pair_idx.shape or visible.dtype != np.bool_:
                raise ValueError(f"occluder: expected a ({pair_idx.shape[0]},) bool array, got "
                                 f"{visible.shape} {visible.dtype}")  # fmt: skip
        if win is not None:  # a copy: the occluder's array is left as it gave it
            visible = np.array(visible, order="C")
            window_pairs(c, lm, pair_start, pair_idx, *win, visible)
        yield b0, b1, c, mask_runs(c, pair_start, pair_idx, visible, rmax2, *buckets)
        b0 = b1
