"""Information-aware edge costs and the OMPL optimization objective built on them.

The cost of a motion (an OMPL edge) between body poses ``a`` and ``b`` is::

    cost(a, b) = length_weight * L  +  information_weight * integral_0^L  shaping(m(s)) ds

with ``L`` the translational length of the edge (m) and ``m(s)`` the information metric of
the camera pose at arclength ``s``. The integral uses the trapezoid rule on the edge sampled
at the validity resolution: all ``n + 1`` samples of one edge go to the metric in **one**
batched call, and :meth:`EdgeEvaluator.edge_costs` evaluates many edges in one call.

The metric is an abstract batched callable ``metric_fn(positions (N, 3) m, R_world_cam
(N, 3, 3)) -> (N,)``, so the same objective is backed by the information field or by the
exact point cloud (see :mod:`planner.sampling.backends`).

Why not ``StateCostIntegralObjective``: with these nanobind bindings a Python override of its
``stateCost`` is ignored when OMPL calls from C++, so the objective silently becomes path
length. :class:`InformationObjective` subclasses ``OptimizationObjective`` and integrates in
its own ``motionCost``.
"""

from __future__ import annotations

import collections
import functools
import math
import time
from dataclasses import dataclass

import numpy as np
import ompl.base as ob

from field.metrics import METRICS as FIELD_METRICS

from . import _kernels
from ._kernels import SHAPING_INVERSE, SHAPING_THRESHOLD, threshold_cost

__all__ = [
    "METRICS",
    "ThresholdShaping",
    "InverseShaping",
    "SHAPINGS",
    "make_shaping",
    "EdgeEvaluator",
    "EdgeCosts",
    "InformationObjective",
]


#: Metrics by the scenario's ``objective.metric`` name: the field's registry (one vocabulary).
METRICS = FIELD_METRICS


def get_metric(name):
    """The :class:`field.metrics.Metric` ``name``; ``ValueError`` naming ``objective.metric`` if unknown."""
    try:
        return METRICS[name]
    except (KeyError, TypeError):
        raise ValueError(f"objective.metric: unknown metric {name!r}; choose from {sorted(METRICS)}") from None


#: ``functools.lru_cache``'s statistics, for an objective without a cache.
CacheInfo = collections.namedtuple("CacheInfo", "hits misses maxsize currsize")

#: Edge-cost cache entries of the general (non-fused) path when ``cache_size`` is None.
DEFAULT_CACHE_SIZE = 200_000

#: Largest shaped deficit (dimensionless): keeps -inf log-determinants finite.
THRESHOLD_CAP = 10.0


@dataclass(frozen=True)
class ThresholdShaping:
    """The reference's threshold potential: ``0`` above ``threshold``, quadratic below.

    ``cost(m) = min(max(threshold - m, 0) / scale, 10) ** 2`` (dimensionless), with
    ``scale = |threshold|`` (or 1 when the threshold is 0), so that a pose with no
    information (``m = 0``) costs 1 per metre for a positive threshold. The cap keeps
    ``-inf`` log-determinants finite.
    """

    threshold: float

    def __post_init__(self):
        if not math.isfinite(self.threshold):
            raise ValueError(f"objective.threshold: must be finite, got {self.threshold!r}")

    @property
    def scale(self):
        return abs(self.threshold) if self.threshold != 0.0 else 1.0

    def fused_params(self):
        """``(code, threshold, scale, cap, eps)`` for the fused edge-cost kernels."""
        return (SHAPING_THRESHOLD, self.threshold, self.scale, THRESHOLD_CAP, 0.0)

    def __call__(self, m):
        # NaN (no information / outside) and -inf cost the cap
        m = np.asarray(m, dtype=np.float64)
        return threshold_cost(m.reshape(-1), self.threshold, self.scale, THRESHOLD_CAP).reshape(m.shape)


@dataclass(frozen=True)
class InverseShaping:
    """Smooth inverse: ``cost(m) = 1 / (max(m, 0) + eps)`` (units 1 / metric)."""

    eps: float = 1e-6

    def __post_init__(self):
        if not (math.isfinite(self.eps) and self.eps > 0.0):
            raise ValueError(f"objective.eps: must be a finite number > 0, got {self.eps!r}")

    def fused_params(self):
        """``(code, threshold, scale, cap, eps)`` for the fused edge-cost kernels."""
        return (SHAPING_INVERSE, 0.0, 1.0, 0.0, self.eps)

    def __call__(self, m):
        # fmax maps NaN and negative values to 0
        return 1.0 / (np.fmax(m, 0.0) + self.eps)


