"""The benchmark pages' tables and measured numbers, generated from ``benchmarks/results/**.json``.

The pages under ``docs/benchmarks/`` hold the prose (what was measured, the targets, caveats)
and placeholders; this module fills them in, so no measured number is copied by hand:

- a line ``<!-- generated: NAME -->`` is replaced by the markdown block ``NAME`` (a table, or
  sentences quoting the JSON), see :data:`BLOCKS`;
- ``{{ NAME }}`` inside a line is replaced by the value ``NAME`` (a number formatted for prose),
  see :data:`VALUES`.

An unknown name, a missing or unreadable JSON file fails the build (``mkdocs build --strict``).

Used two ways:

- as an MkDocs hook (``hooks:`` in ``mkdocs.yml``): ``on_page_markdown`` renders every page,
  ``on_files`` adds the benchmark pictures (``benchmarks/results/**.png``) to the site under the
  same relative path, ``benchmarks/results/...``;
- as a script, ``python docs/gen_benchmark_pages.py --out DIR`` writes the rendered benchmark
  pages to ``DIR`` (to read them without building the site).

Only the standard library: the docs build needs no numba, no planner import.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: Where the benchmark JSON lives (``render(..., results=...)`` takes another folder, for tests).
RESULTS = ROOT / "benchmarks" / "results"
PAGES = Path(__file__).resolve().parent / "benchmarks"

BLOCK_RE = re.compile(r"^<!-- generated: ([A-Za-z0-9_.:-]+) -->$", re.MULTILINE)
VALUE_RE = re.compile(r"\{\{ *([A-Za-z0-9_.:-]+) *\}\}")

#: Planning result folders, newest convention first (each is one ``benchmarks.planning`` run).
PLANNING_RUNS = ("planning_centred", "planning_colmap_room", "planning_paired_10seeds", "planning",
                 "planning_warehouse_room_6s")
#: The visibility models shown on the visibility page (every model is in the JSON).
VISIBILITY_MODELS = ("quadratic_b0.9_r0.9", "quadratic_b0.5_r0.5", "harmonic_L6", "harmonic_L7", "harmonic_nonneg_L7")
TRAJECTORY_VARIANTS = ("rrtstar", "opt_rrtstar", "smooth_rrtstar", "opt_straight", "opt_maximin")


class GenerationError(ValueError):
    """A placeholder that cannot be filled: unknown name, missing file or key."""


# ---------------------------------------------------------------- formatting


def _finite(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def g3(v):
    """3 significant digits; ``inf`` / ``nan`` spelled out, ``n/a`` for a missing value."""
    if v is None:
        return "n/a"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, float) and v != v:
        return "nan"
    return f"{v:.3g}"


def g4(v):
    return f"{v:.4g}" if _finite(v) else g3(v)


def f2(v):
    return f"{v:.2f}" if _finite(v) else g3(v)


def signed2(v):
    return f"{v:+.2f}" if _finite(v) else "n/a"


def pct(v, digits=0):
    return f"{100 * v:.{digits}f} %" if _finite(v) else g3(v)


def ratio_x(v, digits=1):
    return f"{v:.{digits}f}x" if _finite(v) else g3(v)


def table(header, rows):
    """A markdown table from a header list and rows of cells."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def passmiss(ok):
    return "PASS" if ok else "MISS"


# ---------------------------------------------------------------- loading


