"""Linear 2-DOF (single-track) reference model and the gain-scheduled LQR yaw-moment
controller: the upper layer of the paper's Fig. 1, shared by the env and the baselines.

Linear bicycle with axle cornering stiffnesses ``Cf``, ``Cr`` [N/rad] (two tyres each,
from the tyre model at the static loads; they do not depend on mu, see
:class:`otd_gym.params.TyreParams`)::

    beta' = -(Cf + Cr)/(m u) beta + ((b Cr - a Cf)/(m u^2) - 1) r + Cf/(m u) delta
    r'    = (b Cr - a Cf)/Iz beta - (a^2 Cf + b^2 Cr)/(Iz u) r + a Cf/Iz delta + M/Iz

Desired yaw rate: the steady state ``r_d = u delta / (l + K u^2)`` with the understeer
gradient ``K = m (b/Cf - a/Cr) / l`` [rad s^2/m], saturated at ``mu g / u``. Desired
sideslip: the model's steady state at ``r_d`` (consistent with the saturation).

Yaw moment: ``M = M_ff + K_beta (beta_d - beta) + K_r (r_d - r)`` where ``M_ff`` is the
moment that makes ``r_d`` the linear model's steady state (zero unless ``r_d`` is
saturated) and ``(K_beta, K_r)`` is the LQR gain of the error dynamics for
``Q = diag(q_beta, q_r)``, ``R = r_m``, solved in discrete time for the control step (zero-order
hold) on a speed grid and interpolated.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit

from otd_gym.params import G, TyreParams, VehicleParams, _check

U_MIN_CONTROL = 3.0  # [m/s] below this speed the yaw-moment controller is off
_U_GRID = np.linspace(1.0, 61.0, 61)  # [m/s] LQR scheduling grid


@dataclass(frozen=True)
class YawControlParams:
    """Weights of the LQR yaw-moment controller.

    Tuned once on the dry lane change by ``python benchmarks/tune_yaw_controller.py`` (a
    40-point grid ranked by yaw-rate RMSE with the path as tie-breaker, saturated or
    chattering controllers excluded, the gentlest within 5 % of the best kept) and then
    fixed for every road, speed and scenario.
    """

    q_beta: float = 0.0  # [1/rad^2] weight on sideslip error (tuning: no gain from it)
    q_r: float = 1.0 / 0.002**2  # [1/(rad/s)^2] weight on yaw-rate error
    r_m: float = 1.0 / 1500.0**2  # [1/(N m)^2] weight on the yaw moment

    def __post_init__(self) -> None:
        _check(self, "q_beta", 0.0, 1e12)
        _check(self, "q_r", 0.0, 1e12, lo_open=True)
        _check(self, "r_m", 0.0, 1e3, lo_open=True)


def axle_cornering_stiffness(vehicle: VehicleParams, tyre: TyreParams) -> tuple[float, float]:
    """(Cf, Cr) [N/rad]: two tyres per axle at the static loads."""
    fz = vehicle.static_loads
    c = tyre.cornering_stiffness_per_load
    return 2.0 * c * fz[0], 2.0 * c * fz[2]


def reference_vector(vehicle: VehicleParams, tyre: TyreParams) -> np.ndarray:
    """Pack ``m, Iz, a, b, Cf, Cr`` for the compiled reference functions."""
    cf, cr = axle_cornering_stiffness(vehicle, tyre)
    return np.array([vehicle.mass, vehicle.yaw_inertia, vehicle.a, vehicle.b, cf, cr])


def bicycle_matrices(ref: np.ndarray, u: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A (2x2), B_delta (2,), B_M (2,) of the linear model at speed u [m/s]."""
    m, iz, a, b, cf, cr = ref
    A = np.array([
        [-(cf + cr) / (m * u), (b * cr - a * cf) / (m * u * u) - 1.0],
        [(b * cr - a * cf) / iz, -(a * a * cf + b * b * cr) / (iz * u)],
    ])
    return A, np.array([cf / (m * u), a * cf / iz]), np.array([0.0, 1.0 / iz])


