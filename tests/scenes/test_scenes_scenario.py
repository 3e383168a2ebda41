"""Tests of scenario files: loading, validation errors, round trip, fuzzing, examples, and the
World / field objects built from a scenario. A scenario file holds the world's sections
(scenes) and the planner's (planner.worlds.PlanScenario): the loaders here are the planner's,
which parse both; a world-only scenes.Scenario refuses the planner's keys."""

import copy
import dataclasses
import glob
import math
import os
import re

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import scenes
from planner.worlds import PlanScenario as Scenario
from planner.worlds import load_scenario, parse_scenario, scenario_from_dict
from scenes import (
    EXAMPLES_DIR,
    ScenarioError,
    build_field,
    build_world,
    camera_visibility,
    dump_scenario,
    field_visibility,
    scenario_to_dict,
)
from scenes.schema import iter_schema as _iter_schema


def iter_schema():
    """Every YAML key of a scenario file (the world's and the planner's sections)."""
    return _iter_schema(Scenario)


README = os.path.join(os.path.dirname(scenes.__file__), "README.md")
EXAMPLES = sorted(glob.glob(os.path.join(EXAMPLES_DIR, "*.yaml")))

MINIMAL = {
    "name": "t",
    "scene": {"builtin": "room", "params": {"size": [6.0, 6.0, 3.0]}},
    "start": {"position": [1.0, 1.0, 1.5]},
    "goal": {"position": [5.0, 5.0, 1.5], "yaw_deg": 90.0},
}


def _with(base, dotted, value):
    d = copy.deepcopy(base)
    keys = dotted.split(".")
    node = d
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return d


class _Delete:
    """The sentinel "remove this key" (a stable repr: test ids must not hold an address)."""

    def __repr__(self):
        return "<delete>"


_DELETE = _Delete()


def _readme_example():
    text = open(README, encoding="utf-8").read()
    return text.split("### Complete example")[1].split("```yaml")[1].split("```")[0]


# ----------------------------------------------------------------------------- loading
def test_minimal_scenario_defaults():
    s = scenario_from_dict(MINIMAL)
    assert isinstance(s, Scenario)
    assert s.seed == 0 and s.landmarks.count == 2000 and s.camera.model == "cone"
    assert s.field.visibility.model == "quadratic" and s.planner.time_limit == 5.0
    assert s.objective.eps == 1e-6 and s.localization.min_landmarks == 6
    assert s.planner_seed == 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.seed = 3
    with pytest.raises(TypeError):
        s.scene.params["size"] = 1


def test_pose_rotations_follow_the_mounting():
    s = scenario_from_dict(MINIMAL)
    R_body = s.goal.rotation()
    np.testing.assert_allclose(R_body @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)  # yaw 90: forward = +y
    R_cam = s.goal.camera_rotation(s.camera)
    np.testing.assert_allclose(R_cam[:, 2], [0.0, 1.0, 0.0], atol=1e-12)  # optical axis = body forward
    d = _with(MINIMAL, "camera.mounting", "down")
    np.testing.assert_allclose(scenario_from_dict(d).start.camera_rotation(scenario_from_dict(d).camera)[:, 2],
                               [0.0, 0.0, -1.0])
    q = _with(MINIMAL, "start", {"position": [1.0, 1.0, 1.5], "quaternion_wxyz": [math.cos(0.5), 0, 0, math.sin(0.5)]})
    np.testing.assert_allclose(scenario_from_dict(q).start.rotation()[:2, 0], [math.cos(1.0), math.sin(1.0)])


@pytest.mark.parametrize("path", EXAMPLES, ids=os.path.basename)
def test_examples_load_build_and_round_trip(tmp_path, path):
    s = load_scenario(path)
    assert (s.scene.builtin is None) != (s.scene.mesh is None)  # colmap_room: a mesh file
    out = tmp_path / "copy.yaml"
    dump_scenario(s, out)
    s2 = load_scenario(out)
    assert s2 == s
    assert scenario_to_dict(s2) == scenario_to_dict(s)
    w = build_world(s)
    assert 0 < len(w.landmarks) <= 3000
    assert w.landmarks.shape[1] == 3 and w.landmarks.dtype == np.float64
    assert w.bounds.shape == (2, 3)
    n_vox = np.prod(np.ceil((w.bounds[1] - w.bounds[0]) / s.field.voxel_size))
    assert n_vox <= 20_000
    assert 0.25 <= s.field.voxel_size <= 1.0
    for pose in (s.start, s.goal):
        assert w.collision.is_valid(np.array(pose.position), pose.rotation())


