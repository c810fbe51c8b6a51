"""Model-predictive torque vectoring (``mpc``): a linear time-varying MPC solved by OSQP.

Each control step the controller re-linearises a single-track (2-DOF bicycle) model plus
the longitudinal balance at the measured state, predicts over a horizon of ``horizon_s``
(default 0.5 s) and solves one convex QP in the four wheel torques ``T = (T_FL, T_FR,
T_RL, T_RR)`` [N m] (at the wheel, after the reducer) with move blocking; the first
block is applied (receding horizon). It reads only the observation, decoded to SI with
the env's scales (:func:`otd_gym.envs.spaces.decode`), like every baseline.

Prediction model (re-linearised each step along a nonlinear nominal)
--------------------------------------------------------------------
Lateral velocity ``v`` [m/s] and yaw rate ``r`` [rad/s] at the measured speed ``u`` [m/s]
(single track, the axle forces ``Ff``, ``Fr`` [N] the sums of their two tyres')::

    m v'  = Ff + Fr - m u r,        Iz r' = a Ff - b Fr + M_z
    alpha_f = delta - (v + a r) / u,  alpha_r = -(v - b r) / u
    M_z  = B / (2 r_w) (-T_FL + T_FR - T_RL + T_RR)                      (paper eq. 18)

Each tyre's lateral force is the plant's own: the combined-slip Magic Formula (paper eq.
15, :func:`otd_gym.physics.tyre.combined_forces`) with the road's friction under that
wheel as the car reads it (``mu_FL..RR``: ``D = mu Fz``, ``B = B_0 / mu``), its observed
load and slip ratio, and its axle's slip angle plus the offset between its observed slip
angle and the axle's single-track angle now (track width, the atan), held over the
horizon. The small-angle stiffness ``B C D = B_0 C Fz`` does not depend on mu; the road
sets where the force stops growing (a peak at about ``0.4 x`` the dry slip angle on mu
0.4). A model linearised once at the measured slip angles (the secant or tangent there,
held over the horizon) does not see that: entering a lane change on mu 0.4 it predicts the
linear car's yaw-rate gain, far beyond the ``mu g / u`` the reference saturates at, and
answers with a counter-moment the tyres never need (yaw-rate RMSE 0.0460 rad/s against
OTD's 0.0321 at 50 km/h).

So each step first integrates the nonlinear model over the horizon (Heun, substeps of
at most 5 ms) under the steer preview and the previous plan's yaw moment
(:meth:`MPC.nominal_moment`, one control step on; zero before the first solution), and
then linearises it about that nominal trajectory, at the midpoint of each prediction
step ``k``: tangent stiffnesses ``Cf,k = dFf/dalpha_f``, ``Cr,k`` (central difference,
floored at 0 beyond the peak) and the affine rest, so that ``(v, r)' = A_k (v, r) +
b_M M_z + g_k`` reproduces the nonlinear rates at the nominal point. Each step is
discretised exactly (zero-order hold of ``M_z`` and of the constant ``g_k``, matrix
exponential). The steer ``delta`` over the horizon is the observation's preview (now,
0.25 s, 0.5 s ahead, linear between, held after).

Longitudinal balance (rotating wheels in ``m_eq = m + 4 J_w / r_w^2``)::

    m_eq u' = sum_i T_i / r_w - F_res,      F_res = 1/2 rho C_D A u^2 + m g f_r + F_dist

with ``F_dist`` [N] a disturbance estimate (offset-free MPC): the measured
``u' = a_x + v r`` against the torques applied last step, low-pass filtered over
``0.25 s``.

QP (decision variables: the four wheel torques in each of ``n_blocks`` blocks, one
friction slack per wheel, one battery-power epigraph variable per wheel and block, and
one speed-band slack)
-------------------------------------------------------------------------------------
::

    min  sum_k h_k [ q_r(eta) (r_k - r_ref,k)^2 + q_beta (v_k / u)^2 + q_u (u_k - u*_k)^2 ]
       + sum_b d_b [ q_td (sum_i T_b,i - T*_d)^2
                     + lam_e sum_i ( 1/2 kappa_i (T_b,i - T_e,i)^2 + p_b,i - s_ref,i T_b,i ) ]
       + q_dT [ |T_0 - T_prev|^2 + sum_b |T_b - T_b-1|^2 ] + rho (sum_i s_i + sum_i s_i^2 / 100)
       + rho_u (s_u + 10 s_u^2)
    s.t. p_b,i >= s_+,i T_b,i,   p_b,i >= s_-,i T_b,i,
         u_lo,k - s_u <= u_k <= u_hi,k + s_u  (every step end),   s_u >= 0,   limits below

over the prediction steps ``k`` (length ``h_k`` [s]) and the blocks ``b`` (duration ``d_b``
[s]); units: ``q_r`` [1/((rad/s)^2 s)], ``q_beta`` [1/(rad^2 s)], ``q_u`` [1/((m/s)^2 s)],
``q_td`` [1/((N m)^2 s)], ``lam_e`` [1/(W s)] (a watt of extra battery power for one second
costs ``lam_e``), ``q_dT`` [1/(N m)^2], ``rho`` [1/N], ``rho_u`` [1/(m/s)].

* ``r_ref,k``: the 2-DOF reference (:func:`otd_gym.control.reference.desired_motion`, the
  same model the observation's ``yaw_rate_ref`` comes from, saturated at ``mu g / u``)
  propagated with the steer preview; ``u_ref,k`` the reference-speed preview (now, 0.5 s,
  1 s, 2 s ahead, linear between).
* ``T_d``: the driver's total wheel-torque demand (the pedal). The longitudinal balance
  is soft: the total follows the driver's demand, corrected only as far as the speed error
  of the model asks (at the reference speed with a consistent demand, ``sum T = T_d``).
* Reach: ``T_lo``, ``T_hi`` [N m], the sums of the applied block's bounds (motor envelope
  and friction circle at the estimated lateral force, as below), and ``a_lo,hi = (T_lo,hi /
  r_w - F_res) / m_eq``. The demand and the reference count only as far as the wheels can
  follow them: ``T*_d = clip(T_d, T_lo, T_hi)`` and ``u*_k = clip(u_ref,k, u + t_k a_lo,
  u + t_k a_hi)`` (``t_k`` the step end).
* Speed band (the drive-trace rule, ``+-2 km/h`` about the trace allowing ``+-1 s``):
  ``u_hi,k = max(u_ref(t_k), u_ref(t_k + 1 s), u + t_k a_lo) + e_b`` and ``u_lo,k =
  min(u_ref(t_k), u_ref(t_k + 1 s), u + t_k a_hi) - e_b`` with ``e_b = band_kmh`` (default
  1 km/h, half the rule's), soft with the slack ``s_u`` [m/s]. Near the band's edge the
  reference, not the pedal, decides the total (a demand inconsistent with the reference,
  which the env's driver does not give, is overridden).
* Yaw weight: ``q_r(eta) = q_r_sat + (q_r - q_r_sat) (1 - eta)^3`` with the lateral
  friction utilisation ``eta = min(1, max(|a_y|, max_k u |r_ref,k|) / (mu g))`` (measured,
  and the reference's over the horizon; ``mu`` the mean the car reads); defaults ``q_r =
  1e8`` (free tyres), ``q_r_sat = 1e6`` (saturated).
* Economy, a convex model of each wheel's battery power ``P_i(T)`` [W] (motor map and
  reducer, :func:`baselines.otd.battery_power`) around the energy-optimal split ``T_e`` of
  ``T_d`` (:func:`otd_gym.control.economy.economy_split`, paper eqs. 23-28):

  - the reducer's kink at ``T = 0`` (driving costs ``T w / (eta_g eta_m)``, regenerating
    returns only ``T w eta_g eta_m``) as the epigraph ``p >= s_+ T``, ``p >= s_- T`` with
    the secant slopes ``s_+ = P(h) / h``, ``s_- = -P(-h) / h`` [W/(N m)] over
    ``h = 0.1 T_max beta_g``; the slope on the demand's side, ``s_ref`` (``s_+`` when
    ``T_d >= 0``), is taken out, because that power is the propulsion the driver asks
    for: what is priced is the power that circulates when a wheel works against the
    demand (one side braking to make a yaw moment);
  - the motor losses as the quadratic deviation from ``T_e`` with ``kappa_i``
    [W/(N m)^2] the one-sided chord curvature ``(P(t0) - 2 P(t0 + h) + P(t0 + 2h)) / h^2``
    on the side of ``T_e`` (``t0 = T_e``, or ``+-h`` for an idle motor), floored at the
    copper-loss curvature ``2 k_copper / beta_g^2``.

Hard limits, every block:

* the motor envelope at the observed wheel speed, converted to wheel torque as
  :meth:`baselines.base.Baseline.to_action` applies it:
  ``-T_gen beta_g / eta_g <= T_i <= T_max beta_g eta_g``;
* each wheel's friction circle ``Fx^2 + Fy^2 <= (mu Fz)^2`` (paper eq. 21). In the applied
  block (block 0) the lateral force is the OTD estimate ``Fy`` (measured ``a_y`` split over
  the axles by the static moment balance, over an axle's wheels by load;
  :func:`baselines.otd.otd_problem`), so the circle itself is the bound there:
  ``|Fx| <= sqrt((mu Fz)^2 - Fy^2) + s_i``, ``Fx = T_i / r_w`` (as OTD bounds it). In the
  later blocks ``Fy`` is the estimate plus the model's predicted change of the axle
  force (the affine tyre model of the step before the block, at its end, less the
  forces now), affine in the torques of earlier blocks, and the circle is the inner
  regular ``n_facets``-gon with vertices at ``(+-mu Fz, 0)`` and ``(0, +-mu Fz)``:
  ``cos(th_j) Fx + sin(th_j) Fy <= mu Fz cos(pi / n_facets) + s_i``,
  ``th_j = pi/n_facets + 2 pi j / n_facets``. Its default of 16 sides matters on low mu,
  where the tyres work near the lateral vertex: at ``Fy = 0.95 mu Fz`` the circle leaves
  ``|Fx| <= 0.31 mu Fz``, the 8-gon 0.12 and the 16-gon 0.25. The slack
  ``s_i >= 0`` (priced ``rho`` per N) keeps the QP feasible when the lateral force alone
  already exceeds the limit. The applied block is then clipped to the circle without
  slack at the estimated ``Fy`` and to the envelope (:meth:`MPC.applied_bounds`), so the
  hard limits hold whatever the solver's accuracy.

Why the yaw weight is scheduled, and why reach and band (issue 24)
------------------------------------------------------------------
With one yaw weight ``q_r = 1e6`` and the plain demand and reference, the MPC tracked the
yaw rate worse than OTD where the car goes straight on a split road: braking 80-10 km/h
on dry left / snow right (0.00074 against OTD's 0.00008 rad/s) and accelerating 10-80 km/h
there (0.00022 / 0.00004). Neither demand is reachable: the snow-side wheels sat at their
friction bound and the demand beyond it, with the speed error it leaves, pulled for every
N m of the dry side, so the yaw error was left standing: braking, the moment of the two
sides (6 N m at 60 km/h, 64 N m at 20 km/h; 0.0013 rad/s at the end), accelerating, a yaw
rate of -0.0002 rad/s at 3-7 N m (the tyres' own asymmetry, which the model's feedback
corrects only when the weight asks). At ``q_r = 1e6`` a 1 mrad/s error costs about as
much as 100 N m of unreachable total. On the wet ISO 3888-1 at 60 km/h
(peak ``a_y`` 0.6 ``mu g``) it was 0.00768 against 0.00562. A 30 times larger yaw weight
alone (``q_r = 3e7``) gets the wet DLC to 0.00474 and the braking to 0.000073, not the
acceleration (0.000041), and on the saturated low-mu lane changes the yaw moment then
comes from braking (the friction circle leaves no room to drive the outer wheels; at the motor
limits ``-T_gen / eta_g > T_max eta_g``, so the largest moment brakes net), the car
leaves the speed band (mu 0.55, 50 km/h: speed RMSE 1.90 km/h, 50.2 kJ against OTD's
40.65) and the peak sideslip grows (0.0152 rad at mu 0.55, 40 km/h against OTD's 0.0129:
the model holds each wheel's slip ratio over the horizon, so it does not see that braking
the inner rear wheel costs its lateral force). Hence, each with its own part:

* the yaw weight is high where a yaw moment costs only a redistribution of torque (free
  tyres) and falls to the old weight where the tyres are saturated, anticipated through
  the reference over the horizon (the preview of the steer);
* the reach takes the unreachable part out of the demand and the speed term (on the split
  road an unreachable total or speed no longer outbids the yaw error);
* the band keeps the speed when the yaw weight is high: a linear price that the yaw
  term does not outbid near the band's edge, zero inside it (mu 0.55, 50 km/h: it had
  left the band even with ``q_r = 1e6``, 1.10 km/h).

Figures (``python -m otd_gym evaluate --agent mpc --env ENV --env-kwargs ...``; the
split-mu and wet-DLC rows as ``python -m otd_gym scenarios --agents otd,mpc --only
split_mu_brake,split_mu_accel,dlc_iso3888_1_60_wet``), yaw-rate RMSE mpc / OTD [rad/s]:
split-mu braking 0.000068 / 0.000080, split-mu acceleration 0.000036 / 0.000039, wet
ISO 3888-1 60 km/h 0.00474 / 0.00562, lane change mu 0.4 / 50 km/h 0.0157 / 0.0321, mu
0.55 / 50 km/h 0.0135 / 0.0225 (speed RMSE 0.46 km/h, trace valid, 44.08 kJ; before:
1.10 km/h, not valid, 45.50 kJ). What it costs: on the FMVSS 126 sine with dwell the peak
sideslip grows from 0.0464 to 0.0516 rad (OTD 0.0380; it passes, and now keeps the speed
band), and with the front-left motor failed (mu 0.8 lane change) the yaw-rate RMSE goes
from 0.0077 to 0.0113 (OTD 0.0126) while the speed comes back into the band (1.11 to
0.48 km/h).

Solution
--------
The torques of each block enter as the orthonormal modal coordinates ``T_b = H y_b``
(total, yaw, front-rear, diagonal; :data:`HADAMARD`), which separates the cost's strong
directions (yaw moment, total) from its weak one (the economy split). Variables are
scaled (``T_SCALE`` N m, ``P_SCALE`` W, ``U_SCALE`` m/s). The QP's sparsity is fixed at construction; each
step the compiled :func:`qp_kernel` writes the values and ``OSQP.update(q, l, u, Px, Ax)``
replaces them in place; the solve is warm-started from the previous solution shifted by
one block (the first from the economy split). ``eps_abs = eps_rel = 1e-3``, with the rows
in units that give them values of one size (torque box in N m, friction rows and the
friction slacks' rows in 10 N (``F_ROW``), epigraph rows in kW, the band in m/s with its
slack in mm/s (``U_SCALE``)): OSQP's primal tolerance is ``eps_rel`` times the largest row
value, so rows in W or N let the torque box be off by a few N m (``eps_rel = 1e-4``
instead: a median of 3.0 ms per call on the double lane change, some calls at the
iteration limit, ``python benchmarks/mpc_speed.py --env-id otd_gym/EVDoubleLaneChange-v0``).
"""

