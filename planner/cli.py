"""Command line: ``python -m planner run SCENARIO.yaml --out DIR``, ``python -m planner list``,
``python -m planner evaluate RESULT_DIR``, ``python -m planner field SCENARIO --out FILE.png``
(top view of the field's best view direction) and ``python -m planner view DIR|SCENARIO``
(interactive 3D view, self-contained HTML), ``python -m planner optimize SCENARIO --out DIR``
(smooth trajectory optimized on the field's gradients, :mod:`planner.trajectory.optimize`),
``python -m planner build-field SCENARIO --out map.zarr`` (the field as a tiled store built on
Dask, :mod:`field.tiled`; plan on it with ``field.path: map.zarr``).

Exit status: 0 solved, 1 error (bad scenario or arguments: one line on stderr), 2 not solved,
130 interrupted (Ctrl-C: the line ``interrupted`` on stderr).

``--out`` of ``run``/``optimize`` is a new folder or a result folder of ours (its ``result.json``
run record); replacing an earlier run there needs ``--force``, and a folder holding files that no
run wrote is refused even then (:func:`planner.results.result.check_out_folder`).
Progress lines (elapsed, iterations, best cost) go to stderr while planning; the final
one-line summary goes to stdout.
"""

from __future__ import annotations

import argparse
import atexit
import logging
import math
import os
import sys

__all__ = ["main", "build_parser"]

EXIT_SOLVED, EXIT_ERROR, EXIT_UNSOLVED = 0, 1, 2
#: Exit status after Ctrl-C (SIGINT): 128 + the signal number, as a shell reports it.
EXIT_INTERRUPTED = 130
_FORCE_HELP = ("replace the earlier run in --out (a result folder of ours only; files that no run wrote are "
               "never deleted)")


class UsageError(Exception):
    """A command-line usage error (argparse's), reported as one line with exit status 1."""


class _Parser(argparse.ArgumentParser):
    """argparse exits with status 2 on a usage error, the "not solved" status here: raise instead."""

    def error(self, message):
        raise UsageError(f"{self.prog}: {message} (see --help)")


class RegistryChoices:
    """argparse ``choices`` that are a registry's names, read from the registry itself when
    argparse first asks (to check a value, or to print the subcommand's ``--help``): the
    registries' modules import numba and scipy, which parsing ``python -m planner --help`` or a
    usage error must not wait for. ``module``, ``name``: where the registry lives."""

    def __init__(self, module, name):
        self.module = module
        self.name = name

    def registry(self):
        """The registry (a dict keyed by name)."""
        import importlib

        return getattr(importlib.import_module(self.module), self.name)

    def __contains__(self, value):
        return value in self.registry()

    def __iter__(self):
        return iter(self.registry())

    def __len__(self):
        return len(self.registry())


