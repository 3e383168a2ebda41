"""Every allocation a scenario or CLI value implies is estimated and refused naming the key:
the trajectory optimizer's spacings (``trajectory.control_spacing``, ``sample_spacing``,
``check_spacing``) and ``planner evaluate``'s ``spacing``. The estimates are checked against
tracemalloc's measured peaks (numpy's allocations are traced): the estimate is at least the
peak and at most :data:`ESTIMATE_FACTOR` times it; absurd values are refused fast, in a
subprocess under an address-space cap (:func:`tests.helpers.run_bounded`)."""

import tracemalloc

import pytest

from tests.helpers import run_bounded

#: An estimate may exceed the measured peak by at most this factor (and never fall below it).
ESTIMATE_FACTOR = 4.0
#: Seconds within which an absurd value must be refused (measured around the call in the child).
REFUSE_S = 3.0


@pytest.fixture(scope="module")
def room():
    from planner.trajectory.optimize import optimize_trajectory
    from planner.worlds import load

    sc = load("room")
    optimize_trajectory(sc, init="straight", max_iterations=3, max_rounds=1)  # world, field, kernels cached
    return sc


def _measure(fn):
    """``(fn(), peak bytes tracemalloc traced during the call)``."""
    tracemalloc.start()
    try:
        out = fn()
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


# ------------------------------------------------------------------------------------------------
# trajectory optimization
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("key, value, unit", [
    ("control_spacing", 1e-6, "control points"),
    ("sample_spacing", 1e-6, "cost samples"),
    ("check_spacing", 1e-6, "checked poses"),
])  # fmt: skip
@pytest.mark.slow
def test_absurd_trajectory_spacing_is_refused_fast_naming_the_key(key, value, unit):
    code = f"""
import time
from planner.trajectory.optimize import optimize_trajectory
from planner.worlds import load
sc = load("room")
t0 = time.perf_counter()
try:
    optimize_trajectory(sc, init="straight", {key}={value!r})
except ValueError as exc:
    print("REFUSED", round(time.perf_counter() - t0, 3), exc)
"""
    r = run_bounded(code)
    assert r.returncode == 0, r.stderr[-2000:]
    line = r.stdout.strip().splitlines()[-1]
    assert line.startswith("REFUSED "), r.stdout[-2000:]
    _, seconds, msg = line.split(" ", 2)
    assert float(seconds) < REFUSE_S
    # the straight start-goal line of the room is 8 m: 8e6 intervals (the schema's smallest spacing)
    assert msg.startswith(f"trajectory.{key}: 1e-06 m along the 8 m start-goal line gives 800000")
    assert f" {unit} (about " in msg and "B), more than the limits" in msg
    assert msg.endswith(f"choose a larger trajectory.{key}")


@pytest.mark.slow
def test_count_limits_keep_the_estimate_under_the_byte_limit(room):
    """At every count limit at once the estimate stays under MAX_TRAJECTORY_BYTES (the limits
    are consistent), and one count past its limit is refused naming its key."""
    import dataclasses

    from planner.limits import (
        MAX_TRAJECTORY_BYTES,
        MAX_TRAJECTORY_CONTROL_POINTS,
        MAX_TRAJECTORY_COST_SAMPLES,
        MAX_TRAJECTORY_SAMPLES,
    )
    from planner.trajectory.optimize import check_trajectory_budget

    L = 8.0
    def spacing(key, count):  # the spacing that gives ``count`` (n = ceil(L / s) + 3, samples ceil(L / s) + 1)
        return L / (count - (3 if key == "control_spacing" else 1) - 0.5)

    spec = dataclasses.replace(room.trajectory, control_spacing=spacing("control_spacing", MAX_TRAJECTORY_CONTROL_POINTS),
                               sample_spacing=spacing("sample_spacing", MAX_TRAJECTORY_COST_SAMPLES),
                               check_spacing=spacing("check_spacing", MAX_TRAJECTORY_SAMPLES))
    b = check_trajectory_budget(L, spec)
    assert b["control_points"] == MAX_TRAJECTORY_CONTROL_POINTS and b["cost_samples"] == MAX_TRAJECTORY_COST_SAMPLES
    assert b["checked_poses"] == MAX_TRAJECTORY_SAMPLES and 2**28 < b["bytes"] <= MAX_TRAJECTORY_BYTES
    for key, count, unit in (("control_spacing", MAX_TRAJECTORY_CONTROL_POINTS + 1, "control points"),
                             ("sample_spacing", MAX_TRAJECTORY_COST_SAMPLES + 1, "cost samples"),
                             ("check_spacing", MAX_TRAJECTORY_SAMPLES + 1, "checked poses")):
        over = dataclasses.replace(spec, **{key: spacing(key, count)})
        with pytest.raises(ValueError, match=rf"^trajectory\.{key}: .* gives {count} {unit} \(about "):
            check_trajectory_budget(L, over)


