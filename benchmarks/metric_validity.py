"""Which information metric predicts localization? (issue deliverable 3)

For every example scenario (``scenes/examples/*.yaml``) and a few hundred random valid poses
(positions uniform in the scenario's planning box and collision-free for its robot; the
scenario's camera mounting with a uniformly random yaw, as the planner's ``xyz_yaw`` space
samples, and separately fully random SO(3) camera attitudes), this script computes every
metric of :data:`field.metrics.METRICS`

- ``exact``: from the exact point cloud with the scenario's camera model
  (:func:`scenes.camera_visibility`), occlusion by the scene (``world.occlusion.visible``) and
  the field's back-face normals (:func:`scenes.field_normals`),
- ``exact_pinhole``: the same with the pinhole camera the localization simulation uses
  (:func:`planner.evaluation.evaluate.localization_camera`; a cone scenario's image is inscribed in the cone),
- ``field``: from the scenario's field built with ``kernel="info"`` (trilinear queries),
- ``field_scalar``: ``trace`` / ``position_trace`` from their own scalar kernels,

and simulates localization (:func:`planner.evaluation.localization.simulate_localization`, the
scenario's camera and ``localization:`` options with ``init="truth_noise"``, occlusion
included) ``--trials`` times per pose, all poses of a scene tiled into one batched call. Per
pose: the median position error and median rotation error over the successful trials, the
failure rate, and a combined score (the median over trials of the position error with a failed
trial counting as an infinite error: it ranks every failure above every finite error).

Reported, per scene and pooled over scenes: the Spearman rank correlation of each metric with
each of the four per-pose outcomes. Higher information should mean lower error, so a useful
metric has a **negative** correlation; the numbers are reported as they come (not negated).
Ties (zero information, ``-inf`` log-determinant: nothing seen) get their average rank,
``-inf`` ranking lowest; a pose without any successful trial has no median error and is left
out of the position / rotation correlations (it counts in the failure rate and the combined
score). ``seeing`` repeats the correlations over the poses that see at least
``localization.min_landmarks`` landmarks (the blind ones are trivially predicted).

The recommended metric: the field metric (what the planner queries) whose mean over scenes of
``(rho(position error) + rho(failure rate)) / 2`` (``xyz_yaw`` poses) is the most negative;
metrics within :data:`TIE_TOLERANCE` of the best are ties, broken toward a metric a cheap
scalar kernel answers. A pose bootstrap gives how often each metric wins.

    python -m benchmarks.metric_validity --out benchmarks/results/metric_validity.json
    python benchmarks/metric_validity.py --quick --out /tmp/mv.json
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import resource
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from field.atomic import atomic_write

log = logging.getLogger("benchmarks.metric_validity")

SCENES = ("room", "two_walls", "four_walls", "corridor_l", "corridor_y", "warehouse")
QUICK_SCENES = ("room",)
#: Attitude samplers: the planner's ``xyz_yaw`` space (mounting + random yaw), or uniform SO(3).
ATTITUDES = ("yaw", "so3")
#: Per-pose outcomes the metrics are correlated with (lower is better for all four).
TARGETS = ("position_error", "rotation_error", "failure_rate", "combined")
#: Metric sources: exact point clouds (scenario camera, localization pinhole) and fields.
SOURCES = ("exact", "exact_pinhole", "field", "field_scalar")
#: Recommendation scores within this of the best count as ties (Spearman units).
TIE_TOLERANCE = 0.02
#: Candidate positions drawn per missing pose in each rejection-sampling round.
OVERSAMPLE = 4


# ------------------------------------------------------------------------------------------------
# Statistics
# ------------------------------------------------------------------------------------------------


def average_ranks(values):
    """1-based ranks of a 1-D array, ties sharing their average rank (``scipy.stats.rankdata``'s
    ``average``). ``-inf`` ranks lowest and ``+inf`` highest (equal infinities tie); NaN is not
    allowed (drop it first).

    Returns
    -------
    ranks : (N,) float64
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    if np.isnan(x).any():
        raise ValueError("values: NaN cannot be ranked (drop it first)")
    n = x.size
    if n == 0:
        return np.empty(0)
    order = np.argsort(x, kind="mergesort")
    xs = x[order]
    new = np.concatenate([[True], xs[1:] != xs[:-1]])  # inf != inf is False: infinities tie
    group = np.cumsum(new) - 1
    starts = np.flatnonzero(new)
    counts = np.diff(np.concatenate([starts, [n]]))
    avg = starts + (counts + 1) / 2.0
    ranks = np.empty(n)
    ranks[order] = avg[group]
    return ranks


