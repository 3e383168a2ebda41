"""Scenario files (YAML): one file describes a whole run.

:func:`load_scenario` reads a YAML file into frozen dataclasses, validating every key; any
problem raises :class:`ScenarioError` whose message starts with the YAML path of the offending
key (``camera.pixel_noise: must be > 0, got -3``). :func:`dump_scenario` /
:func:`scenario_to_dict` write it back (load -> dump -> load gives equal dataclasses).

This module declares the world's sections (scene, landmarks, camera, field, robot, start, goal)
and :class:`Scenario`, the top level made of them. A package that configures more of a run
declares its own sections beside the options they fill and a :class:`Scenario` subclass holding
them (``planner.worlds.PlanScenario``: planner, objective, localization, trajectory); the
loaders take it as ``schema=``. Unknown keys are refused, naming the key.

The schema is the dataclasses: every field has a default or is required, and carries its
documentation and unit in its metadata (:func:`scenes.schema.spec_field`; ``scenes/README.md``
lists them). Relative paths resolve against the scenario file's folder and are stored absolute.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
from dataclasses import dataclass

import numpy as np
import yaml

from field.atomic import atomic_write
from field.limits import (
    MAX_COORDINATE,
    MAX_FOCAL_PX,
    MAX_HALF_FOV_DEG,
    MAX_MATCH_ANGLE_DEG,
    MAX_MATCH_SCALE_RATIO,
    MAX_PIXEL_NOISE,
    MAX_RANGE,
    MAX_SCALE,
    MAX_SIGMA,
    MAX_YAW_DEG,
    MIN_FOCAL_PX,
    MIN_HALF_FOV_DEG,
    MIN_MATCH_SCALE_RATIO,
    MIN_PIXEL_NOISE,
    MIN_RANGE,
    MIN_SCALE,
    MIN_SIGMA,
    MIN_VOXEL_SIZE,
)
from field.metrics import DEFAULT_METRIC, PERTURBATIONS, kernel_for_metric

from .builtin import BUILTIN_SCENES
from .collision import ROBOT_SHAPES
from .errors import ScenarioError
from .frozen import FrozenDict
from .schema import dump_value, parse_spec, spec_to_dict
from .schema import number as _number
from .schema import spec_field as _f
from .schema import type_name as _type_name
from .tolerances import MAX_LANDMARKS, YAML_MAX_ALIASES, YAML_MAX_BYTES, YAML_MAX_NODES
from .vocabulary import MOUNTINGS
from .world import (
    CAMERA_MODELS,
    FIELD_ACCESS_CHOICES,
    FIELD_KERNEL_CHOICES,
    FIELD_VISIBILITY_MODELS,
    LANDMARK_SOURCES,
    check_scenario_world,
)

__all__ = [
    "ScenarioError",
    "Scenario",
    "SceneSpec",
    "LandmarkSpec",
    "AlignSpec",
    "CameraSpec",
    "FieldSpec",
    "VisibilitySpec",
    "RobotSpec",
    "PoseSpec",
    "FrozenDict",
    "load_scenario",
    "parse_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "dump_scenario",
    "load_yaml",
    "world_sections",
]


def _check_translation(path, matrix):
    """The translation column of a 4x4 ``matrix`` (rows) within +-MAX_COORDINATE (m)."""
    for i in range(3):
        t = matrix[i][3]
        if not abs(t) <= MAX_COORDINATE:
            raise ScenarioError(f"{path}[{i}][3]", f"translation must be within +-{MAX_COORDINATE} m, got {t!r}")


def _check_fov(path, half_fov_deg, what=""):
    """``half_fov_deg`` within [MIN_HALF_FOV_DEG, MAX_HALF_FOV_DEG], where the field's quadratic
    visibility fit is well conditioned (``field.limits``)."""
    if not MIN_HALF_FOV_DEG <= half_fov_deg <= MAX_HALF_FOV_DEG:
        prefix = f"{what} {half_fov_deg:.3g} deg " if what else ""
        got = "" if what else f", got {half_fov_deg!r}"
        raise ScenarioError(path, f"{prefix}must be in [{MIN_HALF_FOV_DEG}, {MAX_HALF_FOV_DEG}] deg (the quadratic "
                                  f"visibility fit is ill-conditioned outside){got}")  # fmt: skip



# --------------------------------------------------------------------------- the schema
@dataclass(frozen=True)
class SceneSpec:
    """Which geometry to load (``scene:``). Exactly one of ``builtin`` and ``mesh``."""

    builtin: str | None = _f(
        None, kind="str", nullable=True, choices=BUILTIN_SCENES,
        doc="Built-in scene function: room, two_walls, four_walls, corridor, warehouse; null with `mesh`.")
    params: FrozenDict = _f(
        FrozenDict(), kind="mapping",
        doc="Keyword arguments of the built-in scene function (see scenes/builtin.py); unknown names are rejected.")
    mesh: str | None = _f(
        None, kind="path", nullable=True,
        doc="Mesh file (OBJ/STL/PLY/GLB/GLTF/OFF, anything trimesh reads), relative to the YAML file.")
    scale: float = _f(1.0, kind="float", gt=0.0, ge=MIN_SCALE, le=MAX_SCALE,
                      doc="Uniform scale of the mesh file, applied first (mesh only).")
    transform: tuple | None = _f(
        None, kind="mat4", nullable=True,
        doc="4x4 row-major affine matrix (last row 0 0 0 1) applied after the scale, file to world (mesh only).")
    solids: tuple = _f(
        (), kind="boxes", unit="m",
        doc="Extra solid axis-aligned boxes `[[x0, y0, z0], [x1, y1, z1]]` added to the scene (mesh and inside test); "
            "coordinates within +-1e6 m.")

    def _check(self, path, raw):
        if (self.builtin is None) == (self.mesh is None):
            raise ScenarioError(f"{path}.builtin", "set exactly one of scene.builtin and scene.mesh")
        if self.mesh is not None and len(self.params):
            raise ScenarioError(f"{path}.params", "only used with scene.builtin")
        if self.builtin is not None:
            if self.scale != 1.0:
                raise ScenarioError(f"{path}.scale", "only used with scene.mesh")
            if self.transform is not None:
                raise ScenarioError(f"{path}.transform", "only used with scene.mesh")
            names = list(inspect.signature(BUILTIN_SCENES[self.builtin]).parameters)
            for k in self.params:
                if k not in names:
                    raise ScenarioError(f"{path}.params.{k}",
                                        f"unknown parameter of builtin {self.builtin!r}; expected one of {names}")
        if self.transform is not None:
            from .mesh_io import check_transform

            _check_translation(f"{path}.transform", self.transform)

            try:
                check_transform(self.transform)
            except ValueError as exc:
                raise ScenarioError(f"{path}.transform", str(exc).split(": ", 1)[-1]) from None


@dataclass(frozen=True)
class MatchableSpec:
    """Matchable windows of a COLMAP map's points (``landmarks.matchable:``, field.windows)."""

    enabled: bool = _f(False, kind="bool",
                       doc="A point counts in the field only where a feature matcher can match it: at a distance "
                           "whose image scale is within `scale_ratio` of the scales its track's images saw it at, "
                           "and within `max_angle_deg` of the directions they saw it from (source colmap only; the "
                           "field's range is then field.max_range, else the windows' own).")
    scale_ratio: float = _f(2.0, kind="float", ge=MIN_MATCH_SCALE_RATIO, le=MAX_MATCH_SCALE_RATIO,
                            doc="Image-scale ratio beyond the observed ones a point still matches at (2: one "
                                "octave either side, SIFT's reliable range).")
    max_angle_deg: float = _f(45.0, kind="float", ge=0.0, le=MAX_MATCH_ANGLE_DEG, unit="deg",
                              doc="Viewing-angle margin beyond the directions the track saw the point from "
                                  "(SIFT matches to about 45 deg of viewpoint change).")
    focal_px: float | None = _f(None, kind="float", nullable=True, ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX, unit="px",
                                doc="Focal length of the camera that localizes against the map (its image scale); "
                                    "null = the scenario camera's, sqrt(fx fy).")


