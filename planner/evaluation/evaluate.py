"""Localization evaluation of planned paths (``python -m planner evaluate RESULT_DIR``).

A saved plan (``result.json``, ``path.csv``, ``scenario.yaml``) or trajectory (``optimize``:
``trajectory.csv`` instead of ``path.csv``) is resampled at a fixed spacing and a simulated
camera localizes at every pose against the scenario's landmarks, with occlusion by the scene
(see :mod:`planner.evaluation.localization`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from field import PinholeCamera
from field.atomic import atomic_write as atomic_write_bytes
from field.rotations import quat_wxyz_to_matrix

from ..results.csvio import parse_poses_csv, parse_result_json
from .localization import LocalizationOptions, resample_path, simulate_localization

__all__ = ["localization_camera", "localization_options", "evaluate_path", "localize_poses", "evaluate_result_dir", "Evaluation",
           "DEFAULT_SPACING", "read_result_dir", "read_path_csv", "evaluation_bytes"]  # fmt: skip

#: Pose spacing (m) along the path for the evaluation.
DEFAULT_SPACING = 0.1


def localization_camera(scenario):
    """The pinhole camera the simulation uses for a scenario.

    A ``pinhole`` scenario camera is used as it is. A ``cone`` camera becomes a square pinhole
    image with focal length ``camera.focal_length_px`` whose half-width subtends the cone's
    half-angle (so the image is inscribed in the cone horizontally and vertically).
    """
    cam = scenario.camera
    if cam.model == "pinhole":
        return PinholeCamera(cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height, cam.min_range, cam.max_range)
    f = float(cam.focal_length_px)
    half = math.radians(cam.half_fov_deg)
    if half >= math.pi / 2:
        raise ValueError(f"camera.half_fov_deg: a pinhole image needs a half-FoV below 90 deg, got {cam.half_fov_deg}")
    size = max(int(round(2 * f * math.tan(half))), 2)
    return PinholeCamera(f, f, size / 2.0, size / 2.0, size, size, cam.min_range, cam.max_range)


def localization_options(scenario, **overrides):
    """:class:`LocalizationOptions` from a scenario's ``localization:`` and ``camera.pixel_noise``."""
    loc = scenario.localization
    kwargs = dict(
        pixel_noise=float(scenario.camera.pixel_noise),
        min_landmarks=int(loc.min_landmarks),
        init=loc.init,
        init_noise_position=float(loc.init_noise_position),
        init_noise_rotation=math.radians(loc.init_noise_rotation_deg),
    )
    kwargs.update(overrides)
    return LocalizationOptions(**kwargs)


@dataclass
class Evaluation:
    """A localization evaluation of one path.

    Attributes
    ----------
    localization : planner.evaluation.localization.LocalizationResult
    positions : (S, 3) float64, the resampled true path (m)
    rotations : (S, 3, 3) float64, ``R_world_cam``
    spacing : float, m
    occlusion : bool
    """

    localization: object
    positions: np.ndarray
    rotations: np.ndarray
    spacing: float
    occlusion: bool

    def summary(self):
        out = self.localization.summary()
        out.update({"spacing_m": self.spacing, "occlusion": self.occlusion})
        return out

    def per_pose(self):
        """JSON-ready per-pose record (``localization.json``'s ``per_pose``; the 3D view reads it):
        ``positions`` (S, 3) m, ``position_error_m`` (S,), ``rotation_error_deg`` (S,) (None where
        no estimate), ``n_visible`` (S,) and ``status`` (S,) names (``ok``, ``too_few_landmarks``,
        ``diverged``)."""
        from .localization import FAILURE_NAMES

        loc = self.localization

        def num(a, digits):
            return [None if not math.isfinite(float(v)) else round(float(v), digits) for v in a]

        return {
            "positions": [[round(float(c), 6) for c in p] for p in self.positions],
            "position_error_m": num(loc.position_error, 9),
            "rotation_error_deg": num(np.degrees(loc.rotation_error), 6),
            "n_visible": [int(v) for v in loc.n_visible],
            "status": [FAILURE_NAMES[int(c)] for c in loc.status],
        }


