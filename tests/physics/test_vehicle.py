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

    def __init__(self, u0: float, mu: float = 0.8, regen: bool = True) -> None:
        cfg = CoreConfig(regen=regen)
        self.core = EnvCore(1, cfg)
        self.st = np.zeros((1, V.N_STATE))
        self.st[0, V.S_U] = u0
        self.st[0, V.S_OMEGA:V.S_OMEGA + 4] = u0 / cfg.vehicle.wheel_radius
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
