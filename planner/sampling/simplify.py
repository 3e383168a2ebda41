"""Information-aware shortcutting.

A shortcut ``waypoint i -> waypoint j`` replaces the sub-path between them only if

1. the straight motion is valid (batched check at the validity resolution),
2. its cost (the planning objective) is not higher than the sub-path's, and
3. the smallest metric sampled on it is at least the **unsimplified** path's minimum.

The final path is sampled with the same segmentation, so its minimum information is never
below the unsimplified path's (tested).
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["shortcut_path", "path_min_metric"]


def _edge_min_metric(space, evaluator, ca, cb):
    counts = evaluator.segment_counts(ca, cb)
    coords, _ = space.interpolate_many(ca, cb, counts)
    m = np.nan_to_num(evaluator.metric(coords), nan=-np.inf)
    start = np.cumsum(counts + 1) - (counts + 1)
    return np.minimum.reduceat(m, start)


def path_min_metric(space, evaluator, waypoints):
    """Smallest metric on the path ``waypoints (W, D)`` sampled at the validity resolution."""
    return float(_edge_min_metric(space, evaluator, waypoints[:-1], waypoints[1:]).min())


def shortcut_path(waypoints, space, validity, evaluator, rng, attempts=None, deadline=None):
    """Shortcut ``waypoints (W, D)``; returns the new ``(W', D)`` coords (``W' <= W``).

    ``rng`` is a numpy Generator (seeded by the caller: reproducible). ``deadline``
    (``time.perf_counter()`` seconds) stops the attempts early; None: no deadline.
    """
    wp = np.asarray(waypoints, dtype=np.float64)
    if len(wp) < 3 or evaluator.metric_fn is None:
        return wp
    floor = path_min_metric(space, evaluator, wp)
    attempts = attempts if attempts is not None else min(400, 20 * len(wp))
    for _ in range(attempts):
        if deadline is not None and time.perf_counter() > deadline:
            break
        n = len(wp)
        if n < 3:
            break
        i, j = sorted(rng.choice(n, size=2, replace=False).tolist())
        if j - i < 2:
            continue
        a, b = wp[i][None], wp[j][None]
        if not validity.motions_valid(a, b)[0]:
            continue
        new_cost = float(evaluator.edge_costs(a, b).cost[0])
        old_cost = float(evaluator.edge_costs(wp[i:j], wp[i + 1:j + 1]).cost.sum())
        if new_cost > old_cost:
            continue
        if float(_edge_min_metric(space, evaluator, a, b)[0]) < floor:
            continue
        wp = np.concatenate([wp[: i + 1], wp[j:]], axis=0)
    return wp