@pytest.mark.parametrize("changes, dominant", [
    ({"control_spacing": 0.01}, "fit_bytes"),  # 803 control points: the dense least-squares fit
    ({"sample_spacing": 0.0002}, "sample_bytes"),  # 40001 cost and reported samples
    ({"check_spacing": 0.0001}, "check_bytes"),  # 80001 densely checked poses
])  # fmt: skip
@pytest.mark.slow
def test_trajectory_estimate_bounds_the_measured_peak(room, changes, dominant):
    import dataclasses

    from planner.trajectory.optimize import optimize_trajectory, trajectory_budget

    def run():
        return optimize_trajectory(room, init="straight", max_iterations=3, max_rounds=1, **changes)

    run()  # a kernel's first dispatch at these sizes (numba's typing and cache load, once) is not the budget's
    r, peak = _measure(run)
    assert r.solved, r.message
    b = trajectory_budget(r.initial_path_length, dataclasses.replace(room.trajectory, **changes))
    assert b["control_points"] == r.stats["control_points"] and b["cost_samples"] == r.stats["cost_samples"]
    assert abs(b["checked_poses"] - r.stats["checked_poses"]) <= 2 and abs(b["samples"] - len(r.times)) <= 2
    assert max(("fit_bytes", "cost_bytes", "sample_bytes", "check_bytes"), key=b.get) == dominant
    assert peak > 5 * 2**20  # the case is big enough to measure (the room's base is about 1 MiB)
    assert peak <= b["bytes"] <= ESTIMATE_FACTOR * peak, (b, peak)


def test_summary_reports_the_whole_time_and_its_parts(room):
    from planner.trajectory.optimize import optimize_trajectory

    r = optimize_trajectory(room, init="straight", max_iterations=3, max_rounds=1)
    st = r.stats
    assert st["total_time"] >= st["setup_time"] + r.optimization_time + st["postprocess_time"] - 1e-9
    assert st["postprocess_time"] > 0
    assert (f"optimized (straight init, field) in {st['total_time']:.2f} s (setup {st['setup_time']:.2f} s, "
            f"L-BFGS-B {r.optimization_time:.2f} s, checks {st['postprocess_time']:.2f} s), ") in r.summary()


# ------------------------------------------------------------------------------------------------
# localization evaluation (planner evaluate)
# ------------------------------------------------------------------------------------------------
def _write_result_dir(d, landmarks, n_path=2):
    """A result folder of a straight 6 m path (1, 1, 1.2) -> (7, 1, 1.2) of the small two-walls
    scenario, camera looking along +y (towards the wall), written without planning."""
    import json

    import numpy as np

    from field.rotations import matrix_to_quat_wxyz, yaw_to_matrix
    from tests.helpers import small_two_walls_yaml

    d.mkdir(parents=True, exist_ok=True)
    (d / "scenario.yaml").write_text(small_two_walls_yaml(landmarks, 100))
    q = matrix_to_quat_wxyz(yaw_to_matrix(np.array([0.0]), np.eye(3)))[0]
    rows = ["x,y,z,qw,qx,qy,qz,bw,bx,by,bz,information"]
    for x in np.linspace(1.0, 7.0, n_path):
        rows.append(",".join(f"{v:.9g}" for v in (x, 1.0, 1.2, *q, *q, 0.0)))
    (d / "path.csv").write_text("\n".join(rows) + "\n")
    (d / "result.json").write_text(json.dumps({"n_poses": n_path, "seed": 0}))
    return d


@pytest.mark.slow
def test_absurd_evaluate_spacing_is_refused_fast_naming_the_key(tmp_path):
    """``evaluate --spacing 0.0001`` on a 6 m path with 5000 landmarks: 60001 poses pass the pose
    limit, 3e8 pose-landmark pairs do not (the old mask budget let them through to (3e8, 3)
    float64 ray arrays)."""
    d = _write_result_dir(tmp_path / "plan", 5000)
    code = f"""
import sys, time
from planner.cli import main
t0 = time.perf_counter()
rc = main(["evaluate", {str(d)!r}, "--spacing", "0.0001"])
print("RC", rc, round(time.perf_counter() - t0, 3))
"""
    r = run_bounded(code)
    assert r.returncode == 0, r.stderr[-2000:]
    rc, seconds = r.stdout.split()[-2:]
    assert rc == "1" and float(seconds) < 30.0  # the world of 5000 landmarks is built first
    err = r.stderr.strip().splitlines()
    assert len(err) == 1, r.stderr[-2000:]
    assert err[0].startswith("error: spacing: 0.0001 m along the 6 m path gives 60001 poses x 5000 landmarks = "
                             "300005000 pose-landmark pairs"), err[0]
    assert err[0].endswith("more than 200000000; choose a larger --spacing")
    assert not (d / "localization.json").exists()


