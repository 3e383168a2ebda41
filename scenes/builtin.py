"""Built-in scenes, generated from solid boxes with trimesh (no downloaded assets).

Every scene function returns a :class:`~scenes.geometry.SceneGeometry` in the world frame
(metres, +z up, floor top at ``z = 0``). Walls, floors, ceilings, furniture and shelves are
solid boxes: their triangles go into the mesh (fcl, ray casting) and the boxes themselves into
``solids`` (the inside test). Wall slabs lie *outside* the free interior ``bounds``, so faces
that look away from the interior lie outside the bounds and carry no landmarks.

Surface labels: ``"floor"``, ``"ceiling"``, ``"wall"``, ``"furniture"``, ``"shelf"``.
Every function takes a ``seed`` (int) for its random choices and raises ``ValueError``
naming the offending parameter.
"""

from __future__ import annotations

import math

import numpy as np

from .geometry import Box, assemble
from .tolerances import MAX_BOXES

__all__ = ["room", "two_walls", "four_walls", "corridor", "warehouse", "BUILTIN_SCENES"]

WALL_NAMES = ("west", "east", "south", "north")  # x-, x+, y-, y+


def _num(name, value, lo=None, hi=None, lo_open=True, integer=False):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    if integer and int(value) != value:
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    v = int(value) if integer else float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ValueError(f"{name}: must be {'>' if lo_open else '>='} {lo}, got {value!r}")
    if hi is not None and v > hi:
        raise ValueError(f"{name}: must be <= {hi}, got {value!r}")
    return v


def _is_sequence(value):
    """True for a list, tuple or 1-D+ array (not a str, bytes or mapping)."""
    return isinstance(value, (list, tuple, np.ndarray))


def _vec(name, value, n=3, lo=0.0, hi=1e4):
    if not _is_sequence(value) or len(value) != n:
        raise ValueError(f"{name}: expected {n} numbers, got {value!r}")
    return np.array([_num(f"{name}[{i}]", v, lo, hi) for i, v in enumerate(value)])


def _seed(seed):
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected an int >= 0, got {seed!r}")
    return np.random.default_rng(int(seed))


def _bool(name, value):
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected true or false, got {value!r}")
    return bool(value)


def _shell(x0, y0, x1, y1, h, t, walls, textured_walls, ceiling, textured_floor=False):
    """Wall, floor and ceiling slabs around the interior ``[x0, x1] x [y0, y1] x [0, h]``."""
    boxes = [Box.from_bounds((x0 - t, y0 - t, -t), (x1 + t, y1 + t, 0.0), "floor", textured_floor)]
    if ceiling:
        boxes.append(Box.from_bounds((x0 - t, y0 - t, h), (x1 + t, y1 + t, h + t), "ceiling", False))
    slabs = {
        "west": ((x0 - t, y0 - t, -t), (x0, y1 + t, h + t)),
        "east": ((x1, y0 - t, -t), (x1 + t, y1 + t, h + t)),
        "south": ((x0 - t, y0 - t, -t), (x1 + t, y0, h + t)),
        "north": ((x0 - t, y1, -t), (x1 + t, y1 + t, h + t)),
    }
    for name in walls:
        boxes.append(Box.from_bounds(*slabs[name], "wall", name in textured_walls))
    return boxes


def _wall_names(name, value):
    if isinstance(value, str) or not hasattr(value, "__iter__"):
        raise ValueError(f"{name}: expected a list of wall names from {list(WALL_NAMES)}, got {value!r}")
    out = tuple(value)
    for w in out:
        if w not in WALL_NAMES:
            raise ValueError(f"{name}: unknown wall {w!r}; expected names from {list(WALL_NAMES)}")
    return out


