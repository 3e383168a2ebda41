"""Tests of scenes/: built-in scenes, mesh files, landmarks, collision checking, occlusion."""

import logging
import math

import numpy as np
import pytest
import trimesh
from scipy.spatial.distance import pdist

from field.rotations import so3_exp, yaw_to_matrix
from scenes import (
    BUILTIN_SCENES,
    HAS_EMBREE,
    Box,
    CollisionChecker,
    Occlusion,
    corridor,
    four_walls,
    load_landmarks,
    load_mesh,
    mesh_scene,
    points_in_boxes,
    reject_inside,
    room,
    sample_landmarks,
    select_min_spacing,
    two_walls,
    warehouse,
)
from scenes.geometry import assemble
from scenes.tolerances import GRID_SAFETY

#: Offset (m) from a contact configuration used by the golden collision tests: far larger than
#: fcl's numerical tolerance, far smaller than any geometric feature.
CONTACT_EPS = 1e-3
#: Agreement of a golden clearance with its analytic value (m).
CLEARANCE_TOL = 1e-7
#: A sampled landmark lies on its face's plane to within this (m).
ON_FACE_TOL = 1e-9

ROOM_FURNISHED = dict(furniture=6, seed=4)


def _wall_scene():
    """A single 0.1 m wall slab whose front face is the plane x = 0."""
    return assemble("wall", [Box.from_bounds((0.0, -2.0, -2.0), (0.1, 2.0, 2.0), "wall", True)],
                    [[-3.0, -2.0, -2.0], [0.1, 2.0, 2.0]])


def _random_poses(bounds, n, seed):
    rng = np.random.default_rng(seed)
    P = bounds[0] + rng.random((n, 3)) * (bounds[1] - bounds[0])
    R = so3_exp(rng.normal(size=(n, 3)) * 2.0)
    return P, R


# ----------------------------------------------------------------------------- built-in scenes
@pytest.mark.parametrize("name", sorted(BUILTIN_SCENES))
def test_builtin_scene_interior_is_free_and_outside_faces_leave_bounds(name):
    g = BUILTIN_SCENES[name]()
    assert isinstance(g.mesh, trimesh.Trimesh)
    assert len(g.face_labels) == len(g.textured) == len(g.mesh.faces)
    assert g.solids_cover_mesh and len(g.mesh.faces) == 12 * len(g.solids)
    assert np.any(g.textured)
    # A point 0.3 m above the floor near the first corner of the bounds (inside every scene's
    # free interior except the Y corridor, whose bounds corner is inside a wedge) is free.
    lo, hi = g.bounds
    if name != "corridor":
        assert not points_in_boxes([lo + 0.3], g.solids)[0]
    # The floor slab lies below the bounds: a point 1 cm below z = 0 is inside a solid.
    assert points_in_boxes([[(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, -0.01]], g.solids)[0]


def test_builtin_scenes_are_deterministic_per_seed():
    a, b, c = room(furniture=4, seed=1), room(furniture=4, seed=1), room(furniture=4, seed=2)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    assert not np.array_equal(a.mesh.vertices, c.mesh.vertices)
    wa, wb = warehouse(seed=5), warehouse(seed=6)
    assert not np.array_equal(wa.textured, wb.textured)


def test_two_and_four_walls_texture_exactly_their_walls():
    g = two_walls()
    assert set(g.face_labels[g.textured]) == {"wall"} and np.all(g.textured[g.face_labels == "wall"])
    assert np.sum(g.face_labels == "wall") == 2 * 12
    g = four_walls()
    assert np.sum(g.textured) == 4 * 12


def test_l_corridor_free_space_is_the_two_arms():
    g = corridor(shape="L", width=2.0, arm_length=8.0)
    pts = np.array([[1.0, 1.0, 1.0], [7.0, 1.0, 1.0], [7.0, 7.0, 1.0], [3.0, 5.0, 1.0], [5.9, 2.1, 1.0]])
    np.testing.assert_array_equal(points_in_boxes(pts, g.solids), [False, False, False, True, True])


def test_y_corridor_arms_are_free_and_wedges_solid():
    w, L = 2.0, 8.0
    g = corridor(shape="Y", width=w, arm_length=L, branch_angle_deg=60.0)
    for ang in (-60.0, 60.0, 180.0):
        d = np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang)), 0.0])
        n = np.array([-d[1], d[0], 0.0])
        s = np.linspace(0.0, L - 0.05, 40)[:, None]
        centre = s * d + [0.0, 0.0, 1.5]
        assert not points_in_boxes(centre, g.solids).any()
        assert not points_in_boxes(centre + 0.95 * (w / 2) * n, g.solids).any()
        beyond = centre[10:] + 1.05 * (w / 2) * n  # just past the wall (away from the junction)
        assert points_in_boxes(beyond, g.solids).all()
        assert points_in_boxes([(L + 0.05) * d + [0.0, 0.0, 1.5]], g.solids)[0]  # end cap