@dataclass(frozen=True)
class AlignSpec:
    """The similarity map -> world estimated from known camera positions (``landmarks.align:``)."""

    camera_centres: str | None = _f(
        None, kind="path", nullable=True,
        doc="Text file of `image_name x y z` lines (the known camera centre of a model image, m, world frame; `#` "
            "comments), relative to the YAML file: the similarity map -> world is fitted to the model's camera "
            "centres of the images named there (Umeyama, >= 3 matched images; source colmap only, without "
            "`transform` and `scale`).")


@dataclass(frozen=True)
class LandmarkSpec:
    """Where the landmarks come from (``landmarks:``)."""

    source: str = _f("surface", kind="str", choices=LANDMARK_SOURCES,
                     doc="`surface`: sample on scene surfaces; `file`: read `file`; `colmap`: the COLMAP model "
                         "folder `path` (needs pycolmap, the `colmap` extra).")
    count: int = _f(2000, kind="int", gt=0, le=MAX_LANDMARKS, doc="Number of landmarks sampled on surfaces.")
    min_spacing: float = _f(0.0, kind="float", ge=0.0, unit="m", doc="Minimum distance between sampled landmarks.")
    textured_only: bool = _f(False, kind="bool", doc="Sample only on faces tagged \"textured\".")
    density: FrozenDict | None = _f(
        None, kind="mapping", nullable=True,
        doc="Relative sampling density per surface label (floor, ceiling, wall, furniture, shelf, mesh, solid); "
            "labels not listed get 1.")
    file: str | None = _f(
        None, kind="path", nullable=True,
        doc="Landmark file: text `x y z` rows (optional `# N` header), `.npy` (M, 3), `.ply` (vertices; normals "
            "`nx ny nz` if present) or `.las`/`.laz` (needs laspy), relative to the YAML file.")
    path: str | None = _f(
        None, kind="dir", nullable=True,
        doc="COLMAP model folder (cameras, images, points3D `.bin` or `.txt`; with or without rigs and frames), "
            "relative to the YAML file (source colmap only).")
    min_track_length: int = _f(2, kind="int", ge=1, le=1_000_000,
                               doc="Keep COLMAP points observed by at least this many images (source colmap only).")
    max_reprojection_error: float | None = _f(
        None, kind="float", nullable=True, gt=0.0, unit="px",
        doc="Keep COLMAP points whose mean reprojection error is at most this; null = no limit (source colmap only).")
    scale: float = _f(1.0, kind="float", gt=0.0, ge=MIN_SCALE, le=MAX_SCALE,
                      doc="Uniform scale of the loaded landmarks (file or colmap), applied first.")
    transform: tuple | None = _f(
        None, kind="mat34", nullable=True,
        doc="Similarity map -> world applied after the scale (file or colmap): 3x4 rows `[A | t]` (`A` a rotation "
            "or a scale > 0 times a rotation, `t` the translation, m) or 4x4 with the last row 0 0 0 1; normals "
            "turn with its rotation.")
    align: AlignSpec = _f(kind="spec", spec=AlignSpec,
                          doc="Estimate `transform` and `scale` from known camera positions instead (source colmap).")
    matchable: MatchableSpec = _f(kind="spec", spec=MatchableSpec,
                                  doc="Matchable windows from the COLMAP tracks (source colmap only).")

    def _check(self, path, raw):
        if self.source == "file" and self.file is None:
            raise ScenarioError(f"{path}.file", "required when landmarks.source is file")
        if self.source != "file" and self.file is not None:
            raise ScenarioError(f"{path}.file", "only used with landmarks.source: file")
        if self.matchable.enabled and self.source != "colmap":
            raise ScenarioError(f"{path}.matchable.enabled", "needs landmarks.source: colmap (the tracks say from "
                                f"where each point was seen), got source {self.source}")  # fmt: skip
        if self.transform is not None:
            _check_translation(f"{path}.transform", self.transform)
        from .landmark_sources import check_landmark_spec

        check_landmark_spec(self, path, raw)
        if self.density is not None:
            for k, v in self.density.items():
                w = _number(f"{path}.density.{k}", v)
                if w < 0:
                    raise ScenarioError(f"{path}.density.{k}", f"must be >= 0, got {v!r}")
        if self.file is not None:
            from .landmark_sources import load_landmark_points as load_landmarks

            try:
                load_landmarks(self.file)
            except (OSError, ValueError) as exc:
                raise ScenarioError(f"{path}.file", str(exc)) from None


