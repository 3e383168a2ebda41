"""Trajectory optimization benchmark: RRT* polyline vs optimized trajectories.

For every example scenario and seed:

- ``rrtstar``: the RRT* polyline (:func:`planner.plan`, the scenario's settings, but
  ``--rrt-iterations`` iterations instead of the time limit, so that a run is reproducible);
- ``opt_rrtstar``: that polyline optimized (:func:`planner.optimize_trajectory`, information-aware);
- ``smooth_rrtstar``: the same initial guess, smoothness only (``information_weight`` and
  ``min_information_weight`` 0);
- ``opt_straight``: the straight line optimized (information-aware);
- ``opt_maximin``: the lattice max-min path (:mod:`planner.trajectory.maximin`) optimized (information-aware).

Each is localized in simulation (:mod:`planner.evaluation.localization`, occlusion by the scene): the
polyline resampled every ``sample_spacing`` (0.1 m), the trajectories at their own samples
(every 0.1 m of arclength). The field vs point-cloud optimization time is measured on the first
seed at equal iterations (``--speed-iterations``, one L-BFGS-B round, after a warm-up of each
backend, each backend's best of 5 interleaved runs); in brackets the ratio of the cost function's
own time per evaluation (without L-BFGS-B's own work, which is the same for both backends). The lattice max-min
(:func:`planner.trajectory.maximin.maximin_path`) estimates the best minimum information any path reaches: where twice the smoothness-only minimum lies above it, the
2x target of issue 15 cannot be met by any trajectory (up to the lattice's resolution). The
upper bound (:func:`planner.trajectory.maximin.maximin_upper_bound`) is certain: no path inside the bounds
(collisions ignored) has a larger minimum, so where twice the smoothness-only minimum lies above
it, the 2x target is infeasible.

``python -m benchmarks.trajectory [--quick] [--scenarios room two_walls] [--seeds 5] [--out DIR]``
writes ``trajectory.json`` and ``trajectory.md`` (the README table) into ``--out``.

The runs are a sweep (:mod:`benchmarks._sweep`): one task per (example, seed) and one per example
for the speed comparison and the max-min bounds (it plans the first seed's guess again: the
guesses run on an iteration budget, so it is the same guess). ``--jobs N`` runs them in N local
processes, ``--workers N`` on a Dask ``LocalCluster``, ``--scheduler ADDR`` on a Dask cluster; the
results are those of the serial run, the timings aside (:data:`TIMING_KEYS`).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks import _sweep

VARIANTS = ("rrtstar", "opt_rrtstar", "smooth_rrtstar", "opt_straight", "opt_maximin")


def _localize(sc, world, P, R, seed):
    """Localization (occlusion on) at exactly the poses ``P, R``: the row's loc_* fields."""
    from planner.evaluation.evaluate import localize_poses

    res = localize_poses(sc, world, P, R, seed)
    return {"loc_median": float(res.median_position_error), "loc_failure_rate": float(res.failure_rate),
            "loc_failures": int(np.sum(~res.success)), "loc_samples": int(len(P))}


#: ``(yaw_bins, subdivision)`` of the upper bound in ``--quick`` runs (the default takes ~20 s in the room).
QUICK_BOUND_RESOLUTION = (64, 1)

#: Time limit (s) of the RRT* guesses when they run on an iteration budget (a guard, not the budget).
RRT_GUARD_TIME = 120.0


#: Keys of the rows, the speed comparison and the max-min record that are wall-clock measurements.
TIMING_KEYS = frozenset({"optimization_time", "compute_time", "upper_bound_time", "speed"})


def run_scenario(name, seeds, speed_iterations, rrt_iterations=1000, bound_resolution=(None, None)):
    """All variants of one example over ``seeds``; the RRT* guesses run ``rrt_iterations``
    iterations (not the scenario's time limit: a time-limited RRT* is not reproducible on a
    loaded machine, and the smoothness-only and 2x columns depend on the guess). ``bound_resolution``:
    ``(yaw_bins, subdivision)`` of the upper bound (None, None: its default). In this process;
    :func:`tasks_of` and :func:`run_task` are the same work as a sweep."""
    rows = []
    for seed in seeds:
        rows += run_task(("seed", name, seed, rrt_iterations))
    speed, maximin = run_task(("extras", name, seeds[0], speed_iterations, rrt_iterations, bound_resolution))
    return rows, speed, maximin


