"""How well does a separable visibility model rank camera orientations? (issue 7, part 2)

For each scene (two walls, four walls, room, warehouse) and each visibility model (the paper's
quadratic at several settings, harmonic expansions of degree 2..10 fitted to the cone, each
also fitted under ``v >= 0`` on the whole sphere: ``*_nonneg_*``, :mod:`field.nonnegative`), at
random free positions and a dense set of optical-axis directions, compare the field against
the exact point cloud with the true cone FoV (and, separately, pinhole + occlusion):

- Spearman rank correlation of the metric over directions (per position; median and 10th pct),
- relative FIM error ``|I_field - s I_exact|_F / |s I_exact|_F`` with the best scalar ``s`` per
  model (a model's overall scale is arbitrary and does not change any ranking),
- the angle between the field's best view direction and the exact best view direction,
- the **regret**: the exact information lost by turning to the field's best view instead of
  the exact best view, ``1 - exact(best_field) / exact(best_exact)``. For ``logdet`` the ratio
  is taken of ``det^(1/6)`` (the geometric-mean eigenvalue, which scales like the trace).

Best views are the argmax over the same dense set of directions (a Fibonacci sphere) for
the field and for the exact point cloud, so both sides have the same resolution.

Run ``python benchmarks/visibility_accuracy.py`` (full, a few minutes) or ``--quick``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import platform
import sys
import time

import numpy as np

from field.atomic import atomic_path, atomic_write

log = logging.getLogger("visibility_accuracy")

HALF_FOV = math.pi / 4
#: Quadratic settings reported: (boundary_value, boundary_to_center_ratio).
QUADRATIC_SETTINGS = {"quadratic_b0.9_r0.9": (0.9, 0.9), "quadratic_b0.6_r0.6": (0.6, 0.6),
                      "quadratic_b0.5_r0.5": (0.5, 0.5), "quadratic_b0.1_r0.1": (0.1, 0.1)}  # fmt: skip
#: The scenario defaults (``field.visibility``: b = r = 0.6, degree 6, non-negative) and their
#: signed fits: the issue-29 targets are checked on these.
DEFAULT_MODELS = {"quadratic": ("quadratic_nonneg_b0.6_r0.6", "quadratic_b0.6_r0.6"),
                  "harmonic": ("harmonic_nonneg_L6", "harmonic_L6")}  # fmt: skip
LOGDET_FLOOR = -1e300  # stands in for -inf in rank statistics
#: Metrics studied and the field kernel that answers each (``position_trace`` is the planner's
#: default objective; ``trace`` and ``logdet`` are the issue-7 targets).
STUDY_METRICS = {"trace": "trace", "position_trace": "position_trace", "logdet": "info"}


def fibonacci_sphere(n):
    """(n, 3) float64: nearly uniform unit vectors."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def make_scene(name, n_landmarks, seed):
    """Geometry, landmarks and free sample positions of one built-in scene."""
    import scenes

    builders = {
        "two_walls": lambda: scenes.two_walls(seed=seed),
        "four_walls": lambda: scenes.four_walls(size=(10.0, 10.0, 3.0), seed=seed),
        "room": lambda: scenes.room(size=(6.0, 6.0, 3.0), furniture=4, seed=seed),
        "warehouse": lambda: scenes.warehouse(seed=seed),
    }
    geometry = builders[name]()
    landmarks, _faces = scenes.sample_landmarks(geometry, n_landmarks, seed=seed, textured_only=True)
    return geometry, landmarks


def free_positions(geometry, n, rng, margin=0.5):
    import scenes

    lo, hi = geometry.bounds[0] + margin, geometry.bounds[1] - margin
    out = []
    while sum(len(o) for o in out) < n:
        cand = rng.uniform(lo, hi, (4 * n, 3))
        free = ~scenes.points_in_boxes(cand, geometry.solids, tol=margin)
        out.append(cand[free])
    return np.concatenate(out)[:n]


