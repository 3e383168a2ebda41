"""The similarity that puts a reconstruction in the world frame, from known camera centres.

:func:`umeyama` (the least-squares similarity of point pairs) and :func:`align_to_centers` (the
fit refitted without misregistered images), shared by the reconstruction
(:mod:`scenes.reconstruction`) and ``landmarks.align`` (:func:`scenes.colmap.align_model`).
numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ReconstructionError", "Alignment", "umeyama", "align_to_centers", "ALIGN_OUTLIER_FACTOR",
           "ALIGN_OUTLIER_MIN"]

#: Alignment: an image whose camera-centre residual exceeds this factor times the median residual
#: (and ALIGN_OUTLIER_MIN m) is left out of the refit (a misregistered image).
ALIGN_OUTLIER_FACTOR = 5.0
ALIGN_OUTLIER_MIN = 0.05


class ReconstructionError(ValueError):
    """A reconstruction that cannot be made or used; ``key`` names the input at fault."""

    def __init__(self, key, message):
        self.key = key
        super().__init__(f"{key}: {message}")


@dataclass(frozen=True)
class Alignment:
    """The similarity ``x_world = R (scale x_model) + translation`` and its residuals.

    ``residuals`` (K,) m: the distance of each aligned model camera centre to its known centre;
    ``inliers`` (K,) bool: the images the similarity was fitted to.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    residuals: np.ndarray
    inliers: np.ndarray

    @property
    def transform(self):
        """(4, 4) ``[[R, t], [0, 0, 0, 1]]``: ``landmarks.transform`` (after ``landmarks.scale``)."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.translation
        return T

    def apply(self, points):
        """(M, 3) world points of (M, 3) model points."""
        return (self.scale * np.asarray(points, dtype=np.float64)) @ self.rotation.T + self.translation

    def summary(self):
        r = self.residuals[self.inliers]
        return {"landmarks.scale": float(self.scale), "landmarks.transform": np.round(self.transform, 12).tolist(),
                "n_images": int(len(self.residuals)), "n_inliers": int(self.inliers.sum()),
                "residual_rms_m": float(np.sqrt(np.mean(r**2))), "residual_median_m": float(np.median(r)),
                "residual_max_m": float(np.max(r)), "residual_max_all_m": float(np.max(self.residuals)),
                "outlier_images": np.flatnonzero(~self.inliers).tolist()}  # fmt: skip


def umeyama(src, dst):
    """Least-squares similarity ``dst ~ s R src + t`` (Umeyama 1991) of (K, 3) point pairs, K >= 3.

    Returns ``(s, R (3, 3), t (3,))``; ``ReconstructionError`` (key ``model``) when the points are
    degenerate (fewer than 3, or all on a line).
    """
    a = np.asarray(src, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(dst, dtype=np.float64).reshape(-1, 3)
    if len(a) != len(b) or len(a) < 3:
        raise ReconstructionError("model", f"an alignment needs >= 3 registered images with known centres, got {len(a)}")
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    A, B = a - ma, b - mb
    var_a = float(np.mean(np.sum(A**2, axis=1)))
    U, S, Vt = np.linalg.svd(B.T @ A / len(a))
    if var_a <= 0 or S[1] <= 1e-12 * max(S[0], 1e-300):
        raise ReconstructionError("model", "the registered camera centres are degenerate (coincident or collinear)")
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / var_a)
    return s, R, mb - s * R @ ma


def align_to_centers(model_centers, true_centers, outlier_factor=ALIGN_OUTLIER_FACTOR, rounds=3):
    """:class:`Alignment` of model camera centres (K, 3) to their known world centres (K, 3).

    Umeyama's fit, refitted without the images whose residual exceeds ``outlier_factor`` times
    the median residual (and ``ALIGN_OUTLIER_MIN`` m), up to ``rounds`` times: one misregistered
    image must not tilt the whole map. ``Alignment.inliers`` marks the images of the final fit;
    ``residuals`` are those of every image.
    """
    a = np.asarray(model_centers, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(true_centers, dtype=np.float64).reshape(-1, 3)
    inl = np.ones(len(a), dtype=bool)
    for _ in range(max(1, rounds)):
        s, R, t = umeyama(a[inl], b[inl])
        res = np.linalg.norm((s * a) @ R.T + t - b, axis=1)
        new = res <= max(outlier_factor * float(np.median(res[inl])), ALIGN_OUTLIER_MIN)
        if new.sum() < 3 or np.array_equal(new, inl):
            break
        inl = new
    return Alignment(scale=s, rotation=R, translation=t, residuals=res, inliers=inl)