@dataclass(frozen=True)
class CameraSpec:
    """The camera (``camera:``): exact visibility model, noise and mounting."""

    model: str = _f("cone", kind="str", choices=CAMERA_MODELS,
                    doc="Exact visibility: `cone` (half-angle `half_fov_deg`) or `pinhole` (image rectangle).")
    half_fov_deg: float = _f(45.0, kind="float", gt=0.0, lt=180.0, unit="deg",
                             doc="Cone half-angle (cone model), in [2, 178] deg (field.limits: where the quadratic "
                                 "visibility fit is well conditioned).")
    fx: float | None = _f(None, kind="float", nullable=True, gt=0.0, ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX, unit="px",
                                    doc="Focal length x (pinhole model, required there).")
    fy: float | None = _f(None, kind="float", nullable=True, gt=0.0, ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX, unit="px",
                                    doc="Focal length y (pinhole model, required there).")
    cx: float | None = _f(None, kind="float", nullable=True, ge=-MAX_FOCAL_PX, le=MAX_FOCAL_PX, unit="px",
                                    doc="Principal point x (pinhole model, required there).")
    cy: float | None = _f(None, kind="float", nullable=True, ge=-MAX_FOCAL_PX, le=MAX_FOCAL_PX, unit="px",
                                    doc="Principal point y (pinhole model, required there).")
    width: int | None = _f(None, kind="int", nullable=True, gt=0, le=100_000, unit="px",
                                     doc="Image width (pinhole model, required there).")
    height: int | None = _f(None, kind="int", nullable=True, gt=0, le=100_000, unit="px",
                                      doc="Image height (pinhole model, required there).")
    pixel_noise: float = _f(1.0, kind="float", gt=0.0, ge=MIN_PIXEL_NOISE, le=MAX_PIXEL_NOISE, unit="px",
                            doc="Standard deviation of an image measurement; the bearing noise pixel_noise / focal "
                                "length must lie in [1e-9, pi] rad.")
    focal_length_px: float = _f(300.0, kind="float", gt=0.0, ge=MIN_FOCAL_PX, le=MAX_FOCAL_PX, unit="px",
                                doc="Focal length turning pixel noise into bearing noise (cone model).")
    min_range: float = _f(0.0, kind="float", ge=0.0, le=MAX_RANGE, unit="m",
                          doc="Landmarks closer than this are not seen.")
    max_range: float | None = _f(None, kind="float", nullable=True, gt=0.0, ge=MIN_RANGE, le=MAX_RANGE, unit="m",
                                           doc="Landmarks further than this are not seen; null = unlimited.")
    colmap_camera_id: int | None = _f(
        None, kind="int", nullable=True, ge=0,
        doc="Take fx, fy, cx, cy, width, height from this camera of the COLMAP model at landmarks.path (needs "
            "camera.model: pinhole and landmarks.source: colmap; distortion is ignored with a warning).")
    mounting: str = _f("forward", kind="str", choices=MOUNTINGS,
                       doc="`R_body_cam`: `forward` (optical axis = body +x, field.rotations.CAMERA_FORWARD_MOUNT), "
                           "`down` (optical axis = body -z, image up = body +x) or `identity`.")

    def _check(self, path, raw):
        if self.colmap_camera_id is not None and self.model != "pinhole":
            raise ScenarioError(f"{path}.colmap_camera_id", "needs camera.model: pinhole")
        if self.model == "pinhole" and self.colmap_camera_id is None:
            for k in ("fx", "fy", "cx", "cy", "width", "height"):
                if getattr(self, k) is None:
                    raise ScenarioError(f"{path}.{k}", "required when camera.model is pinhole")
        if self.max_range is not None and self.max_range <= self.min_range:
            raise ScenarioError(f"{path}.max_range", f"must be > camera.min_range ({self.min_range}), got {self.max_range}")
        if self.model == "cone":
            _check_fov(f"{path}.half_fov_deg", self.half_fov_deg)
        elif None not in (self.fx, self.fy, self.cx, self.cy, self.width, self.height):
            _check_fov(f"{path}.fx", math.degrees(self.half_fov()), "the pinhole's half field of view")
        if None not in (self.fx, self.fy) or self.model == "cone":
            sigma = self.sigma()
            if not MIN_SIGMA <= sigma <= MAX_SIGMA:
                ratio = "pixel_noise / focal_length_px" if self.model == "cone" else "pixel_noise / sqrt(fx fy)"
                raise ScenarioError(f"{path}.pixel_noise", f"the bearing noise {ratio} = {sigma:.6g} rad must be in "
                                                           f"[{MIN_SIGMA:g}, {MAX_SIGMA:g}] rad (the information "
                                                           "1 / sigma^2 finite and normal)")  # fmt: skip

    def mount(self):
        """(3, 3) float64 ``R_body_cam`` of the mounting (:data:`scenes.vocabulary.MOUNTINGS`)."""
        return np.array(MOUNTINGS[self.mounting], dtype=np.float64)

    def half_fov(self):
        """Half field of view in radians: the cone's, or for a pinhole the half-angle of the
        widest image half-extent (``max over axes of atan(max(c, size - c) / f)``)."""
        if self.model == "cone":
            return math.radians(self.half_fov_deg)
        hx = math.atan(max(abs(self.cx), abs(self.width - self.cx)) / self.fx)
        hy = math.atan(max(abs(self.cy), abs(self.height - self.cy)) / self.fy)
        return max(hx, hy)

    def sigma(self):
        """Bearing noise (rad): ``pixel_noise / focal_length_px`` (cone) or
        ``pixel_noise / sqrt(fx fy)`` (pinhole)."""
        if self.model == "cone":
            return self.pixel_noise / self.focal_length_px
        return self.pixel_noise / math.sqrt(self.fx * self.fy)