def tasks_of(names, seeds, speed_iterations, rrt_iterations, bound_resolution):
    """The sweep: ``{(example, seed): ("seed", ...)}`` (the variants' rows of one seed) and
    ``{(example, "extras"): ("extras", ...)}`` (the speed comparison and the max-min bounds)."""
    tasks = {}
    for name in names:
        for seed in seeds:
            tasks[(name, seed)] = ("seed", name, seed, int(rrt_iterations))
        tasks[(name, "extras")] = ("extras", name, seeds[0], int(speed_iterations), int(rrt_iterations),
                                   tuple(bound_resolution))  # fmt: skip
    return tasks


def run_task(task):
    """One task of :func:`tasks_of` (in a worker process, or here): the rows of one seed, or
    ``(speed, maximin)`` of one example."""
    if task[0] == "seed":
        return _seed_rows(*task[1:])
    if task[0] == "extras":
        return _extras(*task[1:])
    raise ValueError(f"trajectory task: unknown kind {task[0]!r}")


def _guess(sc, seed, rrt_iterations):
    from planner import plan

    return plan(sc, seed=seed, max_iterations=int(rrt_iterations), time_limit=RRT_GUARD_TIME)


def _seed_rows(name, seed, rrt_iterations):
    """The rows of every variant for one example and seed."""
    from planner import optimize_trajectory
    from planner.api import load
    from planner.api import world_and_field as _world_and_field
    from planner.evaluation.localization import resample_path

    sc = load(name)
    world, _ = _world_and_field(sc, need_field=True)
    res = _guess(sc, seed, rrt_iterations)
    if not res.solved:
        return [{"scenario": name, "seed": seed, "variant": "rrtstar", "solved": False}]
    P, R = resample_path(res.positions, res.rotations, sc.trajectory.sample_spacing)
    rows = [{"scenario": name, "seed": seed, "variant": "rrtstar", "solved": True,
             "information_min": float(res.information_min), "path_length": float(res.path_length),
             **_localize(sc, world, P, R, seed)}]  # fmt: skip
    for variant, kw in (("opt_rrtstar", {"init": "rrtstar", "initial_plan": res}),
                        ("smooth_rrtstar", {"init": "rrtstar", "initial_plan": res, "information_weight": 0.0,
                                            "min_information_weight": 0.0, "information_gain_weight": 0.0}),
                        ("opt_straight", {"init": "straight"}),
                        ("opt_maximin", {"init": "maximin"})):  # fmt: skip
        tr = optimize_trajectory(sc, seed=seed, **kw)
        row = {"scenario": name, "seed": seed, "variant": variant, "solved": bool(tr.solved),
               "status": tr.status, "information_min": tr.information_min,
               "initial_information_min": tr.initial_information_min, "path_length": tr.path_length,
               "duration": tr.duration, "max_speed": tr.max_speed, "max_acceleration": tr.max_acceleration,
               "limits_ok": bool(tr.max_speed <= sc.trajectory.max_speed * (1 + 1e-5)
                                 and tr.max_acceleration <= sc.trajectory.max_acceleration * (1 + 1e-5)),
               "end_error": tr.stats.get("end_position_error", math.nan),
               "optimization_time": tr.optimization_time, "iterations": tr.iterations}  # fmt: skip
        if len(tr.positions) >= 2:
            row.update(_localize(sc, world, tr.positions, tr.rotations, seed))
        rows.append(row)
    return rows