def build_parser():
    """The argument parser; imports nothing heavy (no numba, OMPL, trimesh, scipy, plotly)."""
    p = _Parser(prog="python -m planner", description="Perception-aware motion planning.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="plan a scenario and write result.json, path.csv, plan.png")
    r.add_argument("scenario", help="scenario YAML file, or the name of a built-in example")
    r.add_argument("--out", required=True, help="output folder: a new one, or a result folder of ours (with --force)")
    r.add_argument("--force", action="store_true", help=_FORCE_HELP)
    r.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    r.add_argument("--time-limit", type=float, default=None, help="planning time limit, s")
    r.add_argument("--max-iterations", type=int, default=None, help="planner iteration limit")
    r.add_argument("--information-weight", type=float, default=None, help="0 = shortest path only")
    r.add_argument("--planner", default=None, help="planner name (see `list`)")
    r.add_argument("--metric", default=None, help="information metric (see `list`)")
    r.add_argument("--backend", default=None, help="field | pointcloud")
    r.add_argument("--space", default=None,
                   help="state space: se3 | xyz_yaw | xyz_best_yaw | xyz_best_view (see `list`)")
    r.add_argument("--simplify", action="store_true", default=None, help="information-aware shortcutting")
    r.add_argument("--reorient", action=argparse.BooleanOptionalAction, default=None,
                   help="max-min reorientation of the path's headings (default: the scenario's, on)")
    r.add_argument("--no-plot", action="store_true", help="do not write plan.png")
    r.add_argument("--view", action="store_true", help="also write view.html (interactive 3D view; needs plotly)")
    r.add_argument("--quiet", action="store_true", help="no progress lines")
    r.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    o = sub.add_parser("optimize", help="optimize a smooth trajectory (B-spline in x, y, z, yaw) on the field's "
                                        "gradients; writes result.json, trajectory.csv, trajectory.png")
    o.add_argument("scenario", help="scenario YAML file, or the name of a built-in example")
    o.add_argument("--out", required=True, help="output folder: a new one, or a result folder of ours (with --force)")
    o.add_argument("--force", action="store_true", help=_FORCE_HELP)
    # metavar: argparse formats the usage when an argument is added, which would read the registry
    o.add_argument("--init", choices=RegistryChoices("planner.trajectory.inits", "INITS"), default=None,
                   metavar="INIT", help="initial guess: %(choices)s (default: the scenario's trajectory.init, rrtstar)")
    o.add_argument("--backend", choices=RegistryChoices("planner.trajectory.optimize", "GRADIENT_BACKENDS"),
                   default="field", metavar="BACKEND", help="information cost of the optimizer: %(choices)s (default field)")
    o.add_argument("--seed", type=int, default=None, help="RRT* seed of the initial guess (default: the scenario's)")
    o.add_argument("--max-iterations", type=int, default=None, help="L-BFGS-B iterations per round")
    o.add_argument("--no-plot", action="store_true", help="do not write trajectory.png")
    o.add_argument("--quiet", action="store_true", help="no progress lines")
    o.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub.add_parser("list", help="list built-in scenes, example scenarios, planners, metrics")
    w = sub.add_parser("view", help="interactive 3D view (self-contained HTML) of a result folder or a scenario")
    w.add_argument("source", help="result folder of `run` / `evaluate`, scenario YAML file, or built-in example name")
    w.add_argument("--out", default=None,
                   help="HTML file to write (default: DIR/view.html, or view_<name>.html for a scenario)")
    w.add_argument("--open", action="store_true", help="open the page in the default web browser")
    w.add_argument("--z", type=float, default=None, help="height of the field layer, m (default: the start's)")
    w.add_argument("--no-field", action="store_true", help="do not build or draw the field")
    w.add_argument("--screenshot", default=None, help="also write a PNG screenshot (headless chromium)")
    w.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    e = sub.add_parser("evaluate", help="localize along a saved plan, simulated or real (writes localization.json)")
    e.add_argument("result_dir", help="folder written by `run`")
    e.add_argument("--seed", type=int, default=None, help="simulation seed (default: the plan's)")
    e.add_argument("--spacing", type=float, default=0.1, help="pose spacing along the path, m")
    e.add_argument("--no-occlusion", action="store_true", help="ignore occlusion by the scene")
    e.add_argument("--init", choices=("previous", "truth_noise"), default=None, help="initial guess mode")
    e.add_argument("--localizer", default="simulated",
                   help="simulated (default) | colmap: rendered images, SIFT, RANSAC PnP against a map with "
                        "descriptors; also writes localization_estimated.tum / localization_true.tum")
    e.add_argument("--map", default=None, help="feature map (.npz) for --localizer colmap (default: the scenario's "
                                               "COLMAP model, else the scene's map, reconstructed once and cached)")
    e.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    f = sub.add_parser("field", help="top view of the field: best view direction and information per cell (PNG)")
    f.add_argument("scenario", help="scenario YAML file, or the name of a built-in example")
    f.add_argument("--out", required=True, help="PNG file to write")
    f.add_argument("--metric", default=None, help="information metric (default: the scenario's objective.metric)")
    f.add_argument("--z", type=float, default=None, help="height, m (nearest voxel layer; default: the middle one)")
    f.add_argument("--stride", type=int, default=1, help="draw every n-th cell along x and y")
    f.add_argument("--kind", choices=("best_view", "best_yaw"), default="best_view",
                   help="best optical axis (free camera) or best yaw of the scenario's mounting")
    f.add_argument("--linear", action="store_true", help="linear colour scale (default: log when the range is wide)")
    f.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    b = sub.add_parser("build-field", help="build the scenario's field as a tiled store on Dask (map.zarr; plan on "
                                            "it with field.path)")
    b.add_argument("scenario", help="scenario YAML file, or the name of a built-in example")
    b.add_argument("--out", default=None, help="store to write (a folder, map.zarr; default: the scenario's field.path)")
    b.add_argument("--scheduler", default=None,
                   help="Dask scheduler address (tcp://host:8786; its workers must see --out); default: a local "
                        "cluster, or 'inline' for this process")
    b.add_argument("--workers", type=int, default=None, help="local cluster worker processes (default: the cores, <= 4)")
    b.add_argument("--block-voxels", type=int, default=32, help="voxels per block edge (default 32)")
    b.add_argument("--dtype", choices=("float32", "float64"), default="float32", help="storage precision")
    b.add_argument("--overwrite", action="store_true", help="replace an existing store")
    b.add_argument("--dashboard", action="store_true",
                   help="start Dask's dashboard with the local cluster (port 8787 or a free one; needs bokeh)")
    b.add_argument("--quiet", action="store_true", help="no progress lines")
    b.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    x = sub.add_parser("export", help="export a plan or trajectory result folder as TUM, EuRoC or a ROS 2 bag")
    x.add_argument("result_dir", help="folder written by `run` or `optimize`")
    x.add_argument("--format", required=True, help="tum | euroc | rosbag2")
    x.add_argument("--out", default=None,
                   help="file to write (rosbag2: a folder; default: DIR/export_tum.txt, DIR/export_euroc.csv, "
                        "DIR/export_rosbag2)")
    x.add_argument("--frame", default=None, help="body (default) | camera: which pose, in the world frame")
    x.add_argument("--speed", type=float, default=None,
                   help="a planned path is timed at this speed, m/s (default 0.5; a trajectory has its own times)")
    x.add_argument("--angular-speed", type=float, default=None,
                   help="and at most this turn rate, rad/s (default 0.5)")
    x.add_argument("--frame-id", default=None, help="header.frame_id of the bag's messages (default map)")
    x.add_argument("--start-time", type=float, default=None, help="time of the first pose, s (default 0)")
    x.add_argument("--force", action="store_true", help="replace an existing --out that is an earlier export")
    x.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    return p


def _cmd_build_field(args):
    try:
        from field import build_tiled
        from scenes import build_world, field_max_range, field_normals, field_visibility
        from scenes.world import field_occluder, field_store_path

        sc = _field_scenario(args.scenario)
        if sc.landmarks.matchable.enabled:
            raise ValueError("landmarks.matchable.enabled: the tiled build (build-field) does not support matchable "
                             "windows; set it to false (or build the dense field)")
        out = args.out or field_store_path(sc)
        if not out:
            raise ValueError("--out: give the store to write (or set field.path in the scenario)")
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers: must be >= 1, got {args.workers}")
        world = build_world(sc, check_poses=False)  # start and goal: not used by the field
        _show_lines("field.tiled.progress", show=not args.quiet)
        stats = {}
        tiled = build_tiled(
            world.landmarks, world.bounds[0], world.bounds[1], sc.field.voxel_size, field_visibility(sc), out,
            kernel=sc.field_kernel, sigma=world.camera_sigma, min_range=sc.camera.min_range,
            max_range=field_max_range(sc), dtype=args.dtype, normals=field_normals(sc, world),
            perturbation=sc.field.perturbation, block_voxels=args.block_voxels, client=args.scheduler,
            n_workers=args.workers, progress=not args.quiet, overwrite=args.overwrite, stats=stats,
            client_key="--scheduler", occluder=field_occluder(sc, world), dashboard=args.dashboard,
        )  # fmt: skip
    except (*_known_errors(), ImportError) as exc:
        sys.stderr.write(f"error: {_one_line(exc)}\n")
        return EXIT_ERROR
    sys.stdout.write(f"{sc.name}: {tiled.kernel} field {tiled.shape}, {stats['stored_blocks']} of {stats['blocks']} "
                     f"blocks stored, {stats['seconds']:.1f} s -> {tiled.path}\n")  # fmt: skip
    return EXIT_SOLVED


def _field_scenario(source):
    """The scenario as ``build-field`` reads it: only what the field uses. The world's sections
    and ``objective.metric`` (the field's kernel with ``field.kernel: auto``) are validated;
    start and goal are not checked against the scene, and the planner's other sections (planner,
    objective weights, localization, trajectory) are not read."""
    from field.safe_io import read_bounded
    from planner.worlds import example_scenarios, scenario_from_dict
    from scenes import ScenarioError
    from scenes.scenario import load_yaml, world_sections
    from scenes.tolerances import YAML_MAX_BYTES

    path = str(source)
    if not os.path.exists(path) and path in example_scenarios():
        path = example_scenarios()[path]
    try:
        raw = read_bounded(path, f"cannot read scenario file {path}", YAML_MAX_BYTES)
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError("", f"scenario file {path}: not UTF-8 text (byte {exc.start})") from None
    except ValueError as exc:
        raise ScenarioError("", str(exc)) from None
    data = load_yaml(text)
    if isinstance(data, dict):
        objective = data.get("objective")
        data = world_sections(data)
        if isinstance(objective, dict) and "metric" in objective:
            data["objective"] = {"metric": objective["metric"]}
    return scenario_from_dict(data, base_dir=os.path.dirname(os.path.abspath(path)), check_world=False)


def _silence_nanobind_leak_report():
    """Drop nanobind's "leaked ..." report, printed during interpreter teardown.

    Registered by the CLI only. At exit it flushes the Python streams and points fd 2 at
    /dev/null. Real errors are not hidden: an uncaught exception's traceback and every log
    record are written before atexit handlers run; only teardown output is dropped.
    """
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except Exception:  # pragma: no cover
        pass
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.close(devnull)
    except OSError:  # pragma: no cover
        pass


class _ProgressPrinter:
    def __init__(self, stream):
        self.stream = stream
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.any = False

    def __call__(self, p):
        best = "none yet" if not math.isfinite(p.best_cost) else f"{p.best_cost:.4f}"
        line = f"[planner] {p.elapsed:7.2f} s  iterations {p.iterations:8d}  best cost {best}"
        if self.tty:
            self.stream.write("\r" + line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
        self.any = True

    def close(self):
        if self.tty and self.any:
            self.stream.write("\n")
            self.stream.flush()
        self.any = False


class _OptimizePrinter(_ProgressPrinter):
    """The optimizer's progress lines (:class:`planner.trajectory.optimize.OptimizeProgress`):
    elapsed, round, iterations, cost, the information minimum along the iterate."""

    def __init__(self, stream, metric, before=None):
        super().__init__(stream)
        self.metric, self.before = metric, before

    def __call__(self, p):
        from planner.results.result import information_text

        if self.before is not None:  # the initial guess's line ends where the optimizer's begin
            self.before.close()
            self.before = None

        line = (f"[optimize] {p.elapsed:7.2f} s  round {p.round}  iterations {p.iterations:6d}  cost {p.cost:.6g}  "
                f"{self.metric} min {information_text(self.metric, p.information_min)}")
        self.stream.write(("\r" + line + "\033[K") if self.tty else line + "\n")
        self.stream.flush()
        self.any = True


def _cmd_list(out):
    from planner.sampling.objective import METRICS, SHAPINGS
    from planner.sampling.planners import PLANNERS
    from planner.sampling.spaces import SPACES
    from scenes.builtin import BUILTIN_SCENES

    scene_names = sorted(BUILTIN_SCENES)
    from planner.api import example_scenarios

    out.write("built-in scenes:  " + ", ".join(scene_names) + "\n")
    ex = example_scenarios()
    out.write("example scenarios: " + (", ".join(sorted(ex)) if ex else "(none)") + "\n")
    out.write("planners:\n")
    for name, spec in PLANNERS.items():
        out.write(f"  {name:18s} {spec.description}\n")
    out.write("metrics:\n")
    for name, spec in METRICS.items():
        out.write(f"  {name:18s} {spec.description}\n")
    out.write("shapings: " + ", ".join(SHAPINGS) + "\n")
    out.write("spaces:   " + ", ".join(SPACES) + "\n")
    return EXIT_SOLVED


def _cmd_evaluate(args):
    from planner.evaluation.evaluate import check_localizer, evaluate_result_dir

    if not args.spacing > 0:
        sys.stderr.write(f"error: --spacing: must be > 0 m, got {args.spacing}\n")
        return EXIT_ERROR
    overrides = {} if args.init is None else {"init": args.init}
    try:
        check_localizer(args.localizer, "--localizer")
        if args.localizer == "colmap" and overrides:
            raise ValueError("--init: only used with --localizer simulated")
        ev = evaluate_result_dir(args.result_dir, seed=args.seed, spacing=args.spacing,
                                 occlusion=not args.no_occlusion, localizer=args.localizer, feature_map=args.map,
                                 **overrides)  # fmt: skip
    except (*_known_errors(), ImportError) as exc:  # ImportError: --localizer colmap without pycolmap
        sys.stderr.write(f"error: {_one_line(exc)}\n")
        return EXIT_ERROR
    s = ev.summary()
    sys.stdout.write(
        f"{args.result_dir}: {s['poses']} poses, failure rate {100 * s['failure_rate']:.1f} %, "
        f"position error median {s['median_position_error_m']:.4f} m / p90 {s['p90_position_error_m']:.4f} m, "
        f"rotation error median {s['median_rotation_error_deg']:.3f} deg ({args.localizer}) -> localization.json"
        + (", localization_estimated.tum, localization_true.tum" if args.localizer == "colmap" else "") + "\n"
    )
    return EXIT_SOLVED


def _cmd_field(args):
    try:
        import numpy as np

        from planner.api import load, world_and_field
        from planner.presentation.plots import save_field_top_view

        sc = load(args.scenario)
        world, fld = world_and_field(sc, need_field=True)
        tris = np.asarray(world.mesh.triangles) if world.mesh is not None else None
        if not str(args.out).lower().endswith(".png"):
            raise ValueError(f"--out: must be a .png file, got {args.out!r}")
        args.metric = args.metric or sc.objective.metric
        save_field_top_view(fld, args.out, metric=args.metric, z=args.z, stride=args.stride, landmarks=world.landmarks,
                            triangles=tris, kind=args.kind, R_body_cam=sc.camera.mount(), start=sc.start.position,
                            goal=sc.goal.position, log_scale=False if args.linear else "auto")  # fmt: skip
    except _known_errors() as exc:
        sys.stderr.write(f"error: {_one_line(exc)}\n")
        return EXIT_ERROR
    sys.stdout.write(f"{sc.name}: field top view ({args.kind}, {args.metric}) -> {args.out}\n")
    return EXIT_SOLVED


def _cmd_view(args):
    try:
        from planner.presentation.view import screenshot, write_view

        out = write_view(args.source, args.out, z=args.z, field=not args.no_field)
        if args.screenshot:
            screenshot(out, args.screenshot)
    except (*_known_errors(), ImportError, RuntimeError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        sys.stderr.write(f"error: {msg}\n")
        return EXIT_ERROR
    size = out.stat().st_size / 1e6
    sys.stdout.write(f"{args.source}: 3D view -> {out} ({size:.1f} MB)"
                     + (f", screenshot {args.screenshot}" if args.screenshot else "") + "\n")  # fmt: skip
    if args.open:
        import webbrowser

        webbrowser.open(out.resolve().as_uri())
    return EXIT_SOLVED


def _check_out(args):
    """``--out`` checked before the work (planning takes minutes): the error line, or None."""
    from planner.results.result import check_out_folder

    try:
        check_out_folder(args.out, force=args.force)
    except (ValueError, OSError) as exc:
        return f"error: {_one_line(exc)}\n"
    return None


def _cmd_optimize(args, progress_printers):
    bad = _check_out(args)
    if bad:
        sys.stderr.write(bad)
        return EXIT_ERROR
    overrides = {"backend": args.backend}
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.max_iterations is not None:
        overrides["max_iterations"] = args.max_iterations
    guess = optimized = None
    try:
        from planner.trajectory.optimize import optimize_trajectory
        from planner.worlds import load

        sc = load(args.scenario)
        if not args.quiet:  # the RRT* guess's lines, then the optimizer's
            guess, optimized = _ProgressPrinter(sys.stderr), _OptimizePrinter(sys.stderr, sc.objective.metric, guess)
            progress_printers.extend((guess, optimized))
        result = optimize_trajectory(sc, init=args.init, on_progress=optimized,
                                     on_plan_progress=guess, **overrides)  # fmt: skip
        for p in progress_printers:
            p.close()
        result.save(args.out, plot=not args.no_plot, force=args.force)
    except _known_errors() as exc:
        for p in progress_printers:
            p.close()
        sys.stderr.write(f"error: {_one_line(exc)}\n")
        return EXIT_ERROR
    sys.stdout.write(result.summary() + f" -> {args.out}\n")
    return EXIT_SOLVED if result.solved else EXIT_UNSOLVED


def _cmd_export(args):
    try:
        from planner.results.export import export_result

        options = {k: getattr(args, k) for k in ("frame", "speed", "angular_speed", "frame_id", "start_time")
                   if getattr(args, k) is not None}  # fmt: skip
        out, poses = export_result(args.result_dir, args.format, out=args.out, force=args.force, **options)
    except (*_known_errors(), ImportError) as exc:
        sys.stderr.write(f"error: {_one_line(exc)}\n")
        return EXIT_ERROR
    sys.stdout.write(f"{args.result_dir}: {len(poses.times)} poses ({poses.kind}, {poses.frame} frame, "
                     f"{poses.times[-1] - poses.times[0]:.2f} s) -> {out} ({args.format})\n")  # fmt: skip
    return EXIT_SOLVED


def _known_errors():
    """Expected failures, reported as one line and exit status 1: bad input (ValueError and
    ScenarioError, the JSON and Unicode errors included), the OSError family (a missing or
    unreadable file, an ``--out`` that is a file, a full disk, a folder locked by another
    writer), MemoryError and RecursionError (input nested too deeply, a ``result.json`` of
    thousands of nested lists)."""
    errs = [ValueError, OSError, MemoryError, RecursionError]
    try:
        from scenes import ScenarioError

        errs.insert(0, ScenarioError)
    except Exception:
        pass
    return tuple(errs)


def _one_line(exc):
    """The first line of an exception's message (its type for an empty one), whole up to
    :data:`planner.limits.MAX_ERROR_LINE_CHARS`; a longer one keeps its start and its end (where
    the cause is) and loses the middle."""
    from planner.limits import MAX_ERROR_LINE_CHARS

    if isinstance(exc, MemoryError):
        text = f"out of memory ({str(exc).strip() or 'MemoryError'})"
    elif isinstance(exc, RecursionError):
        text = f"input nested too deeply ({str(exc).strip() or 'RecursionError'})"
    elif isinstance(exc, OSError) and exc.strerror:
        where = f": {exc.filename}" if exc.filename else ""
        text = f"{exc.strerror}{where}"
    else:
        text = str(exc).strip() or type(exc).__name__
    lines = text.splitlines() or [type(exc).__name__]
    line = lines[0]
    if len(line) <= MAX_ERROR_LINE_CHARS:
        return line
    cut = " [... {} characters left out ...] "
    keep = MAX_ERROR_LINE_CHARS - len(cut.format(len(line)))
    head = keep // 3
    tail = keep - head
    return line[:head] + cut.format(len(line) - head - tail) + line[-tail:]


def main(argv=None):
    """Entry point; returns the exit status (0 solved, 1 error, 2 not solved, 130 interrupted).

    Ctrl-C (SIGINT, ``KeyboardInterrupt``) at any point prints the one line ``interrupted`` on
    stderr, no traceback; a run being saved is then either complete or absent."""
    progress = []
    try:
        return _main(argv, progress)
    except KeyboardInterrupt:
        for p in progress:
            p.close()
        sys.stderr.write("interrupted\n")
        sys.stderr.flush()
        return EXIT_INTERRUPTED


def _main(argv, progress_printers):
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return EXIT_ERROR
    if argv is None:
        atexit.register(_silence_nanobind_leak_report)
    logging.basicConfig(
        level=logging.INFO if getattr(args, "verbose", False) else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    _show_compile_notice()
    return COMMANDS[args.command](args, progress_printers)


#: The logger of the notice before a cold numba compile (:data:`field._numba_cache.COMPILE_NOTICE_LOGGER`;
#: named here so that argument parsing does not import numba).
COMPILE_NOTICE_LOGGER = "field.compile"


class _StderrLines(logging.Handler):
    """A record's message as one plain line on the current ``sys.stderr``."""

    def emit(self, record):
        try:
            sys.stderr.write(self.format(record) + "\n")
            sys.stderr.flush()
        except Exception:  # pragma: no cover - a closed stream
            self.handleError(record)


def _show_lines(name, show=True):
    """The INFO records of the logger ``name`` as plain lines on stderr, whatever the log level
    (not passed on to the root logger: no duplicate with ``-v``); ``show=False`` undoes it."""
    logger = logging.getLogger(name)
    for h in [h for h in logger.handlers if isinstance(h, _StderrLines)]:
        logger.removeHandler(h)
    if show:
        logger.addHandler(_StderrLines())
    logger.setLevel(logging.INFO if show else logging.NOTSET)
    logger.propagate = not show


def _show_compile_notice():
    """The compile notice ("compiling the field kernels once ...") as a plain line on stderr."""
    _show_lines(COMPILE_NOTICE_LOGGER)


def _cmd_run(args, progress_printers):
    overrides = {}
    for key, attr in (("seed", "seed"), ("time_limit", "time_limit"), ("max_iterations", "max_iterations"),
                      ("information_weight", "information_weight"), ("planner", "planner"),
                      ("metric", "metric"), ("backend", "backend"), ("simplify", "simplify"), ("reorient", "reorient"),
                      ("space", "space")):
        v = getattr(args, attr)
        if v is not None:
            overrides[key] = v
    bad = _check_out(args)  # before planning, not after
    if bad:
        sys.stderr.write(bad)
        return EXIT_ERROR
    if args.view:  # before planning: a missing optional dependency is one line, not a lost plan
        try:
            from planner.presentation.view import _import_plotly

            _import_plotly()
        except ImportError as exc:
            sys.stderr.write(f"error: --view: {exc}\n")
            return EXIT_ERROR
    progress = None if args.quiet else _ProgressPrinter(sys.stderr)
    if progress is not None:
        progress_printers.append(progress)
    try:
        from planner.api import plan

        result = plan(args.scenario, on_progress=progress, **overrides)
        if progress is not None:
            progress.close()
        extra = None
        if args.view and len(result.positions):
            from planner.presentation.view import add_view as extra
        elif args.view:
            logging.getLogger("planner").warning("view: no path (%s); view.html not written", result.status)
        result.save(args.out, plot=not args.no_plot, force=args.force, extra=extra)
    except _known_errors() as exc:
        if progress is not None:
            progress.close()
        sys.stderr.write(f"error: {_one_line(exc)}\n")
        return EXIT_ERROR
    sys.stdout.write(result.summary() + f" -> {args.out}\n")
    return EXIT_SOLVED if result.solved else EXIT_UNSOLVED


#: The CLI's commands: name -> handler ``(args, progress_printers) -> exit status``
#: (the parser's sub-commands in :func:`build_parser` carry the same names).
COMMANDS = {
    "run": _cmd_run,
    "optimize": _cmd_optimize,
    "list": lambda args, _progress: _cmd_list(sys.stdout),
    "view": lambda args, _progress: _cmd_view(args),
    "evaluate": lambda args, _progress: _cmd_evaluate(args),
    "field": lambda args, _progress: _cmd_field(args),
    "build-field": lambda args, _progress: _cmd_build_field(args),
    "export": lambda args, _progress: _cmd_export(args),
}