#: Shapings by the scenario's ``objective.shaping`` name: ``builder(threshold, eps)``.
SHAPINGS = {
    "threshold": lambda threshold, eps: ThresholdShaping(float(threshold)),
    "inverse": lambda threshold, eps: InverseShaping(float(eps)),
}


def make_shaping(name, metric, threshold=None, eps=1e-6):
    """Build the shaping ``name`` for ``metric`` (a :data:`METRICS` key)."""
    spec = get_metric(metric)
    try:
        builder = SHAPINGS[name]
    except KeyError:
        raise ValueError(f"objective.shaping: unknown shaping {name!r}; choose from {sorted(SHAPINGS)}") from None
    if name == "threshold" and threshold is None:
        raise ValueError("objective.threshold: the threshold shaping needs a threshold value")
    if name == "inverse" and not spec.nonnegative:
        raise ValueError(
            f"objective.shaping: 'inverse' needs a non-negative metric, {metric!r} is not; use 'threshold'"
        )
    return builder(threshold, eps)


@dataclass(frozen=True)
class EdgeCosts:
    """Costs of ``E`` edges: ``length`` (E,) m, ``information`` (E,) the shaped integral
    (m x shaping units), ``cost`` (E,) the weighted sum, ``min_metric`` (E,) the smallest
    metric sampled on each edge."""

    length: np.ndarray
    information: np.ndarray
    cost: np.ndarray
    min_metric: np.ndarray