class Results:
    """The JSON files of one results folder, read once each (``json`` accepts ``Infinity`` / ``NaN``)."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self._cache = {}

    def __call__(self, rel):
        if rel not in self._cache:
            path = self.folder / rel
            try:
                self._cache[rel] = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError) as e:
                raise GenerationError(f"benchmark results {path}: {e}") from e
        return self._cache[rel]


def _machine_line(machine, versions=None, total_s=None):
    parts = []
    if machine:
        cpu = machine.get("cpu_model") or machine.get("cpu")
        if cpu:
            cores = machine.get("cpu_count")
            parts.append(f"{cpu}" + (f", {cores} cores" if cores else ""))
        if machine.get("numba") or (versions and versions.get("numba")):
            parts.append(f"numba {machine.get('numba') or versions.get('numba')}")
    if versions and versions.get("numpy"):
        parts.append(f"numpy {versions['numpy']}")
    if total_s is not None and _finite(total_s):
        parts.append(f"{total_s:.0f} s in all")
    return "Recorded run: " + "; ".join(parts) + "." if parts else ""


# ---------------------------------------------------------------- field vs point cloud

_FVP_TARGET_LABELS = {
    "trace_build_s": ("trace field build, all landmarks", "s"),
    "info_build_s": ("info field build, all landmarks", "s"),
    "trace_query_nearest_poses_per_s": ("trace query, nearest", "M poses/s"),
    "info_logdet_trilinear_poses_per_s": ("info query + logdet, trilinear", "M poses/s"),
    "single_pose_trace_us": ("single pose from Python, trace", "us"),
    "single_pose_info_logdet_us": ("single pose from Python, info logdet", "us"),
    "speedup_trace_field_vs_pc_cone": ("trace field vs exact point cloud (cone)", "x"),
    "speedup_growth_loglog_slope_min": ("growth of that gap with landmarks (log-log slope), lower", ""),
    "speedup_growth_loglog_slope_max": ("growth of that gap with landmarks (log-log slope), upper", ""),
    "memory_trace_MB": ("memory, trace field, float64", "MB"),
    "memory_info_MB": ("memory, info field, float64", "MB"),
}


def _fvp_value(v, unit):
    if unit == "M poses/s":
        return f"{v / 1e6:.3g} M poses/s"
    if unit == "x":
        return f"{v:.0f}x"
    return f"{v:.3g} {unit}".strip()


def fvp_targets(R):
    d = R("field_vs_pointcloud.json")
    rows = []
    for t in d["targets"]:
        label, unit = _FVP_TARGET_LABELS.get(t["name"], (t["name"], t.get("unit", "")))
        scale = 1e6 if unit == "M poses/s" else 1.0
        target = f"{t['op']} {t['target'] / scale:.3g}" + ("x" if unit == "x" else f" {unit}".rstrip())
        rows.append([label, _fvp_value(t["value"], unit), target, passmiss(t["pass"])])
    return table(["Table I figure", "measured", "target", ""], rows)


def fvp_table1(R):
    d = R("field_vs_pointcloud.json")
    t = d["table1"]
    b, q, pc, sp, mem, single = (t["build"], t["field_query"], t["pointcloud_query"], t["speedup_field_vs_pointcloud"],
                                 t["memory"], t["single_pose"])  # fmt: skip
    pairs = t["n_landmarks"] * t["n_voxels"]
    rows = [
        ["trace field build", f"{b['trace']['min_s']:.3g} s ({b['trace']['pairs_per_s'] / 1e6:.0f} M pairs/s)"],
        ["info field build", f"{b['info']['min_s']:.3g} s ({b['info']['pairs_per_s'] / 1e6:.0f} M pairs/s)"],
    ]
    for key, label in (("trace_nearest", "trace query, nearest"), ("trace_trilinear", "trace query, trilinear"),
                       ("info_logdet_nearest", "info query + logdet, nearest"),
                       ("info_logdet_trilinear", "info query + logdet, trilinear"),
                       ("info_matrix_trilinear", "info matrix query, trilinear")):  # fmt: skip
        e = q[key]
        rows.append([f"{label}, {t['n_poses']:,} poses", f"{e['min_s'] * 1e3:.3g} ms ({e['poses_per_s'] / 1e6:.3g} M poses/s)"])
    for key, label in (("trace_cone", "exact point cloud, trace, cone"),
                       ("trace_smooth", "exact point cloud, trace, the field's smooth model"),
                       ("info_logdet_cone", "exact point cloud, logdet, cone")):  # fmt: skip
        e = pc[key]
        rows.append([f"{label} (timed on {e['n_poses']:,} poses)", f"{1e6 / e['poses_per_s']:.3g} us per pose "
                     f"({e['poses_per_s'] / 1e3:.0f} k poses/s)"])  # fmt: skip
    rows.append(["single pose from Python, trace / info logdet (median)",
                 f"{single['trace_nearest']['median_us']:.2g} us / {single['info_logdet_nearest']['median_us']:.2g} us"])
    rows.append(["trace field (nearest) vs point cloud (cone)", ratio_x(sp["trace_nearest_vs_cone"], 0)])
    rows.append(["info logdet field (trilinear) vs point cloud (smooth model)",
                 ratio_x(sp["info_logdet_trilinear_vs_smooth"], 0)])
    rows.append(["memory, trace / info, float64", f"{mem['trace_field_bytes'] / 1e6:.1f} MB / "
                 f"{mem['info_field_bytes'] / 1e6:.0f} MB"])  # fmt: skip
    c = t["consistency"]
    rows.append(["field == point cloud with the same model at voxel centres (max rel. error, trace / info)",
                 f"{c['trace_nearest_max_rel_err']:.2g} / {c['info_nearest_max_rel_err']:.2g}"])
    head = (f"{t['n_landmarks']:,} landmarks, {t['n_voxels']:,} voxels ({pairs / 1e6:.0f} M landmark-voxel pairs), "
            f"{t['n_poses']:,} poses, best of {d['settings']['repeats']}.")  # fmt: skip
    return head + "\n\n" + table(["figure", "measured"], rows)


def fvp_sweep(R):
    s = R("field_vs_pointcloud.json")["sweeps"]["landmarks"]
    rows = []
    for r in s["rows"]:
        rows.append([f"{r['n_landmarks']:,}", f"{r['trace_build']['full_build_s']:.3g}",
                     f"{r['info_build']['full_build_s']:.3g}", f"{r['trace_query_nearest']['s_per_pose'] * 1e9:.3g}",
                     f"{r['pc_trace_cone']['s_per_pose'] * 1e6:.3g}", ratio_x(r["speedup_trace_nearest_vs_cone"], 0)])
    out = table(["landmarks", "trace build s", "info build s", "trace query ns/pose", "point cloud (cone) us/pose",
                 "field vs point cloud"], rows)  # fmt: skip
    return out + f"\n\nLog-log slope of the speed-up against the landmarks: {s['speedup_loglog_slope']:.2f}."


def fvp_reference(R):
    ref = R("field_vs_pointcloud.json")["reference"]
    vs = ref["vs_cpp"]

    def cpp(v, scale=1.0, unit=""):
        if isinstance(v, list):
            return f"{v[0] * scale:.3g}-{v[1] * scale:.3g}{unit}"
        return f"{v * scale:.3g}{unit}"

    rows = [
        ["trace build", f"{vs['trace_build_pairs_per_s']['ours'] / 1e6:.0f} M pairs/s",
         cpp(vs["trace_build_pairs_per_s"]["cpp"], 1e-6, " M pairs/s")],
        ["info build", f"{vs['info_build_pairs_per_s']['ours'] / 1e6:.0f} M pairs/s",
         cpp(vs["info_build_pairs_per_s"]["cpp"], 1e-6, " M pairs/s")],
        ["trace query, nearest, 500k poses", f"{vs['trace_query_nearest_500k_s']['ours'] * 1e3:.3g} ms",
         cpp(vs["trace_query_nearest_500k_s"]["cpp"], 1e3, " ms")],
        ["info matrix query, trilinear, 500k poses", f"{vs['info_matrix_trilinear_500k_s']['ours']:.3g} s",
         cpp(vs["info_matrix_trilinear_500k_s"]["cpp"], 1, " s")],
        ["direct query over the landmarks, 500k poses", f"{vs['direct_info_matrix_500k_s']['ours']:.3g} s",
         cpp(vs["direct_info_matrix_500k_s"]["cpp"], 1, " s")],
        ["memory, trace / info, 75k voxels", f"{vs['memory_trace_bytes_75k_voxels']['ours'] / 1e6:.1f} / "
         f"{vs['memory_info_bytes_75k_voxels']['ours'] / 1e6:.0f} MB",
         f"{vs['memory_trace_bytes_75k_voxels']['cpp'] / 1e6:.1f} / {vs['memory_info_bytes_75k_voxels']['cpp'] / 1e6:.0f} MB"],
    ]
    head = (f"{ref['n_voxels']:,} voxels x {ref['n_landmarks']} landmarks, {ref['n_poses']:,} poses. "
            + ref.get("note", ""))  # fmt: skip
    return head + "\n\n" + table(["figure", "ours", "reference C++"], rows)


def fvp_incremental(R):
    inc = R("field_vs_pointcloud.json")["incremental"]
    rows = [["trace", f"{inc['trace']['min_s'] * 1e3:.3g} ms", f"1/{inc['trace']['rebuild_over_add']:.0f}"],
            ["info", f"{inc['info']['min_s'] * 1e3:.3g} ms", f"1/{inc['info']['rebuild_over_add']:.0f}"],
            [f"trace, {inc['max_range_m']:g} m range", f"{inc['trace_max_range']['min_s'] * 1e3:.3g} ms",
             f"1/{inc['trace_max_range']['rebuild_over_add']:.0f}"],
            [f"info, {inc['max_range_m']:g} m range", f"{inc['info_max_range']['min_s'] * 1e3:.3g} ms",
             f"1/{inc['info_max_range']['rebuild_over_add']:.0f}"]]  # fmt: skip
    frac = inc["trace_max_range"]["fraction_of_voxel_landmark_pairs_in_range"]
    return (table([f"add_landmarks of {inc['batch']}", "time", "of a rebuild"], rows)
            + f"\n\nAt {inc['max_range_m']:g} m range {pct(frac)} of the landmark-voxel pairs are in range; the "
            f"trace build then takes {inc['trace_max_range']['build_min_s']:.3g} s.")


def fvp_machine(R):
    d = R("field_vs_pointcloud.json")
    return _machine_line(d["machine"], None, d.get("total_s"))


# ---------------------------------------------------------------- metric validity


def _mv_scenes(d, attitude):
    return [s for s in d["scenes"] if attitude in d["scenes"][s]["attitudes"]]


def mv_spearman(R, target="position_error", attitude="yaw", key="spearman", sources=("exact", "field")):
    d = R("metric_validity.json")
    scenes = _mv_scenes(d, attitude)
    if not scenes:  # the run measured other attitudes only (--attitudes)
        return f"*Not measured in this run (attitudes: {', '.join(d['settings']['attitudes'])}).*"
    pool = d["pooled"].get(attitude)
    metrics = list(d["scenes"][scenes[0]]["attitudes"][attitude][key][sources[0]])
    best = d["recommendation"]["metric"]
    rows = []
    for m in metrics:
        for src in sources:
            cells = [signed2(d["scenes"][s]["attitudes"][attitude][key][src][m][target]["rho"]) for s in scenes]
            cells.append(signed2(pool[key][src][m][target]["rho"]) if pool else "n/a")
            name = f"**{m}**" if m == best else m
            rows.append([name, src] + cells)
    return table(["metric", "source"] + scenes + ["pooled"], rows)


def mv_localization(R):
    d = R("metric_validity.json")
    rows = []
    for s, r in d["scenes"].items():
        for a, ar in r["attitudes"].items():
            loc = ar["localization"]
            rows.append([s, a, f2(loc["failure_rate"]), f"{loc['median_position_error_m']:.4f}",
                         f"{loc['median_rotation_error_deg']:.3f}", f2(ar["seeing_share"])])
    st = d["settings"]
    head = (f"Seed {d['seed']}, {st['poses']} poses x {st['trials']} trials per scene and attitude, "
            f"{d['wall_s']['total']:.0f} s in all.")  # fmt: skip
    return head + "\n\n" + table(["scene", "attitude", "failure rate", "median pos. err (m)", "median rot. err (deg)",
                                  "seeing share"], rows)  # fmt: skip


def mv_degenerate(R):
    d = R("metric_validity.json")
    rows = []
    for s, r in d["scenes"].items():
        if "yaw" not in r["attitudes"]:
            continue
        g = r["attitudes"]["yaw"]["degenerate"]
        rows.append([s, r["field"]["visibility"], f2(g["exact"]["trace"]["zero"]), f2(g["field"]["trace"]["negative"]),
                     f2(g["field"]["position_trace"]["negative"]), f2(g["field"]["logdet"]["minus_inf"]),
                     f2(g["field"]["position_crb"]["zero"])])
    return table(["scene", "field visibility", "exact trace = 0 (blind)", "field trace < 0", "field position_trace < 0",
                  "field logdet = -inf", "field position_crb = 0"], rows)  # fmt: skip


def mv_recommendation(R):
    d = R("metric_validity.json")
    rec, ex = d["recommendation"], d["recommendation_exact"]["score"]
    rows = [[m, signed2(s), f2(rec["bootstrap_win_share"].get(m, 0.0)), signed2(ex.get(m))] for m, s in rec["score"].items()]
    return (f"Recommended: **{rec['metric']}** (rule: {rec['rule']}).\n\n"
            + table(["metric", "score (field, yaw)", "bootstrap win share", "score (exact, yaw)"], rows))


def _mv_range(d, src, metric, target="position_error", attitude="yaw"):
    vals = [d["scenes"][s]["attitudes"][attitude]["spearman"][src][metric][target]["rho"] for s in _mv_scenes(d, attitude)]
    vals = [v for v in vals if _finite(v)]
    lo, hi = max(vals), min(vals)  # correlations are negative: "lo" is the weakest
    return f"{lo:+.2f} to {hi:+.2f}"


def _mv_degenerate_range(d):
    vals = [r["attitudes"]["yaw"]["degenerate"]["field"]["logdet"]["minus_inf"] for r in d["scenes"].values()
            if "yaw" in r["attitudes"]]  # fmt: skip
    return f"{100 * min(vals):.0f}-{100 * max(vals):.0f} %"


# ---------------------------------------------------------------- planning


def _exact_key(row):
    return "exact_info_min" if "exact_info_min" in row else "exact_trace_min"


def planning_summary(R, run):
    d = R(f"{run}/results.json")
    cols = ["scenario", "setting", "solved", "iterations", "path_length_m", "exact min", "loc_median_m", "loc_p90_m",
            "failure_rate"]  # fmt: skip
    rows = []
    for r in d["summary"]:
        rows.append([r["scenario"], r["setting"], f"{r['solved']}/{r['runs']}", g4(r["iterations"]),
                     g4(r["path_length_m"]), g4(r[_exact_key(r)]), g4(r["loc_median_m"]), g4(r["loc_p90_m"]),
                     pct(r["failure_rate"])])
    return table(cols, rows)


def planning_comparison(R, run):
    d = R(f"{run}/results.json")
    rows = [[c["scenario"], c["setting"], pct(c["median_error_reduction"]), f2(c["failure_rate_ratio"]),
             f2(c["length_ratio"]), g3(c["exact_min_information_ratio"]), passmiss(c["pass"])] for c in d["comparison"]]
    return table(["scenario", "setting", "median error reduction", "failure-rate ratio", "length ratio",
                  "exact min-information ratio", "target (>=30 %, <=0.5, <=1.5x)"], rows)  # fmt: skip


def planning_paired(R, run):
    d = R(f"{run}/results.json")

    def held(p, key):
        n = len(p["seeds"])
        u = p.get(f"{key}_unattainable", 0)
        return f"{p[f'{key}_holds']}/{n}" + (f" ({u} unattainable)" if u else "")

    rows = [[p["scenario"], p["setting"], ", ".join(g3(v) for v in p["length_ratio"]),
             ", ".join(g3(v) for v in p["field_min_ratio"]), held(p, "field"),
             ", ".join(g3(v) for v in p["exact_min_ratio"]), held(p, "exact")] for p in d["paired"]]
    return table(["scenario", "setting", "length ratio (per seed)", "field min ratio", "holds (field)",
                  "exact min ratio", "holds (exact)"], rows)  # fmt: skip


def planning_facts(R, run):
    """Sentences about one run: its settings, and per setting how many rows / pairs met the targets."""
    d = R(f"{run}/results.json")
    st = d["settings"]
    lines = [f"`benchmarks/results/{run}/`: {', '.join(st['scenarios'])}; {len(st['seeds'])} seeds, "
             f"{st['time_limit_s']:g} s per plan, {d['total_time_s']:.0f} s in all. Per setting:", ""]
    for setting in [s for s in st["objective_settings"] if s != "length_only"]:
        cmp = [c for c in d["comparison"] if c["setting"] == setting]
        par = [p for p in d["paired"] if p["setting"] == setting]
        pairs = sum(len(p["seeds"]) for p in par)

        def held(key, par=par, pairs=pairs):
            n = sum(p[f"{key}_holds"] for p in par)
            u = sum(p.get(f"{key}_unattainable", 0) for p in par)
            if all(all(v != v for v in p[f"{key}_min_ratio"]) for p in par):
                return ("n/a (the length-only plans use another metric)" if key == "field"
                        else "n/a (no seed with both plans solved and a defined ratio)")
            return f"{n} of {pairs} pairs" + (f" ({u} of the misses unattainable)" if u else "")

        lines.append(f"- `{setting}`: the localization target holds on {sum(c['pass'] for c in cmp)} of {len(cmp)} "
                     f"scenarios; the paired 2x minimum by the field metric: {held('field')}, by the exact "
                     f"measure: {held('exact')}.")
    return "\n".join(lines)


def planning_run(R, run):
    """Everything about one planning run: facts, the three tables, its pictures."""
    parts = [planning_facts(R, run), planning_summary(R, run), "Against the length-only plans (median error over all "
             "poses, a failed pose counting as an infinite error):", planning_comparison(R, run),
             "Paired by seed (the perception-aware plan's minimum information at least 2x the length-only plan's, "
             "same seed, at most 1.5x its length):", planning_paired(R, run)]  # fmt: skip
    for png in ("localization_cdf.png", "information_along_path.png", "cost_over_time.png"):
        if (R.folder / run / png).exists():
            parts.append(f"![{run}: {png[:-4].replace('_', ' ')}](results/{run}/{png})")
    return "\n\n".join(parts)


# ---------------------------------------------------------------- planner back ends


def _backend_rows(d):
    rows = []
    for name, b in d["backends"].items():
        rows.append([name, f"{b['planning_time_s']:.3g}", f"{b['us_per_motion_cost_call']:.3g}", b["iterations"],
                     "yes" if b["fused_edge_costs"] else "no", "yes" if b["solved"] else "no", g3(b["path_length"])])
    return table(["backend", "planning s", "us per motionCost", "iterations", "fused edges", "solved", "length m"], rows)


def backends_table(R):
    d = R("planner_backends.json")
    return (f"{d['scenario']}, {d['landmarks']:,} landmarks, {d['planner']}, {d['iterations']} iterations, seed "
            f"{d['seed']}, median of {d['repeats']}:\n\n" + _backend_rows(d))


def backends_occlusion_table(R):
    d = R("planner_backends_occlusion.json")
    return (f"{d['scenario']}, {d['landmarks']:,} landmarks, {d['planner']}, {d['iterations']} iterations, "
            f"{d['repeats']} run each:\n\n" + _backend_rows(d))


def backends_facts(R):
    d = R("planner_backends.json")
    f, h, p = d["backends"]["field"], d["backends"]["field_harmonic6"], d["backends"]["pointcloud"]
    o = R("planner_backends_occlusion.json")
    of, op = o["backends"]["field"], o["backends"]["pointcloud+occlusion"]
    return (f"The field with the paper's quadratic visibility plans in {f['planning_time_s']:.3g} s "
            f"({f['us_per_motion_cost_call']:.2g} us per `motionCost`), the harmonic field (degree 6) in "
            f"{h['planning_time_s']:.3g} s ({h['us_per_motion_cost_call']:.3g} us), the point cloud (exact cone, no "
            f"occlusion) in {p['planning_time_s']:.3g} s ({p['us_per_motion_cost_call']:.3g} us): "
            f"**{d['planning_time_ratio']:.1f}x** (target 20x; {d['planning_time_ratio_harmonic']:.1f}x against the "
            f"harmonic field). The point cloud's time inside its metric alone is {d['pointcloud_metric_only_ratio']:.1f}x "
            f"the field's whole planning time. With ray-cast occlusion the point cloud takes {op['planning_time_s']:.3g} s "
            f"for {o['iterations']} iterations against the field's {of['planning_time_s'] * 1e3:.2g} ms "
            f"({op['planning_time_s'] / of['planning_time_s']:.0f}x).")


# ---------------------------------------------------------------- real map


def real_map_table(R):
    d = R("real_map.json")
    labels = {"true_same": "true positions and normals of the same points",
              "true_all": f"every true landmark (including the {d['n_true'] - d['n_colmap']} never tracked or filtered out)",
              "colmap_true_normals": "COLMAP positions, true normals"}  # fmt: skip
    c, n = d["spearman"]["cull_backfaces"], d["spearman"]["no_culling"]
    rows = [[labels[k], f"{c[k]:.3f}", f"{n[k]:.3f}"] for k in labels]
    return table(["reference", "with `cull_backfaces` (track vs true normals)", "without culling"], rows)


def real_map_facts(R):
    d = R("real_map.json")
    return (f"{d['n_colmap']} of the {d['n_true']} true landmarks are in the model after the filters; median position "
            f"error {d['position_error_median_m'] * 1e3:.1f} mm, median angle between track normals and true face "
            f"normals {d['normal_angle_median_deg']:.0f} deg. The field's `{d['metric']}` from the COLMAP landmarks "
            f"against the field from the true landmarks at the {d['n_free_voxels']} free voxels x {d['yaws']} "
            "headings, Spearman rank correlation:")


# ---------------------------------------------------------------- scale


def _span(values):
    """``"a-b"`` of the rounded smallest and largest value, one number when they agree."""
    lo, hi = f"{min(values):.0f}", f"{max(values):.0f}"
    return lo if lo == hi else f"{lo}-{hi}"


def _scale_rows(d):
    s = d["site"]
    rows = [["site", f"{' x '.join(f'{v:g}' for v in s['size_m'])} m, {s['buildings']} buildings"],
            ["landmarks", f"{s['landmarks']:,}"],
            ["voxels", f"{d['voxels'] / 1e6:.1f} M at {s['voxel_m']:g} m ({s['kernel']}, {s['dtype']}, "
                       f"{s['max_range_m']:g} m range, {s['block_voxels']}^3 blocks)"]]  # fmt: skip
    for b in d["builds"]:
        rss = b["peak_rss_per_worker_mib"]
        rows.append([f"build, {b['workers']} worker(s)",
                     f"{b['seconds']:.1f} s; {b['blocks']:,} blocks, {b['reached_blocks']:,} reached, "
                     f"{b['stored_blocks']:,} stored; {b['seconds_per_reached_block']:.3f} s per reached block; "
                     f"peak {_span(rss)} MiB per worker"])  # fmt: skip
    rows.append(["on disk vs dense", f"{d['stored_bytes'] / 2**20:.0f} MiB vs {d['dense_bytes'] / 2**20:.0f} MiB "
                 f"({pct(d['stored_fraction'])})"])  # fmt: skip
    q = d["queries"]
    rows.append([f"{q['poses']:,} random trilinear queries over the site",
                 f"{q['cold_s']:.3g} s cold ({q['cold_us_per_pose']:.3g} us/pose), {q['warm_s']:.3g} s warm "
                 f"({q['warm_us_per_pose']:.3g} us/pose); cache {q['cache']['entries']} entries, "
                 f"{q['cache']['bytes'] / 2**20:.0f} MiB of {q['cache']['budget'] / 2**20:.0f} MiB"])  # fmt: skip
    if "warm_hit_rate" in q:
        rows[-1][1] += f"; warm hit rate {q['warm_hit_rate']:.3f}"
    fit = q.get("fit")
    if fit:
        rows.append([f"{fit['poses']:,} trilinear queries spread over {fit['blocks']} random blocks that fit the cache",
                     f"{fit['cold_s']:.3g} s cold, {fit['warm_s']:.3g} s warm ({fit['warm_over_cold']:.1f}x); warm hit "
                     f"rate {fit['warm_hit_rate']:.3f}"])  # fmt: skip
    rows.append([f"{q['local_poses']:,} path-like queries", f"{q['local_cold_s']:.3g} s cold, "
                 f"{q['local_warm_s'] * 1e3:.3g} ms warm"])  # fmt: skip
    p = d["plan"]
    rows.append(["RRT* plan on `field.path`", f"{'solved' if p['solved'] else 'not solved'} in {p['seconds']:.1f} s, "
                 f"{p['path_length_m']:.0f} m"])  # fmt: skip
    return rows


def scale_table(R, which):
    d = R(f"scale/{which}.json")
    return table(["", f"`benchmarks/results/scale/{which}.json` ({d['cores']} cores)"], _scale_rows(d))


# ---------------------------------------------------------------- trajectory


def trajectory_variants(R):
    t = R("trajectory/trajectory.json")
    rows = []
    for name, s in t["summary"].items():
        for v in TRAJECTORY_VARIANTS:
            r = s[v]
            rows.append([name, v, r["solved"], g3(r["information_min"]), f2(r["path_length"]),
                         f"{r['loc_median']:.4f}" if _finite(r["loc_median"]) else g3(r["loc_median"]),
                         f"{r['loc_failure_rate']:.3f}" if _finite(r["loc_failure_rate"]) else g3(r["loc_failure_rate"]),
                         "" if v == "rrtstar" else f2(r["optimization_time"])])
    return table(["example", "variant", "solved", "min info (median)", "length m", "loc. median error m",
                  "loc. failure rate", "opt. time s"], rows)  # fmt: skip


def trajectory_targets(R):
    t = R("trajectory/trajectory.json")
    rows = []
    for name, s in t["summary"].items():
        p, sp, mm = s["pairs"], s["speed"], s.get("maximin")
        n = p["n"]
        ratio = (f"{sp['ratio_per_iteration']:.1f}x ({sp['ratio_per_evaluation']:.1f}x)" if "ratio_per_iteration" in sp
                 else "n/a")  # fmt: skip
        if "ratio_cost_function" in sp:
            ratio += f" [{sp['ratio_cost_function']:.1f}x]"
        rows.append([name, n, f"{p['min_ge_rrtstar']}/{n}", f"{p['loc_median_le_rrtstar']}/{n}",
                     f"{p['loc_failure_le_rrtstar']}/{n}", f"{p['min_2x_smooth']}/{n}", f"{p['length_le_1.5x_smooth']}/{n}",
                     f2(p["median_min_ratio_vs_smooth"]), g3(mm["value"]) if mm else "n/a",
                     f"{mm['pairs_2x_above_maximin']}/{n}" if mm else "n/a",
                     g3(mm.get("upper_bound")) if mm else "n/a",
                     f"{mm['pairs_2x_above_upper_bound']}/{n}" if mm and "upper_bound" in mm else "n/a", ratio])
    return table(["example", "pairs", "opt min >= RRT* min", "loc. median <= RRT*'s", "loc. failures <= RRT*'s",
                  "opt min >= 2x smooth-only", "opt length <= 1.5x smooth-only", "median min ratio vs smooth-only",
                  "lattice max-min", "2x smooth-only above it", "upper bound", "2x smooth-only above it (infeasible)",
                  "pointcloud / field time per iteration (per evaluation) [cost function alone]"], rows)  # fmt: skip


def trajectory_facts(R):
    t = R("trajectory/trajectory.json")
    S = t["summary"]
    n_ex = len(S)
    speed = ", ".join(f"{k} {v['speed']['ratio_per_iteration']:.0f}x" for k, v in S.items())
    held20 = sum(v["speed"]["ratio_per_iteration"] >= 20 for v in S.values())
    fail_pairs = sum(v["pairs"]["loc_failure_le_rrtstar"] for v in S.values())
    pairs = sum(v["pairs"]["n"] for v in S.values())
    med = ", ".join(f"{k} {1e3 * v['opt_rrtstar']['loc_median']:.1f} vs {1e3 * v['rrtstar']['loc_median']:.1f}"
                    for k, v in S.items())  # fmt: skip
    two_x = sum(v["pairs"]["min_2x_smooth"] == v["pairs"]["n"] for v in S.values())
    min_ge = sum(v["pairs"]["min_ge_rrtstar"] for v in S.values())
    return "\n".join([
        f"- Seeds {t['seeds']}, {t['rrt_iterations']} RRT* iterations per guess, {t['total_time_s']:.0f} s in all.",
        f"- Optimized minimum >= the RRT* path's: {min_ge} of {pairs} (example, seed) pairs.",
        f"- Median localization error along `opt_rrtstar` vs the RRT* polyline (medians over seeds, mm): {med}.",
        f"- Failure rate at most the polyline's: {fail_pairs} of {pairs} seed pairs.",
        f"- 2x minimum vs smoothness-only in every seed: {two_x} of {n_ex} examples.",
        f"- Field vs point cloud per iteration (target 20x): {speed}; at least 20x in {held20} of {n_ex} examples.",
    ])  # fmt: skip


# ---------------------------------------------------------------- visibility accuracy


def visibility_table(R, which="visibility_accuracy"):
    v = R(f"{which}.json")
    rows = []
    for sname, sres in v["scenes"].items():
        for m in VISIBILITY_MODELS:
            e = sres["models"].get(m)
            if e is None:
                continue
            ct, cp, cl = e["cone/trace"], e["cone/position_trace"], e["cone/logdet"]
            rows.append([sname, m, e["numbers_per_voxel_trace"], pct(ct["regret_p90"], 1), pct(cp["regret_p90"], 1),
                         pct(cl["regret_p90"], 1), f"{ct['spearman_median']:.3f}", f"{cp['spearman_median']:.3f}",
                         f"{cl['spearman_median']:.3f}" if _finite(cl["spearman_median"]) else g3(cl["spearman_median"])])
    st = v["settings"]
    rng = "unlimited range" if st["max_range_m"] is None else f"{st['max_range_m']:g} m range"
    head = (f"{st['positions']} positions per scene, {st['landmarks']:,} landmarks, {st['half_fov_deg']:g} deg half-FoV, "
            f"{rng}, positions {st['margin_m']:g} m from the walls, {st['directions']:,} directions:")  # fmt: skip
    return head + "\n\n" + table(["scene", "model", "numbers / trace voxel", "p90 regret trace",
                                  "p90 regret position_trace", "p90 regret logdet", "Spearman trace",
                                  "Spearman position_trace", "Spearman logdet"], rows)  # fmt: skip


def visibility_ceiling(R):
    v = R("visibility_accuracy.json")
    parts = []
    for s, sres in v["scenes"].items():
        c = sres["spearman_ceiling"]
        l7 = sres["models"].get("harmonic_L7", {}).get("cone/trace", {}).get("spearman_median")
        parts.append(f"{s} {c['cone/trace']['median']:.3f} / {c['cone/logdet']['median']:.3f}"
                     + (f" (harmonic L = 7 trace: {l7:.3f})" if l7 is not None else ""))
    return "Spearman ceiling per scene (median over positions, cone, trace / logdet): " + "; ".join(parts) + "."


def visibility_targets(R, which="visibility_accuracy"):
    v = R(f"{which}.json")
    passed = [m for m, t in v["targets"].items() if t["pass"]]
    return (f"Target (some L <= 7: p90 regret <= 5 % for trace and logdet and Spearman > 0.99 on every scene): "
            f"{'PASS for ' + ', '.join(passed) if passed else 'MISS for every model'} "
            f"({len(v['targets'])} models checked).")


#: The scenario's default visibility model under its benchmark name (``field.visibility``: quadratic,
#: boundary value 0.6, ratio 0.6, fitted non-negative).
DEFAULT_VISIBILITY_MODEL = "quadratic_nonneg_b0.6_r0.6"
#: The non-negative field's targets: the matrix metrics rank the position error at <= -0.85 from
#: the field in every scene; p90 best-view regret <= 5 % for trace, position_trace and logdet at the
#: default model in every scene.
MATRIX_METRICS_RHO_TARGET = -0.85
REGRET_TARGET = 0.05


def mv_matrix_targets(R):
    d = R("metric_validity.json")
    scenes = _mv_scenes(d, "yaw")
    lines = []
    for m in ("logdet", "min_eig", "position_marginal", "position_crb", "position_trace"):
        vals = {s: d["scenes"][s]["attitudes"]["yaw"]["spearman"]["field"][m]["position_error"]["rho"] for s in scenes}
        held = [s for s, v in vals.items() if _finite(v) and v <= MATRIX_METRICS_RHO_TARGET]
        cells = ", ".join(f"{s} {v:+.3f}" for s, v in vals.items())
        verdict = "held in every scene" if len(held) == len(vals) else f"held in {len(held)} of {len(vals)} scenes"
        lines.append(f"- `{m}` from the field vs the position error (target <= {MATRIX_METRICS_RHO_TARGET}): "
                     f"{verdict} ({cells}).")
    return "\n".join(lines)


def visibility_regret_targets(R):
    v = R("visibility_accuracy.json")
    lines = []
    for key in ("cone/trace", "cone/position_trace", "cone/logdet"):
        vals = {s: r["models"][DEFAULT_VISIBILITY_MODEL][key]["regret_p90"] for s, r in v["scenes"].items()
                if DEFAULT_VISIBILITY_MODEL in r["models"]}
        held = [s for s, x in vals.items() if _finite(x) and x <= REGRET_TARGET]
        verdict = "held in every scene" if vals and len(held) == len(vals) else f"held in {len(held)} of {len(vals)} scenes"
        lines.append(f"- p90 best-view regret of `{key.split('/')[1]}` at the default model ({DEFAULT_VISIBILITY_MODEL}, "
                     f"target <= {pct(REGRET_TARGET, 0)}): {verdict} ("
                     + ", ".join(f"{s} {pct(x, 1)}" for s, x in vals.items()) + ").")
    return "\n".join(lines)


# ---------------------------------------------------------------- registry

#: Block generators: ``<!-- generated: NAME -->`` lines.
BLOCKS = {
    "fvp.machine": fvp_machine,
    "fvp.targets": fvp_targets,
    "fvp.table1": fvp_table1,
    "fvp.sweep": fvp_sweep,
    "fvp.reference": fvp_reference,
    "fvp.incremental": fvp_incremental,
    "mv.position_error": lambda R: mv_spearman(R, "position_error"),
    "mv.rotation_error": lambda R: mv_spearman(R, "rotation_error"),
    "mv.failure_rate": lambda R: mv_spearman(R, "failure_rate"),
    "mv.so3_position_error": lambda R: mv_spearman(R, "position_error", attitude="so3"),
    "mv.localization": mv_localization,
    "mv.degenerate": mv_degenerate,
    "mv.recommendation": mv_recommendation,
    "backends.table": backends_table,
    "backends.occlusion_table": backends_occlusion_table,
    "backends.facts": backends_facts,
    "real_map.facts": real_map_facts,
    "real_map.table": real_map_table,
    "scale.quick": lambda R: scale_table(R, "scale_quick"),
    "scale.full": lambda R: scale_table(R, "scale"),
    "trajectory.variants": trajectory_variants,
    "trajectory.targets": trajectory_targets,
    "trajectory.facts": trajectory_facts,
    "visibility.table": lambda R: visibility_table(R, "visibility_accuracy"),
    "visibility.unlimited_table": lambda R: visibility_table(R, "visibility_accuracy_unlimited_range"),
    "visibility.ceiling": visibility_ceiling,
    "visibility.targets": lambda R: visibility_targets(R, "visibility_accuracy"),
    "visibility.regret_targets": visibility_regret_targets,
    "mv.matrix_targets": mv_matrix_targets,
    "visibility.unlimited_targets": lambda R: visibility_targets(R, "visibility_accuracy_unlimited_range"),
}
for _run in PLANNING_RUNS:
    BLOCKS[f"planning.{_run}"] = lambda R, run=_run: planning_run(R, run)


def _fvp(R):
    return R("field_vs_pointcloud.json")["table1"]


def _mv(R):
    return R("metric_validity.json")


#: Inline values: ``{{ NAME }}``.
VALUES = {
    "fvp.speedup": lambda R: f"{_fvp(R)['speedup_field_vs_pointcloud']['trace_nearest_vs_cone']:.0f}x",
    "fvp.landmarks": lambda R: f"{_fvp(R)['n_landmarks']:,}",
    "fvp.slope": lambda R: f"{R('field_vs_pointcloud.json')['sweeps']['landmarks']['speedup_loglog_slope']:.2f}",
    "fvp.pc_us": lambda R: f"{1e6 / _fvp(R)['pointcloud_query']['trace_cone']['poses_per_s']:.2g} us",
    "fvp.trace_ns": lambda R: f"{1e9 * _fvp(R)['field_query']['trace_nearest']['min_s'] / _fvp(R)['n_poses']:.0f} ns",
    "mv.best": lambda R: _mv(R)["recommendation"]["metric"],
    "mv.field_position_trace_range": lambda R: _mv_range(_mv(R), "field", "position_trace"),
    "mv.exact_crb_range": lambda R: _mv_range(_mv(R), "exact", "position_crb"),
    "mv.field_crb_range": lambda R: _mv_range(_mv(R), "field", "position_crb"),
    "mv.exact_trace_range": lambda R: _mv_range(_mv(R), "exact", "trace"),
    "mv.field_trace_range": lambda R: _mv_range(_mv(R), "field", "trace"),
    "mv.degenerate_range": lambda R: _mv_degenerate_range(_mv(R)),
    "mv.bootstrap": lambda R: f"{_mv(R)['recommendation']['bootstrap_resamples']}",
    "mv.bootstrap_win": lambda R: pct(_mv(R)["recommendation"]["bootstrap_win_share"][_mv(R)["recommendation"]["metric"]]),
    "backends.ratio": lambda R: f"{R('planner_backends.json')['planning_time_ratio']:.1f}x",
    "trajectory.speed_min": lambda R: ratio_x(min(v["speed"]["ratio_per_iteration"]
                                                  for v in R("trajectory/trajectory.json")["summary"].values()), 0),
    "trajectory.speed_max": lambda R: ratio_x(max(v["speed"]["ratio_per_iteration"]
                                                  for v in R("trajectory/trajectory.json")["summary"].values()), 0),
    "real_map.n_colmap": lambda R: str(R("real_map.json")["n_colmap"]),
    "real_map.n_true": lambda R: str(R("real_map.json")["n_true"]),
}


def planning_brief(R, run, setting):
    """One sentence: a setting's localization result and paired counts in a planning run."""
    d = R(f"{run}/results.json")
    c = next(c for c in d["comparison"] if c["setting"] == setting)
    base = next(r for r in d["summary"] if r["setting"] == "length_only")
    aware = next(r for r in d["summary"] if r["setting"] == setting)
    par = [p for p in d["paired"] if p["setting"] == setting]
    n = sum(len(p["seeds"]) for p in par)
    return (f"median localization error -{pct(c['median_error_reduction'])}, failure rate "
            f"{pct(base['failure_rate'])} -> {pct(aware['failure_rate'])}, length ratio {f2(c['length_ratio'])} "
            f"(target >= 30 %, <= 0.5, <= 1.5x: {passmiss(c['pass'])}); paired 2x minimum information "
            f"{sum(p['field_holds'] for p in par)}/{n} seeds (field) and {sum(p['exact_holds'] for p in par)}/{n} (exact)")


