"""Localization evaluation of planned paths (``python -m planner evaluate RESULT_DIR``).

A saved plan (``result.json``, ``path.csv``, ``scenario.yaml``) or trajectory (``optimize``:
``trajectory.csv`` instead of ``path.csv``) is resampled at a fixed spacing and localized at every pose by one of :data:`LOCALIZERS`:

* ``simulated`` (the default): a simulated camera against the scenario's landmarks, with
  occlusion by the scene (:mod:`planner.evaluation.localization`);
* ``colmap``: the real localizer, rendered images, SIFT, matching against a map with
  descriptors and RANSAC PnP (:mod:`planner.evaluation.colmap_localizer`); it also writes the
  true and the estimated trajectory as TUM files beside ``localization.json``.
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
           "DEFAULT_SPACING", "read_result_dir", "read_path_csv", "evaluation_bytes", "LOCALIZERS",
           "ColmapEvaluation", "evaluate_path_colmap"]  # fmt: skip

#: Pose spacing (m) along the path for the evaluation.
DEFAULT_SPACING = 0.1
#: The localizers of ``evaluate`` (``--localizer``); the first is the default.
LOCALIZERS = ("simulated", "colmap")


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
    from scenes import ScenarioError
    from scenes.scenario import load_yaml

    from ..worlds import scenario_from_dict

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


def check_localizer(localizer, flag="localizer"):
    """``localizer`` if it is one of :data:`LOCALIZERS`, else ``ValueError`` naming ``flag`` and the choices."""
    if not isinstance(localizer, str) or localizer not in LOCALIZERS:
        raise ValueError(f"{flag}: expected one of {', '.join(LOCALIZERS)}, got {localizer!r}")
    return localizer


@dataclass
class ColmapEvaluation:
    """A real-localizer evaluation of one path: :class:`planner.evaluation.colmap_localizer.ColmapLocalizationResult`
    ``localization``, the resampled true path ``positions (S, 3)`` / ``rotations (S, 3, 3)``, the
    ``spacing`` (m) and the map's ``map_source``."""

    localization: object
    positions: np.ndarray
    rotations: np.ndarray
    spacing: float
    map_source: str

    def summary(self):
        out = self.localization.summary()
        out.update({"spacing_m": self.spacing, "map": self.map_source})
        return out

    def per_pose(self):
        return self.localization.per_pose()


