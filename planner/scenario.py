"""Scenario -> :class:`planner.core.Problem` + :class:`planner.core.PlanOptions`, and ``plan``.

``plan(scenario_or_path, **overrides)``: ``scenario_or_path`` is a ``scenes.Scenario``, a
YAML path, or the name of an example in ``scenes/examples`` (``"room"``). Overrides are
:class:`PlanOptions` fields; ``seed`` overrides the **planner** seed only (the landmarks stay
as sampled from the scenario's master seed), ``information_weight=0`` plans length only.

The world and the field are cached per scenario geometry (landmarks, camera, field, robot,
master seed), so planning the same scenario with different planner/objective settings does not
rebuild them.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections import OrderedDict
from pathlib import Path

import numpy as np

from field.metrics import metric_for_kernel

from .core import OVERRIDE_KEYS, PlanOptions, Problem, plan_problem
from .result import PlotContext

__all__ = ["plan", "load", "options_from_scenario", "problem_from_scenario", "example_scenarios"]

log = logging.getLogger("planner")

_WORLD_CACHE = OrderedDict()
_WORLD_CACHE_SIZE = 4


def example_scenarios():
    """``{name: path}`` of the YAML examples shipped in ``scenes/examples``."""
    try:
        from scenes import EXAMPLES_DIR
    except Exception:  # pragma: no cover - scenes missing
        return {}
    d = Path(EXAMPLES_DIR)
    return {p.stem: str(p) for p in sorted(d.glob("*.yaml"))} if d.is_dir() else {}


def load(scenario):
    """A ``scenes.Scenario`` from a Scenario, a YAML path or an example name."""
    from scenes import load_scenario

    if hasattr(scenario, "planner") and hasattr(scenario, "objective") and hasattr(scenario, "scene"):
        return scenario
    if isinstance(scenario, (str, os.PathLike)):
        path = Path(scenario)
        if not path.exists():
            ex = example_scenarios()
            if str(scenario) in ex:
                path = Path(ex[str(scenario)])
        return load_scenario(path)
    raise ValueError(f"scenario: expected a Scenario, a YAML path or an example name, got {type(scenario).__name__}")


def options_from_scenario(scenario, **overrides):
    """:class:`PlanOptions` of a scenario's ``planner`` and ``objective`` sections + overrides."""
    p, o = scenario.planner, scenario.objective
    opts = dict(
        planner=p.name, space=p.space, time_limit=float(p.time_limit), max_iterations=p.max_iterations,
        seed=int(scenario.planner_seed), validity_resolution=float(p.validity_resolution), range=p.range,
        simplify=bool(p.simplify), reorient=bool(p.reorient), min_information=p.min_information,
        information_weight=float(o.information_weight), length_weight=float(o.length_weight), metric=o.metric,
        shaping=o.shaping, threshold=o.threshold, eps=float(o.eps), backend=o.backend, occlusion=bool(o.occlusion),
    )  # fmt: skip
    bad = sorted(set(overrides) - set(OVERRIDE_KEYS))
    if bad:
        raise ValueError(f"plan: unknown override(s) {bad}; known: {sorted(OVERRIDE_KEYS)}")
    opts.update(overrides)
    return PlanOptions(**opts)


def _world_key(scenario):
    try:
        key = (scenario.name, scenario.seed, scenario.scene, scenario.landmarks, scenario.camera, scenario.field,
               scenario.robot, scenario.base_dir)
        hash(key)
        return key
    except TypeError:
        return None


def _world_and_field(scenario, need_field):
    from scenes import build_field, build_world

    key = _world_key(scenario)
    entry = _WORLD_CACHE.get(key) if key is not None else None
    if entry is None:
        entry = {"world": build_world(scenario)}
        if key is not None:
            _WORLD_CACHE[key] = entry
            while len(_WORLD_CACHE) > _WORLD_CACHE_SIZE:
                _WORLD_CACHE.popitem(last=False)
    else:
        _WORLD_CACHE.move_to_end(key)
    if need_field and "field" not in entry:
        entry["field"] = build_field(scenario, entry["world"])
    return entry["world"], entry.get("field")