from __future__ import annotations

import math
from numbers import Real
from typing import Any

import numpy as np
import osqp
from numba import njit
from scipy import sparse

from baselines.base import Baseline
from baselines.otd import battery_power
from otd_gym.control.economy import economy_split, economy_torques_nb
from otd_gym.control.reference import U_MIN_CONTROL, desired_motion, reference_vector
from otd_gym.envs import spaces as S
from otd_gym.params import G
from otd_gym.physics.tyre import combined_forces

T_SCALE = 100.0  # [N m] torque unit of the QP's variables (conditioning)
P_SCALE = 1000.0  # [W] power unit of the epigraph variables
U_SCALE = 1.0e-3  # [m/s] unit of the speed-band slack (its price then is O(10), like the others)
F_ROW = 10.0  # [N] unit of the friction rows


#: columns: total, yaw (right minus left), front minus rear, diagonal; orthonormal
HADAMARD = 0.5 * np.array([[1.0, -1.0, 1.0, -1.0], [1.0, 1.0, 1.0, 1.0], [1.0, -1.0, -1.0, 1.0],
                           [1.0, 1.0, -1.0, -1.0]])
# layout of the kernel's input vector ``x`` (what the observation gives, SI)
X_U, X_BETA, X_R, X_AY, X_TD, X_REGEN, X_FDIST, X_HASPREV = range(8)
X_TPREV, X_FZ, X_MU, X_OMEGA, X_TMAX, X_TGEN, X_ALPHA = 8, 12, 16, 20, 24, 28, 32
X_STEER, X_SREF, X_KAPPA = 36, 39, 43
N_X = 47
# layout of the constants vector ``c``
(K_M, K_IZ, K_A, K_B, K_RW, K_MEQ, K_CDA, K_FROLL, K_GEAR, K_ETA, K_BY, K_CY, K_EY, K_KCU,
 K_HCURV, K_TRACK, K_QR, K_QB, K_QU, K_QTD, K_LAM, K_QDT, K_RHO, K_UMIN, K_BX, K_CX,
 K_EX, K_QRSAT, K_EBAND, K_RHOU) = range(30)
