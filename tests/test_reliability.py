"""Hostile input and faults (issue 18): no crash, no hang, no silent nonsense, no stale results.

Each test here pins one guarantee of the README's "Reliability" section; every one of them
fails on the code before the issue (a7b3b08).
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from scenes import ScenarioError, load_scenario, parse_scenario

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