def scale_brief(R, which):
    d = R(f"scale/{which}.json")
    b = d["builds"][-1]
    return (f"{d['site']['landmarks']:,} landmarks, {d['voxels'] / 1e6:.1f} M voxels: built in {b['seconds']:.0f} s on "
            f"{b['workers']} worker(s) ({b['seconds_per_reached_block']:.3f} s per reached block, peak "
            f"{max(b['peak_rss_per_worker_mib']):.0f} MiB per worker), {d['stored_bytes'] / 2**20:.0f} MiB on disk vs "
            f"{d['dense_bytes'] / 2**20:.0f} MiB dense")


VALUES.update({
    "planning.colmap_room": lambda R: planning_brief(R, "planning_colmap_room", "field_position_trace"),
    "scale.quick": lambda R: scale_brief(R, "scale_quick"),
    "scale.full": lambda R: scale_brief(R, "scale"),
})


def maximin_brackets(R):
    """The lattice max-min and the upper bound per example, from the trajectory benchmark."""
    S = R("trajectory/trajectory.json")["summary"]
    return ", ".join(f"{k} {g3(v['maximin']['value'])} to {g3(v['maximin'].get('upper_bound'))}"
                     for k, v in S.items() if v.get("maximin"))


VALUES.update({
    "trajectory.maximin_brackets": maximin_brackets,
})


