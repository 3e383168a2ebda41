"""Planner on real scenes scenarios (scenes + field) and the command line."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

scenes = pytest.importorskip("scenes")

from planner import plan  # noqa: E402
from planner.api import example_scenarios  # noqa: E402
from planner.cli import main  # noqa: E402
from tests.helpers import ROOT as HELPERS_ROOT  # noqa: E402
from tests.helpers import small_two_walls_yaml  # noqa: E402

ROOT = HELPERS_ROOT

SMALL = small_two_walls_yaml(landmarks=600, max_iterations=150)


@pytest.fixture(scope="module")
def small_yaml(tmp_path_factory):
    p = tmp_path_factory.mktemp("scn") / "small.yaml"
    p.write_text(SMALL)
    return p


def test_plan_yaml_path_and_overrides(small_yaml):
    r = plan(small_yaml, seed=4, max_iterations=80)
    assert r.solved and r.seed == 4 and r.iterations == 80 and r.name == "small_two_walls"
    K = len(r.positions)
    assert r.positions.shape == (K, 3) and r.rotations.shape == (K, 3, 3) and r.information.shape == (K,)
    assert r.path_length > 6.0 - 1e-9 and r.planning_time > 0
    # reproducible: same seed + iteration limit
    again = plan(small_yaml, seed=4, max_iterations=80)
    np.testing.assert_array_equal(r.positions, again.positions)
    # information metric matches the scenario's field at the returned poses
    from planner.worlds import load_scenario
    from scenes import build_field, build_world

    sc = load_scenario(small_yaml)
    world = build_world(sc)
    f = build_field(sc, world)
    np.testing.assert_allclose(f.metric(r.positions, r.rotations, interpolation="trilinear", outside="clip"),
                               r.information, rtol=1e-9, atol=1e-9)
    assert np.all(world.collision.is_valid_many(r.positions, r.body_rotations))


def test_perception_aware_on_scene(small_yaml):
    """Start and goal see the south wall; the straight path is fine for length, the camera not."""
    base = plan(small_yaml, information_weight=0.0, seed=3)
    aware = plan(small_yaml, information_weight=1.0, seed=3)
    assert base.solved and aware.solved
    assert aware.information_min >= 2.0 * base.information_min
    assert aware.path_length <= 1.5 * base.path_length


@pytest.mark.slow
def test_pointcloud_backend_with_occlusion(small_yaml):
    r = plan(small_yaml, backend="pointcloud", occlusion=True, max_iterations=20, information_weight=1.0)
    assert r.solved and r.backend == "pointcloud" and np.all(np.isfinite(r.information))


def test_bad_overrides_raise(small_yaml, tmp_path):
    with pytest.raises(ValueError, match="planner.name"):
        plan(small_yaml, planner="dijkstra")
    with pytest.raises(ValueError, match="objective.metric"):
        plan(small_yaml, metric="volume")
    explicit = tmp_path / "explicit.yaml"
    explicit.write_text(SMALL.replace("field: {voxel_size: 0.5}", "field: {voxel_size: 0.5, kernel: trace}"))
    with pytest.raises(ValueError, match="field.kernel"):  # an explicit trace field cannot answer logdet
        plan(explicit, metric="logdet")
    with pytest.raises(ValueError, match="unknown override"):
        plan(small_yaml, colour="red")


def test_auto_kernel_follows_the_metric(small_yaml, tmp_path):
    """``field.kernel: auto`` (the default) builds the cheapest kernel the planned metric needs,
    also when the metric is an override; an explicit kernel that cannot answer is a ScenarioError."""
    from planner.worlds import load_scenario
    from scenes import ScenarioError

    sc = load_scenario(small_yaml)
    assert sc.field.kernel == "auto" and sc.field_kernel == "trace"  # objective.metric: trace
    r = plan(small_yaml, metric="logdet", max_iterations=20)
    assert r.solved and r.metric == "logdet" and np.all(np.isfinite(r.information) | (r.information == -np.inf))
    assert r.scenario["objective"]["metric"] == "logdet"
    bad = tmp_path / "bad.yaml"
    bad.write_text(SMALL.replace("field: {voxel_size: 0.5}", "field: {voxel_size: 0.5, kernel: position_trace}"))
    with pytest.raises(ScenarioError, match="^objective.metric: 'trace' is not answered"):
        load_scenario(bad)


def test_examples_are_listed():
    ex = example_scenarios()
    assert {"room", "two_walls"} <= set(ex)


@pytest.mark.slow
def test_cli_run_writes_results(small_yaml, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(small_yaml), "--out", str(out), "--seed", "2", "--time-limit", "10",
                 "--max-iterations", "60", "--information-weight", "0.5"])
    cap = capsys.readouterr()
    assert code == 0
    assert "solved by rrtstar" in cap.out and cap.out.count("\n") == 1
    assert "[planner]" in cap.err and "best cost" in cap.err
    data = json.loads((out / "result.json").read_text())
    assert data["seed"] == 2 and data["information_weight"] == 0.5 and data["iterations"] == 60
    assert (out / "path.csv").exists() and (out / "plan.png").exists()
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_cli_errors_and_unsolved(small_yaml, tmp_path, capsys):
    assert main(["run", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")
    bad = tmp_path / "bad.yaml"
    bad.write_text(SMALL.replace("time_limit: 20.0", "time_limit: -3"))
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "time_limit" in err[0]
    assert main(["run", str(small_yaml), "--out", str(tmp_path / "o"), "--planner", "astar"]) == 1
    assert "planner.name" in capsys.readouterr().err
    # start in collision (inside the south wall): the scenario check names the field
    coll = tmp_path / "coll.yaml"
    coll.write_text(SMALL.replace("position: [1.0, 1.0, 1.2]", "position: [1.0, 0.0, 1.2]"))
    assert main(["run", str(coll), "--out", str(tmp_path / "o")]) == 1
    assert "start" in capsys.readouterr().err
    # zero time limit: planner does not run, unsolved (exit 2), reason on stdout
    assert main(["run", str(small_yaml), "--out", str(tmp_path / "z"), "--time-limit", "0", "--quiet"]) == 2
    assert "time limit" in capsys.readouterr().out


@pytest.mark.slow
def test_cli_subprocess_list_and_clean_output(small_yaml, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-m", "planner", "list"], capture_output=True, text=True, timeout=120,
                         env=env, cwd=ROOT)
    assert out.returncode == 0
    for word in ("rrtstar", "prmstar", "bitstar", "trace", "logdet", "min_eig", "room", "two_walls"):
        assert word in out.stdout
    out = subprocess.run([sys.executable, "-m", "planner", "run", str(small_yaml), "--out", str(tmp_path / "r"),
                          "--max-iterations", "40", "--quiet"], capture_output=True, text=True, timeout=120, env=env,
                         cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "leaked" not in out.stderr and "nanobind" not in out.stderr
    assert out.stdout.count("\n") == 1


@pytest.mark.slow
def test_cli_evaluate_saved_plan(small_yaml, tmp_path, capsys):
    """run -> evaluate: localization.json from the saved scenario and path; reproducible; errors."""
    out = tmp_path / "plan"
    assert main(["run", str(small_yaml), "--out", str(out), "--seed", "1", "--max-iterations", "60", "--quiet",
                 "--no-plot"]) == 0  # fmt: skip
    assert (out / "scenario.yaml").is_file()
    capsys.readouterr()
    assert main(["evaluate", str(out), "--seed", "3"]) == 0
    cap = capsys.readouterr()
    assert "failure rate" in cap.out and cap.out.count("\n") == 1
    first = json.loads((out / "localization.json").read_text())
    assert first["seed"] == 3 and first["poses"] > 10 and 0.0 <= first["failure_rate"] <= 1.0
    assert main(["evaluate", str(out), "--seed", "3"]) == 0
    assert json.loads((out / "localization.json").read_text()) == first
    capsys.readouterr()
    assert main(["evaluate", str(tmp_path / "missing")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: result_dir:") and err.count("\n") == 1
    assert main(["evaluate", str(out), "--spacing", "0"]) == 1