N_K = 30
# layout of the kernel's ``info`` output
I_LO, I_HI, I_TE, I_CAP, I_FY, I_CF, I_CR, I_FRES, I_ETA, I_QR = 0, 4, 8, 12, 16, 20, 21, 22, 23, 24
N_INFO = 25


@njit(cache=True)
def _expm4(a: np.ndarray) -> np.ndarray:
    """Matrix exponential of a 4 x 4 matrix (scaling and squaring, Taylor to order 9)."""
    norm = 0.0
    for i in range(4):
        s = 0.0
        for j in range(4):
            s += abs(a[i, j])
        norm = max(norm, s)
    sq = 0
    if norm > 0.5:
        sq = int(math.ceil(math.log2(norm))) + 1
    x = a / (2.0 ** sq)
    out = np.eye(4)
    term = np.eye(4)
    for k in range(1, 10):
        term = (term @ x) / k
        out += term
    for _ in range(sq):
        out = out @ out
    return out


@njit(cache=True)
def _interp(t: float, xs: np.ndarray, ys: np.ndarray) -> float:
    """``ys`` at ``t``, linear between the ``xs``, held outside."""
    if t <= xs[0]:
        return ys[0]
    for j in range(1, xs.size):
        if t <= xs[j]:
            w = (t - xs[j - 1]) / (xs[j] - xs[j - 1])
            return ys[j - 1] + w * (ys[j] - ys[j - 1])
    return ys[-1]


@njit(cache=True)
def _tyre_fy(c: np.ndarray, kappa: float, alpha: float, fz: float, mu: float) -> float:
    """Lateral force [N] of one tyre (the plant's combined-slip Magic Formula, eq. 15)."""
    return combined_forces(kappa, math.tan(alpha), max(fz, 0.0), max(mu, 1e-3), c[K_BX], c[K_CX], c[K_EX],
                           c[K_BY], c[K_CY], c[K_EY])[1]


@njit(cache=True)
def _axle_forces(c: np.ndarray, fz: np.ndarray, mu: np.ndarray, kap: np.ndarray, off: np.ndarray,
                 af: float, ar: float, out: np.ndarray) -> None:
    """``out = (Ff, Fr, Cf, Cr)``: the axle lateral forces [N] at the axle slip angles ``af``,
    ``ar`` [rad] (wheel ``i`` at its axle's angle plus ``off[i]``) and their tangent
    stiffnesses d F / d alpha [N/rad] (central difference over 1e-4 rad)."""
    hd = 1e-4
    out[:] = 0.0
    for i in range(4):
        al = (af if i < 2 else ar) + off[i]
        f = _tyre_fy(c, kap[i], al, fz[i], mu[i])
        s = (_tyre_fy(c, kap[i], al + hd, fz[i], mu[i]) - _tyre_fy(c, kap[i], al - hd, fz[i], mu[i])) / (2.0 * hd)
        j = 0 if i < 2 else 1
        out[j] += f
        out[2 + j] += max(s, 0.0)


@njit(cache=True)
def _lateral_rates(c: np.ndarray, u: float, fz: np.ndarray, mu: np.ndarray, kap: np.ndarray, off: np.ndarray,
                   v: float, r: float, delta: float, mz: float, work: np.ndarray) -> tuple[float, float]:
    """``(v', r')`` of the nonlinear single-track model at lateral velocity ``v`` [m/s], yaw
    rate ``r`` [rad/s], steer ``delta`` [rad] and direct yaw moment ``mz`` [N m]."""
    a, b = c[K_A], c[K_B]
    _axle_forces(c, fz, mu, kap, off, delta - (v + a * r) / u, -(v - b * r) / u, work)
    ff, fr = work[0], work[1]
    return (ff + fr) / c[K_M] - u * r, (a * ff - b * fr + mz) / c[K_IZ]


@njit(cache=True)
def _wheel_power(loss: np.ndarray, speed_max: float, torque_max: float, t: float, om: float,
                 gear: float, eta_g: float, regen: bool) -> float:
    """Battery power [W] of one wheel at wheel torque ``t`` [N m], wheel speed ``om`` [rad/s]."""
    tw = np.zeros(4)
    w = np.full(4, om)
    tw[0] = t
    return battery_power(loss, speed_max, torque_max, tw, w, gear, eta_g, regen)


