"""The "your own map" walkthrough (docs/guide/own-map-walkthrough.md) runs as written: its code blocks, in
order, in an empty folder (issue 28, item 9). Python blocks run as scripts, a YAML block whose
first line is ``# NAME`` is written to NAME, each line of a bash block is a command
(``python`` is this interpreter)."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys

import pytest

from tests.helpers import ROOT

pytest.importorskip("pycolmap")
pytest.importorskip("plotly")

PAGE = ROOT / "docs" / "guide" / "own-map-walkthrough.md"
BLOCK = re.compile(r"^```(\w+)\n(.*?)^```$", re.S | re.M)


def blocks():
    """``[(language, code)]`` of the page, in order."""
    return [(m.group(1), m.group(2)) for m in BLOCK.finditer(PAGE.read_text(encoding="utf-8"))]


def test_page_has_the_steps():
    langs = [lang for lang, _ in blocks()]
    assert langs == ["python", "python", "yaml", "bash", "python"]
    bash = blocks()[3][1]
    for command in ("python -m planner run", "python -m planner evaluate", "python -m planner view"):
        assert command in bash
    assert "camera_centres: camera_centres.txt" in blocks()[2][1]


@pytest.mark.slow
def test_walkthrough_runs_end_to_end(tmp_path):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    outputs = []
    for k, (lang, code) in enumerate(blocks()):
        if lang == "python":
            script = tmp_path / f"block{k}.py"
            script.write_text(code)
            proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True,
                                  text=True, timeout=300)  # fmt: skip
            assert proc.returncode == 0, f"block {k}:\n{proc.stderr[-3000:]}"
            outputs.append(proc.stdout)
        elif lang == "yaml":
            name = code.splitlines()[0].lstrip("# ").strip()
            (tmp_path / name).write_text(code)
        elif lang == "bash":
            for line in code.strip().splitlines():
                argv = shlex.split(line)
                assert argv[0] == "python", line
                proc = subprocess.run([sys.executable, *argv[1:]], cwd=tmp_path, env=env, capture_output=True,
                                      text=True, timeout=300)  # fmt: skip
                assert proc.returncode == 0, f"{line}:\n{proc.stderr[-3000:]}"
                outputs.append(proc.stdout)
        else:
            raise AssertionError(f"block {k}: unknown language {lang!r}")
    out = tmp_path / "out" / "plan"
    for name in ("result.json", "path.csv", "scenario.yaml", "plan.png", "localization.json", "view.html"):
        assert (out / name).is_file(), name
    result = json.loads((out / "result.json").read_text())
    assert result["solved"] is True
    a = result["stats"]["landmarks_alignment"]
    # the survey's model is the room at half size in a gauge of its own; its camera centres are exact
    assert a["n_matched"] == a["n_inliers"] == 24 and abs(a["landmarks.scale"] - 2.0) < 1e-9
    assert a["residual_rms_m"] < 1e-6  # the known centres are written with 1e-9 m digits
    assert "alignment: 24 of 24 images, scale 2.0000, residual rms" in outputs[-1]
    assert re.search(r"^localization: \d+ poses, failure rate \d+\.\d %$", outputs[-1], re.M), outputs[-1]
    localization = json.loads((out / "localization.json").read_text())
    assert localization["poses"] > 0 and 0.0 <= localization["failure_rate"] <= 1.0