def evaluate_path(scenario, world, positions, rotations, seed, spacing=DEFAULT_SPACING, occlusion=True, **overrides):
    """Simulate localization along a path.

    Parameters
    ----------
    scenario : scenes.Scenario
    world : scenes.World (from ``scenes.build_world(scenario)``)
    positions : (K, 3) float64, m; rotations : (K, 3, 3) float64, ``R_world_cam``
    seed : int
    spacing : float, m
    occlusion : bool: drop landmarks hidden by the scene (ray casting)
    **overrides : LocalizationOptions fields

    Returns
    -------
    Evaluation

    Raises
    ------
    ValueError : ``spacing`` asks for more poses, pose-landmark pairs or estimated bytes
        (:func:`evaluation_bytes`) than the limits of :mod:`planner.limits` (before allocating).
    """
    if isinstance(spacing, bool) or not isinstance(spacing, (int, float)) or not (math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing: must be a finite number > 0 (m), got {spacing!r}")
    from field.validation import as_poses

    opts = localization_options(scenario, **overrides)
    positions, rotations, _, _ = as_poses(positions, rotations)  # shapes and finite values, before the count
    _check_eval_budget(positions, spacing, len(world.landmarks), occlusion, opts.noise_model, opts.init)
    t, R = resample_path(positions, rotations, spacing)
    res = localize_poses(scenario, world, t, R, seed, occlusion, **overrides)
    return Evaluation(res, t, R, float(spacing), bool(occlusion))


def localize_poses(scenario, world, positions, rotations, seed, occlusion=True, **overrides):
    """Simulate localization at exactly these poses (no resampling; :func:`evaluate_path`
    resamples a path first): the scenario's camera and ``localization:`` options.

    positions : (K, 3) float64, m; rotations : (K, 3, 3) float64, ``R_world_cam``.
    Returns a :class:`planner.evaluation.localization.LocalizationResult`.
    """
    camera = localization_camera(scenario)
    opts = localization_options(scenario, **overrides)
    # the occlusion is tested chunk by chunk inside the simulation (bounded memory, no (K, M) mask)
    return simulate_localization(positions, rotations, world.landmarks, camera, opts, seed=seed,
                                 occlusion=world.occlusion if occlusion else None)


def _read_limited(path, what):
    """The bytes of ``path`` (a regular file of at most ``MAX_RESULT_FILE_BYTES``: a FIFO or a
    device is refused by ``stat`` before it is opened); ``ValueError`` naming ``what``."""
    from field.safe_io import read_bounded

    from ..limits import MAX_RESULT_FILE_BYTES

    try:
        return read_bounded(path, what, MAX_RESULT_FILE_BYTES)
    except OSError as exc:
        raise ValueError(f"{what}: cannot read {path}: {exc.strerror or type(exc).__name__}") from None


def read_path_csv(path, expected_poses=None):
    """Positions (K, 3) and camera rotations (K, 3, 3) from a ``path.csv`` written by PlanResult
    or a ``trajectory.csv`` written by TrajectoryResult (any header layout of
    :data:`planner.results.csvio.POSE_CSV_LAYOUTS`).

    Every row is checked (finite numbers, unit camera quaternions within 1e-3); ``expected_poses``
    (from ``result.json``) must match the row count. Messages name the file and the line, never
    its content.
    """
    path = Path(path)
    cols = parse_poses_csv(_read_limited(path, "path"), path, "path", empty=" (was the plan solved?)")
    q = cols.quaternions("cam")
    qb = cols.quaternions("body")
    a = np.column_stack([cols.positions, q] + ([qb] if qb is not None else []) + ([cols["t"]] if "t" in cols else []))
    if not np.isfinite(a).all():
        k = int(np.argmax(~np.isfinite(a).all(axis=1)))
        raise ValueError(f"path: {path}, pose {k}: non-finite position or quaternion")
    bad = np.abs(np.linalg.norm(q, axis=1) - 1.0) > 1e-3
    if bad.any():
        raise ValueError(f"path: {path}, pose {int(np.argmax(bad))}: camera quaternion is not a unit quaternion")
    if expected_poses is not None and len(a) != expected_poses:
        raise ValueError(f"path: {path} holds {len(a)} poses but result.json says {expected_poses} "
                         "(truncated, or from another run)")  # fmt: skip
    return cols.positions, quat_wxyz_to_matrix(q)


def result_pose_file(d):
    """``(name, count key)`` of the pose file of result folder ``d``: ``("path.csv", "n_poses")``
    of a plan (``run``), ``("trajectory.csv", "n_samples")`` of a trajectory (``optimize``).

    Raises
    ------
    FileNotFoundError
        Neither file is there.
    """
    d = Path(d)
    if (d / "path.csv").is_file() or not (d / "trajectory.csv").is_file():
        if not (d / "path.csv").is_file():
            raise FileNotFoundError(f"result_dir: {d / 'path.csv'} is missing, and there is no trajectory.csv "
                                    "either (run `python -m planner run` or `optimize` first)")  # fmt: skip
        return "path.csv", "n_poses"
    return "trajectory.csv", "n_samples"


def _read_result_json(path, count_key="n_poses"):
    meta = parse_result_json(_read_limited(path, "result_dir"), path)
    n = meta.get(count_key)
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError(f"result_dir: {path}: {count_key} must be an integer >= 0")
    seed = meta.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"result_dir: {path}: seed must be an integer >= 0")
    files = meta.get("files")
    if files is not None and (not isinstance(files, dict) or not all(isinstance(v, str) for v in files.values())):
        raise ValueError(f"result_dir: {path}: files must map file names to SHA-256 digests")
    run_id = meta.get("run_id")
    if run_id is not None and not isinstance(run_id, str):
        raise ValueError(f"result_dir: {path}: run_id must be a string")
    return meta


