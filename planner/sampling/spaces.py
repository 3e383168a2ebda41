"""OMPL state spaces and the pose conversions at their boundary.

A planning *state* is the pose of the robot **body** in the world. The camera attitude used
by the information metric is ``R_world_cam = R_world_body @ R_body_cam`` with the fixed camera
mounting ``R_body_cam`` (see :data:`field.rotations.CAMERA_FORWARD_MOUNT`).

Two spaces are offered (registry :data:`SPACES`):

``se3``
    ``ompl.base.SE3StateSpace``: position (m) + full attitude. OMPL stores the attitude as a
    quaternion in **x, y, z, w** order; the project's internal order is scalar first
    (w, x, y, z). The conversion happens only in :meth:`SE3Space.set_state` /
    :meth:`SE3Space.read` through :func:`field.rotations.wxyz_to_xyzw` /
    :func:`field.rotations.xyzw_to_wxyz`.
``xyz_yaw``
    ``RealVectorStateSpace(3)`` + ``SO2StateSpace`` (yaw, rad, about world +z) for
    quadrotor-like robots whose body stays level.
``xyz_best_yaw``
    Orientation-optimal planning for a level body: ``RealVectorStateSpace(3)``, positions
    only; the body yaw at a position is the **best yaw** there for the fixed camera mounting
    (:func:`field.best_yaw` of the planning metric), solved at the field's voxel centers and
    interpolated between them (:class:`planner.sampling.bestview.OrientationTable`). The scenario's
    start/goal yaw is ignored (their yaw is the best yaw too); path length is the position
    length (no yaw term).
``xyz_best_view``
    Orientation-optimal planning for a **freely rotating** camera (a 3-axis gimbal, or a
    fully actuated robot): positions only; the camera looks along the best optical axis
    (:func:`field.best_view`) at the voxel centers, interpolated. A body-fixed camera on a
    level body can only realize the axes ``Rz(yaw) R_body_cam e_z`` (use ``xyz_best_yaw``);
    here the body is taken to turn with the camera (``R_world_body = R_world_cam R_body_cam^T``),
    which matters for collision only for a non-spherical robot.

Every adapter has the same numpy-side interface, batch first:

- ``coords``: ``(N, D)`` float64 rows, the state's coordinates in OMPL order
  (se3: ``x y z qx qy qz qw``; xyz_yaw: ``x y z yaw``; xyz_best_yaw / xyz_best_view:
  ``x y z``).
- :meth:`poses` turns coords into positions ``(N, 3)`` (m, world) and **camera** rotations
  ``R_world_cam`` ``(N, 3, 3)``.
- :meth:`interp_rows` samples the straight OMPL motion between two coords rows exactly as
  OMPL's ``interpolate`` does (linear position; slerp on the shortest arc / shortest yaw
  arc), so validity and cost are evaluated on the motion OMPL executes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import ompl.base as ob

from field.rotations import (
    CAMERA_FORWARD_MOUNT,
    matrix_to_quat_wxyz,
    quat_wxyz_to_matrix,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
    yaw_to_matrix,
)

from . import _kernels
from ._kernels import edge_poses_se3, edge_poses_table_axis, edge_poses_table_yaw, edge_poses_yaw, look_at_rows

__all__ = [
    "attitude_tilt_deg",
    "check_level_attitude",
    "SE3Space",
    "XYZYawSpace",
    "XYZBestYawSpace",
    "XYZBestViewSpace",
    "SPACES",
    "make_space",
]

def _bounds(lower, upper):
    lower = np.asarray(lower, dtype=np.float64).reshape(3)
    upper = np.asarray(upper, dtype=np.float64).reshape(3)
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(upper > lower)):
        raise ValueError(f"space bounds: need finite lower < upper, got lower={lower}, upper={upper}")
    b = ob.RealVectorBounds(3)
    for i in range(3):
        b.setLow(i, float(lower[i]))
        b.setHigh(i, float(upper[i]))
    return lower, upper, b


@dataclass
class _SpaceBase:
    lower: np.ndarray
    upper: np.ndarray
    R_body_cam: np.ndarray
    space: object  # the OMPL state space
    name: str = ""
    dim: int = 0

    #: ``None``, or the :data:`planner.sampling.bestview.TABLE_KINDS` entry the space needs (then the
    #: constructor takes ``table=``).
    table_kind = None

    #: ``None``, or the numba kernel ``(a, b, cfg, data) -> cost`` that evaluates one motion of
    #: this space against a field in one call (:mod:`planner.sampling._kernels`, ``edge_cost_*``).
    fused_edge_cost = None

    #: ``None``, or the numba kernel ``(a, b, step_m, step_rad, lo, hi) -> (positions, yaws)`` of
    #: the samples a motion's validity checks (:meth:`planner.sampling.validity.Validity.motion_valid`).
    motion_samples = None

    #: ``None``, or ``(coords (N, D), delta (N,) rad) -> coords``: the same poses with the body
    #: turned by ``delta`` about the world's vertical axis (:mod:`planner.sampling.reorient`).
    yaw_offset = None

    def segment_counts(self, ca, cb, step_m, step_rad):
        """Segments ``(E,) int >= 1`` of each motion ``ca[e] -> cb[e]`` so that no segment
        translates more than ``step_m`` (m) nor rotates more than ``step_rad`` (rad)."""
        ca = np.atleast_2d(ca)
        cb = np.atleast_2d(cb)
        dp = np.linalg.norm(cb[:, :3] - ca[:, :3], axis=1)
        n = np.maximum(np.ceil(dp / step_m), np.ceil(self.angle_many(ca, cb) / step_rad))
        return np.maximum(n, 1).astype(np.int64)

    def sample_path(self, waypoints, step_m, step_rad):
        """Coords ``(K, D)`` of the path through ``waypoints (W, D)`` with no segment longer than
        ``step_m`` (m) nor turning more than ``step_rad`` (rad); each joint appears once."""
        a, b = waypoints[:-1], waypoints[1:]
        counts = self.segment_counts(a, b, step_m, step_rad)
        coords, _ = self.interpolate_many(a, b, counts)
        keep = np.ones(len(coords), dtype=bool)
        start = np.cumsum(counts + 1) - (counts + 1)
        keep[start[1:]] = False
        return coords[keep]

    def interpolate_many(self, ca, cb, counts):
        """Samples of many motions at once.

        Parameters
        ----------
        ca, cb : (E, D) float64
            Coordinates of the motions' end states.
        counts : (E,) int >= 1
            Number of segments of each motion; ``counts[e] + 1`` samples at ``t = i / n``.

        Returns
        -------
        coords : (sum(counts + 1), D) float64, the samples of motion 0, then 1, ...
        t : same length, the parameter of each sample in [0, 1]
        """
        ca = np.asarray(ca, dtype=np.float64)
        cb = np.asarray(cb, dtype=np.float64)
        counts = np.asarray(counts, dtype=np.int64)
        n_samples = counts + 1
        edge = np.repeat(np.arange(len(counts)), n_samples)
        start = np.cumsum(n_samples) - n_samples
        i = np.arange(int(n_samples.sum())) - np.repeat(start, n_samples)
        t = i / counts[edge]
        return self.interp_rows(ca[edge], cb[edge], t), t


class SE3Space(_SpaceBase):
    """Bounded ``SE3StateSpace``; coords ``x y z qx qy qz qw`` (OMPL order)."""

    fused_edge_cost = staticmethod(_kernels.edge_cost_se3)

    def __init__(self, lower, upper, R_body_cam=CAMERA_FORWARD_MOUNT, rotation_weight=1.0):
        lower, upper, b = _bounds(lower, upper)
        space = ob.SE3StateSpace()
        space.setBounds(b)
        space.setSubspaceWeight(1, float(rotation_weight))
        super().__init__(lower, upper, np.ascontiguousarray(R_body_cam, dtype=np.float64), space, "se3", 7)

    def set_state(self, state, position, R_world_body=None, quaternion_wxyz=None):
        """Write a body pose into an OMPL ``SE3State`` (converts w,x,y,z -> x,y,z,w)."""
        if quaternion_wxyz is None:
            quaternion_wxyz = matrix_to_quat_wxyz(np.asarray(R_world_body, dtype=np.float64))
        q = np.asarray(quaternion_wxyz, dtype=np.float64)
        q = q / np.linalg.norm(q)
        qx, qy, qz, qw = wxyz_to_xyzw(q)
        p = np.asarray(position, dtype=np.float64).reshape(3)
        state.setXYZ(float(p[0]), float(p[1]), float(p[2]))
        r = state.rotation()
        r.x, r.y, r.z, r.w = float(qx), float(qy), float(qz), float(qw)
        return state

    def set_coords(self, state, coords):
        """Write coords ``x y z qx qy qz qw`` into an OMPL state."""
        return self.set_state(state, coords[:3], quaternion_wxyz=xyzw_to_wxyz(np.asarray(coords[3:7], float)))

    @staticmethod
    def read(state):
        """Coordinates tuple ``(x, y, z, qx, qy, qz, qw)`` of an OMPL ``SE3State``."""
        r = state.rotation()
        return (state.getX(), state.getY(), state.getZ(), r.x, r.y, r.z, r.w)

    def body_rotations(self, coords):
        """``R_world_body (N, 3, 3)`` from coords rows (converts x,y,z,w -> w,x,y,z)."""
        coords = np.atleast_2d(np.asarray(coords, dtype=np.float64))
        return quat_wxyz_to_matrix(xyzw_to_wxyz(coords[:, 3:7]))

    def poses(self, coords):
        """Positions ``(N, 3)`` m and camera rotations ``R_world_cam (N, 3, 3)``."""
        coords = np.atleast_2d(np.asarray(coords, dtype=np.float64))
        return coords[:, :3].copy(), self.body_rotations(coords) @ self.R_body_cam

    def interp_rows(self, a, b, t):
        out = np.empty_like(a)
        out[:, :3] = a[:, :3] + t[:, None] * (b[:, :3] - a[:, :3])
        qa, qb = a[:, 3:7], b[:, 3:7]
        d = np.sum(qa * qb, axis=1)
        sign = np.where(d < 0.0, -1.0, 1.0)
        qb = qb * sign[:, None]
        d = np.clip(np.abs(d), 0.0, 1.0)
        theta = np.arccos(d)
        s = np.sin(theta)
        lin = s < 1e-9
        safe = np.where(lin, 1.0, s)
        wa = np.where(lin, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
        wb = np.where(lin, t, np.sin(t * theta) / safe)
        q = wa[:, None] * qa + wb[:, None] * qb
        out[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
        return out

    def edge_poses(self, a, b, n):
        """Positions ``(n + 1, 3)`` and ``R_world_cam (n + 1, 3, 3)`` at ``t = i / n`` of the
        motion between coords ``a``, ``b`` (``(D,)`` arrays); one numba call."""
        return edge_poses_se3(a, b, n, self.R_body_cam)

    @staticmethod
    def angle_scalar(a, b):
        """Rotation angle (rad) between two coords tuples."""
        d = abs(a[3] * b[3] + a[4] * b[4] + a[5] * b[5] + a[6] * b[6])
        return 2.0 * math.acos(min(d, 1.0))

    @staticmethod
    def angle_many(ca, cb):
        """Rotation angle (rad) between the attitudes of coords rows ``(E, D)``."""
        d = np.abs(np.sum(ca[:, 3:7] * cb[:, 3:7], axis=1))
        return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))

    @staticmethod
    def yaw_offset(coords, delta):
        """Coords rows ``(N, 7)`` with the body turned by ``delta (N,)`` rad about world z:
        ``q <- q_z(delta) * q`` (left multiplication, Hamilton product, x,y,z,w order)."""
        coords = np.atleast_2d(np.asarray(coords, dtype=np.float64))
        c = np.cos(0.5 * np.asarray(delta, dtype=np.float64))
        s = np.sin(0.5 * np.asarray(delta, dtype=np.float64))
        x, y, z, w = coords[:, 3], coords[:, 4], coords[:, 5], coords[:, 6]
        out = coords.copy()
        out[:, 3] = c * x - s * y
        out[:, 4] = c * y + s * x
        out[:, 5] = c * z + s * w
        out[:, 6] = c * w - s * z
        return out

    def coords_from_pose(self, position, quaternion_wxyz):
        q = np.asarray(quaternion_wxyz, dtype=np.float64)
        q = q / np.linalg.norm(q)
        return np.concatenate([np.asarray(position, dtype=np.float64).reshape(3), wxyz_to_xyzw(q)])

    def random_coords(self, rng, n):
        """``(n, D)`` uniform coords: positions in the bounds, uniform attitudes."""
        p = rng.uniform(self.lower, self.upper, size=(n, 3))
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        return np.concatenate([p, q], axis=1)


def attitude_tilt_deg(quaternion_wxyz):
    """Tilt (deg) of the attitude ``R_world_body`` of a quaternion (scalar first): the angle
    between the body's +z axis and world +z (0 for a pure yaw)."""
    R = quat_wxyz_to_matrix(np.asarray(quaternion_wxyz, dtype=np.float64))
    return math.degrees(math.atan2(math.hypot(R[0, 2], R[1, 2]), R[2, 2]))


