"""RRT*'s throughput paths: the fast OMPL callbacks give the same answers (and the same plans) as
the general paths they replace, and the rewiring keys (``planner.rewiring``,
``planner.rewire_factor``) reach OMPL's planner and are checked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.sampling import _kernels
from planner.sampling.core import PlanOptions, plan_problem
from planner.sampling.objective import compiled_entry
from planner.sampling.planners import DEFAULT_REWIRE_FACTOR, DEFAULT_REWIRING
from planner.sampling.spaces import make_space
from planner.sampling.validity import Validity
from planner.worlds import scenario_from_dict
from scenes.errors import ScenarioError
from tests.planner.problems import toy_problem

LO = np.array([0.0, 0.0, 0.0])
HI = np.array([8.0, 6.0, 3.0])


def _motions(rng, n):
    """Motions in and around the bounds: long and tiny ones, yaws across the +-pi seam."""
    a = rng.uniform(LO - 0.5, HI + 0.5, (n, 3))
    b = np.where(rng.random((n, 1)) < 0.2, a + rng.normal(0.0, 1e-3, (n, 3)), rng.uniform(LO - 0.5, HI + 0.5, (n, 3)))
    ya = rng.uniform(-math.pi, math.pi, n)
    yb = np.where(rng.random(n) < 0.3, -ya + rng.normal(0.0, 0.05, n), rng.uniform(-math.pi, math.pi, n))
    return np.column_stack([a, ya]), np.column_stack([b, yb])


def test_motion_samples_kernel_equals_the_general_samples():
    space = make_space("xyz_yaw", LO, HI)
    step_m, step_rad = 0.1, 0.07
    lo, hi = LO - 1e-9, HI + 1e-9
    rng = np.random.default_rng(3)
    ca, cb = _motions(rng, 400)
    inside = 0
    for a, b in zip(ca, cb):
        ka, kb = tuple(a.tolist()), tuple(b.tolist())
        P, Y = _kernels.motion_samples_yaw(ka, kb, step_m, step_rad, lo, hi)
        n = int(space.segment_counts(a[None], b[None], step_m, step_rad)[0])
        t = np.arange(1, n + 1, dtype=np.float64) / n
        ref = space.interp_rows(np.repeat(a[None], n, 0), np.repeat(b[None], n, 0), t)
        in_bounds = bool(np.all((ref[:, :3] >= lo) & (ref[:, :3] <= hi)))
        if in_bounds:
            inside += 1
            assert P.shape == (n, 3) and Y.shape == (n,)
            assert np.array_equal(P, ref[:, :3]) and np.array_equal(Y, ref[:, 3])  # exactly
        else:
            assert P.shape == (0, 3) and Y.shape == (0,)
    assert 100 < inside < 400  # both kinds of motion were tried
    nan = (math.nan, 1.0, 1.0, 0.0)
    assert _kernels.motion_samples_yaw(nan, (1.0, 1.0, 1.0, 0.0), step_m, step_rad, lo, hi)[0].shape == (0, 3)


class _Recorder:
    """A collision stand-in (a sphere robot against one box) that records every batch it is asked."""

    needs_rotations = False

    def __init__(self):
        self.batches = []

    def __call__(self, positions, rotations=None):
        self.batches.append(np.array(positions))
        q = np.clip(positions, [3.0, 2.0, 0.0], [5.0, 4.0, 3.0])
        return np.linalg.norm(positions - q, axis=1) > 0.3


def test_fast_motion_validity_gives_the_same_answers_from_the_same_poses():
    space = make_space("xyz_yaw", LO, HI)
    fast_fn, ref_fn = _Recorder(), _Recorder()
    fast = Validity(space, fast_fn, 0.1, 0.07)
    ref = Validity(space, ref_fn, 0.1, 0.07, fast=False)
    assert fast._samples is not None and ref._samples is None
    rng = np.random.default_rng(4)
    ca, cb = _motions(rng, 300)
    answers, asked = [], 0
    for a, b in zip(ca, cb):
        ka, kb = tuple(a.tolist()), tuple(b.tolist())
        n_fast, n_ref = len(fast_fn.batches), len(ref_fn.batches)
        got, want = fast.motion_valid(ka, kb), ref.motion_valid(ka, kb)
        assert got is want
        answers.append(got)
        if len(fast_fn.batches) > n_fast:  # in bounds: the checker saw the same positions
            asked += 1
            assert len(ref_fn.batches) == n_ref + 1 and np.array_equal(fast_fn.batches[-1], ref_fn.batches[-1])
    assert 20 < sum(answers) < asked < 280  # valid, colliding and out-of-bounds motions
    assert fast.motion_checks == ref.motion_checks == 300
    # an information floor takes the general path
    assert Validity(space, fast_fn, 0.1, 0.07, metric_fn=lambda p, R: np.ones(len(p)), min_information=0.5)._samples is None


def test_compiled_entry_is_the_kernel_without_dispatch():
    args = ((1.0, 2.0, 0.5, 0.1), (3.0, 1.0, 1.5, -2.0), 0.1, 0.07, LO - 1e-9, HI + 1e-9)
    entry = compiled_entry(_kernels.motion_samples_yaw, args)
    assert entry is not _kernels.motion_samples_yaw
    for a, b in zip(entry(*args), _kernels.motion_samples_yaw(*args)):
        assert np.array_equal(a, b)

    def plain(x):
        return x + 1

    assert compiled_entry(plain, (1,)) is plain  # not a numba dispatcher: itself


@pytest.fixture(scope="module")
def toy():
    return toy_problem(n_landmarks=300, voxel_size=0.8)


def _plan(problem, **kw):
    opts = PlanOptions(time_limit=60.0, max_iterations=150, seed=3, reorient=False, **kw)
    return plan_problem(problem, opts)


def test_fast_callbacks_reproduce_the_plan_exactly(toy):
    ref = _plan(toy, rewiring="k_nearest", fast_callbacks=False)
    fast = _plan(toy, rewiring="k_nearest")
    assert ref.solved and fast.solved and ref.iterations == fast.iterations == 150
    assert np.array_equal(ref.waypoints, fast.waypoints) and np.array_equal(ref.rotations, fast.rotations)
    assert ref.cost == fast.cost
    for key in ("motion_cost_calls", "motion_checks", "state_checks"):
        assert ref.stats[key] == fast.stats[key], key
    assert ref.stats["rewiring"] == fast.stats["rewiring"] == "k_nearest"
    assert ref.stats["rewire_factor"] == fast.stats["rewire_factor"] == 1.1


def test_rewiring_reaches_the_planner(toy):
    assert (DEFAULT_REWIRING, DEFAULT_REWIRE_FACTOR) == ("radius", {"radius": 2.0, "k_nearest": 1.1})
    knn = _plan(toy, rewiring="k_nearest")
    default = _plan(toy)
    assert (default.stats["rewiring"], default.stats["rewire_factor"]) == ("radius", 2.0)
    narrow = _plan(toy, rewiring="radius", rewire_factor=0.3)
    assert (narrow.stats["rewiring"], narrow.stats["rewire_factor"]) == ("radius", 0.3)
    # the radius rewires against fewer states than k-nearest; a narrower radius against fewer still
    # (OMPL caps the radius at the planner's range: a wider one is no different in this small tree)
    assert narrow.stats["motion_cost_calls"] < default.stats["motion_cost_calls"] < knn.stats["motion_cost_calls"]
    informed = _plan(toy, planner="informed_rrtstar", rewiring="k_nearest", rewire_factor=0.5)
    assert (informed.stats["rewiring"], informed.stats["rewire_factor"]) == ("k_nearest", 0.5)
    connect = _plan(toy, planner="rrtconnect")
    assert "rewiring" not in connect.stats and "rewire_factor" not in connect.stats


MINIMAL = {
    "name": "t",
    "scene": {"builtin": "room", "params": {"size": [6.0, 6.0, 3.0]}},
    "start": {"position": [1.0, 1.0, 1.5]},
    "goal": {"position": [5.0, 5.0, 1.5]},
}


@pytest.mark.parametrize("planner, key, value, message", [
    ("rrtstar", "rewiring", "knn", "planner.rewiring: expected one of ['radius', 'k_nearest'], got 'knn'"),
    ("rrtstar", "rewire_factor", 0.0, "planner.rewire_factor: must be > 0.0, got 0.0"),
    ("rrtstar", "rewire_factor", 101.0, "planner.rewire_factor: must be <= 100.0, got 101.0"),
    ("rrtconnect", "rewiring", "radius",
     "planner.rewiring: applies to the planners ['informed_rrtstar', 'rrtstar'] only, got 'radius' with planner "
     "'rrtconnect'; leave it null"),
    ("bitstar", "rewire_factor", 2.0,
     "planner.rewire_factor: applies to the planners ['informed_rrtstar', 'rrtstar'] only, got 2.0 with planner "
     "'bitstar'; leave it null"),
])  # fmt: skip
def test_rewiring_keys_are_checked(planner, key, value, message):
    data = dict(MINIMAL, planner={"name": planner, key: value})
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(data, check_world=False)
    assert str(exc.value) == message
    with pytest.raises(ValueError) as exc:
        PlanOptions(planner=planner, **{key: value})
    assert str(exc.value) == message


def test_rewiring_keys_parse_and_fill_the_options():
    from planner.api import options_from_scenario

    sc = scenario_from_dict(dict(MINIMAL, planner={"rewiring": "k_nearest", "rewire_factor": 0.4}), check_world=False)
    opts = options_from_scenario(sc)
    assert (opts.rewiring, opts.rewire_factor) == ("k_nearest", 0.4)
    assert (PlanOptions().rewiring, PlanOptions().rewire_factor) == (None, None)
    with pytest.raises(ValueError, match=r"^fast_callbacks: must be true or false, got 1$"):
        PlanOptions(fast_callbacks=1)
