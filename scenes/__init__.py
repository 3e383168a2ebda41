"""Scenes for perception-aware planning: trimesh geometry, landmarks, fcl collision checking,
ray-cast occlusion and YAML scenario files.

Public API::

    from scenes import load_scenario, ScenarioError, dump_scenario, scenario_to_dict
    from scenes import build_world, build_field, camera_visibility, field_visibility
    from scenes import CollisionChecker, Occlusion, room, two_walls, four_walls, corridor, warehouse

See ``scenes/README.md`` for the scenario schema.
"""

#: Folder of the example scenarios (one YAML per built-in scene).
import os as _os

import field  # noqa: F401, I001  (first: field sets up a writable numba cache before any kernel)

from .builtin import BUILTIN_SCENES, corridor, four_walls, room, two_walls, warehouse
from .collision import ROBOT_SHAPES, CollisionChecker
from .geometry import Box, SceneGeometry, points_in_boxes
from .landmarks import load_landmarks, reject_inside, sample_landmarks, select_min_spacing
from .mesh_io import load_mesh, mesh_scene
from .occlusion import HAS_EMBREE, Occlusion
from .scenario import (
    CameraSpec,
    FieldSpec,
    FrozenDict,
    LandmarkSpec,
    PoseSpec,
    RobotSpec,
    Scenario,
    ScenarioError,
    SceneSpec,
    VisibilitySpec,
    dump_scenario,
    load_scenario,
    parse_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from .world import (
    World,
    build_field,
    build_scene,
    build_world,
    camera_visibility,
    field_max_range,
    field_normals,
    field_visibility,
    field_windows,
)

EXAMPLES_DIR = _os.path.join(_os.path.dirname(__file__), "examples")

__all__ = [
    "load_scenario", "parse_scenario", "scenario_from_dict", "scenario_to_dict", "dump_scenario", "ScenarioError",
    "Scenario", "SceneSpec", "LandmarkSpec", "CameraSpec", "FieldSpec", "VisibilitySpec", "RobotSpec", "PoseSpec",
    "FrozenDict",
    "World", "build_world", "build_scene", "build_field", "camera_visibility", "field_visibility", "field_max_range",
    "field_normals", "field_windows",
    "CollisionChecker", "ROBOT_SHAPES", "Occlusion", "HAS_EMBREE",
    "Box", "SceneGeometry", "points_in_boxes",
    "sample_landmarks", "load_landmarks", "reject_inside", "select_min_spacing", "load_mesh", "mesh_scene",
    "room", "two_walls", "four_walls", "corridor", "warehouse", "BUILTIN_SCENES", "EXAMPLES_DIR",
]