@dataclass(frozen=True)
class VisibilitySpec:
    """The field's smooth visibility model (``field.visibility:``)."""

    model: str = _f("quadratic", kind="str", choices=FIELD_VISIBILITY_MODELS,
                    doc="`quadratic` (the paper's eq. 13, QuadraticVisibility.from_fov) or `harmonic` "
                        "(HarmonicVisibility.fit_cone of degree `degree`).")
    boundary_value: float = _f(0.6, kind="float", gt=0.0, le=1.0, doc="Quadratic: visibility value at the FoV boundary.")
    boundary_to_center_ratio: float = _f(0.6, kind="float", gt=0.0, le=1.0, doc="Quadratic: v(boundary) / v(optical axis).")
    degree: int = _f(6, kind="int", ge=1, le=20, doc="Harmonic: Legendre degree L.")
    nonnegative: bool = _f(True, kind="bool", doc="Fit under v >= 0 on the whole sphere (sum of squares with a "
                           "certificate, field.nonnegative): every field matrix is PSD; false: the signed fit.")

@dataclass(frozen=True)
class FieldSpec:
    """The Fisher information field (``field:``). Its box also bounds the planner's states."""

    voxel_size: float = _f(0.25, kind="float", gt=0.0, ge=MIN_VOXEL_SIZE, le=100.0, unit="m",
                           doc="Edge of a field voxel.")
    lower: tuple | None = _f(None, kind="vec3", nullable=True, unit="m", ge=-MAX_COORDINATE, le=MAX_COORDINATE,
                                       doc="Lower corner of the field and planning box; null = scene bounds.")
    upper: tuple | None = _f(None, kind="vec3", nullable=True, unit="m", ge=-MAX_COORDINATE, le=MAX_COORDINATE,
                                       doc="Upper corner of the field and planning box; null = scene bounds.")
    kernel: str = _f("auto", kind="str", choices=FIELD_KERNEL_CHOICES,
                     doc="`auto`: the cheapest kernel that answers objective.metric; `trace`: trace kernel (metric "
                         "`trace`); `position_trace`: trace of the translation block (metric `position_trace`); "
                         "`info`: full 6x6 information kernels (every metric).")
    perturbation: str = _f("centred", kind="str", choices=PERTURBATIONS,
                           doc="`centred`: the camera turns about its own centre (no metric depends on the map's "
                               "origin); `global`: about the world origin, the paper's form (for reproducing it).")
    visibility: VisibilitySpec = _f(kind="spec", spec=VisibilitySpec, doc="Smooth visibility model of the field.")
    max_range: float | None = _f(
        None, kind="float", nullable=True, gt=0.0, ge=MIN_RANGE, le=MAX_RANGE, unit="m",
        doc="Landmarks further from a voxel add nothing; null = camera.max_range.")
    path: str | None = _f(
        None, kind="str", nullable=True,
        doc="A tiled field store (`map.zarr`, written by `python -m planner build-field`; relative to the YAML file): "
            "the field is read from it instead of built; planning reads it over field.lower/upper "
            "(the scene bounds when null) as field.access says.")
    access: str = _f(
        "auto", kind="str", choices=FIELD_ACCESS_CHOICES,
        doc="How planning reads a tiled store (field.path): `dense`: the dense field over field.lower/upper, read "
            "from the blocks (refused beyond field.limits.MAX_FIELD_BYTES); `blocks`: every query reads the blocks "
            "it needs through the store's block cache (memory: the cache budget, FISHER_TILED_CACHE_BYTES, plus the "
            "landmarks and the scene; no dense array of the box); `auto`: dense when it fits, else blocks (logged). "
            "`blocks` needs field.path.")
    cull_backfaces: bool = _f(
        False, kind="bool",
        doc="A landmark adds to a voxel only if its surface faces the voxel center (the part of occlusion "
            "its own surface causes, e.g. the far side of a shelf); needs landmark normals: sampled from the scene, a "
            "COLMAP model (from tracks) or a PLY file with nx ny nz.")
    occlusion: bool = _f(False, kind="bool", doc="Each voxel's kernel counts only the landmarks visible from the voxel "
                         "centre (rays through the scene mesh, Embree; decided at the centre, so approximate within a "
                         "voxel of a wall). A tiled store (field.path) records it: build it with the same setting "
                         "(python -m planner build-field).")

    def _check(self, path, raw):
        if (self.lower is None) != (self.upper is None):
            missing = "lower" if self.lower is None else "upper"
            raise ScenarioError(f"{path}.{missing}", "set both field.lower and field.upper, or neither")
        if self.lower is not None and not all(u > lo for lo, u in zip(self.lower, self.upper)):
            raise ScenarioError(f"{path}.upper", f"must exceed field.lower on every axis, got {self.upper}")
        if self.access == "blocks" and self.path is None:
            raise ScenarioError(f"{path}.access", "blocks needs a tiled field store (field.path); a field built "
                                "from the scenario is dense, got access blocks with path null")



