"""Polynomials that are non-negative on ``[-1, 1]`` by construction, with their certificate.

The field's visibility models are polynomials ``v(c)`` in the cosine ``c`` between the optical
axis and the bearing to a landmark. If ``v >= 0`` on the whole sphere (``c`` in ``[-1, 1]``),
every stored matrix is a non-negative combination of PSD terms, hence PSD, and every metric
(``logdet``, ``min_eig``, the position marginal) is meaningful from the field.

Lukacs' theorem: a polynomial of degree ``d`` is non-negative on ``[-1, 1]`` iff

- ``d = 2m``:     ``v = b_m^T Q1 b_m + (1 - c^2) b_{m-1}^T Q2 b_{m-1}``,
- ``d = 2m + 1``: ``v = (1 + c) b_m^T Q1 b_m + (1 - c) b_m^T Q2 b_m``,

with Gram matrices ``Q1, Q2`` PSD, where ``b_k(c) = (q_0(c), ..., q_k(c))`` holds the
orthonormal Legendre polynomials ``q_j = sqrt((2j + 1) / 2) P_j`` (a well-conditioned basis).
A :class:`LukacsCertificate` stores factors ``F1, F2`` with ``Q = F F^T`` (PSD by
construction); :func:`check_certificate` verifies that they reconstruct a model's coefficients.

:func:`fit_nonnegative` solves the weighted least-squares fit over this cone, a small convex
problem (a semidefinite program in ``Q1, Q2``), by a primal log-barrier method: Newton steps on
``f(Q) - mu (logdet Q1 + logdet Q2)`` for a decreasing ``mu``. The iterates stay strictly inside
the cone (the line search keeps a Cholesky factor), so the answer is certified at every step,
never clamped. numpy only.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre as npleg

from .threads import blas_single_threaded
from .tolerances import (
    SOS_BARRIER_MU_FACTOR,
    SOS_BARRIER_MU_FINAL,
    SOS_BARRIER_MU_START,
    SOS_CERTIFICATE_RTOL,
    SOS_MAX_NEWTON_STEPS,
    SOS_NEWTON_DECREMENT_TOL,
)

__all__ = ["LukacsCertificate", "check_certificate", "fit_nonnegative", "gram_sizes", "interval_minimum"]


def gram_sizes(degree):
    """``(n1, n2)``: sizes of the two Gram matrices of Lukacs' form for a polynomial of ``degree``."""
    d = int(degree)
    if d < 0:
        raise ValueError(f"degree: must be >= 0, got {degree!r}")
    if d % 2 == 0:
        return d // 2 + 1, d // 2
    return (d + 1) // 2, (d + 1) // 2


@functools.lru_cache(maxsize=64)
def _gram_tensors(degree):
    """``(T1, T2)``, ``(d+1, n, n)`` each: Legendre coefficients of ``w(c) q_i(c) q_j(c)`` for the
    two weights of Lukacs' form (``1`` and ``1 - c^2``, or ``1 + c`` and ``1 - c``), so that the
    polynomial of Gram matrices ``Q1, Q2`` is ``einsum("kij,ij->k", T1, Q1) + (same for T2)``."""
    d = int(degree)
    n1, n2 = gram_sizes(d)
    if d % 2 == 0:
        weights = (np.array([1.0]), npleg.poly2leg([1.0, 0.0, -1.0]))
    else:
        weights = (npleg.poly2leg([1.0, 1.0]), npleg.poly2leg([1.0, -1.0]))
    out = []
    for n, w in zip((n1, n2), weights):
        T = np.zeros((d + 1, n, n))
        for i in range(n):
            for j in range(i, n):
                qi = np.zeros(i + 1)
                qi[i] = math.sqrt((2 * i + 1) / 2.0)
                qj = np.zeros(j + 1)
                qj[j] = math.sqrt((2 * j + 1) / 2.0)
                p = npleg.legmul(npleg.legmul(qi, qj), w)
                T[: p.size, i, j] = p[: d + 1]
                T[: p.size, j, i] = p[: d + 1]
        T.setflags(write=False)
        out.append(T)
    return tuple(out)


