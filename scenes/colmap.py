"""COLMAP reconstructions as landmarks: points, normals from tracks, camera centres, intrinsics.

Read with ``pycolmap`` (optional: ``pip install -e '.[colmap]'``); it is imported only inside
:func:`load_colmap`. Binary and text models, the current format (``rigs`` and ``frames`` files)
and the older one (``cameras``, ``images``, ``points3D`` only: pycolmap adds trivial rigs and
frames when it reads it).

:func:`load_colmap` returns a :class:`ColmapModel`:

* ``points (M, 3)``, ``point_ids (M,)`` (COLMAP's point3D ids), ``track_lengths (M,)``,
  ``errors (M,)`` (COLMAP's mean reprojection error, px), sorted by point id;
* ``normals (M, 3)``: the unit mean of the unit directions from the point to the projection
  centres of the images that observe it (the side it is seen from), for ``field.cull_backfaces``;
* ``camera_centers (N, 3)`` and ``image_ids (N,)`` of the registered images, and ``cameras``
  (id -> :class:`ColmapCamera` with the pinhole intrinsics ``fx, fy, cx, cy, width, height``);
* ``observation_min_distance`` / ``observation_max_distance (M,)`` (world m) and
  ``observation_spread (M,)`` (rad): the nearest and farthest projection centre of the images
  observing each point, and the largest angle between a direction to one of them and the
  normal, and ``observation_focal_px (M,)`` the mean focal length (px) of those images: from
  where, and at which image scale, the map saw the point (:mod:`scenes.landmarks_matchable`).

Filters (``min_track_length``, ``max_reprojection_error``) drop points before anything else;
then ``x_world = A (scale x_model) + t`` for a similarity ``transform = [[A, t], [0, 1]]``
(``A = s R``, ``R`` a rotation): points and camera centres move, normals turn by ``R``, pixel
errors and intrinsics are unchanged.

Before pycolmap sees a model, every file it reads is refused when it is not a regular file
(FIFO, device) and walked record by record (:mod:`scenes.colmap_files`): counts and lengths
against the bytes left, no truncation or trailing bytes, finite unit quaternions, finite
translations and coordinates, reprojection errors ``>= 0`` (or ``-1``, not computed), existing
cameras, rigs and track images; a problem names the file and the record.

Errors are :class:`ColmapError` (a ``ValueError``) whose ``key`` names the argument at fault
(``path``, ``min_track_length``, ``max_reprojection_error``, ``scale``, ``transform``,
``camera_id``); the scenario maps it to ``landmarks.<key>`` / ``camera.colmap_camera_id``.
Messages name the folder and file, never file contents.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import tempfile
from dataclasses import dataclass, field

import numpy as np

from .colmap_files import MODEL_FILES, check_model_files
from .tolerances import MAX_LANDMARKS

__all__ = [
    "ColmapCamera",
    "ColmapModel",
    "ColmapError",
    "load_colmap",
    "read_colmap",
    "check_similarity",
    "quiet_colmap_logs",
    "read_camera_centres",
    "align_model",
    "apply_similarity",
    "track_normals",
    "observation_ranges",
    "COLMAP_EXTRA",
    "COLMAP_MAX_BYTES",
]

log = logging.getLogger(__name__)

#: The pip extra that installs pycolmap.
COLMAP_EXTRA = "colmap"

#: Largest total size of a model's files (keeps a mistaken folder from eating the RAM).
COLMAP_MAX_BYTES = 1 << 30

_BIN_FILES = MODEL_FILES["bin"][:3]
_TXT_FILES = MODEL_FILES["txt"][:3]
_SIMILARITY_TOL = 1e-6


class ColmapError(ValueError):
    """Bad COLMAP input; ``key`` names the loader argument at fault."""

    def __init__(self, key, message):
        self.key = key
        self.reason = message
        super().__init__(f"{key}: {message}")


@dataclass(frozen=True)
class ColmapCamera:
    """A COLMAP camera: its model name, image size, all parameters and the pinhole part."""

    camera_id: int
    model: str
    width: int
    height: int
    params: tuple
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple  # the model's extra (distortion) parameters, () for a pinhole model

    def pinhole(self):
        """``dict(fx, fy, cx, cy, width, height)``, the pinhole intrinsics (distortion ignored)."""
        return dict(fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy, width=self.width, height=self.height)


@dataclass(frozen=True, eq=False)
class ColmapModel:
    """Landmarks of a COLMAP reconstruction (see the module docstring)."""

    path: str
    points: np.ndarray
    normals: np.ndarray
    point_ids: np.ndarray
    track_lengths: np.ndarray
    errors: np.ndarray
    camera_centers: np.ndarray
    image_ids: np.ndarray
    image_camera_ids: np.ndarray
    cameras: dict = field(default_factory=dict)
    n_points_read: int = 0
    n_dropped_track: int = 0
    n_dropped_error: int = 0
    observation_min_distance: object = None  # (M,) float64, world m (None: not read from tracks)
    observation_max_distance: object = None  # (M,) float64, world m
    observation_spread: object = None  # (M,) float64, rad
    observation_focal_px: object = None  # (M,) float64, mean focal length of the observing images, px
    #: (K,) names of the registered images (as in the model), in the order of ``image_ids``.
    image_names: tuple = ()
    #: The ``landmarks.align`` estimate that put the model in the world frame
    #: (:func:`align_model`: the similarity as ``landmarks.scale`` / ``landmarks.transform``, the
    #: matched images, the residuals in m), or None.
    alignment: dict | None = None

    def camera(self, camera_id):
        """The :class:`ColmapCamera` of ``camera_id``; :class:`ColmapError` (key ``camera_id``)
        when the model has no such camera."""
        if isinstance(camera_id, bool) or not isinstance(camera_id, (int, np.integer)) or camera_id not in self.cameras:
            raise ColmapError("camera_id", f"no camera {camera_id!r} in the model at {self.path}; "
                                           f"it has camera ids {sorted(self.cameras)}")  # fmt: skip
        return self.cameras[camera_id]


def _require_pycolmap():
    try:
        import pycolmap
    except ImportError:
        raise ImportError(
            "reading COLMAP models needs pycolmap, an optional dependency: "
            f"pip install -e '.[{COLMAP_EXTRA}]' (or pip install pycolmap)"
        ) from None
    return pycolmap


@contextlib.contextmanager
def quiet_colmap_logs():
    """COLMAP's (glog's) INFO lines off while the block runs, unless ``scenes`` logs at DEBUG:
    feature extraction, matching and incremental mapping print hundreds of them to stderr.
    Warnings and errors still print; the previous level comes back afterwards."""
    pycolmap = _require_pycolmap()
    level = pycolmap.logging.minloglevel
    if not log.isEnabledFor(logging.DEBUG):
        pycolmap.logging.minloglevel = max(level, 1)  # glog: 0 INFO, 1 WARNING
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = level


def check_similarity(transform, name="transform"):
    """(4, 4) float64 of a similarity ``[[s R, t], [0, 0, 0, 1]]`` (R a rotation, s > 0).

    Returns
    -------
    T : (4, 4) float64
    s : float, the scale of the 3x3 block

    Raises
    ------
    ValueError
        ``"<name>: ..."``: not a 4x4 finite matrix, last row not ``0 0 0 1``, or the 3x3 block is
        not a positive scale times a rotation (shear, anisotropic scale or a reflection).
    """
    from .mesh_io import check_transform

    T = check_transform(transform, name)
    A = T[:3, :3]
    s2 = float(np.trace(A.T @ A)) / 3.0
    s = float(np.sqrt(s2))
    if not np.allclose(A.T @ A, s2 * np.eye(3), rtol=0.0, atol=_SIMILARITY_TOL * s2) or np.linalg.det(A) <= 0:
        raise ValueError(f"{name}: not a similarity (the 3x3 block must be a scale > 0 times a rotation; "
                         "no shear, no per-axis scale, no reflection)")  # fmt: skip
    return T, s


def apply_similarity(points, normals=None, scale=1.0, transform=None):
    """``x -> A (scale x) + t`` for points, ``n -> R n`` for unit normals (``A = s R``)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3) * float(scale)
    nrm = None if normals is None else np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if transform is not None:
        T, s = check_similarity(transform)
        pts = pts @ T[:3, :3].T + T[:3, 3]
        if nrm is not None:
            nrm = nrm @ (T[:3, :3] / s).T
    return pts, nrm


