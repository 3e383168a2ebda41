"""Where each vocabulary of a scenario file is defined: the registry that implements it.

Every ``choices`` of the YAML schema is the registry itself (a dict keyed by name, or the tuple
of names of the module that implements them), never a copy: adding an entry to a registry adds
the name to the schema, its error messages and the docs. ``tests/test_vocabulary.py`` checks
that every ``choices`` of every schema field is one of the registries listed here.

=================  ================================================  ==============================
vocabulary          registry (implementation)                          YAML key
=================  ================================================  ==============================
scenes              ``scenes.builtin.BUILTIN_SCENES``                  ``scene.builtin``
robot shapes        ``scenes.collision.ROBOT_SHAPES``                  ``robot.shape``
camera mountings    :data:`MOUNTINGS` (here)                           ``camera.mounting``
field kernels       ``field.metrics.KERNELS`` (plus ``auto``)          ``field.kernel``
perturbations       ``field.metrics.PERTURBATIONS``                    ``field.perturbation``
field access        ``scenes.world.FIELD_ACCESS_CHOICES``              ``field.access``
metrics             ``field.metrics.METRICS``                          ``objective.metric``
planners            ``planner.sampling.planners.PLANNERS``             ``planner.name``
spaces              ``planner.sampling.spaces.SPACES``                 ``planner.space``
RRT* rewirings      ``planner.sampling.planners.REWIRINGS``            ``planner.rewiring``
shapings            ``planner.sampling.objective.SHAPINGS``            ``objective.shaping``
metric backends     ``planner.sampling.backends.BACKENDS``             ``objective.backend``
trajectory inits    ``planner.trajectory.inits.INITS``                 ``trajectory.init``
localization inits  ``planner.evaluation.localization.INIT_MODES``     ``localization.init``
=================  ================================================  ==============================

The planner's sections (``planner``, ``objective``, ``trajectory``, ``localization``) are declared
in ``planner`` beside the options they fill (``planner.sampling.options``,
``planner.trajectory.options``, ``planner.evaluation.options``), so their registries are read
there; ``scenes`` sits below ``planner`` and names none of them.
"""

from __future__ import annotations

import numpy as np

from field.rotations import CAMERA_FORWARD_MOUNT

__all__ = ["MOUNTINGS"]

#: Camera mountings ``R_body_cam`` (3, 3) by the scenario's ``camera.mounting`` name.
MOUNTINGS = {
    "forward": CAMERA_FORWARD_MOUNT,
    # optical axis = body -z (looking down), image x = body -y, image y = body -x
    "down": np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
    "identity": np.eye(3),
}