@dataclass(frozen=True)
class RobotSpec:
    """The robot body for collision checking (``robot:``), centred at the body origin."""

    shape: str = _f("sphere", kind="str", choices=ROBOT_SHAPES,
                    doc="Body shape; the capsule's axis is body +z, the box's edges the body axes.")
    radius: float | None = _f(0.2, kind="float", nullable=True, gt=0.0, unit="m",
                                        doc="Sphere or capsule radius.")
    size: tuple | None = _f(None, kind="vec3", nullable=True, gt=0.0, unit="m",
                                      doc="Box edge lengths along body x, y, z (box only, required there).")
    length: float | None = _f(None, kind="float", nullable=True, gt=0.0, unit="m",
                                        doc="Capsule length between its cap centres (capsule only, required there).")
    margin: float = _f(0.05, kind="float", ge=0.0, unit="m", doc="Clearance added around the body.")

    def _check(self, path, raw):
        if self.shape in ("sphere", "capsule") and self.radius is None:
            raise ScenarioError(f"{path}.radius", f"required for robot.shape {self.shape}")
        if self.shape == "box" and self.size is None:
            raise ScenarioError(f"{path}.size", "required for robot.shape box")
        if self.shape == "capsule" and self.length is None:
            raise ScenarioError(f"{path}.length", "required for robot.shape capsule")