def check_level_attitude(quaternion_wxyz, name, space_name):
    """Refuse an attitude that is not a pure yaw (within :data:`planner.limits.YAW_TILT_TOL_DEG`)
    for a level-body space: ``ValueError`` naming ``name`` (the YAML key) with the tilt."""
    from ..limits import YAW_TILT_TOL_DEG

    tilt = attitude_tilt_deg(quaternion_wxyz)
    if tilt > YAW_TILT_TOL_DEG:
        q = np.round(np.asarray(quaternion_wxyz, dtype=np.float64), 6).tolist()
        raise ValueError(
            f"{name}: {q} is tilted {tilt:.4g} deg from a pure rotation about world +z; the {space_name} space "
            f"keeps the body level (only yaw; tilt tolerance {YAW_TILT_TOL_DEG} deg): give a yaw (yaw_deg) or use "
            "planner.space: se3")  # fmt: skip


class XYZYawSpace(_SpaceBase):
    """``RealVectorStateSpace(3) + SO2StateSpace``; coords ``x y z yaw`` (yaw in rad)."""

    #: The body stays level: a start or goal attitude must be a pure yaw.
    level_body = True

    fused_edge_cost = staticmethod(_kernels.edge_cost_yaw)

    #: ``(a, b, step_m, step_rad, lo, hi) -> (positions (n, 3), yaws (n,))``: the samples of a
    #: motion that the validity checks, in one numba call (:mod:`planner.sampling.validity`).
    motion_samples = staticmethod(_kernels.motion_samples_yaw)

    def __init__(self, lower, upper, R_body_cam=CAMERA_FORWARD_MOUNT, yaw_weight=0.5):
        lower, upper, b = _bounds(lower, upper)
        space = ob.CompoundStateSpace()
        r3 = ob.RealVectorStateSpace(3)
        r3.setBounds(b)
        space.addSubspace(r3, 1.0)
        space.addSubspace(ob.SO2StateSpace(), float(yaw_weight))
        space.lock()
        super().__init__(lower, upper, np.ascontiguousarray(R_body_cam, dtype=np.float64), space, "xyz_yaw", 4)
        self._keep = (r3,)

    def set_state(self, state, position, R_world_body=None, quaternion_wxyz=None, yaw=None):
        """Write a body pose. ``yaw`` (rad) wins; else the yaw of the given attitude."""
        if yaw is None:
            if R_world_body is None:
                R_world_body = quat_wxyz_to_matrix(quaternion_wxyz)
            R_world_body = np.asarray(R_world_body, dtype=np.float64)
            yaw = math.atan2(R_world_body[1, 0], R_world_body[0, 0])
        p = np.asarray(position, dtype=np.float64).reshape(3)
        r = state[0]
        r[0], r[1], r[2] = float(p[0]), float(p[1]), float(p[2])
        state[1].value = float(_wrap(yaw))
        return state

    def set_coords(self, state, coords):
        """Write coords ``x y z yaw`` into an OMPL state."""
        return self.set_state(state, coords[:3], yaw=float(coords[3]))

    @staticmethod
    def read(state):
        """Coordinates tuple ``(x, y, z, yaw)`` of an OMPL compound state."""
        r = state[0]
        return (r[0], r[1], r[2], state[1].value)

    def body_rotations(self, coords):
        coords = np.atleast_2d(np.asarray(coords, dtype=np.float64))
        return yaw_to_matrix(coords[:, 3], np.eye(3))

    def poses(self, coords):
        """Positions ``(N, 3)`` m and camera rotations ``R_world_cam (N, 3, 3)``."""
        coords = np.atleast_2d(np.asarray(coords, dtype=np.float64))
        return coords[:, :3].copy(), yaw_to_matrix(coords[:, 3], self.R_body_cam)

    def interp_rows(self, a, b, t):
        out = np.empty_like(a)
        out[:, :3] = a[:, :3] + t[:, None] * (b[:, :3] - a[:, :3])
        d = _wrap(b[:, 3] - a[:, 3])
        out[:, 3] = _wrap(a[:, 3] + t * d)
        return out

    def edge_poses(self, a, b, n):
        """Positions ``(n + 1, 3)`` and ``R_world_cam (n + 1, 3, 3)`` at ``t = i / n`` of the
        motion between coords ``a``, ``b`` (``(D,)`` arrays); one numba call."""
        return edge_poses_yaw(a, b, n, self.R_body_cam)

    @staticmethod
    def angle_scalar(a, b):
        """Yaw difference (rad, shortest arc) between two coords tuples."""
        return abs((b[3] - a[3] + math.pi) % (2.0 * math.pi) - math.pi)

    @staticmethod
    def angle_many(ca, cb):
        """Yaw difference (rad, shortest arc) between coords rows ``(E, D)``."""
        return np.abs(_wrap(cb[:, 3] - ca[:, 3]))

    @staticmethod
    def yaw_offset(coords, delta):
        """Coords rows ``(N, 4)`` with the yaw turned by ``delta (N,)`` rad (wrapped)."""
        coords = np.atleast_2d(np.asarray(coords, dtype=np.float64))
        out = coords.copy()
        out[:, 3] = _wrap(coords[:, 3] + np.asarray(delta, dtype=np.float64))
        return out

    def coords_from_pose(self, position, quaternion_wxyz=None, yaw=None):
        if yaw is None:
            R = quat_wxyz_to_matrix(quaternion_wxyz)
            yaw = math.atan2(R[1, 0], R[0, 0])
        return np.concatenate([np.asarray(position, dtype=np.float64).reshape(3), [_wrap(yaw)]])

    def random_coords(self, rng, n):
        p = rng.uniform(self.lower, self.upper, size=(n, 3))
        yaw = rng.uniform(-math.pi, math.pi, size=(n, 1))
        return np.concatenate([p, yaw], axis=1)