# ---------------------------------------------------------------- real localizer (benchmarks/localizer.py)

LOCALIZER_JSON = "localizer.json"


def _heldmark(v):
    return "n/a (no failures to cut)" if v is None else passmiss(v)


def _loc_median(values):
    v = sorted(x for x in values if _finite(x))
    if not v:
        return float("nan")
    m = len(v) // 2
    return v[m] if len(v) % 2 else (v[m - 1] + v[m]) / 2


def localizer_facts(R):
    d = R(LOCALIZER_JSON)
    o, m = d["options"], d["machine"]
    scenes = d["scenes"]
    cams = sorted({f"{s['camera']['localizer'][0]}x{s['camera']['localizer'][1]}" for s in scenes})
    maps = "; ".join(f"{s['scene']}: {s['reconstruction']['registered_images']} of {s['reconstruction']['images']} "
                     f"survey images registered, {s['reconstruction']['points']} points ({s['map_points']} in the "
                     f"map after the scenario's track filter), alignment "
                     f"{1e3 * s['reconstruction']['alignment_residual_rms_m']:.1f} mm rms, points "
                     f"{1e3 * s['reconstruction']['surface_distance']['median_m']:.1f} mm (median) from the surfaces"
                     for s in scenes)  # fmt: skip
    load = m.get("load_average_at_start") or m.get("load_average")
    done = "" if d.get("complete", True) else (f" The run was cut short: {len(scenes)} of "
                                                f"{len(d.get('scenes_asked', []))} scenes finished.")  # fmt: skip
    return (f"Recorded run ({'quick' if d['quick'] else 'full'}): seeds {', '.join(map(str, o['seeds']))}; "
            f"`max_iterations` {o['max_iterations']}; the real localizer's images {', '.join(cams)} px (the "
            f"scenario camera's intrinsics scaled); poses every {o['spacing']:g} m along each path; "
            f"{o['poses']} random collision-free poses per scene; {m['cpu_count']} cores, load average "
            f"{', '.join(f'{x:.1f}' for x in load)} at the start; pycolmap {d['versions'].get('pycolmap')}, "
            f"numpy {d['versions'].get('numpy')}; {d['wall_time_s']:.0f} s in all.{done} Maps: {maps}.")