@pytest.mark.parametrize(
    "fn, kwargs, name",
    [
        (room, {"size": [1.0, -2.0, 3.0]}, "size[1]"),
        (room, {"textured_walls": ["up"]}, "textured_walls"),
        (room, {"furniture": 2.5}, "furniture"),
        (corridor, {"shape": "Z"}, "shape"),
        (corridor, {"width": 5.0, "arm_length": 4.0}, "arm_length"),
        (corridor, {"shape": "Y", "branch_angle_deg": 30.0}, "branch_angle_deg"),
        (warehouse, {"rows": 40}, "shelf_depth"),
        (warehouse, {"segments": 200}, "segments"),
        (two_walls, {"seed": -1}, "seed"),
    ],
)
def test_builtin_bad_parameters_name_the_parameter(fn, kwargs, name):
    with pytest.raises(ValueError) as exc:
        fn(**kwargs)
    assert str(exc.value).startswith(name + ":")


# ----------------------------------------------------------------------------- mesh files
@pytest.mark.parametrize("ext", ["obj", "stl", "ply", "glb", "off"])
def test_load_mesh_formats_scale_and_transform(tmp_path, ext):
    g = room(size=(2.0, 3.0, 1.0))
    path = tmp_path / f"room.{ext}"
    g.mesh.export(path)
    T = np.eye(4)
    T[:3, 3] = (10.0, 0.0, -1.0)
    m = load_mesh(path, scale=2.0, transform=T)
    assert len(m.faces) == len(g.mesh.faces)
    np.testing.assert_allclose(m.bounds, 2.0 * g.mesh.bounds + T[:3, 3], atol=1e-5)  # float32 formats


def test_mesh_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_mesh(tmp_path / "missing.obj")
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(ValueError):
        load_mesh(bad)
    good = tmp_path / "good.obj"
    room().mesh.export(good)
    with pytest.raises(ValueError, match="transform"):
        load_mesh(good, transform=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 1]])
    with pytest.raises(ValueError, match="scale"):
        load_mesh(good, scale=0.0)


# ----------------------------------------------------------------------------- landmarks
def test_sample_landmarks_on_exposed_surfaces_with_spacing():
    g = room(**ROOM_FURNISHED)
    pts, faces = sample_landmarks(g, 1500, seed=3, min_spacing=0.1)
    assert pts.shape == (1500, 3) and faces.shape == (1500,)
    tri = g.mesh.triangles[faces]
    normal = g.mesh.face_normals[faces]
    assert np.abs(np.einsum("ij,ij->i", pts - tri[:, 0], normal)).max() < ON_FACE_TOL
    assert not points_in_boxes(pts, g.solids).any()
    assert np.all((pts >= g.bounds[0] - 1e-9) & (pts <= g.bounds[1] + 1e-9))
    assert pdist(pts).min() >= 0.1
    again, _ = sample_landmarks(g, 1500, seed=3, min_spacing=0.1)
    other, _ = sample_landmarks(g, 1500, seed=4, min_spacing=0.1)
    np.testing.assert_array_equal(pts, again)
    assert not np.array_equal(pts, other)


