"""The :class:`World` of a scenario: geometry, landmarks, collision and occlusion, and the
field / camera objects built from the scenario.

``build_world(scenario)`` is the one entry point the planner and the evaluation need; the
scene geometry is cached per scene spec (do not mutate ``world.mesh``).
"""

from __future__ import annotations

import logging
import math
import os
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from field.metrics import KERNELS as FIELD_KERNELS

from .builtin import BUILTIN_SCENES
from .collision import CollisionChecker
from .errors import ScenarioError
from .frozen import thaw
from .geometry import Box, assemble
from .landmarks import reject_inside, sample_landmarks
from .mesh_io import mesh_scene
from .occlusion import Occlusion
from .tolerances import MAX_SCENARIO_VOXELS

__all__ = [
    "World",
    "build_world",
    "build_scene",
    "build_field",
    "field_store_path",
    "tiled_field_of",
    "camera_visibility",
    "field_visibility",
    "field_max_range",
    "field_windows",
    "field_normals",
    "scenario_bounds",
    "make_collision_checker",
    "check_scenario_world",
    "LANDMARK_SOURCES",
    "CAMERA_MODELS",
    "FIELD_VISIBILITY_MODELS",
    "FieldVisibilityModel",
    "FIELD_KERNEL_CHOICES",
    "FIELD_ACCESS_CHOICES",
]

log = logging.getLogger(__name__)

_SCENE_CACHE = OrderedDict()
_SCENE_CACHE_SIZE = 8
#: Collision checkers of checked scenarios, each handed to one later :func:`build_world`
#: (scene spec, robot spec, bounds) -> (geometry, checker); never shared between two worlds.
_KEPT_CHECKERS = OrderedDict()
_KEPT_CHECKERS_SIZE = 4


@dataclass
class World:
    """Everything geometric a run needs, built from a scenario by :func:`build_world`.

    Attributes
    ----------
    scenario : Scenario
    geometry : SceneGeometry
    mesh : trimesh.Trimesh
        Whole scene, world frame, m.
    landmarks : (M, 3) float64, m, world frame
    landmark_faces : (M,) int64 or None
        Mesh face each sampled landmark lies on (None for landmarks read from a file).
    bounds : (2, 3) float64, m
        Planning and field bounds (``field.lower/upper``, else the scene's free interior).
    collision : CollisionChecker
    occlusion : Occlusion
        ``visible(positions (N, 3), landmarks (M, 3)) -> (N, M) bool``.
    solids : tuple of Box
        Solid obstacles of the inside test (axis-aligned except the Y corridor's rotated walls).
    textured : (F,) bool
        "textured" tag per mesh face.
    face_labels : (F,) object array of str
        Surface label per mesh face.
    camera_sigma : float, rad
        Bearing noise: ``pixel_noise / focal length``.
    n_rejected_landmarks : int
        File landmarks dropped because they lie inside a solid.
    """

    scenario: object
    geometry: object
    mesh: object
    landmarks: np.ndarray
    landmark_faces: object
    bounds: np.ndarray
    collision: CollisionChecker
    occlusion: Occlusion
    solids: tuple
    textured: np.ndarray
    face_labels: np.ndarray
    camera_sigma: float
    n_rejected_landmarks: int = 0
    source_normals: object = None  # (M, 3) normals of loaded landmarks (COLMAP tracks, PLY nx ny nz) or None
    colmap: object = None  # the scenes.colmap.ColmapModel of landmarks.source: colmap (before reject_inside)

    @property
    def landmark_normals(self):
        """(M, 3) float64 unit normals of the faces the landmarks were sampled on, else the
        loaded source's normals (COLMAP: from tracks; PLY: ``nx ny nz``), else None."""
        if self.landmark_faces is None:
            return self.source_normals
        n = np.asarray(self.mesh.face_normals, dtype=np.float64)[np.asarray(self.landmark_faces)]
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def visible(self, positions, landmarks=None):
        """(N, M) bool occlusion test of ``landmarks`` (default: the world's) from camera centres."""
        return self.occlusion.visible(positions, self.landmarks if landmarks is None else landmarks)