def test_evaluate_path_api_refuses_naming_spacing(tmp_path):
    import numpy as np

    from planner.evaluation.evaluate import evaluate_path, read_result_dir
    from scenes import build_world

    _, sc, t, R = read_result_dir(_write_result_dir(tmp_path / "plan", 200))
    world = build_world(sc)
    with pytest.raises(ValueError, match=r"^spacing: 1e-05 m along the 6 m path gives 600001 poses, more than 200000"):
        evaluate_path(sc, world, t, R, 0, spacing=1e-5)
    with pytest.raises(ValueError, match=r"^spacing: must be a finite number > 0 \(m\), got nan"):
        evaluate_path(sc, world, t, R, 0, spacing=float("nan"))
    assert np.isfinite(evaluate_path(sc, world, t, R, 0, spacing=0.5).positions).all()


@pytest.mark.parametrize("init", ["previous", "truth_noise"])
@pytest.mark.parametrize("noise_model", ["pixel", "bearing"])
@pytest.mark.slow
def test_localization_estimate_bounds_the_measured_peak(init, noise_model):
    """300 poses x 256 landmarks, all in view (the solver's worst case): the estimate is at least
    the peak and at most ESTIMATE_FACTOR times it, and stays so at 4x the poses (chunked: the
    old code's peak grew with K x M)."""
    import numpy as np

    from field import PinholeCamera
    from planner.evaluation.localization import LocalizationOptions, localization_bytes, simulate_localization

    rng = np.random.default_rng(0)
    lm = np.c_[rng.uniform(-3, 3, (256, 2)), rng.uniform(6, 9, 256)]
    cam = PinholeCamera(300.0, 300.0, 320.0, 240.0, 640, 480, 0.1, 50.0)
    opts = LocalizationOptions(init=init, noise_model=noise_model, max_iterations=5)
    from planner.evaluation.localization import POSE_BYTES

    peaks = {}
    for K in (300, 1200):  # 3 and 10 chunks of 128 poses
        t = np.c_[np.linspace(-0.5, 0.5, K), np.zeros((K, 2))]
        R = np.broadcast_to(np.eye(3), (K, 3, 3)).copy()
        simulate_localization(t, R, lm, cam, opts, seed=1)  # numba's first dispatch of a kernel (~16 MB, once)
        res, peak = _measure(lambda t=t, R=R: simulate_localization(t, R, lm, cam, opts, seed=1))
        assert (res.n_visible == 256).all()
        est = localization_bytes(K, 256, noise_model, init=init)
        assert peak <= est <= ESTIMATE_FACTOR * peak, (K, est, peak)
        peaks[K] = peak
    assert peaks[1200] - peaks[300] <= 900 * POSE_BYTES  # per pose only, not per pose-landmark pair  # per pose only, not per pose-landmark pair


@pytest.mark.skipif(not __import__("scenes.occlusion").occlusion.HAS_EMBREE, reason="the estimate is Embree's")
@pytest.mark.slow
def test_evaluate_estimate_bounds_the_measured_peak(tmp_path, monkeypatch):
    """``evaluate_result_dir`` with occlusion and the localization.json write at two spacings
    (121 and 601 poses x the landmarks; the world built beforehand): the peak is within the
    estimate, which grows only by the per-pose bytes (the old code's ray arrays grew with K x M)."""
    import scenes
    from planner.evaluation.evaluate import (
        RECORD_BYTES,
        evaluate_result_dir,
        evaluation_bytes,
        localization_options,
        read_result_dir,
    )
    from planner.evaluation.localization import POSE_BYTES

    d = _write_result_dir(tmp_path / "plan", 600)
    sc = read_result_dir(d)[1]
    world = scenes.build_world(sc)
    monkeypatch.setattr(scenes, "build_world", lambda scenario: world)  # the world is the scenario's budget
    M = len(world.landmarks)
    assert M > 300
    opts = localization_options(sc, max_iterations=3)
    assert opts.init == "previous"
    evaluate_result_dir(d, spacing=0.05, max_iterations=3)  # numba's first dispatch of its kernels (once)
    peaks = {}
    for spacing, n in ((0.05, 121), (0.01, 601)):
        ev, peak = _measure(lambda spacing=spacing: evaluate_result_dir(d, spacing=spacing, max_iterations=3))
        assert len(ev.positions) == n and (d / "localization.json").is_file()
        est = evaluation_bytes(n, M, occlusion=True, noise_model=opts.noise_model, init=opts.init)
        assert peak <= est <= ESTIMATE_FACTOR * peak, (spacing, est, peak)
        peaks[n] = peak
    assert peaks[601] - peaks[121] <= 480 * (POSE_BYTES + RECORD_BYTES)  # per pose only


