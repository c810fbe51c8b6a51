"""Tests of otd_gym.control.economy (paper eqs. 22-28, Fig. 6)."""

from __future__ import annotations

import numpy as np
import pytest

from otd_gym.control.economy import (
    economy_p_lookup,
    economy_split,
    economy_torques,
)
from otd_gym.params import VehicleParams
from otd_gym.physics.motor import MotorModel

BETA = VehicleParams().gear_ratio


@pytest.fixture(scope="module")
def model() -> MotorModel:
    return MotorModel.from_params()


@pytest.fixture(scope="module")
def table(model):
    return economy_split(model)


def _brute_force_je(model: MotorModel, tm: float, n: float) -> float:
    """Least eq.-(28) power over the feasible p by a dense 1-D search on the true model."""
    tmax = float(model.max_torque(n, generating=tm * n < 0))
    p_hi = min(1.0, 2.0 * tmax / abs(tm))
    ps = np.linspace(0.5, p_hi, 5001)
    je = 2 * model.electrical_power(ps * tm / 2, n) + 2 * model.electrical_power(
        (1 - ps) * tm / 2, n)
    return float(je.min())


def test_p_in_range_everywhere(table):
    assert table.p.shape == (2, 41, 41)
    assert np.all(table.p >= 0.5) and np.all(table.p <= 1.0)
    # front motors within the envelope at every node: p T_m / 2 <= T_max  <=>  p <= 1/(2 f)
    f = table.frac[1:]
    assert np.all(table.p[:, :-1, 1:] <= np.minimum(1.0, 0.5 / f) + 1e-12)


def test_p_is_one_at_small_torque_and_half_near_the_limit(table, model):
    mid = 20  # n = speed_max / 2, 2500 rpm
    assert table.speed[mid] == pytest.approx(model.speed_max / 2)
    for side in (0, 1):
        np.testing.assert_array_equal(table.p[side, mid, 1:5], 1.0)
        # near the limit (f >= 0.8, where p may still range over [0.5, 0.625]) p = 0.5
        np.testing.assert_allclose(table.p[side, :-1, -9:], 0.5, atol=1e-9)
    t = economy_torques(table, 0.05 * 4 * float(model.max_torque(table.speed[mid])) * BETA,
                        table.speed[mid], BETA)
    assert t[0] == t[1] > 0.0 and t[2] == t[3] == 0.0  # rear motors off: front-wheel drive


def test_p_falls_with_torque_as_in_fig6(table):
    # at every speed p is non-increasing along the torque axis (one switch from 1 to 0.5)
    assert np.all(np.diff(table.p[0, :-1, 1:], axis=1) <= 1e-9)
    # the switching torque fraction rises with speed (no-load losses grow with speed)
    first_half = [int(np.argmax(row[1:] < 0.75)) for row in table.p[0, :-1]]
    assert first_half[-1] > first_half[0]


def test_table_nodes_are_optimal(table, model):
    rng = np.random.default_rng(0)
    for _ in range(60):
        side, i, k = rng.integers(2), rng.integers(40), rng.integers(1, 41)
        n = table.speed[i]
        tm = (1 - 2 * side) * 4 * float(model.max_torque(n, generating=bool(side))) * table.frac[k]
        p = table.p[side, i, k]
        je = float(2 * model.electrical_power(p * tm / 2, n)
                   + 2 * model.electrical_power((1 - p) * tm / 2, n))
        assert je == pytest.approx(table.je[side, i, k], rel=1e-12, abs=1e-9)
        assert je <= _brute_force_je(model, tm, n) + 1e-6 * abs(je) + 1e-9


def test_online_split_within_half_percent_of_brute_force(table, model):
    rng = np.random.default_rng(42)
    worst = 0.0
    for k in range(200):
        n = rng.uniform(0.0, 0.999 * model.speed_max)
        sign = 1.0 if k % 2 == 0 else -1.0  # both motoring and regenerating
        tm = sign * rng.uniform(0.0, 1.0) * 4 * float(model.max_torque(n, generating=sign < 0))
        t = economy_torques(table, tm * BETA, n, BETA)
        assert t.sum() == pytest.approx(tm, rel=1e-12, abs=1e-12)
        assert t[0] == t[1] and t[2] == t[3]  # eq. 24
        je = float(model.electrical_power(t, n).sum())
        jb = _brute_force_je(model, tm, n)
        assert je <= jb + 0.005 * abs(jb)
        worst = max(worst, (je - jb) / abs(jb))
    print(f"worst Je excess over brute force: {worst:.2e}")


