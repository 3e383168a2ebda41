"""scipy's L-BFGS-B without ``scipy.optimize.minimize``'s per-evaluation wrapper.

``scipy.optimize.minimize(method="L-BFGS-B")`` drives the compiled routine ``setulb`` through
reverse communication and routes each evaluation through ``ScalarFunction`` (a copy of ``x``,
memoized ``fun`` and ``jac`` calls, counters, an ``OptimizeResult`` per iteration for the
callback). For the trajectory cost that wrapper took about as long as the cost itself
(65 us of about 150 us an evaluation in the room, measured with a timed ``setulb``), so it
dominated the field-backed optimizer's time. :func:`minimize_lbfgsb` calls the same ``setulb``
with the same workspace, defaults and stopping rules, and calls ``fun_and_grad`` directly: the
iterates are the same numbers (``tests/planner/test_lbfgsb.py`` checks bit-identical ``x``,
``fun``, ``nit`` and ``nfev`` against ``minimize``).

``setulb`` is scipy's private interface. Its argument list (the docstring's first line) is
checked once against the one this module was written for (scipy 1.17's C routine, the only
version tried); where it matches, the driver uses it, and on any other
:func:`minimize_lbfgsb` falls back to ``scipy.optimize.minimize`` (same results, slower) and logs
that once.
"""

from __future__ import annotations

import dataclasses
import functools
import logging

import numpy as np

log = logging.getLogger(__name__)

#: The argument list of ``scipy.optimize._lbfgsb.setulb`` this driver speaks (its docstring).
SETULB_SIGNATURE = "setulb(m,x,l,u,nbd,f,g,factr,pgtol,wa,iwa,task,lsave,isave,dsave,maxls,ln_task)"

# setulb's task codes (task[0]) and the stop reasons this driver sets (task[1])
_TASK_FG, _TASK_NEW_X, _TASK_CONVERGENCE, _TASK_STOP = 3, 1, 4, 5
_STOP_MAXFUN, _STOP_MAXITER = 502, 504


@dataclasses.dataclass(frozen=True)
class LbfgsbResult:
    """One L-BFGS-B run.

    ``x`` : (n,) float64, the last iterate; ``fun`` : its value; ``nit`` : iterations;
    ``nfev`` : ``fun_and_grad`` calls; ``status`` : 0 converged, 1 iteration or evaluation limit,
    2 other stop (line search, rounding errors); ``message`` : setulb's task text (as
    ``minimize``'s); ``driver`` : ``"setulb"`` (this module's loop) or ``"minimize"`` (the fallback).
    """

    x: np.ndarray
    fun: float
    nit: int
    nfev: int
    status: int
    message: str
    driver: str

    @property
    def success(self) -> bool:
        return self.status == 0


@functools.cache
def setulb():
    """scipy's ``setulb`` if its argument list is :data:`SETULB_SIGNATURE`, else None."""
    try:
        from scipy.optimize import _lbfgsb
        from scipy.optimize._lbfgsb_py import status_messages, task_messages  # noqa: F401
    except ImportError:
        fn = None
    else:
        fn = getattr(_lbfgsb, "setulb", None)
        doc = (getattr(fn, "__doc__", None) or "").strip().splitlines()
        if not doc or doc[0].replace(" ", "") != SETULB_SIGNATURE:
            fn = None
    if fn is None:
        import scipy

        log.info("scipy %s: setulb's interface is not the known one; L-BFGS-B runs through "
                 "scipy.optimize.minimize (same iterates, slower)", scipy.__version__)  # fmt: skip
    return fn


def _message(task):
    from scipy.optimize._lbfgsb_py import status_messages, task_messages

    return f"{status_messages.get(int(task[0]), task[0])}: {task_messages.get(int(task[1]), task[1])}"


def minimize_lbfgsb(fun_and_grad, x0, *, maxiter=15000, maxcor=10, ftol=2.220446049250313e-09,
                    gtol=1e-05, maxls=20, maxfun=15000, callback=None):  # fmt: skip
    """Minimize ``fun_and_grad(x) -> (f, g)`` without bounds by L-BFGS-B.

    Parameters
    ----------
    fun_and_grad : callable, ``(n,) float64 -> (float, (n,) float64)``. It must not keep ``x``:
        the routine overwrites that array in place between calls.
    x0 : (n,) float64, the start.
    maxiter, maxcor, ftol, gtol, maxls, maxfun : as ``scipy.optimize.minimize``'s L-BFGS-B
        options, with its defaults.
    callback : callable ``(nit, f, x) -> None`` or None, called after each iteration with the
        iteration count, the value and the iterate (which it must not keep: it is overwritten).

    Returns
    -------
    LbfgsbResult
    """
    x = np.array(x0, dtype=np.float64).ravel()
    n = x.size
    fn = setulb()
    if fn is None:
        import scipy.optimize

        count = [0]

        def step(intermediate_result):
            count[0] += 1
            callback(count[0], float(intermediate_result.fun), intermediate_result.x)

        sol = scipy.optimize.minimize(fun_and_grad, x, jac=True, method="L-BFGS-B",
                                      callback=None if callback is None else step,
                                      options=dict(maxiter=maxiter, maxcor=maxcor, ftol=ftol, gtol=gtol,
                                                   maxls=maxls, maxfun=maxfun))  # fmt: skip
        return LbfgsbResult(np.asarray(sol.x), float(sol.fun), int(sol.nit), int(sol.nfev), int(sol.status),
                            str(sol.message), "minimize")  # fmt: skip
    if maxls <= 0:
        raise ValueError(f"maxls must be positive, got {maxls!r}")
    m = int(maxcor)
    factr = ftol / np.finfo(np.float64).eps
    nbd = np.zeros(n, np.int32)  # no bounds
    lower = np.zeros(n, np.float64)
    upper = np.zeros(n, np.float64)
    f = 0.0
    g = np.zeros(n, np.float64)
    wa = np.zeros(2 * m * n + 5 * n + 11 * m * m + 8 * m, np.float64)
    iwa = np.zeros(3 * n, np.int32)
    task = np.zeros(2, np.int32)
    ln_task = np.zeros(2, np.int32)
    lsave = np.zeros(4, np.int32)
    isave = np.zeros(44, np.int32)
    dsave = np.zeros(29, np.float64)
    nit = nfev = 0
    while True:
        fn(m, x, lower, upper, nbd, f, g, factr, gtol, wa, iwa, task, lsave, isave, dsave, maxls, ln_task)
        if task[0] == _TASK_FG:
            f, g = fun_and_grad(x)
            f, g = float(f), np.ascontiguousarray(g, dtype=np.float64)
            nfev += 1
        elif task[0] == _TASK_NEW_X:
            nit += 1
            if callback is not None:
                callback(nit, f, x)
            if nit >= maxiter:
                task[0], task[1] = _TASK_STOP, _STOP_MAXITER
            elif nfev > maxfun:
                task[0], task[1] = _TASK_STOP, _STOP_MAXFUN
        else:
            break
    if task[0] == _TASK_CONVERGENCE:
        status = 0
    elif nfev > maxfun or nit >= maxiter:
        status = 1
    else:
        status = 2
    return LbfgsbResult(x, f, nit, nfev, status, _message(task), "setulb")
