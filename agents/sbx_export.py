"""An SBX model as the stable-baselines3 model of the same networks.

SBX (SB3's JAX port, ``train.py --backend sbx``) saves its policy pickled (flax train states),
which :func:`agents.policy.load_policy` never unpickles. Its SAC and PPO MLP policies are the
same networks as stable-baselines3's (SAC: a ReLU MLP to the mean and the log-std of a tanh-squashed
Gaussian, two Q networks and their targets; PPO: separate tanh MLPs for the policy and the value,
a state-independent log-std), so :func:`sb3_twin` copies the weights into the stable-baselines3
model of that architecture (flax ``Dense`` kernels are the transposes of torch ``Linear`` weights).
A train.py SBX run saves that twin as its ``model.zip``: judged and evaluated like any other run.
Its SBX state (optimisers included) stays in ``checkpoints/`` for ``--resume``.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class SBXExportError(ValueError):
    """An SBX model whose networks have no stable-baselines3 twin."""


def _dense_stack(params: dict[str, Any], where: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (kernel, bias) of ``Dense_0``, ``Dense_1``, ... in order, as numpy."""
    names = sorted((k for k in params if k.startswith("Dense_")), key=lambda k: int(k.split("_")[1]))
    other = sorted(set(params) - set(names) - {"log_std"})
    if other:
        raise SBXExportError(f"{where}: layers {other} beside the Dense stack (layer norm, a features "
                             "extractor, ...); allowed: the plain MLP policy, whose twin is stable-baselines3's")
    return [(np.asarray(params[k]["kernel"]), np.asarray(params[k]["bias"])) for k in names]


def _check_activation(fn: Any, want: str, where: str) -> None:
    import flax.linen as nn

    if fn is not getattr(nn, want):
        raise SBXExportError(f"{where}: activation_fn {getattr(fn, '__name__', fn)!r}; allowed: {want}, the one "
                             "stable-baselines3's twin uses for this algorithm")


def _load_linear(layers: list[Any], stack: list[tuple[np.ndarray, np.ndarray]], where: str) -> None:
    import torch

    if len(layers) != len(stack):
        raise SBXExportError(f"{where}: {len(stack)} Dense layers against {len(layers)} torch Linear layers")
    with torch.no_grad():
        for lin, (kernel, bias) in zip(layers, stack, strict=True):
            if tuple(lin.weight.shape) != kernel.T.shape:
                raise SBXExportError(f"{where}: kernel {kernel.shape} against torch weight {tuple(lin.weight.shape)}")
            lin.weight.copy_(torch.as_tensor(kernel.T.copy()))
            lin.bias.copy_(torch.as_tensor(bias.copy()))


def _linears(module: Any) -> list[Any]:
    import torch

    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


def _hidden(stack: list[tuple[np.ndarray, np.ndarray]], n_heads: int) -> list[int]:
    """The hidden layers' widths: each kernel's last axis (``(in, out)``, or ``(n_critics, in, out)``
    for the vmapped critic), the ``n_heads`` output layers left out."""
    return [int(k.shape[-1]) for k, _ in stack[:len(stack) - n_heads]]


