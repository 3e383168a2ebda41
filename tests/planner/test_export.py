"""Export of plans and trajectories (planner.results.export, ``python -m planner export``): TUM, EuRoC and
ROS 2 bags, each read back by an independent reader (evo, rosbags)."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

from field.rotations import matrix_to_quat_wxyz, quat_wxyz_to_matrix, wxyz_to_xyzw, xyzw_to_wxyz
from planner.cli import main
from planner.results.export import DEFAULT_OUT, EUROC_HEADER, export_result

file_interface = pytest.importorskip("evo.tools.file_interface")
rosbag2 = pytest.importorskip("rosbags.rosbag2")

#: Golden rotations with hand-written scalar-last quaternions: 90 deg about +z, 120 deg about (1, 1, 1).
RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
RZ90_XYZW = [0.0, 0.0, 0.7071067811865476, 0.7071067811865476]
R111 = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
R111_XYZW = [0.5, 0.5, 0.5, 0.5]


@pytest.fixture(scope="module")
def plan_folder(tmp_path_factory):
    from planner import plan

    r = plan("room", max_iterations=200, seed=0)
    assert r.solved, r.message
    d = tmp_path_factory.mktemp("plan") / "res"
    r.save(d, plot=False)
    return d


@pytest.fixture(scope="module")
def trajectory(tmp_path_factory):
    from planner.trajectory.optimize import optimize_trajectory

    tr = optimize_trajectory("room", init="straight", max_iterations=3, max_rounds=1)
    assert tr.solved, tr.message
    d = tmp_path_factory.mktemp("traj") / "res"
    tr.save(d, plot=False)
    return tr, d


def _csv(path):
    rows = list(csv.reader(io.StringIO(path.read_text())))
    return rows[0], np.array(rows[1:], dtype=np.float64)


def _path_times(a, speed=0.5, angular_speed=0.5):
    """Independent timing of path.csv rows: each segment max(length / speed, angle / angular_speed)."""
    t = [0.0]
    for p, q in zip(a[:-1], a[1:]):
        R = quat_wxyz_to_matrix(p[3:7]).T @ quat_wxyz_to_matrix(q[3:7])
        angle = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))
        t.append(t[-1] + max(np.linalg.norm(q[:3] - p[:3]) / speed, angle / angular_speed))
    return np.array(t)


def _same_quats(got_wxyz, want_wxyz, atol):
    """Equal as rotations (q and -q are the same): compare with the sign of w >= 0."""
    g = np.where(got_wxyz[:, :1] < 0, -got_wxyz, got_wxyz)
    w = np.where(want_wxyz[:, :1] < 0, -want_wxyz, want_wxyz)
    np.testing.assert_allclose(g, w, rtol=0, atol=atol)


def _golden_folder(tmp_path, xs=(1.0, 2.0)):
    """A plan folder of hand-written poses at ``x = xs`` (y 3, z 1.5): camera R111, body RZ90."""
    from planner.results.result import write_run_folder

    wxyz_c, wxyz_b = xyzw_to_wxyz(R111_XYZW), xyzw_to_wxyz(RZ90_XYZW)
    lines = ["x,y,z,qw,qx,qy,qz,bw,bx,by,bz,information"]
    for x in xs:
        lines.append(",".join(repr(float(v)) for v in (x, 3.0, 1.5, *wxyz_c, *wxyz_b, 7.0)))
    meta = {"name": "golden", "solved": True, "status": "exact", "n_poses": len(xs)}
    return write_run_folder(tmp_path / "golden", {"path.csv": ("\n".join(lines) + "\n").encode()}, meta)


# ----------------------------------------------------------------------------- quaternion convention
def test_quaternion_order_helpers_golden():
    np.testing.assert_allclose(wxyz_to_xyzw(matrix_to_quat_wxyz(RZ90)), RZ90_XYZW, rtol=0, atol=1e-15)
    np.testing.assert_allclose(wxyz_to_xyzw(matrix_to_quat_wxyz(R111)), R111_XYZW, rtol=0, atol=1e-15)
    np.testing.assert_allclose(quat_wxyz_to_matrix(xyzw_to_wxyz(RZ90_XYZW)), RZ90, rtol=0, atol=1e-15)
    np.testing.assert_allclose(quat_wxyz_to_matrix(xyzw_to_wxyz(R111_XYZW)), R111, rtol=0, atol=1e-15)
    assert list(xyzw_to_wxyz([1.0, 2.0, 3.0, 4.0])) == [4.0, 1.0, 2.0, 3.0]
    assert list(wxyz_to_xyzw([4.0, 1.0, 2.0, 3.0])) == [1.0, 2.0, 3.0, 4.0]


def test_golden_pose_round_trip_through_every_format(tmp_path):
    d = _golden_folder(tmp_path)
    out, _ = export_result(d, "tum", out=tmp_path / "b.tum")  # body frame by default
    rows = [line for line in out.read_text().splitlines() if not line.startswith("#")]
    assert rows == ["0.0 1.0 3.0 1.5 0.0 0.0 0.7071067811865476 0.7071067811865476",
                    "2.0 2.0 3.0 1.5 0.0 0.0 0.7071067811865476 0.7071067811865476"]  # 1 m at 0.5 m/s
    out, _ = export_result(d, "tum", out=tmp_path / "c.tum", frame="camera", speed=2.0, start_time=10.0)
    rows = [line for line in out.read_text().splitlines() if not line.startswith("#")]
    assert rows == ["10.0 1.0 3.0 1.5 0.5 0.5 0.5 0.5", "10.5 2.0 3.0 1.5 0.5 0.5 0.5 0.5"]
    out, _ = export_result(d, "euroc", out=tmp_path / "b.csv")
    lines = out.read_text().splitlines()
    assert lines[0] == EUROC_HEADER
    assert lines[2:] == ["0,1.0,3.0,1.5,0.7071067811865476,0.0,0.0,0.7071067811865476",
                         "2000000000,2.0,3.0,1.5,0.7071067811865476,0.0,0.0,0.7071067811865476"]  # w first
    traj = file_interface.read_euroc_csv_trajectory(str(out))
    np.testing.assert_allclose(traj.orientations_quat_wxyz, [xyzw_to_wxyz(RZ90_XYZW)] * 2, rtol=0, atol=1e-15)
    out, _ = export_result(d, "rosbag2", out=tmp_path / "bag", frame="camera")
    msgs = _bag_messages(out)
    q = msgs["/plan/poses"][0][1].pose.orientation
    assert (q.x, q.y, q.z, q.w) == (0.5, 0.5, 0.5, 0.5)


def test_path_timing_turns_and_repeated_poses(tmp_path):
    from planner.results.result import write_run_folder

    wxyz = [matrix_to_quat_wxyz(R) for R in (np.eye(3), RZ90, RZ90, RZ90)]
    xs = (0.0, 0.0, 0.0, 3.0)  # a turn in place (pi / 2), the same pose again, 3 m straight
    lines = ["x,y,z,qw,qx,qy,qz,bw,bx,by,bz,information"]
    lines += [",".join(repr(float(v)) for v in (x, 0.0, 1.0, *q, *q, 1.0)) for x, q in zip(xs, wxyz)]
    meta = {"name": "turns", "solved": True, "status": "exact", "n_poses": 4}
    d = write_run_folder(tmp_path / "turns", {"path.csv": ("\n".join(lines) + "\n").encode()}, meta)
    _, poses = export_result(d, "tum", speed=1.5, angular_speed=math.pi / 4)
    np.testing.assert_allclose(poses.times, [0.0, 2.0, 4.0], rtol=0, atol=1e-12)  # the repeated pose dropped
    assert list(poses.stamps_ns) == [0, 2_000_000_000, 4_000_000_000]
    np.testing.assert_allclose(poses.positions[:, 0], [0.0, 0.0, 3.0])


# ----------------------------------------------------------------------------- read back by evo
@pytest.mark.parametrize("frame", ["body", "camera"])
def test_plan_as_tum_and_euroc_read_back_by_evo(plan_folder, tmp_path, frame):
    header, a = _csv(plan_folder / "path.csv")
    assert header[:11] == ["x", "y", "z", "cam_qw", "cam_qx", "cam_qy", "cam_qz", "body_qw", "body_qx", "body_qy",
                           "body_qz"]  # fmt: skip
    want_q = a[:, 7:11] if frame == "body" else a[:, 3:7]
    want_t = _path_times(a)
    assert len(a) >= 2 and np.all(np.diff(want_t) > 0)
    out, poses = export_result(plan_folder, "tum", out=tmp_path / "p.tum", frame=frame)
    assert poses.kind == "plan" and poses.frame == frame
    traj = file_interface.read_tum_trajectory_file(str(out))
    np.testing.assert_allclose(traj.positions_xyz, a[:, :3], rtol=0, atol=1e-9)
    _same_quats(traj.orientations_quat_wxyz, want_q, 1e-8)  # path.csv holds 9 significant digits
    np.testing.assert_allclose(traj.timestamps, want_t, rtol=1e-12, atol=1e-9)
    out, _ = export_result(plan_folder, "euroc", out=tmp_path / "p.csv", frame=frame)
    assert out.read_text().splitlines()[0] == EUROC_HEADER
    e = file_interface.read_euroc_csv_trajectory(str(out))
    np.testing.assert_allclose(e.positions_xyz, traj.positions_xyz, rtol=0, atol=1e-9)
    np.testing.assert_allclose(e.orientations_quat_wxyz, traj.orientations_quat_wxyz, rtol=0, atol=1e-9)
    np.testing.assert_allclose(e.timestamps, traj.timestamps, rtol=0, atol=1e-9)


def test_trajectory_body_and_camera_frames_read_back_by_evo(trajectory, tmp_path):
    tr, d = trajectory
    out, poses = export_result(d, "tum", out=tmp_path / "t.tum", frame="camera")
    assert poses.kind == "trajectory"
    header, a = _csv(d / "trajectory.csv")
    assert header == ["t", "x", "y", "z", "cam_qw", "cam_qx", "cam_qy", "cam_qz", "body_qw", "body_qx", "body_qy",
                      "body_qz", "information"] and len(a) == len(tr.times)  # fmt: skip
    cam = file_interface.read_tum_trajectory_file(str(out))
    np.testing.assert_allclose(cam.timestamps, a[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(cam.positions_xyz, a[:, 1:4], rtol=0, atol=1e-9)
    _same_quats(cam.orientations_quat_wxyz, a[:, 4:8], 1e-8)
    np.testing.assert_allclose(cam.timestamps, tr.times, rtol=1e-8, atol=0)  # trajectory.csv: 9 digits
    np.testing.assert_allclose(quat_wxyz_to_matrix(cam.orientations_quat_wxyz), tr.rotations, rtol=0, atol=1e-7)
    out, _ = export_result(d, "euroc", out=tmp_path / "t.csv")  # body: the optimizer's own R_world_body
    body = file_interface.read_euroc_csv_trajectory(str(out))
    np.testing.assert_allclose(body.timestamps, a[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(quat_wxyz_to_matrix(body.orientations_quat_wxyz), tr.body_rotations, rtol=0,
                               atol=1e-7)  # fmt: skip
    np.testing.assert_allclose(body.positions_xyz, cam.positions_xyz, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- ROS 2 bag
def _bag_messages(path):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    out = {}
    with rosbag2.Reader(path) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, ts.deserialize_cdr(raw, conn.msgtype), conn.msgtype))
    return out


@pytest.mark.parametrize("frame_id", [None, "odom"])
def test_plan_as_rosbag2_read_back_by_rosbags(plan_folder, tmp_path, frame_id):
    header, a = _csv(plan_folder / "path.csv")
    kwargs = {} if frame_id is None else {"frame_id": frame_id}
    out, poses = export_result(plan_folder, "rosbag2", out=tmp_path / "bag", **kwargs)
    msgs = _bag_messages(out)
    assert sorted(msgs) == ["/plan", "/plan/poses"]
    assert len(msgs["/plan"]) == 1 and len(msgs["/plan/poses"]) == len(a)
    stamp, plan_msg, msgtype = msgs["/plan"][0]
    assert msgtype == "nav_msgs/msg/Path" and plan_msg.header.frame_id == (frame_id or "map")
    assert len(plan_msg.poses) == len(a) and stamp == 0
    want_ns = np.round(_path_times(a) * 1e9).astype(np.int64)
    for k, (stamp, msg, msgtype) in enumerate(msgs["/plan/poses"]):
        assert msgtype == "geometry_msgs/msg/PoseStamped" and msg.header.frame_id == (frame_id or "map")
        assert stamp == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == poses.stamps_ns[k]
        assert abs(stamp - want_ns[k]) <= 1
        for m in (msg, plan_msg.poses[k]):
            p, q = m.pose.position, m.pose.orientation
            np.testing.assert_allclose([p.x, p.y, p.z], a[k, :3], rtol=0, atol=1e-9)
            _same_quats(np.array([[q.w, q.x, q.y, q.z]]), a[k : k + 1, 7:11], 1e-8)


def test_trajectory_as_rosbag2_read_back_by_rosbags(trajectory, tmp_path):
    """An optimized trajectory's bag: its own times (ns), the body attitude, the map frame."""
    tr, d = trajectory
    out, poses = export_result(d, "rosbag2", out=tmp_path / "tbag")
    msgs = _bag_messages(out)
    assert len(msgs["/plan"]) == 1 and len(msgs["/plan/poses"]) == len(tr.times)
    plan_msg = msgs["/plan"][0][1]
    assert plan_msg.header.frame_id == "map" and len(plan_msg.poses) == len(tr.times)
    for k, (stamp, msg, msgtype) in enumerate(msgs["/plan/poses"]):
        assert msgtype == "geometry_msgs/msg/PoseStamped" and msg.header.frame_id == "map"
        assert abs(stamp - tr.times[k] * 1e9) <= 1e-8 * tr.times[k] * 1e9 + 1  # trajectory.csv: 9 digits
        p, q = msg.pose.position, msg.pose.orientation
        np.testing.assert_allclose([p.x, p.y, p.z], tr.positions[k], rtol=0, atol=1e-7)
        np.testing.assert_allclose(quat_wxyz_to_matrix(np.array([q.w, q.x, q.y, q.z])), tr.body_rotations[k],
                                   rtol=0, atol=1e-7)  # fmt: skip