class _TableSpace(_SpaceBase):
    """Positions only (``RealVectorStateSpace(3)``, coords ``x y z``); the attitude at a
    position comes from an :class:`planner.sampling.bestview.OrientationTable`."""

    def __init__(self, lower, upper, R_body_cam=CAMERA_FORWARD_MOUNT, table=None, name=""):
        if table is None:
            raise ValueError(f"planner.space: {name!r} needs an orientation table (the information field's best "
                             "orientation at its voxel centers)")
        if table.kind != self.table_kind:
            raise ValueError(f"planner.space: {name!r} needs a {self.table_kind!r} table, got {table.kind!r}")
        lower, upper, b = _bounds(lower, upper)
        space = ob.RealVectorStateSpace(3)
        space.setBounds(b)
        super().__init__(lower, upper, np.ascontiguousarray(R_body_cam, dtype=np.float64), space, name, 3)
        self.table = table
        self._targs = (table.table, table.lower, table.voxel_size, table.shape)

    def set_state(self, state, position, R_world_body=None, quaternion_wxyz=None, yaw=None):
        """Write the position (any given attitude is ignored: the space chooses it)."""
        p = np.asarray(position, dtype=np.float64).reshape(3)
        state[0], state[1], state[2] = float(p[0]), float(p[1]), float(p[2])
        return state

    def set_coords(self, state, coords):
        return self.set_state(state, coords[:3])

    @staticmethod
    def read(state):
        """Coordinates tuple ``(x, y, z)`` of an OMPL ``RealVectorStateSpace(3)`` state."""
        return (state[0], state[1], state[2])

    def interp_rows(self, a, b, t):
        return a + t[:, None] * (b - a)

    def coords_from_pose(self, position, quaternion_wxyz=None, yaw=None):
        """The position (the attitude is the table's there; ``quaternion_wxyz``/``yaw`` are ignored)."""
        return np.asarray(position, dtype=np.float64).reshape(3).copy()

    def random_coords(self, rng, n):
        return rng.uniform(self.lower, self.upper, size=(n, 3))

    def angle_scalar(self, a, b):
        """Rotation (rad) between the attitudes at the two ends (a lower bound of the turn along
        the motion, used to refine its sampling)."""
        return float(self.angle_many(np.asarray(a, float)[None], np.asarray(b, float)[None])[0])


