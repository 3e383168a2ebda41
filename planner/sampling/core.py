"""Plan a perception-aware path: options, problem, and the planning pipeline.

Two layers:

- :func:`plan_problem` plans a :class:`Problem` (bounds, start/goal poses, a batched collision
  checker and batched metric backends as plain callables) with :class:`PlanOptions`. It does
  not know about scenes, so tests drive it with small stand-ins.
- :func:`planner.plan` (in :mod:`planner.api`) turns a scenario (object or YAML path)
  into a :class:`Problem` and :class:`PlanOptions` and calls :func:`plan_problem`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata

import numpy as np
import ompl.base as ob
import ompl.util as ou

from field.metrics import DEFAULT_PERTURBATION
from field.rotations import CAMERA_FORWARD_MOUNT

from ..limits import POSTPROCESS_SLACK_S, SAME_POSITION_TOL
from ..results.result import PlanResult, PlotContext
from .objective import EdgeEvaluator, InformationObjective, make_shaping
from .options import OVERRIDE_KEYS, PlanOptions
from .planners import configure_rewiring, get_planner, rewiring_of, run_tree_planner
from .reorient import reorient_path
from .roadmap import run_prmstar
from .simplify import shortcut_path
from .spaces import SPACES, check_level_attitude, make_space
from .validity import BatchedMotionValidator, Validity

__all__ = ["PlanOptions", "Problem", "plan_problem", "versions", "seed_ompl", "OVERRIDE_KEYS", "DegenerateObjectiveError",
           "check_informative", "check_threshold_informative"]

log = logging.getLogger("planner")



@dataclass(frozen=True)
class Problem:
    """A planning problem in plain arrays and callables.

    Attributes
    ----------
    lower, upper : (3,) float64, m
        Position bounds (the field bounds).
    start_position, goal_position : (3,) float64, m
    start_quaternion_wxyz, goal_quaternion_wxyz : (4,) float64
        Body attitudes ``R_world_body`` (scalar first).
    valid_fn : callable ``(positions (N, 3), R_world_body (N, 3, 3)) -> (N,) bool`` or None
        A ``needs_rotations = False`` attribute on it (a sphere robot) lets the planner pass
        ``None`` instead of computing the rotations.
    metric_backends : dict ``backend name -> builder(metric name, options) -> metric_fn``
        ``metric_fn(positions (N, 3), R_world_cam (N, 3, 3)) -> (N,)``.
    R_body_cam : (3, 3) float64
        Camera mounting.
    name : str
    plot : PlotContext or None
    field_fn : callable ``() -> field.InformationField`` or None
        The information field (built lazily). The orientation-optimal spaces
        (``xyz_best_yaw``, ``xyz_best_view``) take their best orientations from it.
    cache : dict
        Per-problem cache (the orientation tables of :mod:`planner.sampling.bestview`).
    perturbation : str
        The convention of the information the backends compute (``"centred"`` or ``"global"``,
        :data:`field.metrics.PERTURBATIONS`); recorded in the result.
    """

    lower: np.ndarray
    upper: np.ndarray
    start_position: np.ndarray
    goal_position: np.ndarray
    start_quaternion_wxyz: np.ndarray
    goal_quaternion_wxyz: np.ndarray
    valid_fn: Callable | None
    metric_backends: dict
    R_body_cam: np.ndarray = field(default_factory=lambda: CAMERA_FORWARD_MOUNT.copy())
    name: str = ""
    plot: PlotContext | None = None
    field_fn: Callable | None = None
    cache: dict = field(default_factory=dict, compare=False, repr=False)
    perturbation: str = DEFAULT_PERTURBATION


def yaw_quaternion_wxyz(yaw):
    """Scalar-first quaternion of a rotation by ``yaw`` (rad) about world +z."""
    return np.array([math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)])


def versions():
    """Versions of the libraries a result depends on."""
    out = {"python": platform.python_version()}
    for dist in ("fisher-field-planner", "numpy", "scipy", "numba", "ompl", "trimesh", "python-fcl", "pyyaml",
                 "matplotlib"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


@contextlib.contextmanager
def ompl_log_level(level):
    old = ou.getLogLevel()
    ou.setLogLevel(level)
    try:
        yield
    finally:
        ou.setLogLevel(old)


def seed_ompl(seed):
    """Seed OMPL's process-global RNG seed generator (OMPL seeds must be > 0: ``seed + 1``).

    OMPL logs an error when reseeding after random numbers were drawn, but it does reseed
    the generator the next RNG instances (samplers of a new planner) draw their seeds from;
    a new SpaceInformation/planner built after this call is therefore deterministic.
    """
    with ompl_log_level(ou.LOG_NONE):
        ou.RNG.setSeed(int(seed) % (2**31 - 2) + 1)


def _metric_sample(space, validity, metric_fn, rng, n):
    """The metric at ``n`` random poses (valid ones, unless fewer than 16 are)."""
    coords = space.random_coords(rng, n)
    ok = validity.valid_coords(coords) if validity.valid_fn is not None else np.ones(n, bool)
    if ok.sum() < 16:
        ok[:] = True
    p, R = space.poses(coords[ok])
    return np.asarray(metric_fn(p, R), dtype=np.float64)


def _default_threshold(space, validity, metric_fn, percentile, rng, n=4096, sample=None):
    m = _metric_sample(space, validity, metric_fn, rng, n) if sample is None else sample
    m = m[np.isfinite(m)]
    if m.size == 0:
        raise ValueError("objective.threshold: the metric is not finite anywhere; set a threshold")
    return float(np.percentile(m, percentile))


class DegenerateObjectiveError(ValueError):
    """The information objective cannot tell poses apart (the planning would silently be
    length-only planning)."""


def check_informative(sample, metric, backend):
    """Raise :class:`DegenerateObjectiveError` when the metric is the same at every sampled pose
    (zero everywhere, or constant within ``DEGENERATE_RTOL`` of its magnitude)."""
    from ..limits import DEGENERATE_RTOL

    m = sample[np.isfinite(sample)]
    if m.size < 2:
        raise DegenerateObjectiveError(
            f"objective.metric: {metric} is not finite at {sample.size - m.size} of {sample.size} random valid poses: "
            "the information objective cannot tell poses apart")  # fmt: skip
    spread = float(m.max() - m.min())
    scale = float(np.abs(m).max())
    if spread <= DEGENERATE_RTOL * scale or scale == 0.0:
        what = "zero" if scale == 0.0 else f"{m[0]:.6g}"
        raise DegenerateObjectiveError(
            f"objective.metric: {metric} ({backend}) is {what} at all {m.size} random valid poses: the information "
            "objective cannot tell poses apart and the plan would be length-only (check field.voxel_size, "
            "camera.min_range / max_range, field.max_range and that landmarks are within range of the planning "
            "box; set objective.information_weight: 0 to plan length only)")  # fmt: skip


def check_threshold_informative(sample, shaping, metric, backend):
    """Raise :class:`DegenerateObjectiveError` naming ``objective.threshold`` when the threshold
    shaping of the metric ``sample`` (random valid poses) is the same at every pose: a threshold
    below the metric everywhere (cost 0) or so far above it that the deficits do not differ
    (within ``DEGENERATE_RTOL``); the plan would be length-only."""
    from ..limits import DEGENERATE_RTOL

    m = sample[np.isfinite(sample)]
    if m.size < 2:
        return  # check_informative reports it
    cost = np.asarray(shaping(m), dtype=np.float64)
    spread = float(cost.max() - cost.min())
    if spread <= DEGENERATE_RTOL * float(np.abs(cost).max()) or not np.any(cost):
        t = shaping.threshold
        where = "below" if t < float(m.min()) else ("above" if t > float(m.max()) else "within")
        raise DegenerateObjectiveError(
            f"objective.threshold: {t!r} lies {where} the range of {metric} ({backend}) over {m.size} random valid "
            f"poses [{float(m.min()):.6g}, {float(m.max()):.6g}]: the threshold cost is the same everywhere and the "
            "plan would be length-only; choose a threshold inside the metric's range (or null: the planner's "
            "default percentile)")  # fmt: skip


def _check_endpoints(problem, space_name):
    """Start and goal attitudes the space can represent, and no pure rotation: ``ValueError``
    naming the YAML key (``start.quaternion_wxyz``, ``goal.position``)."""
    if getattr(SPACES[space_name], "level_body", False):
        for label, q in (("start", problem.start_quaternion_wxyz), ("goal", problem.goal_quaternion_wxyz)):
            check_level_attitude(q, f"{label}.quaternion_wxyz", space_name)
    p0 = np.asarray(problem.start_position, dtype=np.float64)
    p1 = np.asarray(problem.goal_position, dtype=np.float64)
    if np.all(np.abs(p1 - p0) <= SAME_POSITION_TOL):
        q0 = np.asarray(problem.start_quaternion_wxyz, dtype=np.float64)
        q1 = np.asarray(problem.goal_quaternion_wxyz, dtype=np.float64)
        dot = abs(float(np.dot(q0 / np.linalg.norm(q0), q1 / np.linalg.norm(q1))))
        angle = math.degrees(2.0 * math.acos(min(1.0, dot)))
        if angle > 0.0 and not SPACES[space_name].table_kind:
            raise ValueError(
                f"goal.position: equals start.position {np.round(p0, 6).tolist()} with an attitude turned by "
                f"{angle:.4g} deg: a pure rotation in place is not a path the planner plans (its cost and information "
                "would be those of a single pose); move the goal, or give the goal the start's attitude")  # fmt: skip


def _unsolved(status, message, options, problem, t_setup, vers, extra_stats=None, **kw):
    empty3 = np.zeros((0, 3))
    return PlanResult(
        solved=False, exact=False, status=status, message=message,
        positions=empty3, rotations=np.zeros((0, 3, 3)), body_rotations=np.zeros((0, 3, 3)),
        waypoints=empty3, information=np.zeros(0), information_min=math.nan, information_mean=math.nan,
        path_length=math.nan, cost=math.inf, information_cost=math.nan, planning_time=kw.get("planning_time", 0.0),
        iterations=kw.get("iterations", 0), planner=options.planner, space=options.space, metric=options.metric,
        shaping=options.shaping, backend=options.backend, perturbation=problem.perturbation, threshold=kw.get("threshold"),
        length_weight=options.length_weight, information_weight=options.information_weight, seed=options.seed,
        cost_trace=kw.get("trace", np.zeros((0, 3))), versions=vers, options=dataclasses.asdict(options),
        name=problem.name, stats=dict(extra_stats or {}, setup_time=t_setup), plot_context=problem.plot,
    )  # fmt: skip


@contextlib.contextmanager
def _numba_threads(n):
    if not n:
        yield
        return
    try:
        import numba
    except ImportError:  # pragma: no cover
        yield
        return
    old = numba.get_num_threads()
    numba.set_num_threads(min(int(n), numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(old)


def plan_problem(problem, options, on_progress=None):
    """Plan ``problem`` with ``options`` (see :func:`_plan_problem`)."""
    table, table_time = None, 0.0
    kind = SPACES[options.space].table_kind
    if kind is not None:
        # solved on all voxel centers in one batched call: with numba's own thread count
        from .bestview import orientation_table

        t0 = time.perf_counter()
        table = orientation_table(problem, kind, options.metric, options.interpolation)
        table_time = time.perf_counter() - t0
        log.info("%s table of %s: %d voxel centers, %.3f s", kind, options.metric, int(np.prod(table.shape)),
                 table_time)
    with _numba_threads(options.numba_threads):
        return _plan_problem(problem, options, on_progress, table, table_time)


def _plan_problem(problem, options, on_progress=None, table=None, table_time=0.0):
    """Plan ``problem`` with ``options``: :func:`_setup`, :func:`_solve`, :func:`_postprocess`.

    Parameters
    ----------
    problem : Problem
    options : PlanOptions
    on_progress : callable ``planner.sampling.planners.Progress -> None`` or None

    Returns
    -------
    PlanResult (never raises for an infeasible problem: start/goal in collision, no path in
    the time budget, zero time limit give ``solved=False`` with ``status`` and ``message``).

    Raises
    ------
    ValueError
        Bad options or inputs (unknown planner / metric / backend, ...).
    """
    setup = _setup(problem, options, table, table_time)
    if isinstance(setup, PlanResult):  # start or goal invalid
        return setup
    run = _solve(setup, options, on_progress)
    return _postprocess(setup, run, problem, options, table, table_time)


@dataclass
class _Setup:
    """What :func:`_setup` builds for :func:`_solve` and :func:`_postprocess`."""

    t_setup0: float
    vers: dict
    spec: object
    rng: np.random.Generator
    space: object
    metric_fn: Callable
    validity: Validity
    evaluator: EdgeEvaluator
    kw: dict
    start: np.ndarray
    goal: np.ndarray
    si: object
    read: Callable
    pdef: object
    objective: InformationObjective


@dataclass
class _Run:
    """What :func:`_solve` returns: the planner's outcome and its clocks."""

    exact: bool
    approx: bool
    waypoints: np.ndarray
    status_str: str
    stopped_by: str
    iterations: int
    stats: dict
    run: object
    t_setup: float
    t_run0: float
    deadline: float


