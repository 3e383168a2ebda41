"""Occlusion in the field build (``field.occlusion``): its cost and its effect (issue 29, item 3).

For the room, two-walls and warehouse examples (``scenes/examples/*.yaml``, kernel
``position_trace``) and several voxel sizes, the field is built twice over the scenario's
planning box, without and with ``field.occlusion`` (each voxel counts only the landmarks
visible from its centre: Embree rays from the centre to every landmark in range). Reported:

- **cost**: build time of both, the rays cast by the visibility pass and its rays/s (the time
  inside :meth:`scenes.occlusion.Occlusion.segments_clear`, i.e. the ray casting and its
  array preparation);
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

    python -m benchmarks.occlusion_build --out benchmarks/results/occlusion_build.json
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


def build_timed(scenario, world):
    """``(field, seconds, rays, ray_seconds)`` of ``scenes.build_field``; rays counted on ``world.occlusion``."""
    from scenes import build_field

    occ = world.occlusion
    rays0, sec0 = occ.rays_cast, occ.ray_seconds
    t0 = time.perf_counter()
    f = build_field(scenario, world)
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
            row["voxels"] = int(f.n_voxels)
            log.info("%s %.2f m %s: build %.2f s, spearman %.3f%s", name, vs, key, sec, rho,
                     f", {rays / 1e6:.1f} M rays at {rays / max(ray_sec, 1e-9) / 1e6:.1f} M/s" if occlusion else "")
        d = row["occlusion"]["spearman"] - row["plain"]["spearman"]
        row["spearman_gain"] = d
        row["verdict"] = "helps" if d > MARGIN else ("hurts" if d < -MARGIN else "neutral")
        row["build_time_ratio"] = row["occlusion"]["build_s"] / row["plain"]["build_s"]
        out["voxel_sizes"][f"{vs:g}"] = row
    return out


def run(scenes=SCENES, voxel_sizes=VOXEL_SIZES, n_poses=300, seed=0):
    import os

    t0 = time.perf_counter()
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
    results["target_rays_per_s"] = 10e6
    results["wall_s"] = time.perf_counter() - t0
    return results


def report(results):
    lines = [f"rays/s of the visibility pass: {results['rays_per_s'] / 1e6:.1f} M (target 10 M)", ""]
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
    parser.add_argument("--voxel-sizes", nargs="*", type=float, default=None, help="m (default 0.25 0.5 1)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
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


if __name__ == "__main__":
    main()