def visibility_models(degrees, quick):
    from field import HarmonicVisibility, QuadraticVisibility

    models = {}
    for k, (b, r) in QUADRATIC_SETTINGS.items():
        models[k] = QuadraticVisibility.from_fov(HALF_FOV, b, r)
        models[k.replace("quadratic_", "quadratic_nonneg_")] = QuadraticVisibility.from_fov(HALF_FOV, b, r,
                                                                                            nonnegative=True)
    for L in degrees:
        models[f"harmonic_L{L}"] = HarmonicVisibility.fit_cone(HALF_FOV, degree=L)
        models[f"harmonic_nonneg_L{L}"] = HarmonicVisibility.fit_cone(HALF_FOV, degree=L, nonnegative=True)
    return models


def spearman_rows(a, b):
    """Spearman rank correlation of each row of a against the same row of b: (P,)."""
    from scipy.stats import rankdata

    ra = rankdata(a, axis=1)
    rb = rankdata(b, axis=1)
    ra -= ra.mean(axis=1, keepdims=True)
    rb -= rb.mean(axis=1, keepdims=True)
    den = np.sqrt((ra**2).sum(axis=1) * (rb**2).sum(axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (ra * rb).sum(axis=1) / den, np.nan)


def spearman_ceiling(exact_values):
    """The largest median Spearman correlation any tie-free model can reach, ``(median, share)``.

    Where the exact metric ties (directions that see nothing: trace 0, logdet -inf), a model
    that gives those directions distinct values ranks them arbitrarily. Against the exact
    average ranks, every such ordering has the same correlation, ``sqrt(1 - sum_g (t_g^3 - t_g)
    / (D^3 - D))`` over the tie groups ``g`` of size ``t_g``: computed here by ranking the exact
    values themselves with ties broken by index. ``share``: the fraction of positions whose
    ceiling is at most 0.99 (the issue's Spearman target is out of reach there).
    """
    from scipy.stats import rankdata

    e = np.where(np.isfinite(exact_values), exact_values, LOGDET_FLOOR)
    oracle = rankdata(e, axis=1, method="ordinal").astype(np.float64)
    rho = spearman_rows(oracle, e)
    return float(np.nanmedian(rho)), float(np.mean(~(rho > 0.99)))


def angle_between(a, b):
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)))


def evaluate_setting(model, field_values, exact_values, dirs, metric):
    """Statistics of one model against one exact reference, values (P, D)."""
    f = np.where(np.isfinite(field_values), field_values, LOGDET_FLOOR)
    e = np.where(np.isfinite(exact_values), exact_values, LOGDET_FLOOR)
    rho = spearman_rows(f, e)
    best_f = np.argmax(f, axis=1)
    best_e = np.argmax(e, axis=1)
    rows = np.arange(f.shape[0])
    ef, ee = exact_values[rows, best_f], exact_values[rows, best_e]
    if metric == "logdet":
        with np.errstate(invalid="ignore"):
            regret = 1.0 - np.exp((ef - ee) / 6.0)
        regret = np.where(np.isfinite(ee), np.where(np.isfinite(ef), regret, 1.0), np.nan)
    else:
        regret = np.where(ee > 0, 1.0 - ef / np.where(ee > 0, ee, 1.0), np.nan)
    angle = angle_between(dirs[best_f], dirs[best_e])
    return {
        "spearman_median": _nanpct(rho, 50),
        "spearman_p10": _nanpct(rho, 10),
        "regret_median": _nanpct(regret, 50),
        "regret_p90": _nanpct(regret, 90),
        "best_view_angle_median_deg": _nanpct(angle, 50),
        "best_view_angle_p90_deg": _nanpct(angle, 90),
    }