def _split_error(prefix, exc):
    """ScenarioError from a ``"name: reason"`` ValueError raised by a scene function."""
    msg = str(exc)
    head, sep, tail = msg.partition(": ")
    if sep and head and " " not in head:
        return ScenarioError(f"{prefix}.{head}", tail)
    return ScenarioError(prefix, msg)


def build_scene(scene_spec):
    """:class:`~scenes.geometry.SceneGeometry` of a :class:`~scenes.scenario.SceneSpec` (cached).

    Raises
    ------
    ScenarioError
        Bad builtin parameters (``scene.params.<name>``) or an unreadable mesh (``scene.mesh``).
    """
    key = scene_spec
    if scene_spec.mesh is not None:
        try:
            key = (scene_spec, os.path.getmtime(scene_spec.mesh))
        except OSError as exc:
            raise ScenarioError("scene.mesh", f"file not found: {exc}") from None
    if key in _SCENE_CACHE:
        _SCENE_CACHE.move_to_end(key)
        return _SCENE_CACHE[key]
    try:
        extra = [Box.from_bounds(lo, hi, "solid", True) for lo, hi in scene_spec.solids]
    except ValueError as exc:
        raise ScenarioError("scene.solids", str(exc)) from None
    if scene_spec.builtin is not None:
        fn = BUILTIN_SCENES[scene_spec.builtin]
        try:
            geometry = fn(**thaw(scene_spec.params))
        except (ValueError, TypeError) as exc:
            raise _split_error("scene.params", exc) from None
        if extra:
            geometry = assemble(geometry.name, list(geometry.solids) + extra, geometry.bounds)
    else:
        try:
            geometry = mesh_scene(scene_spec.mesh, scene_spec.scale, scene_spec.transform, extra)
        except FileNotFoundError as exc:
            raise ScenarioError("scene.mesh", str(exc)) from None
        except ValueError as exc:
            raise ScenarioError("scene.mesh", str(exc)) from None
    _SCENE_CACHE[key] = geometry
    while len(_SCENE_CACHE) > _SCENE_CACHE_SIZE:
        _SCENE_CACHE.popitem(last=False)
    return geometry


def scenario_bounds(scenario, geometry):
    """(2, 3) float64 planning/field bounds: ``field.lower/upper`` or the scene's bounds."""
    if scenario.field.lower is not None:
        return np.array([scenario.field.lower, scenario.field.upper], dtype=np.float64)
    return np.asarray(geometry.bounds, dtype=np.float64).copy()


def make_collision_checker(scenario, geometry, bounds):
    """:class:`CollisionChecker` of the scenario's robot in ``geometry`` within ``bounds``."""
    r = scenario.robot
    return CollisionChecker(
        geometry.mesh,
        geometry.solids,
        shape=r.shape,
        radius=r.radius,
        size=r.size,
        length=r.length,
        margin=r.margin,
        bounds=bounds,
        solids_cover_mesh=geometry.solids_cover_mesh,
        mesh_solids=geometry.mesh_solids,
    )


def check_scenario_world(scenario):
    """Checks that need the geometry: builtin parameters, mesh file, landmark density labels,
    field size, and start/goal inside the bounds, outside every solid (a solid box, a closed
    component of the scene mesh: ``start.position: [..] lies inside a solid of the scene
    mesh (...)``) and collision-free.

    The collision checker built for the check is kept for the next :func:`build_world` of the
    same scene, robot and bounds (taken once), so a scenario load and its world build the fcl
    model once.

    Returns
    -------
    geometry, bounds, checker

    Raises
    ------
    ScenarioError
    """
    return _check_world(scenario, take_kept=False)


def _take_kept_checker(key, geometry):
    entry = _KEPT_CHECKERS.pop(key, None)
    if entry is not None and entry[0] is geometry:
        return entry[1]
    return None