def track_normals(points, observer_centers, point_index):
    """Unit mean of the unit directions from each point to the centres observing it.

    Parameters
    ----------
    points : (M, 3) float64
    observer_centers : (K, 3) float64, one row per observation
    point_index : (K,) int, the point of each observation

    Returns
    -------
    normals : (M, 3) float64; a point whose mean direction vanishes (or that has no
    observation) gets the direction to its first observer (or +z).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(observer_centers, dtype=np.float64).reshape(-1, 3) - pts[point_index]
    dn = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.divide(d, dn, out=np.zeros_like(d), where=dn > 0)
    acc = np.zeros_like(pts)
    np.add.at(acc, point_index, d)
    n = np.linalg.norm(acc, axis=1)
    out = np.zeros_like(pts)
    ok = n > 1e-9
    out[ok] = acc[ok] / n[ok, None]
    if not ok.all():
        first = np.full(len(pts), -1)
        first[point_index[::-1]] = np.arange(len(point_index))[::-1]
        for i in np.flatnonzero(~ok):
            j = first[i]
            out[i] = d[j] if j >= 0 and np.linalg.norm(d[j]) > 0 else (0.0, 0.0, 1.0)
    return out


def observation_ranges(points, observer_centers, point_index, normals):
    """Per point: the distance to its nearest and farthest observer and the largest angle between
    a direction to an observer and the point's normal.

    Parameters
    ----------
    points : (M, 3) float64; observer_centers : (K, 3) float64, one row per observation;
    point_index : (K,) int, the point of each observation; normals : (M, 3) unit float64

    Returns
    -------
    min_distance, max_distance : (M,) float64 (same unit as the points; NaN without observation);
    spread : (M,) float64, rad in [0, pi] (0 without observation)
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    idx = np.asarray(point_index, dtype=np.int64)
    d = np.asarray(observer_centers, dtype=np.float64).reshape(-1, 3) - pts[idx]
    dist = np.linalg.norm(d, axis=1)
    lo = np.full(len(pts), np.inf)
    hi = np.full(len(pts), -np.inf)
    np.minimum.at(lo, idx, dist)
    np.maximum.at(hi, idx, dist)
    cos = np.einsum("ij,ij->i", d, np.asarray(normals, dtype=np.float64)[idx]) / np.where(dist > 0, dist, 1.0)
    ang = np.arccos(np.clip(cos, -1.0, 1.0))
    spread = np.zeros(len(pts))
    np.maximum.at(spread, idx, ang)
    seen = np.isfinite(lo)
    lo[~seen] = np.nan
    hi[~seen] = np.nan
    return lo, hi, spread


