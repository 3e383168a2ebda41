"""Hostile input and faults (issue 18): no crash, no hang, no silent nonsense, no stale results.

Each test here pins one guarantee of the README's "Reliability" section; every one of them
fails on the code before the issue (a7b3b08).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from planner.worlds import load_scenario, parse_scenario
from scenes import ScenarioError
from tests.helpers import small_two_walls_yaml

SECRET = "FISHER_TEST_SECRET_7f3a"


# ----------------------------------------------------------------------------- YAML loader
def _alias_bomb(levels=9, width=9):
    text = 'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
    names = "abcdefghijklmnop"
    for p, c in zip(names[: levels - 1], names[1:levels]):
        text += f"{c}: &{c} [{','.join(['*' + p] * width)}]\n"
    return text


def test_yaml_alias_bomb_is_refused_quickly(tmp_path):
    text = _alias_bomb()
    assert len(text) < 2000
    path = tmp_path / "bomb.yaml"
    path.write_text(text)
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match=r"expands to more than \d+ nodes"):
        load_scenario(path)
    assert time.perf_counter() - t0 < 2.0


def test_yaml_too_many_aliases_and_recursive_alias():
    from scenes.scenario import load_yaml
    from scenes.tolerances import YAML_MAX_ALIASES

    text = "a: &a 1\nb: [" + ", ".join(["*a"] * (YAML_MAX_ALIASES + 1)) + "]\n"
    with pytest.raises(ScenarioError, match=rf"more than {YAML_MAX_ALIASES} aliases"):
        load_yaml(text)
    with pytest.raises(ScenarioError, match=r"^a\.b: recursive YAML alias"):
        load_yaml("a: &x\n  b: *x\n")
    # a few aliases within budget are fine, merge keys too
    assert load_yaml("p: &p [1, 2, 3]\nq: *p\nbase: &b {x: 1}\nd:\n  <<: *b\n  y: 2\n") == {
        "p": [1, 2, 3], "q": [1, 2, 3], "base": {"x": 1}, "d": {"x": 1, "y": 2}}


def test_yaml_duplicate_keys_are_refused_naming_the_key():
    from scenes import EXAMPLES_DIR

    text = open(os.path.join(EXAMPLES_DIR, "room.yaml"), encoding="utf-8").read()
    dup = text.replace("  time_limit: 2.0\n", "  time_limit: 2.0\n  time_limit: 30.0\n")
    assert dup != text
    with pytest.raises(ScenarioError, match=r"^planner\.time_limit: duplicate key \(line \d+; first given on line \d+\)"):
        parse_scenario(dup, check_world=False)
    with pytest.raises(ScenarioError, match=r"^seed: duplicate key"):
        parse_scenario(text + "seed: 3\n", check_world=False)


def test_yaml_errors_do_not_quote_the_file(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(f"name: x\n{SECRET}: [unclosed\n")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert SECRET not in msg and "line" in msg and str(path) in msg and "\n" not in msg
    path.write_bytes(b"name: \xff\xfe\n")
    with pytest.raises(ScenarioError, match=r"not UTF-8 text") as exc:
        load_scenario(path)
    assert str(path) in str(exc.value)


# ----------------------------------------------------------------------------- landmark / mesh files
def test_landmark_file_content_is_never_echoed(tmp_path):
    from scenes import load_landmarks

    env_like = tmp_path / "environ"
    env_like.write_bytes(f"HOME=/root\0{SECRET}=hunter2\0PATH=/bin\0".encode())
    for content in (f"{SECRET}=1 2\n", f"1 2 {SECRET}\n", f"1 2 3\n4 5 6 {SECRET}\n"):
        p = tmp_path / "lm.txt"
        p.write_text(content)
        with pytest.raises(ValueError, match=r"line \d+") as exc:
            load_landmarks(p)
        assert SECRET not in str(exc.value) and str(p) in str(exc.value)
    with pytest.raises(ValueError) as exc:
        load_landmarks(env_like)
    assert SECRET not in str(exc.value) and "hunter2" not in str(exc.value)


def test_truncated_npy_landmarks_and_random_bytes_mesh(tmp_path):
    from scenes import load_landmarks, load_mesh

    good = tmp_path / "lm.npy"
    np.save(good, np.ones((100, 3)))
    bad = tmp_path / "cut.npy"
    bad.write_bytes(good.read_bytes()[:300])
    with pytest.raises(ValueError, match=r"cut\.npy"):
        load_landmarks(bad)
    rnd = tmp_path / "random.stl"
    rnd.write_bytes(np.random.default_rng(0).integers(0, 256, 4000, dtype=np.uint8).tobytes())
    with pytest.raises(ValueError, match=r"random\.stl: not a valid STL file") as exc:
        load_mesh(rnd)
    assert "module" not in str(exc.value).lower()
    import trimesh

    box = tmp_path / "box.stl"
    trimesh.creation.box().export(box)
    assert len(load_mesh(box).faces) == 12
    cut = tmp_path / "cut.stl"
    cut.write_bytes(box.read_bytes()[:-10])  # one triangle short of its header's count
    with pytest.raises(ValueError, match=r"cut\.stl: not a valid STL file \(674 bytes; its binary header's count 12 "
                                         r"needs 684 bytes"):
        load_mesh(cut)


# ----------------------------------------------------------------------------- field files
def _small_field(kernel="trace", normals=False):
    from field import InformationField, QuadraticVisibility

    rng = np.random.default_rng(0)
    lm = rng.uniform(0, 2, (40, 3))
    nrm = None
    if normals:
        nrm = rng.normal(size=(40, 3))
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    vis = QuadraticVisibility.from_fov(half_fov=0.8, boundary_value=0.6, boundary_to_center_ratio=0.6)
    return InformationField.build(lm, (0, 0, 0), (2, 2, 2), 0.5, vis, kernel=kernel, max_range=3.0, normals=nrm)


def _rewrite(src, dst, meta=None, keep_checksum=True, **arrays):
    """Copy a field file with some metadata keys and arrays replaced."""
    import json

    with np.load(src) as npz:
        parts = {k: npz[k] for k in npz.files}
    m = json.loads(str(parts.pop("meta")))
    m.update(meta or {})
    if not keep_checksum:
        m.pop("checksum", None)
    parts.update(arrays)
    np.savez(dst, meta=np.array(json.dumps(m)), **parts)
    return dst


def test_field_file_carries_a_checksum_and_round_trips(tmp_path):
    import json

    from field import InformationField

    f = _small_field("info", normals=True)
    path = tmp_path / "f.npz"
    f.save(path)
    with np.load(path) as npz:
        meta = json.loads(str(npz["meta"]))
    assert meta["checksum"]["algorithm"] == "sha256" and len(meta["checksum"]["arrays"]) == 64
    g = InformationField.load(path)
    np.testing.assert_array_equal(g.kernel_data, f.kernel_data)
    np.testing.assert_array_equal(g.normals, f.normals)
    # a file without a checksum (written before it existed) still passes the structural checks
    legacy = _rewrite(path, tmp_path / "legacy.npz", keep_checksum=False)
    np.testing.assert_array_equal(InformationField.load(legacy).kernel_data, f.kernel_data)


@pytest.mark.parametrize("case, pattern", [
    ("shape_bigger", r"data: shape \(64, 10\) does not match the metadata \(expected \(1000, 10\)\)"),
    ("shape_smaller", r"data: shape .* does not match the metadata"),
    ("data_truncated", r"data: shape \(10, 10\) does not match"),
    ("nan_voxel_size", r"meta\.voxel_size: must be finite"),
    ("negative_voxel_size", r"meta\.voxel_size: must be > 0"),
    ("checksum", r"checksum mismatch"),
    ("nan_data", r"data: holds non-finite values"),
    ("int_data", r"data: dtype int64"),
    ("bad_kernel", r"meta\.kernel: expected one of"),
    ("unknown_key", r"meta: unknown key\(s\) \['surprise'\]"),
    ("bad_visibility", r"meta\.visibility"),
    ("landmarks_shape", r"landmarks: expected shape \(M, 3\)"),
    ("version", r"format version 99, expected"),
    ("max_range", r"meta\.max_range: must exceed"),
])
def test_field_file_tampering_is_a_value_error_naming_the_file(tmp_path, case, pattern):
    from field import InformationField

    f = _small_field()
    path = tmp_path / "f.npz"
    f.save(path)
    data = f.kernel_data.copy()
    out = tmp_path / "bad.npz"
    if case == "shape_bigger":
        _rewrite(path, out, {"shape": [10, 10, 10]})
    elif case == "shape_smaller":
        _rewrite(path, out, {"shape": [2, 2, 2]})
    elif case == "data_truncated":
        _rewrite(path, out, data=data[:10])
    elif case == "nan_voxel_size":
        _rewrite(path, out, {"voxel_size": float("nan")})
    elif case == "negative_voxel_size":
        _rewrite(path, out, {"voxel_size": -0.5})
    elif case == "checksum":
        data[3, 2] += 1.0
        _rewrite(path, out, data=data)
    elif case == "nan_data":
        data[3, 2] = np.nan
        _rewrite(path, out, keep_checksum=False, data=data)
    elif case == "int_data":
        _rewrite(path, out, keep_checksum=False, data=data.astype(np.int64))
    elif case == "bad_kernel":
        _rewrite(path, out, {"kernel": "gaussian"})
    elif case == "unknown_key":
        _rewrite(path, out, {"surprise": 1})
    elif case == "bad_visibility":
        _rewrite(path, out, {"visibility": {"type": "harmonic", "legendre": "abc"}})
    elif case == "landmarks_shape":
        _rewrite(path, out, keep_checksum=False, landmarks=np.zeros((4, 2)))
    elif case == "version":
        _rewrite(path, out, {"version": 99})
    elif case == "max_range":
        _rewrite(path, out, {"max_range": 0.4, "min_range": 0.5})
    with pytest.raises(ValueError, match=pattern) as exc:
        InformationField.load(out)
    assert str(out) in str(exc.value) and "\n" not in str(exc.value)


def test_field_file_cut_or_random_bytes_is_a_value_error(tmp_path):
    from field import InformationField

    path = tmp_path / "f.npz"
    _small_field().save(path)
    raw = path.read_bytes()
    for k, blob in enumerate([raw[: len(raw) // 2], raw[:-30], b"", np.random.default_rng(1).bytes(5000)]):
        p = tmp_path / f"cut{k}.npz"
        p.write_bytes(blob)
        with pytest.raises(ValueError, match=rf"cut{k}\.npz"):
            InformationField.load(p)


# ----------------------------------------------------------------------------- read-only install
_RO_PROBE = """
import sys
{patch}
import scenes, planner  # noqa: F401  (every cache=True kernel of the three packages is decorated)
import numpy as np
from field import InformationField, QuadraticVisibility
vis = QuadraticVisibility.from_fov(half_fov=0.8, boundary_value=0.6, boundary_to_center_ratio=0.6)
f = InformationField.build(np.random.default_rng(0).uniform(0, 2, (30, 3)), (0, 0, 0), (2, 2, 2), 0.5, vis)
import field._numba_cache as nc
print(nc.FIELD_CACHE_FALLBACK, round(float(f.metric(np.ones(3), np.eye(3))), 6))
"""


@pytest.fixture(scope="module")
def readonly_install(tmp_path_factory):
    """A copy of the packages where numba can write no cache folder: each package's
    ``__pycache__`` is a regular file, and HOME, XDG_CACHE_HOME and NUMBA_CACHE_DIR point below
    a regular file (root ignores permissions, so read-only is simulated by unusable paths)."""
    from tests.helpers import PACKAGES, copy_packages

    dst = copy_packages(tmp_path_factory.mktemp("ro"))
    for pkg in PACKAGES:
        (dst / pkg / "__pycache__").write_text("not a folder")
    blocker = dst / "blocker"
    blocker.write_text("not a folder")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "PYTHON"))}
    env.update(HOME=str(blocker), XDG_CACHE_HOME=str(blocker / "cache"), NUMBA_CACHE_DIR=str(blocker / "numba"),
               PYTHONPATH=str(dst), PYTHONDONTWRITEBYTECODE="1")
    return dst, env


@pytest.mark.parametrize("mode", ["tempdir", "disabled"])
@pytest.mark.slow
def test_import_and_field_work_without_a_writable_cache(readonly_install, tmp_path, mode):
    import subprocess
    import sys

    dst, env = readonly_install
    patch = ""
    if mode == "disabled":  # not even a temporary folder can be made
        patch = "import tempfile\ndef _no(*a, **k):\n    raise PermissionError('read-only')\ntempfile.mkdtemp = _no\n"
    out = subprocess.run([sys.executable, "-c", _RO_PROBE.format(patch=patch)], capture_output=True, text=True,
                         env=env, cwd=tmp_path, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    fallback, value = out.stdout.split()
    assert fallback == mode and float(value) > 0
    assert "numba's cache" in out.stderr  # the note


# ----------------------------------------------------------------------------- result folders, CLI
SMALL = small_two_walls_yaml(landmarks=300, max_iterations=60)


@pytest.fixture(scope="module")
def small_yaml(tmp_path_factory):
    p = tmp_path_factory.mktemp("scn") / "small.yaml"
    p.write_text(SMALL)
    return p


@pytest.fixture(scope="module")
def two_results(small_yaml):
    from planner import plan

    return plan(small_yaml, seed=1), plan(small_yaml, seed=2, max_iterations=40)


def test_rerun_into_an_old_folder_leaves_only_the_new_run(two_results, tmp_path):
    import json

    a, b = two_results
    out = tmp_path / "out"
    a.save(out, plot=True)
    first = json.loads((out / "result.json").read_text())
    (out / "localization.json").write_text(json.dumps({"result_dir": str(out), "run_id": first["run_id"]}, indent=2))
    b.save(out, plot=False, force=True)  # an evaluation of run a (above) goes with it
    meta = json.loads((out / "result.json").read_text())
    assert meta["run_id"] != first["run_id"] and meta["seed"] == 2
    assert sorted(p.name for p in out.iterdir()) == ["path.csv", "result.json", "scenario.yaml"]
    assert set(meta["files"]) == {"path.csv", "scenario.yaml"}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temporary folder left behind"


def test_evaluate_refuses_mixed_or_truncated_folders(two_results, tmp_path):
    from planner.evaluation.evaluate import read_result_dir

    a, b = two_results
    a.save(tmp_path / "a", plot=False)
    b.save(tmp_path / "b", plot=False)
    meta, _, t, _ = read_result_dir(tmp_path / "b")
    assert len(t) == meta["n_poses"] == len(b.positions)
    # path.csv of run a beside result.json of run b
    (tmp_path / "b" / "path.csv").write_bytes((tmp_path / "a" / "path.csv").read_bytes())
    with pytest.raises(ValueError, match=r"path\.csv does not match result\.json \(run [0-9a-f]{32}\)"):
        read_result_dir(tmp_path / "b")
    # a truncated path.csv in a folder written before run ids (no digests): the pose count
    import json

    legacy = tmp_path / "a"
    meta = json.loads((legacy / "result.json").read_text())
    del meta["files"], meta["run_id"]
    (legacy / "result.json").write_text(json.dumps(meta))
    lines = (legacy / "path.csv").read_text().splitlines()
    (legacy / "path.csv").write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(ValueError, match=rf"holds {len(lines) - 4} poses but result\.json says {len(lines) - 1}"):
        read_result_dir(legacy)


def test_save_killed_midway_leaves_no_mixed_set(two_results, tmp_path, monkeypatch):
    import json

    a, b = two_results
    out = tmp_path / "out"
    a.save(out)
    real_replace = os.replace
    calls = []

    def dying_replace(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", dying_replace)
    with pytest.raises(OSError):
        b.save(out, plot=True, force=True)
    monkeypatch.undo()
    # the old run's marker was withdrawn before any file of the new run arrived
    assert not (out / "result.json").exists()
    from planner.evaluation.evaluate import read_result_dir

    with pytest.raises(FileNotFoundError, match="result.json is missing"):
        read_result_dir(out)
    b.save(out)
    assert json.loads((out / "result.json").read_text())["seed"] == 2
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def _cli(capsys, *argv):
    from planner.cli import main

    code = main(list(argv))
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_cli_one_line_errors(two_results, small_yaml, tmp_path, capsys, monkeypatch):
    a, _ = two_results
    # argparse usage errors: exit 1 (2 is "not solved")
    for argv in (["run"], ["run", str(small_yaml)], ["run", str(small_yaml), "--out", "x", "--seed", "abc"],
                 ["frobnicate"]):
        code, out, err = _cli(capsys, *argv)
        assert code == 1 and err.count("\n") == 1 and err.startswith("error:"), (argv, err)
    # --out is a file: refused before planning
    f = tmp_path / "file"
    f.write_text("x")
    code, out, err = _cli(capsys, "run", str(small_yaml), "--out", str(f), "--quiet")
    assert code == 1 and err == f"error: --out: {f} exists and is not a folder\n"
    # malformed result.json / scenario.yaml in a result folder
    d = tmp_path / "res"
    a.save(d, plot=False)
    for name, content in (("result.json", "{not json"), ("result.json", "[1, 2]"),
                          ("scenario.yaml", "name: [unclosed\n"), ("path.csv", "garbage\n")):
        import shutil

        shutil.rmtree(d)  # a mangled result.json makes the folder no result folder of ours: not rewritable
        a.save(d, plot=False)
        (d / name).write_text(content)
        code, out, err = _cli(capsys, "evaluate", str(d))
        assert code == 1 and err.count("\n") == 1 and err.startswith("error: "), (name, err)
        assert name in err or "result_dir" in err, err
    # a full disk while saving
    import errno

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    code, out, err = _cli(capsys, "run", str(small_yaml), "--out", str(tmp_path / "full"), "--quiet", "--no-plot",
                          "--max-iterations", "20")
    assert code == 1 and err == "error: No space left on device\n", err


# ----------------------------------------------------------------------------- bounded work
def test_field_budget_counts_bytes_not_voxels():
    import yaml

    from planner.worlds import scenario_from_dict
    from scenes import EXAMPLES_DIR

    d = yaml.safe_load(open(os.path.join(EXAMPLES_DIR, "warehouse.yaml"), encoding="utf-8"))
    d["field"].update(kernel="info", voxel_size=0.1, visibility={"model": "harmonic", "degree": 6})
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match=r"^field\.voxel_size: the info field needs about 57\.5 GiB .* "
                                            r"more than the limit .*field\.visibility\.degree"):
        scenario_from_dict(d, base_dir=EXAMPLES_DIR)
    assert time.perf_counter() - t0 < 5.0
    # the Python API too, before allocating
    from field import HarmonicVisibility, InformationField

    vis = HarmonicVisibility.fit_cone(0.8, degree=10)
    with pytest.raises(ValueError, match=r"^voxel_size: the info field needs about .* GiB"):
        InformationField.build(np.ones((1, 3)), (0, 0, 0), (30, 20, 5), 0.05, vis, kernel="info")


def test_validity_resolution_and_evaluation_spacing_budgets(two_results, tmp_path):
    from planner import PlanOptions
    from planner.evaluation.evaluate import evaluate_result_dir

    with pytest.raises(ValueError, match=r"^planner\.validity_resolution: 1e-09 cuts a motion .* more than 100000"):
        PlanOptions(validity_resolution=1e-9)
    a, _ = two_results
    a.save(tmp_path / "r", plot=False)
    with pytest.raises(ValueError, match=r"^spacing: 1e-06 m along the .* m path gives \d+ poses, more than"):
        evaluate_result_dir(tmp_path / "r", spacing=1e-6)


# ----------------------------------------------------------------------------- no silent degeneration
@pytest.mark.parametrize("change, cause", [
    (("max_range: 3.0}", "max_range: 3.0, min_range: 2.9}"), None),
    (("max_range: 3.0}", "max_range: 30.0, min_range: 25.0}"), r"camera\.min_range 25\.0 m exceeds"),
    (("max_range: 3.0}", "max_range: 0.05}"), r"every landmark is further than the range cut-off 0\.05 m"),
    (("voxel_size: 0.5", "voxel_size: 50"), r"field\.voxel_size 50\.0 m leaves only 1 voxel"),
])
def test_a_field_without_information_is_an_error_naming_the_cause(tmp_path, change, cause):
    from planner import plan
    from planner.sampling.core import DegenerateObjectiveError

    p = tmp_path / "s.yaml"
    p.write_text(SMALL.replace(*change))
    if cause is None:  # a thin but real range band is not refused
        r = plan(p, max_iterations=20)
        assert r.status in ("exact", "approximate", "no_solution")
        return
    with pytest.raises(DegenerateObjectiveError, match=r"^objective\.metric: trace \(field\) is zero at all \d+ "
                                                       r"random valid poses.*cause: .*" + cause):
        plan(p, max_iterations=20)
    # length-only planning of the same scenario is what the user can ask for explicitly
    assert plan(p, max_iterations=20, information_weight=0.0).solved


def test_time_limit_bounds_planning_and_post_processing(small_yaml):
    from planner import plan
    from planner.limits import POSTPROCESS_SLACK_S

    t0 = time.perf_counter()
    r = plan(small_yaml, time_limit=0.5, max_iterations=None, simplify=True)
    wall = time.perf_counter() - t0
    assert r.stats["run_time"] <= 0.5 + POSTPROCESS_SLACK_S + 0.1
    assert r.planning_time <= 0.5 + 0.1 and wall < 10.0


# ----------------------------------------------------------------------------- fuzz suite
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                       HealthCheck.function_scoped_fixture])


def _examples():
    from scenes import EXAMPLES_DIR

    return sorted(Path(EXAMPLES_DIR).glob("*.yaml"))


_YAML_SNIPPETS = ["&a ", "*a", "<<: *a\n", ": ", "\n  ", "- ", "[", "]", "{", "}", "!!python/object:os.system ",
                  "1e400", "-0", ".nan", "~", "\x00", "\t", "'", '"', "#", "time_limit: 1\n", "seed: 1\n"]


@_FUZZ
@given(example=st.integers(0, 5), pos=st.floats(0, 1), cut=st.integers(0, 40),
       insert=st.lists(st.sampled_from(_YAML_SNIPPETS), max_size=4), dup=st.booleans())
def test_fuzz_example_yamls_give_a_scenario_or_one_line_scenario_error(example, pos, cut, insert, dup):
    from planner.worlds import scenario_from_dict
    from scenes.scenario import load_yaml

    text = _examples()[example].read_text()
    if dup:
        lines = text.splitlines(keepends=True)
        k = int(pos * (len(lines) - 1))
        text = "".join(lines[: k + 1] + [lines[k]] + lines[k + 1 :])
    i = int(pos * len(text))
    text = text[:i] + "".join(insert) + text[i + cut :]
    t0 = time.perf_counter()
    try:
        scenario_from_dict(load_yaml(text), base_dir=_examples()[example].parent, check_world=False)
    except ScenarioError as exc:
        assert "\n" not in str(exc) and str(exc)
    assert time.perf_counter() - t0 < 5.0


@pytest.fixture(scope="module")
def saved_field(tmp_path_factory):
    path = tmp_path_factory.mktemp("fld") / "f.npz"
    _small_field("info", normals=True).save(path)
    return path.read_bytes()


@_FUZZ
@given(data=st.data())
def test_fuzz_mutated_field_files_load_or_raise_value_error(saved_field, tmp_path, data):
    from field import InformationField

    raw = bytearray(saved_field)
    for _ in range(data.draw(st.integers(1, 6))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    p = tmp_path / "m.npz"
    p.write_bytes(bytes(raw))
    try:
        f = InformationField.load(p)
    except ValueError as exc:
        assert "\n" not in str(exc) and str(p) in str(exc)
        return
    # a mutation that slipped through (zip padding, ...) loads a field that answers sanely
    v = f.metric(f.voxel_centers[:5], np.repeat(np.eye(3)[None], 5, axis=0), "trace")
    assert np.all(np.isfinite(v))


@pytest.mark.parametrize("mangled", [b'"""', b"{[("])
def test_a_field_file_whose_array_header_does_not_tokenize_is_a_value_error(saved_field, tmp_path, mangled):
    """numpy tokenizes an .npy header's dict; a mangled one raises tokenize.TokenError (not a
    ValueError), found by the fuzz test above: it must become the loader's one-line ValueError."""
    import io
    import zipfile

    from field import InformationField

    src, out = zipfile.ZipFile(io.BytesIO(saved_field)), io.BytesIO()
    with zipfile.ZipFile(out, "w") as dst:  # a well-formed archive (CRCs right) whose first member's header is mangled
        for k, name in enumerate(src.namelist()):
            member = bytearray(src.read(name))
            if k == 0:
                i = member.index(b"{'descr'")
                member[i : i + len(mangled)] = mangled
            dst.writestr(name, bytes(member))
    p = tmp_path / "tok.npz"
    p.write_bytes(out.getvalue())
    with pytest.raises(ValueError, match=r"not a valid \.npy array \(TokenError\)") as info:
        InformationField.load(p)
    assert str(p) in str(info.value) and "\n" not in str(info.value)