def test_examples_cover_every_builtin():
    names = {load_scenario(p, check_world=False).scene.builtin for p in EXAMPLES}
    assert names - {None} == set(scenes.BUILTIN_SCENES)


# For each example: a detour waypoint. Along the straight start-goal line the heading matters:
# at 5 or more of its 41 sample points some camera heading (of 16) sees no landmark at all (cone,
# range and occlusion), or the line crosses a solid; so a planner blind to information can lose
# every landmark. The detour point has many landmarks in range and in sight.
DETOURS = {
    "room.yaml": [4.0, 4.5, 1.2],
    "two_walls.yaml": [6.0, 1.5, 1.5],
    "four_walls.yaml": [2.0, 8.0, 1.5],
    "corridor_l.yaml": [10.5, 1.0, 1.5],
    "corridor_y.yaml": [-0.5, 1.5, 1.5],
    "warehouse.yaml": [6.25 - 1.5, 25.0, 1.5],
    "colmap_room.yaml": [4.0, 4.5, 1.2],
    "colmap_warehouse.yaml": [12.5, 20.0, 1.5],
}


@pytest.mark.parametrize("path", EXAMPLES, ids=os.path.basename)
def test_examples_direct_route_can_lose_sight_and_detour_sees_many(path):
    from field import PointCloudInformation
    from field.rotations import yaw_to_matrix

    s = load_scenario(path)
    w = build_world(s)
    a, b = np.array(s.start.position), np.array(s.goal.position)
    line = a + np.linspace(0.0, 1.0, 41)[:, None] * (b - a)
    detour = np.array([DETOURS[os.path.basename(path)]])
    assert w.collision.is_valid_many(detour)[0]
    free = w.collision.is_valid_many(line)
    pc = PointCloudInformation(w.landmarks, w.camera_sigma)
    mask = w.occlusion.visible(line, w.landmarks)
    headings = np.linspace(-math.pi, math.pi, 16, endpoint=False)
    seen = np.stack([
        pc.metric(line, yaw_to_matrix(np.full(len(line), h), np.asarray(s.camera.mount(), dtype=np.float64)),
                  visibility=camera_visibility(s), metric="trace", visible_mask=mask)
        for h in headings
    ], axis=1)  # fmt: skip
    assert (~free).any() or ((seen <= 0).any(axis=1)).sum() >= 5
    d = np.linalg.norm(w.landmarks[None] - detour[:, None], axis=2)
    assert (w.occlusion.visible(detour, w.landmarks) & (d <= s.camera.max_range)).sum() >= 50


def test_relative_paths_resolve_against_the_yaml_folder(tmp_path):
    sub = tmp_path / "data"
    sub.mkdir()
    scenes.room(size=(6.0, 6.0, 3.0)).mesh.export(sub / "room.obj")
    np.savetxt(sub / "lm.txt", [[0.0, 3.0, 1.0], [6.0, 3.0, 1.0], [3.0, 3.0, 1.5]], header="3", comments="# ")
    d = _with(MINIMAL, "scene", {"mesh": "data/room.obj", "solids": [[[2.5, 2.5, 0.0], [3.5, 3.5, 2.0]]]})
    d["landmarks"] = {"source": "file", "file": "data/lm.txt"}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(d))
    s = load_scenario(tmp_path / "s.yaml")
    assert s.scene.mesh == str(sub / "room.obj") and s.landmarks.file == str(sub / "lm.txt")
    w = build_world(s)
    # the landmark at the room centre lies inside the extra solid box and is rejected
    assert w.n_rejected_landmarks == 1 and len(w.landmarks) == 2
    assert not w.geometry.solids_cover_mesh
    other = tmp_path / "elsewhere"
    other.mkdir()
    dump_scenario(s, other / "s.yaml")  # outside the data folder's parent: paths written absolute
    assert load_scenario(other / "s.yaml") == s
    dump_scenario(s, tmp_path / "again.yaml")
    raw = yaml.safe_load((tmp_path / "again.yaml").read_text())
    assert raw["scene"]["mesh"] == os.path.join("data", "room.obj")
    assert load_scenario(tmp_path / "again.yaml") == s


