# reason: the whole scenario schema (every key's field, bounds and doc) and its YAML reader in one module
"""Scenario files (YAML): one file describes a whole run.

:func:`load_scenario` reads a YAML file into frozen dataclasses, validating every key; any
problem raises :class:`ScenarioError` whose message starts with the YAML path of the offending
key (``planner.time_limit: must be > 0, got -3``). :func:`dump_scenario` /
:func:`scenario_to_dict` write it back (load -> dump -> load gives equal dataclasses).

The schema is the dataclasses below: every field has a default or is required, and carries its
documentation and unit in ``dataclasses.field(metadata=...)`` (``scenes/README.md`` lists them).
Relative paths resolve against the scenario file's folder and are stored absolute.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
from dataclasses import MISSING, dataclass

import numpy as np
import yaml

from field.atomic import atomic_write
from field.limits import (
    MAX_COORDINATE,
    MAX_FOCAL_PX,
    MAX_HALF_FOV_DEG,
    MAX_PIXEL_NOISE,
    MAX_RANGE,
    MAX_SCALE,
    MAX_SIGMA,
    MAX_THRESHOLD,
    MAX_YAW_DEG,
    MIN_ACCELERATION,
    MIN_FOCAL_PX,
    MIN_HALF_FOV_DEG,
    MIN_PIXEL_NOISE,
    MIN_RANGE,
    MIN_SCALE,
    MIN_SIGMA,
    MIN_SPACING,
    MIN_SPEED,
    MIN_TRAJECTORY_SPACING,
    MIN_VOXEL_SIZE,
)
from field.metrics import DEFAULT_METRIC, PERTURBATIONS, kernel_for_metric, metric_for_kernel
from field.metrics import KERNELS as FIELD_KERNELS

from .errors import ScenarioError
from .frozen import FrozenDict
from .frozen import freeze as _freeze
from .frozen import thaw as _thaw
from .tolerances import MAX_BOXES, MAX_LANDMARKS, YAML_MAX_ALIASES, YAML_MAX_BYTES, YAML_MAX_NODES
from .vocabulary import (
    BACKEND_NAMES,
    METRIC_NAMES,
    MOUNTING_NAMES,
    PLANNER_NAMES,
    ROBOT_SHAPES,
    SCENE_NAMES,
    SHAPING_NAMES,
    SPACE_NAMES,
    TRAJECTORY_INITS,
)
from .world import check_scenario_world

__all__ = [
    "ScenarioError",
    "Scenario",
    "SceneSpec",
    "LandmarkSpec",
    "CameraSpec",
    "FieldSpec",
    "VisibilitySpec",
    "RobotSpec",
    "PoseSpec",
    "PlannerSpec",
    "ObjectiveSpec",
    "LocalizationSpec",
    "TrajectorySpec",
    "FrozenDict",
    "load_scenario",
    "parse_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "dump_scenario",
    "iter_schema",
    "load_yaml",
    "BUILTIN_NAMES",
    "PLANNER_NAMES",
    "METRIC_NAMES",
]

#: Old names of the vocabularies (defined in :mod:`scenes.vocabulary`).
BUILTIN_NAMES = SCENE_NAMES
MOUNTINGS = MOUNTING_NAMES

_MAX_INT = 2**63 - 1


# --------------------------------------------------------------------------- field declarations
def _f(default=MISSING, *, doc, kind, unit=None, nullable=False, choices=None, gt=None, ge=None, lt=None,
       le=None, spec=None, required=False):
    """A dataclass field with its schema: ``kind`` is one of str, int, float, bool, path, vec3,
    vec4, mat4, mapping, boxes, spec (nested dataclass ``spec``)."""
    meta = dict(doc=doc, kind=kind, unit=unit, nullable=nullable, choices=choices, gt=gt, ge=ge, lt=lt, le=le,
                spec=spec)
    if kind == "spec":
        if required:
            return dataclasses.field(metadata=meta)
        return dataclasses.field(default_factory=spec, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _type_name(value):
    return "null" if value is None else type(value).__name__


def _number(path, value):
    if isinstance(value, bool) or value is None:
        raise ScenarioError(path, f"expected a number, got {_type_name(value)} {value!r}")
    if isinstance(value, str):  # PyYAML reads 1e-6 (no dot) as a string
        try:
            value = float(value)
        except ValueError:
            raise ScenarioError(path, f"expected a number, got str {value!r}") from None
    if not isinstance(value, (int, float)):
        raise ScenarioError(path, f"expected a number, got {_type_name(value)} {value!r}")
    try:
        v = float(value)
    except OverflowError:
        raise ScenarioError(path, f"number too large: {value!r}") from None
    if not math.isfinite(v):
        raise ScenarioError(path, f"must be finite, got {value!r}")
    return v


def _check_range(path, v, m):
    if m["gt"] is not None and not v > m["gt"]:
        raise ScenarioError(path, f"must be > {m['gt']}, got {v!r}")
    if m["ge"] is not None and not v >= m["ge"]:
        raise ScenarioError(path, f"must be >= {m['ge']}, got {v!r}")
    if m["lt"] is not None and not v < m["lt"]:
        raise ScenarioError(path, f"must be < {m['lt']}, got {v!r}")
    if m["le"] is not None and not v <= m["le"]:
        raise ScenarioError(path, f"must be <= {m['le']}, got {v!r}")


#: Range metadata of one coordinate (m): within +-MAX_COORDINATE.
_COORD = dict(gt=None, ge=-MAX_COORDINATE, lt=None, le=MAX_COORDINATE)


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


def _vector(path, value, n):
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ScenarioError(path, f"expected a list of {n} numbers, got {_type_name(value)} {value!r}")
    return tuple(_number(f"{path}[{i}]", v) for i, v in enumerate(value))


def _parse_value(path, value, m, base_dir):
    kind = m["kind"]
    if value is None:
        if m["nullable"]:
            return None
        raise ScenarioError(path, "must not be null")
    if kind == "str":
        if not isinstance(value, str) or not value:
            raise ScenarioError(path, f"expected a non-empty string, got {_type_name(value)} {value!r}")
        if m["choices"] is not None and value not in m["choices"]:
            raise ScenarioError(path, f"expected one of {list(m['choices'])}, got {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(path, f"expected true or false, got {_type_name(value)} {value!r}")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(path, f"expected an integer, got {_type_name(value)} {value!r}")
        if abs(value) > _MAX_INT:
            raise ScenarioError(path, f"integer too large: {value!r}")
        _check_range(path, value, m)
        return value
    if kind == "float":
        v = _number(path, value)
        _check_range(path, v, m)
        return v
    if kind in ("vec3", "vec4"):
        vec = _vector(path, value, 3 if kind == "vec3" else 4)
        for i, v in enumerate(vec):
            _check_range(f"{path}[{i}]", v, m)
        return vec
    if kind == "mat4":
        if not isinstance(value, (list, tuple)) or len(value) != 4:
            raise ScenarioError(path, f"expected a 4x4 list of lists, got {_type_name(value)} {value!r}")
        return tuple(_vector(f"{path}[{i}]", row, 4) for i, row in enumerate(value))
    if kind == "path":
        if not isinstance(value, str) or not value:
            raise ScenarioError(path, f"expected a file path string, got {_type_name(value)} {value!r}")
        p = os.path.expanduser(value)
        if not os.path.isabs(p):
            p = os.path.join(base_dir, p)
        p = os.path.normpath(os.path.abspath(p))
        if not os.path.isfile(p):
            raise ScenarioError(path, f"file not found: {value!r} (resolved to {p})")
        return p
    if kind == "dir":
        if not isinstance(value, str) or not value:
            raise ScenarioError(path, f"expected a folder path string, got {_type_name(value)} {value!r}")
        p = os.path.expanduser(value)
        if not os.path.isabs(p):
            p = os.path.join(base_dir, p)
        p = os.path.normpath(os.path.abspath(p))
        if not os.path.isdir(p):
            raise ScenarioError(path, f"folder not found: {value!r} (resolved to {p})")
        return p
    if kind == "mapping":
        if not isinstance(value, dict):
            raise ScenarioError(path, f"expected a mapping, got {_type_name(value)} {value!r}")
        for k in value:
            if not isinstance(k, str):
                raise ScenarioError(f"{path}.{k}", f"keys must be strings, got {_type_name(k)}")
        try:
            return _freeze(value)
        except (RecursionError, TypeError):
            raise ScenarioError(path, "nested too deeply or not hashable (recursive YAML alias?)") from None
    if kind == "boxes":
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(path, f"expected a list of [lower, upper] pairs, got {_type_name(value)}")
        if len(value) > MAX_BOXES:
            raise ScenarioError(path, f"at most {MAX_BOXES} boxes, got {len(value)}")
        out = []
        for i, pair in enumerate(value):
            if not isinstance(pair, (list, tuple)) or len(pair) != 2:
                raise ScenarioError(f"{path}[{i}]", f"expected [lower, upper] (two lists of 3 numbers), got {pair!r}")
            lo = _vector(f"{path}[{i}][0]", pair[0], 3)
            hi = _vector(f"{path}[{i}][1]", pair[1], 3)
            for j, corner in enumerate((lo, hi)):
                for a, v in enumerate(corner):
                    _check_range(f"{path}[{i}][{j}][{a}]", v, _COORD)
            if not all(h > lo_ for lo_, h in zip(lo, hi)):
                raise ScenarioError(f"{path}[{i}]", f"upper must exceed lower on every axis, got {lo} {hi}")
            out.append((lo, hi))
        return tuple(out)
    raise AssertionError(kind)  # pragma: no cover - schema bug


def _parse_spec(cls, data, path, base_dir):
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(path, f"expected a mapping, got {_type_name(data)} {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init and f.metadata}
    for key in data:
        if key not in fields:
            raise ScenarioError(f"{path}.{key}" if path else str(key),
                                f"unknown key; expected one of {sorted(fields)}")
    kwargs = {}
    for name, f in fields.items():
        sub = f"{path}.{name}" if path else name
        m = f.metadata
        if name not in data:
            if f.default is MISSING and f.default_factory is MISSING:  # required
                raise ScenarioError(sub, "required key is missing")
            if m["kind"] == "spec":
                kwargs[name] = _parse_spec(m["spec"], None, sub, base_dir)
            continue
        if m["kind"] == "spec":
            kwargs[name] = _parse_spec(m["spec"], data[name], sub, base_dir)
        else:
            kwargs[name] = _parse_value(sub, data[name], m, base_dir)
    obj = cls(**kwargs)
    check = getattr(obj, "_check", None)
    if check is not None:
        check(path, data)
    return obj


# --------------------------------------------------------------------------- the schema
@dataclass(frozen=True)
class SceneSpec:
    """Which geometry to load (``scene:``). Exactly one of ``builtin`` and ``mesh``."""

    builtin: str | None = _f(
        None, kind="str", nullable=True, choices=SCENE_NAMES,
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
            from .builtin import BUILTIN_SCENES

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
class LandmarkSpec:
    """Where the landmarks come from (``landmarks:``)."""

    source: str = _f("surface", kind="str", choices=("surface", "file", "colmap"),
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
        None, kind="mat4", nullable=True,
        doc="4x4 row-major similarity (rotation times scale, plus translation; last row 0 0 0 1) applied after "
            "the scale, map to world (file or colmap); normals turn with its rotation.")

    def _check(self, path, raw):
        if self.source == "file" and self.file is None:
            raise ScenarioError(f"{path}.file", "required when landmarks.source is file")
        if self.source != "file" and self.file is not None:
            raise ScenarioError(f"{path}.file", "only used with landmarks.source: file")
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

    model: str = _f("cone", kind="str", choices=("cone", "pinhole"),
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
    mounting: str = _f("forward", kind="str", choices=MOUNTING_NAMES,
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
        """(3, 3) float64 ``R_body_cam`` of the mounting."""
        from field.rotations import CAMERA_FORWARD_MOUNT

        if self.mounting == "forward":
            return CAMERA_FORWARD_MOUNT.copy()
        if self.mounting == "down":
            return np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        return np.eye(3)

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

    model: str = _f("quadratic", kind="str", choices=("quadratic", "harmonic"),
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
    kernel: str = _f("auto", kind="str", choices=("auto", *FIELD_KERNELS),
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
            "the field is read from it instead of built; planning reads the dense field over field.lower/upper "
            "(the scene bounds when null), which must fit field.limits.MAX_FIELD_BYTES.")
    cull_backfaces: bool = _f(
        False, kind="bool",
        doc="A landmark adds to a voxel only if its surface faces the voxel center (the part of occlusion "
            "its own surface causes, e.g. the far side of a shelf); needs landmark normals: sampled from the scene, a "
            "COLMAP model (from tracks) or a PLY file with nx ny nz.")
    occlusion: bool = _f(False, kind="bool", doc="Each voxel's kernel counts only the landmarks visible from the voxel "
                         "centre (rays through the scene mesh, Embree; decided at the centre, so approximate within a "
                         "voxel of a wall). Dense builds only: not with field.path (a tiled store).")

    def _check(self, path, raw):
        if (self.lower is None) != (self.upper is None):
            missing = "lower" if self.lower is None else "upper"
            raise ScenarioError(f"{path}.{missing}", "set both field.lower and field.upper, or neither")
        if self.lower is not None and not all(u > lo for lo, u in zip(self.lower, self.upper)):
            raise ScenarioError(f"{path}.upper", f"must exceed field.lower on every axis, got {self.upper}")
        if self.occlusion and self.path is not None:
            raise ScenarioError(f"{path}.occlusion", "the tiled field store (field.path) is built without occlusion")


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


@dataclass(frozen=True)
class PlannerSpec:
    """The sampling-based planner (``planner:``)."""

    name: str = _f("rrtstar", kind="str", choices=PLANNER_NAMES, doc="OMPL planner.")
    space: str = _f("xyz_yaw", kind="str", choices=SPACE_NAMES,
                    doc="State space: `se3` (position + quaternion), `xyz_yaw` (position + yaw), "
                        "`xyz_best_yaw` (position; yaw = the field's best yaw there, start/goal yaw ignored) or "
                        "`xyz_best_view` (position; free-rotating camera along the field's best view).")
    time_limit: float = _f(5.0, kind="float", gt=0.0, le=86400.0, unit="s", doc="Planning time budget.")
    max_iterations: int | None = _f(None, kind="int", nullable=True, gt=0,
                                              doc="Stop after this many iterations; null = time limit only.")
    seed: int | None = _f(None, kind="int", nullable=True, ge=0, doc="Planner seed; null = top-level seed.")
    validity_resolution: float = _f(0.01, kind="float", gt=0.0, le=1.0,
                                    doc="Fraction of the space extent between motion checks (OMPL's longest "
                                        "valid segment fraction).")
    range: float | None = _f(None, kind="float", nullable=True, gt=0.0, unit="m",
                                       doc="Planner step (OMPL range); null = OMPL default.")
    simplify: bool = _f(False, kind="bool", doc="Information-aware shortcutting of the solution.")
    reorient: bool = _f(True, kind="bool",
                        doc="Max-min reorientation of the solution's headings (positions kept; only with "
                            "information_weight > 0 and the `xyz_yaw` / `se3` spaces).")
    min_information: float | None = _f(
        None, kind="float", nullable=True, ge=-MAX_THRESHOLD, le=MAX_THRESHOLD,
        doc="States whose information metric is below this are invalid; null = no such test.")


@dataclass(frozen=True)
class ObjectiveSpec:
    """The optimization objective (``objective:``)."""

    information_weight: float = _f(1.0, kind="float", ge=0.0, doc="Weight of the information cost (0 = length only).")
    length_weight: float = _f(1.0, kind="float", ge=0.0, doc="Weight of the path length (per m).")
    metric: str = _f(DEFAULT_METRIC, kind="str", choices=METRIC_NAMES,
                     doc="Information metric (see the README's metrics table); must be answered by field.kernel.")
    shaping: str = _f("threshold", kind="str", choices=SHAPING_NAMES,
                      doc="`threshold`: cost 0 above `threshold`, quadratic below; `inverse`: 1 / (metric + eps).")
    threshold: float | None = _f(None, kind="float", nullable=True, ge=-MAX_THRESHOLD, le=MAX_THRESHOLD,
                                           doc="Metric value of the threshold shaping; null = planner default. "
                                               "|threshold| <= 1e250, and the planner refuses one that no sampled "
                                               "pose's metric crosses (the plan would be length only).")
    eps: float = _f(1e-6, kind="float", gt=0.0, doc="Regularizer of the inverse shaping.")
    backend: str = _f("field", kind="str", choices=BACKEND_NAMES,
                      doc="Information from the `field` or from the exact landmark `pointcloud`.")
    occlusion: bool = _f(True, kind="bool", doc="Drop occluded landmarks (pointcloud backend only).")

    def _check(self, path, raw):
        if self.information_weight == 0.0 and self.length_weight == 0.0:
            raise ScenarioError(f"{path}.length_weight", "information_weight and length_weight cannot both be 0")


@dataclass(frozen=True)
class LocalizationSpec:
    """The localization evaluation along the planned path (``localization:``)."""

    min_landmarks: int = _f(6, kind="int", ge=3, le=MAX_LANDMARKS,
                            doc="Fewer visible landmarks than this = localization failure.")
    init: str = _f("previous", kind="str", choices=("previous", "truth_noise"),
                   doc="Pose initial guess: the `previous` estimate or the truth plus noise.")
    init_noise_position: float = _f(0.05, kind="float", ge=0.0, unit="m", doc="Position noise of truth_noise (std).")
    init_noise_rotation_deg: float = _f(2.0, kind="float", ge=0.0, le=180.0, unit="deg",
                                        doc="Rotation noise of truth_noise (std).")


@dataclass(frozen=True)
class TrajectorySpec:
    """The trajectory optimizer (``trajectory:``, :func:`planner.optimize_trajectory`)."""

    init: str = _f("rrtstar", kind="str", choices=TRAJECTORY_INITS,
                   doc="Initial guess: the RRT* solution of the scenario, the straight line start -> goal, or the "
                       "lattice max-min path (planner.maximin: the widest path of the field metric).")
    max_speed: float = _f(1.0, kind="float", gt=0.0, ge=MIN_SPEED, le=100.0, unit="m/s", doc="Speed limit of the body origin.")
    max_acceleration: float = _f(1.0, kind="float", gt=0.0, ge=MIN_ACCELERATION, le=1000.0, unit="m/s^2",
                                 doc="Acceleration limit of the body origin.")
    control_spacing: float = _f(0.5, kind="float", gt=0.0, ge=MIN_TRAJECTORY_SPACING, unit="m",
                                doc="Spacing of the B-spline control points along the initial guess.")
    sample_spacing: float = _f(0.1, kind="float", gt=0.0, ge=MIN_TRAJECTORY_SPACING, unit="m",
                               doc="Spacing of the cost samples along the initial guess.")
    check_spacing: float = _f(0.05, kind="float", gt=0.0, ge=MIN_TRAJECTORY_SPACING, unit="m",
                              doc="Spacing of the dense collision check of the result.")
    clearance: float = _f(0.1, kind="float", ge=0.0, unit="m",
                          doc="Extra clearance beyond the robot's radius + margin below which the collision cost acts.")
    distance_pitch: float = _f(0.1, kind="float", gt=0.0, ge=MIN_SPACING, unit="m",
                               doc="Node spacing of the scene's distance field.")
    smoothness_weight: float = _f(1.0, kind="float", ge=0.0,
                                  doc="Weight of the integrated squared jerk (1 = the minimum-jerk straight line).")
    yaw_smoothness_weight: float = _f(0.01, kind="float", ge=0.0, doc="Weight of the integrated squared yaw jerk.")
    information_weight: float = _f(30.0, kind="float", ge=0.0,
                                   doc="Weight of the mean threshold potential of the information (objective.threshold or the planner "
                                       "default) along the samples.")
    min_information_weight: float = _f(20.0, kind="float", ge=0.0,
                                       doc="Weight of the soft maximum of the shaped deficits (the soft minimum information).")
    information_gain_weight: float = _f(50.0, kind="float", ge=0.0,
                                        doc="Weight of the mean log gain above zero, ``-mean log(1 + max(m, 0) / |threshold|)``: "
                                            "keeps raising the information where the threshold potential is already 0.")
    collision_weight: float = _f(1000.0, kind="float", ge=0.0,
                                 doc="Weight of the squared clearance deficit (per m^2, summed over samples).")
    limit_weight: float = _f(10.0, kind="float", ge=0.0, doc="Weight of the speed and acceleration limit penalties.")
    max_iterations: int = _f(200, kind="int", gt=0, le=100_000, doc="L-BFGS-B iterations per round.")
    max_rounds: int = _f(3, kind="int", gt=0, le=20,
                         doc="L-BFGS-B rounds: while the trajectory's minimum information is below the "
                             "initial guess's, min_information_weight is multiplied by 4 and the optimization goes on "
                             "(1 = a single round).")


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A whole run: scene, landmarks, camera, field, robot, start/goal, planner, objective."""

    name: str = _f(kind="str", doc="Scenario name (required).")
    seed: int = _f(0, kind="int", ge=0, doc="Master seed: landmark sampling, and the planner unless planner.seed.")
    scene: SceneSpec = _f(kind="spec", spec=SceneSpec, required=True, doc="Geometry (required).")
    landmarks: LandmarkSpec = _f(kind="spec", spec=LandmarkSpec, doc="Landmarks.")
    camera: CameraSpec = _f(kind="spec", spec=CameraSpec, doc="Camera.")
    field: FieldSpec = _f(kind="spec", spec=FieldSpec, doc="Information field.")
    robot: RobotSpec = _f(kind="spec", spec=RobotSpec, doc="Robot body.")
    start: PoseSpec = _f(kind="spec", spec=PoseSpec, required=True, doc="Start pose (required).")
    goal: PoseSpec = _f(kind="spec", spec=PoseSpec, required=True, doc="Goal pose (required).")
    planner: PlannerSpec = _f(kind="spec", spec=PlannerSpec, doc="Planner.")
    objective: ObjectiveSpec = _f(kind="spec", spec=ObjectiveSpec, doc="Objective.")
    localization: LocalizationSpec = _f(kind="spec", spec=LocalizationSpec, doc="Localization evaluation.")
    trajectory: TrajectorySpec = _f(kind="spec", spec=TrajectorySpec, doc="Trajectory optimizer.")
    base_dir: str = dataclasses.field(default=".", compare=False,
                                      metadata={})  # folder of the YAML file (not a YAML key)

    def _check(self, path, raw):
        if self.field.max_range is not None and self.field.max_range <= self.camera.min_range:
            raise ScenarioError("field.max_range", f"must be > camera.min_range ({self.camera.min_range})")
        if self.field.kernel != "auto":
            try:
                metric_for_kernel(self.objective.metric, self.field.kernel)
            except ValueError as exc:
                raise ScenarioError("objective.metric", str(exc).split(": ", 1)[1] + " (or field.kernel: auto)") from None

    @property
    def field_kernel(self):
        """The field kernel to build: ``field.kernel``, or for ``auto`` the cheapest kernel that
        answers ``objective.metric`` (:func:`field.metrics.kernel_for_metric`)."""
        return kernel_for_metric(self.objective.metric) if self.field.kernel == "auto" else self.field.kernel

    @property
    def planner_seed(self):
        """The planner's seed: ``planner.seed`` or the top-level ``seed``."""
        return self.seed if self.planner.seed is None else self.planner.seed


