"""The paper's optimal torque distribution (OTD), real time and exact.

Lower layer of Zhang & Göhlich (2015), on the upper layer's demands (the driver's total
wheel torque ``Td`` and the LQR yaw moment ``M_yaw``, both observed):

    min_T  J(T) = w Js_hat(T) + (1 - w) Je_hat(T)                       (paper eq. 26)
    s.t.   sum T_i = Td,  (-T_FL - T_RL + T_FR + T_RR) B / (2 r_w) = M_yaw,  bounds

in wheel torques ``T`` [N m]. Normalisation (spec §7 decision): each objective is divided
by its value at the even distribution ``Td/4``:

* ``Js_hat = sum (Ft_i^2 + Fs_i^2)/(mu_i Fz_i)^2 / (same at even)``, eq. (16), with
  ``Ft = T/r_w`` and the lateral forces ``Fs`` estimated from the measured ``a_y`` (split
  over the axles by the static moment balance, over an axle's wheels by load);
* ``Je_hat = sum P_el,i(T_i) / |same at even|``, eq. (22), on the motor map (battery power,
  so regeneration counts with its sign when ``regen=True``).

``w`` is the fuzzy weight of ``|beta/beta_max|`` and ``|a_y/a_y,max|`` (Table 1, eqs. 27-28),
or a fixed number in [0, 1] given as ``OTD(env, w=...)`` (the trade-off front of eq. 26).

Real time (``otd``): the economy optimum ``T_e`` is the offline SQP table p(n, Td) (eqs.
23-28, Fig. 6). The blend is solved as the weighted least squares
``w Js_hat + (1 - w) |T - T_e|^2 / |T_even|^2`` (closed form with the two equalities and
the bounds, :func:`otd_gym.control.allocation.solve_allocation`) for the fuzzy ``w`` and
for the blend weights 0, 1/4, 1/2, 3/4 and 1; the candidate with the least true ``J`` wins.
The quadratic stand-in for ``Je`` keeps the equalities exact; the final choice on the true
map keeps the economy's step at ``T = 0`` (an idle motor draws nothing), which no
quadratic sees. With ``regen=True`` braking torques go through the same logic on the
generating side of the map (a documented extension; the paper ignores regeneration).

Exact (``otd-exact``): the same ``J`` minimised by SLSQP every step on the true map,
started from the real-time solution and from the even split (slow; for reference).

Bounds per wheel: the motor envelope (``T_max beta eta_g`` driving, ``T_gen beta / eta_g``
braking, as the plant applies them) and the friction circle (21) with the estimated
lateral force. Only what a car measures or estimates is used: wheel speeds, yaw rate,
accelerations, steering, the estimated sideslip and wheel loads, the known mu and the
motor limits (all from the observation).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from baselines.base import Baseline
from otd_gym.control.allocation import friction_torque_limit, solve_allocation
from otd_gym.control.economy import economy_split, economy_torques_nb
from otd_gym.control.fuzzy import fuzzy_table, fuzzy_weight_nb
from otd_gym.envs import spaces as S
from otd_gym.physics.motor import loss_lookup


@njit(cache=True)
def battery_power(loss: np.ndarray, speed_max: float, torque_max: float, t_wheel: np.ndarray,
                  omega: np.ndarray, gear: float, eta_g: float, regen: bool) -> float:
    """Sum of the four motors' electrical power [W] for wheel torques at wheel speeds
    (a braking wheel without regeneration is braked by friction and draws nothing)."""
    s = 0.0
    for i in range(4):
        tw = t_wheel[i]
        if tw == 0.0 or (not regen and tw * omega[i] < 0.0):
            continue
        wm = omega[i] * gear
        tm = tw / (gear * eta_g) if tw * omega[i] >= 0.0 else tw * eta_g / gear
        s += tm * wm + loss_lookup(loss, speed_max, torque_max, tm, wm)
    return s


@njit(cache=True)
def blended_cost(t: np.ndarray, w: float, cs: np.ndarray, js_const: float, js_norm: float,
                 je_norm: float, loss: np.ndarray, speed_max: float, torque_max: float,
                 omega: np.ndarray, gear: float, eta_g: float, regen: bool) -> float:
    js = js_const
    for i in range(4):
        js += cs[i] * t[i] * t[i]
    je = battery_power(loss, speed_max, torque_max, t, omega, gear, eta_g, regen)
    return w * js / js_norm + (1.0 - w) * je / je_norm


@njit(cache=True)
def otd_problem(fz: np.ndarray, mu: np.ndarray, ay: float, tmax: np.ndarray, tgen: np.ndarray, td: float,
                mass: float, a: float, b: float, rw: float, gear: float, eta_g: float,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Bounds and stability terms of one OTD problem in wheel torques.

    Lateral forces are estimated from the measured ``a_y`` (static moment balance over the
    axles, by load over an axle's wheels). Returns ``lo, hi`` (motor envelope as the plant
    applies it, within the friction circle (21)), the stability weights ``cs`` and constant
    of (16), and ``Js`` at the even split (the normalisation).
    """
    l = a + b
    fs = np.empty(4)
    fyf = mass * ay * b / l
    fyr = mass * ay * a / l
    sf = max(fz[0] + fz[1], 1.0)
    sr = max(fz[2] + fz[3], 1.0)
    fs[0], fs[1] = fyf * fz[0] / sf, fyf * fz[1] / sf
    fs[2], fs[3] = fyr * fz[2] / sr, fyr * fz[3] / sr
    fric = friction_torque_limit(fz, mu, fs, 1.0, rw)
    lo = np.empty(4)
    hi = np.empty(4)
    cs = np.empty(4)
    js_const = 0.0
    t_ev = max(abs(0.25 * td), 1.0)
    js_norm = 0.0
    for i in range(4):
        hi[i] = min(tmax[i] * gear * eta_g, fric[i])
        lo[i] = -min(tgen[i] * gear / eta_g, fric[i])
        cap = max(mu[i] * fz[i], 1.0)
        cs[i] = 1.0 / (rw * rw * cap * cap)
        js_const += fs[i] * fs[i] / (cap * cap)
        js_norm += cs[i] * t_ev * t_ev
    return lo, hi, cs, js_const, js_const + js_norm


