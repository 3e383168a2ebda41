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
from planner.sampling.planners import PLANNERS, REWIRINGS  # noqa: E402
from planner.sampling.spaces import SPACES  # noqa: E402
from planner.trajectory.inits import INITS  # noqa: E402
from planner.trajectory.optimize import GRADIENT_BACKENDS  # noqa: E402
from planner.worlds import PlanScenario  # noqa: E402
from scenes.builtin import BUILTIN_SCENES  # noqa: E402
from scenes.collision import ROBOT_SHAPES  # noqa: E402
from scenes.schema import iter_schema  # noqa: E402
from scenes.vocabulary import MOUNTINGS  # noqa: E402
from scenes.world import (  # noqa: E402
    CAMERA_MODELS,
    FIELD_ACCESS_CHOICES,
    FIELD_KERNEL_CHOICES,
    FIELD_VISIBILITY_MODELS,
    LANDMARK_SOURCES,
)

#: YAML key -> the registry its ``choices`` must be (the object itself).
REGISTRIES = {
    "scene.builtin": BUILTIN_SCENES,
    "landmarks.source": LANDMARK_SOURCES,
    "camera.model": CAMERA_MODELS,
    "camera.mounting": MOUNTINGS,
    "field.kernel": FIELD_KERNEL_CHOICES,
    "field.perturbation": PERTURBATIONS,
    "field.access": FIELD_ACCESS_CHOICES,
    "field.visibility.model": FIELD_VISIBILITY_MODELS,
    "robot.shape": ROBOT_SHAPES,
    "planner.name": PLANNERS,
    "planner.space": SPACES,
    "planner.rewiring": REWIRINGS,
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
    assert opts["init"].registry() is INITS and opts["backend"].registry() is GRADIENT_BACKENDS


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


def _outside(m):
    """A value just outside the declared range of a number key (None if it has no bound)."""
    step = 1 if m["kind"] == "int" else 0.5
    for key, sign in (("gt", 0), ("ge", -1), ("lt", 0), ("le", 1)):
        if m[key] is not None:
            bad = m[key] + sign * max(step, abs(m[key]))
            return int(bad) if m["kind"] == "int" else float(bad)
    return None


def _section_keys(cls, section):
    from planner.sampling.options import OPTION_OF_KEY

    for f in dataclasses.fields(cls):
        yield f"{section}.{f.name}", OPTION_OF_KEY.get((section, f.name), f.name), f.metadata


def test_plan_options_hold_python_callers_to_the_sections_declarations():
    """Each planner/objective key's rule is declared once (its spec_field) and PlanOptions
    applies that declaration: a value outside a declared range or choice is refused naming the
    YAML key, as the YAML loader refuses it."""
    import numpy as np

    from planner.sampling.options import ObjectiveSpec, PlannerSpec, PlanOptions
    from scenes.errors import ScenarioError

    checked = 0
    for cls, section in ((PlannerSpec, "planner"), (ObjectiveSpec, "objective")):
        for path, option, m in _section_keys(cls, section):
            if option in ("seed", "backend"):  # the resolved seed and a Problem's own backends: PlanOptions' rules
                continue
            bad = [_outside(m)] if m["kind"] in ("int", "float") else []
            if m["kind"] == "str" and m["choices"] is not None:
                bad.append("no-such-" + option)
            if m["kind"] == "bool":
                bad.append("yes")
            if m["kind"] in ("int", "float"):
                bad.append("1")  # a number as a string: only YAML reads those
            for value in bad:
                if value is None:
                    continue
                with pytest.raises(ScenarioError) as err:
                    PlanOptions(**{option: value})
                assert err.value.path == path, (option, value, str(err.value))
                checked += 1
    assert checked >= 25
    ok = PlanOptions(max_iterations=np.int64(5), time_limit=np.float32(1.0), simplify=np.bool_(True))
    assert ok.max_iterations == 5 and ok.simplify


def test_trajectory_options_are_checked_when_built_in_python():
    """TrajectoryOptions(...) built directly is held to the trajectory section's declarations
    (it was accepted unchecked: a negative speed limit reached the optimizer)."""
    from planner.trajectory.options import SECTION, TrajectoryOptions
    from scenes.errors import ScenarioError

    checked = 0
    for f in dataclasses.fields(TrajectoryOptions):
        m = f.metadata
        bad = _outside(m) if m["kind"] in ("int", "float") else ("no-such-init" if m["choices"] else None)
        if bad is None:
            continue
        with pytest.raises(ScenarioError) as err:
            TrajectoryOptions(**{f.name: bad})
        assert err.value.path == f"{SECTION}.{f.name}", (f.name, bad, str(err.value))
        checked += 1
    assert checked == len(dataclasses.fields(TrajectoryOptions))


def test_kernel_codes_are_defined_once_and_never_spelled_as_literals():
    """Metric codes live in field/_k_metrics.py, basis codes in field/_k_bases.py; no kernel
    compares a basis or metric code with a literal number."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    homes = {"METRIC": "_k_metrics.py", "BASIS": "_k_bases.py"}
    for path in sorted((root / "field").glob("*.py")):
        text = path.read_text(encoding="utf-8")
        for prefix, home in homes.items():
            defs = re.findall(rf"^({prefix}_[A-Z_]+) = \d+\s*$", text, re.M)
            assert not defs or path.name == home, (path.name, defs)
        assert not re.search(r"\b(kind|metric)\s*[!=]=\s*\d", text), path.name
    assert re.findall(r"^METRIC_[A-Z_]+ = (\d+)", (root / "field/_k_metrics.py").read_text(), re.M) == \
        [str(i) for i in range(len(METRICS))]