@njit(cache=True)
def qp_kernel(x: np.ndarray, c: np.ndarray, m_nom: np.ndarray, refv: np.ndarray, h: np.ndarray,
              t_mid: np.ndarray,
              t_end: np.ndarray, blk: np.ndarray, block_start: np.ndarray, block_dur: np.ndarray,
              fc: np.ndarray, fs: np.ndarray, p_tab: np.ndarray, env_tab: np.ndarray,
              loss: np.ndarray, speed_max: float, torque_max: float,
              P: np.ndarray, q: np.ndarray, A: np.ndarray, lo_c: np.ndarray, up_c: np.ndarray,
              info: np.ndarray) -> None:
    """Linearise at the measured state ``x`` and write the QP of the module docstring into
    the dense ``P`` (nz x nz, symmetric), ``q``, ``A`` (n_con x nz), ``lo_c``, ``up_c``, in
    the QP's variables ``z = (T / T_SCALE, s, p / P_SCALE)`` (all overwritten). ``info``
    receives ``lo, hi, te, cap, fy_est`` (4 each) [N m, N], ``Cf, Cr`` [N/rad] (the tangent
    axle stiffnesses of the first prediction step), ``F_res`` [N]. ``m_nom`` [N m]: the
    nominal yaw moment of each prediction step (:meth:`MPC.nominal_moment`)."""
    n = h.size
    nb = block_dur.size
    nf = fc.size
    nt = 4 * nb
    m, iz, a, b, rw = c[K_M], c[K_IZ], c[K_A], c[K_B], c[K_RW]
    gear, eta = c[K_GEAR], c[K_ETA]
    u_min = c[K_UMIN]
    u_meas = x[X_U]
    u = max(u_meas, u_min)
    lateral = u_meas >= u_min
    td = x[X_TD]
    regen = x[X_REGEN] > 0.5
    fz = x[X_FZ:X_FZ + 4]
    mu = x[X_MU:X_MU + 4]
    omega = x[X_OMEGA:X_OMEGA + 4]
    lo = np.empty(4)
    hi = np.empty(4)
    for i in range(4):
        hi[i] = x[X_TMAX + i] * gear * eta
        lo[i] = -x[X_TGEN + i] * gear / eta
    mu_mean = 0.25 * (mu[0] + mu[1] + mu[2] + mu[3])
    v0 = u_meas * math.tan(x[X_BETA])
    r0 = x[X_R]
    # previews (linear between the given times, held after)
    st_t = np.array([0.0, 0.25, 0.5])
    st_v = x[X_STEER:X_STEER + 3].copy()
    sp_t = np.array([0.0, 0.5, 1.0, 2.0])
    sp_v = x[X_SREF:X_SREF + 4].copy()
    d_mid = np.interp(t_mid, st_t, st_v)
    d_end = np.interp(t_end, st_t, st_v)
    u_ref = np.interp(t_end, sp_t, sp_v)
    # the tyres (eq. 15 with the road's mu under each wheel, combined with the observed
    # slip ratio): each wheel's slip angle is its axle's single-track angle plus the
    # offset observed now (track width, the atan), held over the horizon
    kap = x[X_KAPPA:X_KAPPA + 4]
    off = np.empty(4)
    af0, ar0 = st_v[0] - (v0 + a * r0) / u, -(v0 - b * r0) / u
    for i in range(4):
        off[i] = x[X_ALPHA + i] - (af0 if i < 2 else ar0)
    frc = np.empty(4)  # Ff, Fr, Cf, Cr
    _axle_forces(c, fz, mu, kap, off, af0, ar0, frc)
    ff_now, fr_now = frc[0], frc[1]
    # nominal trajectory: the nonlinear single-track model under the previous plan's yaw
    # moment, then the affine (tangent) model about its midpoint in each step
    vn = np.empty(n + 1)
    rn = np.empty(n + 1)
    vn[0], rn[0] = v0, r0
    t0 = 0.0
    for k in range(n):
        ns = max(1, int(math.ceil(h[k] / 0.005)))
        hs = h[k] / ns
        yv, yr = vn[k], rn[k]
        for js in range(ns):
            ts = t0 + js * hs
            k1v, k1r = _lateral_rates(c, u, fz, mu, kap, off, yv, yr, _interp(ts, st_t, st_v), m_nom[k], frc)
            k2v, k2r = _lateral_rates(c, u, fz, mu, kap, off, yv + hs * k1v, yr + hs * k1r,
                                      _interp(ts + hs, st_t, st_v), m_nom[k], frc)
            yv += 0.5 * hs * (k1v + k2v)
            yr += 0.5 * hs * (k1r + k2r)
        vn[k + 1], rn[k + 1] = yv, yr
        t0 += h[k]
    # free response Y0 and sensitivities L (per unit M_z of each block) at the step ends,
    # from the affine model of each step; lin[k] = (Ff, Fr, Cf, Cr, alpha_f, alpha_r) there
    yv, yr = v0, r0
    Lv = np.zeros(nb)
    Lr = np.zeros(nb)
    Y0 = np.empty((n, 2))
    L = np.empty((n, 2, nb))
    lin = np.empty((n, 6))
    E = np.zeros((4, 4))
    cf, cr = 0.0, 0.0
    for k in range(n):
        vb, rb = 0.5 * (vn[k] + vn[k + 1]), 0.5 * (rn[k] + rn[k + 1])
        afb, arb = d_mid[k] - (vb + a * rb) / u, -(vb - b * rb) / u
        _axle_forces(c, fz, mu, kap, off, afb, arb, frc)
        fyf, fyr, ctf, ctr = frc[0], frc[1], frc[2], frc[3]
        lin[k, 0], lin[k, 1], lin[k, 2], lin[k, 3], lin[k, 4], lin[k, 5] = fyf, fyr, ctf, ctr, afb, arb
        if k == 0:
            cf, cr = ctf, ctr
        E[0, 0] = -(ctf + ctr) / (m * u)
        E[0, 1] = (b * ctr - a * ctf) / (m * u) - u
        E[1, 0] = (b * ctr - a * ctf) / (iz * u)
        E[1, 1] = -(a * a * ctf + b * b * ctr) / (iz * u)
        E[1, 2] = 1.0 / iz
        # the affine part: the rates at the nominal point less their linear part
        fv = (fyf + fyr) / m - u * rb
        fr_ = (a * fyf - b * fyr + m_nom[k]) / iz
        E[0, 3] = fv - E[0, 0] * vb - E[0, 1] * rb
        E[1, 3] = fr_ - E[1, 0] * vb - E[1, 1] * rb - m_nom[k] / iz
        Ed = _expm4(E * h[k])
        nv = Ed[0, 0] * yv + Ed[0, 1] * yr + Ed[0, 3]
        nr = Ed[1, 0] * yv + Ed[1, 1] * yr + Ed[1, 3]
        yv, yr = nv, nr
        for j in range(nb):
            lv = Ed[0, 0] * Lv[j] + Ed[0, 1] * Lr[j]
            lr = Ed[1, 0] * Lv[j] + Ed[1, 1] * Lr[j]
            Lv[j], Lr[j] = lv, lr
        Lv[blk[k]] += Ed[0, 2]
        Lr[blk[k]] += Ed[1, 2]
        Y0[k, 0], Y0[k, 1] = yv, yr
        L[k, 0, :] = Lv
        L[k, 1, :] = Lr
    # longitudinal: u_k = u0 - t_k F_res / m_eq + sum_b tau_kb S_b / (r_w m_eq)
    f_res = c[K_CDA] * u_meas * abs(u_meas) + (c[K_FROLL] if u_meas > 0.05 else 0.0) + x[X_FDIST]
    # what the wheels can deliver now: the applied block's bounds (motor envelope, friction
    # circle at the estimated lateral force) summed; the demand and the reference speed
    # count only as far as they are reachable with them
    # each wheel's lateral force now: OTD's estimate from a_y, shared by load (the friction
    # polygon below starts from it too)
    l_ax = a + b
    fyf, fyr = m * x[X_AY] * b / l_ax, m * x[X_AY] * a / l_ax
    sf, sr = max(fz[0] + fz[1], 1.0), max(fz[2] + fz[3], 1.0)
    share = np.array([fz[0] / sf, fz[1] / sf, fz[2] / sr, fz[3] / sr])
    fy_est = np.array([fyf * share[0], fyf * share[1], fyr * share[2], fyr * share[3]])
    sum_hi, sum_lo = 0.0, 0.0
    for i in range(4):
        cap = mu[i] * max(fz[i], 0.0)
        room = math.sqrt(max(cap * cap - fy_est[i] * fy_est[i], 0.0)) * rw
        sum_hi += min(hi[i], room)
        sum_lo += max(lo[i], -room)
    td_q = min(max(td, sum_lo), sum_hi)
    a_hi = (sum_hi / rw - f_res) / c[K_MEQ]  # [m/s^2] the car's reach
    a_lo = (sum_lo / rw - f_res) / c[K_MEQ]
    u_free = np.empty(n)  # [m/s] predicted speed at each step end with no torque
    b_hi = np.empty(n)  # [m/s] the speed band at each step end
    b_lo = np.empty(n)
    eb = c[K_EBAND]
    u_ref1 = np.interp(t_end + 1.0, sp_t, sp_v)  # the reference 1 s on (the trace's tolerance)
    # the yaw weight falls with the lateral friction utilisation: measured a_y, and the
    # reference's u r_ref over the horizon
    r_refs = np.empty(n)  # [rad/s] the reference yaw rate at each step end
    eta_y = abs(x[X_AY])
    for k in range(n):
        r_refs[k] = desired_motion(refv, u, d_end[k], mu_mean)[0]
        eta_y = max(eta_y, abs(r_refs[k]) * u)
    eta_y = min(eta_y / (max(mu_mean, 1e-3) * G), 1.0)
    q_r_eff = c[K_QRSAT] + (c[K_QR] - c[K_QRSAT]) * (1.0 - eta_y) ** 3
    info[I_ETA], info[I_QR] = eta_y, q_r_eff
    tau = np.zeros((n, nb))
    acc = np.zeros(nb)
    for k in range(n):
        acc[blk[k]] += h[k]
        tau[k, :] = acc
    # quadratic cost in the block moments (Hm, gm) and the block torque sums (Hs, gs)
    Hm = np.zeros((nb, nb))
    gm = np.zeros(nb)
    Hs = np.zeros((nb, nb))
    gs = np.zeros(nb)
    kk = 1.0 / (rw * c[K_MEQ])
    for k in range(n):
        if lateral:
            wr = h[k] * q_r_eff
            wb = h[k] * c[K_QB] / (u * u)
            er = Y0[k, 1] - r_refs[k]
            ev = Y0[k, 0]
            for i in range(nb):
                gm[i] += wr * L[k, 1, i] * er + wb * L[k, 0, i] * ev
                for j in range(nb):
                    Hm[i, j] += wr * L[k, 1, i] * L[k, 1, j] + wb * L[k, 0, i] * L[k, 0, j]
        wu = h[k] * c[K_QU]
        u_free[k] = u_meas - t_end[k] * f_res / c[K_MEQ]
        u_rk = min(max(u_ref[k], u_meas + t_end[k] * a_lo), u_meas + t_end[k] * a_hi)
        b_hi[k] = max(max(u_ref[k], u_ref1[k]), u_meas + t_end[k] * a_lo) + eb
        b_lo[k] = min(min(u_ref[k], u_ref1[k]), u_meas + t_end[k] * a_hi) - eb
        eu = u_free[k] - u_rk
        for i in range(nb):
            gs[i] += wu * tau[k, i] * kk * eu
            for j in range(nb):
                Hs[i, j] += wu * tau[k, i] * tau[k, j] * kk * kk
    for i in range(nb):
        wtd = block_dur[i] * c[K_QTD]
        Hs[i, i] += wtd
        gs[i] -= wtd * td_q
    kM = np.array([-1.0, 1.0, -1.0, 1.0]) * c[K_TRACK] / (2.0 * rw)  # M_z per wheel torque
    H = np.zeros((nt, nt))
    g = np.zeros(nt)
    for bi in range(nb):
        for i in range(4):
            g[4 * bi + i] += kM[i] * gm[bi] + gs[bi]
            for bj in range(nb):
                for j in range(4):
                    H[4 * bi + i, 4 * bj + j] += kM[i] * kM[j] * Hm[bi, bj] + Hs[bi, bj]
    # economy: energy-optimal split of the demand, local power model of each wheel
    wm = omega * gear
    te = np.zeros(4)
    if td >= 0.0:
        tm_e = economy_torques_nb(p_tab, env_tab, loss, speed_max, torque_max, td / eta, wm, gear)
        for i in range(4):
            te[i] = tm_e[i] * gear * eta
    else:
        tm_e = economy_torques_nb(p_tab, env_tab, loss, speed_max, torque_max, td * eta, wm, gear)
        for i in range(4):
            te[i] = tm_e[i] * gear / eta
    hc = c[K_HCURV]
    kap = np.empty(4)
    s_pos = np.empty(4)
    s_neg = np.empty(4)
    for i in range(4):
        sg = 1.0 if te[i] >= 0.0 else -1.0
        t0 = te[i] if abs(te[i]) > hc else sg * hc
        p0 = _wheel_power(loss, speed_max, torque_max, t0, omega[i], gear, eta, regen)
        p1 = _wheel_power(loss, speed_max, torque_max, t0 + sg * hc, omega[i], gear, eta, regen)
        p2 = _wheel_power(loss, speed_max, torque_max, t0 + 2.0 * sg * hc, omega[i], gear, eta, regen)
        kap[i] = max((p0 - 2.0 * p1 + p2) / (hc * hc), c[K_KCU])
        s_pos[i] = _wheel_power(loss, speed_max, torque_max, hc, omega[i], gear, eta, regen) / hc
        s_neg[i] = -_wheel_power(loss, speed_max, torque_max, -hc, omega[i], gear, eta, regen) / hc
        if s_neg[i] > s_pos[i]:  # keep the epigraph convex (reverse rotation)
            s_neg[i] = s_pos[i]
    lam = c[K_LAM]
    for bi in range(nb):
        for i in range(4):
            k = 4 * bi + i
            wgt = block_dur[bi] * lam * 0.5 * kap[i]
            s_ref = s_pos[i] if td >= 0.0 else s_neg[i]
            H[k, k] += wgt
            g[k] += -wgt * te[i] - 0.5 * block_dur[bi] * lam * s_ref
    # move penalty |T_0 - T_prev|^2 + sum_b |T_b - T_b-1|^2
    qdt = c[K_QDT]
    if qdt > 0.0:
        for bi in range(nb):
            for i in range(4):
                k = 4 * bi + i
                if bi == 0:
                    if x[X_HASPREV] > 0.5:
                        H[k, k] += qdt
                        g[k] -= qdt * x[X_TPREV + i]
                else:
                    kp = k - 4
                    H[k, k] += qdt
                    H[kp, kp] += qdt
                    H[k, kp] -= qdt
                    H[kp, k] -= qdt
    # -- write P, q in z (H, g are the cost 1/2 z' P z + q' z up to the factor 2) -----------
    P[:, :] = 0.0
    q[:] = 0.0
    A[:, :] = 0.0
    for i in range(nt):
        q[i] = 2.0 * g[i] * T_SCALE
        for j in range(nt):
            P[i, j] = 2.0 * H[i, j] * T_SCALE * T_SCALE
    for i in range(4):
        P[nt + i, nt + i] = 2.0 * c[K_RHO] / 100.0
        q[nt + i] = c[K_RHO]
    for bi in range(nb):
        for i in range(4):
            q[nt + 4 + 4 * bi + i] = block_dur[bi] * lam * P_SCALE
    # torque box and slack >= 0
    for k in range(nt):
        A[k, k] = T_SCALE
        lo_c[k] = lo[k % 4]
        up_c[k] = hi[k % 4]
    for i in range(4):
        A[nt + i, nt + i] = 1.0 / F_ROW
        lo_c[nt + i] = 0.0
        up_c[nt + i] = np.inf
    # friction polygon: Fy = OTD's estimate (fy_est, above) + the predicted change of the axle force
    cosn = math.cos(math.pi / nf)
    r0w = nt + 4
    dfy_c = np.zeros(4)
    dfy_m = np.zeros((4, nb))  # d Fy_i / d M_z of each block
    for bi in range(nb):
        sb = block_start[bi]
        dfy_c[:] = 0.0
        dfy_m[:, :] = 0.0
        if sb > 0 and lateral:
            # the affine tyre model of step sb - 1 at its end, less the forces now
            kl = sb - 1
            ctf, ctr = lin[kl, 2], lin[kl, 3]
            yv, yr = Y0[kl, 0], Y0[kl, 1]
            dff = lin[kl, 0] + ctf * (d_end[kl] - (yv + a * yr) / u - lin[kl, 4]) - ff_now
            dfr = lin[kl, 1] + ctr * (-(yv - b * yr) / u - lin[kl, 5]) - fr_now
            dfy_c[0], dfy_c[1] = share[0] * dff, share[1] * dff
            dfy_c[2], dfy_c[3] = share[2] * dfr, share[3] * dfr
            for j in range(nb):
                smf = -ctf * (L[kl, 0, j] + a * L[kl, 1, j]) / u
                smr = -ctr * (L[kl, 0, j] - b * L[kl, 1, j]) / u
                dfy_m[0, j], dfy_m[1, j] = share[0] * smf, share[1] * smf
                dfy_m[2, j], dfy_m[3, j] = share[2] * smr, share[3] * smr
        for i in range(4):
            cap = mu[i] * max(fz[i], 0.0)
            fy0 = fy_est[i] + dfy_c[i]
            # the applied block: its lateral force is the estimate, so the circle itself
            # bounds Fx (|Fx| <= sqrt((mu Fz)^2 - Fy^2), eq. 21); later blocks: the polygon
            room = math.sqrt(max(cap * cap - fy0 * fy0, 0.0))
            for jf in range(nf):
                row = r0w + (bi * 4 + i) * nf + jf
                for bj in range(bi):
                    for w in range(4):
                        A[row, 4 * bj + w] = fs[jf] * dfy_m[i, bj] * kM[w] * T_SCALE / F_ROW
                A[row, 4 * bi + i] = fc[jf] / rw * T_SCALE / F_ROW
                A[row, nt + i] = -1.0 / F_ROW
                lo_c[row] = -np.inf
                up_c[row] = (abs(fc[jf]) * room if bi == 0 else cap * cosn - fs[jf] * fy0) / F_ROW
            info[I_CAP + i] = cap
    # epigraph of each wheel's battery power: p >= s_+ T, p >= s_- T
    r1 = r0w + nb * 4 * nf
    for k in range(nt):
        for side in range(2):
            row = r1 + 2 * k + side
            # in kW, not W: OSQP's relative tolerance scales with the largest row value, and
            # rows in W (1e4) would let the torque rows (N m) be off by tens of N m
            A[row, k] = (s_pos[k % 4] if side == 0 else s_neg[k % 4]) * T_SCALE / P_SCALE
            A[row, nt + 4 + k] = -1.0
            lo_c[row] = -np.inf
            up_c[row] = 0.0
    # speed band at every step end: b_lo - s_u <= u_k <= b_hi + s_u, s_u >= 0 (z: s_u / U_SCALE)
    r2 = r1 + 2 * nt
    isu = 2 * nt + 4
    for k in range(n):
        for side in range(2):
            row = r2 + 2 * k + side
            for bi in range(nb):
                for i in range(4):
                    A[row, 4 * bi + i] = tau[k, bi] * kk * T_SCALE
            if side == 0:
                A[row, isu] = -U_SCALE
                lo_c[row] = -np.inf
                up_c[row] = b_hi[k] - u_free[k]
            else:
                A[row, isu] = U_SCALE
                lo_c[row] = b_lo[k] - u_free[k]
                up_c[row] = np.inf
    A[r2 + 2 * n, isu] = U_SCALE
    lo_c[r2 + 2 * n] = 0.0
    up_c[r2 + 2 * n] = np.inf
    q[isu] = c[K_RHOU] * U_SCALE
    P[isu, isu] = 2.0 * 10.0 * c[K_RHOU] * U_SCALE * U_SCALE
    for i in range(4):
        info[I_LO + i] = lo[i]
        info[I_HI + i] = hi[i]
        info[I_TE + i] = te[i]
        info[I_FY + i] = fy_est[i]
    info[I_CF], info[I_CR], info[I_FRES] = cf, cr, f_res
    # -- modal torque coordinates: T_b = HADAMARD y_b (sum, yaw, front-rear, diagonal) ----
    # an orthogonal change of variables; the cost's strong directions (yaw moment, total)
    # and its weak one (the economy split) become separate coordinates, which OSQP's
    # diagonal scaling can then equilibrate
    Hd = HADAMARD
    tmp = np.empty((4, 4))
    row4 = np.empty(4)
    for bi in range(nb):
        s0 = 4 * bi
        for bj in range(nb):
            t0 = 4 * bj
            tmp[:, :] = Hd.T @ np.ascontiguousarray(P[s0:s0 + 4, t0:t0 + 4]) @ Hd
            P[s0:s0 + 4, t0:t0 + 4] = tmp
        q[s0:s0 + 4] = Hd.T @ np.ascontiguousarray(q[s0:s0 + 4])
        for r in range(A.shape[0]):
            for j in range(4):
                acc4 = 0.0
                for w in range(4):
                    acc4 += A[r, s0 + w] * Hd[w, j]
                row4[j] = acc4
            A[r, s0:s0 + 4] = row4