@lru_cache(maxsize=16)
def _lqr_table_cached(ref_key: tuple[float, ...], q_beta: float, q_r: float, r_m: float,
                      dt: float) -> np.ndarray:
    from scipy.linalg import expm, solve_discrete_are

    ref = np.asarray(ref_key)
    out = np.empty((_U_GRID.size, 2))
    Q = np.diag([q_beta, q_r]) * dt
    R = np.array([[r_m]]) * dt
    for j, u in enumerate(_U_GRID):
        A, _, bm = bicycle_matrices(ref, float(u))
        # zero-order hold over one control step: [[Ad, Bd], [0, 1]] = expm([[A, B], [0, 0]] dt)
        M = np.zeros((3, 3))
        M[:2, :2], M[:2, 2] = A, bm
        E = expm(M * dt)
        Ad, Bd = E[:2, :2], E[:2, 2:3]
        P = solve_discrete_are(Ad, Bd, Q, R)
        out[j] = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad).ravel()
    out.setflags(write=False)
    return out


def lqr_gain_table(ref: np.ndarray, ctrl: YawControlParams, dt: float) -> np.ndarray:
    """Discrete LQR gains ``(K_beta, K_r)`` [N m/rad, N m s/rad] for the control step ``dt``
    [s] (zero-order hold, the way the env applies the demand) on the grid 1..61 m/s.

    A continuous-time design is not used: its gain at high ``q_r / r_m`` exceeds what a
    50 Hz loop can hold (``K_r dt / Iz > 2`` gives a period-2 limit cycle of the demand)."""
    return _lqr_table_cached(tuple(float(x) for x in ref), ctrl.q_beta, ctrl.q_r, ctrl.r_m, float(dt))


@njit(cache=True)
def desired_motion(ref: np.ndarray, u: float, delta: float, mu: float) -> tuple[float, float]:
    """Desired yaw rate [rad/s] and sideslip [rad] (steady state, r_d saturated at mu g/u)."""
    m, a, b, cf, cr = ref[0], ref[2], ref[3], ref[4], ref[5]
    l = a + b
    us = max(u, 1.0)
    k_us = m * (b / cf - a / cr) / l
    r_d = us * delta / (l + k_us * us * us)
    r_lim = mu * G / us
    if r_d > r_lim:
        r_d = r_lim
    elif r_d < -r_lim:
        r_d = -r_lim
    # steady-state sideslip of the linear model at yaw rate r_d (from beta' = 0)
    beta_d = ((((b * cr - a * cf) / (m * us * us) - 1.0) * r_d + cf * delta / (m * us))
              * (m * us) / (cf + cr))
    if u < 1.0:  # standstill: nothing to track
        return r_d * u, beta_d * u
    return r_d, beta_d


@njit(cache=True)
def yaw_moment_demand(
    ref: np.ndarray, gains: np.ndarray, u: float, delta: float,
    beta: float, r: float, r_d: float, beta_d: float,
) -> float:
    """Direct yaw moment [N m] from feedforward + scheduled LQR feedback (unsaturated)."""
    if u < U_MIN_CONTROL:
        return 0.0
    a, b, cf, cr = ref[2], ref[3], ref[4], ref[5]
    # moment that holds r_d, beta_d as the linear model's steady state (r' = 0)
    m_ff = -((b * cr - a * cf) * beta_d - (a * a * cf + b * b * cr) * r_d / u + a * cf * delta)
    f = min(max(u - 1.0, 0.0), gains.shape[0] - 1.000001)
    j = int(f)
    w = f - j
    kb = (1 - w) * gains[j, 0] + w * gains[j + 1, 0]
    kr = (1 - w) * gains[j, 1] + w * gains[j + 1, 1]
    return m_ff + kb * (beta_d - beta) + kr * (r_d - r)


def steady_state_gain(ref: np.ndarray, u: float) -> float:
    """Yaw-rate gain r/delta [1/s] of the linear model at speed u (unsaturated)."""
    m, iz, a, b, cf, cr = ref
    l = a + b
    return u / (l + m * (b / cf - a / cr) / l * u * u)


__all__ = [
    "U_MIN_CONTROL",
    "YawControlParams",
    "axle_cornering_stiffness",
    "bicycle_matrices",
    "desired_motion",
    "lqr_gain_table",
    "reference_vector",
    "steady_state_gain",
    "yaw_moment_demand",
]

