"""The 7-DOF vehicle: body (u, v, r), four wheel spins, path (X, Y, psi).

One compiled kernel, :func:`integrate`, advances a batch of cars over one control step by
``n_sub`` fixed substeps. It knows nothing of Gymnasium, draws no random numbers and writes
only into the arrays it is given. Equations (spec §3, paper eqs. 1-14):

* (1) ``m a_x = sum Fx_i - 1/2 rho C_D A_f u|u| - m g sin(theta)`` (road grade theta, 0 on
  the paper's flat road)
* (2) ``m a_y = sum Fy_i``
* (3) ``Iz r' = (-Fx_FL - Fx_RL + Fx_FR + Fx_RR) B/2 + (Fy_FL + Fy_FR) a - (Fy_RL + Fy_RR) b``
  (body-frame forces: the front tyre forces are rotated by the steer angle delta)
* (4) ``u' = a_x + v r``, ``v' = a_y - u r``
* (5) wheel-centre velocities ``u -/+ r B/2`` (left/right), ``v + r a`` (front), ``v - r b`` (rear)
* (6) ``Jw w_i' = T_wheel,i - Fx_i r_w - Fz_i d`` (rolling-resistance lever arm d)
* (7-10) slip angles from the wheel-frame velocities (front wheels steered by delta)
* (11-14) quasi-static load transfer from the accelerations of the previous substep;
  a load that would go negative is held at 0 (wheel lift). On a grade the static loads
  scale with ``cos(theta)`` and the pitch moment of the slope force ``m g sin(theta) h``
  adds to that of ``m a_x h`` (the tyres carry both).

Numerics (the car must be stable from standstill to 135 km/h):

* slip ratio ``kappa = (w r_w - vx_w) / max(|vx_w|, v_low)`` and ``tan(alpha) = -vy_w /
  max(|vx_w|, v_low)``: below ``v_low`` the tyre acts as a stiff damper, which brings a
  car to rest without reversing it;
* the wheel spin is integrated implicitly in the tyre force, linearised about the substep
  start (``Fx(w') = Fx + dFx/dw (w' - w)``, slope clipped at >= 0), which is stable for any
  substep however stiff the tyre is at low speed; the same linearised force drives the body;
* the friction brake and the rolling-resistance moment act like Coulomb friction: they
  oppose the wheel's rotation and can stop it but never reverse it (``w`` sticks at 0);
* the body is integrated explicitly (the low-speed damper rate ``4 C_kappa/(m v_low)``
  times the substep stays well below 1).

Hill hold (an automatic hold, "auto hold", of the friction brakes at a standstill on a
grade; the same for every agent, as the actions stay the four motor torques):

* [decision] the hold grips the car in a substep when the env asks for it (``S_HOLD`` > 0:
  the trace stands still, see :func:`otd_gym.envs.core.driver_demand`), the road has a
  grade (``sin(theta) != 0``), the car is (nearly) stopped (``|u| <= V_HOLD``) and the
  brakes and tyres can take what it needs::

      F_drive = sum_i a_i+ T_max,i(w_i) beta_g eta_g / r_w      (drive actions only) [N]
      F_start = m g sin(theta) + f_r sum_i F_z,i                (slope force + rolling resistance)
      held  iff  F_drive <= max(F_start, 0)  and  |m g sin(theta) - F_drive| <= sum_i mu_i F_z,i

  A held car is at rest (``u = v = r = 0``, every ``w_i = 0``, ``a_x = a_y = 0``; the
  tyres carry the slope force shared by load, ``F_x,i = m g sin(theta) F_z,i / sum F_z``).
  The hold lets go when the trace moves off (``S_HOLD`` = 0) or when the agent drives
  beyond what setting off needs (``F_drive > max(F_start, 0)``, as an auto hold lets go
  under the accelerator: the car moves off forward, never back; downhill any drive lets
  go); beyond the tyres' friction it cannot hold (the car moves as without it). On a
  level road it never grips: there a car at rest with no torque stays at rest by itself
  (rolling resistance is Coulomb), and level-road runs are unchanged to the bit. Without
  the hold a car left with no torque at a stop on a grade rolls away; braked wheels alone
  would not hold it either (the tyre's low-speed damper lets a car on locked wheels creep
  at ``F v_low / sum C_kappa``), hence a held car is put at rest.
* Energy: the friction brakes take the kinetic energy left when the hold grips (the car
  is slower than ``V_HOLD``: a few joules, into ``S_E_BRAKE``); holding does no work and
  draws no battery energy; a motor driving against the hold draws its stall loss
  (``S_E_MOTOR``, taken from the battery).

Energy bookkeeping (per car, in J, accumulated over substeps with mid-step speeds):
battery, motor loss, reducer loss, friction-brake loss, rolling loss, tyre-slip loss,
aerodynamic loss, and the work against gravity ``int m g sin(theta) u dt`` (``S_E_GRADE``,
the potential-energy change). ``battery = dKE + dPE + sum(losses)`` closes to the
discretisation error (the hill hold's brake work is in the friction-brake loss).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from otd_gym.params import G, SimParams, TyreParams, VehicleParams
from otd_gym.physics.motor import envelope_lookup, loss_lookup
from otd_gym.physics.tyre import combined_forces

# ---- state columns -------------------------------------------------------------------
S_U, S_V, S_R = 0, 1, 2
S_OMEGA = 3  # 3..6 wheel spins FL, FR, RL, RR [rad/s]
S_X, S_Y, S_PSI = 7, 8, 9
S_AX, S_AY = 10, 11
N_PLANT = 12
# energy accumulators [J]
S_E_BATT, S_E_MOTOR, S_E_GEAR, S_E_BRAKE, S_E_ROLL, S_E_SLIP, S_E_AERO = 12, 13, 14, 15, 16, 17, 18
# per-step diagnostics, overwritten each call
S_FZ = 19  # 19..22 [N]
S_KAPPA = 23  # 23..26 [-]
S_ALPHA = 27  # 27..30 [rad]
S_TQ_MEAN = 31  # 31..34 mean motor torque over the step [N m] (braking as motor-equivalent)
S_TMAX = 35  # 35..38 motoring envelope at the step end [N m]
S_TGEN = 39  # 39..42 generating envelope at the step end [N m]
S_P_BATT = 43  # mean battery power over the step [W]
S_FX = 44  # 44..47 longitudinal tyre forces (wheel frame) [N]
S_FY = 48  # 48..51 lateral tyre forces (wheel frame) [N]
S_SIN_GRADE = 52  # input: sine of the road's grade under the car (> 0 uphill), set by the env
S_E_GRADE = 53  # work done against gravity [J]: the potential-energy change m g dz
S_HOLD = 54  # input: 1 asks for the hill hold (the trace stands still), 0 not; set by the env
N_STATE = 55

V_HOLD = 0.05  # [m/s] the hill hold grips a car slower than this (the driver's "at rest", control.driver)

ENERGY_TERMS = ("battery", "motor", "reducer", "friction_brake", "rolling", "tyre_slip", "aero")

# ---- parameter vector ----------------------------------------------------------------
(P_M, P_IZ, P_A, P_B, P_TRACK, P_CDA, P_GEAR, P_ETA_G, P_RW, P_H, P_JW, P_D,
 P_BX, P_CX, P_EX, P_BY, P_CY, P_EY, P_VLOW) = range(19)
N_PARAMS = 19


def pack_params(vehicle: VehicleParams, tyre: TyreParams, sim: SimParams) -> np.ndarray:
    """Flatten the parameter dataclasses into the kernel's parameter vector."""
    p = np.empty(N_PARAMS)
    p[P_M] = vehicle.mass
    p[P_IZ] = vehicle.yaw_inertia
    p[P_A] = vehicle.a
    p[P_B] = vehicle.b
    p[P_TRACK] = vehicle.track
    p[P_CDA] = 0.5 * vehicle.air_density * vehicle.drag_coefficient * vehicle.frontal_area
    p[P_GEAR] = vehicle.gear_ratio
    p[P_ETA_G] = vehicle.gear_efficiency
    p[P_RW] = vehicle.wheel_radius
    p[P_H] = vehicle.cog_height
    p[P_JW] = vehicle.wheel_inertia
    p[P_D] = vehicle.rolling_lever_arm
    p[P_BX], p[P_CX], p[P_EX] = tyre.bx, tyre.cx, tyre.ex
    p[P_BY], p[P_CY], p[P_EY] = tyre.by, tyre.cy, tyre.ey
    p[P_VLOW] = sim.v_low
    return p


