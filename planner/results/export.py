"""Export of a plan or a trajectory for a robot's stack (``python -m planner export DIR --format F``).

A result folder of ``python -m planner run`` (``path.csv``) or ``python -m planner optimize``
(``trajectory.csv``) leaves as

- ``tum``: TUM RGB-D trajectory text, one pose a line ``timestamp tx ty tz qx qy qz qw``
  (s, m, scalar-last quaternion), ``#`` comment lines first;
- ``euroc``: EuRoC MAV ground-truth CSV with the dataset's pose header
  (``#timestamp [ns], p_RS_R_x [m], ..., q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []``, scalar
  first), integer nanoseconds;
- ``rosbag2``: a ROS 2 bag folder (written with the pure-Python ``rosbags``, no ROS install):
  one ``nav_msgs/msg/Path`` on ``/plan`` and every pose as a ``geometry_msgs/msg/PoseStamped``
  on ``/plan/poses``, stamped at its time, all with the header ``frame_id`` (default ``map``).

Poses are in the scenario's world frame (the map). ``frame="body"`` (the default) exports the
robot body's pose ``R_world_body`` (the ``body_qw body_qx body_qy body_qz`` columns of both CSV
files; for a ``trajectory.csv`` written before it had them, ``R_world_cam R_body_cam^T`` with the
scenario's camera mounting), ``frame="camera"`` the camera's ``R_world_cam`` (``cam_qw cam_qx
cam_qy cam_qz``). The CSV files are scalar first (``w x y z``); TUM and ROS are scalar last
(``x y z w``): the export converts. Timestamps of a trajectory are its own ``t``;
a planned path has none, so it is timed at a constant speed: each segment takes
``max(length / speed, rotation angle / angular_speed)`` (defaults :data:`DEFAULT_SPEED`,
:data:`DEFAULT_ANGULAR_SPEED`); a pose that repeats the previous one (no time between them) is
dropped. ``start_time`` (s) is added to every timestamp.

The folder is read through the checks of :mod:`planner.evaluation.evaluate` (sizes, the SHA-256 of each
file recorded in ``result.json``, the row counts, unit quaternions), each file once: an edited,
truncated or foreign folder is refused with a one-line ``ValueError``. The export is written
atomically (a temporary file or folder renamed into place); an existing ``out`` is refused unless
``force`` and then only when it is an export of ours (a file whose comment header, or a bag
whose ``metadata.yaml`` ``custom_data``, carries :data:`EXPORT_MARKER`).
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from field.atomic import atomic_write
from field.rotations import matrix_to_quat_wxyz, quat_wxyz_to_matrix, wxyz_to_xyzw
from field.safe_io import read_bounded

from .. import limits
from .csvio import parse_poses_csv, parse_result_json

__all__ = ["FORMATS", "FRAMES", "DEFAULT_SPEED", "DEFAULT_ANGULAR_SPEED", "DEFAULT_FRAME", "DEFAULT_FRAME_ID",
           "DEFAULT_OUT", "EXPORT_MARKER", "EUROC_HEADER", "ExportPoses", "read_poses", "export_result",
           "tum_text", "euroc_text", "write_rosbag2"]  # fmt: skip

log = logging.getLogger(__name__)

#: Export formats.
FORMATS = ("tum", "euroc", "rosbag2")
#: Which pose is exported: the robot body's or the camera's (both in the world / map frame).
FRAMES = ("body", "camera")
#: Default frame of the exported poses.
DEFAULT_FRAME = "body"
#: Speed (m/s) a planned path (which has no times) is timed at.
DEFAULT_SPEED = 0.5
#: Turn rate (rad/s) a planned path is timed at: a segment takes at least its rotation angle over this.
DEFAULT_ANGULAR_SPEED = 0.5
#: ``header.frame_id`` of the bag's messages: the scenario's world frame.
DEFAULT_FRAME_ID = "map"
#: Output name inside the result folder when no ``out`` is given.
DEFAULT_OUT = {"tum": "export_tum.txt", "euroc": "export_euroc.csv", "rosbag2": "export_rosbag2"}
#: First words of the comment line (TUM, EuRoC) and the ``custom_data`` key (bag) that mark an export of ours.
EXPORT_MARKER = "fisher-field-planner export"
#: EuRoC's pose header (the dataset's ``vicon0/data.csv`` / ``leica0/data.csv`` columns).
EUROC_HEADER = "#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"
#: ROS 2 topics of the bag.
PATH_TOPIC, POSES_TOPIC = "/plan", "/plan/poses"

_BAG_MARKER_KEY = "fisher_field_planner_export"
_FRAME_ID_RE = re.compile(r"^[A-Za-z0-9_./-]{1,256}$")
_UNIT_TOL = 1e-3  # the quaternion norm tolerance of planner.evaluation.evaluate.read_path_csv
_MAX_NS = 2**63 - 1


@dataclass(frozen=True)
class ExportPoses:
    """Timed poses of a result folder, ready to write.

    Attributes
    ----------
    times : (K,) float64, s, strictly increasing (``start_time`` included)
    stamps_ns : (K,) int64, ns, strictly increasing
    positions : (K, 3) float64, m, world frame
    q_wxyz : (K, 4) float64, unit, scalar first, ``w >= 0``: ``R_world_body`` or ``R_world_cam``
    kind : ``"plan"`` | ``"trajectory"``
    frame : ``"body"`` | ``"camera"``
    run_id : str, the run of ``result.json``
    timing : str, how the times were made (a comment of the exports)
    """

    times: np.ndarray
    stamps_ns: np.ndarray
    positions: np.ndarray
    q_wxyz: np.ndarray
    kind: str
    frame: str
    run_id: str
    timing: str


# ------------------------------------------------------------------------------------------------
# reading a result folder
# ------------------------------------------------------------------------------------------------


def _read(path, what="result_dir"):
    return read_bounded(path, what, limits.MAX_RESULT_FILE_BYTES)


def _read_meta(d):
    path = d / "result.json"
    if not path.is_file():
        raise FileNotFoundError(f"result_dir: {path} is missing (not a result folder of `python -m planner run` "
                                "or `optimize`)")  # fmt: skip
    meta = parse_result_json(_read(path), path)
    files, run_id = meta.get("files"), meta.get("run_id")
    digests = isinstance(files, dict) and all(isinstance(v, str) for v in files.values())
    if not digests or not isinstance(run_id, str):
        raise ValueError(f"result_dir: {path} has no run id and file digests (not written by this planner, or by "
                         "an older one: rerun it)")  # fmt: skip
    return meta


def _checked_bytes(meta, d, name):
    """The bytes of ``d / name``, read once, refused unless their SHA-256 is the one ``result.json`` records."""
    path = d / name
    if not path.is_file():
        raise FileNotFoundError(f"result_dir: {path} is missing (result.json lists it)")
    raw = _read(path)
    if hashlib.sha256(raw).hexdigest() != meta["files"][name]:
        raise ValueError(f"result_dir: {path} does not match result.json (run {meta['run_id']}): "
                         "changed, truncated or from another run")  # fmt: skip
    return raw


def _unit_quaternions(q, path, what):
    """Normalized ``(K, 4)`` quaternions, ``w >= 0``; refuses non-finite or non-unit ones (tolerance 1e-3)."""
    norm = np.linalg.norm(q, axis=1)
    bad = ~np.isfinite(norm) | (np.abs(norm - 1.0) > _UNIT_TOL)
    if bad.any():
        raise ValueError(f"result_dir: {path}, pose {int(np.argmax(bad))}: {what} quaternion is not a unit quaternion")
    q = q / norm[:, None]
    q[q[:, 0] < 0] *= -1.0
    return q


def _positions(a, path):
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        raise ValueError(f"result_dir: {path}, pose {int(np.argmax(bad))}: non-finite position")
    return a.copy()


def _mount(raw, d):
    """``R_body_cam`` (3, 3) of the folder's checked ``scenario.yaml`` bytes ``raw`` (None: it has none)."""
    from scenes import ScenarioError, scenario_from_dict
    from scenes.scenario import load_yaml, world_sections

    if raw is None:
        raise ValueError(f"frame: 'body' needs the camera mounting, but {d} has no scenario.yaml; use frame 'camera'")
    try:
        scenario = scenario_from_dict(world_sections(load_yaml(raw)), base_dir=str(d), check_world=False)
    except ScenarioError as exc:
        raise ScenarioError(exc.path, f"{exc.reason} (in {d / 'scenario.yaml'})") from None
    return scenario.camera.mount()