@dataclass(frozen=True)
class LukacsCertificate:
    """The certificate that a polynomial of ``degree`` is non-negative on ``[-1, 1]`` (Lukacs).

    Attributes
    ----------
    degree : int
        Degree ``d`` of the certified polynomial.
    factors : tuple of two tuples of tuples of float
        ``F1`` ``(n1, n1)`` and ``F2`` ``(n2, n2)`` (:func:`gram_sizes`), rows of floats: the Gram
        matrices are ``Q = F F^T`` (PSD whatever the entries), in the orthonormal Legendre basis.
    """

    degree: int
    factors: tuple

    def __post_init__(self):
        d = self.degree
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 0:
            raise ValueError(f"certificate.degree: must be an integer >= 0, got {d!r}")
        object.__setattr__(self, "degree", int(d))
        sizes = gram_sizes(d)
        try:
            mats = [np.array(f, dtype=np.float64).reshape(-1) for f in self.factors]
        except (TypeError, ValueError):
            raise ValueError(f"certificate.factors: expected two matrices of numbers, got {self.factors!r:.80}") from None
        if len(mats) != 2:
            raise ValueError(f"certificate.factors: expected two matrices (F1, F2), got {len(mats)}")
        out = []
        for k, (m, n) in enumerate(zip(mats, sizes)):
            if m.size != n * n:
                raise ValueError(f"certificate.factors[{k}]: a degree-{d} certificate needs a {n}x{n} matrix, "
                                 f"got {m.size} numbers")  # fmt: skip
            if not np.isfinite(m).all():
                raise ValueError(f"certificate.factors[{k}]: entries must be finite")
            out.append(tuple(tuple(float(x) for x in row) for row in m.reshape(n, n)))
        object.__setattr__(self, "factors", tuple(out))

    def grams(self):
        """``(Q1, Q2)``: the Gram matrices ``F F^T`` ((n1, n1), (n2, n2) float64), PSD."""
        out = []
        for f, n in zip(self.factors, gram_sizes(self.degree)):
            F = np.array(f, dtype=np.float64).reshape(n, n)
            out.append(F @ F.T)
        return tuple(out)

    def legendre(self):
        """``(d+1,) float64``: Legendre coefficients of the certified polynomial."""
        T1, T2 = _gram_tensors(self.degree)
        Q1, Q2 = self.grams()
        return np.einsum("kij,ij->k", T1, Q1) + np.einsum("kij,ij->k", T2, Q2)

    def to_dict(self):
        return {"degree": self.degree, "factors": [[list(row) for row in f] for f in self.factors]}

    @classmethod
    def from_dict(cls, data):
        if not isinstance(data, dict) or set(data) != {"degree", "factors"}:
            raise ValueError(f"certificate: expected a mapping with 'degree' and 'factors', got {str(data)[:80]!r}")
        return cls(data["degree"], tuple(data["factors"]))


def check_certificate(legendre, certificate, rtol=SOS_CERTIFICATE_RTOL):
    """Check that ``certificate`` proves the Legendre series ``legendre`` non-negative on ``[-1, 1]``.

    The Gram matrices are ``F F^T``, PSD whatever the factors; what is checked is that they
    reconstruct the coefficients: ``|g - g_cert| <= rtol * max(1, |g|_inf)`` entrywise.

    Returns
    -------
    float: the largest coefficient deviation. Raises ValueError naming the mismatch.
    """
    if not isinstance(certificate, LukacsCertificate):
        raise ValueError(f"certificate: expected a LukacsCertificate, got {type(certificate).__name__}")
    g = np.asarray(legendre, dtype=np.float64).ravel()
    if certificate.degree != g.size - 1:
        raise ValueError(f"certificate.degree: the model has degree {g.size - 1}, the certificate {certificate.degree}")
    dev = float(np.max(np.abs(certificate.legendre() - g)))
    scale = max(1.0, float(np.max(np.abs(g))))
    if not dev <= rtol * scale:
        raise ValueError(f"certificate: does not reconstruct the model's coefficients (deviation {dev:.3g} > "
                         f"{rtol:g} x {scale:.3g})")  # fmt: skip
    return dev


def interval_minimum(legendre):
    """Exact minimum of a Legendre series on ``[-1, 1]`` (over the end points and the real roots
    of its derivative), ``float``; a check independent of any certificate."""
    g = np.asarray(legendre, dtype=np.float64).ravel()
    cand = [-1.0, 1.0]
    if g.size > 2:
        roots = npleg.legroots(npleg.legder(g))
        cand += [float(r.real) for r in np.atleast_1d(roots) if abs(r.imag) < 1e-9 and -1.0 <= r.real <= 1.0]
    return float(np.min(npleg.legval(np.array(cand), g)))


def _svec_basis(n):
    """``P`` ``(n*n, n(n+1)/2)``: ``vec(Q) = P x`` for the upper-triangle entries ``x`` of a symmetric ``Q``."""
    idx = [(i, j) for i in range(n) for j in range(i, n)]
    P = np.zeros((n * n, len(idx)))
    for k, (i, j) in enumerate(idx):
        P[i * n + j, k] = 1.0
        P[j * n + i, k] = 1.0
    return P


