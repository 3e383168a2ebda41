"""Smoke run of ``benchmarks/planner_backends.py`` (field vs point-cloud objective)."""

from __future__ import annotations

import json

import pytest

from benchmarks import planner_backends


@pytest.mark.slow
def test_planner_backends_smoke(tmp_path, capsys):
    out_path = tmp_path / "backends.json"
    assert planner_backends.main(["--landmarks", "300", "--iterations", "15", "--repeats", "2",
                                  "--out", str(out_path)]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "planning-time ratio pointcloud/field (medians of 2)" in text
    out = json.loads(out_path.read_text())
    f, p = out["backends"]["field"], out["backends"]["pointcloud"]
    assert out["landmarks"] == 300 and out["iterations"] == 15 and out["repeats"] == 2
    for row in (f, p):
        assert row["iterations"] == 15 and len(row["planning_times_s"]) == 2
        assert row["planning_time_s"] in row["planning_times_s"] and row["motion_cost_calls"] > 0
    # the field's edges take the fused path (no per-edge metric calls), the point cloud's the general one
    assert f["fused_edge_costs"] is True and f["metric_samples"] == 0
    assert p["fused_edge_costs"] is False and p["metric_samples"] > p["motion_cost_evaluations"]
    assert 0 < p["metric_time_s"] < p["planning_time_s"]
    assert out["planning_time_ratio"] == p["planning_time_s"] / f["planning_time_s"]
    assert out["pointcloud_metric_only_ratio"] == p["metric_time_s"] / f["planning_time_s"]
    h = out["backends"]["field_harmonic6"]  # the same landmarks, the harmonic field visibility
    assert h["fused_edge_costs"] is True and h["iterations"] == 15
    assert out["planning_time_ratio_harmonic"] == p["planning_time_s"] / h["planning_time_s"]
    assert set(out["field_build_s"]) == {"quadratic", "harmonic"}
