"""The fast tier (``pytest -m "not slow"``, CONTRIBUTING's Checks): the ``slow`` marker is
registered, and every test that ``tests/conftest.py`` marks from outside its file exists."""

from __future__ import annotations

import re
import tomllib

from tests.conftest import SLOW_ELSEWHERE
from tests.helpers import ROOT


def test_slow_marker_is_registered():
    ini = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert [m for m in ini["markers"] if m.startswith("slow: ")], ini["markers"]


def test_every_test_marked_slow_from_conftest_exists():
    for node in sorted(SLOW_ELSEWHERE):
        path, name = node.split("::")
        text = (ROOT / path).read_text()
        assert re.search(rf"^def {re.escape(name)}\(", text, re.M), f"{node}: no such test (renamed or moved?)"
