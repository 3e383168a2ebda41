"""docs/guide/low_level_api.md: its example (own validity function, own metric backend, no
scenario) runs as written, so the page cannot rot."""

from __future__ import annotations

import re

import numpy as np
import pytest

from tests.helpers import ROOT

PAGE = ROOT / "docs" / "guide" / "low_level_api.md"


def _code_blocks():
    return re.findall(r"```python\n(.*?)```", PAGE.read_text(encoding="utf-8"), re.S)


def test_the_low_level_api_page_is_in_the_site_nav():
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    assert "guide/low_level_api.md" in nav


@pytest.mark.slow
def test_the_low_level_api_example_plans_with_its_own_checker_and_metric(tmp_path):
    blocks = _code_blocks()
    assert len(blocks) == 1, f"expected one python block in {PAGE.name}, found {len(blocks)}"
    ns = {"__name__": "low_level_api_example"}
    exec(compile(blocks[0], str(PAGE), "exec"), ns)  # the page's own assertions run too
    result, valid = ns["result"], ns["valid"]
    assert result.solved and result.backend == "cone" and result.name == "my_room"
    assert np.allclose(result.positions[0], [1.0, 3.0, 1.5]) and np.allclose(result.positions[-1], [9.0, 3.0, 1.5])
    assert valid(result.positions, None).all()
    # the metric along the path is the page's own metric_fn, not a field's
    metric_fn = ns["cone_backend"](result.metric, None)
    assert np.allclose(result.information, metric_fn(result.positions, result.rotations))
    result.save(tmp_path / "out")
    assert {"result.json", "path.csv"} <= {p.name for p in (tmp_path / "out").iterdir()}
