# reason: one view: reading a result folder, the figure's layers and the self-contained page share the ViewData record and its budget; the layer rules live in view_layers.py
"""Interactive 3D view of a scenario or a plan: one self-contained HTML file (plotly, offline).

``write_view(source, out_path=None, budget=ViewBudget())`` takes a result folder (written by
``python -m planner run``; after ``evaluate`` its ``localization.json`` adds the localization
error) or a scenario (YAML path, example name or ``scenes.Scenario``) and writes ``view.html``
(for a folder: ``DIR/view.html``; for a scenario: ``view_<name>.html`` in the working folder
unless ``out_path`` is given). The page inlines plotly.js (no CDN, no server) and shows, each
layer switchable from the legend:

- the scene mesh (semi-transparent; textured faces tinted; its ceiling a layer of its own, off
  until clicked: :func:`planner.presentation.view_layers.split_ceiling`), the landmarks coloured by surface label, and the
  landmarks the camera sees at the pose selected with the slider;
- the path coloured by the plan's information metric, with camera frustums (the scenario
  camera's image rectangle, or for a cone camera the square image inscribed in the cone) every
  so often, drawn 5 % of the bounds' diagonal long (clamped to 0.2 .. 2 m and to
  ``camera.max_range``: :mod:`planner.presentation.view_layers`); the frustum of
  the selected pose reaches ``camera.max_range``;
- a slider over the path (for a bare scenario: over start and goal) that moves a frustum and
  tells the pose's metric, the number of landmarks seen and, after ``evaluate``, the
  localization error there;
- the field: one horizontal voxel layer (the best-view metric per cell, ``field.best_view``;
  cells inside solids left out) with the best view directions as arrows (the paper's Fig. 3
  in 3D), off until its legend entry is clicked (it would hide the path). When the field
  shows the path's metric, both layers share one colour scale (the same colours, ``cmin`` and
  ``cmax``: :func:`_shared_colour_range`);
- start, goal, a legend, colour bars, axes in metres.

Which landmarks a pose sees is the localization simulation's camera
(:func:`planner.evaluation.evaluate.localization_camera`, :func:`planner.evaluation.localization.visible_landmarks`)
with occlusion by the scene (``world.occlusion.visible``). What is drawn is decimated to a
:class:`ViewBudget` so that big scenes stay usable; the visibility counts use every landmark.

A result folder is trusted no more than ``evaluate`` trusts it: it is read through
:func:`planner.evaluation.evaluate.read_result_dir` (file sizes, the run id's SHA-256 of ``path.csv`` and
``scenario.yaml``, the pose count, the scenario through the budgeted YAML parser), so an edited
or foreign file is refused naming it. ``localization.json`` is drawn only when it is this run's
(its ``run_id`` equals ``result.json``'s); one of another run is ignored with a warning naming
it, a malformed one (not JSON, too big, bad ``per_pose``) is a one-line ValueError naming the
file and the key. Every user string on the page (scenario name, surface labels, planner and
metric names, ...) is HTML-escaped: plotly reads ``<a>``, ``<b>``, ``<br>``, ``<span style>`` in
its titles, legend and hover texts.

plotly is optional (``pip install -e '.[view]'``) and imported only inside the entry points.
"""

from __future__ import annotations

import html as _html
import json
import logging
import math
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from field.atomic import atomic_write

from .view_layers import FRUSTUM_MAX_M, FRUSTUM_MIN_M, path_frustum_length, split_ceiling  # noqa: F401

__all__ = ["ViewBudget", "ViewData", "view_data", "build_figure", "render_html", "write_view", "add_view", "default_out_path",
           "find_browser", "run_browser", "screenshot", "frustum_corners", "frustum_lines", "VIEW_FILE"]

log = logging.getLogger(__name__)

#: File name of the view inside a result folder.
VIEW_FILE = "view.html"
#: Frustum length (m) drawn for a camera without ``max_range``.
UNLIMITED_RANGE_FRUSTUM_M = 1.0
#: Coordinates written to the page are rounded to this many decimals (m): 1 mm.
COORD_DECIMALS = 3
#: Characters a scenario name may keep in the default file name (others become ``_``).
_SAFE_NAME = re.compile(r"[^A-Za-z0-9._-]")
#: Landmark-pose pairs per batch of the visibility test (bounds the temporary memory).
VISIBILITY_CHUNK_PAIRS = 2_000_000

_LABEL_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf",
                  "#bcbd22", "#7f7f7f")  # fmt: skip


@dataclass(frozen=True)
class ViewBudget:
    """How much a view draws at most. Every count is an upper bound; what is drawn is an evenly
    spaced subset. With the defaults a page stays under about 13 MB however big the scene
    (plotly.js's 4.8 MB included; the built-in examples give 5-5.5 MB) and opens in a few
    seconds.

    Attributes
    ----------
    max_landmarks : int
        Markers of the landmark layer (all surface labels together).
    max_seen_landmarks : int
        Landmarks drawn per slider pose in the "seen at the selected pose" layer (the count in
        the title is always the full one).
    max_frustums : int
        Static camera frustums along the path (each: 8 line segments).
    max_slider_poses : int
        Poses the slider steps through (each step stores a frustum and the landmarks seen).
    max_field_cells : int
        Cells of the field layer (each: a marker and an arrow); the layer is strided evenly
        along x and y to fit.
    max_triangles : int
        Triangles of the scene mesh (a larger mesh is drawn with an evenly spaced subset of
        its faces, which leaves holes: a warning is logged).
    max_path_points : int
        Vertices of the path line (and markers of the localization layer).
    """

    max_landmarks: int = 20_000
    max_seen_landmarks: int = 1_000
    max_frustums: int = 12
    max_slider_poses: int = 60
    max_field_cells: int = 2_500
    max_triangles: int = 50_000
    max_path_points: int = 2_000

    def __post_init__(self):
        for name in ("max_landmarks", "max_seen_landmarks", "max_frustums", "max_slider_poses", "max_field_cells",
                     "max_triangles", "max_path_points"):  # fmt: skip
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"budget.{name}: must be a positive integer, got {v!r}")


