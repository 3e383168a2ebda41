"""Small self-contained planning problems (no scenes needed) for the planner's tests (was
``planner/testing.py``).

:func:`toy_problem` is a box room ``[0, 8] x [0, 8] x [0, 3]`` m with landmarks only on the
north wall (``y = 8``), an optional pillar in the middle, and start/goal poses that look at
the landmarks. Backends:

- ``"field"``: an :class:`field.InformationField` (info kernel, quadratic visibility);
- ``"pointcloud"``: the exact :class:`field.PointCloudInformation` with a cone (no occlusion);
- ``"analytic"``: a cheap closed-form stand-in (``sum 1/d^2`` of landmarks inside the cone).
"""

from __future__ import annotations

import math

import numpy as np

from planner.results.result import PlotContext
from planner.sampling.core import Problem, yaw_quaternion_wxyz

__all__ = ["toy_problem", "tradeoff_problem", "pillar_valid_fn"]

LOWER = np.array([0.0, 0.0, 0.0])
UPPER = np.array([8.0, 8.0, 3.0])
PILLAR = (np.array([3.0, 2.5, 0.0]), np.array([5.0, 5.5, 3.0]))  # axis-aligned box, m
RADIUS = 0.3  # robot sphere, m


def pillar_valid_fn(pillar=PILLAR, radius=RADIUS):
    """Collision stand-in: a sphere robot against one axis-aligned box (and the room walls)."""
    lo, hi = pillar

    def valid(positions, rotations):
        p = np.atleast_2d(positions)
        q = np.clip(p, lo, hi)
        free = np.linalg.norm(p - q, axis=1) > radius
        inside = np.all((p[:, :2] >= LOWER[:2] + radius) & (p[:, :2] <= UPPER[:2] - radius), axis=1)
        return free & inside

    return valid


_WALLS = {
    "north": lambda u, z: np.column_stack([8.0 * u, np.full(len(u), 8.0), z]),
    "south": lambda u, z: np.column_stack([8.0 * u, np.zeros(len(u)), z]),
    "west": lambda u, z: np.column_stack([np.zeros(len(u)), 8.0 * u, z]),
    "east": lambda u, z: np.column_stack([np.full(len(u), 8.0), 8.0 * u, z]),
    # the north wall's two outer thirds (x < 2.5 and x > 5.5), blank in the middle
    "north_patches": lambda u, z: np.column_stack([np.where(u < 0.5, 5.0 * u, 5.5 + 5.0 * (u - 0.5)),
                                                   np.full(len(u), 8.0), z]),
}


def _landmarks(n, rng, walls=("north",)):
    parts = []
    for i, w in enumerate(walls):
        k = n // len(walls) + (1 if i < n % len(walls) else 0)
        parts.append(_WALLS[w](rng.uniform(0.0, 1.0, k), rng.uniform(0.0, 3.0, k)))
    return np.concatenate(parts, axis=0)


def tradeoff_problem(n_landmarks=1500, seed=0, voxel_size=0.4):
    """Landmarks on the north wall; start (1, 6.5) and goal (7, 6.5) look north at them; a
    pillar ``x in [3.5, 4.5], y in [4.8, 8]`` forces the path south around it. A length-only
    planner leaves the camera yaw of its intermediate waypoints wherever sampling put it (often
    facing away from the wall); the perception-aware one keeps the landmarks in view at no
    extra length (yaw is free)."""
    return toy_problem(n_landmarks, pillar=(np.array([3.5, 4.8, 0.0]), np.array([4.5, 8.0, 3.0])), seed=seed,
                       voxel_size=voxel_size, start=(1.0, 6.5, 1.5), goal=(7.0, 6.5, 1.5), yaw_deg=90.0,
                       name="toy_tradeoff")


def toy_problem(n_landmarks=1500, pillar=True, seed=0, voxel_size=0.4, half_fov_deg=45.0, sigma=0.01,
                start=(1.0, 4.0, 1.5), goal=(7.0, 4.0, 1.5), yaw_deg=90.0, walls=("north",), start_yaw_deg=None,
                goal_yaw_deg=None, name="toy_room"):
    """A small room problem; see the module docstring. Returns a :class:`planner.Problem`."""
    rng = np.random.default_rng(seed)
    lm = _landmarks(n_landmarks, rng, walls)
    half_fov = math.radians(half_fov_deg)
    cache = {}

    def field_fn():
        if "field" not in cache:
            from field import InformationField, QuadraticVisibility

            vis = QuadraticVisibility.from_fov(half_fov)
            cache["field"] = InformationField.build(lm, LOWER, UPPER, voxel_size, vis, kernel="info", sigma=sigma)
        return cache["field"]

    def field_backend(metric, options=None):
        f = field_fn()
        interp = getattr(options, "interpolation", "trilinear")

        def metric_fn(p, R):
            return f.metric(p, R, metric=metric, interpolation=interp, outside="clip")

        metric_fn.point_query = f.point_query(metric, interp)  # the planner's fused edge costs
        return metric_fn

    def pointcloud_backend(metric, options=None):
        from field import ConeVisibility, PointCloudInformation

        pc = PointCloudInformation(lm, sigma)
        cone = ConeVisibility(half_fov)

        def metric_fn(p, R):
            return pc.metric(p, R, cone, metric=metric)

        return metric_fn

    def analytic_backend(metric, options=None):
        cos_h = math.cos(half_fov)

        def metric_fn(p, R):
            z = R[:, :, 2]
            d = lm[None] - p[:, None]
            n2 = np.einsum("nmk,nmk->nm", d, d)
            c = np.einsum("nmk,nk->nm", d, z) / np.sqrt(n2)
            return ((c > cos_h) / n2).sum(axis=1)

        return metric_fn

    syaw = math.radians(yaw_deg if start_yaw_deg is None else start_yaw_deg)
    gyaw = math.radians(yaw_deg if goal_yaw_deg is None else goal_yaw_deg)
    if pillar is True:
        pillar = PILLAR
    valid = pillar_valid_fn(pillar) if pillar else pillar_valid_fn(pillar=(np.array([-9.0, -9, -9]), np.array([-8.0, -8, -8])))
    tris = None
    if pillar:
        lo, hi = pillar
        tris = np.array([[[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0]],
                         [[lo[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]]])
    return Problem(
        lower=LOWER.copy(), upper=UPPER.copy(),
        start_position=np.array(start, dtype=np.float64), goal_position=np.array(goal, dtype=np.float64),
        start_quaternion_wxyz=yaw_quaternion_wxyz(syaw), goal_quaternion_wxyz=yaw_quaternion_wxyz(gyaw),
        valid_fn=valid,
        metric_backends={"field": field_backend, "pointcloud": pointcloud_backend, "analytic": analytic_backend},
        name=name,
        plot=PlotContext(lm, tris, LOWER.copy(), UPPER.copy(), np.array(start, float), np.array(goal, float)),
        field_fn=field_fn,
    )  # fmt: skip