def localizer_table(R):
    d = R(LOCALIZER_JSON)
    rows = []
    for s in d["scenes"]:
        for k, v in s["summary"]["settings"].items():
            fails = ", ".join(f"{n} {c}" for c, n in v["real_failures"].items()) or "none"
            rows.append([s["scene"], k.replace("_", " "), v["runs"], v["poses"], f2(v["path_length_m"]),
                         pct(v["real_failure_rate"], 1), g3(1e3 * v["real_median_error_m"]),
                         g3(v["real_median_inliers"]), fails, pct(v["simulated_failure_rate"], 1),
                         g3(1e3 * v["simulated_median_error_m"])])  # fmt: skip
    return table(["scene", "plan", "paths", "poses", "length (m, mean)", "real: failure rate", "real: median error (mm)",
                  "real: median inliers", "real: failures", "simulated: failure rate",
                  "simulated: median error (mm)"], rows)  # fmt: skip


def localizer_targets(R):
    d = R(LOCALIZER_JSON)
    T = d["targets"]
    rows = []
    for s in d["scenes"]:
        t = s["summary"]["targets"]
        sp = s.get("poses", {}).get("spearman", {})
        re_, rs = sp.get("field_vs_real_error", [float("nan"), 0]), sp.get("field_vs_real_success", [float("nan"), 0])
        for loc in ("real", "simulated"):
            x = t[loc]
            rows.append([s["scene"], loc, f"{pct(x['failure_rate_cut'])} ({_heldmark(x['failure_rate_cut_held'])})",
                         f"{pct(x['median_error_cut'])} ({passmiss(x['median_error_cut_held'])})",
                         f"{ratio_x(t['length_ratio'], 2)} ({passmiss(t['length_ratio_held'])})",
                         f"{signed2(re_[0])} ({passmiss(t['rho_error_held'])})" if loc == "real" else "",
                         f"{signed2(rs[0])} ({passmiss(t['rho_success_held'])})" if loc == "real" else ""])  # fmt: skip
    return table(["scene", "localizer", f"failure rate cut (>= {pct(T['failure_rate_cut'])})",
                  f"median error cut (>= {pct(T['median_error_cut'])})",
                  f"length ratio (<= {T['length_ratio_max']:g}x)", f"rho field vs real error (abs >= {T['abs_rho_min']:g})",
                  f"rho field vs real success (abs >= {T['abs_rho_min']:g})"], rows)  # fmt: skip


def localizer_correlation(R):
    d = R(LOCALIZER_JSON)
    rows = []
    for s in d["scenes"]:
        p = s.get("poses")
        if not p:
            continue
        sp = p["spearman"]
        real = p["real"]["summary"]
        rows.append([s["scene"], p["n"], pct(real["success_rate"], 1), f"{signed2(sp['field_vs_real_error'][0])} "
                     f"(n {sp['field_vs_real_error'][1]})", signed2(sp["field_vs_real_success"][0]),
                     signed2(sp["field_vs_real_inliers"][0]), signed2(sp["field_vs_simulated_error"][0]),
                     signed2(sp["field_vs_simulated_success"][0]), pct(1 - p["simulated_failure_rate"], 1),
                     signed2(sp["real_inliers_vs_real_error"]), signed2(sp["nearest_map_point_vs_real_success"]),
                     signed2(sp["map_points_in_range_vs_real_success"])])  # fmt: skip
    return table(["scene", "poses", "real: localized", "field vs real error", "field vs real success",
                  "field vs real inliers", "field vs simulated error", "field vs simulated success",
                  "simulated: localized", "real inliers vs real error", "nearest map point vs real success",
                  "map points in range vs real success"], rows)  # fmt: skip


def localizer_why(R):
    """Per scene and setting: what the failing poses of the real localizer look like."""
    d = R(LOCALIZER_JSON)
    rows = []
    for s in d["scenes"]:
        groups = {k: [r for r in s["runs"] if r["setting"] == k and "real" in r] for k in ("length_only", "aware")}
        if s.get("poses"):
            groups["random poses"] = [{"real": s["poses"]["real"]}]
        for k, runs in groups.items():
            pp = [r["real"]["per_pose"] for r in runs]
            st = [x for p in pp for x in p["status"]]
            pick = lambda key, ok, pp=pp: [v for p in pp for v, x in zip(p[key], p["status"]) if (x == "ok") == ok]  # noqa: E731
            n_fail = sum(x != "ok" for x in st)
            rows.append([s["scene"], k.replace("_", " "), len(st), n_fail,
                         g3(_loc_median(pick("n_keypoints", True))), g3(_loc_median(pick("n_keypoints", False))),
                         g3(_loc_median(pick("n_matches", True))), g3(_loc_median(pick("n_matches", False))),
                         g3(_loc_median(pick("n_inliers", True))), g3(_loc_median(pick("n_inliers", False))),
                         f2(_loc_median(pick("nearest_map_point_m", True))),
                         f2(_loc_median(pick("nearest_map_point_m", False))),
                         g3(_loc_median(pick("map_points_in_range", True))),
                         g3(_loc_median(pick("map_points_in_range", False)))])  # fmt: skip
    return table(["scene", "poses of", "poses", "failed", "keypoints ok", "keypoints failed", "matches ok",
                  "matches failed", "inliers ok", "inliers failed", "nearest map point ok (m)",
                  "nearest map point failed (m)", "map points in range ok", "map points in range failed"], rows)


BLOCKS.update({
    "localizer.facts": localizer_facts,
    "localizer.table": localizer_table,
    "localizer.targets": localizer_targets,
    "localizer.correlation": localizer_correlation,
    "localizer.why": localizer_why,
})


def localizer_verdict(R):
    """One line per scene: which of the issue's targets held with the real localizer."""
    d = R(LOCALIZER_JSON)
    names = {"failure": "failure rate cut", "median": "median error cut", "length": "length ratio",
             "rho_error": "|rho| vs error", "rho_success": "|rho| vs success"}  # fmt: skip
    lines = []
    for s in d["scenes"]:
        t = s["summary"]["targets"]
        held = {"failure": t["real"]["failure_rate_cut_held"], "median": t["real"]["median_error_cut_held"],
                "length": t["length_ratio_held"], "rho_error": t["rho_error_held"],
                "rho_success": t["rho_success_held"]}  # fmt: skip
        ok = [names[k] for k, v in held.items() if v]
        miss = [names[k] for k, v in held.items() if v is False]
        na = [names[k] + " (the length-only plans never failed)" for k, v in held.items() if v is None]
        lines.append(f"- **{s['scene']}**: held: {', '.join(ok) or 'none'}; missed: {', '.join(miss) or 'none'}"
                     + (f"; not applicable: {', '.join(na)}" if na else "") + ".")
    return "\n".join(lines)


BLOCKS["localizer.verdict"] = localizer_verdict


# ---------------------------------------------------------------- field models vs the real localizer (benchmarks/localizer_models.py)