def _extras(name, seed, speed_iterations, rrt_iterations, bound_resolution):
    """``(speed, maximin)`` of one example: the speed comparison on the guess of ``seed`` (the
    first seed), the lattice max-min path and the upper bound."""
    from planner.api import load
    from planner.trajectory.maximin import maximin_path, maximin_upper_bound

    sc = load(name)
    speed = speed_comparison(sc, _guess(sc, seed, rrt_iterations), seed, speed_iterations)

    mm = maximin_path(sc)
    ub = maximin_upper_bound(sc, *tuple(bound_resolution))
    maximin = {"value": float(mm.value), "position_step": float(mm.position_step), "yaw_bins": int(mm.yaw_bins),
               "compute_time": float(mm.compute_time), "upper_bound": float(ub.value),
               "upper_bound_yaw_bins": int(ub.yaw_bins), "upper_bound_subdivision": int(ub.subdivision),
               "upper_bound_time": float(ub.compute_time),
               "upper_bound_message": ub.message}
    return speed, maximin


def speed_comparison(sc, res, seed, iterations, repeats=5):
    """Field vs point-cloud optimization time at equal iterations: one L-BFGS-B round
    (``max_rounds=1``) of at most ``iterations`` iterations each, after a warm-up run of each
    backend (compiled kernels, the distance field). Per iteration and per cost evaluation; each
    backend's time is the best of ``repeats`` runs, the two backends' runs interleaved (the 2-core
    VM's speed drifts by up to 2x within a minute: back-to-back blocks of one backend's runs
    measured the drift as much as the backends)."""
    from planner import optimize_trajectory

    if not res.solved:
        return {}
    kw = dict(seed=seed, initial_plan=res, max_rounds=1)
    backends = ("field", "pointcloud")
    for backend in backends:
        optimize_trajectory(sc, backend=backend, max_iterations=2, **kw)  # warm-up
    best = {}
    for _ in range(repeats):
        for backend in backends:
            tr = optimize_trajectory(sc, backend=backend, max_iterations=iterations, **kw)
            if backend not in best or tr.optimization_time < best[backend].optimization_time:
                best[backend] = tr
    out = {}
    for backend, tr in best.items():
        ev = int(tr.stats["cost_evaluations"])
        out[backend] = {"optimization_time": tr.optimization_time, "iterations": tr.iterations,
                        "cost_evaluations": ev, "metric_time": tr.stats["metric_time"],
                        "cost_time": float(tr.stats["cost_time"]), "driver": tr.stats["optimizer_driver"],
                        "per_iteration": tr.optimization_time / max(tr.iterations, 1),
                        "per_evaluation": tr.optimization_time / max(ev, 1)}  # fmt: skip
    out["equal_iterations"] = out["field"]["iterations"] == out["pointcloud"]["iterations"]
    out["ratio_per_iteration"] = out["pointcloud"]["per_iteration"] / out["field"]["per_iteration"]
    out["ratio_per_evaluation"] = out["pointcloud"]["per_evaluation"] / out["field"]["per_evaluation"]
    # the cost function alone (L-BFGS-B's own work, the same for both, left out)
    out["ratio_cost_function"] = ((out["pointcloud"]["cost_time"] / max(out["pointcloud"]["cost_evaluations"], 1))
                                  / (out["field"]["cost_time"] / max(out["field"]["cost_evaluations"], 1)))  # fmt: skip
    return out


def _med(rows, key):
    v = [r[key] for r in rows if r.get("solved") and key in r and r[key] is not None and np.isfinite(r[key])]
    return float(np.median(v)) if v else math.nan


