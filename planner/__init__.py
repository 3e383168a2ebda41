"""Perception-aware motion planning with OMPL over Fisher information metrics.

Public API::

    from planner import plan, PlanResult, PlanOptions, Problem, plan_problem
    from planner import PLANNERS, METRICS, SHAPINGS, SPACES
    from planner import plot_field_top_view, save_field_top_view, OrientationTable

``plan(scenario_or_yaml_path, **overrides) -> PlanResult``; overrides are
:class:`PlanOptions` fields (``seed``, ``time_limit``, ``information_weight``, ``planner``,
``max_iterations``, ``metric``, ...).

Orientation-optimal planning: ``plan(..., space="xyz_best_yaw")`` plans positions only, with
the body yaw at each position the field's best yaw there (solved at the voxel centers,
interpolated; :mod:`planner.sampling.bestview`); ``space="xyz_best_view"`` the same for a freely
rotating camera. :func:`plot_field_top_view` draws the best view direction per voxel cell
(paper Fig. 3); ``python -m planner field SCENARIO --out FILE.png`` writes it.
"""

from typing import TYPE_CHECKING

# The public names load on first use (PEP 562 ``__getattr__`` below): ``python -m planner --help``
# and ``import planner.cli`` then import no numba, OMPL, trimesh or scipy. Each public name's module
# imports ``field`` first (field sets up a writable numba cache before any kernel).
_LAZY = {
    "OrientationTable": ".sampling.bestview",
    "OVERRIDE_KEYS": ".sampling.core",
    "PlanOptions": ".sampling.core",
    "Problem": ".sampling.core",
    "plan_problem": ".sampling.core",
    "versions": ".sampling.core",
    "METRICS": ".sampling.objective",
    "SHAPINGS": ".sampling.objective",
    "EdgeEvaluator": ".sampling.objective",
    "InformationObjective": ".sampling.objective",
    "PLANNERS": ".sampling.planners",
    "plot_field_top_view": ".presentation.plots",
    "save_field_top_view": ".presentation.plots",
    "PlanResult": ".results.result",
    "PlotContext": ".results.result",
    "SPACES": ".sampling.spaces",
    "TrajectoryResult": ".trajectory.result",
}

if TYPE_CHECKING:  # the same names, for static analysis (type checkers, the API reference)
    from .presentation.plots import plot_field_top_view, save_field_top_view
    from .results.result import PlanResult, PlotContext
    from .sampling.bestview import OrientationTable
    from .sampling.core import OVERRIDE_KEYS, PlanOptions, Problem, plan_problem, versions
    from .sampling.objective import METRICS, SHAPINGS, EdgeEvaluator, InformationObjective
    from .sampling.planners import PLANNERS
    from .sampling.spaces import SPACES
    from .trajectory.result import TrajectoryResult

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
    "OrientationTable",
    "plot_field_top_view",
    "save_field_top_view",
    "optimize_trajectory",
    "TrajectoryResult",
]


def plan(scenario, **overrides):
    """Plan a scenario (a ``planner.worlds.PlanScenario``, a YAML path or an example name).

    See :func:`planner.api.plan`.
    """
    from .api import plan as _plan

    return _plan(scenario, **overrides)


def optimize_trajectory(scenario, init=None, **overrides):
    """Optimize a smooth trajectory for a scenario; see :func:`planner.trajectory.optimize.optimize_trajectory`."""
    from .trajectory.optimize import optimize_trajectory as _optimize

    return _optimize(scenario, init=init, **overrides)


def __getattr__(name):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'planner' has no attribute {name!r}")
    import importlib

    import field  # noqa: F401  (first: field sets up a writable numba cache before any kernel)

    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
