"""Planning result: dataclass, atomic save (``result.json``, ``path.csv``, ``plan.png``, optionally ``view.html``)."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from field.atomic import atomic_write
from field.rotations import matrix_to_quat_wxyz

__all__ = ["PlanResult", "PlotContext", "atomic_write_bytes", "check_out_folder", "folder_lock", "write_run_folder",
           "OutFolderState"]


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
                f"{self.metric} min {self.information_min:.4g} mean {self.information_mean:.4g} (seed {self.seed})"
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
        """CSV text: ``x y z`` (m), camera quaternion ``qw qx qy qz`` (R_world_cam, scalar
        first), body quaternion ``bw bx by bz``, ``information``."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["x", "y", "z", "qw", "qx", "qy", "qz", "bw", "bx", "by", "bz", "information"])
        if len(self.positions):
            qc = matrix_to_quat_wxyz(self.rotations).reshape(-1, 4)
            qb = matrix_to_quat_wxyz(self.body_rotations).reshape(-1, 4)
            for p, a, b, m in zip(self.positions, qc, qb, self.information):
                w.writerow([*(f"{v:.9g}" for v in p), *(f"{v:.9g}" for v in a), *(f"{v:.9g}" for v in b), f"{m:.9g}"])
        return buf.getvalue()

    def save(self, directory, plot=True, run_id=None, view=False, force=False):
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

        ``view=True`` also writes ``view.html``, the interactive 3D view (:func:`planner.view.write_view`;
        needs plotly, ``pip install -e '.[view]'``, and the scenario), as one of the run's files.

        Returns the directory as a :class:`pathlib.Path`.
        """
        d = out_folder(directory)
        check_out_folder(d, force=force)  # before the picture and the view are rendered
        if view and self.scenario is None:
            raise ValueError("view: the 3D view needs the planned scenario (plan a scenario with planner.plan)")
        files = {"path.csv": self.path_csv().encode()}
        if self.scenario is not None:
            import yaml

            files["scenario.yaml"] = yaml.safe_dump(self.scenario, sort_keys=False, default_flow_style=None).encode()
        meta = self.to_dict()
        if plot:
            render_picture(files, meta, "plan.png", self.render_png)
        extra = None
        if view:
            if len(self.positions):
                from .view import VIEW_FILE, write_view

                def extra(folder):  # in the temporary folder, after the run's files (it reads them)
                    write_view(folder, folder / VIEW_FILE)
                    return [VIEW_FILE]
            else:
                logging.getLogger(__name__).warning("view: no path (%s); view.html not written", self.status)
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


def _umask():
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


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


# ----------------------------------------------------------------------------- result folders
#: The journal a writer puts into an existing result folder before it changes anything there: the
#: names of every file of ours the folder may hold until the new run's ``result.json`` is in place
#: (a writer killed midway leaves it, and the next writer recognizes the folder by it).
JOURNAL_FILE = ".planner-write.json"


def _temp_pattern(name):
    """Regex of the temporary names ``tempfile.mkdtemp``/``mkstemp`` give next to ``name``
    (``.NAME.XXXXXXXX.tmp``; our run folders and atomic file writes)."""
    import re

    return re.compile(rf"^\.{re.escape(name)}\.[a-z0-9_]{{8}}\.tmp$")


def out_folder(directory):
    """The ``--out`` folder as a :class:`pathlib.Path`, after the checks that need no file system
    state: refuses ``None``, an empty string (an unset shell variable: it would name the current
    folder) and the current folder itself (``ValueError`` naming ``--out``)."""
    import os

    if directory is None or (isinstance(directory, (str, bytes)) and not os.fsdecode(directory)):
        raise ValueError(f"--out: must name a folder for the run, got {directory!r} "
                         "(an empty name would write into the current folder)")  # fmt: skip
    d = Path(os.fsdecode(directory))
    try:
        here = os.path.samefile(d, os.getcwd()) if d.exists() else False
    except OSError:
        here = False
    if here:
        raise ValueError(f"--out: {directory} is the current folder; give a new folder for the run")
    return d


def read_json_record(path, max_bytes):
    """The JSON object in the regular file ``path`` (at most ``max_bytes``), or None when it is
    missing, not a regular file, too large, not UTF-8 JSON or not an object."""
    from field.safe_io import read_bounded

    try:
        data = json.loads(read_bounded(path, "--out", max_bytes).decode("utf-8"))
    except (OSError, ValueError, RecursionError):  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        return None
    return data if isinstance(data, dict) else None


def _record_names(meta):
    """Names of the run files a ``result.json`` (or journal) record lists, or None when ``meta``
    is not a run record of ours (a string ``run_id`` and a ``files`` mapping)."""
    from .limits import RUN_FILES

    if not isinstance(meta, dict) or not isinstance(meta.get("run_id"), str) or not isinstance(meta.get("files"), dict):
        return None
    return {n for n in meta["files"] if n in RUN_FILES} | {"result.json"}


def _is_companion(path):
    """``path`` is a file a later command of ours added to the folder: a ``localization.json`` of
    ``planner evaluate`` (its first key ``result_dir``) or a ``view.html`` of ``planner view``
    (its ``<title>...: 3D view</title>``)."""
    import os
    import stat

    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return False
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    if path.name == "localization.json":
        return head.startswith(b'{\n  "result_dir": ')
    if path.name == "view.html":
        return b": 3D view</title>" in head and b"<html" in head.lower()
    return False


@dataclass(frozen=True)
class OutFolderState:
    """What :func:`check_out_folder` found at an ``--out`` folder.

    ``exists``: the folder exists. ``run_id``: the run whose complete set it holds (None: none).
    ``ours``: names of the files in it that our writers wrote (removable when replaced),
    ``temporaries``: stale temporary files of ours in it (``.NAME.XXXXXXXX.tmp``, the journal).
    """

    exists: bool
    run_id: str | None = None
    ours: frozenset = frozenset()
    temporaries: frozenset = frozenset()


def check_out_folder(directory, force=False):
    """Check that a run may be written into ``directory`` (the ``--out`` of ``run``/``optimize``).

    Allowed: a new folder; an empty folder; a result folder of ours -- recognized by its run
    record (a ``result.json`` with our ``run_id`` and ``files``, or the journal of a writer that
    was killed midway) -- whose every file is ours (the record's files, ``result.json``, the
    ``localization.json``/``view.html`` of later commands, stale temporaries). A folder that holds
    a complete earlier run is replaced only with ``force=True`` (``--force``). Refused
    (``ValueError`` naming ``--out``): an empty name, the current folder, a file, a folder that
    is not a result folder of ours, and a result folder that also holds files no run wrote --
    these are never deleted, even with ``force``.

    Returns an :class:`OutFolderState`.
    """
    import os

    from .limits import MAX_RESULT_FILE_BYTES, RUN_FILES

    d = out_folder(directory)
    if not os.path.lexists(d):
        return OutFolderState(exists=False)
    if not d.is_dir():
        raise NotADirectoryError(f"--out: {d} exists and is not a folder")
    try:
        entries = sorted(p.name for p in d.iterdir())
    except OSError as exc:
        raise ValueError(f"--out: cannot list {d}: {exc.strerror or type(exc).__name__}") from None
    if not entries:
        return OutFolderState(exists=True)
    meta = read_json_record(d / "result.json", MAX_RESULT_FILE_BYTES) if "result.json" in entries else None
    names = _record_names(meta)
    journal = _record_names(read_json_record(d / JOURNAL_FILE, MAX_RESULT_FILE_BYTES)) if JOURNAL_FILE in entries else None
    if names is None and journal is None:
        why = "its result.json is not a run record of the planner" if "result.json" in entries else "no result.json"
        raise ValueError(f"--out: {d} is a folder that is not a result folder of the planner ({why}); "
                         "give a new folder for the run")  # fmt: skip
    names = (names or set()) | (journal or set())
    ours, temporaries, foreign = set(), set(), []
    temp = [_temp_pattern(n) for n in (*RUN_FILES, JOURNAL_FILE)]
    for name in entries:
        p = d / name
        regular = p.is_file() and not p.is_symlink()
        if name == JOURNAL_FILE or (regular and any(t.match(name) for t in temp)):
            temporaries.add(name)
        elif regular and (name in names or _is_companion(p)):
            ours.add(name)
        else:
            foreign.append(name)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise ValueError(f"--out: {d} is a result folder that also holds files no run wrote ({shown}); they are "
                         "never deleted: give a new folder for the run")  # fmt: skip
    run_id = meta["run_id"] if _record_names(meta) is not None else None
    if run_id is not None and not force:
        raise ValueError(f"--out: {d} already holds run {run_id}; pass --force (force=True) to replace it, "
                         "or give a new folder")  # fmt: skip
    return OutFolderState(exists=True, run_id=run_id, ours=frozenset(ours), temporaries=frozenset(temporaries))


@contextlib.contextmanager
def folder_lock(directory, timeout=None):
    """Hold the writers' lock of the result folder ``directory`` (a context manager).

    The lock is an exclusive ``fcntl.flock`` on the folder's parent folder (which exists before
    the result folder does, and where its temporary folders live; no lock file is left behind):
    writers into folders of one parent -- ``run``/``optimize`` and the ``localization.json`` of
    ``evaluate`` -- take turns. Waits up to ``timeout`` s (default
    :data:`planner.limits.OUT_LOCK_TIMEOUT_S`), then raises ``TimeoutError`` (one line naming
    ``--out``). Yields the parent folder (an absolute :class:`pathlib.Path`).
    """
    import fcntl
    import os
    import time

    from .limits import OUT_LOCK_TIMEOUT_S

    parent = Path(os.path.realpath(directory)).parent
    parent.mkdir(parents=True, exist_ok=True)
    wait = OUT_LOCK_TIMEOUT_S if timeout is None else float(timeout)
    fd = os.open(parent, os.O_RDONLY | os.O_DIRECTORY)
    try:
        deadline = time.monotonic() + wait
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    raise TimeoutError(f"--out: {directory} is being written by another process (its lock on "
                                       f"{parent} was held for more than {wait:g} s); try again later") from None
                time.sleep(0.05)
        try:
            yield parent
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _clean_stale_temporaries(d, state):
    """Remove what killed writers left (call with :func:`folder_lock` held: every writer creates
    its temporaries under the lock, so each one found is stale): temporary run folders
    ``.NAME.XXXXXXXX.tmp`` next to ``d`` that hold only run files, and the stale temporary files
    of ours inside ``d`` (``state.temporaries`` but the journal, which the next write replaces)."""
    import os
    import shutil

    from .limits import RUN_FILES

    log = logging.getLogger(__name__)
    pattern = _temp_pattern(d.name)
    for p in d.parent.iterdir():
        if not pattern.match(p.name) or p.is_symlink() or not p.is_dir():
            continue
        try:
            inside = list(p.iterdir())
        except OSError:
            continue
        if all(q.name in RUN_FILES and q.is_file() and not q.is_symlink() for q in inside):
            shutil.rmtree(p, ignore_errors=True)
            log.info("--out: removed %s, a temporary folder left by an interrupted writer", p)
    for name in state.temporaries - {JOURNAL_FILE}:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(d / name)


def write_run_folder(directory, files, meta, run_id=None, force=False, extra=None):
    """Write one run's ``files`` (``{name: bytes}``) and its ``result.json`` into ``directory``.

    ``directory`` must be a new (or empty) folder or a result folder of ours
    (:func:`check_out_folder`; one holding a complete earlier run only with ``force=True``).
    ``result.json`` is ``meta`` plus the run id (a new UUID unless given) and the SHA-256 of each
    file. Everything happens under the folder's writers' lock (:func:`folder_lock`), after the
    temporary folders of killed writers were removed. The files are written into a temporary
    folder next to ``directory`` first; ``extra`` (a callable ``f(folder) -> names``) may then add
    files there (the 3D view, which reads the run's files), and they join the record. A new
    ``directory`` is that folder renamed into place (all files or none). Into an existing one: a
    journal of every file name of ours is written first, then ``result.json`` and the files of
    ours that this run does not write are removed (never a file no run wrote), the new files moved
    in, ``result.json`` last, and the journal removed: at every moment the folder holds no
    ``result.json`` or one run's complete set. Used by :meth:`PlanResult.save` and
    :meth:`planner.trajectory.TrajectoryResult.save`.

    Returns the directory as a :class:`pathlib.Path`.
    """
    import hashlib
    import os
    import shutil
    import tempfile
    import uuid

    d = out_folder(directory)
    check_out_folder(d, force=force)  # fail before the lock wait on what needs no lock
    meta = dict(meta)
    meta["run_id"] = uuid.uuid4().hex if run_id is None else str(run_id)
    meta["files"] = {name: hashlib.sha256(data).hexdigest() for name, data in files.items()}
    files = dict(files)

    def record(folder):
        with open(folder / "result.json", "wb") as fh:
            fh.write((json.dumps(meta, indent=2) + "\n").encode())
            fh.flush()
            os.fsync(fh.fileno())

    real = Path(os.path.realpath(d))
    with folder_lock(real):
        state = check_out_folder(d, force=force)  # again, now that no other writer can change it
        _clean_stale_temporaries(real, state)
        tmp = Path(tempfile.mkdtemp(prefix=f".{real.name}.", suffix=".tmp", dir=real.parent))
        try:
            for name, data in files.items():
                with open(tmp / name, "wb") as fh:
                    fh.write(data)
                    fh.flush()
                    os.fsync(fh.fileno())
            record(tmp)
            if extra is not None:
                for name in extra(tmp):
                    meta["files"][name] = hashlib.sha256((tmp / name).read_bytes()).hexdigest()
                    files[name] = None
                record(tmp)
            files["result.json"] = None
            os.chmod(tmp, 0o777 & ~_umask())
            for name in files:
                os.chmod(tmp / name, 0o666 & ~_umask())
            if not state.exists:
                os.rename(tmp, real)  # the whole set at once
            else:
                _replace_run(real, tmp, files, state)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return d


def _replace_run(d, tmp, files, state):
    """Move the run in ``tmp`` into the existing result folder ``d`` (see :func:`write_run_folder`)."""
    import os

    journal = {"run_id": json.loads((tmp / "result.json").read_text())["run_id"],
               "files": {n: "" for n in sorted(state.ours | set(files))}}  # fmt: skip
    atomic_write(d / JOURNAL_FILE, json.dumps(journal, indent=2) + "\n")
    # withdraw the old run's marker first, then the other files of ours this run does not write
    for name in ["result.json", *sorted(state.ours - set(files))]:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(d / name)
    for name in [n for n in files if n != "result.json"] + ["result.json"]:
        os.replace(tmp / name, d / name)
    os.unlink(d / JOURNAL_FILE)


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