@dataclass
class ViewData:
    """Everything the page draws, as arrays (world frame, m). Built by :func:`view_data`.

    Attributes
    ----------
    name : str
    kind : {"result", "scenario"}
    source : str
    triangles : (T, 3, 3) float64, the drawn scene triangles; ``triangle_textured`` (T,) bool
    landmarks : (M, 3) float64, every landmark (the visibility uses all of them)
    landmark_labels : (M,) object, surface label per landmark ("" for file landmarks)
    drawn_landmarks : (m,) int64, indices of the landmarks drawn
    lower, upper : (3,) float64, bounds
    start, goal : (3,) float64
    positions, rotations : (K, 3), (K, 3, 3): the path (for a scenario: start and goal)
    information : (K,) float64, metric along the path; ``metric`` its name
    arc_length : (K,) float64, m
    pose_index : (P,) int64, path indices of the slider poses
    pose_names : list of str, per slider pose
    pose_information : (P,) float64
    seen : list of (n_p,) int64 arrays: landmark indices seen at each slider pose
    pose_error : (P,) float64 or None: localization position error (m) at the nearest evaluated pose
    pose_status : list of str or None
    frustum_index : (F,) int64, path indices of the static frustums
    frustum_corners : (4, 3) float64, camera-frame frustum corner points (m) at the drawn range
    field_positions, field_axes, field_value : (C, 3), (C, 3), (C,): the field layer
    field_z : float or None, m; field_metric : str or None; field_stride : int
    evaluated_positions, evaluated_error : (S, 3), (S,) or None: ``localization.json``'s poses
    summary : dict (``result.json`` headline values, empty for a scenario)
    ceiling_triangles : (C, 3, 3) float64: the ceiling's triangles (a layer off by default)
    pose_frustum_corners : (4, 3) float64 or None: the selected pose's frustum corners (at the
        camera's range; None: ``frustum_corners``)
    """

    name: str
    kind: str
    source: str
    triangles: np.ndarray
    triangle_textured: np.ndarray
    landmarks: np.ndarray
    landmark_labels: np.ndarray
    drawn_landmarks: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    information: np.ndarray
    metric: str
    arc_length: np.ndarray
    pose_index: np.ndarray
    pose_names: list
    pose_information: np.ndarray
    seen: list
    pose_error: np.ndarray | None
    pose_status: list | None
    frustum_index: np.ndarray
    frustum_corners: np.ndarray
    field_positions: np.ndarray
    field_axes: np.ndarray
    field_value: np.ndarray
    field_z: float | None
    field_metric: str | None
    field_stride: int
    evaluated_positions: np.ndarray | None
    evaluated_error: np.ndarray | None
    summary: dict
    ceiling_triangles: np.ndarray = None
    pose_frustum_corners: np.ndarray | None = None


# ------------------------------------------------------------------------------------------------
# Inputs
# ------------------------------------------------------------------------------------------------


def _even_subset(n, k):
    """Indices of at most ``k`` evenly spaced items of ``n`` (all of them when ``n <= k``)."""
    if n <= k:
        return np.arange(n, dtype=np.int64)
    return np.unique(np.round(np.linspace(0, n - 1, k)).astype(np.int64))


def _esc(s):
    """``s`` as literal text in plotly's pseudo-HTML (titles, legend names, hover texts, slider
    labels): ``&``, ``<`` and ``>`` escaped, so ``<a href>``, ``<b style>``, ``<br>`` in a
    user's string (a scenario name, a surface label, a planner or metric name read from a file)
    show as typed instead of becoming links, styles or line breaks. Quotes stay as they are:
    without a ``<`` there is no tag for them to matter in, and plotly decodes only a few named
    entities (``&quot;`` would show literally)."""
    return _html.escape(str(s), quote=False)


def _path_information(d, meta, n_poses):
    """(K,) float64: the ``information`` column of the folder's pose file (``path.csv``, or
    ``trajectory.csv`` of ``optimize``; NaN where empty, all NaN for a file without the column),
    read once more within :data:`planner.limits.MAX_RESULT_FILE_BYTES` and checked against the
    same SHA-256 as :func:`planner.evaluation.evaluate.read_result_dir` checked (so it is the same file)."""
    import hashlib

    from field.safe_io import read_bounded

    from ..evaluation.evaluate import result_pose_file
    from ..limits import MAX_RESULT_FILE_BYTES
    from ..results.csvio import parse_poses_csv

    name, _ = result_pose_file(d)
    path = d / name
    raw = read_bounded(path, "result_dir", MAX_RESULT_FILE_BYTES)
    files = meta.get("files")
    if files is not None and hashlib.sha256(raw).hexdigest() != files.get(name):
        raise ValueError(f"result_dir: {path} does not match result.json (run {meta.get('run_id')}): "
                         "changed while it was read")  # fmt: skip
    cols = parse_poses_csv(raw, path, "path")
    info = cols.get("information", np.full(len(cols["x"]), np.nan))
    if len(info) != n_poses:
        raise ValueError(f"path: {path} holds {len(info)} poses but result.json says {n_poses} (changed while read)")
    return np.asarray(info, dtype=np.float64)


#: ``result.json`` keys the page shows, and the types each may hold (None: absent or null).
_SUMMARY_TYPES = {"planner": (str,), "init": (str,), "metric": (str,), "path_length": (int, float),
                  "information_min": (int, float), "information_mean": (int, float), "seed": (int,)}  # fmt: skip


def _summary(meta, path):
    """The headline values of ``result.json`` (``path``) the page shows, type-checked (the
    lengths and information values as floats): a value of another type, or an integer beyond
    the float range, is a ValueError naming the file and the key (never its content)."""
    out = {}
    for key, types in _SUMMARY_TYPES.items():
        v = meta.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, types)):
            want = "a string" if types == (str,) else "a number"
            raise ValueError(f"result_dir: {path}: {key} must be {want} or null, got {type(v).__name__}")
        if v is not None and float in types:
            if not _is_number(v, finite=False):
                raise ValueError(f"result_dir: {path}: {key} must be a number within the float range")
            v = float(v)
        out[key] = v
    return out


def _is_number(x, finite=True):
    """``x`` is a JSON number (int or float, not bool) that converts to a float (``finite``:
    a finite one); a huge integer is refused without converting it (no OverflowError)."""
    if isinstance(x, bool):
        return False
    if isinstance(x, int):
        return -1e308 < x < 1e308
    return isinstance(x, float) and (math.isfinite(x) or not finite)


