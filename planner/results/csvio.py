"""The files a result folder holds (``result.json``, ``path.csv``, ``trajectory.csv``), parsed back checked."""

from __future__ import annotations

import json

import numpy as np

__all__ = ["parse_planner_csv", "parse_result_json"]


def parse_planner_csv(raw, path, columns, key, expected_rows=None, empty=""):
    """``(N, len(columns)) float64`` of a CSV the planner wrote (``path.csv``, ``trajectory.csv``):
    ``raw`` its bytes, the header must be ``columns``, every row that many numbers, at least one
    row, and (given) ``expected_rows`` rows. ``ValueError`` messages start with ``key`` and name
    the file and the line, never its content; ``empty`` is added to the no-poses message."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{key}: {path} is not UTF-8 text (byte {exc.start})") from None
    lines = text.splitlines()
    if not lines or lines[0].strip().split(",") != list(columns):
        raise ValueError(f"{key}: {path} is not a {path.name} written by the planner (header line)")
    rows = []
    for k, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        parts = line.split(",")
        if len(parts) != len(columns):
            raise ValueError(f"{key}: {path}, line {k}: expected {len(columns)} values, got {len(parts)}")
        try:
            rows.append([float(v) for v in parts])
        except ValueError:
            raise ValueError(f"{key}: {path}, line {k}: not numbers") from None
    if not rows:
        raise ValueError(f"{key}: {path} holds no poses{empty}")
    if expected_rows is not None and len(rows) != expected_rows:
        raise ValueError(f"{key}: {path} holds {len(rows)} poses but result.json says {expected_rows} "
                         "(truncated, or from another run)")  # fmt: skip
    return np.array(rows, dtype=np.float64)


def parse_result_json(raw, path):
    """The JSON object of a ``result.json`` (``raw`` its bytes); ``ValueError`` naming ``path``
    (key ``result_dir``) when it is not UTF-8, not JSON, nested past the recursion limit or not
    an object. The record's own keys are checked by the callers."""
    try:
        meta = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"result_dir: {path} is not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"result_dir: {path} is not valid JSON (line {exc.lineno}, column {exc.colno})") from None
    except RecursionError:
        raise ValueError(f"result_dir: {path} is nested too deeply to be a result.json written by the planner") from None
    if not isinstance(meta, dict):
        raise ValueError(f"result_dir: {path} is not a result.json written by the planner (not an object)")
    return meta
