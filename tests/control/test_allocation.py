"""Tests of otd_gym.control.allocation (paper eqs. 16-19, 21)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog, minimize

from otd_gym.control.allocation import (
    friction_torque_limit,
    solve_allocation,
    stability_weights,
    yaw_moment,
)
from otd_gym.params import VehicleParams

VP = VehicleParams()
BETA, TRACK, RW = VP.gear_ratio, VP.track, VP.wheel_radius
YAW_ROW = np.array([-1.0, 1.0, -1.0, 1.0]) * BETA * TRACK / (2.0 * RW)


def _random_problem(rng: np.random.Generator):
    """Random box, weights, target and a demand that some point of the box meets."""
    hi = rng.uniform(5.0, 120.0, 4)
    lo = -rng.uniform(5.0, 120.0, 4)
    if rng.random() < 0.2:  # some one-sided boxes (e.g. a motor that only brakes)
        k = rng.integers(4)
        lo[k], hi[k] = (0.0, hi[k]) if rng.random() < 0.5 else (lo[k], 0.0)
    c = 10.0 ** rng.uniform(-6.0, -3.0, 4)
    t0 = rng.uniform(-150.0, 150.0, 4) if rng.random() < 0.5 else np.zeros(4)
    # a point of the box, often on or near its faces so that bounds become active
    u = rng.uniform(0.0, 1.0, 4)
    u = np.where(rng.random(4) < 0.4, np.round(u), u)
    t_feas = lo + u * (hi - lo)
    td = float(np.sum(t_feas) * BETA)
    myaw = float(YAW_ROW @ t_feas)
    return c, t0, lo, hi, td, myaw, t_feas


def _slsqp(c, t0, lo, hi, td, myaw, x0):
    scale = float(np.max(np.abs(np.r_[lo, hi])))
    cs = c * scale**2
    cs = cs / cs.max()
    t0s = t0 / scale
    a = np.vstack([np.full(4, BETA), YAW_ROW]) / BETA
    b = np.array([td, myaw]) / (BETA * scale)
    res = minimize(
        lambda z: float(np.sum(cs * (z - t0s) ** 2)),
        x0 / scale,
        jac=lambda z: 2.0 * cs * (z - t0s),
        method="SLSQP",
        bounds=list(zip(lo / scale, hi / scale)),
        constraints=[{"type": "eq", "fun": lambda z: a @ z - b, "jac": lambda z: a}],
        options={"ftol": 1e-16, "maxiter": 500},
    )
    return res.x * scale, scale


def test_agrees_with_slsqp_on_random_feasible_problems():
    rng = np.random.default_rng(12345)
    worst = 0.0
    for _ in range(1000):
        c, t0, lo, hi, td, myaw, t_feas = _random_problem(rng)
        t, feasible = solve_allocation(c, t0, lo, hi, td, myaw, BETA, TRACK, RW)
        assert feasible
        assert np.all(t >= lo) and np.all(t <= hi)
        scale = float(np.max(np.abs(np.r_[lo, hi])))
        assert abs(np.sum(t) * BETA - td) <= 1e-9 * scale * BETA
        assert abs(yaw_moment(t, BETA, TRACK, RW) - myaw) <= 1e-9 * scale * YAW_ROW[1]
        ref, _ = _slsqp(c, t0, lo, hi, td, myaw, t_feas)
        obj = float(np.sum(c * (t - t0) ** 2))
        obj_ref = float(np.sum(c * (ref - t0) ** 2))
        # the closed form is never worse than SLSQP (up to rounding of SLSQP's equalities)
        assert obj <= obj_ref * (1 + 1e-9) + 1e-15
        worst = max(worst, float(np.max(np.abs(t - ref))) / scale)
    print(f"max |T - T_slsqp| / max bound = {worst:.3e}")
    assert worst < 1e-6, worst


def test_symmetric_case_is_even_split():
    c = np.full(4, 2.5e-5)
    lo, hi = np.full(4, -100.0), np.full(4, 100.0)
    td = 900.0
    t, feasible = solve_allocation(c, np.zeros(4), lo, hi, td, 0.0, BETA, TRACK, RW)
    assert feasible
    np.testing.assert_allclose(t, td / (4 * BETA), rtol=0, atol=1e-12)


def test_stability_weights_give_load_proportional_split():
    # Js = sum (Ft/(mu Fz))^2 with M_yaw = 0: T_i proportional to (mu Fz)^2 per side.
    fz = np.array([3500.0, 3500.0, 2500.0, 2500.0])
    c = stability_weights(fz, 0.9, BETA, RW)
    np.testing.assert_allclose(c, (BETA / RW) ** 2 / (0.9 * fz) ** 2)
    t, feasible = solve_allocation(c, np.zeros(4), np.full(4, -200.0), np.full(4, 200.0),
                                   1000.0, 0.0, BETA, TRACK, RW)
    assert feasible
    np.testing.assert_allclose(t[0] / t[2], (3500.0 / 2500.0) ** 2, rtol=1e-12)
    np.testing.assert_allclose(t[0], t[1], rtol=1e-12)


def test_friction_torque_limit_eq21():
    fz = np.array([4000.0, 3000.0, 2000.0, 1000.0])
    mu = np.array([1.0, 0.5, 0.8, 0.3])
    fs = np.array([0.0, 1000.0, 2000.0, 100.0])
    lim = friction_torque_limit(fz, mu, fs, BETA, RW)
    expect = np.sqrt(np.maximum((mu * fz) ** 2 - fs**2, 0.0)) * RW / BETA
    np.testing.assert_allclose(lim, expect)
    assert lim[2] == 0.0  # lateral force beyond the circle leaves no longitudinal reserve
    assert lim[1] == pytest.approx(np.sqrt(1500.0**2 - 1000.0**2) * RW / BETA)


def _best_attainable(lo, hi, target_row, fixed_row=None, fixed_val=None):
    """Range of ``target_row @ T`` over the box (optionally with ``fixed_row @ T = val``)."""
    kw = {}
    if fixed_row is not None:
        kw = {"A_eq": fixed_row[None, :], "b_eq": [fixed_val]}
    bounds = list(zip(lo, hi))
    mn = linprog(target_row, bounds=bounds, **kw).fun
    mx = -linprog(-target_row, bounds=bounds, **kw).fun
    return mn, mx


@pytest.mark.parametrize("yaw_first", [True, False])
def test_infeasible_priority(yaw_first):
    rng = np.random.default_rng(7)
    drive_row = np.full(4, BETA)
    n_checked = 0
    for _ in range(300):
        hi = rng.uniform(5.0, 120.0, 4)
        lo = -rng.uniform(5.0, 120.0, 4)
        c = 10.0 ** rng.uniform(-6.0, -3.0, 4)
        td = rng.uniform(-1.5, 1.5) * np.sum(hi) * BETA
        myaw = rng.uniform(-1.5, 1.5) * YAW_ROW[1] * np.sum(hi)
        t, feasible = solve_allocation(c, np.zeros(4), lo, hi, td, myaw, BETA, TRACK, RW,
                                       yaw_first)
        assert np.all(t >= lo) and np.all(t <= hi)
        first, second = (YAW_ROW, drive_row) if yaw_first else (drive_row, YAW_ROW)
        tgt1, tgt2 = (myaw, td) if yaw_first else (td, myaw)
        mn1, mx1 = _best_attainable(lo, hi, first)
        best1 = np.clip(tgt1, mn1, mx1)
        scale = np.max(np.abs(np.r_[lo, hi])) * BETA * TRACK / RW
        # step 1: the priority quantity is as close as the box allows
        assert abs(first @ t - best1) <= 1e-9 * scale
        # step 2: the other one is as close as possible among those
        mn2, mx2 = _best_attainable(lo, hi, second, first, best1)
        assert abs(second @ t - np.clip(tgt2, mn2, mx2)) <= 1e-7 * scale
        miss = abs(first @ t - tgt1) + abs(second @ t - tgt2)
        assert (miss <= 1e-9 * scale) if feasible else (miss > 1e-12 * scale)
        n_checked += not feasible
    assert n_checked > 100  # the sample really exercises the fallback


def test_infeasible_drive_torque_keeps_yaw_moment():
    lo, hi = np.full(4, -100.0), np.full(4, 100.0)
    c = np.ones(4)
    myaw = 400.0
    t, feasible = solve_allocation(c, np.zeros(4), lo, hi, 5000.0, myaw, BETA, TRACK, RW)
    assert not feasible
    assert yaw_moment(t, BETA, TRACK, RW) == pytest.approx(myaw, rel=1e-12)
    np.testing.assert_allclose(t[[1, 3]], 100.0)  # the outer (right) side saturates
    d = myaw * 2 * RW / (BETA * TRACK)
    np.testing.assert_allclose(t[[0, 2]], (200.0 - d) / 2)
