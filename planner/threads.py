"""BLAS worker threads off while the optimizer runs numba's.

OpenBLAS's worker threads busy-wait for a while after each call. On a machine with as many cores
as numba threads (2 here), they take cores from numba's parallel kernels. Measured on two walls:
the point-cloud backend's cost evaluation (one parallel call of 1,107 poses x 2,000 landmarks)
took 1.5-12 ms with 2 BLAS threads, and 1.75-1.81 ms with 1. The optimizer's own BLAS work (the
initial least-squares fit, L-BFGS-B's small products) is far too small to gain from threads.
"""

from __future__ import annotations

from threadpoolctl import threadpool_limits

__all__ = ["blas_single_threaded"]


def blas_single_threaded():
    """A context manager: BLAS libraries limited to one thread inside, restored on exit."""
    return threadpool_limits(limits=1, user_api="blas")
