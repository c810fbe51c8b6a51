"""The batched env core: one compiled call per control step for the whole batch.

``EnvCore`` owns the arrays of a batch of N cars (state, scenario profiles, outputs) and
calls :func:`env_step`, which validates the actions, integrates the plant
(:func:`otd_gym.physics.vehicle.integrate`) and then, per car, updates the references,
the driver and yaw-moment demands, the metrics, the reward terms, the observation and the
info vector. The single env is this core with N = 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from otd_gym import metrics as M
from otd_gym.control.driver import DriverParams, driver_torque, driver_vector
from otd_gym.control.reference import (
    YawControlParams,
    desired_motion,
    lqr_gain_table,
    reference_vector,
    yaw_moment_demand,
)
from otd_gym.envs import layout as L
from otd_gym.params import G, MotorParams, SimParams, TyreParams, VehicleParams
from otd_gym.physics import vehicle as V
from otd_gym.physics.motor import MotorModel


def __getattr__(name: str) -> object:
    """The layout constants stay readable from here for existing importers (``C.C_TD``,
    ``C.I_U``, ``C.CP_TPEAK``, ...); they are defined in :mod:`otd_gym.envs.layout`."""
    if name.isupper() and hasattr(L, name):
        return getattr(L, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# Argument bundles of the compiled calls (plain tuples: numba types them as fast as single
# arguments; the Python side builds them per call from the EnvCore's arrays, so an array that
# is replaced or grown is picked up):
#   plant    (p, envelope, loss, speed_max, torque_max, n_sub, h, regen)  the car and motors
#   control  (dv, refv, gains, cp, obs_scale)  driver, yaw controller, reward/observation constants
#   scenario (length, vref, steer, band_lo, band_hi, sm, path, road)  per-car profiles
#   cars     (state, kidx, mu, avail, active, v_offset)  per-car state and inputs
#   out      (obs, obs_si, info, reward, terms, terminated, truncated, speed_hist)  per-car outputs


@njit(cache=True)
def _huber(x: float) -> float:
    ax = abs(x)
    return x * x if ax <= 1.0 else 2.0 * ax - 1.0


@njit(cache=True)
def _interp_uniform(y: np.ndarray, n: int, x0: float, dx: float, x: float) -> float:
    f = (x - x0) / dx
    if f <= 0.0:
        return y[0]
    if f >= n - 1:
        return y[n - 1]
    i = int(f)
    w = f - i
    return y[i] * (1.0 - w) + y[i + 1] * w


@njit(cache=True)
def _road_at(path: np.ndarray, n: int, ds: float, col: int, s: float) -> float:
    """Column ``col`` of a road table (``layout.RT_*``) at distance ``s`` [m], linear
    between grid points, held beyond the ends."""
    f = s / ds
    if f <= 0.0:
        return path[col]
    if f >= n - 1:
        return path[(n - 1) * L.RT_N + col]
    i = int(f)
    w = f - i
    return path[i * L.RT_N + col] * (1.0 - w) + path[(i + 1) * L.RT_N + col] * w


@njit(cache=True)
def _pursuit(st: np.ndarray, p: np.ndarray, xt: float, yt: float) -> float:
    """Kinematic pure-pursuit steer [rad] toward the target point (xt, yt): ``atan(2 L
    sin(alpha) / l_d)`` with ``alpha`` the angle, seen from the rear axle, between the
    heading and the target, limited to +-0.6 rad."""
    psi = st[V.S_PSI]
    a, b = p[V.P_A], p[V.P_B]
    xr, yr = st[V.S_X] - b * math.cos(psi), st[V.S_Y] - b * math.sin(psi)
    ddx, ddy = xt - xr, yt - yr
    alpha = math.atan2(ddy, ddx) - psi
    dist = math.sqrt(ddx * ddx + ddy * ddy)
    d = math.atan(2.0 * (a + b) * math.sin(alpha) / max(dist, 0.1))
    return min(max(d, -0.6), 0.6)


@njit(cache=True)
def pursuit_steer(st: np.ndarray, p: np.ndarray, sm: np.ndarray, path: np.ndarray) -> float:
    """Pure-pursuit steer [rad] toward the path point a preview distance ahead.

    The preview distance is ``max(preview_min, u preview_s)`` from the front axle. The path
    is ``y(x)`` on a uniform grid (``SM_PATH_MODE`` 0: the target is that far ahead in x)
    or a road table along the distance (mode 1: the target is the centre-line point that
    far ahead of the front axle's station, so the road may turn any angle)."""
    n = int(sm[L.SM_PATH_N])
    x0, dx = sm[L.SM_PATH_X0], sm[L.SM_PATH_DX]
    ld = max(sm[L.SM_PREVIEW_MIN], abs(st[V.S_U]) * sm[L.SM_PREVIEW_S])
    if sm[L.SM_PATH_MODE] > 0:
        s_t = st[L.C_STATION] + p[V.P_A] + ld
        return _pursuit(st, p, _road_at(path, n, dx, L.RT_X, s_t), _road_at(path, n, dx, L.RT_Y, s_t))
    xt = st[V.S_X] + p[V.P_A] * math.cos(st[V.S_PSI]) + ld
    return _pursuit(st, p, xt, _interp_uniform(path, n, x0, dx, xt))


@njit(cache=True)
def road_station(st: np.ndarray, sm: np.ndarray, path: np.ndarray) -> None:
    """Project the car's centre of gravity onto the road's centre line (a road table),
    searching the segments from 1 m behind to 2 m ahead of its last station (a car moves
    less than a metre per control step). Writes ``C_STATION`` [m], the nearest centre-line point and heading (``C_XD``,
    ``C_YD``, ``C_PSID``) and the signed lateral offset from it (``C_ELAT``, left > 0)."""
    n = int(sm[L.SM_PATH_N])
    ds = sm[L.SM_PATH_DX]
    x, y = st[V.S_X], st[V.S_Y]
    j0 = int(st[L.C_STATION] / ds)
    lo = max(0, j0 - 2)  # a car moves less than 1 m per control step: 2 m ahead is enough
    hi = min(n - 2, j0 + 1 + int(2.0 / ds))
    best, bj, bt = 1e300, lo, 0.0
    for j in range(lo, hi + 1):
        xa, ya = path[j * L.RT_N + L.RT_X], path[j * L.RT_N + L.RT_Y]
        ex = path[(j + 1) * L.RT_N + L.RT_X] - xa
        ey = path[(j + 1) * L.RT_N + L.RT_Y] - ya
        l2 = ex * ex + ey * ey
        t = ((x - xa) * ex + (y - ya) * ey) / l2 if l2 > 0.0 else 0.0
        t = min(max(t, 0.0), 1.0)
        qx, qy = x - (xa + t * ex), y - (ya + t * ey)
        d2 = qx * qx + qy * qy
        if d2 < best:
            best, bj, bt = d2, j, t
    s = (bj + bt) * ds
    xd = _road_at(path, n, ds, L.RT_X, s)
    yd = _road_at(path, n, ds, L.RT_Y, s)
    psid = _road_at(path, n, ds, L.RT_PSI, s)
    st[L.C_STATION], st[L.C_XD], st[L.C_YD], st[L.C_PSID] = s, xd, yd, psid
    st[L.C_ELAT] = -(x - xd) * math.sin(psid) + (y - yd) * math.cos(psid)


@njit(cache=True)
def road_inputs(st: np.ndarray, p: np.ndarray, sm: np.ndarray, path: np.ndarray, mu: np.ndarray) -> None:
    """What the road gives the car at its station (a road table): the station itself
    (:func:`road_station`), each wheel's mu at the wheel's own station (front axle ``+a``,
    rear ``-b``; with ``SM_ROAD_MU``) and the grade under the car (``S_SIN_GRADE``)."""
    road_station(st, sm, path)
    n = int(sm[L.SM_PATH_N])
    ds = sm[L.SM_PATH_DX]
    s = st[L.C_STATION]
    if sm[L.SM_ROAD_MU] > 0:
        for i in range(4):
            mu[i] = _road_at(path, n, ds, L.RT_MU, s + (p[V.P_A] if i < 2 else -p[V.P_B]))
    st[V.S_SIN_GRADE] = _road_at(path, n, ds, L.RT_SIN_GRADE, s)


@njit(cache=True)
def _segment(road: np.ndarray, n: int, x: float) -> int:
    """The friction table's segment (``road[0, j]`` its start x [m]) that holds ``x``."""
    j = 0
    while j + 1 < n and road[0, j + 1] <= x:
        j += 1
    return j


@njit(cache=True)
def road_mu(st: np.ndarray, p: np.ndarray, sm: np.ndarray, road: np.ndarray, mu: np.ndarray) -> None:
    """Each wheel's mu from the road table: ``road[0, j]`` the start x [m] of segment j,
    ``road[1, j]`` / ``road[2, j]`` its mu on the left (FL, RL) / right (FR, RR) side."""
    n = int(sm[L.SM_ROAD_N])
    c = math.cos(st[V.S_PSI])
    for i in range(4):
        xw = st[V.S_X] + (p[V.P_A] if i < 2 else -p[V.P_B]) * c
        mu[i] = road[1 + (i % 2), _segment(road, n, xw)]


# ---- the parts of a step, in the order post_step calls them -------------------------------
@njit(cache=True)
def scenario_inputs(st: np.ndarray, p: np.ndarray, cp: np.ndarray, kidx: int, steer: np.ndarray,
                    mu: np.ndarray, sm: np.ndarray, path: np.ndarray, road: np.ndarray) -> float:
    """The road and the steer at step ``kidx``; returns the front-wheel steer [rad].

    On a route (``sm[SM_PATH_MODE]``, a road table along the distance) the station, the
    wheels' mu and the grade come from :func:`road_inputs`; with a friction table along x
    (``sm[SM_ROAD_N] > 0``) each wheel's mu is set from its position along x; with a path
    (``sm[SM_PATH_ON]``) the steer of the coming step is the path-following driver's
    (:func:`pursuit_steer`), written into ``steer`` and held over the steer preview (the
    held value is what the observation previews)."""
    if sm[L.SM_PATH_MODE] > 0:
        road_inputs(st, p, sm, path, mu)
    elif sm[L.SM_ROAD_N] > 0:
        road_mu(st, p, sm, road, mu)
    if sm[L.SM_PATH_ON] > 0:
        d = pursuit_steer(st, p, sm, path)
        hold = min(steer.size, kidx + int(cp[L.CP_PS2]) + 1)
        for j in range(kidx, hold):
            steer[j] = d
    return steer[kidx]


@njit(cache=True)
def reference(st: np.ndarray, refv: np.ndarray, cp: np.ndarray, mu: np.ndarray, delta: float,
              first: bool, on_road: bool) -> tuple[float, float]:
    """Desired yaw rate and sideslip (2-DOF reference at the actual speed and the mean mu
    of the four wheels), the desired path (the reference model's motion integrated at the
    actual speed, trapezoidal in heading) and the lateral error to it. Writes ``C_RREF``,
    ``C_BREF``, ``C_XD``, ``C_YD``, ``C_PSID``, ``C_ELAT``; returns ``(r_d, beta_d)``.
    ``on_road``: the desired path is the road's centre line, already written by
    :func:`road_station`."""
    dt = cp[L.CP_DT]
    u = st[V.S_U]
    mu_mean = 0.25 * (mu[0] + mu[1] + mu[2] + mu[3])
    r_d, beta_d = desired_motion(refv, u, delta, mu_mean)
    if on_road:
        st[L.C_RREF], st[L.C_BREF] = r_d, beta_d
        return r_d, beta_d
    if first:  # the desired path starts where the car is, along x
        st[L.C_XD], st[L.C_YD], st[L.C_PSID] = st[V.S_X], st[V.S_Y], 0.0
    else:
        psi_mid = st[L.C_PSID] + 0.5 * dt * (st[L.C_RREF] + r_d)
        st[L.C_XD] += dt * u * math.cos(psi_mid + beta_d)
        st[L.C_YD] += dt * u * math.sin(psi_mid + beta_d)
        st[L.C_PSID] += dt * (st[L.C_RREF] + r_d) * 0.5
    psid = st[L.C_PSID]
    # the car's offset from the desired point, normal to the desired heading (left > 0)
    e_lat = -(st[V.S_X] - st[L.C_XD]) * math.sin(psid) + (st[V.S_Y] - st[L.C_YD]) * math.cos(psid)
    st[L.C_RREF], st[L.C_BREF], st[L.C_ELAT] = r_d, beta_d, e_lat
    return r_d, beta_d


@njit(cache=True)
def driver_demand(st: np.ndarray, p: np.ndarray, dv: np.ndarray, cp: np.ndarray, vref: np.ndarray,
                  kidx: int, voff: float, first: bool) -> float:
    """The longitudinal driver's total wheel-torque demand Td [N m] for the coming step,
    limited to what the four motors give at their speeds (motoring: ``T_max beta_g eta_g``
    each; generating: ``T_gen beta_g / eta_g``). ``voff`` [m/s] shifts the target speed (a
    residual's speed-target correction), never at a standstill. Writes ``C_TD``, ``C_DRV_I``
    and the plant's hill-hold request ``S_HOLD``: 1 while the trace stands still (its speed
    now is 0), else 0 (the hold itself: :func:`otd_gym.physics.vehicle.hold_substep`)."""
    gear, eta_g = p[V.P_GEAR], p[V.P_ETA_G]
    td_max = 0.0
    td_min = 0.0
    for i in range(4):
        td_max += st[V.S_TMAX + i] * gear * eta_g
        td_min -= st[V.S_TGEN + i] * gear / eta_g
    v_now = vref[kidx]
    v_ahead = vref[min(kidx + int(cp[L.CP_LOOK]), vref.size - 1)]
    integ = 0.0 if first else st[L.C_DRV_I]
    vo = voff if (v_now > 0.0 and v_ahead > 0.0) else 0.0
    td, integ = driver_torque(dv, st[V.S_U], max(v_now + vo, 0.0), max(v_ahead + vo, 0.0), cp[L.CP_LOOK_S],
                              integ, 0.0 if first else cp[L.CP_DT], td_min, td_max,
                              p[V.P_M] * G * st[V.S_SIN_GRADE])
    st[L.C_TD], st[L.C_DRV_I] = td, integ
    st[V.S_HOLD] = 1.0 if v_now <= 0.0 else 0.0
    return td


@njit(cache=True)
def yaw_moment(st: np.ndarray, p: np.ndarray, refv: np.ndarray, gains: np.ndarray, mu: np.ndarray,
               delta: float, beta: float, r_d: float, beta_d: float) -> float:
    """The upper layer's yaw-moment demand [N m] (feedforward + scheduled LQR), limited to
    what the wheels can give at the track: per wheel the smaller of the motor's force
    ``T_max beta_g eta_g / r_w`` and the friction ``mu F_z``, times half the track.
    Writes ``C_MYAW``."""
    myaw = yaw_moment_demand(refv, gains, st[V.S_U], delta, beta, st[V.S_R], r_d, beta_d)
    gear, eta_g, rw = p[V.P_GEAR], p[V.P_ETA_G], p[V.P_RW]
    m_lim = 0.0
    for i in range(4):
        m_lim += min(st[V.S_TMAX + i] * gear * eta_g / rw, mu[i] * st[V.S_FZ + i])
    m_lim *= 0.5 * p[V.P_TRACK]
    myaw = min(max(myaw, -m_lim), m_lim)
    st[L.C_MYAW] = myaw
    return myaw


@njit(cache=True)
def reward_terms(terms: np.ndarray, cp: np.ndarray, st: np.ndarray, v_now: float, lo: float, hi: float,
                 beta: float, kidx: int, length: int, first: bool) -> tuple[float, bool, bool]:
    """The reward terms (``REWARD_TERMS``, each <= 0 except regenerated energy and progress
    ahead of the trace) into ``terms``; returns ``(reward, terminated, truncated)``.
    Terminated on loss of control (``|beta| > beta_lim`` above 2 m/s), truncated at the end
    of the scenario; at reset (``first``) every term is 0."""
    u, r = st[V.S_U], st[V.S_R]
    terms[0] = -st[V.S_P_BATT] / cp[L.CP_P_REF]  # energy
    terms[1] = -_huber((u - v_now) / cp[L.CP_V_SCALE])  # speed
    terms[2] = -_huber((r - st[L.C_RREF]) / cp[L.CP_R_SCALE])  # yaw
    terms[3] = -_huber(beta / cp[L.CP_B_SCALE])  # sideslip
    terminated = (not first) and abs(beta) > cp[L.CP_BETA_LIM] and u > 2.0
    truncated = (not first) and (not terminated) and kidx >= length
    terms[4] = -1.0 if terminated else 0.0  # termination
    terms[5] = -1.0 if (u < lo or u > hi) else 0.0  # trace: outside the tolerance band
    terms[6] = (u - v_now) / cp[L.CP_V_SCALE]  # progress: ahead of (> 0) or behind the trace
    if first:
        terms[:] = 0.0
    rew = (cp[L.CP_W_E] * terms[0] + cp[L.CP_W_V] * terms[1] + cp[L.CP_W_R] * terms[2]
           + cp[L.CP_W_B] * terms[3] + cp[L.CP_W_T] * terms[4] + cp[L.CP_W_TR] * terms[5]
           + cp[L.CP_W_PG] * terms[6])
    return rew, terminated, truncated


@njit(cache=True)
def write_info(info: np.ndarray, st: np.ndarray, dt: float, kidx: int, v_now: float, delta: float,
               beta: float) -> None:
    """The info vector (SI, layout ``I_*``) from the state after the step's parts."""
    info[L.I_T] = kidx * dt
    info[L.I_U] = st[V.S_U]
    info[L.I_UREF] = v_now
    info[L.I_R] = st[V.S_R]
    info[L.I_RREF] = st[L.C_RREF]
    info[L.I_B] = beta
    info[L.I_BREF] = st[L.C_BREF]
    info[L.I_AX] = st[V.S_AX]
    info[L.I_AY] = st[V.S_AY]
    info[L.I_X] = st[V.S_X]
    info[L.I_Y] = st[V.S_Y]
    info[L.I_XD] = st[L.C_XD]
    info[L.I_YD] = st[L.C_YD]
    info[L.I_TD] = st[L.C_TD]
    info[L.I_MYAW] = st[L.C_MYAW]
    info[L.I_PB] = st[V.S_P_BATT]
    info[L.I_EB] = st[V.S_E_BATT]  # zeroed at reset: net since reset
    info[L.I_DELTA] = delta
    info[L.I_ELAT] = st[L.C_ELAT]
    info[L.I_PSI] = st[V.S_PSI]
    info[L.I_STATION] = st[L.C_STATION]
    sg = st[V.S_SIN_GRADE]
    info[L.I_GRADE] = 100.0 * sg / math.sqrt(max(1.0 - sg * sg, 1e-12))
    info[L.I_EPOT] = st[V.S_E_GRADE]
    for i in range(4):
        info[L.I_TQ + i] = st[V.S_TQ_MEAN + i]
        info[L.I_TMAX + i] = st[V.S_TMAX + i]
        info[L.I_TGEN + i] = st[V.S_TGEN + i]
        info[L.I_OMEGA + i] = st[V.S_OMEGA + i]
        info[L.I_FZ + i] = st[V.S_FZ + i]


@njit(cache=True)
def observe(obs: np.ndarray, si: np.ndarray, obs_scale: np.ndarray, cp: np.ndarray, info: np.ndarray,
            st: np.ndarray, p: np.ndarray, vref: np.ndarray, steer: np.ndarray, mu: np.ndarray, kidx: int,
            length: int, regen: bool, lo: np.ndarray, hi: np.ndarray, sm: np.ndarray, path: np.ndarray,
            road: np.ndarray) -> None:
    """The observation: each field of ``layout.OBS_FIELDS`` (and, when ``obs`` is longer,
    of ``PREVIEW_FIELDS``: :func:`observe_ahead`) as its SI quantity (into ``si``, from the
    info vector, the state and the scenario previews) over its scale from the same table
    (``obs_scale``), clipped to the observation bound (into ``obs``)."""
    n_ref = vref.size - 1
    si[L.O_SPEED] = info[L.I_U]
    si[L.O_SPEED_REF] = info[L.I_UREF]
    si[L.O_SPEED_REF_0_5S] = vref[min(kidx + int(cp[L.CP_PV1]), n_ref)]
    si[L.O_SPEED_REF_1S] = vref[min(kidx + int(cp[L.CP_PV2]), n_ref)]
    si[L.O_SPEED_REF_2S] = vref[min(kidx + int(cp[L.CP_PV3]), n_ref)]
    si[L.O_STEER] = info[L.I_DELTA]
    si[L.O_STEER_0_25S] = steer[min(kidx + int(cp[L.CP_PS1]), n_ref)]
    si[L.O_STEER_0_5S] = steer[min(kidx + int(cp[L.CP_PS2]), n_ref)]
    si[L.O_YAW_RATE] = info[L.I_R]
    si[L.O_YAW_RATE_REF] = info[L.I_RREF]
    si[L.O_SIDESLIP] = info[L.I_B]
    si[L.O_SIDESLIP_REF] = info[L.I_BREF]
    si[L.O_ACCEL_X] = info[L.I_AX]
    si[L.O_ACCEL_Y] = info[L.I_AY]
    rw = p[V.P_RW]
    for i in range(4):
        si[L.O_WHEEL_SPEED + i] = info[L.I_OMEGA + i] * rw  # circumferential speed [m/s]
        si[L.O_SLIP_RATIO + i] = st[V.S_KAPPA + i]
        si[L.O_SLIP_ANGLE + i] = st[V.S_ALPHA + i]
        si[L.O_LOAD + i] = info[L.I_FZ + i]
        si[L.O_MU + i] = mu[i]
        si[L.O_TMAX + i] = info[L.I_TMAX + i]
        si[L.O_TGEN + i] = info[L.I_TGEN + i]
    si[L.O_TD] = info[L.I_TD]
    si[L.O_MYAW] = info[L.I_MYAW]
    si[L.O_PATH_ERROR] = info[L.I_ELAT]
    si[L.O_HEADING_ERROR] = st[V.S_PSI] - st[L.C_PSID]
    si[L.O_REGEN] = 1.0 if regen else 0.0
    si[L.O_TIME_LEFT] = max(length - kidx, 0) * cp[L.CP_DT]
    if obs.size > L.N_OBS:
        observe_ahead(si, cp, st, vref, lo, hi, sm, path, road, mu, kidx)
    clip = cp[L.CP_OBS_CLIP]
    for j in range(obs.size):
        x = si[j] / obs_scale[j]
        obs[j] = min(max(x, -clip), clip)


@njit(cache=True)
def observe_ahead(si: np.ndarray, cp: np.ndarray, st: np.ndarray, vref: np.ndarray, lo: np.ndarray,
                  hi: np.ndarray, sm: np.ndarray, path: np.ndarray, road: np.ndarray, mu: np.ndarray,
                  kidx: int) -> None:
    """The look-ahead fields (``layout.PREVIEW_FIELDS``, option ``preview``) in SI: the trace
    and its band 5, 10, 20 s ahead; curvature, mu and grade 25-200 m ahead of the car's
    station on a route (a road table), from the path ``y(x)`` (curvature) and the friction
    table along x (mu) elsewhere, else straight, the wheels' mean mu and level."""
    n_ref = vref.size - 1
    for j in range(3):
        kk = min(kidx + int(cp[L.CP_PVT1 + j]), n_ref)
        si[L.O_PV_SPEED + j] = vref[kk]
        si[L.O_PV_BAND_LO + j] = lo[kk]
        si[L.O_PV_BAND_HI + j] = hi[kk]
    mu_now = 0.25 * (mu[0] + mu[1] + mu[2] + mu[3])
    on_road = sm[L.SM_PATH_MODE] > 0
    n = int(sm[L.SM_PATH_N])
    dx = sm[L.SM_PATH_DX]
    for j in range(len(L.PREVIEW_DISTANCES_M)):
        d = L.PREVIEW_DISTANCES_M[j]
        kappa, mu_d, grade = 0.0, mu_now, 0.0
        if on_road:
            s_d = st[L.C_STATION] + d
            kappa = _road_at(path, n, dx, L.RT_KAPPA, s_d)
            mu_d = _road_at(path, n, dx, L.RT_MU, s_d)
            sg = _road_at(path, n, dx, L.RT_SIN_GRADE, s_d)
            grade = 100.0 * sg / math.sqrt(max(1.0 - sg * sg, 1e-12))
        else:
            xd = st[V.S_X] + d
            if sm[L.SM_PATH_ON] > 0:  # curvature of y(x): y'' / (1 + y'^2)^1.5
                x0 = sm[L.SM_PATH_X0]
                h = 2.0 * dx
                ym = _interp_uniform(path, n, x0, dx, xd - h)
                y0 = _interp_uniform(path, n, x0, dx, xd)
                yp = _interp_uniform(path, n, x0, dx, xd + h)
                d1 = (yp - ym) / (2.0 * h)
                kappa = (yp - 2.0 * y0 + ym) / (h * h) / (1.0 + d1 * d1) ** 1.5
            nr = int(sm[L.SM_ROAD_N])
            if nr > 0:
                i = _segment(road, nr, xd)
                mu_d = 0.5 * (road[1, i] + road[2, i])
        si[L.O_PV_CURV + j] = kappa
        si[L.O_PV_MU + j] = mu_d
        si[L.O_PV_GRADE + j] = grade


@njit(cache=True, inline="always")
def post_step(k: int, first: bool, voff: float, plant: tuple, control: tuple, scenario: tuple,
              cars: tuple, out: tuple) -> tuple[float, bool, bool]:
    """Everything after the plant's integration for car ``k`` at its step index (the state
    is at time ``kidx dt``): references, demands, metrics, reward, info and observation.
    Returns (reward, terminated, truncated). ``first``: called at reset (no metrics, no path
    integration, heading zeroed). ``voff`` [m/s] shifts the driver's target speed (a
    residual's speed-target correction; the metrics and the reward keep the reference).
    Inlined into :func:`env_step` and :func:`env_reset_row`."""
    p, envelope, loss, speed_max, torque_max, n_sub, h, regen = plant
    dv, refv, gains, cp, obs_scale = control
    length, vref, steer, band_lo, band_hi, sm, path, road = scenario
    state, kidx_all, mu_all, avail, active, v_offset = cars
    obs, obs_si, info, reward, terms, terminated, truncated, speed_hist = out
    st, mu, kidx, n_steps = state[k], mu_all[k], kidx_all[k], length[k]
    vref_k, steer_k = vref[k], steer[k]
    dt = cp[L.CP_DT]
    if first:
        st[V.S_PSI] = 0.0
    u, v, r = st[V.S_U], st[V.S_V], st[V.S_R]
    beta = math.atan2(v, max(abs(u), 0.1))
    v_now = vref_k[kidx]
    speed_hist[k, kidx] = u  # the driven trace, for the J2951 ratings
    delta = scenario_inputs(st, p, cp, kidx, steer_k, mu, sm[k], path[k], road[k])
    on_road = sm[k, L.SM_PATH_MODE] > 0
    r_d, beta_d = reference(st, refv, cp, mu, delta, first, on_road)
    if not first:
        M.accumulate(st, L.C_ACC, dt, u, v_now, band_lo[k, kidx], band_hi[k, kidx], r, r_d, beta,
                     st[L.C_ELAT], st[V.S_AY])
    if not on_road:  # off a route the station is the distance driven
        st[L.C_STATION] = st[L.C_ACC + M.A_DIST]
    driver_demand(st, p, dv, cp, vref_k, kidx, voff, first)
    yaw_moment(st, p, refv, gains, mu, delta, beta, r_d, beta_d)
    rew, terminated, truncated = reward_terms(terms[k], cp, st, v_now, band_lo[k, kidx], band_hi[k, kidx],
                                              beta, kidx, n_steps, first)
    write_info(info[k], st, dt, kidx, v_now, delta, beta)
    observe(obs[k], obs_si[k], obs_scale, cp, info[k], st, p, vref_k, steer_k, mu, kidx, n_steps, regen,
            band_lo[k], band_hi[k], sm[k], path[k], road[k])
    return rew, terminated, truncated


@njit(cache=True)
def env_step(action: np.ndarray, plant: tuple, control: tuple, scenario: tuple, cars: tuple,
             out: tuple) -> int:
    """One control step for every car with ``active[k]``. Returns -1, or the index of the
    first car whose action holds a NaN/inf (then nothing is stepped)."""
    p, envelope, loss, speed_max, torque_max, n_sub, h, regen = plant
    length, vref, steer, band_lo, band_hi, sm, path, road = scenario
    state, kidx, mu, avail, active, v_offset = cars
    obs, obs_si, info, reward, terms, terminated, truncated, _ = out
    n = state.shape[0]
    act = np.empty((n, 4))
    delta = np.empty(n)
    for k in range(n):
        for i in range(4):
            a = action[k, i]
            if not math.isfinite(a):
                return k
            act[k, i] = min(max(a, -1.0), 1.0)
        delta[k] = steer[k, kidx[k]]
    for k in range(n):
        if not active[k]:
            continue
        V.integrate(state[k:k + 1], act[k:k + 1], delta[k:k + 1], mu[k:k + 1], regen, p,
                    envelope, loss, speed_max, torque_max, n_sub, h, avail[k:k + 1])
        kidx[k] += 1
        rew, term, trunc = post_step(k, False, v_offset[k], plant, control, scenario, cars, out)
        reward[k] = rew
        terminated[k] = term
        truncated[k] = trunc
    return -1


@njit(cache=True)
def env_reset_row(k: int, plant: tuple, control: tuple, scenario: tuple, cars: tuple, out: tuple) -> None:
    """Put car ``k`` at the reference speed of its first sample, wheels free rolling, and
    fill its observation and info (step index 0)."""
    p, envelope, loss, speed_max, torque_max, n_sub, h, regen = plant
    length, vref, steer, band_lo, band_hi, sm, path, road = scenario
    state, kidx, mu, avail, active, v_offset = cars
    st = state[k]
    st[:] = 0.0
    # the road under the wheels before the first integration
    if sm[k, L.SM_PATH_MODE] > 0:
        road_inputs(st, p, sm[k], path[k], mu[k])
    elif sm[k, L.SM_ROAD_N] > 0:
        road_mu(st, p, sm[k], road[k], mu[k])
    u0 = vref[k, 0]
    st[V.S_U] = u0
    for i in range(4):
        st[V.S_OMEGA + i] = u0 / p[V.P_RW]
    # a zero-length step fills the diagnostics (loads, envelope) without moving the car
    zero_a = np.zeros((1, 4))
    zero_d = np.zeros(1)
    V.integrate(state[k:k + 1], zero_a, zero_d, mu[k:k + 1], regen, p, envelope, loss,
                speed_max, torque_max, 0, 1.0, avail[k:k + 1])
    st[V.S_P_BATT] = 0.0
    for j in range(V.N_PLANT, V.S_FZ):  # energy accumulators start at 0
        st[j] = 0.0
    st[V.S_E_GRADE] = 0.0
    st[L.C_ACC + M.A_KE0] = V.kinetic_energy(p, st)
    post_step(k, True, 0.0, plant, control, scenario, cars, out)


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (reward = sum w_j term_j)."""

    energy: float = 1.0
    speed: float = 1.0
    yaw: float = 0.1
    sideslip: float = 0.1
    termination: float = 100.0
    trace: float = 0.0
    progress: float = 0.0

    def __post_init__(self) -> None:
        for name in L.REWARD_TERMS:
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
                raise ValueError(f"reward weight w_{name} = {val!r}; allowed: a finite number >= 0")


@dataclass(frozen=True, eq=False)
class RoadPath:
    """A road for the core (a route's centre line and surface along the distance):
    ``table`` ``(n, RT_N)`` rows every ``ds`` metres (columns ``layout.RT_*``), the
    pure-pursuit preview ``preview_s`` [s] (distance ``max(preview_min, u preview_s)``)
    and ``mu_from_road``: the wheels' mu comes from the table (False: the env's fixed mu)."""

    table: np.ndarray
    ds: float
    preview_s: float
    preview_min: float
    mu_from_road: bool = True


@dataclass
class CoreConfig:
    """Everything an :class:`EnvCore` is built from."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    tyre: TyreParams = field(default_factory=TyreParams)
    motor: MotorModel = field(default_factory=lambda: MotorModel.from_params(MotorParams()))
    sim: SimParams = field(default_factory=SimParams)
    driver: DriverParams = field(default_factory=DriverParams)
    yaw_control: YawControlParams = field(default_factory=YawControlParams)
    weights: RewardWeights = field(default_factory=RewardWeights)
    regen: bool = True
    control_dt: float = 0.02
    beta_limit: float = 0.35  # [rad] |sideslip| beyond which control is lost (terminate)
    obs_clip: float = 10.0
    preview: bool = False  # the look-ahead observation fields (layout.PREVIEW_FIELDS)


class EnvCore:
    """Arrays and compiled calls for a batch of ``n`` cars sharing one configuration."""

    def __init__(self, n: int, cfg: CoreConfig) -> None:
        self.n = n
        self.cfg = cfg
        dt = cfg.control_dt
        n_sub = dt / cfg.sim.physics_dt
        self.n_sub = int(round(n_sub))
        if self.n_sub < 1 or abs(n_sub - self.n_sub) > 1e-6:
            raise ValueError(
                f"control_dt = {dt!r} must be a whole multiple (>= 1) of physics_dt = "
                f"{cfg.sim.physics_dt!r}"
            )
        self.h = dt / self.n_sub
        self.p = V.pack_params(cfg.vehicle, cfg.tyre, cfg.sim)
        self.dv = driver_vector(cfg.vehicle, cfg.driver)
        self.refv = reference_vector(cfg.vehicle, cfg.tyre)
        self.gains = np.ascontiguousarray(lqr_gain_table(self.refv, cfg.yaw_control, dt))
        m = cfg.motor
        self.envelope, self.loss = m.envelope, m.loss
        self.speed_max, self.torque_max = float(m.speed_max), float(m.torque_max)
        tpk = float(m.envelope[0].max())
        cp = np.zeros(L.N_CP)
        cp[L.CP_DT] = dt
        cp[L.CP_LOOK_S] = max(cfg.driver.lookahead_s, dt)
        cp[L.CP_LOOK] = max(1, int(round(cfg.driver.lookahead_s / dt)))
        cp[L.CP_PV1], cp[L.CP_PV2], cp[L.CP_PV3] = (round(s / dt) for s in (0.5, 1.0, 2.0))
        cp[L.CP_PS1], cp[L.CP_PS2] = (round(s / dt) for s in (0.25, 0.5))
        cp[L.CP_PVT1], cp[L.CP_PVT2], cp[L.CP_PVT3] = (round(s / dt) for s in L.PREVIEW_TIMES_S)
        w = cfg.weights
        cp[L.CP_W_E], cp[L.CP_W_V], cp[L.CP_W_R], cp[L.CP_W_B], cp[L.CP_W_T] = (
            w.energy, w.speed, w.yaw, w.sideslip, w.termination)
        cp[L.CP_W_TR] = w.trace
        cp[L.CP_W_PG] = w.progress
        cp[L.CP_BETA_LIM] = cfg.beta_limit
        cp[L.CP_P_REF] = 10e3  # [W] energy term: -P_batt / 10 kW
        cp[L.CP_V_SCALE] = 1.0  # [m/s]
        cp[L.CP_R_SCALE] = 0.05  # [rad/s]
        cp[L.CP_B_SCALE] = 0.05  # [rad]
        cp[L.CP_TPEAK] = tpk
        cp[L.CP_OBS_CLIP] = cfg.obs_clip
        self.cp = cp
        # the observation's scales, from the table (nominal mass: the plant's may be randomised)
        self.obs_scale = L.obs_scales(tpk, cfg.vehicle.gear_ratio, cfg.vehicle.mass, cfg.preview)
        self.obs_scale.flags.writeable = False
        self.n_obs = L.N_OBS_PREVIEW if cfg.preview else L.N_OBS
        far = cp[L.CP_PVT3] if cfg.preview else 0
        self.preview = int(max(cp[L.CP_PV3], cp[L.CP_PS2], cp[L.CP_LOOK], far)) + 1
        self.state = np.zeros((n, L.N_COLS))
        self.kidx = np.zeros(n, np.int64)
        self.length = np.zeros(n, np.int64)
        self.mu = np.ones((n, 4))
        self.avail = np.ones((n, 4))  # available share of each motor's envelope (faults)
        self.active = np.ones(n, np.bool_)
        self.obs = np.zeros((n, self.n_obs), np.float32)
        self.obs_si = np.zeros((n, L.N_OBS_PREVIEW))  # the observed quantities in SI, before scaling
        self.info = np.zeros((n, L.N_INFO))
        self.reward = np.zeros(n)
        self.terms = np.zeros((n, len(L.REWARD_TERMS)))
        self.terminated = np.zeros(n, np.bool_)
        self.truncated = np.zeros(n, np.bool_)
        self.vref = np.zeros((n, 1))
        self.speed_hist = np.zeros((n, 1))  # [m/s] the speed driven at each step index (J2951)
        self.speed_trace = False  # the scenario is a speed trace (a drive cycle): J2951 ratings
        self.steer = np.zeros((n, 1))
        self.band_lo = np.zeros((n, 1))
        self.band_hi = np.zeros((n, 1))
        self.sm = np.zeros((n, L.N_SM))  # scenario meta: path-following driver, road table
        self.path = np.zeros((n, 1))
        self.road = np.zeros((n, 3, 1))
        self.v_offset = np.zeros(n)  # [m/s] driver target-speed shift (residual "speed" mode)

    # -- scenario arrays ------------------------------------------------------------------
    def _ensure_cols(self, cols: int) -> None:
        if cols <= self.vref.shape[1]:
            return
        for name in ("vref", "steer", "band_lo", "band_hi", "speed_hist"):
            old = getattr(self, name)
            new = np.zeros((self.n, cols))
            new[:, : old.shape[1]] = old
            setattr(self, name, new)

    def load_profile(self, k: int, v_ref: np.ndarray, steer: np.ndarray, mu: np.ndarray,
                     path: tuple[np.ndarray, float, float, float, float] | RoadPath | None = None,
                     road: np.ndarray | None = None) -> None:
        """Load car k's reference speed [m/s] and steer [rad] (grid k dt, k = 0..T).

        ``path``: ``(y, x0, dx, preview_s, preview_min)``, a path ``y(x)`` [m] on the grid
        ``x0 + j dx`` that a pure-pursuit driver follows (the steer profile is then only
        its initial value), or a :class:`RoadPath` (a route: the driver follows its centre
        line, and the station, grade and, with ``mu_from_road``, the wheels' mu come from
        it); ``road``: ``(3, n)`` segment starts x [m] and the left/right mu of each
        segment (the wheels' mu then comes from their position)."""
        sm = self.sm[k]
        sm[:] = 0.0
        if path is not None:
            if isinstance(path, RoadPath):
                flat = np.ascontiguousarray(path.table, float).ravel()
                x0, dx, pv_s, pv_min, n_pts = 0.0, path.ds, path.preview_s, path.preview_min, path.table.shape[0]
                sm[L.SM_PATH_MODE] = 1.0
                sm[L.SM_ROAD_MU] = 1.0 if path.mu_from_road else 0.0
            else:
                y, x0, dx, pv_s, pv_min = path
                flat = np.asarray(y, float)
                n_pts = flat.size
            if flat.size > self.path.shape[1]:
                new = np.zeros((self.n, flat.size))
                new[:, : self.path.shape[1]] = self.path
                self.path = new
            self.path[k, : flat.size] = flat
            sm[L.SM_PATH_ON], sm[L.SM_PATH_X0], sm[L.SM_PATH_DX], sm[L.SM_PATH_N] = 1.0, x0, dx, n_pts
            sm[L.SM_PREVIEW_S], sm[L.SM_PREVIEW_MIN] = pv_s, pv_min
        if road is not None:
            road = np.asarray(road, float)
            if road.shape[1] > self.road.shape[2]:
                new = np.zeros((self.n, 3, road.shape[1]))
                new[:, :, : self.road.shape[2]] = self.road
                self.road = new
            self.road[k, :, : road.shape[1]] = road
            sm[L.SM_ROAD_N] = road.shape[1]
        steps = v_ref.size - 1
        cols = steps + 1 + self.preview
        self._ensure_cols(cols)
        lo, hi = M.tolerance_band(v_ref, self.cfg.control_dt)
        for name, arr in (("vref", v_ref), ("steer", steer), ("band_lo", lo), ("band_hi", hi)):
            row = getattr(self, name)[k]
            row[: arr.size] = arr
            row[arr.size:] = arr[-1]  # hold the last value for the preview
        self.length[k] = steps
        self.mu[k] = mu

    def __setattr__(self, name: str, value: object) -> None:
        # an array replaced (grown profiles, a new gain table) must reach the compiled calls:
        # every assignment drops the cached argument bundles
        object.__setattr__(self, name, value)
        object.__setattr__(self, "_bundles", None)

    def bundles(self) -> tuple[tuple, tuple, tuple, tuple, tuple]:
        """The compiled calls' arguments (plant, control, scenario, cars, out), see
        :func:`env_step`; cached until an attribute of the core (or ``cfg.regen``) changes.
        The arrays are shared: writing into them in place reaches the kernel at once."""
        b = self._bundles
        if b is None or b[0][7] != self.cfg.regen:
            b = (
                (self.p, self.envelope, self.loss, self.speed_max, self.torque_max, self.n_sub, self.h,
                 bool(self.cfg.regen)),
                (self.dv, self.refv, self.gains, self.cp, self.obs_scale),
                (self.length, self.vref, self.steer, self.band_lo, self.band_hi, self.sm, self.path,
                 self.road),
                (self.state, self.kidx, self.mu, self.avail, self.active, self.v_offset),
                (self.obs, self.obs_si, self.info, self.reward, self.terms, self.terminated, self.truncated,
                 self.speed_hist),
            )
            object.__setattr__(self, "_bundles", b)  # not through __setattr__: that drops it
        return b

    def reset_row(self, k: int) -> None:
        self.kidx[k] = 0
        self.v_offset[k] = 0.0
        env_reset_row(k, *self.bundles())

    def step(self, action: np.ndarray) -> int:
        return env_step(action, *self.bundles())

    # -- episode summaries ----------------------------------------------------------------
    def energy_audit(self, k: int) -> dict[str, float]:
        """Energy terms of car k since reset [J] and the audit residual ``battery -
        kinetic_change - potential_change - losses``. The hill hold is the friction brakes:
        what motion they stop is in ``friction_brake``, and holding draws no battery energy
        (:func:`otd_gym.physics.vehicle.hold_substep`)."""
        st = self.state[k]
        out = {name: float(st[V.S_E_BATT + j]) for j, name in enumerate(V.ENERGY_TERMS)}
        out["kinetic_change"] = float(V.kinetic_energy(self.p, st) - st[L.C_ACC + M.A_KE0])
        out["potential_change"] = float(st[V.S_E_GRADE])  # m g dz along the road driven
        losses = sum(out[n] for n in V.ENERGY_TERMS[1:])
        out["residual"] = out["battery"] - out["kinetic_change"] - out["potential_change"] - losses
        return out

    def kinetic_shortfall(self, k: int) -> float:
        """Kinetic energy [J] car k is short of the trace's speed now: ``m (v_ref^2 - u^2 -
        v^2) / 2 + J_w sum_i ((v_ref / r_w)^2 - omega_i^2) / 2`` (translation and the four
        wheels' spin, each wheel rolling at ``v_ref``); negative when the car is faster. At
        100 % it is a lower bound on the battery energy that speed would have cost."""
        st, p = self.state[k], self.p
        v_ref = float(self.vref[k, int(self.kidx[k])])
        w_ref = v_ref / p[V.P_RW]
        short = 0.5 * p[V.P_M] * (v_ref * v_ref - st[V.S_U] ** 2 - st[V.S_V] ** 2)
        for i in range(4):
            short += 0.5 * p[V.P_JW] * (w_ref * w_ref - st[V.S_OMEGA + i] ** 2)
        return float(short)

    def episode_metrics(self, k: int) -> dict[str, float | bool]:
        """Car k's metrics (:data:`otd_gym.metrics.METRIC_KEYS`); on a speed trace the SAE
        J2951 ratings of the speed driven so far against the trace, with this car's road
        load ``F = m g f_r + rho C_D A v^2 / 2`` and ``ETW = m`` (NaN elsewhere)."""
        st = self.state[k]
        out = M.finalize(st[L.C_ACC:L.C_ACC + M.N_ACC], float(st[V.S_E_BATT]))
        n = int(self.kidx[k]) + 1
        e_kj = out.pop("energy_kJ")
        out = {"energy_kJ": e_kj, "energy_kJ_ke": e_kj + self.kinetic_shortfall(k) / 1000.0, **out}
        if self.speed_trace and n >= 2:
            veh = self.cfg.vehicle
            out.update(M.j2951_ratings(self.cfg.control_dt, self.speed_hist[k, :n], self.vref[k, :n],
                                       veh.mass * G * veh.rolling_resistance, 0.0,
                                       0.5 * veh.air_density * veh.drag_coefficient * veh.frontal_area, veh.mass))
        else:
            out.update({key: float("nan") for key in M.J2951_KEYS})
        return out