def _setup(problem, options, table=None, table_time=0.0):
    """Space, metric backend, validity, shaping, OMPL problem and warm-up: a :class:`_Setup`, or
    the unsolved :class:`PlanResult` of an invalid start or goal."""
    t_setup0 = time.perf_counter() - table_time
    vers = versions()
    spec = get_planner(options.planner)
    if options.backend not in problem.metric_backends:
        raise ValueError(
            f"objective.backend: {options.backend!r} is not available for this problem; "
            f"have {sorted(problem.metric_backends)}"
        )
    _check_endpoints(problem, options.space)
    seed_ompl(options.seed)
    rng = np.random.default_rng(options.seed)
    space = make_space(options.space, problem.lower, problem.upper, problem.R_body_cam, table=table)
    diag = float(np.linalg.norm(space.upper - space.lower))
    step_m = options.validity_resolution * diag
    step_rad = max(options.validity_resolution * 2.0 * math.pi, 1e-4)
    metric_fn = problem.metric_backends[options.backend](options.metric, options)
    validity = Validity(space, problem.valid_fn, step_m, step_rad, metric_fn, options.min_information,
                        fast=options.fast_callbacks)

    threshold = options.threshold
    sample = None
    if options.shaping == "threshold" and threshold is None:
        sample = _metric_sample(space, Validity(space, problem.valid_fn, step_m, step_rad), metric_fn, rng, 4096)
        threshold = _default_threshold(space, None, metric_fn, options.threshold_percentile, rng, sample=sample)
        log.info("objective.threshold defaulted to %.6g (%g-th percentile of %s over random valid poses)",
                 threshold, options.threshold_percentile, options.metric)
    if options.information_weight > 0:
        if sample is None:  # its own generator: the planner's random stream stays as it was
            sample = _metric_sample(space, Validity(space, problem.valid_fn, step_m, step_rad), metric_fn,
                                    np.random.default_rng([options.seed, 18]), 512)
        check_informative(sample, options.metric, options.backend)
    shaping = make_shaping(options.shaping, options.metric, threshold, options.eps)
    if options.information_weight > 0 and options.shaping == "threshold" and options.threshold is not None:
        check_threshold_informative(sample, shaping, options.metric, options.backend)
    evaluator = EdgeEvaluator(space, metric_fn, shaping, options.length_weight, options.information_weight,
                              step_m, step_rad)
    kw = {"threshold": threshold}

    start = space.coords_from_pose(problem.start_position, np.asarray(problem.start_quaternion_wxyz, float))
    goal = space.coords_from_pose(problem.goal_position, np.asarray(problem.goal_quaternion_wxyz, float))
    for label, c in (("start", start), ("goal", goal)):
        reason = _invalid_reason(space, validity, c)
        if reason:
            msg = f"{label} pose at {np.round(c[:3], 4).tolist()} is invalid: {reason}"
            log.warning(msg)
            return _unsolved(f"invalid_{label}", msg, options, problem, time.perf_counter() - t_setup0, vers, **kw)

    si = ob.SpaceInformation(space.space)
    read = space.read
    si.setStateValidityChecker(lambda s: validity.state_valid(read(s)))
    motion_validator = BatchedMotionValidator(si, validity, read)
    si.setMotionValidator(motion_validator)
    si.setStateValidityCheckingResolution(options.validity_resolution)
    si.setup()
    s_state = space.space.allocState()
    g_state = space.space.allocState()
    _write(space, s_state, start)
    _write(space, g_state, goal)
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(s_state, g_state)
    objective = InformationObjective(si, evaluator, read, options.cache_size, direct=options.fast_callbacks)

    # Warm-up outside the planning clock: numba compiles (or loads) the kernels of the edge,
    # metric and collision paths on their first call.
    t_w = time.perf_counter()
    evaluator.edge_cost(tuple(start), tuple(goal))
    validity.motion_valid(tuple(start), tuple(goal))
    validity.state_valid(tuple(goal))
    log.debug("warm-up %.3f s", time.perf_counter() - t_w)
    evaluator.reset_counters()
    validity.state_checks = validity.motion_checks = 0
    return _Setup(t_setup0, vers, spec, rng, space, metric_fn, validity, evaluator, kw, start, goal, si, read, pdef,
                  objective)