def _keep_checker(key, geometry, checker):
    _KEPT_CHECKERS[key] = (geometry, checker)
    while len(_KEPT_CHECKERS) > _KEPT_CHECKERS_SIZE:
        _KEPT_CHECKERS.popitem(last=False)


def _rounded(v):
    """A vector for messages: rounded to the micrometre (a float32 mesh's ``-0.1`` is printed
    ``-0.1``, not ``-0.10000000149011612``)."""
    return [round(float(x), 6) + 0.0 for x in np.asarray(v, dtype=np.float64).reshape(-1)]


def _check_world(scenario, take_kept, check_poses=True):
    geometry = build_scene(scenario.scene)
    bounds = scenario_bounds(scenario, geometry)
    extent = bounds[1] - bounds[0]
    n_vox = float(np.prod(np.maximum(np.ceil(extent / scenario.field.voxel_size - 1e-9), 1)))
    if n_vox > MAX_SCENARIO_VOXELS:
        raise ScenarioError("field.voxel_size", f"gives {n_vox:.3g} voxels over the bounds, more than {MAX_SCENARIO_VOXELS}")
    if scenario.field.path is None:  # a tiled field checks its dense sub-field when it is read
        check_field_budget(scenario, int(n_vox))
    lm = scenario.landmarks
    if lm.source == "surface":
        if lm.density is not None:
            for label in lm.density:
                if label not in geometry.labels:
                    raise ScenarioError(f"landmarks.density.{label}",
                                        f"unknown surface label; the scene has {list(geometry.labels)}")
        if lm.textured_only and not np.any(geometry.textured):
            raise ScenarioError("landmarks.textured_only", "the scene has no textured surface")
    checker_key = (scenario.scene, scenario.robot, bounds.tobytes())
    checker = _take_kept_checker(checker_key, geometry) if take_kept else None
    if checker is None:
        checker = make_collision_checker(scenario, geometry, bounds)
    for key in ("start", "goal") if check_poses else ():
        pose = getattr(scenario, key)
        p = np.asarray(pose.position, dtype=np.float64)
        if not checker.in_bounds(p)[0]:
            raise ScenarioError(f"{key}.position",
                                f"outside the bounds {_rounded(bounds[0])} .. {_rounded(bounds[1])}, got {list(pose.position)}")
        if checker.inside_mesh_solid(p)[0]:
            ms = checker.mesh_solids
            k = ms.component_of(p)
            lo, hi = ms.component_bounds[k]
            shell = np.all(lo <= bounds[0] + 1e-9) and np.all(hi >= bounds[1] - 1e-9)
            hint = ("; it encloses the whole planning box: a room's closed shell must have its normals facing "
                    "inwards (or be left open)") if shell else ""  # fmt: skip
            raise ScenarioError(f"{key}.position", f"{list(pose.position)} lies inside a solid of the scene mesh "
                                f"({ms.describe(k)}){hint}")
        if checker.inside_solid(p)[0]:
            raise ScenarioError(f"{key}.position", f"inside a solid obstacle, got {list(pose.position)}")
        if not checker.is_valid(p, pose.rotation()):
            c = checker.clearance(p)
            raise ScenarioError(
                f"{key}.position",
                f"in collision with the scene at {list(pose.position)} (clearance {c:.3g} m; robot "
                f"{scenario.robot.shape} with margin {scenario.robot.margin} m)",
            )
    if not take_kept:
        _keep_checker(checker_key, geometry, checker)
    return geometry, bounds, checker


def field_basis_size(scenario):
    """Numbers per voxel and basis function count of the scenario's field visibility:
    10 for the quadratic, ``(L + 1)^2`` for a harmonic of degree ``L``."""
    v = scenario.field.visibility
    return FIELD_VISIBILITY_MODELS[v.model].basis_size(v)


