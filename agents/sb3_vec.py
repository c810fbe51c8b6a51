"""stable-baselines3 ``VecEnv`` over the native Gymnasium vector env.

SB3's ``VecEnv`` is not Gymnasium's ``VectorEnv``: it resets finished envs in the same
step and returns the last observation in ``infos[k]["terminal_observation"]``, with
``infos[k]["TimeLimit.truncated"]`` telling truncation from termination (so that
bootstrapping stays right at the end of a scenario). This adapter runs the native vector
env in SAME_STEP autoreset mode and translates. With ``residual`` > 0 the actions are
corrections on top of the OTD baseline (see :mod:`agents.residual`).

``ke_shaping`` (training only) adds the potential-based shaping ``F = gamma Phi(s') -
Phi(s)`` with ``Phi = w_energy m u^2 / 2 / (P_ref dt)``, the car's kinetic energy in the
energy term's units (Ng, Harada & Russell 1999: the optimal policy is unchanged). The
energy term then prices losses and road load rather than the kinetic energy lent to the
car and paid back later: a short-horizon learner is otherwise paid for slowing down now.
Its per-step part ``(gamma - 1) Phi(s')`` is large against the energy term (about 10 per step
at 25 m/s in ``EVMixture-v0``'s units, where the energy term is about 0.5).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from agents.residual import Residual
from agents.wrappers import ke_potential_scale


class SB3VecEnv(VecEnv):
    def __init__(self, env_id: str, n_envs: int, env_kwargs: dict[str, Any] | None = None,
                 residual: float = 0.0, residual_mode: str = "speed", ke_shaping: bool = False,
                 gamma: float = 0.99, action_repeat: int = 1, distance_gain: float = 0.0,
                 residual_without: tuple[str, ...] | list[str] = ()) -> None:
        self.env_id = env_id
        self.env_kwargs = dict(env_kwargs or {})
        self.env_seconds = 0.0  # [s] wall time spent stepping the env (training throughput)
        self.env_steps = 0  # env steps taken (control steps x cars)
        self.venv = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point",
                                 autoreset_mode="SameStep", **self.env_kwargs)
        if not (isinstance(residual, (int, float)) and 0.0 <= residual <= 2.0):
            raise ValueError(f"residual = {residual!r}; allowed range [0, 2]")
        if not (isinstance(action_repeat, int) and action_repeat >= 1) or (action_repeat > 1 and residual <= 0):
            raise ValueError(f"action_repeat = {action_repeat!r}; allowed: 1, or an integer >= 1 "
                             "with a residual (which holds its decisions alike)")
        self.action_repeat = action_repeat
        self.res = Residual(self.venv, residual, residual_mode, hold=action_repeat, distance_gain=distance_gain,
                            without_parts=residual_without) if residual > 0 else None
        obs_space = self.res.observation_space() if self.res else self.venv.single_observation_space
        act_space = self.res.action_space if self.res else self.venv.single_action_space
        super().__init__(n_envs, obs_space, act_space)
        self._actions: np.ndarray | None = None
        self._obs: np.ndarray | None = None
        if not isinstance(ke_shaping, bool):
            raise ValueError(f"ke_shaping = {ke_shaping!r}; allowed: true or false")
        self.gamma = float(gamma)  # the shaping's discount: the algorithm's (potential-based)
        self._phi_scale = 0.0
        if ke_shaping:
            # Phi = w_e (m u^2 / 2) / (P_ref dt), u from the observation (scale 30 m/s)
            self._phi_scale = ke_potential_scale(self.venv.unwrapped.core)

    # -- helpers --------------------------------------------------------------------------
    def _policy_obs(self, obs: np.ndarray) -> np.ndarray:
        self._obs = obs
        return obs if self.res is None else self.res.observe(obs)

    # -- VecEnv API -----------------------------------------------------------------------
    def reset(self):
        seed = self._seeds[0]
        obs, _ = self.venv.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        return self._policy_obs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, np.float32)

    def step_wait(self):
        t0 = time.perf_counter()
        try:
            return self._step_wait()
        finally:
            # wall time inside the env (plant, and OTD where a residual acts on it) and its steps
            self.env_seconds += time.perf_counter() - t0
            self.env_steps += self.num_envs * self.action_repeat

    def _step_wait(self):
        assert self._actions is not None
        n = self.num_envs
        total = np.zeros(n)
        done = np.zeros(n, np.bool_)
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        u_before = self._obs[:, 0].astype(float)
        u_after = u_before.copy()
        e_before = self.res.distance_error() if self.res is not None and self.res.extra_obs else None
        for _ in range(self.action_repeat):  # one decision, held (the residual holds it alike)
            act = self._actions if self.res is None else self.res.act(self._obs, self._actions)
            obs, rew, term, trunc, info = self.venv.step(act)
            live = ~done
            total[live] += rew[live]
            ended = (term | trunc) & live
            u_after[live] = obs[live, 0]
            if ended.any():
                final_obs = info["final_obs"]
                em = info["final_info"].get("episode_metrics", {})
                for k in np.flatnonzero(ended):
                    last = final_obs[k]
                    if self.res is not None:
                        last = self.res.observe(last, None if e_before is None else e_before[k])
                    infos[k]["terminal_observation"] = last
                    infos[k]["TimeLimit.truncated"] = bool(trunc[k] and not term[k])
                    infos[k]["episode_metrics"] = {key: em[key][k] for key in em if not key.startswith("_")}
                    u_after[k] = float(final_obs[k][0]) if not term[k] else 0.0  # Phi(terminal) = 0
            done |= ended
            self._obs = obs
        # (an env that ended inside the repeat runs on in its next episode; those steps earn
        # the ended transition nothing)
        rew = total
        if self._phi_scale:
            rew = rew + self._phi_scale * (self.gamma * u_after**2 - u_before**2)
        return self._policy_obs(obs), rew.astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        fn = getattr(self.venv, method_name)
        return [fn(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