@njit(cache=True)
def wheel_loads(p: np.ndarray, ax: float, ay: float, out: np.ndarray, sin_grade: float = 0.0) -> None:
    """Quasi-static loads FL, FR, RL, RR [N], eqs. (11)-(14); negative loads held at 0.
    ``sin_grade``: the road's grade (> 0 uphill): static loads times ``cos(theta)``, and
    the slope force ``m g sin(theta)`` at the centre of gravity unloads the front like an
    acceleration does."""
    m, a, b, h, tr = p[P_M], p[P_A], p[P_B], p[P_H], p[P_TRACK]
    l = a + b
    gz = G * math.sqrt(max(1.0 - sin_grade * sin_grade, 0.0))
    ax_t = ax + G * sin_grade  # what the tyres carry along the road, per unit mass
    front = m * gz * b / (2 * l) - m * ax_t * h / (2 * l)
    rear = m * gz * a / (2 * l) + m * ax_t * h / (2 * l)
    lat_f = m * ay * h * b / (tr * l)
    lat_r = m * ay * h * a / (tr * l)
    out[0] = max(front - lat_f, 0.0)
    out[1] = max(front + lat_f, 0.0)
    out[2] = max(rear - lat_r, 0.0)
    out[3] = max(rear + lat_r, 0.0)


