"""The planner's scenarios: their schema, loading by name or path, and their worlds and fields,
built once per scenario geometry.

:class:`PlanScenario` is the scenario file the planner reads: the world's sections of
:class:`scenes.Scenario` plus the sections declared beside the options they fill
(``planner`` and ``objective``: :mod:`planner.sampling.options`; ``localization``:
:mod:`planner.evaluation.options`; ``trajectory``: :mod:`planner.trajectory.options`).
:func:`load_scenario`, :func:`parse_scenario` and :func:`scenario_from_dict` are the
:mod:`scenes.scenario` loaders with that schema.

The one cache of :class:`scenes.World` and :class:`field.InformationField` objects (keyed on the
scenario's landmarks, camera, field, resolved field kernel, robot and master seed), shared by
:mod:`planner.api`, :mod:`planner.presentation.view` and :mod:`planner.trajectory.optimize`. It
imports only ``scenes`` and the option modules, so every planner module can use it without an
import cycle.
"""

from __future__ import annotations

import dataclasses
import os
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from field.metrics import metric_for_kernel
from scenes import Scenario, ScenarioError
from scenes import load_scenario as _load_scenario
from scenes import parse_scenario as _parse_scenario
from scenes import scenario_from_dict as _scenario_from_dict
from scenes.schema import spec_field as _f

from .evaluation.options import LocalizationSpec
from .sampling.options import ObjectiveSpec, PlannerSpec
from .trajectory.options import TrajectoryOptions

__all__ = ["PlanScenario", "example_scenarios", "load", "load_scenario", "parse_scenario", "scenario_from_dict",
           "world_and_field"]


@dataclass(frozen=True, kw_only=True)
class PlanScenario(Scenario):
    """A whole run: the world (:class:`scenes.Scenario`) plus planner, objective, localization
    evaluation and trajectory optimizer."""

    planner: PlannerSpec = _f(kind="spec", spec=PlannerSpec, doc="Planner.")
    objective: ObjectiveSpec = _f(kind="spec", spec=ObjectiveSpec, doc="Objective.")
    localization: LocalizationSpec = _f(kind="spec", spec=LocalizationSpec, doc="Localization evaluation.")
    trajectory: TrajectoryOptions = _f(kind="spec", spec=TrajectoryOptions, doc="Trajectory optimizer.")

    def _check(self, path, raw):
        super()._check(path, raw)
        if self.field.kernel != "auto":
            try:
                metric_for_kernel(self.objective.metric, self.field.kernel)
            except ValueError as exc:
                raise ScenarioError("objective.metric", str(exc).split(": ", 1)[1] + " (or field.kernel: auto)") from None

    @property
    def field_metric(self):
        """The metric the field must answer: ``objective.metric``."""
        return self.objective.metric

    @property
    def planner_seed(self):
        """The planner's seed: ``planner.seed`` or the top-level ``seed``."""
        return self.seed if self.planner.seed is None else self.planner.seed

    @classmethod
    def of_world(cls, scenario):
        """A :class:`PlanScenario` of a world-only :class:`scenes.Scenario` (the planner's sections
        at their defaults), checked as a loaded one is."""
        out = cls(**{f.name: getattr(scenario, f.name) for f in dataclasses.fields(Scenario)})
        out._check("", {})
        return out


def load_scenario(path, check_world=True):
    """:func:`scenes.load_scenario` with the planner's schema (:class:`PlanScenario`)."""
    return _load_scenario(path, check_world, schema=PlanScenario)


def parse_scenario(text, base_dir=".", check_world=True):
    """:func:`scenes.parse_scenario` with the planner's schema (:class:`PlanScenario`)."""
    return _parse_scenario(text, base_dir, check_world, schema=PlanScenario)


def scenario_from_dict(data, base_dir=".", check_world=True):
    """:func:`scenes.scenario_from_dict` with the planner's schema (:class:`PlanScenario`)."""
    return _scenario_from_dict(data, base_dir, check_world, schema=PlanScenario)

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
    """A :class:`PlanScenario` from a PlanScenario, a world-only ``scenes.Scenario`` (the planner's
    sections at their defaults), a mapping (the parsed YAML, :func:`scenario_from_dict`; relative
    paths resolve against the current working folder), a YAML path or an example name."""
    if isinstance(scenario, PlanScenario):
        return scenario
    if isinstance(scenario, Scenario):
        return PlanScenario.of_world(scenario)
    if isinstance(scenario, Mapping):
        return scenario_from_dict(dict(scenario), base_dir=os.getcwd())
    if isinstance(scenario, (str, os.PathLike)):
        path = Path(scenario)
        if not path.exists():
            ex = example_scenarios()
            if str(scenario) in ex:
                path = Path(ex[str(scenario)])
        return load_scenario(path)
    raise ValueError(f"scenario: expected a Scenario, a mapping (planner.worlds.scenario_from_dict), a YAML path or an "
                     f"example name, got {type(scenario).__name__}")


def _world_key(scenario):
    try:
        key = (scenario.name, scenario.seed, scenario.scene, scenario.landmarks, scenario.camera, scenario.field,
               scenario.field_kernel, scenario.robot, scenario.base_dir)
        hash(key)
        return key
    except TypeError:
        return None


def world_and_field(scenario, need_field):
    """``(world, field or None)`` of a scenario, built once per scenario geometry (cached)."""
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