def _solve(setup, options, on_progress):
    """Run the planner (a tree planner of OMPL, or the PRM* roadmap) within ``options.time_limit``."""
    s = setup
    space, validity, evaluator, read, start, goal = s.space, s.validity, s.evaluator, s.read, s.start, s.goal
    si, pdef, objective, spec = s.si, s.pdef, s.objective, s.spec
    last = {"t": -math.inf}

    def progress(p):
        if on_progress is not None and (p.elapsed - last["t"] >= options.progress_interval):
            last["t"] = p.elapsed
            on_progress(p)

    t_setup = time.perf_counter() - s.t_setup0
    t_run0 = time.perf_counter()
    # planning and post-processing together end by time_limit + POSTPROCESS_SLACK_S
    deadline = t_run0 + float(options.time_limit) + POSTPROCESS_SLACK_S
    with ompl_log_level(ou.LOG_ERROR):
        if spec.kind == "roadmap":
            pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
            run = run_prmstar(si, pdef, space, validity, evaluator, read, start, goal, float(options.time_limit),
                              options.max_iterations, progress)
            exact, approx, waypoints = run.exact, False, run.path
            status_str, stopped_by, iterations = ("Exact solution" if exact else "No solution"), run.stopped_by, run.iterations
            stats = {"milestones": run.milestones, "roadmap_edges": run.edges}
        else:
            pdef.setOptimizationObjective(objective)
            planner = spec.factory(si)
            if options.range is not None and hasattr(planner, "setRange"):
                planner.setRange(float(options.range))
            rewiring, factor = rewiring_of(spec, options.rewiring, options.rewire_factor)
            stats = {}
            if rewiring is not None:
                stats["rewiring"], stats["rewire_factor"] = configure_rewiring(planner, rewiring, factor)
            planner.setProblemDefinition(pdef)
            planner.setup()
            run = run_tree_planner(planner, pdef, float(options.time_limit), options.max_iterations,
                                   objective.cost_scale, progress)
            exact, approx, status_str, stopped_by, iterations = (run.exact, run.approximate, run.status,
                                                                 run.stopped_by, run.iterations)
            waypoints = np.zeros((0, space.dim))
            if pdef.hasSolution():
                path = pdef.getSolutionPath()
                waypoints = np.array([read(path.getState(i)) for i in range(path.getStateCount())])
    return _Run(exact, approx, waypoints, status_str, stopped_by, iterations, stats, run, t_setup, t_run0, deadline)


