"""Quasi-static longitudinal model and the energy-optimal speed profile inside the band.

Model (straight road, no slip, the four motors at one speed)
------------------------------------------------------------
Over an interval ``dt`` [s] the car goes linearly from ``v0`` to ``v1`` [m/s]; at the
mean speed ``v = (v0 + v1) / 2`` the total wheel force [N] is

    ``F = m_eq (v1 - v0) / dt + 1/2 rho C_D A_f v^2 + F_roll``,
    ``m_eq = m + 4 J_w / r_w^2``,   ``F_roll = m g f_r`` (0 at a standstill),

the longitudinal balance of the plant (eq. 1 with eq. 6 summed over the wheels, the
rolling lever arm ``d = f_r r_w`` giving ``F_roll``), as the driver's feedforward uses it.
The wheel torque ``T_w = F r_w`` [N m] is split over the motors by the economy table of
:mod:`otd_gym.control.economy` (eqs. 23-28, the same online step the OTD's economy part
takes) at the motor speed ``n = beta_g v / r_w`` [rad/s], with the reducer as the plant
applies it: motoring ``T_m = T_w / (beta_g eta_g)``, generating ``T_m = T_w eta_g / beta_g``.
The battery power [W] is

    ``P = sum_i (T_m,i n + P_loss(T_m,i, n))``      (idle motor, ``T_m,i = 0``: nothing)

A drive demand beyond ``4 T_max(n)`` or a braking demand beyond ``4 T_gen(n)`` (motor side)
is infeasible: the plant clips its actions at +-1 (with ``regen=False`` the same braking
torque comes from the friction brakes and ``P = 0`` while braking). A transition at rest
(``v0 = v1 = 0``) costs nothing.

Dynamic programme (time x speed, a price on distance)
-----------------------------------------------------
On the time grid ``t_k = k dt`` and the speed grid ``v_i = i dv`` the profile minimises

    ``J(lambda) = sum_k [ P(v_k, v_k+1) - lambda (v_k + v_k+1) / 2 ] dt``

(energy minus ``lambda`` [N] times distance; a Lagrange multiplier on the distance
constraint) over speeds inside the trace's tolerance band (given on the control grid, e.g.
:func:`otd_gym.metrics.tolerance_band` as :func:`baselines.dp.solve` passes it; shrunk by
``margin_kmh`` on both sides). A coast arc (below) costs ``-lambda`` times its distance. The band holds at every control
step: the straight segment between two grid nodes is checked against the band at every
control-grid time in between. Where the trace is at a standstill the profile is 0 (the
driver holds the car there whatever its target shift); it starts at the trace's first
speed and ends at its last (both to the nearest grid node). ``lambda`` is bisected so that
the end distance lands at ``(1 + distance_target)`` times the trace's (both by the
trapezoid rule on the same grid). Because ``(v0 + v1)`` and ``(v1 - v0)`` are integers
times ``dv``, every transition's cost sits in one table over (speed-index sum, index
difference), computed once; each bisection step is one compiled backward pass.

Coasting. A grid step is free of battery power only at exactly ``F = 0`` (all four motors
idle), which the speed grid hits only by chance; near a coast it pays the no-load loss of the
motor pair the economy split keeps on (``p = 1``). The programme therefore also offers coast
arcs: from node ``v_i`` at ``t_k``, ``n = 1 .. coast_s / dt`` steps with the motors idle on the
exact coast-down ``m_eq v' = -(1/2 rho C_D A_f v^2 + F_roll)`` (:func:`coast_speed`), at no
battery energy, its distance integrated exactly, the band checked on the exact speed at
every control step of the arc; it lands on the grid node just below the coasted speed (the
grid never gives free speed). On NEDC (margin 0.1 km/h, dv 0.125 km/h, dt 0.5 s) the arcs
raise the predicted saving from 4.3 % to 5.0 %; letting every step time-share freely between
coasting and driving (the lower convex hull of ``P(F)`` through ``(0, 0)``) would give 5.7 %,
but a driver following a speed target cannot pulse the torque inside a step.

A profile found with the price is optimal for the distance it lands on (the energy-distance
frontier's supporting line): the oracle of this model, not of the 7-DOF plant (which adds
tyre slip, load transfer and the driver's tracking; see :class:`baselines.dp.DP`).

Pieces. :func:`solve_band` is three reusable steps on a whole trace: :func:`dp_tables` (the
transition and coast tables of the car on the grid, independent of the trace),
:func:`shrink_band` (the trace and its band on whole DP steps, shrunk) and
:func:`solve_grid` (the passes and the price bisection from a start node to an end node
towards a distance). The preview ``dp`` (``horizon_s``, :class:`baselines.dp.DP`) runs the
same steps on the window of the trace it knows.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from otd_gym.control.economy import EconomyTable, economy_split, economy_torques_nb
from otd_gym.params import G, VehicleParams
from otd_gym.physics.motor import MotorModel, envelope_lookup, loss_lookup

#: bump when the model or the programme changes (part of every cache key)
MODEL_VERSION = "qs-dp-3"
_INF = 1e300


@dataclass(frozen=True)
class QuasiStaticCar:
    """The constants of the quasi-static model (SI), from a vehicle and a motor.

    ``m_eq`` [kg] effective mass with the four wheels' inertia; ``cda_half`` [kg/m]
    ``1/2 rho C_D A_f``; ``f_roll`` [N] ``m g f_r``; ``r_w`` [m]; ``gear`` ``beta_g`` [-];
    ``eta_g`` [-]; ``regen``: braking through the motors (else friction, ``P = 0``).
    """

    m_eq: float
    cda_half: float
    f_roll: float
    r_w: float
    gear: float
    eta_g: float
    regen: bool

    @classmethod
    def from_params(cls, vehicle: VehicleParams, regen: bool = True) -> QuasiStaticCar:
        v = vehicle
        return cls(
            m_eq=v.mass + 4.0 * v.wheel_inertia / v.wheel_radius**2,
            cda_half=0.5 * v.air_density * v.drag_coefficient * v.frontal_area,
            f_roll=v.mass * G * v.rolling_resistance,
            r_w=v.wheel_radius, gear=v.gear_ratio, eta_g=v.gear_efficiency, regen=bool(regen),
        )

    def vector(self) -> np.ndarray:
        return np.array([self.m_eq, self.cda_half, self.f_roll, self.r_w, self.gear, self.eta_g,
                         1.0 if self.regen else 0.0])


@njit(cache=True)
def road_load(car: np.ndarray, v: float) -> float:
    """``1/2 rho C_D A_f v^2 + m g f_r`` [N] at speed ``v >= 0`` [m/s] (no rolling at rest)."""
    return car[1] * v * v + (car[2] if v > 0.0 else 0.0)


@njit(cache=True)
def battery_power_qs(car: np.ndarray, p_table: np.ndarray, envelope: np.ndarray, loss: np.ndarray,
                     speed_max: float, torque_max: float, v: float, f: float) -> float:
    """Battery power [W] to give the wheel force ``f`` [N] at speed ``v`` [m/s] with the
    economy split (module docstring); ``inf`` where the motors cannot give ``f``."""
    rw, gear, eta_g, regen = car[3], car[4], car[5], car[6] > 0.5
    if v <= 0.0:
        return 0.0 if f <= 0.0 else _INF
    tw = f * rw
    if tw == 0.0:
        return 0.0  # the four motors idle
    n = gear * v / rw
    if tw > 0.0:
        if tw / (gear * eta_g) > 4.0 * envelope_lookup(envelope, speed_max, n, 0) * (1.0 + 1e-12):
            return _INF
        td_motor = tw / eta_g  # economy_torques_nb divides by beta_g: T_m = T_w / (beta_g eta_g)
    else:
        if -tw * eta_g / gear > 4.0 * envelope_lookup(envelope, speed_max, n, 1) * (1.0 + 1e-12):
            return _INF
        if not regen:
            return 0.0  # friction brakes: nothing drawn, nothing recovered
        td_motor = tw * eta_g  # T_m = T_w eta_g / beta_g
    ns = np.full(4, n)
    tm = economy_torques_nb(p_table, envelope, loss, speed_max, torque_max, td_motor, ns, gear)
    p = 0.0
    for i in range(4):
        if tm[i] != 0.0:
            p += tm[i] * n + loss_lookup(loss, speed_max, torque_max, tm[i], n)
    return p


@njit(cache=True)
def transition_table(car: np.ndarray, p_table: np.ndarray, envelope: np.ndarray, loss: np.ndarray,
                     speed_max: float, torque_max: float, dv: float, dt: float, n_sum: int,
                     dmax: int) -> np.ndarray:
    """Energy [J] of every grid transition: ``E[s, d + dmax]`` for ``v0 = i dv``,
    ``v1 = j dv`` with ``s = i + j``, ``d = j - i`` (``inf``: infeasible)."""
    out = np.empty((n_sum, 2 * dmax + 1))
    for s in range(n_sum):
        v = 0.5 * s * dv
        for d in range(-dmax, dmax + 1):
            if (s + d) % 2 != 0 or s + d < 0 or s - d < 0:
                out[s, d + dmax] = _INF  # not a pair of grid nodes
                continue
            if s == 0:
                out[s, d + dmax] = 0.0
                continue
            f = car[0] * d * dv / dt + road_load(car, v)
            pw = battery_power_qs(car, p_table, envelope, loss, speed_max, torque_max, v, f)
            out[s, d + dmax] = pw * dt if pw < _INF else _INF
    return out


@njit(cache=True)
def segment_ranges(imin: np.ndarray, imax: np.ndarray, lo_s: np.ndarray, hi_s: np.ndarray,
                   tau: np.ndarray, dv: float, jlo: np.ndarray, jhi: np.ndarray) -> None:
    """For each step k and node i, the next nodes j whose straight segment stays inside
    ``[lo_s[k, m], hi_s[k, m]]`` at the fractions ``tau[m]`` of the step (0 < tau < 1):
    ``v_i (1 - tau) + v_j tau`` in the band, i.e. j in ``[jlo[k, i - imin[k]], jhi[...]]``."""
    n_k = imin.size - 1
    n_m = tau.size
    for k in range(n_k):
        for i in range(imin[k], imax[k] + 1):
            vi = i * dv
            a, b = imin[k + 1], imax[k + 1]
            for m in range(n_m):
                t = tau[m]
                # v_j >= (lo - v_i (1 - t)) / t and v_j <= (hi - v_i (1 - t)) / t
                need_lo = (lo_s[k, m] - vi * (1.0 - t)) / t
                need_hi = (hi_s[k, m] - vi * (1.0 - t)) / t
                a = max(a, int(math.ceil(need_lo / dv - 1e-9)))
                b = min(b, int(math.floor(need_hi / dv + 1e-9)))
            jlo[k, i - imin[k]] = a
            jhi[k, i - imin[k]] = b


@njit(cache=True)
def coast_speed(car: np.ndarray, v0: float, t: float) -> float:
    """Speed [m/s] after coasting (all motors idle) for ``t`` [s] from ``v0 > 0``:
    ``m_eq v' = -(c v^2 + F_roll)`` gives ``v = s tan(atan(v0 / s) - w t)`` with
    ``s = sqrt(F_roll / c)``, ``w = sqrt(c F_roll) / m_eq``, and rest after the stop."""
    m, c, f = car[0], car[1], car[2]
    if v0 <= 0.0:
        return 0.0
    if c <= 0.0:
        return max(v0 - f / m * t, 0.0)
    if f <= 0.0:
        return v0 / (1.0 + c * v0 * t / m)
    sc = math.sqrt(f / c)
    w = math.sqrt(c * f) / m
    phi = math.atan(v0 / sc) - w * t
    return sc * math.tan(phi) if phi > 0.0 else 0.0


@njit(cache=True)
def coast_distance(car: np.ndarray, v0: float, t: float) -> float:
    """Distance [m] coasted in ``t`` [s] from ``v0``: ``(s / w) ln(cos(phi) / cos(phi0))``."""
    m, c, f = car[0], car[1], car[2]
    if v0 <= 0.0:
        return 0.0
    if c <= 0.0:
        ts = min(t, v0 * m / f) if f > 0.0 else t
        return v0 * ts - 0.5 * (f / m) * ts * ts
    if f <= 0.0:
        return m / c * math.log(1.0 + c * v0 * t / m)
    sc = math.sqrt(f / c)
    w = math.sqrt(c * f) / m
    phi0 = math.atan(v0 / sc)
    phi = max(phi0 - w * t, 0.0)
    return sc / w * math.log(math.cos(phi) / math.cos(phi0))


@njit(cache=True)
def coast_tables(car: np.ndarray, n_nodes: int, n_arc: int, dv: float, dt: float, c_speed: np.ndarray,
                 c_land: np.ndarray, c_dist: np.ndarray) -> None:
    """Coast arcs from node i over n = 1..n_arc steps: the exact speed ``c_speed[i, n]``,
    the node below it ``c_land[i, n]`` (where the programme goes on: it never gains speed
    from the grid) and the distance ``c_dist[i, n]`` [m]."""
    for i in range(n_nodes):
        for n in range(n_arc + 1):
            v = coast_speed(car, i * dv, n * dt)
            c_speed[i, n] = v
            c_land[i, n] = int(math.floor(v / dv + 1e-9))
            c_dist[i, n] = coast_distance(car, i * dv, n * dt)


@njit(cache=True)
def coast_reach(car: np.ndarray, imin: np.ndarray, imax: np.ndarray, lo_c: np.ndarray, hi_c: np.ndarray,
                sub: int, control_dt: float, dv: float, n_arc: int, nmax: np.ndarray) -> None:
    """``nmax[k, i - imin[k]]``: the longest coast arc (in DP steps, <= n_arc) from node i
    at step k whose exact speed stays inside the band at every control step it covers."""
    n_k = imin.size - 1
    n_c = lo_c.size - 1
    for k in range(n_k):
        for i in range(imin[k], imax[k] + 1):
            best = 0
            if i > 0:
                v0 = i * dv
                for m in range(1, min(n_arc, n_k - k) * sub + 1):
                    idx = k * sub + m
                    if idx > n_c:
                        break
                    v = coast_speed(car, v0, m * control_dt)
                    if v < lo_c[idx] - 1e-12 or v > hi_c[idx] + 1e-12:
                        break
                    if m % sub == 0:
                        best = m // sub
            nmax[k, i - imin[k]] = best


@njit(cache=True)
def dp_pass(table: np.ndarray, dmax: int, imin: np.ndarray, imax: np.ndarray, jlo: np.ndarray,
            jhi: np.ndarray, i_end: int, lam: float, dv: float, dt: float, nmax: np.ndarray,
            c_land: np.ndarray, c_dist: np.ndarray, policy: np.ndarray, arc: np.ndarray,
            value: np.ndarray) -> float:
    """Backward pass of ``J(lambda)`` (module docstring). A node's choice is a one-step
    transition to ``policy[k, i - imin[k]]`` (``arc = 0``), or a coast arc of ``arc`` steps
    (free of battery energy) landing on that node; -1: no feasible path. Returns ``J``
    from the start node."""
    n_k = imin.size - 1
    value[:] = _INF
    value[n_k, i_end - imin[n_k]] = 0.0
    price = lam * dv * 0.5 * dt  # per unit of the index sum
    for k in range(n_k - 1, -1, -1):
        base = imin[k + 1]
        for i in range(imin[k], imax[k] + 1):
            r = i - imin[k]
            best = _INF
            arg = -1
            n_best = 0
            a = max(jlo[k, r], i - dmax)
            b = min(jhi[k, r], i + dmax)
            for j in range(a, b + 1):
                e = table[i + j, j - i + dmax]
                if e >= _INF:
                    continue
                c = value[k + 1, j - base]
                if c >= _INF:
                    continue
                c += e - price * (i + j)
                if c < best:
                    best = c
                    arg = j
            for n in range(1, nmax[k, r] + 1):
                j = c_land[i, n]
                if j < imin[k + n] or j > imax[k + n]:
                    continue
                c = value[k + n, j - imin[k + n]]
                if c >= _INF:
                    continue
                c -= lam * c_dist[i, n]
                if c < best:
                    best = c
                    arg = j
                    n_best = n
            value[k, r] = best
            policy[k, r] = arg
            arc[k, r] = n_best
    return value[0, 0]


@njit(cache=True)
def follow(policy: np.ndarray, arc: np.ndarray, imin: np.ndarray, i0: int, table: np.ndarray, dmax: int,
           dv: float, dt: float, c_speed: np.ndarray, c_dist: np.ndarray, v_out: np.ndarray,
           coast_out: np.ndarray, d_out: np.ndarray) -> tuple[bool, float, float]:
    """The path from ``i0``: speeds at the grid times (exact inside a coast arc, the node
    it lands on at its end), which steps coast, the distance [m] covered by each grid time
    (``d_out``; exact inside a coast arc) and the energy [J] and distance [m]."""
    n_k = imin.size - 1
    k = 0
    i = i0
    v_out[0] = i0 * dv
    d_out[0] = 0.0
    energy = 0.0
    dist = 0.0
    while k < n_k:
        r = i - imin[k]
        j = policy[k, r]
        if j < 0:
            return False, energy, dist
        n = arc[k, r]
        if n == 0:
            energy += table[i + j, j - i + dmax]
            dist += (i + j) * 0.5 * dv * dt
            coast_out[k] = False
            v_out[k + 1] = j * dv
            d_out[k + 1] = dist
            k += 1
        else:
            for q in range(1, n + 1):
                v_out[k + q] = c_speed[i, q]
                coast_out[k + q - 1] = True
                d_out[k + q] = dist + c_dist[i, q]
            v_out[k + n] = j * dv
            dist += c_dist[i, n]
            d_out[k + n] = dist
            k += n
        i = j
    return True, energy, dist


@dataclass(frozen=True, eq=False)
class DPSolution:
    """An energy-optimal speed profile on the DP grid and its figures.

    ``t`` [s] the grid times, ``v`` [m/s] the profile at them (linear in between),
    ``v_ref`` [m/s] the trace there; ``lo``/``hi`` [m/s] the band the DP used (shrunk by
    the margin; where the trace stands still both are 0); ``energy_J`` the profile's
    battery energy on the quasi-static model, ``energy_ref_J`` the trace's on the same
    model and grid; ``distance_m`` / ``distance_ref_m`` (trapezoid rule on the grid);
    ``lam`` [N] the distance price; ``solve_s`` the wall time of the solve [s];
    ``coast[k]``: the step from ``t[k]`` to ``t[k + 1]`` coasts (all four motors idle).
    """

    t: np.ndarray
    v: np.ndarray
    v_ref: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    coast: np.ndarray
    energy_J: float
    energy_ref_J: float
    distance_m: float
    distance_ref_m: float
    lam: float
    solve_s: float
    dv_kmh: float
    dt_s: float
    margin_kmh: float

    @property
    def saving(self) -> float:
        """Predicted saving vs driving the trace itself, ``1 - E / E_ref`` [-]."""
        return 1.0 - self.energy_J / self.energy_ref_J

    @property
    def distance_error(self) -> float:
        """``D / D_ref - 1`` [-]."""
        return self.distance_m / self.distance_ref_m - 1.0

    def speed_at(self, t: np.ndarray | float) -> np.ndarray:
        """The profile [m/s] at times ``t`` [s] (linear between nodes, held at the ends)."""
        return np.interp(t, self.t, self.v)


def _check_pos(name: str, value: float, lo: float, hi: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}; allowed: a number in ({lo}, {hi}]") from None
    if not (math.isfinite(v) and lo < v <= hi):
        raise ValueError(f"{name} = {value!r}; allowed: a number in ({lo}, {hi}]")
    return v


def check_options(*, dv_kmh: float, dt_s: float, margin_kmh: float, distance_target: float,
                  coast_s: float) -> dict[str, float]:
    """The grid and band options of :func:`solve` as floats; a bad one raises ValueError
    naming it, its value and the allowed range."""
    out = {"dv_kmh": _check_pos("dv_kmh", dv_kmh, 0.0, 2.0), "dt_s": _check_pos("dt_s", dt_s, 0.0, 5.0)}
    for name, value, lo, hi, unit in (("margin_kmh", margin_kmh, 0.0, 1.5, " km/h"),
                                      ("distance_target", distance_target, -0.005, 0.005, ""),
                                      ("coast_s", coast_s, 0.0, 60.0, " s")):
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"{name} = {value!r}; allowed: a number in [{lo}, {hi}]{unit}")
        out[name] = v
    return out


def trace_energy(car: QuasiStaticCar, table: EconomyTable, v: np.ndarray, dt: float) -> float:
    """Battery energy [J] of the speed samples ``v`` [m/s] (step ``dt`` [s]) on the model
    (``inf`` if the motors cannot follow them)."""
    cv = car.vector()
    e = 0.0
    for v0, v1 in zip(v[:-1], v[1:]):
        vm = 0.5 * (v0 + v1)
        f = car.m_eq * (v1 - v0) / dt + road_load(cv, vm)
        e += dt * battery_power_qs(cv, table.p, table.envelope, table.loss, table.speed_max,
                                   table.torque_max, vm, f)
    return e


@dataclass(frozen=True, eq=False)
class DPTables:
    """The part of the programme that does not depend on the trace: the car on the grid.

    ``cv`` the car's constants (:meth:`QuasiStaticCar.vector`), ``economy`` the motors'
    economy table; ``dv`` [m/s] the speed step, ``sub`` control steps of ``control_dt`` [s]
    per DP step ``dt = sub control_dt`` [s]; ``etab`` the energies of every transition
    between nodes ``0 .. n_nodes - 1`` (:func:`transition_table`, ``dmax`` the largest
    index change), ``c_speed``, ``c_land``, ``c_dist`` the coast arcs of up to ``n_arc``
    steps from those nodes (:func:`coast_tables`). Every entry depends on its own indices
    only, so a larger table agrees with a smaller one wherever both have it.
    """

    car: QuasiStaticCar
    cv: np.ndarray
    economy: EconomyTable
    dv: float
    dt: float
    sub: int
    control_dt: float
    dmax: int
    etab: np.ndarray
    n_arc: int
    c_speed: np.ndarray
    c_land: np.ndarray
    c_dist: np.ndarray

    @property
    def n_nodes(self) -> int:
        return int(self.c_speed.shape[0])


def dp_tables(car: QuasiStaticCar, economy: EconomyTable, dv: float, sub: int, control_dt: float,
              coast_s: float, n_nodes: int) -> DPTables:
    """The transition and coast tables of the speed nodes ``0 .. n_nodes - 1`` (step ``dv``
    [m/s]) for DP steps of ``sub`` control steps of ``control_dt`` [s]."""
    cv = car.vector()
    dt = sub * control_dt
    a_max = 6.0  # [m/s^2] beyond the motors' reach at this mass (4 x 100 N m x 3.5 / 0.3 m / m)
    dmax = int(math.ceil(a_max * dt / dv))
    etab = transition_table(cv, economy.p, economy.envelope, economy.loss, economy.speed_max,
                            economy.torque_max, dv, dt, 2 * n_nodes - 1, dmax)
    n_arc = int(round(coast_s / dt))
    c_speed = np.zeros((n_nodes, n_arc + 1))
    c_land = np.zeros((n_nodes, n_arc + 1), np.int64)
    c_dist = np.zeros((n_nodes, n_arc + 1))
    coast_tables(cv, n_nodes, n_arc, dv, dt, c_speed, c_land, c_dist)
    return DPTables(car=car, cv=cv, economy=economy, dv=dv, dt=dt, sub=sub, control_dt=control_dt, dmax=dmax,
                    etab=etab, n_arc=n_arc, c_speed=c_speed, c_land=c_land, c_dist=c_dist)


def shrink_band(v_ref: np.ndarray, band_lo: np.ndarray, band_hi: np.ndarray, sub: int,
                margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The trace and its band [m/s] on a whole number ``n_k`` of DP steps of ``sub`` control
    steps (the trace's last value held to fill the last step, as the env holds it for the
    driver's preview), the band shrunk by ``margin`` [m/s] on both sides and closed (both
    bounds 0) where the trace stands still. Returns ``(v_ref, lo, hi, n_k)``."""
    n_k = max(1, int(math.ceil((v_ref.size - 1) / sub)))
    lo_c, hi_c = band_lo, band_hi
    if n_k * sub > v_ref.size - 1:
        pad = n_k * sub - (v_ref.size - 1)
        v_ref, lo_c, hi_c = (np.concatenate([a, np.full(pad, a[-1])]) for a in (v_ref, lo_c, hi_c))
    lo_c = np.maximum(lo_c + margin, 0.0)
    hi_c = hi_c - margin
    still = v_ref <= 0.0
    lo_c[still] = 0.0
    hi_c[still] = 0.0
    return v_ref, lo_c, hi_c, n_k


