"""One registry per vocabulary: the YAML schema's choices, the planner's registries and the CLI
agree (``scenes/vocabulary.py`` defines the names the planner's registries implement)."""

from __future__ import annotations

import dataclasses
import io

import pytest

pytest.importorskip("ompl")

from field.metrics import METRICS  # noqa: E402
from planner.sampling.backends import BACKENDS  # noqa: E402
from planner.sampling.objective import SHAPINGS  # noqa: E402
from planner.sampling.planners import PLANNERS  # noqa: E402
from planner.sampling.spaces import MOUNTINGS, SPACES  # noqa: E402
from planner.trajectory.optimize import BACKENDS as TRAJECTORY_BACKENDS  # noqa: E402
from planner.trajectory.optimize import INITS  # noqa: E402
from scenes import vocabulary as v  # noqa: E402
from scenes.builtin import BUILTIN_SCENES  # noqa: E402
from scenes.collision import ROBOT_SHAPES  # noqa: E402
from scenes.scenario import (  # noqa: E402
    CameraSpec,
    ObjectiveSpec,
    PlannerSpec,
    RobotSpec,
    SceneSpec,
    TrajectorySpec,
)


def _choices(cls, name):
    return next(f for f in dataclasses.fields(cls) if f.name == name).metadata["choices"]


def test_each_planner_registry_implements_exactly_the_schema_names_in_order():
    assert tuple(PLANNERS) == v.PLANNER_NAMES
    assert tuple(SPACES) == v.SPACE_NAMES
    assert tuple(SHAPINGS) == v.SHAPING_NAMES
    assert tuple(BACKENDS) == v.BACKEND_NAMES
    assert tuple(MOUNTINGS) == v.MOUNTING_NAMES
    assert INITS is v.TRAJECTORY_INITS and TRAJECTORY_BACKENDS is v.BACKEND_NAMES
    assert v.METRIC_NAMES == tuple(METRICS) and v.SCENE_NAMES == tuple(BUILTIN_SCENES)
    assert v.ROBOT_SHAPES is ROBOT_SHAPES


def test_the_schema_takes_its_choices_from_the_vocabulary():
    assert _choices(PlannerSpec, "name") is v.PLANNER_NAMES
    assert _choices(PlannerSpec, "space") is v.SPACE_NAMES
    assert _choices(ObjectiveSpec, "metric") is v.METRIC_NAMES
    assert _choices(ObjectiveSpec, "shaping") is v.SHAPING_NAMES
    assert _choices(ObjectiveSpec, "backend") is v.BACKEND_NAMES
    assert _choices(SceneSpec, "builtin") is v.SCENE_NAMES
    assert _choices(CameraSpec, "mounting") is v.MOUNTING_NAMES
    assert _choices(RobotSpec, "shape") is v.ROBOT_SHAPES
    assert _choices(TrajectorySpec, "init") is v.TRAJECTORY_INITS


def test_the_optimize_command_takes_its_choices_from_the_vocabulary():
    from planner.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices["optimize"]
    opts = {a.dest: a.choices for a in sub._actions}
    assert tuple(opts["init"]) == v.TRAJECTORY_INITS and tuple(opts["backend"]) == v.BACKEND_NAMES


def test_the_cli_lists_the_registries():
    from planner.cli import _cmd_list

    out = io.StringIO()
    _cmd_list(out)
    text = out.getvalue()
    for name in (*v.SCENE_NAMES, *v.PLANNER_NAMES, *v.METRIC_NAMES, *v.SHAPING_NAMES, *v.SPACE_NAMES):
        assert name in text