def check_field_budget(scenario, n_voxels):
    """Refuse a field whose storage (kernel, visibility degree, float64) exceeds
    ``field.limits.MAX_FIELD_BYTES``, before anything is allocated; names the keys."""
    from field.limits import check_field_size

    try:
        check_field_size(n_voxels, field_basis_size(scenario), scenario.field_kernel, 8)
    except ValueError as exc:
        detail = str(exc).split(": ", 1)[-1]
        keys = "field.kernel" if scenario.field_kernel == "info" else ""
        if scenario.field.visibility.model == "harmonic":
            keys += (", " if keys else "") + "field.visibility.degree"
        raise ScenarioError("field.voxel_size", detail + (f" (with {keys})" if keys else "")) from None


def _surface_landmarks(scenario, geometry):
    """Landmarks sampled on the scene's surfaces: ``(points, faces, None, None, 0)``."""
    lm = scenario.landmarks
    points, faces = sample_landmarks(
        geometry, lm.count, seed=np.random.default_rng(scenario.seed), min_spacing=lm.min_spacing,
        textured_only=lm.textured_only, density=None if lm.density is None else dict(lm.density),
    )
    return points, faces, None, None, 0


def _loaded_landmarks(scenario, geometry):
    """Landmarks of a file or a COLMAP model (:mod:`scenes.landmark_sources`), those inside
    solids dropped: ``(points, None, normals or None, model or None, n_rejected)``."""
    from .landmark_sources import load_spec_landmarks

    lm = scenario.landmarks
    raw, normals, model = load_spec_landmarks(lm)
    where = lm.file if lm.source == "file" else f"the COLMAP model {lm.path}"
    points, keep = reject_inside(raw, geometry.solids, what=f"landmarks from {where}")
    normals = None if normals is None else normals[keep]
    return points, None, normals, model, int((~keep).sum())


#: Landmark sources by the scenario's ``landmarks.source``: ``builder(scenario, geometry) ->
#: (points (M, 3), faces (M,) or None, normals (M, 3) or None, COLMAP model or None, n_rejected)``.
LANDMARK_SOURCES = {"surface": _surface_landmarks, "file": _loaded_landmarks, "colmap": _loaded_landmarks}


def build_world(scenario, check_poses=True):
    """:class:`World` of a :class:`~scenes.scenario.Scenario`.

    Surface landmarks are sampled with ``numpy.random.default_rng(scenario.seed)`` inside the
    scene's free interior; file landmarks inside solids are dropped with a warning.
    ``check_poses=False`` leaves start and goal unchecked (readers that use neither, such as
    ``python -m planner build-field``).

    Raises
    ------
    ScenarioError
    """
    geometry, bounds, checker = _check_world(scenario, take_kept=True, check_poses=check_poses)
    try:
        points, faces, normals, model, n_rejected = LANDMARK_SOURCES[scenario.landmarks.source](scenario, geometry)
    except (OSError, ValueError) as exc:
        raise ScenarioError("landmarks", str(exc)) from None
    if len(points) == 0:
        raise ScenarioError("landmarks", "no landmark left (all rejected)")
    log.info("world %s: %d landmarks, %d faces, %d solids", scenario.name, len(points), len(geometry.mesh.faces),
             len(geometry.solids))
    return World(
        scenario=scenario,
        geometry=geometry,
        mesh=geometry.mesh,
        landmarks=points,
        landmark_faces=faces,
        bounds=bounds,
        collision=checker,
        occlusion=Occlusion(geometry.mesh),
        solids=geometry.solids,
        textured=geometry.textured,
        face_labels=geometry.face_labels,
        camera_sigma=float(scenario.camera.sigma()),
        n_rejected_landmarks=n_rejected,
        source_normals=normals,
        colmap=model,
    )


def _cone_camera(c):
    from field import ConeVisibility

    return ConeVisibility(half_fov=math.radians(c.half_fov_deg), min_range=c.min_range, max_range=c.max_range)


def _pinhole_camera(c):
    from field import PinholeCamera

    return PinholeCamera(c.fx, c.fy, c.cx, c.cy, c.width, c.height, min_range=c.min_range, max_range=c.max_range)


