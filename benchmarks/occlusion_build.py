"""Occlusion in the field build (``field.occlusion``): its cost and its effect (issue 29, item 3).

For the room, two-walls and warehouse examples (``scenes/examples/*.yaml``, kernel
``position_trace``) and several voxel sizes, the field is built twice over the scenario's
planning box, without and with ``field.occlusion`` (each voxel counts only the landmarks
visible from its centre: Embree rays from the centre to every landmark in range). Reported:

- **cost**: build time of both, the rays cast by the visibility pass and its rays/s (the time
  inside :meth:`scenes.occlusion.Occlusion.occluder`, i.e. the ray casting and its array
  preparation). The occluded build runs twice: with the 8-ray Embree packets the build uses
  (``occlusion``) and with the earlier per-ray ``embreex`` pass (``per_ray``: the same rays, the
  same answers, the same field), so the speed-up is measured under the same machine load
  (``load_average`` records it: the 2-core machine these numbers come from is shared);
- **effect**: at random collision-free poses (positions uniform in the planning box, the
  scenario's camera mounting with a uniform yaw, as :func:`benchmarks.metric_validity.sample_poses`),
  the Spearman rank correlation of the field's ``position_trace`` (trilinear) with the exact
  point cloud's, the scenario's camera model and range, with ray-cast occlusion
  (``world.occlusion.visible``) and the field's back-face normals. Also the mean relative
  error ``|field - exact| / mean(exact)``. The same poses for every voxel size and both builds.
  For scale, ``spearman_exact_without_vs_with_occlusion``: the exact point cloud without
  occlusion against the one with it (how much occlusion reorders the poses at all).

The verdict per scene and voxel size: ``helps`` when the occluded field's Spearman exceeds the
plain one's by more than :data:`MARGIN`, ``hurts`` when it falls short by more, else ``neutral``.

**Planning** (``--plan``, written to ``occlusion_build_planning.json``): the warehouse is planned
with the field built without and with occlusion, at :data:`PLAN_VOXEL_SIZES`, for
:data:`PLAN_SEEDS` (the scenario's planner and objective, ``position_trace``, a fixed
``max_iterations`` so both builds get the same search effort whatever the machine load; one world
for all runs). Each path is scored by the same yardsticks, neither of them the field: the exact
point cloud's ``position_trace`` with ray-cast occlusion along the path (sampled every
``planner.evaluation.evaluate.DEFAULT_SPACING`` m; min and mean per path) and the simulated
localizer along it (:func:`planner.evaluation.evaluate.evaluate_path`: failure rate, median and
90th percentile position error, pooled over the seeds). The verdict per voxel size: first the
localizer (pooled failure rate lower / higher by more than :data:`PLAN_FAILURE_MARGIN`), else
the exact information (the seeds' mean of the per-path mean, relative change beyond
:data:`PLAN_INFO_MARGIN`), else ``neutral``.

    python -m benchmarks.occlusion_build --out benchmarks/results/occlusion_build.json
    python -m benchmarks.occlusion_build --plan --out benchmarks/results/occlusion_build_planning.json
    python -m benchmarks.occlusion_build --quick --out /tmp/occ.json
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from dataclasses import replace

import numpy as np

from field.atomic import atomic_write

log = logging.getLogger("benchmarks.occlusion_build")

SCENES = ("room", "two_walls", "warehouse")
VOXEL_SIZES = (0.25, 0.5, 1.0)
QUICK = {"scenes": ("two_walls",), "voxel_sizes": (1.0,), "poses": 30}
#: Spearman differences within this are "neutral".
MARGIN = 0.01
METRIC = "position_trace"

#: The planning comparison (``--plan``): scene, voxel sizes (m), seeds and the search effort.
PLAN_SCENE = "warehouse"
PLAN_VOXEL_SIZES = (0.5, 1.0)
PLAN_SEEDS = (0, 1, 2, 3, 4)
PLAN_MAX_ITERATIONS = 1500
#: Safety net only: ``max_iterations`` ends the search long before (seconds).
PLAN_TIME_LIMIT = 120.0
PLAN_QUICK = {"voxel_sizes": (1.0,), "seeds": (0,), "max_iterations": 200}
#: Pooled localization failure rates within this are a tie (then the exact information decides).
PLAN_FAILURE_MARGIN = 0.01
#: Relative change of the exact information along the paths within this is ``neutral``.
PLAN_INFO_MARGIN = 0.05


def _scenario(name, voxel_size, occlusion):
    from benchmarks.planning import _scenario as example

    sc = example(name, METRIC)
    return replace(sc, field=replace(sc.field, voxel_size=float(voxel_size), occlusion=bool(occlusion)))


def exact_values(scenario, world, positions, rotations, occlusion=True):
    """The exact point cloud's ``position_trace`` with ray-cast occlusion (or without), camera model and range."""
    from field import PointCloudInformation
    from scenes import camera_visibility, field_normals

    mask = world.occlusion.visible(positions, world.landmarks) if occlusion else None
    cloud = PointCloudInformation(world.landmarks, sigma=world.camera_sigma, normals=field_normals(scenario, world),
                                  perturbation=scenario.field.perturbation)  # fmt: skip
    return cloud.metric(positions, rotations, camera_visibility(scenario), metric=METRIC,
                        min_range=scenario.camera.min_range, max_range=scenario.camera.max_range,
                        visible_mask=mask)  # fmt: skip


