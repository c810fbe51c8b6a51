"""Model-predictive torque vectoring (``mpc``): a linear time-varying MPC solved by OSQP.

Each control step the controller re-linearises a single-track (2-DOF bicycle) model plus
the longitudinal balance at the measured state, predicts over a horizon of ``horizon_s``
(default 0.5 s) and solves one convex QP in the four wheel torques ``T = (T_FL, T_FR,
T_RL, T_RR)`` [N m] (at the wheel, after the reducer) with move blocking; the first
block is applied (receding horizon). It reads only the observation, decoded to SI with
the env's scales (:func:`otd_gym.envs.spaces.decode`), like every baseline.

Prediction model (re-linearised each step)
------------------------------------------
Lateral velocity ``v`` [m/s] and yaw rate ``r`` [rad/s] at the measured speed ``u`` [m/s],
with effective axle cornering stiffnesses ``Cf``, ``Cr`` [N/rad]::

    m v' = -(Cf + Cr)/u v + ((b Cr - a Cf)/u - m u) r + Cf delta
    Iz r' = (b Cr - a Cf)/u v - (a^2 Cf + b^2 Cr)/u r + a Cf delta + M_z
    M_z  = B / (2 r_w) (-T_FL + T_FR - T_RL + T_RR)                      (paper eq. 18)

``Cf``, ``Cr`` are the secant stiffnesses ``sum_i Fy_i(alpha_i) / alpha_i`` of the Magic
Formula (paper eq. 15, ``D = mu Fz``, ``B = B_y0 / mu``) at the observed slip angles and
loads (the small-angle slope ``B C D`` when ``alpha ~ 0``): they fall as the tyres near
their peak, which is what the linearisation must see on a low-mu road. Each step of the
horizon is discretised exactly (zero-order hold, matrix exponential); the steer ``delta``
over the horizon is the observation's preview (now, 0.25 s, 0.5 s ahead, linear between,
held after), taken at each prediction step's midpoint.

Longitudinal balance (rotating wheels in ``m_eq = m + 4 J_w / r_w^2``)::

    m_eq u' = sum_i T_i / r_w - F_res,      F_res = 1/2 rho C_D A u^2 + m g f_r + F_dist

with ``F_dist`` [N] a disturbance estimate (offset-free MPC): the measured
``u' = a_x + v r`` against the torques applied last step, low-pass filtered over
``0.25 s``.

QP (decision variables: the four wheel torques in each of ``n_blocks`` blocks, plus one
friction slack per wheel)
-------------------------------------------------------------------------------------
::

    min  sum_k h_k [ q_r (r_k - r_ref,k)^2 + q_beta (v_k / u)^2 + q_u (u_k - u_ref,k)^2 ]
       + sum_b d_b [ q_td (sum_i T_b,i - T_d)^2 + lam_e sum_i 1/2 kappa_i (T_b,i - T_e,i)^2 ]
       + q_dT [ |T_0 - T_prev|^2 + sum_b |T_b - T_b-1|^2 ] + rho_1 sum s_i + rho_2 sum s_i^2

over the prediction steps ``k`` (length ``h_k`` [s]) and the blocks ``b`` (duration ``d_b``
[s]); units: ``q_r`` [1/((rad/s)^2 s)], ``q_beta`` [1/(rad^2 s)], ``q_u`` [1/((m/s)^2 s)],
``q_td`` [1/((N m)^2 s)], ``lam_e`` [1/(W s)] (a watt of extra battery power per second
costs ``lam_e``), ``q_dT`` [1/(N m)^2].

* ``r_ref,k``: the 2-DOF reference (:func:`otd_gym.control.reference.desired_motion`, the
  same model the observation's ``yaw_rate_ref`` comes from, saturated at ``mu g / u``)
  propagated with the steer preview; ``u_ref,k`` the reference-speed preview (now, 0.5 s,
  1 s, 2 s ahead, linear between).
* ``T_d``: the driver's total wheel-torque demand (the pedal). The longitudinal balance
  is soft: the total follows the driver's demand, corrected only as far as the speed error
  of the model asks (at the reference speed with a consistent demand, ``sum T = T_d``).
* Economy: ``T_e`` is the energy-optimal split of ``T_d``
  (:func:`otd_gym.control.economy.economy_split`, paper eqs. 23-28) and ``kappa_i``
  [W/(N m)^2] the local curvature of the wheel's battery power ``P_i(T)`` (motor map
  and reducer efficiency, :func:`baselines.otd.battery_power`) around ``T_e,i``, the
  chord ``(P(T_e + h) - 2 P(T_e) + P(T_e - h)) / h^2`` over ``h = 0.1 T_max beta_g``
  (it sees the reducer's kink at ``T = 0``, where driving costs ``T w / eta_g`` and
  regenerating returns only ``T w eta_g``, and an idle motor's switch-on losses), floored
  at the copper-loss curvature ``2 k_copper / beta_g^2``.

Hard limits, every block:

* the motor envelope at the observed wheel speed, converted to wheel torque as
  :meth:`baselines.base.Baseline.to_action` applies it:
  ``-T_gen beta_g / eta_g <= T_i <= T_max beta_g eta_g``;
* each wheel's friction circle ``Fx^2 + Fy^2 <= (mu Fz)^2`` (paper eq. 21), as the inner
  regular ``n_facets``-gon with vertices at ``(+-mu Fz, 0)``:
  ``cos(th_j) Fx + sin(th_j) Fy <= mu Fz cos(pi / n_facets) + s_i``,
  ``th_j = pi/n_facets + 2 pi j / n_facets``, ``Fx = T_i / r_w``. ``Fy`` is the OTD
  estimate (measured ``a_y`` split over the axles by the static moment balance, over an
  axle's wheels by load; :func:`baselines.otd.otd_problem`) plus the model's predicted
  change of the axle force, ``dFy_f = Cf (d delta - (dv + a dr) / u)``,
  ``dFy_r = -Cr (dv - b dr) / u``, affine in the torques of earlier blocks. The slack
  ``s_i >= 0`` (heavily priced) keeps the QP feasible when the lateral force alone
  already exceeds the polygon; it cannot be used to gain longitudinal force.

The QP's sparsity is fixed at construction; each step updates ``P``, ``q``, ``A``, ``l``,
``u`` in place (``OSQP.update``) and warm-starts from the previous solution shifted by one
block.
"""