class XYZBestYawSpace(_TableSpace):
    """``xyz_best_yaw``: positions; body yaw = the interpolated best yaw (level body)."""

    table_kind = "best_yaw"
    #: The body stays level: a start or goal attitude must be a pure yaw.
    level_body = True

    def __init__(self, lower, upper, R_body_cam=CAMERA_FORWARD_MOUNT, table=None):
        super().__init__(lower, upper, R_body_cam, table, "xyz_best_yaw")

    def yaw(self, coords):
        """Body yaw ``(N,)`` rad at coords rows ``(N, 3)``."""
        p = np.ascontiguousarray(np.atleast_2d(np.asarray(coords, dtype=np.float64))[:, :3])
        return _kernels.table_yaw(p, *self._targs)

    def body_rotations(self, coords):
        return yaw_to_matrix(self.yaw(coords), np.eye(3))

    def poses(self, coords):
        """Positions ``(N, 3)`` m and camera rotations ``R_world_cam (N, 3, 3)``."""
        coords = np.atleast_2d(np.asarray(coords, dtype=np.float64))
        return coords[:, :3].copy(), yaw_to_matrix(self.yaw(coords), self.R_body_cam)

    def edge_poses(self, a, b, n):
        return edge_poses_table_yaw(np.asarray(a, float), np.asarray(b, float), n, self.R_body_cam, *self._targs)

    def angle_many(self, ca, cb):
        """Shortest-arc difference (rad) of the best yaws at coords rows ``(E, 3)``."""
        return np.abs(_wrap(self.yaw(cb) - self.yaw(ca)))


