"""Old name of :mod:`planner.api` (kept so ``from planner.scenario import ...`` still works)."""

from .api import (  # noqa: F401  (re-exported)
    degenerate_field_cause,
    example_scenarios,
    load,
    options_from_scenario,
    plan,
    problem_from_scenario,
    world_and_field,
)
from .core import plan_problem  # noqa: F401  (re-exported: it was importable from here)

#: Old private name of :func:`planner.api.world_and_field`.
_world_and_field = world_and_field

__all__ = ["plan", "load", "options_from_scenario", "problem_from_scenario", "example_scenarios",
           "degenerate_field_cause", "world_and_field"]