def spearman(x, y):
    """Spearman rank correlation of paired samples, and how many pairs it used.

    Pairs where either value is NaN are dropped; infinities are ranked (``-inf`` lowest,
    ``+inf`` highest, equal ones tied). Fewer than 3 pairs, or a constant side, gives NaN.

    Returns
    -------
    rho : float in [-1, 1] or NaN
    n : int
    """
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError(f"x, y: need the same length, got {x.shape} and {y.shape}")
    keep = ~(np.isnan(x) | np.isnan(y))
    n = int(keep.sum())
    if n < 3:
        return float("nan"), n
    rx = average_ranks(x[keep])
    ry = average_ranks(y[keep])
    rx -= rx.mean()
    ry -= ry.mean()
    den = math.sqrt(float(rx @ rx) * float(ry @ ry))
    if den == 0.0:
        return float("nan"), n
    return float(np.clip((rx @ ry) / den, -1.0, 1.0)), n


def per_pose_outcomes(result, trials):
    """Per-pose outcomes of a tiled :class:`planner.evaluation.localization.LocalizationResult`.

    ``result`` holds ``trials`` consecutive rows per pose (``np.repeat`` order).

    Returns
    -------
    dict of (P,) float64 arrays: ``position_error`` (m) and ``rotation_error`` (rad), medians over
    the successful trials (NaN without one); ``failure_rate``; ``combined`` (m), the median over
    all trials of the position error with failures as ``+inf``; ``n_visible`` (landmarks the
    localization camera sees at the true pose).
    """
    ok = result.success.reshape(-1, trials)
    pos = np.where(ok, result.position_error.reshape(-1, trials), np.nan)
    rot = np.where(ok, result.rotation_error.reshape(-1, trials), np.nan)
    any_ok = ok.any(axis=1)
    med_pos = np.full(ok.shape[0], np.nan)
    med_rot = np.full(ok.shape[0], np.nan)
    med_pos[any_ok] = np.nanmedian(pos[any_ok], axis=1)
    med_rot[any_ok] = np.nanmedian(rot[any_ok], axis=1)
    combined = np.median(np.where(ok, pos, np.inf), axis=1)
    return {
        "position_error": med_pos,
        "rotation_error": med_rot,
        "failure_rate": 1.0 - ok.mean(axis=1),
        "combined": combined,
        "n_visible": result.n_visible.reshape(-1, trials)[:, 0].astype(np.float64),
    }


def correlations(metrics, outcomes, subset=None):
    """``{source: {metric: {target: {"rho", "n"}}}}`` over the poses of ``subset`` (bool, optional)."""
    out = {}
    for source, values in metrics.items():
        out[source] = {}
        for name, v in values.items():
            out[source][name] = {}
            for target in TARGETS:
                x, y = np.asarray(v), np.asarray(outcomes[target])
                if subset is not None:
                    x, y = x[subset], y[subset]
                rho, n = spearman(x, y)
                out[source][name][target] = {"rho": rho, "n": n}
    return out


def degenerate_shares(values):
    """Fraction of poses at the metric's floor: zero, negative, ``-inf`` or NaN."""
    v = np.asarray(values, dtype=np.float64)
    return {
        "zero": float(np.mean(v == 0.0)),
        "negative": float(np.mean(v < 0.0)),
        "minus_inf": float(np.mean(v == -np.inf)),
        "nan": float(np.mean(np.isnan(v))),
    }


# ------------------------------------------------------------------------------------------------
# Poses, metrics and localization of one scene
# ------------------------------------------------------------------------------------------------