def summarize(rows, speeds, maximin=None):
    """Per example: the variants' medians over seeds, the paired targets, the speed ratio and the
    lattice max-min estimate (:mod:`planner.trajectory.maximin`)."""
    maximin = maximin or {}
    out = {}
    for name in dict.fromkeys(r["scenario"] for r in rows):
        mine = [r for r in rows if r["scenario"] == name]
        by = {v: [r for r in mine if r["variant"] == v] for v in VARIANTS}
        s = {v: {"solved": f"{sum(r.get('solved', False) for r in rs)}/{len(rs)}",
                 "information_min": _med(rs, "information_min"), "path_length": _med(rs, "path_length"),
                 "loc_median": _med(rs, "loc_median"), "loc_failure_rate": _med(rs, "loc_failure_rate"),
                 "optimization_time": _med(rs, "optimization_time")} for v, rs in by.items()}  # fmt: skip
        pairs = []
        for seed in dict.fromkeys(r["seed"] for r in mine):
            get = {v: next((r for r in by[v] if r["seed"] == seed), None) for v in VARIANTS}
            if all(get[v] and get[v].get("solved") for v in ("rrtstar", "opt_rrtstar", "smooth_rrtstar")):
                a, b, c = get["rrtstar"], get["opt_rrtstar"], get["smooth_rrtstar"]
                pairs.append({
                    "min_ge_rrtstar": b["information_min"] >= a["information_min"] * (1 - 1e-9),  # ties: a fixed end pose
                    "min_ratio_vs_smooth": b["information_min"] / c["information_min"] if c["information_min"] > 0
                    else math.inf,
                    "length_ratio_vs_smooth": b["path_length"] / c["path_length"],
                    "limits_ok": b["limits_ok"],
                    "loc_median_le_rrtstar": b["loc_median"] <= a["loc_median"],
                    "loc_failure_le_rrtstar": b["loc_failure_rate"] <= a["loc_failure_rate"],
                    "smooth_min": c["information_min"],
                })  # fmt: skip
        s["pairs"] = {
            "n": len(pairs),
            "min_ge_rrtstar": sum(p["min_ge_rrtstar"] for p in pairs),
            "min_2x_smooth": sum(p["min_ratio_vs_smooth"] >= 2 for p in pairs),
            "length_le_1.5x_smooth": sum(p["length_ratio_vs_smooth"] <= 1.5 for p in pairs),
            "median_min_ratio_vs_smooth": float(np.median([p["min_ratio_vs_smooth"] for p in pairs])) if pairs
            else math.nan,
            "limits_ok": sum(p["limits_ok"] for p in pairs),
            "loc_median_le_rrtstar": sum(p["loc_median_le_rrtstar"] for p in pairs),
            "loc_failure_le_rrtstar": sum(p["loc_failure_le_rrtstar"] for p in pairs),
        }  # fmt: skip
        s["speed"] = speeds.get(name, {})
        mm = maximin.get(name)
        if mm is not None:
            # 2x the smoothness-only minimum above the best minimum any lattice path reaches: the
            # 2x target cannot be met by any trajectory (up to the lattice's resolution)
            # ... and above the certified upper bound (planner.trajectory.maximin.maximin_upper_bound): no path
            # in the bounds reaches it, whatever its resolution
            ub = mm.get("upper_bound", math.nan)
            s["maximin"] = dict(mm, pairs_2x_above_maximin=sum(2 * p["smooth_min"] > mm["value"] for p in pairs),
                                pairs_2x_above_upper_bound=sum(2 * p["smooth_min"] > ub for p in pairs))
        out[name] = s
    return out


