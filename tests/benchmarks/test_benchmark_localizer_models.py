"""benchmarks/localizer_models.py: the smoke mode, its JSON, the docs page generated from it, bad options."""

import json

import pytest

pytest.importorskip("pycolmap")


def test_localizer_models_quick(tmp_path):
    from benchmarks.localizer_models import MODELS, main
    from field.metrics import METRICS

    out = tmp_path / "localizer_models.json"
    assert main(["--quick", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["quick"] is True and d["models"] == ["today", "matchable"]
    assert d["window_parameters"]["scale_ratio"] == 2.0 and d["window_parameters"]["max_angle_deg"] == 45.0
    (s,) = d["scenes"]
    assert s["scene"] == "room" and s["poses"] == 12 and s["localizer_focal_px"] == pytest.approx(200.0)
    src = json.load(open(d["source"]["results"], encoding="utf-8"))["scenes"][0]["poses"]["real"]["per_pose"]
    assert s["localized"] == sum(x == "ok" for x in src["status"][:12])
    for name in ("today", "matchable"):
        e = s["models"][name]
        assert e["spec"] == json.loads(json.dumps(MODELS[name]))
        assert set(e["point_cloud"]) == set(METRICS) and set(e["field"]) == set(METRICS)
        for v in (*e["point_cloud"].values(), *e["field"].values()):
            assert v["n_success"] == 12 and v["n_error"] == s["localized"]
    w = s["models"]["matchable"]["windows"]
    assert 0 < w["median_min_distance_m"] < w["median_max_distance_m"] <= w["reach_m"]
    assert s["models"]["matchable"]["field_max_range_m"] == pytest.approx(w["reach_m"])
    assert s["models"]["today"]["field_max_range_m"] == 3.5
    assert set(d["judge"]["room"]) == {"today/field", "today/point_cloud", "matchable/field", "matchable/point_cloud"}
    assert not list(tmp_path.glob(".*"))
    # the docs page is generated from this JSON
    gen = _generator()
    for _, name in gen.LOCALIZER_PLANNING_RUNS:  # the planning runs' tables come from the recorded JSON
        (tmp_path / name).write_text((gen.RESULTS / name).read_text(encoding="utf-8"), encoding="utf-8")
    page = gen.render((gen.PAGES / "localizer_models.md").read_text(encoding="utf-8"), tmp_path)
    assert "<!-- generated:" not in page and "{{" not in page
    assert "Recorded run (quick)" in page and "| room | matchable |" in page


@pytest.mark.parametrize("args, message", [
    (["--scenes", "attic"], "--scenes: 'attic' is not in"),
    (["--models", "today,psychic"], "--models: unknown model 'psychic'; expected some of today,"),
])  # fmt: skip
def test_bad_options_name_the_option(args, message):
    from benchmarks.localizer_models import main

    with pytest.raises(SystemExit) as e:
        main(args)
    assert str(e.value).startswith(message)


def _generator():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "docs" / "gen_benchmark_pages.py"
    spec = importlib.util.spec_from_file_location("gen_benchmark_pages_localizer_models", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
