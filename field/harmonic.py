"""Beyond the paper: separable visibility of any accuracy by spherical harmonics.

A zonal visibility ``v(c) = sum_l g_l P_l(c)`` (Legendre polynomials, ``l <= L``) is separable
by the addition theorem::

    v(z . u) = sum_l g_l 4 pi / (2l + 1) sum_m Y_lm(z) Y_lm(u)

so a voxel stores ``sum_i w_i Y_lm(u_i)``: ``(L+1)^2`` numbers per scalar kernel and
``(L+1)^2 x 21`` for the full matrix. ``L = 2`` represents any quadratic exactly
(:meth:`HarmonicVisibility.from_quadratic`); larger ``L`` approaches the true cone. The fits
can be constrained to ``v >= 0`` on the whole sphere (``nonnegative=True``: a sum-of-squares fit
with a Lukacs certificate, :mod:`field.nonnegative`), which makes every stored matrix PSD.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre as npleg

from .nonnegative import LukacsCertificate, check_certificate, fit_nonnegative
from .visibility_models import BASIS_HARMONIC, QuadraticVisibility, check_half_fov

__all__ = ["HarmonicVisibility", "MAX_HARMONIC_DEGREE"]

#: Largest supported degree (memory grows as (L+1)^2; the recurrences are exact far beyond).
MAX_HARMONIC_DEGREE = 20

#: Samples of ``c`` on [-1, 1] used by the least-squares fits (uniform in c = uniform on the sphere).
FIT_SAMPLES = 8001


@dataclass(frozen=True)
class HarmonicVisibility:
    """Zonal visibility as a Legendre series ``v(c) = sum_l g_l P_l(c)``.

    Attributes
    ----------
    legendre : tuple of float
        ``(g_0, ..., g_L)``, dimensionless.
    certificate : LukacsCertificate or None
        Proof that ``v >= 0`` on ``[-1, 1]`` (:mod:`field.nonnegative`; checked against the
        coefficients on construction), or None (a signed model).
    """

    legendre: tuple
    certificate: LukacsCertificate | None = None

    basis_kind = BASIS_HARMONIC

    def __post_init__(self):
        try:
            g = tuple(float(x) for x in self.legendre)
        except (TypeError, ValueError):
            raise ValueError(f"legendre: expected a sequence of numbers, got {self.legendre!r}") from None
        if len(g) == 0:
            raise ValueError("legendre: needs at least one coefficient")
        if len(g) - 1 > MAX_HARMONIC_DEGREE:
            raise ValueError(f"legendre: degree {len(g) - 1} exceeds MAX_HARMONIC_DEGREE={MAX_HARMONIC_DEGREE}")
        if not all(math.isfinite(x) for x in g):
            raise ValueError(f"legendre: coefficients must be finite, got {g}")
        object.__setattr__(self, "legendre", g)
        if self.certificate is not None:
            check_certificate(g, self.certificate)

    # -- constructors -----------------------------------------------------------------------

    @classmethod
    def from_quadratic(cls, quadratic):
        """The exact ``L = 2`` expansion of a :class:`QuadraticVisibility` (with its certificate)."""
        if not isinstance(quadratic, QuadraticVisibility):
            raise ValueError(f"quadratic: expected a QuadraticVisibility, got {type(quadratic).__name__}")
        return cls(tuple(quadratic.legendre), certificate=quadratic.certificate)

    @classmethod
    def fit(cls, target, degree, weight=None, nonnegative=False):
        """Least-squares Legendre fit of ``target(c)`` on ``[-1, 1]``.

        Parameters
        ----------
        target : callable, (S,) float64 -> (S,) float64
        degree : int, 0..MAX_HARMONIC_DEGREE
        weight : callable or None
            Weight ``w(c) >= 0`` of the squared error (None: uniform, i.e. uniform on the sphere).
        nonnegative : bool
            Constrain ``v(c) >= 0`` on [-1, 1] (no landmark ever removes information): the
            least-squares fit over Lukacs' sum-of-squares form, exact (every non-negative
            polynomial of the degree is reachable), with its certificate
            (:func:`field.nonnegative.fit_nonnegative`).
        """
        L = _check_degree(degree)
        c = np.linspace(-1.0, 1.0, FIT_SAMPLES)
        y = np.asarray(target(c), dtype=np.float64)
        w = np.ones_like(c) if weight is None else np.asarray(weight(c), dtype=np.float64)
        if y.shape != c.shape or w.shape != c.shape or not np.isfinite(y).all() or not np.isfinite(w).all():
            raise ValueError("target/weight: must map (S,) cosines to (S,) finite values")
        if np.any(w < 0):
            raise ValueError("weight: must be >= 0")
        sw = np.sqrt(w)
        A = npleg.legvander(c, L)
        if nonnegative:
            g, cert = fit_nonnegative(A * sw[:, None], y * sw, L)
            return cls(tuple(g), certificate=cert)
        g, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
        return cls(tuple(g))

    @classmethod
    def fit_cone(cls, half_fov, degree=6, inside_value=1.0, weight=None, nonnegative=False):
        """Fit to the exact cone: ``inside_value`` for ``c >= cos(half_fov)``, else 0.

        Parameters
        ----------
        half_fov : float, radians in (0, pi)
        degree : int
        inside_value : float > 0
        weight : callable or None, see :meth:`fit`
        nonnegative : bool, see :meth:`fit`
        """
        alpha = check_half_fov(half_fov)
        if weight is None and cls is HarmonicVisibility:  # a pure function of its numbers: fitted once
            return _cone_fit(alpha, _check_degree(degree), float(inside_value), bool(nonnegative))
        ca = math.cos(alpha)
        return cls.fit(lambda c: np.where(c >= ca, float(inside_value), 0.0), degree, weight, nonnegative)

    @classmethod
    def fit_sigmoid(cls, half_fov, degree=6, sharpness=10.0, inside_value=1.0, weight=None, nonnegative=False):
        """Fit to a sigmoid of the angle: ``inside_value / (1 + exp(sharpness (theta - half_fov)))``.

        Parameters
        ----------
        half_fov : float, radians in (0, pi)
        degree : int
        sharpness : float > 0, 1/rad
        """
        alpha = check_half_fov(half_fov)
        if not (math.isfinite(float(sharpness)) and sharpness > 0):
            raise ValueError(f"sharpness: must be > 0 (1/rad), got {sharpness!r}")

        def target(c):
            theta = np.arccos(np.clip(c, -1.0, 1.0))
            return float(inside_value) / (1.0 + np.exp(np.clip(sharpness * (theta - alpha), -700, 700)))

        return cls.fit(target, degree, weight, nonnegative)

    # -- model interface ----------------------------------------------------------------------

    @property
    def degree(self):
        return len(self.legendre) - 1

    @property
    def n_basis(self):
        """Numbers per voxel of a trace kernel: ``(L+1)^2``."""
        return (self.degree + 1) ** 2

    @property
    def power_coefficients(self):
        """``(L+1,) float64``: ``v`` in increasing powers of ``c``."""
        p = npleg.leg2poly(np.array(self.legendre))
        return np.concatenate([p, np.zeros(self.degree + 1 - p.size)])

    def query_params(self):
        """``(L+1,) float64``: ``h_l = g_l 4 pi / (2l + 1)``, contracted with ``Y_lm(z)``."""
        l = np.arange(self.degree + 1)
        return np.array(self.legendre) * 4.0 * np.pi / (2 * l + 1)

    def __call__(self, c):
        """``v(c)``, vectorized over an array of cosines."""
        return npleg.legval(np.asarray(c, dtype=np.float64), np.array(self.legendre))

    @property
    def nonnegative(self):
        """True if the model carries a certificate of ``v >= 0`` on ``[-1, 1]``."""
        return self.certificate is not None

    def to_dict(self):
        out = {"type": "harmonic", "legendre": list(self.legendre)}
        if self.certificate is not None:
            out["certificate"] = self.certificate.to_dict()
        return out

    @classmethod
    def from_dict(cls, data):
        """From :meth:`to_dict` without ``type``; a record without ``certificate`` (older files, or
        a signed model) gives a model without one."""
        unknown = set(data) - {"legendre", "certificate"}
        if unknown or "legendre" not in data:
            raise ValueError(f"visibility: a harmonic model has 'legendre' and optionally 'certificate', got keys "
                             f"{sorted(map(str, data))[:6]}")  # fmt: skip
        cert = data.get("certificate")
        return cls(tuple(data["legendre"]), certificate=None if cert is None else LukacsCertificate.from_dict(cert))


def _check_degree(degree):
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)):
        raise ValueError(f"degree: must be an integer in [0, {MAX_HARMONIC_DEGREE}], got {degree!r}")
    if not 0 <= int(degree) <= MAX_HARMONIC_DEGREE:
        raise ValueError(f"degree: must be in [0, {MAX_HARMONIC_DEGREE}], got {degree!r}")
    return int(degree)


@functools.lru_cache(maxsize=64)
def _cone_fit(alpha, degree, inside_value, nonnegative):
    """:meth:`HarmonicVisibility.fit_cone` with uniform weight (models are immutable: shared)."""
    ca = math.cos(alpha)
    return HarmonicVisibility.fit(lambda c: np.where(c >= ca, inside_value, 0.0), degree, None, nonnegative)