def test_sample_landmarks_textured_only_and_density():
    g = room(textured_walls=["north"])
    _, faces = sample_landmarks(g, 500, seed=0, textured_only=True)
    assert np.all(g.textured[faces])
    assert np.all(g.face_labels[faces] == "wall")
    _, faces = sample_landmarks(g, 2000, seed=0, density={"floor": 0.0, "ceiling": 3.0})
    labels = g.face_labels[faces]
    assert not np.any(labels == "floor")
    # ceiling area 36 m2 x 3 vs walls 72 m2 x 1: expect 60% ceiling (binomial sd ~1.1%)
    assert abs(np.mean(labels == "ceiling") - 0.6) < 0.05
    with pytest.raises(ValueError, match="density.roof"):
        sample_landmarks(g, 10, density={"roof": 1.0})


def test_sample_landmarks_warns_when_spacing_leaves_too_few(caplog):
    g = four_walls(size=(2.0, 2.0, 1.0))
    with caplog.at_level(logging.WARNING, logger="scenes.landmarks"):
        pts, _ = sample_landmarks(g, 10_000, seed=0, min_spacing=0.5, textured_only=True)
    assert 0 < len(pts) < 10_000
    assert pdist(pts).min() >= 0.5
    assert "only" in caplog.text


def test_select_min_spacing_is_maximal_and_independent():
    rng = np.random.default_rng(0)
    pts = rng.random((3000, 3)) * 2.0
    r = 0.15
    keep = select_min_spacing(pts, r, seed=1)
    assert pdist(pts[keep]).min() >= r
    dropped = np.setdiff1d(np.arange(len(pts)), keep)
    d = np.linalg.norm(pts[dropped, None] - pts[None, keep], axis=2).min(axis=1)
    assert np.all(d < r)  # maximal: every dropped point has a kept neighbour within r


def test_load_landmarks_text_npy_and_header(tmp_path):
    pts = np.array([[0.0, 1.0, 2.0], [3.0, 4.0, 5.5], [-1.0, 0.25, 9.0]])
    a = tmp_path / "a.txt"
    a.write_text("# 3\n" + "\n".join(" ".join(map(str, p)) for p in pts) + "\n")
    b = tmp_path / "b.txt"
    b.write_text("# a comment\n\n" + "\n".join(" ".join(map(str, p)) for p in pts))
    c = tmp_path / "c.npy"
    np.save(c, pts)
    for f in (a, b, c):
        np.testing.assert_array_equal(load_landmarks(f), pts)
    bad = tmp_path / "bad.txt"
    bad.write_text("# 4\n" + "\n".join(" ".join(map(str, p)) for p in pts))
    with pytest.raises(ValueError, match="header says 4"):
        load_landmarks(bad)
    bad.write_text("1 2\n")
    with pytest.raises(ValueError, match="line 1"):
        load_landmarks(bad)
    np.save(tmp_path / "d.npy", np.zeros((4, 2)))
    with pytest.raises(ValueError, match="shape"):
        load_landmarks(tmp_path / "d.npy")
    with pytest.raises(FileNotFoundError):
        load_landmarks(tmp_path / "none.txt")


def test_reject_inside_counts_and_warns(caplog):
    g = warehouse()
    shelf = next(b for b in g.solids if b.label == "shelf")
    pts = np.array([shelf.center, [12.5, 1.0, 1.0], shelf.upper, np.asarray(shelf.center) + 0.1])
    with caplog.at_level(logging.WARNING, logger="scenes.landmarks"):
        kept, keep = reject_inside(pts, g.solids)
    # the centre and a point near it are inside; a free point and a box corner (on its surface) are not
    np.testing.assert_array_equal(keep, [False, True, True, False])
    assert len(kept) == 2 and "rejected 2 of 4" in caplog.text


