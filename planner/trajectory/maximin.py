"""The best achievable minimum information between start and goal: a widest path on a lattice.

``maximin_path(scenario, position_step=None, yaw_bins=64, edge_checks=2) -> MaximinResult``: over
all collision-free ``xyz_yaw`` lattice paths from start to goal, the largest minimum of the
field metric along the path (a bottleneck, or widest, path), and the shortest such path: a value
some path reaches (a lower bound of the best achievable minimum).

``maximin_upper_bound(scenario, yaw_bins=None, subdivision=None) -> MaximinBound``: a value no
continuous path in the bounds exceeds (an upper bound; see its docstring for why it holds).

The lattice
    Positions ``origin + step * (i, j, k)`` in the world's bounds (``Problem.lower`` / ``upper``)
    times ``yaw_bins`` yaws ``2 pi b / yaw_bins``. When ``step`` divides the field's voxel size
    (the default: half the voxel size) the origin is the first voxel centre in the bounds, so every
    voxel centre is a node: then along a position edge a scalar-kernel metric (``trace``,
    ``position_trace``, the default) is linear between the end nodes (trilinear along one axis,
    linear in the kernel data), and a path's minimum over its position edges is exactly its
    nodes' minimum; only the in-place turns are sampled (``yaw_bins``). Otherwise the origin is
    ``Problem.lower`` and an edge crossing a voxel-centre plane can dip below its ends (measured:
    the warehouse at a 1 m step from the bounds' corner, 2.09e5 on the nodes, 1.5e5 along the
    path; aligned, 1.82e5 both); node id ``b * positions + position``. A node
    is free when its position is (``collision.is_valid_many``); its value is ``field.metric`` at
    the camera pose ``R_world_cam = Rz(yaw) @ R_body_cam`` (trilinear interpolation, as the
    planner and the optimizer; positions clipped into the field; NaN counts as not free). Edges: the 6 position neighbours at the same
    yaw (both ends and ``edge_checks`` evenly spaced interior points free) and the two
    neighbouring yaw bins at the same position (cyclic). A path's value is the minimum over its
    *nodes*: between nodes nothing is seen, so coarse yaw bins overestimate (a yaw step skips the
    yaws in between); refine ``yaw_bins`` to see the convergence. The start and the goal are
    each joined to the nearest free lattice position with a free straight segment to it, at the
    nearest yaw bin; the value includes the start and goal poses' own values.
Algorithm (numba, on the implicit lattice: no edge arrays)
    1. the bottleneck (:func:`lattice_bottleneck`): union-find over the nodes in descending
       value order, stopped when the start and goal nodes join: exact, no threshold search;
    2. the path (:func:`shortest_path`): A* over the nodes ``>= value``, cost position steps then
       yaw steps (lexicographic, integers): the shortest in metres, then the fewest yaw steps.
"""

from __future__ import annotations

import logging
import math
import numbers
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from field.rotations import yaw_to_matrix

from ..api import problem_from_scenario
from ..worlds import load, world_and_field

__all__ = ["BOUND_RESOLUTIONS", "CellBounds", "MAX_BOUND_NODES", "MAX_LATTICE_NODES", "MaximinBound",
           "MaximinResult", "cell_bounds", "lattice_bottleneck", "maximin_path", "maximin_upper_bound",
           "shortest_path", "yaw_interval_bounds"]

log = logging.getLogger("planner")

#: The largest lattice (positions x yaw bins) :func:`maximin_path` builds (about 40 bytes a node).
MAX_LATTICE_NODES = 20_000_000
#: The largest cell graph (cells x yaw intervals) :func:`maximin_upper_bound` builds: about 30 bytes a
#: node at the peak (its bound, its place in the order, its union-find parent and flag, and the grid
#: values before), measured 0.72 GB above the process for 24 M nodes; so at most about 0.5 GB.
MAX_BOUND_NODES = 16_000_000
#: Relative slack of "the step divides the voxel size" and of the first node's rounding.
ALIGN_TOL = 1e-9
#: Poses per batched metric call (groups of yaw bins).
_METRIC_BATCH = 1 << 20
#: Free lattice positions tried, nearest first, to join the start or the goal to the lattice.
_JOIN_CANDIDATES = 64


@dataclass(frozen=True)
class MaximinResult:
    """Outcome of :func:`maximin_path`.

    Attributes
    ----------
    value : float, the metric's units; the lattice max-min, the start and goal poses' own values
        included; NaN when there is no path (see ``message``)
    positions : (K, 3) float64, world frame, m; the start first, the goal last, lattice nodes
        between (consecutive ones one ``position_step`` or one yaw bin apart); ``(0, 3)`` if none
    yaws : (K,) float64, rad; body yaw (``R_world_body = Rz(yaw)``), unwrapped (steps within
        ``[-pi, pi]``) from the start's yaw; the last equals the goal's modulo ``2 pi``
    metric : str
    position_step : float, m
    yaw_bins : int
    nodes : int, lattice nodes (positions x yaw bins)
    free_nodes : int, nodes whose position is collision-free
    compute_time : float, s; lattice, values, search and path (not the scenario's loading and
        its world and field, which are cached and shared with planning)
    path_length : float, m; length of ``positions`` (NaN when there is no path)
    message : str, empty on success, else why there is no path
    """

    value: float
    positions: np.ndarray
    yaws: np.ndarray
    metric: str
    position_step: float
    yaw_bins: int
    nodes: int
    free_nodes: int
    compute_time: float
    path_length: float
    message: str = ""


