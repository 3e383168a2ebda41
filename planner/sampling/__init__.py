"""Sampling-based planning with OMPL: state spaces, the information objective, the planners
and the roadmap, validity checking, metric backends, orientation tables and path post-processing.

``core`` ties them together: :class:`~planner.sampling.core.Problem` +
:class:`~planner.sampling.core.PlanOptions` -> :func:`~planner.sampling.core.plan_problem` ->
:class:`~planner.results.result.PlanResult`.
"""

import field  # noqa: F401  (first: field sets up a writable numba cache before any kernel of this package)
