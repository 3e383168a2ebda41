"""Occlusion of landmarks by the scene, by ray casting (trimesh; Embree via ``embreex`` if present).

Landmarks lie *on* surfaces, so a ray is cast from the camera centre towards each landmark and
the landmark counts as visible if the ray's first hit is no closer than the landmark distance
minus a small tolerance (``OCCLUSION_ABS_TOL + OCCLUSION_REL_TOL * distance``), or if it hits
nothing. Occlusion only: field of view and range are the camera model's business.
"""

from __future__ import annotations

import hashlib
import logging
from collections import OrderedDict

import numpy as np
import trimesh
from numba import njit, prange

from .tolerances import OCCLUDER_SCENE_CACHE, OCCLUSION_ABS_TOL, OCCLUSION_REL_TOL, RAY_CHUNK

__all__ = ["Occlusion", "RayOccluder", "make_intersector", "HAS_EMBREE"]

log = logging.getLogger(__name__)

try:  # trimesh's Embree backend needs embreex
    from trimesh.ray.ray_pyembree import RayMeshIntersector as _EmbreeIntersector

    HAS_EMBREE = bool(trimesh.ray.has_embree)
except Exception:  # noqa: BLE001 - any import problem means "no Embree"
    _EmbreeIntersector = None
    HAS_EMBREE = False


def make_intersector(mesh, engine="auto"):
    """A trimesh ray intersector for ``mesh``.

    Parameters
    ----------
    engine : "auto" | "embree" | "triangle"
        ``auto`` picks Embree when ``embreex`` is installed, else trimesh's pure-numpy engine.
    """
    if engine not in ("auto", "embree", "triangle"):
        raise ValueError(f"engine: expected 'auto', 'embree' or 'triangle', got {engine!r}")
    if engine == "embree" and not HAS_EMBREE:
        raise ValueError("engine: 'embree' requested but embreex is not installed")
    if engine == "embree" or (engine == "auto" and HAS_EMBREE):
        return _EmbreeIntersector(mesh)
    return trimesh.ray.ray_triangle.RayMeshIntersector(mesh)