def _model_files(path):
    """Check that ``path`` is a model folder; the format (``bin`` / ``txt``)."""
    if not os.path.exists(path):
        raise ColmapError("path", f"COLMAP model folder not found: {path}")
    if not os.path.isdir(path):
        raise ColmapError("path", f"not a folder: {path} (give the model folder holding cameras, images and "
                                  "points3D .bin or .txt files)")  # fmt: skip
    names = set(os.listdir(path))
    fmt = next((k for k, files in (("bin", _BIN_FILES), ("txt", _TXT_FILES)) if all(f in names for f in files)), None)
    if fmt is None:
        raise ColmapError("path", f"not a COLMAP model: {path} has no cameras/images/points3D .bin or .txt files")
    return fmt


def read_colmap(path):
    """The ``pycolmap.Reconstruction`` of a model folder (binary or text, current or older
    format); :class:`ColmapError` (key ``path``) for a missing folder, a folder that is not a
    model, a file that is not a regular file, or a corrupt file (every file is walked record by
    record first, :func:`scenes.colmap_files.check_model_files`, so that pycolmap never
    allocates from an unchecked count); ImportError naming the extra when pycolmap is missing."""
    path = os.path.abspath(os.fspath(path))
    fmt = _model_files(path)
    pycolmap = _require_pycolmap()
    with tempfile.TemporaryDirectory(prefix="colmap-model-") as private:  # pycolmap reads the checked bytes
        check_model_files(path, fmt, COLMAP_MAX_BYTES, lambda message: ColmapError("path", message), private)
        try:
            rec = pycolmap.Reconstruction(private)
        except Exception as exc:  # pycolmap raises ValueError / RuntimeError / MemoryError for corrupt files
            raise ColmapError("path", f"cannot read COLMAP model {path}: corrupt or unsupported files "
                                      f"({type(exc).__name__})") from None  # fmt: skip
    return rec


