"""Solids from the scene mesh itself: a watertight component of a mesh file is an obstacle with
an inside (collision, negative clearance and distance, a start inside it refused), an open
mesh keeps ``scene.solids`` and says so once."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh
import yaml

from scenes import ScenarioError, build_world, load_scenario
from scenes.distance import distance_field
from scenes.mesh_solids import MeshSolids, mesh_components
from scenes.world import build_scene

PILLAR_LO, PILLAR_HI = np.array([4.0, 2.0, 0.0]), np.array([6.0, 4.0, 3.0])  # m
INSIDE_PILLAR = [5.0, 3.0, 1.5]


def _floor():
    """An open floor plane (two triangles): no inside."""
    v = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 6.0, 0.0], [0.0, 6.0, 0.0]])
    return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)


def _pillar():
    box = trimesh.creation.box(extents=PILLAR_HI - PILLAR_LO)
    box.apply_translation((PILLAR_LO + PILLAR_HI) / 2)
    assert box.is_watertight and box.volume > 0
    return box


def _scenario(tmp_path, mesh, start=(1.0, 3.0, 1.5), goal=(9.0, 3.0, 1.5), name="pillar"):
    mesh.export(tmp_path / f"{name}.ply")
    doc = {
        "name": name,
        "scene": {"mesh": f"{name}.ply"},
        "landmarks": {"source": "surface", "count": 200},
        "field": {"voxel_size": 0.5, "lower": [0.0, 0.0, 0.0], "upper": [10.0, 6.0, 3.0]},
        "robot": {"shape": "sphere", "radius": 0.2},
        "start": {"position": list(start)},
        "goal": {"position": list(goal)},
    }
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_watertight_pillar_is_a_solid_and_the_floor_is_not(tmp_path):
    solids, n_open, n_inward = mesh_components(trimesh.util.concatenate([_floor(), _pillar()]))
    assert (len(solids), n_open, n_inward) == (1, 1, 0)
    assert np.allclose(solids[0].bounds, [PILLAR_LO, PILLAR_HI])


def test_a_triangle_soup_of_a_closed_box_is_a_solid():
    box = _pillar()
    soup = trimesh.Trimesh(box.triangles.reshape(-1, 3), np.arange(3 * len(box.faces)).reshape(-1, 3), process=False)
    solids, n_open, _ = mesh_components(soup)  # one vertex set per triangle, as in an STL file
    assert (len(solids), n_open) == (1, 0)


def test_an_inward_wound_shell_is_not_a_solid():
    shell = _pillar()
    shell.invert()  # a room seen from inside: normals point into the box
    solids, n_open, n_inward = mesh_components(shell)
    assert (len(solids), n_open, n_inward) == (0, 0, 1)


def test_the_inside_grid_agrees_with_the_exact_test():
    ms = MeshSolids([_pillar()], max_cells=20_000)
    rng = np.random.default_rng(3)
    p = rng.uniform([3.0, 1.0, -0.5], [7.0, 5.0, 3.5], (20_000, 3))
    expect = np.all((p > PILLAR_LO) & (p < PILLAR_HI), axis=1)
    got = ms.contains(p)
    assert np.array_equal(got, expect)
    assert (ms.grid == 1).any() and (ms.grid == 0).any()  # the grid decides most points itself


def test_start_inside_the_pillar_is_an_error_naming_the_start(tmp_path):
    path = _scenario(tmp_path, trimesh.util.concatenate([_floor(), _pillar()]), start=INSIDE_PILLAR)
    with pytest.raises(ScenarioError, match=r"^start\.position: \[5\.0, 3\.0, 1\.5\] lies inside a solid of the "
                       r"scene mesh \(closed component 0 of 1, bounds \[4\.0, 2\.0, 0\.0\] \.\. \[6\.0, 4\.0, 3\.0\] m\)"):
        load_scenario(path, world_only=True)
    path = _scenario(tmp_path, trimesh.util.concatenate([_floor(), _pillar()]), goal=INSIDE_PILLAR, name="g")
    with pytest.raises(ScenarioError, match=r"^goal\.position: \[5\.0, 3\.0, 1\.5\] lies inside a solid"):
        load_scenario(path, world_only=True)


def test_start_inside_the_pillar_exits_1_from_the_cli(tmp_path, capsys):
    from planner.cli import main

    path = _scenario(tmp_path, trimesh.util.concatenate([_floor(), _pillar()]), start=INSIDE_PILLAR)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "start.position: [5.0, 3.0, 1.5] lies inside a solid of the scene mesh" in err[0]
    assert not (tmp_path / "out").exists()


def test_poses_inside_the_pillar_are_invalid_and_have_negative_distance(tmp_path):
    world = build_world(load_scenario(_scenario(tmp_path, trimesh.util.concatenate([_floor(), _pillar()])), world_only=True))
    coll = world.collision
    deep = np.array([INSIDE_PILLAR, [4.5, 2.5, 2.0], [5.6, 3.7, 0.5]])  # > robot radius from every face
    free = np.array([[2.0, 3.0, 1.5], [8.0, 1.0, 1.0]])
    assert not any(coll.is_valid(p) for p in deep)
    assert coll.is_valid_many(deep).tolist() == [False, False, False]
    assert coll.last_stats["inside_mesh_solid"] == 3
    assert coll.is_valid_many(free).tolist() == [True, True]
    c = coll.clearance(deep)
    assert np.allclose(c, -np.array([1.0, 0.5, 0.3]), atol=1e-6)  # minus the distance to the nearest face
    assert np.allclose(coll.clearance(free), [1.5, 1.0], atol=1e-6)  # to the floor
    df = distance_field(world, pitch=0.1)
    d, _ = df.query(deep)
    assert np.all(d < 0) and d[0] == pytest.approx(-1.0, abs=0.15)
    assert np.all(df.query(free)[0] > 0.5)


def test_an_open_mesh_warns_once_and_keeps_the_solids_boxes(tmp_path, caplog):
    path = _scenario(tmp_path, _floor(), name="floor")
    doc = yaml.safe_load(path.read_text())
    doc["scene"]["solids"] = [[PILLAR_LO.tolist(), PILLAR_HI.tolist()]]
    path.write_text(yaml.safe_dump(doc))
    with caplog.at_level(logging.WARNING, logger="scenes"):
        s = load_scenario(path, world_only=True)
        world = build_world(s)
        build_scene(s.scene)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings == [f"mesh file {tmp_path / 'floor.ply'}: 1 of 1 connected components are not closed "
                        "(watertight): they have no inside test, a body within them counts as free; give their "
                        "obstacles as scene.solids boxes"]
    assert world.geometry.mesh_solids is None
    assert not world.collision.is_valid(INSIDE_PILLAR)  # the scene.solids box still is a solid
    assert world.collision.clearance(INSIDE_PILLAR) < 0


def test_builtin_scenes_have_no_mesh_solids():
    from scenes import EXAMPLES_DIR

    s = load_scenario(f"{EXAMPLES_DIR}/room.yaml", world_only=True)
    assert build_scene(s.scene).mesh_solids is None


def test_an_outward_room_shell_is_refused_with_a_hint(tmp_path):
    room = trimesh.creation.box(extents=[10.0, 6.0, 3.0])
    room.apply_translation([5.0, 3.0, 1.5])  # a closed box around the whole room, normals outwards
    with pytest.raises(ScenarioError, match=r"^start\.position: .* lies inside a solid of the scene mesh .*"
                       r"it encloses the whole planning box: a room's closed shell must have its normals facing "
                       r"inwards"):
        load_scenario(_scenario(tmp_path, room, name="shell"), world_only=True)
    room.invert()
    assert build_world(load_scenario(_scenario(tmp_path, room, name="shell_in"), world_only=True)).geometry.mesh_solids is None