def test_readme_documents_every_key_and_its_example_loads(tmp_path):
    text = open(README, encoding="utf-8").read()
    for key, meta, _ in iter_schema():
        if meta["kind"] != "spec":
            assert f"`{key}`" in text, key
    p = tmp_path / "readme.yaml"
    p.write_text(_readme_example())
    s = load_scenario(p)
    raw = yaml.safe_load(_readme_example())
    # the example really is complete: every schema key appears in it (the goal shows the
    # quaternion alternative to yaw_deg, the start shows yaw_deg)
    for key, _, _ in iter_schema():
        if key == "goal.yaw_deg":
            continue
        node = raw
        for k in key.split("."):
            assert k in node, key
            node = node[k]
    assert s.goal.quaternion_wxyz is not None and s.landmarks.density == {"floor": 0.2, "ceiling": 0.0}


def test_schema_doc_lists_the_same_keys():
    doc = open(os.path.join(os.path.dirname(README), "..", "docs", "scenario_schema.md"), encoding="utf-8").read()
    block = doc.split("```yaml")[1].split("```")[0]
    raw = yaml.safe_load(block)
    keys = set()

    def walk(node, prefix):
        for k, v in node.items():
            keys.add(prefix + k)
            if isinstance(v, dict) and not (prefix + k).endswith("params") and not (prefix + k).endswith("density"):
                walk(v, prefix + k + ".")

    walk(raw, "")
    assert keys == {k for k, _, _ in iter_schema()}
    s = scenario_from_dict(raw)  # the draft block is also a valid scenario
    assert s.name == raw["name"]


# ----------------------------------------------------------------------------- errors
ERROR_CASES = [
    ("planner.time_limit", -3, r"^planner\.time_limit: must be >= 0"),
    ("planner.time_limit", "fast", r"^planner\.time_limit: expected a number"),
    ("planner.name", "astar", r"^planner\.name: expected one of"),
    ("planner.bogus", 1, r"^planner\.bogus: unknown key"),
    ("bogus", 1, r"^bogus: unknown key"),
    ("seed", 1.5, r"^seed: expected an integer"),
    ("seed", True, r"^seed: expected an integer"),
    ("landmarks.count", 0, r"^landmarks\.count: must be > 0"),
    ("landmarks.min_spacing", float("nan"), r"^landmarks\.min_spacing: must be finite"),
    ("landmarks.source", "file", r"^landmarks\.file: required"),
    ("landmarks.density", {"roof": 1.0}, r"^landmarks\.density\.roof: unknown surface label"),
    ("landmarks.density", {"floor": -1.0}, r"^landmarks\.density\.floor: must be >= 0"),
    ("camera.model", "pinhole", r"^camera\.fx: required when camera\.model is pinhole"),
    ("camera.max_range", 0.0, r"^camera\.max_range: must be > 0"),
    ("camera.half_fov_deg", 180.0, r"^camera\.half_fov_deg: must be < 180"),
    ("field.voxel_size", 0.0, r"^field\.voxel_size: must be > 0"),
    ("field.voxel_size", 0.005, r"^field\.voxel_size: gives"),
    ("field.lower", [0.0, 0.0, 0.0], r"^field\.upper: set both"),
    ("field.visibility.model", "cubic", r"^field\.visibility\.model: expected one of"),
    ("field.visibility.boundary_value", 1.5, r"^field\.visibility\.boundary_value: must be <= 1"),
    ("robot.shape", "box", r"^robot\.size: required"),
    ("robot.radius", None, r"^robot\.radius: required"),
    ("robot.margin", -0.1, r"^robot\.margin: must be >= 0"),
    ("start.position", [1.0, 1.0], r"^start\.position: expected a list of 3 numbers"),
    ("start.position", [1.0, 1.0, 5.0], r"^start\.position: outside the bounds"),
    ("goal.position", [5.0, 5.0, 0.1], r"^goal\.position: in collision"),
    ("goal.position", [5.0, 5.0, -0.05], r"^goal\.position: outside the bounds"),
    ("start.quaternion_wxyz", [0, 0, 0, 0], r"^start\.quaternion_wxyz: must be a non-zero"),
    ("goal.quaternion_wxyz", [1, 0, 0, 0], r"^goal\.quaternion_wxyz: give either yaw_deg or"),
    ("start", _DELETE, r"^start: required key is missing"),
    ("name", _DELETE, r"^name: required key is missing"),
    ("name", "", r"^name: expected a non-empty string"),
    ("scene.builtin", None, r"^scene\.builtin: set exactly one"),
    ("scene.builtin", "castle", r"^scene\.builtin: expected one of"),
    ("scene.params", {"colour": "red"}, r"^scene\.params\.colour: unknown parameter of builtin 'room'"),
    ("scene.params", {"size": [6.0, -1.0, 3.0]}, r"^scene\.params\.size\[1\]: must be > 0.2"),
    ("scene.params", [1, 2], r"^scene\.params: expected a mapping"),
    ("scene.mesh", "missing.obj", r"^scene\.mesh: file not found"),
    ("scene.scale", 2.0, r"^scene\.scale: only used with scene\.mesh"),
    ("scene.solids", [[[4.0, 4.0, 0.0], [6.0, 6.0, 3.0]]], r"^goal\.position: inside a solid"),
    ("scene.solids", [[[1.0, 1.0, 1.0], [0.0, 2.0, 2.0]]], r"^scene\.solids\[0\]: upper must exceed"),
    ("objective.information_weight", 0.0, None),  # fine alone ...
    ("objective.metric", "entropy", r"^objective\.metric: expected one of"),
    ("localization.min_landmarks", 2, r"^localization\.min_landmarks: must be >= 3"),
    ("localization.init", "random", r"^localization\.init: expected one of"),
]


