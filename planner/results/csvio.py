"""The files a result folder holds (``result.json``, ``path.csv``, ``trajectory.csv``), parsed back checked."""

from __future__ import annotations

import json

import numpy as np

__all__ = ["parse_planner_csv", "parse_result_json", "parse_poses_csv", "PoseColumns", "POSE_CSV_LAYOUTS",
           "PATH_COLUMNS", "TRAJECTORY_COLUMNS"]

#: ``path.csv`` columns: the position ``x y z`` (m, world frame), the camera attitude
#: ``R_world_cam`` and the body attitude ``R_world_body`` as unit quaternions, scalar first
#: (``cam_qw cam_qx cam_qy cam_qz``, ``body_qw ...``: the order of ``field.rotations``, COLMAP
#: and EuRoC; TUM, ROS and scipy write ``qx qy qz qw``, which ``planner export`` converts to),
#: and the objective metric at the pose (``information``).
PATH_COLUMNS = ("x", "y", "z", "cam_qw", "cam_qx", "cam_qy", "cam_qz", "body_qw", "body_qx", "body_qy", "body_qz",
                "information")
#: ``trajectory.csv`` columns: the time ``t`` (s) then those of :data:`PATH_COLUMNS`.
TRAJECTORY_COLUMNS = ("t",) + PATH_COLUMNS

#: The header layouts of the pose files the planner writes and reads, newest first:
#: ``(file name, columns, canonical name of each column)``. The canonical names are those of
#: the newest layout; an older header is read under them (``qw`` -> ``cam_qw``, ``bw`` -> ``body_qw``).
POSE_CSV_LAYOUTS = (
    ("path.csv", PATH_COLUMNS, PATH_COLUMNS),
    ("trajectory.csv", TRAJECTORY_COLUMNS, TRAJECTORY_COLUMNS),
    # before the frame-named columns:
    ("path.csv", ("x", "y", "z", "qw", "qx", "qy", "qz", "bw", "bx", "by", "bz", "information"),
     ("x", "y", "z", "cam_qw", "cam_qx", "cam_qy", "cam_qz", "body_qw", "body_qx", "body_qy", "body_qz",
      "information")),
    ("trajectory.csv", ("t", "x", "y", "z", "qw", "qx", "qy", "qz"),
     ("t", "x", "y", "z", "cam_qw", "cam_qx", "cam_qy", "cam_qz")),
)


def parse_planner_csv(raw, path, columns, key, expected_rows=None, empty=""):
    """``(N, len(columns)) float64`` of a CSV the planner wrote (``path.csv``, ``trajectory.csv``):
    ``raw`` its bytes, the header must be ``columns``, every row that many numbers, at least one
    row, and (given) ``expected_rows`` rows. ``ValueError`` messages start with ``key`` and name
    the file and the line, never its content; ``empty`` is added to the no-poses message."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{key}: {path} is not UTF-8 text (byte {exc.start})") from None
    lines = text.splitlines()
    if not lines or lines[0].strip().split(",") != list(columns):
        raise ValueError(f"{key}: {path} is not a {path.name} written by the planner (header line)")
    rows = []
    for k, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        parts = line.split(",")
        if len(parts) != len(columns):
            raise ValueError(f"{key}: {path}, line {k}: expected {len(columns)} values, got {len(parts)}")
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            raise ValueError(f"{key}: {path}, line {k}: not numbers") from None
    if not rows:
        raise ValueError(f"{key}: {path} holds no poses{empty}")
    if expected_rows is not None and len(rows) != expected_rows:
        raise ValueError(f"{key}: {path} holds {len(rows)} poses but result.json says {expected_rows} "
                         "(truncated, or from another run)")  # fmt: skip
    return np.array(rows, dtype=np.float64)


def parse_result_json(raw, path):
    """The JSON object of a ``result.json`` (``raw`` its bytes); ``ValueError`` naming ``path``
    (key ``result_dir``) when it is not UTF-8, not JSON, nested past the recursion limit or not
    an object. The record's own keys are checked by the callers."""
    try:
        meta = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"result_dir: {path} is not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"result_dir: {path} is not valid JSON (line {exc.lineno}, column {exc.colno})") from None
    except RecursionError:
        raise ValueError(f"result_dir: {path} is nested too deeply to be a result.json written by the planner") from None
    if not isinstance(meta, dict):
        raise ValueError(f"result_dir: {path} is not a result.json written by the planner (not an object)")
    return meta


class PoseColumns(dict):
    """Columns of a ``path.csv`` / ``trajectory.csv`` by canonical name (``t``, ``x``, ``cam_qw``,
    ``body_qw``, ``information``, ...: see :data:`POSE_CSV_LAYOUTS`), each ``(N,) float64``;
    columns the file's layout has not are absent."""

    @property
    def positions(self):
        """(N, 3) float64, m."""
        return np.column_stack([self["x"], self["y"], self["z"]])

    def quaternions(self, frame):
        """(N, 4) float64 ``w x y z`` of ``frame`` (``"cam"``: R_world_cam, ``"body"``:
        R_world_body), or None when the file has no such columns."""
        names = [f"{frame}_q{c}" for c in "wxyz"]
        return np.column_stack([self[n] for n in names]) if names[0] in self else None


def parse_poses_csv(raw, path, key, expected_rows=None, empty=""):
    """:class:`PoseColumns` of a pose file the planner wrote, in any layout of
    :data:`POSE_CSV_LAYOUTS` (the header line picks it); the checks and messages of
    :func:`parse_planner_csv` (a header of no layout: "not a path.csv written by the planner")."""
    try:
        head = raw[: raw.find(b"\n") if b"\n" in raw else len(raw)].decode("utf-8").strip().split(",")
    except UnicodeDecodeError:
        head = None
    for _, columns, canonical in POSE_CSV_LAYOUTS:
        if head == list(columns):
            a = parse_planner_csv(raw, path, columns, key, expected_rows, empty)
            return PoseColumns(zip(canonical, a.T.copy()))
    own = [c for name, c, _ in POSE_CSV_LAYOUTS if name == path.name] or [POSE_CSV_LAYOUTS[0][1]]
    parse_planner_csv(raw, path, own[0], key, expected_rows, empty)  # raises its header message
    raise AssertionError("unreachable")  # pragma: no cover