def _valid_fn(collision):
    """The collision checker's batched test; a sphere robot's ignores the attitude, so the
    planner need not compute rotations for it (``needs_rotations = False``)."""
    if collision.shape != "sphere":
        return collision.is_valid_many

    def valid_fn(positions, R_world_body=None):
        return collision.is_valid_many(positions)

    valid_fn.needs_rotations = False
    return valid_fn


def problem_from_scenario(scenario, world=None, field=None):
    """:class:`Problem` of a scenario (world and field built, or cached, when not given)."""
    from scenes import camera_visibility

    # orientation tables (planner.bestview) live with the cached world and field when the
    # field comes from that cache, so replanning a scenario does not solve them again
    cache = {}
    if world is None:
        world, _ = _world_and_field(scenario, need_field=False)
        if field is None:
            key = _world_key(scenario)
            if key is not None and key in _WORLD_CACHE:
                cache = _WORLD_CACHE[key].setdefault("problem_cache", {})
    holder = {"field": field}

    def field_fn():
        if holder["field"] is None:
            holder["field"] = _world_and_field(scenario, need_field=True)[1]
        return holder["field"]

    def field_backend(metric, options):
        f = field_fn()
        try:
            metric_for_kernel(metric, f.kernel)
        except ValueError as exc:
            raise ValueError(f"objective.{exc} (set field.kernel in the scenario)") from None
        # The planner builds its own poses (inside the bounds, orthonormal rotations): the field's
        # unchecked query skips the per-call validation (equal to outside="clip" on such input).
        query = f.unchecked_metric_function(metric, options.interpolation)

        def metric_fn(positions, rotations):
            return query(np.ascontiguousarray(positions, dtype=np.float64),
                         np.ascontiguousarray(rotations, dtype=np.float64))

        # the same query as arrays: the planner fuses it into its one-call edge costs
        metric_fn.point_query = f.point_query(metric, options.interpolation)
        return metric_fn

    def pointcloud_backend(metric, options):
        from field import PointCloudInformation
        from scenes import field_normals

        # the field's back-face culling (if any) applies to the point cloud too: the same model
        pc = PointCloudInformation(world.landmarks, world.camera_sigma, normals=field_normals(scenario, world),
                                   perturbation=scenario.field.perturbation)
        vis = camera_visibility(scenario)
        landmarks = world.landmarks
        occ = world.occlusion if options.occlusion else None

        def metric_fn(positions, rotations):
            mask = None
            if occ is not None:
                # occlusion depends on the position only: cast rays once per distinct position
                # (the reorientation grid queries each position at 72 headings)
                uniq, inv = np.unique(positions, axis=0, return_inverse=True)
                mask = occ.visible(uniq, landmarks)[inv.reshape(-1)]
            return pc.metric(positions, rotations, vis, metric=metric, visible_mask=mask)

        return metric_fn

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
        valid_fn=_valid_fn(world.collision),
        metric_backends={"field": field_backend, "pointcloud": pointcloud_backend},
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
    scenario : scenes.Scenario, YAML path, or example name
    on_progress : callable ``planner.planners.Progress -> None`` or None
    **overrides : PlanOptions fields (``seed``, ``time_limit``, ``information_weight``,
        ``planner``, ``max_iterations``, ``metric``, ``backend``, ...)

    Raises
    ------
    scenes.ScenarioError, ValueError
        Invalid scenario or overrides (one clear message naming the field).
    """
    sc = load(scenario)
    options = options_from_scenario(sc, **overrides)
    problem = problem_from_scenario(sc)
    result = plan_problem(problem, options, on_progress=on_progress)
    from scenes import scenario_to_dict

    result = dataclasses.replace(result, scenario=scenario_to_dict(sc))
    log.info(result.summary())
    return result