@njit(cache=True, inline="always")
def wheel_frame_velocity(u: float, v: float, r: float, x: float, y: float, cs: float,
                         sn: float) -> tuple[float, float]:
    """Velocity of the wheel centre at (x, y) in the wheel frame (eq. 5, steer cos/sin)."""
    vxb = u - r * y
    vyb = v + r * x
    return vxb * cs + vyb * sn, -vxb * sn + vyb * cs


@njit(cache=True)
def kinetic_energy(p: np.ndarray, st: np.ndarray) -> float:
    """Kinetic energy of body (translation, yaw) and the four wheels [J]."""
    ke = 0.5 * p[P_M] * (st[S_U] ** 2 + st[S_V] ** 2) + 0.5 * p[P_IZ] * st[S_R] ** 2
    for i in range(4):
        ke += 0.5 * p[P_JW] * st[S_OMEGA + i] ** 2
    return ke


@njit(cache=True)
def hold_substep(st: np.ndarray, act: np.ndarray, av: np.ndarray, mu: np.ndarray, fz: np.ndarray,
                 p: np.ndarray, envelope: np.ndarray, loss: np.ndarray, speed_max: float,
                 torque_max: float, h: float, f_grade: float, tq_sum: np.ndarray, fx_app: np.ndarray,
                 fy_t: np.ndarray) -> tuple[bool, float]:
    """One substep of the hill hold (module docstring) for a car the hold may grip.

    ``act``, ``av``, ``mu`` the car's actions, motor availability and wheel mu; ``fz`` the
    loads of this substep; ``f_grade = m g sin(theta)`` [N]. Returns ``(held, e_batt)``:
    ``held`` False (nothing written) when the agent drives beyond what gravity needs or
    the tyres cannot take the hold force; else the car is put at rest, the brakes take its
    kinetic energy, and ``e_batt`` [J] is the battery energy of the substep (the stall
    loss of motors driving against the hold)."""
    gear, eta_g, rw = p[P_GEAR], p[P_ETA_G], p[P_RW]
    f_drive = 0.0
    f_cap = 0.0
    fz_sum = 0.0
    for i in range(4):
        if act[i] > 0.0:
            wm = gear * abs(st[S_OMEGA + i])
            f_drive += act[i] * av[i] * envelope_lookup(envelope, speed_max, wm, 0) * gear * eta_g / rw
        f_cap += mu[i] * fz[i]
        fz_sum += fz[i]
    f_start = f_grade + fz_sum * p[P_D] / rw  # to set off uphill: the slope force and rolling resistance
    if f_drive > max(f_start, 0.0) or abs(f_grade - f_drive) > f_cap:
        return False, 0.0
    st[S_E_BRAKE] += kinetic_energy(p, st)  # the brakes stop what motion is left
    e_batt = 0.0
    for i in range(4):
        a = act[i]
        wm = gear * abs(st[S_OMEGA + i])
        if a > 0.0:  # a motor at stall against the hold: copper loss, no work
            tm = a * av[i] * envelope_lookup(envelope, speed_max, wm, 0)
            lm = loss_lookup(loss, speed_max, torque_max, tm, 0.0)
            st[S_E_MOTOR] += h * lm
            e_batt += h * lm
            tq_sum[i] += tm
        elif a < 0.0:
            tq_sum[i] += a * av[i] * envelope_lookup(envelope, speed_max, wm, 1)
        st[S_OMEGA + i] = 0.0
        fx_app[i] = f_grade * fz[i] / fz_sum if fz_sum > 0.0 else 0.0
        fy_t[i] = 0.0
    st[S_U], st[S_V], st[S_R] = 0.0, 0.0, 0.0
    st[S_AX], st[S_AY] = 0.0, 0.0
    return True, e_batt