def sample_poses(scenario, world, n, rng, attitude="yaw"):
    """``n`` random valid camera poses of a scenario.

    Positions are uniform in ``world.bounds`` (the planning box); attitudes are the scenario's
    camera mounting with a uniform yaw (``attitude="yaw"``, the planner's ``xyz_yaw`` space) or
    uniform on SO(3) (``"so3"``). A pose is kept if ``world.collision.is_valid_many`` accepts the
    body pose ``R_world_body = R_world_cam @ R_body_cam^T``.

    Returns
    -------
    positions : (n, 3) float64, m; rotations : (n, 3, 3) float64, ``R_world_cam``;
    acceptance : float, the share of the drawn candidates that were valid
    """
    from benchmarks.field_vs_pointcloud import random_rotations
    from field.rotations import yaw_to_matrix

    if attitude not in ATTITUDES:
        raise ValueError(f"attitude: must be one of {ATTITUDES}, got {attitude!r}")
    mount = scenario.camera.mount()
    lo, hi = world.bounds
    got_t, got_R = [], []
    drawn = kept = valid = 0
    for _ in range(1000):
        need = n - kept
        if need <= 0:
            break
        m = OVERSAMPLE * need
        t = rng.uniform(lo, hi, size=(m, 3))
        if attitude == "yaw":
            R_body = yaw_to_matrix(rng.uniform(-math.pi, math.pi, m), np.eye(3))
            R_cam = R_body @ mount
        else:
            R_cam = random_rotations(rng, m)
            R_body = R_cam @ mount.T
        ok = np.asarray(world.collision.is_valid_many(t, R_body), dtype=bool)
        drawn += m
        valid += int(ok.sum())
        got_t.append(t[ok][:need])
        got_R.append(R_cam[ok][:need])
        kept += int(min(ok.sum(), need))
    if kept < n:
        raise RuntimeError(f"{scenario.name}: found only {kept} valid poses of {n} in {drawn} draws")
    return np.concatenate(got_t), np.concatenate(got_R), valid / drawn


def scene_fields(scenario, world):
    """The scenario's field with the ``info`` kernel, and with the two scalar kernels, and build times."""
    from scenes import build_field

    fields, times = {}, {}
    for kernel in ("info", "trace", "position_trace"):
        t0 = time.perf_counter()
        fields[kernel] = build_field(replace(scenario, field=replace(scenario.field, kernel=kernel)), world)
        times[kernel] = time.perf_counter() - t0
    return fields, times


def pose_metrics(scenario, world, fields, positions, rotations, visible_mask):
    """``{source: {metric: (P,) float64}}`` for the sources of :data:`SOURCES`."""
    from field import METRICS, SCALAR_KERNELS, PointCloudInformation
    from planner.evaluation.evaluate import localization_camera
    from scenes import camera_visibility, field_normals

    cloud = PointCloudInformation(world.landmarks, sigma=world.camera_sigma, normals=field_normals(scenario, world),
                                  perturbation=scenario.field.perturbation)  # fmt: skip
    out = {}
    for source, vis in (("exact", camera_visibility(scenario)), ("exact_pinhole", localization_camera(scenario))):
        out[source] = {m: cloud.metric(positions, rotations, vis, metric=m, visible_mask=visible_mask)
                       for m in METRICS}  # fmt: skip
    out["field"] = {m: fields["info"].metric(positions, rotations, metric=m, interpolation="trilinear")
                    for m in METRICS}  # fmt: skip
    out["field_scalar"] = {m: fields[k].metric(positions, rotations, metric=m, interpolation="trilinear")
                           for k, m in SCALAR_KERNELS.items()}  # fmt: skip
    return out


def localize(scenario, world, positions, rotations, visible_mask, trials, rng, seed):
    """``trials`` noisy localizations per pose, all poses tiled into one batched solve."""
    from planner.evaluation.evaluate import localization_camera, localization_options
    from planner.evaluation.localization import simulate_localization

    camera = localization_camera(scenario)
    opts = localization_options(scenario, init="truth_noise")
    t = np.repeat(positions, trials, axis=0)
    R = np.repeat(rotations, trials, axis=0)
    mask = np.repeat(visible_mask, trials, axis=0)
    return simulate_localization(t, R, world.landmarks, camera, opts, rng=rng, seed=seed, visible_mask=mask), opts