def _camera(cam):
    extra = tuple(float(cam.params[i]) for i in cam.extra_params_idxs())
    return ColmapCamera(
        camera_id=int(cam.camera_id), model=str(cam.model_name), width=int(cam.width), height=int(cam.height),
        params=tuple(float(v) for v in cam.params), fx=float(cam.focal_length_x), fy=float(cam.focal_length_y),
        cx=float(cam.principal_point_x), cy=float(cam.principal_point_y), distortion=extra,
    )


def load_colmap(path, min_track_length=2, max_reprojection_error=None, scale=1.0, transform=None):
    """Landmarks of a COLMAP model folder (see the module docstring).

    Parameters
    ----------
    path : str or os.PathLike, the model folder
    min_track_length : int >= 1, keep points observed by at least this many images
    max_reprojection_error : float > 0 or None, px, keep points with ``error <=`` this
    scale : float > 0, applied first
    transform : (4, 4) similarity or None, applied after the scale (model to world)

    Returns
    -------
    ColmapModel

    Raises
    ------
    ColmapError
        Bad arguments, missing folder, not a model, corrupt files, no point left after the filters.
    ImportError
        pycolmap is not installed (the message names the ``colmap`` extra).
    """
    if isinstance(min_track_length, bool) or not isinstance(min_track_length, (int, np.integer)) or min_track_length < 1:
        raise ColmapError("min_track_length", f"must be an integer >= 1, got {min_track_length!r}")
    if max_reprojection_error is not None:
        if isinstance(max_reprojection_error, bool) or not isinstance(max_reprojection_error, (int, float)) or not (
            np.isfinite(max_reprojection_error) and max_reprojection_error > 0
        ):
            raise ColmapError("max_reprojection_error", f"must be a number > 0 (px) or None, got {max_reprojection_error!r}")
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not np.isfinite(scale) or scale <= 0:
        raise ColmapError("scale", f"must be a finite number > 0, got {scale!r}")
    if transform is not None:
        try:
            check_similarity(transform)
        except ValueError as exc:
            raise ColmapError("transform", str(exc).split(": ", 1)[-1]) from None
    path = os.path.abspath(os.fspath(path))
    rec = read_colmap(path)
    try:
        return _extract(rec, path, int(min_track_length), max_reprojection_error, float(scale), transform)
    except ColmapError:
        raise
    except Exception as exc:  # inconsistent model (a track naming a missing image, ...)
        raise ColmapError("path", f"corrupt COLMAP model {path}: inconsistent content ({type(exc).__name__})") from None