class Occlusion:
    """Line-of-sight tests against a scene mesh.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Occluding scene, world frame, m.
    engine : "auto" | "embree" | "triangle"
    abs_tol, rel_tol : float
        Visibility tolerance ``abs_tol + rel_tol * distance`` (m).
    """

    def __init__(self, mesh, engine="auto", abs_tol=OCCLUSION_ABS_TOL, rel_tol=OCCLUSION_REL_TOL):
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise ValueError("mesh: expected a trimesh.Trimesh with at least one face")
        self.mesh = mesh
        self.intersector = make_intersector(mesh, engine)
        self.engine = "embree" if isinstance(self.intersector, _EmbreeIntersector or ()) else "triangle"
        self.abs_tol = float(abs_tol)
        self.rel_tol = float(rel_tol)
        self._embree_scene = None
        #: Rays cast by :meth:`segments_clear` so far, and the seconds they took.
        self.rays_cast = 0
        self.ray_seconds = 0.0

    def _occlusion_scene(self):
        """A raw Embree scene of the mesh, shifted to its lower corner (float32 precision), for
        occlusion queries (any hit before ``tfar``, cheaper than the first hit's distance)."""
        if self._embree_scene is None:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            self._shift = np.asarray(self.mesh.vertices, dtype=np.float64).min(axis=0)
            scene = rtcore_scene.EmbreeScene()
            TriangleMesh(scene=scene, vertices=(np.asarray(self.mesh.vertices) - self._shift).astype(np.float32),
                         indices=np.asarray(self.mesh.faces).astype(np.int32))  # fmt: skip
            self._embree_scene = scene
        return self._embree_scene

    def segments_clear(self, origins, targets):
        """Whether nothing in the scene lies between each origin and its target (a landmark).

        Parameters
        ----------
        origins, targets : (R, 3) float64, m, world frame (finite; not checked here)

        Returns
        -------
        clear : (R,) bool
            True where the first hit is no closer than the target's distance minus the
            tolerance (as in :meth:`visible`); a target (numerically) at its origin is clear.
        """
        import time

        o = np.asarray(origins, dtype=np.float64)
        t = np.asarray(targets, dtype=np.float64)
        out = np.ones(len(o), dtype=bool)
        start = time.perf_counter()
        for k in range(0, len(o), RAY_CHUNK):
            oc, tc = o[k : k + RAY_CHUNK], t[k : k + RAY_CHUNK]
            vec = tc - oc
            dist = np.sqrt(np.einsum("ij,ij->i", vec, vec))
            far = dist >= self.abs_tol
            if not far.any():
                continue
            vec, dist, oc = vec[far], dist[far], oc[far]
            dirs = vec / dist[:, None]
            reach = dist - (self.abs_tol + self.rel_tol * dist)
            if self.engine == "embree":
                scene = self._occlusion_scene()
                hit = scene.run((oc - self._shift).astype(np.float32), dirs.astype(np.float32),
                                dists=np.maximum(reach, 0.0).astype(np.float32), query="OCCLUDED")  # fmt: skip
                clear = np.asarray(hit) < 0
            else:
                clear = self.first_hit_distance(oc, dirs) >= reach
            out[k + np.flatnonzero(far)] = clear
        self.rays_cast += len(o)
        self.ray_seconds += time.perf_counter() - start
        return out

    def occluder(self, centers, landmarks, pair_start, pair_idx):
        """The line of sight of a field build's voxel-landmark pairs (``InformationField.build``'s
        ``occluder``): centres (B, 3), landmarks (M, 3), the pairs of centre ``b`` being
        ``pair_idx[pair_start[b]:pair_start[b + 1]]``. Returns (P,) bool, :meth:`segments_clear`
        from each centre to its landmarks (with Embree, the rays are formed in one compiled pass
        straight from the pairs, float32 as Embree takes them)."""
        import time

        c = np.ascontiguousarray(centers, dtype=np.float64)
        lm = np.ascontiguousarray(landmarks, dtype=np.float64)
        pair_start = np.ascontiguousarray(pair_start, dtype=np.int64)
        pair_idx = np.ascontiguousarray(pair_idx, dtype=np.int64)
        if self.engine != "embree":
            return self.segments_clear(np.repeat(c, np.diff(pair_start), axis=0), lm[pair_idx])
        scene = self._occlusion_scene()
        start = time.perf_counter()
        n = len(pair_idx)
        origins = np.empty((n, 3), dtype=np.float32)
        dirs = np.empty((n, 3), dtype=np.float32)
        tfar = np.empty(n, dtype=np.float32)
        near = np.empty(n, dtype=np.bool_)
        _pair_rays(c, lm, pair_start, pair_idx, self._shift, self.abs_tol, self.rel_tol, origins, dirs, tfar, near)
        clear = np.empty(n, dtype=bool)
        for k in range(0, n, RAY_CHUNK):
            sl = slice(k, k + RAY_CHUNK)
            clear[sl] = np.asarray(scene.run(origins[sl], dirs[sl], dists=tfar[sl], query="OCCLUDED")) < 0
        clear |= near
        self.rays_cast += n
        self.ray_seconds += time.perf_counter() - start
        return clear

    def line_of_sight(self):
        """This occlusion's :meth:`occluder` as a picklable :class:`RayOccluder` (the mesh's
        vertices and faces, the engine and tolerances), for builds whose blocks run in other
        processes (``field.build_tiled`` on Dask). In this process it answers through this
        object (its ray counters count the rays); elsewhere it rebuilds the scene once per process."""
        los = RayOccluder(self.mesh.vertices, self.mesh.faces, self.engine, self.abs_tol, self.rel_tol)
        _remember(los.key, self)
        return los

    def first_hit_distance(self, origins, directions):
        """Distance (m) along unit ``directions`` ((R, 3)) from ``origins`` ((R, 3)) to the
        first surface hit; ``inf`` where the ray hits nothing. Returns (R,) float64."""
        o = np.ascontiguousarray(origins, dtype=np.float64)
        d = np.ascontiguousarray(directions, dtype=np.float64)
        out = np.full(len(o), np.inf)
        for k in range(0, len(o), RAY_CHUNK):
            oc, dc = o[k : k + RAY_CHUNK], d[k : k + RAY_CHUNK]
            loc, ray, _ = self.intersector.intersects_location(oc, dc, multiple_hits=False)
            if len(ray):
                t = np.einsum("ij,ij->i", loc - oc[ray], dc[ray])
                # the triangle engine may return several hits per ray: keep the nearest
                np.minimum.at(out, k + ray, t)
        return out

    def visible(self, positions, landmarks):
        """Line of sight from camera centres to landmarks.

        Parameters
        ----------
        positions : (N, 3) float64, m, camera centres in the world frame
        landmarks : (M, 3) float64, m, world frame

        Returns
        -------
        visible : (N, M) bool
            True where nothing in the scene lies between the camera and the landmark. A landmark
            at (numerically) the camera centre counts as visible.
        """
        p = np.asarray(positions, dtype=np.float64)
        lm = np.asarray(landmarks, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"positions: expected shape (N, 3), got {p.shape}")
        if lm.ndim != 2 or lm.shape[1] != 3:
            raise ValueError(f"landmarks: expected shape (M, 3), got {lm.shape}")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(lm))):
            raise ValueError("positions, landmarks: must be finite")
        n, m = len(p), len(lm)
        if n == 0 or m == 0:
            return np.zeros((n, m), dtype=bool)
        # chunks of poses with at most RAY_CHUNK rays (one pose if it alone has more): the
        # (rays, 3) float64 temporaries stay bounded whatever the number of poses
        step = max(1, RAY_CHUNK // m)
        if n <= step:
            return self._visible_chunk(p, lm)
        out = np.empty((n, m), dtype=bool)
        for k in range(0, n, step):
            out[k : k + step] = self._visible_chunk(p[k : k + step], lm)
        return out

    def _visible_chunk(self, p, lm):
        """:meth:`visible` for checked, non-empty ``p`` (N, 3) and ``lm`` (M, 3): (N, M) bool."""
        n, m = len(p), len(lm)
        vec = (lm[None, :, :] - p[:, None, :]).reshape(-1, 3)
        dist = np.linalg.norm(vec, axis=1)
        tiny = dist < self.abs_tol
        dirs = vec / np.where(tiny, 1.0, dist)[:, None]
        dirs[tiny] = (0.0, 0.0, 1.0)
        origins = np.repeat(p, m, axis=0)
        hit = self.first_hit_distance(origins[~tiny], dirs[~tiny])
        vis = np.ones(n * m, dtype=bool)
        d = dist[~tiny]
        vis[~tiny] = hit >= d - (self.abs_tol + self.rel_tol * d)
        return vis.reshape(n, m)


#: Per process: the :class:`Occlusion` of each recently used :class:`RayOccluder` key (mesh digest,
#: engine, tolerances), at most :data:`scenes.tolerances.OCCLUDER_SCENE_CACHE`, least recent out.
_OCCLUSIONS = OrderedDict()


def _remember(key, occlusion):
    _OCCLUSIONS[key] = occlusion
    _OCCLUSIONS.move_to_end(key)
    while len(_OCCLUSIONS) > OCCLUDER_SCENE_CACHE:
        _OCCLUSIONS.popitem(last=False)


class RayOccluder:
    """A picklable line of sight for occlusion in the field build (``occluder`` of
    ``field.InformationField.build`` and ``field.build_tiled``): :meth:`Occlusion.occluder`
    of the mesh given by its vertices and faces.

    It pickles as the mesh's arrays (no ray-tracing object), so Dask workers can receive it; each
    process builds the mesh's :class:`Occlusion` (Embree scene) on the first call and keeps it
    (per process, keyed by a SHA-256 of the vertices and faces, the engine and the tolerances;
    :data:`scenes.tolerances.OCCLUDER_SCENE_CACHE` meshes at most). The same vertices and faces
    give the same rays and the same answers in every process.

    Parameters
    ----------
    vertices : (N, 3) float64, m, world frame
    faces : (F, 3) int, indices into ``vertices`` (F >= 1)
    engine : "auto" | "embree" | "triangle"
    abs_tol, rel_tol : float, the visibility tolerance of :class:`Occlusion` (m)
    """

    def __init__(self, vertices, faces, engine="auto", abs_tol=OCCLUSION_ABS_TOL, rel_tol=OCCLUSION_REL_TOL):
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        f = np.asarray(faces)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"vertices: expected shape (N, 3), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("vertices: must be finite")
        if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0 or not np.issubdtype(f.dtype, np.integer) or \
                int(f.min()) < 0 or int(f.max()) >= len(v):  # fmt: skip
            rng = f"{int(f.min())}..{int(f.max())}" if f.size and np.issubdtype(f.dtype, np.integer) else "none"
            raise ValueError(f"faces: expected at least one face of 3 vertex indices in [0, {len(v)}), got shape "
                             f"{f.shape} with indices {rng}")  # fmt: skip
        if engine not in ("auto", "embree", "triangle"):
            raise ValueError(f"engine: expected 'auto', 'embree' or 'triangle', got {engine!r}")
        self.vertices = v
        self.faces = np.ascontiguousarray(f, dtype=np.int64)
        self.engine = "embree" if engine == "embree" or (engine == "auto" and HAS_EMBREE) else "triangle"
        self.abs_tol = float(abs_tol)
        self.rel_tol = float(rel_tol)
        h = hashlib.sha256(f"{self.vertices.shape}|{self.faces.shape}|".encode())
        h.update(memoryview(self.vertices).cast("B"))
        h.update(memoryview(self.faces).cast("B"))
        self.key = (h.hexdigest(), self.engine, self.abs_tol, self.rel_tol)

    def __reduce__(self):
        return RayOccluder, (self.vertices, self.faces, self.engine, self.abs_tol, self.rel_tol)

    def occlusion(self):
        """This process's :class:`Occlusion` of the mesh (built on first use, then cached)."""
        occ = _OCCLUSIONS.get(self.key)
        if occ is None:
            mesh = trimesh.Trimesh(self.vertices, self.faces, process=False)
            occ = Occlusion(mesh, self.engine, self.abs_tol, self.rel_tol)
            log.debug("built the occlusion scene of a %d-face mesh in this process", len(self.faces))
        _remember(self.key, occ)
        return occ

    def scene(self):
        """The ray-casting object this process uses (Embree scene, or trimesh's intersector)."""
        occ = self.occlusion()
        return occ._occlusion_scene() if occ.engine == "embree" else occ.intersector

    def __call__(self, centers, landmarks, pair_start, pair_idx):
        """:meth:`Occlusion.occluder`: (P,) bool, the line of sight of each voxel-landmark pair."""
        return self.occlusion().occluder(centers, landmarks, pair_start, pair_idx)

    def __repr__(self):
        return f"RayOccluder({len(self.vertices)} vertices, {len(self.faces)} faces, engine={self.engine!r})"


@njit(cache=True, parallel=True)
def _pair_rays(centers, landmarks, pair_start, pair_idx, shift, abs_tol, rel_tol, origins, dirs, tfar, near):
    """Per pair ``j`` of centre ``b``: the ray from the centre (shifted by ``-shift``) towards
    ``landmarks[pair_idx[j]]``, unit direction, ``tfar`` the landmark distance minus the
    tolerance; ``near[j]`` where the landmark is within ``abs_tol`` (visible, ray unused)."""
    for b in prange(centers.shape[0]):
        cx = centers[b, 0]
        cy = centers[b, 1]
        cz = centers[b, 2]
        for j in range(pair_start[b], pair_start[b + 1]):
            i = pair_idx[j]
            dx = landmarks[i, 0] - cx
            dy = landmarks[i, 1] - cy
            dz = landmarks[i, 2] - cz
            d = np.sqrt(dx * dx + dy * dy + dz * dz)
            origins[j, 0] = cx - shift[0]
            origins[j, 1] = cy - shift[1]
            origins[j, 2] = cz - shift[2]
            near[j] = d < abs_tol
            inv = 1.0 / d if d >= abs_tol else 0.0
            dirs[j, 0] = dx * inv
            dirs[j, 1] = dy * inv
            dirs[j, 2] = dz * inv if d >= abs_tol else 1.0
            tfar[j] = max(d - (abs_tol + rel_tol * d), 0.0)