@dataclass(frozen=True)
class PoseSpec:
    """A body pose (``start:``, ``goal:``): position plus either a yaw or a quaternion."""

    position: tuple = _f(kind="vec3", unit="m", ge=-MAX_COORDINATE, le=MAX_COORDINATE,
                         doc="Body origin in the world frame (required).")
    yaw_deg: float = _f(0.0, kind="float", unit="deg", ge=-MAX_YAW_DEG, le=MAX_YAW_DEG,
                        doc="Rotation of the body about world +z (body x = forward).")
    quaternion_wxyz: tuple | None = _f(
        None, kind="vec4", nullable=True,
        doc="Scalar-first quaternion of R_world_body (normalized on use); replaces yaw_deg (give only one).")

    def _check(self, path, raw):
        if self.quaternion_wxyz is not None:
            if "yaw_deg" in raw:
                raise ScenarioError(f"{path}.quaternion_wxyz", "give either yaw_deg or quaternion_wxyz, not both")
            if math.sqrt(sum(q * q for q in self.quaternion_wxyz)) < 1e-9:
                raise ScenarioError(f"{path}.quaternion_wxyz", "must be a non-zero quaternion")

    def rotation(self):
        """(3, 3) float64 ``R_world_body``."""
        from field.rotations import quat_wxyz_to_matrix, yaw_to_matrix

        if self.quaternion_wxyz is not None:
            return quat_wxyz_to_matrix(np.array(self.quaternion_wxyz))
        return yaw_to_matrix(math.radians(self.yaw_deg), np.eye(3))

    def camera_rotation(self, camera):
        """(3, 3) float64 ``R_world_cam = R_world_body @ R_body_cam`` for a :class:`CameraSpec`."""
        return self.rotation() @ camera.mount()



@dataclass(frozen=True, kw_only=True)
class Scenario:
    """The world of a run: scene, landmarks, camera, field, robot, start/goal.

    A subclass adds the sections of what runs in that world (``planner.worlds.PlanScenario``);
    it names the metric the field must answer by overriding :attr:`field_metric`.
    """

    name: str = _f(kind="str", doc="Scenario name (required).")
    seed: int = _f(0, kind="int", ge=0, doc="Master seed: landmark sampling, and the planner unless planner.seed.")
    scene: SceneSpec = _f(kind="spec", spec=SceneSpec, required=True, doc="Geometry (required).")
    landmarks: LandmarkSpec = _f(kind="spec", spec=LandmarkSpec, doc="Landmarks.")
    camera: CameraSpec = _f(kind="spec", spec=CameraSpec, doc="Camera.")
    field: FieldSpec = _f(kind="spec", spec=FieldSpec, doc="Information field.")
    robot: RobotSpec = _f(kind="spec", spec=RobotSpec, doc="Robot body.")
    start: PoseSpec = _f(kind="spec", spec=PoseSpec, required=True, doc="Start pose (required).")
    goal: PoseSpec = _f(kind="spec", spec=PoseSpec, required=True, doc="Goal pose (required).")
    base_dir: str = dataclasses.field(default=".", compare=False,
                                      metadata={})  # folder of the YAML file (not a YAML key)

    def _check(self, path, raw):
        if self.field.max_range is not None and self.field.max_range <= self.camera.min_range:
            raise ScenarioError("field.max_range", f"must be > camera.min_range ({self.camera.min_range})")
        if self.landmarks.matchable.enabled and self.field.path is not None:
            raise ScenarioError("landmarks.matchable.enabled", "the tiled field store (field.path) is built without "
                                "matchable windows")  # fmt: skip

    @property
    def field_metric(self):
        """The metric the field must answer (a name of :data:`field.metrics.METRICS`), or None when
        the scenario plans nothing (a subclass with an objective names it)."""
        return None

    @property
    def field_kernel(self):
        """The field kernel to build: ``field.kernel``, or for ``auto`` the cheapest kernel that
        answers :attr:`field_metric` (:func:`field.metrics.kernel_for_metric`; the default
        metric when None)."""
        if self.field.kernel != "auto":
            return self.field.kernel
        return kernel_for_metric(DEFAULT_METRIC if self.field_metric is None else self.field_metric)