class EdgeEvaluator:
    """Batched edge costs over an abstract metric.

    Parameters
    ----------
    space : planner.sampling.spaces adapter (``SE3Space`` / ``XYZYawSpace``)
    metric_fn : callable ``(positions (N, 3), R_world_cam (N, 3, 3)) -> (N,)`` or None
        None is allowed when ``information_weight == 0``.
    shaping : callable ``(N,) metric -> (N,) cost`` (:data:`SHAPINGS`)
    length_weight, information_weight : float >= 0
    step_m : float > 0
        Longest sampled translation (m) along an edge.
    step_rad : float > 0
        Longest sampled rotation (rad) along an edge.
    """

    def __init__(self, space, metric_fn, shaping, length_weight, information_weight, step_m, step_rad):
        if not (length_weight >= 0 and information_weight >= 0 and length_weight + information_weight > 0):
            raise ValueError(
                "objective: length_weight and information_weight must be >= 0 and not both 0, "
                f"got {length_weight!r}, {information_weight!r}"
            )
        if information_weight > 0 and metric_fn is None:
            raise ValueError("objective: information_weight > 0 needs a metric backend")
        self.space = space
        self.metric_fn = metric_fn
        self.shaping = shaping
        self.length_weight = float(length_weight)
        self.information_weight = float(information_weight)
        self.step_m = float(step_m)
        self.step_rad = float(step_rad)
        self.reset_counters()
        self._fused = self.fused_kernel()

    def reset_counters(self):
        """Zero ``metric_calls``, ``metric_samples`` and ``metric_time`` (s, time inside the
        metric backend on the :meth:`edge_cost` general path)."""
        self.metric_calls = 0
        self.metric_samples = 0
        self.metric_time = 0.0

    # -- one call per edge: poses, metric, shaping and trapezoid fused in numba ---------------
    def fused_kernel(self, cost_scale=1.0):
        """``(kernel, cfg, data)`` with ``kernel(ka, kb, cfg, data) == edge_cost(ka, kb) / cost_scale``
        (coords tuples), or None when this evaluator has no fused form.

        The fused form exists when the space has one (``xyz_yaw``, ``se3``), the metric
        backend is a field (its ``metric_fn.point_query``, see
        :meth:`field.InformationField.point_query`) and the shaping has ``fused_params``
        (threshold, inverse). The point-cloud backend and the orientation-table spaces take the
        general path. Same values as the general path (tested).
        """
        kernel = getattr(self.space, "fused_edge_cost", None)
        query = getattr(self.metric_fn, "point_query", None)
        params = getattr(self.shaping, "fused_params", None)
        if kernel is None or query is None or params is None or self.information_weight == 0.0:
            return None
        head = np.zeros(_kernels.CFG_SIZE)
        code, threshold, scale, cap, eps = params()
        head[: _kernels.CFG_COST_SCALE + 1] = (self.length_weight, self.information_weight, self.step_m,
                                               self.step_rad, code, threshold, scale, cap, eps, cost_scale)
        head[_kernels.CFG_AXIS : _kernels.CFG_AXIS + 3] = self.space.R_body_cam[:, 2]
        cfg = np.concatenate([head, query.spec])
        return _kernels.edge_cost_kernel(kernel, query.spec), cfg, query.data

    # -- segmentation -------------------------------------------------------------------
    def segment_counts(self, ca, cb):
        """Segments ``(E,) int >= 1`` of each motion at the validity resolution."""
        return self.space.segment_counts(ca, cb, self.step_m, self.step_rad)

    def metric(self, coords):
        """Metric ``(N,)`` at coords rows ``(N, D)`` (one batched backend call)."""
        p, R = self.space.poses(coords)
        self.metric_calls += 1
        self.metric_samples += len(p)
        m = np.asarray(self.metric_fn(p, R), dtype=np.float64)
        return m

    # -- batched edges ------------------------------------------------------------------
    def edge_costs(self, ca, cb):
        """:class:`EdgeCosts` of the edges ``ca[e] -> cb[e]`` (``(E, D)`` each), one metric call."""
        ca = np.atleast_2d(np.asarray(ca, dtype=np.float64))
        cb = np.atleast_2d(np.asarray(cb, dtype=np.float64))
        E = len(ca)
        length = np.linalg.norm(cb[:, :3] - ca[:, :3], axis=1)
        if E == 0:
            z = np.zeros(0)
            return EdgeCosts(z, z, z, z)
        if self.information_weight == 0.0 or self.metric_fn is None:
            info = np.zeros(E)
            mmin = np.full(E, np.nan)
        else:
            counts = self.segment_counts(ca, cb)
            coords, _ = self.space.interpolate_many(ca, cb, counts)
            m = self.metric(coords)
            c = self.shaping(m)
            ns = counts + 1
            start = np.cumsum(ns) - ns
            # trapezoid: sum of the samples minus half of both ends, times the segment length
            total = np.add.reduceat(c, start)
            ends = 0.5 * (c[start] + c[start + ns - 1])
            info = (total - ends) * (length / counts)
            mmin = np.minimum.reduceat(np.nan_to_num(m, nan=-np.inf), start)
        cost = self.length_weight * length + self.information_weight * info
        return EdgeCosts(length, info, cost, mmin)

    # -- one edge, thin and fast (OMPL callback path) ----------------------------------------
    def edge_cost(self, ka, kb):
        """Cost (float) of one edge between coordinate tuples ``ka``, ``kb``.

        Same value as :meth:`edge_costs` on that edge (tested); the thin path OMPL's
        ``motionCost`` takes: one fused numba call (:meth:`fused_kernel`) where there is one,
        else one numba call for the poses and one metric call. The fused call counts in
        ``metric_calls`` but not in ``metric_samples``.
        """
        if self._fused is not None:
            kernel, cfg, data = self._fused
            self.metric_calls += 1
            return kernel(tuple(ka), tuple(kb), cfg, data)
        length = math.dist(ka[:3], kb[:3])
        cost = self.length_weight * length
        if self.information_weight == 0.0 or length == 0.0:
            return cost
        n = max(1, math.ceil(length / self.step_m), math.ceil(self.space.angle_scalar(ka, kb) / self.step_rad))
        p, R = self.space.edge_poses(np.array(ka), np.array(kb), n)
        self.metric_calls += 1
        self.metric_samples += n + 1
        t0 = time.perf_counter()
        m = self.metric_fn(p, R)
        self.metric_time += time.perf_counter() - t0
        c = self.shaping(m)
        info = (float(c.sum()) - 0.5 * float(c[0] + c[-1])) * (length / n)
        return cost + self.information_weight * info


_Cost = ob.Cost