def _extract(rec, path, min_track_length, max_error, scale, transform):
    cameras = {int(cid): _camera(cam) for cid, cam in rec.cameras.items()}
    centers = {}
    image_camera = {}
    image_name = {}
    for iid, im in rec.images.items():
        if im.has_pose:
            centers[int(iid)] = np.asarray(im.projection_center(), dtype=np.float64)
            image_camera[int(iid)] = int(im.camera_id)
            image_name[int(iid)] = str(im.name)
    n_read = int(rec.num_points3D())
    if n_read > MAX_LANDMARKS:
        raise ColmapError("path", f"COLMAP model {path}: {n_read} points, more than {MAX_LANDMARKS}")
    ids = np.array(sorted(int(i) for i in rec.points3D.keys()), dtype=np.int64)
    xyz = np.zeros((len(ids), 3))
    err = np.zeros(len(ids))
    tl = np.zeros(len(ids), dtype=np.int64)
    obs_point, obs_center, obs_focal = [], [], []
    for k, pid in enumerate(ids):
        p = rec.points3D[int(pid)]
        xyz[k] = p.xyz
        err[k] = p.error if p.has_error() else np.nan
        elems = p.track.elements
        tl[k] = len(elems)
        for e in elems:
            c = centers.get(int(e.image_id))
            if c is not None:
                obs_point.append(k)
                obs_center.append(c)
                cam = cameras[image_camera[int(e.image_id)]]
                obs_focal.append(float(np.sqrt(cam.fx * cam.fy)))
    keep_track = tl >= min_track_length
    keep = keep_track.copy()
    if max_error is not None:
        keep &= np.isfinite(err) & (err <= max_error)
    n_dropped_track = int((~keep_track).sum())
    n_dropped_error = int((keep_track & ~keep).sum())
    if n_read == 0:
        raise ColmapError("path", f"COLMAP model {path} has no 3D points")
    if not keep.any():
        what = f"min_track_length {min_track_length}" + (
            f" and max_reprojection_error {max_error} px" if max_error is not None else "")
        key = "max_reprojection_error" if keep_track.any() else "min_track_length"
        raise ColmapError(key, f"no point of the {n_read} in {path} is left after the filters ({what}); "
                               f"track lengths {int(tl.min())}..{int(tl.max())}")  # fmt: skip
    obs_point = np.asarray(obs_point, dtype=np.int64)
    obs_center = np.asarray(obs_center, dtype=np.float64).reshape(-1, 3)
    normals = track_normals(xyz, obs_center, obs_point)
    d_min, d_max, spread = observation_ranges(xyz, obs_center, obs_point, normals)
    _, s_T = (None, 1.0) if transform is None else check_similarity(transform)
    d_min, d_max = d_min * (scale * s_T), d_max * (scale * s_T)
    focal = np.zeros(len(xyz))  # mean focal length (px) of the images observing each point
    n_obs = np.bincount(obs_point, minlength=len(xyz))
    np.add.at(focal, obs_point, np.asarray(obs_focal, dtype=np.float64))
    focal = np.divide(focal, n_obs, out=np.full(len(xyz), np.nan), where=n_obs > 0)
    img_ids = np.array(sorted(centers), dtype=np.int64)
    cam_centers = np.array([centers[i] for i in img_ids], dtype=np.float64).reshape(-1, 3)
    pts, nrm = apply_similarity(xyz[keep], normals[keep], scale, transform)
    cam_centers, _ = apply_similarity(cam_centers, None, scale, transform)
    log.info("COLMAP model %s: %d of %d points kept (%d short tracks, %d over the error limit), %d images",
             path, int(keep.sum()), n_read, n_dropped_track, n_dropped_error, len(img_ids))
    return ColmapModel(
        path=path, points=pts, normals=nrm, point_ids=ids[keep], track_lengths=tl[keep], errors=err[keep],
        camera_centers=cam_centers, image_ids=img_ids,
        image_camera_ids=np.array([image_camera[i] for i in img_ids], dtype=np.int64), cameras=cameras,
        n_points_read=n_read, n_dropped_track=n_dropped_track, n_dropped_error=n_dropped_error,
        observation_min_distance=d_min[keep], observation_max_distance=d_max[keep], observation_spread=spread[keep],
        observation_focal_px=focal[keep],
        image_names=tuple(image_name[i] for i in img_ids),
    )