def _postprocess(setup, solved, problem, options, table=None, table_time=0.0):
    """Statistics, then the unsolved result, or the path simplified and reoriented (within the
    post-processing deadline) and finished into a :class:`PlanResult`."""
    s, r = setup, solved
    space, validity, evaluator, metric_fn, objective = s.space, s.validity, s.evaluator, s.metric_fn, s.objective
    rng, vers, kw = s.rng, s.vers, s.kw
    exact, approx, waypoints, status_str, stopped_by, iterations, stats, run = (
        r.exact, r.approx, r.waypoints, r.status_str, r.stopped_by, r.iterations, r.stats, r.run)
    t_setup, t_run0, deadline = r.t_setup, r.t_run0, r.deadline
    if table is not None:
        stats["orientation_table_time"] = table_time
    planning_time = run.elapsed
    ci = objective.cache_info()
    stats.update(
        setup_time=t_setup, stopped_by=stopped_by, ompl_status=status_str, fused_edge_costs=objective.fused,
        motion_cost_calls=objective.calls,
        motion_cost_cache_hits=ci.hits, motion_cost_evaluations=ci.misses, metric_calls=evaluator.metric_calls,
        metric_samples=evaluator.metric_samples, metric_time=evaluator.metric_time, state_checks=validity.state_checks,
        motion_checks=validity.motion_checks,
    )
    kw.update(planning_time=planning_time, iterations=iterations, trace=run.trace)
    if not (exact or approx) or len(waypoints) < 2:
        if options.time_limit <= 0:
            msg = "time limit is 0 s: the planner did not run"
        elif exact and len(waypoints) < 2:
            msg = "degenerate solution path"
        else:
            msg = f"no path found ({status_str}; stopped by {stopped_by} after {iterations} iterations)"
        return _unsolved("no_solution", msg, options, problem, t_setup, vers, stats, **kw)

    skipped = []
    if options.simplify:
        if time.perf_counter() < deadline:
            waypoints = shortcut_path(waypoints, space, validity, evaluator, rng, deadline=deadline)
        else:
            skipped.append("simplify")
    if options.reorient and time.perf_counter() >= deadline and not _reorient_off(options, space):
        skipped.append("reorient")
        stats.update(reorient_applied=False, reorient_reason="time limit reached (planner.time_limit + "
                                                             f"{POSTPROCESS_SLACK_S} s slack)")  # fmt: skip
    elif options.reorient:
        off = _reorient_off(options, space)
        if off:
            stats.update(reorient_applied=False, reorient_reason=off)
        else:
            rr = reorient_path(waypoints, space, validity, evaluator)
            stats.update(rr.stats())
            # the objective's cost of the planned path; the reoriented one (its minimum first)
            # can cost a little more or less
            stats["reorient_cost_before"] = float(evaluator.edge_costs(waypoints[:-1], waypoints[1:]).cost.sum())
            waypoints = rr.waypoints
    stats["postprocess_skipped"] = skipped
    result = _finish(problem, options, space, evaluator, metric_fn, waypoints, exact, status_str, stats, vers, kw,
                     stopped_by)
    stats["run_time"] = time.perf_counter() - t_run0  # planning + post-processing, s
    return result