class XYZBestViewSpace(_TableSpace):
    """``xyz_best_view``: positions; the camera looks along the interpolated best optical axis
    (free-rotating camera; the body turns with it)."""

    table_kind = "best_view"

    def __init__(self, lower, upper, R_body_cam=CAMERA_FORWARD_MOUNT, table=None):
        super().__init__(lower, upper, R_body_cam, table, "xyz_best_view")

    def axes(self, coords):
        """Unit optical axes ``(N, 3)`` at coords rows ``(N, 3)``."""
        p = np.ascontiguousarray(np.atleast_2d(np.asarray(coords, dtype=np.float64))[:, :3])
        return _kernels.table_axis(p, *self._targs)

    def poses(self, coords):
        coords = np.atleast_2d(np.asarray(coords, dtype=np.float64))
        return coords[:, :3].copy(), look_at_rows(self.axes(coords))

    def body_rotations(self, coords):
        return self.poses(coords)[1] @ self.R_body_cam.T

    def edge_poses(self, a, b, n):
        return edge_poses_table_axis(np.asarray(a, float), np.asarray(b, float), n, *self._targs)

    def angle_many(self, ca, cb):
        """Angle (rad) between the optical axes at coords rows ``(E, 3)``."""
        d = np.sum(self.axes(ca) * self.axes(cb), axis=1)
        return np.arccos(np.clip(d, -1.0, 1.0))


def _wrap(a):
    """Angles to ``[-pi, pi)`` (OMPL SO2 convention, up to the endpoint)."""
    return (np.asarray(a, dtype=np.float64) + math.pi) % (2.0 * math.pi) - math.pi


#: Planning spaces by the scenario's ``planner.space`` name.
SPACES = {"se3": SE3Space, "xyz_yaw": XYZYawSpace, "xyz_best_yaw": XYZBestYawSpace, "xyz_best_view": XYZBestViewSpace}


def make_space(name, lower, upper, R_body_cam=CAMERA_FORWARD_MOUNT, table=None):
    """Build the space adapter ``name`` (a key of :data:`SPACES`).

    ``table``: the :class:`planner.sampling.bestview.OrientationTable` of the orientation-optimal spaces
    (``SPACES[name].table_kind`` says which kind; ignored by the others).
    """
    try:
        cls = SPACES[name]
    except KeyError:
        raise ValueError(f"planner.space: unknown space {name!r}; choose from {sorted(SPACES)}") from None
    if cls.table_kind is not None:
        return cls(lower, upper, R_body_cam, table=table)
    return cls(lower, upper, R_body_cam)
