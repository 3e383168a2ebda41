"""Does it localize better? Planning benchmark with simulated localization (issue 6).

For a set of scenarios (the examples, warehouse included), planners and objective settings
(length only; field-backed information with the default position trace, trace / logdet /
min_eig; point-cloud-backed information), several seeds each, this script plans, simulates a
camera localizing along every path (:mod:`planner.evaluation.localization`, occlusion by the scene
included) and reports:

- planning time, iterations, path length, min / mean information (the setting's own metric)
  and the exact information along the path (``EXACT_METRIC``, the default objective metric,
  from the point cloud with the true cone FoV and occlusion: the same yardstick for every
  setting),
- localization error (median, 90th percentile) and failure rate,
- an OMPL benchmark log per scenario (``<scenario>.log``, OMPL's own format: OMPL's
  ``ompl_benchmark_statistics`` turns it into its SQLite database, Planner Arena plots it),
- a summary table (``summary.md``, ``summary.csv``) and plots (``localization_cdf.png``,
  ``information_along_path.png``, ``cost_over_time.png``).

Runs execute in parallel processes (``--jobs``) or on a Dask cluster (``--scheduler ADDR``, or
``--workers N`` for a ``LocalCluster`` started here), through :mod:`benchmarks._sweep`: one task per
(scenario, setting, planner, seed). ``--max-iterations`` plans on an iteration budget instead of
the time limit: then a sweep's results (all but the timings) are the same serial, in a pool or on
a cluster. ``--quick`` is a smoke run for the tests.

    python benchmarks/planning.py --out benchmarks/results/planning --jobs 2
    python -m benchmarks.planning --workers 2 --max-iterations 1500
    python -m benchmarks.planning --scheduler tcp://10.0.0.5:8786 --max-iterations 1500
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import logging
import math
import os
import platform
import socket
import sys
import time
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from benchmarks import _sweep
from field.atomic import atomic_path, atomic_write
from field.metrics import DEFAULT_METRIC

log = logging.getLogger("benchmarks.planning")

EXAMPLES = Path(__file__).resolve().parent.parent / "scenes" / "examples"


@dataclass(frozen=True)
class Setting:
    """One objective setting of the comparison.

    Attributes
    ----------
    overrides : dict
        ``planner.plan`` overrides.
    kernel : str or None
        Field kernel to use (``info`` for matrix metrics), None: the scenario's.
    description : str
    """

    overrides: dict
    kernel: str | None = None
    description: str = ""


#: The exact yardstick of every run: the default objective metric on the exact point cloud.
EXACT_METRIC = DEFAULT_METRIC

#: Registry of objective settings.
SETTINGS = {
    "length_only": Setting({"information_weight": 0.0, "min_information": None}, None,
                           "path length only (no information objective, no information constraint)"),
    "field_position_trace": Setting({"metric": "position_trace", "backend": "field"}, "position_trace",
                                    "field, position trace (the default)"),
    "field_trace": Setting({"metric": "trace", "backend": "field"}, "trace", "field, trace"),
    "field_logdet": Setting({"metric": "logdet", "backend": "field"}, "info", "field, log-determinant"),
    "field_min_eig": Setting({"metric": "min_eig", "backend": "field"}, "info", "field, smallest eigenvalue"),
    "pointcloud_position_trace": Setting({"metric": "position_trace", "backend": "pointcloud", "occlusion": True},
                                         "position_trace", "exact point cloud with occlusion, position trace"),
}

DEFAULT_SCENARIOS = ("room", "two_walls", "four_walls", "corridor_l", "corridor_y", "warehouse")
QUICK_SCENARIOS = ("room", "two_walls")

#: Time limit (s) of a run on an iteration budget (``--max-iterations``): a guard, not the budget.
ITERATION_GUARD_TIME = 120.0

#: The keys of a run's row that are wall-clock measurements (differ between two runs of one task).
TIMING_KEYS = frozenset({"planning_time", "wall_time", "cost_trace"})


def _scenario(name, kernel):
    from planner.worlds import load_scenario

    sc = load_scenario(EXAMPLES / f"{name}.yaml")
    if kernel is not None and sc.field.kernel != kernel:
        sc = replace(sc, field=replace(sc.field, kernel=kernel))
    return sc


_WORLDS = {}


def _world(sc):
    from scenes import build_world

    key = sc.name
    if key not in _WORLDS:
        _WORLDS[key] = build_world(sc)
    return _WORLDS[key]


def run_one(task):
    """Plan one ``(scenario, setting, planner, seed, time_limit[, max_iterations])`` and evaluate
    it. Runs in a worker process (or in this one, serial). ``max_iterations`` (None: the time
    limit alone) makes the run reproducible: the same row on any machine, timings aside."""
    from field import PointCloudInformation
    from planner import plan
    from planner.evaluation.evaluate import DEFAULT_SPACING, evaluate_path
    from scenes import camera_visibility

    name, setting_name, planner_name, seed, time_limit, *rest = task
    max_iterations = rest[0] if rest else None
    setting = SETTINGS[setting_name]
    sc = _scenario(name, setting.kernel)
    budget = {} if max_iterations is None else {"max_iterations": int(max_iterations)}
    t0 = time.perf_counter()
    res = plan(sc, seed=seed, planner=planner_name, time_limit=time_limit, **budget, **setting.overrides)
    wall = time.perf_counter() - t0
    out = {
        "scenario": name, "setting": setting_name, "planner": planner_name, "seed": seed, "time_limit": time_limit,
        "solved": bool(res.solved), "exact": bool(res.exact), "status": res.status,
        "planning_time": float(res.planning_time), "wall_time": wall, "iterations": int(res.iterations),
        "path_length": float(res.path_length) if res.solved else float("nan"),
        "cost": float(res.cost) if res.solved else float("nan"),
        "information_min": float(res.information_min) if res.solved else float("nan"),
        "information_mean": float(res.information_mean) if res.solved else float("nan"),
        "metric": res.metric, "cost_trace": np.asarray(res.cost_trace, dtype=float).tolist(),
        # the planner's metric at the start and goal poses (fixed by the scenario: no path's
        # minimum can exceed the smaller one)
        "information_ends": ([float(res.information[0]), float(res.information[-1])]
                             if res.solved and len(res.information) else []),
    }  # fmt: skip
    if not res.solved or len(res.positions) < 2:
        out.update({"loc_errors": [], "loc_failure_rate": float("nan"), "loc_median": float("nan"),
                    "loc_p90": float("nan"), "exact_info": [], "exact_info_min": float("nan")})  # fmt: skip
        return out
    world = _world(sc)
    ev = evaluate_path(sc, world, res.positions, res.rotations, seed=seed, spacing=DEFAULT_SPACING)
    loc = ev.localization
    cone = camera_visibility(sc)
    mask = world.occlusion.visible(ev.positions, world.landmarks)
    exact = PointCloudInformation(world.landmarks, sigma=world.camera_sigma).metric(
        ev.positions, ev.rotations, visibility=cone, metric=EXACT_METRIC, visible_mask=mask
    )
    # Failed poses count as an infinite error for the pooled error distribution.
    err = np.where(loc.success, loc.position_error, np.inf)
    out.update({
        "loc_errors": [None if not math.isfinite(e) else float(e) for e in err],
        "loc_failure_rate": loc.failure_rate, "loc_median": loc.median_position_error,
        "loc_p90": loc.p90_position_error, "loc_rotation_median_deg": math.degrees(loc.median_rotation_error),
        "exact_info": exact.tolist(), "exact_info_min": float(exact.min()), "exact_info_mean": float(exact.mean()),
    })  # fmt: skip
    return out


def tasks_of(scenarios, settings, planners, seeds, time_limit, max_iterations=None):
    """The sweep: ``{(scenario, setting, planner, seed): task}`` for :func:`run_one`."""
    return {(s, k, p, seed): (s, k, p, seed, time_limit, max_iterations)
            for s in scenarios for k in settings for p in planners for seed in seeds}  # fmt: skip


def run(scenarios, settings, planners, seeds, time_limit, jobs, scheduler=None, workers=None, max_iterations=None):
    """Every run of the sweep (:mod:`benchmarks._sweep`: serial, ``jobs`` processes, or Dask at
    ``scheduler`` / on a LocalCluster of ``workers``); returns (rows in task order, seconds)."""
    tasks = tasks_of(scenarios, settings, planners, seeds, time_limit, max_iterations)
    t0 = time.perf_counter()
    rows = list(_sweep.run_sweep(run_one, tasks, jobs=jobs, scheduler=scheduler, workers=workers).values())
    return rows, time.perf_counter() - t0


# ------------------------------------------------------------------------------------------------
# Aggregation
# ------------------------------------------------------------------------------------------------


def _pooled_errors(rows):
    e = [np.inf if v is None else v for r in rows for v in r["loc_errors"]]
    return np.array(e, dtype=float)


def summarize(rows):
    """Per (scenario, setting, planner): means over seeds; errors pooled over all poses of all seeds."""
    groups = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["setting"], r["planner"]), []).append(r)
    table = []
    for (sname, setting, planner), rs in groups.items():
        solved = [r for r in rs if r["solved"]]
        e = _pooled_errors(solved)
        ok = e[np.isfinite(e)]
        table.append({
            "scenario": sname, "setting": setting, "planner": planner, "runs": len(rs), "solved": len(solved),
            "planning_time_s": _mean([r["planning_time"] for r in rs]),
            "iterations": _mean([r["iterations"] for r in rs]),
            "path_length_m": _mean([r["path_length"] for r in solved]),
            "information_min": _mean([r["information_min"] for r in solved]),
            "information_mean": _mean([r["information_mean"] for r in solved]),
            "exact_info_min": _mean([r["exact_info_min"] for r in solved]),
            "exact_info_mean": _mean([r.get("exact_info_mean", float("nan")) for r in solved]),
            "loc_median_m": float(np.median(ok)) if ok.size else float("nan"),
            "loc_p90_m": float(np.percentile(ok, 90)) if ok.size else float("nan"),
            "loc_median_all_m": float(np.median(e)) if e.size else float("nan"),
            "failure_rate": float(np.mean(~np.isfinite(e))) if e.size else float("nan"),
        })  # fmt: skip
    return table


def _mean(values):
    v = np.array([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else float("nan")


def compare_to_length_only(table):
    """Per scenario and information setting: error reduction, failure ratio, length ratio vs length-only."""
    base = {(r["scenario"], r["planner"]): r for r in table if r["setting"] == "length_only"}
    out = []
    for r in table:
        b = base.get((r["scenario"], r["planner"]))
        if b is None or r["setting"] == "length_only":
            continue
        # Errors pooled with failures as infinite: the median over all poses is the honest
        # comparison when the length-only path loses localization entirely.
        bm, rm = b["loc_median_all_m"], r["loc_median_all_m"]
        reduction = (1.0 - rm / bm) if (math.isfinite(bm) and bm > 0) else (1.0 if math.isfinite(rm) else float("nan"))
        fail_ratio = r["failure_rate"] / b["failure_rate"] if b["failure_rate"] > 0 else (
            0.0 if r["failure_rate"] == 0 else float("inf"))  # fmt: skip
        length_ratio = r["path_length_m"] / b["path_length_m"] if b["path_length_m"] > 0 else float("nan")
        info_ratio = (r["exact_info_min"] / b["exact_info_min"]) if b["exact_info_min"] > 0 else (
            float("inf") if r["exact_info_min"] > 0 else float("nan"))  # fmt: skip
        out.append({
            "scenario": r["scenario"], "setting": r["setting"], "planner": r["planner"],
            "median_error_reduction": reduction, "failure_rate_ratio": fail_ratio, "length_ratio": length_ratio,
            "exact_min_information_ratio": info_ratio,
            "pass": bool(reduction >= 0.30 and fail_ratio <= 0.5 and length_ratio <= 1.5),
        })  # fmt: skip
    return out


#: The planner issue's paired claim: perception-aware min information >= 2x the length-only
#: plan's, same seed and time budget, at no more than 1.5x its length.
PAIRED_MIN_RATIO = 2.0
PAIRED_MAX_LENGTH_RATIO = 1.5


def _min_ratio(aware, base):
    """``aware / base`` of two path minima; +inf where the length-only minimum is <= 0 (blind)
    and the aware one is > 0; nan where neither is > 0 (no claim possible)."""
    if not (math.isfinite(aware) and math.isfinite(base)):
        return float("nan")
    if base > 0:
        return aware / base
    return float("inf") if aware > 0 else float("nan")


def _ends_bound(run, key):
    """The smaller of a run's metric at the start and goal poses (``key`` "field" or "exact"),
    nan when not recorded: no path through those poses has a larger minimum."""
    if key == "field":
        ends = run.get("information_ends") or []
    else:
        trace = run.get("exact_info") or []
        ends = [trace[0], trace[-1]] if trace else []
    return float(min(ends)) if len(ends) == 2 else float("nan")


def paired_comparison(rows):
    """Per (scenario, setting, planner): each seed against the length-only run of the same seed.

    Two minima along the path: ``information_min`` (the planner's metric, the field) and
    ``exact_info_min`` (exact point cloud, cone + occlusion, on the densified path); the first
    only where both runs plan with the same metric (the length-only run reports the scenario's). A seed
    holds when the minimum ratio is >= :data:`PAIRED_MIN_RATIO` and the length ratio
    <= :data:`PAIRED_MAX_LENGTH_RATIO`; a seed where either plan is unsolved does not hold.

    A seed that does not hold is also counted as **unattainable** when the length-only minimum
    is at least ``1 / PAIRED_MIN_RATIO`` of the smaller of the two end poses' values (start and
    goal are the scenario's, shared by both plans, so no path's minimum exceeds that value: no
    planner could double the length-only minimum there).
    """
    base = {(r["scenario"], r["planner"], r["seed"]): r for r in rows if r["setting"] == "length_only"}
    groups = {}
    for r in rows:
        b = base.get((r["scenario"], r["planner"], r["seed"]))
        if r["setting"] == "length_only" or b is None:
            continue
        g = groups.setdefault((r["scenario"], r["setting"], r["planner"]), {"seeds": [], "length": [], "field": [],
                                                                             "exact": [], "field_bound": [],
                                                                             "exact_bound": []})  # fmt: skip
        ok = r["solved"] and b["solved"]
        g["seeds"].append(r["seed"])
        g["length"].append(r["path_length"] / b["path_length"] if ok and b["path_length"] > 0 else float("nan"))
        same_metric = r.get("metric") == b.get("metric")  # the planner's minima compare only in one metric
        g["field"].append(_min_ratio(r["information_min"], b["information_min"]) if ok and same_metric
                          else float("nan"))  # fmt: skip
        g["exact"].append(_min_ratio(r["exact_info_min"], b["exact_info_min"]) if ok else float("nan"))
        # the length-only minimum over the ends' bound (>= 1 / PAIRED_MIN_RATIO: unattainable)
        for key, bmin in (("field", b["information_min"]), ("exact", b["exact_info_min"])):
            bound = min(_ends_bound(r, key), _ends_bound(b, key))
            usable = ok and (key == "exact" or same_metric) and math.isfinite(bound) and bound > 0
            g[f"{key}_bound"].append(bmin / bound if usable and math.isfinite(bmin) else float("nan"))
    out = []
    for (sname, setting, planner), g in groups.items():
        length = np.array(g["length"])
        row = {"scenario": sname, "setting": setting, "planner": planner, "seeds": g["seeds"],
               "length_ratio": length.tolist()}  # fmt: skip
        for key in ("field", "exact"):
            ratio = np.array(g[key])
            holds = (ratio >= PAIRED_MIN_RATIO) & (length <= PAIRED_MAX_LENGTH_RATIO)  # nan compares False
            row[f"{key}_min_ratio"] = ratio.tolist()
            row[f"{key}_holds"] = int(holds.sum())
            row[f"{key}_unattainable"] = int(((np.array(g[f"{key}_bound"]) >= 1.0 / PAIRED_MIN_RATIO) & ~holds).sum())
        out.append(row)
    return out


def paired_markdown(paired):
    def held(p, key, n):
        u = p.get(f"{key}_unattainable", 0)
        return f"{p[f'{key}_holds']}/{n}" + (f" ({u} unattainable)" if u else "")

    def fmt(values):
        return ", ".join("inf" if v == math.inf else ("nan" if v != v else f"{v:.3g}") for v in values)

    lines = [f"Paired by seed vs length-only (holds: min-information ratio >= {PAIRED_MIN_RATIO:g} and length "
             f"ratio <= {PAIRED_MAX_LENGTH_RATIO:g}; inf: the length-only minimum is <= 0, the other's > 0; "
             "field: the planner's metric, compared only where both runs use the same one; exact: the exact "
             f"{EXACT_METRIC} with cone and occlusion; unattainable: the length-only minimum is already at least "
             f"1/{PAIRED_MIN_RATIO:g} of the start or goal pose's value, which bounds every path's minimum)", "",
             "| scenario | setting | planner | seeds | length ratio | field min ratio | holds (field) | "
             "exact min ratio | holds (exact) |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for p in paired:
        n = len(p["seeds"])
        lines.append(f"| {p['scenario']} | {p['setting']} | {p['planner']} | {n} | {fmt(p['length_ratio'])} | "
                     f"{fmt(p['field_min_ratio'])} | {held(p, 'field', n)} | {fmt(p['exact_min_ratio'])} | "
                     f"{held(p, 'exact', n)} |")  # fmt: skip
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------
# Outputs
# ------------------------------------------------------------------------------------------------


def _atomic_write(path, data):
    atomic_write(path, data)


def _cpuinfo():
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip() + f" x {os.cpu_count()}"
    except OSError:
        pass
    return platform.processor() or "unknown"


def ompl_log(scenario, rows, time_limit, seeds, total_time, versions):
    """Text of an OMPL benchmark log for one scenario (one "planner" per setting+planner)."""
    props = [("time", "REAL", "planning_time"), ("solved", "BOOLEAN", "solved"),
             ("approximate solution", "BOOLEAN", None), ("solution length", "REAL", "path_length"),
             ("best cost", "REAL", "cost"), ("iterations", "INTEGER", "iterations"),
             ("information min", "REAL", "information_min"), ("information mean", "REAL", "information_mean"),
             ("exact information min", "REAL", "exact_info_min"),
             ("localization median error", "REAL", "loc_median"), ("localization p90 error", "REAL", "loc_p90"),
             ("localization failure rate", "REAL", "loc_failure_rate")]  # fmt: skip
    groups = {}
    for r in rows:
        if r["scenario"] == scenario:
            groups.setdefault(f"{r['planner']}_{r['setting']}", []).append(r)
    buf = io.StringIO()
    w = buf.write
    w(f"OMPL version {versions.get('ompl', 'unknown')}\n")
    w(f"Experiment {scenario}\n")
    w("0 experiment properties\n")
    w(f"Running on {socket.gethostname() or 'localhost'}\n")
    w(f"Starting at {datetime.now(UTC).strftime('%Y-%m-%d %H:%M:%S')}\n")
    w("<<<|\n")
    w(f"fisher-field-planner benchmark: scenario {scenario}, seeds {list(seeds)}\n")
    w("|>>>\n<<<|\n")
    w(_cpuinfo() + "\n")
    w("|>>>\n")
    w(f"{seeds[0] if seeds else 0} is the random seed\n")
    w(f"{time_limit:g} seconds per run\n")
    w("0 MB per run\n")
    w(f"{len(seeds)} runs per planner\n")
    w(f"{total_time:.3f} seconds spent to collect the data\n")
    w("0 enum types\n")
    w(f"{len(groups)} planners\n")
    for pname, rs in groups.items():
        w(f"{pname}\n")
        w("0 common properties\n")
        w(f"{len(props)} properties for each run\n")
        for label, typ, _ in props:
            w(f"{label} {typ}\n")
        w(f"{len(rs)} runs\n")
        for r in rs:
            vals = []
            for _label, typ, key in props:
                v = (r["solved"] and not r["exact"]) if key is None else r.get(key)
                if typ == "BOOLEAN":
                    vals.append("1" if v else "0")
                elif v is None or (isinstance(v, float) and not math.isfinite(v)):
                    vals.append("nan")
                elif typ == "INTEGER":
                    vals.append(str(int(v)))
                else:
                    vals.append(repr(float(v)))
            w("; ".join(vals) + "; \n")
        w("3 progress properties for each run\n")
        w("time REAL\nbest cost REAL\niterations INTEGER\n")
        w(f"{len(rs)} runs\n")
        for r in rs:
            samples = []
            seen = set()
            for t, it, c in r["cost_trace"]:
                key = round(float(t), 6)
                if key in seen:  # the progress table's key is (run, time)
                    continue
                seen.add(key)
                cs = "nan" if c is None or not math.isfinite(c) else repr(float(c))
                samples.append(f"{key!r},{cs},{int(it)},")
            w(";".join(samples) + ";\n")
        w(".\n")
    return buf.getvalue()


def markdown_table(table, comparison):
    cols = ["scenario", "setting", "planner", "solved", "planning_time_s", "iterations", "path_length_m",
            "exact_info_min", "loc_median_m", "loc_p90_m", "failure_rate"]  # fmt: skip
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in table:
        cells = []
        for c in cols:
            v = r[c]
            if c == "solved":
                cells.append(f"{r['solved']}/{r['runs']}")
            elif isinstance(v, float):
                cells.append("nan" if not math.isfinite(v) else (f"{100 * v:.0f} %" if c == "failure_rate" else f"{v:.4g}"))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("| scenario | setting | planner | median error reduction | failure-rate ratio | length ratio | "
                 "exact min-information ratio | target (>=30 %, <=0.5, <=1.5x) |")  # fmt: skip
    lines.append("|---|---|---|---|---|---|---|---|")
    for c in comparison:
        lines.append(
            f"| {c['scenario']} | {c['setting']} | {c['planner']} | {100 * c['median_error_reduction']:.0f} % | "
            f"{c['failure_rate_ratio']:.2f} | {c['length_ratio']:.2f} | {c['exact_min_information_ratio']:.3g} | "
            f"{'PASS' if c['pass'] else 'MISS'} |"
        )
    return "\n".join(lines) + "\n"


def csv_table(table):
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(table[0].keys()), lineterminator="\n")
    w.writeheader()
    for r in table:
        w.writerow(r)
    return buf.getvalue()


def plots(rows, outdir):
    """Write localization_cdf.png, information_along_path.png, cost_over_time.png into ``outdir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scen = sorted({r["scenario"] for r in rows})
    settings = [s for s in SETTINGS if any(r["setting"] == s for r in rows)]
    n = len(scen)
    specs = {
        "localization_cdf.png": "cdf",
        "information_along_path.png": "info",
        "cost_over_time.png": "cost",
    }
    for fname, kind in specs.items():
        cols = min(n, 3)
        nrows = (n + cols - 1) // cols
        fig, axes = plt.subplots(nrows, cols, figsize=(4.8 * cols, 3.9 * nrows), squeeze=False)
        for ax in axes.ravel()[n:]:
            ax.set_visible(False)
        for ax, s in zip(axes.ravel(), scen):
            for k in settings:
                rs = [r for r in rows if r["scenario"] == s and r["setting"] == k and r["solved"]]
                if not rs:
                    continue
                if kind == "cdf":
                    e = np.sort(_pooled_errors(rs))
                    if e.size:
                        y = np.arange(1, e.size + 1) / e.size
                        fin = np.isfinite(e)
                        ax.step(np.where(fin, e, np.nan), y, where="post", label=k)
                elif kind == "info":
                    for j, r in enumerate(rs):
                        v = np.asarray(r["exact_info"])
                        if v.size:
                            ax.plot(np.linspace(0, 1, v.size), v, lw=1, color=f"C{settings.index(k)}",
                                    label=k if j == 0 else None, alpha=0.8)  # fmt: skip
                else:
                    for j, r in enumerate(rs):
                        ct = np.array(r["cost_trace"], dtype=float)
                        if ct.size:
                            ax.step(ct[:, 0], ct[:, 2], where="post", color=f"C{settings.index(k)}",
                                    label=k if j == 0 else None, alpha=0.8)  # fmt: skip
            ax.set_title(s)
            ax.grid(alpha=0.3)
            if kind == "cdf":
                ax.set(xscale="log", xlabel="position error (m)", ylabel="fraction of poses (failures never reach 1)")
            elif kind == "info":
                ax.set(yscale="symlog", xlabel="fraction of path", ylabel=f"exact {EXACT_METRIC} (cone + occlusion)")
            else:
                ax.set(xlabel="planning time (s)", ylabel="best cost")
        handles = {}
        for ax in axes.ravel():
            for h, lab in zip(*ax.get_legend_handles_labels()):
                handles.setdefault(lab, h)
        fig.legend(list(handles.values()), list(handles.keys()), loc="lower center", ncol=len(handles), fontsize=8)
        fig.tight_layout(rect=(0, 0.06, 1, 1))
        with atomic_path(Path(outdir) / fname, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=100, format="png")
        plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description="planning + localization benchmark")
    parser.add_argument("--out", default="benchmarks/results/planning", help="output folder")
    parser.add_argument("--scenarios", nargs="*", default=None, help=f"example names (default: {DEFAULT_SCENARIOS})")
    parser.add_argument("--settings", nargs="*", default=None, help=f"objective settings ({list(SETTINGS)})")
    parser.add_argument("--planners", nargs="*", default=["rrtstar"])
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1")
    parser.add_argument("--time-limit", type=float, default=3.0, help="planning time per run, s")
    _sweep.add_arguments(parser, jobs_default=2)
    parser.add_argument("--max-iterations", type=int, default=None,
                        help="planner iterations per run (the time limit becomes a guard of "
                             f"{ITERATION_GUARD_TIME:g} s): reproducible runs, the same on a cluster")  # fmt: skip
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 scenarios, 2 settings, 1 seed")
    parser.add_argument("--replot", action="store_true",
                        help="only recompute the tables and redraw the plots from OUT/results.json")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    _sweep.check_arguments(args)
    if args.max_iterations is not None and args.max_iterations < 1:
        raise ValueError(f"--max-iterations: must be >= 1, got {args.max_iterations}")
    if args.quick:
        scenarios = args.scenarios or list(QUICK_SCENARIOS)
        settings = args.settings or ["length_only", "field_position_trace"]
        seeds = list(range(1))
        time_limit = min(args.time_limit, 0.5)
    else:
        scenarios = args.scenarios or list(DEFAULT_SCENARIOS)
        settings = args.settings or list(SETTINGS)
        seeds = list(range(args.seeds))
        time_limit = args.time_limit
    if args.max_iterations is not None:
        time_limit = ITERATION_GUARD_TIME
    if args.replot:
        meta = json.loads((Path(args.out) / "results.json").read_text())
        rows = meta["runs"]
        table = summarize(rows)
        comparison = compare_to_length_only(table)
        paired = paired_comparison(rows)
        meta.update(summary=table, comparison=comparison, paired=paired)
        _atomic_write(Path(args.out) / "summary.md", markdown_table(table, comparison) + "\n" + paired_markdown(paired))
        _atomic_write(Path(args.out) / "results.json", json.dumps(meta, indent=1, default=lambda o: None))
        plots(rows, Path(args.out))
        return meta
    unknown = [s for s in settings if s not in SETTINGS]
    if unknown:
        parser.error(f"--settings: unknown {unknown}; known: {list(SETTINGS)}")
    from planner import versions

    vers = versions()
    rows, total = run(scenarios, settings, args.planners, seeds, time_limit, args.jobs, args.scheduler, args.workers,
                      args.max_iterations)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = summarize(rows)
    comparison = compare_to_length_only(table)
    paired = paired_comparison(rows)
    for s in scenarios:
        _atomic_write(out / f"{s}.log", ompl_log(s, rows, time_limit, seeds, total, vers))
    _atomic_write(out / "summary.md", markdown_table(table, comparison) + "\n" + paired_markdown(paired))
    _atomic_write(out / "summary.csv", csv_table(table))
    meta = {"settings": {"scenarios": scenarios, "objective_settings": settings, "planners": args.planners,
                         "seeds": seeds, "time_limit_s": time_limit, "max_iterations": args.max_iterations,
                         "jobs": args.jobs, "sweep": _sweep.mode_of(args.jobs, args.scheduler, args.workers),
                         "quick": args.quick},
            "versions": vers, "machine": {"platform": platform.platform(), "cpu": _cpuinfo()},
            "total_time_s": total, "summary": table, "comparison": comparison, "paired": paired,
            "runs": rows}  # fmt: skip
    _atomic_write(out / "results.json", json.dumps(meta, indent=1, default=lambda o: None))
    plots(rows, out)
    print(markdown_table(table, comparison))
    print(paired_markdown(paired))
    print(f"wrote {out}/ ({total:.1f} s)")
    return meta


if __name__ == "__main__":
    try:
        main()
    except (ValueError, OSError, _sweep.SweepError) as exc:  # bad options, an unreachable scheduler, a failed run
        sys.exit(str(exc))
