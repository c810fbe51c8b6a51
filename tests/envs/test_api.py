"""The registered envs' public contract."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import otd_gym
from baselines.simple import Even
from otd_gym.metrics import METRIC_KEYS

IDS = ["otd_gym/EVCycle-v0", "otd_gym/EVLaneChange-v0", "otd_gym/EVRoute-v0"]
SHORT = {"otd_gym/EVCycle-v0": {"window_s": 20.0}, "otd_gym/EVLaneChange-v0": {},
         "otd_gym/EVRoute-v0": {"route": "urban"}}
# a scenario drawn per reset from the env's generator (seeding must reach it)
DRAWN = {"otd_gym/EVCycle-v0": {"window_s": 10.0}, "otd_gym/EVLaneChange-v0": {},
         "otd_gym/EVRoute-v0": {"route": "random"}}
INFO_KEYS = (
    "time_s speed_mps speed_ref_mps yaw_rate yaw_rate_ref sideslip lateral_accel x_m y_m "
    "motor_torque_Nm motor_torque_max_Nm driver_torque_demand_Nm yaw_moment_demand_Nm "
    "battery_power_W battery_energy_J reward_terms"
).split()


def rollout(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, te, tr, info = env.step(a)
        out.append(np.concatenate([obs, [r]]))
        if te or tr:
            break
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id, **SHORT[env_id])
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check

    sb3_check(gym.make(env_id, **SHORT[env_id]), warn=True)


def test_registering_twice_is_harmless():
    before = {k: v for k, v in gym.registry.items() if k.startswith("otd_gym/")}
    otd_gym.register_envs()
    after = {k: v for k, v in gym.registry.items() if k.startswith("otd_gym/")}
    assert before == after and set(IDS) <= set(after)


@pytest.mark.parametrize("env_id", IDS)
def test_seeded_rollouts_equal_to_the_bit(env_id):
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (200, 4)).astype(np.float32)
    kw = DRAWN[env_id]
    a = rollout(gym.make(env_id, **kw), acts, seed=11)
    b = rollout(gym.make(env_id, **kw), acts, seed=11)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


def test_random_windows_differ_by_seed_and_start_at_reference_speed():
    env = gym.make("otd_gym/EVCycle-v0", window_s=30.0)
    starts = set()
    for s in range(6):
        _, info = env.reset(seed=s)
        assert info["speed_mps"] == info["speed_ref_mps"]
        starts.add(round(info["speed_ref_mps"], 6))
    assert len(starts) > 1


@pytest.mark.parametrize("env_id", IDS)
def test_single_env_equals_vector_env(env_id):
    n = 3
    kw = {"window_s": 4.0} if "Cycle" in env_id else DRAWN[env_id]
    rng = np.random.default_rng(5)
    acts = rng.uniform(-1, 1, (400, n, 4)).astype(np.float32)
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    vobs, _ = venv.reset(seed=20)
    singles = [gym.make(env_id, **kw) for _ in range(n)]
    sobs = [e.reset(seed=20 + i)[0] for i, e in enumerate(singles)]
    assert np.array_equal(vobs, np.stack(sobs))
    ended = [False] * n
    for t in range(acts.shape[0]):
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(acts[t])
        for i, e in enumerate(singles):
            if ended[i]:  # next-step autoreset: the vector env resets this car now
                sobs[i], _ = e.reset()
                r, te, tr = 0.0, False, False
                ended[i] = False
            else:
                sobs[i], r, te, tr, info = e.step(acts[t, i])
                ended[i] = te or tr
                if ended[i]:
                    assert vinfo["_episode_metrics"][i]
                    assert vinfo["episode_metrics"]["energy_kJ"][i] == info["episode_metrics"]["energy_kJ"]
            assert np.array_equal(vobs[i], sobs[i])
            assert vrew[i] == r and vterm[i] == te and vtrunc[i] == tr
    assert vobs.shape == venv.observation_space.shape


def test_vector_env_same_step_autoreset_gives_final_obs():
    venv = gym.make_vec("otd_gym/EVCycle-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        window_s=0.1, autoreset_mode="SameStep")
    venv.reset(seed=0)
    for _ in range(5):
        obs, r, te, tr, info = venv.step(np.zeros((2, 4), np.float32))
        if (te | tr).any():
            break
    assert (te | tr).all()
    assert info["_final_obs"].all() and info["final_obs"][0].shape == (48,)
    assert info["final_info"]["_episode_metrics"].all()
    assert info["time_s"][0] == 0.0  # already reset


@pytest.mark.parametrize("env_id", IDS)
def test_info_keys_and_episode_metrics(env_id):
    env = gym.make(env_id, **SHORT[env_id])
    obs, info = env.reset(seed=0)
    assert set(INFO_KEYS) <= set(info)
    ag = Even(env)
    while True:
        a, _ = ag.predict(obs)
        obs, r, te, tr, info = env.step(a)
        assert set(INFO_KEYS) <= set(info)
        assert info["motor_torque_Nm"].shape == (4,)
        terms = info["reward_terms"]
        w = env.unwrapped.core.cfg.weights
        assert r == pytest.approx(w.energy * terms["energy"] + w.speed * terms["speed"] + w.yaw * terms["yaw"]
                                  + w.sideslip * terms["sideslip"] + w.termination * terms["termination"]
                                  + w.trace * terms["trace"])
        if te or tr:
            break
    assert tr and not te
    m = info["episode_metrics"]
    assert set(METRIC_KEYS) == set(m)
    assert m["trace_valid"] is True and m["speed_rmse_kmh"] < 1.0
    assert m["energy_kJ"] == pytest.approx(info["battery_energy_J"] / 1000)


def test_lane_change_reference_offset_is_about_4m_and_tracked_on_dry():
    env = gym.make("otd_gym/EVLaneChange-v0", mu=0.8)
    obs, _ = env.reset(seed=0)
    ag = Even(env)
    peak = 0.0
    while True:
        obs, r, te, tr, info = env.step(ag.predict(obs)[0])
        peak = max(peak, abs(info["yaw_rate_ref"]))
        if te or tr:
            break
    assert 3.5 <= info["y_ref_m"] <= 4.5
    assert 0.35 <= peak <= 0.5  # paper: yaw-rate peaks about +-0.45 rad/s
    assert info["time_s"] == pytest.approx(5.0)
    assert abs(info["y_m"] - info["y_ref_m"]) < 0.5


def test_energy_audit_closes_within_half_percent_over_nedc():
    for regen in (True, False):
        env = gym.make("otd_gym/EVCycle-v0", regen=regen)
        obs, _ = env.reset(seed=0)
        ag = Even(env)
        while True:
            obs, r, te, tr, info = env.step(ag.predict(obs)[0])
            if te or tr:
                break
        audit = info["energy_audit"]
        assert abs(audit["residual"]) < 0.005 * audit["battery"]
        assert info["episode_metrics"]["trace_valid"]
        assert info["episode_metrics"]["distance_km"] == pytest.approx(11.01, abs=0.03)
        if regen:
            assert audit["friction_brake"] == 0.0
        else:
            assert audit["friction_brake"] > 0.1 * audit["battery"]


@pytest.mark.parametrize("mu", [1.0, 0.8, 0.55, 0.3, 0.1])
def test_random_torque_fuzz_observations_stay_in_space(mu):
    env = gym.make("otd_gym/EVLaneChange-v0", mu=mu)
    rng = np.random.default_rng(int(mu * 100))
    obs, _ = env.reset(seed=1)
    for _ in range(600):
        obs, r, te, tr, info = env.step(rng.uniform(-1.5, 1.5, 4).astype(np.float32))
        assert env.observation_space.contains(obs)
        assert np.isfinite(r) and all(np.isfinite(v).all() for v in info.values() if isinstance(v, (float, np.ndarray)))
        if te or tr:
            obs, _ = env.reset()


def test_out_of_range_actions_are_clipped():
    e1 = gym.make("otd_gym/EVLaneChange-v0")
    e2 = gym.make("otd_gym/EVLaneChange-v0")
    e1.reset(seed=0)
    e2.reset(seed=0)
    o1 = e1.step(np.array([3.0, -7.0, 0.5, 1.2]))[0]
    o2 = e2.step(np.array([1.0, -1.0, 0.5, 1.0]))[0]
    assert np.array_equal(o1, o2)


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(TypeError):
        gym.make("otd_gym/EVCycle-v0", windw_s=3)
    with pytest.raises(TypeError):
        gym.make("otd_gym/EVLaneChange-v0", cycle="nedc")
    for kw, name in (({"mu": -0.2}, "mu"), ({"mu": "tarmac"}, "tarmac"), ({"regen": "yes"}, "regen"),
                     ({"control_dt": 0.0}, "control_dt"), ({"window_s": -1}, "window_s"),
                     ({"cycle": "no_such_cycle"}, "cycle"), ({"w_energy": -1.0}, "w_energy"),
                     ({"control_dt": 0.025}, "control_dt")):
        with pytest.raises(ValueError, match=name):
            gym.make("otd_gym/EVCycle-v0", **kw)
    with pytest.raises(ValueError, match="speed_kmh"):
        gym.make("otd_gym/EVLaneChange-v0", speed_kmh=-5)
    env = gym.make("otd_gym/EVLaneChange-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([0.0, np.nan, 0.0, 0.0], np.float32))
    with pytest.raises(ValueError, match="4 numbers"):
        env.unwrapped.step(np.zeros(3))


def test_observation_decodes_to_the_info_values():
    from otd_gym.envs import spaces as S

    env = gym.make("otd_gym/EVLaneChange-v0")
    obs, _ = env.reset(seed=0)
    for _ in range(60):
        obs, r, te, tr, info = env.step(np.full(4, 0.1, np.float32))
    o = S.decode(obs, env.unwrapped.obs_scales)
    assert o["speed"] == pytest.approx(info["speed_mps"], rel=1e-5)
    assert o["yaw_rate"] == pytest.approx(info["yaw_rate"], rel=1e-5, abs=1e-6)
    assert o["driver_torque_demand"] == pytest.approx(info["driver_torque_demand_Nm"], rel=1e-5)
    assert o["yaw_moment_demand"] == pytest.approx(info["yaw_moment_demand_Nm"], rel=1e-5, abs=1e-3)
    assert o["motor_torque_max_fl"] == pytest.approx(info["motor_torque_max_Nm"][0], rel=1e-5)
    assert len(S.OBS_FIELDS) == env.observation_space.shape[0]


def test_mu_and_speed_ranges_draw_per_episode_and_match_the_vector_env():
    kw = {"mu_range": (0.3, 1.0), "speed_range_kmh": (30.0, 70.0)}
    env = gym.make("otd_gym/EVLaneChange-v0", **kw)
    mu_i, sp_i = S_index("mu_fl"), S_index("speed")
    seen = set()
    for s in range(5):
        obs, info = env.reset(seed=s)
        mu, v = float(obs[mu_i]), info["speed_ref_mps"] * 3.6
        assert 0.3 <= mu <= 1.0 and 30.0 <= v <= 70.0
        assert obs[sp_i] * 30.0 == pytest.approx(info["speed_mps"], rel=1e-5)
        seen.add((round(mu, 6), round(v, 6)))
    assert len(seen) == 5
    venv = gym.make_vec("otd_gym/EVLaneChange-v0", num_envs=2, vectorization_mode="vector_entry_point", **kw)
    vobs, _ = venv.reset(seed=3)
    assert np.array_equal(vobs[1], env.reset(seed=4)[0])
    with pytest.raises(ValueError, match="mu_range"):
        gym.make("otd_gym/EVLaneChange-v0", mu_range=(0.9, 0.2))
    with pytest.raises(ValueError, match="speed_range_kmh"):
        gym.make("otd_gym/EVLaneChange-v0", speed_range_kmh=(1.0, 300.0))


def S_index(name):
    from otd_gym.envs import spaces as S

    return S.index(name)