LOCALIZER_MODELS_JSON = "localizer_models.json"


def _lm_cell(v):
    """``success / error / inliers`` rho of one metric, or n/a."""
    if not v:
        return "n/a"
    return f"{signed2(v['success'])} / {signed2(v['error'])} / {signed2(v['inliers'])}"


def localizer_models_facts(R):
    d = R(LOCALIZER_MODELS_JSON)
    w, src = d["window_parameters"], d["source"]
    poses = ", ".join(f"{s['scene']} {s['poses']} poses ({s['localized']} localized)" for s in d["scenes"])
    return (f"Recorded run ({'quick' if d['quick'] else 'full'}): the stored poses and real outcomes of "
            f"`{src['results']}` (revision {str(src.get('revision'))[:10]}): {poses}. Matchable windows: scale ratio "
            f"{w['scale_ratio']:g}, viewing-angle margin {w['max_angle_deg']:g} deg, fixed from {w['fixed_from']}; the "
            f"near cut-offs were picked on the {d['min_range_picked_on']} (the other scenes are held out for them). "
            f"Fields built for: {', '.join(d['field_models'])}. {d['wall_time_s']:.0f} s in all.")


def localizer_models_position_trace(R):
    """Per scene and model: ``position_trace`` against the real localizer, point cloud and field."""
    d = R(LOCALIZER_MODELS_JSON)
    rows = []
    for s in d["scenes"]:
        for name, e in s["models"].items():
            pc, f = e["point_cloud"]["position_trace"], (e.get("field") or {}).get("position_trace")
            held = f is not None and abs(f["success"]) >= 0.6 and abs(f["error"]) >= 0.6
            rows.append([s["scene"], name, _lm_cell(pc), _lm_cell(f), passmiss(held) if f else "n/a",
                         g3(e["in_view"]["median_localized"]), g3(e["in_view"]["median_failed"])])  # fmt: skip
    return table(["scene", "model", "point cloud: rho success / error / inliers",
                  "field: rho success / error / inliers", "field: |rho| >= 0.6 both",
                  "matchable in view, localized (median)", "matchable in view, failed (median)"], rows)


def localizer_models_metrics(R):
    """Every metric, for today's model and the matchable windows, field and point cloud."""
    d = R(LOCALIZER_MODELS_JSON)
    rows = []
    for s in d["scenes"]:
        for name in ("today", "matchable"):
            e = s["models"].get(name)
            if e is None:
                continue
            for metric, pc in e["point_cloud"].items():
                f = (e.get("field") or {}).get(metric)
                rows.append([s["scene"], name, f"`{metric}`", _lm_cell(f), _lm_cell(pc)])
    return table(["scene", "model", "metric", "field: rho success / error / inliers",
                  "point cloud: rho success / error / inliers"], rows)


def localizer_models_judge(R):
    """Per scene and built field: the best metric by the mean of rho(success) and -rho(error)."""
    d = R(LOCALIZER_MODELS_JSON)
    rows = []
    for scene, row in d["judge"].items():
        for key, v in row.items():
            if not key.endswith("/field"):
                continue
            rows.append([scene, key.split("/")[0], f"`{v['best_metric']}`", signed2(v["best_score"]),
                         signed2(v["position_trace_score"]), passmiss(v["target_held"])])
    return table(["scene", "model (field)", "best metric", "its score", "`position_trace` score",
                  "`position_trace` |rho| >= 0.6 both"], rows)


def localizer_models_why(R):
    """Per scene and model: the failed poses whose image holds no landmark the model counts."""
    d = R(LOCALIZER_MODELS_JSON)
    rows = []
    for s in d["scenes"]:
        failed = s["poses"] - s["localized"]
        for name in ("today", "unlimited_range", "matchable"):
            e = s["models"].get(name)
            if e is None:
                continue
            iv = e["in_view"]
            rows.append([s["scene"], name, s["poses"], failed, iv["zero_in_view_failed"], iv["zero_in_view_localized"],
                         g3(iv["median_localized"]), g3(iv["median_failed"]),
                         f"{signed2(iv['rho']['success'])} / {signed2(iv['rho']['error'])}"])  # fmt: skip
    return table(["scene", "model", "poses", "failed", "failed, none in view", "localized, none in view",
                  "in view, localized (median)", "in view, failed (median)",
                  "count in view: rho success / error"], rows)


def localizer_models_map(R):
    """Per scene: from where the map's tracks saw its points, against the field's range."""
    d = R(LOCALIZER_MODELS_JSON)
    rows = []
    for s in d["scenes"]:
        m = s["map"]
        p3 = lambda v: " / ".join(f2(x) for x in v)  # noqa: E731
        rows.append([s["scene"], s["landmarks"], p3(m["observation_min_distance_m_p5_50_95"]),
                     p3(m["observation_max_distance_m_p5_50_95"]), p3(m["observation_spread_deg_p5_50_95"]),
                     g3(m["survey_focal_px"]), g3(s["localizer_focal_px"]), g3(m["camera_max_range_m"])])  # fmt: skip
    return table(["scene", "points", "nearest observer (m, p5 / median / p95)", "farthest observer (m)",
                  "spread of the observations (deg)", "survey focal (px)", "localizer focal (px)",
                  "field range today (m)"], rows)


#: The planning runs with and without the matchable windows (``benchmarks/localizer.py``, same seeds).
LOCALIZER_PLANNING_RUNS = (("without windows", "localizer_baseline_2seeds.json"),
                           ("matchable windows", "localizer_matchable.json"))


def localizer_models_planning(R):
    """Length-only vs aware plans with the real localizer, the field without and with the windows."""
    rows = []
    for label, name in LOCALIZER_PLANNING_RUNS:
        d = R(name)
        for s in d["scenes"]:
            t = s["summary"]["targets"]
            for k, v in s["summary"]["settings"].items():
                aware = k == "aware"
                rows.append([s["scene"], label, k.replace("_", " "), v["runs"], v["poses"], f2(v["path_length_m"]),
                             pct(v["real_failure_rate"], 1), g3(1e3 * v["real_median_error_m"]),
                             g3(v["real_median_inliers"]),
                             pct(t["real"]["failure_rate_cut"]) if aware else "",
                             pct(t["real"]["median_error_cut"]) if aware else "",
                             ratio_x(t["length_ratio"], 2) if aware else ""])  # fmt: skip
    return table(["scene", "field", "plan", "paths", "poses", "length (m, mean)", "real: failure rate",
                  "real: median error (mm)", "real: median inliers", "failure rate cut", "median error cut",
                  "length ratio"], rows)


def localizer_models_planning_facts(R):
    parts = []
    for label, name in LOCALIZER_PLANNING_RUNS:
        d = R(name)
        o = d["options"]
        parts.append(f"{label}: `{name}`, scenes {', '.join(d['scenes_asked'])}, seeds "
                     f"{', '.join(map(str, o['seeds']))}, `max_iterations` {o['max_iterations']}, poses every "
                     f"{o['spacing']:g} m, images {d['scenes'][0]['camera']['localizer'][0]}x"
                     f"{d['scenes'][0]['camera']['localizer'][1]} px, revision {str(d.get('revision'))[:10]}, "
                     f"{d['wall_time_s']:.0f} s")  # fmt: skip
    return "Recorded runs: " + "; ".join(parts) + "."


BLOCKS.update({
    "localizer_models.planning": localizer_models_planning,
    "localizer_models.planning_facts": localizer_models_planning_facts,
    "localizer_models.map": localizer_models_map,
    "localizer_models.why": localizer_models_why,
    "localizer_models.facts": localizer_models_facts,
    "localizer_models.position_trace": localizer_models_position_trace,
    "localizer_models.metrics": localizer_models_metrics,
    "localizer_models.judge": localizer_models_judge,
})


def render_table(R):
    """The renderer's speed (``benchmarks/results/render.json``)."""
    d = R("render.json")
    m = d.get("machine", {})
    rows = [[d["scenario"].split("/")[-1], f"{d['width']}x{d['height']}", d["images"], d["engine"],
             g3(d["images_per_s_median"]), g3(d["images_per_s_best"]), g3(d["target_images_per_s"]),
             passmiss(d["target_met"]), d.get("sift_keypoints", "n/a"),
             g3((m.get("load_average_1min_before_after") or m.get("loadavg_1_5_15") or [None])[0])]]
    return table(["scene", "image", "images", "engine", "images/s (median)", "images/s (best)", "target",
                  "target met", "SIFT keypoints (first image)", "load average (1 min)"], rows)


def nonnegative_cost_table(R):
    """Fit, build and query cost of the non-negative visibility (``benchmarks/results/nonnegative_cost.json``)."""
    d = R("nonnegative_cost.json")
    t = d["targets"]
    rows = []
    for name, r in d["scenes"].items():
        s, n = r["signed"], r["nonnegative"]
        rows.append([name, n["visibility"], n["kernel"], f"{s['fit_s'] * 1e3:.1f}", f"{n['fit_s'] * 1e3:.1f}",
                     g3(s["build_s"]), g3(n["build_s"]), f"{r['build_ratio']:.2f}x ({passmiss(r['build_held'])})",
                     g3(s["query_mps"]), g3(n["query_mps"]), f"{r['query_ratio']:.2f}x ({passmiss(r['query_held'])})"])
    head = (f"{d['poses']:,} random poses per scene, best of {d['repeats']} alternating builds and query batches; "
            f"targets: build within {t['build_ratio_max']:g}x, query at least {t['query_ratio_min']:g}x of the signed "
            f"fit's; load average {d['load_average_before'][0]:.1f} before, {d['load_average_after'][0]:.1f} after.")
    return head + "\n\n" + table(["scene", "visibility", "kernel", "fit signed (ms)", "fit non-negative (ms)",
                                   "build signed (s)", "build non-negative (s)", "build ratio", "query signed (M/s)",
                                   "query non-negative (M/s)", "query ratio"], rows)  # fmt: skip


def occlusion_build_table(R):
    """Build cost and effect of ``field.occlusion`` (``benchmarks/results/occlusion_build.json``)."""
    d = R("occlusion_build.json")
    rows = []
    for name, sc in d["scenes"].items():
        for vs, r in sc["voxel_sizes"].items():
            per_ray = r.get("per_ray", {}).get("rays_per_s")
            rows.append([name, vs, r["voxels"], g3(r["plain"]["build_s"]), g3(r["occlusion"]["build_s"]),
                         g3(r["occlusion"]["rays"] / 1e6), g3(r["occlusion"]["rays_per_s"] / 1e6),
                         g3(per_ray / 1e6 if _finite(per_ray) else None),
                         f2(r["plain"]["spearman"]), f2(r["occlusion"]["spearman"]), signed2(r["spearman_gain"])])
    return table(["scene", "voxel (m)", "voxels", "build s (plain)", "build s (occlusion)", "M rays",
                  "M rays/s (packets)", "M rays/s (per ray)", "Spearman (plain)", "Spearman (occlusion)", "gain"],
                 rows)


