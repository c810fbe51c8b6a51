"""Pacejka Magic Formula tyre with combined slip (paper eq. 15 and 21).

Pure slip (eq. 15)::

    y(x) = D sin(C atan(B x - E (B x - atan(B x))))

with the peak ``D = mu Fz`` and ``B = B0 / mu``: the slip stiffness ``B C D = B0 C Fz`` is a
property of the tyre, the road scales the peak only (MF 5.2 convention).

Combined slip uses the slip vector ``s = (kappa, tan alpha)`` (the practical slip
quantities, Pacejka 2006 §4.3.2): with ``sigma = |s|`` the forces are::

    Fx = (kappa / sigma) * Fx0(sigma),    Fy = (tan(alpha) / sigma) * Fy0(sigma)

Since ``|Fx0|, |Fy0| <= mu Fz`` this gives ``Fx^2 + Fy^2 <= (mu Fz)^2`` (the Kamm circle of
eq. 21) by construction, with no clipping, and reduces to the pure-slip curves when the
other slip is zero.

All functions are scalar ``numba.njit`` kernels called from the batched vehicle kernel;
they are also callable from Python.
"""

from __future__ import annotations

import math

from numba import njit

_SIGMA_SMALL = 1e-9


@njit(cache=True, fastmath=False)
def magic_formula(x: float, b: float, c: float, d: float, e: float) -> float:
    """Pure-slip Magic Formula value ``y(x)`` (eq. 15), same units as ``d``."""
    bx = b * x
    return d * math.sin(c * math.atan(bx - e * (bx - math.atan(bx))))


@njit(cache=True, fastmath=False)
def magic_formula_slope(x: float, b: float, c: float, d: float, e: float) -> float:
    """``dy/dx`` of :func:`magic_formula`."""
    bx = b * x
    phi = bx - e * (bx - math.atan(bx))
    dphi = b - e * (b - b / (1.0 + bx * bx))
    return d * math.cos(c * math.atan(phi)) * c / (1.0 + phi * phi) * dphi


@njit(cache=True, fastmath=False)
def combined_forces(
    kappa: float,
    tan_alpha: float,
    fz: float,
    mu: float,
    bx0: float,
    cx: float,
    ex: float,
    by0: float,
    cy: float,
    ey: float,
) -> tuple[float, float, float]:
    """Tyre forces in the wheel frame under combined slip.

    Parameters
    ----------
    kappa : longitudinal slip ratio [-], positive when driving
    tan_alpha : tangent of the slip angle [-], positive gives a positive (leftward) Fy
    fz : vertical load [N], >= 0
    mu : peak friction coefficient of the road under this wheel [-], > 0
    bx0, cx, ex, by0, cy, ey : Magic Formula coefficients at mu = 1

    Returns
    -------
    fx [N], fy [N], dfx_dkappa [N] (the slope used by the implicit wheel-spin update)
    """
    d = mu * fz
    bx = bx0 / mu
    by = by0 / mu
    sigma = math.sqrt(kappa * kappa + tan_alpha * tan_alpha)
    if sigma < _SIGMA_SMALL or d <= 0.0:
        # the linear region: the slope of F0(sigma)/sigma at 0 is B C D
        return bx * cx * d * kappa, by * cy * d * tan_alpha, bx * cx * d
    fx0 = magic_formula(sigma, bx, cx, d, ex)
    fy0 = magic_formula(sigma, by, cy, d, ey)
    gx = fx0 / sigma
    fx = kappa * gx
    fy = tan_alpha * fy0 / sigma
    slope = magic_formula_slope(sigma, bx, cx, d, ex)
    w = kappa * kappa / (sigma * sigma)
    dfx_dkappa = gx + w * (slope - gx)
    return fx, fy, dfx_dkappa


def peak_slip(b: float, c: float, e: float) -> float:
    """Slip at which the pure-slip curve peaks (C atan(phi) = pi/2), by bisection."""
    target = math.tan(math.pi / (2.0 * c))
    lo, hi = 0.0, 100.0 / b
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        bx = b * mid
        phi = bx - e * (bx - math.atan(bx))
        if phi < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
