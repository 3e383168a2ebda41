"""benchmarks/visibility_accuracy.py: its statistics (closed forms) and a quick smoke run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchmarks import visibility_accuracy as va


def test_spearman_ceiling_closed_form():
    """Tie groups of sizes t_g cap the correlation at sqrt(1 - sum (t^3 - t) / (D^3 - D))."""
    rng = np.random.default_rng(0)
    D = 200
    rows = []
    for zeros in (0, 10, 60, 120):
        row = np.concatenate([np.zeros(zeros), rng.uniform(1.0, 2.0, D - zeros)])
        rows.append(rng.permutation(row))
    rows = np.array(rows)
    med, share = va.spearman_ceiling(rows)
    want = [math.sqrt(1.0 - (t**3 - t) / (D**3 - D)) for t in (0, 10, 60, 120)]
    # the per-row values, through the same function on one row at a time
    got = [va.spearman_ceiling(r[None])[0] for r in rows]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert med == pytest.approx(np.median(want), rel=1e-12)
    assert share == 0.5  # 60 and 120 tied zeros give <= 0.99 (0.987, 0.885)
    # -inf (logdet of a blind view) ties like zeros do
    logdet = np.where(rows == 0.0, -np.inf, np.log(np.where(rows == 0.0, 1.0, rows)))
    np.testing.assert_allclose([va.spearman_ceiling(r[None])[0] for r in logdet], want, rtol=1e-12)


def test_a_perfect_model_scores_the_ceiling_and_no_regret():
    rng = np.random.default_rng(1)
    dirs = va.fibonacci_sphere(300)
    exact = np.maximum(rng.normal(size=(6, 300)), 0.0)  # about half the directions tie at 0
    field = exact + 1e-9 * rng.uniform(size=exact.shape)  # tie-free, same order elsewhere
    st = va.evaluate_setting(None, field, exact, dirs, "trace")
    assert st["regret_p90"] == 0.0 and st["best_view_angle_p90_deg"] == 0.0
    assert st["spearman_median"] == pytest.approx(va.spearman_ceiling(exact)[0], rel=1e-12)
    assert st["spearman_median"] < 0.99  # the target is out of reach with half the views blind
    # regret: the exact value lost at the model's best direction (golden)
    rows = np.arange(6)
    best = np.argmax(exact, axis=1)
    second = np.argsort(exact, axis=1)[:, -2]
    model = exact.copy()
    model[rows, second] = exact[rows, best] + 1.0  # the model prefers the second-best direction
    st = va.evaluate_setting(None, model, exact, dirs, "trace")
    want = 1.0 - exact[rows, second] / exact[rows, best]
    assert st["regret_median"] == pytest.approx(np.median(want), rel=1e-12)


@pytest.mark.slow
def test_quick_run_smoke():
    res = va.run(quick=True, scene_names=["four_walls"], degrees=[2, 4])
    sres = res["scenes"]["four_walls"]
    assert set(sres["spearman_ceiling"]) == {f"{ref}/{m}" for ref in ("cone", "pinhole_occlusion")
                                             for m in ("trace", "position_trace", "logdet")}  # fmt: skip
    for v in sres["spearman_ceiling"].values():
        assert 0.0 < v["median"] <= 1.0 and 0.0 <= v["share_at_most_0.99"] <= 1.0
    assert {"harmonic_L2", "harmonic_L4"} <= set(sres["models"])
    for m in sres["models"].values():
        for key in ("cone/trace", "cone/position_trace", "cone/logdet"):
            st = m[key]
            assert 0.0 <= st["regret_median"] <= st["regret_p90"] <= 1.0
            # no model ranks better than the ceiling of the exact ties (NaN: a model whose
            # values are all equal, e.g. a logdet of -inf everywhere, has no rank correlation)
            assert not st["spearman_median"] > sres["spearman_ceiling"][key]["median"] + 1e-12
    assert {"harmonic_L2", "harmonic_L4"} <= set(res["targets"])
    # every model also fitted under v >= 0; issue 29's targets checked on the default quadratic
    assert {"harmonic_nonneg_L2", "harmonic_nonneg_L4", "quadratic_nonneg_b0.6_r0.6"} <= set(sres["models"])
    t = res["targets_nonnegative"]["quadratic"]
    assert t["model"] == "quadratic_nonneg_b0.6_r0.6" and t["signed_model"] == "quadratic_b0.6_r0.6"
    assert set(t["per_scene"]) == {"four_walls"} and isinstance(t["regret_pass"], bool)
    assert set(t["per_scene"]["four_walls"]) == {"trace", "position_trace", "logdet"}
    assert "harmonic" not in res["targets_nonnegative"]  # L = 6 not in this run
    text = va.table(res)
    assert "Spearman ceiling" in text and "harmonic_L4" in text
    json.dumps(res)  # JSON-serializable
