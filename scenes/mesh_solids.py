"""Inside test of the closed (watertight) components of a scene mesh.

fcl tests surfaces only: a robot wholly inside a closed mesh (a pillar, a table top modelled
as a closed slab) touches no triangle. :class:`MeshSolids` gives the solids a mesh defines by
itself: every connected component that is watertight, consistently wound and encloses a
positive volume (outward normals) is a solid; a point inside any of them is inside a solid.

Components are found in two passes: faces connected through shared vertex indices (a file
that writes one vertex set per object keeps touching objects apart), then the faces of the
components that are not closed, with coincident vertices merged (a triangle soup such as an
STL file). A closed component wound inwards (negative volume: a room's shell seen from
inside) encloses free space and is not a solid. Open components (a single wall plane, a scan)
have no inside; their obstacles need ``scene.solids`` boxes.

The test is precomputed on a voxel grid over the solids' bounding box (at most
:data:`scenes.tolerances.MESH_INSIDE_GRID_MAX_CELLS` cells): cells that no surface touches
take the inside/outside state of their connected region (one exact test per region); points
in cells a surface touches get the exact test (trimesh's ray-parity ``contains`` of each
component whose bounding box holds them). Units: m, world frame.
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .tolerances import MESH_INSIDE_GRID_MAX_CELLS, MESH_SOLID_MIN_VOLUME

__all__ = ["MeshSolids", "mesh_components"]

log = logging.getLogger(__name__)

_OUTSIDE, _INSIDE, _EXACT = 0, 1, 2


def _vertex_components(vertices, faces):
    """Face groups connected through shared vertex indices: list of (K,) face index arrays."""
    nv = len(vertices)
    a = np.concatenate([faces[:, 0], faces[:, 1]])
    b = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(nv, nv))
    _, vlabel = connected_components(graph, directed=False)
    flabel = vlabel[faces[:, 0]]
    order = np.argsort(flabel, kind="stable")
    cuts = np.flatnonzero(np.diff(flabel[order])) + 1
    return np.split(order, cuts)


def mesh_components(mesh):
    """Split ``mesh`` into its closed solids and the rest.

    Returns
    -------
    solids : list of trimesh.Trimesh
        Watertight, consistently wound components with an outward volume > 0 (vertices merged).
    n_open : int
        Components that are not closed (no inside test for them).
    n_inward : int
        Closed components wound inwards (enclosing free space), not solids.
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    solids, rest, n_inward = [], [], 0

    def classify(comp):
        nonlocal n_inward
        if not (comp.is_watertight and comp.is_winding_consistent):
            return False
        volume = float(comp.volume)
        if volume > MESH_SOLID_MIN_VOLUME:
            solids.append(comp)
        elif volume < -MESH_SOLID_MIN_VOLUME:
            n_inward += 1
        else:
            return False
        return True

    for group in _vertex_components(vertices, faces):
        comp = trimesh.Trimesh(vertices, faces[group], process=True)  # merges coincident vertices
        if not classify(comp):
            rest.append(faces[group])
    n_open = 0
    if rest:  # a triangle soup: the open parts again, with coincident vertices merged
        merged = trimesh.Trimesh(vertices, np.concatenate(rest), process=True)
        mv, mf = np.asarray(merged.vertices), np.asarray(merged.faces, dtype=np.int64)
        groups = _vertex_components(mv, mf) if len(mf) else []
        for group in groups:
            if not classify(trimesh.Trimesh(mv, mf[group], process=True)):
                n_open += 1
    return solids, n_open, n_inward