# ----------------------------------------------------------------------------- refusals
def test_existing_out_is_replaced_only_when_forced_and_ours(tmp_path):
    d = _golden_folder(tmp_path)
    foreign = tmp_path / "notes.txt"
    foreign.write_text("# my notes\n")
    for force in (False, True):
        with pytest.raises(ValueError, match=r"^out: .*notes\.txt exists"):
            export_result(d, "tum", out=foreign, force=force)
    assert foreign.read_text() == "# my notes\n"
    out, _ = export_result(d, "tum")
    assert out == d / DEFAULT_OUT["tum"]
    with pytest.raises(ValueError, match=r"^out: .* exists \(not overwritten; force"):
        export_result(d, "tum")
    out.write_text(out.read_text().replace("0.0 1.0 3.0", "9.0 1.0 3.0"))
    export_result(d, "tum", force=True)
    assert "\n0.0 1.0 3.0 1.5 " in out.read_text()
    with pytest.raises(ValueError, match=r"^out: .* is not a regular file"):
        export_result(d, "euroc", out=tmp_path)
    bag, _ = export_result(d, "rosbag2")
    with pytest.raises(ValueError, match=r"^out: .* exists \(not overwritten"):
        export_result(d, "rosbag2")
    export_result(d, "rosbag2", force=True, frame_id="odom")
    assert _bag_messages(bag)["/plan"][0][1].header.frame_id == "odom"
    other = tmp_path / "other_bag"
    other.mkdir()
    (other / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 8}\n")
    with pytest.raises(ValueError, match=r"^out: .*other_bag exists and is not an export of fisher-field-planner"):
        export_result(d, "rosbag2", out=other, force=True)
    assert sorted(p.name for p in other.iterdir()) == ["metadata.yaml"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_edited_foreign_or_unsolved_folder_is_refused(tmp_path):
    d = _golden_folder(tmp_path)
    text = (d / "path.csv").read_text()
    (d / "path.csv").write_text(text.replace("7.0\n", "8.0\n", 1))
    with pytest.raises(ValueError, match=r"^result_dir: .*path\.csv does not match result\.json \(run [0-9a-f]{32}\)"):
        export_result(d, "tum")
    (d / "path.csv").write_text(text)
    meta = json.loads((d / "result.json").read_text())
    (d / "result.json").write_text(json.dumps({**meta, "n_poses": 3}))
    with pytest.raises(ValueError, match=r"^result_dir: .*path\.csv holds 2 poses but result\.json says 3"):
        export_result(d, "euroc")
    (d / "result.json").write_text(json.dumps({**meta, "solved": False, "status": "approximate"}))
    with pytest.raises(ValueError, match=r"^result_dir: .* says the run was not solved \(status 'approximate'\)"):
        export_result(d, "euroc")
    (d / "result.json").write_text(json.dumps({k: v for k, v in meta.items() if k != "files"}))
    with pytest.raises(ValueError, match=r"^result_dir: .*result\.json has no run id and file digests"):
        export_result(d, "tum")
    with pytest.raises(FileNotFoundError, match=r"^result_dir: .*nowhere does not exist"):
        export_result(tmp_path / "nowhere", "tum")
    with pytest.raises(ValueError, match=r"^format: must be one of tum, euroc, rosbag2, got 'kml'"):
        export_result(d, "kml")
    with pytest.raises(ValueError, match=r"^speed: must be a finite number > 0, got -1"):
        export_result(_golden_folder(tmp_path / "g2"), "tum", speed=-1)
    with pytest.raises(ValueError, match=r"^frame: must be one of body, camera, got 'world'"):
        export_result(tmp_path / "g2" / "golden", "tum", frame="world")
    with pytest.raises(ValueError, match=r"^frame_id: must be 1 to 256 characters"):
        export_result(tmp_path / "g2" / "golden", "rosbag2", frame_id="map frame")
    assert not (d / DEFAULT_OUT["tum"]).exists() and not (d / DEFAULT_OUT["euroc"]).exists()


def test_more_poses_than_the_export_limit_are_refused_before_reading(tmp_path, monkeypatch):
    d = _golden_folder(tmp_path, xs=(1.0, 2.0, 3.0))
    monkeypatch.setattr("planner.limits.MAX_EXPORT_POSES", 2)
    with pytest.raises(ValueError, match=r"^result_dir: .*result\.json: 3 poses, more than the export limit 2$"):
        export_result(d, "tum")
    monkeypatch.setattr("planner.limits.MAX_EXPORT_POSES", 3)
    assert len(export_result(d, "tum")[1].times) == 3


def test_edited_scenario_of_a_trajectory_folder_is_refused(trajectory, tmp_path):
    import shutil

    _, src = trajectory
    d = shutil.copytree(src, tmp_path / "t")
    with open(d / "scenario.yaml", "a") as fh:
        fh.write("# edited\n")
    for frame in ("camera", "body"):
        with pytest.raises(ValueError, match=r"^result_dir: .*scenario\.yaml does not match result\.json"):
            export_result(d, "tum", frame=frame)
    assert sorted(p.name for p in d.iterdir()) == sorted(p.name for p in src.iterdir())


def test_cli_export_and_one_line_errors(tmp_path, capsys):
    d = _golden_folder(tmp_path)
    assert main(["export", str(d), "--format", "euroc", "--out", str(tmp_path / "e.csv"), "--speed", "1"]) == 0
    out = capsys.readouterr().out
    assert out == f"{d}: 2 poses (plan, body frame, 1.00 s) -> {tmp_path / 'e.csv'} (euroc)\n"
    assert (tmp_path / "e.csv").read_text().splitlines()[3].startswith("1000000000,2.0,")
    cases = [
        (["export", str(d), "--format", "kml"], "error: format: must be one of tum, euroc, rosbag2, got 'kml'"),
        (["export", str(tmp_path / "missing"), "--format", "tum"],
         f"error: result_dir: {tmp_path / 'missing'} does not exist"),
        (["export", str(d / "path.csv"), "--format", "tum"], f"error: result_dir: {d / 'path.csv'} is not a folder"),
        (["export", str(d), "--format", "tum", "--speed", "0"], "error: speed: must be a finite number > 0, got 0.0"),
        (["export", str(d), "--format", "euroc", "--out", str(tmp_path / "e.csv")],
         f"error: out: {tmp_path / 'e.csv'} exists (not overwritten; force / --force replaces an earlier export)"),
        (["export", str(d)], "error: python -m planner export: the following arguments are required: --format"),
    ]  # fmt: skip
    for argv, line in cases:
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert err.startswith(line) and err.count("\n") == 1, err
    assert main(["export", str(d), "--format", "euroc", "--out", str(tmp_path / "e.csv"), "--force"]) == 0


def test_exports_in_a_result_folder_are_ours_and_a_forced_rerun_removes_them(tmp_path):
    """Exports at their default place belong to the run: a forced rerun into the folder replaces them
    (they described the old run's poses); a file of that name without our marker is a user's and
    is never deleted."""
    from planner.results.export import DEFAULT_OUT, export_result
    from planner.results.result import write_run_folder

    d = _golden_folder(tmp_path)
    for fmt in ("tum", "euroc", "rosbag2"):
        export_result(d, fmt)
    assert all((d / name).exists() for name in DEFAULT_OUT.values())
    meta = {"name": "golden", "solved": True, "status": "exact", "n_poses": 1}
    body = b"x,y,z,qw,qx,qy,qz,bw,bx,by,bz,information\n1,3,1.5,1,0,0,0,1,0,0,0,7\n"
    write_run_folder(d, {"path.csv": body}, meta, force=True)
    assert sorted(p.name for p in d.iterdir()) == ["path.csv", "result.json"]
    export_result(d, "tum")
    (d / "export_tum.txt").write_text("my own notes\n")  # a user's file under an export's name
    with pytest.raises(ValueError, match=r"also holds files no run wrote \(export_tum\.txt\)"):
        write_run_folder(d, {"path.csv": body}, meta, force=True)
    assert (d / "export_tum.txt").read_text() == "my own notes\n"