@pytest.mark.parametrize("key, value, pattern", ERROR_CASES, ids=[f"{k}={v!r}"[:60] for k, v, _ in ERROR_CASES])
def test_errors_name_the_yaml_path(tmp_path, key, value, pattern):
    d = _with(MINIMAL, key, value)
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(d))
    if pattern is None:
        assert isinstance(load_scenario(path), Scenario)
        return
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    assert re.search(pattern, str(exc.value)), str(exc.value)
    assert str(exc.value).startswith(exc.value.path)


def test_error_message_format_from_the_issue(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(_with(MINIMAL, "planner.time_limit", -3)))
    with pytest.raises(ScenarioError, match=r"^planner\.time_limit: must be >= 0\.0, got -3\.0$"):
        load_scenario(path)


def test_both_weights_zero_and_yaml_syntax_errors(tmp_path):
    d = _with(_with(MINIMAL, "objective.information_weight", 0.0), "objective.length_weight", 0.0)
    with pytest.raises(ScenarioError, match=r"^objective\.length_weight"):
        scenario_from_dict(d)
    with pytest.raises(ScenarioError, match="invalid YAML"):
        parse_scenario("name: [unclosed\n")
    with pytest.raises(ScenarioError, match="top level"):
        parse_scenario("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.yaml")
    # YAML 1.1 reads 1e-6 as a string: accepted as a number
    text = yaml.safe_dump(MINIMAL) + "objective:\n  eps: 1e-6\n"
    assert parse_scenario(text).objective.eps == 1e-6


def test_landmark_file_errors_name_the_key(tmp_path):
    (tmp_path / "lm.txt").write_text("1 2 3\n4 5\n")
    d = _with(MINIMAL, "landmarks", {"source": "file", "file": "lm.txt"})
    with pytest.raises(ScenarioError, match=r"^landmarks\.file: .*line 2"):
        scenario_from_dict(d, base_dir=tmp_path)
    d = _with(MINIMAL, "landmarks", {"source": "file", "file": "absent.npy"})
    with pytest.raises(ScenarioError, match=r"^landmarks\.file: file not found"):
        scenario_from_dict(d, base_dir=tmp_path)


# ----------------------------------------------------------------------------- fuzzing
BASE_TEXT = open(os.path.join(EXAMPLES_DIR, "room.yaml"), encoding="utf-8").read()
BASE = yaml.safe_load(BASE_TEXT)


def _paths(node, prefix=()):
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, prefix + (i,))
    return out


PATHS = _paths(BASE)

values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**20) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8) | st.sampled_from(["room", "file", "pinhole", "box", "capsule", "Y", "harmonic", "1e-3"]),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=3),
    max_leaves=6,
)
mutation = st.tuples(st.sampled_from(["set", "delete", "add", "perturb"]), st.sampled_from(PATHS), values,
                     st.text(min_size=1, max_size=10))


