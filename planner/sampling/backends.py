"""The planner's seams to the world: metric backends and the collision test, as small classes
with explicit attributes (what :class:`planner.sampling.core.Problem` is made of for a scenario).

- :class:`FieldMetric` / :class:`PointCloudMetric`: ``metric_fn(positions (N, 3), R_world_cam
  (N, 3, 3)) -> (N,)``. ``point_query`` is the field's fused query (the planner's one-call edge
  costs, :meth:`planner.sampling.objective.EdgeEvaluator.fused_kernel`), None for the point cloud.
- :class:`FieldBackend` / :class:`PointCloudBackend`: ``backend(metric, options) -> metric_fn``,
  the values of ``Problem.metric_backends``; :data:`BACKENDS` registers the classes by the
  scenario's ``objective.backend`` name (the schema's choices), each built for a scenario by
  ``for_scenario(scenario, world, field_fn)``.
- :class:`CollisionValidity`: the collision checker's batched test; ``needs_rotations`` is False
  for a sphere robot (the planner then passes no rotations).
"""

from __future__ import annotations

import numpy as np

from field.metrics import metric_for_kernel

__all__ = ["FieldMetric", "PointCloudMetric", "FieldBackend", "PointCloudBackend", "CollisionValidity", "BACKENDS"]


class FieldMetric:
    """A field's metric at poses the planner built (inside the bounds, orthonormal rotations):
    the field's unchecked query (equal to ``outside="clip"`` on such input), plus its fused form."""

    def __init__(self, query, point_query):
        self.query = query
        #: :meth:`field.InformationField.point_query` of the same metric (the fused edge costs).
        self.point_query = point_query

    def __call__(self, positions, rotations):
        return self.query(np.ascontiguousarray(positions, dtype=np.float64),
                          np.ascontiguousarray(rotations, dtype=np.float64))


class PointCloudMetric:
    """The exact point-cloud metric, with occlusion by ray casting when ``occlusion`` is given."""

    #: No fused form: the point cloud takes the planner's general edge path.
    point_query = None

    def __init__(self, pointcloud, visibility, landmarks, metric, occlusion=None):
        self.pointcloud = pointcloud
        self.visibility = visibility
        self.landmarks = landmarks
        self.metric = metric
        self.occlusion = occlusion

    def __call__(self, positions, rotations):
        mask = None
        if self.occlusion is not None:
            # occlusion depends on the position only: cast rays once per distinct position
            # (the reorientation grid queries each position at 72 headings)
            uniq, inv = np.unique(positions, axis=0, return_inverse=True)
            mask = self.occlusion.visible(uniq, self.landmarks)[inv.reshape(-1)]
        return self.pointcloud.metric(positions, rotations, self.visibility, metric=self.metric, visible_mask=mask)


class FieldBackend:
    """``FieldBackend(field_fn)(metric, options) -> FieldMetric``; ``field_fn() -> InformationField``
    (built lazily, on the first metric asked for), or a :class:`scenes.tiled_box.TiledBox` (a
    tiled store read block by block, ``field.access: blocks``): its ``point_query`` is None, so
    the objective takes the general edge path, one batched block query per edge."""

    name = "field"

    def __init__(self, field_fn):
        self.field_fn = field_fn

    @classmethod
    def for_scenario(cls, scenario, world, field_fn):
        """The backend of a scenario: its field, built lazily by ``field_fn``."""
        return cls(field_fn)

    def __call__(self, metric, options):
        f = self.field_fn()
        try:
            metric_for_kernel(metric, f.kernel)
        except ValueError as exc:
            raise ValueError(f"objective.{exc} (set field.kernel in the scenario)") from None
        return FieldMetric(f.unchecked_metric_function(metric, options.interpolation),
                           f.point_query(metric, options.interpolation))


class PointCloudBackend:
    """``PointCloudBackend(scenario, world)(metric, options) -> PointCloudMetric`` (the scenario's
    camera model and perturbation; the field's back-face culling, if any, applies too)."""

    name = "pointcloud"

    def __init__(self, scenario, world):
        self.scenario = scenario
        self.world = world

    @classmethod
    def for_scenario(cls, scenario, world, field_fn):
        """The backend of a scenario: its landmarks and camera (``field_fn`` unused)."""
        return cls(scenario, world)

    def __call__(self, metric, options):
        from field import PointCloudInformation
        from scenes import camera_visibility, field_normals

        sc, world = self.scenario, self.world
        pc = PointCloudInformation(world.landmarks, world.camera_sigma, normals=field_normals(sc, world),
                                   perturbation=sc.field.perturbation)
        occ = world.occlusion if options.occlusion else None
        return PointCloudMetric(pc, camera_visibility(sc), world.landmarks, metric, occ)


#: Metric backend classes by the scenario's ``objective.backend`` name (the schema's choices:
#: adding a backend is a class here and its entry).
BACKENDS = {"field": FieldBackend, "pointcloud": PointCloudBackend}


class CollisionValidity:
    """``valid(positions (N, 3), R_world_body (N, 3, 3) or None) -> (N,) bool`` of a
    :class:`scenes.CollisionChecker`. ``needs_rotations`` is False for a sphere robot, whose
    test ignores the attitude."""

    def __init__(self, collision):
        self.collision = collision
        self.needs_rotations = collision.shape != "sphere"

    def __call__(self, positions, R_world_body=None):
        if self.needs_rotations:
            return self.collision.is_valid_many(positions, R_world_body)
        return self.collision.is_valid_many(positions)
