"""The 7-DOF plant against closed-form physics and the numerical requirements."""

from __future__ import annotations

import math

import numpy as np
import pytest

from otd_gym.control.reference import reference_vector, steady_state_gain
from otd_gym.envs.core import CoreConfig, EnvCore
from otd_gym.params import SURFACES, G
from otd_gym.physics import vehicle as V


class Plant:
    """Open-loop plant driver for tests: one car, fixed action and steer."""

    def __init__(self, u0: float, mu: float = 0.8, regen: bool = True, grade_pct: float = 0.0,
                 hold: bool = False) -> None:
        cfg = CoreConfig(regen=regen)
        self.core = EnvCore(1, cfg)
        self.st = np.zeros((1, V.N_STATE))
        self.st[0, V.S_U] = u0
        self.st[0, V.S_OMEGA:V.S_OMEGA + 4] = u0 / cfg.vehicle.wheel_radius
        self.st[0, V.S_SIN_GRADE] = math.sin(math.atan(grade_pct / 100.0))
        self.st[0, V.S_HOLD] = 1.0 if hold else 0.0  # the env's request: the trace stands still
        self.mu = np.full((1, 4), mu)
        self.regen = regen

    def run(self, seconds: float, action, delta: float = 0.0, record: bool = False):
        c = self.core
        a = np.broadcast_to(np.asarray(action, float), (4,)).reshape(1, 4).copy()
        d = np.array([delta])
        steps = int(round(seconds / c.cfg.control_dt))
        rows = []
        for _ in range(steps):
            V.integrate(self.st, a, d, self.mu, self.regen, c.p, c.envelope, c.loss,
                        c.speed_max, c.torque_max, c.n_sub, c.h, np.ones((1, 4)))
            if record:
                rows.append(self.st[0].copy())
        return np.array(rows) if record else self.st[0]


def test_static_loads_sum_to_weight_and_transfer_is_conserved():
    c = EnvCore(1, CoreConfig())
    out = np.empty(4)
    for ax, ay in ((0, 0), (2.0, 0), (-3.0, 4.0)):
        V.wheel_loads(c.p, ax, ay, out)
        assert out.sum() == pytest.approx(1280 * G, rel=1e-12)
    V.wheel_loads(c.p, 0.0, 4.0, out)  # left turn loads the right wheels
    assert out[1] > out[0] and out[3] > out[2]
    V.wheel_loads(c.p, 3.0, 0.0, out)  # acceleration loads the rear
    assert out[2] > out[0]


def test_at_rest_with_no_torque_stays_at_rest_exactly():
    p = Plant(0.0)
    rows = p.run(20.0, 0.0, record=True)
    assert np.all(rows[:, V.S_U] == 0.0) and np.all(rows[:, V.S_OMEGA:V.S_OMEGA + 4] == 0.0)
    assert np.all(rows[:, V.S_X] == 0.0) and np.all(rows[:, V.S_E_BATT] == 0.0)


def test_coast_down_matches_road_load():
    """Free rolling: the deceleration is (F_roll + F_aero)/m_eq within 2 %."""
    u0 = 25.0
    p = Plant(u0)
    p.run(1.0, 0.0)  # settle the free-rolling slip
    c = p.core.cfg.vehicle
    u1 = p.st[0, V.S_U]
    p.run(1.0, 0.0)
    u2 = p.st[0, V.S_U]
    um = 0.5 * (u1 + u2)
    m_eq = c.mass + 4 * c.wheel_inertia / c.wheel_radius**2
    road = c.mass * G * c.rolling_resistance + 0.5 * c.air_density * c.drag_coefficient * c.frontal_area * um**2
    assert (u1 - u2) / 1.0 == pytest.approx(road / m_eq, rel=0.02)
    # free rolling: the wheel slip is tiny (only the rolling-resistance moment)
    assert np.all(np.abs(p.st[0, V.S_KAPPA:V.S_KAPPA + 4]) < 1e-3)


@pytest.mark.parametrize("regen", [True, False])
def test_braking_to_a_stop_never_reverses(regen):
    p = Plant(20.0, regen=regen)
    rows = p.run(15.0, -1.0, record=True)
    assert rows[:, V.S_U].min() >= 0.0
    assert rows[:, V.S_OMEGA:V.S_OMEGA + 4].min() >= 0.0
    assert rows[-1, V.S_U] < 1e-6 and np.all(rows[-1, V.S_OMEGA:V.S_OMEGA + 4] == 0.0)
    # and it stays there: no creep or chatter
    tail = p.run(5.0, -1.0, record=True)
    assert np.all(np.abs(tail[:, V.S_U]) < 1e-6) and np.all(tail[:, V.S_OMEGA:V.S_OMEGA + 4] == 0.0)


