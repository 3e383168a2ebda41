"""Site plan benchmark (issue 31, item 1): plan, then optimize, across a site on its tiled store,
block by block (``field.access: blocks``), with the process's peak memory.

The site is the scale benchmark's (:mod:`benchmarks.scale`: its ``site.yaml``, ``site.obj``,
``landmarks.npy`` and ``site.zarr``; the full site is 400 x 400 x 20 m with 1 M landmarks, the
plan RRT* along the first street, 392 m). Each run is a child process under ``/usr/bin/time -v``
(its maximum resident set size is the peak RSS reported) with the block cache budget set by
``FISHER_TILED_CACHE_BYTES``; the child records its own peak RSS after each stage (the world,
the plan, the optimization) and the block cache's statistics. With ``--access blocks dense``
the same plan on the dense sub-field is measured in the same run, for the ratios.

``python -m benchmarks.site_plan --scenario WORK/site.yaml [--quick] [--cache-mib 256]``
writes ``site_plan.json`` (``site_plan_quick.json`` with ``--quick``: 100 RRT* iterations,
no optimization) into ``--out`` (default ``benchmarks/results``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: The block cache budget of a run (MiB) unless ``--cache-mib`` says otherwise.
DEFAULT_CACHE_MIB = 256
#: The optimizer's distance field pitch on the site (m): the scenario default (0.1 m) would hold
#: 30 M nodes over the 400 m street; at 0.25 m (the field's voxel) about 2 M.
SITE_DISTANCE_PITCH = 0.25
#: Seconds a child may run before it is stopped (its record then says so).
CHILD_TIMEOUT_S = 3600
QUICK_ITERATIONS = 100


def _peak_rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _child(args):
    """Plan (and optimize) the scenario with ``field.access`` = ``args.access``; write the record."""
    import logging

    import numpy as np

    from planner import optimize_trajectory, plan
    from planner.worlds import load, world_and_field

    logging.basicConfig(level=logging.WARNING)
    rec = {"access": args.access, "box": args.box, "stages": {}}
    t0 = time.perf_counter()
    sc = load(args.scenario)
    box = {} if args.box is None else {"lower": tuple(args.box[:3]), "upper": tuple(args.box[3:])}
    sc = dataclasses.replace(sc, field=dataclasses.replace(sc.field, access=args.access, **box))
    world, fld = world_and_field(sc, need_field=True)
    rec["stages"]["world"] = {"seconds": time.perf_counter() - t0, "peak_rss_mib": _peak_rss_mib()}
    rec["field"] = {"type": type(fld).__name__, "shape": list(fld.shape), "voxels": int(np.prod(fld.shape)),
                    "dense_box_bytes": int(fld.dense_nbytes if getattr(fld, "blocks", False) else fld.kernel_data.nbytes),
                    "landmarks": int(len(world.landmarks)), "mesh_faces": int(len(world.mesh.faces))}  # fmt: skip
    overrides = {} if args.max_iterations is None else {"max_iterations": args.max_iterations}
    if args.time_limit is not None:
        overrides["time_limit"] = args.time_limit
    t0 = time.perf_counter()
    res = plan(sc, **overrides)
    rec["plan"] = {"seconds": time.perf_counter() - t0, "planning_time": float(res.planning_time),
                   "solved": bool(res.solved), "status": res.status, "path_length_m": float(res.path_length),
                   "cost": float(res.cost), "iterations": int(res.iterations),
                   "stopped_by": res.stats.get("stopped_by"), "fused_edge_costs": res.stats.get("fused_edge_costs"),
                   "motion_cost_evaluations": res.stats.get("motion_cost_evaluations"),
                   "metric_calls": res.stats.get("metric_calls"), "metric_samples": res.stats.get("metric_samples"),
                   "metric_time": res.stats.get("metric_time"), "information_min": float(res.information_min),
                   "options": {k: res.options[k] for k in ("max_iterations", "time_limit", "seed", "planner")}}
    rec["stages"]["plan"] = {"seconds": rec["plan"]["seconds"], "peak_rss_mib": _peak_rss_mib()}
    if hasattr(fld, "cache_stats"):
        rec["cache_after_plan"] = dict(fld.cache_stats)
    if args.optimize and res.solved:
        t0 = time.perf_counter()
        tr = optimize_trajectory(sc, initial_plan=res, init="rrtstar", distance_pitch=SITE_DISTANCE_PITCH)
        rec["optimize"] = {"seconds": time.perf_counter() - t0, "optimization_time": float(tr.optimization_time),
                           "solved": bool(tr.solved), "status": tr.status, "path_length_m": float(tr.path_length),
                           "iterations": int(tr.iterations), "information_min": float(tr.information_min),
                           "initial_information_min": float(tr.initial_information_min),
                           "distance_pitch_m": SITE_DISTANCE_PITCH, "cost_total": float(sum(tr.cost.values()))}
        rec["stages"]["optimize"] = {"seconds": rec["optimize"]["seconds"], "peak_rss_mib": _peak_rss_mib()}
        if hasattr(fld, "cache_stats"):
            rec["cache_after_optimize"] = dict(fld.cache_stats)
    rec["versions"] = res.versions
    Path(args.record).write_text(json.dumps(rec, indent=2, default=float) + "\n")


_MAX_RSS = re.compile(r"Maximum resident set size \(kbytes\): (\d+)")
_WALL = re.compile(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)")


def _wall_seconds(text):
    parts = [float(p) for p in text.split(":")]
    return sum(p * 60**i for i, p in enumerate(reversed(parts)))


def run_child(scenario, access, cache_mib, optimize, max_iterations=None, time_limit=None, box=None):
    """One child under ``/usr/bin/time -v``: its record, plus ``peak_rss_mib`` (time's maximum
    resident set size), ``wall_s`` and the load before and after."""
    with tempfile.TemporaryDirectory(prefix="site_plan_") as tmp:
        record = Path(tmp) / "record.json"
        cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "benchmarks.site_plan", "--child", "--scenario",
               str(scenario), "--access", access, "--record", str(record)]  # fmt: skip
        if optimize:
            cmd.append("--optimize")
        if max_iterations is not None:
            cmd += ["--max-iterations", str(max_iterations)]
        if time_limit is not None:
            cmd += ["--time-limit", str(time_limit)]
        if box is not None:
            cmd += ["--box", *(repr(float(v)) for v in box)]
        env = dict(os.environ, FISHER_TILED_CACHE_BYTES=str(int(cache_mib * 2**20)))
        load0 = os.getloadavg()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=CHILD_TIMEOUT_S,
                              cwd=Path(__file__).resolve().parents[1])  # fmt: skip
        load1 = os.getloadavg()
        m = _MAX_RSS.search(proc.stderr)
        if proc.returncode != 0 or not record.is_file() or m is None:
            tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
            raise RuntimeError(f"site plan child ({access}) failed with exit {proc.returncode}:\n{tail}")
        rec = json.loads(record.read_text())
    rec["peak_rss_mib"] = int(m.group(1)) / 1024.0
    w = _WALL.search(proc.stderr)
    rec["wall_s"] = _wall_seconds(w.group(1)) if w else None
    rec["cache_budget_mib"] = cache_mib
    rec["load_before"], rec["load_after"] = list(load0), list(load1)
    return rec


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.site_plan", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=None, help="the site's YAML (python -m benchmarks.scale --work DIR writes "
                    "DIR/site.yaml)")  # fmt: skip
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_ITERATIONS} RRT* iterations, no optimization")
    ap.add_argument("--cache-mib", type=float, default=DEFAULT_CACHE_MIB, help="block cache budget (MiB)")
    ap.add_argument("--access", nargs="+", default=["blocks", "dense"], choices=["blocks", "dense"])
    ap.add_argument("--no-optimize", action="store_true", help="plan only")
    ap.add_argument("--max-iterations", type=int, default=None, help="RRT* iterations (default: the scenario's)")
    ap.add_argument("--time-limit", type=float, default=None, help="RRT* time limit, s (default: the scenario's)")
    ap.add_argument("--box", type=float, nargs=6, default=None, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                    help="plan in this box (field.lower/upper, m) instead of the scenario's")
    ap.add_argument("--name", default="site_plan", help="the record's file name (NAME.json, NAME_quick.json)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--record", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--optimize", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.scenario is None:
        ap.error("--scenario: give the site's YAML (python -m benchmarks.scale --work DIR writes DIR/site.yaml)")
    if args.child:
        args.access = args.access[0]
        return _child(args)
    if not args.cache_mib > 0:
        ap.error(f"--cache-mib: must be > 0, got {args.cache_mib}")
    iterations = QUICK_ITERATIONS if args.quick and args.max_iterations is None else args.max_iterations
    optimize = not (args.quick or args.no_optimize)
    out = {"scenario": str(Path(args.scenario).resolve()), "quick": bool(args.quick), "cores": os.cpu_count(),
           "cache_budget_mib": args.cache_mib, "box": args.box, "runs": {}}  # fmt: skip
    for access in args.access:
        rec = run_child(args.scenario, access, args.cache_mib, optimize, iterations, args.time_limit, args.box)
        out["runs"][access] = rec
        print(json.dumps({"access": access, "peak_rss_mib": round(rec["peak_rss_mib"], 1), "wall_s": rec["wall_s"],
                          "plan": {k: rec["plan"][k] for k in ("seconds", "solved", "path_length_m", "iterations")},
                          "optimize": rec.get("optimize", {}).get("seconds"), "load": rec["load_after"]}))  # fmt: skip
    if "blocks" in out["runs"] and "dense" in out["runs"]:
        b, d = out["runs"]["blocks"], out["runs"]["dense"]
        out["ratios_blocks_over_dense"] = {"peak_rss": b["peak_rss_mib"] / d["peak_rss_mib"],
                                           "plan_seconds": b["plan"]["seconds"] / d["plan"]["seconds"]}
    dest = Path(args.out)
    dest.mkdir(parents=True, exist_ok=True)
    path = dest / (f"{args.name}_quick.json" if args.quick else f"{args.name}.json")
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"-> {path}")
    return out


if __name__ == "__main__":
    main()