def _write(space, state, coords):
    space.set_coords(state, coords)


def _invalid_reason(space, validity, c):
    p = c[:3]
    if np.any(p < space.lower - 1e-9) or np.any(p > space.upper + 1e-9):
        return f"outside the bounds [{space.lower.tolist()}, {space.upper.tolist()}]"
    if validity.valid_fn is not None:
        if not bool(validity.valid_fn(p[None].copy(), space.body_rotations(c[None]))[0]):
            return "in collision"
    if validity.min_information is not None:
        pos, R = space.poses(c[None])
        m = float(np.asarray(validity.metric_fn(pos, R))[0])
        if not m >= validity.min_information:
            return f"information {m:.4g} below planner.min_information={validity.min_information:.4g}"
    return ""


def dense_path(space, evaluator, waypoints):
    """Coords ``(K, D)`` of the path sampled at the validity resolution (joints once)."""
    return space.sample_path(waypoints, evaluator.step_m, evaluator.step_rad)


def _reorient_off(options, space):
    """Why reorientation does not apply ("" when it does)."""
    if options.information_weight == 0:
        return "information_weight is 0 (length only)"
    if space.yaw_offset is None:
        return f"the space {options.space!r} sets the orientation itself"
    return ""


def _finish(problem, options, space, evaluator, metric_fn, waypoints, exact, status_str, stats, vers, kw,
            stopped_by):
    coords = dense_path(space, evaluator, waypoints)
    positions, R_cam = space.poses(coords)
    R_body = space.body_rotations(coords)
    info = np.asarray(metric_fn(positions, R_cam), dtype=np.float64)
    ec = evaluator.edge_costs(waypoints[:-1], waypoints[1:])
    # information integral for reporting, also when information_weight == 0
    rep = EdgeEvaluator(space, metric_fn, evaluator.shaping, 0.0, 1.0, evaluator.step_m, evaluator.step_rad)
    icost = float(rep.edge_costs(waypoints[:-1], waypoints[1:]).information.sum())
    length = float(ec.length.sum())
    cost = options.length_weight * length + options.information_weight * icost
    finite = info[np.isfinite(info)]
    status = "exact" if exact else "approximate"
    message = "" if exact else f"approximate solution only ({status_str}); the goal was not reached"
    return PlanResult(
        solved=bool(exact), exact=bool(exact), status=status, message=message,
        positions=positions, rotations=R_cam, body_rotations=R_body, waypoints=waypoints[:, :3].copy(),
        information=info, information_min=float(finite.min()) if finite.size else math.nan,
        information_mean=float(finite.mean()) if finite.size else math.nan,
        path_length=length, cost=cost, information_cost=icost, planning_time=kw["planning_time"],
        iterations=kw["iterations"], planner=options.planner, space=options.space, metric=options.metric,
        shaping=options.shaping, backend=options.backend, perturbation=problem.perturbation, threshold=kw["threshold"],
        length_weight=options.length_weight, information_weight=options.information_weight, seed=options.seed,
        cost_trace=kw["trace"], versions=vers, options=dataclasses.asdict(options), name=problem.name,
        stats=stats, plot_context=problem.plot,
    )  # fmt: skip