def occlusion_build_facts(R):
    d = R("occlusion_build.json")
    exact = ", ".join(f"{k} {f2(v['spearman_exact_without_vs_with_occlusion'])}" for k, v in d["scenes"].items())
    per_ray = d.get("rays_per_s_per_ray_pass")
    load = d.get("load_average", {}).get("start")
    speed = (f"; the per-ray pass it replaces, on the same rays in the same run: {g3(per_ray / 1e6)} M rays/s "
             f"({ratio_x(d['rays_per_s'] / per_ray)} faster)" if _finite(per_ray) and per_ray > 0 else "")
    same = [r.get("per_ray", {}).get("same_field") for sc in d["scenes"].values() for r in sc["voxel_sizes"].values()]
    same_txt = "; both passes built the same fields" if same and all(same) else ""
    load_txt = f"; load average at the start {g3(load[0])} on {d['settings']['cpus']} cores" if load else ""
    return (f"- Visibility pass: {g3(d['rays_per_s'] / 1e6)} M rays/s overall with 8-ray packets (target "
            f"{g3(d['target_rays_per_s'] / 1e6)} M: {passmiss(d['rays_per_s'] >= d['target_rays_per_s'])}){speed}"
            f"{same_txt}{load_txt}, {d['settings']['poses']} poses per scene, reference: {d['reference']}.\n"
            f"- The exact reference itself barely changes with occlusion (Spearman of the point cloud without vs "
            f"with): {exact}.")


def occlusion_planning_table(R):
    """Planning on the warehouse with fields built without / with occlusion
    (``benchmarks/results/occlusion_build_planning.json``)."""
    d = R("occlusion_build_planning.json")
    rows = []
    for vs, r in d["voxel_sizes"].items():
        for key in ("plain", "occlusion"):
            s = r[key]["summary"]
            rows.append([vs, key, f"{s['solved']}/{s['runs']}", g3(s["exact_mean"]), g3(s["exact_min"]),
                         pct(s["loc_failure_rate"], 1), g3(s["loc_median"]), g3(s["loc_p90"]),
                         g3(s["path_length"]), r["verdict"] if key == "occlusion" else ""])
    return table(["voxel (m)", "build", "solved", "exact position_trace (mean)", "exact position_trace (min)",
                  "localizer failures", "median error (m)", "p90 error (m)", "path length (m)", "verdict"], rows)


def occlusion_planning_facts(R):
    d = R("occlusion_build_planning.json")
    st = d["settings"]
    parts = []
    for vs, r in d["voxel_sizes"].items():
        gains = r["paired_exact_mean_gain"]
        spread = f"{pct(min(gains), 1)} .. {pct(max(gains), 1)}" if gains else "n/a"
        parts.append(f"{vs} m: {r['verdict']} (per seed, the exact information along the path changes by {spread})")
    return (f"- {d['scene']}, {st['planner']}, {len(st['seeds'])} seeds, {st['max_iterations']} iterations each, "
            f"{d['landmarks']} landmarks; verdict first by the localizer (pooled failure rate beyond "
            f"{pct(st['failure_margin'], 0)}), else by the exact information (beyond {pct(st['info_margin'], 0)}).\n"
            f"- {'; '.join(parts)}.")


def identical_output_facts(R):
    d = R("identical_output.json")
    failed = sorted({j["job"] for side in d["jobs"].values() for j in side if j["returncode"] not in (0, 2)})
    lines = [f"- Compared: `{d['base']}` (base) and `{d['head']}` (head), {d['outputs_compared']} outputs of "
             f"{len(d['examples'])} examples and the quick modes of {', '.join(d['benchmarks'])}; "
             f"{d['iterations']} planner iterations per plan.",
             f"- Floats not bitwise equal: {d['floats_not_bitwise_equal']}; differences beyond rtol "
             f"{d['float_rtol']:g}: {len(d['differences'])}"
             + (" (" + "; ".join(f"`{x}`" for x in d["differences"]) + ")" if d["differences"] else "") + "."]
    if failed:
        lines.append(f"- Jobs that failed on a side (the same on both when the example is missing there): "
                     f"{', '.join(failed)}.")
    return "\n".join(lines)


def identical_output_table(R):
    """Per example and benchmark: the jobs' exit status on each side."""
    d = R("identical_output.json")
    base = {j["job"]: j["returncode"] for j in d["jobs"]["base"]}
    head = {j["job"]: j["returncode"] for j in d["jobs"]["head"]}
    rows = [[job, base.get(job, "n/a"), head.get(job, "n/a")] for job in dict.fromkeys([*base, *head])]
    return table(["job", "exit status (base)", "exit status (head)"], rows)


BLOCKS.update({
    "identical_output.table": identical_output_table,
    "render.table": render_table,
    "nonnegative_cost.table": nonnegative_cost_table,
    "occlusion_build.table": occlusion_build_table,
    "occlusion_build.facts": occlusion_build_facts,
    "occlusion_build.planning_table": occlusion_planning_table,
    "occlusion_build.planning_facts": occlusion_planning_facts,
    "identical_output.facts": identical_output_facts,
})


# ---------------------------------------------------------------- rendering


def render(text, results=RESULTS):
    """``text`` with every placeholder filled from the JSON in ``results``; raises :class:`GenerationError`."""
    R = Results(results)

    def block(m):
        fn = BLOCKS.get(m.group(1))
        if fn is None:
            raise GenerationError(f"unknown generated block {m.group(1)!r} (known: {', '.join(sorted(BLOCKS))})")
        try:
            return fn(R)
        except (KeyError, TypeError, IndexError, ZeroDivisionError) as e:
            raise GenerationError(f"generated block {m.group(1)!r}: {type(e).__name__}: {e}") from e

    def value(m):
        fn = VALUES.get(m.group(1))
        if fn is None:
            raise GenerationError(f"unknown generated value {m.group(1)!r} (known: {', '.join(sorted(VALUES))})")
        try:
            return fn(R)
        except (KeyError, TypeError, IndexError, ZeroDivisionError) as e:
            raise GenerationError(f"generated value {m.group(1)!r}: {type(e).__name__}: {e}") from e

    return VALUE_RE.sub(value, BLOCK_RE.sub(block, text))


def benchmark_pictures(results=RESULTS):
    """Every ``*.png`` under the results folder, as paths relative to the repository root."""
    return sorted(p.relative_to(ROOT).as_posix() for p in Path(results).rglob("*.png"))


# ---------------------------------------------------------------- MkDocs hooks


def on_files(files, config):
    """Add the benchmark pictures to the site at ``benchmarks/results/...`` (beside the benchmark pages)."""
    from mkdocs.structure.files import File

    for rel in benchmark_pictures():
        files.append(File(rel, src_dir=str(ROOT), dest_dir=config["site_dir"],
                          use_directory_urls=config["use_directory_urls"]))  # fmt: skip
    return files


def on_page_markdown(markdown, page, config, files):
    from mkdocs.exceptions import PluginError

    try:
        return render(markdown)
    except GenerationError as e:
        raise PluginError(f"{page.file.src_uri}: {e}") from e


# ---------------------------------------------------------------- script


def main(argv=None):
    ap = argparse.ArgumentParser(description="Render the benchmark pages (docs/benchmarks/*.md) from the JSON.")
    ap.add_argument("--out", required=True, help="folder for the rendered pages")
    ap.add_argument("--results", default=str(RESULTS), help="benchmark results folder")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for page in sorted(PAGES.glob("*.md")):
        try:
            text = render(page.read_text(encoding="utf-8"), args.results)
        except GenerationError as e:
            print(f"{page.name}: {e}", file=sys.stderr)
            return 1
        (out / page.name).write_text(text, encoding="utf-8")
    return 0



# ---------------------------------------------------------------- growth (benchmarks/growth.py)

GROWTH_JSON = "growth.json"


def _growth_size(site):
    x, y, z = site["size_m"]
    return f"{x:g} x {y:g} x {z:g}"


def _growth_blocks(site):
    """``in range / all`` blocks of a site (from any of its builds; n/a when none was built)."""
    b = next((b for b in site["builds"] if not b.get("skipped")), None)
    return f"{b['reached_blocks']} / {b['blocks']}" if b else "n/a"


def growth_table(R):
    """One row per site and worker count: build time, speed-up, peak memory per worker, bytes stored, load."""
    d = R(GROWTH_JSON)
    rows = []
    for site in d["sites"]:
        speedup = d["growth"]["by_scale"].get(str(site["scale"]), {}).get("speedup", {})
        for b in site["builds"]:
            head = [f"{site['scale']}x", _growth_size(site), f"{site['landmarks']:,}", _growth_blocks(site),
                    b["workers"]]  # fmt: skip
            if b.get("skipped"):
                rows.append(head + ["not run", "", "", "", ""])
                continue
            load = f"{g3(b['load_before'][0])} / {g3(b['load_after'][0])}" if b.get("load_before") else "n/a"
            rows.append(head + [f"{b['seconds']:.1f}", ratio_x(speedup.get(str(b["workers"])), 2),
                                f"{b['peak_rss_max_mib']:.0f}", f"{b['stored_bytes'] / 2**20:.1f}", load])  # fmt: skip
    return table(["site", "size (m)", "landmarks", "blocks (in range / all)", "workers", "build (s)",
                  "speed-up over 1 worker", "peak RSS per worker (MiB, max)", "stored (MiB)",
                  "load average (1 min, before / after)"], rows)


def growth_ratios(R):
    """Per worker count: the build time, bytes stored and peak memory at each site over the smallest's."""
    d = R(GROWTH_JSON)
    scales = [str(s["scale"]) for s in d["sites"]]
    rows = []
    for w, g in d["growth"]["by_workers"].items():
        if len(g["time_ratio"]) < 2:  # this worker count built one site only: no growth to show
            continue
        base = g["base_scale"]
        cells = [w]
        for key in ("time_ratio", "bytes_ratio", "peak_rss_ratio"):
            cells.append(", ".join(f"{k}x: {ratio_x(g[key][k], 2)}" for k in scales if k in g[key] and k != str(base)))
        cells.append(f2(g["time_exponent"]) if g["time_exponent"] is not None else "n/a")
        rows.append(cells)
    return table(["workers", "build time over the 1x site's", "bytes stored over the 1x site's",
                  "peak RSS per worker over the 1x site's", "k in time ~ area^k"], rows)