# numba kernels: the implicit lattice, union-find, an indexed binary min-heap
@njit(cache=True)
def _neighbours(u, mask, strides, bins, out):
    """Neighbour node ids of node ``u`` into ``out`` (8,); returns how many (the last two: yaw)."""
    n_pos, cnt = mask.shape[0], 0
    b, p = u // n_pos, u % n_pos
    for a in range(3):
        if mask[p] & (1 << a):
            out[cnt] = u + strides[a]
            cnt += 1
        if p >= strides[a] and mask[p - strides[a]] & (1 << a):
            out[cnt] = u - strides[a]
            cnt += 1
    out[cnt] = ((b + 1) % bins) * n_pos + p
    out[cnt + 1] = ((b + bins - 1) % bins) * n_pos + p
    return cnt + 2


@njit(cache=True)
def _find(parent, x):
    while parent[x] != x:
        parent[x] = x = parent[parent[x]]  # path halving
    return x


@njit(cache=True)
def _activate(u, parent, active, mask, strides, bins, nb):
    """Activate node ``u`` (union-find: joined to its active neighbours); whether it merged any."""
    parent[u], active[u], merged = u, 1, False
    for j in range(_neighbours(u, mask, strides, bins, nb)):
        if active[nb[j]]:
            r, q = _find(parent, u), _find(parent, nb[j])
            if r != q:
                parent[r] = q
                merged = True
    return merged


@njit(cache=True)
def _bottleneck(values, cap, lows, mask, strides, bins, s, g):
    """:func:`lattice_bottleneck`'s kernel; ``lows`` (K,) descending bucket bounds, the last -inf."""
    n, count = values.shape[0], 0
    parent, active, nb = np.empty(n, np.int32), np.zeros(n, np.uint8), np.empty(8, np.int64)  # parent: where active
    for u in range(n):  # everything not below cap (s and g among them), in id order
        if values[u] >= cap:
            _activate(u, parent, active, mask, strides, bins, nb)
            count += 1
    if _find(parent, s) == _find(parent, g):
        return cap, count
    bucket, start, neg_lows = np.full(n, -1, np.int16), np.zeros(lows.shape[0] + 1, np.int64), -lows
    for u in range(n):
        if values[u] < cap and values[u] > -np.inf:
            bucket[u] = np.searchsorted(neg_lows, -values[u])  # the first k with lows[k] <= value
            start[bucket[u] + 1] += 1
    start = np.cumsum(start)
    fill, order = start[:-1].copy(), np.empty(start[-1], np.int32)
    for u in range(n):  # a counting sort by bucket
        if bucket[u] >= 0:
            order[fill[bucket[u]]] = u
            fill[bucket[u]] += 1
    for k in range(lows.shape[0]):  # the buckets in descending order, each sorted when reached
        seg = order[start[k] : start[k + 1]]
        for i in np.argsort(-values[seg]):
            count += 1
            if _activate(seg[i], parent, active, mask, strides, bins, nb) and _find(parent, s) == _find(parent, g):
                return values[seg[i]], count
    return -np.inf, count


