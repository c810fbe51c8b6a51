"""agents.speedups changes no number: SAC and PPO trained with and without it end with the same
parameters, the same losses and the same actions, to the bit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents import speedups


class _Toy(gym.Env):
    """A small continuous task with a reward that depends on the action (so that learning moves)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        self._x = self.np_random.uniform(-1, 1, 6).astype(np.float32)
        return self._x, {}

    def step(self, action):
        self._t += 1
        r = -float(np.sum((np.asarray(action) - self._x[:2]) ** 2))
        self._x = self.np_random.uniform(-1, 1, 6).astype(np.float32)
        return self._x, r, False, self._t >= 50, {}


def _train(algo: str, fast: bool):
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.distributions.Distribution.set_default_validate_args(True)
    venv = VecNormalize(DummyVecEnv([_Toy, _Toy]), gamma=0.98)
    venv.seed(3)
    if algo == "sac":
        model = SAC("MlpPolicy", venv, seed=3, device="cpu", learning_starts=100, batch_size=32, train_freq=4,
                    gradient_steps=2, policy_kwargs={"net_arch": [16, 16]})
    else:
        model = PPO("MlpPolicy", venv, seed=3, device="cpu", n_steps=64, batch_size=32, n_epochs=2,
                    policy_kwargs={"net_arch": [16, 16]})
    applied = speedups.apply(model) if fast else []
    model.learn(600)
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 6)).astype(np.float32)
    acts = [model.predict(obs, deterministic=d)[0] for d in (True, False)]
    state = {k: v.detach().clone() for k, v in model.policy.state_dict().items()}
    losses = {k: v for k, v in model.logger.name_to_value.items() if "loss" in k}
    return state, losses, acts, applied


@pytest.fixture(autouse=True)
def _restore_validation():
    before = torch.distributions.Distribution._validate_args
    yield
    torch.distributions.Distribution.set_default_validate_args(before)


@pytest.mark.parametrize("algo", ["sac", "ppo"])
def test_training_with_the_speedups_is_bit_identical(algo):
    a_state, a_loss, a_acts, _ = _train(algo, False)
    b_state, b_loss, b_acts, applied = _train(algo, True)
    assert "training mode cached" in applied and "foreach Adam" in applied
    assert ("critic frozen for the actor loss" in applied) == (algo == "sac")
    assert a_state.keys() == b_state.keys()
    assert all(torch.equal(a_state[k], b_state[k]) for k in a_state)
    assert a_loss == b_loss and a_loss
    for x, y in zip(a_acts, b_acts):
        np.testing.assert_array_equal(x, y)


def test_a_policy_with_dropout_keeps_its_mode_switches():
    from torch import nn

    class P(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = nn.Sequential(nn.Linear(2, 2), nn.Dropout(0.5))

        def set_training_mode(self, mode: bool) -> None:
            self.train(mode)

    p = P()
    assert speedups.cache_training_mode(p) is False
    plain = nn.Sequential(nn.Linear(2, 2))
    plain.set_training_mode = plain.train
    assert speedups.cache_training_mode(plain) is True
    plain.set_training_mode(False)
    assert plain.training is False
    plain.train(True)  # switched behind its back: the next call still switches
    plain.set_training_mode(False)
    assert plain.training is False and plain[0].training is False


@pytest.mark.parametrize("run", ["EVCycle-v0/sac-seed1", "EVCycle-v0/ppo-seed0"])
def test_a_held_decision_skips_the_forward_pass_with_the_same_actions(run):
    """Between two decisions of a speed residual (hold 10) the policy's output is unused:
    SB3Agent skips its forward pass, and every action of an episode stays the same to the bit."""
    from pathlib import Path

    from agents.policy import load_policy
    from otd_gym.evaluate import make_env

    trained = Path(__file__).resolve().parents[2] / "agents" / "trained" / run

    def actions(skip: bool) -> tuple[np.ndarray, int]:
        env = make_env("otd_gym/EVCycle-v0", {"cycle": "ece15", "window_s": 20.0})
        agent = load_policy(trained, env)
        calls = [0]
        forward = agent.model.predict

        def counted(*a, **k):
            calls[0] += 1
            return forward(*a, **k)

        agent.model.predict = counted
        if not skip:
            agent._output_unused = lambda: False
        obs, _ = env.reset(seed=4)
        agent.bind(env)
        out = []
        for _ in range(400):
            a, _ = agent.predict(obs, deterministic=True)
            out.append(a)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
        env.close()
        return np.array(out), calls[0]

    with_skip, n_skip = actions(True)
    without, n_all = actions(False)
    np.testing.assert_array_equal(with_skip, without)
    assert n_all == len(without) and n_skip == -(-n_all // 10)  # one forward pass per decision
