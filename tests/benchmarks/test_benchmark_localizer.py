"""benchmarks/localizer.py (issue 27, item 4): the smoke mode, the summary's arithmetic, bad options."""

import json

import pytest

pytest.importorskip("pycolmap")


def test_localizer_quick(tmp_path):
    from benchmarks.localizer import main

    out = tmp_path / "localizer.json"
    assert main(["--quick", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["quick"] is True and d["complete"] is True and d["scenes_asked"] == ["room"]
    assert d["options"]["seeds"] == [0] and d["options"]["poses"] == 4 and d["options"]["max_iterations"] == 300
    assert d["versions"]["pycolmap"] and len(d["machine"]["load_average"]) == 3
    (s,) = d["scenes"]
    assert s["scene"] == "room" and s["scenario"] == "colmap_room"
    assert s["camera"]["localizer"] == [160, 120] and s["camera"]["scenario"] == [640, 480]
    assert s["camera"]["fx"] == pytest.approx(100.0)  # 400 px at 640 wide, scaled to 160
    assert [(r["setting"], r["seed"], r["solved"]) for r in s["runs"]] == [("length_only", 0, True), ("aware", 0, True)]
    for r in s["runs"]:
        real, sim = r["real"]["per_pose"], r["simulated"]
        n = len(real["status"])
        assert n >= 2 and len(sim["status"]) == n and len(real["n_inliers"]) == n  # the same poses
        assert r["real"]["summary"]["failure_rate"] == pytest.approx(sum(x != "ok" for x in real["status"]) / n)
        assert len(real["nearest_map_point_m"]) == n and len(real["map_points_in_range"]) == n
    p = s["poses"]
    assert p["n"] == 4 and len(p["field_position_trace"]) == 4 and len(p["real"]["per_pose"]["status"]) == 4
    assert set(p["spearman"]) >= {"field_vs_real_error", "field_vs_real_success", "field_vs_simulated_error"}
    t = s["summary"]["targets"]
    lo, aw = s["runs"][0]["path_length_m"], s["runs"][1]["path_length_m"]
    assert t["length_ratio"] == pytest.approx(aw / lo)
    assert t["length_ratio_held"] == (aw / lo <= 1.5)
    assert set(t["real"]) == {"failure_rate_cut", "failure_rate_cut_held", "median_error_cut", "median_error_cut_held"}
    assert not list(tmp_path.glob(".*"))
    # the docs page is generated from this JSON
    gen = _generator()
    page = gen.render((gen.PAGES / "localizer.md").read_text(encoding="utf-8"), tmp_path)
    assert "<!-- generated:" not in page and "{{" not in page
    n = len(s["runs"][0]["real"]["per_pose"]["status"])
    assert f"| room | length only | 1 | {n} | {lo:.2f} |" in page
    assert "Recorded run (quick): seeds 0; `max_iterations` 300; the real localizer's images 160x120 px" in page


def _generator():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "docs" / "gen_benchmark_pages.py"
    spec = importlib.util.spec_from_file_location("gen_benchmark_pages_localizer", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(seed, setting, length, status, errors):
    return {"seed": seed, "setting": setting, "path_length_m": length,
            "real": {"per_pose": {"status": status, "position_error_m": errors, "n_inliers": [50] * len(status)}},
            "simulated": {"status": status, "position_error_m": errors}}  # fmt: skip


def test_summarize_targets():
    from benchmarks.localizer import summarize

    scene = {"runs": [
        _run(0, "length_only", 10.0, ["ok", "no_pose", "ok", "too_few_inliers"], [0.02, None, 0.04, 0.5]),
        _run(0, "aware", 12.0, ["ok", "ok", "ok", "ok"], [0.01, 0.02, 0.02, 0.03]),
        _run(1, "length_only", 8.0, ["ok", "ok"], [0.03, 0.03]),
        _run(1, "aware", 16.0, ["ok", "no_pose"], [0.02, None]),
    ], "poses": {"spearman": {"field_vs_real_error": [-0.7, 100], "field_vs_real_success": [0.3, 150]}}}  # fmt: skip
    s = summarize(scene)
    lo, aw = s["settings"]["length_only"], s["settings"]["aware"]
    assert lo["real_failure_rate"] == pytest.approx(2 / 6) and aw["real_failure_rate"] == pytest.approx(1 / 6)
    assert lo["real_failures"] == {"no_pose": 1, "too_few_inliers": 1}
    assert lo["real_median_error_m"] == pytest.approx(0.03) and aw["real_median_error_m"] == pytest.approx(0.02)
    t = s["targets"]
    assert t["real"]["failure_rate_cut"] == pytest.approx(0.5) and t["real"]["failure_rate_cut_held"] is True
    assert t["real"]["median_error_cut"] == pytest.approx(1 / 3) and t["real"]["median_error_cut_held"] is True
    assert s["length_ratios"] == [pytest.approx(1.2), pytest.approx(2.0)]
    assert t["length_ratio"] == pytest.approx(1.6) and t["length_ratio_held"] is False
    assert t["rho_error_held"] is True and t["rho_success_held"] is False


def test_summarize_no_failures_to_cut():
    from benchmarks.localizer import summarize

    scene = {"runs": [_run(0, "length_only", 10.0, ["ok", "ok"], [0.02, 0.02]),
                      _run(0, "aware", 10.0, ["ok", "ok"], [0.02, 0.02])], "poses": {}}  # fmt: skip
    t = summarize(scene)["targets"]
    assert t["real"]["failure_rate_cut_held"] is None  # nothing to cut: neither held nor missed
    assert t["real"]["median_error_cut"] == 0.0 and t["real"]["median_error_cut_held"] is False
    assert t["rho_error_held"] is False


def test_scaled_camera():
    from benchmarks.localizer import scaled_camera
    from field import PinholeCamera

    cam = PinholeCamera(400.0, 410.0, 320.0, 240.0, 640, 480, 0.1, 3.5)
    c = scaled_camera(cam, 320, 240)
    assert (c.fx, c.fy, c.cx, c.cy, c.width, c.height) == (200.0, 205.0, 160.0, 120.0, 320, 240)
    assert scaled_camera(cam, None, None) is cam
    with pytest.raises(ValueError, match=r"--width/--height: at least 16 px, got 8x6"):
        scaled_camera(cam, 8, None)


@pytest.mark.parametrize("argv, message", [
    (["--scenes", "room,nowhere"], "--scenes: unknown scene 'nowhere'"),
    (["--seeds", "0"], "--seeds: must be >= 1, got 0"),
    (["--spacing", "-1"], "--spacing: must be > 0 m, got -1.0"),
    (["--width", "8"], "--width/--height: at least 16 px, got --width 8"),
    (["--workers", "0"], "--workers: must be >= 1, got 0"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler and --workers: one or the other"),
])  # fmt: skip
def test_bad_options(tmp_path, argv, message):
    from benchmarks.localizer import main

    out = tmp_path / "x.json"
    with pytest.raises(SystemExit) as e:
        main([*argv, "--out", str(out)])
    assert message in str(e.value)
    assert not out.exists()


def test_blank_image_has_no_features_and_no_pose():
    """A view of an untextured surface gives no SIFT keypoint: no features, a ``no_pose`` (not a crash)."""
    import numpy as np

    from planner.evaluation.colmap_localizer import ColmapLocalizer
    from planner.worlds import load_scenario
    from scenes import build_world
    from scenes.feature_map import FeatureMap

    sc = load_scenario("scenes/examples/room.yaml")
    world = build_world(sc)
    fmap = FeatureMap(np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0]]), np.arange(1, 3), np.zeros((2, 128), np.uint8),
                      np.arange(2), "test")  # fmt: skip
    from field import PinholeCamera

    loc = ColmapLocalizer(world, fmap, PinholeCamera(80.0, 80.0, 80.0, 60.0, 160, 120, 0.1, 6.0))
    uv, desc = loc.features(np.full((120, 160), 128, dtype=np.uint8))
    assert uv.shape == (0, 2) and desc.shape == (0, 128) and desc.dtype == np.uint8


def test_failed_scene_recorded_others_run(tmp_path, monkeypatch):
    """Scenes run through benchmarks._sweep: a scene that raises is recorded in ``errors`` (exit
    status 1) and the JSON is written; serial runs too (they used to end at the first failure)."""
    import benchmarks.localizer as bl

    def refuse(task):
        raise ValueError(f"no map for {task[0]}")

    monkeypatch.setattr(bl, "run_scene", refuse)
    out = tmp_path / "x.json"
    assert bl.main(["--scenes", "room,warehouse", "--out", str(out)]) == 1
    d = json.loads(out.read_text())
    assert d["errors"] == {"room": "ValueError: no map for room", "warehouse": "ValueError: no map for warehouse"}
    assert d["complete"] is False and d["scenes"] == [] and d["sweep"] == "serial"
