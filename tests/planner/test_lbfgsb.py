"""planner.trajectory.lbfgsb: the lean L-BFGS-B driver gives scipy.optimize.minimize's iterates."""

import numpy as np
import pytest
import scipy
import scipy.optimize

from field.gradients import field_metric_grad
from planner.api import load
from planner.api import world_and_field as _world_and_field
from planner.trajectory import lbfgsb
from planner.trajectory.lbfgsb import minimize_lbfgsb
from planner.trajectory.optimize import TrajectoryCost
from scenes.distance import distance_field


def _rosenbrock(x):
    f = float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2))
    g = np.zeros_like(x)
    g[:-1] = -400.0 * x[:-1] * (x[1:] - x[:-1] ** 2) - 2.0 * (1.0 - x[:-1])
    g[1:] += 200.0 * (x[1:] - x[:-1] ** 2)
    return f, g


def _scipy(fun, x0, **options):
    return scipy.optimize.minimize(fun, x0, jac=True, method="L-BFGS-B", options=options)


def _assert_same(res, sol):
    assert res.driver == "setulb"
    np.testing.assert_array_equal(res.x, sol.x)
    assert res.fun == sol.fun
    assert (res.nit, res.nfev, res.status, res.message) == (sol.nit, sol.nfev, sol.status, sol.message)
    assert res.success == sol.success


def _known_scipy():
    """The scipy release the driver was written against and tried with (1.17)."""
    major, minor = (int(v) for v in scipy.__version__.split(".")[:2])
    return (major, minor) == (1, 17)


def test_known_scipy_has_the_setulb_interface():
    """On the scipy versions this driver was written for, the fast path is the one taken."""
    if _known_scipy():
        assert lbfgsb.setulb() is not None, scipy.__version__


@pytest.mark.parametrize("options", [dict(maxiter=15000), dict(maxiter=7, maxcor=20), dict(maxiter=200, maxfun=9)])
def test_equals_scipy_minimize_on_rosenbrock(options):
    x0 = np.random.default_rng(0).uniform(-2, 2, 8)
    sol = _scipy(_rosenbrock, x0, **options)
    res = minimize_lbfgsb(_rosenbrock, x0, **options)
    _assert_same(res, sol)
    if options["maxiter"] == 15000:
        assert res.status == 0 and np.allclose(res.x, 1.0, atol=1e-3)  # converged to the minimum
    else:
        assert res.status == 1 and "LIMIT" in res.message


def test_equals_scipy_minimize_on_the_trajectory_cost():
    sc = load("room")
    world, fld = _world_and_field(sc, need_field=True)
    sdf = distance_field(world, pitch=0.1)
    spec, n = sc.trajectory, 12
    start, goal = np.array([1.0, 3.6, 1.2, 0.3]), np.array([9.0, 3.6, 1.2, 1.2])
    cost = TrajectoryCost(start, goal, n, 12.0, 80, field_metric_grad(fld, sc.objective.metric), sdf,
                          world.collision.bounding_radius + spec.clearance, world.bounds[0], world.bounds[1], spec,
                          threshold=6e6, R_body_cam=sc.camera.mount(), length_ref=8.0)  # fmt: skip
    f = np.linspace(0, 1, n)[3:-3, None]
    x0 = (start + f * (goal - start) + np.random.default_rng(3).normal(0, [0.3, 0.3, 0.1, 0.3], (n - 6, 4))).ravel()
    sol = _scipy(cost, x0, maxiter=30, maxcor=20)
    res = minimize_lbfgsb(cost, x0, maxiter=30, maxcor=20)
    _assert_same(res, sol)
    assert res.fun < cost(x0)[0]


def test_fallback_when_setulb_is_unknown(monkeypatch):
    monkeypatch.setattr(lbfgsb, "setulb", lambda: None)
    x0 = np.full(4, -1.0)
    res = minimize_lbfgsb(_rosenbrock, x0, maxiter=50)
    sol = _scipy(_rosenbrock, x0, maxiter=50)
    assert res.driver == "minimize"
    np.testing.assert_array_equal(res.x, sol.x)
    assert (res.nit, res.nfev, res.fun) == (sol.nit, sol.nfev, sol.fun)


def test_signature_check_rejects_another_interface(monkeypatch):
    from scipy.optimize import _lbfgsb

    class Other:
        """setulb(m,x,l,u,nbd,f,g,factr,pgtol,wa,iwa,task,iprint,csave,lsave,isave,dsave,maxls)"""

        def __call__(self, *a):
            raise AssertionError("must not be called")

    monkeypatch.setattr(_lbfgsb, "setulb", Other())
    lbfgsb.setulb.cache_clear()
    try:
        assert lbfgsb.setulb() is None
    finally:
        monkeypatch.undo()
        lbfgsb.setulb.cache_clear()
    assert (lbfgsb.setulb() is not None) == _known_scipy() or not _known_scipy()


def test_bad_maxls():
    with pytest.raises(ValueError, match="maxls"):
        minimize_lbfgsb(_rosenbrock, np.zeros(3), maxls=0)