def evaluate_path_colmap(scenario, world, positions, rotations, spacing=DEFAULT_SPACING, feature_map=None,
                         options=None, cache_dir=None, scenario_path=None):  # fmt: skip
    """Localize along a path with the real localizer (:mod:`planner.evaluation.colmap_localizer`).

    Parameters
    ----------
    scenario, world : the plan's scenario and ``scenes.build_world(scenario)``
    positions : (K, 3) float64, m; rotations : (K, 3, 3) float64, ``R_world_cam``
    spacing : float, m, between the localized poses (:func:`resample_path`)
    feature_map : a :class:`scenes.feature_map.FeatureMap`, the path of its ``.npz``, or None:
        :func:`planner.evaluation.colmap_localizer.localization_map` (the scenario's COLMAP model,
        else the scene's cached reconstruction of the scenario file ``scenario_path``)
    options : ColmapLocalizerOptions or None; cache_dir : the map cache folder (None: the default)

    Returns
    -------
    ColmapEvaluation

    Raises
    ------
    ValueError : a spacing giving more than :data:`planner.limits.MAX_COLMAP_EVAL_POSES` poses
        (before any work), a pose inside a solid (naming it), a map without descriptors.
    """
    from field.validation import as_poses
    from scenes.feature_map import FeatureMap, load_feature_map

    from ..limits import MAX_COLMAP_EVAL_POSES
    from .colmap_localizer import ColmapLocalizer, ColmapLocalizerOptions, localization_map, survey_texture_seed

    if isinstance(spacing, bool) or not isinstance(spacing, (int, float)) or not (math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing: must be a finite number > 0 (m), got {spacing!r}")
    positions, rotations, _, _ = as_poses(positions, rotations)
    length = float(np.linalg.norm(np.diff(positions, axis=0), axis=1).sum()) if len(positions) > 1 else 0.0
    n = max(int(math.ceil(length / spacing)), 1) + 1 if len(positions) > 1 else 1
    if n > MAX_COLMAP_EVAL_POSES:
        raise ValueError(f"spacing: {spacing:g} m along the {length:.4g} m path gives {n} poses, more than "
                         f"{MAX_COLMAP_EVAL_POSES} for the colmap localizer (an image each); choose a larger --spacing")
    t, R = resample_path(positions, rotations, spacing)
    camera = localization_camera(scenario)
    if feature_map is None:
        fmap = localization_map(scenario, world, cache_dir, scenario_path)
        seed = survey_texture_seed(scenario.landmarks.path) if scenario.landmarks.source == "colmap" else None
        if seed is not None:  # render the texture the map's survey saw
            import dataclasses

            options = dataclasses.replace(options or ColmapLocalizerOptions(), texture_seed=seed)
    elif isinstance(feature_map, FeatureMap):
        fmap = feature_map
    else:
        fmap = load_feature_map(feature_map)
    res = ColmapLocalizer(world, fmap, camera, options).localize(R, t)
    return ColmapEvaluation(res, t, R, float(spacing), str(fmap.source))


def evaluate_result_dir(result_dir, seed=None, spacing=DEFAULT_SPACING, occlusion=True, write=True,
                        localizer="simulated", feature_map=None, cache_dir=None, **overrides):  # fmt: skip
    """Evaluate a saved plan folder; writes ``localization.json`` there (atomically) if ``write``.

    ``seed`` defaults to the plan's seed. The folder is validated first (:func:`read_result_dir`):
    a ``path.csv`` or ``scenario.yaml`` of another run, or a truncated one, is refused.

    ``localizer`` is one of :data:`LOCALIZERS`. ``simulated``: :func:`evaluate_path`
    (``occlusion`` and ``overrides``, :class:`LocalizationOptions` fields, apply). ``colmap``:
    :func:`evaluate_path_colmap` with ``feature_map`` and ``cache_dir`` (``seed`` seeds RANSAC;
    ``overrides`` are :class:`planner.evaluation.colmap_localizer.ColmapLocalizerOptions`
    fields); it also writes the TUM files :data:`planner.evaluation.colmap_localizer.TUM_FILES`.
    ``localization.json`` names the localizer (``"localizer"``); a write of one localizer removes
    the TUM files of an earlier ``colmap`` evaluation (ours only, recognized by their marker line).
    """
    from scenes import build_world

    check_localizer(localizer)
    if isinstance(spacing, bool) or not isinstance(spacing, (int, float)) or not (math.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing: must be a finite number > 0 (m), got {spacing!r}")
    if localizer == "colmap":
        from .colmap_localizer import ColmapLocalizerOptions

        if not occlusion:
            raise ValueError("occlusion: the colmap localizer renders images (occlusion is exact); "
                             "--no-occlusion is only for --localizer simulated")  # fmt: skip
        try:
            ColmapLocalizerOptions(**overrides)  # bad options fail before the folder is read
        except TypeError as exc:
            raise ValueError(f"localizer: {exc} (with --localizer colmap)") from None
    elif feature_map is not None:
        raise ValueError("feature_map: only used with the colmap localizer (--map needs --localizer colmap)")
    d = Path(result_dir)
    meta, scenario, t, R = read_result_dir(d)
    world = build_world(scenario)
    seed = int(meta.get("seed", 0)) if seed is None else int(seed)
    files = {}
    if localizer == "colmap":
        from .colmap_localizer import ColmapLocalizerOptions, tum_files

        options = ColmapLocalizerOptions(**{"seed": seed % 2**31, **overrides})
        ev = evaluate_path_colmap(scenario, world, t, R, spacing, feature_map, options, cache_dir, d / "scenario.yaml")
        files = {name: text.encode() for name, text in tum_files(ev.localization, meta.get("run_id")).items()}
    else:
        ev = evaluate_path(scenario, world, t, R, seed, spacing=spacing, occlusion=occlusion, **overrides)
    if write:  # under the writers' lock, and only beside the run that was evaluated
        from ..limits import MAX_RESULT_FILE_BYTES
        from ..results.outfolder import folder_lock, read_json_record

        summary = {"result_dir": str(d), "run_id": meta.get("run_id"), "localizer": localizer, **ev.summary(),
                   "per_pose": ev.per_pose()}  # fmt: skip
        with folder_lock(d):
            now = read_json_record(d / "result.json", MAX_RESULT_FILE_BYTES)
            if now is None or now.get("run_id") != meta.get("run_id"):
                held = "no complete run" if now is None else f"run {now.get('run_id')}"
                raise ValueError(f"result_dir: {d} now holds {held}, not run {meta.get('run_id')} that was "
                                 "evaluated (written meanwhile); localization.json not written, evaluate again")
            _write_evaluation(d, summary, files)
    return ev


def _write_evaluation(d, summary, files):
    """``localization.json`` and the localizer's extra ``files`` (``{name: bytes}``) into ``d``
    (each atomically; the TUM files of an earlier colmap evaluation that this one does not write
    are removed first, when ours), ``localization.json`` last."""
    import contextlib
    import os

    from ..results.outfolder import is_localization_tum
    from .colmap_localizer import TUM_FILES

    for name in TUM_FILES.values():
        if name not in files and is_localization_tum(d / name):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(d / name)
    for name in files:
        p = d / name
        if os.path.lexists(p) and not is_localization_tum(p):
            raise ValueError(f"result_dir: {p} exists and is not a trajectory file of ours; it is never "
                             "overwritten: move it away and evaluate again")  # fmt: skip
    for name, data in files.items():
        atomic_write_bytes(d / name, data)
    atomic_write_bytes(d / "localization.json", (json.dumps(summary, indent=2) + "\n").encode())