def _localization_error(loc, msg):
    return ValueError(f"localization: {loc}: {msg}")


def _number_list(loc, key, v, n, allow_none):
    """(n,) float64 from the JSON list ``v`` of numbers (None -> NaN where ``allow_none``)."""
    if not isinstance(v, list) or len(v) != n:
        raise _localization_error(loc, f"per_pose.{key} must be a list of {n} numbers")
    out = np.empty(n, dtype=np.float64)
    for i, x in enumerate(v):
        if x is None and allow_none:
            out[i] = np.nan
        elif not _is_number(x):
            raise _localization_error(loc, f"per_pose.{key}[{i}] must be a finite number"
                                           + (" or null" if allow_none else ""))  # fmt: skip
        else:
            out[i] = x
    return out


def _read_localization(d, meta):
    """``(positions (S, 3), position error (S,) m, status names, document)`` of
    ``d/localization.json``, or None.

    The file is used only if it is this run's: a regular file within
    :data:`planner.limits.MAX_LOCALIZATION_FILE_BYTES`, valid JSON, and its ``run_id`` equal to
    ``result.json``'s. A file of another run (an ``evaluate`` of the previous plan that finished
    after a new ``run`` into the folder), or one that no run id ties to this plan, is ignored
    with a warning naming it: the plan is still shown, without localization errors. A file that
    is not a regular file, too big, not JSON, or of this run but malformed is a ValueError naming
    the file and the key (never its content)."""
    from field.safe_io import read_bounded

    from ..evaluation.colmap_localizer import COLMAP_FAILURE_NAMES
    from ..evaluation.localization import FAILURE_NAMES
    from ..limits import MAX_EVAL_POSES, MAX_LOCALIZATION_FILE_BYTES

    loc = d / "localization.json"
    if not os.path.lexists(loc):
        return None
    raw = read_bounded(loc, "localization", MAX_LOCALIZATION_FILE_BYTES)
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise _localization_error(loc, f"not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise _localization_error(loc, f"not valid JSON (line {exc.lineno}, column {exc.colno})") from None
    except RecursionError:
        raise _localization_error(loc, "nested too deeply") from None
    if not isinstance(data, dict):
        raise _localization_error(loc, "not a localization.json written by `evaluate` (not an object)")
    run_id, own = data.get("run_id"), meta.get("run_id")
    if not isinstance(own, str):
        log.warning("%s ignored: result.json has no run id to tie it to this plan; "
                    "rerun `python -m planner evaluate %s`", loc, d)  # fmt: skip
        return None
    if run_id != own:
        shown = run_id if isinstance(run_id, str) and len(run_id) <= 64 and run_id.isalnum() else "unknown"
        log.warning("%s ignored: it is of run %s, not of this plan's run %s (left from an earlier run); "
                    "rerun `python -m planner evaluate %s`", loc, shown, own, d)  # fmt: skip
        return None
    per = data.get("per_pose")
    if per is None:
        log.warning("%s has no per-pose errors (written before the 3D view); rerun `python -m planner evaluate %s`",
                    loc, d)  # fmt: skip
        return None
    if not isinstance(per, dict):
        raise _localization_error(loc, "per_pose must be an object")
    pos = per.get("positions")
    if not isinstance(pos, list) or not pos or len(pos) > MAX_EVAL_POSES:
        raise _localization_error(loc, f"per_pose.positions must be a list of 1 to {MAX_EVAL_POSES} [x, y, z]")
    S = len(pos)
    for i, p in enumerate(pos):
        if not isinstance(p, list) or len(p) != 3 or not all(_is_number(c) for c in p):
            raise _localization_error(loc, f"per_pose.positions[{i}] must be [x, y, z] of finite numbers")
    positions = np.array(pos, dtype=np.float64).reshape(S, 3)
    error = _number_list(loc, "position_error_m", per.get("position_error_m"), S, allow_none=True)
    status = per.get("status", ["ok"] * S)
    names = set(FAILURE_NAMES.values()) | set(COLMAP_FAILURE_NAMES.values())  # either localizer's
    if not isinstance(status, list) or len(status) != S:
        raise _localization_error(loc, f"per_pose.status must be a list of {S} names")
    for i, s in enumerate(status):
        if not isinstance(s, str) or s not in names:
            raise _localization_error(loc, f"per_pose.status[{i}] must be one of {sorted(names)}")
    return positions, error, list(status), data


def _read_result_dir(d):
    """Scenario, world, result summary (:func:`_summary`), path (positions, rotations, information) and the
    evaluation (or None) of a result folder, read through ``evaluate``'s checked reader
    (:func:`planner.evaluation.evaluate.read_result_dir`: file sizes, the run's SHA-256 of ``path.csv``
    and ``scenario.yaml``, the pose count, the scenario through the budgeted YAML parser) and
    :func:`_read_localization`."""
    from ..evaluation.evaluate import read_result_dir
    from ..worlds import world_and_field as _world_and_field

    if not d.is_dir():
        raise FileNotFoundError(f"source: {d} is not a folder")
    meta, scenario, t, R = read_result_dir(d)  # a deeply nested result.json is its ValueError too
    summary = _summary(meta, d / "result.json")
    info = _path_information(d, meta, len(t))
    evaluation = _read_localization(d, meta)
    world = _world_and_field(scenario, need_field=False)[0]
    return scenario, world, summary, t, R, info, evaluation


def _load_source(source):
    """``("result", Path)`` or ``("scenario", Scenario)``, raising a ValueError naming the path."""
    from field.safe_io import check_regular_file
    from scenes.tolerances import YAML_MAX_BYTES

    from ..worlds import load

    if hasattr(source, "planner") and hasattr(source, "scene"):
        return "scenario", source
    if not isinstance(source, (str, os.PathLike)):
        raise ValueError(f"source: expected a result folder, a scenario YAML path or an example name, "
                         f"got {type(source).__name__}")  # fmt: skip
    p = Path(source)
    if p.is_dir():
        return "result", p
    if os.path.lexists(p):  # a FIFO or a device would block or never end: refused before the loader opens it
        check_regular_file(p, "source", YAML_MAX_BYTES)
        if p.suffix.lower() not in (".yaml", ".yml"):
            raise ValueError(f"source: {p} is neither a result folder nor a scenario YAML file")
    try:
        return "scenario", load(source)
    except FileNotFoundError:
        raise FileNotFoundError(f"source: {p} does not exist (a result folder, a scenario YAML or an example name)") \
            from None


# ------------------------------------------------------------------------------------------------
# Geometry
# ------------------------------------------------------------------------------------------------


def frustum_corners(camera, length=None):
    """(4, 3) float64: the four image-corner rays of a ``field.PinholeCamera`` in the camera
    frame (+z = optical axis), each scaled to the drawn range (``length`` m, else
    ``camera.max_range``, else :data:`UNLIMITED_RANGE_FRUSTUM_M`); range is Euclidean, so the
    corners lie on that sphere."""
    rng = camera.max_range if camera.max_range is not None else UNLIMITED_RANGE_FRUSTUM_M
    if length is not None:
        rng = float(length)
    uv = np.array([[0.0, 0.0], [camera.width, 0.0], [camera.width, camera.height], [0.0, camera.height]])
    d = np.column_stack([(uv[:, 0] - camera.cx) / camera.fx, (uv[:, 1] - camera.cy) / camera.fy, np.ones(4)])
    return float(rng) * d / np.linalg.norm(d, axis=1, keepdims=True)


def frustum_lines(positions, rotations, corners):
    """Line vertices (with NaN breaks) of frustums at poses ``(N, 3)``, ``(N, 3, 3)``: apex to
    each corner, and the far rectangle. Returns (N * 13, 3) float64."""
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    c = positions[:, None, :] + np.einsum("nij,kj->nki", rotations, corners)  # (N, 4, 3) world
    a = positions[:, None, :]
    nan = np.full((len(positions), 1, 3), np.nan)
    # apex c0 c1 apex c2 c3 apex | c0 c3 ; c1 c2 (as polylines with breaks)
    seq = np.concatenate([a, c[:, 0:1], c[:, 1:2], a, c[:, 2:3], c[:, 3:4], a, nan,
                          c[:, 0:1], c[:, 3:4], nan, c[:, 1:2], c[:, 2:3], nan], axis=1)  # fmt: skip
    return seq.reshape(-1, 3)


def _visible(world, positions, rotations, camera):
    """(K, M) bool: the localization camera's visibility with occlusion, in bounded chunks."""
    from ..evaluation.localization import visible_landmarks

    M = len(world.landmarks)
    step = max(1, VISIBILITY_CHUNK_PAIRS // max(M, 1))
    out = np.zeros((len(positions), M), dtype=bool)
    for i in range(0, len(positions), step):
        t, R = positions[i:i + step], rotations[i:i + step]
        mask = world.occlusion.visible(t, world.landmarks)
        out[i:i + step] = visible_landmarks(t, R, world.landmarks, camera, visible_mask=mask)
    return out


def _field_layer(fld, metric, z, max_cells):
    """Voxel centres of the layer nearest ``z``, strided to ``max_cells``, with the best view."""
    from field import best_view

    from .plots import layer_index

    k = layer_index(fld, z)
    nx, ny = int(fld.shape[0]), int(fld.shape[1])
    stride = max(1, int(math.ceil(math.sqrt(nx * ny / max_cells))))
    while math.ceil(nx / stride) * math.ceil(ny / stride) > max_cells:
        stride += 1
    vs = float(fld.voxel_size)
    xs = fld.lower[0] + (np.arange(nx)[::stride] + 0.5) * vs
    ys = fld.lower[1] + (np.arange(ny)[::stride] + 0.5) * vs
    zc = float(fld.lower[2] + (k + 0.5) * vs)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    P = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, zc)])
    bv = best_view(fld, P, metric=metric)
    return P, np.asarray(bv.optical_axis), np.asarray(bv.value, dtype=np.float64), zc, stride