def test_envelope_respected(table, model):
    rng = np.random.default_rng(5)
    for _ in range(500):
        w = rng.uniform(0.0, 1.1 * model.speed_max, 4) * rng.choice([1.0, 0.2])
        td = rng.uniform(-1.5, 1.5) * 4 * model.torque_max * BETA
        t = economy_torques(table, td, w, BETA)
        side = td * w.mean() < 0
        lim = model.max_torque(w, generating=side)
        assert np.all(np.abs(t) <= lim + 1e-9)
        assert np.all(t * td >= 0.0)
        cap = 2 * (min(lim[0], lim[1]) + min(lim[2], lim[3]))
        if abs(td) / BETA < cap * (1 - 1e-9):
            assert t.sum() * BETA == pytest.approx(td, rel=1e-12)
        else:  # beyond the envelope: every motor at its (axle-common) limit
            assert abs(t.sum()) == pytest.approx(cap, rel=1e-12)


def test_derated_front_axle_shifts_torque_rearwards(table, model):
    w = np.array([500.0, 500.0, 100.0, 100.0])  # front motors above base speed (50 N m)
    lim = model.max_torque(w)
    td = 300.0 * BETA
    t = economy_torques(table, td, w, BETA)
    assert t.sum() * BETA == pytest.approx(td)
    assert np.all(np.abs(t) <= lim + 1e-9)
    assert t[2] > t[0]  # p < 0.5 is needed to deliver the demand


def test_generating_side(table, model):
    n = 300.0
    td = -0.6 * 4 * float(model.max_torque(n, generating=True)) * BETA
    t = economy_torques(table, td, n, BETA)
    assert np.all(t <= 0.0)
    assert t.sum() * BETA == pytest.approx(td, rel=1e-12)
    assert model.electrical_power(t, n).sum() < 0.0  # power flows back to the battery
    # a light regenerative demand is taken by the front axle alone
    t_light = economy_torques(table, -20.0 * BETA, n, BETA)
    assert t_light[2] == t_light[3] == 0.0 and t_light[0] == pytest.approx(-10.0)
    assert 0.5 <= economy_p_lookup(table.p, table.speed_max, 1, n, 0.6) <= 1.0


def test_zero_torque_and_cache(table, model):
    np.testing.assert_array_equal(economy_torques(table, 0.0, 100.0, BETA), 0.0)
    assert economy_split(model) is table


def test_stored_table_equals_a_fresh_slsqp_build(table, model):
    """The table loaded from the shipped npz (or the cache folder) is the SLSQP build:
    the same shares (to 1e-9; a tie flip between scipy versions would show as a jump of
    0.5) and the same input power (1e-9 relative)."""
    from otd_gym.control.economy import SHIPPED_DIR, _build, table_key

    assert (SHIPPED_DIR / f"economy_{table_key(model)}.npz").is_file(), "the default motor's table ships"
    fresh = _build(model)
    np.testing.assert_allclose(table.p, fresh.p, rtol=0, atol=1e-9)
    np.testing.assert_allclose(table.je, fresh.je, rtol=1e-9, atol=1e-6)
    np.testing.assert_array_equal(table.speed, fresh.speed)
    np.testing.assert_array_equal(table.frac, fresh.frac)


def test_table_key_follows_the_motor_and_cache_round_trips(model, tmp_path, monkeypatch):
    """Another motor (torques scaled) has another key; its table is built once, stored in
    economy/ under OTD_GYM_CACHE and read back equal, without a rebuild, in a later lookup."""
    import dataclasses

    import otd_gym.control.economy as E

    other = dataclasses.replace(model, loss=model.loss * 1.1)
    assert E.table_key(other) != E.table_key(model)
    assert E.table_key(dataclasses.replace(model)) == E.table_key(model)
    # a last-bit difference in the loss map (another CPU's vectorised math) keeps the key
    # (almost surely: one of ~15k values could sit on a float32 rounding boundary)
    ulp = dataclasses.replace(model, loss=np.nextafter(model.loss, np.inf))
    assert E.table_key(ulp) == E.table_key(model)
    monkeypatch.setenv("OTD_GYM_CACHE", str(tmp_path))
    built = E.stored_table(other)
    files = list((tmp_path / "economy").glob("economy_*.npz"))
    assert [f.name for f in files] == [f"economy_{E.table_key(other)}.npz"]
    monkeypatch.setattr(E, "_build", lambda m: pytest.fail("rebuilt although the table was stored"))
    again = E.stored_table(other)
    np.testing.assert_array_equal(again.p, built.p)
    np.testing.assert_array_equal(again.je, built.je)
