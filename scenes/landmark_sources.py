"""Loaded landmark sources of a scenario (``landmarks.source: file | colmap``): validation of the
``landmarks`` keys, the COLMAP camera of ``camera.colmap_camera_id``, and the landmarks (with
normals when the source has them) in the world frame after ``landmarks.scale`` / ``transform``.

Every problem is a :class:`~scenes.scenario.ScenarioError` naming the key.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from collections import OrderedDict

from .cloud_io import POINT_CLOUD_EXTENSIONS, load_point_cloud
from .errors import ScenarioError
from .landmarks import load_landmarks

__all__ = ["check_landmark_spec", "resolve_colmap_camera", "colmap_model", "load_spec_landmarks"]

log = logging.getLogger(__name__)

_CACHE = OrderedDict()
_CACHE_SIZE = 8
_COLMAP_ONLY = {"min_track_length": 2, "max_reprojection_error": None}  # key: default
_PINHOLE_KEYS = ("fx", "fy", "cx", "cy", "width", "height")


def _stamp(folder):
    try:
        return tuple(sorted((e.name, e.stat().st_mtime_ns, e.stat().st_size) for e in os.scandir(folder)
                            if e.is_file()))  # fmt: skip
    except OSError:
        return None


def _file_stamp(path):
    if path is None:
        return None
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_mtime_ns, st.st_size)


def colmap_model(spec, prefix="landmarks"):
    """The filtered, transformed :class:`~scenes.colmap.ColmapModel` of a ``LandmarkSpec`` with
    ``source: colmap`` (cached on the folder's files, their times and sizes, and the keys).

    Raises
    ------
    ScenarioError
        ``landmarks.path`` (missing folder, not a model, corrupt file, pycolmap missing),
        ``landmarks.min_track_length`` / ``max_reprojection_error`` (no point left),
        ``landmarks.scale`` / ``landmarks.transform``, ``landmarks.align.camera_centres`` (a bad
        file, too few matched images, degenerate centres).
    """
    from .colmap import ColmapError, align_model, load_colmap, read_camera_centres

    centres = spec.align.camera_centres
    key = (spec.path, _stamp(spec.path), spec.min_track_length, spec.max_reprojection_error, spec.scale,
           spec.transform, centres, _file_stamp(centres))  # fmt: skip
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    try:
        model = load_colmap(spec.path, spec.min_track_length, spec.max_reprojection_error, spec.scale, spec.transform)
        if centres is not None:
            model = align_model(model, read_camera_centres(centres), source=centres)
    except ColmapError as exc:
        raise ScenarioError(f"{prefix}.{exc.key}", exc.reason) from None
    except ImportError as exc:
        raise ScenarioError(f"{prefix}.source", str(exc)) from None
    _CACHE[key] = model
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return model


def check_landmark_spec(spec, path, raw):
    """Cross-key rules of the loaded sources (called by ``LandmarkSpec._check``)."""
    if spec.source == "colmap" and spec.path is None:
        raise ScenarioError(f"{path}.path", "required when landmarks.source is colmap")
    if spec.source != "colmap":
        if spec.path is not None:
            raise ScenarioError(f"{path}.path", "only used with landmarks.source: colmap")
        for k, default in _COLMAP_ONLY.items():
            if getattr(spec, k) != default:
                raise ScenarioError(f"{path}.{k}", "only used with landmarks.source: colmap")
    if spec.source == "surface":
        if spec.scale != 1.0:
            raise ScenarioError(f"{path}.scale", "only used with landmarks.source: file or colmap")
        if spec.transform is not None:
            raise ScenarioError(f"{path}.transform", "only used with landmarks.source: file or colmap")
    if spec.align.camera_centres is not None:
        if spec.source != "colmap":
            raise ScenarioError(f"{path}.align.camera_centres", "only used with landmarks.source: colmap (the "
                                                                "model's camera centres are aligned)")  # fmt: skip
        if spec.transform is not None:
            raise ScenarioError(f"{path}.align", "landmarks.transform and landmarks.align together: give one "
                                                 "(align estimates the similarity)")  # fmt: skip
        if spec.scale != 1.0:
            raise ScenarioError(f"{path}.scale", "only used without landmarks.align (the alignment estimates the "
                                                 f"scale), got {spec.scale!r}")  # fmt: skip
    if spec.transform is not None:
        from .colmap import check_similarity

        try:
            check_similarity(spec.transform)
        except ValueError as exc:
            raise ScenarioError(f"{path}.transform", str(exc).split(": ", 1)[-1]) from None
    if spec.source == "colmap":
        colmap_model(spec, path)


def resolve_colmap_camera(scenario):
    """The scenario with ``camera.fx, fy, cx, cy, width, height`` taken from the COLMAP camera
    ``camera.colmap_camera_id`` of the model at ``landmarks.path``. Values given in the YAML
    must equal the model's (a dumped scenario reloads); distortion parameters are ignored with a
    warning."""
    cam = scenario.camera
    if scenario.landmarks.source != "colmap":
        raise ScenarioError("camera.colmap_camera_id", "needs landmarks.source: colmap (the model at landmarks.path)")
    from .colmap import ColmapError

    model = colmap_model(scenario.landmarks)
    try:
        c = model.camera(cam.colmap_camera_id)
    except ColmapError as exc:
        raise ScenarioError("camera.colmap_camera_id", exc.reason) from None
    if any(v != 0.0 for v in c.distortion):
        log.warning("camera.colmap_camera_id: camera %d of %s is %s; its distortion parameters %s are ignored "
                    "(pinhole intrinsics only)", c.camera_id, model.path, c.model, list(c.distortion))  # fmt: skip
    values = c.pinhole()
    for k in _PINHOLE_KEYS:
        given = getattr(cam, k)
        if given is not None and not math.isclose(float(given), float(values[k]), rel_tol=1e-9, abs_tol=1e-9):
            raise ScenarioError(f"camera.{k}", f"differs from camera {c.camera_id} of the COLMAP model "
                                               f"({values[k]!r}); leave it out with camera.colmap_camera_id")  # fmt: skip
    for k in ("width", "height"):
        if not 0 < values[k] <= 100_000:
            raise ScenarioError("camera.colmap_camera_id", f"camera {c.camera_id}: {k} {values[k]} out of range")
    if not (values["fx"] > 0 and values["fy"] > 0):
        raise ScenarioError("camera.colmap_camera_id", f"camera {c.camera_id}: focal lengths must be > 0")
    new_cam = dataclasses.replace(cam, **{k: (int(v) if k in ("width", "height") else float(v))
                                          for k, v in values.items()})  # fmt: skip
    if new_cam.max_range is not None and new_cam.max_range <= new_cam.min_range:  # pragma: no cover - checked before
        raise ScenarioError("camera.max_range", "must be > camera.min_range")
    return dataclasses.replace(scenario, camera=new_cam)


def load_spec_landmarks(spec):
    """``(points (M, 3), normals (M, 3) or None, colmap model or None)`` of a loaded source, in
    the world frame (scale, then transform). ``ValueError`` / ``OSError`` for file problems
    (the caller names ``landmarks``), ScenarioError for COLMAP ones."""
    if spec.source == "colmap":
        m = colmap_model(spec)
        return m.points.copy(), m.normals.copy(), m
    from .colmap import apply_similarity

    pts, normals = load_landmark_points(spec.file)
    pts, normals = apply_similarity(pts, normals, spec.scale, spec.transform)
    return pts, normals, None


def load_landmark_points(path):
    """``(points, normals or None)`` of any landmark file: a point cloud
    (:func:`scenes.cloud_io.load_point_cloud`) or text / ``.npy`` (:func:`scenes.landmarks.load_landmarks`,
    no normals)."""
    if os.path.splitext(os.fspath(path))[1].lower() in POINT_CLOUD_EXTENSIONS:
        return load_point_cloud(path)
    return load_landmarks(path), None