def build_timed(scenario, world, per_ray=False):
    """``(field, seconds, rays, ray_seconds)`` of ``scenes.build_field``; rays counted on ``world.occlusion``.
    ``per_ray``: with the per-ray ``embreex`` pass instead of the 8-ray packets (for the speed comparison)."""
    from scenes import build_field

    occ = world.occlusion
    saved = occ._packet_scene()
    if per_ray:
        occ._packets = None
    rays0, sec0 = occ.rays_cast, occ.ray_seconds
    t0 = time.perf_counter()
    try:
        f = build_field(scenario, world)
    finally:
        occ._packets = saved
    return f, time.perf_counter() - t0, occ.rays_cast - rays0, occ.ray_seconds - sec0


def run_scene(name, voxel_sizes, n_poses, seed):
    from benchmarks.metric_validity import sample_poses, spearman
    from scenes import build_world

    base = _scenario(name, voxel_sizes[0], False)
    world = build_world(base)
    rng = np.random.default_rng(np.random.SeedSequence([seed, SCENES.index(name) if name in SCENES else 99]))
    positions, rotations, _ = sample_poses(base, world, n_poses, rng, "yaw")
    exact = exact_values(base, world, positions, rotations)
    scale = float(np.mean(np.abs(exact)))
    # how much occlusion changes the exact ranking itself (the most a field could gain from it)
    rho_exact, _ = spearman(exact_values(base, world, positions, rotations, occlusion=False), exact)
    out = {"landmarks": int(len(world.landmarks)), "bounds": world.bounds.tolist(), "poses": int(n_poses),
           "cull_backfaces": bool(base.field.cull_backfaces), "max_range": base.field.max_range,
           "camera_max_range": base.camera.max_range,
           "spearman_exact_without_vs_with_occlusion": rho_exact, "voxel_sizes": {}}  # fmt: skip
    # compile the kernels once outside the timings
    build_timed(_scenario(name, 4.0, True), world)
    build_timed(_scenario(name, 4.0, True), world, per_ray=True)
    build_timed(_scenario(name, 4.0, False), world)
    for vs in voxel_sizes:
        row = {}
        for occlusion in (False, True):
            sc = _scenario(name, vs, occlusion)
            f, sec, rays, ray_sec = build_timed(sc, world)
            values = f.metric(positions, rotations, metric=METRIC, interpolation="trilinear", outside="clip")
            rho, n = spearman(values, exact)
            key = "occlusion" if occlusion else "plain"
            row[key] = {"build_s": sec, "spearman": rho, "pairs": n,
                        "mean_rel_error": float(np.mean(np.abs(values - exact)) / scale) if scale > 0 else None}
            if occlusion:
                row[key].update({"rays": int(rays), "ray_s": ray_sec,
                                 "rays_per_s": rays / ray_sec if ray_sec > 0 else None})  # fmt: skip
                g, sec1, rays1, ray_sec1 = build_timed(sc, world, per_ray=True)
                row["per_ray"] = {"build_s": sec1, "rays": int(rays1), "ray_s": ray_sec1,
                                  "rays_per_s": rays1 / ray_sec1 if ray_sec1 > 0 else None,
                                  "same_field": bool(np.array_equal(g.kernel_data, f.kernel_data))}  # fmt: skip
            row["voxels"] = int(f.n_voxels)
            log.info("%s %.2f m %s: build %.2f s, spearman %.3f%s", name, vs, key, sec, rho,
                     f", {rays / 1e6:.1f} M rays at {rays / max(ray_sec, 1e-9) / 1e6:.1f} M/s" if occlusion else "")
        d = row["occlusion"]["spearman"] - row["plain"]["spearman"]
        row["spearman_gain"] = d
        row["verdict"] = "helps" if d > MARGIN else ("hurts" if d < -MARGIN else "neutral")
        row["build_time_ratio"] = row["occlusion"]["build_s"] / row["plain"]["build_s"]
        out["voxel_sizes"][f"{vs:g}"] = row
    return out


