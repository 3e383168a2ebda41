"""One registry per vocabulary: every ``choices`` of the YAML schema is the registry that implements
the names (not a copy), and the CLI reads the same registries (``scenes/vocabulary.py`` lists them)."""

from __future__ import annotations

import dataclasses
import io

import pytest

pytest.importorskip("ompl")

from field.metrics import KERNELS, METRICS, PERTURBATIONS  # noqa: E402
from planner.evaluation.localization import INIT_MODES  # noqa: E402
from planner.sampling.backends import BACKENDS  # noqa: E402
from planner.sampling.objective import SHAPINGS  # noqa: E402
from planner.sampling.planners import PLANNERS  # noqa: E402
from planner.sampling.spaces import SPACES  # noqa: E402
from planner.trajectory.inits import INITS  # noqa: E402
from planner.trajectory.optimize import GRADIENT_BACKENDS  # noqa: E402
from planner.worlds import PlanScenario  # noqa: E402
from scenes.builtin import BUILTIN_SCENES  # noqa: E402
from scenes.collision import ROBOT_SHAPES  # noqa: E402
from scenes.schema import iter_schema  # noqa: E402
from scenes.vocabulary import MOUNTINGS  # noqa: E402
from scenes.world import CAMERA_MODELS, FIELD_KERNEL_CHOICES, FIELD_VISIBILITY_MODELS, LANDMARK_SOURCES  # noqa: E402

#: YAML key -> the registry its ``choices`` must be (the object itself).
REGISTRIES = {
    "scene.builtin": BUILTIN_SCENES,
    "landmarks.source": LANDMARK_SOURCES,
    "camera.model": CAMERA_MODELS,
    "camera.mounting": MOUNTINGS,
    "field.kernel": FIELD_KERNEL_CHOICES,
    "field.perturbation": PERTURBATIONS,
    "field.visibility.model": FIELD_VISIBILITY_MODELS,
    "robot.shape": ROBOT_SHAPES,
    "planner.name": PLANNERS,
    "planner.space": SPACES,
    "objective.metric": METRICS,
    "objective.shaping": SHAPINGS,
    "objective.backend": BACKENDS,
    "localization.init": INIT_MODES,
    "trajectory.init": INITS,
}


def test_every_choices_of_the_schema_is_the_registry_that_implements_it():
    with_choices = {key: m["choices"] for key, m, _ in iter_schema(PlanScenario) if m["choices"] is not None}
    assert set(with_choices) == set(REGISTRIES)  # a new choices field names its registry here
    for key, choices in with_choices.items():
        assert choices is REGISTRIES[key], key


def test_the_field_kernel_choices_are_auto_and_the_fields_kernels():
    assert tuple(FIELD_KERNEL_CHOICES) == ("auto", *KERNELS)


def test_no_mirrored_name_lists_in_scenes():
    import scenes.vocabulary as v

    assert v.__all__ == ["MOUNTINGS"]  # the one registry scenes has no better home for


def test_the_optimizer_implements_the_objective_backends():
    assert tuple(GRADIENT_BACKENDS) == tuple(BACKENDS)


def test_the_optimize_command_takes_its_choices_from_the_registries():
    from planner.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices["optimize"]
    opts = {a.dest: a.choices for a in sub._actions}
    assert opts["init"] is INITS and opts["backend"] is GRADIENT_BACKENDS


def test_every_plan_option_a_section_fills_exists():
    """options_from_sections copies every planner/objective key into the PlanOptions field of its name."""
    from planner.sampling.options import OPTION_OF_KEY, OVERRIDE_KEYS, ObjectiveSpec, PlannerSpec

    for section, cls in (("planner", PlannerSpec), ("objective", ObjectiveSpec)):
        for f in dataclasses.fields(cls):
            assert OPTION_OF_KEY.get((section, f.name), f.name) in OVERRIDE_KEYS, (section, f.name)


def test_the_cli_lists_the_registries():
    from planner.cli import _cmd_list

    out = io.StringIO()
    _cmd_list(out)
    text = out.getvalue()
    for name in (*BUILTIN_SCENES, *PLANNERS, *METRICS, *SHAPINGS, *SPACES):
        assert name in text


def test_contributing_lists_existing_files_and_few_of_them():
    """CONTRIBUTING.md names files that exist and registries they define; a metric, a backend
    and a planner take at most 3 files, a visibility model at most 5."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    text = (root / "CONTRIBUTING.md").read_text(encoding="utf-8")
    paths = set(re.findall(r"`((?:field|scenes|planner|docs|tests)/[\w/]+\.(?:py|md))`", text))
    assert len(paths) >= 12
    for p in paths:
        assert (root / p).is_file(), p
    for registry, path in (("PLANNERS", "planner/sampling/planners.py"), ("BACKENDS", "planner/sampling/backends.py"),
                           ("GRADIENT_BACKENDS", "planner/trajectory/optimize.py"), ("METRICS", "field/metrics.py"),
                           ("VISIBILITY_TYPES", "field/visibility.py"), ("FIELD_VISIBILITY_MODELS", "scenes/world.py"),
                           ("CAMERA_MODELS", "scenes/world.py"), ("COMMANDS", "planner/cli.py")):
        assert f"`{registry}`" in text and re.search(rf"^{registry} = ", (root / path).read_text(), re.M), registry
    sections = dict(re.findall(r"^### (A [\w ]+?) \(.*?\)\n(.*?)(?=^### |^## )", text, re.M | re.S))
    limits = {"A planner": 3, "A metric backend": 3, "A metric": 3, "A visibility model": 5, "A CLI command": 1}
    for name, limit in limits.items():
        items = re.findall(r"^\d+\. ", sections[name], re.M)
        assert 1 <= max(len(items), 1) <= limit, name
