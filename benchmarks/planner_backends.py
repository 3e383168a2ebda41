"""Planning time with the field-backed objective vs the exact point-cloud-backed objective.

Same scenario, planner, seed and iteration limit; only ``objective.backend`` changes. Prints
planning times, their ratio, and the cost of one ``motionCost`` call (planning time / calls)
per backend. The field build time is reported separately (it is paid once per scene).

    python -m benchmarks.planner_backends            # 5000 landmarks, 300 RRT* iterations
    python -m benchmarks.planner_backends --quick    # 5000 landmarks, 60 iterations
    python -m benchmarks.planner_backends --occlusion   # point cloud with ray-cast occlusion too

Each backend is planned ``--repeats`` times (default 3) and the median run is reported: single
runs of the fast field-backed planner vary by tens of percent on a shared machine. The field's
edges are evaluated by one fused numba call each (``planner.sampling._kernels.edge_cost_*``); the point
cloud's take the general path (numba edge poses, one point-cloud call, numpy shaping), so the
script also prints the point cloud's time inside its metric alone over the field's planning
time: the ratio it would reach at the least had its edges been fused too.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import numpy as np

#: Field visibility models compared (same landmarks): the paper's quadratic, and the harmonic
#: expansion of this degree (``field.visibility.model``).
FIELD_MODELS = ("quadratic", "harmonic")
HARMONIC_DEGREE = 6


def run(scenario_name="two_walls", landmarks=5000, iterations=300, planner="rrtstar", seed=0, occlusion=False,
        repeats=3):
    from planner.api import load, options_from_scenario, problem_from_scenario
    from planner.sampling.core import plan_problem

    base = load(scenario_name)
    base = dataclasses.replace(base, landmarks=dataclasses.replace(base.landmarks, count=int(landmarks),
                                                                   min_spacing=0.0))  # fmt: skip
    variants = {}
    for model in FIELD_MODELS:  # the same scene and landmarks, the field's visibility model varied
        vis = dataclasses.replace(base.field.visibility, model=model, degree=HARMONIC_DEGREE)
        variants[model] = dataclasses.replace(base, field=dataclasses.replace(base.field, visibility=vis))
    problems = {}
    build = {}
    for model, sc in variants.items():
        problems[model] = problem_from_scenario(sc)
        t0 = time.perf_counter()
        problems[model].metric_backends["field"](sc.objective.metric, options_from_scenario(sc))  # builds the field
        build[model] = time.perf_counter() - t0
    rows = {}
    # (row, objective.backend, occlusion, field visibility model)
    backends = [("field", "field", False, "quadratic"),
                (f"field_harmonic{HARMONIC_DEGREE}", "field", False, "harmonic"),
                ("pointcloud", "pointcloud", False, "quadratic")]  # fmt: skip
    if occlusion:
        backends.append(("pointcloud+occlusion", "pointcloud", True, "quadratic"))
    for key, backend, occ, model in backends:
        sc, problem = variants[model], problems[model]
        opts = options_from_scenario(sc, planner=planner, backend=backend, occlusion=occ, seed=seed,
                                     max_iterations=int(iterations), time_limit=3600.0, threshold=None)
        plan_problem(problem, opts.replace(max_iterations=5))  # warm-up: numba compilation, caches
        runs = [plan_problem(problem, opts) for _ in range(repeats)]
        times = [x.planning_time for x in runs]
        r = runs[int(np.argsort(times)[len(times) // 2])]  # the median run
        calls = max(int(r.stats.get("motion_cost_calls", 0)), 1)
        evals = max(int(r.stats.get("motion_cost_evaluations", 0)), 1)
        rows[key] = {
            "planning_time_s": r.planning_time,
            "planning_times_s": times,
            "iterations": r.iterations,
            "motion_cost_calls": calls,
            "motion_cost_evaluations": evals,
            "us_per_motion_cost_call": 1e6 * r.planning_time / calls,
            "us_per_edge_evaluation": 1e6 * r.planning_time / evals,
            "metric_samples": r.stats.get("metric_samples"),
            "metric_time_s": r.stats.get("metric_time"),
            "fused_edge_costs": r.stats.get("fused_edge_costs"),
            "solved": r.solved,
            "path_length": r.path_length,
            "information_min": r.information_min,
        }
    n_landmarks = len(problem.plot.landmarks)
    out = {"scenario": scenario_name, "landmarks": n_landmarks, "planner": planner, "iterations": iterations,
           "seed": seed, "repeats": repeats, "field_build_s": build, "backends": rows,
           "note": f"field: the paper's quadratic visibility; field_harmonic{HARMONIC_DEGREE}: HarmonicVisibility "
                   f"degree {HARMONIC_DEGREE}; the point cloud uses the exact cone"}  # fmt: skip
    f, p = rows["field"], rows["pointcloud"]
    out["planning_time_ratio"] = p["planning_time_s"] / f["planning_time_s"]
    out["per_call_ratio"] = p["us_per_motion_cost_call"] / f["us_per_motion_cost_call"]
    # The field's edges are one fused numba call; the point cloud's take the general Python path.
    # Its time inside the point-cloud metric alone, over the field's whole planning time, bounds
    # the ratio from below had the point cloud been fused too.
    out["pointcloud_metric_only_ratio"] = p["metric_time_s"] / f["planning_time_s"]
    h = rows[f"field_harmonic{HARMONIC_DEGREE}"]
    out["planning_time_ratio_harmonic"] = p["planning_time_s"] / h["planning_time_s"]
    if "pointcloud+occlusion" in rows:
        out["planning_time_ratio_occlusion"] = rows["pointcloud+occlusion"]["planning_time_s"] / f["planning_time_s"]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="60 iterations")
    ap.add_argument("--scenario", default="two_walls")
    ap.add_argument("--landmarks", type=int, default=5000)
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument("--planner", default="rrtstar")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--occlusion", action="store_true", help="also the point cloud with occlusion")
    ap.add_argument("--repeats", type=int, default=3, help="runs per backend; the median is reported (default 3)")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    ap.add_argument("--json", action="store_true", help="print JSON only")
    a = ap.parse_args(argv)
    its = a.iterations if a.iterations is not None else (60 if a.quick else 300)
    if a.repeats < 1:
        ap.error(f"--repeats: must be >= 1, got {a.repeats}")
    out = run(a.scenario, a.landmarks, its, a.planner, a.seed, a.occlusion, a.repeats)
    if a.out:
        from field.atomic import atomic_write

        atomic_write(a.out, json.dumps(out, indent=2) + "\n")
    if a.json:
        print(json.dumps(out, indent=2))
        return 0
    builds = ", ".join(f"{k} {v:.2f} s" for k, v in out["field_build_s"].items())
    print(f"scenario {out['scenario']}, {out['landmarks']} landmarks, {out['planner']}, {its} iterations, "
          f"seed {out['seed']} (field builds, not included: {builds})")
    for k, r in out["backends"].items():
        print(f"  {k:22s} planning {r['planning_time_s']:8.3f} s  {r['motion_cost_calls']:8d} motionCost calls  "
              f"{r['us_per_motion_cost_call']:9.1f} us/call  {r['us_per_edge_evaluation']:9.1f} us/edge eval  "
              f"solved {r['solved']}  (runs: {', '.join(f'{t:.3f}' for t in r['planning_times_s'])} s)")
    print(f"  planning-time ratio pointcloud/field (medians of {out['repeats']}): {out['planning_time_ratio']:.1f}x "
          f"(per motionCost call: {out['per_call_ratio']:.1f}x)")
    print(f"  point-cloud metric time alone / field planning time: {out['pointcloud_metric_only_ratio']:.1f}x "
          "(the ratio's lower bound had the point-cloud edges been fused like the field's)")
    print(f"  planning-time ratio pointcloud/field_harmonic{HARMONIC_DEGREE}: "
          f"{out['planning_time_ratio_harmonic']:.1f}x")
    if "planning_time_ratio_occlusion" in out:
        print(f"  planning-time ratio pointcloud+occlusion/field: {out['planning_time_ratio_occlusion']:.0f}x")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    import os

    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)  # skip nanobind's leak report at interpreter teardown