def lattice_bottleneck(values, mask, strides, s, g, buckets=1024):
    """Largest minimum node value over lattice paths from node ``s`` to node ``g`` (exact).

    Union-find over the nodes in descending value order, stopped when ``s`` and ``g`` join: the
    nodes not below ``min(values[s], values[g])`` first, in any order (nothing above the start's
    or the goal's own value matters), then the others by buckets (bounds: quantiles of a
    sample; a counting sort), each sorted when reached: the lattice is never sorted as a whole.

    Parameters
    ----------
    values : (N,) float64, node values (``-inf``: not free); node ``b * positions + position``
        for yaw bin ``b``, ``N = bins * positions``; yaw neighbours are the bins ``b +- 1``, cyclic
    mask : (positions,) uint8, bit ``a`` set: the edge to the ``+a`` position neighbour is free
        (clear at the upper face of axis ``a`` and at non-free positions)
    strides : (3,) int64, position index strides of the C-ordered position grid
    s, g : int, node ids
    buckets : int in [1, 32766], the most buckets

    Returns
    -------
    value : float, ``-inf`` when ``g`` is not reachable from ``s``
    activated : int, nodes activated
    """
    cap = min(values[s], values[g])
    if not cap > -np.inf:
        return -np.inf, 0
    sample = values[:: max(1, len(values) // (64 * buckets))]
    sample = np.sort(sample[(sample < cap) & (sample > -np.inf)])
    lows = np.append(np.unique(sample[:: max(1, -(-len(sample) // buckets))])[::-1], -np.inf)
    value, count = _bottleneck(values, float(cap), lows, mask, strides, values.shape[0] // mask.shape[0], s, g)
    return float(value), int(count)


@njit(cache=True)
def _heap_push(heap, where, state, key, n, size):
    """Insert node ``n`` (``state`` 0: unseen -> 1) or move it up after its key decreased."""
    if state[n] == 0:
        where[n], state[n], size = size, 1, size + 1
    i = where[n]
    while i > 0 and key[heap[(i - 1) >> 1]] > key[n]:
        heap[i] = heap[(i - 1) >> 1]
        where[heap[i]] = i
        i = (i - 1) >> 1
    heap[i], where[n] = n, i
    return size


@njit(cache=True)
def _heap_pop(heap, where, state, key, size):
    """Remove and return the minimum (``state`` -> 2); ``size`` is before."""
    top, n, size = heap[0], heap[size - 1], size - 1
    state[top] = 2
    i, c = 0, 1
    while c < size:
        if c + 1 < size and key[heap[c + 1]] < key[heap[c]]:
            c += 1
        if key[heap[c]] >= key[n]:
            break
        heap[i] = heap[c]
        where[heap[i]] = i
        i, c = c, 2 * c + 1
    if size > 0:
        heap[i], where[n] = n, i
    return top


@njit(cache=True)
def shortest_path(values, threshold, mask, strides, shape, s, g):
    """Shortest lattice path ``s -> g`` over the nodes with ``values >= threshold`` (A*).

    Cost: position steps times ``N + 1`` plus yaw steps (int64: fewest position steps first,
    then fewest yaw steps); heuristic: the same of the Manhattan position steps and the ring
    distance of the yaw bins to ``g`` (consistent). Arguments as :func:`lattice_bottleneck`;
    ``shape`` (3,) int64, the position grid's. Returns node ids ``(K,)`` int64 from ``s`` to
    ``g``, empty when ``g`` is not reached.
    """
    n_nodes, n_pos = values.shape[0], mask.shape[0]
    bins, big = n_nodes // n_pos, np.int64(n_nodes + 1)
    cost, key = np.empty(n_nodes, np.int64), np.empty(n_nodes, np.int64)  # valid where state > 0
    pred, where, heap = np.empty(n_nodes, np.int32), np.empty(n_nodes, np.int32), np.empty(n_nodes, np.int32)
    state, nb = np.zeros(n_nodes, np.uint8), np.empty(8, np.int64)
    gb, gp = g // n_pos, g % n_pos
    gi, gj, gk = gp // strides[0], (gp // strides[1]) % shape[1], gp % shape[2]
    cost[s] = key[s] = 0
    size = _heap_push(heap, where, state, key, s, 0)
    while size > 0 and state[g] != 2:
        u = _heap_pop(heap, where, state, key, size)
        size -= 1
        cnt = _neighbours(u, mask, strides, bins, nb)
        for j in range(cnt):
            n = nb[j]
            c = cost[u] + (big if j < cnt - 2 else 1)
            if state[n] == 2 or not values[n] >= threshold or (state[n] == 1 and c >= cost[n]):
                continue
            cost[n], pred[n] = c, u
            b, p = n // n_pos, n % n_pos
            h = abs(p // strides[0] - gi) + abs((p // strides[1]) % shape[1] - gj) + abs(p % shape[2] - gk)
            key[n] = c + big * h + min(abs(b - gb), bins - abs(b - gb))
            size = _heap_push(heap, where, state, key, n, size)
    if state[g] != 2:
        return np.empty(0, np.int64)
    path = [g]
    while path[-1] != s:
        path.append(pred[path[-1]])
    return np.array(path[::-1], np.int64)


# the lattice
def _check_args(position_step, yaw_bins, edge_checks):
    step = position_step
    if step is not None and (isinstance(step, bool) or not isinstance(step, numbers.Real) or not 0 < step < math.inf):
        raise ValueError(f"position_step: must be a finite number > 0 (m) or None, got {position_step!r}")
    _check_int("yaw_bins", yaw_bins, 4)
    _check_int("edge_checks", edge_checks, 0)


def _check_int(name, value, lo, optional=False):
    """``value`` an integer >= ``lo`` (or None when ``optional``), else ValueError naming ``name``."""
    if optional and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < lo:
        raise ValueError(f"{name}: must be an integer >= {lo}{' or None' if optional else ''}, got {value!r}")


def _yaw_values(fld, metric, positions, R_body_cam, bins):
    """``(bins, N)`` field metric (trilinear, clipped) at ``positions (N, 3)`` for the camera
    ``Rz(2 pi b / bins) R_body_cam`` of every yaw bin: one batched call per group of yaw bins
    (about ``_METRIC_BATCH`` poses). NaN where the field gives NaN."""
    P = np.asarray(positions, dtype=np.float64)
    n = len(P)
    out = np.empty((bins, n))
    R_yaw = yaw_to_matrix(2.0 * math.pi * np.arange(bins) / bins, R_body_cam)
    group = max(1, min(bins, _METRIC_BATCH // max(n, 1)))
    P_group = np.tile(P, (group, 1))
    for b0 in range(0, bins, group):
        nb = min(group, bins - b0)
        v = fld.metric(P_group[: nb * n], np.repeat(R_yaw[b0 : b0 + nb], n, axis=0), metric=metric,
                       interpolation="trilinear", outside="clip")  # fmt: skip
        out[b0 : b0 + nb] = np.asarray(v).reshape(nb, n)
    return out


def _end_pose(fld, metric, R_body_cam, pose):
    """``(position (3,), body yaw rad, own metric value)`` of a scenario start or goal pose."""
    p, R_wb = np.asarray(pose.position, dtype=np.float64), np.asarray(pose.rotation(), dtype=np.float64)
    yaw = float(np.arctan2(R_wb[1, 0], R_wb[0, 0]))
    own = float(fld.metric(p, yaw_to_matrix(yaw, R_body_cam), metric=metric, interpolation="trilinear", outside="clip"))
    return p, yaw, own


def _segments_free(collision, a, b, spacing):
    """Whether the segments ``a[i] -> b[i]`` ((M, 3), m) are free at interior points every
    ``spacing`` m or less (the same count for all); (M,) bool."""
    n = max(1, math.ceil(float(np.max(np.linalg.norm(b - a, axis=1), initial=0.0)) / spacing - 1e-9))
    if n == 1:
        return np.ones(len(a), bool)
    pts = a[:, None, :] + (np.arange(1, n) / n)[None, :, None] * (b - a)[:, None, :]
    return np.asarray(collision.is_valid_many(pts.reshape(-1, 3), None), bool).reshape(len(a), -1).all(axis=1)


def _join(collision, P, free_idx, p, spacing):
    """Index of the nearest free lattice position with a free segment to ``p`` (3,), or -1."""
    d = np.linalg.norm(P[free_idx] - p, axis=1)
    k = min(_JOIN_CANDIDATES, len(d))
    near = np.argpartition(d, k - 1)[:k] if k else np.empty(0, np.int64)
    near = near[np.argsort(d[near], kind="stable")]
    hit = np.flatnonzero(_segments_free(collision, np.broadcast_to(p, (k, 3)), P[free_idx[near]], spacing))
    return int(free_idx[near[hit[0]]]) if len(hit) else -1


def _lattice_origin(lower, fld, step):
    """The lattice's first node: the first voxel centre at or above ``lower`` when ``step``
    divides the voxel size (then every voxel centre in the bounds is a node), else ``lower``."""
    vs = float(fld.voxel_size)
    k = vs / step
    if abs(k - round(k)) > ALIGN_TOL * max(k, 1.0):
        return lower
    first = np.asarray(fld.lower, np.float64) + 0.5 * vs  # voxel centres: lower + (i + 1/2) vs
    return first + step * np.ceil((lower - first) / step - ALIGN_TOL)


def maximin_path(scenario, position_step=None, yaw_bins=64, edge_checks=2):
    """The lattice max-min of the scenario's metric between start and goal, and its path.

    Parameters
    ----------
    scenario : scenes.Scenario, YAML path or example name
    position_step : float > 0 or None, m; lattice spacing in x, y, z (None: half the field's
        voxel size, or the voxel size when the half-voxel lattice would exceed
        :data:`MAX_LATTICE_NODES`)
    yaw_bins : int >= 4, yaws per position, ``2 pi / yaw_bins`` apart
    edge_checks : int >= 0, interior points of each position edge checked for collision

    Returns
    -------
    MaximinResult
        With ``value`` NaN, an empty path and a ``message`` when the start or the goal is in
        collision or cannot be joined to the lattice, or they are not connected on it.

    Raises
    ------
    ValueError
        A bad argument (named), or a lattice of more than :data:`MAX_LATTICE_NODES` nodes.
    """
    _check_args(position_step, yaw_bins, edge_checks)
    sc = load(scenario)
    world, fld = world_and_field(sc, need_field=True)
    problem = problem_from_scenario(sc, world=world, field=fld)
    t0 = time.perf_counter()
    metric, R_body_cam = sc.objective.metric, np.asarray(sc.camera.mount(), dtype=np.float64)
    bins = int(yaw_bins)
    if position_step is None:  # half the voxel (aligned); the voxel itself when that is too big
        lo_b, hi_b = np.asarray(problem.lower, np.float64), np.asarray(problem.upper, np.float64)
        half = 0.5 * float(fld.voxel_size)
        n_half = int(np.prod(np.floor((hi_b - lo_b) / half + 1e-9) + 1))
        step = half if n_half * bins <= MAX_LATTICE_NODES else float(fld.voxel_size)
    else:
        step = float(position_step)
    lower = _lattice_origin(np.asarray(problem.lower, np.float64), fld, step)
    shape = np.floor((np.asarray(problem.upper, np.float64) - lower) / step + 1e-9).astype(np.int64) + 1
    n_pos = int(np.prod(shape))
    if n_pos * bins > MAX_LATTICE_NODES:
        raise ValueError(
            f"position_step={position_step!r}, yaw_bins={bins}: the lattice has {' x '.join(map(str, shape))} "
            f"positions x {bins} yaws = {n_pos * bins} nodes, more than {MAX_LATTICE_NODES}; use a larger "
            "position_step or fewer yaw_bins"
        )
    strides = np.array([shape[1] * shape[2], shape[2], 1], np.int64)
    ijk = np.stack(np.meshgrid(*(np.arange(n) for n in shape), indexing="ij"), -1).reshape(-1, 3)
    P = lower + step * ijk
    free = np.asarray(world.collision.is_valid_many(P, None), bool)
    free_idx = np.flatnonzero(free)
    n_free = len(free_idx)
    # position edges (+x, +y, +z of each position), checked at edge_checks interior points
    mask, spacing = np.zeros(n_pos, np.uint8), step / (edge_checks + 1)
    for a in range(3):
        i0 = free_idx[ijk[free_idx, a] < shape[a] - 1]
        i0 = i0[free[i0 + strides[a]]]
        mask[i0[_segments_free(world.collision, P[i0], P[i0 + strides[a]], spacing)]] |= np.uint8(1 << a)
    # node values at the free positions (NaN counts as not free)
    values = np.full((bins, n_pos), -np.inf)
    v = _yaw_values(fld, metric, P[free_idx], R_body_cam, bins)
    values[:, free_idx] = np.where(np.isnan(v), -np.inf, v)
    values = values.reshape(-1)
    common = dict(metric=metric, position_step=step, yaw_bins=bins, nodes=n_pos * bins, free_nodes=n_free * bins)

    def failed(message):
        log.info("maximin %s: %s", sc.name, message)
        return MaximinResult(value=math.nan, positions=np.empty((0, 3)), yaws=np.empty(0), path_length=math.nan,
                             compute_time=time.perf_counter() - t0, message=message, **common)  # fmt: skip

    ends = []  # (position, yaw, lattice node, own value) of the start and the goal
    for label, pose in (("start", sc.start), ("goal", sc.goal)):
        p, yaw, own = _end_pose(fld, metric, R_body_cam, pose)
        if not bool(np.asarray(world.collision.is_valid_many(p[None], None))[0]):
            return failed(f"the {label} position {p.tolist()} is in collision")
        q = _join(world.collision, P, free_idx, p, spacing)
        if q < 0:
            return failed(f"the {label} position {p.tolist()} has no free straight segment to a free lattice node")
        b = round(yaw % (2 * math.pi) / (2 * math.pi / bins)) % bins
        ends.append((p, yaw, b * n_pos + q, -math.inf if math.isnan(own) else own))
    (ps, yaw_s, s, own_s), (pg, yaw_g, g, own_g) = ends

    lattice_value, activated = lattice_bottleneck(values, mask, strides, s, g)
    if not lattice_value > -np.inf:
        return failed("the start and the goal are not connected on the free lattice")
    value = min(lattice_value, own_s, own_g)
    path = shortest_path(values, value, mask, strides, shape, s, g)
    pos = np.vstack([ps, P[path % n_pos], pg])
    yaw_w = np.concatenate([[yaw_s], 2.0 * math.pi * (path // n_pos) / bins, [yaw_g]])
    keep = np.ones(len(pos), bool)  # not the start's (goal's) node when it is the start (goal) pose
    for i, j in ((0, 1), (len(pos) - 1, len(pos) - 2)):
        same_yaw = abs(math.remainder(yaw_w[i] - yaw_w[j], 2 * math.pi)) < 1e-12
        keep[j] &= not (same_yaw and np.array_equal(pos[i], pos[j]))
    pos, d = pos[keep], np.diff(yaw_w[keep])
    yaws = yaw_s + np.concatenate([[0.0], np.cumsum(d - 2 * math.pi * np.round(d / (2 * math.pi)))])
    length = float(np.linalg.norm(np.diff(pos, axis=0), axis=1).sum())
    dt = time.perf_counter() - t0
    log.info("maximin %s: %s >= %.6g (lattice %.6g, start %.6g, goal %.6g), %d poses, %.2f m, %d of %d nodes "
             "activated, %.2f s", sc.name, metric, value, lattice_value, own_s, own_g, len(pos), length, activated,
             n_pos * bins, dt)  # fmt: skip
    return MaximinResult(value=value, positions=pos, yaws=yaws, path_length=length, compute_time=dt, **common)


# ----------------------------------------------------------------------------------------------
# the upper bound: no continuous path does better
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MaximinBound:
    """Outcome of :func:`maximin_upper_bound`.

    Attributes
    ----------
    value : float, the metric's units; no continuous ``xyz_yaw`` path from the start pose to the
        goal pose inside the planning bounds (collisions ignored) has a minimum of the field
        metric above it; NaN when the metric is not a scalar-kernel one (see ``message``)
    metric : str
    yaw_bins : int, yaw intervals ``[2 pi b / K, 2 pi (b + 1) / K]``
    yaw_degree : int, the visibility model's degree: the metric is a trigonometric polynomial of
        this degree in the yaw at every voxel centre
    yaw_slack : float, the metric's units, the largest amount added to a yaw interval's
        endpoint values to bound its interior (``n^2 Delta^2 / 8`` times the voxel's sup bound)
    subdivision : int, grid points per voxel along each axis (:func:`cell_bounds`)
    cells : int, position cells of the grid within the bounds
    nodes : int, cells x yaw intervals
    compute_time : float, s
    message : str, empty on success
    """

    value: float
    metric: str
    yaw_bins: int
    yaw_degree: int
    yaw_slack: float
    subdivision: int
    cells: int
    nodes: int
    compute_time: float
    message: str = ""


@njit(cache=True)
def _cell_bound_bottleneck(U, order, dims, s, g):
    """Union-find over cell nodes ``b * cells + cell`` (``cell = (i * dims[1] + j) * dims[2] + k``)
    in the order ``order`` (descending ``U``); two nodes are joined when their closed
    cell x interval boxes touch (any position offset in ``{-1, 0, 1}^3`` and yaw offset in
    ``{-1, 0, 1}``, cyclic). Returns ``U`` of the node whose activation joined ``s`` and ``g``."""
    n = U.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    n_cells = nx * ny * nz
    bins = n // n_cells
    parent = np.empty(n, np.int32)  # n <= MAX_BOUND_NODES < 2^31
    active = np.zeros(n, np.uint8)
    for t in range(n):
        u = order[t]
        parent[u] = u
        active[u] = 1
        b = u // n_cells
        c = u % n_cells
        i = c // (ny * nz)
        j = (c // nz) % ny
        k = c % nz
        for db in range(-1, 2):
            bb = (b + db + bins) % bins
            for di in range(-1, 2):
                ii = i + di
                if ii < 0 or ii >= nx:
                    continue
                for dj in range(-1, 2):
                    jj = j + dj
                    if jj < 0 or jj >= ny:
                        continue
                    for dk in range(-1, 2):
                        kk = k + dk
                        if kk < 0 or kk >= nz:
                            continue
                        v = bb * n_cells + (ii * ny + jj) * nz + kk
                        if v != u and active[v]:
                            r, q = _find(parent, u), _find(parent, v)
                            if r != q:
                                parent[r] = q
        if active[s] and active[g] and _find(parent, s) == _find(parent, g):
            return U[u]
    return -np.inf


def _cell_axis(lo, hi, first, vs, n):
    """Cells along one axis that meet ``[lo, hi]`` once clipped into the centres' span: ``(c0, c1)``
    (cells ``c0 .. c1 - 1``; cell ``c`` spans centres ``c`` and ``c + 1``; one cell of one centre
    when the axis has a single voxel)."""
    if n == 1:
        return 0, 1
    last = first + (n - 1) * vs
    a, b = min(max(lo, first), last), min(max(hi, first), last)
    c0 = min(int(math.floor((a - first) / vs)), n - 2)
    c1 = min(int(math.ceil((b - first) / vs)), n - 1)
    return c0, max(c1, c0 + 1)


def yaw_interval_bounds(values, degree):
    """Upper bounds of trigonometric polynomials over yaw intervals from their values at the ends.

    Parameters
    ----------
    values : (K, N) float64, ``f_j(2 pi b / K)`` for N trigonometric polynomials ``f_j`` of
        degree at most ``degree`` (``a_0 + sum_{m <= degree} a_m cos(m y) + b_m sin(m y)``)
    degree : int >= 0

    Returns
    -------
    bounds : (K, N) float64, ``bounds[b, j] >= max f_j`` over ``[2 pi b / K, 2 pi (b + 1) / K]``
    slack : (N,) float64, what is added to the larger endpoint value:
        ``q / (1 - q) * max_b |f_j(y_b)|`` with ``q = degree^2 Delta^2 / 8``, ``Delta = 2 pi / K``

    Why: at an interior maximum ``f' = 0``, so an endpoint within ``Delta / 2`` is at most
    ``Delta^2 / 8 * max|f''|`` lower, and ``max|f''| <= degree^2 max|f|`` (Bernstein); the same
    argument at the global maximum of ``|f|`` gives ``max|f| <= max_b |f(y_b)| / (1 - q)``.

    Raises
    ------
    ValueError : ``q >= 0.5`` (too few intervals for the degree: name ``yaw_bins``).
    """
    V = np.asarray(values, dtype=np.float64)
    K = V.shape[0]
    q = degree * degree * (2.0 * math.pi / K) ** 2 / 8.0
    if q >= 0.5:
        raise ValueError(f"yaw_bins: {K} intervals are too coarse for degree {degree} "
                         f"(degree^2 Delta^2 / 8 = {q:.3g} >= 0.5); use more")  # fmt: skip
    slack = q / (1.0 - q) * np.abs(V).max(axis=0)
    bounds = np.roll(V, -1, axis=0)
    np.maximum(bounds, V, out=bounds)
    bounds += slack
    return bounds, slack


@dataclass(frozen=True)
class CellBounds:
    """Upper bounds of a scalar-kernel field metric over cell x yaw-interval boxes.

    Attributes
    ----------
    bounds : (K, nx, ny, nz) float64, the metric's units; ``bounds[b, i, j, k]`` is at least the
        metric at every position of cell ``(i, j, k)`` (between the voxel centres
        ``first + (c0 + (i, j, k)) * step`` and one step more; positions outside the centres'
        span are clipped onto it, as ``outside="clip"``) and every yaw in
        ``[2 pi b / K, 2 pi (b + 1) / K]``
    dims : (3,) int64, cells per axis
    c0 : (3,) int64, grid index of the first cell's lower corner
    first : (3,) float64, m, the field's first voxel centre (the grid's origin)
    step : float, m, the grid spacing: the voxel size over the subdivision
    grid_shape : (3,) int64, grid points per axis spanning the voxel centres
    slack : (grid points,) float64, what :func:`yaw_interval_bounds` added per grid point
    """

    bounds: np.ndarray
    dims: np.ndarray
    c0: np.ndarray
    first: np.ndarray
    step: float
    grid_shape: np.ndarray
    slack: np.ndarray

    def nodes(self, positions, yaws):
        """Node ids ``b * cells + (i * ny + j) * nz + k`` of boxes holding the poses.

        positions : (N, 3) float64, m, inside the bounds the cells were made for; yaws : (N,) rad.
        Returns (N,) int64.
        """
        P = np.asarray(positions, dtype=np.float64)
        K = self.bounds.shape[0]
        cell = np.zeros(len(P), np.int64)
        for a in range(3):
            n = int(self.grid_shape[a])
            if n == 1:
                c = np.zeros(len(P), np.int64)
            else:
                x = np.clip(P[:, a], self.first[a], self.first[a] + (n - 1) * self.step)
                c = np.floor((x - self.first[a]) / self.step).astype(np.int64)
                c = np.clip(c, self.c0[a], self.c0[a] + self.dims[a] - 1) - self.c0[a]
            cell = cell * int(self.dims[a]) + c
        b = np.minimum((np.mod(np.asarray(yaws, dtype=np.float64), 2 * math.pi) // (2 * math.pi / K)).astype(np.int64),
                       K - 1)  # fmt: skip
        return b * int(np.prod(self.dims)) + cell


def cell_bounds(fld, metric, R_body_cam, lower, upper, yaw_bins, subdivision=1):
    """:class:`CellBounds` of ``fld``'s scalar-kernel ``metric`` over the cells meeting the box
    ``lower .. upper`` (m) and ``yaw_bins`` yaw intervals (camera ``R_world_cam = Rz(yaw) R_body_cam``).

    The grid: the voxel centres and ``subdivision - 1`` evenly spaced points between neighbours
    on each axis (a grid cell lies inside one cell of 8 voxel centres, where the metric is
    trilinear in the position at a fixed rotation and linear in the voxel data). The metric at
    each grid point is sampled at the ``yaw_bins`` interval ends, bounded over each interval
    (:func:`yaw_interval_bounds`, degree ``fld.visibility.degree``: a trilinear mix of the
    corners' trigonometric polynomials is one of the same degree), and a grid cell's bound is the
    largest of its 8 corners'. The caller checks that the kernel is a scalar one answering ``metric``.
    """
    K = int(yaw_bins)
    sub = int(subdivision)
    n_deg = int(fld.visibility.degree)
    dims, rng_, first, vs, shape = _grid_dims(fld, lower, upper, sub)
    n_cells = int(np.prod(dims))
    if n_cells * K > MAX_BOUND_NODES:
        raise ValueError(f"yaw_bins: {n_cells} cells x {K} intervals = {n_cells * K} nodes, more than "
                         f"{MAX_BOUND_NODES}; use fewer")  # fmt: skip
    # the voxel centres the cells use (one more than the cells per axis, or the single centre)
    lo_idx = np.array([c0 for c0, _ in rng_], np.int64)
    cdims = np.array([d + (1 if int(shape[a]) > 1 else 0) for a, d in enumerate(dims)], np.int64)
    ijk = np.stack(np.meshgrid(*(np.arange(m) for m in cdims), indexing="ij"), -1).reshape(-1, 3) + lo_idx
    C = first + vs * ijk
    V = _yaw_values(fld, metric, C, np.asarray(R_body_cam, dtype=np.float64), K)
    if not np.all(np.isfinite(V)):
        raise ValueError(f"objective.metric: the field's {metric} is not finite at some voxel centres")
    Ub, slack = yaw_interval_bounds(V, n_deg)
    del V
    Ub = Ub.reshape(K, *cdims)
    U = np.full((K, *dims), -np.inf)
    for corner in ((0, 0, 0), (0, 0, 1), (0, 1, 0), (0, 1, 1), (1, 0, 0), (1, 0, 1), (1, 1, 0), (1, 1, 1)):
        sl = tuple(slice(o, o + dims[a]) if int(shape[a]) > 1 else slice(0, 1) for a, o in enumerate(corner))
        np.maximum(U, Ub[(slice(None), *sl)], out=U)
    return CellBounds(bounds=U, dims=dims, c0=lo_idx, first=first, step=vs, grid_shape=shape, slack=slack)


#: :func:`maximin_upper_bound`'s ``(yaw_bins, subdivision)`` by default: the first that fits
#: :data:`MAX_BOUND_NODES` (two walls: 7.1e6 nodes at the first; the warehouse: the second, 1.2e7;
#: the room's 0.25 m voxels: the third).
BOUND_RESOLUTIONS = ((512, 2), (256, 2), (256, 1), (64, 1))


def _grid_dims(fld, lower, upper, subdivision):
    """:func:`cell_bounds`'s grid meeting ``lower .. upper``: ``(dims (3,) cells per axis, ranges
    [(c0, c1)] per axis, first (3,) m the first voxel centre, step m, grid_shape (3,) points)``."""
    sub = int(subdivision)
    step = float(fld.voxel_size) / sub
    first = np.asarray(fld.lower, np.float64) + 0.5 * float(fld.voxel_size)
    grid_shape = np.array([(int(n) - 1) * sub + 1 for n in fld.shape], np.int64)
    lo_b, hi_b = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
    rng_ = [_cell_axis(lo_b[a], hi_b[a], first[a], step, int(grid_shape[a])) for a in range(3)]
    return np.array([c1 - c0 for c0, c1 in rng_], np.int64), rng_, first, step, grid_shape


def maximin_upper_bound(scenario, yaw_bins=None, subdivision=None):
    """An upper bound on the max-min of the scenario's field metric over continuous paths.

    No continuous ``xyz_yaw`` path from the start pose to the goal pose with its positions in the
    planning bounds (``Problem.lower`` / ``upper``; collisions are ignored, so the bound holds for
    the free paths too) has a minimum of the field metric (trilinear, positions clipped into the
    field, as the planner and the optimizer) above ``value``. With :func:`maximin_path`'s value
    (a lattice path that reaches it) it brackets the best achievable minimum.

    Why it holds, for a scalar-kernel metric (``trace``, ``position_trace``: linear in the voxel
    data): at a fixed rotation the metric is trilinear in the position inside a cell of 8 voxel
    centres, so it is at most the largest of its 8 corner values; at a voxel centre it is a
    trigonometric polynomial ``f`` of degree ``n`` (the visibility model's) in the yaw, so over a
    yaw interval of width ``Delta`` it is at most its larger endpoint value plus
    ``Delta^2 / 8 * max|f''|``, and ``max|f''| <= n^2 max|f|`` (Bernstein), ``max|f| <=
    max_b |f(yaw_b)| / (1 - n^2 Delta^2 / 8)``. A continuous path passes through a chain of
    touching closed cell x interval boxes, each bounded so; the union-find bottleneck over the
    boxes in descending bound order is the best such chain.

    Parameters
    ----------
    scenario : scenes.Scenario, YAML path or example name
    yaw_bins : int >= 16, yaw intervals (the slack shrinks as ``1 / yaw_bins^2``)
    subdivision : int >= 1, grid points per voxel along each axis (:func:`cell_bounds`; finer
        is tighter, with ``subdivision^3`` as many cells)
        (both None: the first of :data:`BOUND_RESOLUTIONS` within :data:`MAX_BOUND_NODES`; one
        None: 256 yaw intervals or subdivision 1)

    Returns
    -------
    MaximinBound (``value`` NaN with a ``message`` when the field does not answer the metric
    through a scalar kernel: then the trilinear argument does not hold).

    Raises
    ------
    ValueError : a bad ``yaw_bins``, one too small for the visibility degree, or a graph of more
        than :data:`MAX_BOUND_NODES` nodes.
    """
    from field.metrics import SCALAR_KERNELS

    _check_int("yaw_bins", yaw_bins, 16, optional=True)
    _check_int("subdivision", subdivision, 1, optional=True)
    sc = load(scenario)
    world, fld = world_and_field(sc, need_field=True)
    problem = problem_from_scenario(sc, world=world, field=fld)
    if yaw_bins is None and subdivision is None:
        for yaw_bins, subdivision in BOUND_RESOLUTIONS:
            if np.prod(_grid_dims(fld, problem.lower, problem.upper, subdivision)[0]) * yaw_bins <= MAX_BOUND_NODES:
                break
    yaw_bins = 256 if yaw_bins is None else yaw_bins
    subdivision = 1 if subdivision is None else subdivision
    t0 = time.perf_counter()
    metric, R_body_cam = sc.objective.metric, np.asarray(sc.camera.mount(), dtype=np.float64)
    K = int(yaw_bins)
    n_deg = int(fld.visibility.degree)
    common = dict(metric=metric, yaw_bins=K, yaw_degree=n_deg, subdivision=int(subdivision))
    if SCALAR_KERNELS.get(fld.kernel) != metric:
        return MaximinBound(value=math.nan, yaw_slack=math.nan, cells=0, nodes=0, compute_time=0.0,
                            message=f"the field kernel {fld.kernel!r} does not answer {metric!r} through a scalar "
                                    "kernel", **common)  # fmt: skip
    yaw_interval_bounds(np.zeros((K, 1)), n_deg)  # checks yaw_bins against the degree before any work
    cb = cell_bounds(fld, metric, R_body_cam, problem.lower, problem.upper, K, subdivision)
    U = cb.bounds.reshape(-1)

    def node_of(pose):
        p, yaw, own = _end_pose(fld, metric, R_body_cam, pose)
        return int(cb.nodes(p[None], np.array([yaw]))[0]), own

    n_cells, slack = int(np.prod(cb.dims)), cb.slack
    (s, own_s), (g, own_g) = node_of(sc.start), node_of(sc.goal)
    order = np.argsort(-U, kind="stable")
    chain = float(_cell_bound_bottleneck(U, order, cb.dims, s, g))
    value = min(chain, own_s, own_g)
    dt = time.perf_counter() - t0
    log.info("maximin bound %s: %s <= %.6g (chain %.6g, start %.6g, goal %.6g), %d cells x %d yaws, slack <= %.3g, "
             "%.2f s", sc.name, metric, value, chain, own_s, own_g, n_cells, K, float(slack.max()), dt)  # fmt: skip
    return MaximinBound(value=value, yaw_slack=float(slack.max()), cells=n_cells, nodes=n_cells * K, compute_time=dt,
                        **common)
