"""Planning on a real map (issue 14): how close is the field from a COLMAP model to the truth?

On the ``colmap_room`` example with the model of a simulated survey (:mod:`scenes.survey`, written
to a temporary folder: its point ids name the true landmarks; the committed example is a real
reconstruction, :mod:`scenes.reconstruction`),
compare the field of the scenario's metric built from the COLMAP landmarks (triangulated
positions, normals from tracks) with fields from the true landmarks, at every collision-free
voxel centre and ``--yaws`` camera headings: Spearman rank correlation of the metric.

Variants: ``true_same`` (the true positions and face normals of the points the model holds),
``true_all`` (every true landmark, including those the survey never tracked) and
``colmap_true_normals`` (COLMAP positions, true normals: separates normals from positions); each
with back-face culling as in the example and without it.

    python -m benchmarks.real_map --out benchmarks/results/real_map.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
from dataclasses import replace

import numpy as np

from field.atomic import atomic_write

EXAMPLE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scenes", "examples",
                       "colmap_room.yaml")  # fmt: skip


def simulated_example(folder, scenario_path=EXAMPLE):
    """The ``colmap_room`` example with its model replaced by the simulated survey's
    (:func:`scenes.survey.simulate_survey`, written to ``folder``): point ids name the true
    landmarks. Returns the scenario file's path."""
    import yaml

    from scenes.survey import simulate_survey, write_survey

    scale, T = write_survey(simulate_survey(), folder)
    d = yaml.safe_load(open(scenario_path, encoding="utf-8"))
    d["scene"]["mesh"] = os.path.join(os.path.dirname(os.path.abspath(scenario_path)), d["scene"]["mesh"])
    d["landmarks"].update(path=os.path.join(folder, "sparse"), scale=float(scale), transform=T.tolist(), min_track_length=3)
    path = os.path.join(folder, "colmap_room_simulated.yaml")
    with open(path, "w", encoding="utf-8") as fh:
        yaml.safe_dump(d, fh)
    return path


def run(scenario_path=EXAMPLE, yaws=8):
    import tempfile

    with tempfile.TemporaryDirectory(prefix="real-map-") as tmp:
        return _run(simulated_example(tmp, scenario_path), yaws)


def _run(scenario_path, yaws):
    from benchmarks.metric_validity import spearman
    from field.rotations import yaw_to_matrix
    from scenes import build_field, build_world, load_scenario
    from scenes.landmarks import reject_inside
    from scenes.survey import truth

    sc = load_scenario(scenario_path)
    w = build_world(sc)
    _, keep = reject_inside(w.colmap.points, w.solids)
    ids = w.colmap.point_ids[keep] - 1  # scenes.survey: point id = true landmark index + 1
    tp, tn = truth()
    variants = {
        "colmap": (w.landmarks, w.landmark_normals),
        "true_same": (tp[ids], tn[ids]),
        "true_all": (tp, tn),
        "colmap_true_normals": (w.landmarks, tn[ids]),
    }
    metric = sc.objective.metric
    out = {"scenario": sc.name, "metric": metric, "yaws": yaws, "n_colmap": len(w.landmarks), "n_true": len(tp),
           "position_error_median_m": float(np.median(np.linalg.norm(w.landmarks - tp[ids], axis=1))),
           "normal_angle_median_deg": float(np.degrees(np.median(np.arccos(np.clip(
               np.sum(w.landmark_normals * tn[ids], axis=1), -1, 1))))),
           "spearman": {}}  # fmt: skip
    for cull in (True, False):
        s = replace(sc, field=replace(sc.field, cull_backfaces=cull))
        vals = {}
        for name, (pts, nrm) in variants.items():
            wv = replace(w, landmarks=np.asarray(pts), landmark_faces=None, source_normals=np.asarray(nrm))
            f = build_field(s, wv)
            if name == "colmap":
                centers = f.voxel_centers.reshape(-1, 3)
                free = w.collision.is_valid_many(centers)
                P = np.repeat(centers[free], yaws, axis=0)
                yaw = np.tile(np.linspace(-math.pi, math.pi, yaws, endpoint=False), int(free.sum()))
                R = yaw_to_matrix(yaw, np.asarray(sc.camera.mount(), dtype=np.float64))
                out["n_free_voxels"] = int(free.sum())
            vals[name] = f.metric(P, R, metric=metric)
        key = "cull_backfaces" if cull else "no_culling"
        out["spearman"][key] = {name: spearman(vals["colmap"], vals[name])[0] for name in variants if name != "colmap"}
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default=EXAMPLE)
    parser.add_argument("--yaws", type=int, default=8)
    parser.add_argument("--quick", action="store_true", help="smoke run (2 headings)")
    parser.add_argument("--out", default=None, help="JSON output file")
    args = parser.parse_args(argv)
    res = run(args.scenario, yaws=2 if args.quick else args.yaws)
    text = json.dumps(res, indent=2)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        atomic_write(args.out, text + "\n")
    print(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
