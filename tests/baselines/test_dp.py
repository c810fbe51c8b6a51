"""The ``dp (oracle)`` reference: the band DP's contract and its replay in the plant."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import otd_gym  # noqa: F401  (registers the ids)
from baselines import dp as D
from baselines.dp import DP, solve
from otd_gym import metrics as M
from otd_gym.control import quasistatic as Q
from otd_gym.control.economy import economy_split
from otd_gym.evaluate import evaluate
from otd_gym.params import G, VehicleParams
from otd_gym.physics.motor import MotorModel
from otd_gym.scenarios.cycles import load_cycle

DT = 0.02
GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden_otd_nedc.json"


@pytest.fixture(scope="module")
def ece15() -> tuple[np.ndarray, Q.DPSolution]:
    v_ref, _ = load_cycle("ece15").profile(DT)
    return v_ref, solve(v_ref, DT, dv_kmh=0.25, dt_s=0.5, margin_kmh=0.1)


def test_profile_inside_the_band_at_every_grid_and_control_step(ece15):
    v_ref, sol = ece15
    lo, hi = M.tolerance_band(v_ref, DT)
    idx = np.round(sol.t / DT).astype(int)
    tol = 1e-9
    # the grid nodes: inside the shrunk band the DP used, hence inside the regulation band
    assert np.all(sol.v[1:-1] >= sol.lo[1:-1] - tol) and np.all(sol.v[1:-1] <= sol.hi[1:-1] + tol)
    assert np.all(sol.v >= lo[idx] - tol) and np.all(sol.v <= hi[idx] + tol)
    # the straight segments in between, at every control step, with the margin kept
    t = np.arange(v_ref.size) * DT
    v = sol.speed_at(t)
    m = sol.margin_kmh / 3.6
    moving = v_ref > 0
    assert np.all(v[moving] >= np.maximum(lo[moving] + m, 0.0) - 1e-6)
    assert np.all(v[moving] <= hi[moving] - m + 1e-6)
    assert np.all(v[~moving] == 0.0)  # the driver holds the car where the trace stands still
    # the profile really uses the band: it is not the trace
    assert np.max(np.abs(v - v_ref)) > 1.0 / 3.6


def test_end_distance_within_half_a_percent(ece15):
    v_ref, sol = ece15
    assert abs(sol.distance_error) <= 0.005
    d_trace = float(np.trapezoid(v_ref, dx=DT))
    d_profile = float(np.trapezoid(sol.speed_at(np.arange(v_ref.size) * DT), dx=DT))
    assert abs(d_profile / d_trace - 1.0) <= 0.005
    assert 0.0 < sol.energy_J < sol.energy_ref_J  # the band buys energy on this model


def test_constant_speed_cannot_beat_the_physics():
    """At a constant 50 km/h the DP may move inside the band, but no profile of the same
    time, distance and end speeds needs less wheel work than ``F_roll D + c D^3 / T^2``
    (Jensen: ``int c v^3 dt >= c D^3 / T^2``), and the battery gives it at best at the
    drivetrain's peak efficiency. Steady cruising is feasible, so the DP is no worse."""
    veh = VehicleParams()
    motor = MotorModel.from_params()
    car = Q.QuasiStaticCar.from_params(veh)
    v0, T = 50.0 / 3.6, 120.0
    v_ref = np.full(int(T / DT) + 1, v0)
    sol = solve(v_ref, DT, veh, motor, dv_kmh=0.25, dt_s=1.0, margin_kmh=0.0)
    cruise = Q.trace_energy(car, economy_split(motor), np.full(sol.t.size, v0), sol.dt_s)
    assert sol.energy_ref_J == pytest.approx(cruise, rel=1e-12)
    # no worse than cruising, up to the price of the distance it lands off the trace's
    assert sol.energy_J <= cruise + abs(sol.lam * (sol.distance_m - sol.distance_ref_m)) + 1e-6
    d = sol.distance_m
    work = car.f_roll * d + car.cda_half * d**3 / T**2
    w = np.linspace(1.0, motor.speed_max * 0.999, 200)
    tq = np.linspace(1.0, motor.torque_max, 200)
    ww, tt = np.meshgrid(w, tq)
    eta = (tt * ww / motor.electrical_power(tt, ww)).max()
    assert sol.energy_J >= work / (eta * veh.gear_efficiency)
    assert sol.energy_J >= 0.9 * cruise  # and no "free" energy from the grid
    assert car.f_roll == pytest.approx(veh.mass * G * veh.rolling_resistance)


def test_a_coast_down_trace_is_coasted_for_free():
    """A trace that is itself the car's coast-down (motors idle, ``m_eq v' = -(c v^2 +
    F_roll)``) is driven by coasting it: zero battery energy, on the trace's distance, while
    driving it on the grid alone pays the no-load loss of an energised motor pair."""
    car = Q.QuasiStaticCar.from_params(VehicleParams())
    cv = car.vector()
    v0 = 60.0 / 3.6
    t = np.arange(int(30.0 / DT) + 1) * DT
    v_ref = np.array([Q.coast_speed(cv, v0, x) for x in t])
    # the closed form solves the coast-down equation
    dvdt = np.gradient(v_ref, DT)
    assert np.allclose(car.m_eq * dvdt[1:-1], -(car.cda_half * v_ref[1:-1] ** 2 + car.f_roll), rtol=1e-4)
    sol = solve(v_ref, DT, dv_kmh=0.125, dt_s=0.5, margin_kmh=0.1, coast_s=30.0)
    assert np.all(sol.coast)
    assert sol.energy_J == 0.0
    assert abs(sol.distance_error) < 1e-4
    assert np.max(np.abs(sol.v - sol.v_ref)) <= 0.125 / 3.6 + 1e-9
    grid_only = solve(v_ref, DT, dv_kmh=0.125, dt_s=0.5, margin_kmh=0.1, coast_s=0.0)
    assert not grid_only.coast.any() and grid_only.energy_J > 100.0 * 30.0  # > 100 W no-load