def room(
    size=(6.0, 6.0, 3.0),
    wall_thickness=0.1,
    ceiling=True,
    textured_walls=WALL_NAMES,
    textured_floor=False,
    furniture=0,
    furniture_min_size=(0.4, 0.4, 0.4),
    furniture_max_size=(1.5, 1.5, 1.2),
    furniture_boxes=(),
    furniture_textured=True,
    seed=0,
):
    """Closed box room with an open interior and optional furniture boxes.

    Parameters
    ----------
    size : (3,) float, m
        Interior ``(x, y, z)``; the free interior is ``[0, size]``.
    wall_thickness : float, m, > 0
    ceiling : bool
    textured_walls : sequence of str
        Walls (``west`` x-, ``east`` x+, ``south`` y-, ``north`` y+) tagged "textured".
    textured_floor : bool
    furniture : int >= 0
        Number of random furniture boxes standing on the floor (uniform sizes between
        ``furniture_min_size`` and ``furniture_max_size``, m; uniform positions inside the room).
    furniture_boxes : sequence of ``[[x0, y0, z0], [x1, y1, z1]]``, m
        Explicit furniture boxes (lower and upper corners), added to the random ones.
    furniture_textured : bool
    seed : int >= 0
        Seed of the random furniture.
    """
    rng = _seed(seed)
    sx, sy, sz = _vec("size", size, lo=0.2)
    t = _num("wall_thickness", wall_thickness, 0.0, 10.0)
    n = _num("furniture", furniture, 0, MAX_BOXES, lo_open=False, integer=True)
    lo_s = _vec("furniture_min_size", furniture_min_size)
    hi_s = _vec("furniture_max_size", furniture_max_size)
    if np.any(hi_s < lo_s):
        raise ValueError("furniture_max_size: must be >= furniture_min_size on every axis")
    if n and np.any(hi_s >= (sx, sy, sz)):
        raise ValueError(f"furniture_max_size: must be smaller than size {[sx, sy, sz]}")
    ftex = _bool("furniture_textured", furniture_textured)
    boxes = _shell(
        0.0, 0.0, sx, sy, sz, t, WALL_NAMES, _wall_names("textured_walls", textured_walls),
        _bool("ceiling", ceiling), _bool("textured_floor", textured_floor),
    )
    ext = lo_s + (hi_s - lo_s) * rng.random((n, 3))
    xy = rng.random((n, 2)) * (np.array([sx, sy]) - ext[:, :2])
    for e, p in zip(ext, xy):
        boxes.append(Box.from_bounds((p[0], p[1], -t / 2), (p[0] + e[0], p[1] + e[1], e[2]), "furniture", ftex))
    if not _is_sequence(furniture_boxes):
        raise ValueError(f"furniture_boxes: expected a list of [lower, upper] pairs, got {furniture_boxes!r}")
    if len(furniture_boxes) > MAX_BOXES:
        raise ValueError(f"furniture_boxes: at most {MAX_BOXES} boxes")
    for i, fb in enumerate(furniture_boxes):
        if not _is_sequence(fb) or len(fb) != 2:
            raise ValueError(f"furniture_boxes[{i}]: expected [lower, upper], got {fb!r}")
        lo = _vec(f"furniture_boxes[{i}][0]", fb[0], lo=-1e4)
        hi = _vec(f"furniture_boxes[{i}][1]", fb[1], lo=-1e4)
        if not np.all(hi > lo):
            raise ValueError(f"furniture_boxes[{i}]: upper must exceed lower on every axis")
        boxes.append(Box.from_bounds(lo, hi, "furniture", ftex))
    return assemble("room", boxes, [[0.0, 0.0, 0.0], [sx, sy, sz]])


def two_walls(length=10.0, width=6.0, height=3.0, wall_thickness=0.1, seed=0):
    """The paper's Fig. 3 two-wall setting: a floor and two parallel textured walls.

    The walls run along +x at ``y = 0`` (south) and ``y = width`` (north); the free interior is
    ``[0, length] x [0, width] x [0, height]`` (m). The ends and the top are open.

    Parameters
    ----------
    length, width, height : float, m, > 0
    wall_thickness : float, m, > 0
    seed : int >= 0
        Unused (the scene is deterministic); kept for a uniform signature.
    """
    _seed(seed)
    L = _num("length", length, 0.2, 1e4)
    W = _num("width", width, 0.2, 1e4)
    H = _num("height", height, 0.2, 1e4)
    t = _num("wall_thickness", wall_thickness, 0.0, 10.0)
    boxes = _shell(0.0, 0.0, L, W, H, t, ("south", "north"), ("south", "north"), False)
    return assemble("two_walls", boxes, [[0.0, 0.0, 0.0], [L, W, H]])


