"""Planning result: dataclass, atomic save (``result.json``, ``path.csv``, ``plan.png``, and files an ``extra`` writer adds)."""

from __future__ import annotations

import csv
import io
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from field.atomic import atomic_write
from field.rotations import matrix_to_quat_wxyz

from .csvio import PATH_COLUMNS
from .outfolder import OutFolderState, check_out_folder, folder_lock, out_folder, write_run_folder

__all__ = ["PlanResult", "PlotContext", "atomic_write_bytes", "check_out_folder", "folder_lock", "out_folder",
           "write_run_folder", "OutFolderState", "information_text"]


def information_text(metric, value):
    """``value`` of the information ``metric`` for people: 4 significant digits; ``n/a`` when
    not finite; a negative value of a metric that cannot be negative (``field.metrics.Metric.nonnegative``:
    it comes from the negative lobe of the field's smooth visibility model, not from the
    landmarks) as ``0 (negative: the visibility model's lobe)``."""
    from field.metrics import METRICS

    v = float(value)
    if not math.isfinite(v):
        return "n/a"
    m = METRICS.get(metric)
    if v < 0 and m is not None and m.nonnegative:
        return "0 (negative: the visibility model's lobe)"
    return f"{v:.4g}"


@dataclass(frozen=True)
class PlotContext:
    """What the top-view picture needs besides the path (not saved in ``result.json``).

    ``landmarks`` (M, 3) m; ``triangles`` (T, 3, 3) m or None (the scene mesh, world
    frame); ``lower``, ``upper`` (3,) m (the planning bounds); ``start``, ``goal`` (3,) m.
    """

    landmarks: np.ndarray
    triangles: np.ndarray | None
    lower: np.ndarray
    upper: np.ndarray
    start: np.ndarray
    goal: np.ndarray