def _spaces_env(model: Any) -> Any:
    """A vector env with the model's spaces and nothing else: the twin is built on it (building
    on the model's own env would reseed it)."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    obs_space, act_space = model.observation_space, model.action_space

    class Spaces(gym.Env):
        observation_space, action_space = obs_space, act_space

        def reset(self, *, seed=None, options=None):
            return obs_space.sample(), {}

        def step(self, action):
            return obs_space.sample(), 0.0, True, False, {}

    return DummyVecEnv([Spaces])


def _copy_meta(model: Any, twin: Any) -> None:
    twin.num_timesteps = model.num_timesteps
    twin._n_updates = getattr(model, "_n_updates", 0)
    twin.seed = model.seed


def _sac_twin(model: Any) -> Any:
    import stable_baselines3 as sb3
    import torch

    pol = model.policy
    _check_activation(pol.activation_fn, "relu", "SBX SAC")
    if getattr(pol, "layer_norm", False) or (getattr(pol, "dropout_rate", 0.0) or 0.0) > 0.0:
        raise SBXExportError(f"SBX SAC critic: layer_norm={pol.layer_norm}, dropout_rate={pol.dropout_rate}; "
                             "allowed: neither (stable-baselines3's critic has no such layers)")
    learned = "log_ent_coef" in model.ent_coef_state.params
    actor = _dense_stack(pol.actor_state.params["params"], "SBX SAC actor")
    q = pol.qf_state.params["params"]
    if list(q) != ["VmapContinuousCritic_0"]:
        raise SBXExportError(f"SBX SAC critic: modules {list(q)}; allowed: the plain VectorCritic")
    q_stack = _dense_stack(q["VmapContinuousCritic_0"], "SBX SAC critic")
    qt_stack = _dense_stack(pol.qf_state.target_params["params"]["VmapContinuousCritic_0"], "SBX SAC target critic")
    n_critics = int(q_stack[0][0].shape[0])
    net = {"pi": _hidden(actor, 2), "qf": _hidden(q_stack, 1)}
    twin = sb3.SAC("MlpPolicy", _spaces_env(model), buffer_size=1, learning_starts=model.learning_starts,
                   batch_size=model.batch_size, tau=model.tau, gamma=model.gamma,
                   learning_rate=float(model.lr_schedule(1.0)), train_freq=model.train_freq,
                   gradient_steps=model.gradient_steps,
                   ent_coef="auto" if learned else float(model.ent_coef_init),
                   target_entropy=float(model.target_entropy),
                   policy_kwargs={"net_arch": net, "n_critics": n_critics}, device="cpu")
    p = twin.policy
    _load_linear([*_linears(p.actor.latent_pi), p.actor.mu, p.actor.log_std], actor, "SBX SAC actor")
    for i in range(n_critics):
        one = [(k[i], b[i]) for k, b in q_stack]
        one_t = [(k[i], b[i]) for k, b in qt_stack]
        _load_linear(_linears(p.critic.q_networks[i]), one, f"SBX SAC critic {i}")
        _load_linear(_linears(p.critic_target.q_networks[i]), one_t, f"SBX SAC target critic {i}")
    if learned:
        with torch.no_grad():
            twin.log_ent_coef.copy_(torch.as_tensor(float(np.asarray(model.ent_coef_state.params["log_ent_coef"]))))
    twin.buffer_size = model.buffer_size  # as the run had it (the twin holds no replay buffer)
    _copy_meta(model, twin)
    return twin


def _ppo_twin(model: Any) -> Any:
    import stable_baselines3 as sb3
    import torch

    pol = model.policy
    _check_activation(pol.activation_fn, "tanh", "SBX PPO")
    if getattr(pol, "use_sde", False):
        raise SBXExportError("SBX PPO: gSDE; allowed: the plain Gaussian policy")
    a_params = pol.actor_state.params["params"]
    actor = _dense_stack(a_params, "SBX PPO actor")
    critic = _dense_stack(pol.vf_state.params["params"], "SBX PPO value")
    net = {"pi": _hidden(actor, 1), "vf": _hidden(critic, 1)}
    twin = sb3.PPO("MlpPolicy", _spaces_env(model), n_steps=model.n_steps, batch_size=model.batch_size,
                   n_epochs=model.n_epochs,
                   gamma=model.gamma, gae_lambda=model.gae_lambda, ent_coef=model.ent_coef, vf_coef=model.vf_coef,
                   max_grad_norm=model.max_grad_norm, learning_rate=float(model.lr_schedule(1.0)),
                   clip_range=float(model.clip_range(1.0)) if callable(model.clip_range) else float(model.clip_range),
                   policy_kwargs={"net_arch": net}, device="cpu")
    p = twin.policy
    _load_linear([*_linears(p.mlp_extractor.policy_net), p.action_net], actor, "SBX PPO actor")
    _load_linear([*_linears(p.mlp_extractor.value_net), p.value_net], critic, "SBX PPO value")
    with torch.no_grad():
        p.log_std.copy_(torch.as_tensor(np.asarray(a_params["log_std"]).copy()))
    _copy_meta(model, twin)
    return twin


def sb3_twin(model: Any) -> Any:
    """The stable-baselines3 model (SAC or PPO, ``MlpPolicy``) with the weights of the SBX
    ``model``: the same deterministic actions (and Q or value estimates) to float32 rounding.
    Raises
    :class:`SBXExportError` for networks without a twin (other activations, layer norm,
    dropout, Simba or CrossQ policies)."""
    kind = type(model).__name__
    if not type(model).__module__.startswith("sbx"):
        raise SBXExportError(f"sb3_twin: {type(model).__module__}.{kind} is not an SBX model")
    if kind == "SAC":
        return _sac_twin(model)
    if kind == "PPO":
        return _ppo_twin(model)
    raise SBXExportError(f"sb3_twin: SBX {kind}; allowed: SAC, PPO (the recipes' algorithms)")


__all__ = ["SBXExportError", "sb3_twin"]