@pytest.mark.parametrize("init", ["previous", "truth_noise"])
@pytest.mark.parametrize("noise_model", ["pixel", "bearing"])
def test_chunked_localization_equals_one_batch(monkeypatch, init, noise_model):
    """Chunks of 3 poses give the one batch's draws and results (tracking exactly; the batched
    solver to rounding: its sums run over the chunk's padded landmark count), and the generator
    ends in the same state."""
    import numpy as np

    import planner.limits
    from field import PinholeCamera
    from planner.evaluation.localization import LocalizationOptions, simulate_localization

    rng = np.random.default_rng(0)
    lm = np.c_[rng.uniform(-3, 3, (300, 2)), rng.uniform(4, 8, 300)]
    K = 57
    t = np.c_[np.linspace(-1, 1, K), np.zeros((K, 2))]
    R = np.broadcast_to(np.eye(3), (K, 3, 3)).copy()
    mask = rng.uniform(size=(K, 300)) > 0.3
    cam = PinholeCamera(300.0, 300.0, 320.0, 240.0, 640, 480, 0.1, 20.0)
    opts = LocalizationOptions(init=init, noise_model=noise_model)
    out = {}
    for chunk in (10**9, 1000):  # one batch; 3 poses per chunk
        monkeypatch.setattr(planner.limits, "LOCALIZATION_CHUNK_PAIRS", chunk)
        g = np.random.default_rng(5)
        out[chunk] = simulate_localization(t, R, lm, cam, opts, rng=g, visible_mask=mask), g.standard_normal(4)
    (a, ga), (b, gb) = out[10**9], out[1000]
    assert np.array_equal(ga, gb)
    assert np.array_equal(a.status, b.status) and np.array_equal(a.n_visible, b.n_visible)
    tol = 0.0 if init == "previous" else 1e-8
    np.testing.assert_allclose(b.position_error, a.position_error, rtol=0, atol=tol)
    np.testing.assert_allclose(b.estimated_rotations, a.estimated_rotations, rtol=0, atol=tol)


def test_occlusion_is_chunked_over_poses(monkeypatch):
    """``Occlusion.visible`` casts at most RAY_CHUNK rays per pose chunk: the same mask as one
    cast, with a peak of one chunk's rays plus the (N, M) mask (the old code's (N M, 3) float64
    arrays grew with the poses)."""
    import numpy as np

    import scenes.occlusion as occ_mod
    from planner.evaluation.localization import OCCLUSION_PAIR_BYTES
    from scenes.builtin import two_walls

    g = two_walls(length=8.0, width=5.0, height=2.5)
    occ = occ_mod.Occlusion(g.mesh)
    rng = np.random.default_rng(2)
    P = np.c_[rng.uniform(0.5, 7.5, (2000, 1)), rng.uniform(0.5, 4.5, (2000, 1)), np.full((2000, 1), 1.2)]
    # landmarks between the walls (seen) and behind them (hidden: the walls are at y = 0 and y = 5)
    lm = np.c_[rng.uniform(0, 8, (250, 1)), rng.uniform(-2, 7, (250, 1)), rng.uniform(0.1, 2.4, (250, 1))]
    whole = occ.visible(P, lm)  # 500000 rays: one chunk of RAY_CHUNK
    assert 0.05 < whole.mean() < 0.95
    monkeypatch.setattr(occ_mod, "RAY_CHUNK", 25_000)  # 100 poses per chunk
    occ.visible(P[:10], lm)
    part, peak = _measure(lambda: occ.visible(P, lm))
    assert np.array_equal(part, whole)
    assert peak <= 25_000 * OCCLUSION_PAIR_BYTES + whole.nbytes, peak
