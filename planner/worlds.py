"""Scenarios by name or path, and their worlds and fields, built once per scenario geometry.

The one cache of :class:`scenes.World` and :class:`field.InformationField` objects (keyed on the
scenario's landmarks, camera, field, resolved field kernel, robot and master seed), shared by
:mod:`planner.api`, :mod:`planner.presentation.view` and :mod:`planner.trajectory.optimize`. It imports only ``scenes``,
so every planner module can use it without an import cycle.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from pathlib import Path

__all__ = ["example_scenarios", "load", "world_and_field"]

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