@njit(cache=True)
def integrate(
    state: np.ndarray,
    action: np.ndarray,
    delta: np.ndarray,
    mu: np.ndarray,
    regen: bool,
    p: np.ndarray,
    envelope: np.ndarray,
    loss: np.ndarray,
    speed_max: float,
    torque_max: float,
    n_sub: int,
    h: float,
    avail: np.ndarray,
) -> None:
    """Advance every car ``state[k]`` by ``n_sub`` substeps of ``h`` seconds.

    ``action[k, i]`` in [-1, 1] (already validated): ``a >= 0`` asks motor i for
    ``a T_max(w)``; ``a < 0`` asks for a braking wheel torque ``|a| T_gen,max(w) beta_g /
    eta_g``, delivered by the motor as a generator when ``regen`` (the motor then sees
    ``|a| T_gen,max``) or by the friction brake otherwise. ``delta[k]`` is the front-wheel
    steer angle [rad], ``mu[k, i]`` the road friction under each wheel, ``avail[k, i]`` in
    [0, 1] the share of motor i's envelope that is available (0: a failed motor gives no
    torque, driving or braking, and reports a zero envelope). The grade under the car is
    the state's ``S_SIN_GRADE`` and the hill-hold request its ``S_HOLD`` (both held over
    the step; the hold: :func:`hold_substep`).
    """
    n = state.shape[0]
    m, iz, a, b, tr = p[P_M], p[P_IZ], p[P_A], p[P_B], p[P_TRACK]
    cda, gear, eta_g, rw, jw, dlev = p[P_CDA], p[P_GEAR], p[P_ETA_G], p[P_RW], p[P_JW], p[P_D]
    bx0, cx, ex, by0, cy, ey, vlow = p[P_BX], p[P_CX], p[P_EX], p[P_BY], p[P_CY], p[P_EY], p[P_VLOW]
    half = 0.5 * tr
    fz = np.empty(4)
    xw = np.empty(4)  # wheel positions: longitudinal
    yw = np.empty(4)  # lateral (left positive)
    xw[0], xw[1], xw[2], xw[3] = a, a, -b, -b
    yw[0], yw[1], yw[2], yw[3] = half, -half, half, -half
    fx_app = np.empty(4)
    fy_t = np.empty(4)
    om_mid = np.empty(4)
    for k in range(n):
        st = state[k]
        cd = math.cos(delta[k])
        sd = math.sin(delta[k])
        e_batt = 0.0
        tq_sum = np.zeros(4)
        sg = st[S_SIN_GRADE]
        f_grade = m * G * sg  # slope force along the road [N], resisting uphill
        hold = st[S_HOLD] > 0.0 and sg != 0.0  # the hill hold may grip (never on a level road)
        for _ in range(n_sub):
            u, v, r = st[S_U], st[S_V], st[S_R]
            wheel_loads(p, st[S_AX], st[S_AY], fz, sg)
            if hold and abs(u) <= V_HOLD:
                held, e_hold = hold_substep(st, action[k], avail[k], mu[k], fz, p, envelope, loss, speed_max,
                                            torque_max, h, f_grade, tq_sum, fx_app, fy_t)
                if held:
                    e_batt += e_hold
                    continue
            sum_fx = 0.0
            sum_fy = 0.0
            mz = 0.0
            p_tyre_in = 0.0
            for i in range(4):
                cs = cd if i < 2 else 1.0
                sn = sd if i < 2 else 0.0
                vx, vy = wheel_frame_velocity(u, v, r, xw[i], yw[i], cs, sn)
                den = max(abs(vx), vlow)
                om = st[S_OMEGA + i]
                kappa = (om * rw - vx) / den
                tan_a = -vy / den
                fx0, fy, dfx = combined_forces(kappa, tan_a, fz[i], mu[k, i], bx0, cx, ex, by0, cy, ey)
                kw = max(dfx, 0.0) * rw / den  # dFx/dw >= 0
                jeff = jw + h * rw * kw
                wm = gear * abs(om)  # motor speed magnitude
                act = action[k, i]
                t_drive = 0.0
                t_brake = 0.0
                tm = 0.0
                av = avail[k, i]
                if act >= 0.0:
                    tm = act * av * envelope_lookup(envelope, speed_max, wm, 0)
                    t_drive = tm * gear * eta_g
                else:
                    t_brake = -act * av * envelope_lookup(envelope, speed_max, wm, 1) * gear / eta_g
                t_roll = fz[i] * dlev
                t_res = t_brake + t_roll
                om1 = om + h * (t_drive - rw * fx0) / jeff
                dec = h * t_res / jeff
                if abs(om1) > dec:
                    om_new = om1 - math.copysign(dec, om1)
                    t_res_app = math.copysign(t_res, om1)
                else:
                    om_new = 0.0
                    t_res_app = om1 * jeff / h
                fxa = fx0 + kw * (om_new - om)
                omm = 0.5 * (om + om_new)
                st[S_OMEGA + i] = om_new
                om_mid[i] = omm
                fx_app[i] = fxa
                fy_t[i] = fy
                # share of the resisting torque taken by the brake and by rolling resistance
                if t_res > 0.0:
                    t_brake_app = t_res_app * (t_brake / t_res)
                    t_roll_app = t_res_app * (t_roll / t_res)
                else:
                    t_brake_app = 0.0
                    t_roll_app = 0.0
                # power bookkeeping over the substep [W]
                p_motor = 0.0
                if tm != 0.0:
                    pm = tm * gear * omm
                    lm = loss_lookup(loss, speed_max, torque_max, tm, gear * omm)
                    p_motor = pm + lm
                    st[S_E_MOTOR] += h * lm
                    st[S_E_GEAR] += h * pm * (1.0 - eta_g)
                    tq_sum[i] += tm
                if t_brake_app != 0.0:
                    pb = t_brake_app * omm  # power absorbed at the wheel, >= 0
                    if regen:
                        tg = -abs(t_brake_app) * eta_g / gear  # generator torque
                        pm = tg * gear * abs(omm)
                        lm = loss_lookup(loss, speed_max, torque_max, tg, gear * abs(omm))
                        p_motor += pm + lm
                        st[S_E_MOTOR] += h * lm
                        st[S_E_GEAR] += h * pb * (1.0 - eta_g)
                    else:
                        st[S_E_BRAKE] += h * pb
                if act < 0.0:
                    tq_sum[i] += act * av * envelope_lookup(envelope, speed_max, wm, 1)
                st[S_E_ROLL] += h * t_roll_app * omm
                e_batt += h * p_motor
                p_tyre_in += fxa * rw * omm
                # body-frame force and moment
                fxb = fxa * cs - fy * sn
                fyb = fxa * sn + fy * cs
                sum_fx += fxb
                sum_fy += fyb
                mz += xw[i] * fyb - yw[i] * fxb
            drag = cda * u * abs(u)
            ax = (sum_fx - drag - f_grade) / m
            ay = sum_fy / m
            u_new = u + h * (ax + v * r)
            v_new = v + h * (ay - u * r)
            r_new = r + h * mz / iz
            um = 0.5 * (u + u_new)
            vm = 0.5 * (v + v_new)
            rm = 0.5 * (r + r_new)
            st[S_E_AERO] += h * drag * um
            st[S_E_GRADE] += h * f_grade * um
            st[S_E_SLIP] += h * (p_tyre_in - (sum_fx * um + sum_fy * vm + mz * rm))
            psi = st[S_PSI]
            st[S_X] += h * (um * math.cos(psi) - vm * math.sin(psi))
            st[S_Y] += h * (um * math.sin(psi) + vm * math.cos(psi))
            st[S_PSI] = psi + h * rm
            st[S_U], st[S_V], st[S_R] = u_new, v_new, r_new
            st[S_AX], st[S_AY] = ax, ay
        st[S_E_BATT] += e_batt
        st[S_P_BATT] = e_batt / (h * n_sub) if n_sub > 0 else 0.0
        # diagnostics at the step end
        wheel_loads(p, st[S_AX], st[S_AY], fz, sg)
        u, v, r = st[S_U], st[S_V], st[S_R]
        for i in range(4):
            cs = cd if i < 2 else 1.0
            sn = sd if i < 2 else 0.0
            vx, vy = wheel_frame_velocity(u, v, r, xw[i], yw[i], cs, sn)
            den = max(abs(vx), vlow)
            om = st[S_OMEGA + i]
            st[S_FZ + i] = fz[i]
            st[S_KAPPA + i] = (om * rw - vx) / den
            st[S_ALPHA + i] = math.atan2(-vy, den)
            st[S_TQ_MEAN + i] = tq_sum[i] / n_sub if n_sub > 0 else 0.0
            wm = gear * abs(om)
            st[S_TMAX + i] = avail[k, i] * envelope_lookup(envelope, speed_max, wm, 0)
            st[S_TGEN + i] = avail[k, i] * envelope_lookup(envelope, speed_max, wm, 1)
            st[S_FX + i] = fx_app[i]
            st[S_FY + i] = fy_t[i]