def _field_metric(fld, wanted):
    from field.metrics import metric_for_kernel

    try:
        metric_for_kernel(wanted, fld.kernel)
        return wanted
    except ValueError:
        own = metric_for_kernel(None, fld.kernel)
        log.warning("the field (kernel %s) does not answer %s; its layer shows %s", fld.kernel, wanted, own)
        return own


def view_data(source, *, budget=None, z=None, field=True):
    """Gather and decimate what the page draws (see :class:`ViewData`).

    Parameters
    ----------
    source : result folder, scenario YAML path, example name or ``scenes.Scenario``
    budget : ViewBudget or None (the defaults)
    z : float or None, m
        Height of the field layer (the nearest voxel layer); None: the start position's height.
    field : bool
        Build the field and draw its layer (False: skip it, e.g. for a quick look).

    Raises
    ------
    FileNotFoundError, ValueError, scenes.ScenarioError
        A folder that is not a result folder, a file that is not a scenario, a bad scenario;
        the message names the path.
    """
    from ..evaluation.evaluate import localization_camera
    from ..worlds import world_and_field as _world_and_field

    budget = ViewBudget() if budget is None else budget
    if not isinstance(budget, ViewBudget):
        raise ValueError(f"budget: expected a ViewBudget, got {type(budget).__name__}")
    kind, obj = _load_source(source)
    evaluation, summary = None, {}
    if kind == "result":
        scenario, world, summary, t, R, info, evaluation = _read_result_dir(obj)
        metric = str(summary.pop("metric") or scenario.objective.metric)
        src = str(obj)
        fld = _world_and_field(scenario, need_field=True)[1] if field else None
    else:
        scenario = obj
        world, fld = _world_and_field(scenario, need_field=field)
        metric = scenario.objective.metric
        t = np.array([scenario.start.position, scenario.goal.position], dtype=np.float64)
        R = np.stack([scenario.start.camera_rotation(scenario.camera), scenario.goal.camera_rotation(scenario.camera)])
        info = np.full(2, np.nan)
        src = getattr(scenario, "name", "scenario")
    field_metric = _field_metric(fld, metric) if fld is not None else None
    if kind == "scenario" and fld is not None:
        info = np.asarray(fld.metric(t, R, metric=field_metric, outside="clip"), dtype=np.float64)
        metric = field_metric

    camera = localization_camera(scenario)
    pose_corners = frustum_corners(camera)
    corners = frustum_corners(camera, path_frustum_length(world.bounds, camera.max_range))
    K = len(t)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(t, axis=0), axis=1))]) if K else np.zeros(0)

    # slider poses, evenly spaced in arc length (both ends included)
    if kind == "scenario":
        pose_index = np.arange(K, dtype=np.int64)
        pose_names = ["start", "goal"]
    else:
        if K <= budget.max_slider_poses:
            pose_index = np.arange(K, dtype=np.int64)
        else:
            targets = np.linspace(0.0, arc[-1], budget.max_slider_poses)
            pose_index = np.unique(np.clip(np.searchsorted(arc, targets), 0, K - 1))
        pose_names = [f"{arc[i]:.1f} m" for i in pose_index]
    vis = _visible(world, t[pose_index], R[pose_index], camera)
    seen = [np.flatnonzero(v) for v in vis]

    pose_error = pose_status = None
    ev_pos = ev_err = None
    if evaluation is not None:
        ev_pos, ev_err, ev_status, _ = evaluation
        near = np.array([np.argmin(((ev_pos - t[k]) ** 2).sum(axis=1)) for k in pose_index], dtype=np.int64)
        pose_error = ev_err[near]
        pose_status = [ev_status[i] for i in near]

    frustum_index = pose_index[_even_subset(len(pose_index), budget.max_frustums)] if kind == "result" \
        else np.zeros(0, dtype=np.int64)  # fmt: skip

    tris = np.asarray(world.mesh.triangles, dtype=np.float64)
    textured = np.asarray(world.textured, dtype=bool)
    ceiling = split_ceiling(tris, world.bounds, loaded_mesh=not world.geometry.solids_cover_mesh)
    ceiling_tris = tris[ceiling][_even_subset(int(ceiling.sum()), budget.max_triangles)]
    tris, textured = tris[~ceiling], textured[~ceiling]
    keep = _even_subset(len(tris), budget.max_triangles)
    if len(keep) < len(tris):
        log.warning("scene mesh: drawing %d of %d triangles (budget.max_triangles)", len(keep), len(tris))
    tris, textured = tris[keep], textured[keep]

    lm = np.asarray(world.landmarks, dtype=np.float64)
    if world.landmark_faces is not None:
        labels = np.asarray(world.face_labels, dtype=object)[np.asarray(world.landmark_faces)]
    else:
        labels = np.full(len(lm), "", dtype=object)
    drawn = _even_subset(len(lm), budget.max_landmarks)

    if fld is not None:
        zq = float(np.clip(scenario.start.position[2], fld.lower[2], fld.upper[2])) if z is None else z
        fp, fa, fv, fz, fstride = _field_layer(fld, field_metric, zq, budget.max_field_cells)
        free = ~world.collision.inside_solid(fp)  # cells inside shelves / furniture would hide them
        fp, fa, fv = fp[free], fa[free], fv[free]
    else:
        fp, fa, fv, fz, fstride = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), None, 1

    return ViewData(
        name=str(scenario.name), kind=kind, source=src, triangles=tris, triangle_textured=textured,
        landmarks=lm, landmark_labels=labels, drawn_landmarks=drawn,
        lower=np.asarray(world.bounds[0], dtype=np.float64), upper=np.asarray(world.bounds[1], dtype=np.float64),
        start=np.asarray(scenario.start.position, dtype=np.float64),
        goal=np.asarray(scenario.goal.position, dtype=np.float64),
        positions=t, rotations=R, information=np.asarray(info, dtype=np.float64), metric=metric, arc_length=arc,
        pose_index=pose_index, pose_names=pose_names, pose_information=np.asarray(info, dtype=np.float64)[pose_index],
        seen=seen, pose_error=pose_error, pose_status=pose_status, frustum_index=frustum_index,
        frustum_corners=corners, field_positions=fp, field_axes=fa, field_value=fv, field_z=fz,
        field_metric=field_metric, field_stride=fstride, evaluated_positions=ev_pos, evaluated_error=ev_err,
        summary=summary, ceiling_triangles=ceiling_tris, pose_frustum_corners=pose_corners,
    )  # fmt: skip


