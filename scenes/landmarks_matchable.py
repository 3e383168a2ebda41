"""Matchable windows of a COLMAP map's points (``landmarks.matchable``): from where a feature
matcher can match each point, from its track.

A point's track holds the images that observed it: their projection centres lie at distances
``[d_min, d_max]`` from the point (:attr:`scenes.colmap.ColmapModel.observation_min_distance` /
``observation_max_distance``, world m) and within ``spread`` of its normal (the mean viewing
direction); the images' focal length ``f_map`` (px) sets the image scale the map saw it at,
``f_map / d``. A camera of focal length ``f`` sees the point at scale ``f / d``: it is matchable
where that scale is within ``scale_ratio`` of the observed ones,

    d in [d_min (f / f_map) / scale_ratio, d_max (f / f_map) scale_ratio],

and where its viewing direction is within ``spread + max_angle_deg`` of the normal.
:func:`landmark_windows` gives these as a :class:`field.windows.LandmarkWindows` for the
world's landmarks (the model's points kept by the inside-solid filter), for the field build
(:func:`scenes.build_field`) and the exact point cloud.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ScenarioError

__all__ = ["landmark_windows", "camera_focal_px", "world_model_index"]


def camera_focal_px(scenario):
    """Focal length (px) of the camera that localizes against the map: ``landmarks.matchable.focal_px``,
    else the scenario camera's (``sqrt(fx fy)``, a cone's ``focal_length_px``)."""
    mt = scenario.landmarks.matchable
    if mt.focal_px is not None:
        return float(mt.focal_px)
    c = scenario.camera
    if c.model == "cone":
        return float(c.focal_length_px)
    return float(math.sqrt(c.fx * c.fy))


def world_model_index(world):
    """(M,) int64: for each of ``world.landmarks`` its row in ``world.colmap.points`` (the world
    keeps an ordered subset of the model's points: those outside solids)."""
    pts, lm = world.colmap.points, np.asarray(world.landmarks)
    idx = np.empty(len(lm), dtype=np.int64)
    j = 0
    for i, p in enumerate(lm):
        while j < len(pts) and not np.array_equal(pts[j], p):
            j += 1
        if j == len(pts):
            raise ValueError("landmarks: the world's landmarks are not a subset of its COLMAP model's points")
        idx[i] = j
        j += 1
    return idx


def landmark_windows(scenario, world):
    """The :class:`field.windows.LandmarkWindows` of ``world.landmarks`` when
    ``landmarks.matchable.enabled``, else None.

    Raises
    ------
    ScenarioError
        ``landmarks.matchable.enabled`` when the world's model carries no observations.
    """
    from field.windows import LandmarkWindows

    mt = scenario.landmarks.matchable
    if not mt.enabled:
        return None
    model = world.colmap
    if model is None or model.observation_min_distance is None:
        raise ScenarioError("landmarks.matchable.enabled", "needs a COLMAP model read with its tracks "
                            "(landmarks.source: colmap)")  # fmt: skip
    idx = world_model_index(world)
    f_map = model.observation_focal_px[idx]
    ratio = camera_focal_px(scenario) / f_map
    try:
        return LandmarkWindows.from_observations(
            model.observation_min_distance[idx] * ratio, model.observation_max_distance[idx] * ratio,
            model.normals[idx], model.observation_spread[idx], mt.scale_ratio, mt.max_angle_deg,
        )  # fmt: skip
    except ValueError as exc:
        raise ScenarioError("landmarks.matchable", str(exc)) from None