def _check_solved(meta, d):
    if meta.get("solved") is not True:
        raise ValueError(f"result_dir: {d / 'result.json'} says the run was not solved (status "
                         f"{meta.get('status')!r}): nothing to export")  # fmt: skip


def _path_times(positions, q_cam, speed, angular_speed):
    """Times (s, from 0) of a path at a constant speed and turn rate; poses with no time to the previous dropped."""
    step = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    dots = np.abs(np.sum(q_cam[1:] * q_cam[:-1], axis=1))
    angle = 2.0 * np.arccos(np.clip(dots, 0.0, 1.0))
    dt = np.maximum(step / speed, angle / angular_speed)
    keep = np.concatenate([[True], dt >= 1e-9])  # no time between two poses: the same pose twice
    if not keep.all():
        log.info("export: %d repeated poses of the path dropped (no time between them)", int((~keep).sum()))
    t = np.concatenate([[0.0], np.cumsum(dt)])
    # times of the kept poses: a dropped pose's (tiny) segment goes to the next kept one
    return t[keep], keep


def _check_number(name, value, lo=0.0, strict=True):
    ok = not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
    if ok:
        v = float(value)
        ok = math.isfinite(v) and (v > lo if strict else v >= lo)
    if not ok:
        raise ValueError(f"{name}: must be a finite number {'>' if strict else '>='} {lo:g}, got {value!r}")
    return float(value)