def _nanpct(x, q):
    """``q``-th percentile ignoring NaN; NaN (no warning) when every value is NaN (a model whose
    values are all equal has no rank correlation)."""
    x = np.asarray(x, dtype=np.float64)
    return float(np.nanpercentile(x, q)) if np.any(~np.isnan(x)) else float("nan")


def fim_error(I_field, I_exact):
    """Median relative Frobenius error with the best scalar scale per model."""
    F = I_field.reshape(len(I_field), -1)
    E = I_exact.reshape(len(I_exact), -1)
    keep = np.linalg.norm(E, axis=1) > 0
    F, E = F[keep], E[keep]
    s = np.sum(F * E) / max(np.sum(E * E), 1e-300)
    err = np.linalg.norm(F - s * E, axis=1) / np.linalg.norm(s * E, axis=1)
    return float(np.median(err)), float(np.percentile(err, 90))


def run(quick=False, seed=0, scene_names=None, out_plot=None, max_range=5.0, margin=0.5, degrees=None):
    import scenes
    from field import ConeVisibility, InformationField, PinholeCamera, PointCloudInformation
    from field.rotations import look_at

    rng = np.random.default_rng(seed)
    scene_names = scene_names or (["four_walls", "room"] if quick else ["two_walls", "four_walls", "room", "warehouse"])
    degrees = degrees or ([2, 4, 6] if quick else list(range(2, 11)))
    n_landmarks = 300 if quick else 1000
    n_positions = 8 if quick else 40
    n_dirs = 400 if quick else 2000
    sigma = 1.0 / 300.0
    dirs = fibonacci_sphere(n_dirs)
    R_dirs = look_at(dirs)
    cone = ConeVisibility(half_fov=HALF_FOV, max_range=max_range)
    f_px = 0.5 * 640 / math.tan(HALF_FOV)  # square image whose half-width subtends the half-FoV
    pinhole = PinholeCamera(fx=f_px, fy=f_px, cx=320.0, cy=320.0, width=640, height=640, max_range=max_range)
    models = visibility_models(degrees, quick)
    results = {"settings": {"half_fov_deg": math.degrees(HALF_FOV), "landmarks": n_landmarks, "positions": n_positions,
                            "directions": n_dirs, "max_range_m": max_range, "margin_m": margin, "seed": seed,
                            "quick": quick, "degrees": degrees},
               "scenes": {}}  # fmt: skip
    for sname in scene_names:
        t0 = time.perf_counter()
        geometry, lm = make_scene(sname, n_landmarks, seed)
        pos = free_positions(geometry, n_positions, rng, margin=margin)
        P = np.repeat(pos, n_dirs, axis=0)
        R = np.tile(R_dirs, (n_positions, 1, 1))
        pc = PointCloudInformation(lm, sigma=sigma)
        occ_mask = np.repeat(scenes.Occlusion(geometry.mesh).visible(pos, lm), n_dirs, axis=0)
        exact = {
            "cone": {m: pc.metric(P, R, cone, m) for m in STUDY_METRICS},
            "pinhole_occlusion": {m: pc.metric(P, R, pinhole, m, visible_mask=occ_mask) for m in STUDY_METRICS},
        }
        exact["cone"]["info"] = pc.information(P[:: max(1, n_dirs // 50)], R[:: max(1, n_dirs // 50)], cone)
        scene_res = {"landmarks": int(len(lm)), "models": {}, "spearman_ceiling": {}}
        for ref_name, ref in exact.items():
            for metric in STUDY_METRICS:
                med, share = spearman_ceiling(ref[metric].reshape(n_positions, n_dirs))
                scene_res["spearman_ceiling"][f"{ref_name}/{metric}"] = {"median": med,
                                                                          "share_at_most_0.99": share}
        lower = geometry.bounds[0]
        upper = geometry.bounds[1]
        for mname, model in models.items():
            entry = {"numbers_per_voxel_trace": int(model.n_basis), "numbers_per_voxel_info": int(model.n_basis * 21)}
            values = {}
            for metric, kernel in STUDY_METRICS.items():
                # Sample positions are arbitrary points: a field whose voxel centers are exactly
                # those points would need one voxel per point, so we build a small field around
                # each and query at its center (field == point cloud there, tested elsewhere).
                vals = np.empty(n_positions * n_dirs)
                qtime = 0.0
                for i, p in enumerate(pos):
                    fld = InformationField.build(lm, p - 0.05, p + 0.05, 0.1, model, kernel=kernel, sigma=sigma,
                                                 max_range=max_range)  # fmt: skip
                    sl = slice(i * n_dirs, (i + 1) * n_dirs)
                    tq = time.perf_counter()
                    vals[sl] = fld.metric(np.broadcast_to(fld.voxel_centers[0], (n_dirs, 3)), R_dirs, metric)
                    qtime += time.perf_counter() - tq
                values[metric] = vals.reshape(n_positions, n_dirs)
                if kernel == "info":
                    sub = slice(None, None, max(1, n_dirs // 50))
                    I_f = np.concatenate([
                        InformationField.build(lm, p - 0.05, p + 0.05, 0.1, model, kernel="info", sigma=sigma,
                                               max_range=max_range).information(
                            np.broadcast_to(p, (len(R_dirs[sub]), 3)), R_dirs[sub])
                        for p in pos])  # fmt: skip
                    entry["fim_rel_error_median"], entry["fim_rel_error_p90"] = fim_error(I_f, exact["cone"]["info"])
            for ref_name, ref in exact.items():
                for metric in STUDY_METRICS:
                    stats = evaluate_setting(model, values[metric], ref[metric].reshape(n_positions, n_dirs), dirs,
                                             metric)  # fmt: skip
                    entry[f"{ref_name}/{metric}"] = stats
            entry["query_time_us_per_pose_trace"] = query_time(model, lm, lower, upper, "trace", sigma, max_range, quick)
            entry["query_time_us_per_pose_info_logdet"] = query_time(model, lm, lower, upper, "info", sigma, max_range,
                                                                     quick)  # fmt: skip
            scene_res["models"][mname] = entry
        scene_res["seconds"] = time.perf_counter() - t0
        results["scenes"][sname] = scene_res
        log.info("%s done in %.1f s", sname, scene_res["seconds"])
    results["targets"] = check_targets(results)
    results["targets_nonnegative"] = check_nonnegative_targets(results)
    if out_plot:
        plot(results, out_plot)
    return results


def query_time(model, lm, lower, upper, kernel, sigma, max_range, quick):
    """Batched query time per pose (us) on a small field of this model (best of 3)."""
    from field import InformationField
    from field.rotations import look_at

    rng = np.random.default_rng(0)
    hi = np.minimum(upper, lower + 2.0)
    fld = InformationField.build(lm[:50], lower, hi, 0.5, model, kernel=kernel, sigma=sigma, max_range=max_range)
    n = 20_000 if quick else 200_000
    P = rng.uniform(lower, hi, (n, 3))
    R = look_at(rng.normal(size=(n, 3)))
    metric = "trace" if kernel == "trace" else "logdet"
    fld.metric(P[:10], R[:10], metric, "trilinear")
    best = math.inf
    for _ in range(3):
        t = time.perf_counter()
        fld.metric(P, R, metric, "trilinear")
        best = min(best, time.perf_counter() - t)
    return best / n * 1e6


def check_targets(results):
    """The issue's target: some L <= 7 with p90 regret <= 5 % (trace and logdet) and Spearman > 0.99 everywhere."""
    out = {}
    for mname in next(iter(results["scenes"].values()))["models"]:
        if not mname.startswith("harmonic") or int(mname.rsplit("L", 1)[1]) > 7:
            continue
        ok = True
        worst = {}
        for sname, sres in results["scenes"].items():
            for metric in ("trace", "logdet"):
                st = sres["models"][mname][f"cone/{metric}"]
                worst[f"{sname}/{metric}"] = {"regret_p90": st["regret_p90"], "spearman_median": st["spearman_median"],
                                              "spearman_ceiling_median": sres.get("spearman_ceiling", {}).get(
                                                  f"cone/{metric}", {}).get("median", float("nan"))}
                ok &= st["regret_p90"] <= 0.05 and st["spearman_median"] > 0.99
        out[mname] = {"pass": bool(ok), "per_scene": worst}
    return out


def check_nonnegative_targets(results, limit=0.05):
    """Issue 29's targets on the default models (:data:`DEFAULT_MODELS`): p90 best-view regret
    <= ``limit`` for ``trace``, ``position_trace`` and ``logdet`` against the exact cone on every
    scene, and ``position_trace`` no worse than with the signed fit (p90 regret, median Spearman)."""
    out = {}
    for family, (nonneg, signed) in DEFAULT_MODELS.items():
        first = next(iter(results["scenes"].values()))["models"]
        if nonneg not in first or signed not in first:
            continue
        per_scene, ok_regret, ok_pt = {}, True, True
        for sname, sres in results["scenes"].items():
            row = {}
            for metric in ("trace", "position_trace", "logdet"):
                a, b = sres["models"][nonneg][f"cone/{metric}"], sres["models"][signed][f"cone/{metric}"]
                row[metric] = {"regret_p90": a["regret_p90"], "regret_p90_signed": b["regret_p90"],
                               "spearman_median": a["spearman_median"], "spearman_median_signed": b["spearman_median"]}
                ok_regret &= bool(a["regret_p90"] <= limit)
            pt = row["position_trace"]
            ok_pt &= bool(pt["regret_p90"] <= pt["regret_p90_signed"] + 1e-12
                          and pt["spearman_median"] >= pt["spearman_median_signed"] - 1e-12)
            per_scene[sname] = row
        out[family] = {"model": nonneg, "signed_model": signed, "regret_p90_limit": limit,
                       "regret_pass": ok_regret, "position_trace_no_worse": ok_pt, "per_scene": per_scene}
    return out


def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for sname, sres in results["scenes"].items():
        names = [m for m in sres["models"] if m.startswith("harmonic_L")]
        L = [int(m.rsplit("L", 1)[1]) for m in names]
        for metric, style in (("trace", "-o"), ("position_trace", ":^"), ("logdet", "--s")):
            axes[0].plot(L, [sres["models"][m][f"cone/{metric}"]["regret_p90"] * 100 for m in names], style,
                         label=f"{sname} {metric}")  # fmt: skip
            axes[1].plot(L, [sres["models"][m][f"cone/{metric}"]["spearman_median"] for m in names], style,
                         label=f"{sname} {metric}")  # fmt: skip
        axes[2].plot(L, [sres["models"][m]["query_time_us_per_pose_info_logdet"] for m in names], "-o", label=sname)
    for q in QUADRATIC_SETTINGS:
        vals = [sres["models"][q]["cone/trace"]["regret_p90"] * 100 for sres in results["scenes"].values()]
        axes[0].axhline(np.mean(vals), color="grey", lw=0.8, ls=":")
        axes[0].text(10, np.mean(vals), q, fontsize=7, ha="right", va="bottom", color="grey")
    axes[0].axhline(5, color="red", lw=1)
    axes[0].set(xlabel="harmonic degree L", ylabel="90th-pct regret vs exact cone (%)", yscale="log",
                title="regret of the field's best view")  # fmt: skip
    axes[1].set(xlabel="harmonic degree L", ylabel="median Spearman rho", title="ranking of orientations")
    axes[1].axhline(0.99, color="red", lw=1)
    axes[2].set(xlabel="harmonic degree L", ylabel="us / pose", title="info + logdet query (trilinear)", yscale="log")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6)
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    _atomic_savefig(fig, path)
    plt.close(fig)


def _atomic_savefig(fig, path):
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")


def write_json(obj, path):
    atomic_write(path, json.dumps(obj, indent=2))


def table(results):
    lines = []
    for sname, sres in results["scenes"].items():
        lines.append(f"\n## {sname} ({sres['landmarks']} landmarks)\n")
        ceil = sres.get("spearman_ceiling", {})
        if ceil:
            lines.append("Spearman ceiling of any tie-free model (exact ties where nothing is seen), median over "
                         "positions: " + ", ".join(f"{k} {v['median']:.3f} ({100 * v['share_at_most_0.99']:.0f} % "
                                                   "of positions <= 0.99)" for k, v in ceil.items()) + "\n")
        lines.append("| model | numbers/voxel (trace) | p90 regret trace | p90 regret position_trace | p90 regret logdet | "
                     "Spearman trace | Spearman position_trace | Spearman logdet | best-view angle p50 (deg) | "
                     "FIM rel. err p50 | pinhole+occl. p90 regret trace |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
        for mname, e in sres["models"].items():
            c_t, c_p, c_l, p_t = e["cone/trace"], e["cone/position_trace"], e["cone/logdet"], e["pinhole_occlusion/trace"]
            lines.append(
                f"| {mname} | {e['numbers_per_voxel_trace']} | {100 * c_t['regret_p90']:.1f} % | "
                f"{100 * c_p['regret_p90']:.1f} % | {100 * c_l['regret_p90']:.1f} % | {c_t['spearman_median']:.3f} | "
                f"{c_p['spearman_median']:.3f} | {c_l['spearman_median']:.3f} | "
                f"{c_t['best_view_angle_median_deg']:.1f} | {e['fim_rel_error_median']:.2f} | "
                f"{100 * p_t['regret_p90']:.1f} % |"
            )
    lines.append("\nTarget (some L <= 7: p90 regret <= 5 % for trace and logdet, Spearman > 0.99, every scene):")
    for m, t in results["targets"].items():
        lines.append(f"- {m}: {'PASS' if t['pass'] else 'MISS'}")
    lines.append("\nIssue 29 (default models, non-negative vs signed: p90 regret <= 5 % for trace, position_trace, "
                 "logdet on every scene; position_trace no worse):")
    for t in results.get("targets_nonnegative", {}).values():
        lines.append(f"- {t['model']}: regret {'PASS' if t['regret_pass'] else 'MISS'}, position_trace no worse: "
                     f"{'yes' if t['position_trace_no_worse'] else 'no'}")
        for sname, row in t["per_scene"].items():
            lines.append("  - " + sname + ": " + ", ".join(
                f"{m} {100 * v['regret_p90']:.1f} % (signed {100 * v['regret_p90_signed']:.1f} %)" for m, v in row.items()))
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small smoke run (seconds)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="benchmarks/results/visibility_accuracy.json")
    parser.add_argument("--plot", default="benchmarks/results/visibility_accuracy.png")
    parser.add_argument("--scenes", nargs="*", default=None)
    parser.add_argument("--max-range", type=float, default=5.0, help="camera range, m (0: unlimited)")
    parser.add_argument("--margin", type=float, default=0.5, help="sample positions keep this clearance, m")
    parser.add_argument("--degrees", type=int, nargs="*", default=None, help="harmonic degrees (default 2..10)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    import numba

    results = run(quick=args.quick, seed=args.seed, scene_names=args.scenes, out_plot=args.plot,
                  max_range=args.max_range or None, margin=args.margin, degrees=args.degrees)
    results["machine"] = {"platform": platform.platform(), "python": sys.version.split()[0],
                          "numpy": np.__version__, "numba": numba.__version__, "threads": numba.get_num_threads()}  # fmt: skip
    write_json(results, args.out)
    print(table(results))
    return results


if __name__ == "__main__":
    main()