from __future__ import annotations

import math
from numbers import Real
from typing import Any

import numpy as np
import osqp
from scipy import sparse

from baselines.base import Baseline
from baselines.otd import battery_power
from otd_gym.control.economy import economy_split, economy_torques_nb
from otd_gym.control.reference import U_MIN_CONTROL, desired_motion, reference_vector
from otd_gym.envs import spaces as S
from otd_gym.params import G

_T_SCALE = 100.0  # [N m] torque unit of the QP's variables (conditioning)
_P_SCALE = 1000.0  # [W] power unit of the epigraph variables


def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a Taylor series (small matrices)."""
    norm = np.abs(a).sum(axis=1).max()
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    x = a / (2.0 ** s)
    out = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 10):
        term = term @ x / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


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
    q_r, q_beta, q_u, q_td, lam_e, q_dT : cost weights (module docstring), >= 0 (q_r > 0)
    n_facets : sides of the friction polygon, even integer in [4, 32]
    rho_slack : price of the friction slack per N of violation [1/N] (the quadratic part
        is ``rho_slack / 100`` [1/N^2]), > 0
    """

    name = "mpc"

    def __init__(self, env: Any, horizon_s: float = 0.5, n_steps: int = 9, n_blocks: int = 4,
                 q_r: float = 1.0e6, q_beta: float = 1.0 / 0.05**2,
                 q_u: float = 1.0 / 0.5**2, q_td: float = 1.0 / 100.0**2,
                 lam_e: float = 1.0e-2, q_dT: float = 1.0 / 200.0**2,
                 n_facets: int = 8, rho_slack: float = 10.0) -> None:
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
        self.q_beta = _check_num("q_beta", q_beta, 0.0, 1e12)
        self.q_u = _check_num("q_u", q_u, 0.0, 1e12)
        self.q_td = _check_num("q_td", q_td, 0.0, 1e6)
        self.lam_e = _check_num("lam_e", lam_e, 0.0, 1e6)
        self.q_dT = _check_num("q_dT", q_dT, 0.0, 1e6)
        self.rho_slack = _check_num("rho_slack", rho_slack, 0.0, 1e9, lo_open=True)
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
        self.tyre = cfg.tyre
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
        self.block_start = np.array([int(np.argmax(blk == b)) for b in range(nb)])
        self.block_dur = np.array([self.h[blk == b].sum() for b in range(nb)])
        self.kM = self.track / (2.0 * self.rw) * np.array([-1.0, 1.0, -1.0, 1.0])  # M_z per N m
        th = np.pi / self.n_facets + 2.0 * np.pi * np.arange(self.n_facets) / self.n_facets
        self.fc, self.fs = np.cos(th), np.sin(th)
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
        self.nt, self.nz = nt, 2 * nt + 4  # z = (T / T_SCALE, s, p / P_SCALE)
        # P pattern: full upper triangle over the torques, diagonal over the slacks
        pr, pc = np.triu_indices(nt)
        pr = np.concatenate([pr, np.arange(nt, nt + 4)])
        pc = np.concatenate([pc, np.arange(nt, nt + 4)])
        self._p_rows, self._p_cols = pr, pc
        # A rows: [torque box (nt); slack >= 0 (4); polygon (nb * 4 * nf)]
        rows, cols = [np.arange(nt), nt + np.arange(4)], [np.arange(nt), nt + np.arange(4)]
        r0 = nt + 4
        poly_rows = []
        for b in range(nb):
            for i in range(4):
                for j in range(nf):
                    row = r0 + (b * 4 + i) * nf + j
                    cs = [4 * b + i] + [4 * bb + w for bb in range(b) for w in range(4)] + [nt + i]
                    rows.append(np.full(len(cs), row))
                    cols.append(np.array(cs))
                    poly_rows.append((row, b, i, j))
        r1 = r0 + nb * 4 * nf
        for k in range(nt):  # epigraph of the wheel's battery power: p >= s_side T
            for side in range(2):
                rows.append(np.full(2, r1 + 2 * k + side))
                cols.append(np.array([k, nt + 4 + k]))
        self._a_rows = np.concatenate(rows)
        self._a_cols = np.concatenate(cols)
        self.n_con = r1 + 2 * nt
        self._pmap = self._csc_order(self._p_rows, self._p_cols, self.nz, self.nz)
        self._amap = self._csc_order(self._a_rows, self._a_cols, self.n_con, self.nz)
        # placeholder values (diagonally dominant, no structural zero); the first step updates them
        P = sparse.csc_matrix((np.where(pr == pc, 1.0, 1e-9), (pr, pc)), shape=(self.nz, self.nz))
        A = sparse.csc_matrix((np.ones(len(self._a_rows)), (self._a_rows, self._a_cols)),
                              shape=(self.n_con, self.nz))
        self.solver = osqp.OSQP()
        self.solver.setup(P, np.zeros(self.nz), A, -np.ones(self.n_con), np.ones(self.n_con),
                          verbose=False, warm_starting=True, polishing=False, eps_abs=1e-4,
                          eps_rel=1e-4, max_iter=400, adaptive_rho=True, check_termination=10)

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
        if episode_start is not None and bool(np.any(episode_start)):
            self.reset()
        return super().predict(obs, state, episode_start, deterministic)

    def _stiffness(self, o: dict[str, np.ndarray], fz: np.ndarray, mu: np.ndarray) -> tuple[float, float]:
        """Secant axle cornering stiffnesses [N/rad] at the observed slip angles (eq. 15)."""
        ty = self.tyre
        c = np.empty(4)
        for i, w in enumerate(S.WHEELS):
            al = float(o[f"slip_angle_{w}"])
            d = mu[i] * max(fz[i], 0.0)
            bb = ty.by / max(mu[i], 1e-3)
            c0 = bb * ty.cy * d
            x = bb * math.tan(al)
            if abs(x) < 1e-4:
                c[i] = c0
            else:
                fy = d * math.sin(ty.cy * math.atan(x - ty.ey * (x - math.atan(x))))
                c[i] = max(fy / math.tan(al), 0.05 * c0)
        return c[0] + c[1], c[2] + c[3]

    def _power_model(self, te: np.ndarray, omega: np.ndarray, regen: bool
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Each wheel's battery power ``P_i(T)`` [W] (motor map and reducer) as a convex
        model: the slopes ``s_+ = P(h) / h`` (driving) and ``s_- = P(-h) / (-h)`` (braking)
        of the piecewise-linear part and the one-sided chord curvature ``kappa`` around
        ``te`` [W/(N m)^2] (on the side of ``te``), floored at the copper-loss curvature.
        Returns ``kappa (4,)`` and ``slope (2, 4)`` (row 0 ``s_+``, row 1 ``s_-``)."""
        tb = self.table
        h = self.h_curv
        one = np.zeros(4)
        om = np.zeros(4)

        def pw(i: int, t: float) -> float:
            one[:] = 0.0
            one[0] = t
            om[:] = omega[i]
            return battery_power(tb.loss, tb.speed_max, tb.torque_max, one, om, self.gear,
                                 self.eta_g, regen)

        kap = np.empty(4)
        slope = np.empty((2, 4))
        for i in range(4):
            sg = 1.0 if te[i] >= 0.0 else -1.0
            t0 = te[i] if abs(te[i]) > h else sg * h
            c = (pw(i, t0) - 2.0 * pw(i, t0 + sg * h) + pw(i, t0 + 2.0 * sg * h)) / (h * h)
            kap[i] = max(c, self.k_copper_w)
            slope[0, i] = pw(i, h) / h
            slope[1, i] = -pw(i, -h) / h
            if slope[1, i] > slope[0, i]:  # keep the epigraph convex (reverse rotation)
                slope[1, i] = slope[0, i]
        return kap, slope

    def qp_data(self, o: dict[str, np.ndarray]) -> dict[str, Any]:
        """Linearise at the observed state and build the QP (dense pieces, SI torques).

        Returns a dict with ``P`` (nz x nz, full symmetric, in QP variables), ``q``, ``A``
        (dense), ``l``, ``u`` and the bounds ``lo``, ``hi`` [N m] and facts used by the tests.
        """
        W = S.WHEELS
        nb, nf, n = self.n_blocks, self.n_facets, self.n_steps
        nt, nz = self.nt, self.nz
        u_meas = float(o["speed"])
        u = max(u_meas, U_MIN_CONTROL)
        lateral = u_meas >= U_MIN_CONTROL
        fz = np.array([o[f"load_{w}"] for w in W])
        mu = np.array([o[f"mu_{w}"] for w in W])
        omega = np.array([o[f"wheel_speed_{w}"] for w in W]) / self.rw
        tmax = np.array([o[f"motor_torque_max_{w}"] for w in W])
        tgen = np.array([o[f"motor_regen_max_{w}"] for w in W])
        regen = bool(o["regen"] > 0.5)
        td = float(o["driver_torque_demand"])
        hi = tmax * self.gear * self.eta_g
        lo = -tgen * self.gear / self.eta_g
        mu_mean = float(mu.mean())
        beta = float(o["sideslip"])
        v0 = u_meas * math.tan(beta)
        r0 = float(o["yaw_rate"])
        # -- lateral model (v, r) with inputs (M_z, delta) ------------------------------
        cf, cr = self._stiffness(o, fz, mu)
        m, iz, a, b = self.m, self.iz, self.a, self.b
        A = np.array([[-(cf + cr) / (m * u), (b * cr - a * cf) / (m * u) - u],
                      [(b * cr - a * cf) / (iz * u), -(a * a * cf + b * b * cr) / (iz * u)]])
        B = np.array([[0.0, cf / m], [1.0 / iz, a * cf / iz]])
        disc = {}
        for hk in np.unique(self.h):
            E = np.zeros((4, 4))
            E[:2, :2], E[:2, 2:] = A, B
            Ed = _expm(E * hk)
            disc[hk] = (Ed[:2, :2], Ed[:2, 2], Ed[:2, 3])
        # steer and speed previews
        st_t = np.array([0.0, 0.25, 0.5])
        st_v = np.array([o["steer"], o["steer_0.25s"], o["steer_0.5s"]], dtype=float)
        delta_mid = np.interp(self.t_mid, st_t, st_v)
        delta_end = np.interp(self.t_end, st_t, st_v)
        sp_t = np.array([0.0, 0.5, 1.0, 2.0])
        sp_v = np.array([o["speed_ref"], o["speed_ref_0.5s"], o["speed_ref_1s"], o["speed_ref_2s"]],
                        dtype=float)
        u_ref = np.interp(self.t_end, sp_t, sp_v)
        # free response y0_k and the sensitivity L_k (per unit M_z of each block)
        y = np.array([v0, r0])
        Ls = np.zeros((2, nb))
        Y0 = np.empty((n, 2))
        L = np.empty((n, 2, nb))
        for k in range(n):
            Ad, bm, bd = disc[self.h[k]]
            y = Ad @ y + bd * delta_mid[k]
            Ls = Ad @ Ls
            Ls[:, self.blk[k]] += bm
            Y0[k], L[k] = y, Ls
        r_ref = np.array([desired_motion(self.refv, u, float(d), mu_mean)[0] for d in delta_end])
        # -- longitudinal: u_k = u0 + sum_b tau_kb (S_b / r_w - F_res) / m_eq ---------
        f_res = self.cda * u_meas * abs(u_meas) + (self.f_roll if u_meas > 0.05 else 0.0) + self.f_dist
        tau = np.zeros((n, nb))
        acc = np.zeros(nb)
        for k in range(n):
            acc[self.blk[k]] += self.h[k]
            tau[k] = acc
        U0 = u_meas - self.t_end * f_res / self.m_eq
        Lu = tau / (self.rw * self.m_eq)  # du_k / dS_b
        # -- maps from torques (SI) to block yaw moments and sums -----------------------
        EM = np.zeros((nb, nt))
        ES = np.zeros((nb, nt))
        for bb in range(nb):
            EM[bb, 4 * bb:4 * bb + 4] = self.kM
            ES[bb, 4 * bb:4 * bb + 4] = 1.0
        H = np.zeros((nt, nt))
        g = np.zeros(nt)
        if lateral:
            wr = self.h * self.q_r
            wb = self.h * self.q_beta / (u * u)
            Lr = L[:, 1, :]  # (n, nb)
            Lv = L[:, 0, :]
            er = Y0[:, 1] - r_ref
            ev = Y0[:, 0]
            Hm = Lr.T @ (wr[:, None] * Lr) + Lv.T @ (wb[:, None] * Lv)
            gm = Lr.T @ (wr * er) + Lv.T @ (wb * ev)
            H += EM.T @ Hm @ EM
            g += EM.T @ gm
        wu = self.h * self.q_u
        eu = U0 - u_ref
        H += ES.T @ (Lu.T @ (wu[:, None] * Lu)) @ ES
        g += ES.T @ (Lu.T @ (wu * eu))
        wtd = self.block_dur * self.q_td
        H += ES.T @ np.diag(wtd) @ ES
        g += ES.T @ (-wtd * td)
        # economy: quadratic around the energy-optimal split of the driver's demand
        tb = self.table
        wm = omega * self.gear
        if td >= 0.0:
            tm_e = economy_torques_nb(tb.p, tb.envelope, tb.loss, tb.speed_max, tb.torque_max,
                                      td / self.eta_g, wm, self.gear)
            te = tm_e * self.gear * self.eta_g
        else:
            tm_e = economy_torques_nb(tb.p, tb.envelope, tb.loss, tb.speed_max, tb.torque_max,
                                      td * self.eta_g, wm, self.gear)
            te = tm_e * self.gear / self.eta_g
        kap, slope = self._power_model(te, omega, regen)
        # the linear part of the power on the demand's side is the propulsion the driver
        # asks for: it is taken out (cost p - s_ref T), so only circulating power costs
        s_ref = slope[0] if td >= 0.0 else slope[1]
        for bb in range(nb):
            sl = slice(4 * bb, 4 * bb + 4)
            wgt = self.block_dur[bb] * self.lam_e * 0.5 * kap
            H[sl, sl] += np.diag(wgt)
            g[sl] += -wgt * te - 0.5 * self.block_dur[bb] * self.lam_e * s_ref
        # move penalty
        if self.q_dT > 0.0:
            D = np.zeros((4 * nb, nt))
            D[:4, :4] = np.eye(4)
            for bb in range(1, nb):
                D[4 * bb:4 * bb + 4, 4 * bb:4 * bb + 4] = np.eye(4)
                D[4 * bb:4 * bb + 4, 4 * (bb - 1):4 * bb] = -np.eye(4)
            ref = np.zeros(4 * nb)
            if self.t_prev is not None:
                ref[:4] = self.t_prev
            else:
                D[:4, :4] = 0.0
            H += self.q_dT * D.T @ D
            g += -self.q_dT * D.T @ ref
        # -- friction polygon -------------------------------------------------------------
        l_ax = a + b
        ay = float(o["accel_y"])
        fyf, fyr = m * ay * b / l_ax, m * ay * a / l_ax
        sf, sr = max(fz[0] + fz[1], 1.0), max(fz[2] + fz[3], 1.0)
        share = np.array([fz[0] / sf, fz[1] / sf, fz[2] / sr, fz[3] / sr])
        fy_est = np.array([fyf, fyf, fyr, fyr]) * share
        cap = mu * np.maximum(fz, 0.0)
        cosn = math.cos(math.pi / nf)
        # predicted axle-force change at each block's start (step index s_b, state before it)
        Aineq = np.zeros((nb * 4 * nf, nz))
        bineq = np.zeros(nb * 4 * nf)
        for bb in range(nb):
            s_b = self.block_start[bb]
            if s_b == 0 or not lateral:
                dfy_const = np.zeros(4)
                dfy_lin = np.zeros((4, nt))
            else:
                yk, Lk = Y0[s_b - 1], L[s_b - 1]
                dv, dr = yk[0] - v0, yk[1] - r0
                dd = delta_end[s_b - 1] - st_v[0]
                dff = cf * (dd - (dv + a * dr) / u)
                dfr = -cr * (dv - b * dr) / u
                # sensitivities of dFy_axle to block moments
                sf_m = -cf * (Lk[0] + a * Lk[1]) / u
                sr_m = -cr * (Lk[0] - b * Lk[1]) / u
                dfy_const = share * np.array([dff, dff, dfr, dfr])
                ax_m = np.array([sf_m, sf_m, sr_m, sr_m]) * share[:, None]  # (4, nb)
                dfy_lin = ax_m @ EM
            for i in range(4):
                rows = slice((bb * 4 + i) * nf, (bb * 4 + i + 1) * nf)
                fy0 = fy_est[i] + dfy_const[i]
                Aineq[rows, :nt] = np.outer(self.fs, dfy_lin[i])
                Aineq[rows, 4 * bb + i] += self.fc / self.rw
                Aineq[rows, nt + i] = -1.0
                bineq[rows] = cap[i] * cosn - self.fs * fy0
        # -- assemble in QP variables z = (T / T_SCALE, s) -----------------------------
        sc = np.concatenate([np.full(nt, _T_SCALE), np.ones(4), np.full(nt, _P_SCALE)])
        P = np.zeros((nz, nz))
        P[:nt, :nt] = 2.0 * H
        P[nt:nt + 4, nt:nt + 4] = np.eye(4) * 2.0 * self.rho_slack / 100.0
        q = np.concatenate([2.0 * g, np.full(4, self.rho_slack),
                            np.repeat(self.block_dur, 4) * self.lam_e])
        P = P * sc[:, None] * sc[None, :]
        q = q * sc
        Abox = np.zeros((nt + 4, nz))
        Abox[:nt, :nt] = np.eye(nt)
        Abox[nt:, nt:nt + 4] = np.eye(4)
        lbox = np.concatenate([np.tile(lo, nb), np.zeros(4)])
        ubox = np.concatenate([np.tile(hi, nb), np.full(4, np.inf)])
        Aepi = np.zeros((2 * nt, nz))
        for k in range(nt):
            for side in range(2):
                Aepi[2 * k + side, k] = slope[side, k % 4]
                Aepi[2 * k + side, nt + 4 + k] = -1.0
        Afull = np.vstack([Abox, Aineq, Aepi]) * sc[None, :]
        lfull = np.concatenate([lbox, np.full(len(bineq) + 2 * nt, -np.inf)])
        ufull = np.concatenate([ubox, bineq, np.zeros(2 * nt)])
        return {"P": P, "q": q, "A": Afull, "l": lfull, "u": ufull, "lo": lo, "hi": hi, "te": te,
                "td": td, "cap": cap, "fy_est": fy_est, "r_ref": r_ref, "u_ref": u_ref,
                "cf": cf, "cr": cr, "f_res": f_res}

    def solve(self, o: dict[str, np.ndarray]) -> tuple[np.ndarray, dict[str, Any]]:
        """Build, update and solve the QP; returns all blocks' torques (nb, 4) [N m] and the data."""
        d = self.qp_data(o)
        Px = d["P"][self._p_rows, self._p_cols][self._pmap]
        Ax = d["A"][self._a_rows, self._a_cols][self._amap]
        self.solver.update(q=d["q"], l=d["l"], u=d["u"], Px=Px, Ax=Ax)
        if self.last_z is not None:
            z0 = self.last_z.copy()
            z0[:self.nt - 4] = self.last_z[4:self.nt]  # shift by one block
            z0[self.nt + 4:-4] = self.last_z[self.nt + 8:]
            self.solver.warm_start(x=z0)
        res = self.solver.solve()
        self.last_status = str(res.info.status)
        self.last_solve_iter = int(res.info.iter)
        z = res.x
        if z is None or not np.all(np.isfinite(z)):
            # no usable solution: the economy split clipped to the bounds
            t = np.clip(d["te"], d["lo"], d["hi"])
            self.last_z = None
            return np.tile(t, (self.n_blocks, 1)), d
        self.last_z = z
        t = np.clip(z[:self.nt].reshape(self.n_blocks, 4) * _T_SCALE, d["lo"], d["hi"])
        return t, d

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
