"""Architecture rules of the tree, checked on the sources with ``ast`` (nothing is imported).

- No import cycle among the project's modules, imports inside functions included.
- No module over 800 lines unless its first line is a comment giving the reason
  (``# reason: ...``).
- The package layering ``field <- scenes <- planner`` (benchmarks on top) holds.
"""

from __future__ import annotations

import ast
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("field", "scenes", "planner", "benchmarks")
MAX_LINES = 800
LAYER = {"field": 0, "scenes": 1, "planner": 2, "benchmarks": 3}


def project_modules():
    """Dotted module name -> file path of every module of the packages."""
    mods = {}
    for pkg in PACKAGES:
        for folder, dirs, files in os.walk(ROOT / pkg):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            for name in files:
                if name.endswith(".py"):
                    path = Path(folder) / name
                    dotted = ".".join(path.relative_to(ROOT).with_suffix("").parts)
                    mods[dotted.removesuffix(".__init__")] = path
    return mods


def import_graph(mods):
    """Module -> set of project modules it imports (anywhere in the file, relative imports
    resolved; ``from pkg import sub`` names the submodule, ``from pkg import name`` the package)."""
    graph = {}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = name.split(".") if is_pkg else name.split(".")[:-1]
                    parts = parts[: len(parts) - (node.level - 1)]
                    base = ".".join(parts + ([node.module] if node.module else []))
                else:
                    base = node.module
                for a in node.names:
                    sub = f"{base}.{a.name}"
                    targets.add(sub if sub in mods else base)
        graph[name] = {t for t in targets if t in mods and t != name}
    return graph


def find_cycle(graph):
    """One import cycle as a list of modules (first == last), or None."""
    state = {}
    stack = []

    def visit(v):
        state[v] = 1
        stack.append(v)
        for w in sorted(graph[v]):
            if state.get(w) == 1:
                return stack[stack.index(w):] + [w]
            if w not in state:
                found = visit(w)
                if found:
                    return found
        stack.pop()
        state[v] = 2
        return None

    for v in sorted(graph):
        if v not in state:
            found = visit(v)
            if found:
                return found
    return None


def test_find_cycle_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycle():
    mods = project_modules()
    assert {"field", "scenes.scenario", "planner.sampling.core"} <= set(mods)
    cycle = find_cycle(import_graph(mods))
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_packages_import_only_downwards():
    graph = import_graph(project_modules())
    bad = [f"{m} -> {t}" for m, ts in graph.items() for t in ts
           if LAYER[t.split(".")[0]] > LAYER[m.split(".")[0]]]
    assert not bad, bad


def test_no_module_over_800_lines_without_a_reason():
    long = []
    for name, path in project_modules().items():
        lines = path.read_text(encoding="utf-8").splitlines()
        if len(lines) > MAX_LINES and not (lines and lines[0].startswith("# reason:") and len(lines[0]) > 12):
            long.append(f"{name} ({len(lines)} lines)")
    assert not long, long


def test_generated_info_quadratic_kernel_matches_its_generator(repo_root):
    from field import _gen_info_quadratic as gen

    committed = (repo_root / "field" / "_k_build_info_quadratic.py").read_text(encoding="utf-8")
    assert gen.generate() == committed, "run `python -m field._gen_info_quadratic` (or fix the generator)"


def _is_private(module):
    return any(part.startswith("_") and not part.startswith("__") for part in module.split("."))


def cross_package_private_imports(graph):
    """``importer -> imported`` where a module imports a private module (a dotted path with a
    ``_name`` part) of another top-level package."""
    return sorted(f"{m} -> {t}" for m, ts in graph.items() for t in ts
                  if t.split(".")[0] != m.split(".")[0] and _is_private(t))


def test_cross_package_private_import_rule_finds_one():
    assert cross_package_private_imports({"planner.x": {"field._k_common", "field.kernels"}}) == [
        "planner.x -> field._k_common"]
    assert cross_package_private_imports({"field.x": {"field._k_common"}}) == []


def test_no_import_of_another_packages_private_module():
    bad = cross_package_private_imports(import_graph(project_modules()))
    assert not bad, bad


#: The planner's subsystems (one subpackage each) and the modules at its top: the scenario
#: layer (``api``, ``worlds``), the CLI and the named limits.
PLANNER_SUBPACKAGES = ("sampling", "trajectory", "evaluation", "presentation", "results")
PLANNER_TOP_MODULES = ("__init__", "__main__", "api", "worlds", "cli", "limits")


def test_planner_is_split_by_subsystem():
    planner = ROOT / "planner"
    subpackages = sorted(p.name for p in planner.iterdir() if (p / "__init__.py").is_file())
    top = sorted(p.stem for p in planner.glob("*.py"))
    assert subpackages == sorted(PLANNER_SUBPACKAGES)
    assert top == sorted(PLANNER_TOP_MODULES), "a new planner module belongs in one of the subpackages"


def test_results_do_not_import_presentation():
    graph = import_graph(project_modules())
    bad = sorted(f"{m} -> {t}" for m, ts in graph.items() for t in ts
                 if m.startswith("planner.results") and t.startswith("planner.presentation"))
    assert not bad, bad