def plan_one(scenario, world, fld, seed, max_iterations, time_limit=PLAN_TIME_LIMIT):
    """Plan ``scenario`` on the prebuilt ``world`` and field ``fld`` and score the path: the exact
    occluded point cloud's ``position_trace`` along it and the simulated localizer (a dict)."""
    from planner.api import options_from_scenario, problem_from_scenario
    from planner.evaluation.evaluate import DEFAULT_SPACING, evaluate_path
    from planner.sampling.core import plan_problem

    options = options_from_scenario(scenario, seed=int(seed), max_iterations=int(max_iterations),
                                    time_limit=float(time_limit))  # fmt: skip
    t0 = time.perf_counter()
    res = plan_problem(problem_from_scenario(scenario, world=world, field=fld), options)
    out = {"seed": int(seed), "solved": bool(res.solved), "exact": bool(res.exact), "iterations": int(res.iterations),
           "planning_s": time.perf_counter() - t0}  # fmt: skip
    if not res.solved or len(res.positions) < 2:
        return out
    ev = evaluate_path(scenario, world, res.positions, res.rotations, seed=int(seed), spacing=DEFAULT_SPACING)
    loc = ev.localization
    exact = exact_values(scenario, world, ev.positions, ev.rotations)
    out.update({
        "path_length": float(res.path_length), "field_information_min": float(res.information_min),
        "samples": int(len(ev.positions)), "exact_min": float(exact.min()), "exact_mean": float(exact.mean()),
        "loc_failures": int(np.sum(~loc.success)), "loc_median": float(loc.median_position_error),
        "loc_p90": float(loc.p90_position_error),
        "loc_errors": [float(e) if ok else None for e, ok in zip(loc.position_error, loc.success)],
    })  # fmt: skip
    return out


def _plan_summary(runs):
    """Pooled localizer numbers and the seeds' means of the exact information of the solved runs."""
    solved = [r for r in runs if "exact_mean" in r]
    errors = [e for r in solved for e in r["loc_errors"]]
    ok = np.array([e for e in errors if e is not None], dtype=float)
    n = len(errors)
    return {
        "solved": len(solved), "runs": len(runs),
        "exact_mean": float(np.mean([r["exact_mean"] for r in solved])) if solved else None,
        "exact_min": float(np.mean([r["exact_min"] for r in solved])) if solved else None,
        "path_length": float(np.mean([r["path_length"] for r in solved])) if solved else None,
        "loc_samples": n, "loc_failure_rate": (n - len(ok)) / n if n else None,
        "loc_median": float(np.median(ok)) if len(ok) else None,
        "loc_p90": float(np.percentile(ok, 90)) if len(ok) else None,
    }  # fmt: skip


def _plan_verdict(plain, occl):
    """``helps`` / ``hurts`` / ``neutral`` of the occluded build against the plain one (see the module doc)."""
    fp, fo = plain["loc_failure_rate"], occl["loc_failure_rate"]
    if fp is not None and fo is not None and abs(fo - fp) > PLAN_FAILURE_MARGIN:
        return "helps" if fo < fp else "hurts"
    ip, io = plain["exact_mean"], occl["exact_mean"]
    if ip is None or io is None or ip <= 0:
        return "neutral"
    gain = io / ip - 1.0
    return "helps" if gain > PLAN_INFO_MARGIN else ("hurts" if gain < -PLAN_INFO_MARGIN else "neutral")


