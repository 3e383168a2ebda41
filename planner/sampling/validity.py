"""State and motion validity: collision (scenes' checker), bounds, and optionally a minimum
information (the reference's "joint checker" mode).

The numpy core (:class:`Validity`) is batched; the OMPL wrappers call it with one state (state
validity) or with all the samples of one motion at once (:class:`BatchedMotionValidator`,
which replaces OMPL's per-state ``DiscreteMotionValidator``).
"""

from __future__ import annotations

import numpy as np
import ompl.base as ob

__all__ = ["Validity", "BatchedMotionValidator"]


class Validity:
    """Batched validity of coords rows.

    Parameters
    ----------
    space : planner.sampling.spaces adapter
    valid_fn : callable ``(positions (N, 3) m, R_world_body (N, 3, 3)) -> (N,) bool`` or None
        The collision checker (e.g. ``world.collision.is_valid_many``); None = free space.
        With a ``needs_rotations = False`` attribute it is called with ``None`` rotations.
    step_m, step_rad : float
        Motion sampling resolution (m, rad).
    metric_fn : callable ``(positions, R_world_cam) -> (N,)`` or None
        Needed when ``min_information`` is set.
    min_information : float or None
        A state whose metric is below this is invalid.
    fast : bool
        Motions by the space's ``motion_samples`` kernel where it has one (the same answers);
        False: the general numpy path always (the throughput benchmark's reference).
    """

    def __init__(self, space, valid_fn, step_m, step_rad, metric_fn=None, min_information=None, fast=True):
        if min_information is not None and metric_fn is None:
            raise ValueError("planner.min_information: needs an information backend")
        self.space = space
        self.valid_fn = valid_fn
        self._needs_rotations = bool(getattr(valid_fn, "needs_rotations", True))
        self.step_m = float(step_m)
        self.step_rad = float(step_rad)
        self.metric_fn = metric_fn
        self.min_information = None if min_information is None else float(min_information)
        self.state_checks = 0
        self.motion_checks = 0
        # one numba call for a motion's samples where the space has one (xyz_yaw), the bounds
        # test included; the information floor takes the general path
        kernel = getattr(space, "motion_samples", None)
        self._samples = kernel if fast and kernel is not None and self.min_information is None else None
        self._lo = np.asarray(space.lower, dtype=np.float64) - 1e-9
        self._hi = np.asarray(space.upper, dtype=np.float64) + 1e-9

    @property
    def attitude_matters(self):
        """Whether validity depends on the attitude (False for a sphere robot's checker, or
        without a checker)."""
        return self.valid_fn is not None and self._needs_rotations

    def valid_coords(self, coords):
        """``(N,) bool`` for coords rows ``(N, D)``."""
        coords = np.atleast_2d(np.asarray(coords, dtype=np.float64))
        p = coords[:, :3]
        ok = np.all((p >= self.space.lower - 1e-9) & (p <= self.space.upper + 1e-9), axis=1)
        ok &= np.all(np.isfinite(coords), axis=1)
        if self.valid_fn is not None and ok.any():
            idx = np.flatnonzero(ok)
            Rb = self.space.body_rotations(coords[idx]) if self._needs_rotations else None
            ok[idx] = np.asarray(self.valid_fn(np.ascontiguousarray(p[idx]), Rb), dtype=bool)
        if self.min_information is not None and ok.any():
            idx = np.flatnonzero(ok)
            pos, Rc = self.space.poses(coords[idx])
            m = np.asarray(self.metric_fn(pos, Rc), dtype=np.float64)
            ok[idx] = np.nan_to_num(m, nan=-np.inf) >= self.min_information
        return ok

    def state_valid(self, k):
        """Validity (bool) of one coords tuple."""
        self.state_checks += 1
        return bool(self.valid_coords(np.asarray(k, dtype=np.float64)[None])[0])

    def motion_valid(self, ka, kb):
        """Validity of the motion between coords tuples: samples ``t = i / n, i = 1..n``.

        With the space's ``motion_samples`` kernel (``xyz_yaw``) the samples and the bounds
        test are one numba call and the checker gets the positions directly; the same samples
        and the same answer as :meth:`motion_valid_general` (tested).
        """
        if self._samples is None:
            return self.motion_valid_general(ka, kb)
        self.motion_checks += 1
        P, Y = self._samples(ka, kb, self.step_m, self.step_rad, self._lo, self._hi)
        if len(P) == 0:
            return False
        if self.valid_fn is None:
            return True
        Rb = self.space.body_rotations(np.column_stack([P, Y])) if self._needs_rotations else None
        return bool(np.asarray(self.valid_fn(P, Rb), dtype=bool).all())

    def motion_valid_general(self, ka, kb):
        """:meth:`motion_valid` by the general (numpy) path of every space."""
        self.motion_checks += 1
        a = np.asarray(ka, dtype=np.float64)[None]
        b = np.asarray(kb, dtype=np.float64)[None]
        n = int(self.space.segment_counts(a, b, self.step_m, self.step_rad)[0])
        t = np.arange(1, n + 1, dtype=np.float64) / n
        coords = self.space.interp_rows(np.repeat(a, n, 0), np.repeat(b, n, 0), t)
        return bool(self.valid_coords(coords).all())

    def motions_valid(self, ca, cb):
        """``(E,) bool``: validity of many motions, one batched checker call."""
        ca = np.atleast_2d(np.asarray(ca, dtype=np.float64))
        cb = np.atleast_2d(np.asarray(cb, dtype=np.float64))
        if len(ca) == 0:
            return np.zeros(0, dtype=bool)
        counts = self.space.segment_counts(ca, cb, self.step_m, self.step_rad)
        coords, _ = self.space.interpolate_many(ca, cb, counts)
        ok = self.valid_coords(coords)
        start = np.cumsum(counts + 1) - (counts + 1)
        return np.logical_and.reduceat(ok, start)


class BatchedMotionValidator(ob.MotionValidator):
    """OMPL motion validator checking all samples of a motion in one batched call.

    Only the two-argument ``checkMotion(s1, s2)`` is overridden; the planners this project
    uses (RRT*, Informed RRT*, BIT*, RRTConnect, PRM*) call only that one.
    """

    def __init__(self, si, validity, read):
        super().__init__(si)
        self.validity = validity
        self.read = read

    def checkMotion(self, s1, s2):  # noqa: N802 (OMPL name)
        return self.validity.motion_valid(self.read(s1), self.read(s2))
