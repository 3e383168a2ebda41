"""benchmarks/growth.py (issue 31, item 4): the sites, the growth arithmetic, a smoke run, the docs page."""

import importlib.util
import json
import math
import shutil
from pathlib import Path

import pytest

from benchmarks import growth

ROOT = Path(__file__).resolve().parents[2]


def test_sites_keep_density_and_height():
    assert growth.site_of(growth.BASE_SITE, 1) == (100.0, 10.0, 60_000)
    assert growth.site_of(growth.BASE_SITE, 4) == (200.0, 10.0, 240_000)
    assert growth.site_of(growth.BASE_SITE, 16) == (400.0, 10.0, 960_000)


def _site(scale, builds):
    side = 100.0 * math.sqrt(scale)
    return {"scale": scale, "area_m2": side * side, "builds": [
        {"workers": w, "seconds": t, "stored_bytes": b, "peak_rss_max_mib": m} if t else {"workers": w, "skipped": True}
        for w, t, b, m in builds]}  # fmt: skip


def test_growth_ratios_exponent_speedup():
    sites = [_site(1, [(1, 10.0, 100, 200.0), (2, 5.0, 100, 200.0)]),
             _site(4, [(1, 40.0, 400, 220.0), (2, 25.0, 400, 220.0)]),
             _site(16, [(1, None, 0, 0), (2, 100.0, 1600, 300.0)])]  # fmt: skip
    g = growth.growth(sites)
    one, two = g["by_workers"]["1"], g["by_workers"]["2"]
    assert one["time_ratio"] == {"1": 1.0, "4": 4.0} and one["time_exponent"] == pytest.approx(1.0)
    assert two["time_ratio"] == {"1": 1.0, "4": 5.0, "16": 20.0} and two["bytes_ratio"]["16"] == 16.0
    assert two["peak_rss_ratio"] == {"1": 1.0, "4": 1.1, "16": 1.5}
    assert two["time_exponent"] == pytest.approx(math.log(20.0) / math.log(16.0), rel=0.05)
    assert g["by_scale"]["1"]["speedup"] == {"1": 1.0, "2": 2.0}
    assert g["by_scale"]["4"]["speedup"] == {"1": 1.0, "2": 1.6}
    assert g["by_scale"]["16"]["speedup"] == {}  # no 1-worker build to compare with


@pytest.mark.parametrize("argv, message", [
    (["--skip", "16"], "--skip: SCALE:WORKERS (e.g. 16:1), got '16'"),
    (["--skip", "a:2"], "--skip: SCALE:WORKERS (e.g. 16:1), got 'a:2'"),
    (["--workers", "0"], "--workers: every value must be >= 1, got 0"),
    (["--scales", "4", "-1"], "--scales: every value must be >= 1, got -1"),
])  # fmt: skip
def test_bad_options(tmp_path, argv, message):
    out = tmp_path / "g.json"
    with pytest.raises(ValueError) as e:
        growth.main(["--quick", "--out", str(out), *argv])
    assert str(e.value) == message
    assert not out.exists()


def _generator():
    path = ROOT / "docs" / "gen_benchmark_pages.py"
    spec = importlib.util.spec_from_file_location("gen_benchmark_pages_growth", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_quick_run_and_docs_page(tmp_path):
    """The smallest real run: the 40 m site on 2 workers (1 worker skipped); the docs page renders from it."""
    out = tmp_path / "results" / "growth.json"
    doc = growth.main(["--quick", "--scales", "1", "--workers", "1", "2", "--skip", "1:1", "--out", str(out)])
    saved = json.loads(out.read_text())
    assert saved == json.loads(json.dumps(doc)) and saved["complete"] is True and saved["quick"] is True
    assert saved["skipped"] == [[1, 1]] and not list(out.parent.glob(".*"))
    (site,) = saved["sites"]
    assert site["size_m"] == [40.0, 40.0, 4.0] and site["landmarks"] == 1000 and site["buildings"] == 1
    skipped, built = site["builds"]
    assert skipped == {"workers": 1, "skipped": True}
    assert built["workers"] == 2 and len(built["peak_rss_per_worker_mib"]) == 2
    assert built["blocks"] == 25 and 0 < built["stored_blocks"] <= built["reached_blocks"] <= 25  # 5 x 5 x 1
    assert 0 < built["stored_bytes"] < built["dense_bytes"] and built["seconds"] > 0
    assert built["peak_rss_max_mib"] == max(built["peak_rss_per_worker_mib"]) > 50
    assert len(built["load_before"]) == 3 and saved["growth"]["by_scale"]["1"]["speedup"] == {}
    shutil.copytree(ROOT / "benchmarks" / "results" / "scale", out.parent / "scale")  # the page quotes it too
    gen = _generator()
    page = gen.render((gen.PAGES / "growth.md").read_text(encoding="utf-8"), out.parent)
    assert "<!-- generated:" not in page and "{{" not in page
    head = f"| 1x | 40 x 40 x 4 | 1,000 | {built['reached_blocks']} / 25 |"
    assert f"{head} 1 | not run |" in page
    assert f"{head} 2 | {built['seconds']:.1f} | n/a | {built['peak_rss_max_mib']:.0f} |" in page
    assert "builds left out: 1x on 1 worker;" in page and "Recorded run (quick)" in page
    shutil.rmtree(out.parent)


def test_resume_keeps_the_measured_sites(tmp_path):
    """``--resume``: the sites already in the JSON are kept (not rebuilt), the growth recomputed;
    a JSON of another base site is refused."""
    out = tmp_path / "growth.json"
    base = {"size_m": [40.0, 40.0, 4.0], "landmarks": 1000, "landmarks_per_m2": 1000 / 1600}
    field = {"voxel_m": 0.25, "kernel": "trace", "dtype": "float32", "max_range_m": 5.0, "block_voxels": 32}
    sites = [_site(4, [(1, 40.0, 400, 220.0)]), _site(1, [(1, 10.0, 100, 200.0)])]
    out.write_text(json.dumps({"started": "2026-01-01T00:00:00+00:00", "base_site": base, "field": field,
                               "machine": {"load_at_start": [1.0, 1.0, 1.0]}, "sites": sites}))  # fmt: skip
    doc = growth.main(["--quick", "--scales", "4", "1", "--workers", "1", "--resume", "--out", str(out)])
    assert [s["scale"] for s in doc["sites"]] == [1, 4] and doc["complete"] is True
    assert doc["resumed"] == {"from_started": "2026-01-01T00:00:00+00:00", "scales": [1, 4],
                              "load_at_start": [1.0, 1.0, 1.0]}  # fmt: skip
    assert doc["growth"]["by_workers"]["1"]["time_ratio"] == {"1": 1.0, "4": 4.0}
    assert json.loads(out.read_text())["sites"] == doc["sites"]
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"base_site": dict(base, landmarks=5), "field": field, "sites": []}))
    with pytest.raises(ValueError, match=r"^--resume: .*other.json was measured on another base site or field"):
        growth.main(["--quick", "--resume", "--out", str(other)])
