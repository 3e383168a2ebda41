"""Planning on a tiled field (issue 17): ``build-field`` then ``field.path`` in the scenario."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("zarr")

from field import open_tiled  # noqa: E402
from planner import plan  # noqa: E402
from planner.cli import main  # noqa: E402
from planner.worlds import load_scenario  # noqa: E402
from scenes import ScenarioError, build_field, build_world  # noqa: E402

SMALL = """
name: small_two_walls
seed: 0
scene:
  builtin: two_walls
  params: {length: 8.0, width: 5.0, height: 2.5}
landmarks: {count: 600, textured_only: true}
camera: {model: cone, half_fov_deg: 45.0, max_range: 3.0}
field: {voxel_size: 0.5%s}
robot: {shape: sphere, radius: 0.2, margin: 0.05}
start: {position: [1.0, 1.0, 1.2], yaw_deg: -90.0}
goal: {position: [7.0, 1.0, 1.2], yaw_deg: -90.0}
planner: {name: rrtstar, space: xyz_yaw, time_limit: 20.0, max_iterations: 100, validity_resolution: 0.02}
objective: {information_weight: 1.0, metric: trace}
"""


@pytest.mark.slow
def test_build_field_cli_then_plan_on_the_store(tmp_path, capsys):
    dense_yaml = tmp_path / "dense.yaml"
    dense_yaml.write_text(SMALL % "")
    tiled_yaml = tmp_path / "tiled.yaml"
    tiled_yaml.write_text(SMALL % ", path: map.zarr")
    # --out defaults to field.path (relative to the YAML file)
    assert main(["build-field", str(tiled_yaml), "--scheduler", "inline", "--dtype", "float64", "--block-voxels",
                 "5", "--quiet"]) == 0  # fmt: skip
    assert "blocks stored" in capsys.readouterr().out
    store = open_tiled(tmp_path / "map.zarr")
    sc_dense = load_scenario(dense_yaml)
    dense = build_field(sc_dense, build_world(sc_dense))
    sc_tiled = load_scenario(tiled_yaml)
    from_store = build_field(sc_tiled, build_world(sc_tiled))
    assert store.kernel == dense.kernel == from_store.kernel
    np.testing.assert_array_equal(from_store.kernel_data, dense.kernel_data)  # bitwise: same grid, float64
    a = plan(dense_yaml, seed=3)
    b = plan(tiled_yaml, seed=3)
    assert a.solved and b.solved
    assert a.cost == b.cost and np.array_equal(a.positions, b.positions)
    # an existing store is not replaced without --overwrite
    assert main(["build-field", str(tiled_yaml), "--scheduler", "inline", "--quiet"]) == 1
    assert "exists" in capsys.readouterr().err


@pytest.mark.slow
def test_field_path_errors(tmp_path, capsys, monkeypatch):
    y = tmp_path / "s.yaml"
    y.write_text(SMALL % ", path: missing.zarr")
    sc = load_scenario(y)
    with pytest.raises(ScenarioError, match="field.path.*no such tiled field store"):
        build_field(sc, build_world(sc))
    assert main(["run", str(y), "--out", str(tmp_path / "o"), "--quiet"]) == 1
    assert "field.path" in capsys.readouterr().err
    pytest.importorskip("distributed")
    import field.tiled

    monkeypatch.setattr(field.tiled, "SCHEDULER_TIMEOUT_S", 1.0)
    assert main(["build-field", str(y), "--out", str(tmp_path / "m.zarr"), "--scheduler", "tcp://127.0.0.1:9",
                 "--quiet"]) == 1  # fmt: skip
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err
    assert not (tmp_path / "m.zarr").exists()


def test_planning_box_too_big_for_a_dense_subfield(tmp_path, monkeypatch):
    y = tmp_path / "s.yaml"
    y.write_text(SMALL % ", path: map.zarr")
    assert main(["build-field", str(y), "--scheduler", "inline", "--quiet"]) == 0
    import field.limits

    monkeypatch.setattr(field.limits, "MAX_FIELD_BYTES", 10_000)
    y.write_text(SMALL % ", path: map.zarr, access: dense")  # auto would read the blocks
    sc = load_scenario(y)
    with pytest.raises(ScenarioError, match="field.lower/upper"):
        build_field(sc, build_world(sc))


def test_store_built_for_other_inputs_is_refused(tmp_path, capsys):
    """A store serves only the scenario inputs it was built from; build-field --overwrite rebuilds it."""
    y = tmp_path / "s.yaml"
    y.write_text(SMALL % ", path: map.zarr")
    assert main(["build-field", str(y), "--scheduler", "inline", "--quiet"]) == 0
    store = tmp_path / "map.zarr"
    cases = {
        "count": (("count: 600", "count: 300"),
                  f"field.path: {store} was built for 600 landmarks, the scenario has 300"),
        "textured": (("textured_only: true", "textured_only: false"),
                     f"field.path: {store} was built for landmarks at other positions"),
        "range": (("max_range: 3.0", "max_range: 2.0"),
                  f"field.path: {store} was built for max_range 3.0, the scenario has max_range 2.0"),
        "voxel": (("voxel_size: 0.5", "voxel_size: 0.25"),
                  f"field.path: {store} was built for voxel_size 0.5, the scenario has voxel_size 0.25"),
    }  # fmt: skip
    for name, ((old, new), expected) in cases.items():
        other = tmp_path / f"{name}.yaml"
        other.write_text((SMALL % ", path: map.zarr").replace(old, new))
        sc = load_scenario(other)
        with pytest.raises(ScenarioError) as info:
            build_field(sc, build_world(sc))
        assert str(info.value).startswith(expected), (name, str(info.value))
        assert str(info.value).endswith("rebuild it for this scenario: python -m planner build-field SCENARIO "
                                        "--overwrite")  # fmt: skip
    assert main(["run", str(tmp_path / "count.yaml"), "--out", str(tmp_path / "o"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"error: field.path: {store} was built for 600 landmarks, the scenario has 300")
    assert err.count("\n") == 1
    # rebuilt for the other scenario, the store serves it
    assert main(["build-field", str(tmp_path / "count.yaml"), "--scheduler", "inline", "--quiet", "--overwrite"]) == 0
    sc = load_scenario(tmp_path / "count.yaml")
    assert build_field(sc, build_world(sc)).landmarks.shape == (300, 3)


def test_build_field_scheduler_not_dask_names_the_option(tmp_path, capsys, monkeypatch):
    import socket

    pytest.importorskip("distributed")
    import field.tiled

    monkeypatch.setattr(field.tiled, "SCHEDULER_TIMEOUT_S", 1.0)
    y = tmp_path / "s.yaml"
    y.write_text(SMALL % "")
    with socket.socket() as silent:  # listens, never answers (like a dashboard port waiting for a request)
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        addr = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        assert main(["build-field", str(y), "--out", str(tmp_path / "m.zarr"), "--scheduler", addr, "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err == f"error: --scheduler: {addr!r} is not a Dask scheduler (no Dask handshake within 1 s: a dashboard " \
                  "or another HTTP port?)\n"  # fmt: skip
    assert not (tmp_path / "m.zarr").exists()
