"""Scale benchmark (issue 17): a tiled trace field of a synthetic site, built on Dask.

The site: ``size`` x ``size`` x ``height`` m of box buildings on a street grid, ``landmarks``
points on their facades, 0.25 m voxels, trace kernel, float32, 5 m range. Measured:

- the build on a ``LocalCluster`` of 1 and of 2 worker processes (one numba thread each): wall
  time, per-block cost, peak memory (max RSS) per worker;
- bytes stored (the zarr chunks, compressed; unreached blocks not stored) vs a dense grid;
- metric queries (100,000 poses, trilinear) with a cold and a warm block cache, hit rates and the
  warm/cold ratio: spread over the site on random blocks whose bytes fit the cache (``fit``),
  uniform over the whole site (more blocks than the cache holds), and a path-like local batch;
- a plan across the site: RRT* along a street, from one side of the site to the other, on
  ``field.path`` (the dense sub-field over the street's planning box read from the store).

``python -m benchmarks.scale [--quick] [--out DIR]`` writes ``scale.json`` into ``--out``
(default ``benchmarks/results/scale``). ``--quick``: a 100 x 100 x 10 m site, 60,000 landmarks.
``--queries-only --store site.zarr [--cache-bytes B]``: only the queries, on an existing store
(their ``queries`` key of the JSON replaced).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

VOXEL = 0.25
MAX_RANGE = 5.0
BLOCK = 32


def site(size, height, n_landmarks, seed=0, street=12.0, lot=28.0):
    """Box buildings on a grid of lots (``lot`` m, ``street`` m streets), landmarks on the facades.

    Returns (boxes (B, 2, 3), landmarks (M, 3), normals (M, 3)).
    """
    rng = np.random.default_rng(seed)
    pitch = lot + street
    boxes = []
    for x0 in np.arange(street, size - lot + 1e-9, pitch):
        for y0 in np.arange(street, size - lot + 1e-9, pitch):
            h = rng.uniform(0.4, 1.0) * height
            boxes.append([[x0, y0, 0.0], [x0 + lot, y0 + lot, h]])
    boxes = np.array(boxes)
    # facades: 4 vertical faces per box, sampled by area
    faces = []
    for (lo, hi) in boxes:
        dx, dy, dz = hi - lo
        faces += [(lo, hi, 0, -1, dy * dz), (lo, hi, 0, +1, dy * dz), (lo, hi, 1, -1, dx * dz), (lo, hi, 1, +1, dx * dz)]
    area = np.array([f[4] for f in faces])
    pick = rng.choice(len(faces), size=n_landmarks, p=area / area.sum())
    pts = np.empty((n_landmarks, 3))
    nrm = np.zeros((n_landmarks, 3))
    for i, (lo, hi, axis, side, _) in enumerate(faces):
        sel = np.flatnonzero(pick == i)
        if sel.size == 0:
            continue
        p = rng.uniform(lo, hi, (sel.size, 3))
        p[:, axis] = lo[axis] if side < 0 else hi[axis]
        pts[sel] = p
        nrm[sel, axis] = side
    return boxes, pts, nrm


def _build(sc, lower, upper, store, n_workers):
    """Build the site's store for the scenario ``sc`` (the same inputs ``build-field`` uses: the
    scenario's visibility, sigma, ranges, normals and perturbation, so that planning on it with
    ``field.path`` finds the store it asks for) over the whole site ``lower``..``upper``."""
    import distributed

    from field import build_tiled
    from planner.api import world_and_field
    from scenes import field_max_range, field_normals, field_visibility

    world, _ = world_and_field(sc, need_field=False)
    cluster = distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None)  # fmt: skip
    client = distributed.Client(cluster)
    try:
        stats = {}
        t = build_tiled(world.landmarks, lower, upper, sc.field.voxel_size, field_visibility(sc), store,
                        kernel=sc.field_kernel, sigma=world.camera_sigma, min_range=sc.camera.min_range,
                        max_range=field_max_range(sc), dtype=np.float32, normals=field_normals(sc, world),
                        perturbation=sc.field.perturbation, block_voxels=BLOCK, client=client, progress=True,
                        overwrite=True, stats=stats)  # fmt: skip
    finally:
        client.close()
        cluster.close()
    blocks = max(stats["reached_blocks"], 1)
    return t, {
        "workers": n_workers, "seconds": stats["seconds"], "tasks": stats["tasks"], "blocks": stats["blocks"],
        "reached_blocks": stats["reached_blocks"], "stored_blocks": stats["stored_blocks"],
        "task_seconds_total": float(sum(stats["task_seconds"])),
        "seconds_per_reached_block": float(sum(stats["task_seconds"])) / blocks,
        "peak_rss_per_worker_mib": sorted(round(v / 2**20, 1) for v in stats["peak_rss_per_worker"].values()),
    }  # fmt: skip


def _timed(t, P, R):
    """Cold (empty cache) and warm (the same batch again) metric queries of ``P, R``: seconds and
    the cache's counters over each run."""
    t.clear_cache()
    rec = {}
    for run in ("cold", "warm"):
        before = t.cache_stats
        t0 = time.perf_counter()
        t.metric(P, R, interpolation="trilinear")
        rec[f"{run}_s"] = time.perf_counter() - t0
        after = t.cache_stats
        hits, misses = after["hits"] - before["hits"], after["misses"] - before["misses"]
        rec[f"{run}_hits"], rec[f"{run}_misses"] = hits, misses
        rec[f"{run}_hit_rate"] = hits / (hits + misses) if hits + misses else None
        rec[f"{run}_evictions"] = after["evictions"] - before["evictions"]
    n = P.shape[0]
    rec.update(poses=n, cold_us_per_pose=1e6 * rec["cold_s"] / n, warm_us_per_pose=1e6 * rec["warm_s"] / n,
               warm_over_cold=rec["cold_s"] / rec["warm_s"], cache=t.cache_stats)  # fmt: skip
    return rec