@dataclass(frozen=True)
class PlanResult:
    """Result of :func:`planner.plan`.

    Frames and units: world frame, metres, seconds. Poses are sampled along the final path
    at the validity resolution (not only the planner's waypoints).

    Attributes
    ----------
    solved : bool
        An exact solution (reaching the goal) was found.
    exact : bool
        Same as ``solved`` (OMPL's wording); ``status`` tells approximate solutions apart.
    status : str
        ``exact`` | ``approximate`` | ``no_solution`` | ``invalid_start`` | ``invalid_goal``.
    message : str
        Human-readable reason (empty when solved).
    positions : (K, 3) float64
        Camera/body positions along the path (m). ``(0, 3)`` when there is no path.
    rotations : (K, 3, 3) float64
        Camera attitudes ``R_world_cam`` (camera-to-world; what the information metric uses).
    body_rotations : (K, 3, 3) float64
        Body attitudes ``R_world_body`` (``rotations = body_rotations @ R_body_cam``).
    waypoints : (W, 3) float64
        The planner's waypoint positions (m).
    information : (K,) float64
        Information metric (``metric``) at each pose.
    information_min, information_mean : float
        (NaN without a path.)
    path_length : float
        Translational length (m).
    cost : float
        ``length_weight * path_length + information_weight * information_cost``.
    information_cost : float
        The shaped information integral along the path (m x shaping units).
    planning_time : float
        Seconds spent in the planner (excludes setup and post-processing).
    iterations : int
        Planner iterations (OMPL's count; RRTConnect: loop evaluations; PRM*: milestones).
    planner, space, metric, shaping, backend : str
    threshold : float or None
        The threshold of the threshold shaping (after defaulting).
    length_weight, information_weight : float
    seed : int
    cost_trace : (T, 3) float64
        Best cost over time: elapsed s, iterations, best cost (inf before a solution).
    versions : dict
        Library versions (numpy, scipy, numba, ompl, ...).
    options : dict
        The effective planning options.
    name : str
        Scenario name.
    stats : dict
        Extra counters (motion cost calls, cache hits, checks, stop reason, ...).
    """

    solved: bool
    exact: bool
    status: str
    message: str
    positions: np.ndarray
    rotations: np.ndarray
    body_rotations: np.ndarray
    waypoints: np.ndarray
    information: np.ndarray
    information_min: float
    information_mean: float
    path_length: float
    cost: float
    information_cost: float
    planning_time: float
    iterations: int
    planner: str
    space: str
    metric: str
    shaping: str
    backend: str
    threshold: float | None
    length_weight: float
    information_weight: float
    seed: int
    cost_trace: np.ndarray
    versions: dict
    options: dict
    name: str = ""
    #: Convention of the information (``"centred"``, or the paper's ``"global"``).
    perturbation: str = "centred"
    stats: dict = field(default_factory=dict)
    plot_context: PlotContext | None = field(default=None, repr=False, compare=False)
    #: The scenario that was planned (``scenes.scenario_to_dict``); saved as ``scenario.yaml``
    #: so that ``python -m planner evaluate`` can rebuild the world.
    scenario: dict | None = field(default=None, repr=False, compare=False)

    # -- serialization ------------------------------------------------------------------
    def summary(self):
        """One-line summary."""
        if self.solved:
            return (
                f"{self.name or 'plan'}: solved by {self.planner} in {self.planning_time:.2f} s, "
                f"{self.iterations} iterations, length {self.path_length:.2f} m, cost {self.cost:.3f}, "
                f"{self.metric} min {information_text(self.metric, self.information_min)} mean "
                f"{information_text(self.metric, self.information_mean)} (seed {self.seed})"
            )
        return f"{self.name or 'plan'}: not solved ({self.status}): {self.message} (seed {self.seed})"

    def to_dict(self):
        """JSON-ready dict (arrays as lists; ``inf``/``nan`` as ``null``)."""
        out = {}
        for key in (
            "name", "solved", "exact", "status", "message", "planner", "space", "metric", "shaping",
            "backend", "perturbation", "threshold", "length_weight", "information_weight", "seed", "path_length", "cost",
            "information_cost", "information_min", "information_mean", "planning_time", "iterations",
        ):
            out[key] = _json_value(getattr(self, key))
        out["n_poses"] = int(len(self.positions))
        out["waypoints"] = _json_value(self.waypoints)
        out["cost_trace"] = {
            "columns": ["elapsed_s", "iterations", "best_cost"],
            "rows": _json_value(self.cost_trace),
        }
        out["versions"] = dict(self.versions)
        out["options"] = _json_value(self.options)
        out["stats"] = _json_value(self.stats)
        return out

    def path_csv(self):
        """CSV text, the columns :data:`planner.results.csvio.PATH_COLUMNS`: ``x y z`` (m), the
        camera quaternion ``cam_qw cam_qx cam_qy cam_qz`` (R_world_cam, scalar first), the body
        quaternion ``body_qw body_qx body_qy body_qz`` (R_world_body), ``information``."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(PATH_COLUMNS)
        if len(self.positions):
            qc = matrix_to_quat_wxyz(self.rotations).reshape(-1, 4)
            qb = matrix_to_quat_wxyz(self.body_rotations).reshape(-1, 4)
            for p, a, b, m in zip(self.positions, qc, qb, self.information):
                w.writerow([*(f"{v:.9g}" for v in p), *(f"{v:.9g}" for v in a), *(f"{v:.9g}" for v in b), f"{m:.9g}"])
        return buf.getvalue()

    def save(self, directory, plot=True, run_id=None, force=False, extra=None):
        """Write ``result.json``, ``path.csv``, ``scenario.yaml`` (when known) and (``plot=True``) ``plan.png`` into
        ``directory``, as one run.

        ``directory`` must be a new (or empty) folder, or a result folder of ours; one that holds
        an earlier run is replaced only with ``force=True``, and a folder holding files no run
        wrote is refused even then (:func:`check_out_folder`, ``ValueError`` naming ``--out``).
        The files are written into a temporary folder next to ``directory`` first, under the
        folder's writers' lock (:func:`write_run_folder`): a new ``directory`` is that folder
        renamed into place (all files or none); in an existing one, at every moment the folder
        holds either no ``result.json`` or one run's complete set. ``result.json`` records the run
        id and the SHA-256 of each file, which ``planner evaluate`` checks.

        A picture that fails to render does not lose the run: the other files are saved, a
        warning is logged and ``result.json``'s ``missing_pictures`` records the reason.

        ``extra``: ``None``, or ``callable(folder) -> list of file names`` that writes more of the
        run's files into the temporary folder after the run's own (it may read them), e.g.
        :func:`planner.presentation.view.add_view` for ``view.html``.

        Returns the directory as a :class:`pathlib.Path`.
        """
        d = out_folder(directory)
        check_out_folder(d, force=force)  # before the picture and the view are rendered
        files = {"path.csv": self.path_csv().encode()}
        if self.scenario is not None:
            import yaml

            files["scenario.yaml"] = yaml.safe_dump(self.scenario, sort_keys=False, default_flow_style=None).encode()
        meta = self.to_dict()
        if plot:
            render_picture(files, meta, "plan.png", self.render_png)
        write_run_folder(d, files, meta, run_id, force=force, extra=extra)
        return d

    # -- picture ------------------------------------------------------------------------
    def render_png(self, dpi=110):
        """Top view (PNG bytes): scene, landmarks, path coloured by information, view directions."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        from matplotlib.figure import Figure

        fig = Figure(figsize=(7.5, 6.5), dpi=dpi)
        ax = fig.add_subplot(1, 1, 1)
        draw_scene_top_view(ax, self.plot_context)
        if len(self.positions) >= 2:
            draw_path_top_view(fig, ax, self.positions, self.rotations, self.information, self.metric)
            if len(self.waypoints):
                ax.plot(self.waypoints[:, 0], self.waypoints[:, 1], "k.", ms=3)
        title = f"{self.name or 'plan'} - {self.planner}, w_info={self.information_weight:g}"
        if self.solved:
            title += f"\nlength {self.path_length:.2f} m, min {self.metric} {self.information_min:.3g}"
        else:
            title += f"\nnot solved: {self.status}"
        return top_view_png(fig, ax, title)