def run_scene(name, n_poses, trials, seed, attitudes=ATTITUDES, nonnegative=None):
    """Poses, metrics, localization outcomes and correlations of one example scenario.

    ``nonnegative``: None keeps the scenario's ``field.visibility.nonnegative``; True / False
    fits its field's visibility model under ``v >= 0`` or signed.

    Returns
    -------
    dict (JSON-ready except for numpy arrays under ``"_arrays"``, used for the pooled statistics)
    """
    from benchmarks.planning import _scenario
    from scenes import build_world

    t_scene = time.perf_counter()
    times = {}
    t0 = time.perf_counter()
    scenario = _scenario(name, "info")
    if nonnegative is not None:
        vis = replace(scenario.field.visibility, nonnegative=bool(nonnegative))
        scenario = replace(scenario, field=replace(scenario.field, visibility=vis))
    world = build_world(scenario)
    times["world_s"] = time.perf_counter() - t0
    fields, times["field_build_s"] = scene_fields(scenario, world)
    index = SCENES.index(name) if name in SCENES else len(SCENES)
    out = {
        "landmarks": int(len(world.landmarks)),
        "bounds": world.bounds.tolist(),
        "camera": {"model": scenario.camera.model, "half_fov_deg": math.degrees(scenario.camera.half_fov()),
                   "max_range": scenario.camera.max_range, "sigma_rad": world.camera_sigma},
        "field": {"voxel_size": scenario.field.voxel_size,
                  "visibility": scenario.field.visibility.model + (", non-negative" if scenario.field.visibility.nonnegative
                                                                   else ", signed"),
                  "visibility_nonnegative": bool(scenario.field.visibility.nonnegative),
                  "cull_backfaces": bool(scenario.field.cull_backfaces),
                  "perturbation": scenario.field.perturbation,
                  "numbers_per_voxel": {k: int(f.numbers_per_voxel) for k, f in fields.items()}},
        "attitudes": {},
        "_arrays": {},
    }  # fmt: skip
    for attitude in attitudes:
        ss = np.random.SeedSequence([seed, index, ATTITUDES.index(attitude)])
        pose_rng, loc_rng = (np.random.default_rng(s) for s in ss.spawn(2))
        t0 = time.perf_counter()
        positions, rotations, acceptance = sample_poses(scenario, world, n_poses, pose_rng, attitude)
        t_sample = time.perf_counter() - t0
        t0 = time.perf_counter()
        mask = world.occlusion.visible(positions, world.landmarks)
        t_occ = time.perf_counter() - t0
        t0 = time.perf_counter()
        metrics = pose_metrics(scenario, world, fields, positions, rotations, mask)
        t_metrics = time.perf_counter() - t0
        t0 = time.perf_counter()
        res, opts = localize(scenario, world, positions, rotations, mask, trials, loc_rng, seed)
        t_loc = time.perf_counter() - t0
        outcomes = per_pose_outcomes(res, trials)
        seeing = outcomes["n_visible"] >= opts.min_landmarks
        consistency = {}
        for m, v in metrics["field_scalar"].items():
            ref = metrics["field"][m]
            consistency[m] = float(np.max(np.abs(v - ref)) / max(float(np.max(np.abs(ref))), 1e-300))
        out["attitudes"][attitude] = {
            "poses": int(n_poses),
            "trials": int(trials),
            "sampler_acceptance": acceptance,
            "seeing_share": float(seeing.mean()),
            "localization": {
                **res.summary(),
                "pose_failure_rate_mean": float(outcomes["failure_rate"].mean()),
                "poses_all_failed": int(np.sum(outcomes["failure_rate"] == 1.0)),
                "poses_none_failed": int(np.sum(outcomes["failure_rate"] == 0.0)),
                "options": {k: getattr(opts, k) for k in opts.__dataclass_fields__},
            },
            "degenerate": {s: {m: degenerate_shares(v) for m, v in d.items()} for s, d in metrics.items()},
            "scalar_kernel_vs_info_max_rel_diff": consistency,
            "spearman": correlations(metrics, outcomes),
            "spearman_seeing": correlations(metrics, outcomes, seeing),
            "wall_s": {"sample": t_sample, "occlusion": t_occ, "metrics": t_metrics, "localization": t_loc},
            "_per_pose": {
                "positions": positions,
                "yaw_camera_axis_deg": np.degrees(np.arctan2(rotations[:, 1, 2], rotations[:, 0, 2])),
                **{f"{s}/{m}": v for s, d in metrics.items() for m, v in d.items()},
                **{f"outcome/{k}": v for k, v in outcomes.items()},
            },
        }
        out["_arrays"][attitude] = {"metrics": metrics, "outcomes": outcomes, "seeing": seeing}
        log.info("%s/%s: %d poses x %d trials, acceptance %.2f, seeing %.0f %%, failure %.2f, localization %.1f s",
                 name, attitude, n_poses, trials, acceptance, 100 * seeing.mean(), res.failure_rate, t_loc)  # fmt: skip
    times["total_s"] = time.perf_counter() - t_scene
    out["wall_s"] = times
    return out


