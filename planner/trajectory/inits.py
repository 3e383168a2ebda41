"""Initial guesses of the trajectory optimizer: the registry :data:`INITS` (``trajectory.init``).

Each entry builds an :class:`InitialGuess` from a :class:`GuessContext` (the planning problem,
the RRT* objective's :class:`planner.sampling.options.PlanOptions`, the collision checker and
the start/goal yaws). Nothing here knows about scenarios: what only a scenario can give (its
RRT* plan with the scenario's messages, its lattice max-min path) comes in as the context's
callables ``plan_fn`` and ``lattice_fn``.

- ``rrtstar``: the solution of ``plan_fn()`` (default: :func:`planner.sampling.core.plan_problem`);
- ``straight``: the straight line start -> goal, the yaw interpolated the short way;
- ``maximin``: the lattice max-min path of ``lattice_fn()`` (:func:`planner.trajectory.maximin.maximin_path`),
  its in-place turns resampled at :data:`MAXIMIN_YAW_LENGTH` m per rad.

Adding an initial guess: one function here and its entry in :data:`INITS` (the schema's
``trajectory.init`` and the CLI's ``--init`` read their choices from it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from field.rotations import yaw_to_matrix

__all__ = ["INITS", "GuessContext", "InitialGuess", "MAXIMIN_YAW_LENGTH"]

#: ``init="maximin"``: metres of parameter per radian of an in-place lattice turn when the
#: lattice path is resampled (so that its turns get control points).
MAXIMIN_YAW_LENGTH = 0.3


@dataclass(frozen=True)
class GuessContext:
    """What an initial guess is built from.

    Attributes
    ----------
    problem : planner.sampling.core.Problem
    plan_options : planner.sampling.options.PlanOptions
        The RRT* objective (metric, backend, threshold, seed) the guess's threshold follows.
    collision : scenes.CollisionChecker (``is_valid_many``)
    start_yaw, goal_yaw : float, rad (body yaw of the start and goal poses)
    plan_fn : callable ``() -> planner.PlanResult``
    lattice_fn : callable ``() -> planner.trajectory.maximin.MaximinResult`` or None
    """

    problem: object
    plan_options: object
    collision: object
    start_yaw: float
    goal_yaw: float
    plan_fn: Callable
    lattice_fn: Callable | None = None


@dataclass(frozen=True)
class InitialGuess:
    """An initial guess: positions ``(K, 3)`` m and unwrapped body yaws ``(K,)`` rad, the
    threshold of the threshold potential, the guess's minimum information and diagnostics;
    or (``status`` not empty) why there is none."""

    positions: np.ndarray | None = None
    yaws: np.ndarray | None = None
    threshold: float = math.nan
    initial_min: float = math.nan
    stats: dict = field(default_factory=dict)
    status: str = ""
    message: str = ""


def _none(status, message):
    return InitialGuess(status=status, message=message)


def yaw_of(R):
    """Body yaw (rad) of rotation matrices ``R (..., 3, 3)``: ``atan2(R[1, 0], R[0, 0])``."""
    R = np.asarray(R, dtype=np.float64)
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def arclength(P):
    """Cumulative arclength ``(K,)`` m of a polyline ``P (K, 3)``."""
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample(P, yaw, n, yaw_length=0.0):
    """``n`` samples of a polyline (positions, yaw) uniform in arclength plus ``yaw_length`` m
    per rad of yaw change."""
    s = arclength(P)
    if yaw_length > 0:
        s = s + yaw_length * np.concatenate([[0.0], np.cumsum(np.abs(np.diff(yaw)))])
    s = s + 1e-9 * np.arange(len(s))  # strictly increasing (turns in place)
    q = np.linspace(0.0, s[-1], n)
    Pq = np.stack([np.interp(q, s, P[:, a]) for a in range(3)], axis=1)
    return Pq, np.interp(q, s, yaw)


def _rrtstar(ctx):
    res = ctx.plan_fn()
    if not res.solved:
        return _none("no_initial_guess", f"RRT* found no initial guess: {res.status}: {res.message}")
    opts = ctx.plan_options
    threshold = float(res.threshold) if res.threshold is not None else float(opts.threshold or 0.0)
    stats = {"rrtstar_planning_time": float(res.planning_time), "rrtstar_path_length": float(res.path_length)}
    return InitialGuess(np.asarray(res.positions), np.unwrap(yaw_of(res.body_rotations)), threshold,
                        float(res.information_min), stats)


def _maximin(ctx):
    if ctx.lattice_fn is None:
        raise ValueError("trajectory.init: 'maximin' needs the lattice max-min path (lattice_fn; "
                         "planner.optimize_trajectory gives the scenario's)")
    mm = ctx.lattice_fn()
    stats = {"maximin_value": float(mm.value), "maximin_time": float(mm.compute_time)}
    if not len(mm.positions):
        return _none("no_initial_guess", f"no max-min lattice path: {mm.message}")
    # a lattice path turns in place: parametrize by arclength plus MAXIMIN_YAW_LENGTH per rad
    P0, yaw0 = resample(np.asarray(mm.positions), np.unwrap(np.asarray(mm.yaws)),
                        max(8, int(math.ceil(mm.path_length / 0.05))), yaw_length=MAXIMIN_YAW_LENGTH)
    threshold, init_min = guess_threshold_and_min(ctx, P0, yaw0)
    return InitialGuess(P0, yaw0, threshold, init_min, stats)


def _straight(ctx):
    p = ctx.problem
    start_p = np.asarray(p.start_position, dtype=np.float64)
    goal_p = np.asarray(p.goal_position, dtype=np.float64)
    for label, q in (("start", start_p), ("goal", goal_p)):
        if not bool(ctx.collision.is_valid_many(q[None], None)[0]):
            return _none(f"invalid_{label}", f"{label} position {q.tolist()} is in collision")
    k = max(2, int(math.ceil(np.linalg.norm(goal_p - start_p) / 0.05)) + 1)
    f = np.linspace(0.0, 1.0, k)
    P0 = start_p + f[:, None] * (goal_p - start_p)
    dyaw = (ctx.goal_yaw - ctx.start_yaw + math.pi) % (2 * math.pi) - math.pi
    yaw0 = ctx.start_yaw + f * dyaw
    threshold, init_min = guess_threshold_and_min(ctx, P0, yaw0)
    return InitialGuess(P0, yaw0, threshold, init_min, {})


#: Initial guesses by the scenario's ``trajectory.init`` name: ``builder(GuessContext) -> InitialGuess``.
INITS = {"rrtstar": _rrtstar, "straight": _straight, "maximin": _maximin}


def guess_threshold_and_min(ctx, P0, yaw0):
    """For an initial guess not from RRT*: the threshold (``objective.threshold`` or the RRT*
    objective's default) and the guess's minimum of the objective's metric (its backend) at
    ``P0 (K, 3)``, body yaws ``yaw0 (K,)``."""
    opts, problem = ctx.plan_options, ctx.problem
    threshold = float(opts.threshold) if opts.threshold is not None else planner_threshold(problem, opts)
    mfn = problem.metric_backends[opts.backend](opts.metric, opts)
    R_body_cam = np.asarray(problem.R_body_cam, dtype=np.float64)
    return threshold, float(np.nanmin(np.asarray(mfn(P0, yaw_to_matrix(yaw0, R_body_cam)))))


def planner_threshold(problem, options):
    """The RRT* objective's default threshold (same draw as :func:`planner.sampling.core.plan_problem`)."""
    from ..sampling.core import _default_threshold, _metric_sample
    from ..sampling.spaces import make_space
    from ..sampling.validity import Validity

    rng = np.random.default_rng(options.seed)
    space = make_space(options.space, problem.lower, problem.upper, problem.R_body_cam)
    diag = float(np.linalg.norm(space.upper - space.lower))
    step_m = options.validity_resolution * diag
    step_rad = max(options.validity_resolution * 2.0 * math.pi, 1e-4)
    metric_fn = problem.metric_backends[options.backend](options.metric, options)
    sample = _metric_sample(space, Validity(space, problem.valid_fn, step_m, step_rad), metric_fn, rng, 4096)
    return _default_threshold(space, None, metric_fn, options.threshold_percentile, rng, sample=sample)