# ------------------------------------------------------------------------------------------------
# Figure
# ------------------------------------------------------------------------------------------------


def _import_plotly():
    try:
        import plotly.graph_objects as go
    except ImportError:
        raise ImportError("the 3D view needs plotly: pip install -e '.[view]' (or pip install 'plotly>=5')") from None
    return go


def _r(a):
    """Rounded list for the page (NaN -> None: a line break in plotly)."""
    a = np.round(np.asarray(a, dtype=np.float64), COORD_DECIMALS)
    return [None if not math.isfinite(v) else float(v) for v in a.ravel()]


def _colour_values(v):
    """(values for the colour scale, title prefix): log10 when the positive values span > 100x.
    Values without a colour (non-finite; zero or negative on a log scale) take the scale's
    bottom (plotly's colour arrays take no gaps)."""
    v = np.asarray(v, dtype=np.float64)
    pos = v[np.isfinite(v) & (v > 0)]
    pre = ""
    if pos.size and pos.max() > 100.0 * pos.min():
        v = np.where(np.isfinite(v) & (v > 0), np.log10(np.where(v > 0, v, 1.0)), np.nan)
        pre = "log10 "
    ok = np.isfinite(v)
    return np.where(ok, v, float(np.min(v[ok])) if ok.any() else 0.0), pre


def _fmt(v, unit=""):
    return "n/a" if v is None or not math.isfinite(float(v)) else f"{float(v):.4g}{unit}"


def _pose_text(data, j):
    k = int(data.pose_index[j])
    parts = [_esc(data.pose_names[j]) + (f" along the path ({k + 1}/{len(data.positions)})" if data.kind == "result"
                                         else "")]  # fmt: skip
    parts.append(f"{_esc(data.metric)} {_fmt(data.pose_information[j])}")
    parts.append(f"{len(data.seen[j])} landmarks seen")
    if data.pose_error is not None:
        e = data.pose_error[j]
        st = data.pose_status[j]
        parts.append(f"localization error {_fmt(1000 * e if e == e else e, ' mm')}"
                     + ("" if st == "ok" else f" ({_esc(st)})"))  # fmt: skip
    return "selected pose: " + ", ".join(parts)