def run_planning(name=PLAN_SCENE, voxel_sizes=PLAN_VOXEL_SIZES, seeds=PLAN_SEEDS,
                 max_iterations=PLAN_MAX_ITERATIONS):  # fmt: skip
    """The planning comparison (``--plan``): a results dict (see the module doc)."""
    import os

    from scenes import build_world

    t0 = time.perf_counter()
    base = _scenario(name, voxel_sizes[0], False)
    world = build_world(base)
    results = {
        "benchmark": "occlusion_build_planning", "metric": METRIC, "scene": name,
        "reference": "exact point cloud position_trace along the path (scenario camera model and range, ray-cast "
                     "occlusion, the field's back-face normals) and the simulated localizer (evaluate_path)",
        "settings": {"voxel_sizes": list(voxel_sizes), "seeds": list(seeds), "max_iterations": int(max_iterations),
                     "planner": base.planner.name, "information_weight": base.objective.information_weight,
                     "failure_margin": PLAN_FAILURE_MARGIN, "info_margin": PLAN_INFO_MARGIN, "cpus": os.cpu_count()},
        "landmarks": int(len(world.landmarks)), "voxel_sizes": {},
    }  # fmt: skip
    for vs in voxel_sizes:
        row = {}
        for occlusion in (False, True):
            sc = _scenario(name, vs, occlusion)
            f, sec, rays, _ = build_timed(sc, world)
            runs = [plan_one(sc, world, f, seed, max_iterations) for seed in seeds]
            key = "occlusion" if occlusion else "plain"
            row[key] = {"build_s": sec, "rays": int(rays), "runs": runs, "summary": _plan_summary(runs)}
            s = row[key]["summary"]
            log.info("%s %.2f m %s: %d/%d solved, exact mean %s, failures %s, median error %s", name, vs, key,
                     s["solved"], s["runs"], s["exact_mean"], s["loc_failure_rate"], s["loc_median"])
        row["verdict"] = _plan_verdict(row["plain"]["summary"], row["occlusion"]["summary"])
        out_runs = zip(row["plain"]["runs"], row["occlusion"]["runs"])
        row["paired_exact_mean_gain"] = [o["exact_mean"] / p["exact_mean"] - 1.0 for p, o in out_runs
                                         if "exact_mean" in p and "exact_mean" in o and p["exact_mean"] > 0]
        results["voxel_sizes"][f"{vs:g}"] = row
    results["wall_s"] = time.perf_counter() - t0
    return results