def _fitting_poses(t, n, rng, fill=0.9):
    """``n`` poses spread over the whole site but confined to stored blocks picked at random, as
    many as ``fill`` of the cache holds: each pose 2 voxels or more inside its block's faces, so it
    reads only its own block (the cache takes the blocks a pose reads with a one-voxel margin)."""
    stored = np.array(t.stored_blocks)
    k = min(len(stored), int(fill * t.cache_stats["capacity"]))
    pick = stored[rng.choice(len(stored), size=k, replace=False)]
    bv = np.array(t.block_voxels)
    which = pick[rng.integers(0, k, n)]
    lo = t.lower + (which * bv + 2) * t.voxel_size
    hi = t.lower + (np.minimum((which + 1) * bv, t.shape) - 2) * t.voxel_size
    return rng.uniform(lo, hi), k


def _queries(t, n=100_000, seed=1):
    """Metric queries (trilinear) on the tiled field ``t``, cold and warm, with the hit rates:

    - ``fit``: ``n`` poses spread over the site, confined to random stored blocks whose bytes fit
      the cache (90 % of its capacity): warm reads nothing;
    - the top-level keys: ``n`` poses uniform over the whole site (they read every stored block,
      more than the cache holds: it cannot hold them, warm is cold);
    - ``local``: 10,000 poses in one 20 x 20 x 8 m box (a path's poses).
    """
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=seed).as_matrix()
    for m in (10, 2000):  # load (or compile) the serial and parallel query kernels before timing
        t.metric(rng.uniform(t.lower, t.upper, (m, 3)), R[:m], interpolation="trilinear")
    F, k = _fitting_poses(t, n, rng)
    fit = dict(_timed(t, F, R), blocks=k)
    log_line("fit", fit)
    P = rng.uniform(t.lower, t.upper, (n, 3))
    out = _timed(t, P, R)
    log_line("spread", out)
    size = np.minimum([20.0, 20.0, 8.0], t.upper - t.lower)
    lo = np.minimum(t.lower + [10.0, 10.0, 0.0], t.upper - size)  # [10, 30] x [10, 30] x [0, 8] m on a site that big
    Q = rng.uniform(lo, lo + size, (10_000, 3))
    local = _timed(t, Q, R[:10_000])
    log_line("local", local)
    out.update(fit=fit, local=local, local_poses=10_000, local_cold_s=local["cold_s"], local_warm_s=local["warm_s"])
    return out


def log_line(name, rec):
    """One summary line of a query run: times, warm/cold ratio and hit rates."""
    rate = rec["warm_hit_rate"]
    print(f"{name}: {rec['poses']:,} poses, cold {rec['cold_s']:.3f} s, warm {rec['warm_s']:.3f} s "
          f"(warm {rec['warm_over_cold']:.1f}x faster), hit rate cold {rec['cold_hit_rate'] or 0:.3f} "
          f"warm {rate if rate is not None else float('nan'):.3f}, {rec['cache']['entries']} blocks resident "
          f"({rec['cache']['bytes'] / 2**20:.0f} of {rec['cache']['budget'] / 2**20:.0f} MiB)", flush=True)  # fmt: skip


