"""The single-env wrappers (RL Zoo's env_wrapper) give the policy what train.py's native
vector env gives it: the same observations, actions on the car and rewards."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import otd_gym  # noqa: F401
from agents.sb3_vec import SB3VecEnv
from agents.wrappers import ActionRepeat, KineticEnergyShaping, ResidualOnOTD

CASES = {
    "raw lane change": ("otd_gym/EVLaneChange-v0", {"mu": 0.55}, {}),
    "speed residual, held 10, keeper, shaping": (
        "otd_gym/EVCycle-v0", {"cycle": "ece15", "window_s": 30.0},
        {"residual": 0.5, "residual_mode": "speed", "action_repeat": 10, "distance_gain": 0.02, "ke_shaping": True}),
    "plan+yaw-grip residual": ("otd_gym/EVLaneChange-v0", {"mu": 0.55, "preview": True},
                               {"residual": 0.5, "residual_mode": "plan+yaw-grip", "distance_gain": 0.005}),
}


def single(env_id, kw, s):
    env = gym.make(env_id, **kw)
    if s.get("residual"):
        env = ResidualOnOTD(env, s["residual"], s["residual_mode"], s.get("action_repeat", 1),
                            s.get("distance_gain", 0.0))
    env = ActionRepeat(env, s.get("action_repeat", 1))
    if s.get("ke_shaping"):
        env = KineticEnergyShaping(env, 0.99)
    return env


@pytest.mark.parametrize("case", sorted(CASES))
def test_single_env_stack_equals_the_vector_adapter(case):
    env_id, kw, s = CASES[case]
    env = single(env_id, kw, s)
    venv = SB3VecEnv(env_id, 1, kw, gamma=0.99, **s)
    venv.seed(5)
    vo = venv.reset()
    so, _ = env.reset(seed=5)
    assert env.observation_space == venv.observation_space and env.action_space == venv.action_space
    rng = np.random.default_rng(0)
    for _ in range(40):
        np.testing.assert_allclose(so, vo[0], rtol=1e-6, atol=1e-6)
        a = rng.uniform(-1, 1, size=env.action_space.shape).astype(np.float32)
        so, sr, te, tr, _ = env.step(a)
        vo, vr, vd, _ = venv.step(a[None])
        assert sr == pytest.approx(float(vr[0]), rel=1e-5, abs=1e-5)
        assert bool(vd[0]) == (te or tr)
        if te or tr:
            break


def test_action_repeat_needs_a_speed_residual_holding_alike():
    with pytest.raises(ValueError, match="action_repeat"):
        ActionRepeat(gym.make("otd_gym/EVCycle-v0", cycle="ece15"), 10)
    env = ResidualOnOTD(gym.make("otd_gym/EVCycle-v0", cycle="ece15"), 0.5, "speed", hold=5)
    with pytest.raises(ValueError, match="action_repeat"):
        ActionRepeat(env, 10)
