"""The ray-casting renderer (scenes.render, issue 27): depth against an independent ray cast,
the pixel convention against pycolmap's projection, determinism, a texture fixed to the
surface, SIFT on a rendered wall, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from scenes.builtin import room
from scenes.render import (
    AMBIENT,
    FLAT_ALBEDO,
    LIGHT_DIRECTION,
    TEXTURE_GAIN,
    Intrinsics,
    Renderer,
    poses_from_cam_from_world,
    render_images,
    solid_texture,
)
from scenes.tolerances import RENDER_MAX_PIXELS

SMALL = Intrinsics(fx=40.0, fy=42.0, cx=31.7, cy=23.2, width=64, height=48)


@pytest.fixture(scope="module")
def scene():
    """A 6 x 5 x 3 m room, north and west walls textured, one untextured box on the floor."""
    return room(size=(6.0, 5.0, 3.0), textured_walls=("north", "west"), furniture_boxes=[[[3.0, 2.0, 0.0],
                [3.8, 2.6, 0.9]]], furniture_textured=False)  # fmt: skip


@pytest.fixture(scope="module")
def renderer(scene):
    return Renderer(scene)


def look_at(centers, targets):
    """``R_world_cam (N, 3, 3)`` of cameras at ``centers`` looking at ``targets`` (x right, y down,
    z forward; world +z up)."""
    R = []
    for c, p in zip(np.atleast_2d(centers), np.atleast_2d(targets)):
        z = (p - c) / np.linalg.norm(p - c)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R.append(np.column_stack([x, np.cross(z, x), z]))
    return np.array(R)


def poses(n=3):
    c = np.array([[1.0, 1.0, 1.2], [4.5, 1.2, 1.6], [2.0, 3.9, 0.7]])[:n]
    p = np.array([[5.0, 4.0, 1.0], [0.5, 4.5, 2.0], [4.0, 0.0, 0.3]])[:n]
    return look_at(c, p), c


def reference_depth(mesh, R, c, K):
    """Camera z of the first hit of every pixel-centre ray, (H, W), by trimesh's numpy
    ray-triangle engine (all hits, nearest kept); inf where nothing is hit."""
    i, j = np.meshgrid(np.arange(K.width), np.arange(K.height))
    d_cam = np.stack([(i + 0.5 - K.cx) / K.fx, (j + 0.5 - K.cy) / K.fy, np.ones(i.shape)], axis=-1).reshape(-1, 3)
    d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
    d = d_cam @ R.T
    o = np.tile(c, (len(d), 1))
    loc, ray, _ = trimesh.ray.ray_triangle.RayMeshIntersector(mesh).intersects_location(o, d, multiple_hits=True)
    dist = np.full(len(d), np.inf)
    np.minimum.at(dist, ray, np.einsum("ij,ij->i", loc - o[ray], d[ray]))
    return (dist * d_cam[:, 2]).reshape(K.height, K.width)


def test_depth_at_pixel_centres_matches_a_plain_ray_cast(scene, renderer):
    R, c = poses()
    images, depth = renderer.render(R, c, SMALL, return_depth=True)
    assert images.shape == (3, 48, 64) and images.dtype == np.uint8
    assert depth.shape == (3, 48, 64) and depth.dtype == np.float32
    for k in range(3):
        ref = reference_depth(scene.mesh, R[k], c[k], SMALL)
        assert np.all(np.isfinite(ref))  # a closed room: every ray hits
        np.testing.assert_allclose(depth[k], ref, rtol=1e-6, atol=1e-6)
        face, dist = renderer.cast(R[k : k + 1], c[k : k + 1], SMALL)
        assert np.all(face >= 0)
        np.testing.assert_allclose(dist[0] * _ray_z(SMALL), ref, rtol=1e-9, atol=1e-9)


def _ray_z(K):
    i, j = np.meshgrid(np.arange(K.width), np.arange(K.height))
    d = np.stack([(i + 0.5 - K.cx) / K.fx, (j + 0.5 - K.cy) / K.fy, np.ones(i.shape)], axis=-1)
    return 1.0 / np.linalg.norm(d, axis=-1)


def test_background_is_black_and_depth_infinite():
    box = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    box.apply_translation((0.0, 0.0, 3.0))
    images, depth = Renderer(box).render(np.eye(3)[None], np.zeros((1, 3)), SMALL, return_depth=True)
    ref = reference_depth(box, np.eye(3), np.zeros(3), SMALL)
    assert np.array_equal(np.isinf(depth[0]), np.isinf(ref))
    assert 0 < np.isfinite(ref).sum() < ref.size
    np.testing.assert_allclose(depth[0][np.isfinite(ref)], ref[np.isfinite(ref)], rtol=1e-6)
    assert np.all(images[0][np.isinf(ref)] == 0)
    assert np.all(images[0][np.isfinite(ref)] > 0)


def test_known_points_land_in_the_pixel_their_projection_names():
    """Tiny marker cubes (half size 0.25 px at their depth) placed where pycolmap's projection
    puts them within 0.15 px of a pixel centre (i + 0.5, j + 0.5): exactly that pixel's ray hits
    each marker (with centres at integer coordinates every ray would miss it by >= 0.35 px)."""
    pycolmap = pytest.importorskip("pycolmap")
    K = SMALL
    cam = pycolmap.Camera.create_from_model_name(1, "PINHOLE", K.fx, K.width, K.height)
    cam.params = [K.fx, K.fy, K.cx, K.cy]
    R = look_at([[0.3, -0.2, 1.1]], [[1.0, 4.0, 1.6]])[0]
    c = np.array([0.3, -0.2, 1.1])
    rng = np.random.default_rng(5)
    pixels = [(0, 0), (47, 63), (10, 50), (30, 5), (24, 32), (40, 20)]  # (row, column), corners included
    meshes, centres = [], []
    for j, i in pixels:
        uv = np.array([i + 0.5, j + 0.5]) + rng.uniform(-0.15, 0.15, 2)
        z = rng.uniform(1.5, 3.0)
        x_cam = np.array([(uv[0] - K.cx) / K.fx * z, (uv[1] - K.cy) / K.fy * z, z])
        X = R @ x_cam + c
        half = 0.25 * z / max(K.fx, K.fy)
        cube = trimesh.creation.box(extents=(2 * half,) * 3)
        cube.apply_transform(np.block([[R, X[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
        meshes.append(cube)
        centres.append(X)
    back = trimesh.creation.box(extents=(40.0, 40.0, 0.1))
    back.apply_transform(np.block([[R, (R @ [0, 0, 8.0] + c)[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
    mesh = trimesh.util.concatenate(meshes + [back])
    face, _ = Renderer(mesh).cast(R[None], c[None], K)
    for k, X in enumerate(centres):
        u, v = cam.img_from_cam(R.T @ (X - c))
        col, row = int(math.floor(u)), int(math.floor(v))
        assert (row, col) == pixels[k]
        assert abs(u - (col + 0.5)) <= 0.5 and abs(v - (row + 0.5)) <= 0.5
        hits = np.argwhere((face[0] >= 12 * k) & (face[0] < 12 * (k + 1)))
        assert hits.tolist() == [[row, col]], (k, hits.tolist())


def test_poses_from_cam_from_world_inverts_the_pose():
    R, c = poses()
    P = np.concatenate([R.transpose(0, 2, 1), -np.einsum("nji,nj->ni", R, c)[:, :, None]], axis=2)
    R2, c2 = poses_from_cam_from_world(P)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(c2, c, atol=1e-12)


def test_deterministic_and_seeded(scene, renderer):
    R, c = poses()
    a = renderer.render(R, c, SMALL, seed=3)
    b = Renderer(scene).render(R, c, SMALL, seed=3)
    assert a.tobytes() == b.tobytes()
    assert np.array_equal(render_images(scene, R, c, SMALL, seed=3), a)
    other = renderer.render(R, c, SMALL, seed=4)
    face, _ = renderer.cast(R, c, SMALL)
    tex = scene.textured[face]
    assert tex.sum() > 1000 and (~tex).sum() > 1000
    assert np.mean(other[tex] != a[tex]) > 0.9  # the texture changes with the seed ...
    assert np.array_equal(other[~tex], a[~tex])  # ... the flat shading does not


def _lambert(normal):
    light = np.asarray(LIGHT_DIRECTION) / np.linalg.norm(LIGHT_DIRECTION)
    return AMBIENT + (1 - AMBIENT) * abs(float(np.dot(normal, light)))


def test_intensity_is_a_function_of_the_surface_point(scene, renderer):
    """Without the anti-aliasing fade every textured pixel is ``255 lambert (0.5 + 0.5 tanh(g
    noise(hit point)))`` and every untextured one ``255 lambert FLAT_ALBEDO``."""
    R, c = poses()
    images = renderer.render(R, c, SMALL, seed=7, antialias=False)
    face, dist = renderer.cast(R, c, SMALL)
    rays = _rays_world(R, SMALL)
    points = c[:, None, None, :] + rays * dist[..., None]
    normals = scene.mesh.face_normals[face]
    lam = np.vectorize(lambda *n: _lambert(np.array(n)))(normals[..., 0], normals[..., 1], normals[..., 2])
    noise = solid_texture(points.reshape(-1, 3), seed=7).reshape(face.shape)
    albedo = np.where(scene.textured[face], 0.5 + 0.5 * np.tanh(TEXTURE_GAIN * noise), FLAT_ALBEDO)
    expected = np.rint(255 * lam * albedo)
    assert np.max(np.abs(images - expected)) <= 1  # rounding of values at .5
    assert np.mean(images == expected) > 0.99


def _rays_world(R, K):
    i, j = np.meshgrid(np.arange(K.width), np.arange(K.height))
    d = np.stack([(i + 0.5 - K.cx) / K.fx, (j + 0.5 - K.cy) / K.fy, np.ones(i.shape)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.einsum("nab,hwb->nhwa", R, d)


@pytest.mark.parametrize("antialias", [False, True])
def test_same_surface_point_same_intensity_from_two_views(renderer, antialias):
    """Points on the textured north wall and west wall, each seen through the centre of pixel
    [24, 32] (the optical axis: cx = 32.5, cy = 24.5) from two views 2 m away at +-35 degrees:
    the same intensity (the light is fixed in the world; the views' footprints are equal)."""
    K = Intrinsics(fx=40.0, fy=40.0, cx=32.5, cy=24.5, width=64, height=48)
    values = []
    for P, n in (([2.2, 5.0, 1.4], [0, -1, 0]), ([4.1, 5.0, 2.1], [0, -1, 0]), ([0.0, 2.7, 1.0], [1, 0, 0])):
        P, n = np.array(P), np.array(n, dtype=float)
        side = np.cross(n, [0, 0, 1.0])
        cs = [P + 2.0 * (math.cos(math.radians(35)) * n + s * math.sin(math.radians(35)) * side) for s in (1, -1)]
        img = renderer.render(look_at(cs, [P, P]), np.array(cs), K, seed=2, antialias=antialias)
        assert img[0, 24, 32] == img[1, 24, 32]
        values.append(int(img[0, 24, 32]))
    assert len(set(values)) == 3  # textured: different points, different values


def test_sift_finds_many_keypoints_on_a_rendered_wall(renderer):
    pycolmap = pytest.importorskip("pycolmap")
    K = Intrinsics(fx=400.0, fy=400.0, cx=320.0, cy=240.0, width=640, height=480)
    R = look_at([[3.0, 2.5, 1.5]], [[3.0, 5.0, 1.5]])  # 2.5 m from the textured north wall
    img = renderer.render(R, np.array([[3.0, 2.5, 1.5]]), K)[0]
    opts = pycolmap.FeatureExtractionOptions()
    opts.num_threads = 1
    keypoints, _ = pycolmap.FeatureExtractor.create(opts).extract_from_uint8_array(img)
    assert len(keypoints) >= 1000


def test_intrinsics_of_mappings_and_objects():
    from field import PinholeCamera

    d = dict(fx=1.0, fy=2.0, cx=3.0, cy=4.0, width=5, height=6)
    assert Intrinsics.of(d) == Intrinsics(1.0, 2.0, 3.0, 4.0, 5, 6)
    assert Intrinsics.of(PinholeCamera(**d)) == Intrinsics(1.0, 2.0, 3.0, 4.0, 5, 6)
    with pytest.raises(ValueError, match=r"camera: expected pinhole intrinsics .*missing \['height'\]"):
        Intrinsics.of({k: v for k, v in d.items() if k != "height"})


def _bad(renderer, R, c, K, match):
    with pytest.raises(ValueError, match=match):
        renderer.render(R, c, K)


def test_bad_poses_name_the_argument_and_the_index(renderer):
    R, c = poses()
    _bad(renderer, R[:, :2], c, SMALL, r"^R_world_cam: expected shape \(N, 3, 3\), got \(3, 2, 3\)$")
    _bad(renderer, R, c[:, :2], SMALL, r"^t_world_cam: expected shape \(N, 3\), got \(3, 2\)$")
    _bad(renderer, R, c[:2], SMALL, r"^t_world_cam: 2 positions for 3 rotations in R_world_cam$")
    c_nan = c.copy()
    c_nan[1, 2] = np.nan
    _bad(renderer, R, c_nan, SMALL, r"^t_world_cam\[1\]: non-finite values$")
    R_inf = R.copy()
    R_inf[2, 0, 0] = np.inf
    _bad(renderer, R_inf, c, SMALL, r"^R_world_cam\[2\]: non-finite values$")
    R_bad = R.copy()
    R_bad[1] *= 1.01
    _bad(renderer, R_bad, c, SMALL, r"^R_world_cam\[1\]: not a rotation matrix")
    R_mirror = R.copy()
    R_mirror[0, :, 0] *= -1
    _bad(renderer, R_mirror, c, SMALL, r"^R_world_cam\[0\]: not a rotation matrix .*det = -1")
    _bad(renderer, "abc", c, SMALL, r"^R_world_cam: expected an array of numbers")


def test_pose_inside_a_wall_or_box_names_the_pose(renderer):
    R, c = poses()
    inside = c.copy()
    inside[2] = (3.4, 2.3, 0.5)  # in the furniture box
    _bad(renderer, R, inside, SMALL, r"^t_world_cam\[2\]: camera centre \[3.4, 2.3, 0.5\] lies inside a solid of the "
                                     r"scene \(1 of 3 poses do\)$")  # fmt: skip
    inside[1] = (-0.05, 2.0, 1.0)  # in the west wall (0.1 m thick)
    _bad(renderer, R, inside, SMALL, r"^t_world_cam\[1\]: camera centre \[-0.05, 2.0, 1.0\] .*\(2 of 3 poses do\)$")
    with pytest.raises(ValueError, match=r"^t_world_cam\[1\]: camera centre"):
        renderer.cast(R, inside, SMALL)


@pytest.mark.parametrize(("key", "value", "match"), [
    ("width", 0, r"^camera.width: expected an integer in \[1, 16384\] px, got 0$"),
    ("height", 0, r"^camera.height: expected an integer in \[1, 16384\] px, got 0$"),
    ("width", 64.5, r"^camera.width: expected an integer .*got 64.5$"),
    ("fx", 0.0, r"^camera.fx: must be > 0 px, got 0.0$"),
    ("fy", -3.0, r"^camera.fy: must be > 0 px, got -3.0$"),
    ("cx", float("nan"), r"^camera.cx: expected a finite number \(px\), got nan$"),
    ("cy", True, r"^camera.cy: expected a finite number \(px\), got True$"),
])  # fmt: skip
def test_bad_intrinsics_name_the_key(renderer, key, value, match):
    R, c = poses()
    K = dict(fx=40.0, fy=40.0, cx=32.0, cy=24.0, width=64, height=48)
    K[key] = value
    _bad(renderer, R, c, K, match)


def test_other_bad_input(renderer, scene):
    R, c = poses()
    with pytest.raises(ValueError, match=r"^seed: expected an int >= 0, got -1$"):
        renderer.render(R, c, SMALL, seed=-1)
    with pytest.raises(ValueError, match=r"^scene: expected a World, SceneGeometry or trimesh.Trimesh, got str$"):
        Renderer("room")
    with pytest.raises(ValueError, match=r"^textured: expected \(\d+,\) bool"):
        Renderer(scene, textured=np.ones(3, dtype=bool))
    n = RENDER_MAX_PIXELS // (64 * 48) + 1
    big_R, big_c = np.repeat(R[:1], n, axis=0), np.repeat(c[:1], n, axis=0)
    with pytest.raises(ValueError, match=rf"^R_world_cam: {n} images of 64x48 px are \d+ pixels, more than "):
        renderer.render(big_R, big_c, SMALL)
    empty = renderer.render(R[:0], c[:0], SMALL)
    assert empty.shape == (0, 48, 64) and empty.dtype == np.uint8


def test_the_texture_is_pinned_because_the_committed_maps_hold_its_descriptors():
    """The colmap_room / colmap_warehouse models were reconstructed from images of this texture
    and a localizer renders it again: a change to the texture's code or constants must come with
    new maps (python -m scenes.reconstruction). These values were computed when they were made."""
    p = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [5.25, 6.0, 1.4], [-3.3, 0.7, 2.2]])
    np.testing.assert_allclose(solid_texture(p, seed=0), [1.16520377, 0.05930248, -0.92437797, -1.42094894],
                               atol=1e-8)  # fmt: skip
    np.testing.assert_allclose(solid_texture(p, seed=5), [0.48188967, -0.0677858, -1.53718297, -0.14099217],
                               atol=1e-8)  # fmt: skip
    np.testing.assert_allclose(solid_texture(p, seed=0, footprint=np.full(4, 0.01)),
                               [0.67223542, 0.27162828, -0.85587654, -1.45384369], atol=1e-8)  # fmt: skip