# ------------------------------------------------------------------------------------------------
# Pooling and the recommendation
# ------------------------------------------------------------------------------------------------


def pooled(scene_results, attitude):
    """Correlations over the poses of all scenes together (``all`` and ``seeing``)."""
    parts = [r["_arrays"][attitude] for r in scene_results.values() if attitude in r["_arrays"]]
    if not parts:
        return None
    metrics = {s: {m: np.concatenate([p["metrics"][s][m] for p in parts]) for m in parts[0]["metrics"][s]}
               for s in parts[0]["metrics"]}  # fmt: skip
    outcomes = {k: np.concatenate([p["outcomes"][k] for p in parts]) for k in TARGETS}
    seeing = np.concatenate([p["seeing"] for p in parts])
    return {"poses": int(seeing.size), "spearman": correlations(metrics, outcomes),
            "spearman_seeing": correlations(metrics, outcomes, seeing)}  # fmt: skip


def _score(arrays_by_scene, source, metric, index_by_scene=None):
    """Mean over scenes of ``(rho(position error) + rho(failure rate)) / 2`` (NaN-safe)."""
    vals = []
    for scene, arr in arrays_by_scene.items():
        x = arr["metrics"][source][metric]
        pe, fr = arr["outcomes"]["position_error"], arr["outcomes"]["failure_rate"]
        if index_by_scene is not None:
            i = index_by_scene[scene]
            x, pe, fr = x[i], pe[i], fr[i]
        r = [spearman(x, pe)[0], spearman(x, fr)[0]]
        r = [v for v in r if math.isfinite(v)]
        if r:
            vals.append(sum(r) / len(r))
    return float(np.mean(vals)) if vals else float("nan")


def _pick(scores, cheap):
    """The best (most negative) score; within TIE_TOLERANCE prefer a cheap metric, then the best."""
    finite = {m: s for m, s in scores.items() if math.isfinite(s)}
    if not finite:
        return None
    best = min(finite.values())
    tied = [m for m, s in finite.items() if s <= best + TIE_TOLERANCE]
    return min(tied, key=lambda m: (m not in cheap, finite[m]))


def recommend(scene_results, attitude="yaw", source="field", bootstrap=200, seed=0):
    """The recommended planning metric (see the module docstring), with a pose bootstrap.

    Returns
    -------
    dict: ``metric``, ``score`` per metric, ``tied`` (metrics within the tolerance of the best),
    ``bootstrap_win_share`` (how often each metric is picked when the poses of every scene are
    resampled with replacement), the rule in words.
    """
    from field import METRICS, SCALAR_KERNELS

    arrays = {s: r["_arrays"][attitude] for s, r in scene_results.items() if attitude in r["_arrays"]}
    names = list(METRICS)
    cheap = set(SCALAR_KERNELS.values())
    scores = {m: _score(arrays, source, m) for m in names}
    pick = _pick(scores, cheap)
    best = min((s for s in scores.values() if math.isfinite(s)), default=float("nan"))
    wins = dict.fromkeys(names, 0)
    rng = np.random.default_rng([seed, 99])
    for _ in range(bootstrap):
        idx = {s: rng.integers(0, len(a["seeing"]), len(a["seeing"])) for s, a in arrays.items()}
        p = _pick({m: _score(arrays, source, m, idx) for m in names}, cheap)
        if p is not None:
            wins[p] += 1
    return {
        "attitude": attitude,
        "source": source,
        "metric": pick,
        "score": scores,
        "tied": [m for m, s in scores.items() if math.isfinite(s) and s <= best + TIE_TOLERANCE],
        "tie_tolerance": TIE_TOLERANCE,
        "bootstrap_resamples": int(bootstrap),
        "bootstrap_win_share": {m: w / bootstrap for m, w in wins.items()} if bootstrap else {},
        "rule": ("most negative mean over scenes of (Spearman(metric, median position error) + Spearman(metric, "
                 f"failure rate)) / 2; scores within {TIE_TOLERANCE} of the best tie, broken toward a metric a "
                 f"scalar kernel answers ({sorted(cheap)}), then the better score"),
    }  # fmt: skip


