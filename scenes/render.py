"""Grayscale images of a scene by ray casting: a seeded solid texture on textured faces, Lambert
shading, exact occlusion (one primary ray per pixel centre through Embree, or trimesh's numpy
engine without ``embreex``).

Frames, units and the pixel convention
--------------------------------------
* Poses are camera-to-world: ``x_world = R_world_cam @ x_cam + t_world_cam`` (``t_world_cam`` is
  the camera centre, m). Camera axes as in COLMAP / OpenCV: x right, y down, z forward.
* Intrinsics are pinhole ``fx, fy, cx, cy`` (px) and ``width, height`` (px); a camera point
  ``(x, y, z)`` projects to the continuous image point ``u = fx x / z + cx``, ``v = fy y / z + cy``
  (``field.PinholeCamera``, ``pycolmap.Camera.img_from_cam``).
* **Pixel ``[row j, column i]`` of an image covers ``[i, i + 1) x [j, j + 1)`` in ``(u, v)``; its
  centre, where its ray is cast, is ``(i + 0.5, j + 0.5)``**: COLMAP's convention (the centre of
  the top-left pixel is ``(0.5, 0.5)``; SIFT keypoints from pycolmap are in the same
  coordinates). A point projecting to ``(u, v)`` lies in pixel ``[floor(v), floor(u)]``, within
  0.5 px of its centre on each axis; the image spans ``0 <= u < width``, ``0 <= v < height``,
  exactly the image rectangle of ``field.PinholeCamera``.

Shading
-------
Textured faces (``SceneGeometry.textured``; every face of a loaded mesh) carry a solid texture
fixed to the surface: multi-octave 3D gradient (Perlin) noise of the world hit point, each octave
with its own seeded rotation and offset (no lattice artefacts on axis-aligned walls, no period),
octave wavelengths ``TEXTURE_WAVELENGTHS`` m. With ``antialias`` the octaves whose wavelength
covers fewer than ``TEXTURE_MIN_PIXELS_PER_WAVELENGTH`` pixels at the hit (distance and incidence)
fade out instead of aliasing, and the sum is renormalized, so distant walls keep their contrast.
The albedo is ``0.5 + 0.5 tanh(TEXTURE_GAIN * noise)``. Untextured faces have the flat albedo
``FLAT_ALBEDO``. Every surface is lit by a fixed world directional light (two-sided Lambert,
``ambient + (1 - ambient) |n . l|``), so a surface point has the same intensity from every view
(up to the anti-aliasing fade). Background (no hit) is 0. Deterministic: the same scene, poses,
intrinsics and seed give the same bytes.

The texture is part of a map's identity: a COLMAP model reconstructed from these images (the
``colmap_room`` / ``colmap_warehouse`` examples, :mod:`scenes.reconstruction`) holds descriptors
of this texture, and a localizer that renders new views must render the same one (same seed,
same constants and hash). Changing the texture's code or constants invalidates those maps:
regenerate them with ``python -m scenes.reconstruction``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import trimesh
from numba import njit, prange

from .geometry import SceneGeometry, points_in_boxes
from .occlusion import make_intersector
from .tolerances import INSIDE_TOL, ORTHONORMAL_TOL, RENDER_MAX_PIXELS, RENDER_MAX_SIDE

__all__ = ["Intrinsics", "Renderer", "render_images", "pixel_rays", "poses_from_cam_from_world",
           "solid_texture", "TEXTURE_WAVELENGTHS"]  # fmt: skip

log = logging.getLogger(__name__)

#: Octave wavelengths (m) of the solid texture, finest first.
TEXTURE_WAVELENGTHS = (0.015, 0.03, 0.06, 0.12, 0.24, 0.48, 0.96)
#: Octave amplitude ~ wavelength ** TEXTURE_ROUGHNESS (0: white-ish, 1: mostly coarse).
TEXTURE_ROUGHNESS = 0.25
#: Contrast of the albedo ``0.5 + 0.5 tanh(gain * noise)`` (noise ~ unit variance).
TEXTURE_GAIN = 1.0
#: An octave is fully present when its wavelength spans at least this many pixels at the hit,
#: absent below half of it (linear fade between), with ``antialias``.
TEXTURE_MIN_PIXELS_PER_WAVELENGTH = 4.0
#: Albedo of untextured faces.
FLAT_ALBEDO = 0.6
#: Direction towards the light (world frame; normalized), and the ambient share of the shading.
LIGHT_DIRECTION = (0.45, 0.3, 0.84)
AMBIENT = 0.35
#: Standard deviation of one octave of the gradient noise (measured), to normalize the sum.
_OCTAVE_STD = 0.27


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics: ``fx, fy`` (px, > 0), ``cx, cy`` (px), ``width, height`` (px, ints > 0)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self):
        for k in ("fx", "fy", "cx", "cy"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
                raise ValueError(f"camera.{k}: expected a finite number (px), got {v!r}")
            object.__setattr__(self, k, float(v))
        for k in ("fx", "fy"):
            if getattr(self, k) <= 0:
                raise ValueError(f"camera.{k}: must be > 0 px, got {getattr(self, k)!r}")
        for k in ("width", "height"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 < v <= RENDER_MAX_SIDE:
                raise ValueError(f"camera.{k}: expected an integer in [1, {RENDER_MAX_SIDE}] px, got {v!r}")
            object.__setattr__(self, k, int(v))

    @classmethod
    def of(cls, camera):
        """:class:`Intrinsics` of an :class:`Intrinsics`, a mapping with the six keys (a
        survey's ``intrinsics``, ``ColmapCamera.pinhole()``) or an object with the six attributes
        (``field.PinholeCamera``, a pinhole scenario ``camera``)."""
        if isinstance(camera, cls):
            return camera
        keys = ("fx", "fy", "cx", "cy", "width", "height")
        if isinstance(camera, dict):
            missing = [k for k in keys if k not in camera]
            get = camera.get
        else:
            missing = [k for k in keys if getattr(camera, k, None) is None]
            get = lambda k: getattr(camera, k)  # noqa: E731
        if missing:
            raise ValueError(f"camera: expected pinhole intrinsics fx, fy, cx, cy, width, height; missing {missing}")
        return cls(*(get(k) for k in keys))

    def matrix(self):
        """(3, 3) float64 calibration matrix ``K``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def pixel_rays(camera):
    """Unit ray directions of every pixel centre in the camera frame: (H, W, 3) float64.

    Pixel ``[j, i]``'s centre is ``(u, v) = (i + 0.5, j + 0.5)`` (see the module docstring).
    """
    K = Intrinsics.of(camera)
    u = (np.arange(K.width, dtype=np.float64) + 0.5 - K.cx) / K.fx
    v = (np.arange(K.height, dtype=np.float64) + 0.5 - K.cy) / K.fy
    d = np.empty((K.height, K.width, 3))
    d[..., 0] = u[None, :]
    d[..., 1] = v[:, None]
    d[..., 2] = 1.0
    return d / np.linalg.norm(d, axis=2, keepdims=True)


def poses_from_cam_from_world(cam_from_world):
    """``(R_world_cam (N, 3, 3), t_world_cam (N, 3))`` of world-to-camera poses ``(N, 3, 4)``
    ``[R | t]`` (``x_cam = R x_world + t``, as :class:`scenes.survey.Survey` and COLMAP store them)."""
    P = np.asarray(cam_from_world, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (3, 4):
        raise ValueError(f"cam_from_world: expected shape (N, 3, 4), got {P.shape}")
    R = P[:, :, :3].transpose(0, 2, 1)
    return R.copy(), -np.einsum("nij,nj->ni", R, P[:, :, 3])


# -- the solid texture (numba) -------------------------------------------------------------------

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_PX = np.uint64(0x9E3779B97F4A7C15)
_PY = np.uint64(0xC2B2AE3D27D4EB4F)
_PZ = np.uint64(0x165667B19E3779F9)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_LOW32 = 0xFFFFFFFF
_TWELVE = np.uint64(12)
# the 12 edge directions of improved Perlin noise
_GRADIENTS = np.array([[1, 1, 0], [-1, 1, 0], [1, -1, 0], [-1, -1, 0], [1, 0, 1], [-1, 0, 1], [1, 0, -1],
                       [-1, 0, -1], [0, 1, 1], [0, -1, 1], [0, 1, -1], [0, -1, -1]], dtype=np.float64)  # fmt: skip


@njit(cache=True, inline="always")
def _corner(ix, iy, iz, key, fx, fy, fz):
    """Gradient of lattice corner ``(ix, iy, iz)`` (hashed with ``key``) dotted with the offset."""
    h = key ^ (np.uint64(ix & _LOW32) * _PX) ^ (np.uint64(iy & _LOW32) * _PY) ^ (np.uint64(iz & _LOW32) * _PZ)
    h = (h ^ (h >> _S30)) * _M1
    h = (h ^ (h >> _S27)) * _M2
    h = h ^ (h >> _S31)
    g = int(h % _TWELVE)
    return _GRADIENTS[g, 0] * fx + _GRADIENTS[g, 1] * fy + _GRADIENTS[g, 2] * fz


@njit(cache=True, inline="always")
def _fade(t):
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


@njit(cache=True, inline="always")
def _perlin(x, y, z, key):
    """3D gradient noise at ``(x, y, z)`` (lattice units), about ``[-1, 1]``."""
    x0 = math.floor(x)
    y0 = math.floor(y)
    z0 = math.floor(z)
    fx, fy, fz = x - x0, y - y0, z - z0
    ix, iy, iz = int(x0), int(y0), int(z0)
    u, v, w = _fade(fx), _fade(fy), _fade(fz)
    a0 = _corner(ix, iy, iz, key, fx, fy, fz)
    a1 = _corner(ix + 1, iy, iz, key, fx - 1.0, fy, fz)
    b0 = _corner(ix, iy + 1, iz, key, fx, fy - 1.0, fz)
    b1 = _corner(ix + 1, iy + 1, iz, key, fx - 1.0, fy - 1.0, fz)
    c0 = _corner(ix, iy, iz + 1, key, fx, fy, fz - 1.0)
    c1 = _corner(ix + 1, iy, iz + 1, key, fx - 1.0, fy, fz - 1.0)
    d0 = _corner(ix, iy + 1, iz + 1, key, fx, fy - 1.0, fz - 1.0)
    d1 = _corner(ix + 1, iy + 1, iz + 1, key, fx - 1.0, fy - 1.0, fz - 1.0)
    ab = (a0 + u * (a1 - a0)) * (1.0 - v) + (b0 + u * (b1 - b0)) * v
    cd = (c0 + u * (c1 - c0)) * (1.0 - v) + (d0 + u * (d1 - d0)) * v
    return ab * (1.0 - w) + cd * w


@njit(cache=True)
def _texture_at(x, y, z, footprint, rotations, offsets, wavelengths, amplitudes, keys, n_oct):
    """Normalized multi-octave noise at one point ``(x, y, z)`` (m), about unit variance.

    Octave ``o``: ``perlin(rotations[o] @ p / wavelengths[o] + offsets[o], keys[o])`` weighted by
    ``amplitudes[o]`` times its anti-aliasing weight ``clip(2 r / TEXTURE_MIN_PIXELS_PER_WAVELENGTH
    - 1, 0, 1)`` with ``r = wavelengths[o] / footprint`` (the wavelength in pixels; ``footprint``
    in m per pixel, 0 disables the fade). The sum is divided by ``_OCTAVE_STD * sqrt(sum of the
    squared weights)``.
    """
    acc = 0.0
    wsum = 0.0
    for o in range(n_oct):
        w = amplitudes[o]
        if footprint > 0.0:
            f = 2.0 * wavelengths[o] / (footprint * TEXTURE_MIN_PIXELS_PER_WAVELENGTH) - 1.0
            if f <= 0.0:
                continue
            if f < 1.0:
                w *= f
        s = 1.0 / wavelengths[o]
        qx = (rotations[o, 0, 0] * x + rotations[o, 0, 1] * y + rotations[o, 0, 2] * z) * s + offsets[o, 0]
        qy = (rotations[o, 1, 0] * x + rotations[o, 1, 1] * y + rotations[o, 1, 2] * z) * s + offsets[o, 1]
        qz = (rotations[o, 2, 0] * x + rotations[o, 2, 1] * y + rotations[o, 2, 2] * z) * s + offsets[o, 2]
        acc += w * _perlin(qx, qy, qz, keys[o])
        wsum += w * w
    return acc / (_OCTAVE_STD * math.sqrt(wsum)) if wsum > 0.0 else 0.0


@njit(cache=True, parallel=True)
def _texture_points(points, footprint, rotations, offsets, wavelengths, amplitudes, keys, out):
    for p in prange(points.shape[0]):
        out[p] = _texture_at(points[p, 0], points[p, 1], points[p, 2], footprint[p], rotations, offsets, wavelengths,
                             amplitudes, keys, wavelengths.shape[0])  # fmt: skip


def solid_texture(points, seed=0, footprint=None):
    """The solid texture's noise (about unit variance) at world points ``(P, 3)`` m: ``(P,)``
    float64; ``footprint`` (P,) m per pixel for the anti-aliasing fade (None: no fade). The
    albedo of a textured face is ``0.5 + 0.5 tanh(TEXTURE_GAIN * noise)``."""
    p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    fp = np.zeros(len(p)) if footprint is None else np.ascontiguousarray(footprint, dtype=np.float64).reshape(len(p))
    tex = _texture_params(_seed(seed))
    out = np.empty(len(p))
    _texture_points(p, fp, tex.rotations, tex.offsets, tex.wavelengths, tex.amplitudes, tex.keys, out)
    return out


@dataclass(frozen=True)
class _Texture:
    rotations: np.ndarray  # (O, 3, 3)
    offsets: np.ndarray  # (O, 3)
    wavelengths: np.ndarray  # (O,)
    amplitudes: np.ndarray  # (O,)
    keys: np.ndarray  # (O,) uint64
    gain: float


def _texture_params(seed):
    rng = np.random.default_rng([int(seed), 0x7E47])
    lam = np.asarray(TEXTURE_WAVELENGTHS, dtype=np.float64)
    q, r = np.linalg.qr(rng.normal(size=(len(lam), 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1.0
    return _Texture(rotations=np.ascontiguousarray(q), offsets=rng.uniform(0.0, 1000.0, (len(lam), 3)),
                    wavelengths=lam, amplitudes=(lam / lam[0]) ** TEXTURE_ROUGHNESS,
                    keys=rng.integers(0, 2**63, len(lam), dtype=np.uint64), gain=float(TEXTURE_GAIN))  # fmt: skip


def _seed(seed):
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected an int >= 0, got {seed!r}")
    return int(seed)


# -- the renderer -------------------------------------------------------------------------------


class Renderer:
    """Ray-casting renderer of one scene (the Embree scene is built once, reused for every batch).

    Parameters
    ----------
    scene : ``scenes.world.World``, :class:`~scenes.geometry.SceneGeometry` or ``trimesh.Trimesh``
        World frame, m. A World or SceneGeometry gives the faces' "textured" tags and the solid
        boxes (a camera centre inside one is refused); a bare mesh is all textured, no solids.
    textured : (F,) bool or None
        Overrides the scene's "textured" tags.
    engine : "auto" | "embree" | "triangle"
        Ray engine (:func:`scenes.occlusion.make_intersector`).
    """

    def __init__(self, scene, textured=None, engine="auto"):
        if isinstance(scene, trimesh.Trimesh):
            mesh, tags, solids = scene, np.ones(len(scene.faces), dtype=bool), ()
        elif isinstance(scene, SceneGeometry) or hasattr(scene, "geometry"):
            geometry = scene if isinstance(scene, SceneGeometry) else scene.geometry
            mesh, tags, solids = geometry.mesh, np.asarray(geometry.textured, dtype=bool), tuple(geometry.solids)
        else:
            raise ValueError(f"scene: expected a World, SceneGeometry or trimesh.Trimesh, got {type(scene).__name__}")
        if len(mesh.faces) == 0:
            raise ValueError("scene: the mesh has no faces")
        if textured is not None:
            tags = np.asarray(textured)
            if tags.shape != (len(mesh.faces),) or tags.dtype != bool:
                raise ValueError(f"textured: expected ({len(mesh.faces)},) bool, got {tags.dtype} {tags.shape}")
        self.mesh = mesh
        self.textured = tags.copy()
        self.solids = solids
        self.intersector = make_intersector(mesh, engine)
        self.engine = (
            "triangle" if isinstance(self.intersector, trimesh.ray.ray_triangle.RayMeshIntersector) else "embree"
        )
        tri = np.asarray(mesh.triangles, dtype=np.float64)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        self._normals = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)  # (F, 3) unit (0 if degenerate)
        self._plane_d = np.einsum("ij,ij->i", self._normals, tri[:, 0])  # n . x = d on face f
        light = np.asarray(LIGHT_DIRECTION, dtype=np.float64)
        self._lambert = AMBIENT + (1.0 - AMBIENT) * np.abs(self._normals @ (light / np.linalg.norm(light)))

    # validation ---------------------------------------------------------------------------------

    def check_poses(self, R_world_cam, t_world_cam):
        """Validated ``(R (N, 3, 3), t (N, 3))`` float64; ``ValueError`` naming the argument and the
        pose index for a wrong shape, a non-finite value, a matrix that is not a rotation, or a
        camera centre inside a solid of the scene."""
        R = _float_array("R_world_cam", R_world_cam)
        t = _float_array("t_world_cam", t_world_cam)
        if R.ndim != 3 or R.shape[1:] != (3, 3):
            raise ValueError(f"R_world_cam: expected shape (N, 3, 3), got {R.shape}")
        if t.ndim != 2 or t.shape[1] != 3:
            raise ValueError(f"t_world_cam: expected shape (N, 3), got {t.shape}")
        if len(R) != len(t):
            raise ValueError(f"t_world_cam: {len(t)} positions for {len(R)} rotations in R_world_cam")
        for name, a in (("R_world_cam", R), ("t_world_cam", t)):
            bad = ~np.isfinite(a.reshape(len(a), -1 if len(a) else 0)).all(axis=1)
            if bad.any():
                raise ValueError(f"{name}[{int(np.flatnonzero(bad)[0])}]: non-finite values")
        err = np.abs(np.matmul(R.transpose(0, 2, 1), R) - np.eye(3)).reshape(len(R), 9).max(axis=1, initial=0.0)
        bad = (err > ORTHONORMAL_TOL) | (np.linalg.det(R) < 0) if len(R) else np.zeros(0, dtype=bool)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"R_world_cam[{i}]: not a rotation matrix (|R^T R - I| = {err[i]:.3g}, "
                             f"det = {np.linalg.det(R[i]):.3g})")  # fmt: skip
        if self.solids and len(t):
            inside = points_in_boxes(t, self.solids, INSIDE_TOL)
            if inside.any():
                i = int(np.flatnonzero(inside)[0])
                raise ValueError(f"t_world_cam[{i}]: camera centre {t[i].tolist()} lies inside a solid of the "
                                 f"scene ({int(inside.sum())} of {len(t)} poses do)")  # fmt: skip
        return R, t

    # casting ------------------------------------------------------------------------------------

    def _first_faces(self, R, c, rays_cam):
        """Face index (P,) int64 (-1: none) of the first hit of the rays ``rays_cam @ R.T`` from ``c``."""
        d = np.empty(rays_cam.shape, dtype=np.float32)
        _world_rays(R, rays_cam, d)  # not a BLAS matmul: its worker threads contend with numba's
        wrap = getattr(self.intersector, "_scene", None) if self.engine == "embree" else None
        if wrap is not None and hasattr(wrap, "scene") and hasattr(wrap, "origin"):
            # trimesh's Embree wrapper without its per-call unitize and copies (the rays are unit)
            o = np.empty(d.shape, dtype=np.float32)
            o[:] = ((np.asarray(c, dtype=np.float64) - wrap.origin) * wrap.scale).astype(np.float32)
            return np.asarray(wrap.scene.run(o, d), dtype=np.int64)
        d64 = np.empty(rays_cam.shape)
        _world_rays(R, rays_cam, d64)
        return np.asarray(self.intersector.intersects_first(np.broadcast_to(c, d.shape), d64), dtype=np.int64)

    def _trace(self, R, t, K, tex, antialias):
        """Per image: faces (N, P), distances (N, P) and, with ``tex``, intensities (N, P) uint8."""
        rays = pixel_rays(K).reshape(-1, 3)
        n, P = len(R), len(rays)
        faces = np.empty((n, P), dtype=np.int64)
        dist = np.empty((n, P))
        images = np.zeros((n, P), dtype=np.uint8)
        focal = math.sqrt(K.fx * K.fy)
        with_texture = tex is not None
        tex = tex or _texture_params(0)
        for k in range(n):
            faces[k] = self._first_faces(R[k], t[k], rays)
            _shade_pixels(R[k], t[k], rays, faces[k], self._normals, self._plane_d, self._lambert, self.textured,
                          focal, bool(antialias), with_texture, tex.rotations, tex.offsets, tex.wavelengths,
                          tex.amplitudes, tex.keys, tex.gain, dist[k], images[k])  # fmt: skip
        return faces, dist, images

    def cast(self, R_world_cam, t_world_cam, camera):
        """First hit of every pixel-centre ray (the same rays and hits as :meth:`render`).

        Returns
        -------
        face : (N, H, W) int64, the mesh face hit, -1 for none
        distance : (N, H, W) float64, m, along the unit ray to the hit (float64 ray-plane
            intersection with the face the ray engine found); ``inf`` for none
        """
        K = Intrinsics.of(camera)
        R, t = self.check_poses(R_world_cam, t_world_cam)
        _check_batch(len(R), K)
        faces, dist, _ = self._trace(R, t, K, None, False)
        shape = (len(R), K.height, K.width)
        return faces.reshape(shape), dist.reshape(shape)

    # rendering ----------------------------------------------------------------------------------

    def render(self, R_world_cam, t_world_cam, camera, seed=0, antialias=True, return_depth=False):
        """Grayscale images at camera poses.

        Parameters
        ----------
        R_world_cam : (N, 3, 3) float64, camera-to-world rotations (x right, y down, z forward)
        t_world_cam : (N, 3) float64, m, camera centres in the world frame
        camera : :class:`Intrinsics`, a mapping or an object with ``fx, fy, cx, cy, width, height``
        seed : int >= 0, the texture's seed (the same seed, the same surface texture)
        antialias : bool, fade texture octaves finer than the pixel footprint (module docstring)
        return_depth : bool, also return the depth maps

        Returns
        -------
        images : (N, H, W) uint8
        depth : (N, H, W) float32, m, camera z of the hit (``inf`` for background); only with
            ``return_depth``
        """
        tex = _texture_params(_seed(seed))
        K = Intrinsics.of(camera)
        R, t = self.check_poses(R_world_cam, t_world_cam)
        _check_batch(len(R), K)
        _, dist, images = self._trace(R, t, K, tex, antialias)
        shape = (len(R), K.height, K.width)
        images = images.reshape(shape)
        if not return_depth:
            return images
        z = pixel_rays(K)[..., 2]
        return images, (dist.reshape(shape) * z[None]).astype(np.float32)


@njit(cache=True, parallel=True)
def _world_rays(R, rays_cam, out):
    """``out[p] = R @ rays_cam[p]`` for (P, 3) rays (``out`` float32 or float64)."""
    for p in prange(rays_cam.shape[0]):
        for a in range(3):
            out[p, a] = R[a, 0] * rays_cam[p, 0] + R[a, 1] * rays_cam[p, 1] + R[a, 2] * rays_cam[p, 2]


@njit(cache=True, parallel=True)
def _shade_pixels(R, c, rays_cam, face, normals, plane_d, lambert, textured, focal, antialias, with_texture,
                  rotations, offsets, wavelengths, amplitudes, keys, gain, dist, out):  # fmt: skip
    """Distance along each unit ray ``R @ rays_cam[p]`` from ``c`` to the plane of its hit face
    ``face[p]`` (``inf`` and face -1 where none or behind), and, with ``with_texture``, its
    shaded intensity ``out[p]`` (uint8; 0 for background). See the module docstring."""
    n_oct = wavelengths.shape[0]
    for p in prange(rays_cam.shape[0]):
        f = face[p]
        if f < 0:
            dist[p] = np.inf
            out[p] = 0
            continue
        dx = R[0, 0] * rays_cam[p, 0] + R[0, 1] * rays_cam[p, 1] + R[0, 2] * rays_cam[p, 2]
        dy = R[1, 0] * rays_cam[p, 0] + R[1, 1] * rays_cam[p, 1] + R[1, 2] * rays_cam[p, 2]
        dz = R[2, 0] * rays_cam[p, 0] + R[2, 1] * rays_cam[p, 1] + R[2, 2] * rays_cam[p, 2]
        nx, ny, nz = normals[f, 0], normals[f, 1], normals[f, 2]
        den = nx * dx + ny * dy + nz * dz
        num = plane_d[f] - (nx * c[0] + ny * c[1] + nz * c[2])
        t = num / den if den != 0.0 else -1.0
        if not (t >= 0.0 and t < np.inf):
            face[p] = -1
            dist[p] = np.inf
            out[p] = 0
            continue
        dist[p] = t
        if not with_texture:
            continue
        value = FLAT_ALBEDO
        if textured[f]:
            fp = 0.0
            if antialias:
                cos_in = max(abs(den), 0.25)
                fp = t / (focal * rays_cam[p, 2]) / cos_in
            noise = _texture_at(c[0] + t * dx, c[1] + t * dy, c[2] + t * dz, fp, rotations, offsets, wavelengths,
                                amplitudes, keys, n_oct)  # fmt: skip
            value = 0.5 + 0.5 * math.tanh(gain * noise)
        v = value * lambert[f] * 255.0
        out[p] = np.uint8(min(max(round(v), 0.0), 255.0))


def _float_array(name, value):
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected an array of numbers, got {type(value).__name__}") from None
    return a


def _check_batch(n, K):
    total = n * K.width * K.height
    if total > RENDER_MAX_PIXELS:
        raise ValueError(f"R_world_cam: {n} images of {K.width}x{K.height} px are {total} pixels, more than "
                         f"{RENDER_MAX_PIXELS} in one call; render in batches")  # fmt: skip


def render_images(scene, R_world_cam, t_world_cam, camera, seed=0, antialias=True, engine="auto"):
    """Grayscale images ``(N, H, W) uint8`` of ``scene`` at camera poses: ``Renderer(scene,
    engine=engine).render(R_world_cam, t_world_cam, camera, seed, antialias)`` (see
    :class:`Renderer`; build one Renderer to render many batches of the same scene)."""
    return Renderer(scene, engine=engine).render(R_world_cam, t_world_cam, camera, seed=seed, antialias=antialias)
