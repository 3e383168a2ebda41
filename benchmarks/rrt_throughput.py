"""RRT* iterations per second in the room example: today's configuration against the new one, in
one process.

Three configurations of the same planning problem (the room example: position + yaw, the field
objective, collision; ``reorient`` off, so the planner's own output is compared):

- ``today``: OMPL's k-nearest rewiring (``planner.rewiring: k_nearest``, factor 1.1) and the general
  OMPL callbacks (``fast_callbacks=False``: the edge cost through numba's dispatcher, the motion
  validity by numpy);
- ``fast_callbacks``: k-nearest with the fast callbacks (the edge kernel's compiled entry point, the
  motion validity in one numba call): the same plans exactly, checked seed by seed;
- ``new``: the default (``planner.rewiring: radius``, factor 2.0, fast callbacks).

Each seed runs the three in turn (interleaved, the machine's load hits all) at a fixed iteration
count (``--iterations``): iterations/s, edge costs (``motionCost`` calls) and motion checks per
iteration. The sameness check: ``fast_callbacks`` gives ``today``'s path states exactly; ``new``
gives the same distribution of final cost and length over the seeds (Mann-Whitney U, p >
:data:`SAME_P_MIN`, medians within :data:`SAME_MEDIAN_RTOL`) and of the information minimum
(p > :data:`SAME_P_MIN`; its median moves by a tenth between seeds, so only the test applies).
Then the user's view: ``today`` and ``new`` with the example's 2 s time limit and no iteration limit
(which gives the better plan?).

The per-``motionCost`` breakdown (before = the general call, after = the direct one), on the same
random edges of the room (uniform pairs of states: the k-nearest late-tree case): the two OMPL
state reads, the numba kernel (dispatcher or compiled entry), the rest of the Python wrapper, and
the call from OMPL's C++ (``PathGeometric.cost`` over a path of those states: nanobind's override
lookup and the state wrappers included).

Target (issue 30): new >= :data:`TARGET_RATE` it/s with the sameness check passing. Results record
the seeds, the versions and the machine's load (the rates scale with it; the ratios much less).

    python -m benchmarks.rrt_throughput [--quick] [--seeds 20] [--iterations 1500]
        [--out benchmarks/results/rrt_throughput.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

from field.atomic import atomic_write

#: The issue's target: RRT* iterations per second of the new configuration in the room.
TARGET_RATE = 1500.0
#: Sameness of the plan distributions: the two-sided Mann-Whitney U test's p-value above this ...
SAME_P_MIN = 0.05
#: ... and the medians (new / today) within this relative tolerance (cost, length).
SAME_MEDIAN_RTOL = 0.02

#: The configurations: PlanOptions overrides.
CONFIGS = {
    "today": {"rewiring": "k_nearest", "fast_callbacks": False},
    "fast_callbacks": {"rewiring": "k_nearest", "fast_callbacks": True},
    "new": {},
}


def _problem(name="room"):
    from planner.api import load, problem_from_scenario

    sc = load(name)
    return sc, problem_from_scenario(sc)


def _options(sc, config, seed, **kw):
    from planner.api import options_from_scenario

    return options_from_scenario(sc, seed=seed, reorient=False, **CONFIGS[config], **kw)


def _run(sc, problem, config, seed, **kw):
    from planner.sampling.core import plan_problem

    r = plan_problem(problem, _options(sc, config, seed, **kw))
    it = max(r.iterations, 1)
    return {
        "seed": seed, "solved": bool(r.solved), "iterations": int(r.iterations), "planning_time_s": r.planning_time,
        "rate": r.iterations / r.planning_time if r.planning_time > 0 else math.nan,
        "cost": r.cost, "path_length": r.path_length, "information_min": r.information_min,
        "motion_costs_per_iteration": r.stats["motion_cost_calls"] / it,
        "motion_checks_per_iteration": r.stats["motion_checks"] / it,
        "rewiring": r.stats.get("rewiring"), "rewire_factor": r.stats.get("rewire_factor"),
    }, r  # fmt: skip


def _us(fn, n):
    """One timing of ``fn()`` (which does ``n`` operations), us per operation."""
    t = time.perf_counter()
    fn()
    return (time.perf_counter() - t) / n * 1e6


def _probes(sc, problem, config, n_edges, seed):
    """The timed loops of one configuration on ``n_edges`` random edges (the same for every
    configuration): ``({name: (fn, operations)}, direct entry?, what the loops need alive)``."""
    import ompl.geometric as og

    from planner.sampling import core

    s = core._setup(problem, _options(sc, config, seed, max_iterations=1))
    obj, space, read = s.objective, s.space, s.read
    coords = space.random_coords(np.random.default_rng(seed), n_edges + 1)
    states = [space.space.allocState() for _ in range(n_edges + 1)]
    for st, c in zip(states, coords):
        space.set_coords(st, c)
    pairs = list(zip(states[:-1], states[1:]))
    keys = [tuple(sorted((read(a), read(b)))) for a, b in pairs]
    kernel, cfg, data = s.evaluator.fused_kernel(obj.cost_scale)
    call = obj._entry if obj._direct else kernel
    path = og.PathGeometric(s.si)
    for st in states:
        path.append(st)
    motions = keys[: max(n_edges // 10, 10)]
    validity = s.validity

    def loop():
        for _a, _b in pairs:  # the loop and the unpacking alone
            pass

    def reads():
        for a, b in pairs:
            read(a)
            read(b)

    def kernels():
        for ka, kb in keys:
            call(ka, kb, cfg, data)

    def motion_costs():
        mc = obj.motionCost
        for a, b in pairs:
            mc(a, b)

    def checks():
        for a, b in motions:
            validity.motion_valid(a, b)

    probes = {"loop": (loop, n_edges), "reads": (reads, n_edges), "kernel": (kernels, n_edges),
              "motion_cost": (motion_costs, n_edges), "from_cpp": (lambda: path.cost(obj), n_edges),
              "motion_check": (checks, len(motions))}  # fmt: skip
    return probes, obj._direct, (s, states, path)


def breakdown(sc, problem, n_edges, seed=0, repeats=5):
    """us per ``motionCost`` before (the general call, today's configuration) and after (the direct
    one, the new), split into the two state reads, the kernel and the rest of the wrapper, and
    the call from OMPL's C++; us per motion check (the general numpy path before, one numba call
    after). The same random edges; the two configurations' loops alternate and the best of
    ``repeats`` is kept (the machine's load hits both alike)."""
    sides = {"before": _probes(sc, problem, "today", n_edges, seed), "after": _probes(sc, problem, "new", n_edges, seed)}
    best = {label: {} for label in sides}
    for _ in range(repeats):
        for name in sides["before"][0]:
            for label, (probes, _, _) in sides.items():
                fn, n = probes[name]
                best[label][name] = min(best[label].get(name, math.inf), _us(fn, n))
    out = {"edges": n_edges, "repeats": repeats}
    for label, b in best.items():
        empty = b["loop"]
        r_us, k_us, total = b["reads"] - empty, b["kernel"] - empty, b["motion_cost"] - empty
        out[label] = {"direct_entry": bool(sides[label][1]), "state_reads_us": r_us, "kernel_us": k_us,
                      "wrapper_us": total - r_us - k_us, "motion_cost_from_python_us": total,
                      "motion_cost_from_cpp_us": b["from_cpp"], "motion_check_us": b["motion_check"]}  # fmt: skip
    return out


def _mwu(a, b):
    from scipy.stats import mannwhitneyu

    a, b = np.asarray(a, float), np.asarray(b, float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if len(a) < 2 or len(b) < 2:
        return math.nan
    if np.array_equal(np.sort(a), np.sort(b)):
        return 1.0
    return float(mannwhitneyu(a, b, alternative="two-sided").pvalue)


def sameness(runs):
    """The exact check (``fast_callbacks`` == ``today``) and the distribution check (``new``
    against ``today``) of the fixed-iteration runs."""
    exact = [r["identical"] for r in runs["fast_callbacks"]]
    out = {"exact": {"seeds": len(exact), "identical": int(sum(exact)), "held": bool(exact) and all(exact)}}
    dist = {}
    for key, median_applies in (("cost", True), ("path_length", True), ("information_min", False)):
        a = [r[key] for r in runs["today"]]
        b = [r[key] for r in runs["new"]]
        p = _mwu(a, b)
        ratio = float(np.median(b) / np.median(a))
        held = p > SAME_P_MIN and (not median_applies or abs(ratio - 1.0) <= SAME_MEDIAN_RTOL)
        dist[key] = {"today_median": float(np.median(a)), "new_median": float(np.median(b)),
                     "median_ratio": ratio, "mannwhitney_p": p, "median_tolerance_applies": median_applies,
                     "held": bool(held)}  # fmt: skip
    out["distribution"] = dist
    out["distribution_held"] = all(d["held"] for d in dist.values())
    out["held"] = out["exact"]["held"] and out["distribution_held"]
    return out


def _summary(rows):
    rates = [r["rate"] for r in rows]
    return {"rate_median": float(np.median(rates)), "rate_min": float(np.min(rates)),
            "motion_costs_per_iteration": float(np.mean([r["motion_costs_per_iteration"] for r in rows])),
            "motion_checks_per_iteration": float(np.mean([r["motion_checks_per_iteration"] for r in rows])),
            "cost_median": float(np.median([r["cost"] for r in rows])),
            "solved": int(sum(r["solved"] for r in rows))}  # fmt: skip


def run(seeds=20, iterations=1500, time_budget=2.0, n_edges=20_000, scenario="room"):
    sc, problem = _problem(scenario)
    out = {"benchmark": "rrt_throughput", "scenario": scenario, "seeds": list(range(seeds)), "iterations": iterations,
           "time_budget_s": time_budget, "reorient": False, "configs": CONFIGS,
           "targets": {"rate_min": TARGET_RATE, "same_p_min": SAME_P_MIN, "same_median_rtol": SAME_MEDIAN_RTOL},
           "load_average_before": list(os.getloadavg())}  # fmt: skip
    t0 = time.perf_counter()
    _run(sc, problem, "today", 0, max_iterations=5, time_limit=60.0)  # numba compiled or loaded outside the clocks
    _run(sc, problem, "new", 0, max_iterations=5, time_limit=60.0)
    runs = {c: [] for c in CONFIGS}
    for seed in range(seeds):
        results = {}
        for config in CONFIGS:
            row, results[config] = _run(sc, problem, config, seed, max_iterations=iterations, time_limit=3600.0)
            runs[config].append(row)
        ref, fast = results["today"], results["fast_callbacks"]
        runs["fast_callbacks"][-1]["identical"] = bool(
            np.array_equal(ref.waypoints, fast.waypoints) and np.array_equal(ref.rotations, fast.rotations)
            and ref.cost == fast.cost)  # fmt: skip
        print(f"seed {seed}: " + "; ".join(f"{c} {runs[c][-1]['rate']:.0f} it/s, cost {runs[c][-1]['cost']:.4f}"
                                           for c in CONFIGS), flush=True)  # fmt: skip
    out["runs"] = runs
    out["summary"] = {c: _summary(rows) for c, rows in runs.items()}
    ratios = [n["rate"] / t["rate"] for n, t in zip(runs["new"], runs["today"])]
    out["rate_ratio_new_over_today_median"] = float(np.median(ratios))
    out["rate_ratio_fast_callbacks_over_today_median"] = float(
        np.median([n["rate"] / t["rate"] for n, t in zip(runs["fast_callbacks"], runs["today"])]))
    out["sameness"] = sameness(runs)
    if time_budget > 0:
        budget = {c: [] for c in ("today", "new")}
        for seed in range(seeds):
            for config in budget:
                budget[config].append(_run(sc, problem, config, seed, time_limit=time_budget)[0])
        wins = sum(n["cost"] < t["cost"] for n, t in zip(budget["new"], budget["today"]))
        ties = sum(n["cost"] == t["cost"] for n, t in zip(budget["new"], budget["today"]))
        out["time_budget"] = {"runs": budget, "summary": {c: _summary(rows) for c, rows in budget.items()},
                              "iterations_median": {c: float(np.median([r["iterations"] for r in rows]))
                                                    for c, rows in budget.items()},
                              "new_cheaper": int(wins), "ties": int(ties), "today_cheaper": int(seeds - wins - ties),
                              "mannwhitney_p_cost": _mwu([r["cost"] for r in budget["today"]],
                                                         [r["cost"] for r in budget["new"]])}  # fmt: skip
    out["breakdown"] = b = breakdown(sc, problem, n_edges)
    # where an iteration's time goes: its edge costs and motion checks at the breakdown's per-call times
    out["per_iteration_ms"] = {
        config: {"total": 1e3 / out["summary"][config]["rate_median"],
                 "edge_costs": out["summary"][config]["motion_costs_per_iteration"] * b[side]["motion_cost_from_cpp_us"] / 1e3,
                 "motion_checks": out["summary"][config]["motion_checks_per_iteration"] * b[side]["motion_check_us"] / 1e3}
        for config, side in (("today", "before"), ("new", "after"))}  # fmt: skip
    new_rate = out["summary"]["new"]["rate_median"]
    out["rate_held"] = bool(new_rate >= TARGET_RATE)
    out["held"] = bool(out["rate_held"] and out["sameness"]["held"])
    out["wall_s"] = time.perf_counter() - t0
    out["load_average_after"] = list(os.getloadavg())
    from benchmarks.render import _versions

    out["versions"] = _versions()
    out["machine"] = {"platform": platform.platform(), "cpus": os.cpu_count(), "python": sys.version.split()[0]}
    _print(out)
    return out


def _print(out):
    s = out["summary"]
    print(f"{out['scenario']}, {out['iterations']} iterations, {len(out['seeds'])} seeds (load "
          f"{out['load_average_before'][0]:.1f} -> {out['load_average_after'][0]:.1f}):")
    for c, row in s.items():
        print(f"  {c:15s} {row['rate_median']:7.0f} it/s (median; min {row['rate_min']:.0f}), "
              f"{row['motion_costs_per_iteration']:6.1f} edge costs and {row['motion_checks_per_iteration']:.2f} "
              f"motion checks per iteration, median cost {row['cost_median']:.4f}")
    print(f"  new / today: {out['rate_ratio_new_over_today_median']:.2f}x; fast callbacks / today: "
          f"{out['rate_ratio_fast_callbacks_over_today_median']:.2f}x; target {TARGET_RATE:.0f} it/s: "
          f"{'held' if out['rate_held'] else 'NOT held'}")
    same = out["sameness"]
    print(f"  same plans (fast callbacks): {same['exact']['identical']} of {same['exact']['seeds']} seeds identical")
    for key, d in same["distribution"].items():
        print(f"  {key}: median today {d['today_median']:.6g}, new {d['new_median']:.6g} "
              f"(x{d['median_ratio']:.4f}), Mann-Whitney p = {d['mannwhitney_p']:.3f}: {'held' if d['held'] else 'NOT held'}")
    if "time_budget" in out:
        tb = out["time_budget"]
        print(f"  within {out['time_budget_s']:g} s: iterations today {tb['iterations_median']['today']:.0f}, new "
              f"{tb['iterations_median']['new']:.0f}; median cost today {tb['summary']['today']['cost_median']:.4f}, "
              f"new {tb['summary']['new']['cost_median']:.4f}; new cheaper in {tb['new_cheaper']}, ties "
              f"{tb['ties']}, today cheaper in {tb['today_cheaper']}")
    b = out["breakdown"]
    for label in ("before", "after"):
        d = b[label]
        print(f"  motionCost {label}: reads {d['state_reads_us']:.2f} us, kernel {d['kernel_us']:.2f} us, wrapper "
              f"{d['wrapper_us']:.2f} us = {d['motion_cost_from_python_us']:.2f} us from Python, "
              f"{d['motion_cost_from_cpp_us']:.2f} us from OMPL; motion check {d['motion_check_us']:.1f} us")
    for config, d in out["per_iteration_ms"].items():
        print(f"  {config} per iteration: {d['total']:.2f} ms, of which edge costs ~{d['edge_costs']:.2f} ms and motion "
              f"checks ~{d['motion_checks']:.2f} ms (the breakdown's per-call times; random edges, longer than most)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="planner seeds 0..N-1 (at least 2)")
    ap.add_argument("--iterations", type=int, default=1500, help="fixed RRT* iteration count per run")
    ap.add_argument("--time-budget", type=float, default=2.0, help="s, the fixed-time comparison (0: skipped)")
    ap.add_argument("--edges", type=int, default=20_000, help="random edges of the per-call breakdown")
    ap.add_argument("--quick", action="store_true", help="smoke run: 2 seeds, 100 iterations, 0.2 s, 500 edges")
    ap.add_argument("--out", default=None, help="JSON output file")
    a = ap.parse_args(argv)
    if a.seeds < 2:
        ap.error(f"--seeds: at least 2, got {a.seeds}")
    if a.iterations < 1:
        ap.error(f"--iterations: at least 1, got {a.iterations}")
    if not (math.isfinite(a.time_budget) and a.time_budget >= 0):
        ap.error(f"--time-budget: a finite number >= 0 s, got {a.time_budget}")
    if a.edges < 10:
        ap.error(f"--edges: at least 10, got {a.edges}")
    if a.quick:
        a.seeds, a.iterations, a.time_budget, a.edges = 2, 100, 0.2, 500
    res = run(a.seeds, a.iterations, a.time_budget, a.edges)
    res["quick"] = bool(a.quick)
    if a.out:
        atomic_write(a.out, json.dumps(res, indent=1).encode())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