def _write_scenario(boxes, pts, store, size, height, work, seed=0):
    """The site's scenario (mesh, landmarks and YAML written into ``work``): RRT* along the first
    street (y in [2, 10] m), x from 4 m to size - 4 m, on the tiled store ``store``."""
    import trimesh

    from planner.api import load

    mesh = trimesh.util.concatenate([trimesh.creation.box(bounds=b) for b in boxes])
    mesh.export(work / "site.obj")
    np.save(work / "landmarks.npy", pts)
    lower = [0.5, 1.0, 0.5]
    upper = [size - 0.5, 11.0, min(8.0, height)]
    yaml = f"""
name: scale_site
seed: {seed}
scene: {{mesh: site.obj}}
landmarks: {{source: file, file: landmarks.npy}}
camera: {{model: cone, half_fov_deg: 45.0, max_range: {MAX_RANGE}, min_range: 0.1, focal_length_px: 300.0}}
field: {{voxel_size: {VOXEL}, kernel: trace, max_range: {MAX_RANGE}, lower: {lower}, upper: {upper}, path: {store}}}
robot: {{shape: sphere, radius: 0.3, margin: 0.1}}
start: {{position: [4.0, 6.0, 2.0], yaw_deg: 0.0}}
goal: {{position: [{size - 4.0}, 6.0, 2.0], yaw_deg: 0.0}}
planner: {{name: rrtstar, space: xyz_yaw, time_limit: 30.0, max_iterations: 400, validity_resolution: 0.1}}
objective: {{information_weight: 1.0, metric: trace}}
"""
    (work / "site.yaml").write_text(yaml)
    return load(work / "site.yaml"), [lower, upper]


def _plan(scenario_path, planning_box):
    from planner import plan

    t0 = time.perf_counter()
    res = plan(scenario_path)
    return {"seconds": time.perf_counter() - t0, "solved": bool(res.solved), "path_length_m": float(res.path_length),
            "cost": float(res.cost), "planning_box": planning_box}  # fmt: skip


def _queries_only(args):
    """``--queries-only``: the query part on an existing store (``--store``), into the JSON of
    ``--out`` (its ``queries`` key replaced; the file created if missing)."""
    from field import open_tiled

    t = open_tiled(args.store, cache_bytes=args.cache_bytes)
    print(repr(t), flush=True)
    queries = _queries(t)
    queries["store"] = os.path.abspath(args.store)
    queries["load"] = os.getloadavg()
    dest = Path(args.out)
    dest.mkdir(parents=True, exist_ok=True)
    path = dest / ("scale_quick.json" if args.quick else "scale.json")
    out = json.loads(path.read_text()) if path.exists() else {"cores": os.cpu_count()}
    out["queries"] = queries
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"-> {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.scale", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="100 x 100 x 10 m, 60,000 landmarks")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "scale"))
    ap.add_argument("--work", default=None, help="folder for the stores (default: a temporary one)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--queries-only", action="store_true", help="only the queries, on the existing --store")
    ap.add_argument("--store", default=None, help="the store of --queries-only")
    ap.add_argument("--cache-bytes", type=float, default=None, help="the block cache's budget (default: the field's)")
    args = ap.parse_args(argv)
    if args.queries_only:
        if args.store is None:
            ap.error("--queries-only needs --store")
        return _queries_only(args)
    size, height, n = (100.0, 10.0, 60_000) if args.quick else (400.0, 20.0, 1_000_000)
    work = Path(args.work or tempfile.mkdtemp(prefix="fisher_scale_"))
    work.mkdir(parents=True, exist_ok=True)
    boxes, pts, _ = site(size, height, n)
    lower, upper = [0.0, 0.0, 0.0], [size, size, height]
    out = {"site": {"size_m": [size, size, height], "buildings": len(boxes), "landmarks": n, "voxel_m": VOXEL,
                    "kernel": "trace", "dtype": "float32", "max_range_m": MAX_RANGE, "block_voxels": BLOCK},
           "cores": os.cpu_count(), "builds": []}  # fmt: skip
    store = work / "site.zarr"
    sc, planning_box = _write_scenario(boxes, pts, store, size, height, work)
    t = None
    for w in args.workers:
        t, rec = _build(sc, lower, upper, store, w)
        out["builds"].append(rec)
        print(json.dumps(rec))
    out["voxels"] = t.n_voxels
    out["stored_bytes"] = t.stored_nbytes
    out["dense_bytes"] = t.dense_nbytes
    out["stored_fraction"] = t.stored_nbytes / t.dense_nbytes
    out["queries"] = _queries(t)
    print(json.dumps(out["queries"]))
    out["plan"] = _plan(work / "site.yaml", planning_box)
    print(json.dumps(out["plan"]))
    dest = Path(args.out)
    dest.mkdir(parents=True, exist_ok=True)
    name = "scale_quick.json" if args.quick else "scale.json"
    (dest / name).write_text(json.dumps(out, indent=2) + "\n")
    print(f"-> {dest / name}")
    if args.work is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
