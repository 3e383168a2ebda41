"""Smoke test of benchmarks/scale.py's query part (issue 31): ``--queries-only`` on a small store,
in-process. Checks the JSON's structure, the hit and miss counts of the cold and warm runs (the
fitting batch reads nothing warm) and that an existing JSON keeps its other keys. No timing is
asserted: a shared machine makes timings meaningless here."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("zarr")


def test_queries_only_on_a_small_store(tmp_path, capsys):
    from benchmarks.scale import main
    from field import QuadraticVisibility, build_tiled, open_tiled

    pts = np.random.default_rng(0).uniform([0, 0, 0], [6, 12, 3], (300, 3))
    build_tiled(pts, [0, 0, 0], [12, 12, 3], 0.25, QuadraticVisibility.from_fov(0.8), tmp_path / "s.zarr",
                kernel="trace", sigma=0.01, max_range=1.0, dtype=np.float32, block_voxels=8, client="inline")  # fmt: skip
    out = tmp_path / "out"
    out.mkdir()
    (out / "scale_quick.json").write_text(json.dumps({"site": {"size_m": [12, 12, 3]}, "queries": {"old": 1}}))
    slot = 8**3 * 10 * 4
    main(["--queries-only", "--quick", "--store", str(tmp_path / "s.zarr"), "--out", str(out),
          "--cache-bytes", str(40 * slot + 40)])  # fmt: skip
    d = json.loads((out / "scale_quick.json").read_text())
    assert d["site"] == {"size_m": [12, 12, 3]} and "old" not in d["queries"]
    q = d["queries"]
    fit = q["fit"]
    assert fit["blocks"] == 36 and fit["poses"] == 100_000  # 90 % of 40 slots
    assert (fit["cold_hits"], fit["cold_misses"], fit["warm_hits"], fit["warm_misses"]) == (0, 36, 36, 0)
    assert fit["warm_hit_rate"] == 1.0 and fit["cold_hit_rate"] == 0.0 and fit["warm_evictions"] == 0
    stored = len(open_tiled(tmp_path / "s.zarr").stored_blocks)
    assert stored > q["cache"]["capacity"] == 40  # the uniform batch reads more than the cache holds
    assert q["cold_misses"] >= stored and q["warm_misses"] > 0 and q["warm_evictions"] > 0
    for rec in (q, fit, q["local"]):
        assert rec["cold_s"] > 0 and rec["warm_s"] > 0 and rec["warm_over_cold"] == rec["cold_s"] / rec["warm_s"]
        assert rec["cache"]["bytes"] <= rec["cache"]["budget"] == 40 * slot + 40
    printed = capsys.readouterr().out
    assert "fit: 100,000 poses" in printed and "faster), hit rate cold 0.000 warm 1.000" in printed
