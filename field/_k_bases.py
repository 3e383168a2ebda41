"""numba kernels of the field: the quadratic and spherical-harmonic bases and their query coefficients."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Basis of the quadratic kernel: monomials ``1, u_x, u_y, u_z, u_x^2, u_x u_y, u_x u_z,
#: u_y^2, u_y u_z, u_z^2`` of the world bearing ``u`` (10 numbers).
BASIS_QUADRATIC = 0
#: Basis of the harmonic kernel: real spherical harmonics ``Y_lm(u)``, ``l <= L``.
BASIS_HARMONIC = 1

# ----------------------------------------------------------------------------------------------
# Bases and query coefficients
# ----------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def quadratic_basis(ux, uy, uz, out):
    out[0] = 1.0
    out[1] = ux
    out[2] = uy
    out[3] = uz
    out[4] = ux * ux
    out[5] = ux * uy
    out[6] = ux * uz
    out[7] = uy * uy
    out[8] = uy * uz
    out[9] = uz * uz


@njit(cache=True, inline="always")
def quadratic_coeffs(params, zx, zy, zz, out):
    a0 = params[0]
    a1 = params[1]
    a2 = params[2]
    out[0] = a0
    out[1] = a1 * zx
    out[2] = a1 * zy
    out[3] = a1 * zz
    out[4] = a2 * zx * zx
    out[5] = 2.0 * a2 * zx * zy
    out[6] = 2.0 * a2 * zx * zz
    out[7] = a2 * zy * zy
    out[8] = 2.0 * a2 * zy * zz
    out[9] = a2 * zz * zz


#: Largest degree :func:`real_sph_harm` has normalizations for (``harmonic.MAX_HARMONIC_DEGREE``).
SPH_MAX_DEGREE = 20


def _sph_norms(lmax):
    """``SPH_NORM[l*l + l + m]`` (``m >= 0``): ``sqrt((2l+1)/(4 pi) (l-m)!/(l+m)!)``, times
    ``sqrt(2)`` for ``m > 0``; the ratio by repeated division, as the kernel computed it inline."""
    out = np.zeros((lmax + 1) ** 2)
    for l in range(lmax + 1):
        for m in range(l + 1):
            ratio = 1.0
            for k in range(l - m + 1, l + m + 1):
                ratio /= k
            norm = math.sqrt((2.0 * l + 1.0) / (4.0 * math.pi) * ratio)
            if m > 0:
                norm *= math.sqrt(2.0)
            out[l * l + l + m] = norm
    return out


#: Normalizations of the real spherical harmonics, precomputed (a table lookup per ``(l, m)``
#: instead of a factorial loop and a square root in every call).
SPH_NORM = _sph_norms(SPH_MAX_DEGREE)


def harmonic_scale(params, L):
    """(K,) ``h_l * sqrt((2l+1)/(4 pi) (l-|m|)!/(l+|m|)!) * (sqrt 2 if m != 0)``: the per-(l, m)
    normalization times the visibility's ``h_l = params[l]`` (the gradient kernels' ``scale``)."""
    scale = np.empty((L + 1) ** 2)
    for l in range(L + 1):
        for m in range(-l, l + 1):
            am = abs(m)
            norm = math.sqrt((2 * l + 1) / (4 * math.pi) * math.factorial(l - am) / math.factorial(l + am))
            if am:
                norm *= math.sqrt(2.0)
            scale[l * l + l + m] = params[l] * norm
    return scale


@njit(cache=True)
def real_sph_harm(L, x, y, z, out):
    """Real orthonormal spherical harmonics ``Y_lm`` of the unit vector ``(x, y, z)``.

    ``out[l*l + l + m]`` for ``l = 0..L <= SPH_MAX_DEGREE``, ``m = -l..l``. Condon-Shortley phase excluded
    (it cancels in every product ``Y_lm(z) Y_lm(u)`` the field uses). Recurrences on the
    Cartesian coordinates, so no trigonometric function is evaluated.
    """
    # Associated Legendre P_l^m(cos theta) / sin^m(theta) times (x + i y)^m, i.e. we carry
    # the solid-harmonic form: P_lm(z) * r_xy^m with cos/sin(m phi) r_xy^m = Re/Im (x+iy)^m.
    # Start with m = l diagonal.
    cm = 1.0  # Re (x + i y)^m
    sm = 0.0  # Im (x + i y)^m
    pmm = 1.0  # P_m^m / sin^m = (2m-1)!!
    for m in range(L + 1):
        if m > 0:
            pmm *= 2.0 * m - 1.0
            c_new = cm * x - sm * y
            sm = cm * y + sm * x
            cm = c_new
        # P_l^m for l = m, m+1, ... (divided by sin^m)
        p_lm2 = 0.0
        p_lm1 = pmm
        for l in range(m, L + 1):
            if l == m:
                p = pmm
            elif l == m + 1:
                p = z * (2.0 * m + 1.0) * pmm
            else:
                p = (z * (2.0 * l - 1.0) * p_lm1 - (l + m - 1.0) * p_lm2) / (l - m)
            if l > m:
                p_lm2 = p_lm1
                p_lm1 = p
            else:
                p_lm2 = 0.0
                p_lm1 = p
            norm = SPH_NORM[l * l + l + m]
            if m == 0:
                out[l * l + l] = norm * p
            else:
                out[l * l + l + m] = norm * p * cm
                out[l * l + l - m] = norm * p * sm


@njit(cache=True, inline="always")
def basis_values(kind, L, ux, uy, uz, out):
    if kind == BASIS_QUADRATIC:
        quadratic_basis(ux, uy, uz, out)
    else:
        real_sph_harm(L, ux, uy, uz, out)


@njit(cache=True, inline="always")
def query_coeffs(kind, L, params, zx, zy, zz, out):
    if kind == BASIS_QUADRATIC:
        quadratic_coeffs(params, zx, zy, zz, out)
    else:
        real_sph_harm(L, zx, zy, zz, out)
        for l in range(L + 1):
            h = params[l]
            for k in range(l * l, (l + 1) * (l + 1)):
                out[k] *= h
