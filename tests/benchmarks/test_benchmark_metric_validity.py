"""benchmarks/metric_validity.py: its rank statistics (against scipy) and a quick smoke run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import rankdata, spearmanr

from benchmarks import metric_validity as mv
from field import METRICS


def test_average_ranks_ties_and_infinities():
    x = np.array([3.0, -np.inf, 0.0, 0.0, np.inf, -np.inf, 2.0, 0.0, np.inf])
    np.testing.assert_array_equal(mv.average_ranks(x), rankdata(x))
    # closed form: the two -inf share ranks 1-2, the three zeros 3-5, then 2, 3, the two +inf 8-9
    np.testing.assert_array_equal(mv.average_ranks(x), [7.0, 1.5, 4.0, 4.0, 8.5, 1.5, 6.0, 4.0, 8.5])
    assert mv.average_ranks([]).shape == (0,)
    with pytest.raises(ValueError, match="NaN"):
        mv.average_ranks([1.0, np.nan])


def test_spearman_matches_scipy_with_ties_and_minus_inf():
    rng = np.random.default_rng(3)
    n = 60
    info = rng.uniform(0.0, 10.0, n)
    info[:15] = 0.0  # blind poses tie at zero information
    logdet = np.where(info > 0.0, np.log(np.where(info > 0.0, info, 1.0)), -np.inf)
    err = 1.0 / (1.0 + info) + 0.05 * rng.uniform(size=n)
    err[:5] = np.inf  # failures rank above every finite error
    for x in (info, logdet):
        want = spearmanr(np.where(np.isfinite(x), x, -1e300), np.where(np.isfinite(err), err, 1e300))[0]
        rho, used = mv.spearman(x, err)
        assert used == n and rho == pytest.approx(want, abs=1e-12) and rho < -0.5
    # -inf ranks exactly like the lowest information: logdet and trace agree
    assert mv.spearman(logdet, err)[0] == pytest.approx(mv.spearman(info, err)[0], abs=1e-12)
    # NaN pairs are dropped
    err_nan = err.copy()
    err_nan[10:20] = np.nan
    keep = ~np.isnan(err_nan)
    rho, used = mv.spearman(info, err_nan)
    assert used == keep.sum()
    assert rho == pytest.approx(spearmanr(info[keep], np.where(np.isfinite(err), err, 1e300)[keep])[0], abs=1e-12)
    # a constant side, or fewer than three pairs, has no correlation
    assert math.isnan(mv.spearman(np.zeros(n), err)[0])
    assert math.isnan(mv.spearman([1.0, 2.0], [2.0, 1.0])[0])
    # closed form without ties: 1 - 6 sum d^2 / (n (n^2 - 1))
    a, b = np.array([1.0, 2.0, 3.0, 4.0, 5.0]), np.array([5.0, 6.0, 7.0, 9.0, 8.0])
    assert mv.spearman(a, b)[0] == pytest.approx(1.0 - 6.0 * 2.0 / (5 * 24))


def test_per_pose_outcomes_of_tiled_trials():
    from planner.evaluation.localization import FAIL_DIVERGED, FAIL_TOO_FEW, OK, LocalizationResult

    # pose 0: all fine; pose 1: one of four diverged; pose 2: blind
    pos = np.array([0.1, 0.3, 0.2, 0.4, 0.01, 0.9, 0.03, 0.02, np.nan, np.nan, np.nan, np.nan])
    status = np.array([OK] * 4 + [OK, FAIL_DIVERGED, OK, OK] + [FAIL_TOO_FEW] * 4)
    res = LocalizationResult(pos, 2 * pos, np.array([9] * 8 + [2] * 4), status, None, None)
    out = mv.per_pose_outcomes(res, 4)
    np.testing.assert_allclose(out["position_error"], [0.25, 0.02, np.nan])
    np.testing.assert_allclose(out["rotation_error"], [0.5, 0.04, np.nan])
    np.testing.assert_allclose(out["failure_rate"], [0.0, 0.25, 1.0])
    np.testing.assert_allclose(out["combined"], [0.25, 0.025, np.inf])  # the failure is the largest value
    np.testing.assert_array_equal(out["n_visible"], [9, 9, 2])


def test_pick_prefers_a_scalar_kernel_within_the_tolerance():
    cheap = {"trace", "position_trace"}
    assert mv._pick({"logdet": -0.80, "position_trace": -0.79, "trace": -0.5}, cheap) == "position_trace"
    assert mv._pick({"logdet": -0.80, "position_trace": -0.70}, cheap) == "logdet"
    assert mv._pick({"logdet": float("nan"), "trace": -0.1}, cheap) == "trace"
    assert mv._pick({"logdet": float("nan")}, cheap) is None


@pytest.mark.timeout(120)
@pytest.mark.slow
def test_quick_run_smoke(tmp_path):
    out = tmp_path / "mv.json"
    mv.main(["--quick", "--out", str(out), "--poses", "16", "--trials", "3", "--bootstrap", "5"])
    assert out.is_file() and out.with_suffix(".md").is_file() and mv.poses_path(out).is_file()
    assert not list(tmp_path.glob(".*")), "temporary files left behind"
    res = json.loads(out.read_text())  # strict JSON: no NaN / Infinity tokens
    for key in ("seed", "versions", "machine", "settings", "wall_s", "sign_convention", "scenes", "pooled",
                "recommendation", "recommendation_exact"):  # fmt: skip
        assert key in res, key
    assert res["seed"] == 0 and res["settings"]["quick"] and res["settings"]["trials"] == 3
    assert res["versions"]["numpy"] and res["versions"]["numba"] and "ompl" in res["versions"]
    assert res["wall_s"]["total"] > 0
    assert set(res["scenes"]) == set(mv.QUICK_SCENES)
    groups = [r["attitudes"]["yaw"] for r in res["scenes"].values()] + [res["pooled"]["yaw"]]
    for g in groups:
        for key in ("spearman", "spearman_seeing"):
            assert set(g[key]) == set(mv.SOURCES)
            for src, per_metric in g[key].items():
                want = set(METRICS) if src != "field_scalar" else {"trace", "position_trace"}
                assert set(per_metric) == want
                for m, per_target in per_metric.items():
                    assert set(per_target) == set(mv.TARGETS)
                    for target, c in per_target.items():
                        rho = c["rho"]
                        # null only where the statistic is undefined (a constant metric, e.g.
                        # position_crb of an indefinite field that is 0 everywhere)
                        assert rho is None or (isinstance(rho, float) and -1.0 <= rho <= 1.0), (src, m, target)
    # the exact point cloud metrics rank every pose: finite correlations with the position error
    g = res["scenes"]["room"]["attitudes"]["yaw"]
    for m in METRICS:
        rho = g["spearman"]["exact"][m]["position_error"]["rho"]
        assert isinstance(rho, float) and math.isfinite(rho) and -1.0 <= rho <= 1.0, m
    assert g["poses"] == 16 and 0.0 < g["sampler_acceptance"] <= 1.0
    # the default field visibility is non-negative: no pose gets negative information from the field
    assert res["scenes"]["room"]["field"]["visibility"] == "quadratic, non-negative"
    assert res["scenes"]["room"]["field"]["visibility_nonnegative"] is True
    for m in ("trace", "position_trace", "min_eig", "position_marginal"):
        assert g["degenerate"]["field"][m]["negative"] == 0.0, m
    assert res["recommendation"]["metric"] in METRICS
    poses = json.loads(mv.poses_path(out).read_text())
    pp = poses["scenes"]["room"]["yaw"]
    assert len(pp["positions"]) == 16 and len(pp["outcome/failure_rate"]) == 16
