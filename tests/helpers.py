"""Helpers shared by the tests (fixtures built on them are in ``tests/conftest.py``)."""

from __future__ import annotations

import shutil
from pathlib import Path

__all__ = ["ROOT", "PACKAGES", "copy_packages", "small_two_walls_yaml"]

#: The repository root.
ROOT = Path(__file__).resolve().parents[1]
#: The packages with numba kernels (what the cache and read-only tests copy).
PACKAGES = ("field", "scenes", "planner")


def copy_packages(dst):
    """Copy ``field``, ``scenes`` and ``planner`` (sources only, no ``__pycache__``) into ``dst``."""
    dst = Path(dst)
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return dst


def small_two_walls_yaml(landmarks, max_iterations):
    """YAML text of the small two-walls scenario the CLI and reliability tests plan (8 x 5 m,
    cone camera, sphere robot, RRT* over xyz + yaw)."""
    return f"""
name: small_two_walls
seed: 0
scene:
  builtin: two_walls
  params: {{length: 8.0, width: 5.0, height: 2.5}}
landmarks: {{count: {landmarks}, textured_only: true}}
camera: {{model: cone, half_fov_deg: 45.0, max_range: 3.0}}
field: {{voxel_size: 0.5}}
robot: {{shape: sphere, radius: 0.2, margin: 0.05}}
start: {{position: [1.0, 1.0, 1.2], yaw_deg: -90.0}}
goal: {{position: [7.0, 1.0, 1.2], yaw_deg: -90.0}}
planner: {{name: rrtstar, space: xyz_yaw, time_limit: 20.0, max_iterations: {max_iterations}, validity_resolution: 0.02}}
objective: {{information_weight: 1.0, metric: trace}}
"""