#: Exact visibility models by the scenario's ``camera.model``: ``builder(CameraSpec) -> visibility``.
CAMERA_MODELS = {"cone": _cone_camera, "pinhole": _pinhole_camera}


def camera_visibility(scenario):
    """The exact visibility model of the scenario's camera (:data:`CAMERA_MODELS`):
    ``field.ConeVisibility`` or ``field.PinholeCamera`` (with ``camera.min_range`` /
    ``camera.max_range``)."""
    return CAMERA_MODELS[scenario.camera.model](scenario.camera)


@dataclass(frozen=True)
class FieldVisibilityModel:
    """A smooth visibility model of the field: ``build(spec, half_fov rad) -> visibility`` and
    ``basis_size(spec)``, the number of basis functions (numbers per voxel of a scalar kernel)."""

    build: object
    basis_size: object


def _quadratic_visibility(v, half_fov):
    from field import QuadraticVisibility

    return QuadraticVisibility.from_fov(half_fov=half_fov, boundary_value=v.boundary_value,
                                        boundary_to_center_ratio=v.boundary_to_center_ratio,
                                        nonnegative=v.nonnegative)


def _harmonic_visibility(v, half_fov):
    from field import HarmonicVisibility

    return HarmonicVisibility.fit_cone(half_fov=half_fov, degree=v.degree, nonnegative=v.nonnegative)


#: The field's smooth visibility models by ``field.visibility.model``.
FIELD_VISIBILITY_MODELS = {
    "quadratic": FieldVisibilityModel(_quadratic_visibility, lambda v: 10),
    "harmonic": FieldVisibilityModel(_harmonic_visibility, lambda v: (int(v.degree) + 1) ** 2),
}

#: ``field.kernel``: ``auto`` (the cheapest kernel answering the scenario's metric,
#: :attr:`scenes.Scenario.field_kernel`) or a kernel of :data:`field.metrics.KERNELS`.
FIELD_KERNEL_CHOICES = ("auto", *FIELD_KERNELS)

#: ``field.access``: how planning reads a tiled store (:func:`tiled_field_of`): ``auto`` (dense
#: when the dense field over the planning box fits ``field.limits.MAX_FIELD_BYTES``, else blocks),
#: ``dense`` (a dense ``InformationField`` over the box) or ``blocks`` (a
#: :class:`scenes.tiled_box.TiledBox`: every query through the store's block cache).
FIELD_ACCESS_CHOICES = ("auto", "dense", "blocks")


def field_visibility(scenario):
    """The field's smooth visibility (:data:`FIELD_VISIBILITY_MODELS`):
    ``field.QuadraticVisibility.from_fov`` or ``field.HarmonicVisibility.fit_cone`` for the
    camera's half field of view, fitted under ``v >= 0`` (with its certificate) when
    ``field.visibility.nonnegative``."""
    v = scenario.field.visibility
    half_fov = scenario.camera.half_fov()
    try:
        return FIELD_VISIBILITY_MODELS[v.model].build(v, half_fov)
    except ValueError as exc:
        raise _split_error("field.visibility", exc) from None


def field_max_range(scenario, windows=None):
    """Range cut-off (m) of the field: ``field.max_range``, else with matchable ``windows`` their
    reach (the windows replace ``camera.max_range``), else ``camera.max_range`` (None = none)."""
    if scenario.field.max_range is not None:
        return scenario.field.max_range
    if windows is not None:
        return windows.reach
    return scenario.camera.max_range


def field_normals(scenario, world):
    """The landmark normals the field (and a point-cloud objective) culls back faces with:
    :attr:`World.landmark_normals` when ``field.cull_backfaces``, else None.

    Raises
    ------
    ScenarioError
        ``field.cull_backfaces`` with landmarks that have no normals (a text, ``.npy`` or LAS
        file, a PLY without ``nx ny nz``).
    """
    if not scenario.field.cull_backfaces:
        return None
    normals = world.landmark_normals
    if normals is None:
        raise ScenarioError("field.cull_backfaces", "needs landmark normals: landmarks sampled from the scene, a "
                            "COLMAP model (normals from tracks) or a PLY file with nx ny nz; "
                            "landmarks from this file have no surface normals")  # fmt: skip
    return normals


