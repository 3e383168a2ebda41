"""Smoke test of benchmarks/rrt_throughput.py (RRT* iterations per second, today's against the new)."""

import json

import pytest


def test_rrt_throughput_quick(tmp_path):
    from benchmarks.rrt_throughput import CONFIGS, SAME_MEDIAN_RTOL, SAME_P_MIN, TARGET_RATE, main

    out = tmp_path / "rrt_throughput.json"
    assert main(["--quick", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["quick"] is True and res["seeds"] == [0, 1] and res["iterations"] == 100 and res["reorient"] is False
    assert res["targets"] == {"rate_min": TARGET_RATE, "same_p_min": SAME_P_MIN, "same_median_rtol": SAME_MEDIAN_RTOL}
    assert list(res["runs"]) == list(CONFIGS) == ["today", "fast_callbacks", "new"]
    for config, rows in res["runs"].items():
        assert [r["seed"] for r in rows] == [0, 1] and all(r["iterations"] == 100 and r["rate"] > 0 for r in rows)
        want = ("radius", 2.0) if config == "new" else ("k_nearest", 1.1)
        assert all((r["rewiring"], r["rewire_factor"]) == want for r in rows), config
    # the fast callbacks reproduce today's plans exactly; the radius prices fewer edges per iteration
    assert all(r["identical"] for r in res["runs"]["fast_callbacks"])
    assert res["sameness"]["exact"] == {"seeds": 2, "identical": 2, "held": True}
    s = res["summary"]
    assert s["new"]["motion_costs_per_iteration"] < s["today"]["motion_costs_per_iteration"]
    assert s["fast_callbacks"]["motion_costs_per_iteration"] == s["today"]["motion_costs_per_iteration"]
    assert set(res["sameness"]["distribution"]) == {"cost", "path_length", "information_min"}
    assert res["rate_held"] == (s["new"]["rate_median"] >= TARGET_RATE)
    assert res["held"] == (res["rate_held"] and res["sameness"]["held"])
    tb = res["time_budget"]
    assert tb["new_cheaper"] + tb["ties"] + tb["today_cheaper"] == 2 and set(tb["runs"]) == {"today", "new"}
    b = res["breakdown"]
    assert b["edges"] == 500 and b["before"]["direct_entry"] is False and b["after"]["direct_entry"] is True
    for side in (b["before"], b["after"]):
        assert side["state_reads_us"] > 0 and side["kernel_us"] > 0 and side["motion_cost_from_cpp_us"] > 0
        assert side["motion_cost_from_python_us"] == pytest.approx(
            side["state_reads_us"] + side["kernel_us"] + side["wrapper_us"])
    assert res["versions"]["ompl"] and len(res["load_average_before"]) == 3
    assert not list(tmp_path.glob(".*"))


@pytest.mark.parametrize("args, key", [(["--seeds", "1"], "--seeds"), (["--iterations", "0"], "--iterations"),
                                       (["--time-budget", "-1"], "--time-budget"), (["--edges", "5"], "--edges")])
def test_rrt_throughput_refuses_bad_options(args, key, capsys):
    from benchmarks.rrt_throughput import main

    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2 and key in capsys.readouterr().err