def growth_facts(R):
    d = R(GROWTH_JSON)
    m, v = d["machine"], d.get("versions", {})
    skipped = ", ".join(f"{s}x on {w} worker{'s' if w > 1 else ''}" for s, w in d.get("skipped", [])) or "none"
    vers = ", ".join(f"{k} {v[k]}" for k in ("numpy", "numba", "distributed", "zarr") if v.get(k))
    load = m.get("load_at_start")
    return (f"Recorded run ({'quick' if d['quick'] else 'full'}{'' if d.get('complete') else ', incomplete'}): "
            f"{m.get('cpu') or m['platform'] + ', ' + str(m['cpu_count']) + ' cores'}; {vers}; base site "
            f"{d['base_site']['size_m'][0]:g} x {d['base_site']['size_m'][1]:g} x {d['base_site']['size_m'][2]:g} m, "
            f"{d['base_site']['landmarks']:,} landmarks; builds left out: {skipped}; the load average at the start "
            f"{g3(load[0]) if load else 'n/a'}; {d.get('wall_time_s', 0):.0f} s in all.")


def _growth_value(key, scale, workers):
    """A value of the growth on ``workers`` workers: ``key`` a ratio at ``scale`` (``"max"``: the
    largest site built), ``"time_exponent"``, or ``"max_scale"`` (that largest site, ``16x``)."""
    def get(R):
        g = R(GROWTH_JSON)["growth"]["by_workers"].get(str(workers))
        if g is None:
            return "n/a"
        if key == "time_exponent":
            return f2(g["time_exponent"]) if g["time_exponent"] is not None else "n/a"
        top = str(max(int(k) for k in g["time_ratio"]))
        if key == "max_scale":
            return f"{top}x"
        v = g[key].get(top if scale == "max" else str(scale))
        return ratio_x(v, 2) if v is not None else "n/a"

    return get


def _growth_site_value(key, workers):
    """On the smallest site, ``workers`` workers against 1: ``speedup`` (1 worker's build time over
    theirs) or ``task_time`` (their tasks' summed time over 1 worker's: above 1, the cores were
    shared)."""
    def get(R):
        site = R(GROWTH_JSON)["sites"][0]
        by = {b["workers"]: b for b in site["builds"] if not b.get("skipped")}
        if 1 not in by or workers not in by:
            return "n/a"
        if key == "speedup":
            return ratio_x(by[1]["seconds"] / by[workers]["seconds"], 2)
        return ratio_x(by[workers]["task_seconds_total"] / by[1]["task_seconds_total"], 2)

    return get


BLOCKS.update({"growth.table": growth_table, "growth.ratios": growth_ratios, "growth.facts": growth_facts})
for _w in (1, 2, 4):
    VALUES[f"growth.exponent.{_w}"] = _growth_value("time_exponent", None, _w)
    VALUES[f"growth.max_scale.{_w}"] = _growth_value("max_scale", None, _w)
    VALUES[f"growth.speedup.1x.{_w}"] = _growth_site_value("speedup", _w)
    VALUES[f"growth.task_time.1x.{_w}"] = _growth_site_value("task_time", _w)
    for _s, _name in ((4, "4x"), (16, "16x"), ("max", "max")):
        VALUES[f"growth.time.{_name}.{_w}"] = _growth_value("time_ratio", _s, _w)
        VALUES[f"growth.bytes.{_name}.{_w}"] = _growth_value("bytes_ratio", _s, _w)
        VALUES[f"growth.rss.{_name}.{_w}"] = _growth_value("peak_rss_ratio", _s, _w)


# ---------------------------------------------------------------- speed (rrt_throughput, cold_start)


def _load_text(before, after):
    return f"load average {before[0]:.1f} before, {after[0]:.1f} after"


def rrt_throughput_table(R):
    """RRT* iterations/s in the room, the three configurations of one run (``rrt_throughput.json``)."""
    d = R("rrt_throughput.json")
    rows = []
    for name, s in d["summary"].items():
        c = d["configs"][name]
        rows.append([name, c.get("rewiring", "the default (radius, factor 2)"),
                     "yes" if c.get("fast_callbacks", True) else "no", f"{s['rate_median']:.0f}", f"{s['rate_min']:.0f}",
                     f"{s['motion_costs_per_iteration']:.1f}", f"{s['motion_checks_per_iteration']:.2f}",
                     f"{s['cost_median']:.4f}", f"{s['solved']} of {len(d['seeds'])}"])
    head = (f"{d['scenario']}, {len(d['seeds'])} seeds, {d['iterations']} iterations each, configurations interleaved "
            f"by seed in one process; {_load_text(d['load_average_before'], d['load_average_after'])}; "
            f"target {d['targets']['rate_min']:.0f} iterations/s: {passmiss(d['rate_held'])}.")
    return head + "\n\n" + table(["configuration", "rewiring", "fast callbacks", "iterations/s (median)",
                                   "iterations/s (min)", "edge costs / iteration", "motion checks / iteration",
                                   "cost (median)", "solved"], rows)  # fmt: skip


def rrt_throughput_sameness(R):
    """The exact and the distribution sameness checks, and the fixed-time comparison."""
    d = R("rrt_throughput.json")
    sm = d["sameness"]
    t = d["targets"]
    lines = [f"- Same plans (fast callbacks vs today, same seed and iterations): {sm['exact']['identical']} of "
             f"{sm['exact']['seeds']} seeds give identical path states ({passmiss(sm['exact']['held'])})."]
    for key, v in sm["distribution"].items():
        lines.append(f"- {key.replace('_', ' ')}: median {g4(v['today_median'])} today, {g4(v['new_median'])} new "
                     f"(ratio {v['median_ratio']:.4f}); Mann-Whitney p = {v['mannwhitney_p']:.2f}.")
    lines.append(f"- The distribution check (p > {t['same_p_min']:g}, cost and length medians within "
                 f"{100 * t['same_median_rtol']:g} %): {passmiss(sm['distribution_held'])}.")
    tb = d.get("time_budget")
    if tb:
        lines.append(f"- Within {d['time_budget_s']:g} s: median {tb['iterations_median']['today']:.0f} iterations "
                     f"today, {tb['iterations_median']['new']:.0f} new; the new configuration's plan is cheaper on "
                     f"{tb['new_cheaper']} seeds, today's on {tb['today_cheaper']} ({tb['ties']} ties).")
    return "\n".join(lines)


def rrt_throughput_breakdown(R):
    """Microseconds per edge cost and motion check, before and after."""
    d = R("rrt_throughput.json")
    b = d["breakdown"]
    names = (("state_reads_us", "two OMPL state reads"), ("kernel_us", "edge-cost kernel"),
             ("wrapper_us", "Python wrapper"), ("motion_cost_from_cpp_us", "motionCost called from OMPL"),
             ("motion_check_us", "one motion check"))
    rows = [[label, f"{b['before'][k]:.2f}", f"{b['after'][k]:.2f}"] for k, label in names]
    per = d["per_iteration_ms"]
    rows += [[f"per iteration, {k.replace('_', ' ')} (ms)", f"{per['today'][k]:.3f}", f"{per['new'][k]:.3f}"]
             for k in per["today"]]
    return (f"{b['edges']:,} random edges of the room, best of {b['repeats']}:\n\n"
            + table(["us per call", "before", "after"], rows))


def cold_start_table(R):
    """Cold and warm times of the first commands (``cold_start.json``), this revision and the baseline."""
    d = R("cold_start.json")
    rows = []
    for label, part in (("before", d.get("baseline")), ("after", d)):
        if not part:
            continue
        for name, c in part["commands"].items():
            rows.append([f"`{name}`", label, g3(c["cold_s"]), g3(c["warm_s"]), g3(c["cold_cpu_s"]),
                         g3(c["warm_cpu_s"]), g3(c["compile_share_s"]), f"{100 * c['compile_share']:.0f} %",
                         c["dispatchers_compiled"], g3(c["target_s"]), passmiss(c["held"])])
    m = d["machine"]
    head = (f"{m['cpu_count']} cores, {_load_text(m['load_average_before'], m['load_average_after'])} (this revision's "
            f"run); before = {d['baseline']['revision'] if d.get('baseline') else 'n/a'}.")
    return head + "\n\n" + table(["command", "", "cold wall (s)", "warm wall (s)", "cold CPU (s)", "warm CPU (s)",
                                   "compile share (s)", "compile share", "kernels compiled", "target (s)",
                                   "target met"], rows)  # fmt: skip


def cold_start_kernels(R):
    """The kernels with the most compile seconds in the cold ``run room`` (self time, callees subtracted)."""
    d = R("cold_start.json")
    ks = sorted(d["commands"]["run room"]["kernels"], key=lambda k: -k["self_s"])[:12]
    return table(["kernel", "compile s (self)", "compile s (with callees)"],
                 [[f"`{k['kernel']}`", f"{k['self_s']:.2f}", f"{k['inclusive_s']:.2f}"] for k in ks])


BLOCKS.update({"rrt_throughput.table": rrt_throughput_table, "rrt_throughput.sameness": rrt_throughput_sameness,
               "rrt_throughput.breakdown": rrt_throughput_breakdown, "cold_start.table": cold_start_table,
               "cold_start.kernels": cold_start_kernels})


# ---------------------------------------------------------------- site plan (benchmarks/site_plan.py)


def site_plan_table(R):
    """A plan and an optimization across the full scale site, on the blocks and on the dense box."""
    d = R("site_plan.json")
    rows = []
    for name, r in d["runs"].items():
        st, p, o = r["stages"], r["plan"], r.get("optimize") or {}
        cache = r.get("cache_after_optimize") or r.get("cache_after_plan") or {}
        rows.append([f"`{name}`", r["field"]["type"], f"{r['peak_rss_mib']:.0f}",
                     " / ".join(f"{st[k]['peak_rss_mib']:.0f}" for k in ("world", "plan", "optimize") if k in st),
                     g3(r["wall_s"]), g3(p["planning_time"]), g3(o.get("optimization_time")),
                     "yes" if p["solved"] else "no", f"{p['path_length_m']:.1f}", p["iterations"],
                     f"{cache['hit_rate']:.3f}" if "hit_rate" in cache else "n/a",
                     f"{r['load_before'][0]:.1f} / {r['load_after'][0]:.1f}"])
    f = next(iter(d["runs"].values()))["field"]
    head = (f"Planning box {f['shape'][0]} x {f['shape'][1]} x {f['shape'][2]} voxels "
            f"({f['dense_box_bytes'] / 1e6:.0f} MB dense), {f['landmarks']:,} landmarks; block cache "
            f"{d['cache_budget_mib']:g} MiB; {d['cores']} cores.")
    return head + "\n\n" + table(["access", "field", "peak RSS (MiB)", "peak RSS after world / plan / optimize (MiB)",
                                   "wall (s)", "planning (s)", "optimizing (s)", "solved", "path (m)", "iterations",
                                   "cache hit rate", "load before / after"], rows)  # fmt: skip


BLOCKS.update({"site_plan.table": site_plan_table})


if __name__ == "__main__":
    sys.exit(main())