# --------------------------------------------------------------------------- public functions
def scenario_from_dict(data, base_dir=".", check_world=True, schema=None, world_only=False):
    """Validate a plain dict (parsed YAML) into a :class:`Scenario`.

    Parameters
    ----------
    data : dict
    base_dir : str
        Folder against which relative paths resolve.
    check_world : bool
        Also build the scene geometry and check that start and goal lie in the bounds and are
        collision-free (and that builtin parameters and the mesh file are valid).
    schema : type or None
        The top level to parse into: :class:`Scenario` (None) or a subclass with more sections
        (``planner.worlds.PlanScenario``); keys it does not declare are refused.
    world_only : bool
        Read only the world's sections of a whole scenario (the other packages' sections, such
        as the planner's, are dropped unread: :func:`world_sections`); for readers that need only
        the world (the renderer, the reconstruction).

    Raises
    ------
    ScenarioError
    """
    base_dir = os.path.abspath(os.fspath(base_dir))
    if world_only:
        data = world_sections(data)
    if not isinstance(data, dict):
        raise ScenarioError("", f"top level: expected a mapping, got {_type_name(data)}")
    for key in ("scene", "start", "goal"):
        if key in data and data[key] is None:
            raise ScenarioError(key, "must not be null")
    schema = Scenario if schema is None else schema
    if not (isinstance(schema, type) and issubclass(schema, Scenario)):
        raise TypeError(f"schema: expected Scenario or a subclass of it, got {schema!r}")
    scenario = parse_spec(schema, data, "", base_dir)
    scenario = dataclasses.replace(scenario, base_dir=base_dir)
    if scenario.camera.colmap_camera_id is not None:
        from .landmark_sources import resolve_colmap_camera

        scenario = resolve_colmap_camera(scenario)
    if check_world:
        check_scenario_world(scenario)
    return scenario


class _BudgetLoader(yaml.SafeLoader):
    """PyYAML's safe loader (no tag executes) that counts aliases while composing."""

    def __init__(self, stream):
        super().__init__(stream)
        self.n_aliases = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            self.n_aliases += 1
            if self.n_aliases > YAML_MAX_ALIASES:
                mark = self.peek_event().start_mark
                raise ScenarioError("", f"invalid YAML: more than {YAML_MAX_ALIASES} aliases (line {mark.line + 1})")
        return super().compose_node(parent, index)


_MERGE_TAG = "tag:yaml.org,2002:merge"


def _key_text(node):
    return str(node.value) if isinstance(node, yaml.ScalarNode) else f"<{type(node).__name__} key>"


def _check_nodes(root):
    """Expanded size of a composed YAML graph (aliases counted every time they are used),
    refused beyond :data:`YAML_MAX_NODES`; duplicate keys refused naming their YAML path."""
    sizes = {}  # id(node) -> expanded size; None while in progress (a cycle)

    def walk(node, path):
        key = id(node)
        if key in sizes:
            if sizes[key] is None:
                raise ScenarioError(path, "recursive YAML alias (a node that contains itself)")
            return sizes[key]
        sizes[key] = None
        total = 1
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for k, v in node.value:
                if k.tag == _MERGE_TAG:
                    total += walk(v, path)
                    continue
                name = _key_text(k)
                sub = f"{path}.{name}" if path else name
                if isinstance(k, yaml.ScalarNode):
                    ident = (k.tag, k.value)
                    if ident in seen:
                        raise ScenarioError(sub, f"duplicate key (line {k.start_mark.line + 1}; "
                                                 f"first given on line {seen[ident] + 1})")  # fmt: skip
                    seen[ident] = k.start_mark.line
                total += walk(k, sub) + walk(v, sub)
                if total > YAML_MAX_NODES:
                    break
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                total += walk(v, f"{path}[{i}]")
                if total > YAML_MAX_NODES:
                    break
        if total > YAML_MAX_NODES:
            raise ScenarioError(path, f"invalid YAML: expands to more than {YAML_MAX_NODES} nodes "
                                      "(aliases counted each time they are used)")  # fmt: skip
        sizes[key] = total
        return total

    walk(root, "")