# ----------------------------------------------------------------------------- collision
@pytest.mark.parametrize("cover", [True, False])
def test_golden_sphere_touching_a_wall(cover):
    g = _wall_scene()
    cc = CollisionChecker(g.mesh, g.solids, shape="sphere", radius=0.2, margin=0.05, bounds=g.bounds,
                          solids_cover_mesh=cover)
    R = 0.25
    assert cc.clearance([-R, 0.0, 0.0]) == pytest.approx(R, abs=CLEARANCE_TOL)
    assert cc.clearance([-1.0, 0.5, 0.3]) == pytest.approx(1.0, abs=CLEARANCE_TOL)
    assert cc.is_valid([-R - CONTACT_EPS, 0.0, 0.0])
    assert not cc.is_valid([-R + CONTACT_EPS, 0.0, 0.0])
    xs = np.linspace(-1.0, -0.01, 200)
    P = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], axis=1)
    expected = xs < -R  # no sample within 1e-3 of contact: spacing 5e-3 starting at -1
    assert np.min(np.abs(xs + R)) > 1e-4
    np.testing.assert_array_equal(cc.is_valid_many(P), expected)
    np.testing.assert_array_equal([cc.is_valid(p) for p in P], expected)


def test_golden_sphere_inside_a_box():
    box = Box.from_bounds((0.0, 0.0, 0.0), (2.0, 2.0, 2.0), "furniture")
    g = assemble("box", [box], [[-1.0, -1.0, -1.0], [3.0, 3.0, 3.0]])
    cc = CollisionChecker(g.mesh, g.solids, shape="sphere", radius=0.2, margin=0.05, bounds=g.bounds)
    surface_only = CollisionChecker(g.mesh, (), shape="sphere", radius=0.2, margin=0.05, bounds=g.bounds)
    centre = np.array([1.0, 1.0, 1.0])
    assert surface_only.is_valid(centre)  # fcl alone: a body wholly inside a closed mesh is "free"
    assert not cc.is_valid(centre)
    assert not cc.is_valid_many(centre[None])[0]
    assert cc.clearance(centre) == pytest.approx(-1.0, abs=CLEARANCE_TOL)
    assert cc.clearance([1.0, 1.0, 0.1]) == pytest.approx(-0.1, abs=CLEARANCE_TOL)
    assert cc.clearance([1.0, 1.0, 2.5]) == pytest.approx(0.5, abs=CLEARANCE_TOL)
    assert cc.clearance([1.0, 1.0, 2.0]) == pytest.approx(0.0, abs=CLEARANCE_TOL)


def test_robot_inside_a_shelf_collides():
    g = warehouse()
    shelf = next(b for b in g.solids if b.label == "shelf")
    inside = np.asarray(shelf.center)
    assert shelf.half_extents[0] > 0.3  # the body fits wholly inside the shelf
    for kw in (dict(shape="sphere", radius=0.2), dict(shape="box", size=(0.3, 0.3, 0.2)),
               dict(shape="capsule", radius=0.1, length=0.3)):
        cc = CollisionChecker(g.mesh, g.solids, margin=0.05, bounds=g.bounds, solids_cover_mesh=True, **kw)
        assert not cc.is_valid(inside)
        assert not cc.is_valid_many(inside[None])[0]
        assert CollisionChecker(g.mesh, (), margin=0.05, bounds=g.bounds, **kw).is_valid(inside)


def test_golden_box_robot_orientation_matters():
    g = _wall_scene()
    cc = CollisionChecker(g.mesh, g.solids, shape="box", size=(1.0, 0.2, 0.2), margin=0.0, bounds=g.bounds)
    p = np.array([-0.4, 0.0, 0.0])
    along_x, along_y = yaw_to_matrix(0.0, np.eye(3)), yaw_to_matrix(math.pi / 2, np.eye(3))
    assert not cc.is_valid(p, along_x)  # reaches x = +0.1: through the wall face at x = 0
    assert cc.is_valid(p, along_y)  # reaches x = -0.3
    assert cc.is_valid([-0.5 - CONTACT_EPS, 0.0, 0.0], along_x)
    assert not cc.is_valid([-0.5 + CONTACT_EPS, 0.0, 0.0], along_x)
    np.testing.assert_array_equal(cc.is_valid_many(np.stack([p, p]), np.stack([along_x, along_y])), [False, True])