def read_poses(result_dir, frame=DEFAULT_FRAME, speed=DEFAULT_SPEED, angular_speed=DEFAULT_ANGULAR_SPEED,
               start_time=0.0):  # fmt: skip
    """The checked, timed poses of a plan or trajectory result folder (see the module docstring).

    Parameters
    ----------
    result_dir : str or Path, a folder of ``python -m planner run`` or ``optimize``
    frame : ``"body"`` | ``"camera"``
    speed : float, m/s; angular_speed : float, rad/s (a planned path's timing only)
    start_time : float, s, added to every time

    Returns
    -------
    ExportPoses

    Raises
    ------
    FileNotFoundError (the folder or a file is missing), ValueError (anything else wrong), ScenarioError
    """
    if frame not in FRAMES:
        raise ValueError(f"frame: must be one of {', '.join(FRAMES)}, got {frame!r}")
    speed = _check_number("speed", speed)
    angular_speed = _check_number("angular_speed", angular_speed)
    start_time = _check_number("start_time", start_time, strict=False)
    d = Path(result_dir)
    if not d.exists():
        raise FileNotFoundError(f"result_dir: {d} does not exist")
    if not d.is_dir():
        raise ValueError(f"result_dir: {d} is not a folder")
    meta = _read_meta(d)
    files = meta["files"]
    if "trajectory.csv" in files:
        kind, name, count_key = "trajectory", "trajectory.csv", "n_samples"
    elif "path.csv" in files:
        kind, name, count_key = "plan", "path.csv", "n_poses"
    else:
        raise ValueError(f"result_dir: {d / 'result.json'} lists neither path.csv nor trajectory.csv "
                         "(not a result folder of `python -m planner run` or `optimize`)")  # fmt: skip
    _check_solved(meta, d)
    expected = meta.get(count_key)
    if isinstance(expected, bool) or not isinstance(expected, int) or expected < 0:
        raise ValueError(f"result_dir: {d / 'result.json'}: {count_key} must be an integer >= 0")
    if expected > limits.MAX_EXPORT_POSES:
        raise ValueError(f"result_dir: {d / 'result.json'}: {expected} poses, more than the export limit "
                         f"{limits.MAX_EXPORT_POSES}")  # fmt: skip
    path = d / name
    cols = parse_poses_csv(_checked_bytes(meta, d, name), path, "result_dir", expected)
    # the scenario is checked too (an edited folder is refused as a whole); a trajectory's body frame needs it
    scenario_raw = _checked_bytes(meta, d, "scenario.yaml") if "scenario.yaml" in files else None
    positions = _positions(cols.positions, path)
    q_cam = _unit_quaternions(cols.quaternions("cam"), path, "camera")
    q_body = cols.quaternions("body")
    q_body = None if q_body is None else _unit_quaternions(q_body, path, "body")
    if kind == "plan":
        t, keep = _path_times(positions, q_cam, speed, angular_speed)
        positions, q = positions[keep], (q_body if frame == "body" else q_cam)[keep]
        timing = f"planned path timed at {speed:g} m/s and {angular_speed:g} rad/s"
    else:
        t = cols["t"]
        if not np.isfinite(t).all() or (len(t) > 1 and not np.all(np.diff(t) > 0)):
            raise ValueError(f"result_dir: {path}: the times t must be finite and strictly increasing")
        q = q_cam
        if frame == "body" and q_body is not None:
            q = q_body
        elif frame == "body":  # a trajectory.csv of before the body columns
            R = quat_wxyz_to_matrix(q) @ _mount(scenario_raw, d).T  # R_world_body = R_world_cam R_body_cam^T
            q = matrix_to_quat_wxyz(R).reshape(-1, 4)
        timing = "trajectory times"
    times = t + start_time
    if times[-1] * 1e9 > _MAX_NS:
        raise ValueError(f"start_time: {start_time} s puts the last pose past the largest ns timestamp")
    stamps = np.round(times * 1e9).astype(np.int64)
    if len(stamps) > 1 and not np.all(np.diff(stamps) > 0):
        k = int(np.argmax(np.diff(stamps) <= 0)) + 1
        raise ValueError(f"result_dir: {path}, pose {k}: less than 1 ns after the previous pose")
    return ExportPoses(times, stamps, positions, q, kind, frame, meta["run_id"], timing)


