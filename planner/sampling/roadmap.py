"""PRM* without OMPL's solve thread.

``PRM::solve`` grows the roadmap on a helper thread; with a Python validity checker or
objective that thread calls back into Python while the calling thread holds the GIL, and
``solve`` deadlocks. Here OMPL only grows the roadmap (``growRoadmapPtc`` /
``expandRoadmapPtc`` run in the calling thread), with its C++ path-length objective; the
query is answered in numpy/scipy:

1. the roadmap is extracted with ``getPlannerData``;
2. start and goal are connected to their ``k_PRM*`` nearest milestones (batched motion check);
3. all edge costs (information objective) are computed in one batched metric call (cached
   across slices by the edge's coordinates);
4. ``scipy.sparse.csgraph.dijkstra`` finds the cheapest start-goal path.

The roadmap grows in slices (time or milestone count); the query runs after each slice so
that the best cost over time is recorded.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import ompl.base as ob
import ompl.geometric as og
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

__all__ = ["RoadmapRun", "run_prmstar", "roadmap_query"]


@dataclass(frozen=True)
class RoadmapRun:
    """Outcome of :func:`run_prmstar`.

    ``path`` is ``(W, D)`` coords of the best start-goal path (empty if none); ``trace`` is
    ``(T, 3)``: elapsed s, milestones, best cost (inf before the first solution).
    """

    exact: bool
    path: np.ndarray
    cost: float
    iterations: int
    elapsed: float
    trace: np.ndarray
    milestones: int
    edges: int
    stopped_by: str


def _extract(prm, si, read):
    pd = ob.PlannerData(si)
    prm.getPlannerData(pd)
    n = pd.numVertices()
    coords = np.array([read(pd.getVertex(i).getState()) for i in range(n)], dtype=np.float64)
    ii, jj = [], []
    for i in range(n):
        for j in pd.getEdges(i):
            if i < j:
                ii.append(i)
                jj.append(j)
    return coords.reshape(n, -1), np.asarray(ii, dtype=np.int64), np.asarray(jj, dtype=np.int64)


def _k_prmstar(n, dim):
    return max(1, int(math.ceil(math.e * (1.0 + 1.0 / dim) * math.log(max(n, 2)))))


def roadmap_query(coords, ii, jj, start, goal, space, validity, evaluator, cache):
    """Cheapest start-goal path on a roadmap.

    Parameters
    ----------
    coords : (V, D) milestone coords; ii, jj : (E,) edge endpoints (undirected)
    start, goal : (D,) coords
    space, validity, evaluator : the planning space adapter, :class:`planner.sampling.validity.Validity`,
        :class:`planner.sampling.objective.EdgeEvaluator`
    cache : dict mapping ``(coords tuple, coords tuple)`` -> edge cost (updated in place)

    Returns
    -------
    path : (W, D) coords (empty if start and goal are not connected), cost : float
    """
    V = len(coords)
    nodes = np.vstack([coords.reshape(V, -1), start[None], goal[None]]) if V else np.vstack([start, goal])
    s_idx, g_idx = len(nodes) - 2, len(nodes) - 1
    ei, ej = [ii], [jj]
    if V:
        k = min(V, _k_prmstar(V, space.dim))
        for q_idx, q in ((s_idx, start), (g_idx, goal)):
            d = np.linalg.norm(coords[:, :3] - q[None, :3], axis=1) + 0.5 * space.angle_many(coords, q[None])
            near = np.argsort(d, kind="stable")[:k]
            ok = validity.motions_valid(np.repeat(q[None], len(near), 0), coords[near])
            ei.append(np.full(int(ok.sum()), q_idx, dtype=np.int64))
            ej.append(near[ok].astype(np.int64))
    if validity.motions_valid(start[None], goal[None])[0]:
        ei.append(np.array([s_idx]))
        ej.append(np.array([g_idx]))
    ei = np.concatenate(ei).astype(np.int64)
    ej = np.concatenate(ej).astype(np.int64)
    if len(ei) == 0:
        return np.zeros((0, nodes.shape[1])), math.inf
    keys = [(tuple(nodes[a]), tuple(nodes[b])) for a, b in zip(ei.tolist(), ej.tolist())]
    missing = [n for n, key in enumerate(keys) if key not in cache]
    if missing:
        m = np.asarray(missing)
        costs = evaluator.edge_costs(nodes[ei[m]], nodes[ej[m]]).cost
        for n, c in zip(missing, costs.tolist()):
            cache[keys[n]] = c
    w = np.array([cache[key] for key in keys], dtype=np.float64)
    # csgraph treats explicit zeros as missing edges: keep a tiny positive weight.
    w = np.maximum(w, 1e-12)
    N = len(nodes)
    G = coo_matrix((w, (ei, ej)), shape=(N, N)).tocsr()
    dist, pred = dijkstra(G, directed=False, indices=s_idx, return_predecessors=True)
    if not np.isfinite(dist[g_idx]):
        return np.zeros((0, nodes.shape[1])), math.inf
    order = [g_idx]
    while order[-1] != s_idx:
        order.append(int(pred[order[-1]]))
    return nodes[order[::-1]], float(dist[g_idx])


def run_prmstar(si, pdef, space, validity, evaluator, read, start, goal, time_limit, max_iterations=None,
                on_progress=None, slice_s=0.1):
    """Grow a PRM* roadmap and query it with the information objective.

    ``pdef`` must hold start and goal (OMPL's setup needs them) and should carry a C++
    objective (path length): the information costs are computed here, not by OMPL.
    ``max_iterations`` limits the number of milestones (reproducible with a fixed seed).
    """
    from planner.sampling.planners import Progress  # local: avoid an import cycle at module load

    prm = og.PRMstar(si)
    prm.setProblemDefinition(pdef)
    prm.setup()
    t0 = time.perf_counter()
    trace = []
    cache = {}
    best_path = np.zeros((0, space.dim))
    best_cost = math.inf
    stopped_by = "time_limit"
    # With an iteration limit the slices end at milestone counts (reproducible); otherwise
    # at times.
    state = {"slice_end": 0.0, "target": 0}

    def slice_done():
        t = time.perf_counter() - t0
        if t >= time_limit:
            return True
        if max_iterations is not None:
            return prm.milestoneCount() >= state["target"]
        return t >= state["slice_end"]

    ptc = ob.PlannerTerminationCondition(slice_done)
    grow = True
    while True:
        t = time.perf_counter() - t0
        if t >= time_limit:
            stopped_by = "time_limit"
            break
        if max_iterations is not None and prm.milestoneCount() >= max_iterations:
            stopped_by = "max_iterations"
            break
        # slices lengthen with elapsed time so that queries stay a small share of the work;
        # growth stops early enough to leave time for the query that follows it
        reserve = state.get("query_s", 0.0) * 1.5
        if t + reserve >= time_limit and trace:
            stopped_by = "time_limit"
            break
        state["slice_end"] = min(time_limit - reserve, t + max(slice_s, 0.5 * t))
        m = prm.milestoneCount()
        if max_iterations is not None:
            state["target"] = min(max_iterations, m + max(50, m // 2))
        if grow or prm.milestoneCount() < 2:
            prm.growRoadmapPtc(ptc)
        else:
            prm.expandRoadmapPtc(ptc)
        grow = not grow
        tq = time.perf_counter()
        coords, ii, jj = _extract(prm, si, read)
        path, cost = roadmap_query(coords, ii, jj, start, goal, space, validity, evaluator, cache)
        state["query_s"] = time.perf_counter() - tq
        if cost < best_cost:
            best_cost, best_path = cost, path
        p = Progress(time.perf_counter() - t0, int(prm.milestoneCount()), best_cost)
        trace.append((p.elapsed, p.iterations, p.best_cost))
        if on_progress is not None:
            on_progress(p)
    if time_limit > 0 and not trace:
        trace.append((time.perf_counter() - t0, int(prm.milestoneCount()), best_cost))
    elapsed = time.perf_counter() - t0
    return RoadmapRun(
        exact=bool(np.isfinite(best_cost)),
        path=best_path,
        cost=best_cost,
        iterations=int(prm.milestoneCount()),
        elapsed=elapsed,
        trace=np.asarray(trace, dtype=np.float64).reshape(-1, 3),
        milestones=int(prm.milestoneCount()),
        edges=int(prm.edgeCount()),
        stopped_by=stopped_by,
    )