def _apply(doc, op, path, value, newkey):
    node = doc
    for k in path[:-1]:
        node = node[k]
    last = path[-1]
    if op == "set":
        node[last] = value
    elif op == "delete":
        del node[last]
    elif op == "add":
        target = node[last]
        if isinstance(target, dict):
            target[newkey] = value
        else:
            node[last] = value
    else:  # perturb a number: sign flip, scaling, zero
        old = node[last]
        if isinstance(old, (int, float)) and not isinstance(old, bool):
            node[last] = type(old)(-old) if isinstance(value, bool) and value else (old * 1000 if value else 0)
        else:
            node[last] = value


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(mutation, min_size=1, max_size=3))
def test_fuzz_mutated_scenarios_load_or_raise_scenario_error(mutations):
    doc = copy.deepcopy(BASE)
    for op, path, value, newkey in mutations:
        try:
            _apply(doc, op, path, value, newkey)
        except (KeyError, IndexError, TypeError):
            pass  # an earlier mutation removed or replaced this path
    try:
        s = scenario_from_dict(doc, base_dir=EXAMPLES_DIR)
    except ScenarioError as exc:
        assert str(exc).startswith(exc.path)
        return
    assert isinstance(s, Scenario)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, len(BASE_TEXT) - 1), st.integers(1, 20), st.text(max_size=5))
def test_fuzz_mutated_yaml_text_loads_or_raises_scenario_error(pos, length, insert):
    text = BASE_TEXT[:pos] + insert + BASE_TEXT[pos + length:]
    try:
        s = parse_scenario(text, base_dir=EXAMPLES_DIR)
    except ScenarioError:
        return
    assert isinstance(s, Scenario)


# ----------------------------------------------------------------------------- world and field
def test_camera_and_field_visibility_objects():
    from field import ConeVisibility, HarmonicVisibility, PinholeCamera, QuadraticVisibility

    s = scenario_from_dict(_with(MINIMAL, "camera.max_range", 4.0))
    cone = camera_visibility(s)
    assert isinstance(cone, ConeVisibility) and cone.half_fov == pytest.approx(math.pi / 4)
    quad = field_visibility(s)
    assert isinstance(quad, QuadraticVisibility) and quad.nonnegative  # the default: fitted under v >= 0
    signed = field_visibility(scenario_from_dict(_with(_with(MINIMAL, "camera.max_range", 4.0),
                                                       "field.visibility.nonnegative", False)))  # fmt: skip
    assert isinstance(signed, QuadraticVisibility) and not signed.nonnegative
    assert signed(math.cos(math.pi / 4)) == pytest.approx(0.6) and signed(1.0) == pytest.approx(1.0)
    assert signed(-1.0) == pytest.approx(0.0, abs=1e-12)
    assert quad == QuadraticVisibility.from_fov(math.pi / 4, 0.6, 0.6, nonnegative=True)
    d = _with(MINIMAL, "camera", {"model": "pinhole", "fx": 200.0, "fy": 200.0, "cx": 160.0, "cy": 120.0,
                                  "width": 320, "height": 240, "pixel_noise": 2.0})
    d = _with(d, "field.visibility", {"model": "harmonic", "degree": 4})
    s = scenario_from_dict(d)
    assert isinstance(camera_visibility(s), PinholeCamera)
    assert isinstance(field_visibility(s), HarmonicVisibility)
    assert s.camera.half_fov() == pytest.approx(math.atan(160.0 / 200.0))
    assert s.camera.sigma() == pytest.approx(0.01)


def test_world_attributes_and_field_prefers_the_detour():
    s = load_scenario(os.path.join(EXAMPLES_DIR, "two_walls.yaml"))
    w = build_world(s)
    assert w.camera_sigma == pytest.approx(1.0 / 300.0)
    assert w.textured.shape == (len(w.mesh.faces),) and w.face_labels.shape == (len(w.mesh.faces),)
    assert len(w.solids) == 3 and np.all(w.textured[w.landmark_faces])
    f = build_field(s, w)
    south, north, east = (scenes.PoseSpec(position=(0, 0, 0), yaw_deg=y).camera_rotation(s.camera)
                          for y in (-90.0, 90.0, 0.0))  # fmt: skip
    # looking at the south wall (y = 0) from the middle line (4 m away) and from 1.5 m away;
    # looking down the corridor from the middle line; looking from 1 m off the south wall at
    # the north wall, 7 m away: beyond the camera's 6 m range (the non-negative visibility keeps
    # a little of the south wall 1 m behind: under a tenth of facing it from there)
    P = np.array([[6.0, 4.0, 1.5], [6.0, 1.5, 1.5], [6.0, 4.0, 1.5], [6.0, 1.0, 1.5], [6.0, 1.0, 1.5]])
    info = f.metric(P, np.stack([south, south, east, north, south]), metric="position_trace")
    assert info[1] > 1.5 * info[0] and info[0] > info[2] > 0.0 and 0.0 <= info[3] < 0.1 * info[4]