def _check_digest(meta, d, name):
    """``name`` must be the file ``result.json``'s run wrote (its SHA-256 is recorded there)."""
    import hashlib

    files = meta.get("files")
    if files is None:  # a folder written before run ids: only the pose count is checked
        return
    if name not in files:
        raise ValueError(f"result_dir: {d / name} is not part of run {meta.get('run_id')} (left from another run)")
    digest = hashlib.sha256(_read_limited(d / name, "result_dir")).hexdigest()
    if digest != files[name]:
        raise ValueError(f"result_dir: {d / name} does not match result.json (run {meta.get('run_id')}): "
                         "changed, truncated or from another run")  # fmt: skip


def read_result_dir(result_dir):
    """Validated parts of a plan or trajectory result folder: ``(meta, scenario, positions, rotations)``.

    Checks that the pose file (``path.csv``, or ``trajectory.csv`` of ``optimize``:
    :func:`result_pose_file`) and ``scenario.yaml`` belong to the run of ``result.json`` (its
    run id's SHA-256 digests, and the pose count) and refuses a mismatch. ``meta["n_poses"]``
    is the pose count of either kind. The scenario's file paths are absolute (as every result
    folder records them), so the folder reads the same from any working folder and after it
    is moved.

    Raises
    ------
    FileNotFoundError (a file is missing), ValueError (anything else wrong), ScenarioError
    """
    from scenes import ScenarioError, scenario_from_dict
    from scenes.scenario import load_yaml

    d = Path(result_dir)
    if d.exists() and not d.is_dir():
        raise ValueError(f"result_dir: {d} is not a folder")
    if not (d / "result.json").is_file():
        raise FileNotFoundError(f"result_dir: {d / 'result.json'} is missing (run `python -m planner run` first)")
    pose_file, count_key = result_pose_file(d)
    if not (d / "scenario.yaml").is_file():
        raise FileNotFoundError(f"result_dir: {d / 'scenario.yaml'} is missing (run `python -m planner run` first)")
    meta = _read_result_json(d / "result.json", count_key)
    meta.setdefault("n_poses", meta[count_key])
    for name in (pose_file, "scenario.yaml"):
        _check_digest(meta, d, name)
    try:
        data = load_yaml(_read_limited(d / "scenario.yaml", "result_dir"))
        scenario = scenario_from_dict(data, base_dir=str(d), check_world=False)
    except ScenarioError as exc:
        raise ScenarioError(exc.path, f"{exc.reason} (in {d / 'scenario.yaml'})") from None
    t, R = read_path_csv(d / pose_file, expected_poses=meta[count_key])
    return meta, scenario, t, R


#: Bytes per pose of the evaluation beyond the simulation (:func:`planner.evaluation.localization.localization_bytes`):
#: the per-pose record's Python lists and numbers (~300) and the JSON encoder's chunks, text and
#: its UTF-8 copy (~1700) of ``localization.json``.
RECORD_BYTES = 2048


