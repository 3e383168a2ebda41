"""Planner registry and the sliced, iteration-limited driver of OMPL's tree planners.

OMPL's ``solve`` is driven by a :class:`ompl.base.PlannerTerminationCondition` built from a
Python function that OMPL evaluates **in the calling thread** once per planner iteration
(no ``period`` argument: a periodic condition would evaluate on a helper thread). That
function enforces the time limit and ``max_iterations`` (OMPL's own ``numIterations()``
where the planner has it, else the number of evaluations), and samples the best cost over
time for the progress callback and the cost trace. Sampling only reads planner state, so a
run with an iteration limit is reproducible for a fixed seed.

PRM* is not driven by ``solve`` (its roadmap thread calls back into Python and deadlocks):
see :mod:`planner.sampling.roadmap`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import ompl.base as ob
import ompl.geometric as og

__all__ = ["PlannerEntry", "PLANNERS", "get_planner", "TreeRun", "run_tree_planner", "Progress", "REWIRINGS",
           "DEFAULT_REWIRING", "DEFAULT_REWIRE_FACTOR", "rewiring_of", "configure_rewiring"]


@dataclass(frozen=True)
class PlannerEntry:
    """A planner of the registry.

    Attributes
    ----------
    name : str
    factory : callable ``SpaceInformation -> ompl planner`` (None for the roadmap planner)
    optimizing : bool
        Whether the planner optimizes the objective (RRTConnect only finds a feasible path).
    kind : str
        ``"tree"`` (driven by ``solve``) or ``"roadmap"`` (PRM*, driven by
        :func:`planner.sampling.roadmap.run_prmstar`).
    needs_length_weight : bool
        Informed samplers need the cost to bound the path length (``length_weight > 0``).
    description : str
    rewires : bool
        Whether ``planner.rewiring`` / ``planner.rewire_factor`` apply (OMPL's ``RRTstar`` and
        its subclasses: ``setKNearest``, ``setRewireFactor``).
    """

    name: str
    factory: Callable | None
    optimizing: bool
    kind: str
    needs_length_weight: bool
    description: str
    rewires: bool = False


#: Planners by the scenario's ``planner.name``.
PLANNERS = {
    "rrtstar": PlannerEntry("rrtstar", og.RRTstar, True, "tree", False, "RRT* (asymptotically optimal tree)", True),
    "informed_rrtstar": PlannerEntry(
        "informed_rrtstar", og.InformedRRTstar, True, "tree", True, "Informed RRT* (informed sampling + pruning)", True
    ),
    "bitstar": PlannerEntry("bitstar", og.BITstar, True, "tree", True, "BIT* (batch informed trees)"),
    "rrtconnect": PlannerEntry("rrtconnect", og.RRTConnect, False, "tree", False, "RRTConnect (feasibility only)"),
    "prmstar": PlannerEntry(
        "prmstar", None, True, "roadmap", False, "PRM* roadmap (grown by OMPL) + information-cost Dijkstra"
    ),
}


#: How RRT* chooses the states a new state is connected and rewired against (``planner.rewiring``):
#: ``radius``: those within OMPL's RRT* ball, of radius
#: ``rewire_factor * (2 (1 + 1/d) measure / unit ball)^(1/d) * (ln n / n)^(1/d)`` (OMPL's
#: ``setKNearest(false)``); ``k_nearest``: the ``k = rewire_factor * 2^(d+1) e (1 + 1/d) ln n``
#: nearest (OMPL's default; about 120 ln n in ``xyz_yaw``, nearly the whole tree by a thousand
#: states).
REWIRINGS = ("radius", "k_nearest")

#: ``planner.rewiring`` when the scenario leaves it null (for the planners that rewire): the radius
#: ball, about 44 edge costs per iteration in the room example instead of about 360 at 1,500
#: iterations, for the same distribution of final costs as k-nearest's at the same iteration count
#: (benchmarks/rrt_throughput.py).
DEFAULT_REWIRING = "radius"

#: ``planner.rewire_factor`` when null, per rewiring: 2.0 for the radius (OMPL's 1.1 leaves about 7
#: neighbours in the room and plans 5-18 % dearer at 1,500 iterations, 1.5 about 20 and 3.5 % dearer;
#: 2.0 about 44, median cost within 0.3 %), OMPL's own 1.1 for k-nearest (the plans before exactly).
DEFAULT_REWIRE_FACTOR = {"radius": 2.0, "k_nearest": 1.1}


def rewiring_of(spec, rewiring, rewire_factor):
    """``(rewiring, rewire_factor)`` the planner ``spec`` (a :class:`PlannerEntry`) runs with:
    the scenario's values with nulls resolved (:data:`DEFAULT_REWIRING`,
    :data:`DEFAULT_REWIRE_FACTOR`), or ``(None, None)`` for a planner that does not rewire."""
    if not spec.rewires:
        return None, None
    rewiring = DEFAULT_REWIRING if rewiring is None else rewiring
    factor = DEFAULT_REWIRE_FACTOR[rewiring] if rewire_factor is None else float(rewire_factor)
    return rewiring, factor


def configure_rewiring(planner, rewiring, rewire_factor):
    """Set an OMPL RRT* planner's rewiring (``setKNearest``) and rewire factor; returns what the
    planner reports back (``getKNearest``, ``getRewireFactor``) as ``(rewiring, factor)``."""
    planner.setKNearest(rewiring == "k_nearest")
    planner.setRewireFactor(float(rewire_factor))
    return ("k_nearest" if planner.getKNearest() else "radius"), float(planner.getRewireFactor())


def get_planner(name):
    try:
        return PLANNERS[name]
    except KeyError:
        raise ValueError(f"planner.name: unknown planner {name!r}; choose from {sorted(PLANNERS)}") from None


@dataclass(frozen=True)
class Progress:
    """One progress sample: ``elapsed`` s, ``iterations``, ``best_cost`` (inf = none yet)."""

    elapsed: float
    iterations: int
    best_cost: float


@dataclass(frozen=True)
class TreeRun:
    """Outcome of :func:`run_tree_planner`.

    ``status`` is OMPL's status string; ``trace`` is ``(T, 3)``: elapsed s, iterations, best
    cost (user units, inf before the first solution).
    """

    status: str
    exact: bool
    approximate: bool
    iterations: int
    elapsed: float
    trace: np.ndarray
    stopped_by: str


def run_tree_planner(planner, pdef, time_limit, max_iterations=None, cost_scale=1.0, on_progress=None,
                     trace_interval=0.05):
    """Run ``planner.solve`` until ``time_limit`` (s) or ``max_iterations``.

    Parameters
    ----------
    planner : an OMPL planner whose problem definition is ``pdef`` and that is set up
    pdef : ompl.base.ProblemDefinition
    time_limit : float >= 0, s
    max_iterations : int > 0 or None
    cost_scale : float
        Multiplies OMPL's best cost into user units (see ``InformationObjective.cost_scale``).
    on_progress : callable ``Progress -> None`` or None, called every ``trace_interval`` s.
    """
    has_iter = hasattr(planner, "numIterations")
    has_best = hasattr(planner, "bestCost")
    t0 = time.perf_counter()
    state = {"calls": 0, "next": 0.0, "by": "planner"}
    trace = []

    def best():
        if has_best:
            return float(planner.bestCost().value()) * cost_scale
        return 0.0 if pdef.hasExactSolution() else math.inf

    def sample(t, it):
        p = Progress(t, int(it), best())
        trace.append((p.elapsed, p.iterations, p.best_cost))
        if on_progress is not None:
            on_progress(p)

    def terminate():
        state["calls"] += 1
        it = planner.numIterations() if has_iter else state["calls"] - 1
        t = time.perf_counter() - t0
        if t >= state["next"]:
            sample(t, it)
            state["next"] = t + trace_interval
        if max_iterations is not None and it >= max_iterations:
            state["by"] = "max_iterations"
            return True
        if t >= time_limit:
            state["by"] = "time_limit"
            return True
        return False

    if time_limit <= 0:
        status_str, exact, approx = "Timeout", False, False
        state["by"] = "time_limit"
    else:
        status = planner.solve(ob.PlannerTerminationCondition(terminate))
        status_str = status.asString()
        kind = status.getStatus()
        exact = kind == ob.PlannerStatus.PlannerStatusType.EXACT_SOLUTION
        approx = kind == ob.PlannerStatus.PlannerStatusType.APPROXIMATE_SOLUTION
    elapsed = time.perf_counter() - t0
    it = planner.numIterations() if has_iter else max(state["calls"] - 1, 0)
    trace.append((elapsed, int(it), best()))
    return TreeRun(status_str, bool(exact), bool(approx), int(it), elapsed, np.asarray(trace, dtype=np.float64),
                   state["by"])
