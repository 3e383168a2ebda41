"""What a first plan compiles: the fused edge cost of a field compiles only its field's metric path,
the reorientation's kernel no error-message formatting.

Run in a subprocess with an empty ``NUMBA_CACHE_DIR`` (nothing loads from a cache), recording
the dispatchers numba compiles (``numba.core.event``, ``numba:compile``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

_CHILD = r"""
import json, math, sys
import numpy as np
from numba.core import event

names = []

class Listener(event.Listener):
    def on_start(self, ev):
        pass

    def on_end(self, ev):
        f = getattr(ev.data["dispatcher"], "py_func", None)
        if f is not None:
            names.append(f.__module__ + "." + f.__qualname__)

from field import InformationField, QuadraticVisibility
from planner.sampling import _kernels

rng = np.random.default_rng(5)
lm = rng.uniform([-1.0, -1.0, 0.0], [4.0, 3.0, 2.0], (80, 3))
f = InformationField.build(lm, np.zeros(3), np.array([3.0, 2.0, 1.5]), 0.25,
                           QuadraticVisibility.from_fov(half_fov=math.pi / 4), kernel="trace", sigma=0.5)
q = f.point_query("trace", "trilinear")
head = np.zeros(_kernels.CFG_SIZE)
head[: _kernels.CFG_COST_SCALE + 1] = (1.0, 0.5, 0.05, 0.1, _kernels.SHAPING_THRESHOLD, 40.0, 10.0, 5.0, 1e-3, 1.0)
head[_kernels.CFG_AXIS : _kernels.CFG_AXIS + 3] = (1.0, 0.0, 0.0)
cfg = np.concatenate([head, q.spec])
a, b = (0.2, 0.3, 0.4, 0.1), (2.5, 1.7, 1.1, 2.9)
kernel = _kernels.edge_cost_kernel(_kernels.edge_cost_yaw, q.spec)
event.register("numba:compile", Listener())
got = kernel(a, b, cfg, q.data)
specialized = sorted(set(names))
ref = _kernels.edge_cost_yaw(a, b, cfg, q.data)  # the mode read from the spec: every path
from planner.sampling.reorient import best_offsets
names.clear()
M = rng.uniform(0.0, 1.0, (6, 8))
best_offsets(M, np.zeros_like(M), 1, 0.0)
print(json.dumps({"names": specialized, "got": got.hex(), "ref": ref.hex(), "reorient": sorted(set(names))}))
"""


@pytest.mark.timeout(300)
@pytest.mark.slow
def test_quadratic_trace_edge_cost_compiles_only_its_metric_path(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-c", _CHILD], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=280)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    names = set(res["names"])
    assert "field._k_query.points_trace_quadratic" in names
    assert any(n.endswith("_edge_cost_kernels.<locals>.edge_cost_yaw") for n in names)
    for other in ("field._k_query.points_metric", "field._k_query.points_trace", "field._k_query.points_info",
                  "field._k_metrics.packed_metric_into", "field._k_metrics.matrix_metric",
                  "field._k_bases.query_coeffs", "field._k_bases.real_sph_harm"):  # fmt: skip
        assert other not in names, f"{other} compiled for a quadratic trace field: {sorted(names)}"
    assert res["got"] == res["ref"]  # bit for bit the generic kernel's value
    # the reorientation's dynamic programme compiles no error-message formatting (slice assignment
    # between arrays did: numba's shape-mismatch message, str / repr / unicode overloads)
    assert "planner.sampling.reorient.best_offsets" in res["reorient"]
    for n in res["reorient"]:
        assert "raise_with_shape_context" not in n and "unicode" not in n and "ol_str" not in n, res["reorient"]


def test_edge_cost_kernel_refuses_an_unknown_mode_or_kernel():
    import numpy as np

    from field.kernel_api import SPEC_MODE
    from planner.sampling import _kernels

    spec = np.zeros(SPEC_MODE + 1)
    spec[SPEC_MODE] = 7.0
    with pytest.raises(ValueError, match=r"spec\[SPEC_MODE\]: must be one of \[0, 1, 2\], got 7\.0"):
        _kernels.edge_cost_kernel(_kernels.edge_cost_yaw, spec)
    spec[SPEC_MODE] = np.nan
    with pytest.raises(ValueError, match=r"spec\[SPEC_MODE\]: must be one of \[0, 1, 2\], got nan"):
        _kernels.edge_cost_kernel(_kernels.edge_cost_yaw, spec)
    spec[SPEC_MODE] = 0.0
    with pytest.raises(ValueError, match="kernel: expected edge_cost_yaw or edge_cost_se3, got <built-in function len>"):
        _kernels.edge_cost_kernel(len, spec)
    assert _kernels.edge_cost_kernel(_kernels.edge_cost_se3, spec) is _kernels._BY_MODE[0][1]
