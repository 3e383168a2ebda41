"""Localization evaluation of planned paths (``python -m planner evaluate RESULT_DIR``).

A saved plan (``result.json``, ``path.csv``, ``scenario.yaml``) is resampled at a fixed
spacing and a simulated camera localizes at every pose against the scenario's landmarks,
with occlusion by the scene (see :mod:`planner.localization`).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from field import PinholeCamera
from field.rotations import quat_wxyz_to_matrix

from .localization import LocalizationOptions, resample_path, simulate_localization
from .result import atomic_write_bytes

__all__ = ["localization_camera", "localization_options", "evaluate_path", "evaluate_result_dir", "Evaluation",
           "DEFAULT_SPACING"]  # fmt: skip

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
    localization : planner.localization.LocalizationResult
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
    """
    t, R = resample_path(positions, rotations, spacing)
    camera = localization_camera(scenario)
    mask = world.occlusion.visible(t, world.landmarks) if occlusion else None
    opts = localization_options(scenario, **overrides)
    res = simulate_localization(t, R, world.landmarks, camera, opts, seed=seed, visible_mask=mask)
    return Evaluation(res, t, R, float(spacing), bool(occlusion))


def read_path_csv(path):
    """Positions (K, 3) and camera rotations (K, 3, 3) from a ``path.csv`` written by PlanResult."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"path: {path} holds no poses (was the plan solved?)")
    try:
        t = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
        q = np.array([[float(r["qw"]), float(r["qx"]), float(r["qy"]), float(r["qz"])] for r in rows])
    except (KeyError, ValueError) as exc:
        raise ValueError(f"path: {path} is not a path.csv written by the planner ({exc})") from None
    return t, quat_wxyz_to_matrix(q)


def evaluate_result_dir(result_dir, seed=None, spacing=DEFAULT_SPACING, occlusion=True, write=True, **overrides):
    """Evaluate a saved plan folder; writes ``localization.json`` there (atomically) if ``write``.

    ``seed`` defaults to the plan's seed.
    """
    import yaml

    from scenes import build_world, scenario_from_dict

    d = Path(result_dir)
    for name in ("result.json", "path.csv", "scenario.yaml"):
        if not (d / name).is_file():
            raise FileNotFoundError(f"result_dir: {d / name} is missing (run `python -m planner run` first)")
    meta = json.loads((d / "result.json").read_text())
    scenario = scenario_from_dict(yaml.safe_load((d / "scenario.yaml").read_text()), base_dir=str(d), check_world=False)
    world = build_world(scenario)
    t, R = read_path_csv(d / "path.csv")
    seed = int(meta.get("seed", 0)) if seed is None else int(seed)
    ev = evaluate_path(scenario, world, t, R, seed, spacing=spacing, occlusion=occlusion, **overrides)
    if write:
        summary = {"result_dir": str(d), **ev.summary(), "per_pose": ev.per_pose()}
        atomic_write_bytes(d / "localization.json", (json.dumps(summary, indent=2) + "\n").encode())
    return ev