# ------------------------------------------------------------------------------------------------
# formats
# ------------------------------------------------------------------------------------------------


def _num(v):
    return float(v).__repr__()  # shortest text that reads back as the same float64


def _marker_line(fmt, poses, source):
    return (f"# {EXPORT_MARKER}: format {fmt}, run {poses.run_id}, {poses.kind} {os.fspath(source)!r}, "
            f"frame {poses.frame} (world frame), {poses.timing}")  # fmt: skip


def tum_text(poses, source=""):
    """TUM text: two ``#`` lines (ours, the columns), then ``timestamp tx ty tz qx qy qz qw`` per pose (s, m)."""
    q = wxyz_to_xyzw(poses.q_wxyz)
    lines = [_marker_line("tum", poses, source), "# timestamp tx ty tz qx qy qz qw"]
    for t, p, a in zip(poses.times, poses.positions, q):
        lines.append(" ".join(_num(v) for v in (t, *p, *a)))
    return "\n".join(lines) + "\n"


def euroc_text(poses, source=""):
    """EuRoC ground-truth CSV: :data:`EUROC_HEADER`, our ``#`` line, then ``ns,x,y,z,qw,qx,qy,qz`` per pose."""
    lines = [EUROC_HEADER, _marker_line("euroc", poses, source)]
    for ns, p, a in zip(poses.stamps_ns, poses.positions, poses.q_wxyz):
        lines.append(",".join([str(int(ns)), *(_num(v) for v in (*p, *a))]))
    return "\n".join(lines) + "\n"


