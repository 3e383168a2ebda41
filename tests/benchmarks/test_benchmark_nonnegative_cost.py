"""Smoke test of benchmarks/nonnegative_cost.py (the non-negative visibility's cost)."""

import json

import pytest


def test_nonnegative_cost_quick(tmp_path):
    from benchmarks.nonnegative_cost import main

    out = tmp_path / "nonnegative_cost.json"
    assert main(["--quick", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["quick"] is True and list(res["scenes"]) == ["room"] and res["poses"] == 2_000 and res["repeats"] == 1
    r = res["scenes"]["room"]
    assert r["signed"]["nonnegative"] is False and r["nonnegative"]["nonnegative"] is True
    assert r["signed"]["kernel"] == r["nonnegative"]["kernel"] and r["signed"]["shape"] == r["nonnegative"]["shape"]
    for side in (r["signed"], r["nonnegative"]):
        assert side["fit_s"] >= 0 and side["build_s"] > 0 and side["query_mps"] > 0
        assert len(side["build_s_all"]) == len(side["query_s_all"]) == 1
    assert r["build_ratio"] == pytest.approx(r["nonnegative"]["build_s"] / r["signed"]["build_s"])
    assert r["build_held"] == (r["build_ratio"] <= res["targets"]["build_ratio_max"])
    assert res["seed"] == 0 and res["versions"]["numpy"]
    assert not list(tmp_path.glob(".*"))


@pytest.mark.parametrize("args, key", [(["--poses", "10"], "--poses"), (["--repeats", "0"], "--repeats")])
def test_nonnegative_cost_refuses_bad_options(args, key, capsys):
    from benchmarks.nonnegative_cost import main

    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2 and key in capsys.readouterr().err