def build_figure(data, budget=None):
    """The plotly ``Figure`` of a :class:`ViewData` (traces named by layer)."""
    go = _import_plotly()
    budget = ViewBudget() if budget is None else budget
    traces = []

    # scene mesh, then its ceiling (a layer off until clicked: it hides the inside from above)
    ceiling = data.ceiling_triangles if data.ceiling_triangles is not None else np.zeros((0, 3, 3))
    if len(ceiling):
        flat = ceiling.reshape(-1, 3)
        n = len(ceiling)
        traces.append(go.Mesh3d(
            x=_r(flat[:, 0]), y=_r(flat[:, 1]), z=_r(flat[:, 2]), i=list(range(0, 3 * n, 3)),
            j=list(range(1, 3 * n, 3)), k=list(range(2, 3 * n, 3)), color="rgb(170,170,180)", opacity=0.3,
            flatshading=True, name="ceiling", showlegend=True, hoverinfo="skip", showscale=False,
            visible="legendonly",
        ))  # fmt: skip
    tri = data.triangles
    if len(tri):
        flat = tri.reshape(-1, 3)
        n = len(tri)
        colours = np.where(data.triangle_textured, "rgb(214,170,120)", "rgb(170,170,180)")
        traces.append(go.Mesh3d(
            x=_r(flat[:, 0]), y=_r(flat[:, 1]), z=_r(flat[:, 2]), i=list(range(0, 3 * n, 3)),
            j=list(range(1, 3 * n, 3)), k=list(range(2, 3 * n, 3)), facecolor=colours.tolist(), opacity=0.3,
            flatshading=True, name="scene mesh", showlegend=True, hoverinfo="skip", showscale=False,
        ))  # fmt: skip

    # landmarks by surface label
    idx = data.drawn_landmarks
    labels = data.landmark_labels[idx]
    uniq = sorted(set(labels.tolist()))
    for c, lab in enumerate(uniq):
        sel = idx[labels == lab]
        p = data.landmarks[sel]
        traces.append(go.Scatter3d(
            x=_r(p[:, 0]), y=_r(p[:, 1]), z=_r(p[:, 2]), mode="markers",
            marker=dict(size=1.6, color=_LABEL_COLOURS[c % len(_LABEL_COLOURS)], opacity=0.55),
            name=f"landmarks: {_esc(lab)}" if lab else "landmarks", legendgroup="landmarks", hoverinfo="skip",
        ))  # fmt: skip

    # path coloured by information (every user string through _esc: plotly reads its pseudo-HTML)
    metric, field_metric = _esc(data.metric), _esc(data.field_metric)
    K = len(data.positions)
    has_path = data.kind == "result" and K >= 2
    pi = _even_subset(K, budget.max_path_points)
    shared = _shared_colour_range(data, pi) if has_path else None
    if has_path:
        p = data.positions[pi]
        cv, pre = _colour_values(data.information[pi]) if shared is None else shared["path"]
        rng = {} if shared is None else dict(cmin=shared["cmin"], cmax=shared["cmax"])
        traces.append(go.Scatter3d(
            x=_r(p[:, 0]), y=_r(p[:, 1]), z=_r(p[:, 2]), mode="lines+markers", name=f"path ({metric})",
            line=dict(width=7, color=_r(cv), colorscale="Viridis", **rng),
            marker=dict(size=2.5, color=_r(cv), colorscale="Viridis", showscale=True, **rng,
                        colorbar=dict(title=dict(text=f"path: {pre}{metric}"), x=1.0, len=0.45, y=0.77)),
            text=[f"{data.arc_length[i]:.2f} m, {metric} {_fmt(data.information[i])}" for i in pi],
            hoverinfo="text",
        ))  # fmt: skip
        if len(data.frustum_index):
            fl = frustum_lines(data.positions[data.frustum_index], data.rotations[data.frustum_index],
                               data.frustum_corners)
            traces.append(go.Scatter3d(
                x=_r(fl[:, 0]), y=_r(fl[:, 1]), z=_r(fl[:, 2]), mode="lines", name="camera frustums",
                line=dict(width=2, color="rgba(255,140,0,0.55)"), hoverinfo="skip",
            ))  # fmt: skip

    # localization error (after evaluate)
    if data.evaluated_positions is not None and len(data.evaluated_positions):
        ei = _even_subset(len(data.evaluated_positions), budget.max_path_points)
        p = data.evaluated_positions[ei]
        e = data.evaluated_error[ei]
        ok = np.isfinite(e)
        mm = np.where(ok, 1000.0 * e, np.nan)
        traces.append(go.Scatter3d(
            x=_r(p[ok, 0]), y=_r(p[ok, 1]), z=_r(p[ok, 2] + 0.05), mode="markers", name="localization error (mm)",
            marker=dict(size=3.5, color=_r(mm[ok]), colorscale="Reds", showscale=True,
                        colorbar=dict(title=dict(text="localization error, mm"), x=1.16, len=0.45, y=0.77)),
            text=[f"position error {v:.3g} mm" for v in mm[ok]], hoverinfo="text", visible="legendonly",
        ))  # fmt: skip
        if (~ok).any():
            traces.append(go.Scatter3d(
                x=_r(p[~ok, 0]), y=_r(p[~ok, 1]), z=_r(p[~ok, 2] + 0.05), mode="markers",
                name="localization failures", marker=dict(size=5, color="red", symbol="x"), hoverinfo="name",
            ))  # fmt: skip

    # field layer: best-view metric per cell and the best view directions
    if len(data.field_positions):
        fp, fa, fv = data.field_positions, data.field_axes, data.field_value
        cv, pre = _colour_values(fv) if shared is None else shared["field"]
        scale = dict(colorscale="Plasma") if shared is None else dict(colorscale="Viridis", cmin=shared["cmin"],
                                                                         cmax=shared["cmax"])  # fmt: skip
        step = _cell_step(fp)
        vs = 0.8 * step if step > 0 else 0.5
        head = fp + vs * fa
        seg = np.stack([fp, head, np.full_like(fp, np.nan)], axis=1).reshape(-1, 3)
        # the field layer starts hidden (it would hide the path): one click on its legend entry shows it
        traces.append(go.Scatter3d(
            x=_r(fp[:, 0]), y=_r(fp[:, 1]), z=_r(fp[:, 2]), mode="markers",
            name=f"field at z = {data.field_z:.2f} m ({field_metric}, best view)", legendgroup="field",
            marker=dict(size=4, symbol="square", color=_r(cv), opacity=0.8, showscale=True, **scale,
                        colorbar=dict(title=dict(text=f"field: {pre}{field_metric}"), x=1.0, len=0.45, y=0.25)),
            text=[f"{field_metric} at best view {_fmt(v)}" for v in fv], hoverinfo="text", visible="legendonly",
        ))  # fmt: skip
        traces.append(go.Scatter3d(
            x=_r(seg[:, 0]), y=_r(seg[:, 1]), z=_r(seg[:, 2]), mode="lines", name="best view directions",
            legendgroup="field", line=dict(width=3, color="rgb(60,20,90)"), hoverinfo="skip", visible="legendonly",
        ))  # fmt: skip
        traces.append(go.Scatter3d(
            x=_r(head[:, 0]), y=_r(head[:, 1]), z=_r(head[:, 2]), mode="markers", name="best view (arrow heads)",
            legendgroup="field", showlegend=False, marker=dict(size=2, color="rgb(60,20,90)"), hoverinfo="skip",
            visible="legendonly",
        ))  # fmt: skip

    # start, goal
    for name, p, sym, col in (("start", data.start, "circle", "limegreen"), ("goal", data.goal, "diamond", "gold")):
        traces.append(go.Scatter3d(x=[float(p[0])], y=[float(p[1])], z=[float(p[2])], mode="markers", name=name,
                                   marker=dict(size=8, symbol=sym, color=col, line=dict(width=2, color="black")),
                                   hoverinfo="name"))  # fmt: skip

    # the selected pose: frustum and landmarks seen (updated by the slider)
    steps_frustum, steps_seen = [], []
    for j, k in enumerate(data.pose_index):
        fl = frustum_lines(data.positions[k], data.rotations[k], data.frustum_corners
                           if data.pose_frustum_corners is None else data.pose_frustum_corners)
        steps_frustum.append((_r(fl[:, 0]), _r(fl[:, 1]), _r(fl[:, 2])))
        s = data.seen[j]
        s = s[_even_subset(len(s), budget.max_seen_landmarks)]
        p = data.landmarks[s]
        steps_seen.append((_r(p[:, 0]), _r(p[:, 1]), _r(p[:, 2])))
    i_frustum = len(traces)
    f0, s0 = steps_frustum[0], steps_seen[0]
    traces.append(go.Scatter3d(x=f0[0], y=f0[1], z=f0[2], mode="lines", name="camera at the selected pose",
                               line=dict(width=6, color="crimson"), hoverinfo="skip"))  # fmt: skip
    traces.append(go.Scatter3d(x=s0[0], y=s0[1], z=s0[2], mode="markers", name="landmarks seen at the selected pose",
                               marker=dict(size=3.2, color="crimson"), hoverinfo="skip"))  # fmt: skip
    i_seen = i_frustum + 1

    steps = []
    for j in range(len(data.pose_index)):
        fx, fy, fz = steps_frustum[j]
        sx, sy, sz = steps_seen[j]
        steps.append(dict(
            method="update", label=_esc(data.pose_names[j]),
            args=[{"x": [fx, sx], "y": [fy, sy], "z": [fz, sz]}, {"title.text": _title(data, j)}, [i_frustum, i_seen]],
        ))  # fmt: skip

    lo, hi = data.lower, data.upper
    pad = 0.03 * (hi - lo) + 0.1
    axis = lambda t, a: dict(title=dict(text=f"{t} [m]"), range=[float(lo[a] - pad[a]), float(hi[a] + pad[a])],  # noqa: E731
                             backgroundcolor="rgb(245,245,248)", gridcolor="rgb(215,215,220)")
    ext = hi - lo + 2 * pad
    ratio = ext / float(np.max(ext))
    fig = go.Figure(data=traces)
    fig.update_layout(
        title=dict(text=_title(data, 0), x=0.01, xanchor="left", font=dict(size=14)),
        scene=dict(xaxis=axis("x", 0), yaxis=axis("y", 1), zaxis=axis("z", 2), aspectmode="manual",
                   aspectratio=dict(x=float(ratio[0]), y=float(ratio[1]), z=float(ratio[2])),
                   camera=dict(eye=dict(x=-0.55, y=-1.05, z=0.75)), domain=dict(x=[0.15, 0.9], y=[0.0, 1.0]),
                   uirevision="keep"),
        legend=dict(x=0.0, y=0.92, bgcolor="rgba(255,255,255,0.8)", bordercolor="rgb(180,180,180)", borderwidth=1,
                    title=dict(text="layers (click to show / hide)"), itemsizing="constant"),
        sliders=[dict(active=0, steps=steps, x=0.05, len=0.9, y=0.0, pad=dict(t=10, b=10),
                      currentvalue=dict(prefix="pose: ", visible=True))],
        margin=dict(l=0, r=0, t=70, b=40), paper_bgcolor="white", uirevision="keep",
    )  # fmt: skip
    return fig


