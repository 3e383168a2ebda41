"""Renderer throughput (issue 27): images per second of :mod:`scenes.render` at 640x480.

Renders the survey loop (:func:`scenes.survey.survey_poses`) through the ``room`` example's scene
with a pinhole camera (``fx = fy = 400`` px, principal point at the image centre), one
:class:`scenes.render.Renderer` for all batches, after a warm-up image (numba compilation and the
Embree scene are not timed). Reports the median and best rate over ``--repeats`` batches of
``--images`` images, the engine, the numba thread count, and the SIFT keypoints pycolmap finds on
the first ``--sift`` images (a check that the texture is usable). Target: >= 5 images/s. The
machine's 1-minute load average before and after is recorded: on a shared machine the rate
drops with the load.

    python -m benchmarks.render --out benchmarks/results/render.json
    python -m benchmarks.render --quick --out /tmp/render.json   # smoke run (160x120, 4 images)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from field.atomic import atomic_write

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(ROOT, "scenes", "examples", "room.yaml")

#: Target throughput (images/s at 640x480 on 2 cores).
TARGET_IMAGES_PER_S = 5.0


def _versions():
    from importlib import metadata

    from planner import versions

    out = versions()
    for dist in ("embreex", "pycolmap"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def sift_counts(images):
    """Number of SIFT keypoints pycolmap finds on each image (one thread); [] without pycolmap."""
    try:
        import pycolmap
    except ImportError:
        return []
    opts = pycolmap.FeatureExtractionOptions()
    opts.num_threads = 1
    ext = pycolmap.FeatureExtractor.create(opts)
    return [int(len(ext.extract_from_uint8_array(np.ascontiguousarray(im))[0])) for im in images]


def run(scenario_path=EXAMPLE, n_images=24, width=640, height=480, repeats=3, seed=0, n_sift=4):
    import numba

    from scenes import build_world, load_scenario
    from scenes.render import Intrinsics, Renderer
    from scenes.survey import survey_poses

    sc = load_scenario(scenario_path, world_only=True)
    world = build_world(sc)
    f = 400.0 * width / 640.0
    K = Intrinsics(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0, width=width, height=height)
    R, t = survey_poses(world.bounds, n_images, seed=seed)
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    renderer = Renderer(world)
    renderer.render(R[:1], t[:1], K, seed=seed)  # warm-up: numba kernels, the Embree scene
    warmup = time.perf_counter() - t0
    rates = []
    images = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        images = renderer.render(R, t, K, seed=seed)
        rates.append(n_images / (time.perf_counter() - t0))
    counts = sift_counts(images[:n_sift])
    face, _ = renderer.cast(R[:1], t[:1], K)
    return {
        "scenario": sc.name, "images": n_images, "width": width, "height": height, "fx": f, "repeats": repeats,
        "seed": seed, "engine": renderer.engine, "numba_threads": int(numba.get_num_threads()),
        "warmup_s": warmup, "images_per_s_median": float(np.median(rates)), "images_per_s_best": float(max(rates)),
        "images_per_s_all": rates, "target_images_per_s": TARGET_IMAGES_PER_S,
        "target_met": bool(np.median(rates) >= TARGET_IMAGES_PER_S) if (width, height) == (640, 480) else None,
        "mean_intensity": float(images.mean()), "hit_fraction_first_image": float(np.mean(face >= 0)),
        "sift_keypoints": counts, "versions": _versions(),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "load_average_1min_before_after": [load_before[0], os.getloadavg()[0]]},
    }  # fmt: skip


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m benchmarks.render", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default=EXAMPLE)
    parser.add_argument("--images", type=int, default=24, help="images per timed batch")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0, help="texture and survey seed")
    parser.add_argument("--sift", type=int, default=4, help="count SIFT keypoints on this many images")
    parser.add_argument("--quick", action="store_true", help="smoke run: 160x120, 4 images, 1 repeat, 1 SIFT image")
    parser.add_argument("--out", default=None, help="JSON output file")
    args = parser.parse_args(argv)
    if args.quick:
        res = run(args.scenario, n_images=4, width=160, height=120, repeats=1, seed=args.seed, n_sift=1)
    else:
        res = run(args.scenario, args.images, args.width, args.height, args.repeats, args.seed, args.sift)
    res["quick"] = bool(args.quick)
    text = json.dumps(res, indent=2)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        atomic_write(args.out, text + "\n")
    print(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
