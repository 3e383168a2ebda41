# reason: one benchmark: the Table I sweep, the timing harness, the accuracy checks, the table and the plot of one comparison
"""Field vs point cloud: build, query, memory and update costs (issue 3).

Reproduces the paper's Table I setting (Zhang & Scaramuzza, ICRA 2019) and measures, in one
run and on one machine, the Fisher information field against the exact point-cloud sum:

- Table I: a 5 m x 5 m x 3 m room, 5,000 landmarks on its 4 side walls (area-weighted), 0.1 m
  voxels over the whole room (75,000 voxels), 500,000 random poses (uniform positions,
  uniformly random rotations), both kernels (``trace``, ``info``), quadratic visibility
  ``from_fov(pi/4, 0.9, 0.9)``. Field build, field query (nearest / trilinear), point-cloud
  query on a subset of the poses (smooth model and exact cone), memory, ratios.
- single-pose latency from Python (what an OMPL state-cost callback pays);
- incremental ``add_landmarks`` of 100 landmarks vs a rebuild (also with ``max_range``);
- sweeps over the number of landmarks and the number of voxels (log-log plot + JSON);
- the reference C++ implementation's benchmark setting (points and voxels in [-1, 1]^3,
  25 landmarks), number for number against its published figures;
- a consistency guard: field == point cloud with the same smooth model at voxel centers;
- PASS / MISS against the issue's targets.

Run::

    .venv/bin/python benchmarks/field_vs_pointcloud.py \
        --out benchmarks/results/field_vs_pointcloud.json --plot benchmarks/results/field_vs_pointcloud.png
    .venv/bin/python benchmarks/field_vs_pointcloud.py --quick      # < 30 s, small sizes (tests)

Every timing is best-of-k (``--repeats``, default 3): the JSON keeps min, median and all
repeats; rates are computed from the min. Timings go through the public Python API
(validation of the poses included), after a JIT warm-up.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import platform
import statistics
import sys
import time

import numpy as np

# Importable as ``benchmarks.field_vs_pointcloud`` and runnable as a script from the repo root.
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)

import numba  # noqa: E402

from field import (  # noqa: E402
    ConeVisibility,
    InformationField,
    PointCloudInformation,
    QuadraticVisibility,
)
from field import kernels as _kernels  # noqa: E402  (warm-up of the voxel-order sort only)
from field.atomic import atomic_path, atomic_write  # noqa: E402
from field.rotations import quat_wxyz_to_matrix  # noqa: E402
from field.tolerances import FIELD_VS_POINTCLOUD_RTOL  # noqa: E402

__all__ = ["run_benchmark", "main", "SETTINGS_FULL", "SETTINGS_QUICK", "TARGETS", "REFERENCE_CPP"]

SCHEMA_VERSION = 1

#: Full run: the paper's Table I setting and the sweeps.
SETTINGS_FULL = {
    "mode": "full",
    "seed": 20190520,
    "room_lower": [0.0, 0.0, 0.0],
    "room_upper": [5.0, 5.0, 3.0],
    "n_landmarks": 5000,
    "voxel_size": 0.1,
    "n_poses": 500_000,
    "sigma": 0.01,  # rad; does not change any timing
    "half_fov": math.pi / 4,
    "boundary_value": 0.9,
    "boundary_to_center_ratio": 0.9,
    "pc_poses_trace": 20_000,  # point-cloud subset (trace metric, smooth and cone)
    "pc_poses_info": 5_000,  # point-cloud subset (full matrix + logdet)
    "repeats": 3,
    "single_calls": 1000,  # single-pose calls per block
    "single_blocks": 15,
    "single_pc_calls": 100,
    "add_batch": 100,
    "max_range": 2.0,  # m, for the max_range variant of add_landmarks
    "consistency_poses": 256,
    "sweep_landmarks": [1000, 3000, 10_000, 30_000, 100_000],
    "sweep_voxel_sizes": [0.4, 0.2, 0.1, 0.05],
    "sweep_query_poses": 500_000,
    # A sweep build whose landmark-voxel pairs exceed the cap is timed on a sub-box of the
    # room's voxels (whole x-slabs) and scaled linearly to the whole room (the build is a loop
    # over voxels, each independent and of the same cost without max_range).
    "trace_pairs_cap": 1.5e9,
    "info_pairs_cap": 4e7,
    # Sweep point-cloud subsets: about this many landmark-pose pairs per measurement.
    "pc_pairs_trace": 1e8,
    "pc_pairs_info": 2e7,
    "pc_max_poses": 20_000,
    # A sweep field too big to build in full is replaced, for *query* timing only, by a field
    # of the same grid built from this many landmarks (query cost does not depend on them).
    "query_field_landmarks": 25,
    "reference_landmarks": 25,
    "reference_grid": 42,  # voxels per axis over [-1, 1]^3: 74,088 (Table I: 75,000)
    "reference_poses": 500_000,
}

#: Quick run (tests): same code paths, small sizes.
SETTINGS_QUICK = dict(
    SETTINGS_FULL,
    mode="quick",
    n_landmarks=500,
    voxel_size=0.25,
    n_poses=20_000,
    pc_poses_trace=2048,
    pc_poses_info=1024,
    single_calls=200,
    single_blocks=5,
    single_pc_calls=20,
    consistency_poses=64,
    sweep_landmarks=[100, 300, 1000],
    sweep_voxel_sizes=[0.5, 0.25],
    sweep_query_poses=20_000,
    pc_pairs_trace=2e6,
    pc_pairs_info=1e6,
    pc_max_poses=4096,
    reference_grid=16,
    reference_poses=20_000,
)

#: The reference C++ implementation on this machine type, single-threaded -O3, 75,000 voxels
#: x 25 landmarks, 500,000 poses (figures given in issue 3). Ranges are (low, high).
REFERENCE_CPP = {
    "n_voxels": 75_000,
    "n_landmarks": 25,
    "n_poses": 500_000,
    "trace_build_s": 0.18,
    "info_build_s": 1.14,
    "trace_query_nearest_s": [0.017, 0.037],
    "info_query_trilinear_s": [0.33, 0.57],
    "direct_query_s": [1.1, 1.3],
    "memory_trace_bytes": 7.4e6,
    "memory_info_bytes": 268e6,
}

#: Targets of issue 3 (Table I setting): name -> (unit, op, threshold).
TARGETS = {
    "trace_build_s": ("s", "<=", 1.0),
    "info_build_s": ("s", "<=", 10.0),
    "trace_query_nearest_poses_per_s": ("poses/s", ">=", 40e6),
    "info_logdet_trilinear_poses_per_s": ("poses/s", ">=", 3e6),
    "single_pose_trace_us": ("us", "<=", 5.0),
    "single_pose_info_logdet_us": ("us", "<=", 15.0),
    "speedup_trace_field_vs_pc_cone": ("x", ">=", 500.0),
    "speedup_growth_loglog_slope_min": ("", ">=", 0.8),
    "speedup_growth_loglog_slope_max": ("", "<=", 1.2),
    "memory_trace_MB": ("MB", "<=", 6.1),
    "memory_info_MB": ("MB", "<=", 127.0),
}


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------


def best_of(fn, repeats, setup=None):
    """Time ``fn()`` (or ``fn(setup())``, setup untimed) ``repeats`` times.

    Returns ``(timing, result)``: timing has ``min_s``, ``median_s``, ``times_s``.
    """
    times = []
    result = None
    for _ in range(max(1, int(repeats))):
        arg = setup() if setup is not None else None
        t0 = time.perf_counter()
        result = fn(arg) if setup is not None else fn()
        times.append(time.perf_counter() - t0)
    return {"min_s": min(times), "median_s": statistics.median(times), "times_s": times}, result


def wall_landmarks(rng, n, lower, upper):
    """``n`` landmarks uniform on the 4 side walls of the box, walls chosen by area."""
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    ext = hi - lo
    areas = np.array([ext[1], ext[1], ext[0], ext[0]]) * ext[2]  # x=lo, x=hi, y=lo, y=hi
    wall = rng.choice(4, size=n, p=areas / areas.sum())
    s = rng.uniform(0.0, 1.0, n)
    h = rng.uniform(lo[2], hi[2], n)
    pts = np.empty((n, 3))
    on_x = wall < 2  # walls x = const: s runs along y
    pts[:, 0] = np.where(on_x, np.where(wall == 0, lo[0], hi[0]), lo[0] + s * ext[0])
    pts[:, 1] = np.where(on_x, lo[1] + s * ext[1], np.where(wall == 2, lo[1], hi[1]))
    pts[:, 2] = h
    return pts


def random_rotations(rng, n):
    """``n`` uniformly random rotation matrices (normalized 4D Gaussian quaternions)."""
    return quat_wxyz_to_matrix(rng.normal(size=(n, 4)))


def random_poses(rng, n, lower, upper):
    return rng.uniform(lower, upper, (n, 3)), random_rotations(rng, n)


def sub_box(lower, shape, voxel_size, v_target):
    """Upper corner of a sub-box of the grid with about ``v_target`` voxels (x slowest)."""
    nx, ny, nz = shape
    v_target = max(1, int(v_target))
    if v_target >= ny * nz:
        counts = (max(1, min(nx, v_target // (ny * nz))), ny, nz)
    elif v_target >= nz:
        counts = (1, v_target // nz, nz)
    else:
        counts = (1, 1, v_target)
    return np.asarray(lower, dtype=np.float64) + np.array(counts) * voxel_size


def grid_shape(lower, upper, voxel_size):
    ext = (np.asarray(upper, dtype=np.float64) - np.asarray(lower, dtype=np.float64)) / voxel_size
    return tuple(int(s) for s in np.maximum(np.ceil(ext - 1e-9), 1))


def machine_info():
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel region run yet
        layer = None
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_model": cpu,
        "cpu_count": os.cpu_count(),
        "affinity_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "numba_num_threads": numba.get_num_threads(),
        "numba_threading_layer": layer,
        "loadavg_1_5_15": load,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
    }


def _rate(n, timing):
    return n / timing["min_s"]


def _visibility(cfg):
    return QuadraticVisibility.from_fov(
        half_fov=cfg["half_fov"], boundary_value=cfg["boundary_value"],
        boundary_to_center_ratio=cfg["boundary_to_center_ratio"],
    )  # fmt: skip


# ----------------------------------------------------------------------------------------------
# parts of the benchmark
# ----------------------------------------------------------------------------------------------


def warmup(vis, sigma):
    """Compile (or load from numba's cache) every kernel the benchmark times."""
    rng = np.random.default_rng(0)
    lm = rng.uniform((0, 0, 0), (2, 2, 2), (20, 3))
    cone = ConeVisibility(half_fov=math.pi / 4)
    pc = PointCloudInformation(lm, sigma=sigma)
    for kernel in ("trace", "info"):
        f = InformationField.build(lm, (0, 0, 0), (2, 2, 2), 0.5, vis, kernel=kernel, sigma=sigma)
        f.add_landmarks(lm[:2])
        for n in (1, 8, 2048):  # serial twin (single pose, small batch) and parallel kernel
            t, R = random_poses(rng, n, (0, 0, 0), (2, 2, 2))
            if n == 1:
                t, R = t[0], R[0]
            for interp in ("nearest", "trilinear"):
                f.metric(t, R, metric="trace", interpolation=interp)
                if kernel == "info":
                    f.metric(t, R, metric="logdet", interpolation=interp)
                    f.information(t, R, interpolation=interp)
            if kernel == "trace":
                pc.metric(t, R, vis, metric="trace")
                pc.metric(t, R, cone, metric="trace")
                pc.metric(t, R, vis, metric="logdet")
                pc.information(t, R, vis)
    t, R = random_poses(rng, 64, (0, 0, 0), (2, 2, 2))
    _kernels.voxel_order(t, np.zeros(3), 0.5, np.array([4, 4, 4], dtype=np.int64))


def consistency_check(trace_field, info_field, landmarks, positions, rotations, vis, sigma, n):
    """Field vs the same smooth model on the point cloud at voxel centers (must agree to rounding).

    Uses the benchmark's own poses: the first ``n`` positions snapped to their voxel centers,
    with their rotations.
    """
    f = trace_field
    idx = np.floor((positions[:n] - f.lower) / f.voxel_size).astype(np.int64)
    idx = np.clip(idx, 0, np.array(f.shape) - 1)
    centers = f.lower + (idx + 0.5) * f.voxel_size
    R = rotations[:n]
    pc = PointCloudInformation(landmarks, sigma=sigma)
    pt = pc.metric(centers, R, vis, metric="trace")
    scale_t = float(np.max(np.abs(pt)))
    out = {"n_poses": int(n), "rtol": FIELD_VS_POINTCLOUD_RTOL}
    for interp in ("nearest", "trilinear"):
        ft = trace_field.metric(centers, R, metric="trace", interpolation=interp)
        out[f"trace_{interp}_max_rel_err"] = float(np.max(np.abs(ft - pt)) / scale_t)
    pi = pc.information(centers, R, vis)
    scale_i = np.max(np.abs(pi), axis=(1, 2))
    for interp in ("nearest", "trilinear"):
        fi = info_field.information(centers, R, interpolation=interp)
        out[f"info_{interp}_max_rel_err"] = float(np.max(np.max(np.abs(fi - pi), axis=(1, 2)) / scale_i))
    pl = pc.metric(centers, R, vis, metric="logdet")
    fl = info_field.metric(centers, R, metric="logdet", interpolation="trilinear")
    finite = np.isfinite(pl) & np.isfinite(fl)
    out["logdet_n_finite"] = int(finite.sum())
    out["logdet_same_finiteness"] = bool(np.array_equal(np.isfinite(pl), np.isfinite(fl)))
    out["logdet_max_abs_err"] = float(np.max(np.abs(fl[finite] - pl[finite]))) if finite.any() else 0.0
    errs = [v for k, v in out.items() if k.endswith("_max_rel_err")]
    out["ok"] = bool(max(errs) <= FIELD_VS_POINTCLOUD_RTOL and out["logdet_same_finiteness"]
                     and out["logdet_max_abs_err"] <= 1e-6)  # fmt: skip
    return out


def single_pose_latency(fn, poses, calls, blocks):
    """Median / min over ``blocks`` of the mean time of ``calls`` single-pose calls (us)."""
    n = len(poses)
    per_call = []
    for b in range(blocks):
        t0 = time.perf_counter()
        for i in range(calls):
            p, R = poses[(b * calls + i) % n]
            fn(p, R)
        per_call.append((time.perf_counter() - t0) / calls * 1e6)
    return {"median_us": statistics.median(per_call), "min_us": min(per_call), "calls_per_block": calls,
            "blocks": blocks}  # fmt: skip


def bench_table1(cfg, vis, rng, log):
    """The Table I setting: build, query, point cloud, memory, single pose, consistency."""
    lo, hi = np.array(cfg["room_lower"]), np.array(cfg["room_upper"])
    M, vs, N, sigma, k = cfg["n_landmarks"], cfg["voxel_size"], cfg["n_poses"], cfg["sigma"], cfg["repeats"]
    landmarks = wall_landmarks(rng, M, lo, hi)
    positions, rotations = random_poses(rng, N, lo, hi)
    res = {"n_landmarks": M, "n_poses": N}

    def build(kernel):
        return lambda: InformationField.build(landmarks, lo, hi, vs, vis, kernel=kernel, sigma=sigma)

    log(f"[table1] building trace field ({M} landmarks, voxel {vs} m) x{k}")
    tb, ftrace = best_of(build("trace"), k)
    log(f"[table1] building info field x{k} (the slow one)")
    ib, finfo = best_of(build("info"), k)
    V = ftrace.n_voxels
    res.update(n_voxels=V, shape=list(ftrace.shape))
    res["build"] = {
        "trace": dict(tb, pairs_per_s=V * M / tb["min_s"]),
        "info": dict(ib, pairs_per_s=V * M / ib["min_s"]),
    }

    log(f"[table1] field queries ({N} poses) x{k}")
    q = {}
    cases = [
        ("trace_nearest", ftrace, "trace", "nearest"),
        ("trace_trilinear", ftrace, "trace", "trilinear"),
        ("info_logdet_nearest", finfo, "logdet", "nearest"),
        ("info_logdet_trilinear", finfo, "logdet", "trilinear"),
    ]
    values = {}
    for name, f, metric, interp in cases:
        f.metric(positions[:4096], rotations[:4096], metric=metric, interpolation=interp)
        t, values[name] = best_of(lambda f=f, m=metric, i=interp: f.metric(positions, rotations, metric=m, interpolation=i), k)
        q[name] = dict(t, poses_per_s=_rate(N, t))
    for interp in ("nearest", "trilinear"):
        t, _ = best_of(lambda i=interp: finfo.information(positions, rotations, interpolation=i), k)
        q[f"info_matrix_{interp}"] = dict(t, poses_per_s=_rate(N, t))
    res["field_query"] = q

    log(f"[table1] point-cloud queries on a subset x{k}")
    pc = PointCloudInformation(landmarks, sigma=sigma)
    cone = ConeVisibility(half_fov=cfg["half_fov"])
    nt, ni = cfg["pc_poses_trace"], cfg["pc_poses_info"]
    pcq = {}
    t, pc_cone_vals = best_of(lambda: pc.metric(positions[:nt], rotations[:nt], cone, metric="trace"), k)
    pcq["trace_cone"] = dict(t, n_poses=nt, poses_per_s=_rate(nt, t), pairs_per_s=_rate(nt * M, t))
    t, pc_smooth_vals = best_of(lambda: pc.metric(positions[:nt], rotations[:nt], vis, metric="trace"), k)
    pcq["trace_smooth"] = dict(t, n_poses=nt, poses_per_s=_rate(nt, t), pairs_per_s=_rate(nt * M, t))
    t, _ = best_of(lambda: pc.metric(positions[:ni], rotations[:ni], vis, metric="logdet"), k)
    pcq["info_logdet_smooth"] = dict(t, n_poses=ni, poses_per_s=_rate(ni, t), pairs_per_s=_rate(ni * M, t))
    t, _ = best_of(lambda: pc.metric(positions[:ni], rotations[:ni], cone, metric="logdet"), k)
    pcq["info_logdet_cone"] = dict(t, n_poses=ni, poses_per_s=_rate(ni, t), pairs_per_s=_rate(ni * M, t))
    res["pointcloud_query"] = pcq
    res["pointcloud_note"] = (f"point cloud timed on the first {nt} (trace) / {ni} (logdet) of the {N} poses; "
                              "rates are per pose and the 500k-pose time is extrapolated linearly")  # fmt: skip
    res["pointcloud_query_500k_extrapolated_s"] = {name: N / v["poses_per_s"] for name, v in pcq.items()}

    fq, pq = res["field_query"], pcq
    res["speedup_field_vs_pointcloud"] = {
        "trace_nearest_vs_cone": fq["trace_nearest"]["poses_per_s"] / pq["trace_cone"]["poses_per_s"],
        "trace_trilinear_vs_cone": fq["trace_trilinear"]["poses_per_s"] / pq["trace_cone"]["poses_per_s"],
        "trace_nearest_vs_smooth": fq["trace_nearest"]["poses_per_s"] / pq["trace_smooth"]["poses_per_s"],
        "info_logdet_trilinear_vs_smooth": fq["info_logdet_trilinear"]["poses_per_s"] / pq["info_logdet_smooth"]["poses_per_s"],
        "info_logdet_trilinear_vs_cone": fq["info_logdet_trilinear"]["poses_per_s"] / pq["info_logdet_cone"]["poses_per_s"],
    }  # fmt: skip

    lm_bytes = int(landmarks.nbytes)
    res["memory"] = {
        "trace_field_bytes": ftrace.nbytes,
        "info_field_bytes": finfo.nbytes,
        "trace_numbers_per_voxel": ftrace.numbers_per_voxel,
        "info_numbers_per_voxel": finfo.numbers_per_voxel,
        "landmarks_bytes": lm_bytes,
        "trace_field_over_pointcloud": ftrace.nbytes / lm_bytes,
        "info_field_over_pointcloud": finfo.nbytes / lm_bytes,
        "trace_field_float32_bytes": ftrace.nbytes // 2,
        "info_field_float32_bytes": finfo.nbytes // 2,
    }

    # The smooth model against the exact cone on the same poses: how well the field ranks.
    try:
        from scipy.stats import spearmanr

        fvals = ftrace.metric(positions[:nt], rotations[:nt], metric="trace", interpolation="trilinear")
        res["model_vs_exact"] = {
            "spearman_field_trilinear_vs_pc_cone": float(spearmanr(fvals, pc_cone_vals).statistic),
            "spearman_pc_smooth_vs_pc_cone": float(spearmanr(pc_smooth_vals, pc_cone_vals).statistic),
            "n_poses": nt,
        }
    except ImportError:  # pragma: no cover
        pass

    log("[table1] single-pose latency")
    sp = [(positions[i].copy(), rotations[i].copy()) for i in range(1000)]
    res["single_pose"] = {
        "trace_nearest": single_pose_latency(lambda p, R: ftrace.metric(p, R), sp, cfg["single_calls"], cfg["single_blocks"]),
        "trace_trilinear": single_pose_latency(lambda p, R: ftrace.metric(p, R, interpolation="trilinear"), sp,
                                               cfg["single_calls"], cfg["single_blocks"]),
        "info_logdet_nearest": single_pose_latency(lambda p, R: finfo.metric(p, R, metric="logdet"), sp,
                                                   cfg["single_calls"], cfg["single_blocks"]),
        "info_logdet_trilinear": single_pose_latency(
            lambda p, R: finfo.metric(p, R, metric="logdet", interpolation="trilinear"), sp,
            cfg["single_calls"], cfg["single_blocks"]),
        "pointcloud_trace_cone": single_pose_latency(lambda p, R: pc.metric(p, R, cone, metric="trace"), sp,
                                                     cfg["single_pc_calls"], cfg["single_blocks"]),
    }  # fmt: skip

    log("[table1] consistency guard (field vs point cloud, same smooth model, voxel centers)")
    res["consistency"] = consistency_check(ftrace, finfo, landmarks, positions, rotations, vis, sigma,
                                           cfg["consistency_poses"])  # fmt: skip
    return res, landmarks, ftrace, finfo, positions, rotations


def bench_incremental(cfg, vis, rng, landmarks, ftrace, finfo, table1):
    """``add_landmarks`` of a batch into the Table I fields vs a rebuild; also with max_range."""
    lo, hi = np.array(cfg["room_lower"]), np.array(cfg["room_upper"])
    vs, sigma, k, B = cfg["voxel_size"], cfg["sigma"], cfg["repeats"], cfg["add_batch"]
    batch = wall_landmarks(rng, B, lo, hi)
    out = {"batch": B, "max_range_m": cfg["max_range"]}
    for name, f in (("trace", ftrace), ("info", finfo)):
        t, added = best_of(lambda g: g.add_landmarks(batch) or g, k, setup=lambda f=f: copy.deepcopy(f))
        rebuild = table1["build"][name]["min_s"]
        out[name] = dict(t, rebuild_s=rebuild, rebuild_over_add=rebuild / t["min_s"],
                         expected_ratio_if_proportional=landmarks.shape[0] / B)  # fmt: skip
        if name == "trace":  # exactness of the update against a rebuild (cheap for trace only)
            ref = InformationField.build(np.concatenate([landmarks, batch]), lo, hi, vs, vis, kernel="trace", sigma=sigma)
            d = np.max(np.abs(added.kernel_data - ref.kernel_data)) / np.max(np.abs(ref.kernel_data))
            out[name]["max_rel_diff_vs_rebuild"] = float(d)
    # max_range fields: the build supports max_range; is the update cost proportional?
    rmax = cfg["max_range"]
    for name in ("trace", "info"):
        tb, fr = best_of(lambda n=name: InformationField.build(landmarks, lo, hi, vs, vis, kernel=n, sigma=sigma,
                                                               max_range=rmax), k)  # fmt: skip
        t, _ = best_of(lambda g: g.add_landmarks(batch), k, setup=lambda fr=fr: copy.deepcopy(fr))
        centers = fr.voxel_centers
        d2 = ((centers[:, None, :] - batch[None, :8, :]) ** 2).sum(-1)  # sample: fraction of pairs in range
        frac = float(np.mean(d2 <= rmax * rmax))
        out[f"{name}_max_range"] = dict(
            t, build_min_s=tb["min_s"], build_median_s=tb["median_s"], rebuild_over_add=tb["min_s"] / t["min_s"],
            add_over_add_without_max_range=t["min_s"] / out[name]["min_s"],
            fraction_of_voxel_landmark_pairs_in_range=frac,
        )  # fmt: skip
    return out


def _time_build(landmarks, lower, shape, vs, vis, kernel, sigma, k, cap):
    """Build timing over the whole grid, or over a sub-box scaled to it when over ``cap`` pairs."""
    M = landmarks.shape[0]
    V = int(np.prod(shape))
    upper_full = np.asarray(lower) + np.array(shape) * vs
    if V * M <= cap:
        t, f = best_of(lambda: InformationField.build(landmarks, lower, upper_full, vs, vis, kernel=kernel, sigma=sigma), k)
        return dict(t, n_voxels=V, timed_voxels=V, scaled=False, full_build_s=t["min_s"]), f
    up = sub_box(lower, shape, vs, cap / M)
    t, f = best_of(lambda: InformationField.build(landmarks, lower, up, vs, vis, kernel=kernel, sigma=sigma), k)
    Vs = f.n_voxels
    scale = V / Vs
    return dict(t, n_voxels=V, timed_voxels=Vs, scaled=True, full_build_s=t["min_s"] * scale,
                full_build_median_s=t["median_s"] * scale), None  # fmt: skip


def _query_field(f, landmarks, lower, shape, vs, vis, kernel, sigma, n_lm):
    if f is not None:
        return f, landmarks.shape[0]
    upper = np.asarray(lower) + np.array(shape) * vs
    return InformationField.build(landmarks[:n_lm], lower, upper, vs, vis, kernel=kernel, sigma=sigma), n_lm


def bench_sweeps(cfg, vis, rng, log, table1):
    lo, hi = np.array(cfg["room_lower"]), np.array(cfg["room_upper"])
    sigma, k = cfg["sigma"], cfg["repeats"]
    Nq = cfg["sweep_query_poses"]
    positions, rotations = random_poses(rng, Nq, lo, hi)
    cone = ConeVisibility(half_fov=cfg["half_fov"])
    min_pc = _kernels.PARALLEL_MIN_BATCH * 2  # keep the point cloud on its parallel kernel

    def pc_poses(budget, M):
        return int(np.clip(budget / M, min_pc, cfg["pc_max_poses"]))

    # --- number of landmarks (Table I grid) ---
    vs = cfg["voxel_size"]
    shape = grid_shape(lo, hi, vs)
    rows = []
    for M in cfg["sweep_landmarks"]:
        log(f"[sweep] landmarks M={M}")
        lm = wall_landmarks(np.random.default_rng([cfg["seed"], M]), M, lo, hi)
        row = {"n_landmarks": M, "n_voxels": int(np.prod(shape))}
        row["trace_build"], f = _time_build(lm, lo, shape, vs, vis, "trace", sigma, k, cfg["trace_pairs_cap"])
        row["info_build"], _ = _time_build(lm, lo, shape, vs, vis, "info", sigma, k, cfg["info_pairs_cap"])
        fq, n_lm = _query_field(f, lm, lo, shape, vs, vis, "trace", sigma, cfg["query_field_landmarks"])
        t, _ = best_of(lambda fq=fq: fq.metric(positions, rotations, metric="trace"), k)
        row["trace_query_nearest"] = dict(t, n_poses=Nq, s_per_pose=t["min_s"] / Nq, query_field_landmarks=n_lm)
        pc = PointCloudInformation(lm, sigma=sigma)
        for name, visib, metric, budget in (
            ("pc_trace_cone", cone, "trace", cfg["pc_pairs_trace"]),
            ("pc_trace_smooth", vis, "trace", cfg["pc_pairs_trace"]),
            ("pc_info_logdet_smooth", vis, "logdet", cfg["pc_pairs_info"]),
        ):
            n = pc_poses(budget, M)
            t, _ = best_of(lambda n=n, v=visib, m=metric, pc=pc: pc.metric(positions[:n], rotations[:n], v, metric=m), k)
            row[name] = dict(t, n_poses=n, s_per_pose=t["min_s"] / n)
        row["speedup_trace_nearest_vs_cone"] = row["pc_trace_cone"]["s_per_pose"] / row["trace_query_nearest"]["s_per_pose"]
        rows.append(row)
    Ms = np.array([r["n_landmarks"] for r in rows], dtype=float)
    sp = np.array([r["speedup_trace_nearest_vs_cone"] for r in rows])
    slope = float(np.polyfit(np.log(Ms), np.log(sp), 1)[0]) if len(rows) >= 2 else float("nan")
    landmarks_sweep = {
        "voxel_size": vs,
        "rows": rows,
        "speedup_loglog_slope": slope,
        "note": ("builds over trace_pairs_cap / info_pairs_cap landmark-voxel pairs are timed on a sub-box of "
                 "whole x-slabs of the grid and scaled by n_voxels / timed_voxels (full_build_s); trace query "
                 "fields over the cap are built from query_field_landmarks landmarks (query cost does not depend "
                 "on them); the info field query does not depend on M and is measured in table1; the point "
                 "cloud is timed on n_poses poses (about pc_pairs_* pairs)"),
    }  # fmt: skip

    # --- number of voxels (Table I landmarks) ---
    lm = table1["_landmarks"]
    M = lm.shape[0]
    vrows = []
    for vs in cfg["sweep_voxel_sizes"]:
        log(f"[sweep] voxel size {vs} m")
        shape = grid_shape(lo, hi, vs)
        row = {"voxel_size": vs, "n_voxels": int(np.prod(shape)), "n_landmarks": M}
        row["trace_build"], f = _time_build(lm, lo, shape, vs, vis, "trace", sigma, k, cfg["trace_pairs_cap"])
        row["info_build"], fi = _time_build(lm, lo, shape, vs, vis, "info", sigma, k, cfg["info_pairs_cap"])
        ft, n_t = _query_field(f, lm, lo, shape, vs, vis, "trace", sigma, cfg["query_field_landmarks"])
        fi, n_i = _query_field(fi, lm, lo, shape, vs, vis, "info", sigma, cfg["query_field_landmarks"])
        for name, fld, metric, interp, n_lm in (
            ("trace_query_nearest", ft, "trace", "nearest", n_t),
            ("trace_query_trilinear", ft, "trace", "trilinear", n_t),
            ("info_logdet_trilinear", fi, "logdet", "trilinear", n_i),
        ):
            fld.metric(positions[:4096], rotations[:4096], metric=metric, interpolation=interp)
            t, _ = best_of(lambda fld=fld, m=metric, i=interp: fld.metric(positions, rotations, metric=m, interpolation=i), k)
            row[name] = dict(t, n_poses=Nq, s_per_pose=t["min_s"] / Nq, query_field_landmarks=n_lm)
        row["trace_field_bytes"] = ft.nbytes
        row["info_field_bytes"] = fi.nbytes
        del ft, fi, f
        vrows.append(row)
    pcq = table1["pointcloud_query"]
    voxels_sweep = {
        "n_landmarks": M,
        "rows": vrows,
        "pc_trace_cone_s_per_pose": 1.0 / pcq["trace_cone"]["poses_per_s"],
        "pc_info_logdet_smooth_s_per_pose": 1.0 / pcq["info_logdet_smooth"]["poses_per_s"],
        "note": "the point cloud does not depend on the voxels: its per-pose time is the Table I one",
    }
    return {"landmarks": landmarks_sweep, "voxels": voxels_sweep}


def bench_reference(cfg, vis, rng, log):
    """The reference C++ benchmark setting: points and voxels in [-1, 1]^3, 25 landmarks."""
    lo, hi = np.full(3, -1.0), np.full(3, 1.0)
    n, M, N, sigma, k = cfg["reference_grid"], cfg["reference_landmarks"], cfg["reference_poses"], cfg["sigma"], cfg["repeats"]
    vs = 2.0 / n
    lm = rng.uniform(lo, hi, (M, 3))
    positions, rotations = random_poses(rng, N, lo, hi)
    log(f"[reference] {n}^3 voxels x {M} landmarks, {N} poses")
    tb, ft = best_of(lambda: InformationField.build(lm, lo, hi, vs, vis, kernel="trace", sigma=sigma), k)
    ib, fi = best_of(lambda: InformationField.build(lm, lo, hi, vs, vis, kernel="info", sigma=sigma), k)
    V = ft.n_voxels
    out = {"n_voxels": V, "n_landmarks": M, "n_poses": N, "voxel_size": vs}
    out["trace_build"] = dict(tb, pairs_per_s=V * M / tb["min_s"])
    out["info_build"] = dict(ib, pairs_per_s=V * M / ib["min_s"])
    cases = {
        "trace_query_nearest": lambda: ft.metric(positions, rotations, metric="trace"),
        "info_matrix_trilinear": lambda: fi.information(positions, rotations, interpolation="trilinear"),
        "info_logdet_trilinear": lambda: fi.metric(positions, rotations, metric="logdet", interpolation="trilinear"),
    }
    pc = PointCloudInformation(lm, sigma=sigma)
    cases["direct_info_matrix_smooth"] = lambda: pc.information(positions, rotations, vis)
    cases["direct_trace_smooth"] = lambda: pc.metric(positions, rotations, vis, metric="trace")
    for name, fn in cases.items():
        t, _ = best_of(fn, k)
        out[name] = dict(t, poses_per_s=_rate(N, t))
    out["memory_trace_bytes"] = ft.nbytes
    out["memory_info_bytes"] = fi.nbytes
    ref = REFERENCE_CPP
    scale = ref["n_poses"] / N
    pairs_ref = ref["n_voxels"] * ref["n_landmarks"]
    ours_per_75k = ref["n_voxels"] / V
    out["vs_cpp"] = {
        "trace_build_pairs_per_s": {"ours": out["trace_build"]["pairs_per_s"], "cpp": pairs_ref / ref["trace_build_s"]},
        "info_build_pairs_per_s": {"ours": out["info_build"]["pairs_per_s"], "cpp": pairs_ref / ref["info_build_s"]},
        "trace_query_nearest_500k_s": {"ours": out["trace_query_nearest"]["min_s"] * scale, "cpp": ref["trace_query_nearest_s"]},
        "info_matrix_trilinear_500k_s": {"ours": out["info_matrix_trilinear"]["min_s"] * scale, "cpp": ref["info_query_trilinear_s"]},
        "direct_info_matrix_500k_s": {"ours": out["direct_info_matrix_smooth"]["min_s"] * scale, "cpp": ref["direct_query_s"]},
        "memory_trace_bytes_75k_voxels": {"ours": out["memory_trace_bytes"] * ours_per_75k, "cpp": ref["memory_trace_bytes"]},
        "memory_info_bytes_75k_voxels": {"ours": out["memory_info_bytes"] * ours_per_75k, "cpp": ref["memory_info_bytes"]},
    }  # fmt: skip
    out["note"] = ("the C++ figures are single-threaded; ours use numba's threads (numba_num_threads in machine). "
                   "Times of other sizes are scaled linearly to 500,000 poses / 75,000 voxels.")  # fmt: skip
    return out


def evaluate_targets(res):
    t1 = res["table1"]
    values = {
        "trace_build_s": t1["build"]["trace"]["min_s"],
        "info_build_s": t1["build"]["info"]["min_s"],
        "trace_query_nearest_poses_per_s": t1["field_query"]["trace_nearest"]["poses_per_s"],
        "info_logdet_trilinear_poses_per_s": t1["field_query"]["info_logdet_trilinear"]["poses_per_s"],
        "single_pose_trace_us": t1["single_pose"]["trace_nearest"]["median_us"],
        "single_pose_info_logdet_us": t1["single_pose"]["info_logdet_nearest"]["median_us"],
        "speedup_trace_field_vs_pc_cone": t1["speedup_field_vs_pointcloud"]["trace_nearest_vs_cone"],
        "speedup_growth_loglog_slope_min": res["sweeps"]["landmarks"]["speedup_loglog_slope"],
        "speedup_growth_loglog_slope_max": res["sweeps"]["landmarks"]["speedup_loglog_slope"],
        "memory_trace_MB": t1["memory"]["trace_field_bytes"] / 1e6,
        "memory_info_MB": t1["memory"]["info_field_bytes"] / 1e6,
    }
    out = []
    for name, (unit, op, thr) in TARGETS.items():
        v = values[name]
        ok = bool(v <= thr) if op == "<=" else bool(v >= thr)
        # factor > 1 means "better than the target by that factor"; < 1 "short by that factor"
        factor = (thr / v if v else math.inf) if op == "<=" else v / thr
        out.append({"name": name, "value": v, "unit": unit, "op": op, "target": thr, "pass": ok,
                    "factor_vs_target": factor})  # fmt: skip
    return out


# ----------------------------------------------------------------------------------------------
# orchestration, output
# ----------------------------------------------------------------------------------------------


def run_benchmark(quick=False, repeats=None, log=print):
    """Run the whole benchmark; returns the results dict (JSON-serializable)."""
    cfg = dict(SETTINGS_QUICK if quick else SETTINGS_FULL)
    if repeats is not None:
        cfg["repeats"] = max(1, int(repeats))
    t_start = time.perf_counter()
    vis = _visibility(cfg)
    rng = np.random.default_rng(cfg["seed"])
    t0 = time.perf_counter()
    warmup(vis, cfg["sigma"])
    warm_s = time.perf_counter() - t0
    res = {"schema_version": SCHEMA_VERSION, "settings": cfg, "warmup_s": warm_s}
    res["visibility"] = {"a2": vis.a2, "a1": vis.a1, "a0": vis.a0}
    res["machine_start"] = machine_info()
    table1, landmarks, ftrace, finfo, _, _ = bench_table1(cfg, vis, rng, log)
    res["table1"] = table1
    log("[incremental] add_landmarks vs rebuild")
    res["incremental"] = bench_incremental(cfg, vis, rng, landmarks, ftrace, finfo, table1)
    del ftrace, finfo
    table1["_landmarks"] = landmarks
    try:
        res["sweeps"] = bench_sweeps(cfg, vis, rng, log, table1)
    finally:
        del table1["_landmarks"]
    res["reference"] = bench_reference(cfg, vis, rng, log)
    res["targets"] = evaluate_targets(res)
    res["targets_apply"] = cfg["mode"] == "full"
    res["machine"] = machine_info()
    res["total_s"] = time.perf_counter() - t_start
    return res


def write_json_atomic(obj, path):
    atomic_write(path, json.dumps(obj, indent=1, allow_nan=True) + "\n")


def _fmt_rate(x):
    for unit, div in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(x) >= div:
            return f"{x / div:.3g} {unit}"
    return f"{x:.3g} "


def format_report(res):
    """The human-readable table (a string)."""
    t1 = res["table1"]
    m = res["machine"]
    L = []
    L.append(f"Field vs point cloud ({res['settings']['mode']}) on {m['cpu_model']}, {m['cpu_count']} cores, "
             f"numba {m['numba']} threads={m['numba_num_threads']} ({m['numba_threading_layer']}), "
             f"python {m['python']}, numpy {m['numpy']}; load {m['loadavg_1_5_15']}")  # fmt: skip
    L.append(f"Table I: {t1['n_landmarks']} wall landmarks, {t1['n_voxels']} voxels {tuple(t1['shape'])}, "
             f"{t1['n_poses']} poses; times best-of-{res['settings']['repeats']} (min / median)")  # fmt: skip
    L.append("")
    L.append(f"{'measurement':52s} {'min':>11s} {'median':>11s} {'rate':>16s}")

    def row(name, t, rate=None, unit=""):
        r = f"{_fmt_rate(rate)}{unit}" if rate is not None else ""
        L.append(f"{name:52s} {t['min_s']:10.4f}s {t['median_s']:10.4f}s {r:>16s}")

    b = t1["build"]
    row("build trace field", b["trace"], b["trace"]["pairs_per_s"], "pairs/s")
    row("build info field", b["info"], b["info"]["pairs_per_s"], "pairs/s")
    for name, v in t1["field_query"].items():
        row(f"field {name} ({t1['n_poses']})", v, v["poses_per_s"], "poses/s")
    for name, v in t1["pointcloud_query"].items():
        row(f"point cloud {name} ({v['n_poses']})", v, v["poses_per_s"], "poses/s")
    L.append("")
    L.append("speedup field / point cloud (per pose): " + ", ".join(
        f"{k} {v:.0f}x" for k, v in t1["speedup_field_vs_pointcloud"].items()))  # fmt: skip
    mem = t1["memory"]
    L.append(f"memory: trace field {mem['trace_field_bytes'] / 1e6:.2f} MB ({mem['trace_numbers_per_voxel']}/voxel), "
             f"info field {mem['info_field_bytes'] / 1e6:.1f} MB ({mem['info_numbers_per_voxel']}/voxel), "
             f"landmarks {mem['landmarks_bytes'] / 1e3:.0f} kB; ratios {mem['trace_field_over_pointcloud']:.0f}x, "
             f"{mem['info_field_over_pointcloud']:.0f}x")  # fmt: skip
    L.append("single pose (median / min of blocks): " + ", ".join(
        f"{k} {v['median_us']:.2f}/{v['min_us']:.2f} us" for k, v in t1["single_pose"].items()))  # fmt: skip
    if "model_vs_exact" in t1:
        me = t1["model_vs_exact"]
        L.append(f"model vs exact cone (Spearman, {me['n_poses']} poses): field {me['spearman_field_trilinear_vs_pc_cone']:.3f}, "
                 f"smooth point cloud {me['spearman_pc_smooth_vs_pc_cone']:.3f}")  # fmt: skip
    c = t1["consistency"]
    L.append(f"consistency (field == point cloud smooth at voxel centers, {c['n_poses']} poses): "
             f"{'OK' if c['ok'] else 'FAILED'}; max rel err trace {max(c['trace_nearest_max_rel_err'], c['trace_trilinear_max_rel_err']):.1e}, "
             f"info {max(c['info_nearest_max_rel_err'], c['info_trilinear_max_rel_err']):.1e}, logdet abs {c['logdet_max_abs_err']:.1e}")  # fmt: skip
    inc = res["incremental"]
    L.append("")
    L.append(f"add_landmarks({inc['batch']}) vs rebuild: " + "; ".join(
        f"{k}: add {inc[k]['min_s'] * 1e3:.1f} ms, rebuild/add {inc[k]['rebuild_over_add']:.1f}x"
        + (f" (add/add-without-max_range {inc[k]['add_over_add_without_max_range']:.2f}, "
           f"{inc[k]['fraction_of_voxel_landmark_pairs_in_range']:.0%} of pairs in range)" if "max_range" in k else "")
        for k in ("trace", "info", "trace_max_range", "info_max_range")))  # fmt: skip
    sw = res["sweeps"]
    L.append("")
    L.append(f"sweep landmarks (voxel {sw['landmarks']['voxel_size']} m): M, trace build s, info build s (full room), "
             "trace query ns/pose, pc cone us/pose, pc smooth us/pose, pc logdet us/pose, speedup")  # fmt: skip
    for r in sw["landmarks"]["rows"]:
        L.append(f"  {r['n_landmarks']:>7d} {r['trace_build']['full_build_s']:9.3f}{'*' if r['trace_build']['scaled'] else ' '}"
                 f" {r['info_build']['full_build_s']:9.2f}{'*' if r['info_build']['scaled'] else ' '}"
                 f" {r['trace_query_nearest']['s_per_pose'] * 1e9:8.1f} {r['pc_trace_cone']['s_per_pose'] * 1e6:9.2f}"
                 f" {r['pc_trace_smooth']['s_per_pose'] * 1e6:9.2f} {r['pc_info_logdet_smooth']['s_per_pose'] * 1e6:9.2f}"
                 f" {r['speedup_trace_nearest_vs_cone']:9.0f}x")  # fmt: skip
    L.append(f"  (* timed on a sub-box and scaled); log-log slope of the speedup vs M: {sw['landmarks']['speedup_loglog_slope']:.2f}")
    L.append("sweep voxels (Table I landmarks): voxel m, voxels, trace build s, info build s, trace nearest ns/pose, "
             "trace trilinear ns/pose, info logdet trilinear ns/pose")  # fmt: skip
    for r in sw["voxels"]["rows"]:
        L.append(f"  {r['voxel_size']:5.2f} {r['n_voxels']:>8d} {r['trace_build']['full_build_s']:9.3f}{'*' if r['trace_build']['scaled'] else ' '}"
                 f" {r['info_build']['full_build_s']:9.2f}{'*' if r['info_build']['scaled'] else ' '}"
                 f" {r['trace_query_nearest']['s_per_pose'] * 1e9:8.1f} {r['trace_query_trilinear']['s_per_pose'] * 1e9:8.1f}"
                 f" {r['info_logdet_trilinear']['s_per_pose'] * 1e9:8.1f}")  # fmt: skip
    ref = res["reference"]
    L.append("")
    L.append(f"reference C++ setting ({ref['n_voxels']} voxels in [-1,1]^3 x {ref['n_landmarks']} landmarks, "
             f"{ref['n_poses']} poses): ours vs C++ (single-threaded)")  # fmt: skip
    for k, v in ref["vs_cpp"].items():
        cpp = v["cpp"]
        cpp_s = f"{cpp[0]:.3g}-{cpp[1]:.3g}" if isinstance(cpp, list) else f"{cpp:.3g}"
        L.append(f"  {k:34s} ours {v['ours']:.3g}   C++ {cpp_s}")
    L.append("")
    L.append("targets (Table I)" + ("" if res["targets_apply"] else " -- quick mode: sizes differ, indicative only"))
    for t in res["targets"]:
        L.append(f"  {'PASS' if t['pass'] else 'MISS'}  {t['name']:36s} {t['value']:.4g} {t['unit']} "
                 f"{t['op']} {t['target']:.4g}  (x{t['factor_vs_target']:.2f} of target)")  # fmt: skip
    L.append(f"total {res['total_s']:.1f} s (warm-up {res['warmup_s']:.1f} s)")
    return "\n".join(L)


def plot_results(res, path):
    """Log-log plot of the sweeps (PNG, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sw = res["sweeps"]
    lr = sw["landmarks"]["rows"]
    vr = sw["voxels"]["rows"]
    M = [r["n_landmarks"] for r in lr]
    V = [r["n_voxels"] for r in vr]
    fig, ax = plt.subplots(2, 2, figsize=(11, 8.5))
    a = ax[0, 0]
    a.loglog(M, [r["trace_build"]["full_build_s"] for r in lr], "o-", label="trace field build")
    a.loglog(M, [r["info_build"]["full_build_s"] for r in lr], "s-", label="info field build")
    a.set(xlabel="landmarks", ylabel="build time, s (whole room)", title=f"build vs landmarks ({lr[0]['n_voxels']} voxels)")
    a = ax[0, 1]
    a.loglog(M, [r["trace_query_nearest"]["s_per_pose"] for r in lr], "o-", label="trace field, nearest")
    info_pp = 1.0 / res["table1"]["field_query"]["info_logdet_trilinear"]["poses_per_s"]
    a.loglog(M, [info_pp] * len(M), "s--", label="info field logdet trilinear (Table I)")
    a.loglog(M, [r["pc_trace_cone"]["s_per_pose"] for r in lr], "^-", label="point cloud trace, cone")
    a.loglog(M, [r["pc_trace_smooth"]["s_per_pose"] for r in lr], "v-", label="point cloud trace, smooth")
    a.loglog(M, [r["pc_info_logdet_smooth"]["s_per_pose"] for r in lr], "d-", label="point cloud logdet, smooth")
    a.set(xlabel="landmarks", ylabel="query time per pose, s", title="query vs landmarks")
    a = ax[1, 0]
    a.loglog(V, [r["trace_build"]["full_build_s"] for r in vr], "o-", label="trace field build")
    a.loglog(V, [r["info_build"]["full_build_s"] for r in vr], "s-", label="info field build")
    a.set(xlabel="voxels", ylabel="build time, s", title=f"build vs voxels ({vr[0]['n_landmarks']} landmarks)")
    a = ax[1, 1]
    a.loglog(V, [r["trace_query_nearest"]["s_per_pose"] for r in vr], "o-", label="trace field, nearest")
    a.loglog(V, [r["trace_query_trilinear"]["s_per_pose"] for r in vr], "o--", label="trace field, trilinear")
    a.loglog(V, [r["info_logdet_trilinear"]["s_per_pose"] for r in vr], "s-", label="info field logdet, trilinear")
    a.loglog(V, [sw["voxels"]["pc_trace_cone_s_per_pose"]] * len(V), "^:", label="point cloud trace, cone")
    a.loglog(V, [sw["voxels"]["pc_info_logdet_smooth_s_per_pose"]] * len(V), "d:", label="point cloud logdet, smooth")
    a.set(xlabel="voxels", ylabel="query time per pose, s", title="query vs voxels")
    for a in ax.ravel():
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    m = res["machine"]
    fig.suptitle(f"Fisher information field vs point cloud ({res['settings']['mode']}); {m['cpu_model']}, "
                 f"{m['numba_num_threads']} numba threads", fontsize=10)  # fmt: skip
    fig.tight_layout()
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="small sizes, under 30 s (used by the tests)")
    p.add_argument("--out", help="write the results JSON here (atomically)")
    p.add_argument("--plot", help="write the log-log sweep plot here (PNG)")
    p.add_argument("--repeats", type=int, default=None, help="best-of-k repeats (default 3)")
    p.add_argument("--quiet", action="store_true", help="no progress lines (the table is still printed)")
    args = p.parse_args(argv)
    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    res = run_benchmark(quick=args.quick, repeats=args.repeats, log=log)
    print(format_report(res), flush=True)
    if args.out:
        write_json_atomic(res, args.out)
        print(f"wrote {args.out}")
    if args.plot:
        plot_results(res, args.plot)
        print(f"wrote {args.plot}")
    ok = res["table1"]["consistency"]["ok"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
