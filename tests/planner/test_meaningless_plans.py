"""Plans of physically meaningless requests are refused with the key, never "solved" nonsense:
a tilted start in a level-body space, a pure rotation in place, a threshold no pose crosses, an
information range that sees nothing; and the CLI reports such values as one line."""

import dataclasses
import re
import subprocess
import sys

import numpy as np
import pytest

import planner
from planner.sampling.core import DegenerateObjectiveError, PlanOptions
from planner.worlds import parse_scenario
from scenes import ScenarioError
from tests.helpers import ROOT, small_two_walls_yaml

BASE = small_two_walls_yaml(60, 200)
CAMERA = "camera: {model: cone, half_fov_deg: 45.0, max_range: 3.0}"
START = "start: {position: [1.0, 1.0, 1.2], yaw_deg: -90.0}"
GOAL = "goal: {position: [7.0, 1.0, 1.2], yaw_deg: -90.0}"
OBJECTIVE = "objective: {information_weight: 1.0, metric: trace}"


def _scenario(*replacements):
    text = BASE
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new)
    return parse_scenario(text)


@pytest.fixture(scope="module")
def scenario():
    return _scenario()


@pytest.mark.parametrize("space", ["xyz_yaw", "xyz_best_yaw"])
def test_tilted_start_attitude_is_refused_in_a_level_body_space(space):
    # 90 deg roll about x (0.7071 = cos 45 deg): the old code planned it as yaw 0
    sc = _scenario((START, "start: {position: [1.0, 1.0, 1.2], quaternion_wxyz: [0.7071, 0.7071, 0.0, 0.0]}"))
    with pytest.raises(ValueError, match=r"^start\.quaternion_wxyz: \[0\.707107, 0\.707107, 0\.0, 0\.0\] is tilted "
                                         rf"90 deg from a pure rotation about world \+z; the {space} space keeps the "
                                         r"body level"):
        planner.plan(sc, space=space)


@pytest.mark.slow
def test_level_quaternion_within_the_tolerance_plans(scenario):
    # yaw -90 deg written with four decimals (tilt 0): accepted, and the same yaw as yaw_deg -90
    sc = _scenario((START, "start: {position: [1.0, 1.0, 1.2], quaternion_wxyz: [0.7071, 0.0, 0.0, -0.7071]}"))
    r = planner.plan(sc)
    assert r.solved
    assert np.allclose(r.body_rotations[0], planner.plan(scenario).body_rotations[0], atol=1e-6)


def test_pure_rotation_in_place_is_refused():
    # start == goal with yaws -90 and 90: the old code returned solved, cost 0, negative information
    sc = _scenario((GOAL, "goal: {position: [1.0, 1.0, 1.2], yaw_deg: 90.0}"))
    with pytest.raises(ValueError, match=r"^goal\.position: equals start\.position \[1\.0, 1\.0, 1\.2\] with an "
                                         r"attitude turned by 180 deg: a pure rotation in place"):
        planner.plan(sc)


@pytest.mark.parametrize("threshold, where", [(1e200, "above"), (-1e200, "below")])
def test_threshold_no_pose_crosses_is_refused(threshold, where):
    sc = _scenario((OBJECTIVE, f"objective: {{information_weight: 1.0, metric: trace, threshold: {threshold!r}}}"))
    with pytest.raises(DegenerateObjectiveError,
                       match=rf"^objective\.threshold: {re.escape(repr(threshold))} lies {where} the range of trace "
                             r"\(field\) over \d+ random valid poses"):
        planner.plan(sc)


def test_threshold_beyond_the_stated_bound_is_refused_as_an_override(scenario):
    with pytest.raises(ValueError, match=r"^objective\.threshold: must be <= 1e\+250, got 1e\+300$"):
        planner.plan(scenario, threshold=1e300)
    with pytest.raises(ValueError, match=r"^planner\.min_information: must be >= -1e\+250, got -1e\+300$"):
        PlanOptions(min_information=-1e300)


@pytest.mark.slow
def test_threshold_inside_the_metric_range_still_plans(scenario):
    r = planner.plan(scenario)
    sc = dataclasses.replace(scenario, objective=dataclasses.replace(scenario.objective, threshold=r.threshold))
    assert planner.plan(sc).solved


def test_range_that_sees_no_landmark_is_degenerate_naming_max_range():
    sc = _scenario((CAMERA, "camera: {model: cone, half_fov_deg: 45.0, max_range: 0.05}"))
    with pytest.raises(DegenerateObjectiveError, match=r"^objective\.metric: trace \(field\) is zero at all .*; cause: "
                                                        r"the field is zero in every voxel; every landmark is further "
                                                        r"than the range cut-off 0\.05 m \(field\.max_range / "
                                                        r"camera\.max_range\)"):
        planner.plan(sc)


@pytest.mark.parametrize("old, new, pattern", [
    (CAMERA, "camera: {model: cone, half_fov_deg: 45.0, max_range: 3.0, pixel_noise: 1.0e-200}",
     r"^error: camera\.pixel_noise: must be >= 1e-06, got 1e-200$"),
    (CAMERA, "camera: {model: cone, half_fov_deg: 45.0, max_range: 3.0, focal_length_px: 1.0e+200}",
     r"^error: camera\.focal_length_px: must be <= 10000000\.0, got 1e\+200$"),
    (CAMERA, "camera: {model: cone, half_fov_deg: 45.0, max_range: 1.0e-300}",
     r"^error: camera\.max_range: must be >= 0\.001, got 1e-300$"),
    (CAMERA, "camera: {model: cone, half_fov_deg: 1.0e-4, max_range: 3.0}",
     r"^error: camera\.half_fov_deg: must be in \[2\.0, 178\.0\] deg"),
])
@pytest.mark.slow
def test_cli_reports_meaningless_values_in_one_line(tmp_path, old, new, pattern):
    path = tmp_path / "s.yaml"
    path.write_text(BASE.replace(old, new))
    r = subprocess.run([sys.executable, "-m", "planner", "run", str(path), "--out", str(tmp_path / "out"), "--no-plot",
                        "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and re.search(pattern, lines[0]), r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "out").exists()


def test_schema_errors_of_the_planning_scenario_name_their_key():
    with pytest.raises(ScenarioError, match=r"^trajectory\.max_speed: must be >= 0\.001, got 1e-300$"):
        parse_scenario(BASE + "trajectory: {max_speed: 1.0e-300}\n")