def markdown(summary):
    lines = ["| example | variant | solved | min info (median) | length m | loc. median error m | loc. failure rate | "
             "opt. time s |", "|---|---|---|---|---|---|---|---|"]
    for name, s in summary.items():
        for v in VARIANTS:
            r = s[v]
            lines.append(f"| {name} | {v} | {r['solved']} | {r['information_min']:.3g} | {r['path_length']:.2f} | "
                         f"{r['loc_median']:.4f} | {r['loc_failure_rate']:.3f} | "
                         + ("" if v == "rrtstar" else f"{r['optimization_time']:.2f}") + " |")
    lines += ["", "| example | pairs | opt min >= RRT* min | loc. median <= RRT*'s | loc. failures <= RRT*'s | "
              "opt min >= 2x smooth-only | opt length <= 1.5x smooth-only | median min ratio vs smooth-only | "
              "lattice max-min | 2x smooth-only above it | upper bound | 2x smooth-only above it (infeasible) | "
              "pointcloud / field time per iteration (per evaluation) [cost function alone] |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in summary.items():
        p, sp, mm = s["pairs"], s["speed"], s.get("maximin")
        ratio = (f"{sp['ratio_per_iteration']:.1f}x ({sp['ratio_per_evaluation']:.1f}x)"
                 if "ratio_per_iteration" in sp else "n/a")  # fmt: skip
        if "ratio_cost_function" in sp:
            ratio += f" [{sp['ratio_cost_function']:.1f}x]"
        n = p["n"]
        mm_val = f"{mm['value']:.3g}" if mm else "n/a"
        mm_2x = f"{mm['pairs_2x_above_maximin']}/{n}" if mm else "n/a"
        ub_val = f"{mm['upper_bound']:.3g}" if mm and "upper_bound" in mm else "n/a"
        ub_2x = f"{mm['pairs_2x_above_upper_bound']}/{n}" if mm and "upper_bound" in mm else "n/a"
        lines.append(f"| {name} | {n} | {p['min_ge_rrtstar']}/{n} | {p['loc_median_le_rrtstar']}/{n} | "
                     f"{p['loc_failure_le_rrtstar']}/{n} | {p['min_2x_smooth']}/{n} | {p['length_le_1.5x_smooth']}/{n} | "
                     f"{p['median_min_ratio_vs_smooth']:.2f} | {mm_val} | {mm_2x} | {ub_val} | {ub_2x} | {ratio} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    from planner.api import example_scenarios

    ap = argparse.ArgumentParser(prog="python -m benchmarks.trajectory", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="room only (or --scenarios), 1 seed, 5 speed iterations, a coarse upper bound")
    ap.add_argument("--scenarios", nargs="*", default=None, help="example names (default: all)")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--speed-iterations", type=int, default=20)
    ap.add_argument("--rrt-iterations", type=int, default=1000,
                    help="RRT* iterations of each initial guess (reproducible; default 1000)")
    ap.add_argument("--out", default="benchmarks/results/trajectory")
    _sweep.add_arguments(ap, jobs_help="tasks (an example's seed, or its speed and bounds) in parallel processes")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    _sweep.check_arguments(args)
    for key, v in (("--seeds", args.seeds), ("--speed-iterations", args.speed_iterations),
                   ("--rrt-iterations", args.rrt_iterations)):  # fmt: skip
        if v < 1:
            raise ValueError(f"{key}: must be >= 1, got {v}")
    names = args.scenarios or sorted(example_scenarios())
    seeds = list(range(args.seeds))
    bound = (None, None)  # maximin_upper_bound's default resolution
    if args.quick:
        names, seeds, args.speed_iterations, args.rrt_iterations = (args.scenarios or ["room"]), [0], 5, 300
        bound = QUICK_BOUND_RESOLUTION
    t0 = time.perf_counter()
    tasks = tasks_of(names, seeds, args.speed_iterations, args.rrt_iterations, bound)
    done = _sweep.run_sweep(run_task, tasks, jobs=args.jobs, scheduler=args.scheduler, workers=args.workers)
    rows, speeds, maximin = [], {}, {}
    for name in names:
        for seed in seeds:
            rows += done[(name, seed)]
        speeds[name], maximin[name] = done[(name, "extras")]
    summary = summarize(rows, speeds, maximin)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from field.atomic import atomic_write
    from planner.sampling.core import versions

    atomic_write(out / "trajectory.json", json.dumps({"rows": rows, "summary": summary, "seeds": seeds,
                                                      "rrt_iterations": args.rrt_iterations,
                                                      "sweep": _sweep.mode_of(args.jobs, args.scheduler,
                                                                              args.workers),
                                                      "total_time_s": time.perf_counter() - t0,
                                                      "versions": versions()}, indent=1, default=float) + "\n")
    md = markdown(summary)
    atomic_write(out / "trajectory.md", md)
    print(md)
    return {"rows": rows, "summary": summary, "seeds": seeds}


if __name__ == "__main__":
    try:
        main()
    except (ValueError, OSError, _sweep.SweepError) as exc:  # bad options, an unreachable scheduler, a failed task
        sys.exit(str(exc))
