"""An SBX model's stable-baselines3 twin (agents.sbx_export) acts, and estimates, as the SBX
model does: the networks are the same, only their framework differs. Skipped where sbx-rl is
not installed."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("sbx")

from agents.sbx_export import SBXExportError, sb3_twin  # noqa: E402

# float32 networks evaluated by two frameworks (XLA and torch sum in different orders)
ATOL = 1e-5


class Box5(gym.Env):
    """Observations in a 5-dim box, 2 actions, a reward that depends on both (so training moves
    every weight)."""

    observation_space = gym.spaces.Box(-2.0, 2.0, (5,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.observation_space.sample(), {}

    def step(self, action):
        self.t += 1
        obs = self.observation_space.sample()
        return obs, float(-np.sum((action - 0.3 * obs[:2]) ** 2)), False, self.t >= 50, {}


def _obs(n: int = 64) -> np.ndarray:
    return np.random.default_rng(3).uniform(-2.0, 2.0, (n, 5)).astype(np.float32)


def test_sac_twin_acts_and_estimates_as_the_sbx_model():
    import torch
    from sbx import SAC

    m = SAC("MlpPolicy", Box5(), learning_starts=50, batch_size=32, policy_kwargs={"net_arch": [24, 16]}, seed=0)
    m.learn(400)
    twin = sb3_twin(m)
    obs = _obs()
    a_sbx, _ = m.predict(obs, deterministic=True)
    a_sb3, _ = twin.predict(obs, deterministic=True)
    assert np.abs(a_sbx).max() > 0.05  # trained away from zero: the comparison means something
    np.testing.assert_allclose(a_sb3, a_sbx, atol=ATOL)
    # the two critics and their targets
    pol = m.policy
    q_sbx = np.asarray(pol.qf_state.apply_fn(pol.qf_state.params, obs, a_sbx))[..., 0]
    qt_sbx = np.asarray(pol.qf_state.apply_fn(pol.qf_state.target_params, obs, a_sbx))[..., 0]
    with torch.no_grad():
        o, a = torch.as_tensor(obs), torch.as_tensor(a_sbx)
        q_sb3 = np.stack([q.numpy()[:, 0] for q in twin.policy.critic(o, a)])
        qt_sb3 = np.stack([q.numpy()[:, 0] for q in twin.policy.critic_target(o, a)])
    np.testing.assert_allclose(q_sb3, q_sbx, atol=1e-4)
    np.testing.assert_allclose(qt_sb3, qt_sbx, atol=1e-4)
    assert not np.allclose(q_sbx, qt_sbx)  # the targets lag: both were copied, not one twice
    ent = float(np.exp(np.asarray(m.ent_coef_state.params["log_ent_coef"])))
    assert twin.log_ent_coef.exp().item() == pytest.approx(ent, rel=1e-6)
    assert twin.num_timesteps == m.num_timesteps and twin.gamma == m.gamma and twin.tau == m.tau


def test_ppo_twin_acts_and_values_as_the_sbx_model():
    import torch
    from sbx import PPO

    m = PPO("MlpPolicy", Box5(), n_steps=128, batch_size=32, n_epochs=2, policy_kwargs={"net_arch": [24, 16]},
            seed=0)
    m.learn(512)
    twin = sb3_twin(m)
    obs = _obs()
    a_sbx, _ = m.predict(obs, deterministic=True)
    a_sb3, _ = twin.predict(obs, deterministic=True)
    np.testing.assert_allclose(a_sb3, a_sbx, atol=ATOL)
    v_sbx = np.asarray(m.policy.vf_state.apply_fn(m.policy.vf_state.params, obs))[..., 0]
    with torch.no_grad():
        v_sb3 = twin.policy.predict_values(torch.as_tensor(obs)).numpy()[:, 0]
    np.testing.assert_allclose(v_sb3, v_sbx, atol=1e-4)
    np.testing.assert_allclose(twin.policy.log_std.detach().numpy(),
                               np.asarray(m.policy.actor_state.params["params"]["log_std"]), atol=1e-7)


def test_a_network_without_a_twin_is_a_named_error():
    from sbx import SAC

    m = SAC("MlpPolicy", Box5(), policy_kwargs={"net_arch": [8], "layer_norm": True}, seed=0)
    with pytest.raises(SBXExportError, match="layer_norm=True"):
        sb3_twin(m)
    with pytest.raises(SBXExportError, match="not an SBX model"):
        sb3_twin(object())