def _shared_colour_range(data, path_index):
    """One colour scale for the path and the field layer when they show the same metric (and
    the field is drawn): ``{"path": (values, prefix), "field": (values, prefix), "cmin", "cmax"}``
    with both value sets on the same scale (log10 for both when the positive values of both
    together span > 100x) and ``cmin``/``cmax`` over both; None otherwise."""
    if not len(data.field_positions) or data.field_metric != data.metric:
        return None
    path_v = np.asarray(data.information, dtype=np.float64)[path_index]
    field_v = np.asarray(data.field_value, dtype=np.float64)
    both, pre = _colour_values(np.concatenate([path_v, field_v]))
    ok = np.isfinite(np.concatenate([path_v, field_v]))
    if not ok.any():
        return None
    cmin, cmax = float(np.min(both)), float(np.max(both))
    cmax = cmax if cmax > cmin else cmin + 1.0  # a constant layer still gets a colour scale
    n = len(path_v)
    return {"path": (both[:n], pre), "field": (both[n:], pre), "cmin": round(cmin, 6), "cmax": round(cmax, 6)}


def render_html(data, budget=None):
    """The page of a :class:`ViewData` as one self-contained HTML string (plotly.js inlined)."""
    fig = build_figure(data, budget)
    html = fig.to_html(include_plotlyjs=True, full_html=True, config={"displaylogo": False, "responsive": True},
                       default_width="100%", default_height="100vh")  # fmt: skip
    return html.replace("<head>", f"<head><title>{_html.escape(data.name)}: 3D view</title>", 1)


