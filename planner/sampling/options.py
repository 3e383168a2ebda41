"""The OMPL planner's options and the scenario sections that fill them.

- :class:`PlanOptions`: the options of :func:`planner.sampling.core.plan_problem` (validated
  when constructed: the entry point of a Python caller).
- :class:`PlannerSpec` (``planner:``) and :class:`ObjectiveSpec` (``objective:``): the YAML
  sections (validated when parsed, :mod:`scenes.schema`), their ``choices`` the registries that
  implement them (:data:`PLANNERS`, :data:`SPACES`, :data:`METRICS`, :data:`SHAPINGS`,
  :data:`BACKENDS`).
- :func:`options_from_sections`: the sections' values copied into :class:`PlanOptions` field
  by field (each key fills the option of its name; :data:`OPTION_OF_KEY` names the others).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from field.field import INTERPOLATIONS
from field.limits import MAX_THRESHOLD
from field.metrics import DEFAULT_METRIC
from scenes.errors import ScenarioError
from scenes.schema import check_value
from scenes.schema import spec_field as _f

from ..limits import MAX_EDGE_SAMPLES, MAX_REWIRE_FACTOR
from .backends import BACKENDS
from .objective import METRICS, SHAPINGS
from .planners import PLANNERS, REWIRINGS, get_planner
from .spaces import SPACES

__all__ = ["PlanOptions", "OVERRIDE_KEYS", "PlannerSpec", "ObjectiveSpec", "OPTION_OF_KEY", "options_from_sections",
           "weights_problem"]


def rewiring_problem(planner, rewiring, rewire_factor):
    """The rule across ``planner.name`` and the rewiring keys (one definition for the YAML
    section and :class:`PlanOptions`): ``(key, reason)`` for a rewiring value given to a planner
    that does not rewire, or ``()``."""
    spec = PLANNERS.get(planner)
    if spec is None or spec.rewires:
        return ()
    for key, value in (("rewiring", rewiring), ("rewire_factor", rewire_factor)):
        if value is not None:
            rewiring_planners = sorted(n for n, p in PLANNERS.items() if p.rewires)
            return key, (f"applies to the planners {rewiring_planners} only, got {value!r} with planner "
                         f"{planner!r}; leave it null")
    return ()


def weights_problem(information_weight, length_weight):
    """The objective's rule across its weights (one definition for the YAML section and
    :class:`PlanOptions`): the reason they are refused, or "" (a cost needs one of them > 0)."""
    if information_weight == 0 and length_weight == 0:
        return "information_weight and length_weight cannot both be 0"
    return ""


@dataclass(frozen=True)
class PlannerSpec:
    """The sampling-based planner (``planner:``); fills :class:`PlanOptions` (``name`` its
    ``planner``, ``seed`` resolved against the top-level seed)."""

    name: str = _f("rrtstar", kind="str", choices=PLANNERS, doc="OMPL planner.")
    space: str = _f("xyz_yaw", kind="str", choices=SPACES,
                    doc="State space: `se3` (position + quaternion), `xyz_yaw` (position + yaw), "
                        "`xyz_best_yaw` (position; yaw = the field's best yaw there, start/goal yaw ignored) or "
                        "`xyz_best_view` (position; free-rotating camera along the field's best view).")
    time_limit: float = _f(5.0, kind="float", ge=0.0, le=86400.0, unit="s",
                           doc="Planning time budget; 0: the planner does not run (an unsolved result that says so).")
    max_iterations: int | None = _f(None, kind="int", nullable=True, gt=0,
                                              doc="Stop after this many iterations; null = time limit only.")
    seed: int | None = _f(None, kind="int", nullable=True, ge=0, doc="Planner seed; null = top-level seed.")
    validity_resolution: float = _f(0.01, kind="float", gt=0.0, le=1.0,
                                    doc="Fraction of the space extent between motion checks (OMPL's longest "
                                        "valid segment fraction).")
    range: float | None = _f(None, kind="float", nullable=True, gt=0.0, unit="m",
                                       doc="Planner step (OMPL range); null = OMPL default.")
    simplify: bool = _f(False, kind="bool", doc="Information-aware shortcutting of the solution.")
    reorient: bool = _f(True, kind="bool",
                        doc="Max-min reorientation of the solution's headings (positions kept; only with "
                            "information_weight > 0 and the `xyz_yaw` / `se3` spaces).")
    min_information: float | None = _f(
        None, kind="float", nullable=True, ge=-MAX_THRESHOLD, le=MAX_THRESHOLD,
        doc="States whose information metric is below this are invalid; null = no such test.")
    rewiring: str | None = _f(
        None, kind="str", nullable=True, choices=REWIRINGS,
        doc="The states RRT* (`rrtstar`, `informed_rrtstar`) connects and rewires a new state against: "
            "`radius` (those within OMPL's shrinking RRT* radius) or `k_nearest` (OMPL's default, k about "
            "120 ln n in `xyz_yaw`: several times fewer iterations per second); null = `radius`. Must be null "
            "for the other planners.")
    rewire_factor: float | None = _f(
        None, kind="float", nullable=True, gt=0.0, le=MAX_REWIRE_FACTOR,
        doc="Multiplier of the RRT* rewiring radius (or k); null = 2.0 with `radius`, OMPL's 1.1 with "
            "`k_nearest`. Must be null for the planners other than `rrtstar`, `informed_rrtstar`.")

    def _check(self, path, raw):
        reason = rewiring_problem(self.name, self.rewiring, self.rewire_factor)
        if reason:
            raise ScenarioError(f"{path}.{reason[0]}", reason[1])


@dataclass(frozen=True)
class ObjectiveSpec:
    """The optimization objective (``objective:``); fills :class:`PlanOptions` key by key."""

    information_weight: float = _f(1.0, kind="float", ge=0.0, doc="Weight of the information cost (0 = length only).")
    length_weight: float = _f(1.0, kind="float", ge=0.0, doc="Weight of the path length (per m).")
    metric: str = _f(DEFAULT_METRIC, kind="str", choices=METRICS,
                     doc="Information metric (see the README's metrics table); must be answered by field.kernel.")
    shaping: str = _f("threshold", kind="str", choices=SHAPINGS,
                      doc="`threshold`: cost 0 above `threshold`, quadratic below; `inverse`: 1 / (metric + eps).")
    threshold: float | None = _f(None, kind="float", nullable=True, ge=-MAX_THRESHOLD, le=MAX_THRESHOLD,
                                           doc="Metric value of the threshold shaping; null = planner default. "
                                               "|threshold| <= 1e250, and the planner refuses one that no sampled "
                                               "pose's metric crosses (the plan would be length only).")
    eps: float = _f(1e-6, kind="float", gt=0.0, doc="Regularizer of the inverse shaping.")
    backend: str = _f("field", kind="str", choices=BACKENDS,
                      doc="Information from the `field` or from the exact landmark `pointcloud`.")
    occlusion: bool = _f(True, kind="bool", doc="Drop occluded landmarks (pointcloud backend only).")

    def _check(self, path, raw):
        reason = weights_problem(self.information_weight, self.length_weight)
        if reason:
            raise ScenarioError(f"{path}.length_weight", reason)


@dataclass(frozen=True)
class PlanOptions:
    """Planning options: the scenario's ``planner`` and ``objective`` sections
    (:class:`PlannerSpec`, :class:`ObjectiveSpec`, field by field: :func:`options_from_sections`)
    plus the options a scenario does not set.

    Units: seconds, metres; ``validity_resolution`` is a fraction of the bounds' diagonal
    (translation) and of a full turn (rotation).
    """

    planner: str = "rrtstar"
    space: str = "xyz_yaw"
    time_limit: float = 5.0
    max_iterations: int | None = None
    seed: int = 0
    validity_resolution: float = 0.01
    range: float | None = None
    simplify: bool = False
    #: Max-min reorientation of the solution's headings (:mod:`planner.sampling.reorient`); it runs when
    #: information_weight > 0 and the space has a free heading (``xyz_yaw``, ``se3``).
    reorient: bool = True
    min_information: float | None = None
    #: RRT*'s neighbour policy (:data:`planner.sampling.planners.REWIRINGS`) and its factor; None:
    #: :func:`planner.sampling.planners.rewiring_of` resolves them for the planner.
    rewiring: str | None = None
    rewire_factor: float | None = None
    information_weight: float = 1.0
    length_weight: float = 1.0
    #: Default objective metric: the position information (see benchmarks/metric_validity.py:
    #: of all metrics it predicts simulated localization best from the field).
    metric: str = DEFAULT_METRIC
    shaping: str = "threshold"
    threshold: float | None = None
    threshold_percentile: float = 75.0
    eps: float = 1e-6
    backend: str = "field"
    occlusion: bool = True
    interpolation: str = "trilinear"
    #: Edge costs memoized by the objective (LRU entries). None: 200,000 on the general edge
    #: path, none on the fused field path, where a lookup costs about what it saves (RRT*
    #: re-evaluates under 1 % of its edges). 0: no cache.
    cache_size: int | None = None
    progress_interval: float = 0.5
    #: numba threads while planning. OMPL queries the metric with small batches (one edge),
    #: where parallel kernels only add latency (badly so on a busy machine): default 1.
    #: 0 leaves numba's setting alone.
    numba_threads: int = 1
    #: The OMPL callbacks' fast paths: the edge cost by its kernel's compiled entry point and the
    #: motion validity by one numba call (``xyz_yaw``). The same plans (tested); False: the general
    #: paths, the reference of benchmarks/rrt_throughput.py.
    fast_callbacks: bool = True

    def __post_init__(self):
        # The options a scenario section declares follow that declaration (kind, range, choices):
        # one rule per key, for the YAML and for Python callers alike.
        for option, (path, rule) in _SECTION_RULES.items():
            check_value(path, getattr(self, option), rule)
        # The rest: options no section declares, and rules across options.
        if not isinstance(self.backend, str) or not self.backend:
            raise ValueError(f"objective.backend: must be a backend name such as {list(BACKENDS)}, got {self.backend!r}")
        if isinstance(self.numba_threads, bool) or not isinstance(self.numba_threads, int) or self.numba_threads < 0:
            raise ValueError(f"numba_threads: must be an integer >= 0 (0 = numba's default), got {self.numba_threads!r}")
        if self.cache_size is not None and (
            isinstance(self.cache_size, bool) or not isinstance(self.cache_size, (int, np.integer)) or self.cache_size < 0
        ):
            raise ValueError(f"cache_size: must be an integer >= 0 or None, got {self.cache_size!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")
        if 1.0 / float(self.validity_resolution) > MAX_EDGE_SAMPLES:
            raise ValueError(
                f"planner.validity_resolution: {self.validity_resolution!r} cuts a motion across the bounds into up to "
                f"{1.0 / float(self.validity_resolution):.3g} samples, more than {MAX_EDGE_SAMPLES}; "
                f"use at least {1.0 / MAX_EDGE_SAMPLES:g}"
            )
        reason = weights_problem(self.information_weight, self.length_weight)
        if reason:
            raise ValueError(f"objective: {reason}")
        _number("objective.threshold_percentile", self.threshold_percentile, lo=0.0, hi=100.0)
        _number("progress_interval", self.progress_interval, lo=0.0)
        if self.interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation: must be one of {list(INTERPOLATIONS)}, got {self.interpolation!r}")
        if not isinstance(self.fast_callbacks, bool):
            raise ValueError(f"fast_callbacks: must be true or false, got {self.fast_callbacks!r}")
        reason = rewiring_problem(self.planner, self.rewiring, self.rewire_factor)
        if reason:
            raise ValueError(f"planner.{reason[0]}: {reason[1]}")
        spec = get_planner(self.planner)
        if spec.needs_length_weight and self.length_weight == 0:
            raise ValueError(f"objective.length_weight: must be > 0 for the informed planner {self.planner!r}")

    def replace(self, **changes):
        """A copy with ``changes`` (unknown names raise ``ValueError``)."""
        names = {f.name for f in dataclasses.fields(self)}
        bad = sorted(set(changes) - names)
        if bad:
            raise ValueError(f"unknown option(s) {bad}; known: {sorted(names)}")
        return dataclasses.replace(self, **changes)


#: Option names :func:`planner.plan` accepts as keyword overrides.
OVERRIDE_KEYS = tuple(f.name for f in dataclasses.fields(PlanOptions))


def _number(name, value, lo=None, hi=None, lo_open=False):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"{name}: must be {'>' if lo_open else '>='} {lo}, got {value!r}")
    if hi is not None and v > hi:
        raise ValueError(f"{name}: must be <= {hi}, got {value!r}")
    return v


#: The :class:`PlanOptions` field a section key fills, where the names differ (every other key
#: fills the option of its own name; ``planner.seed`` is resolved first, see
#: :func:`options_from_sections`).
OPTION_OF_KEY = {("planner", "name"): "planner"}

#: Options whose scenario key's declaration does not apply to a Python caller: the resolved seed
#: (never null) and the backend (a :class:`planner.sampling.core.Problem` may bring its own
#: ``metric_backends``).
_OWN_RULES = ("seed", "backend")


def _section_rules():
    rules = {}
    for section_name, section in (("planner", PlannerSpec), ("objective", ObjectiveSpec)):
        for f in dataclasses.fields(section):
            option = OPTION_OF_KEY.get((section_name, f.name), f.name)
            if option not in _OWN_RULES:
                rules[option] = (f"{section_name}.{f.name}", f.metadata)
    return rules


#: The :class:`PlanOptions` fields a section key fills, with that key's path and declaration.
_SECTION_RULES = _section_rules()


def options_from_sections(planner, objective, seed, /, **overrides):
    """:class:`PlanOptions` of a parsed ``planner`` and ``objective`` section, field by field,
    with ``seed`` (the resolved planner seed) and ``overrides`` (PlanOptions fields; unknown
    names raise ``ValueError``)."""
    bad = sorted(set(overrides) - set(OVERRIDE_KEYS))
    if bad:
        raise ValueError(f"plan: unknown override(s) {bad}; known: {sorted(OVERRIDE_KEYS)}")
    values = {}
    for section_name, section in (("planner", planner), ("objective", objective)):
        for f in dataclasses.fields(section):
            values[OPTION_OF_KEY.get((section_name, f.name), f.name)] = getattr(section, f.name)
    values["seed"] = int(seed)
    values.update(overrides)
    return PlanOptions(**values)
