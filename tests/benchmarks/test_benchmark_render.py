"""Smoke test of benchmarks/render.py (issue 27)."""

import json


def test_render_benchmark_quick(tmp_path):
    from benchmarks.render import main

    out = tmp_path / "render.json"
    assert main(["--quick", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert (res["width"], res["height"], res["images"], res["quick"]) == (160, 120, 4, True)
    assert res["images_per_s_median"] > 0 and len(res["images_per_s_all"]) == 1
    assert res["hit_fraction_first_image"] == 1.0  # inside the closed room every ray hits
    assert 20 < res["mean_intensity"] < 235
    assert res["seed"] == 0 and res["versions"]["numpy"] and res["target_met"] is None
    assert not list(tmp_path.glob(".*"))