@pytest.mark.parametrize("bad_box", [{"": None, "0": None}, "box", 3, [[0, 0, 0]], {"lower": [0, 0, 0]}])
def test_regression_non_sequence_furniture_box_is_a_scenario_error(bad_box):
    """Found by the fuzz test on a fresh CI machine: a mapping in place of a box raised KeyError."""
    data = yaml.safe_load(open(os.path.join(EXAMPLES_DIR, "room.yaml")).read())
    data["scene"]["params"]["furniture_boxes"] = [data["scene"]["params"]["furniture_boxes"][0], bad_box]
    with pytest.raises(ScenarioError, match=r"scene\.params"):
        scenario_from_dict(data, base_dir=EXAMPLES_DIR)


def test_a_scenario_load_and_its_world_build_the_collision_model_once(monkeypatch):
    """load_scenario checks start/goal with a collision checker; build_world reuses it (one fcl build)."""
    import scenes.collision as collision
    from scenes import EXAMPLES_DIR, build_world

    calls = []
    real = collision._bvh
    monkeypatch.setattr(collision, "_bvh", lambda mesh: calls.append(1) or real(mesh))
    s = load_scenario(os.path.join(EXAMPLES_DIR, "two_walls.yaml"))
    w1 = build_world(s)
    assert len(calls) == 1
    w2 = build_world(s)  # a second world gets its own checker (none is shared)
    assert len(calls) == 2 and w2.collision is not w1.collision


def test_the_world_schema_refuses_the_planners_keys_and_the_planner_reads_a_world():
    """scenes declares only the world's sections: a planner key is unknown there (named); the
    planner's schema adds its sections, and a world-only scenario plans with their defaults."""
    from planner.worlds import load

    with pytest.raises(ScenarioError, match=r"^planner: unknown key; expected one of \['camera', 'field', 'goal', "
                                            r"'landmarks', 'name', 'robot', 'scene', 'seed', 'start'\]$"):
        scenes.scenario_from_dict({**MINIMAL, "planner": {"name": "rrtstar"}}, check_world=False)
    world = scenes.scenario_from_dict(MINIMAL, check_world=False)
    assert type(world) is scenes.Scenario and world.field_metric is None and not hasattr(world, "planner")
    s = load(world)
    assert isinstance(s, Scenario) and s == scenario_from_dict(MINIMAL, check_world=False)
    assert s.field_metric == s.objective.metric and s.planner_seed == 0
    with pytest.raises(ScenarioError, match=r"^objective\.metric: .*\(or field\.kernel: auto\)$"):
        load(scenes.scenario_from_dict(_with(MINIMAL, "field.kernel", "trace"), check_world=False))


def test_the_readme_keys_table_is_generated_from_the_schema():
    """scenes/README.md's "Keys" table is docs/gen_schema_table.py's output for the planner's
    scenario (every section, the planner's included; choices from the registries)."""
    import importlib.util

    path = os.path.join(os.path.dirname(README), "..", "docs", "gen_schema_table.py")
    spec = importlib.util.spec_from_file_location("gen_schema_table", path)
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    text = open(README, encoding="utf-8").read()
    assert gen.render(text) == text, "scenes/README.md: run python docs/gen_schema_table.py"
    block = text.split(gen.BEGIN)[1].split(gen.END)[0]
    for key, meta, _ in iter_schema():
        row = f"| **{key}** |" if meta["kind"] == "spec" else f"| `{key}` |"
        assert sum(line.startswith(row) for line in block.splitlines()) == 1, key
    assert "| `trajectory.init` | `rrtstar` \\| `straight` \\| `maximin` |" in block


def test_world_only_reads_the_worlds_sections_of_a_whole_scenario():
    whole = {**MINIMAL, "planner": {"name": "rrtstar"}, "objective": {"metric": "trace"}}
    with pytest.raises(ScenarioError, match=r"^planner: unknown key"):
        scenes.scenario_from_dict(whole, check_world=False)
    world = scenes.scenario_from_dict(whole, check_world=False, world_only=True)
    assert world == scenes.scenario_from_dict(MINIMAL, check_world=False)
