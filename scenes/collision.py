"""Collision checking of a rigid robot against a scene with python-fcl.

The scene mesh becomes one ``fcl.BVHModel`` (built once). fcl only tests surfaces: a robot
wholly inside a closed mesh does not touch a triangle and is reported free, so every pose is
also tested against the scene's solids: its solid boxes (centre strictly inside a box =
collision; a convex body wholly inside a box has its centre inside that box) and the closed
components of a loaded mesh (:class:`scenes.mesh_solids.MeshSolids`: centre inside one =
collision).

Frames and units: positions are the body origin in the world frame (m); rotations are
``R_world_body`` (3x3, body to world). The camera is not involved here
(``R_world_cam = R_world_body @ R_body_cam``).
"""

from __future__ import annotations

import logging
import math

import fcl
import numpy as np
import trimesh
from scipy import ndimage

from . import _kernels
from .geometry import box_arrays, box_local_abs, points_in_boxes, points_vs_boxes
from .tolerances import BOUNDS_TOL, GRID_MAX_CELLS, GRID_SAFETY, INSIDE_TOL, ORTHONORMAL_TOL

__all__ = ["CollisionChecker", "ROBOT_SHAPES"]

log = logging.getLogger(__name__)

ROBOT_SHAPES = ("sphere", "box", "capsule")

#: Radius (m) of the fcl sphere standing in for a point in :meth:`CollisionChecker.clearance`.
_POINT_RADIUS = 1e-9

#: Placeholders of :func:`_kernels.motion_prepass`'s unused inputs (no bounds, no grid).
_NO_BOUND = np.zeros(3)
_NO_BOUNDS = np.zeros((2, 3))
_NO_GRID = np.zeros((1, 1, 1))


def _bvh(mesh):
    verts = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    tris = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    model = fcl.BVHModel()
    model.beginModel(len(verts), len(tris))
    model.addSubModel(verts, tris)
    model.endModel()
    return model