def evaluation_bytes(n_poses, n_landmarks, occlusion=True, noise_model="pixel", init="truth_noise"):
    """Estimated peak working bytes of evaluating ``n_poses`` poses against ``n_landmarks``
    landmarks: the simulation's per-pose arrays and one chunk of pose-landmark pairs (bounded
    whatever the spacing; :func:`planner.evaluation.localization.localization_bytes`) plus the per-pose
    record written to ``localization.json`` (:data:`RECORD_BYTES` each)."""
    from .localization import localization_bytes

    return localization_bytes(n_poses, n_landmarks, noise_model, occlusion, init) + int(n_poses) * RECORD_BYTES


def _check_eval_budget(t, spacing, n_landmarks, occlusion, noise_model="pixel", init="truth_noise"):
    """Refuse a ``spacing`` whose poses along the path ``t (K, 3)``, pose-landmark pairs or
    estimated bytes pass :data:`planner.limits.MAX_EVAL_POSES`, ``MAX_EVAL_PAIRS`` or
    ``MAX_EVAL_BYTES`` (``ValueError`` naming ``spacing`` / ``--spacing``), before allocating."""
    from field.limits import format_bytes

    from ..limits import MAX_EVAL_BYTES, MAX_EVAL_PAIRS, MAX_EVAL_POSES

    length = float(np.linalg.norm(np.diff(t, axis=0), axis=1).sum()) if len(t) > 1 else 0.0
    n = max(int(math.ceil(length / spacing)), 1) + 1 if len(t) > 1 else 1  # resample_path's count
    head = f"spacing: {spacing:g} m along the {length:.4g} m path gives {n} poses"
    if n > MAX_EVAL_POSES:
        raise ValueError(f"{head}, more than {MAX_EVAL_POSES}; choose a larger --spacing")
    pairs = n * int(n_landmarks)
    if pairs > MAX_EVAL_PAIRS:
        raise ValueError(f"{head} x {n_landmarks} landmarks = {pairs} pose-landmark pairs (projections, occlusion "
                         f"rays, solver), more than {MAX_EVAL_PAIRS}; choose a larger --spacing")  # fmt: skip
    nbytes = evaluation_bytes(n, n_landmarks, occlusion, noise_model, init)
    if nbytes > MAX_EVAL_BYTES:
        raise ValueError(f"{head} x {n_landmarks} landmarks, an estimated {format_bytes(nbytes)} of working memory, "
                         f"more than {format_bytes(MAX_EVAL_BYTES)}; choose a larger --spacing")  # fmt: skip


def evaluate_result_dir(result_dir, seed=None, spacing=DEFAULT_SPACING, occlusion=True, write=True, **overrides):
    """Evaluate a saved plan folder; writes ``localization.json`` there (atomically) if ``write``.

    ``seed`` defaults to the plan's seed. The folder is validated first (:func:`read_result_dir`):
    a ``path.csv`` or ``scenario.yaml`` of another run, or a truncated one, is refused.
    """
    from scenes import build_world

    if isinstance(spacing, bool) or not isinstance(spacing, (int, float)) or not (math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing: must be a finite number > 0 (m), got {spacing!r}")
    d = Path(result_dir)
    meta, scenario, t, R = read_result_dir(d)
    world = build_world(scenario)
    seed = int(meta.get("seed", 0)) if seed is None else int(seed)
    ev = evaluate_path(scenario, world, t, R, seed, spacing=spacing, occlusion=occlusion, **overrides)
    if write:  # under the writers' lock, and only beside the run that was evaluated
        from ..limits import MAX_RESULT_FILE_BYTES
        from ..results.outfolder import folder_lock, read_json_record

        summary = {"result_dir": str(d), "run_id": meta.get("run_id"), **ev.summary(), "per_pose": ev.per_pose()}
        with folder_lock(d):
            now = read_json_record(d / "result.json", MAX_RESULT_FILE_BYTES)
            if now is None or now.get("run_id") != meta.get("run_id"):
                held = "no complete run" if now is None else f"run {now.get('run_id')}"
                raise ValueError(f"result_dir: {d} now holds {held}, not run {meta.get('run_id')} that was "
                                 "evaluated (written meanwhile); localization.json not written, evaluate again")
            atomic_write_bytes(d / "localization.json", (json.dumps(summary, indent=2) + "\n").encode())
    return ev