def render_picture(files, meta, name, render):
    """Add the picture ``render()`` (PNG bytes) to a run's ``files`` as ``name``; when rendering
    fails (any exception: a bad font, a title matplotlib cannot lay out, ...) log a warning and
    record the reason in ``meta["missing_pictures"][name]`` instead, so that the run is saved
    without it."""
    try:
        files[name] = render()
    except Exception as exc:  # noqa: BLE001 - a picture must never lose the run
        text = str(exc).strip()
        reason = f"{type(exc).__name__}: {text.splitlines()[0]}" if text else type(exc).__name__
        logging.getLogger(__name__).warning("%s: the picture could not be rendered (%s); the run is saved without it",
                                            name, reason)  # fmt: skip
        meta.setdefault("missing_pictures", {})[name] = reason


def draw_path_top_view(fig, ax, positions, rotations, information, metric):
    """A path on a top view: segments coloured by the mean ``information (K,)`` of their ends
    (a colour bar labelled with ``metric``; non-finite segments at the smallest finite value)
    and the optical axes of about 25 of the ``rotations (K, 3, 3)`` (``R_world_cam``) at their
    ``positions (K, 3)`` m. Shared by the plan and the trajectory pictures."""
    from matplotlib.collections import LineCollection

    p = positions
    seg = np.stack([p[:-1, :2], p[1:, :2]], axis=1)
    info = np.asarray(information, dtype=np.float64)
    val = 0.5 * (info[:-1] + info[1:])
    finite = np.isfinite(val)
    lc = LineCollection(seg, cmap="viridis", linewidths=3.0)
    lc.set_array(np.where(finite, val, np.nanmin(val[finite]) if finite.any() else 0.0))
    ax.add_collection(lc)
    fig.colorbar(lc, ax=ax, label=f"information ({metric})")
    step = max(1, len(p) // 25)
    axis = rotations[::step, :, 2]  # optical axes
    ax.quiver(p[::step, 0], p[::step, 1], axis[:, 0], axis[:, 1], angles="xy", scale_units="xy",
              scale=2.5, width=0.003, color="tab:orange", label="view direction")


def top_view_png(fig, ax, title):
    """Finish a top view (equal axes in m, ``title`` as plain text, legend) and return it as PNG bytes."""
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title, fontsize=10, usetex=False, parse_math=False)  # plain text: a name may hold "$"
    ax.legend(loc="upper left", fontsize=7, framealpha=0.7)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    return buf.getvalue()


def draw_scene_top_view(ax, ctx):
    """Top view of a :class:`PlotContext` on matplotlib axes ``ax``: the scene's walls (vertical
    faces as footprint lines, raised tops shaded; floor and ceiling left out), the landmarks, the
    planning box, start and goal. Shared by the plan and the trajectory pictures."""
    from matplotlib.collections import LineCollection, PolyCollection

    if ctx is None:
        return
    if ctx.triangles is not None and len(ctx.triangles):
        tri = np.asarray(ctx.triangles, dtype=np.float64)
        # drop floor and ceiling (horizontal faces at the bounds' bottom/top): they would
        # cover the whole picture
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        horiz = np.abs(n[:, 2]) > 0.9 * np.linalg.norm(n, axis=1)
        z = tri[:, :, 2].mean(axis=1)
        span = float(ctx.upper[2] - ctx.lower[2])
        floor_ceiling = horiz & ((z <= ctx.lower[2] + 0.05 * span) | (z >= ctx.upper[2] - 0.05 * span))
        tri = tri[~floor_ceiling & ~horiz]  # vertical faces project to their footprint lines
        tops = np.asarray(ctx.triangles, dtype=np.float64)[horiz & ~floor_ceiling]
        if len(tops):
            ax.add_collection(PolyCollection(tops[:, :, :2], facecolors="0.45", edgecolors="none", alpha=0.6))
        if len(tri):
            seg = np.concatenate([tri[:, [0, 1], :2], tri[:, [1, 2], :2], tri[:, [2, 0], :2]], axis=0)
            ax.add_collection(LineCollection(seg, colors="0.3", linewidths=0.8))
    if len(ctx.landmarks):
        lm = np.asarray(ctx.landmarks)
        ax.scatter(lm[:, 0], lm[:, 1], s=3.0, c="tab:blue", alpha=0.5, label="landmarks", rasterized=True)
    lo, hi = np.asarray(ctx.lower), np.asarray(ctx.upper)
    ax.plot([lo[0], hi[0], hi[0], lo[0], lo[0]], [lo[1], lo[1], hi[1], hi[1], lo[1]], "k--", lw=0.8)
    ax.plot(*ctx.start[:2], "go", ms=9, label="start")
    ax.plot(*ctx.goal[:2], "r*", ms=13, label="goal")
    ax.set_xlim(lo[0] - 0.2, hi[0] + 0.2)
    ax.set_ylim(lo[1] - 0.2, hi[1] + 0.2)


def atomic_write_bytes(path, data):
    """Write ``data`` to ``path`` through a temporary file in the same folder + rename."""
    atomic_write(path, data)


def _json_value(v):
    if isinstance(v, np.ndarray):
        return _json_value(v.tolist())
    if isinstance(v, (list, tuple)):
        return [_json_value(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _json_value(x) for k, x in v.items()}
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    return str(v)