@njit(cache=True)
def otd_allocate(
    td: float, myaw: float, fz: np.ndarray, mu: np.ndarray, beta: float, ay: float, u: float,
    omega: np.ndarray, tmax: np.ndarray, tgen: np.ndarray, regen: bool, mass: float, a: float,
    b: float, track: float, rw: float, gear: float, eta_g: float, fuzzy: np.ndarray,
    p_table: np.ndarray, envelope: np.ndarray, loss: np.ndarray, speed_max: float,
    torque_max: float, out: np.ndarray, w_fixed: float = -1.0,
) -> float:
    """Real-time OTD: wheel torques [N m] into ``out``; returns the weight w used.

    ``w_fixed`` in [0, 1] replaces the fuzzy weight (eq. 27-28); a negative value (the
    default) keeps the fuzzy one. Friction braking (``td < 0``, no regeneration) always
    takes ``w = 1``: there is no battery power to economise."""
    if w_fixed >= 0.0:
        w = w_fixed
    else:
        mu_mean = 0.25 * (mu[0] + mu[1] + mu[2] + mu[3])
        w = fuzzy_weight_nb(fuzzy, beta, ay, u, mu_mean)
    if td < 0.0 and not regen:
        w = 1.0  # friction braking: no battery power to economise, stability decides
    lo, hi, cs, js_const, js_norm = otd_problem(fz, mu, ay, tmax, tgen, td, mass, a, b, rw, gear, eta_g)
    # economy optimum on the map (motor torques -> wheel torques)
    wm = np.empty(4)
    for i in range(4):
        wm[i] = omega[i] * gear
    if td >= 0.0:
        tm_e = economy_torques_nb(p_table, envelope, loss, speed_max, torque_max, td / eta_g, wm, gear)
    else:
        tm_e = economy_torques_nb(p_table, envelope, loss, speed_max, torque_max, td * eta_g, wm, gear)
    te = np.empty(4)
    for i in range(4):
        te[i] = tm_e[i] * gear * eta_g if td >= 0.0 else tm_e[i] * gear / eta_g
    # normalisation at the even split
    even = np.full(4, 0.25 * td)
    t_ev = max(abs(0.25 * td), 1.0)
    je_norm = max(abs(battery_power(loss, speed_max, torque_max, even, omega, gear, eta_g, regen)), 100.0)
    ce = 1.0 / (4.0 * t_ev * t_ev)
    best = np.inf
    cw = np.empty(4)
    t0 = np.empty(4)
    for j in range(6):
        lam = w if j == 5 else (0.0, 0.25, 0.5, 0.75, 1.0)[j]
        for i in range(4):
            cw[i] = lam * cs[i] / js_norm + (1.0 - lam) * ce + 1e-15
            t0[i] = (1.0 - lam) * ce * te[i] / cw[i]
        t, _ = solve_allocation(cw, t0, lo, hi, td, myaw, 1.0, track, rw)
        for i in range(4):  # rounding dust would energise an idle motor (P_const, iron loss)
            if abs(t[i]) < 1e-6:
                t[i] = 0.0
        cost = blended_cost(t, w, cs, js_const, js_norm, je_norm, loss, speed_max, torque_max,
                            omega, gear, eta_g, regen)
        if cost < best:
            best = cost
            out[:] = t
    return w


