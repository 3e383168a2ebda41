"""Max-min reorientation: turn the camera about the vertical along a planned path.

For a sphere robot (and, re-validated, for any robot) the heading along a path is free: the
positions fix the length, the heading only decides what the camera sees. A time-limited RRT*
leaves headings that are far from optimal, and its integral objective accepts a short stretch
of poor views (measured on the warehouse example: 1-4 poses per path where the field rates the
view at 3-16 % of its median, while the field's best heading there sees plenty).

:func:`reorient_path` re-chooses the heading with the positions fixed:

1. The path is resampled every :data:`REORIENT_SPACING` metres (and every ``step_rad`` of
   rotation; coarser for paths that would need more than :data:`REORIENT_MAX_SAMPLES`),
   samples ``k = 0 .. K-1``.
2. Each sample may turn about the world's vertical axis by an **offset**
   ``delta_j = j * 2 pi / B`` (``B =`` :data:`REORIENT_BINS`, ``j = 0`` keeps the planned
   heading). Consecutive samples' offsets differ by at most :data:`REORIENT_TURN_BINS` bins
   (a turn rate of at most ~100 deg per metre on top of the planned one), and the start and
   the goal keep offset 0 (their poses are the scenario's).
3. Dynamic programming over the ``K x B`` grid (one batched metric call for all of it, then a
   numba kernel) finds, first, the largest achievable **minimum** metric over the samples (a
   bottleneck path), then, among the offset sequences that reach it, the one with the
   smallest shaped information cost (the objective's shaping, trapezoid weights), with a tiny
   penalty per bin of turning as the tie-break.

Because the all-zero offset sequence (the planned path) is one of the candidates, the minimum
over the samples never drops. The returned path is kept only if, sampled the way the planner
reports paths (:func:`planner.sampling.simplify.path_min_metric`), its minimum is not below the planned path's
(and, for robots whose attitude matters, every motion is valid); otherwise the planned path
is returned unchanged with the reason.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from .simplify import path_min_metric

log = logging.getLogger("planner")

__all__ = ["reorient_path", "ReorientResult", "REORIENT_SPACING", "REORIENT_BINS", "REORIENT_TURN_BINS",
           "best_offsets"]

#: Sample spacing of the reorientation grid along the path (m).
REORIENT_SPACING = 0.1
#: Heading offsets per full turn (5 degrees apart).
REORIENT_BINS = 72
#: Largest change of the offset between consecutive samples, in bins (10 deg per <= 0.1 m).
REORIENT_TURN_BINS = 2
#: Largest number of samples: a longer path is resampled more coarsely (memory and time stay
#: bounded: K x B metric values, about 12 MB and under a second at this size).
REORIENT_MAX_SAMPLES = 20_000
#: Tie-break weight of one bin of turning, relative to the largest shaped cost on the grid.
TURN_TIE_BREAK = 1e-6


@dataclass(frozen=True)
class ReorientResult:
    """What :func:`reorient_path` did.

    Attributes
    ----------
    waypoints : (W, D) float64, the path's coords (the input when ``applied`` is False)
    applied : bool
    reason : str, why the planned path was kept ("" when applied)
    min_before, min_after : float, the smallest metric on the path as the planner reports it
        (sampled at the validity resolution), before and after
    samples : int, K; bins : int, B
    seconds : float, wall time
    """

    waypoints: np.ndarray
    applied: bool
    reason: str
    min_before: float
    min_after: float
    samples: int
    bins: int
    seconds: float

    def stats(self):
        """The planner's ``stats`` entries."""
        return {"reorient_applied": self.applied, "reorient_reason": self.reason,
                "reorient_min_before": self.min_before, "reorient_min_after": self.min_after,
                "reorient_samples": self.samples, "reorient_time": self.seconds}  # fmt: skip


@njit(cache=True)
def best_offsets(M, cost, turn_bins, turn_penalty):
    """Offset indices ``(K,) int64`` of the max-min, then min-cost, offset sequence.

    Parameters
    ----------
    M : (K, B) float64, the metric of sample ``k`` turned by offset ``j`` (-inf: not allowed;
        no NaN)
    cost : (K, B) float64, the shaped cost of the same (finite)
    turn_bins : int >= 0, the largest offset change between consecutive samples (circular)
    turn_penalty : float >= 0, cost per bin of offset change

    Samples 0 and K-1 are held at offset 0. Returns ``(offsets, bottleneck)``.
    """
    K, B = M.shape
    neg = -np.inf
    V = np.full(B, neg)
    V[0] = M[0, 0]
    W = np.empty(B)
    for k in range(1, K):
        for j in range(B):
            best = neg
            for d in range(-turn_bins, turn_bins + 1):
                v = V[(j + d) % B]
                if v > best:
                    best = v
            W[j] = min(best, M[k, j])
        if k == K - 1:
            for j in range(1, B):
                W[j] = neg
        for j in range(B):  # a loop, not ``V[:] = W``: no shape-error path to compile
            V[j] = W[j]
    bottleneck = V[0]
    C = np.full(B, np.inf)
    C[0] = cost[0, 0]
    D = np.empty(B)
    back = np.zeros((K, B), dtype=np.int64)
    for k in range(1, K):
        for j in range(B):
            D[j] = np.inf
            if M[k, j] < bottleneck or (k == K - 1 and j != 0):
                continue
            for d in range(-turn_bins, turn_bins + 1):
                i = (j + d) % B
                c = C[i] + turn_penalty * abs(d)
                if c < D[j]:
                    D[j] = c
                    back[k, j] = i
            D[j] += cost[k, j]
        for j in range(B):
            C[j] = D[j]
    out = np.zeros(K, dtype=np.int64)
    j = 0
    for k in range(K - 1, 0, -1):
        out[k] = j
        j = back[k, j]
    out[0] = j
    return out, bottleneck