def four_walls(size=(8.0, 8.0, 3.0), wall_thickness=0.1, ceiling=False, seed=0):
    """The paper's Fig. 3 four-wall setting: a room whose four walls are all textured.

    Parameters
    ----------
    size : (3,) float, m
        Interior ``(x, y, z)``; the free interior is ``[0, size]``.
    wall_thickness : float, m, > 0
    ceiling : bool
        Close the top (untextured).
    seed : int >= 0
        Unused (deterministic scene).
    """
    _seed(seed)
    sx, sy, sz = _vec("size", size, lo=0.2)
    t = _num("wall_thickness", wall_thickness, 0.0, 10.0)
    boxes = _shell(0.0, 0.0, sx, sy, sz, t, WALL_NAMES, WALL_NAMES, _bool("ceiling", ceiling))
    return assemble("four_walls", boxes, [[0.0, 0.0, 0.0], [sx, sy, sz]])


def corridor(
    shape="L",
    width=2.0,
    height=3.0,
    arm_length=8.0,
    wall_thickness=0.1,
    branch_angle_deg=60.0,
    textured_walls=True,
    ceiling=True,
    seed=0,
):
    """An L- or Y-shaped corridor.

    ``shape="L"``: arm 1 runs along +x over ``[0, arm_length] x [0, width]``, arm 2 along +y
    over ``[arm_length - width, arm_length] x [0, arm_length]``; the inside corner is one solid
    block. ``shape="Y"``: three arms of length ``arm_length`` leave the origin, the stem along
    -x and two branches at ``+-branch_angle_deg`` from +x; the space between arms is filled with
    rotated solid boxes, the arm ends are capped. Points of the bounds outside the corridor are
    inside solids (invalid), except far pockets beyond the Y's walls, which no path reaches.

    Parameters
    ----------
    shape : "L" or "Y"
    width : float, m, > 0
        Corridor width (wall to wall).
    height : float, m, > 0
    arm_length : float, m, > width
    wall_thickness : float, m, > 0
    branch_angle_deg : float, degrees in [45, 90] (Y only)
    textured_walls : bool
        Tag the corridor walls "textured" (floor and ceiling never are).
    ceiling : bool
    seed : int >= 0
        Unused (deterministic scene).
    """
    _seed(seed)
    if shape not in ("L", "Y"):
        raise ValueError(f"shape: expected 'L' or 'Y', got {shape!r}")
    w = _num("width", width, 0.2, 1e3)
    h = _num("height", height, 0.2, 1e3)
    L = _num("arm_length", arm_length, 0.2, 1e4)
    t = _num("wall_thickness", wall_thickness, 0.0, 10.0)
    beta = _num("branch_angle_deg", branch_angle_deg, 45.0, 90.0, lo_open=False)
    tex = _bool("textured_walls", textured_walls)
    ceil = _bool("ceiling", ceiling)
    if L <= w:
        raise ValueError(f"arm_length: must exceed width ({w}), got {arm_length!r}")
    if shape == "L":
        boxes = _shell(0.0, 0.0, L, L, h, t, WALL_NAMES, WALL_NAMES if tex else (), ceil)
        # The inside corner: one block reaching half-way into the outer walls, floor and ceiling,
        # so its faces that touch them are strictly inside a solid (no landmarks there).
        boxes.append(Box.from_bounds((-t / 2, w, -t / 2), (L - w, L + t / 2, h + t / 2), "wall", tex))
        return assemble("corridor", boxes, [[0.0, 0.0, 0.0], [L, L, h]])

    angles = np.radians([-beta, beta, 180.0])  # sorted counter-clockwise
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    normals = np.stack([-dirs[:, 1], dirs[:, 0]], axis=1)  # left of each arm
    depth = 2 * L + w
    reach = L + t + w
    zr = (-t / 2, h + t / 2)
    boxes = []
    for i in range(3):
        a, b = i, (i + 1) % 3
        # P: corner where arm a's left wall meets arm b's right wall.
        A = np.stack([dirs[a], -dirs[b]], axis=1)
        rhs = -(w / 2) * normals[b] - (w / 2) * normals[a]
        s = np.linalg.solve(A, rhs)
        P = s[0] * dirs[a] + (w / 2) * normals[a]
        boxes.append(Box.oriented((0, 0), zr, angles[a], (P @ dirs[a], reach), (w / 2, w / 2 + depth), "wall", tex))
        boxes.append(Box.oriented((0, 0), zr, angles[b], (P @ dirs[b], reach), (-w / 2 - depth, -w / 2), "wall", tex))
    for i in range(3):  # end caps
        boxes.append(Box.oriented((0, 0), zr, angles[i], (L, L + t), (-w / 2 - t, w / 2 + t), "wall", tex))
    corners = np.array([u * dirs[i] + v * normals[i] for i in range(3) for u in (0.0, L) for v in (-w / 2, w / 2)])
    lo_xy, hi_xy = corners.min(axis=0), corners.max(axis=0)
    pad = reach + t
    boxes.insert(0, Box.from_bounds((lo_xy[0] - pad, lo_xy[1] - pad, -t), (hi_xy[0] + pad, hi_xy[1] + pad, 0.0), "floor"))
    if ceil:
        boxes.insert(1, Box.from_bounds((lo_xy[0] - pad, lo_xy[1] - pad, h), (hi_xy[0] + pad, hi_xy[1] + pad, h + t), "ceiling"))
    return assemble("corridor", boxes, [[lo_xy[0], lo_xy[1], 0.0], [hi_xy[0], hi_xy[1], h]])