def test_hard_braking_on_ice_locks_and_full_torque_on_ice_spins_without_nan():
    p = Plant(20.0, mu=0.1)
    rows = p.run(1.0, -1.0, record=True)
    assert np.all(np.isfinite(rows))
    assert np.all(rows[-1, V.S_OMEGA:V.S_OMEGA + 4] == 0.0)  # locked
    assert rows[-1, V.S_KAPPA] == pytest.approx(-1.0, abs=1e-6)
    # deceleration bounded by mu g
    dec = (rows[0, V.S_U] - rows[-1, V.S_U]) / (1.0 - 0.02)
    assert dec <= 0.1 * G * 1.05
    q = Plant(0.0, mu=0.1)
    rows = q.run(3.0, 1.0, record=True)
    assert np.all(np.isfinite(rows))
    assert rows[-1, V.S_KAPPA] > 1.0  # spinning
    assert rows[-1, V.S_U] <= 0.1 * G * 3.0 * 1.05  # traction bounded by mu g


def test_reaches_135_kmh():
    p = Plant(120 / 3.6, mu=1.0)
    p.run(30.0, 1.0)
    assert p.st[0, V.S_U] * 3.6 > 135.0
    assert np.all(np.isfinite(p.st[0]))


@pytest.mark.parametrize("u_kmh", [40.0, 80.0])
def test_steady_cornering_matches_linear_bicycle(u_kmh):
    """Small steer, constant speed: yaw rate within 3 % of the linear model's gain."""
    u = u_kmh / 3.6
    p = Plant(u, mu=1.0)
    delta = 0.005
    c = p.core.cfg.vehicle
    # hold speed: a little drive torque to balance road load
    road = c.mass * G * c.rolling_resistance + 0.5 * c.air_density * c.drag_coefficient * c.frontal_area * u * u
    a = road * c.wheel_radius / (4 * 100.0 * c.gear_ratio * c.gear_efficiency)
    p.run(6.0, a, delta)
    r = p.st[0, V.S_R]
    g = steady_state_gain(reference_vector(p.core.cfg.vehicle, p.core.cfg.tyre), p.st[0, V.S_U])
    assert r == pytest.approx(g * delta, rel=0.03)


def test_energy_terms_close_on_an_accelerate_brake_cycle():
    p = Plant(0.0)
    p.run(8.0, 0.6)
    p.run(2.0, 0.0)
    p.run(10.0, -0.4)
    st = p.st[0]
    ke = V.kinetic_energy(p.core.p, st)
    losses = sum(st[V.S_E_BATT + j] for j in range(1, 7))
    assert st[V.S_E_BATT] == pytest.approx(ke + losses, rel=0.005)
    assert st[V.S_E_BATT] > 0


@pytest.mark.parametrize("surface", sorted(SURFACES))
def test_random_torque_fuzz_is_finite(surface):
    rng = np.random.default_rng(7)
    p = Plant(15.0, mu=SURFACES[surface])
    for _ in range(100):
        a = rng.uniform(-1, 1, 4)
        st = p.run(0.1, a, delta=float(rng.uniform(-0.1, 0.1)))
        assert np.all(np.isfinite(st))
        assert st[V.S_U] > -1e-9
    assert math.isfinite(st[V.S_E_BATT])


# ---- the hill hold (physics.vehicle.hold_substep) -----------------------------------------
def residual(p: Plant, ke0: float) -> float:
    """battery - kinetic change - potential change - losses [J] since the plant's start."""
    st = p.st[0]
    losses = sum(st[V.S_E_BATT + j] for j in range(1, len(V.ENERGY_TERMS)))
    return st[V.S_E_BATT] - (V.kinetic_energy(p.core.p, st) - ke0) - st[V.S_E_GRADE] - losses


def setting_off_force(p: Plant) -> tuple[float, float]:
    """(slope force m g sin(theta), what setting off uphill needs: that plus rolling resistance) [N]."""
    veh = p.core.cfg.vehicle
    sg = p.st[0, V.S_SIN_GRADE]
    f_grade = veh.mass * G * sg
    return f_grade, f_grade + veh.rolling_resistance * veh.mass * G * math.sqrt(1.0 - sg * sg)


