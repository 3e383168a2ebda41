"""Serial twins of the parallel kernels (field._k_common.serial_twin): same results, same semantics."""

import numpy as np
import pytest
from numba import njit, prange

import field.kernels as kernels
from field import PointCloudInformation
from field import _gradient_kernels as gk
from field._k_common import PARALLEL_MIN_BATCH, serial_twin
from field.visibility_models import ConeVisibility


@njit(parallel=True)
def _reciprocal(a, out):
    for i in prange(a.shape[0]):
        out[i] = 1.0 / a[i]


@pytest.mark.slow
def test_twin_divides_as_its_parallel_kernel():
    """A parallel kernel divides with numpy's semantics (1/0 = inf, no exception); its serial
    twin must too. With numba's default (python) error model the twin raised
    ZeroDivisionError, and its division checks kept the landmark loops from vectorizing (the
    point cloud's serial twin took 9.7 us a pose against 2.0 us now, 2500 landmarks)."""
    a = np.array([2.0, 0.0, -4.0])
    par, ser = np.empty(3), np.empty(3)
    _reciprocal(a, par)
    serial_twin(_reciprocal, cache=False)(a, ser)  # numba's cache key knows no error model: not cached here
    np.testing.assert_array_equal(par, [0.5, np.inf, -0.25])
    np.testing.assert_array_equal(ser, par)


@pytest.mark.parametrize("twins", [kernels._TWINS, gk._TWINS], ids=["kernels", "gradient_kernels"])
def test_every_twin_uses_numpy_division(twins):
    for kernel, twin in twins.serial.items():
        assert twin.targetoptions.get("error_model") == "numpy", kernel.py_func.__name__
        assert not twin.targetoptions.get("parallel", False)


def test_point_cloud_twin_matches_parallel():
    """The point-cloud metric below and above the batch threshold: the same values (the same
    poses, evaluated once by the serial twin and once, padded past the threshold, in parallel)."""
    rng = np.random.default_rng(0)
    lm = rng.uniform(-5, 5, (400, 3))
    pc = PointCloudInformation(lm, 0.01)
    n = PARALLEL_MIN_BATCH - 1
    P = rng.uniform(-4, 4, (n, 3))
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    q[:, :, 0] *= np.sign(np.linalg.det(q))[:, None]  # proper rotations
    vis = ConeVisibility(np.radians(45.0))
    small = pc.metric(P, q, vis, metric="position_trace")
    big = pc.metric(np.vstack([P, P[:2]]), np.concatenate([q, q[:2]]), vis, metric="position_trace")
    np.testing.assert_allclose(small, big[:n], rtol=1e-12, atol=0.0)

