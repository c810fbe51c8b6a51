"""Single-env Gymnasium wrappers for training under RL Zoo (``env_wrapper`` in the yml).

The same policy interface as :class:`agents.sb3_vec.SB3VecEnv` (train.py's native vector
env), one env at a time, stacked in this order::

    env_wrapper:
      - agents.wrappers.ResidualOnOTD: {scale: 0.5, mode: speed, hold: 10}
      - agents.wrappers.ActionRepeat: {repeat: 10}
      - agents.wrappers.KineticEnergyShaping: {gamma: 0.99}

* :class:`ResidualOnOTD`: the policy sees the observation with the OTD action appended and
  its output corrects OTD (:class:`agents.residual.Residual`);
* :class:`ActionRepeat`: one decision is held for ``repeat`` control steps (the rewards
  summed; an episode that ends inside the repeat ends the decision);
* :class:`KineticEnergyShaping`: adds ``F = gamma Phi(s') - Phi(s)`` per decision, with
  ``Phi = w_energy m u^2 / 2 / (P_ref dt)`` (Ng, Harada & Russell 1999), ``Phi = 0`` at a
  terminal state; ``gamma`` must be the algorithm's.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from agents.residual import Residual
from otd_gym.envs import core as C
from otd_gym.envs import spaces as S

_U = S.index("speed")
_U_SCALE = float(S.OBS_FIELDS[_U][1])  # [m/s] per observation unit


def ke_potential_scale(core: Any) -> float:
    """``Phi / u_obs^2`` [reward units]: ``w_energy (m (30 u_obs)^2 / 2) / (P_ref dt)``."""
    w_e = core.cfg.weights.energy
    return float(w_e * 0.5 * core.cfg.vehicle.mass * _U_SCALE**2 / (core.cp[C.CP_P_REF] * core.cfg.control_dt))


def _find(env: gym.Env, cls: type) -> Any:
    while isinstance(env, gym.Wrapper):
        if isinstance(env, cls):
            return env
        env = env.env
    return None


class ResidualOnOTD(gym.Wrapper):
    """OTD plus a learned correction (:mod:`agents.residual`), for one env."""

    def __init__(self, env: gym.Env, scale: float, mode: str = "speed", hold: int = 1,
                 distance_gain: float = 0.0, without: tuple[str, ...] | list[str] = ()) -> None:
        super().__init__(env)
        self.res = Residual(env, scale, mode, hold, distance_gain, without_parts=without)
        self.observation_space = self.res.observation_space()
        self.action_space = self.res.action_space
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._obs = np.asarray(obs, np.float32)
        return self.res.observe(self._obs), info

    def step(self, action: np.ndarray):
        assert self._obs is not None, "step before reset"
        obs, rew, term, trunc, info = self.env.step(self.res.act(self._obs, action))
        self._obs = np.asarray(obs, np.float32)
        return self.res.observe(self._obs), rew, term, trunc, info


class ActionRepeat(gym.Wrapper):
    """One decision held for ``repeat`` control steps; requires a residual holding its
    decisions alike (``ResidualOnOTD(..., hold=repeat)``) when > 1."""

    def __init__(self, env: gym.Env, repeat: int = 1) -> None:
        super().__init__(env)
        res = _find(env, ResidualOnOTD)
        if not (isinstance(repeat, int) and repeat >= 1) or (repeat > 1 and (
                res is None or res.res.hold != repeat)):
            raise ValueError(f"action_repeat = {repeat!r}; allowed: 1, or an integer >= 1 inside "
                             "ResidualOnOTD(..., hold=repeat), which holds its decisions alike")
        self.repeat = repeat

    def step(self, action: np.ndarray):
        total = 0.0
        for _ in range(self.repeat):
            obs, rew, term, trunc, info = self.env.step(action)
            total += float(rew)
            if term or trunc:
                break
        return obs, total, term, trunc, info


class KineticEnergyShaping(gym.Wrapper):
    """Potential-based shaping with the car's kinetic energy (see the module docstring)."""

    def __init__(self, env: gym.Env, gamma: float = 0.99) -> None:
        super().__init__(env)
        if not (isinstance(gamma, (int, float)) and 0.0 < gamma <= 1.0):
            raise ValueError(f"gamma = {gamma!r}; allowed range (0, 1] (the algorithm's gamma)")
        self.gamma = float(gamma)
        self.phi_scale = ke_potential_scale(env.unwrapped.core)
        self._u = 0.0

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._u = float(obs[_U])
        return obs, info

    def step(self, action: np.ndarray):
        obs, rew, term, trunc, info = self.env.step(action)
        u_after = 0.0 if term else float(obs[_U])  # Phi(terminal) = 0
        rew = float(rew) + self.phi_scale * (self.gamma * u_after**2 - self._u**2)
        self._u = float(obs[_U])
        return obs, rew, term, trunc, info