# --------------------------------------------------------------------------- public functions
def scenario_from_dict(data, base_dir=".", check_world=True):
    """Validate a plain dict (parsed YAML) into a :class:`Scenario`.

    Parameters
    ----------
    data : dict
    base_dir : str
        Folder against which relative paths resolve.
    check_world : bool
        Also build the scene geometry and check that start and goal lie in the bounds and are
        collision-free (and that builtin parameters and the mesh file are valid).

    Raises
    ------
    ScenarioError
    """
    base_dir = os.path.abspath(os.fspath(base_dir))
    if not isinstance(data, dict):
        raise ScenarioError("", f"top level: expected a mapping, got {_type_name(data)}")
    for key in ("scene", "start", "goal"):
        if key in data and data[key] is None:
            raise ScenarioError(key, "must not be null")
    scenario = _parse_spec(Scenario, data, "", base_dir)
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


def parse_scenario(text, base_dir=".", check_world=True):
    """:class:`Scenario` from YAML text (see :func:`scenario_from_dict` and :func:`load_yaml`)."""
    return scenario_from_dict(load_yaml(text), base_dir, check_world)


def load_scenario(path, check_world=True):
    """Load and validate a scenario YAML file.

    Parameters
    ----------
    path : str or os.PathLike
    check_world : bool
        Build the scene and check start/goal (bounds, collisions); default True.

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
    return scenario_from_dict(data, os.path.dirname(os.path.abspath(path)), check_world)


def _dump_value(value, m, relative_to):
    if value is None:
        return None
    kind = m["kind"]
    if kind in ("path", "dir"):
        if relative_to is not None:
            rel = os.path.relpath(value, relative_to)
            return rel if not rel.startswith("..") else value
        return value
    if kind in ("vec3", "vec4", "mat4", "boxes", "mapping"):
        return _thaw(value)
    return value


def _spec_to_dict(obj, relative_to):
    out = {}
    for f in dataclasses.fields(obj):
        if not f.metadata:
            continue
        v = getattr(obj, f.name)
        out[f.name] = _spec_to_dict(v, relative_to) if f.metadata["kind"] == "spec" else _dump_value(v, f.metadata, relative_to)
    return out


def scenario_to_dict(scenario, relative_to=None):
    """Plain dict (YAML-ready: lists, dicts, scalars) of a :class:`Scenario`, every key present.

    Parameters
    ----------
    relative_to : str or None
        Write file paths relative to this folder when they lie inside it (else absolute).
    """
    return _spec_to_dict(scenario, None if relative_to is None else os.path.abspath(relative_to))


def dump_scenario(scenario, path):
    """Write a :class:`Scenario` to a YAML file (paths relative to the file's folder when inside),
    atomically (temporary file, then rename)."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    d = scenario_to_dict(scenario, relative_to=folder)
    atomic_write(path, yaml.safe_dump(d, sort_keys=False, default_flow_style=None))


def iter_schema(cls=Scenario, prefix=""):
    """Yield ``(dotted_key, metadata, default)`` for every YAML key of the schema (docs, tests)."""
    for f in dataclasses.fields(cls):
        if not f.metadata:
            continue
        key = f"{prefix}{f.name}"
        m = f.metadata
        if m["kind"] == "spec":
            yield key, m, None
            yield from iter_schema(m["spec"], key + ".")
        else:
            yield key, m, f.default