@_FUZZ
@given(name=st.sampled_from(["result.json", "path.csv", "scenario.yaml"]), pos=st.floats(0, 1),
       cut=st.integers(0, 200), insert=st.binary(max_size=8))
def test_fuzz_mutated_result_folders_evaluate_or_raise_one_line(two_results, tmp_path_factory, name, pos, cut,
                                                                insert):
    from planner.evaluation.evaluate import read_result_dir

    d = tmp_path_factory.mktemp("res")
    two_results[0].save(d, plot=False)
    raw = (d / name).read_bytes()
    i = int(pos * len(raw))
    mutated = raw[:i] + insert + raw[i + cut :]
    (d / name).write_bytes(mutated)
    try:
        meta, _, t, _ = read_result_dir(d)
    except (ValueError, FileNotFoundError) as exc:  # ScenarioError is a ValueError
        assert "\n" not in str(exc) and str(exc)
        return
    assert len(t) == meta["n_poses"]
    if name != "result.json":  # the digest pins path.csv and scenario.yaml: only a no-op mutation passes
        assert mutated == raw


def test_field_file_with_deeply_nested_metadata_is_a_value_error(tmp_path):
    """JSON nested past the interpreter's recursion limit in a field file's metadata: one
    ValueError naming the file, not a RecursionError."""
    import json

    from field import InformationField

    path = tmp_path / "f.npz"
    _small_field().save(path)
    with np.load(path) as npz:
        parts = {k: npz[k] for k in npz.files}
    text = json.dumps(json.loads(str(parts.pop("meta"))))
    text = text[:-1] + ', "deep": ' + "[" * 30_000 + "]" * 30_000 + "}"
    out = tmp_path / "deep.npz"
    np.savez(out, meta=np.array(text), **parts)
    with pytest.raises(ValueError, match=r"deep\.npz.*meta: nested too deeply to be a field's metadata"):
        InformationField.load(out)