def load_yaml(text):
    """Parse YAML text safely and within budget: PyYAML's safe loader (no tag executes),
    duplicate keys refused, alias expansion limited (``scenes.tolerances.YAML_MAX_NODES``,
    ``YAML_MAX_ALIASES``).

    Returns
    -------
    object : the document (dict, list, scalar or None)

    Raises
    ------
    ScenarioError
        Invalid YAML, a duplicate key (named by its YAML path), too many aliases or nodes.
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ScenarioError("", f"invalid YAML: not UTF-8 text (byte {exc.start})") from None
    if len(text) > YAML_MAX_BYTES:
        raise ScenarioError("", f"invalid YAML: larger than {YAML_MAX_BYTES} bytes")
    loader = None
    try:
        loader = _BudgetLoader(text)
        node = loader.get_single_node()
        if node is None:
            return None
        _check_nodes(node)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise ScenarioError("", f"invalid YAML: {_yaml_problem(exc)}") from None
    except RecursionError:
        raise ScenarioError("", "invalid YAML: nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()


def _yaml_problem(exc):
    """A YAML error as one line with its position, without the file's text (no snippet)."""
    if isinstance(exc, yaml.MarkedYAMLError):
        parts = [p for p in (exc.context, exc.problem) if p]
        text = ", ".join(parts) or type(exc).__name__
        mark = exc.problem_mark or exc.context_mark
        if mark is not None:
            text += f" (line {mark.line + 1}, column {mark.column + 1})"
        return " ".join(text.split())
    return type(exc).__name__


def world_sections(data):
    """The world's sections of a parsed scenario mapping (``data`` without the sections other
    packages declare, such as the planner's), for readers that need only the world; a
    non-mapping is returned as is (the loader refuses it)."""
    if not isinstance(data, dict):
        return data
    keys = {f.name for f in dataclasses.fields(Scenario) if f.metadata}
    return {k: v for k, v in data.items() if k in keys}


def parse_scenario(text, base_dir=".", check_world=True, schema=None, world_only=False):
    """:class:`Scenario` from YAML text (see :func:`scenario_from_dict` and :func:`load_yaml`)."""
    return scenario_from_dict(load_yaml(text), base_dir, check_world, schema, world_only)


def load_scenario(path, check_world=True, schema=None, world_only=False):
    """Load and validate a scenario YAML file.

    Parameters
    ----------
    path : str or os.PathLike
    check_world : bool
        Build the scene and check start/goal (bounds, collisions); default True.
    schema : type or None
        :class:`Scenario` (None: the world's sections only) or a subclass declaring more
        sections (``planner.worlds.PlanScenario``); see :func:`scenario_from_dict`.
    world_only : bool
        Read only the world's sections of a whole scenario file (see :func:`scenario_from_dict`).

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Any problem with the file; the message starts with the YAML path of the key.
    """
    path = os.fspath(path)
    from field.safe_io import open_regular

    try:  # a FIFO or a device (also behind a symlink) is refused by stat before it is opened
        fh, _ = open_regular(path, f"cannot read scenario file {path}")
        with fh:
            raw = fh.read(YAML_MAX_BYTES + 1)
    except ValueError as exc:
        raise ScenarioError("", str(exc)) from None
    except OSError as exc:
        raise ScenarioError("", f"cannot read scenario file {path}: {exc.strerror or type(exc).__name__}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError("", f"scenario file {path}: not UTF-8 text (byte {exc.start})") from None
    try:
        data = load_yaml(text)
    except ScenarioError as exc:
        if exc.path:
            raise
        raise ScenarioError("", f"scenario file {path}: {exc.reason}") from None
    return scenario_from_dict(data, os.path.dirname(os.path.abspath(path)), check_world, schema, world_only)


def scenario_to_dict(scenario, relative_to=None):
    """Plain dict (YAML-ready: lists, dicts, scalars) of a :class:`Scenario`, every key present.

    Parameters
    ----------
    relative_to : str or None
        Write file paths (``field.path`` too) relative to this folder when inside it, else absolute.
    """
    out = spec_to_dict(scenario, None if relative_to is None else os.path.abspath(relative_to))
    if scenario.field.path is not None:  # relative to the scenario's folder: resolved, then as any path
        p = os.path.normpath(os.path.join(scenario.base_dir, os.path.expanduser(scenario.field.path)))
        out["field"]["path"] = dump_value(p, {"kind": "path"}, None if relative_to is None else os.path.abspath(relative_to))
    return out


def dump_scenario(scenario, path):
    """Write a :class:`Scenario` to a YAML file (paths relative to the file's folder when inside),
    atomically (temporary file, then rename)."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    d = scenario_to_dict(scenario, relative_to=folder)
    atomic_write(path, yaml.safe_dump(d, sort_keys=False, default_flow_style=None))