class MeshSolids:
    """Inside test of closed mesh components (see the module docstring).

    Parameters
    ----------
    components : sequence of trimesh.Trimesh
        Watertight, outward-wound solids (:func:`mesh_components`), world frame, m.
    max_cells : int
        Largest number of cells of the precomputed grid.
    """

    def __init__(self, components, max_cells=MESH_INSIDE_GRID_MAX_CELLS):
        self.components = tuple(components)
        if not self.components:
            raise ValueError("components: expected at least one closed mesh component")
        self.component_bounds = np.array([c.bounds for c in self.components], dtype=np.float64)  # (C, 2, 3)
        lo_b = self.component_bounds[:, 0].min(axis=0)
        hi_b = self.component_bounds[:, 1].max(axis=0)
        extent = np.maximum(hi_b - lo_b, 1e-6)
        pitch = max(float(np.cbrt(np.prod(extent) / max_cells)), float(extent.max()) / 2048, 1e-4)
        while np.prod(np.ceil(extent / pitch) + 4) > max_cells:
            pitch *= 1.1
        self.pitch = pitch
        self.lower = lo_b - 2 * pitch
        self.shape = tuple(int(n) for n in np.ceil(extent / pitch).astype(np.int64) + 4)
        self.grid = self._build_grid()
        self._flat_grid = self.grid.ravel()
        self._shape_f = np.array(self.shape, dtype=np.float64)
        self._strides = np.array([self.shape[1] * self.shape[2], self.shape[2], 1], dtype=np.int64)
        self.n_exact_cells = int((self.grid == _EXACT).sum())
        log.info("mesh solids: %d closed components, inside grid %s at %.3g m (%d surface cells)",
                 len(self.components), self.shape, pitch, self.n_exact_cells)

    @classmethod
    def from_mesh(cls, mesh, name="mesh"):
        """``(MeshSolids or None, n_open)`` of a scene mesh; logs one warning when some
        components are not closed (their inside is free space for the planner)."""
        solids, n_open, n_inward = mesh_components(mesh)
        if n_inward:
            log.info("%s: %d closed component(s) wound inwards (a shell around free space): not solids",
                     name, n_inward)
        if n_open:
            log.warning("%s: %d of %d connected components are not closed (watertight): they have no inside "
                        "test, a body within them counts as free; give their obstacles as scene.solids boxes",
                        name, n_open, n_open + len(solids) + n_inward)  # fmt: skip
        return (cls(solids) if solids else None), n_open

    # ------------------------------------------------------------------ grid
    def _cells_touched(self):
        """(shape) bool: cells whose closed cube a component's surface may touch."""
        from .collision import _surface_lattice

        touched = np.zeros(self.shape, dtype=bool)
        shape = np.array(self.shape)
        tris = np.concatenate([np.asarray(c.triangles, dtype=np.float64) for c in self.components])
        # every surface point lies within pitch / 2 of a lattice point, so within one cell
        # index of the lattice point's cell on each axis: the 3x3x3 dilation covers it
        for pts in _surface_lattice(tris, self.pitch / 2):
            ijk = np.floor((pts - self.lower) / self.pitch).astype(np.int64)
            ijk = np.clip(ijk, 0, shape - 1)
            touched[tuple(ijk.T)] = True
        return ndimage.binary_dilation(touched, structure=np.ones((3, 3, 3), dtype=bool))

    def _build_grid(self):
        touched = self._cells_touched()
        labels, n = ndimage.label(~touched)  # 6-connected regions of untouched cells
        grid = np.full(self.shape, _EXACT, dtype=np.int8)
        if n:
            flat = labels.ravel()
            order = np.argsort(flat, kind="stable")
            first = order[np.searchsorted(flat[order], np.arange(1, n + 1))]  # one cell per region
            centres = self.lower + (np.column_stack(np.unravel_index(first, self.shape)) + 0.5) * self.pitch
            state = self._exact(centres).astype(np.int8)  # _INSIDE = 1, _OUTSIDE = 0
            lut = np.concatenate([[_EXACT], state]).astype(np.int8)
            grid = lut[labels]
        # a touched cell whose cube meets no component's bounding box is outside every component
        exact = np.flatnonzero(grid.ravel() == _EXACT)
        for s in range(0, len(exact), 200_000):
            cells = exact[s : s + 200_000]
            lo = self.lower + np.column_stack(np.unravel_index(cells, self.shape)) * self.pitch
            meets = self._in_boxes(lo, lo + self.pitch).any(axis=1)
            grid.ravel()[cells[~meets]] = _OUTSIDE
        return grid

    # ------------------------------------------------------------------ queries
    def _in_boxes(self, lo, hi):
        """(N, C) bool: the boxes ``lo .. hi`` ((N, 3) m) meet component c's bounding box."""
        b = self.component_bounds
        return np.all((hi[:, None] >= b[None, :, 0]) & (lo[:, None] <= b[None, :, 1]), axis=2)

    def _exact(self, points):
        """(N,) bool: ray-parity test against each component whose bounding box holds the point."""
        out = np.zeros(len(points), dtype=bool)
        cand = self._in_boxes(points, points)  # (N, C)
        for k in np.flatnonzero(cand.any(axis=0)):
            sel = np.flatnonzero(cand[:, k] & ~out)
            if len(sel):
                out[sel] = self.components[k].contains(points[sel])
        return out

    def contains(self, points):
        """(N,) bool: points ``(N, 3)`` m inside a closed component."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        u = (p - self.lower) * (1.0 / self.pitch)
        ok = ((u >= 0.0) & (u < self._shape_f)).all(axis=1)
        state = np.zeros(len(p), dtype=np.int8)  # outside the grid: outside every component
        state[ok] = self._flat_grid[u[ok].astype(np.int64) @ self._strides]
        out = state == _INSIDE
        exact = np.flatnonzero(state == _EXACT)
        if len(exact):
            out[exact] = self._exact(p[exact])
        return out

    def component_of(self, point):
        """Index of the first component holding ``point`` (3,) m, or -1."""
        p = np.asarray(point, dtype=np.float64).reshape(1, 3)
        for k, (comp, (lo, hi)) in enumerate(zip(self.components, self.component_bounds)):
            if np.all((p[0] >= lo) & (p[0] <= hi)) and comp.contains(p)[0]:
                return k
        return -1

    def describe(self, k):
        """``closed component k (bounds [..] .. [..] m)`` for messages, rounded to mm."""
        lo, hi = self.component_bounds[k]
        return (f"closed component {k} of {len(self.components)}, bounds {np.round(lo, 3).tolist()} .. "
                f"{np.round(hi, 3).tolist()} m")