def _surface_lattice(triangles, spacing, chunk=2_000_000):
    """Yield ``(K, 3)`` point sets on the triangles ``(T, 3, 3)``: a barycentric lattice per
    triangle with ``n = ceil(longest edge / spacing)`` steps, so every surface point lies within
    ``spacing`` of a yielded point (the lattice's sub-triangles have edges <= ``spacing``)."""
    edges = triangles[:, [1, 2, 0]] - triangles
    n_steps = np.maximum(1, np.ceil(np.sqrt((edges**2).sum(axis=2)).max(axis=1) / spacing)).astype(np.int64)
    for n in np.unique(n_steps):
        tri = triangles[n_steps == n]
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        u, v = i[keep] / n, j[keep] / n  # (K,)
        step = max(1, chunk // len(u))
        for k in range(0, len(tri), step):
            t = tri[k : k + step]
            a, ab, ac = t[:, 0], t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
            yield (a[:, None] + u[None, :, None] * ab[:, None] + v[None, :, None] * ac[:, None]).reshape(-1, 3)


def _obb_gap(pa, Ra, half_a, cb, Rb, half_b):
    """Separating-axis gap of K box pairs: robot boxes (centres ``pa`` (K, 3), axes ``Ra``
    (K, 3, 3) as columns, half sizes ``half_a`` (3,)) vs solid boxes (``cb``, ``Rb``, ``half_b``
    (K, 3)). Returns (K,) float64: the largest gap over the 15 candidate axes (> 0: disjoint)."""
    C = np.matmul(Ra.transpose(0, 2, 1), Rb)  # C[k, i, j] = A_i . B_j
    t = np.einsum("kji,kj->ki", Ra, cb - pa)  # t[k, i] = A_i . (c_b - p_a)
    absC = np.abs(C)
    seps = [
        np.abs(t) - half_a - np.einsum("kij,kj->ki", absC, half_b),  # robot face axes
        np.abs(np.einsum("kij,ki->kj", C, t)) - half_b - np.einsum("kij,i->kj", absC, half_a),  # solid faces
    ]
    for i in range(3):  # edge-edge axes A_i x B_j, normalized; near-parallel pairs: face axes cover them
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            proj = np.abs(t[:, i2] * C[:, i1, j] - t[:, i1] * C[:, i2, j])
            ra = half_a[i1] * absC[:, i2, j] + half_a[i2] * absC[:, i1, j]
            rb = half_b[:, j1] * absC[:, i, j2] + half_b[:, j2] * absC[:, i, j1]
            norm2 = 1.0 - C[:, i, j] ** 2
            ok = norm2 > 1e-12
            seps.append(np.where(ok, (proj - ra - rb) / np.sqrt(np.where(ok, norm2, 1.0)), -np.inf)[:, None])
    return np.concatenate([seps[0], seps[1]] + seps[2:], axis=1).max(axis=1)


class CollisionChecker:
    """Validity of robot poses in a scene.

    A pose is valid iff its position lies in ``bounds`` (when given), its position is not
    strictly inside a solid box, and the robot body inflated by ``margin`` touches no triangle.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The whole scene, world frame, m.
    solids : sequence of :class:`~scenes.geometry.Box`
        Solid obstacles for the inside test.
    shape : "sphere" | "box" | "capsule"
        Robot body in its body frame, centred at the body origin. The capsule's axis is body +z
        (fcl's convention); the box's edges are along the body axes.
    radius : float, m
        Sphere or capsule radius.
    size : (3,) float, m
        Box edge lengths (body x, y, z).
    length : float, m
        Capsule length (between the centres of its end caps).
    margin : float, m, >= 0
        Clearance added to the body (sphere/capsule radius grows by it, box half-sizes grow by
        it: a slightly conservative rounded box).
    bounds : (2, 3) array-like or None, m
        Positions outside are invalid; None disables the bounds test.
    grid_pitch : float, m, > 0
        Pitch of the distance grid of :meth:`is_valid_many`'s pre-pass (grows so the grid
        stays under ``GRID_MAX_CELLS`` cells).
    solids_cover_mesh : bool
        True when the mesh is exactly the union of the solids' surfaces (the built-in scenes):
        the pre-pass then uses the exact distance to the boxes instead of the grid.
    mesh_solids : :class:`scenes.mesh_solids.MeshSolids` or None
        Inside test of the mesh's closed components (a position inside one is in collision).
    """

    def __init__(self, mesh, solids=(), shape="sphere", radius=0.2, size=None, length=None, margin=0.0,
                 bounds=None, grid_pitch=0.1, solids_cover_mesh=False, mesh_solids=None):
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise ValueError("mesh: expected a trimesh.Trimesh with at least one face")
        if shape not in ROBOT_SHAPES:
            raise ValueError(f"shape: expected one of {ROBOT_SHAPES}, got {shape!r}")
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin: must be a finite number >= 0 (m), got {margin!r}")
        self.mesh = mesh
        self.solids = tuple(solids)
        self._solid_arrays = box_arrays(self.solids)
        self.mesh_solids = mesh_solids
        self.shape = shape
        self.margin = float(margin)
        if shape in ("sphere", "capsule"):
            if radius is None or not (math.isfinite(radius) and radius > 0):
                raise ValueError(f"radius: must be a finite number > 0 (m), got {radius!r}")
            r = float(radius) + self.margin
        if shape == "sphere":
            geom = fcl.Sphere(r)
            self.bounding_radius = self.inscribed_radius = r
        elif shape == "capsule":
            if length is None or not (math.isfinite(length) and length > 0):
                raise ValueError(f"length: must be a finite number > 0 (m), got {length!r}")
            geom = fcl.Capsule(r, float(length))
            self.bounding_radius = r + float(length) / 2
            self.inscribed_radius = r
        else:
            s = np.asarray(size if size is not None else [np.nan] * 3, dtype=np.float64)
            if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
                raise ValueError(f"size: expected 3 finite numbers > 0 (m), got {size!r}")
            half = s / 2 + self.margin
            geom = fcl.Box(*(2 * half))
            self.bounding_radius = float(np.linalg.norm(half))
            self.inscribed_radius = float(half.min())
        self.radius = radius
        self.size = size
        self.length = length
        self.bounds = None if bounds is None else np.asarray(bounds, dtype=np.float64).reshape(2, 3)
        self.grid_pitch = float(grid_pitch)
        if not (math.isfinite(self.grid_pitch) and self.grid_pitch > 0):
            raise ValueError(f"grid_pitch: must be a finite number > 0 (m), got {grid_pitch!r}")
        self._scene_obj = fcl.CollisionObject(_bvh(mesh), fcl.Transform())
        self._robot_obj = fcl.CollisionObject(geom, fcl.Transform())
        self._point_obj = fcl.CollisionObject(fcl.Sphere(_POINT_RADIUS), fcl.Transform())
        self._request = fcl.CollisionRequest(num_max_contacts=1, enable_contact=False)
        self._grid = None
        self.solids_cover_mesh = bool(solids_cover_mesh) and len(self.solids) > 0
        #: Counts of the last :meth:`is_valid_many` call: poses decided by each stage.
        self.last_stats = {}

    # ------------------------------------------------------------------ inputs
    @staticmethod
    def _positions(positions, name="positions"):
        p = np.asarray(positions, dtype=np.float64)
        single = p.ndim == 1
        if p.ndim < 2:
            p = p.reshape(1, -1)  # np.atleast_2d without its per-call overhead
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"{name}: expected shape (N, 3) or (3,), got {np.shape(positions)}")
        if not np.isfinite(p).all():
            raise ValueError(f"{name}: must be finite")
        return p, single

    def _rotations(self, rotations, n):
        if rotations is None:
            return None
        R = np.asarray(rotations, dtype=np.float64)
        if R.shape == (3, 3):
            R = np.broadcast_to(R, (n, 3, 3))
        if R.shape != (n, 3, 3):
            raise ValueError(f"rotations: expected shape ({n}, 3, 3) or (3, 3), got {np.shape(rotations)}")
        err = np.abs(np.matmul(R.transpose(0, 2, 1), R) - np.eye(3)).max(axis=(1, 2)) if n else np.zeros(0)
        det = np.einsum("nk,nk->n", R[:, :, 0], np.cross(R[:, :, 1], R[:, :, 2]))
        if not np.all(err <= ORTHONORMAL_TOL) or not np.all(det > 0):
            raise ValueError("rotations: must be rotation matrices (orthonormal, det +1)")
        return R

    # ------------------------------------------------------------------ tests
    def in_bounds(self, positions):
        """(N,) bool: positions ((N, 3) m) inside ``bounds`` (all True without bounds)."""
        p, _ = self._positions(positions)
        if self.bounds is None:
            return np.ones(len(p), dtype=bool)
        return np.all((p >= self.bounds[0] - BOUNDS_TOL) & (p <= self.bounds[1] + BOUNDS_TOL), axis=1)

    def inside_solid(self, positions):
        """(N,) bool: positions ((N, 3) m) strictly inside a solid box or inside a closed
        component of the mesh."""
        p, _ = self._positions(positions)
        return points_in_boxes(p, self._solid_arrays, INSIDE_TOL) | self.inside_mesh_solid(p)

    def inside_mesh_solid(self, positions):
        """(N,) bool: positions ((N, 3) m) inside a closed component of the mesh (all False
        without ``mesh_solids``)."""
        p, _ = self._positions(positions) if len(positions) else (np.zeros((0, 3)), False)
        if self.mesh_solids is None:
            return np.zeros(len(p), dtype=bool)
        return self.mesh_solids.contains(p)

    def _fcl_collides(self, position, R):
        obj = self._robot_obj
        obj.setTranslation(position)
        if R is not None:
            obj.setRotation(R)
        return fcl.collide(obj, self._scene_obj, self._request, fcl.CollisionResult()) > 0

    def is_valid(self, position, rotation=None):
        """Validity of one pose.

        Parameters
        ----------
        position : (3,) float64, m, world frame
        rotation : (3, 3) float64 or None
            ``R_world_body``; None = identity (irrelevant for a sphere).

        Returns
        -------
        bool
        """
        p, _ = self._positions(position, "position")
        if p.shape[0] != 1:
            raise ValueError(f"position: expected shape (3,), got {np.shape(position)}")
        R = self._rotations(rotation, 1)
        if not self.in_bounds(p)[0] or self.inside_solid(p)[0]:
            return False
        return not self._fcl_collides(p[0], None if R is None else np.ascontiguousarray(R[0]))

    def is_valid_many(self, positions, rotations=None):
        """Validity of many poses; equal to :meth:`is_valid` pose by pose.

        A vectorized pre-pass (bounds, inside-solid test, and a distance grid giving a lower and
        an upper bound of each position's distance to the scene surface) decides most poses;
        only poses near a surface are passed to fcl. For a sphere or capsule robot without mesh
        solids the pre-pass is one numba call (:func:`scenes._kernels.motion_prepass`), with the
        same decisions and ``last_stats`` as the numpy pre-pass of the other cases.

        Parameters
        ----------
        positions : (N, 3) float64, m
        rotations : (N, 3, 3) or (3, 3) float64 or None (``R_world_body``)

        Returns
        -------
        valid : (N,) bool
        """
        p, single = self._positions(positions)
        R = self._rotations(rotations, len(p))
        valid = self._valid_fast(p, R) if self._fast_prepass() else self._valid_general(p, R)
        return valid[0:1] if single else valid

    def _fast_prepass(self):
        """Whether :meth:`is_valid_many`'s pre-pass runs as one kernel (:func:`_kernels.motion_prepass`):
        a sphere or capsule robot without mesh solids (exact box distances or the distance grid)."""
        return self.shape != "box" and self.mesh_solids is None

    def _valid_fast(self, p, R):
        """:meth:`_valid_general`'s decisions and ``last_stats`` from one kernel call (sphere or
        capsule robot, no mesh solids); undecided poses go to fcl. p : (N, 3) m, R : (N, 3, 3) or None."""
        a = self._solid_arrays
        use_bounds = self.bounds is not None
        bounds = self.bounds if use_bounds else _NO_BOUNDS
        if self.solids_cover_mesh:
            grid, g_lo, g_pitch, lower_slack, upper_slack = _NO_GRID, _NO_BOUND, 1.0, 0.0, 0.0
        else:
            g = self._grid or self._build_grid()
            grid, g_lo, g_pitch = g["dist"], g["lo"], float(g["pitch"])
            lower_slack, upper_slack = float(g["lower_slack"]), float(g["upper_slack"])
        p = np.ascontiguousarray(p)
        code = np.empty(len(p), dtype=np.int8)
        counts = np.empty(5, dtype=np.int64)
        _kernels.motion_prepass(p, use_bounds, bounds, float(BOUNDS_TOL), a.centers, a.rotations, a.half, float(INSIDE_TOL),
                                not self.solids_cover_mesh, grid, g_lo, g_pitch, lower_slack, upper_slack,
                                float(self.inscribed_radius - GRID_SAFETY), float(self.bounding_radius + GRID_SAFETY),
                                code, counts)
        valid = code == _kernels.PREPASS_FREE
        n_todo = int(counts[_kernels.PREPASS_UNDECIDED])
        if n_todo:
            for i in np.flatnonzero(code == _kernels.PREPASS_UNDECIDED):  # fcl has no batch API
                valid[i] = not self._fcl_collides(p[i], None if R is None else np.ascontiguousarray(R[i]))
        self.last_stats = {
            "poses": len(p),
            "out_of_bounds": int(counts[_kernels.PREPASS_OUT_OF_BOUNDS]),
            "inside_solid": int(counts[_kernels.PREPASS_INSIDE_SOLID]),
            "inside_mesh_solid": 0,
            "grid_free": int(counts[_kernels.PREPASS_FREE]),
            "grid_hit": int(counts[_kernels.PREPASS_HIT]),
            "fcl": n_todo,
        }
        return valid

    def _valid_general(self, p, R):
        """:meth:`is_valid_many`'s pre-pass in numpy, any robot and scene (the reference of
        :meth:`_valid_fast`). p : (N, 3) m (validated), R : (N, 3, 3) or None. Returns (N,) bool."""
        inb = self.in_bounds(p)
        valid = inb.copy()
        idx = np.flatnonzero(valid)
        pin = np.ascontiguousarray(p[idx])
        inside, box_dist = points_vs_boxes(pin, self._solid_arrays, INSIDE_TOL)
        in_mesh = np.zeros(len(pin), dtype=bool)
        if self.mesh_solids is not None:
            in_mesh[~inside] = self.mesh_solids.contains(pin[~inside])
        inside |= in_mesh
        valid[idx[inside]] = False
        idx = idx[~inside]
        if self.shape == "box" and self.solids_cover_mesh:
            # exact box-box separation (separating axis test) against every solid
            sep = self.box_robot_separation(p[idx], None if R is None else R[idx])
            hit = sep < -GRID_SAFETY
            free = sep > GRID_SAFETY
        else:
            if self.solids_cover_mesh:  # exact distances, from the same pass as the inside test
                lower = upper = box_dist[~inside]
            else:
                lower, upper = self.distance_bounds(pin[~inside])
            hit = upper < self.inscribed_radius - GRID_SAFETY
            free = lower > self.bounding_radius + GRID_SAFETY
        valid[idx[hit]] = False
        todo = idx[~hit & ~free]
        for i in todo:  # fcl has no batch API: one collide per undecided pose
            valid[i] = not self._fcl_collides(p[i], None if R is None else np.ascontiguousarray(R[i]))
        self.last_stats = {
            "poses": len(p),
            "out_of_bounds": int((~inb).sum()),
            "inside_solid": int(inside.sum()),
            "inside_mesh_solid": int(in_mesh.sum()),
            "grid_free": int(free.sum()),
            "grid_hit": int(hit.sum()),
            "fcl": int(len(todo)),
        }
        return valid

    # ------------------------------------------------------------------ distances
    def clearance(self, positions):
        """Signed distance (m) from points to the nearest scene surface.

        Positive in free space, negative (minus the distance to the surface) strictly inside a
        solid box or inside a closed mesh component (:meth:`inside_solid`), 0 on a surface. This is the clearance of the body origin, not of the robot:
        a sphere robot is valid iff ``clearance > radius + margin`` (and it is in bounds).

        Parameters
        ----------
        positions : (N, 3) or (3,) float64, m

        Returns
        -------
        d : (N,) float64, or float for a single (3,) input
        """
        p, single = self._positions(positions)
        d = np.empty(len(p))
        req = fcl.DistanceRequest()
        for k in range(len(p)):  # fcl has no batch API
            self._point_obj.setTranslation(p[k])
            dist = fcl.distance(self._point_obj, self._scene_obj, req, fcl.DistanceResult())
            d[k] = max(dist, 0.0) + _POINT_RADIUS if dist > 1e-300 else 0.0
        inside = self.inside_solid(p)
        d[inside] *= -1.0
        return float(d[0]) if single else d

    def _build_grid(self):
        """Unsigned distance grid (nodes ``lo + i * pitch``) to marked surface nodes."""
        lo_b, hi_b = (self.bounds if self.bounds is not None else self.mesh.bounds)
        pitch = self.grid_pitch
        pad = self.bounding_radius + 4 * pitch
        lo, hi = lo_b - pad, hi_b + pad
        while np.prod(np.ceil((hi - lo) / pitch) + 1) > GRID_MAX_CELLS:
            pitch *= 1.25
            pad = self.bounding_radius + 4 * pitch
            lo, hi = lo_b - pad, hi_b + pad
        shape = (np.ceil((hi - lo) / pitch).astype(int) + 1)
        occupied = np.zeros(shape, dtype=bool)
        spacing = pitch / 2
        for pts in _surface_lattice(np.asarray(self.mesh.triangles, dtype=np.float64), spacing):
            ijk = np.rint((pts - lo) / pitch).astype(np.int64)
            ok = np.all((ijk >= 0) & (ijk < shape), axis=1)
            occupied[tuple(ijk[ok].T)] = True
        max_edge = spacing  # every surface point lies within `spacing` of a lattice point
        if occupied.any():
            dist = ndimage.distance_transform_edt(~occupied, sampling=pitch)
        else:
            dist = np.full(shape, np.inf)
        half_diag = pitch * math.sqrt(3) / 2
        # Lower bound: node-to-surface >= edt - (vertex-to-node + surface-to-vertex); query-to-node
        # adds half_diag. Upper bound: a marked node lies within half_diag of a surface vertex.
        self._grid = {
            "lo": lo, "pitch": pitch, "shape": shape, "dist": dist,
            "lower_slack": 2 * half_diag + max_edge, "upper_slack": 2 * half_diag,
        }
        log.info("collision distance grid: shape %s, pitch %.3g m, max edge %.3g m", tuple(shape), pitch, max_edge)
        return self._grid

    def box_distance(self, positions):
        """(N,) float64: exact distance (m) from points outside every solid to the nearest
        solid box (0 for points on or inside a box)."""
        p, _ = self._positions(positions) if len(positions) else (np.zeros((0, 3)), False)
        return points_vs_boxes(np.ascontiguousarray(p), self._solid_arrays)[1]

    def box_robot_separation(self, positions, rotations=None):
        """Separating-axis gap (m) between a box robot and the nearest solid box.

        For each pose, the minimum over solids of the largest gap along the 15 separating-axis
        candidates (3 + 3 face normals, 9 edge cross products): ``> 0`` means the inflated robot
        box is disjoint from every solid, ``< 0`` means it overlaps some solid. Solids further
        from the position than the robot's bounding radius are not tested axis by axis: they
        contribute ``distance - bounding_radius`` (> 0), a lower bound of their gap.

        Parameters
        ----------
        positions : (N, 3) float64, m
        rotations : (N, 3, 3) float64 or None (``R_world_body``)

        Returns
        -------
        gap : (N,) float64, m
        """
        if self.shape != "box":
            raise ValueError("box_robot_separation: the robot is not a box")
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        n = len(p)
        R = np.broadcast_to(np.eye(3), (n, 3, 3)) if rotations is None else np.asarray(rotations, dtype=np.float64)
        arrays = self._solid_arrays
        if len(arrays.centers) == 0 or n == 0:
            return np.full(n, np.inf)
        excess = np.maximum(box_local_abs(p, arrays) - arrays.half[None], 0.0)
        dist = np.sqrt(np.einsum("nbk,nbk->nb", excess, excess))  # (N, B) point-to-box distances
        gap = dist - self.bounding_radius
        pose, box = np.nonzero(gap <= GRID_SAFETY)  # pairs that may overlap: test them exactly
        if len(pose):
            gap[pose, box] = _obb_gap(p[pose], R[pose], np.asarray(self.size, dtype=np.float64) / 2 + self.margin,
                                      arrays.centers[box], arrays.rotations[box], arrays.half[box])
        return gap.min(axis=1)

    def distance_bounds(self, positions):
        """Lower and upper bounds (m) of the distance from points to the scene surface.

        Exact (lower == upper) for a box-only scene (``solids_cover_mesh``), otherwise from the
        distance grid (built on first use); points outside the grid get ``(-inf, inf)``
        (undecided). Only meaningful for points not inside a solid.

        Returns
        -------
        lower, upper : (N,) float64
        """
        p, _ = self._positions(positions) if len(positions) else (np.zeros((0, 3)), False)
        if self.solids_cover_mesh:
            d = self.box_distance(p)
            return d, d
        g = self._grid or self._build_grid()
        ijk = np.rint((p - g["lo"]) / g["pitch"]).astype(np.int64)
        ok = np.all((ijk >= 0) & (ijk < g["shape"]), axis=1)
        d = np.full(len(p), np.nan)
        d[ok] = g["dist"][tuple(ijk[ok].T)]
        lower = np.where(ok, d - g["lower_slack"], -np.inf)
        upper = np.where(ok, d + g["upper_slack"], np.inf)
        return lower, upper
