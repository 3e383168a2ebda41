"""The documentation: the README's size and quickstart, the MkDocs site, the generated benchmark pages."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys

import pytest

from tests.helpers import ROOT

README = ROOT / "README.md"
CI_RUN = ROOT / ".ci" / "run"
BENCHMARK_PAGES = ROOT / "docs" / "benchmarks"
#: The quickstart's first command: plan the built-in room scenario, write results and a picture.
PLAN_COMMAND = ("python3 -m venv .venv && .venv/bin/pip install -q -e '.[fast]' && .venv/bin/python -m planner run "
                "scenes/examples/room.yaml --out out/room")  # fmt: skip
README_MAX_LINES = 300


def _generator():
    spec = importlib.util.spec_from_file_location("gen_benchmark_pages", ROOT / "docs" / "gen_benchmark_pages.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _quickstart_commands():
    text = README.read_text(encoding="utf-8")
    section = text.split("\n## Quickstart\n", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def _ci_commands():
    lines = [line.strip() for line in CI_RUN.read_text(encoding="utf-8").splitlines()]
    return [line for line in lines if line.startswith("python3 -m venv .venv")]


def test_readme_is_at_most_300_lines():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines, more than {README_MAX_LINES}"


def test_readme_quickstart_is_the_plan_command_and_the_command_ci_runs():
    commands = _quickstart_commands()
    ci = _ci_commands()
    assert len(commands) == 2, commands
    assert commands[0] == PLAN_COMMAND
    assert ci == [commands[1]], (ci, commands[1])
    assert commands[1] == "python3 -m venv .venv && .venv/bin/pip install -q -e '.[test]' && .venv/bin/python -m pytest -q -n 2"


def test_benchmark_pages_hold_no_hand_copied_table():
    """Every table of a benchmark page comes from the generator: the page sources hold none."""
    pages = sorted(BENCHMARK_PAGES.glob("*.md"))
    assert len(pages) >= 9, pages
    for page in pages:
        for i, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
            assert not line.lstrip().startswith("|"), f"{page.name}:{i}: a table row in the page source: {line[:60]}"


def test_every_benchmark_page_renders_and_every_placeholder_is_filled():
    gen = _generator()
    for page in sorted(BENCHMARK_PAGES.glob("*.md")):
        out = gen.render(page.read_text(encoding="utf-8"))
        assert "<!-- generated:" not in out and "{{" not in out, page.name
    # the generator fills the pages' tables: every benchmark page but the index has one after rendering
    rendered = {p.name: gen.render(p.read_text(encoding="utf-8")) for p in BENCHMARK_PAGES.glob("*.md")}
    for name, text in rendered.items():
        if name != "index.md":
            assert "\n|---|" in text, f"{name}: no generated table"


def test_benchmark_tables_follow_the_json(tmp_path):
    """A changed JSON value shows on the page: the numbers are read from the results, not typed in."""
    gen = _generator()
    results = tmp_path / "results"
    shutil.copytree(gen.RESULTS, results, ignore=shutil.ignore_patterns("*.png", "*.log", "metric_validity_poses.json"))
    page = (BENCHMARK_PAGES / "planner_backends.md").read_text(encoding="utf-8")
    assert "**33.7x**" in gen.render(page)  # the recorded run
    d = json.loads((results / "planner_backends.json").read_text())
    d["planning_time_ratio"] = 12.25
    d["backends"]["pointcloud"]["us_per_motion_cost_call"] = 4321.0
    (results / "planner_backends.json").write_text(json.dumps(d))
    out = gen.render(page, results)
    assert "**12.2x**" in out and "| pointcloud | 6.42 | 4.32e+03 |" in out
    assert "33.7x" not in out

    run = results / "planning_centred" / "results.json"
    d = json.loads(run.read_text())
    d["comparison"][0]["median_error_reduction"] = 0.123
    d["comparison"][0]["pass"] = False
    run.write_text(json.dumps(d))
    out = gen.render((BENCHMARK_PAGES / "planning.md").read_text(encoding="utf-8"), results)
    assert "| room | field_position_trace | 12 % | 0.00 | 1.29 | inf | MISS |" in out
    assert "`field_position_trace`: the localization target holds on 5 of 6 scenarios" in out


def test_a_broken_placeholder_or_missing_json_is_an_error(tmp_path):
    gen = _generator()
    with pytest.raises(gen.GenerationError, match="unknown generated block 'no.such'"):
        gen.render("<!-- generated: no.such -->\n")
    with pytest.raises(gen.GenerationError, match="unknown generated value 'no.such'"):
        gen.render("a {{ no.such }} b")
    with pytest.raises(gen.GenerationError, match=r"benchmark results .*planner_backends\.json"):
        gen.render("<!-- generated: backends.table -->\n", tmp_path)


def test_every_picture_is_shown_on_a_page():
    gen = _generator()
    pages = [p for p in (ROOT / "docs").rglob("*.md")]
    text = "\n".join(gen.render(p.read_text(encoding="utf-8")) for p in pages)
    pictures = gen.benchmark_pictures() + [p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.png")]
    assert pictures
    for rel in pictures:
        name = rel.split("/", 1)[1] if rel.startswith("docs/") else rel.removeprefix("benchmarks/")
        assert f"{name})" in text, f"{rel} is not shown on any docs page"


@pytest.mark.slow
def test_mkdocs_build_strict(tmp_path):
    """``mkdocs build --strict`` passes: no broken link, reference, docstring or placeholder."""
    for module in ("mkdocs", "material", "mkdocstrings_handlers.python"):
        if importlib.util.find_spec(module.split(".")[0]) is None or (
            "." in module and importlib.util.find_spec(module) is None
        ):
            pytest.skip(f"{module} is not installed (pip install mkdocs mkdocs-material mkdocstrings-python)")
    site = tmp_path / "site"
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(site)], cwd=ROOT,
                          capture_output=True, text=True, timeout=240,
                          env=dict(os.environ, NO_MKDOCS_2_WARNING="1"))  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (site / "index.html").exists()
    page = (site / "benchmarks" / "planner_backends" / "index.html").read_text(encoding="utf-8")
    assert "33.7x" in page and "<table>" in page
    api = (site / "api" / "information-field" / "index.html").read_text(encoding="utf-8")
    assert "InformationField" in api and "build" in api
    assert (site / "benchmarks" / "results" / "planning" / "localization_cdf.png").exists()
