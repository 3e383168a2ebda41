"""The vocabularies of a scenario file: each allowed name list defined once, here or in the
registry named beside it. The YAML schema (:mod:`scenes.scenario`) takes its ``choices`` from
this module, the CLI lists the registries, and ``tests/test_vocabulary.py`` ties them together.

``scenes`` sits below ``planner`` (``field <- scenes <- planner``), so the names of the
planner's registries are defined here, and ``tests/test_vocabulary.py`` checks that each
registry implements exactly these names, in this order (``import planner`` does not import
``scenes``, so the planner's registries do not check it at import):

=================  ===================================  ==========================================
vocabulary          names                                 registry (implementation)
=================  ===================================  ==========================================
metrics             :data:`METRIC_NAMES`                  ``field.metrics.METRICS`` (defines them)
scenes              :data:`SCENE_NAMES`                   ``scenes.builtin.BUILTIN_SCENES`` (defines)
robot shapes        :data:`ROBOT_SHAPES`                  ``scenes.collision.ROBOT_SHAPES`` (defines)
planners            :data:`PLANNER_NAMES`                 ``planner.sampling.planners.PLANNERS``
spaces              :data:`SPACE_NAMES`                   ``planner.sampling.spaces.SPACES``
shapings            :data:`SHAPING_NAMES`                 ``planner.sampling.objective.SHAPINGS``
metric backends     :data:`BACKEND_NAMES`                 ``planner.sampling.backends.BACKENDS``
camera mountings    :data:`MOUNTING_NAMES`                ``planner.sampling.spaces.MOUNTINGS``
trajectory inits    :data:`TRAJECTORY_INITS`              ``planner.trajectory.optimize.INITS``
=================  ===================================  ==========================================
"""

from __future__ import annotations

from field.metrics import METRICS

from .builtin import BUILTIN_SCENES
from .collision import ROBOT_SHAPES

__all__ = ["METRIC_NAMES", "SCENE_NAMES", "ROBOT_SHAPES", "PLANNER_NAMES", "SPACE_NAMES", "SHAPING_NAMES",
           "BACKEND_NAMES", "MOUNTING_NAMES", "TRAJECTORY_INITS"]

#: ``objective.metric``: the field's metric registry.
METRIC_NAMES = tuple(METRICS)
#: ``scene.builtin``: the built-in scene functions.
SCENE_NAMES = tuple(BUILTIN_SCENES)
#: ``planner.name``.
PLANNER_NAMES = ("rrtstar", "informed_rrtstar", "bitstar", "rrtconnect", "prmstar")
#: ``planner.space``.
SPACE_NAMES = ("se3", "xyz_yaw", "xyz_best_yaw", "xyz_best_view")
#: ``objective.shaping``.
SHAPING_NAMES = ("threshold", "inverse")
#: ``objective.backend``: where the information comes from.
BACKEND_NAMES = ("field", "pointcloud")
#: ``camera.mounting``.
MOUNTING_NAMES = ("forward", "down", "identity")
#: ``trajectory.init``: the optimizer's initial guesses.
TRAJECTORY_INITS = ("rrtstar", "straight", "maximin")

