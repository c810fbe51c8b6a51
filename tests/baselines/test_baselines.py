"""Baselines: the OTD golden file, the paper's qualitative results, the interface."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import otd_gym  # noqa: F401
from otd_gym.agent_registry import make_agent, registered_agents
from otd_gym.envs import spaces as S

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden_otd_nedc.json"


def episode(agent_name: str, env_id: str, **kw):
    env = gym.make(env_id, **kw)
    agent = make_agent(agent_name, env)
    obs, _ = env.reset(seed=0)
    torques = {}
    k = 0
    while True:
        obs, _, te, tr, info = env.step(agent.predict(obs)[0])
        k += 1
        torques[k] = info["motor_torque_Nm"]
        if te or tr:
            return info, torques, k


@pytest.mark.parametrize("mode", ["regen", "paper_mode"])
def test_otd_golden_file_on_nedc(mode):
    gold = json.loads(GOLDEN.read_text())[mode]
    info, torques, steps = episode("otd", "otd_gym/EVCycle-v0", regen=(mode == "regen"))
    assert steps == gold["steps"]
    assert info["episode_metrics"]["energy_kJ"] == pytest.approx(gold["energy_kJ"], rel=1e-6)
    for k, t in gold["motor_torque_Nm"].items():
        assert torques[int(k)] == pytest.approx(t, abs=1e-6)


def test_nedc_paper_mode_ordering_otd_fwd_even():
    e = {name: episode(name, "otd_gym/EVCycle-v0", regen=False)[0]["episode_metrics"]["energy_kJ"]
         for name in ("otd", "fwd", "even")}
    assert e["otd"] < e["fwd"] < e["even"]


@pytest.mark.parametrize("mu", [0.55, 0.8])
def test_otd_tracks_the_lane_change(mu):
    otd = episode("otd", "otd_gym/EVLaneChange-v0", mu=mu)[0]["episode_metrics"]
    even = episode("even", "otd_gym/EVLaneChange-v0", mu=mu)[0]["episode_metrics"]
    assert otd["yaw_rate_rmse"] <= 0.5 * even["yaw_rate_rmse"]
    assert otd["max_abs_sideslip_rad"] < even["max_abs_sideslip_rad"]
    assert otd["trace_valid"]


def test_otd_meets_both_equalities_when_feasible():
    env = gym.make("otd_gym/EVLaneChange-v0", mu=0.8)
    agent = make_agent("otd", env)
    obs, _ = env.reset(seed=0)
    r_w, track = 0.3, 1.5
    checked = 0
    for _ in range(200):
        o = S.decode(obs, agent.obs_scales)
        t = agent.wheel_torques(o)
        td, m = float(o["driver_torque_demand"]), float(o["yaw_moment_demand"])
        if abs(m) < 1500:  # well inside the limits: feasible
            # equalities to 1e-9 in the solver; here up to 4 x 1e-6 N m of snapped rounding dust
            assert t.sum() == pytest.approx(td, rel=1e-9, abs=1e-5)
            assert (-t[0] - t[2] + t[1] + t[3]) * track / (2 * r_w) == pytest.approx(m, rel=1e-9, abs=1e-4)
            checked += 1
        obs = env.step(agent.to_action(t, o))[0]
    assert checked > 100


def test_otd_uses_one_axle_at_low_demand_and_all_four_at_high():
    env = gym.make("otd_gym/EVCycle-v0")
    agent = make_agent("otd", env)
    obs, _ = env.reset(seed=0)
    o = S.decode(obs, agent.obs_scales)
    o = {**o, "speed": np.float64(14.0), "yaw_moment_demand": np.float64(0.0)}
    for w in S.WHEELS:
        o[f"wheel_speed_{w}"] = np.float64(14.0)
    o["driver_torque_demand"] = np.float64(80.0)
    low = agent.wheel_torques(o)
    assert np.count_nonzero(low) == 2 and low[0] > 0 and low[1] > 0  # front only (p = 1)
    o["driver_torque_demand"] = np.float64(1200.0)
    high = agent.wheel_torques(o)
    assert np.all(high > 0) and high.sum() == pytest.approx(1200.0)


def test_predict_interface_single_and_batched():
    env = gym.make("otd_gym/EVCycle-v0", window_s=10)
    obs, _ = env.reset(seed=1)
    for name in registered_agents():
        # slow and one car each, or (planner) the look-ahead env only: tested in their own files
        if name in ("otd-exact", "mpc", "dp", "planner", "planner-coast"):
            continue
        agent = make_agent(name, env)
        a, state = agent.predict(obs, state=None, episode_start=None, deterministic=True)
        assert a.shape == (4,) and a.dtype == np.float32 and state is None
        ab, _ = agent.predict(np.stack([obs, obs]))
        assert ab.shape == (2, 4) and np.array_equal(ab[0], a)
        assert env.action_space.contains(a)