def read_camera_centres(path):
    """Known camera centres: ``{image name: (3,) float64}`` from a text file of ``name x y z``
    lines (m, world frame; blank lines and ``#`` comments skipped; a name may contain spaces: the
    last three fields are the coordinates).

    Raises
    ------
    ColmapError
        (key ``align.camera_centres``) not a regular file, larger than
        :data:`scenes.tolerances.CAMERA_CENTRES_MAX_BYTES`, not UTF-8, a malformed line, a
        non-finite or out-of-range coordinate, an image named twice, no centre at all.
    """
    from field.limits import MAX_COORDINATE
    from field.safe_io import check_regular_file, read_bounded

    from .tolerances import CAMERA_CENTRES_MAX_BYTES

    key = "align.camera_centres"
    path = os.fspath(path)
    try:
        check_regular_file(path, "camera centres file", CAMERA_CENTRES_MAX_BYTES)
        data = read_bounded(path, "camera centres file", CAMERA_CENTRES_MAX_BYTES)
    except (OSError, ValueError) as exc:
        raise ColmapError(key, str(exc)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ColmapError(key, f"camera centres file {path}: not UTF-8 text (byte {exc.start})") from None
    out = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.rsplit(None, 3)
        where = f"camera centres file {path}, line {lineno}"
        if len(parts) != 4:
            raise ColmapError(key, f"{where}: expected `image_name x y z`, got {len(parts)} field(s)")
        name = parts[0]
        try:
            xyz = np.array([float(v) for v in parts[1:]], dtype=np.float64)
        except ValueError:
            raise ColmapError(key, f"{where}: x y z must be numbers, got {' '.join(parts[1:])[:80]!r}") from None
        if not np.all(np.abs(xyz) <= MAX_COORDINATE):  # also NaN
            raise ColmapError(key, f"{where}: coordinates must be finite and within +-{MAX_COORDINATE} m, "
                                   f"got {xyz.tolist()}")  # fmt: skip
        if name in out:
            raise ColmapError(key, f"{where}: image {name[:80]!r} is named twice")
        out[name] = xyz
    if not out:
        raise ColmapError(key, f"camera centres file {path}: no `image_name x y z` line")
    return out


def align_model(model, known, source=""):
    """The model in the world frame by the similarity fitted to known camera centres.

    ``known`` maps image names to (3,) world centres (:func:`read_camera_centres`); the model's
    registered images are matched by name, exactly. The fit is
    :func:`scenes.alignment.align_to_centers` (Umeyama's least squares, refitted without
    misregistered images). Points and camera centres are mapped, normals turned; the returned
    model's ``alignment`` records the similarity (as ``landmarks.scale`` and a 4x4
    ``landmarks.transform``), the matched and fitted images and the residuals (m).

    Raises
    ------
    ColmapError
        (key ``align.camera_centres``) fewer than :data:`scenes.tolerances.ALIGN_MIN_IMAGES`
        matched images, or degenerate centres (coincident or collinear).
    """
    from field.limits import MAX_SCALE, MIN_SCALE

    from .alignment import ALIGN_OUTLIER_FACTOR, ReconstructionError, align_to_centers
    from .tolerances import ALIGN_MIN_IMAGES, ALIGN_WARN_RESIDUAL

    key = "align.camera_centres"
    where = f" in {source}" if source else ""
    idx = [i for i, n in enumerate(model.image_names) if n in known]
    if len(idx) < ALIGN_MIN_IMAGES:
        raise ColmapError(key, f"{len(idx)} of the model's {len(model.image_names)} registered images have a known "
                               f"centre{where} (names matched exactly; the model's {list(model.image_names[:3])}, "
                               f"the file's {list(known)[:3]}); an alignment needs at least {ALIGN_MIN_IMAGES}")  # fmt: skip
    src = model.camera_centers[idx]
    dst = np.array([known[model.image_names[i]] for i in idx], dtype=np.float64)
    try:
        al = align_to_centers(src, dst)
    except ReconstructionError as exc:
        raise ColmapError(key, f"{str(exc).split(': ', 1)[-1]} ({len(idx)} matched images{where}): the model's or the known centres "
                               "must span a plane") from None  # fmt: skip
    if not MIN_SCALE <= al.scale <= MAX_SCALE:
        raise ColmapError(key, f"the fitted scale {al.scale:.6g} is outside [{MIN_SCALE}, {MAX_SCALE}] "
                               f"({len(idx)} matched images{where})")  # fmt: skip
    summary = al.summary()
    names = [model.image_names[i] for i in idx]
    summary["camera_centres"] = source
    summary["n_matched"] = summary.pop("n_images")
    summary["outlier_images"] = [names[k] for k in summary["outlier_images"]]
    spread = float(np.sqrt(np.mean(np.sum((dst - dst.mean(axis=0)) ** 2, axis=1))))
    log.info("landmarks.align: %d of %d model images matched%s, %d fitted; scale %.6g, residual rms %.4g m, "
             "median %.4g m, max %.4g m", len(idx), len(model.image_names), where, summary["n_inliers"], al.scale,
             summary["residual_rms_m"], summary["residual_median_m"], summary["residual_max_m"])  # fmt: skip
    if summary["outlier_images"]:
        log.warning("landmarks.align: %d image(s) left out of the fit (residual over %g times the median): %s",
                    len(summary["outlier_images"]), ALIGN_OUTLIER_FACTOR, summary["outlier_images"][:10])
    if summary["residual_rms_m"] > ALIGN_WARN_RESIDUAL * spread:
        log.warning("landmarks.align: residual rms %.4g m is more than %g of the known centres' spread %.4g m; "
                    "are the image names matched to the right positions?", summary["residual_rms_m"],
                    ALIGN_WARN_RESIDUAL, spread)  # fmt: skip
    R = al.rotation
    cam = al.apply(model.camera_centers)
    pts = al.apply(model.points)
    nrm = np.asarray(model.normals, dtype=np.float64) @ R.T
    return dataclasses.replace(model, points=pts, normals=nrm, camera_centers=cam, alignment=summary)