def test_golden_capsule_on_a_floor():
    floor = Box.from_bounds((-2.0, -2.0, -0.1), (2.0, 2.0, 0.0), "floor")
    g = assemble("floor", [floor], [[-2.0, -2.0, 0.0], [2.0, 2.0, 2.0]])
    cc = CollisionChecker(g.mesh, g.solids, shape="capsule", radius=0.1, length=1.0, margin=0.0, bounds=g.bounds)
    upright = np.eye(3)
    lying = so3_exp(np.array([math.pi / 2, 0.0, 0.0]))  # body z along world -y
    assert cc.is_valid([0.0, 0.0, 0.6 + CONTACT_EPS], upright)
    assert not cc.is_valid([0.0, 0.0, 0.6 - CONTACT_EPS], upright)
    assert cc.is_valid([0.0, 0.0, 0.1 + CONTACT_EPS], lying)
    assert not cc.is_valid([0.0, 0.0, 0.1 - CONTACT_EPS], lying)


def test_out_of_bounds_is_invalid_and_bad_inputs_raise():
    g = room()
    cc = CollisionChecker(g.mesh, g.solids, radius=0.2, bounds=g.bounds)
    assert cc.is_valid([3.0, 3.0, 1.5]) and not cc.is_valid([3.0, 3.0, 3.5])
    np.testing.assert_array_equal(cc.is_valid_many([[3.0, 3.0, 1.5], [-1.0, 3.0, 1.5]]), [True, False])
    with pytest.raises(ValueError, match="rotations"):
        cc.is_valid_many(np.zeros((2, 3)), np.ones((2, 3, 3)))
    with pytest.raises(ValueError, match="positions"):
        cc.is_valid_many(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="position"):
        cc.is_valid([1.0, np.nan, 1.0])
    with pytest.raises(ValueError, match="size"):
        CollisionChecker(g.mesh, g.solids, shape="box")
    with pytest.raises(ValueError, match="length"):
        CollisionChecker(g.mesh, g.solids, shape="capsule", radius=0.1)


def _mesh_file_scene(tmp_path):
    g = room(**ROOM_FURNISHED)
    path = tmp_path / "room.ply"
    g.mesh.export(path)
    furniture = [Box.from_bounds(b.lower, b.upper, "solid", True) for b in g.solids if b.label == "furniture"]
    return mesh_scene(path, solids=furniture), g


@pytest.mark.parametrize(
    "scene, robot",
    [
        ("room", dict(shape="sphere", radius=0.2, margin=0.05)),
        ("warehouse", dict(shape="box", size=(0.6, 0.4, 0.3), margin=0.05)),
        ("corridor_y", dict(shape="capsule", radius=0.15, length=0.5, margin=0.05)),
        ("corridor_y", dict(shape="box", size=(0.8, 0.3, 0.3), margin=0.05)),  # SAT vs rotated solids
        ("mesh_file", dict(shape="sphere", radius=0.25, margin=0.05)),
    ],
)
@pytest.mark.slow
def test_is_valid_many_equals_is_valid_on_10000_poses(tmp_path, scene, robot):
    if scene == "mesh_file":
        g, _ = _mesh_file_scene(tmp_path)
        assert not g.solids_cover_mesh
    else:
        g = {"room": lambda: room(**ROOM_FURNISHED), "warehouse": warehouse,
             "corridor_y": lambda: corridor(shape="Y")}[scene]()
    bounds = g.bounds + [[-0.2, -0.2, -0.2], [0.2, 0.2, 0.2]]  # some poses out of the bounds
    cc = CollisionChecker(g.mesh, g.solids, bounds=g.bounds, solids_cover_mesh=g.solids_cover_mesh, **robot)
    P, R = _random_poses(bounds, 10_000, seed=7)
    many = cc.is_valid_many(P, R)
    single = np.array([cc.is_valid(p, r) for p, r in zip(P, R)])
    np.testing.assert_array_equal(many, single)
    stats = cc.last_stats
    assert 0.05 < many.mean() < 0.95  # both outcomes well represented
    assert stats["fcl"] < 0.5 * stats["poses"]  # the vectorized pre-pass decides most poses
    assert stats["out_of_bounds"] > 0 and stats["inside_solid"] > 0