def _ros_types():
    try:
        from rosbags.rosbag2 import Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ImportError("format: rosbag2 needs the optional package rosbags (pip install rosbags)") from None
    return Writer, get_typestore(Stores.ROS2_HUMBLE)


def write_rosbag2(poses, path, frame_id=DEFAULT_FRAME_ID, source=""):
    """Write a new ROS 2 bag folder ``path`` (must not exist; sqlite3 storage, rosbag2 format version 8):
    one ``nav_msgs/msg/Path`` on ``/plan`` (stamped at the first pose) and one
    ``geometry_msgs/msg/PoseStamped`` per pose on ``/plan/poses``, ``header.frame_id = frame_id``."""
    Writer, ts = _ros_types()
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    Pose = ts.types["geometry_msgs/msg/Pose"]
    Point = ts.types["geometry_msgs/msg/Point"]
    Quaternion = ts.types["geometry_msgs/msg/Quaternion"]
    PoseStamped = ts.types["geometry_msgs/msg/PoseStamped"]
    PathMsg = ts.types["nav_msgs/msg/Path"]

    def header(ns):
        return Header(stamp=Time(sec=int(ns) // 10**9, nanosec=int(ns) % 10**9), frame_id=frame_id)

    stamped = [
        PoseStamped(header=header(ns), pose=Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                                 orientation=Quaternion(x=float(a[1]), y=float(a[2]), z=float(a[3]),
                                                                        w=float(a[0]))))
        for ns, p, a in zip(poses.stamps_ns, poses.positions, poses.q_wxyz)
    ]  # fmt: skip
    plan = PathMsg(header=header(poses.stamps_ns[0]), poses=stamped)
    with Writer(path, version=8) as writer:
        writer.set_custom_data(_BAG_MARKER_KEY, _marker_line("rosbag2", poses, source)[2:])
        c_path = writer.add_connection(PATH_TOPIC, PathMsg.__msgtype__, typestore=ts)
        c_pose = writer.add_connection(POSES_TOPIC, PoseStamped.__msgtype__, typestore=ts)
        writer.write(c_path, int(poses.stamps_ns[0]), ts.serialize_cdr(plan, PathMsg.__msgtype__))
        for ns, msg in zip(poses.stamps_ns, stamped):
            writer.write(c_pose, int(ns), ts.serialize_cdr(msg, PoseStamped.__msgtype__))


# ------------------------------------------------------------------------------------------------
# the output: refuse what is not ours, write atomically
# ------------------------------------------------------------------------------------------------


def _is_our_file(path):
    from field.safe_io import open_regular

    fh, _ = open_regular(path, "out", None)
    with fh:
        head = fh.read(4096).decode("utf-8", errors="replace").splitlines()[:2]
    return any(line.startswith(f"# {EXPORT_MARKER}:") for line in head)


def _is_our_bag(path):
    from scenes import ScenarioError
    from scenes.scenario import load_yaml

    names = os.listdir(path)
    if "metadata.yaml" not in names or any(not (n == "metadata.yaml" or n.endswith((".db3", ".mcap"))) for n in names):
        return False
    if any(not (path / n).is_file() or (path / n).is_symlink() for n in names):
        return False
    try:
        meta = load_yaml(read_bounded(path / "metadata.yaml", "out", 2**20))
    except (ScenarioError, ValueError):
        return False
    info = meta.get("rosbag2_bagfile_information") if isinstance(meta, dict) else None
    custom = info.get("custom_data") if isinstance(info, dict) else None
    return isinstance(custom, dict) and str(custom.get(_BAG_MARKER_KEY, "")).startswith(EXPORT_MARKER)


def _check_out(out, fmt, force):
    """Refuse an existing ``out`` unless ``force`` and it is an export of ours of the same kind (file / bag folder)."""
    if not os.path.lexists(out):
        return False
    bag = fmt == "rosbag2"
    if out.is_symlink():
        raise ValueError(f"out: {out} exists and is a symbolic link (not overwritten)")
    if bag and not out.is_dir():
        raise ValueError(f"out: {out} exists and is not a folder (not overwritten)")
    if not bag and not out.is_file():
        raise ValueError(f"out: {out} exists and is not a regular file (not overwritten)")
    if not force:
        raise ValueError(f"out: {out} exists (not overwritten; force / --force replaces an earlier export)")
    if not (_is_our_bag(out) if bag else _is_our_file(out)):
        raise ValueError(f"out: {out} exists and is not an export of fisher-field-planner (not overwritten, "
                         "even with force)")  # fmt: skip
    return True


def _place_bag(poses, out, frame_id, source, replace):
    """Write the bag into a temporary folder next to ``out`` and rename it into place."""
    parent = out.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    try:
        new, old = tmp / out.name, tmp / f"{out.name}.old"  # the storage file is named after the folder
        write_rosbag2(poses, new, frame_id, source)
        if replace:
            os.rename(out, old)
            try:
                os.rename(new, out)
            except OSError:
                os.rename(old, out)
                raise
        else:
            os.rename(new, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def export_result(result_dir, format, out=None, frame=DEFAULT_FRAME, speed=DEFAULT_SPEED,
                  angular_speed=DEFAULT_ANGULAR_SPEED, frame_id=DEFAULT_FRAME_ID, start_time=0.0,
                  force=False):  # fmt: skip
    """Export a plan or trajectory result folder as ``tum``, ``euroc`` or ``rosbag2``.

    Parameters
    ----------
    result_dir : str or Path, a folder of ``python -m planner run`` or ``optimize``
    format : ``"tum"`` | ``"euroc"`` | ``"rosbag2"``
    out : str or Path, the file (bag: folder) to write; default ``result_dir /``
        :data:`DEFAULT_OUT` ``[format]``
    frame : ``"body"`` (default) | ``"camera"``: which pose, in the world frame
    speed : float, m/s; angular_speed : float, rad/s: the timing of a planned path
        (defaults :data:`DEFAULT_SPEED`, :data:`DEFAULT_ANGULAR_SPEED`)
    frame_id : str, the bag's ``header.frame_id`` (default ``map``)
    start_time : float, s, the time of the first pose
    force : bool, replace an existing ``out`` that is an export of ours

    Returns
    -------
    (Path, ExportPoses): what was written, and the poses
    """
    if format not in FORMATS:
        raise ValueError(f"format: must be one of {', '.join(FORMATS)}, got {format!r}")
    if not isinstance(frame_id, str) or not _FRAME_ID_RE.match(frame_id):
        raise ValueError(f"frame_id: must be 1 to 256 characters of letters, digits, '_', '.', '/', '-', "
                         f"got {frame_id!r}")  # fmt: skip
    if format == "rosbag2":
        _ros_types()  # a missing optional package before any work
    poses = read_poses(result_dir, frame=frame, speed=speed, angular_speed=angular_speed, start_time=start_time)
    out = Path(result_dir) / DEFAULT_OUT[format] if out is None else Path(out)
    replace = _check_out(out, format, force)
    if format == "tum":
        atomic_write(out, tum_text(poses, result_dir))
    elif format == "euroc":
        atomic_write(out, euroc_text(poses, result_dir))
    else:
        _place_bag(poses, out, frame_id, result_dir, replace)
    log.info("export: %d poses (%s, %s frame) -> %s", len(poses.times), poses.kind, poses.frame, out)
    return out, poses
