"""BLAS worker threads off while numba's parallel kernels run.

OpenBLAS's worker threads busy-wait for a while after each call. On a machine with as many cores
as numba threads (2 here), they take cores from numba's parallel kernels. Measured:

- two walls: the trajectory optimizer's point-cloud cost evaluation (one parallel call of
  1,107 poses x 2,000 landmarks) took 1.5-12 ms with 2 BLAS threads, and 1.75-1.81 ms with 1;
- the warehouse: the field build right after the world build took 0.06 s, and 0.033 s with
  ``OPENBLAS_NUM_THREADS=1`` set before the start.

A limit set inside a call does not stop workers already spinning from the caller's own earlier
BLAS calls: a limit around the field build did not help (0.06-0.09 s), nor one around the
maximin searches (no change). Only ``planner.optimize_trajectory`` uses
:func:`blas_single_threaded`, where the BLAS calls (the initial least-squares fit, L-BFGS-B's
small products) happen inside the limited block: far too small to gain from threads. It costs
about 0.1 ms a use. The caller's BLAS setting is restored on exit. For the rest, a user on a
machine with few cores can set ``OPENBLAS_NUM_THREADS=1`` before starting Python.
"""

from __future__ import annotations

from threadpoolctl import threadpool_limits

__all__ = ["blas_single_threaded"]


def blas_single_threaded():
    """A context manager: BLAS libraries limited to one thread inside, restored on exit."""
    return threadpool_limits(limits=1, user_api="blas")

