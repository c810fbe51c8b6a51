"""The paired baseline of agents.sb3_vec: each car beside a twin on the same task at a constant output."""

from __future__ import annotations

import numpy as np
import pytest

import otd_gym  # noqa: F401
from agents.run_config import RecipeError, RunConfig
from agents.sb3_vec import SB3VecEnv

KW = dict(env_kwargs={"preview": True, "w_sideslip": 3.0}, residual=0.5, residual_mode="plan+yaw-grip",
          distance_gain=0.005)
N = 2


def _env(seed: int, **extra) -> tuple[SB3VecEnv, np.ndarray]:
    env = SB3VecEnv("otd_gym/EVMixture-v0", N, **KW, **extra)
    env.seed(seed)
    return env, env.reset()


def test_twins_start_on_their_cars_tasks():
    env, _ = _env(3, paired_baseline=[0.0, 0.0])
    core = env.venv.unwrapped.core
    assert core.n == 2 * N
    for k in range(N):
        for name in ("vref", "steer", "band_lo", "band_hi", "mu", "road", "sm", "length"):
            assert np.array_equal(getattr(core, name)[k], getattr(core, name)[N + k]), name
        assert np.array_equal(core.obs[k], core.obs[N + k])


def test_a_car_at_its_twins_output_earns_nothing_across_episodes():
    # 0.25 and 0.5 are exact in float32: the car and its twin are the same car to the bit,
    # through episode ends (the twin restarts with its car on the car's next task)
    env, _ = _env(1, paired_baseline=[0.25, 0.5])
    ended = 0
    for _ in range(1500):
        env.step_async(np.tile(np.float32([0.25, 0.5]), (N, 1)))
        _, rew, done, _ = env.step_wait()
        assert np.all(rew == 0.0)
        ended += int(done.sum())
    assert ended >= 1


def test_the_paired_reward_is_the_cars_less_the_constants_on_the_same_tasks():
    paired, obs_p = _env(5, paired_baseline=[0.0, 0.0])
    own, obs_u = _env(5)
    const, _ = _env(5)
    assert np.array_equal(obs_p, obs_u)
    rng = np.random.default_rng(0)
    for _ in range(600):
        a = rng.uniform(-1, 1, (N, 2)).astype(np.float32)
        for env, act in ((paired, a), (own, a), (const, np.zeros_like(a))):
            env.step_async(act)
        (xp, rp, dp, _), (xu, ru, du, _), (_, rc, _, _) = paired.step_wait(), own.step_wait(), const.step_wait()
        np.testing.assert_allclose(rp, ru - rc, atol=1e-5)  # float32 rewards
        assert np.array_equal(xp, xu) and np.array_equal(dp, du)


def test_a_twin_needs_a_residual_and_a_constant_in_its_box():
    with pytest.raises(ValueError, match="paired_baseline.*without a residual"):
        SB3VecEnv("otd_gym/EVLaneChange-v0", 1, paired_baseline=[0.0])
    with pytest.raises(ValueError, match="paired_baseline.*3 value"):
        SB3VecEnv("otd_gym/EVMixture-v0", 1, **KW, paired_baseline=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="paired_baseline.*outside the action box"):
        SB3VecEnv("otd_gym/EVMixture-v0", 1, **KW, paired_baseline=[0.0, 1.5])


def test_the_run_config_records_the_twin_and_refuses_a_bad_one():
    recipe = {"n_envs": 1, "n_timesteps": 10, "env_wrapper": [{"agents.wrappers.ResidualOnOTD": {
        "scale": 0.5, "mode": "plan+yaw-grip", "distance_gain": 0.005}}]}
    cfg = RunConfig.from_recipe("sac", "otd_gym/EVMixture-v0", recipe, overrides={"paired_baseline": "0,-0.5"})
    assert cfg.paired_baseline == [0.0, -0.5]
    assert RunConfig.from_json(cfg.to_json()).paired_baseline == [0.0, -0.5]
    plain = RunConfig.from_recipe("sac", "otd_gym/EVMixture-v0", recipe)
    assert "paired_baseline" not in plain.to_json()  # the run files of runs without a twin stay as they were
    with pytest.raises(RecipeError, match="paired_baseline"):
        RunConfig.from_recipe("sac", "otd_gym/EVMixture-v0", recipe, overrides={"paired_baseline": "0,x"})
    with pytest.raises(RecipeError, match="paired_baseline"):
        RunConfig.from_recipe("sac", "otd_gym/EVLaneChange-v0", {"n_envs": 1, "n_timesteps": 10},
                              overrides={"paired_baseline": "0"})
