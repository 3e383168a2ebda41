"""The result of a trajectory optimization: :class:`TrajectoryResult` (arrays, summary, the
``trajectory.csv`` writer, the picture and the result folder)."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field

import numpy as np

from field.rotations import matrix_to_quat_wxyz

from ..results.result import (
    check_out_folder,
    draw_path_top_view,
    draw_scene_top_view,
    information_text,
    out_folder,
    render_picture,
    top_view_png,
    write_run_folder,
)

__all__ = ["TrajectoryResult"]


@dataclass(frozen=True)
class TrajectoryResult:
    """Result of :func:`optimize_trajectory` (world frame, m, s, rad).

    ``times (K,)`` s from 0 to ``duration``; ``positions (K, 3)`` m; ``rotations (K, 3, 3)``
    ``R_world_cam``; ``body_rotations`` ``R_world_body``; ``information (K,)`` the metric at each
    sample (every ``sample_spacing`` of arclength); ``initial_information_min`` the minimum along
    the initial guess (the RRT* path's own dense samples, or the straight line's); ``cost`` the
    final value of each cost term (and ``total``); ``iterations`` L-BFGS-B iterations;
    ``optimization_time`` s in the optimizer (excludes the RRT* initial guess and setup).
    ``status``: ``solved`` | ``in_collision`` | ``no_initial_guess`` | ``invalid_start`` | ``invalid_goal``.
    ``stats`` holds the diagnostics (``rounds``, ``cost_evaluations``, ``metric_time`` (s in the
    point-cloud backend's metric calls; None with the field, which is queried inside the one-call
    cost), ``cost_time`` (s in the optimizer's calls of the cost function; the rest of
    ``optimization_time`` is L-BFGS-B's), ``optimizer_driver`` (``setulb`` or the ``minimize``
    fallback, :mod:`planner.trajectory.lbfgsb`), ``setup_time`` (s from the call to the optimizer's start: the
    world, the initial guess, the fit, the first cost call), ``postprocess_time`` (s of the time
    scaling, the reported samples and the dense check), ``total_time`` (s of the whole call; the
    summary reports it with its parts), ``maximin_value`` with ``init="maximin"``, ...).
    """

    solved: bool
    status: str
    message: str
    times: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    body_rotations: np.ndarray
    information: np.ndarray
    information_min: float
    information_mean: float
    initial_information_min: float
    path_length: float
    duration: float
    max_speed: float
    max_acceleration: float
    cost: dict
    iterations: int
    optimization_time: float
    seed: int
    init: str = "rrtstar"
    backend: str = "field"
    metric: str = ""
    threshold: float = math.nan
    name: str = ""
    control_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    initial_positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    initial_path_length: float = math.nan
    stats: dict = field(default_factory=dict)
    versions: dict = field(default_factory=dict)
    plot_context: object = field(default=None, repr=False, compare=False)
    scenario: dict | None = field(default=None, repr=False, compare=False)

    def summary(self):
        head = f"{self.name or 'trajectory'}: "
        if self.solved:
            total = self.stats.get("total_time", self.optimization_time)
            setup = self.stats.get("setup_time", 0.0)
            return (head + f"optimized ({self.init} init, {self.backend}) in {total:.2f} s (setup {setup:.2f} s, "
                    f"L-BFGS-B {self.optimization_time:.2f} s, checks {self.stats.get('postprocess_time', 0.0):.2f} s), "
                    f"{self.iterations} iterations, length {self.path_length:.2f} m, duration {self.duration:.2f} s, "
                    f"max speed {self.max_speed:.2f} m/s, {self.metric} min "
                    f"{information_text(self.metric, self.information_min)} (initial "
                    f"{information_text(self.metric, self.initial_information_min)}) (seed {self.seed})")
        return head + f"not solved ({self.status}): {self.message} (seed {self.seed})"

    def to_dict(self):
        from ..results.result import _json_value

        out = {k: _json_value(getattr(self, k)) for k in (
            "name", "solved", "status", "message", "init", "backend", "metric", "threshold", "seed",
            "information_min", "information_mean", "initial_information_min", "path_length",
            "initial_path_length", "duration", "max_speed", "max_acceleration", "iterations", "optimization_time")}
        out["n_samples"] = int(len(self.times))
        out["cost"] = _json_value(self.cost)
        out["control_points"] = {"columns": ["x", "y", "z", "yaw"], "rows": _json_value(self.control_points)}
        out["stats"] = _json_value(self.stats)
        out["versions"] = dict(self.versions)
        return out

    def trajectory_csv(self):
        """CSV text, the columns :data:`planner.results.csvio.TRAJECTORY_COLUMNS`: ``t`` s, then
        those of ``path.csv`` (``x y z`` m, ``cam_q*`` R_world_cam and ``body_q*`` R_world_body,
        scalar first, ``information``)."""
        from ..results.csvio import TRAJECTORY_COLUMNS

        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(TRAJECTORY_COLUMNS)
        if len(self.positions):
            q = matrix_to_quat_wxyz(self.rotations).reshape(-1, 4)
            qb = matrix_to_quat_wxyz(self.body_rotations).reshape(-1, 4)
            for t, p, a, b, m in zip(self.times, self.positions, q, qb, self.information):
                w.writerow([f"{t:.9g}", *(f"{v:.9g}" for v in (*p, *a, *b, m))])
        return buf.getvalue()

    def render_png(self, dpi=110):
        """Top view (PNG bytes): scene, landmarks, initial guess, trajectory coloured by information."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        from matplotlib.figure import Figure

        fig = Figure(figsize=(7.5, 6.5), dpi=dpi)
        ax = fig.add_subplot(1, 1, 1)
        draw_scene_top_view(ax, self.plot_context)
        if len(self.initial_positions) >= 2:
            q = self.initial_positions
            ax.plot(q[:, 0], q[:, 1], "--", color="0.5", lw=1.2, label=f"initial guess ({self.init})")
        if len(self.positions) >= 2:
            draw_path_top_view(fig, ax, self.positions, self.rotations, self.information, self.metric)
        title = f"{self.name or 'trajectory'} - optimized ({self.init} init, {self.backend})"
        if self.solved:
            title += (f"\nlength {self.path_length:.2f} m, {self.duration:.1f} s, min {self.metric} "
                      f"{self.information_min:.3g} (initial {self.initial_information_min:.3g})")
        else:
            title += f"\nnot solved: {self.status}"
        return top_view_png(fig, ax, title)

    def save(self, directory, plot=True, run_id=None, force=False):
        """Write ``result.json``, ``trajectory.csv``, ``scenario.yaml`` (when known) and (``plot``)
        ``trajectory.png`` into ``directory`` as one run: the same rules and scheme as
        :meth:`planner.PlanResult.save` (a new folder or a result folder of ours, an earlier run
        replaced only with ``force=True``, files no run wrote never deleted; the writers' lock;
        ``result.json`` with the run id and the SHA-256 of each file, written last; a picture that
        fails to render recorded in ``missing_pictures``, the run saved without it).
        Returns the directory as a :class:`pathlib.Path`."""
        d = out_folder(directory)
        check_out_folder(d, force=force)  # before the picture is rendered
        files = {"trajectory.csv": self.trajectory_csv().encode()}
        if self.scenario is not None:
            import yaml

            files["scenario.yaml"] = yaml.safe_dump(self.scenario, sort_keys=False, default_flow_style=None).encode()
        meta = self.to_dict()
        if plot:
            render_picture(files, meta, "trajectory.png", self.render_png)
        return write_run_folder(d, files, meta, run_id, force=force)