def fit_nonnegative(A, b, degree):
    """Least squares ``min |A g - b|^2`` over Legendre series ``g`` of ``degree`` non-negative on ``[-1, 1]``.

    Parameters
    ----------
    A : (S, d+1) float64
        Rows: the (weighted) Legendre polynomials ``P_0..P_d`` at the samples.
    b : (S,) float64
        The (weighted) targets.
    degree : int

    Returns
    -------
    g : (d+1,) float64, the Legendre coefficients the certificate reconstructs exactly (to rounding);
    certificate : LukacsCertificate
    """
    with blas_single_threaded():  # small dense solves: BLAS threads only contend (field.threads)
        return _fit_nonnegative(A, b, degree)


def _fit_nonnegative(A, b, degree):
    d = int(degree)
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    scale = float(b @ b)
    n_sizes = gram_sizes(d)
    if not scale > 0.0:  # the zero target: the zero polynomial, certified by zero factors
        cert = LukacsCertificate(d, tuple(np.zeros((n, n)) for n in n_sizes))
        return cert.legendre(), cert
    gstar, *_ = np.linalg.lstsq(A, b, rcond=None)
    G = (A.T @ A) / scale  # f(g) = (g - g*)^T G (g - g*) is the excess residual, relative to |b|^2
    blocks = [(n, _svec_basis(n), T) for n, T in zip(n_sizes, _gram_tensors(d)) if n > 0]
    M = np.concatenate([T.reshape(d + 1, -1) @ P for _, P, T in blocks], axis=1)
    offs = np.cumsum([0] + [P.shape[1] for _, P, _ in blocks])
    MG = M.T @ G
    Hf = 2.0 * MG @ M

    def mats(x):
        return [(P @ x[offs[k]:offs[k + 1]]).reshape(n, n) for k, (n, P, _) in enumerate(blocks)]

    def fval(x):
        r = M @ x - gstar
        return float(r @ G @ r)

    def barrier(x, mu):
        """The barrier objective, ``inf`` outside the interior of the cone."""
        s = fval(x)
        for Q in mats(x):
            try:
                Lc = np.linalg.cholesky(Q)
            except np.linalg.LinAlgError:
                return math.inf
            s -= 2.0 * mu * float(np.log(np.diag(Lc)).sum())
        return s

    # start inside the cone, at a scaled identity of the size of the target's values
    x = np.concatenate([0.5 * (P.T @ np.eye(n).ravel()) for n, P, _ in blocks])
    level = math.sqrt(scale / max(A.shape[0], 1))
    x *= max(level, 1e-300) / float((M @ x)[0])  # (M x)[0]: the mean of the polynomial, > 0
    mu = SOS_BARRIER_MU_START
    steps = 0
    while mu >= SOS_BARRIER_MU_FINAL and steps < SOS_MAX_NEWTON_STEPS:
        for _ in range(SOS_MAX_NEWTON_STEPS):
            steps += 1
            grad = 2.0 * MG @ (M @ x - gstar)
            H = Hf.copy()
            for k, ((_n, P, _), Q) in enumerate(zip(blocks, mats(x))):
                Qi = np.linalg.inv(Q)
                sl = slice(offs[k], offs[k + 1])
                grad[sl] -= mu * (P.T @ Qi.ravel())
                H[sl, sl] += mu * (P.T @ np.kron(Qi, Qi) @ P)
            try:
                dx = -np.linalg.solve(H, grad)
            except np.linalg.LinAlgError:
                dx = -np.linalg.lstsq(H, grad, rcond=None)[0]
            decrement = float(-grad @ dx)
            if not decrement > SOS_NEWTON_DECREMENT_TOL:
                break
            phi0, t = barrier(x, mu), 1.0
            while barrier(x + t * dx, mu) > phi0 - 0.25 * t * decrement and t > 1e-12:
                t *= 0.5
            if t <= 1e-12:
                break
            x = x + t * dx
            if steps >= SOS_MAX_NEWTON_STEPS:
                break
        mu *= SOS_BARRIER_MU_FACTOR
    grams = iter(mats(x))
    factors = [_psd_factor(next(grams)) if n > 0 else np.zeros((0, 0)) for n in n_sizes]
    cert = LukacsCertificate(d, tuple(factors))
    return cert.legendre(), cert


def _psd_factor(Q):
    """``F`` with ``F F^T = Q`` for a symmetric PSD ``Q`` (Cholesky; eigenvalues floored at 0 if
    rounding made the matrix indefinite: the certificate then proves a rounding-close polynomial,
    and the model takes that polynomial's coefficients)."""
    Q = 0.5 * (Q + Q.T)
    try:
        return np.linalg.cholesky(Q)
    except np.linalg.LinAlgError:
        e, U = np.linalg.eigh(Q)
        return U * np.sqrt(np.maximum(e, 0.0))