def compiled_entry(kernel, args):
    """The compiled entry point of the numba dispatcher ``kernel`` for arguments like ``args``
    (compiled, or loaded from numba's cache, by one call with them now): the machine code the
    dispatcher runs for them, without its argument typing on every call (about 0.3 us of an
    edge cost's 1 us). ``kernel`` itself where numba offers no such entry (not a dispatcher,
    another numba). The entry accepts only arguments of the types of ``args``.
    """
    kernel(*args)
    try:
        sig = tuple(kernel.typeof_pyval(a) for a in args)
        return kernel.overloads[sig].entry_point
    except (AttributeError, KeyError, TypeError):
        return kernel


class InformationObjective(ob.OptimizationObjective):
    """OMPL objective whose ``motionCost`` is :meth:`EdgeEvaluator.edge_cost`.

    OMPL sees the cost divided by ``length_weight`` (when > 0), so that it is always at least
    the translational length: the ``motionCostHeuristic`` (straight-line distance) is then
    admissible and informed samplers prune correctly. :attr:`cost_scale` converts back.
    Edge costs are memoized (LRU, keyed on the unordered pair of coordinate tuples: the cost
    is symmetric) on the general path; the fused field path (:meth:`EdgeEvaluator.fused_kernel`)
    evaluates every call unless ``cache_size`` asks for a cache. Either way the pair is put in
    one order first, so ``cost(a, b) == cost(b, a)`` exactly.

    Parameters
    ----------
    si : ompl.base.SpaceInformation
    evaluator : EdgeEvaluator
    read : callable ``state -> tuple`` (the space adapter's ``read``)
    cache_size : int or None
        LRU entries; None = :data:`DEFAULT_CACHE_SIZE` on the general path, 0 on the fused path.
    direct : bool
        On the fused path without a cache, call the kernel's compiled entry point
        (:func:`compiled_entry`) from ``motionCost`` itself: the same machine code and the same
        costs without numba's argument typing and the wrapper's extra Python call on every
        edge. False: through the dispatcher (the path before; the throughput benchmark's
        reference).
    """

    def __init__(self, si, evaluator, read, cache_size=None, direct=True):
        super().__init__(si)
        self.evaluator = evaluator
        self.read = read
        lw = evaluator.length_weight
        self.cost_scale = lw if lw > 0 else 1.0
        self._heuristic_weight = 1.0 if lw > 0 else 0.0
        scale = self.cost_scale
        fused = evaluator.fused_kernel(scale)
        if fused is not None:
            kernel, cfg, data = fused

            def _cost(ka, kb):
                return kernel(ka, kb, cfg, data)
        else:
            edge_cost = evaluator.edge_cost

            def _cost(ka, kb):
                return edge_cost(ka, kb) / scale

        if cache_size is None:
            cache_size = 0 if fused is not None else DEFAULT_CACHE_SIZE
        self.fused = fused is not None
        self._cached = cache_size > 0
        self._cost = functools.lru_cache(maxsize=cache_size)(_cost) if self._cached else _cost
        self.calls = 0
        self._direct = bool(direct) and fused is not None and not self._cached
        if self._direct:
            zero = (0.0,) * evaluator.space.dim
            self._entry = compiled_entry(kernel, (zero, zero, cfg, data))
            self._cfg, self._data = cfg, data

    def stateCost(self, s):  # noqa: N802 (OMPL name)
        return ob.Cost(0.0)

    def motionCost(self, s1, s2):  # noqa: N802
        # the hot callback (hundreds of calls per RRT* iteration): locals, one kernel call
        self.calls += 1
        read = self.read
        ka = read(s1)
        kb = read(s2)
        if kb < ka:
            ka, kb = kb, ka
        if self._direct:
            return _Cost(self._entry(ka, kb, self._cfg, self._data))
        return _Cost(self._cost(ka, kb))

    def motionCostHeuristic(self, s1, s2):  # noqa: N802
        if self._heuristic_weight == 0.0:
            return ob.Cost(0.0)
        a = self.read(s1)
        b = self.read(s2)
        return ob.Cost(math.dist(a[:3], b[:3]))

    def cache_info(self):
        """``hits``, ``misses`` (evaluations), ``maxsize``, ``currsize`` of the edge-cost cache."""
        if self._cached:
            return self._cost.cache_info()
        return CacheInfo(0, self.calls, 0, 0)