@njit(cache=True)
def otd_allocate_batch(
    td: np.ndarray, myaw: np.ndarray, fz: np.ndarray, mu: np.ndarray, beta: np.ndarray, ay: np.ndarray,
    u: np.ndarray, omega: np.ndarray, tmax: np.ndarray, tgen: np.ndarray, regen: np.ndarray, mass: float,
    a: float, b: float, track: float, rw: float, gear: float, eta_g: float, fuzzy: np.ndarray,
    p_table: np.ndarray, envelope: np.ndarray, loss: np.ndarray, speed_max: float, torque_max: float,
    out: np.ndarray, w_out: np.ndarray, w_fixed: float = -1.0,
) -> None:
    """:func:`otd_allocate` for every car of a batch in one compiled call: car ``k``'s inputs
    are row ``k`` of the per-wheel arrays (``(n, 4)``) and entry ``k`` of the scalar ones
    (``(n,)``); its wheel torques [N m] go to ``out[k]`` and its weight to ``w_out[k]``. The
    same arithmetic as one call per car (the loop runs inside numba)."""
    for k in range(td.shape[0]):
        w_out[k] = otd_allocate(td[k], myaw[k], fz[k], mu[k], beta[k], ay[k], u[k], omega[k], tmax[k], tgen[k],
                                regen[k], mass, a, b, track, rw, gear, eta_g, fuzzy, p_table, envelope, loss,
                                speed_max, torque_max, out[k], w_fixed)


_WHEEL_COLS = {f: np.array([S.index(f"{f}_{w}") for w in S.WHEELS]) for f in
               ("load", "mu", "wheel_speed", "motor_torque_max", "motor_regen_max")}
_SCALAR_COLS = {f: S.index(f) for f in ("driver_torque_demand", "yaw_moment_demand", "sideslip", "accel_y",
                                        "speed", "regen")}


def decode_rows(obs: np.ndarray, obs_scales: np.ndarray) -> dict[str, np.ndarray]:
    """OTD's inputs for a batch of observations ``(n, n_obs)``, in SI: the scalar ones as
    ``(n,)`` (``regen`` as booleans) and the per-wheel ones as C-contiguous ``(n, 4)`` (FL,
    FR, RL, RR). Each entry equals, to the bit, what :meth:`OTD.inputs` gives for that row
    (:func:`otd_gym.envs.spaces.decode`: the observation times its scale, in float64)."""
    obs = np.asarray(obs, dtype=float)
    x = obs * np.asarray(obs_scales)[:obs.shape[-1]]
    o = {f: np.ascontiguousarray(x[:, j]) for f, j in _WHEEL_COLS.items()}
    o.update({f: np.ascontiguousarray(x[:, j]) for f, j in _SCALAR_COLS.items()})
    o["regen"] = o["regen"] > 0.5
    return o