def warehouse(
    size=(25.0, 50.0, 6.0),
    rows=6,
    segments=3,
    shelf_depth=1.0,
    shelf_height=4.0,
    cross_aisle=3.0,
    end_aisle=3.0,
    textured_fraction=0.5,
    textured_walls=False,
    wall_thickness=0.2,
    ceiling=True,
    seed=0,
):
    """A large hall with rows of shelves.

    Shelf rows run along +y, evenly spaced in x (row ``i`` centred at
    ``x = size_x * (i + 0.5) / rows``); each row is split into ``segments`` solid shelf boxes
    separated by cross aisles. Each shelf box is tagged "textured" with probability
    ``textured_fraction`` (seeded), the walls only if ``textured_walls``.

    Parameters
    ----------
    size : (3,) float, m
        Hall interior ``(x, y, z)``, about 25 x 50 x 6 m.
    rows, segments : int >= 1
    shelf_depth, shelf_height : float, m, > 0 (``shelf_height <= size_z``)
    cross_aisle, end_aisle : float, m, >= 0
        Gap between shelf segments in a row; gap between the rows' ends and the end walls.
    textured_fraction : float in [0, 1]
    textured_walls : bool
    wall_thickness : float, m, > 0
    ceiling : bool
    seed : int >= 0
        Seed of the textured-shelf draw.
    """
    rng = _seed(seed)
    sx, sy, sz = _vec("size", size, lo=0.2)
    nr = _num("rows", rows, 1, 200, lo_open=False, integer=True)
    ns = _num("segments", segments, 1, 200, lo_open=False, integer=True)
    d = _num("shelf_depth", shelf_depth, 0.0, 100.0)
    hs = _num("shelf_height", shelf_height, 0.0, sz)
    ca = _num("cross_aisle", cross_aisle, 0.0, 1e3, lo_open=False)
    ea = _num("end_aisle", end_aisle, 0.0, 1e3, lo_open=False)
    frac = _num("textured_fraction", textured_fraction, 0.0, 1.0, lo_open=False)
    t = _num("wall_thickness", wall_thickness, 0.0, 10.0)
    pitch = sx / nr
    if d >= pitch:
        raise ValueError(f"shelf_depth: must be smaller than the row pitch size_x / rows = {pitch:.3g} m")
    seg_len = (sy - 2 * ea - (ns - 1) * ca) / ns
    if seg_len <= 0:
        raise ValueError("segments: the shelves do not fit: size_y - 2 end_aisle - (segments - 1) cross_aisle <= 0")
    tex_walls = WALL_NAMES if _bool("textured_walls", textured_walls) else ()
    boxes = _shell(0.0, 0.0, sx, sy, sz, t, WALL_NAMES, tex_walls, _bool("ceiling", ceiling))
    textured = rng.random((nr, ns)) < frac
    for i in range(nr):
        xc = sx * (i + 0.5) / nr
        for j in range(ns):
            y0 = ea + j * (seg_len + ca)
            boxes.append(Box.from_bounds((xc - d / 2, y0, -t / 2), (xc + d / 2, y0 + seg_len, hs), "shelf", bool(textured[i, j])))
    return assemble("warehouse", boxes, [[0.0, 0.0, 0.0], [sx, sy, sz]])


#: Name -> scene function, the values accepted by ``scene.builtin``.
BUILTIN_SCENES = {
    "room": room,
    "two_walls": two_walls,
    "four_walls": four_walls,
    "corridor": corridor,
    "warehouse": warehouse,
}
