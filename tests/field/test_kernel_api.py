"""The field's kernel interface (field.kernel_api): the kernel spec, slot by slot, and its builder."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from field import HarmonicVisibility, InformationField, QuadraticVisibility
from field import kernel_api as ka
from field.kernels import harmonic_scale
from field.metrics import METRICS

LO = np.array([-0.5, 0.25, 0.0])
HI = np.array([2.5, 2.25, 1.5])
FIELDS = {  # name: (kernel, visibility, metric)
    "trace-quadratic": ("trace", QuadraticVisibility.from_fov(half_fov=math.pi / 4), "trace"),
    "trace-harmonic": ("trace", HarmonicVisibility.fit_cone(0.8, 4), "trace"),
    "info-harmonic": ("info", HarmonicVisibility.fit_cone(0.8, 3), "logdet"),
}


def _field(name):
    kernel, vis, _ = FIELDS[name]
    lm = np.random.default_rng(2).uniform([-1.0, -1.0, 0.0], [4.0, 3.0, 2.0], (40, 3))
    return InformationField.build(lm, LO, HI, 0.5, vis, kernel=kernel, sigma=0.5)


@njit(cache=False)
def _unpack(spec, o):
    lower, upper, vs, shape, tri = ka.spec_grid(spec, o)
    kind, L, metric, params, scale = ka.spec_basis(spec, o)
    return lower.copy(), upper.copy(), vs, shape, tri, kind, L, metric, params.copy(), scale.copy()


@pytest.mark.parametrize("name", sorted(FIELDS))
@pytest.mark.slow
def test_kernel_spec_slot_by_slot(name):
    f = _field(name)
    _, vis, metric = FIELDS[name]
    ks = ka.kernel_spec(f, metric, "trilinear")
    s = ks.spec
    K = f.kernel_data.shape[1]
    J = 1 if f.kernel == "trace" else 21
    params = np.asarray(vis.query_params(), dtype=np.float64)
    P = len(params)
    scale = np.ones(K) if vis.basis_kind == 0 else harmonic_scale(params, vis.degree)
    assert s.dtype == np.float64 and not s.flags.writeable and s.shape == (ka.SPEC_PARAMS + P + K,)
    mode = {"trace-quadratic": ka.POINT_TRACE_QUADRATIC, "trace-harmonic": ka.POINT_TRACE}.get(name, ka.POINT_INFO)
    assert (s[ka.SPEC_MODE], s[ka.SPEC_KIND], s[ka.SPEC_L], s[ka.SPEC_K], s[ka.SPEC_J]) == (
        mode, vis.basis_kind, vis.degree, K, J)
    assert s[ka.SPEC_LX : ka.SPEC_LX + 3].tolist() == LO.tolist()
    assert s[ka.SPEC_UX : ka.SPEC_UX + 3].tolist() == f.upper.tolist()
    assert s[ka.SPEC_VS] == 0.5 and s[ka.SPEC_NX : ka.SPEC_NX + 3].tolist() == [6, 4, 3]
    assert (s[ka.SPEC_TRI], s[ka.SPEC_METRIC], s[ka.SPEC_NPARAMS]) == (1.0, METRICS[metric].code, P)
    assert s[ka.SPEC_PARAMS : ka.SPEC_PARAMS + P].tolist() == params.tolist()
    assert s[ka.SPEC_PARAMS + P :].tolist() == scale.tolist()
    assert (ks.n_coefficients, ks.mode) == (K, mode)
    assert ks.kernel.shape == (f.n_voxels, K, J) and np.shares_memory(ks.kernel, f.kernel_data)
    np.testing.assert_array_equal(ks.kernel.reshape(f.kernel_data.shape), f.kernel_data)
    # the jitted readers, also at an offset into a caller's packed array (the planner's edge-cost config)
    for o, packed in ((0, np.array(s)), (4, np.concatenate([np.full(4, -7.0), s]))):
        lower, upper, vs, shape, tri, kind, L, code, p, sc = _unpack(packed, o)
        assert lower.tolist() == LO.tolist() and upper.tolist() == f.upper.tolist() and vs == 0.5
        assert shape == (6, 4, 3) and tri is True and (kind, L, code) == (vis.basis_kind, vis.degree,
                                                                          METRICS[metric].code)
        assert p.tolist() == params.tolist() and sc.tolist() == scale.tolist()
    assert ka.kernel_spec(f, metric, "nearest").spec[ka.SPEC_TRI] == 0.0
    assert f.point_query(metric, "trilinear").spec.tolist() == s.tolist()


def test_kernel_spec_names_the_bad_argument():
    f = _field("trace-quadratic")
    with pytest.raises(ValueError, match=r"^field: expected an InformationField \(a TiledField's subfield\(\)\), "
                                         r"got str$"):
        ka.kernel_spec("room")
    with pytest.raises(ValueError, match="metric.*'logdet'.*full information"):
        ka.kernel_spec(f, "logdet")
    with pytest.raises(ValueError, match=r"^interpolation: must be one of \('nearest', 'trilinear'\), got 'cubic'$"):
        ka.kernel_spec(f, "trace", "cubic")


@pytest.mark.slow
def test_scenes_and_planner_reach_field_kernels_through_the_kernel_api():
    """``field.kernels`` and ``field._gradient_kernels`` are field's own import paths; a module of
    scenes or planner that needs a field kernel imports ``field.kernel_api``."""
    from tests.test_architecture import import_graph, project_modules

    graph = import_graph(project_modules())
    bad = sorted(f"{m} -> {t}" for m, ts in graph.items() for t in ts
                 if m.split(".")[0] in ("scenes", "planner") and t in ("field.kernels", "field._gradient_kernels"))
    assert not bad, bad
    users = {m for m, ts in graph.items() if "field.kernel_api" in ts}
    assert {"planner.sampling._kernels", "planner.trajectory._cost_kernels"} <= users
