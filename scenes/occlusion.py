"""Occlusion of landmarks by the scene, by ray casting (trimesh; Embree via ``embreex`` if present).

Landmarks lie *on* surfaces, so a ray is cast from the camera centre towards each landmark and
the landmark counts as visible if the ray's first hit is no closer than the landmark distance
minus a small tolerance (``OCCLUSION_ABS_TOL + OCCLUSION_REL_TOL * distance``), or if it hits
nothing. Occlusion only: field of view and range are the camera model's business.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
import hashlib
import logging
import os
from collections import OrderedDict

import numpy as np
import trimesh
from llvmlite import ir
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from .tolerances import OCCLUDER_SCENE_CACHE, OCCLUSION_ABS_TOL, OCCLUSION_REL_TOL, RAY_CHUNK, RAY_PACKET

__all__ = ["Occlusion", "RayOccluder", "make_intersector", "HAS_EMBREE"]

log = logging.getLogger(__name__)

try:  # trimesh's Embree backend needs embreex
    from trimesh.ray.ray_pyembree import RayMeshIntersector as _EmbreeIntersector

    HAS_EMBREE = bool(trimesh.ray.has_embree)
except Exception:  # noqa: BLE001 - any import problem means "no Embree"
    _EmbreeIntersector = None
    HAS_EMBREE = False


def _embree_library():
    """Embree 4's C library (the one ``embreex`` ships, else a system one) through ctypes, with the
    signatures the packet pass uses (handles and pointers as 64-bit integers), or None."""
    if not HAS_EMBREE:
        return None
    try:
        import embreex

        names = sorted(glob.glob(os.path.join(os.path.dirname(embreex.__file__), os.pardir, "embreex.libs",
                                              "libembree4*.so*")))  # fmt: skip
        if not names:
            found = ctypes.util.find_library("embree4")
            names = [found] if found else []
        if not names:
            return None
        lib = ctypes.CDLL(names[0])
        u64, i32 = ctypes.c_uint64, ctypes.c_int
        for name, args, res in (
            ("rtcNewDevice", [ctypes.c_char_p], u64), ("rtcReleaseDevice", [u64], None),
            ("rtcNewScene", [u64], u64), ("rtcReleaseScene", [u64], None), ("rtcCommitScene", [u64], None),
            ("rtcSetSceneFlags", [u64, i32], None),
            ("rtcNewGeometry", [u64, i32], u64), ("rtcCommitGeometry", [u64], None),
            ("rtcSetNewGeometryBuffer", [u64, i32, ctypes.c_uint, i32, ctypes.c_size_t, ctypes.c_size_t], u64),
            ("rtcAttachGeometry", [u64, u64], ctypes.c_uint), ("rtcReleaseGeometry", [u64], None),
            ("rtcOccluded8", [u64, u64, u64, u64], None),
        ):  # fmt: skip
            f = getattr(lib, name)
            f.argtypes, f.restype = args, res
        return lib
    except Exception as exc:  # noqa: BLE001 - no usable library: the per-ray path is used
        log.debug("Embree's C library not usable for ray packets (%s: %s)", type(exc).__name__, exc)
        return None


_LIB = _embree_library()
# Embree 4 enums (rtcore_common.h, rtcore_geometry.h, rtcore_buffer.h)
_RTC_GEOMETRY_TYPE_TRIANGLE, _RTC_BUFFER_TYPE_INDEX, _RTC_BUFFER_TYPE_VERTEX = 0, 0, 1
_RTC_FORMAT_UINT3, _RTC_FORMAT_FLOAT3 = 0x5003, 0x9003
_RTC_SCENE_FLAG_ROBUST = 1 << 2


class _PacketScene:
    """An Embree scene of a mesh (float32 vertices shifted by ``-shift``) for :func:`_pair_clear_packets`,
    built and owned through the C library; released with the object."""

    def __init__(self, vertices, faces):
        v = np.ascontiguousarray(vertices, dtype=np.float32)
        f = np.ascontiguousarray(faces, dtype=np.uint32)
        lib = _LIB
        self._lib = lib
        self.device = lib.rtcNewDevice(None)
        if not self.device:
            raise OSError("Embree: rtcNewDevice failed")
        self.scene = lib.rtcNewScene(self.device)
        if self.scene:
            # watertight: a ray through an edge shared by two triangles hits one of them (without
            # it, a ray along a box face's diagonal can slip through)
            lib.rtcSetSceneFlags(self.scene, _RTC_SCENE_FLAG_ROBUST)
        geom = lib.rtcNewGeometry(self.device, _RTC_GEOMETRY_TYPE_TRIANGLE)
        vb = lib.rtcSetNewGeometryBuffer(geom, _RTC_BUFFER_TYPE_VERTEX, 0, _RTC_FORMAT_FLOAT3, 12, len(v))
        ib = lib.rtcSetNewGeometryBuffer(geom, _RTC_BUFFER_TYPE_INDEX, 0, _RTC_FORMAT_UINT3, 12, len(f))
        if not (self.scene and geom and vb and ib):
            raise OSError("Embree: creating the scene failed")
        ctypes.memmove(vb, v.ctypes.data, v.nbytes)
        ctypes.memmove(ib, f.ctypes.data, f.nbytes)
        lib.rtcCommitGeometry(geom)
        lib.rtcAttachGeometry(self.scene, geom)
        lib.rtcReleaseGeometry(geom)
        lib.rtcCommitScene(self.scene)

    def __del__(self):
        lib = getattr(self, "_lib", None)
        if lib is not None:
            if getattr(self, "scene", 0):
                lib.rtcReleaseScene(self.scene)
            if getattr(self, "device", 0):
                lib.rtcReleaseDevice(self.device)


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
        packets = self._packet_scene()
        start = time.perf_counter()
        n = len(pair_idx)
        if packets is not None:
            clear = np.empty(n, dtype=np.bool_)
            _pair_clear_packets(np.uint64(packets.scene), c, lm, pair_start, pair_idx, self._shift, self.abs_tol,
                                self.rel_tol, clear)  # fmt: skip
            self.rays_cast += n
            self.ray_seconds += time.perf_counter() - start
            return clear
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

    def _packet_scene(self):
        """The mesh as a :class:`_PacketScene` for the packet pass of :meth:`occluder` (built on
        first use; checked once on rays that must hit and rays that must not), or None where Embree's
        C library or its 8-wide packets are not usable (then the per-ray pass of ``embreex``)."""
        if getattr(self, "_packets", False) is False:
            self._packets = None
            if _LIB is not None:
                try:
                    self._occlusion_scene()
                    verts = np.asarray(self.mesh.vertices, dtype=np.float64) - self._shift
                    packets = _PacketScene(verts, np.asarray(self.mesh.faces))
                    if _packets_self_check(packets, self.mesh, self._shift):
                        self._packets = packets
                    else:
                        log.warning("Embree's 8-wide ray packets gave wrong answers on this machine; casting rays "
                                    "one by one (slower)")  # fmt: skip
                except (OSError, AttributeError) as exc:
                    log.warning("Embree ray packets unavailable (%s); casting rays one by one (slower)", exc)
        return self._packets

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


def _packets_self_check(packets, mesh, shift):
    """True when the packet pass answers 16 rays as it must: towards up to 8 triangles' centroids
    from 5 cm off the face, ending 5 cm beyond it (occluded) or 2.5 cm before it (clear). Guards
    against a CPU or library without working 8-wide packets (an untraced packet would read as all
    clear); a mesh with another surface within those 5 cm only costs the faster pass."""
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(nrm, axis=1)
    good = np.flatnonzero(length > 1e-9)
    if len(good) == 0:
        return False
    pick = good[np.linspace(0, len(good) - 1, min(8, len(good))).astype(np.int64)]
    cent = tri[pick].mean(axis=1)
    n = nrm[pick] / length[pick, None]
    origins = np.vstack([cent + 0.05 * n, cent + 0.05 * n])
    targets = np.vstack([cent - 0.05 * n, cent + 0.025 * n])
    k = len(pick)
    start = np.arange(2 * k + 1, dtype=np.int64)
    clear = np.empty(2 * k, dtype=np.bool_)
    _pair_clear_packets(np.uint64(packets.scene), origins, targets, start, np.arange(2 * k, dtype=np.int64), shift,
                        OCCLUSION_ABS_TOL, OCCLUSION_REL_TOL, clear)  # fmt: skip
    return bool(not clear[:k].any() and clear[k:].all())


if _LIB is not None:
    # the compiled packet pass calls rtcOccluded8 by name (cacheable, unlike a ctypes pointer):
    # tell LLVM's symbol table where it is before any cached kernel is linked
    import llvmlite.binding as _llvm

    _llvm.add_symbol("rtcOccluded8", ctypes.cast(_LIB.rtcOccluded8, ctypes.c_void_p).value)


@intrinsic
def _rtc_occluded8(typingctx, valid, scene, ray, args):
    """``rtcOccluded8(valid, scene, ray, args)`` of Embree 4, the four as 64-bit integers (addresses)."""
    if not all(isinstance(a, types.Integer) and a.bitwidth == 64 for a in (valid, scene, ray, args)):
        return None

    def codegen(context, builder, signature, llargs):
        fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(64)] * 4)
        fn = cgutils.get_or_insert_function(builder.module, fnty, "rtcOccluded8")
        builder.call(fn, llargs)
        return context.get_dummy_value()

    return types.void(valid, scene, ray, args), codegen


@njit(cache=True, parallel=True)
def _pair_clear_packets(scene, centers, landmarks, pair_start, pair_idx, shift, abs_tol, rel_tol, clear):
    """:meth:`Occlusion.occluder`'s rays (as :func:`_pair_rays` forms them, float32, shifted by
    ``-shift``) traced in Embree packets of :data:`scenes.tolerances.RAY_PACKET` rays from one
    voxel centre (``rtcOccluded8``: coherent rays share the traversal): ``clear[j]`` False where
    something lies before ``tfar`` (Embree sets it to ``-inf``); a landmark within ``abs_tol`` of
    its centre is clear. Parallel over the centres; each thread owns its packet (an ``RTCRay8``,
    structure of arrays, 32-byte aligned) and valid mask. ``scene``: the ``RTCScene`` handle (uint64)."""
    W = RAY_PACKET
    for b in prange(centers.shape[0]):
        buf = np.zeros(12 * W + 8, dtype=np.float32)  # org xyz, tnear, dir xyz, time, tfar, mask, id, flags
        ubuf = buf.view(np.uint32)
        valid = np.zeros(2 * W, dtype=np.int32)
        addr = np.uint64(buf.ctypes.data)
        off = np.int64((np.uint64(32) - addr % np.uint64(32)) % np.uint64(32)) // 4
        vaddr = np.uint64(valid.ctypes.data)
        voff = np.int64((np.uint64(32) - vaddr % np.uint64(32)) % np.uint64(32)) // 4
        ray = addr + np.uint64(4 * off)
        vmask = vaddr + np.uint64(4 * voff)
        cx = centers[b, 0]
        cy = centers[b, 1]
        cz = centers[b, 2]
        for k in range(W):
            buf[off + k] = np.float32(cx - shift[0])
            buf[off + W + k] = np.float32(cy - shift[1])
            buf[off + 2 * W + k] = np.float32(cz - shift[2])
            ubuf[off + 9 * W + k] = np.uint32(0xFFFFFFFF)
        j1 = pair_start[b + 1]
        for s in range(pair_start[b], j1, W):
            m = min(W, j1 - s)
            for k in range(W):
                valid[voff + k] = 0
            for k in range(m):
                i = pair_idx[s + k]
                dx = landmarks[i, 0] - cx
                dy = landmarks[i, 1] - cy
                dz = landmarks[i, 2] - cz
                d = np.sqrt(dx * dx + dy * dy + dz * dz)
                if d < abs_tol:
                    continue
                inv = 1.0 / d
                buf[off + 4 * W + k] = np.float32(dx * inv)
                buf[off + 5 * W + k] = np.float32(dy * inv)
                buf[off + 6 * W + k] = np.float32(dz * inv)
                buf[off + 8 * W + k] = np.float32(max(d - (abs_tol + rel_tol * d), 0.0))
                valid[voff + k] = -1
            _rtc_occluded8(vmask, scene, ray, np.uint64(0))
            for k in range(m):
                clear[s + k] = not (valid[voff + k] == -1 and buf[off + 8 * W + k] == -np.inf)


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
