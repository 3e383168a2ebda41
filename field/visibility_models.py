"""The visibility models of the paper and the exact camera models (their registry: :mod:`field.visibility`).

Smooth, separable models (used by the field and, for comparison, by the point cloud):

- :class:`QuadraticVisibility`: the paper's ``v(c) = a2 c^2 + a1 c + a0`` in the cosine ``c``
  between the optical axis and the bearing to a landmark (eq. 13); optionally fitted under
  ``v >= 0`` on the whole sphere, with a Lukacs certificate (:mod:`field.nonnegative`).

Exact models (point cloud only: they are not separable):

- :class:`ConeVisibility`: a landmark is visible if it lies inside a cone of half-angle
  ``half_fov`` around the optical axis and within ``[min_range, max_range]`` (distance, m).
- :class:`PinholeCamera`: a landmark is visible if it projects inside the image rectangle
  with positive depth, and lies within ``[min_range, max_range]`` (distance, m).

Range is measured as the Euclidean distance between the camera center and the landmark for
every model, because that is the only range a position-only field can encode.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre as npleg

from ._k_bases import BASIS_HARMONIC, BASIS_QUADRATIC  # the kernels' basis codes, one definition
from .limits import MAX_HALF_FOV, MAX_HALF_FOV_DEG, MIN_HALF_FOV, MIN_HALF_FOV_DEG
from .nonnegative import LukacsCertificate, check_certificate, fit_nonnegative
from .validation import optional_range

__all__ = [
    "QuadraticVisibility",
    "ConeVisibility",
    "PinholeCamera",
    "BASIS_QUADRATIC",
    "BASIS_HARMONIC",
    "check_half_fov",
]



def check_half_fov(half_fov, name="half_fov"):
    """``float(half_fov)`` (rad) within ``[MIN_HALF_FOV, MAX_HALF_FOV]`` (:mod:`field.limits`), the
    range where the quadratic visibility fit is well conditioned, else ``ValueError``."""
    try:
        value = float(half_fov)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number in (0, pi) radians, got {half_fov!r}") from None
    if not (0.0 < value < math.pi):
        raise ValueError(f"{name}: must be in (0, pi) radians, got {half_fov!r}")
    if not MIN_HALF_FOV <= value <= MAX_HALF_FOV:
        raise ValueError(f"{name}: must be in [{MIN_HALF_FOV:.6g}, {MAX_HALF_FOV:.6g}] rad ({MIN_HALF_FOV_DEG} to "
                         f"{MAX_HALF_FOV_DEG} deg; the quadratic visibility fit is ill-conditioned outside), "
                         f"got {half_fov!r}")
    return value


@dataclass(frozen=True)
class QuadraticVisibility:
    """The paper's quadratic visibility ``v(c) = a2 c^2 + a1 c + a0``.

    Attributes
    ----------
    a2, a1, a0 : float
        Coefficients, dimensionless. ``c`` is the cosine of the angle between the optical
        axis and the world bearing to the landmark.
    certificate : LukacsCertificate or None
        Proof that ``v >= 0`` on ``[-1, 1]`` (:mod:`field.nonnegative`; checked against the
        coefficients on construction), or None (a signed model, possibly negative behind the camera).
    """

    a2: float
    a1: float
    a0: float
    certificate: LukacsCertificate | None = None

    basis_kind = BASIS_QUADRATIC  # class constant: which kernel basis represents this model
    degree = 2

    def __post_init__(self):
        for name in ("a2", "a1", "a0"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(float(value)):
                raise ValueError(f"{name}: must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.certificate is not None:
            check_certificate(self.legendre, self.certificate)

    @classmethod
    def from_fov(cls, half_fov, boundary_value=0.9, boundary_to_center_ratio=0.9, nonnegative=False):
        """The unique quadratic with ``v(-1) = 0``, ``v(cos half_fov) = b``, ``v(1) = b / r``, or
        with ``nonnegative`` the quadratic non-negative on ``[-1, 1]`` closest to those three
        values in least squares (the same quadratic when it is already non-negative, to the fit's
        tolerance), with its certificate.

        Parameters
        ----------
        half_fov : float, radians in (0, pi)
            Half the field of view (the cone's half-angle).
        boundary_value : float > 0
            ``b``: value at the FoV boundary.
        boundary_to_center_ratio : float in (0, 1]
            ``r = v(boundary) / v(center)``; ``r = b`` makes the center value 1.
        nonnegative : bool
            Fit under ``v >= 0`` on the whole sphere (:func:`field.nonnegative.fit_nonnegative`).
        """
        alpha = check_half_fov(half_fov)
        b = _finite("boundary_value", boundary_value)
        r = _finite("boundary_to_center_ratio", boundary_to_center_ratio)
        if b <= 0.0:
            raise ValueError(f"boundary_value: must be > 0, got {boundary_value!r}")
        if not (0.0 < r <= 1.0):
            raise ValueError(
                f"boundary_to_center_ratio: must be in (0, 1] (visibility peaks on the optical axis), "
                f"got {boundary_to_center_ratio!r}"
            )
        c = math.cos(alpha)
        A = np.array([[1.0, -1.0, 1.0], [c * c, c, 1.0], [1.0, 1.0, 1.0]])
        rhs = np.array([0.0, b, b / r])
        if nonnegative:
            return cls(*_nonnegative_quadratic(c, b, r))
        a2, a1, a0 = np.linalg.solve(A, rhs)
        return cls(a2=float(a2), a1=float(a1), a0=float(a0))

    @property
    def nonnegative(self):
        """True if the model carries a certificate of ``v >= 0`` on ``[-1, 1]``."""
        return self.certificate is not None

    @property
    def legendre(self):
        """``(3,) float64``: ``v`` as a Legendre series (the basis of its certificate)."""
        g = npleg.poly2leg(self.power_coefficients)
        return np.concatenate([g, np.zeros(3 - g.size)])

    @property
    def coefficients(self):
        """``(a2, a1, a0)``."""
        return (self.a2, self.a1, self.a0)

    @property
    def power_coefficients(self):
        """``(3,) float64``: coefficients of ``v`` in increasing powers of ``c``: ``a0, a1, a2``."""
        return np.array([self.a0, self.a1, self.a2])

    def query_params(self):
        """``(3,) float64`` parameters the quadratic query kernel contracts with: ``a0, a1, a2``."""
        return self.power_coefficients

    @property
    def n_basis(self):
        """Numbers per voxel of a trace kernel (10)."""
        return 10

    def __call__(self, c):
        """``v(c)``, vectorized over an array of cosines ``c`` (any shape)."""
        c = np.asarray(c, dtype=np.float64)
        return (self.a2 * c + self.a1) * c + self.a0

    def to_dict(self):
        out = {"type": "quadratic", "a2": self.a2, "a1": self.a1, "a0": self.a0}
        if self.certificate is not None:
            out["certificate"] = self.certificate.to_dict()
        return out

    @classmethod
    def from_dict(cls, data):
        """From :meth:`to_dict` without ``type``; a record without ``certificate`` (older files, or
        a signed model) gives a model without one."""
        data = dict(data)
        cert = data.pop("certificate", None)
        return cls(**data, certificate=None if cert is None else LukacsCertificate.from_dict(cert))


@functools.lru_cache(maxsize=64)
def _nonnegative_quadratic(c, b, r):
    """``(a2, a1, a0, certificate)``: the non-negative least-squares fit of ``v(-1) = 0``,
    ``v(c) = b``, ``v(1) = b / r`` (a pure function of its numbers: fitted once)."""
    g, cert = fit_nonnegative(npleg.legvander(np.array([-1.0, c, 1.0]), 2), np.array([0.0, b, b / r]), 2)
    a0, a1, a2 = np.concatenate([npleg.leg2poly(g), np.zeros(3)])[:3]
    return float(a2), float(a1), float(a0), cert


def _finite(name, value):
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a finite number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    return out


@dataclass(frozen=True)
class ConeVisibility:
    """Exact cone field of view with a distance range.

    Attributes
    ----------
    half_fov : float, radians in (0, pi)
    min_range : float, m (>= 0)
    max_range : float or None, m (None: unlimited)
    """

    half_fov: float
    min_range: float = 0.0
    max_range: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "half_fov", check_half_fov(self.half_fov))
        lo, hi = optional_range(self.min_range, self.max_range)
        object.__setattr__(self, "min_range", lo)
        object.__setattr__(self, "max_range", None if math.isinf(hi) else hi)

    def to_dict(self):
        return {"type": "cone", "half_fov": self.half_fov, "min_range": self.min_range, "max_range": self.max_range}


@dataclass(frozen=True)
class PinholeCamera:
    """Exact pinhole image rectangle with a distance range.

    A landmark at camera coordinates ``(x, y, z)`` is visible if ``z > 0``,
    ``0 <= fx x / z + cx < width``, ``0 <= fy y / z + cy < height`` and its distance lies in
    ``[min_range, max_range]``.

    Attributes
    ----------
    fx, fy : float, px (> 0)
    cx, cy : float, px
    width, height : int, px (> 0)
    min_range : float, m
    max_range : float or None, m
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    min_range: float = 0.0
    max_range: float | None = None

    def __post_init__(self):
        for name in ("fx", "fy"):
            v = _finite(name, getattr(self, name))
            if v <= 0:
                raise ValueError(f"{name}: must be > 0 px, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        for name in ("cx", "cy"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
                raise ValueError(f"{name}: must be a positive integer (px), got {v!r}")
            object.__setattr__(self, name, int(v))
        lo, hi = optional_range(self.min_range, self.max_range)
        object.__setattr__(self, "min_range", lo)
        object.__setattr__(self, "max_range", None if math.isinf(hi) else hi)

    @property
    def half_fov(self):
        """Half-angle (rad) of the smallest cone around the optical axis containing the image."""
        corners = np.array([[0, 0], [self.width, 0], [0, self.height], [self.width, self.height]], float)
        x = (corners[:, 0] - self.cx) / self.fx
        y = (corners[:, 1] - self.cy) / self.fy
        return float(np.max(np.arctan(np.hypot(x, y))))

    @property
    def focal_length(self):
        """Mean focal length (px), to turn pixel noise into bearing noise: ``sigma = s_px / f``."""
        return 0.5 * (self.fx + self.fy)

    def to_dict(self):
        return {
            "type": "pinhole",
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "min_range": self.min_range,
            "max_range": self.max_range,
        }
