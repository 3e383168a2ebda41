"""The planner's scenario API: scenario -> :class:`planner.sampling.core.Problem` + :class:`planner.sampling.core.PlanOptions`,
and ``plan``.

``plan(scenario_or_path, **overrides)``: ``scenario_or_path`` is a ``scenes.Scenario``, a
mapping (the scenario as a dict), a YAML path, or the name of an example in ``scenes/examples`` (``"room"``). Overrides are
:class:`PlanOptions` fields; ``seed`` overrides the **planner** seed only (the landmarks stay
as sampled from the scenario's master seed), ``information_weight=0`` plans length only.

The world and the field are cached per scenario geometry (landmarks, camera, field, robot,
master seed), so planning the same scenario with different planner/objective settings does not
rebuild them.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from .results.result import PlotContext
from .sampling.backends import BACKENDS, CollisionValidity
from .sampling.core import DegenerateObjectiveError, Problem, plan_problem
from .sampling.options import options_from_sections
from .worlds import _WORLD_CACHE, _world_key, example_scenarios, load, world_and_field  # noqa: F401 (API)

__all__ = ["plan", "load", "options_from_scenario", "problem_from_scenario", "example_scenarios",
           "degenerate_field_cause", "world_and_field"]

log = logging.getLogger("planner")


def options_from_scenario(scenario, **overrides):
    """:class:`planner.sampling.options.PlanOptions` of a scenario's ``planner`` and ``objective``
    sections (field by field, :func:`planner.sampling.options.options_from_sections`) + overrides."""
    return options_from_sections(scenario.planner, scenario.objective, scenario.planner_seed, **overrides)


def problem_from_scenario(scenario, world=None, field=None):
    """:class:`Problem` of a scenario (world and field built, or cached, when not given)."""
    # orientation tables (planner.sampling.bestview) live with the cached world and field when the
    # field comes from that cache, so replanning a scenario does not solve them again
    cache = {}
    if world is None:
        world, _ = world_and_field(scenario, need_field=False)
        if field is None:
            key = _world_key(scenario)
            if key is not None and key in _WORLD_CACHE:
                cache = _WORLD_CACHE[key].setdefault("problem_cache", {})
    holder = {"field": field}

    def field_fn():
        if holder["field"] is None:
            holder["field"] = world_and_field(scenario, need_field=True)[1]
        return holder["field"]

    start, goal = scenario.start, scenario.goal
    from field.rotations import matrix_to_quat_wxyz

    bounds = np.asarray(world.bounds, dtype=np.float64)
    tris = np.asarray(world.mesh.triangles) if world.mesh is not None else None
    return Problem(
        lower=bounds[0].copy(), upper=bounds[1].copy(),
        start_position=np.asarray(start.position, dtype=np.float64),
        goal_position=np.asarray(goal.position, dtype=np.float64),
        start_quaternion_wxyz=matrix_to_quat_wxyz(start.rotation()),
        goal_quaternion_wxyz=matrix_to_quat_wxyz(goal.rotation()),
        valid_fn=CollisionValidity(world.collision),
        metric_backends={name: backend.for_scenario(scenario, world, field_fn) for name, backend in BACKENDS.items()},
        R_body_cam=np.asarray(scenario.camera.mount(), dtype=np.float64),
        name=scenario.name,
        plot=PlotContext(np.asarray(world.landmarks), tris, bounds[0].copy(), bounds[1].copy(),
                         np.asarray(start.position, dtype=np.float64), np.asarray(goal.position, dtype=np.float64)),
        field_fn=field_fn, cache=cache, perturbation=scenario.field.perturbation,
    )  # fmt: skip


def plan(scenario, on_progress=None, **overrides):
    """Plan a scenario; returns a :class:`planner.PlanResult`.

    Parameters
    ----------
    scenario : scenes.Scenario, a mapping (the scenario as a dict, as parsed from YAML:
        :func:`planner.worlds.scenario_from_dict`, relative paths against the current working
        folder), YAML path, or example name
    on_progress : callable ``planner.sampling.planners.Progress -> None`` or None
    **overrides : PlanOptions fields (``seed``, ``time_limit``, ``information_weight``,
        ``planner``, ``max_iterations``, ``metric``, ``backend``, ...)

    Raises
    ------
    scenes.ScenarioError, ValueError
        Invalid scenario or overrides (one clear message naming the field).
    """
    sc = load(scenario)
    options = options_from_scenario(sc, **overrides)
    if sc.field.kernel == "auto" and sc.objective.metric != options.metric:
        # the field's kernel follows the metric actually planned with (an override)
        sc = dataclasses.replace(sc, objective=dataclasses.replace(sc.objective, metric=options.metric))
    problem = problem_from_scenario(sc)
    try:
        result = plan_problem(problem, options, on_progress=on_progress)
    except DegenerateObjectiveError as exc:
        cause = degenerate_field_cause(sc) if options.backend == "field" else ""
        raise DegenerateObjectiveError(f"{exc}{'; ' + cause if cause else ''}") from None
    from scenes import scenario_to_dict

    stats = result.stats
    alignment = _landmarks_alignment(sc)
    if alignment is not None:
        stats = {**stats, "landmarks_alignment": alignment}
    result = dataclasses.replace(result, scenario=scenario_to_dict(sc), stats=stats)
    log.info(result.summary())
    return result


def _landmarks_alignment(scenario):
    """The ``landmarks.align`` estimate of a scenario (the similarity and its residuals, m;
    :func:`scenes.colmap.align_model`), recorded in ``result.json``'s ``stats``; None without one."""
    if scenario.landmarks.source != "colmap" or scenario.landmarks.align.camera_centres is None:
        return None
    from scenes.landmark_sources import colmap_model

    return colmap_model(scenario.landmarks).alignment


