"""Stability torque allocation (paper §4.1, eqs. 16-19 and 21; ``shared/spec/PAPER.md`` §5).

The stability objective (16) is the tyre workload

.. math:: J_s = \\sum_i (F_{t,i}^2 + F_{s,i}^2) / (\\mu_i^2 F_{z,i}^2),
          \\qquad F_{t,i} = T_i \\beta_g / r_w ,

with the lateral forces ``F_s`` taken as given (measured/estimated), so in the four motor
torques ``T`` (order FL, FR, RL, RR, [N m]) it is ``sum_i c_i T_i^2 + const`` with
``c_i = (beta_g / r_w)^2 / (mu_i F_z,i)^2`` (:func:`stability_weights`). It is minimised
subject to the drive-torque equality (17) ``sum_i T_i beta_g = T_d``, the yaw-moment
equality (18) ``(-T_FL - T_RL + T_FR + T_RR) beta_g B / (2 r_w) = M_yaw`` and box bounds
``lo_i <= T_i <= hi_i`` that the caller builds from the motor envelope (19) and the
friction circle (21) (:func:`friction_torque_limit`).

The blended objective of the OTD (paper eq. 26) needs the general weighted form

.. math:: \\min_T \\sum_i c_i (T_i - t_{0,i})^2 \\quad \\text{s.t. (17), (18), } lo \\le T \\le hi,

with ``c_i > 0`` and a target ``t0`` (the stability problem is ``t0 = 0``).

Method (exact, closed form)
---------------------------
The two equalities are equivalent to prescribing the torque sum of each vehicle side:
with ``S = T_d / beta_g`` and ``D = M_yaw 2 r_w / (beta_g B)``,

    left  ``T_FL + T_RL = L = (S - D) / 2``,   right ``T_FR + T_RR = R = (S + D) / 2``.

Because the objective is diagonal (separable) and each bound involves one variable, the
4-variable QP splits exactly into two independent 2-variable problems with one equality
each. Eliminating the equality (``T_FL = x``, ``T_RL = L - x``) leaves a strictly convex
1-D quadratic on the interval ``[max(lo_FL, L - hi_RL), min(hi_FL, L - lo_RL)]``; its
minimiser is the unconstrained (Lagrange) stationary point
``x* = (c_FL t0_FL + c_RL (L - t0_RL)) / (c_FL + c_RL)`` clipped to that interval. This
*is* the active-set solution of the full QP (the clip identifies the active bound; the
KKT conditions of the full problem hold with the multipliers of the two sides), found in
one pass with no iteration, so there is no cycling and no iteration limit. (If the axle
relation (20) were ever added as a coupling constraint the split would no longer hold.)

Infeasible demand (documented least-violation fallback)
-------------------------------------------------------
The attainable side sums form the box ``L in [lo_FL + lo_RL, hi_FL + hi_RL]``,
``R in [lo_FR + lo_RR, hi_FR + hi_RR]``. When ``(L, R)`` lies outside it the solver
returns ``feasible = False`` and solves lexicographically (``yaw_first=True``, default):

1. the yaw moment: ``|M(T) - M_yaw|`` is minimised (``D`` clipped to its attainable range);
2. then the drive torque: ``|sum T beta_g - T_d|`` among the minimisers of step 1;
3. then the objective among the minimisers of steps 1-2.

Yaw first because the yaw moment is the stabilising action (the stability mode is active
when the car is near its limit), while a shortfall of drive torque is only a loss of
acceleration. ``yaw_first=False`` swaps steps 1 and 2. ``T`` is always within the bounds.

Preconditions: ``c > 0`` and ``lo <= hi`` elementwise (both are the caller's duty;
:func:`friction_torque_limit` and the motor envelope give ``lo <= 0 <= hi``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Index of each wheel in the (4,) arrays.
FL, FR, RL, RR = 0, 1, 2, 3


@njit(cache=True)
def _clip(x: float, a: float, b: float) -> float:
    if x < a:
        return a
    if x > b:
        return b
    return x


@njit(cache=True)
def _solve_side(c: np.ndarray, t0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                i: int, j: int, total: float, out: np.ndarray) -> None:
    """Minimise ``c_i (x - t0_i)^2 + c_j (total - x - t0_j)^2`` on the feasible interval.

    Writes ``out[i] = x`` and ``out[j] = total - x``; ``total`` must be attainable
    (``lo_i + lo_j <= total <= hi_i + hi_j``), which the caller guarantees.
    """
    a = max(lo[i], total - hi[j])
    b = min(hi[i], total - lo[j])
    if a > b:  # only by rounding when total sits on an end of its range
        a = b = 0.5 * (a + b)
    x = (c[i] * t0[i] + c[j] * (total - t0[j])) / (c[i] + c[j])
    x = _clip(x, a, b)
    out[i] = _clip(x, lo[i], hi[i])
    out[j] = _clip(total - x, lo[j], hi[j])


@njit(cache=True)
def solve_allocation(c: np.ndarray, t0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                     td: float, myaw: float, beta_g: float, track: float, r_w: float,
                     yaw_first: bool = True) -> tuple[np.ndarray, bool]:
    """Weighted least-squares torque allocation with eqs. (17), (18) and box bounds.

    Solves ``min sum_i c_i (T_i - t0_i)^2`` subject to ``sum_i T_i beta_g = td`` (17),
    ``(-T_FL - T_RL + T_FR + T_RR) beta_g B / (2 r_w) = myaw`` (18) and
    ``lo <= T <= hi`` ((19), (21)); see the module docstring for the method and the
    fallback when the demand cannot be met.

    Parameters
    ----------
    c : ndarray, shape (4,)
        Positive weights [1/(N m)^2] (for eq. 16: :func:`stability_weights`).
    t0 : ndarray, shape (4,)
        Target torques [N m] (zeros for the pure stability problem (16)).
    lo, hi : ndarray, shape (4,)
        Motor-torque bounds [N m], ``lo <= hi``.
    td : float
        Desired driving torque at the wheels ``T_d`` [N m] (eq. 17).
    myaw : float
        Desired direct yaw moment ``M_yaw`` [N m] (eq. 18), positive counter-clockwise.
    beta_g, track, r_w : float
        Reducer ratio [-], track width ``B`` [m], wheel radius [m].
    yaw_first : bool, optional
        Priority when infeasible: yaw moment first (default) or drive torque first.

    Returns
    -------
    T : ndarray, shape (4,)
        Motor torques FL, FR, RL, RR [N m], always within ``[lo, hi]``.
    feasible : bool
        True when both equalities are met (to rounding).
    """
    s = td / beta_g
    d = myaw * 2.0 * r_w / (beta_g * track)
    lmin = lo[FL] + lo[RL]
    lmax = hi[FL] + hi[RL]
    rmin = lo[FR] + lo[RR]
    rmax = hi[FR] + hi[RR]
    scale = max(max(abs(lmin), abs(lmax)), max(abs(rmin), abs(rmax)))
    scale = max(scale, max(abs(s), abs(d)))
    tol = 1e-12 * max(scale, 1e-300)
    if yaw_first:
        d2 = _clip(d, rmin - lmax, rmax - lmin)
        # with R - L = d2: L in [max(lmin, rmin - d2), min(lmax, rmax - d2)]
        left = _clip(0.5 * (s - d2), max(lmin, rmin - d2), min(lmax, rmax - d2))
        right = left + d2
    else:
        s2 = _clip(s, lmin + rmin, lmax + rmax)
        # with L + R = s2: L in [max(lmin, s2 - rmax), min(lmax, s2 - rmin)]
        left = _clip(0.5 * (s2 - d), max(lmin, s2 - rmax), min(lmax, s2 - rmin))
        right = s2 - left
    feasible = abs(left - 0.5 * (s - d)) <= tol and abs(right - 0.5 * (s + d)) <= tol
    if feasible:  # keep the exact targets (the clips above changed nothing but rounding)
        left = 0.5 * (s - d)
        right = 0.5 * (s + d)
    out = np.empty(4)
    _solve_side(c, t0, lo, hi, FL, RL, left, out)
    _solve_side(c, t0, lo, hi, FR, RR, right, out)
    return out, feasible


@njit(cache=True)
def stability_weights_nb(fz: np.ndarray, mu: np.ndarray, beta_g: float, r_w: float,
                         fz_min: float = 1.0) -> np.ndarray:
    """Compiled core of :func:`stability_weights` (arrays of shape (4,))."""
    out = np.empty(4)
    k = (beta_g / r_w) ** 2
    for i in range(4):
        cap = max(mu[i], 1e-6) * max(fz[i], fz_min)
        out[i] = k / (cap * cap)
    return out


def stability_weights(fz: np.ndarray, mu: np.ndarray | float, beta_g: float, r_w: float,
                      fz_min: float = 1.0) -> np.ndarray:
    """Weights ``c_i`` of the stability objective (paper eq. 16) in motor torque.

    ``F_t,i^2 / (mu_i F_z,i)^2 = c_i T_i^2`` with ``c_i = (beta_g / r_w)^2 / (mu_i F_z,i)^2``.

    Parameters
    ----------
    fz : array_like, shape (4,)
        Wheel loads FL, FR, RL, RR [N]; floored at ``fz_min`` so that a lifted wheel
        gets a large finite weight (it is kept nearly torque-free, not made singular).
    mu : float or array_like, shape (4,)
        Peak friction coefficient per wheel [-] (floored at 1e-6).
    beta_g, r_w : float
        Reducer ratio [-] and wheel radius [m].
    fz_min : float, optional
        Load floor [N].

    Returns
    -------
    ndarray, shape (4,)
        ``c`` [1/(N m)^2].
    """
    fz_a = np.ascontiguousarray(np.broadcast_to(np.asarray(fz, float), (4,)))
    mu_a = np.ascontiguousarray(np.broadcast_to(np.asarray(mu, float), (4,)))
    return stability_weights_nb(fz_a, mu_a, float(beta_g), float(r_w), float(fz_min))


@njit(cache=True)
def friction_torque_limit(fz: np.ndarray, mu: np.ndarray, fs: np.ndarray,
                          beta_g: float, r_w: float) -> np.ndarray:
    """Largest motor-torque magnitude the friction circle leaves (paper eq. 21).

    ``|T_i| <= sqrt(max((mu_i F_z,i)^2 - F_s,i^2, 0)) r_w / beta_g``.

    Parameters
    ----------
    fz, mu, fs : ndarray, shape (4,)
        Wheel loads [N], peak friction [-], lateral tyre forces [N].
    beta_g, r_w : float
        Reducer ratio [-] and wheel radius [m].

    Returns
    -------
    ndarray, shape (4,)
        Limit >= 0 [N m]; the caller intersects ``[-limit, limit]`` with the motor envelope.
    """
    out = np.empty(4)
    for i in range(4):
        cap = mu[i] * max(fz[i], 0.0)
        out[i] = np.sqrt(max(cap * cap - fs[i] * fs[i], 0.0)) * r_w / beta_g
    return out


def yaw_moment(t: np.ndarray, beta_g: float, track: float, r_w: float) -> float:
    """Direct yaw moment of motor torques ``t`` (FL, FR, RL, RR) by eq. (18) [N m]."""
    t = np.asarray(t, float)
    return float((-t[FL] - t[RL] + t[FR] + t[RR]) * beta_g * track / (2.0 * r_w))
