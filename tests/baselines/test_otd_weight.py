"""OTD with a fixed weight ``w`` (eq. 26) in place of the fuzzy one."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import otd_gym  # noqa: F401
from baselines.otd import OTD
from otd_gym.envs import spaces as S

LC = "otd_gym/EVLaneChange-v0"


def run(agent_w, env_id: str = LC, **kw):
    """One episode; returns the last info and the per-step tyre workload of the torques."""
    env = gym.make(env_id, **kw)
    agent = OTD(env) if agent_w == "default" else OTD(env, w=agent_w)
    obs, _ = env.reset(seed=0)
    acts, work = [], []
    gear, eta = agent.gear, agent.eta_g
    while True:
        a = agent.predict(obs)[0]
        acts.append(a)
        o = S.decode(np.asarray(obs, float), agent.obs_scales)
        obs, _, te, tr, info = env.step(a)
        # longitudinal tyre workload sum (F_t / (mu F_z))^2 of the applied wheel torques (eq. 16)
        tm = np.asarray(info["motor_torque_Nm"])
        tw = np.where(tm >= 0, tm * gear * eta, tm * gear / eta)
        cap = np.array([o[f"mu_{w}"] * o[f"load_{w}"] for w in S.WHEELS])
        work.append(float(np.sum((tw / agent.cfg.vehicle.wheel_radius / cap) ** 2)))
        if te or tr:
            return info["episode_metrics"], np.array(acts), np.array(work)


def test_w_none_is_the_fuzzy_otd_bit_for_bit():
    m0, a0, _ = run("default")
    m1, a1, _ = run(None)
    assert np.array_equal(a0, a1)
    np.testing.assert_equal(m0, m1)  # NaN (the J2951 ratings of a manoeuvre) equals NaN here
    assert m0["yaw_rate_rmse"] == pytest.approx(0.0126, abs=5e-5)  # the headline figure


def test_w_none_nedc_energy_unchanged():
    """The golden NEDC figure (regen) is untouched by the new argument."""
    m, _, _ = run(None, "otd_gym/EVCycle-v0")
    assert m["energy_kJ"] == pytest.approx(4128.54, abs=0.01)


def test_weight_ends_of_the_trade_off():
    """w = 0 is the economy end, w = 1 the tyre-workload end.

    On the lane change both ends meet the same two equalities (drive torque and the LQR
    yaw moment, eqs. 17-18), so the car's yaw response is nearly the same: the weight moves
    torque between the axles only. What w changes is what eq. (26) trades: battery energy
    (w = 0 uses no more) against the tyre workload (w = 1 loads the tyres less). Yaw RMSE:
    within 2 % of each other (on mu 0.55 w = 0 is in fact a little better, 0.01255 vs 0.01261:
    the economy split puts the drive on the front axle, which the yaw controller prefers)."""
    m0, _, work0 = run(0.0)
    m1, _, work1 = run(1.0)
    assert m0["energy_kJ"] <= m1["energy_kJ"]
    # where the allocation is free (most steps) w = 1 loads the tyres less; in the steps
    # where the yaw moment drives the tyres to the friction bounds both ends coincide
    assert np.median(work1) < 0.95 * np.median(work0)
    assert work1.mean() == pytest.approx(work0.mean(), rel=0.01)
    assert m1["yaw_rate_rmse"] == pytest.approx(m0["yaw_rate_rmse"], rel=0.02)


@pytest.mark.parametrize("w", [-0.1, 1.5, float("nan"), float("inf"), "0.5", True, [0.5]])
def test_bad_weight_raises_named_error(w):
    env = gym.make(LC)
    with pytest.raises(ValueError) as exc:
        OTD(env, w=w)
    msg = str(exc.value)
    assert "w" in msg and repr(w) in msg and "[0, 1]" in msg


def test_fixed_weight_is_reported_and_used():
    env = gym.make(LC)
    agent = OTD(env, w=0.3)
    obs, _ = env.reset(seed=0)
    for _ in range(60):
        obs, *_ = env.step(agent.predict(obs)[0])
    assert agent.last_w == 0.3
    assert agent.name == "otd-w0.3"