def build_field(scenario, world):
    """``field.InformationField`` of the world's landmarks over ``world.bounds``.

    Uses ``field.voxel_size``, ``Scenario.field_kernel`` (``field.kernel``, ``auto`` resolved), ``field.perturbation``, :func:`field_visibility`, ``sigma =
    world.camera_sigma``, ``camera.min_range``, :func:`field_max_range`,
    :func:`field_normals` and ``field.occlusion`` (:func:`field_occluder`).
    """
    from field import InformationField

    if scenario.field.path is not None:
        return tiled_field_of(scenario, world)
    windows = field_windows(scenario, world)
    return InformationField.build(
        world.landmarks,
        normals=field_normals(scenario, world),
        lower=world.bounds[0],
        upper=world.bounds[1],
        voxel_size=scenario.field.voxel_size,
        visibility=field_visibility(scenario),
        kernel=scenario.field_kernel,
        sigma=world.camera_sigma,
        min_range=scenario.camera.min_range,
        max_range=field_max_range(scenario, windows),
        perturbation=scenario.field.perturbation,
        occluder=field_occluder(scenario, world),
        windows=windows,
    )


def field_windows(scenario, world):
    """The matchable windows of ``landmarks.matchable`` (:func:`scenes.landmarks_matchable.landmark_windows`), or None."""
    from .landmarks_matchable import landmark_windows

    return landmark_windows(scenario, world)


def field_occluder(scenario, world):
    """The line of sight for ``field.occlusion`` (``world.occlusion.line_of_sight()``, a picklable
    :class:`scenes.occlusion.RayOccluder`: rays through the world's mesh, the occlusion tolerance of
    :mod:`scenes.occlusion`; in this process it casts through ``world.occlusion``), or None."""
    if not scenario.field.occlusion:
        return None
    return world.occlusion.line_of_sight()


def field_store_path(scenario):
    """The scenario's ``field.path`` resolved against the YAML file's folder (or None)."""
    import os

    if scenario.field.path is None:
        return None
    p = os.path.expanduser(scenario.field.path)
    return os.path.normpath(p if os.path.isabs(p) else os.path.join(scenario.base_dir, p))