def _cell_step(p):
    """Spacing (m) of a strided voxel layer's cells."""
    xs = np.unique(np.round(p[:, 0], 6))
    ys = np.unique(np.round(p[:, 1], 6))
    steps = [np.min(np.diff(a)) for a in (xs, ys) if len(a) > 1]
    return float(min(steps)) if steps else 0.0


def _title(data, j):
    s = data.summary
    trajectory = s.get("planner") is None and s.get("init") is not None  # a folder of `optimize`
    what = ("trajectory" if trajectory else "plan") if data.kind == "result" else "scenario (before planning)"
    head = f"<b>{_esc(data.name)}</b>: " + what
    if data.kind == "result" and s.get("path_length") is not None:
        by = f"optimized, {s.get('init')} init" if trajectory else s.get("planner")
        head += f" ({_esc(by)}, length {float(s['path_length']):.2f} m, min {_esc(data.metric)} " \
                f"{_fmt(s.get('information_min'))})"  # fmt: skip
    return head + "<br><sup>" + _pose_text(data, j) + "</sup>"


# ------------------------------------------------------------------------------------------------
# Entry points
# ------------------------------------------------------------------------------------------------


def default_out_path(source):
    """Where :func:`write_view` writes without ``out_path``: ``DIR/view.html`` for a result
    folder, ``view_<stem>.html`` in the working folder for a scenario."""
    if not hasattr(source, "scene") and Path(source).is_dir():
        return Path(source) / VIEW_FILE
    name = getattr(source, "name", None) or Path(str(source)).stem
    return Path(f"view_{_SAFE_NAME.sub('_', str(name))}.html")  # a scenario's name: no "/" or ".." leaves the folder


def _check_not_foreign(out):
    """``ValueError`` when ``out`` exists and is not a 3D view the planner wrote (its
    ``<title>...: 3D view</title>``): a user's file is never overwritten."""
    import os
    import stat

    try:
        st = os.lstat(out)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise ValueError(f"out_path: cannot check {out}: {exc.strerror or type(exc).__name__}") from None
    head = b""
    if stat.S_ISREG(st.st_mode):
        with open(out, "rb") as fh:
            head = fh.read(4096)
    if not (b": 3D view</title>" in head and b"<html" in head.lower()):
        raise ValueError(f"out_path: {out} exists and is not a 3D view written by the planner; it is never "
                         "overwritten: give another file")  # fmt: skip


def add_view(folder):
    """Write ``view.html`` into a result folder being saved (``PlanResult.save(..., extra=add_view)``):
    the run's files are already there. Returns ``[VIEW_FILE]``."""
    write_view(folder, Path(folder) / VIEW_FILE)
    return [VIEW_FILE]


def write_view(source, out_path=None, *, budget=None, z=None, field=True):
    """Write the interactive 3D view of ``source`` as one self-contained HTML file (atomic).

    Parameters
    ----------
    source : result folder (``run``/``evaluate``), scenario YAML path, example name or Scenario
    out_path : path or None (:func:`default_out_path`)
    budget : ViewBudget or None
    z : float or None, m: field layer height (default: the start's height)
    field : bool: draw the field layer

    Returns
    -------
    pathlib.Path of the written file.

    Raises
    ------
    ImportError (plotly missing, naming the extra), FileNotFoundError / ValueError /
    scenes.ScenarioError (bad input, naming the path).
    """
    _import_plotly()
    budget = ViewBudget() if budget is None else budget
    out = Path(out_path) if out_path is not None else default_out_path(source)
    if out.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"out_path: must end in .html, got {str(out)!r}")
    _check_not_foreign(out)
    data = view_data(source, budget=budget, z=z, field=field)
    atomic_write(out, render_html(data, budget))
    log.info("3D view of %s -> %s (%.1f MB)", data.source, out, out.stat().st_size / 1e6)
    return out


# ------------------------------------------------------------------------------------------------
# Headless browser (screenshots for docs/ and the browser test)
# ------------------------------------------------------------------------------------------------

#: Browser executables tried by :func:`find_browser`, in order.
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
#: Flags for WebGL without a GPU (SwiftShader) in headless Chromium.
HEADLESS_FLAGS = ("--headless=new", "--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                  "--disable-gpu-sandbox", "--hide-scrollbars", "--no-first-run", "--disable-extensions",
                  "--mute-audio")  # fmt: skip


def find_browser():
    """Path of a Chromium-like browser on PATH (``$VIEW_BROWSER`` first), or None."""
    env = os.environ.get("VIEW_BROWSER")
    for name in ((env,) if env else ()) + BROWSERS:
        p = shutil.which(name)
        if p:
            return p
    return None


def run_browser(url, *args, browser=None, window_size=(1400, 900), budget_ms=15000, timeout=120):
    """Run headless Chromium on ``url`` with extra ``args`` (``--screenshot=...``,
    ``--dump-dom``); returns the ``subprocess.CompletedProcess`` (stdout: the DOM for
    ``--dump-dom``). A throw-away profile folder is used and removed."""
    exe = browser or find_browser()
    if exe is None:
        raise FileNotFoundError("browser: no chromium on PATH (apt-get install chromium)")
    with tempfile.TemporaryDirectory(prefix="view-browser-") as prof:
        cmd = [exe, *HEADLESS_FLAGS, f"--user-data-dir={prof}", f"--window-size={window_size[0]},{window_size[1]}",
               f"--virtual-time-budget={int(budget_ms)}", *args, str(url)]  # fmt: skip
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)


def screenshot(html_path, png_path, *, browser=None, window_size=(1400, 900), budget_ms=15000):
    """PNG screenshot of a view page in headless Chromium (WebGL through SwiftShader).

    Returns the PNG path; raises ``RuntimeError`` when the browser wrote none."""
    png = Path(png_path).resolve()
    png.parent.mkdir(parents=True, exist_ok=True)
    if png.exists():
        png.unlink()
    url = Path(html_path).resolve().as_uri()
    res = run_browser(url, f"--screenshot={png}", browser=browser, window_size=window_size, budget_ms=budget_ms)
    if not png.is_file():
        tail = (res.stderr or "").strip().splitlines()[-3:]
        raise RuntimeError(f"screenshot: the browser wrote no {png} (exit {res.returncode}: {' | '.join(tail)})")
    return png