def report_planning(results):
    lines = [f"{results['scene']}: planning with fields built without / with occlusion "
             f"({len(results['settings']['seeds'])} seeds, max_iterations {results['settings']['max_iterations']})", "",
             "| voxel m | build | solved | exact mean | exact min | fail rate | median err m | p90 err m | verdict |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip

    def num(v, fmt):
        return "n/a" if v is None else format(v, fmt)

    for vs, row in results["voxel_sizes"].items():
        for key in ("plain", "occlusion"):
            s = row[key]["summary"]
            lines.append(f"| {vs} | {key} | {s['solved']}/{s['runs']} | {num(s['exact_mean'], '.4g')} | "
                         f"{num(s['exact_min'], '.4g')} | {num(s['loc_failure_rate'], '.3f')} | "
                         f"{num(s['loc_median'], '.3f')} | {num(s['loc_p90'], '.3f')} | "
                         f"{row['verdict'] if key == 'occlusion' else ''} |")  # fmt: skip
    return "\n".join(lines)


def run(scenes=SCENES, voxel_sizes=VOXEL_SIZES, n_poses=300, seed=0):
    import os

    t0 = time.perf_counter()
    load0 = list(os.getloadavg())
    results = {
        "benchmark": "occlusion_build",
        "metric": METRIC,
        "reference": "exact point cloud, scenario camera model and range, ray-cast occlusion "
                     "(world.occlusion.visible), the field's back-face normals",
        "settings": {"scenes": list(scenes), "voxel_sizes": list(voxel_sizes), "poses": n_poses, "seed": seed,
                     "margin": MARGIN, "cpus": os.cpu_count()},
        "scenes": {name: run_scene(name, tuple(voxel_sizes), n_poses, seed) for name in scenes},
    }  # fmt: skip
    rays = sum(r["voxel_sizes"][k]["occlusion"]["rays"] for r in results["scenes"].values() for k in r["voxel_sizes"])
    ray_s = sum(r["voxel_sizes"][k]["occlusion"]["ray_s"] for r in results["scenes"].values()
                for k in r["voxel_sizes"])  # fmt: skip
    results["rays_per_s"] = rays / ray_s if ray_s > 0 else None
    rays1 = sum(r["voxel_sizes"][k]["per_ray"]["rays"] for r in results["scenes"].values() for k in r["voxel_sizes"])
    ray_s1 = sum(r["voxel_sizes"][k]["per_ray"]["ray_s"] for r in results["scenes"].values()
                 for k in r["voxel_sizes"])  # fmt: skip
    results["rays_per_s_per_ray_pass"] = rays1 / ray_s1 if ray_s1 > 0 else None
    results["target_rays_per_s"] = 10e6
    results["load_average"] = {"start": load0, "end": list(os.getloadavg())}
    results["wall_s"] = time.perf_counter() - t0
    return results


def report(results):
    lines = [f"rays/s of the visibility pass: {results['rays_per_s'] / 1e6:.1f} M with ray packets, "
             f"{results['rays_per_s_per_ray_pass'] / 1e6:.1f} M ray by ray (target 10 M)", ""]
    for name, r in results["scenes"].items():
        lines.append(f"{name}: exact point cloud without vs with occlusion, Spearman "
                     f"{r['spearman_exact_without_vs_with_occlusion']:.3f}")
    lines += ["",
             "| scene | voxel m | voxels | build s plain | build s occl. | rays M | M rays/s | rho plain | "
             "rho occl. | verdict |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, r in results["scenes"].items():
        for vs, row in r["voxel_sizes"].items():
            p, o = row["plain"], row["occlusion"]
            lines.append(f"| {name} | {vs} | {row['voxels']} | {p['build_s']:.2f} | {o['build_s']:.2f} | "
                         f"{o['rays'] / 1e6:.1f} | {(o['rays_per_s'] or 0) / 1e6:.1f} | {p['spearman']:.3f} | "
                         f"{o['spearman']:.3f} | {row['verdict']} |")  # fmt: skip
    return "\n".join(lines)


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: two_walls, 1 m voxels, 30 poses")
    parser.add_argument("--out", default="benchmarks/results/occlusion_build.json", help="results JSON")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--poses", type=int, default=None, help="poses per scene (default 300)")
    parser.add_argument("--scenes", nargs="*", default=None, choices=SCENES)
    parser.add_argument("--voxel-sizes", nargs="*", type=float, default=None,
                        help="m (default 0.25 0.5 1; --plan: 0.5 1)")
    parser.add_argument("--plan", action="store_true",
                        help="the planning comparison on the warehouse (default --out "
                             "benchmarks/results/occlusion_build_planning.json)")
    parser.add_argument("--seeds", type=int, default=None, help="--plan: seeds 0..N-1 (default 5)")
    parser.add_argument("--max-iterations", type=int, default=None, help="--plan: planner iterations (default 1500)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.plan:
        return _main_planning(parser, args)
    d = QUICK if args.quick else {"scenes": SCENES, "voxel_sizes": VOXEL_SIZES, "poses": 300}
    scenes = tuple(args.scenes) if args.scenes else d["scenes"]
    sizes = tuple(args.voxel_sizes) if args.voxel_sizes else d["voxel_sizes"]
    poses = args.poses if args.poses is not None else d["poses"]
    if poses < 3:
        parser.error(f"--poses: must be >= 3, got {poses}")
    bad = [v for v in sizes if not (v > 0 and math.isfinite(v))]
    if bad:
        parser.error(f"--voxel-sizes: must be > 0, got {bad}")
    results = run(scenes, sizes, poses, args.seed)
    results["settings"]["quick"] = bool(args.quick)
    atomic_write(args.out, json.dumps(_json_safe(results), indent=1, allow_nan=False) + "\n")
    print(report(results))
    print(f"wrote {args.out} ({results['wall_s']:.1f} s)")
    return results


def _main_planning(parser, args):
    d = PLAN_QUICK if args.quick else {"voxel_sizes": PLAN_VOXEL_SIZES, "seeds": PLAN_SEEDS,
                                       "max_iterations": PLAN_MAX_ITERATIONS}  # fmt: skip
    sizes = tuple(args.voxel_sizes) if args.voxel_sizes else d["voxel_sizes"]
    bad = [v for v in sizes if not (v > 0 and math.isfinite(v))]
    if bad:
        parser.error(f"--voxel-sizes: must be > 0, got {bad}")
    if args.seeds is not None and args.seeds < 1:
        parser.error(f"--seeds: must be >= 1, got {args.seeds}")
    if args.max_iterations is not None and args.max_iterations < 1:
        parser.error(f"--max-iterations: must be >= 1, got {args.max_iterations}")
    seeds = tuple(range(args.seeds)) if args.seeds is not None else d["seeds"]
    iters = args.max_iterations if args.max_iterations is not None else d["max_iterations"]
    out = args.out if args.out != parser.get_default("out") else "benchmarks/results/occlusion_build_planning.json"
    results = run_planning(PLAN_SCENE, sizes, seeds, iters)
    results["settings"]["quick"] = bool(args.quick)
    atomic_write(out, json.dumps(_json_safe(results), indent=1, allow_nan=False) + "\n")
    print(report_planning(results))
    print(f"wrote {out} ({results['wall_s']:.1f} s)")
    return results


if __name__ == "__main__":
    main()