def _resample(space, waypoints, spacing, step_rad):
    """Coords ``(K, D)`` of the path every ``spacing`` m / ``step_rad`` rad (joints once) and
    the arclength weight of each sample (trapezoid), m."""
    coords = space.sample_path(waypoints, spacing, step_rad)
    ds = np.linalg.norm(np.diff(coords[:, :3], axis=0), axis=1)
    weight = np.zeros(len(coords))
    weight[:-1] += 0.5 * ds
    weight[1:] += 0.5 * ds
    return coords, weight


def reorient_path(waypoints, space, validity, evaluator):
    """Re-choose the headings of ``waypoints (W, D)`` (positions fixed); see the module doc.

    Parameters
    ----------
    waypoints : (W, D) float64, coords of the planned path (``W >= 2``)
    space : a planner space with ``yaw_offset`` (``xyz_yaw``, ``se3``)
    validity : planner.sampling.validity.Validity (attitude-dependent robots: candidates and the final
        motions are checked)
    evaluator : planner.sampling.objective.EdgeEvaluator (its metric and shaping; the path's minimum is
        taken at its validity resolution, as the planner reports paths)

    Returns
    -------
    ReorientResult
    """
    t0 = time.perf_counter()
    wp = np.asarray(waypoints, dtype=np.float64)
    if wp.ndim != 2 or wp.shape[0] < 2 or wp.shape[1] != space.dim or not np.all(np.isfinite(wp)):
        raise ValueError(f"waypoints: expected a finite (W >= 2, {space.dim}) array, got shape {wp.shape}")
    if space.yaw_offset is None:
        raise ValueError(f"space: {space.name!r} has no free heading to reorient")
    before = path_min_metric(space, evaluator, wp)

    def keep(reason, samples=0, after=math.nan):
        log.info("reorientation not applied: %s", reason)
        return ReorientResult(wp, False, reason, before, after, samples, REORIENT_BINS, time.perf_counter() - t0)

    length = float(np.linalg.norm(np.diff(wp[:, :3], axis=0), axis=1).sum())
    spacing = max(REORIENT_SPACING, length / REORIENT_MAX_SAMPLES)
    turned = float(space.angle_many(wp[:-1], wp[1:]).sum())
    step_rad = max(validity.step_rad, turned / REORIENT_MAX_SAMPLES)
    coords, weight = _resample(space, wp, spacing, step_rad)
    K, B = len(coords), REORIENT_BINS
    if K < 3:
        return keep("the path has fewer than 3 samples", K)
    offsets = np.arange(B) * (2.0 * math.pi / B)
    grid = space.yaw_offset(np.repeat(coords, B, axis=0), np.tile(offsets, K))
    M = np.nan_to_num(evaluator.metric(grid), nan=-np.inf).reshape(K, B)
    if validity.attitude_matters:
        ok = validity.valid_coords(grid).reshape(K, B)
        ok[:, 0] = True  # the planned path's own samples (already validated by the planner)
        M = np.where(ok, M, -np.inf)
    cost = np.asarray(evaluator.shaping(M), dtype=np.float64) * weight[:, None]
    cost = np.where(np.isfinite(cost), cost, 0.0)
    scale = float(np.max(np.abs(cost)))
    idx, bottleneck = best_offsets(M, cost, REORIENT_TURN_BINS, TURN_TIE_BREAK * (scale if scale > 0 else 1.0))
    if not np.any(idx):
        return keep("the planned headings are already max-min optimal on the grid", K, before)
    new = space.yaw_offset(coords, offsets[idx])
    if validity.attitude_matters:
        if not np.all(validity.motions_valid(new[:-1], new[1:])):
            return keep("a reoriented motion is in collision", K)
    after = path_min_metric(space, evaluator, new)
    if not after >= before:
        return keep(f"the reoriented path's minimum {after:.6g} is below the planned {before:.6g}", K, after)
    res = ReorientResult(new, True, "", before, after, K, B, time.perf_counter() - t0)
    log.info("reoriented %d samples: minimum metric %.6g -> %.6g (grid bottleneck %.6g), %.3f s", K, before, after,
             bottleneck, res.seconds)
    return res