@dataclass(frozen=True, eq=False)
class GridPath:
    """The optimal path of :func:`solve_grid`: speeds ``v`` [m/s] at the DP nodes, ``coast``
    per step, ``d_cum`` [m] the distance covered by each node, its ``energy_J`` and
    ``distance_m``, the price ``lam`` [N]; ``v_ref``, ``lo``, ``hi`` [m/s] the trace and the
    (shrunk) band at the nodes; ``distance_ref_m`` the trace's distance over the nodes."""

    v: np.ndarray
    coast: np.ndarray
    d_cum: np.ndarray
    energy_J: float
    distance_m: float
    lam: float
    v_ref: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    distance_ref_m: float


def solve_grid(tab: DPTables, v_ref: np.ndarray, lo_c: np.ndarray, hi_c: np.ndarray, n_k: int, i0: int,
               i_end: int, target: float | None, distance_tol: float, target_rel: float = 0.0,
               what: str = "", t0: float = 0.0) -> GridPath:
    """The programme of the module docstring on a trace already on whole DP steps
    (:func:`shrink_band`): from node ``i0`` to node ``i_end``, the price bisected until the
    distance lands within ``distance_tol`` (relative to the trace's distance ``D_ref`` over
    the nodes) of ``target`` [m] (None: ``(1 + target_rel) D_ref``). ``what`` names the grid
    in the errors; ``t0`` [s] is the time of the first node there."""
    sub, dv, dt = tab.sub, tab.dv, tab.dt
    idx_nodes = np.arange(n_k + 1) * sub
    vr_nodes = v_ref[idx_nodes]
    imin = np.ceil(lo_c[idx_nodes] / dv - 1e-9).astype(np.int64)
    imax = np.floor(hi_c[idx_nodes] / dv + 1e-9).astype(np.int64)
    imin[0] = imax[0] = i0
    imin[-1] = imax[-1] = i_end
    if np.any(imax < imin):
        k = int(np.flatnonzero(imax < imin)[0])
        raise ValueError(f"the band is empty at t = {t0 + k * dt:g} s with {what}; allowed: a smaller "
                         "margin or a finer grid")
    if int(imax.max()) >= tab.n_nodes:
        raise ValueError(f"the tables reach speed node {tab.n_nodes - 1}, the band node {int(imax.max())}")
    # band inside each step (control-grid times strictly between the nodes)
    tau = np.arange(1, sub) / sub
    lo_s = np.zeros((n_k, max(sub - 1, 0)))
    hi_s = np.zeros((n_k, max(sub - 1, 0)))
    if sub > 1:
        inner = idx_nodes[:-1, None] + np.arange(1, sub)[None, :]
        lo_s[:] = lo_c[inner]
        hi_s[:] = hi_c[inner]
    width = int((imax - imin).max()) + 1
    jlo = np.zeros((n_k, width), np.int64)
    jhi = np.zeros((n_k, width), np.int64)
    segment_ranges(imin, imax, lo_s, hi_s, tau, dv, jlo, jhi)
    etab, dmax, c_speed, c_land, c_dist = tab.etab, tab.dmax, tab.c_speed, tab.c_land, tab.c_dist
    nmax = np.zeros((n_k, width), np.int64)
    if tab.n_arc > 0:
        coast_reach(tab.cv, imin, imax, lo_c, hi_c, sub, tab.control_dt, dv, tab.n_arc, nmax)
    policy = np.empty((n_k, width), np.int64)
    arc = np.zeros((n_k, width), np.int64)
    value = np.empty((n_k + 1, width))
    v_path = np.empty(n_k + 1)
    d_path = np.empty(n_k + 1)
    coast_path = np.zeros(n_k, np.bool_)
    d_ref = float(np.sum(0.5 * (vr_nodes[:-1] + vr_nodes[1:])) * dt)
    if target is None:
        target = d_ref * (1.0 + float(target_rel))

    def run(lam: float) -> tuple[float, float, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        j = dp_pass(etab, dmax, imin, imax, jlo, jhi, i_end, lam, dv, dt, nmax, c_land, c_dist,
                    policy, arc, value)
        ok, energy, dist = (False, 0.0, 0.0) if j >= _INF else follow(
            policy, arc, imin, i0, etab, dmax, dv, dt, c_speed, c_dist, v_path, coast_path, d_path)
        if not ok:
            raise ValueError(f"no feasible profile inside the band ({what}); allowed: a finer grid or a "
                             "smaller margin")
        return dist, energy, (v_path.copy(), coast_path.copy(), d_path.copy())

    def miss(dist: float) -> float:  # |D - D_target| / D_ref (0 for a trace that stands still)
        return abs(dist - target) / d_ref if d_ref > 0.0 else 0.0

    # bracket the price: D(lambda) is non-decreasing; a negative price (a car that would
    # cover more than the trace at no price) is bracketed the same way, downwards
    res0 = run(0.0)
    best = (miss(res0[0]), 0.0, res0)
    if best[0] > distance_tol:
        step = 200.0 if res0[0] < target else -200.0
        lam_a, res_a = 0.0, res0
        lam_b, res_b = step, run(step)
        while (res_b[0] < target) == (res0[0] < target) and abs(lam_b) < 1e6:
            lam_a, res_a = lam_b, res_b
            lam_b *= 2.0
            res_b = run(lam_b)
        (lam_lo, res_lo), (lam_hi, res_hi) = sorted(((lam_a, res_a), (lam_b, res_b)), key=lambda x: x[0])
        for lam, res in ((lam_lo, res_lo), (lam_hi, res_hi)):
            err = miss(res[0])
            if err < best[0]:
                best = (err, lam, res)
        for _ in range(60):
            if best[0] <= distance_tol or lam_hi - lam_lo < 1e-9 * max(lam_hi, 1.0):
                break
            lam = 0.5 * (lam_lo + lam_hi)
            res = run(lam)
            err = miss(res[0])
            if err < best[0]:
                best = (err, lam, res)
            if res[0] < target:
                lam_lo = lam
            else:
                lam_hi = lam
    _, lam, (dist, energy, (v, coast, d_cum)) = best
    return GridPath(v=v, coast=coast, d_cum=d_cum, energy_J=energy, distance_m=dist, lam=float(lam),
                    v_ref=vr_nodes, lo=lo_c[idx_nodes], hi=hi_c[idx_nodes], distance_ref_m=d_ref)


def check_trace(v_ref: np.ndarray, band_lo: np.ndarray, band_hi: np.ndarray) -> tuple[np.ndarray, ...]:
    """The trace and its band as float arrays; ValueError unless the trace is 1-D, >= 2
    finite speeds >= 0 and the band finite, of its shape."""
    v_ref = np.asarray(v_ref, float)
    if v_ref.ndim != 1 or v_ref.size < 2 or not np.all(np.isfinite(v_ref)) or np.any(v_ref < 0):
        raise ValueError(f"v_ref: a 1-D trace of >= 2 finite speeds >= 0 is required, got shape "
                         f"{v_ref.shape}")
    lo_c = np.array(band_lo, float)
    hi_c = np.array(band_hi, float)
    if lo_c.shape != v_ref.shape or hi_c.shape != v_ref.shape or not (np.all(np.isfinite(lo_c))
                                                                      and np.all(np.isfinite(hi_c))):
        raise ValueError(f"band_lo, band_hi: finite arrays of the trace's shape {v_ref.shape} are required, "
                         f"got {lo_c.shape} and {hi_c.shape}")
    return v_ref, lo_c, hi_c


def solve_band(v_ref: np.ndarray, band_lo: np.ndarray, band_hi: np.ndarray, control_dt: float,
               vehicle: VehicleParams | None = None,
               motor: MotorModel | None = None, regen: bool = True, dv_kmh: float = 0.25,
               dt_s: float = 1.0, margin_kmh: float = 0.5, distance_target: float = 0.0,
               distance_tol: float = 2e-4, coast_s: float = 20.0) -> DPSolution:
    """The energy-optimal profile of the trace ``v_ref`` [m/s] inside the band
    ``[band_lo, band_hi]`` [m/s], both sampled every ``control_dt`` [s] (module docstring).

    Parameters
    ----------
    v_ref : the trace on the control grid (``EnvCore.vref`` row, ``length + 1`` samples)
    band_lo, band_hi : the tolerance band on the same grid
    control_dt : the env's control step [s] (the band and its checks are on this grid)
    vehicle, motor : the car (defaults: paper Table 2, synthetic motor)
    regen : braking through the motors (True) or the friction brakes (False)
    dv_kmh : speed-grid step [km/h], in (0, 2]
    dt_s : time-grid step [s], in (0, 5]; rounded to a whole number of control steps, the
        trace's last value held to fill the last step
    margin_kmh : the band is shrunk by this on both sides [km/h], in [0, 1.5] (room for the
        plant's tracking error when the profile is replayed)
    distance_target : aimed ``D / D_ref - 1`` [-], in [-0.005, 0.005]
    distance_tol : accepted ``|D / D_ref - 1 - distance_target|`` [-] of the bisection,
        in (0, 0.005]; if no price lands inside, the closest of the bracket is returned
    coast_s : the longest coast arc [s], in [0, 60] (0: no coasting, every step on the grid)
    """
    t0 = time.perf_counter()
    control_dt = _check_pos("control_dt", control_dt, 0.0, 0.5)
    opts = check_options(dv_kmh=dv_kmh, dt_s=dt_s, margin_kmh=margin_kmh, distance_target=distance_target,
                         coast_s=coast_s)
    dv_kmh, dt_s, margin_kmh, coast_s = opts["dv_kmh"], opts["dt_s"], opts["margin_kmh"], opts["coast_s"]
    distance_target = opts["distance_target"]
    distance_tol = _check_pos("distance_tol", distance_tol, 0.0, 0.005)
    v_ref, lo_c, hi_c = check_trace(v_ref, band_lo, band_hi)
    vehicle = vehicle or VehicleParams()
    car = QuasiStaticCar.from_params(vehicle, regen)
    table = economy_split(motor)
    dv = dv_kmh / 3.6
    margin = margin_kmh / 3.6
    sub = max(1, int(round(dt_s / control_dt)))  # control steps per DP step
    v_ref, lo_c, hi_c, n_k = shrink_band(v_ref, lo_c, hi_c, sub, margin)
    i0 = int(round(v_ref[0] / dv))
    i_end = int(round(v_ref[-1] / dv))
    idx_nodes = np.arange(n_k + 1) * sub
    imax = np.floor(hi_c[idx_nodes] / dv + 1e-9).astype(np.int64)
    n_nodes = max(int(imax[1:-1].max()) if n_k > 1 else 0, i0, i_end) + 1
    tab = dp_tables(car, table, dv, sub, control_dt, coast_s, n_nodes)
    path = solve_grid(tab, v_ref, lo_c, hi_c, n_k, i0, i_end, None, distance_tol, distance_target,
                      f"dv_kmh = {dv_kmh}, dt_s = {dt_s}, margin_kmh = {margin_kmh}")
    v = path.v
    v[0], v[-1] = v_ref[0], v_ref[-1]  # the plant starts and ends on the trace (< dv/2 away)
    dt = tab.dt
    t = np.arange(n_k + 1) * dt
    return DPSolution(
        t=t, v=v, v_ref=path.v_ref, lo=path.lo, hi=path.hi, coast=path.coast,
        energy_J=path.energy_J, energy_ref_J=trace_energy(car, table, path.v_ref, dt),
        distance_m=path.distance_m, distance_ref_m=path.distance_ref_m, lam=path.lam,
        solve_s=time.perf_counter() - t0, dv_kmh=dv_kmh, dt_s=dt, margin_kmh=margin_kmh,
    )


def problem_key(v_ref: np.ndarray, control_dt: float, vehicle: VehicleParams, motor: MotorModel,
                regen: bool, **options: float) -> str:
    """A hash of everything a :func:`solve` result depends on (trace, grid, car, motor
    tables, options, :data:`MODEL_VERSION`): the on-disk cache key."""
    h = hashlib.sha256()
    h.update(MODEL_VERSION.encode())
    h.update(np.ascontiguousarray(np.asarray(v_ref, float)).tobytes())
    h.update(repr((float(control_dt), bool(regen), sorted(options.items()))).encode())
    h.update(repr(sorted(vars(vehicle).items())).encode())
    for arr in (motor.envelope, motor.loss):
        h.update(np.ascontiguousarray(arr, float).tobytes())
    h.update(repr((float(motor.speed_max), float(motor.torque_max))).encode())
    return h.hexdigest()[:32]


__all__ = ["DPSolution", "DPTables", "GridPath", "MODEL_VERSION", "QuasiStaticCar", "battery_power_qs",
           "check_options", "check_trace", "coast_distance", "coast_speed", "dp_tables", "problem_key",
           "road_load", "shrink_band", "solve_band", "solve_grid", "trace_energy"]