def test_distance_grid_bounds_bracket_the_true_clearance(tmp_path):
    g, _ = _mesh_file_scene(tmp_path)
    cc = CollisionChecker(g.mesh, g.solids, radius=0.2, bounds=g.bounds)
    P, _ = _random_poses(g.bounds, 3000, seed=2)
    P = P[~cc.inside_solid(P)]
    lower, upper = cc.distance_bounds(P)
    true = cc.clearance(P)
    assert np.all(lower <= true + GRID_SAFETY) and np.all(true <= upper + GRID_SAFETY)
    assert np.median(upper - lower) < 0.5  # informative, not just (-inf, inf)


def test_exact_box_distance_matches_fcl_clearance():
    g = corridor(shape="Y")
    cc = CollisionChecker(g.mesh, g.solids, radius=0.2, bounds=g.bounds, solids_cover_mesh=True)
    P, _ = _random_poses(g.bounds, 2000, seed=3)
    P = P[~cc.inside_solid(P)]
    np.testing.assert_allclose(cc.box_distance(P), cc.clearance(P), atol=CLEARANCE_TOL)


# ----------------------------------------------------------------------------- occlusion
ENGINES = ["triangle"] + (["embree"] if HAS_EMBREE else [])


@pytest.mark.parametrize("engine", ENGINES)
def test_landmark_behind_a_wall_is_invisible(engine):
    g = _wall_scene()  # wall slab 0 <= x <= 0.1
    occ = Occlusion(g.mesh, engine=engine)
    assert occ.engine == engine
    cams = np.array([[-2.0, 0.0, 0.0], [-2.0, 1.0, 0.5]])
    lms = np.array([
        [0.0, 0.3, 0.2],    # on the wall's front face: in plain view
        [0.1, 0.3, 0.2],    # on its back face: hidden by the wall
        [1.0, 0.0, 0.0],    # behind the wall
        [-1.0, 0.5, 0.0],   # in free space in front
        [-0.5, 5.0, 0.0],   # beside the wall: the ray stays at x < 0
    ])
    vis = occ.visible(cams, lms)
    assert vis.shape == (2, 5) and vis.dtype == bool
    np.testing.assert_array_equal(vis, [[True, False, False, True, True]] * 2)


@pytest.mark.parametrize("engine", ENGINES)
def test_occlusion_by_shelves_matches_engines_and_geometry(engine):
    g = warehouse()
    occ = Occlusion(g.mesh, engine=engine)
    shelf = next(b for b in g.solids if b.label == "shelf")
    c = np.asarray(shelf.center)
    hx = shelf.half_extents[0]
    cam = np.array([[c[0] - hx - 1.0, c[1], 1.0]])
    front = [c[0] - hx, c[1], 1.0]   # facing the camera
    back = [c[0] + hx, c[1], 1.0]    # other side of the same shelf
    np.testing.assert_array_equal(occ.visible(cam, np.array([front, back])), [[True, False]])


@pytest.mark.skipif(not HAS_EMBREE, reason="embreex not installed")
def test_embree_and_triangle_engines_agree():
    g = room(**ROOM_FURNISHED)
    lm, _ = sample_landmarks(g, 300, seed=0)
    P, _ = _random_poses(g.bounds, 5, seed=1)
    a = Occlusion(g.mesh, engine="embree").visible(P, lm)
    b = Occlusion(g.mesh, engine="triangle").visible(P, lm)
    assert 0.05 < a.mean() < 0.95
    assert np.mean(a != b) < 0.005  # float32 Embree vs float64 numpy: only grazing rays may differ


def test_occlusion_falls_back_without_embree(monkeypatch):
    import scenes.occlusion as occ_mod

    monkeypatch.setattr(occ_mod, "HAS_EMBREE", False)
    g = _wall_scene()
    occ = occ_mod.Occlusion(g.mesh)  # engine="auto"
    assert occ.engine == "triangle"
    np.testing.assert_array_equal(occ.visible(np.array([[-2.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]])), [[False]])
    with pytest.raises(ValueError, match="embreex is not installed"):
        occ_mod.Occlusion(g.mesh, engine="embree")