def check_weight(w: object) -> float | None:
    """``w`` as a float in [0, 1], or None; anything else raises ValueError naming it."""
    if w is None:
        return None
    if isinstance(w, bool) or not isinstance(w, (int, float, np.integer, np.floating)):
        raise ValueError(f"OTD weight w = {w!r}; allowed: None (fuzzy weight) or a number in [0, 1]")
    wf = float(w)
    if not (0.0 <= wf <= 1.0):  # also rejects NaN
        raise ValueError(f"OTD weight w = {w!r} is outside the allowed range [0, 1] "
                         "(or None for the fuzzy weight)")
    return wf


class OTD(Baseline):
    """The paper's OTD in real time (see module docstring).

    Parameters
    ----------
    env : the env (its core's configuration and observation scales are read)
    w : None (default) for the paper's fuzzy weight ``w(beta, a_y)`` of eqs. (27-28), or
        a fixed weight in [0, 1] of eq. (26): ``J = w Js_hat + (1 - w) Je_hat``; 0 is the
        economy end, 1 the tyre-workload (stability) end. Friction braking without
        regeneration keeps ``w = 1`` whatever is given (no battery power to save).
    """

    name = "otd"

    def __init__(self, env, w: float | None = None) -> None:
        super().__init__(env)
        self.w = check_weight(w)
        self._w_arg = -1.0 if self.w is None else self.w
        if self.w is not None:
            self.name = f"otd-w{self.w:g}"
        cfg = self.cfg
        self.model = cfg.motor
        self.table = economy_split(self.model)
        self.fuzzy = np.ascontiguousarray(fuzzy_table())
        v = cfg.vehicle
        self.consts = (v.mass, v.a, v.b, v.track, v.wheel_radius, self.gear, self.eta_g)
        self.last_w = 0.0
        self._out = np.zeros(4)

    def inputs(self, o: dict[str, np.ndarray]) -> tuple:
        rw = self.consts[4]
        fz = np.array([o[f"load_{w}"] for w in S.WHEELS])
        mu = np.array([o[f"mu_{w}"] for w in S.WHEELS])
        omega = np.array([o[f"wheel_speed_{w}"] for w in S.WHEELS]) / rw
        tmax = np.array([o[f"motor_torque_max_{w}"] for w in S.WHEELS])
        tgen = np.array([o[f"motor_regen_max_{w}"] for w in S.WHEELS])
        return (float(o["driver_torque_demand"]), float(o["yaw_moment_demand"]), fz, mu,
                float(o["sideslip"]), float(o["accel_y"]), float(o["speed"]), omega, tmax, tgen,
                bool(o["regen"] > 0.5))

    def wheel_torques(self, o: dict[str, np.ndarray]) -> np.ndarray:
        args = self.inputs(o)
        t = self.table
        self.last_w = otd_allocate(*args, *self.consts, self.fuzzy, t.p, t.envelope, t.loss,
                                   t.speed_max, t.torque_max, self._out, self._w_arg)
        return self._out.copy()

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The action(s) for observation(s) ``(n_obs,)`` or ``(n, n_obs)``: every car in one
        compiled call (:func:`otd_allocate_batch` on :func:`decode_rows`), bit-identical to
        one :meth:`wheel_torques` call per car (:meth:`predict_per_car`). A subclass that
        redefines :meth:`wheel_torques` (``otd-exact``) keeps the per-car loop."""
        if type(self).wheel_torques is not OTD.wheel_torques:
            return self.predict_per_car(obs, state, episode_start, deterministic)
        obs = np.asarray(obs, dtype=float)
        rows = obs if obs.ndim == 2 else obs[None]
        o = decode_rows(rows, self.obs_scales)
        n = rows.shape[0]
        torques = np.zeros((n, 4))
        w = np.zeros(n)
        t = self.table
        otd_allocate_batch(o["driver_torque_demand"], o["yaw_moment_demand"], o["load"], o["mu"], o["sideslip"],
                           o["accel_y"], o["speed"], o["wheel_speed"] / self.consts[4], o["motor_torque_max"],
                           o["motor_regen_max"], o["regen"], *self.consts, self.fuzzy, t.p, t.envelope, t.loss,
                           t.speed_max, t.torque_max, torques, w, self._w_arg)
        if n:
            self.last_w = float(w[-1])
        out = self.to_action_rows(torques, o["motor_torque_max"], o["motor_regen_max"])
        return (out if obs.ndim == 2 else out[0]), state

    def predict_per_car(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                        deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """One :meth:`wheel_torques` call per car (:meth:`Baseline.predict`): the reference
        the batched :meth:`predict` equals, and the path of ``otd-exact``."""
        return Baseline.predict(self, obs, state, episode_start, deterministic)

    def to_action_rows(self, t_wheel: np.ndarray, tmax: np.ndarray, tgen: np.ndarray) -> np.ndarray:
        """:meth:`Baseline.to_action` for ``(n, 4)`` wheel torques [N m] and motor limits, as float32."""
        drive = tmax * self.gear * self.eta_g
        brake = tgen * self.gear / self.eta_g
        a = np.where(t_wheel >= 0, t_wheel / np.maximum(drive, 1e-9), t_wheel / np.maximum(brake, 1e-9))
        return np.clip(a, -1.0, 1.0).astype(np.float32)


class OTDExact(OTD):
    """OTD with SLSQP on the true blended objective every step (slow, for reference)."""

    name = "otd-exact"

    def wheel_torques(self, o: dict[str, np.ndarray]) -> np.ndarray:
        from scipy.optimize import minimize

        t_rt = super().wheel_torques(o)
        td, myaw, fz, mu, beta, ay, u, omega, tmax, tgen, regen = self.inputs(o)
        mass, a, b, track, rw, gear, eta_g = self.consts
        w = self.last_w
        lo, hi, cs, js_const, js_norm = otd_problem(fz, mu, ay, tmax, tgen, td, mass, a, b, rw, gear, eta_g)
        tb = self.table
        je_norm = max(abs(battery_power(tb.loss, tb.speed_max, tb.torque_max, np.full(4, td / 4),
                                        omega, gear, eta_g, regen)), 100.0)

        def cost(t: np.ndarray) -> float:
            return blended_cost(np.ascontiguousarray(t), w, cs, js_const, js_norm, je_norm,
                                tb.loss, tb.speed_max, tb.torque_max, omega, gear, eta_g, regen)

        k = track / (2 * rw)
        cons = [{"type": "eq", "fun": lambda t: (t.sum() - td) / 100.0},
                {"type": "eq", "fun": lambda t: (k * (-t[0] - t[2] + t[1] + t[3]) - myaw) / 100.0}]
        best_t, best_c = t_rt, cost(t_rt)
        starts = [t_rt, np.clip(np.full(4, td / 4) + np.array([-1, 1, -1, 1]) * myaw / (4 * k), lo, hi)]
        for x0 in starts:
            res = minimize(cost, x0, method="SLSQP", bounds=list(zip(lo, hi)), constraints=cons,
                           options={"maxiter": 60, "ftol": 1e-10})
            t = np.clip(res.x, lo, hi)
            eq_ok = abs(t.sum() - td) < 1e-3 * max(abs(td), 1) + 1e-6 and \
                abs(k * (-t[0] - t[2] + t[1] + t[3]) - myaw) < 1e-3 * max(abs(myaw), 1) + 1e-6
            c = cost(t)
            if eq_ok and c < best_c:
                best_t, best_c = t, c
        return np.asarray(best_t, float)


__all__ = ["OTD", "OTDExact", "battery_power", "check_weight", "decode_rows", "otd_allocate", "otd_allocate_batch",
           "otd_problem"]