def test_a_standstill_trace_costs_nothing():
    v_ref = np.zeros(int(30 / DT) + 1)
    sol = solve(v_ref, DT, dt_s=1.0)
    assert np.all(sol.v == 0.0) and sol.energy_J == 0.0 and sol.energy_ref_J == 0.0


def test_friction_braking_recovers_nothing():
    """With ``regen=False`` braking is free of battery power and recovers none, so a stop
    from speed costs the same as the cruise before it; with regen the stop gives energy back."""
    v = np.concatenate([np.full(1501, 40 / 3.6), np.linspace(40 / 3.6, 0, 1001)[1:], np.zeros(500)])
    on = solve(v, DT, regen=True, dt_s=1.0)
    off = solve(v, DT, regen=False, dt_s=1.0)
    assert on.energy_ref_J < off.energy_ref_J
    assert on.energy_J < off.energy_J


@pytest.mark.parametrize("bad", [{"dv_kmh": 0.0}, {"dt_s": -1.0}, {"margin_kmh": 3.0},
                                 {"distance_target": 0.01}, {"coast_s": -1.0}])
def test_bad_options_name_the_option(bad):
    v_ref, _ = load_cycle("ece15").profile(DT)
    with pytest.raises(ValueError, match=next(iter(bad))):
        solve(v_ref, DT, **bad)


def test_bad_agent_options_are_refused_at_construction():
    with pytest.raises(ValueError, match="margin_kmh"):
        DP(None, margin_kmh=-0.1)
    with pytest.raises(ValueError, match="cache"):
        DP(None, cache=3)


def test_cache_hit_returns_the_identical_profile(tmp_path, monkeypatch):
    env = gym.make("otd_gym/EVCycle-v0", cycle="ece15")
    env.reset(seed=0)
    first = DP(env, cache=tmp_path, dt_s=1.0, dv_kmh=0.25).solution()
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1

    def no_solve(*args, **kwargs):
        raise AssertionError("solved again despite the cache")

    monkeypatch.setattr(D, "solve", no_solve)
    again = DP(env, cache=tmp_path, dt_s=1.0, dv_kmh=0.25).solution()
    for f in ("t", "v", "v_ref", "lo", "hi", "coast"):
        assert np.array_equal(getattr(first, f), getattr(again, f))
    assert again.energy_J == first.energy_J and again.lam == first.lam
    # other options are another problem: another key
    with pytest.raises(AssertionError, match="solved again"):
        DP(env, cache=tmp_path, dt_s=1.0, dv_kmh=0.5).solution()


def test_manoeuvre_env_is_refused_with_the_envs_that_have_a_trace():
    env = gym.make("otd_gym/EVLaneChange-v0")
    with pytest.raises(ValueError, match=r"EVLaneChange-v0.*speed trace is required.*otd_gym/EVCycle-v0"):
        DP(env)


def test_label_is_an_oracle():
    assert DP.oracle is True and "oracle" in DP.name


def _trace_distance(trace: dict) -> float:
    return float(np.sum(trace["speed_ref_mps"][1:]) * DT)


def test_replay_on_a_nedc_window_is_valid_and_beats_otd(tmp_path):
    kw = {"window_s": 150.0}
    seed = 3
    dp = evaluate(DP(None, cache=tmp_path), "otd_gym/EVCycle-v0", kw, seed=seed, record=True)
    otd = evaluate("otd", "otd_gym/EVCycle-v0", kw, seed=seed)
    e_dp, e_otd = dp["episodes"][0], otd["episodes"][0]
    assert e_dp["trace_valid"] is True
    d_trace = _trace_distance(dp["traces"][0]) / 1000.0
    assert d_trace > 0.5  # the window drives
    assert abs(e_dp["distance_km"] / d_trace - 1.0) <= 0.005
    assert e_dp["energy_kJ"] < e_otd["energy_kJ"]
    assert dp["agent"] == "dp (oracle)"


@pytest.mark.slow
def test_replay_on_the_whole_nedc_meets_the_floor(tmp_path):
    """At least 4 % less battery energy than OTD on the whole NEDC, valid and on distance."""
    otd_kj = json.loads(GOLDEN.read_text())["regen"]["energy_kJ"]
    res = evaluate(DP(None, cache=tmp_path), "otd_gym/EVCycle-v0", {}, record=True)
    ep = res["episodes"][0]
    assert ep["trace_valid"] is True
    assert abs(ep["distance_km"] / (_trace_distance(res["traces"][0]) / 1000.0) - 1.0) <= 0.005
    assert ep["energy_kJ"] <= 0.96 * otd_kj
    assert math.isfinite(ep["energy_kJ"])
