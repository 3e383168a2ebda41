"""Perception-aware motion planning with OMPL over Fisher information metrics.

Public API::

    from planner import plan, PlanResult, PlanOptions, Problem, plan_problem
    from planner import PLANNERS, METRICS, SHAPINGS, SPACES

``plan(scenario_or_yaml_path, **overrides) -> PlanResult``; overrides are
:class:`PlanOptions` fields (``seed``, ``time_limit``, ``information_weight``, ``planner``,
``max_iterations``, ``metric``, ...).
"""

from .core import OVERRIDE_KEYS, PlanOptions, Problem, plan_problem, versions
from .objective import METRICS, SHAPINGS, EdgeEvaluator, InformationObjective
from .planners import PLANNERS
from .result import PlanResult, PlotContext
from .spaces import SPACES

__all__ = [
    "plan",
    "plan_problem",
    "PlanResult",
    "PlotContext",
    "PlanOptions",
    "Problem",
    "PLANNERS",
    "METRICS",
    "SHAPINGS",
    "SPACES",
    "OVERRIDE_KEYS",
    "EdgeEvaluator",
    "InformationObjective",
    "versions",
]


def plan(scenario, **overrides):
    """Plan a scenario (object from ``scenes.load_scenario`` or a YAML path).

    See :func:`planner.scenario.plan`.
    """
    from .scenario import plan as _plan

    return _plan(scenario, **overrides)
