"""Progress of ``optimize`` (issue 28, item 2): samples from the L-BFGS-B rounds and the CLI's lines."""

from __future__ import annotations

import re

import numpy as np

from planner.cli import main
from planner.trajectory.optimize import OptimizeProgress, optimize_trajectory


def test_progress_samples_follow_the_rounds():
    samples = []
    r = optimize_trajectory("room", init="straight", max_iterations=5, max_rounds=2, on_progress=samples.append)
    assert r.solved
    assert samples and all(isinstance(p, OptimizeProgress) for p in samples)
    finals = [p for p in samples if p.final]
    assert [p.round for p in finals] == list(range(1, r.stats["rounds"] + 1))
    assert finals[-1].iterations == r.iterations
    its = [p.iterations for p in samples]
    assert its == sorted(its) and all(np.isfinite(p.cost) for p in samples)
    el = [p.elapsed for p in samples]
    assert el == sorted(el) and el[-1] <= r.optimization_time
    # the last sample is the result's trajectory: the same minimum at the same samples, the same cost
    assert finals[-1].information_min == r.information_min
    assert abs(finals[-1].cost - r.cost["total"]) <= 1e-9 * max(1.0, abs(r.cost["total"]))


LINE = re.compile(r"^\[optimize\] +\d+\.\d\d s  round \d  iterations +\d+  cost [-+0-9.e]+  \w+ min \S+")


def test_cli_prints_progress_lines_unless_quiet(tmp_path, capsys):
    args = ["optimize", "room", "--init", "straight", "--max-iterations", "5", "--no-plot"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err.splitlines()
    lines = [line for line in err if line.startswith("[optimize]")]
    assert lines and all(LINE.match(line) for line in lines), err
    assert main([*args, "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert not [line for line in capsys.readouterr().err.splitlines() if line.startswith("[")]
