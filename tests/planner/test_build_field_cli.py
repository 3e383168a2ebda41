"""``python -m planner build-field`` (issue 28, item 5): it reads only what the field uses, reports
progress in blocks with the time left, and starts no dashboard unless asked."""

from __future__ import annotations

import re

import numpy as np
import pytest

pytest.importorskip("zarr")

from field import open_tiled  # noqa: E402
from planner.cli import main  # noqa: E402
from planner.worlds import load_scenario  # noqa: E402
from scenes import build_field, build_world  # noqa: E402

BASE = """
name: small_two_walls
seed: 0
scene:
  builtin: two_walls
  params: {length: 8.0, width: 5.0, height: 2.5}
landmarks: {count: 600, textured_only: true}
camera: {model: cone, half_fov_deg: 45.0, max_range: 3.0}
field: {voxel_size: 0.5, path: map.zarr}
robot: {shape: sphere, radius: 0.2, margin: 0.05}
start: {position: %s, yaw_deg: -90.0}
goal: {position: [7.0, 1.0, 1.2], yaw_deg: -90.0}
planner: %s
objective: {information_weight: %s, metric: trace}
trajectory: %s
"""
GOOD = ("[1.0, 1.0, 1.2]", "{name: rrtstar, time_limit: 20.0}", "1.0", "{}")
# the start inside the south wall (y = 0), a planner time limit < 0, a negative weight, a bad trajectory key
BROKEN = ("[4.0, 0.0, 1.2]", "{name: rrtstar, time_limit: -1.0}", "-3.0", "{max_speed: -1.0, no_such_key: 1}")


def test_builds_the_field_of_a_scenario_whose_other_sections_are_broken(tmp_path, capsys):
    good, broken = tmp_path / "good", tmp_path / "broken"
    good.mkdir()
    broken.mkdir()
    (good / "s.yaml").write_text(BASE % GOOD)
    (broken / "s.yaml").write_text(BASE % BROKEN)
    # run validates the whole scenario ...
    assert main(["run", str(broken / "s.yaml"), "--out", str(tmp_path / "run")]) == 1
    assert capsys.readouterr().err.startswith("error: ")
    # ... build-field only the world's sections and objective.metric: the same field either way
    for d in (good, broken):
        assert main(["build-field", str(d / "s.yaml"), "--scheduler", "inline", "--dtype", "float64",
                     "--block-voxels", "5", "--quiet"]) == 0, capsys.readouterr().err  # fmt: skip
        assert "blocks stored" in capsys.readouterr().out
    a, b = open_tiled(good / "map.zarr"), open_tiled(broken / "map.zarr")
    assert a.kernel == b.kernel == "trace"
    sc = load_scenario(good / "s.yaml")
    dense = build_field(sc, build_world(sc)).kernel_data
    np.testing.assert_array_equal(a.subfield().kernel_data, dense)  # bitwise: same grid, float64
    np.testing.assert_array_equal(b.subfield().kernel_data, dense)


def test_a_broken_world_or_metric_is_still_refused_naming_the_key(tmp_path, capsys):
    p = tmp_path / "s.yaml"
    p.write_text((BASE % GOOD).replace("metric: trace", "metric: no_such_metric"))
    assert main(["build-field", str(p), "--scheduler", "inline", "--quiet"]) == 1
    assert capsys.readouterr().err.startswith("error: objective.metric: ")
    p.write_text((BASE % GOOD).replace("voxel_size: 0.5", "voxel_size: -0.5"))
    assert main(["build-field", str(p), "--scheduler", "inline", "--quiet"]) == 1
    assert capsys.readouterr().err.startswith("error: field.voxel_size: must be > 0")


START = re.compile(r"^building (\d+) blocks of 125 voxels each \((\d+) tasks, 1 process, inline\)$")
STEP = re.compile(r"^blocks (\d+) of (\d+) \((\d+) %\), \d+\.\d s, (about (\d+ s|\d+ min \d\d s) left|done)$")


def test_progress_lines_count_blocks_and_give_the_time_left(tmp_path, capsys):
    p = tmp_path / "s.yaml"
    p.write_text(BASE % GOOD)
    assert main(["build-field", str(p), "--scheduler", "inline", "--block-voxels", "5"]) == 0
    err = capsys.readouterr().err.splitlines()
    m = START.match(err[0])
    assert m, err
    n = int(m.group(1))
    steps = [STEP.match(line) for line in err[1:]]
    assert steps and all(steps), err
    assert [int(s.group(2)) for s in steps] == [n] * len(steps)
    assert steps[-1].group(1) == str(n) and steps[-1].group(3) == "100" and steps[-1].group(4) == "done"
    assert len(err) == 1 + len(steps)  # nothing else: no Dask line, no bar
    assert main(["build-field", str(p), "--scheduler", "inline", "--block-voxels", "5", "--overwrite",
                 "--quiet"]) == 0  # fmt: skip
    assert capsys.readouterr().err == ""


def test_block_progress_eta():
    from field.tiled import _BlockProgress, _seconds_text

    rep = _BlockProgress([3, 3, 4], interval=0.0)
    rep.t0 -= 10.0  # 10 s elapsed at the first report
    records = []
    rep.log = type("L", (), {"info": lambda self, fmt, *a: records.append(fmt % a)})()
    rep(1)
    rep(0)
    rep(2)
    assert re.fullmatch(r"blocks 3 of 10 \(30 %\), 10\.\d s, about 2\d s left", records[0]), records
    assert re.fullmatch(r"blocks 6 of 10 \(60 %\), 10\.\d s, about 7 s left", records[1]), records
    assert re.fullmatch(r"blocks 10 of 10 \(100 %\), 10\.\d s, done", records[2]), records
    assert [_seconds_text(s) for s in (0.4, 45, 200, 7300)] == ["0 s", "45 s", "3 min 20 s", "2 h 01 min"]


def test_dashboard_needs_a_cluster(tmp_path, capsys):
    p = tmp_path / "s.yaml"
    p.write_text(BASE % GOOD)
    assert main(["build-field", str(p), "--scheduler", "inline", "--dashboard"]) == 1
    assert capsys.readouterr().err == ("error: dashboard: Dask's dashboard needs a Dask cluster, not --scheduler "
                                       "'inline'\n")
    assert not (tmp_path / "map.zarr").exists()