def tiled_field_of(scenario, world):
    """The field over ``world.bounds`` read from the tiled store ``field.path``, as ``field.access`` says.

    - ``dense``: a dense ``InformationField`` over the voxels covering the planning box, assembled
      from the blocks (``TiledField.subfield``; refused, naming ``field.lower/upper``, beyond
      ``field.limits.MAX_FIELD_BYTES``); the planner's fused edge kernels use it.
    - ``blocks``: a :class:`scenes.tiled_box.TiledBox` over the same voxels: the objective, the
      validity floor, the path's evaluation and the trajectory cost query the store block by
      block through its cache (``FISHER_TILED_CACHE_BYTES``, :data:`field.tiled.DEFAULT_CACHE_BYTES`),
      no dense array of the box is built; the same values to rounding.
    - ``auto`` (default): ``dense`` when it fits the budget, else ``blocks`` (logged at INFO).

    The store's kernel must answer ``Scenario.field_metric`` (``objective.metric`` of a planner's
    scenario). The store must have been built for this scenario's world-side inputs (recorded in the store,
    :func:`field.tiled.field_inputs`): the same landmarks (count, then positions and normals),
    ``field.voxel_size``, kernel, visibility, camera sigma, ``camera.min_range``, field range,
    ``field.cull_backfaces``, ``field.perturbation`` and ``field.occlusion``; the planning box must lie inside its
    bounds. Otherwise a ``ScenarioError`` names ``field.path`` and the first differing input
    (``field.path: map.zarr was built for 800 landmarks, the scenario has 400``). To rebuild
    the store for the scenario, run ``python -m planner build-field SCENARIO --overwrite``.
    """
    from field import open_tiled
    from field.limits import check_field_size
    from field.metrics import metric_for_kernel
    from field.tiled import describe_input, field_inputs

    from .tiled_box import TiledBox

    path = field_store_path(scenario)
    try:
        tiled = open_tiled(path)
    except ImportError as exc:
        raise ScenarioError("field.path", str(exc)) from None
    except ValueError as exc:
        raise ScenarioError("field.path", str(exc)) from None
    try:
        metric_for_kernel(scenario.field_metric, tiled.kernel)
    except ValueError as exc:
        raise ScenarioError("field.path", f"{path}: {str(exc).split(': ', 1)[-1]}") from None
    lo, hi = world.bounds
    normals, visibility = field_normals(scenario, world), field_visibility(scenario)
    try:
        inputs = field_inputs(world.landmarks, lo, hi, scenario.field.voxel_size, visibility,
                              kernel=scenario.field_kernel, sigma=world.camera_sigma,
                              min_range=scenario.camera.min_range, max_range=field_max_range(scenario),
                              normals=normals, perturbation=scenario.field.perturbation,
                              occlusion=scenario.field.occlusion)
    except ValueError as exc:
        raise ScenarioError("field.path", str(exc)) from None
    diffs = tiled.input_differences(inputs)
    if diffs:
        key, built, given = diffs[0]
        raise ScenarioError("field.path", f"{path} was built for {describe_input(key, built)}, the scenario has "
                            f"{describe_input(key, given)}; rebuild it for this scenario: python -m planner "
                            "build-field SCENARIO --overwrite")  # fmt: skip
    if np.any(lo < tiled.lower - 1e-9) or np.any(hi > tiled.upper + 1e-9):
        raise ScenarioError("field.lower", f"the planning box {_rounded(lo)} .. {_rounded(hi)} is not inside the tiled "
                            f"field {path} ({_rounded(tiled.lower)} .. {_rounded(tiled.upper)})")  # fmt: skip
    access = scenario.field.access
    box_lo, box_hi = _voxel_box(tiled, lo, hi)
    n = int(np.prod([box_hi[a] - box_lo[a] for a in range(3)]))
    if access == "auto":
        try:
            check_field_size(n, tiled.visibility.n_basis, tiled.kernel, tiled.dtype.itemsize)
            access = "dense"
        except ValueError as exc:
            log.info("field.access auto: blocks (the dense field over the planning box does not fit: %s)",
                     str(exc).split(": ", 1)[-1])
            access = "blocks"
        else:
            log.info("field.access auto: dense (%d voxels over the planning box fit field.limits.MAX_FIELD_BYTES)", n)
    if access == "blocks":
        box = TiledBox(tiled, box_lo, box_hi)
        log.info("field.access blocks: %d voxels of %s read block by block (cache budget %d B)", n, path,
                 tiled.cache_bytes)
        return box
    try:
        return tiled.subfield(lo, hi, name="field.lower/upper")
    except ValueError as exc:
        raise ScenarioError("field.lower", f"{exc}; or plan on the blocks: field.access: blocks") from None


def _voxel_box(tiled, lower, upper):
    """Voxel index box ``[lo, hi)`` of ``tiled``'s grid covering ``[lower, upper]``: the voxels
    ``TiledField.subfield(lower, upper)`` assembles (the same rounding)."""
    lo = [int(min(max(math.floor((lower[a] - tiled.lower[a]) / tiled.voxel_size), 0), tiled.shape[a] - 1))
          for a in range(3)]  # fmt: skip
    hi = [int(min(max(math.ceil((upper[a] - tiled.lower[a]) / tiled.voxel_size - 1e-9), lo[a] + 1), tiled.shape[a]))
          for a in range(3)]  # fmt: skip
    return lo, hi