def degenerate_field_cause(scenario):
    """Why a scenario's field holds no usable information (a sentence naming the YAML keys),
    or "" when no simple cause is found. Used for the message of a degenerate objective."""
    from scipy.spatial import cKDTree

    from scenes import field_max_range

    world, fld = world_and_field(scenario, need_field=True)
    lm = np.asarray(world.landmarks)
    lo, hi = np.asarray(world.bounds[0]), np.asarray(world.bounds[1])
    inside = np.all((lm >= lo) & (lm <= hi), axis=1)
    blocks = getattr(fld, "blocks", False)  # a tiled store read block by block: no array of the voxel centers
    if blocks:
        c_lo = np.asarray(fld.lower) + 0.5 * fld.voxel_size
        c_hi = np.asarray(fld.upper) - 0.5 * fld.voxel_size
        near = np.linalg.norm(np.maximum(np.maximum(c_lo - lm, lm - c_hi), 0.0), axis=1)  # to the centers' box
    else:
        centers = fld.voxel_centers
        near, _ = cKDTree(lm).query(centers, k=1)
        c_lo, c_hi = centers.min(axis=0), centers.max(axis=0)
    # farthest voxel-center-to-landmark distance: attained at a corner of the centers' box (convexity)
    corners = np.array([[(c_lo, c_hi)[(k >> a) & 1][a] for a in range(3)] for k in range(8)])
    far = max(float(np.linalg.norm(lm - c, axis=1).max()) for c in corners)
    rmax = field_max_range(scenario)
    rmin = scenario.camera.min_range
    parts = []
    if fld.n_voxels <= 8:
        parts.append(f"field.voxel_size {scenario.field.voxel_size} m leaves only {fld.n_voxels} voxel(s) in the "
                     f"planning box (extent {np.round(hi - lo, 3).tolist()} m)")
    if rmax is not None and near.min() > rmax:
        parts.append(f"every landmark is further than the range cut-off {rmax} m (field.max_range / "
                     f"camera.max_range) from every voxel center (nearest {near.min():.3g} m)")
    if rmin > 0 and far < rmin:
        parts.append(f"camera.min_range {rmin} m exceeds the distance of every landmark from every voxel center "
                     f"(farthest about {far:.3g} m)")
    if not inside.any():
        parts.append(f"all {len(lm)} landmarks lie outside the planning box {lo.tolist()} .. {hi.tolist()}")
    if not (fld.stored_blocks_in_box() if blocks else np.any(fld.kernel_data)):
        parts.insert(0, "the field is zero in every voxel")
    return "cause: " + "; ".join(parts) if parts else ""
