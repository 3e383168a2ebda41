"""Growth benchmark (issue 31, item 4): how a tiled field's build grows with the site and the workers.

Sites of 1x, 4x and 16x the quick scale site's area (:func:`benchmarks.scale.site`: 100 x 100 x
10 m, 60,000 landmarks; the same landmark density per square metre and the same height: 200 x
200 m with 240,000 landmarks, 400 x 400 m with 960,000), each built on a ``LocalCluster`` of 1, 2
and 4 worker processes (one numba thread each) with the scale benchmark's build
(:func:`benchmarks.scale._build`: the trace kernel, float32, 0.25 m voxels, 32^3 blocks). Per
build: wall time, per-worker peak memory (max RSS), blocks (all, within range of a landmark,
stored) and the bytes stored; the load average before and after. Then the growth: per worker
count, the build time and bytes at each size over the 1x site's, and the exponent ``k`` of
``time ~ area^k``; per size, the speed-up over 1 worker.

``python -m benchmarks.growth [--out FILE]`` writes ``benchmarks/results/growth.json``;
``--quick`` is a smoke run (40 x 40 x 4 m base site, 1,000 landmarks, 1x and 4x, 1 and 2
workers) into ``growth_quick.json``. ``--skip 16:1`` leaves a build out (recorded in the JSON).
The full run is heavy (the 16x site: minutes per build): run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import platform
import shutil
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

log = logging.getLogger("benchmarks.growth")

RESULTS = Path(__file__).resolve().parent / "results"
#: The quick scale site (``benchmarks.scale --quick``): side (m), height (m), landmarks.
BASE_SITE = (100.0, 10.0, 60_000)
#: The ``--quick`` smoke run's base site (one 28 m building needs a 40 m side; one block high).
QUICK_SITE = (40.0, 4.0, 1_000)
#: Area factors over the base site, and worker counts.
SCALES = (1, 4, 16)
WORKERS = (1, 2, 4)
QUICK_SCALES = (1, 4)
QUICK_WORKERS = (1, 2)


def site_of(base, scale):
    """``(side_m, height_m, landmarks)`` of a site ``scale`` times the area of ``base`` (same
    height and landmarks per square metre)."""
    side, height, n = base
    return (side * math.sqrt(scale), height, int(round(n * scale)))


def _load():
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover
        return None


def build_one(base, scale, workers_list, skip, work):
    """Build the site of ``scale`` on each worker count of ``workers_list`` (not those in
    ``skip``); returns the site record with one entry per build."""
    from benchmarks.scale import _build, _write_scenario, site

    side, height, n = site_of(base, scale)
    folder = Path(work) / f"x{scale}"
    folder.mkdir(parents=True, exist_ok=True)
    boxes, pts, _ = site(side, height, n)
    store = folder / "site.zarr"
    sc, _ = _write_scenario(boxes, pts, store, side, height, folder)
    rec = {"scale": scale, "size_m": [side, side, height], "area_m2": side * side, "buildings": int(len(boxes)),
           "landmarks": n, "builds": []}  # fmt: skip
    lower, upper = [0.0, 0.0, 0.0], [side, side, height]
    for w in workers_list:
        if (scale, w) in skip:
            rec["builds"].append({"workers": w, "skipped": True})
            continue
        load_before = _load()
        t, b = _build(sc, lower, upper, store, w)
        b.update(load_before=load_before, load_after=_load(), stored_bytes=int(t.stored_nbytes),
                 dense_bytes=int(t.dense_nbytes), voxels=int(t.n_voxels),
                 peak_rss_max_mib=max(b["peak_rss_per_worker_mib"], default=float("nan")))  # fmt: skip
        log.info("growth: %dx site (%.0f m, %d landmarks) on %d workers: %.1f s, peak %.0f MiB per worker, "
                 "%.1f MiB stored, load %s", scale, side, n, w, b["seconds"], b["peak_rss_max_mib"],
                 b["stored_bytes"] / 2**20, b["load_after"])  # fmt: skip
        rec["builds"].append(b)
    shutil.rmtree(folder, ignore_errors=True)
    return rec


def growth(sites):
    """Ratios over the smallest site and 1 worker: ``{"by_workers": {w: {...}}, "by_scale": {s: {...}}}``.

    Per worker count ``w``: ``time_ratio`` (build time at each scale over the smallest scale's),
    ``bytes_ratio``, ``peak_rss_ratio`` and ``time_exponent``, the least-squares ``k`` of
    ``log t = k log(area) + c`` over the scales built (None with fewer than two). Per scale:
    ``speedup`` (the 1-worker time over each worker count's).
    """
    def built(site, w):
        return next((b for b in site["builds"] if b["workers"] == w and not b.get("skipped")), None)

    workers = sorted({b["workers"] for s in sites for b in s["builds"]})
    by_w = {}
    for w in workers:
        pts = [(s, built(s, w)) for s in sites if built(s, w)]
        if not pts:
            continue
        s0, b0 = pts[0]
        row = {"base_scale": s0["scale"], "time_ratio": {}, "bytes_ratio": {}, "peak_rss_ratio": {}}
        for s, b in pts:
            row["time_ratio"][str(s["scale"])] = b["seconds"] / b0["seconds"]
            row["bytes_ratio"][str(s["scale"])] = b["stored_bytes"] / max(b0["stored_bytes"], 1)
            row["peak_rss_ratio"][str(s["scale"])] = b["peak_rss_max_mib"] / b0["peak_rss_max_mib"]
        row["time_exponent"] = _slope([math.log(s["area_m2"]) for s, _ in pts],
                                      [math.log(b["seconds"]) for _, b in pts])  # fmt: skip
        by_w[str(w)] = row
    by_s = {}
    for s in sites:
        one = built(s, 1)
        by_s[str(s["scale"])] = {"speedup": {str(b["workers"]): one["seconds"] / b["seconds"]
                                             for b in s["builds"] if not b.get("skipped")} if one else {}}  # fmt: skip
    return {"by_workers": by_w, "by_scale": by_s}


def _slope(x, y):
    if len(x) < 2:
        return None
    mx, my = sum(x) / len(x), sum(y) / len(y)
    den = sum((a - mx) ** 2 for a in x)
    return sum((a - mx) * (b - my) for a, b in zip(x, y)) / den if den > 0 else None


def _parse_skip(items):
    out = set()
    for item in items or []:
        scale, sep, w = item.partition(":")
        try:
            if not sep:
                raise ValueError
            out.add((int(scale), int(w)))
        except ValueError:
            raise ValueError(f"--skip: SCALE:WORKERS (e.g. 16:1), got {item!r}") from None
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.growth", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: a 40 m base site, 1x and 4x, 1 and 2 workers")
    ap.add_argument("--scales", type=int, nargs="+", default=None, help=f"area factors (default {list(SCALES)})")
    ap.add_argument("--workers", type=int, nargs="+", default=None, help=f"worker counts (default {list(WORKERS)})")
    ap.add_argument("--skip", action="append", default=[], metavar="SCALE:WORKERS",
                    help="leave this build out (recorded as skipped), e.g. --skip 16:1; repeatable")  # fmt: skip
    ap.add_argument("--out", default=None, help="JSON file (default benchmarks/results/growth.json, "
                                                "growth_quick.json with --quick)")  # fmt: skip
    ap.add_argument("--work", default=None, help="folder for the stores (default: a temporary one)")
    ap.add_argument("--resume", action="store_true",
                    help="keep the sites already in --out (built by an earlier run, same base site); build the others")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    base = QUICK_SITE if args.quick else BASE_SITE
    scales = args.scales or list(QUICK_SCALES if args.quick else SCALES)
    workers = args.workers or list(QUICK_WORKERS if args.quick else WORKERS)
    for key, values in (("--scales", scales), ("--workers", workers)):
        bad = [v for v in values if v < 1]
        if bad:
            raise ValueError(f"{key}: every value must be >= 1, got {bad[0]}")
    skip = _parse_skip(args.skip)
    out = Path(args.out or RESULTS / ("growth_quick.json" if args.quick else "growth.json"))
    own_work = args.work is None
    work = Path(args.work or tempfile.mkdtemp(prefix="fisher_growth_"))
    import distributed
    import zarr

    from benchmarks.planning import _cpuinfo
    from benchmarks.scale import BLOCK, MAX_RANGE, VOXEL
    from planner import versions

    doc = {"benchmark": "growth", "quick": bool(args.quick), "started": datetime.now(UTC).isoformat(timespec="seconds"),
           "base_site": {"size_m": [base[0], base[0], base[1]], "landmarks": base[2],
                         "landmarks_per_m2": base[2] / base[0] ** 2},
           "field": {"voxel_m": VOXEL, "kernel": "trace", "dtype": "float32", "max_range_m": MAX_RANGE,
                     "block_voxels": BLOCK},
           "scales": scales, "workers": workers, "skipped": sorted([list(s) for s in skip]),
           "machine": {"platform": platform.platform(), "cpu": _cpuinfo(), "cpu_count": os.cpu_count(),
                       "load_at_start": _load()},
           "versions": versions() | {"distributed": distributed.__version__, "zarr": zarr.__version__}, "complete": False, "sites": []}  # fmt: skip
    done = _resumed(out, doc) if args.resume else {}
    t0 = time.perf_counter()
    saved = _quiet_dask()
    try:
        for scale in scales:
            if scale in done:
                log.info("growth: %dx site kept from %s", scale, out)
                doc["sites"].append(done[scale])
            else:
                doc["sites"].append(build_one(base, scale, workers, skip, work))
            doc["sites"].sort(key=lambda site: site["scale"])
            doc["growth"] = growth(doc["sites"])
            doc["wall_time_s"] = time.perf_counter() - t0
            _write(out, doc)  # after every site: a stopped run keeps what it measured
    finally:
        _restore(saved)
        if own_work:
            shutil.rmtree(work, ignore_errors=True)
    doc["complete"] = True
    _write(out, doc)
    log.info("-> %s (%.0f s)", out, doc["wall_time_s"])
    return doc


def _resumed(out, doc):
    """``{scale: site}`` of an earlier run's ``out`` (refused if its base site differs); records
    in ``doc["resumed"]`` which sites came from it and when it started."""
    try:
        old = json.loads(out.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as exc:
        raise ValueError(f"--resume: cannot read {out}: {exc}") from None
    if old.get("base_site") != doc["base_site"] or old.get("field") != doc["field"]:
        raise ValueError(f"--resume: {out} was measured on another base site or field "
                         f"({old.get('base_site')}, {old.get('field')})")  # fmt: skip
    sites = {int(s["scale"]): s for s in old.get("sites", [])}
    doc["resumed"] = {"from_started": old.get("started"), "scales": sorted(sites),
                      "load_at_start": old.get("machine", {}).get("load_at_start")}  # fmt: skip
    return sites


def _quiet_dask():
    """Dask's INFO lines (cluster and worker start and stop) off, here and in the worker processes
    (``DASK_LOGGING__DISTRIBUTED``); returns what :func:`_restore` puts back."""
    saved = {name: logging.getLogger(name).level for name in ("distributed", "bokeh", "tornado")}
    for name in saved:
        logging.getLogger(name).setLevel(logging.WARNING)
    saved["env"] = os.environ.get("DASK_LOGGING__DISTRIBUTED")
    os.environ["DASK_LOGGING__DISTRIBUTED"] = "warning"
    return saved


def _restore(saved):
    env = saved.pop("env")
    if env is None:
        os.environ.pop("DASK_LOGGING__DISTRIBUTED", None)
    else:
        os.environ["DASK_LOGGING__DISTRIBUTED"] = env
    for name, level in saved.items():
        logging.getLogger(name).setLevel(level)


def _write(path, doc):
    from field.atomic import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    try:
        main()
    except (ValueError, OSError) as exc:
        sys.exit(str(exc))