# ------------------------------------------------------------------------------------------------
# Output
# ------------------------------------------------------------------------------------------------


def _json_safe(obj):
    """Numpy arrays and scalars to lists and floats; NaN to null, +-inf to the strings "inf"/"-inf"."""
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return v
    return obj


def _fmt(v):
    return "n/a" if v is None or not math.isfinite(v) else f"{v:+.2f}"


def markdown_tables(results, attitude="yaw", targets=TARGETS, sources=("exact", "field"), key="spearman"):
    """Markdown tables (one per target) of Spearman(metric, target), metric x scene + pooled."""
    from field import METRICS

    scenes = [s for s in results["scenes"] if attitude in results["scenes"][s]["attitudes"]]
    pool = results["pooled"].get(attitude)
    lines = []
    for target in targets:
        lines.append(f"\n### Spearman(metric, {target.replace('_', ' ')}) - {attitude} poses, {key.replace('_', ' ')}"
                     " (negative = more information, lower error)\n")  # fmt: skip
        lines.append("| metric | source | " + " | ".join(scenes) + " | pooled |")
        lines.append("|---|---|" + "---|" * (len(scenes) + 1))
        for m in METRICS:
            for src in sources:
                cells = [_fmt(results["scenes"][s]["attitudes"][attitude][key][src][m][target]["rho"]) for s in scenes]
                cells.append(_fmt(pool[key][src][m][target]["rho"]) if pool else "n/a")
                lines.append(f"| {m} | {src} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def report(results):
    """The whole markdown report: tables, localization summary, recommendation."""
    parts = ["## Metric validity: Spearman rank correlation of information metrics with simulated localization\n",
             f"seed {results['seed']}, {results['settings']['poses']} poses x {results['settings']['trials']} trials "
             f"per scene, total {results['wall_s']['total']:.0f} s\n"]  # fmt: skip
    parts.append("| scene | attitude | failure rate | median pos. err (m) | median rot. err (deg) | seeing share |")
    parts.append("|---|---|---|---|---|---|")
    for s, r in results["scenes"].items():
        for a, ar in r["attitudes"].items():
            loc = ar["localization"]
            parts.append(f"| {s} | {a} | {loc['failure_rate']:.2f} | {loc['median_position_error_m']:.4f} | "
                         f"{loc['median_rotation_error_deg']:.3f} | {ar['seeing_share']:.2f} |")  # fmt: skip
    parts.append("\n### Degenerate values (yaw poses): share of poses\n")
    parts.append("| scene | field visibility | exact trace = 0 (blind) | field trace < 0 | field position_trace < 0 | "
                 "field logdet = -inf (indefinite / singular) | field position_crb = 0 |")  # fmt: skip
    parts.append("|---|---|---|---|---|---|---|")
    for s, r in results["scenes"].items():
        if "yaw" not in r["attitudes"]:
            continue
        d = r["attitudes"]["yaw"]["degenerate"]
        parts.append(f"| {s} | {r['field']['visibility']} | {d['exact']['trace']['zero']:.2f} | "
                     f"{d['field']['trace']['negative']:.2f} | {d['field']['position_trace']['negative']:.2f} | "
                     f"{d['field']['logdet']['minus_inf']:.2f} | {d['field']['position_crb']['zero']:.2f} |")  # fmt: skip
    parts.append(markdown_tables(results, "yaw"))
    parts.append("\nThe position / rotation error correlations are over the poses with at least one successful "
                 "trial; the blind poses fail every trial, so these are (nearly) the seeing poses already. Over "
                 "the seeing poses only, the failure rate and the combined score:")  # fmt: skip
    parts.append(markdown_tables(results, "yaw", targets=("failure_rate", "combined"), key="spearman_seeing"))
    if any("so3" in r["attitudes"] for r in results["scenes"].values()):
        parts.append(markdown_tables(results, "so3", targets=("position_error", "failure_rate")))
    rec = results["recommendation"]
    parts.append("\n### Recommendation\n")
    parts.append(f"**{rec['metric']}** ({rec['rule']}).\n")
    parts.append("| metric | score (field, yaw) | bootstrap win share | score (exact, yaw) |")
    parts.append("|---|---|---|---|")
    ex = results["recommendation_exact"]["score"]
    for m, s in rec["score"].items():
        parts.append(f"| {m} | {_fmt(s)} | {rec['bootstrap_win_share'].get(m, 0.0):.2f} | {_fmt(ex[m])} |")
    return "\n".join(parts) + "\n"


def run(scene_names=SCENES, n_poses=200, trials=20, seed=0, attitudes=ATTITUDES, bootstrap=200, nonnegative=None):
    """The whole benchmark; returns the JSON-ready results dict (with private arrays under ``_``).
    ``nonnegative``: the field's visibility fit (None: each scenario's ``field.visibility.nonnegative``)."""
    from benchmarks.field_vs_pointcloud import machine_info
    from planner import versions

    t0 = time.perf_counter()
    scenes = {}
    for name in scene_names:
        scenes[name] = run_scene(name, n_poses, trials, seed, attitudes, nonnegative)
    t_scenes = time.perf_counter() - t0
    results = {
        "description": __doc__.split("\n\n")[0],
        "sign_convention": ("Spearman correlations as computed, not negated: every metric is 'higher = more "
                            "information' and every target 'higher = worse localization', so a predictive metric "
                            "has a negative correlation"),
        "targets": {
            "position_error": "per pose: median position error (m) over the successful trials; poses without one "
                              "are left out",
            "rotation_error": "per pose: median rotation error (rad) over the successful trials; likewise",
            "failure_rate": "per pose: share of failed trials (too few landmarks or diverged)",
            "combined": "per pose: median over all trials of the position error, a failed trial counting as +inf "
                        "(failures rank above every finite error)",
        },
        "ties": "average ranks; -inf (logdet of a singular information) ranks lowest, zeros tie; NaN pairs dropped",
        "sources": {
            "exact": "point cloud, scenario camera model (scenes.camera_visibility), occlusion, field normals",
            "exact_pinhole": "point cloud, the localization's pinhole camera (planner.evaluation.evaluate.localization_camera), "
                             "occlusion, field normals",
            "field": "the scenario's field built with kernel='info', trilinear",
            "field_scalar": "trace / position_trace from their own scalar kernels, trilinear",
        },
        "subsets": {"spearman": "all poses",
                    "spearman_seeing": "poses whose localization camera sees >= localization.min_landmarks "
                                       "landmarks"},
        "seed": int(seed),
        "settings": {"scenes": list(scene_names), "poses": int(n_poses), "trials": int(trials),
                     "attitudes": list(attitudes), "bootstrap": int(bootstrap), "localization_init": "truth_noise",
                     "field_interpolation": "trilinear",
                     "visibility_nonnegative": "scenario" if nonnegative is None else bool(nonnegative)},
        "versions": versions(),
        "machine": machine_info(),
        "scenes": scenes,
        "pooled": {a: pooled(scenes, a) for a in attitudes},
    }  # fmt: skip
    t1 = time.perf_counter()
    if "yaw" in attitudes:
        results["recommendation"] = recommend(scenes, "yaw", "field", bootstrap, seed)
        results["recommendation_exact"] = recommend(scenes, "yaw", "exact", 0, seed)
    results["wall_s"] = {"scenes": t_scenes, "statistics": time.perf_counter() - t1,
                         "total": time.perf_counter() - t0}  # fmt: skip
    results["max_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return results


def _rounded(obj, digits=6):
    """Nested lists of floats rounded to ``digits`` significant digits (infinities and NaN kept)."""
    if isinstance(obj, dict):
        return {k: _rounded(v, digits) for k, v in obj.items()}
    a = np.asarray(obj, dtype=np.float64)
    finite = np.isfinite(a) & (a != 0.0)
    mag = np.zeros_like(a)
    mag[finite] = np.floor(np.log10(np.abs(a[finite])))
    scale = 10.0 ** (digits - 1 - mag)
    return np.where(finite, np.round(a * scale) / scale, a)


def poses_path(path):
    """Where the per-pose values go: ``<out stem>_poses.json`` next to the results."""
    path = Path(path)
    return path.with_name(path.stem + "_poses.json")


def write_results(results, path):
    """Write the results JSON, the per-pose values (:func:`poses_path`) and the markdown report
    (``.md``) next to it, each atomically."""
    path = Path(path)
    per_pose = {s: {a: _rounded(ar["_per_pose"]) for a, ar in r["attitudes"].items()}
                for s, r in results["scenes"].items()}  # fmt: skip
    results["per_pose_file"] = poses_path(path).name
    atomic_write(path, json.dumps(_json_safe(results), indent=1, allow_nan=False) + "\n")
    poses = {"seed": results["seed"], "settings": results["settings"],
             "note": "per pose: positions (m), camera optical-axis yaw (deg), every source/metric value, the "
                     "outcomes (errors in m and rad); null = NaN, \"-inf\"/\"inf\" = infinities",
             "scenes": per_pose}  # fmt: skip
    atomic_write(poses_path(path), json.dumps(_json_safe(poses), separators=(",", ":"), allow_nan=False) + "\n")
    atomic_write(path.with_suffix(".md"), report(results))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: 1 scene, 12 poses x 4 trials, yaw only")
    parser.add_argument("--out", default="benchmarks/results/metric_validity.json", help="results JSON")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--poses", type=int, default=None, help="poses per scene and attitude (default 200)")
    parser.add_argument("--trials", type=int, default=None, help="localization trials per pose (default 20)")
    parser.add_argument("--scenes", nargs="*", default=None, help=f"example names (default: {list(SCENES)})")
    parser.add_argument("--attitudes", nargs="*", default=None, choices=ATTITUDES)
    parser.add_argument("--bootstrap", type=int, default=None, help="bootstrap resamples of the recommendation")
    parser.add_argument("--visibility", choices=("scenario", "nonnegative", "signed"), default="scenario",
                        help="the field's visibility fit: the scenario's field.visibility.nonnegative (default: "
                             "non-negative), or forced")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.quick:
        defaults = dict(scenes=list(QUICK_SCENES), poses=12, trials=4, attitudes=["yaw"], bootstrap=10)
    else:
        defaults = dict(scenes=list(SCENES), poses=200, trials=20, attitudes=list(ATTITUDES), bootstrap=200)
    opts = {k: (getattr(args, k) if getattr(args, k) is not None else v) for k, v in defaults.items()}
    for k in ("poses", "trials"):
        if opts[k] < 1:
            parser.error(f"--{k}: must be >= 1, got {opts[k]}")
    unknown = [s for s in opts["scenes"] if s not in SCENES]
    if unknown:
        parser.error(f"--scenes: unknown {unknown}; known: {list(SCENES)}")
    nonnegative = {"scenario": None, "nonnegative": True, "signed": False}[args.visibility]
    results = run(opts["scenes"], opts["poses"], opts["trials"], args.seed, tuple(opts["attitudes"]),
                  opts["bootstrap"], nonnegative)  # fmt: skip
    results["settings"]["quick"] = bool(args.quick)
    write_results(results, args.out)
    print(report(results))
    print(f"wrote {args.out} ({results['wall_s']['total']:.1f} s)")
    return results


if __name__ == "__main__":
    main()