def _check_num(name: str, value: Any, lo: float, hi: float, lo_open: bool = False) -> float:
    """``value`` as a float within the range, else ValueError naming it, the value and the range."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"MPC {name} = {value!r}; allowed: a number in "
                         f"{'(' if lo_open else '['}{lo}, {hi}]")
    v = float(value)
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        raise ValueError(f"MPC {name} = {value!r} is outside the allowed range "
                         f"{'(' if lo_open else '['}{lo}, {hi}]")
    return v


class MPC(Baseline):
    """Linear time-varying MPC torque vectoring on the 2-DOF bicycle (module docstring).

    Parameters
    ----------
    env : the env whose observation it reads (scales, vehicle and motor are taken from
        it; :meth:`bind` rebinds to another env, as :func:`otd_gym.evaluate.evaluate` does)
    horizon_s : prediction horizon [s], in [0.3, 2]
    n_steps : prediction steps over the horizon (the first is one control step long, the
        others share the rest equally), integer in [2, 50]
    n_blocks : torque blocks (move blocking; block 0 is the first step), integer in
        [1, n_steps]
    q_r, q_beta, q_u, q_td, lam_e, q_dT : cost weights (module docstring), >= 0 (q_r > 0);
        ``q_r`` is the yaw weight at zero lateral friction utilisation
    q_r_sat : the yaw weight at full lateral utilisation (module docstring), > 0
    n_facets : sides of the friction polygon of the later blocks, even integer in [4, 32]
    rho_slack : price of the friction slack per N of violation [1/N] (the quadratic part
        is ``rho_slack / 100`` [1/N^2]), > 0
    band_kmh : half-width of the speed band [km/h], in [0, 100]
    rho_u : price of the speed band's slack per m/s [1/(m/s)] (the quadratic part is
        ``10 rho_u`` [1/(m/s)^2]), in [0, 1e9] (0: no band)
    """

    name = "mpc"

    def __init__(self, env: Any, horizon_s: float = 0.5, n_steps: int = 9, n_blocks: int = 4,
                 q_r: float = 1.0e8, q_r_sat: float = 1.0e6, q_beta: float = 1.0 / 0.05**2,
                 q_u: float = 1.0 / 0.5**2, q_td: float = 1.0 / 100.0**2,
                 lam_e: float = 1.0e-2, q_dT: float = 1.0 / 200.0**2,
                 n_facets: int = 16, rho_slack: float = 10.0, band_kmh: float = 1.0,
                 rho_u: float = 3.0e3) -> None:
        for name, val, lo, hi in (("n_steps", n_steps, 2, 50), ("n_facets", n_facets, 4, 32)):
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or not lo <= val <= hi:
                raise ValueError(f"MPC {name} = {val!r}; allowed: an integer in [{lo}, {hi}]")
        if n_facets % 2:
            raise ValueError(f"MPC n_facets = {n_facets!r}; allowed: an even integer in [4, 32]")
        if (isinstance(n_blocks, bool) or not isinstance(n_blocks, (int, np.integer))
                or not 1 <= n_blocks <= n_steps):
            raise ValueError(f"MPC n_blocks = {n_blocks!r}; allowed: an integer in [1, n_steps = {n_steps}]")
        self.horizon_s = _check_num("horizon_s", horizon_s, 0.3, 2.0)
        self.q_r = _check_num("q_r", q_r, 0.0, 1e12, lo_open=True)
        self.q_r_sat = _check_num("q_r_sat", q_r_sat, 0.0, 1e12, lo_open=True)
        self.q_beta = _check_num("q_beta", q_beta, 0.0, 1e12)
        self.q_u = _check_num("q_u", q_u, 0.0, 1e12)
        self.q_td = _check_num("q_td", q_td, 0.0, 1e6)
        self.lam_e = _check_num("lam_e", lam_e, 0.0, 1e6)
        self.q_dT = _check_num("q_dT", q_dT, 0.0, 1e6)
        self.rho_slack = _check_num("rho_slack", rho_slack, 0.0, 1e9, lo_open=True)
        self.band_kmh = _check_num("band_kmh", band_kmh, 0.0, 100.0)
        self.rho_u = _check_num("rho_u", rho_u, 0.0, 1e9)
        self.n_steps, self.n_blocks, self.n_facets = int(n_steps), int(n_blocks), int(n_facets)
        self.bind(env)

    # -- set-up ----------------------------------------------------------------------------
    def bind(self, env: Any) -> None:
        """Read the car, the motor and the observation scales from ``env`` and set up the QP."""
        Baseline.__init__(self, env)
        cfg = self.cfg
        v = cfg.vehicle
        self.dt = float(cfg.control_dt)
        if self.horizon_s <= self.dt:
            raise ValueError(f"MPC horizon_s = {self.horizon_s!r}; allowed: longer than the "
                             f"control step {self.dt} s")
        self.m, self.iz, self.a, self.b = v.mass, v.yaw_inertia, v.a, v.b
        self.track, self.rw = v.track, v.wheel_radius
        self.m_eq = v.mass + 4.0 * v.wheel_inertia / v.wheel_radius**2
        self.cda = 0.5 * v.air_density * v.drag_coefficient * v.frontal_area
        self.f_roll = v.mass * G * v.rolling_resistance
        self.refv = reference_vector(v, cfg.tyre)
        self.table = economy_split(cfg.motor)
        self.k_copper_w = 2.0 * float(getattr(cfg.motor, "k_copper", 0.08)) / self.gear**2
        self.h_curv = 0.1 * float(self.table.torque_max) * self.gear
        # prediction grid: the first step is the control step (the action applied now)
        n = self.n_steps
        rest = (self.horizon_s - self.dt) / (n - 1)
        self.h = np.array([self.dt] + [rest] * (n - 1))
        self.t_mid = np.cumsum(self.h) - 0.5 * self.h  # [s] midpoints of the steps
        self.t_end = np.cumsum(self.h)
        # blocks: block 0 is step 0; the other steps split as evenly as possible
        nb = self.n_blocks
        blk = np.zeros(n, dtype=int)
        if nb > 1:
            edges = np.linspace(1, n, nb).round().astype(int)
            for b in range(1, nb):
                blk[edges[b - 1]:(edges[b] if b < nb - 1 else n)] = b
        self.blk = blk
        if len(set(blk.tolist())) != nb:  # cannot happen for 1 <= nb <= n (spacing >= 1)
            raise RuntimeError(f"empty torque block for n_steps = {n}, n_blocks = {nb}")
        self.block_start = np.array([int(np.argmax(blk == b)) for b in range(nb)])
        self.block_dur = np.array([self.h[blk == b].sum() for b in range(nb)])
        self.kM = self.track / (2.0 * self.rw) * np.array([-1.0, 1.0, -1.0, 1.0])  # M_z per N m
        th = np.pi / self.n_facets + 2.0 * np.pi * np.arange(self.n_facets) / self.n_facets
        self.fc, self.fs = np.cos(th), np.sin(th)
        k = np.zeros(N_K)
        k[K_M], k[K_IZ], k[K_A], k[K_B], k[K_RW] = v.mass, v.yaw_inertia, v.a, v.b, v.wheel_radius
        k[K_MEQ], k[K_CDA], k[K_FROLL] = self.m_eq, self.cda, self.f_roll
        k[K_GEAR], k[K_ETA] = self.gear, self.eta_g
        k[K_BY], k[K_CY], k[K_EY] = cfg.tyre.by, cfg.tyre.cy, cfg.tyre.ey
        k[K_KCU], k[K_HCURV], k[K_TRACK] = self.k_copper_w, self.h_curv, v.track
        k[K_QR], k[K_QB], k[K_QU], k[K_QTD] = self.q_r, self.q_beta, self.q_u, self.q_td
        k[K_LAM], k[K_QDT], k[K_RHO], k[K_UMIN] = self.lam_e, self.q_dT, self.rho_slack, U_MIN_CONTROL
        k[K_BX], k[K_CX], k[K_EX] = cfg.tyre.bx, cfg.tyre.cx, cfg.tyre.ex
        k[K_QRSAT], k[K_EBAND], k[K_RHOU] = self.q_r_sat, self.band_kmh / 3.6, self.rho_u
        self._consts = k
        self._setup_qp()
        self.reset()

    def reset(self) -> None:
        """Forget the previous step (torques, disturbance estimate, warm start)."""
        self.t_prev = None
        self.f_dist = 0.0
        self.last_z = None
        self.last_status = ""
        self.last_solve_iter = 0

    def _setup_qp(self) -> None:
        nb, nf = self.n_blocks, self.n_facets
        nt = 4 * nb
        self.nt, self.nz = nt, 2 * nt + 5  # z = (T / T_SCALE, s, p / P_SCALE, s_u / U_SCALE)
        # P pattern: full upper triangle over the torques, diagonal over the slacks
        pr, pc = np.triu_indices(nt)
        pr = np.concatenate([pr, np.arange(nt, nt + 4), [2 * nt + 4]])
        pc = np.concatenate([pc, np.arange(nt, nt + 4), [2 * nt + 4]])
        self._p_rows, self._p_cols = pr, pc
        # A rows: [torque box (nt); slack >= 0 (4); polygon (nb * 4 * nf); epigraph (2 nt);
        # speed band (2 n_steps); s_u >= 0 (1)],
        # in the modal coordinates: a row that touches one torque of block b
        # touches all four coordinates of block b
        def blk_cols(b: int) -> list[int]:
            return [4 * b + w for w in range(4)]

        rows, cols = [], []
        for k in range(nt):  # torque box
            rows.append(np.full(4, k))
            cols.append(np.array(blk_cols(k // 4)))
        rows.append(nt + np.arange(4))  # slack >= 0
        cols.append(nt + np.arange(4))
        r0 = nt + 4
        for b in range(nb):
            for i in range(4):
                for j in range(nf):
                    row = r0 + (b * 4 + i) * nf + j
                    cs = [c for bb in range(b + 1) for c in blk_cols(bb)] + [nt + i]
                    rows.append(np.full(len(cs), row))
                    cols.append(np.array(cs))
        r1 = r0 + nb * 4 * nf
        for k in range(nt):  # epigraph of the wheel's battery power: p >= s_side T
            for side in range(2):
                rows.append(np.full(5, r1 + 2 * k + side))
                cols.append(np.array(blk_cols(k // 4) + [nt + 4 + k]))
        r2, isu = r1 + 2 * nt, 2 * nt + 4
        for k in range(self.n_steps):  # speed band at each step end: the blocks so far and s_u
            cs = [c for bb in range(int(self.blk[k]) + 1) for c in blk_cols(bb)] + [isu]
            for side in range(2):
                rows.append(np.full(len(cs), r2 + 2 * k + side))
                cols.append(np.array(cs))
        rows.append(np.array([r2 + 2 * self.n_steps]))  # s_u >= 0
        cols.append(np.array([isu]))
        self._a_rows = np.concatenate(rows)
        self._a_cols = np.concatenate(cols)
        self.n_con = r2 + 2 * self.n_steps + 1
        self._P = np.zeros((self.nz, self.nz))
        self._q = np.zeros(self.nz)
        self._A = np.zeros((self.n_con, self.nz))
        self._l = np.zeros(self.n_con)
        self._u = np.zeros(self.n_con)
        self._info = np.zeros(N_INFO)
        self._pmap = self._csc_order(self._p_rows, self._p_cols, self.nz, self.nz)
        self._amap = self._csc_order(self._a_rows, self._a_cols, self.n_con, self.nz)
        # placeholder values (diagonally dominant, no structural zero); the first step updates them
        P = sparse.csc_matrix((np.where(pr == pc, 1.0, 1e-9), (pr, pc)), shape=(self.nz, self.nz))
        A = sparse.csc_matrix((np.ones(len(self._a_rows)), (self._a_rows, self._a_cols)),
                              shape=(self.n_con, self.nz))
        self.solver = osqp.OSQP()
        self.solver.setup(P, np.zeros(self.nz), A, -np.ones(self.n_con), np.ones(self.n_con),
                          verbose=False, warm_starting=True, polishing=True, eps_abs=1e-3,
                          eps_rel=1e-3, max_iter=4000, adaptive_rho=True, check_termination=10)

    @staticmethod
    def _csc_order(rows: np.ndarray, cols: np.ndarray, nr: int, nc: int) -> np.ndarray:
        """Permutation taking entries given in (rows, cols) order to CSC data order."""
        m = sparse.csc_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)), shape=(nr, nc))
        m.sort_indices()
        order = m.data.astype(int) - 1
        if len(order) != len(rows):
            raise RuntimeError("duplicate entries in the QP pattern")
        return order

    # -- the controller --------------------------------------------------------------------
    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        if np.ndim(obs) == 2 and np.shape(obs)[0] > 1:
            raise ValueError(f"MPC controls one car (it keeps its previous torques and warm "
                             f"start); got a batch of {np.shape(obs)[0]} observations; allowed: 1")
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset()
        return super().predict(obs, state, episode_start, deterministic)

    def kernel_input(self, o: dict[str, np.ndarray]) -> np.ndarray:
        """The observation's quantities (SI) and this controller's memory as the kernel's ``x``."""
        W = S.WHEELS
        x = np.empty(N_X)
        x[X_U], x[X_BETA], x[X_R] = o["speed"], o["sideslip"], o["yaw_rate"]
        x[X_AY], x[X_TD] = o["accel_y"], o["driver_torque_demand"]
        x[X_REGEN] = 1.0 if o["regen"] > 0.5 else 0.0
        x[X_FDIST] = self.f_dist
        x[X_HASPREV] = 0.0 if self.t_prev is None else 1.0
        x[X_TPREV:X_TPREV + 4] = 0.0 if self.t_prev is None else self.t_prev
        for i, w in enumerate(W):
            x[X_FZ + i] = o[f"load_{w}"]
            x[X_MU + i] = o[f"mu_{w}"]
            x[X_OMEGA + i] = o[f"wheel_speed_{w}"] / self.rw
            x[X_TMAX + i] = o[f"motor_torque_max_{w}"]
            x[X_TGEN + i] = o[f"motor_regen_max_{w}"]
            x[X_ALPHA + i] = o[f"slip_angle_{w}"]
        x[X_STEER:X_STEER + 3] = (o["steer"], o["steer_0.25s"], o["steer_0.5s"])
        x[X_SREF:X_SREF + 4] = (o["speed_ref"], o["speed_ref_0.5s"], o["speed_ref_1s"],
                                o["speed_ref_2s"])
        for i, w in enumerate(W):
            x[X_KAPPA + i] = o[f"slip_ratio_{w}"]
        return x

    def nominal_moment(self) -> np.ndarray:
        """The direct yaw moment [N m] of each prediction step along which the tyre model is
        linearised: the previous plan's, one control step on (its last block held; zero
        before the first solution)."""
        out = np.zeros(self.n_steps)
        if self.last_z is None:
            return out
        m_blk = self.qp_torques(self.last_z) @ self.kM
        edges = np.concatenate([[0.0], np.cumsum(self.block_dur)])
        b = np.searchsorted(edges, self.t_mid + self.dt, side="right") - 1
        return m_blk[np.clip(b, 0, self.n_blocks - 1)]

    def qp_data(self, o: dict[str, np.ndarray]) -> dict[str, Any]:
        """Linearise at the observed state and build the QP (:func:`qp_kernel`).

        Returns ``P`` (dense, symmetric), ``q``, ``A`` (dense), ``l``, ``u`` in the QP's
        variables ``z = (T / T_SCALE, s, p / P_SCALE)``, and ``lo``, ``hi`` (torque bounds),
        ``te`` (economy split) [N m], ``cap`` (mu Fz), ``fy_est`` [N], ``cf``, ``cr``
        [N/rad] (tangent axle stiffnesses, first prediction step), ``f_res`` [N].
        """
        tb = self.table
        qp_kernel(self.kernel_input(o), self._consts, self.nominal_moment(), self.refv, self.h,
                  self.t_mid, self.t_end,
                  self.blk, self.block_start, self.block_dur, self.fc, self.fs, tb.p, tb.envelope,
                  tb.loss, tb.speed_max, tb.torque_max, self._P, self._q, self._A, self._l,
                  self._u, self._info)
        inf = self._info
        return {"P": self._P, "q": self._q, "A": self._A, "l": self._l, "u": self._u,
                "lo": inf[I_LO:I_LO + 4].copy(), "hi": inf[I_HI:I_HI + 4].copy(),
                "te": inf[I_TE:I_TE + 4].copy(), "cap": inf[I_CAP:I_CAP + 4].copy(),
                "fy_est": inf[I_FY:I_FY + 4].copy(), "cf": inf[I_CF], "cr": inf[I_CR],
                "f_res": inf[I_FRES], "eta": inf[I_ETA], "q_r_eff": inf[I_QR]}

    def solve(self, o: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, Any]]:
        """Build, update and solve the QP; returns all blocks' torques (nb, 4) [N m] and the data."""
        d = self.qp_data(o)
        Px = d["P"][self._p_rows, self._p_cols][self._pmap]
        Ax = d["A"][self._a_rows, self._a_cols][self._amap]
        self.solver.update(q=d["q"], l=d["l"], u=d["u"], Px=Px, Ax=Ax)
        if self.last_z is not None:
            z0 = self.last_z.copy()
            z0[:self.nt - 4] = self.last_z[4:self.nt]  # shift by one block
            z0[self.nt + 4:2 * self.nt] = self.last_z[self.nt + 8:2 * self.nt + 4]
            self.solver.warm_start(x=z0)
        else:  # cold start: from the economy split of the demand, every block
            y = HADAMARD.T @ np.clip(d["te"], d["lo"], d["hi"]) / T_SCALE
            z0 = np.zeros(self.nz)
            z0[:self.nt] = np.tile(y, self.n_blocks)
            self.solver.warm_start(x=z0, y=np.zeros(self.n_con))
        res = self.solver.solve(raise_error=False)
        self.last_status = str(res.info.status)
        self.last_solve_iter = int(res.info.iter)
        z = res.x
        lo0, hi0 = self.applied_bounds(d)
        if z is None or not np.all(np.isfinite(z)):
            # no usable solution: the economy split within the hard limits
            self.last_z = None
            return np.tile(np.clip(d["te"], lo0, hi0), (self.n_blocks, 1)), d
        self.last_z = z
        t = np.clip(self.qp_torques(z), d["lo"], d["hi"])
        # the applied block within the hard limits whatever the solver's accuracy
        t[0] = np.clip(t[0], lo0, hi0)
        return t, d

    def qp_torques(self, z: np.ndarray) -> np.ndarray:
        """The wheel torques (n_blocks, 4) [N m] of a QP solution ``z`` (modal coordinates)."""
        return z[:self.nt].reshape(self.n_blocks, 4) @ HADAMARD.T * T_SCALE

    def applied_bounds(self, d: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """Bounds [N m] of the applied block: the motor envelope and the friction circle at
        the estimated lateral force, ``|T| / r_w <= sqrt((mu Fz)^2 - Fy^2)`` (eq. 21; no
        slack: a wheel whose lateral force alone is beyond the circle gets no torque)."""
        room = np.sqrt(np.maximum(d["cap"] ** 2 - d["fy_est"] ** 2, 0.0)) * self.rw
        return np.maximum(d["lo"], -room), np.minimum(d["hi"], room)

    def wheel_torques(self, o: dict[str, np.ndarray]) -> np.ndarray:
        # disturbance estimate from the last step's torques and the measured u' = a_x + v r
        if self.t_prev is not None:
            u = float(o["speed"])
            v = u * math.tan(float(o["sideslip"]))
            du = float(o["accel_x"]) + v * float(o["yaw_rate"])
            f_model = self.cda * u * abs(u) + (self.f_roll if u > 0.05 else 0.0)
            f_meas = self.t_prev.sum() / self.rw - self.m_eq * du - f_model
            alpha = self.dt / (0.25 + self.dt)
            self.f_dist += alpha * (f_meas - self.f_dist)
        t, _ = self.solve(o)
        self.t_prev = t[0].copy()
        return t[0].copy()


__all__ = ["MPC"]
