"""Site plan benchmark smoke run (``python -m benchmarks.site_plan --quick``) on a small tiled store."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("zarr")

from benchmarks import site_plan  # noqa: E402
from planner.cli import main as cli  # noqa: E402

SMALL = """
name: small_two_walls
seed: 0
scene:
  builtin: two_walls
  params: {length: 8.0, width: 5.0, height: 2.5}
landmarks: {count: 300, textured_only: true}
camera: {model: cone, half_fov_deg: 45.0, max_range: 3.0}
field: {voxel_size: 0.5, path: map.zarr}
robot: {shape: sphere, radius: 0.2, margin: 0.05}
start: {position: [1.0, 1.0, 1.2], yaw_deg: -90.0}
goal: {position: [7.0, 1.0, 1.2], yaw_deg: -90.0}
planner: {name: rrtstar, space: xyz_yaw, time_limit: 20.0, max_iterations: 20, validity_resolution: 0.05}
objective: {information_weight: 1.0, metric: trace}
"""


def test_time_output_parsing():
    text = ("\tElapsed (wall clock) time (h:mm:ss or m:ss): 1:02.50\n"
            "\tMaximum resident set size (kbytes): 524288\n")  # fmt: skip
    assert site_plan._MAX_RSS.search(text).group(1) == "524288"
    assert site_plan._wall_seconds(site_plan._WALL.search(text).group(1)) == 62.5
    assert site_plan._wall_seconds("1:00:01") == 3601.0


def test_a_scenario_is_required(capsys):
    with pytest.raises(SystemExit):
        site_plan.main([])
    assert "--scenario: give the site's YAML" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        site_plan.main(["--scenario", "s.yaml", "--cache-mib", "0"])
    assert "--cache-mib: must be > 0, got 0.0" in capsys.readouterr().err


@pytest.mark.timeout(300)
@pytest.mark.slow
def test_quick_run_on_blocks(tmp_path):
    y = tmp_path / "s.yaml"
    y.write_text(SMALL)
    assert cli(["build-field", str(y), "--scheduler", "inline", "--block-voxels", "5", "--quiet"]) == 0
    out = site_plan.main(["--scenario", str(y), "--quick", "--access", "blocks", "--max-iterations", "20",
                          "--cache-mib", "8", "--out", str(tmp_path / "res")])  # fmt: skip
    saved = json.loads((tmp_path / "res" / "site_plan_quick.json").read_text())
    assert saved == json.loads(json.dumps(out))
    run = saved["runs"]["blocks"]
    assert run["field"]["type"] == "TiledBox" and run["cache_budget_mib"] == 8
    assert run["plan"]["solved"] and run["plan"]["iterations"] == 20 and run["plan"]["fused_edge_costs"] is False
    assert run["cache_after_plan"]["budget"] == 8 * 2**20 and run["cache_after_plan"]["misses"] > 0
    assert 50 < run["peak_rss_mib"] < 4096 and run["stages"]["plan"]["peak_rss_mib"] <= run["peak_rss_mib"] + 1
    assert run["versions"]["numpy"] and "optimize" not in run
