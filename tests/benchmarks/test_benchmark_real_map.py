"""Smoke test of benchmarks/real_map.py (issue 14)."""

import json

import pytest

pytest.importorskip("pycolmap")


@pytest.mark.slow
def test_real_map_quick(tmp_path):
    from benchmarks.real_map import main

    out = tmp_path / "r.json"
    assert main(["--quick", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["n_colmap"] > 1000 and res["position_error_median_m"] < 0.01
    rho = res["spearman"]["cull_backfaces"]
    assert rho["true_same"] > 0.9 and rho["true_all"] > 0.9
    assert not list(tmp_path.glob(".*"))