@pytest.mark.parametrize("grade_pct", [8.0, -8.0])
def test_hill_hold_keeps_a_car_with_no_torque_at_rest_on_a_grade(grade_pct):
    p = Plant(0.0, grade_pct=grade_pct, hold=True)
    rows = p.run(20.0, 0.0, record=True)
    assert np.all(rows[:, V.S_U] == 0.0) and np.all(rows[:, V.S_V] == 0.0) and np.all(rows[:, V.S_R] == 0.0)
    assert np.all(rows[:, V.S_X] == 0.0) and np.all(rows[:, V.S_OMEGA:V.S_OMEGA + 4] == 0.0)
    # a friction-brake hold: no battery energy, and no work as nothing moves
    assert np.all(rows[:, V.S_E_BATT:V.S_E_AERO + 1] == 0.0) and np.all(rows[:, V.S_E_GRADE] == 0.0)
    # the tyres carry the slope force
    f_grade, _ = setting_off_force(p)
    assert rows[-1, V.S_FX:V.S_FX + 4].sum() == pytest.approx(f_grade, rel=1e-12)
    # without the request (the trace moving) nothing holds it: it rolls downhill
    free = Plant(0.0, grade_pct=grade_pct)
    st = free.run(5.0, 0.0)
    assert np.sign(st[V.S_X]) == -np.sign(grade_pct) and abs(st[V.S_U]) * 3.6 > 5.0


@pytest.mark.parametrize("grade_pct", [8.0, -8.0])
def test_hill_hold_catches_a_car_coming_to_rest_and_its_brakes_take_the_last_motion(grade_pct):
    # up the hill with no torque (gravity stops it) / down the hill braking gently
    p = Plant(1.0, grade_pct=grade_pct, hold=True)
    ke0 = V.kinetic_energy(p.core.p, p.st[0])
    rows = p.run(8.0, 0.0 if grade_pct > 0 else -0.3, record=True)
    u = rows[:, V.S_U]
    assert u.min() >= 0.0  # caught as it stops: it never rolls back
    assert np.all(rows[-100:, V.S_U] == 0.0) and np.ptp(rows[-100:, V.S_X]) == 0.0
    # the friction brakes take what motion is left when the hold grips (regeneration brakes
    # the rest): the kinetic energy of a car slower than V_HOLD
    veh = p.core.cfg.vehicle
    e_grip = rows[-1, V.S_E_BRAKE]
    assert 0.0 < e_grip < 0.5 * (veh.mass + 4 * veh.wheel_inertia / veh.wheel_radius**2) * V.V_HOLD**2
    assert abs(residual(p, ke0)) < 1e-3 * ke0


def test_hill_hold_lets_go_when_the_drive_exceeds_what_setting_off_needs():
    p = Plant(0.0, grade_pct=8.0, hold=True)
    veh = p.core.cfg.vehicle
    f_grade, f_start = setting_off_force(p)
    f_full = 4 * p.core.envelope[0, 0] * veh.gear_ratio * veh.gear_efficiency / veh.wheel_radius
    assert f_grade < f_start < f_full
    # below it: held; the motors at stall draw their copper loss from the battery, nothing else
    rows = p.run(2.0, 0.95 * f_start / f_full, record=True)
    assert np.all(rows[:, V.S_U] == 0.0) and np.all(rows[:, V.S_X] == 0.0)
    st = p.st[0]
    assert st[V.S_E_BATT] > 0.0 and st[V.S_E_BATT] == pytest.approx(st[V.S_E_MOTOR], rel=1e-12)
    assert abs(residual(p, 0.0)) < 1e-9 * st[V.S_E_BATT]
    # beyond it: the car moves off uphill, never back
    rows = p.run(3.0, 1.5 * f_start / f_full, record=True)
    assert rows[:, V.S_U].min() >= 0.0 and rows[-1, V.S_U] > 0.5
    # downhill any drive lets it go (gravity already pulls forward)
    q = Plant(0.0, grade_pct=-8.0, hold=True)
    assert q.run(1.0, 0.01)[V.S_U] > 0.1


def test_hill_hold_never_grips_on_a_level_road():
    """The request changes nothing on a level road, to the bit (there a car at rest stays at
    rest by itself): level-road runs are those of the plant without the hold."""
    for u0, a in ((0.03, 0.0), (0.03, -0.5), (2.0, -0.2), (0.0, 0.2)):
        held = Plant(u0, hold=True).run(4.0, a, record=True)
        free = Plant(u0).run(4.0, a, record=True)
        keep = np.arange(V.N_STATE) != V.S_HOLD
        assert np.array_equal(held[:, keep], free[:, keep])


def test_hill_hold_cannot_hold_a_car_beyond_the_tyres_friction():
    p = Plant(0.0, mu=0.05, grade_pct=8.0, hold=True)  # the slope needs 0.08 g > mu g
    assert p.run(2.0, 0.0)[V.S_U] < -0.5
