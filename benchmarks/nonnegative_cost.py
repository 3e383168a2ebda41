"""What the non-negative visibility costs: fit, build and query time against the signed fit.

The scenario default fits the field's visibility under ``v >= 0`` on the whole sphere
(``field.visibility.nonnegative: true``, a sum-of-squares fit with its certificate). This
benchmark builds each example's field both ways in one process and prints the ratios:

- ``fit_s``: the visibility fit alone (its cache cleared first; a build reuses a fit);
- ``build_s``: :func:`scenes.build_field` with the fit cached (the best of ``--repeats``, the
  two fits' builds alternating);
- ``query_mps``: million field queries per second of the scenario's metric at random poses
  (trilinear, the best of ``--repeats`` batches, alternating).

Targets (the non-negative field's issue): build time within 1.2x of the signed fit's, query
speed unchanged (within 5 %, the machine's noise). Results record the seed, the versions and the
machine's load.

    python -m benchmarks.nonnegative_cost [--quick] [--out benchmarks/results/nonnegative_cost.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

from field.atomic import atomic_write

#: Targets: build time ratio (non-negative / signed) at most this; query rate ratio at least this.
BUILD_RATIO_MAX = 1.2
QUERY_RATIO_MIN = 0.95

SCENES = ("room", "two_walls", "warehouse")


def _scenario(name, nonnegative):
    """The example ``name`` with ``field.visibility.nonnegative`` set."""
    import dataclasses

    from planner.worlds import load_scenario
    from scenes import EXAMPLES_DIR
    from scenes.schema import replace_spec

    sc = load_scenario(os.path.join(EXAMPLES_DIR, f"{name}.yaml"))
    vis = replace_spec(sc.field.visibility, {"nonnegative": bool(nonnegative)}, "field.visibility")
    return dataclasses.replace(sc, field=dataclasses.replace(sc.field, visibility=vis))


def _clear_fit_caches():
    from field import harmonic, visibility_models

    for mod in (visibility_models, harmonic):
        for obj in vars(mod).values():
            if hasattr(obj, "cache_clear"):
                obj.cache_clear()


def _fit(name, nonnegative):
    from scenes import field_visibility

    sc = _scenario(name, nonnegative)
    _clear_fit_caches()
    t = time.perf_counter()
    vis = field_visibility(sc)
    return sc, vis, time.perf_counter() - t


def measure(name, world, poses, repeats):
    """Fit, build and query times of the example ``name`` with the signed and the non-negative
    fit; builds and query batches alternate between the two (the machine's load hits both)."""
    from scenes import build_field

    sides = {}
    for nonneg in (False, True):
        sc, vis, fit_s = _fit(name, nonneg)
        sides[nonneg] = {"scenario": sc, "nonnegative": nonneg, "visibility": type(vis).__name__, "fit_s": fit_s,
                         "build_s_all": [], "query_s_all": []}  # fmt: skip
    for nonneg in (False, True):  # the fits cached again (a build refits nothing)
        _fit(name, nonneg)
    fields = {}
    for _ in range(repeats):
        for nonneg, side in sides.items():
            t = time.perf_counter()
            fields[nonneg] = build_field(side["scenario"], world)
            side["build_s_all"].append(time.perf_counter() - t)
    P, R = poses
    for nonneg, side in sides.items():
        side["metric"] = metric = side["scenario"].field_metric
        fields[nonneg].metric(P[:100], R[:100], metric=metric, interpolation="trilinear", outside="clip")  # compiled
    for _ in range(repeats):
        for nonneg, side in sides.items():
            t = time.perf_counter()
            fields[nonneg].metric(P, R, metric=side["metric"], interpolation="trilinear", outside="clip")
            side["query_s_all"].append(time.perf_counter() - t)
    out = {}
    for nonneg, side in sides.items():
        side.pop("scenario")
        side.update(kernel=fields[nonneg].kernel, shape=list(fields[nonneg].shape), build_s=min(side["build_s_all"]),
                    query_mps=len(P) / min(side["query_s_all"]) / 1e6)  # fmt: skip
        out["nonnegative" if nonneg else "signed"] = side
    return out["signed"], out["nonnegative"]


def run(scenes=SCENES, n_poses=200_000, repeats=7, seed=0):
    from field.rotations import so3_exp
    from scenes import build_world

    rng = np.random.default_rng(seed)
    out = {"benchmark": "nonnegative_cost", "seed": seed, "poses": n_poses, "repeats": repeats,
           "targets": {"build_ratio_max": BUILD_RATIO_MAX, "query_ratio_min": QUERY_RATIO_MIN},
           "load_average_before": list(os.getloadavg()), "scenes": {}}  # fmt: skip
    t0 = time.perf_counter()
    for name in scenes:
        world = build_world(_scenario(name, True))
        lo, hi = world.bounds
        P = rng.uniform(lo, hi, (n_poses, 3))
        R = so3_exp(rng.normal(size=(n_poses, 3)) * 2.0)
        signed, nonneg = measure(name, world, (P, R), repeats)
        build_ratio = nonneg["build_s"] / signed["build_s"]
        query_ratio = nonneg["query_mps"] / signed["query_mps"]
        out["scenes"][name] = {"signed": signed, "nonnegative": nonneg, "build_ratio": build_ratio,
                               "query_ratio": query_ratio, "build_held": build_ratio <= BUILD_RATIO_MAX,
                               "query_held": query_ratio >= QUERY_RATIO_MIN}  # fmt: skip
        print(f"{name}: fit {signed['fit_s'] * 1e3:.1f} ms signed, {nonneg['fit_s'] * 1e3:.1f} ms non-negative; "
              f"build {signed['build_s']:.2f} s vs {nonneg['build_s']:.2f} s ({build_ratio:.2f}x); "
              f"query {signed['query_mps']:.1f} vs {nonneg['query_mps']:.1f} M/s ({query_ratio:.2f}x)")
    out["wall_s"] = time.perf_counter() - t0
    out["load_average_after"] = list(os.getloadavg())
    from benchmarks.render import _versions

    out["versions"] = _versions()
    out["machine"] = {"platform": platform.platform(), "cpus": os.cpu_count(), "python": sys.version.split()[0]}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), help="example scenarios")
    ap.add_argument("--poses", type=int, default=200_000, help="query poses per scene")
    ap.add_argument("--repeats", type=int, default=7, help="builds and query batches per setting (best kept)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="smoke run: room, 2,000 poses, 1 repeat")
    ap.add_argument("--out", default=None, help="JSON output file")
    a = ap.parse_args(argv)
    if a.poses < 100:
        ap.error(f"--poses: at least 100, got {a.poses}")
    if a.repeats < 1:
        ap.error(f"--repeats: at least 1, got {a.repeats}")
    if a.quick:
        a.scenes, a.poses, a.repeats = ["room"], 2_000, 1
    res = run(a.scenes, a.poses, a.repeats, a.seed)
    res["quick"] = bool(a.quick)
    if a.out:
        atomic_write(a.out, json.dumps(res, indent=1).encode())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
