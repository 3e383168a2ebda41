"""Conventions of what the planner writes and prints: CSV columns that name the quaternion order
and the frame (old headers still read), trajectory.csv with the body attitude, information
printed only where it means something, numbers rounded for people."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from planner.results.csvio import PATH_COLUMNS, TRAJECTORY_COLUMNS, parse_poses_csv
from planner.results.result import PlanResult, information_text
from planner.trajectory.optimize import TrajectoryResult
from planner.worlds import scenario_from_dict
from scenes import EXAMPLES_DIR, ScenarioError

ROW_PATH = "1,2,3,1,0,0,0,0.7071067812,0,0,0.7071067812,5.5"
ROW_TRAJ_OLD = "0.5,1,2,3,1,0,0,0"


def test_the_csv_columns_name_the_frame_and_the_scalar_first_order():
    assert PATH_COLUMNS == ("x", "y", "z", "cam_qw", "cam_qx", "cam_qy", "cam_qz", "body_qw", "body_qx", "body_qy",
                            "body_qz", "information")  # fmt: skip
    assert TRAJECTORY_COLUMNS == ("t",) + PATH_COLUMNS


@pytest.mark.parametrize("header", [",".join(PATH_COLUMNS), "x,y,z,qw,qx,qy,qz,bw,bx,by,bz,information"])
def test_path_csv_reads_with_the_new_and_the_old_header(header):
    cols = parse_poses_csv(f"{header}\n{ROW_PATH}\n".encode(), Path("path.csv"), "path")
    assert set(cols) == set(PATH_COLUMNS)
    np.testing.assert_array_equal(cols.positions, [[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(cols.quaternions("cam"), [[1.0, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(cols.quaternions("body"), [[0.7071067812, 0.0, 0.0, 0.7071067812]])
    assert cols["information"].tolist() == [5.5]


def test_trajectory_csv_reads_with_the_new_and_the_old_header():
    new = parse_poses_csv(f"{','.join(TRAJECTORY_COLUMNS)}\n0.5,{ROW_PATH}\n".encode(), Path("trajectory.csv"), "p")
    assert new["t"].tolist() == [0.5] and new.quaternions("body") is not None
    old = parse_poses_csv(f"t,x,y,z,qw,qx,qy,qz\n{ROW_TRAJ_OLD}\n".encode(), Path("trajectory.csv"), "p")
    assert sorted(old) == sorted(["t", "x", "y", "z", "cam_qw", "cam_qx", "cam_qy", "cam_qz"])
    assert old.quaternions("body") is None and "information" not in old


def test_a_header_of_no_layout_is_refused_naming_the_file():
    with pytest.raises(ValueError, match=r"^path: path\.csv is not a path\.csv written by the planner \(header line\)$"):
        parse_poses_csv(b"x,y,z,qx,qy,qz,qw\n1,2,3,0,0,0,1\n", Path("path.csv"), "path")


def test_information_text_flags_a_negative_lobe_and_rounds():
    assert information_text("position_trace", -0.25) == "0 (negative: the visibility model's lobe)"
    assert information_text("trace", 123456.789) == "1.235e+05"
    assert information_text("position_trace", 0.123456) == "0.1235"
    assert information_text("logdet", -3.14159) == "-3.142"  # a log-determinant may be negative
    assert information_text("position_trace", math.nan) == "n/a"
    assert information_text("my_own_metric", -2.0) == "-2"  # unknown metric: as it is


def _plan(information_min, information_mean):
    z3, z33 = np.zeros((0, 3)), np.zeros((0, 3, 3))
    return PlanResult(
        solved=True, exact=True, status="exact", message="", positions=z3, rotations=z33, body_rotations=z33,
        waypoints=z3, information=np.zeros(0), information_min=information_min, information_mean=information_mean,
        path_length=7.123456, cost=8.5, information_cost=1.0, planning_time=1.5, iterations=100, planner="rrtstar",
        space="xyz_yaw", metric="position_trace", shaping="threshold", backend="field", threshold=1.0,
        length_weight=1.0, information_weight=1.0, seed=3, cost_trace=np.zeros((0, 3)), versions={}, options={},
        name="room")  # fmt: skip


def test_plan_summary_flags_negative_information():
    s = _plan(-0.0123, 41.98765).summary()
    assert s == ("room: solved by rrtstar in 1.50 s, 100 iterations, length 7.12 m, cost 8.500, position_trace min 0 "
                 "(negative: the visibility model's lobe) mean 41.99 (seed 3)")  # fmt: skip
    assert "min 2.5 mean" in _plan(2.5, 3.0).summary()


def test_trajectory_summary_flags_negative_information():
    z3 = np.zeros((0, 3))
    r = TrajectoryResult(
        solved=True, status="ok", message="", times=np.zeros(0), positions=z3, rotations=np.zeros((0, 3, 3)),
        body_rotations=np.zeros((0, 3, 3)), information=np.zeros(0), information_min=-1e-3, information_mean=5.0,
        initial_information_min=-0.5, path_length=8.0, duration=11.2, max_speed=1.0, max_acceleration=0.5, cost={},
        iterations=200, optimization_time=0.9, seed=0, init="straight", metric="position_trace", name="colmap_room")
    s = r.summary()
    assert s.endswith("position_trace min 0 (negative: the visibility model's lobe) (initial 0 (negative: the "
                      "visibility model's lobe)) (seed 0)")  # fmt: skip


def test_bounds_in_messages_are_rounded_for_people():
    d = {"name": "m", "scene": {"mesh": f"{EXAMPLES_DIR}/colmap_room/room.ply"},  # float32 vertices at -0.1
         "start": {"position": [20.0, 1.0, 1.0]}, "goal": {"position": [5.0, 1.0, 1.0]}}
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(d)
    assert str(info.value) == ("start.position: outside the bounds [-0.1, -0.1, -0.1] .. [10.1, 6.1, 3.1], "
                               "got [20.0, 1.0, 1.0]")  # fmt: skip
