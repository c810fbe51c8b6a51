"""The baseline-agent interface, shaped like stable-baselines3's ``predict``.

A baseline reads only the observation (decoded to SI with the env's scales), as a car's
controller reads its sensors, and returns the four actions. One evaluation loop serves
baselines and trained models alike.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from otd_gym.envs import spaces as S


class Baseline:
    """Base class: subclasses implement :meth:`wheel_torques` (N m at the wheels)."""

    name = "baseline"

    def __init__(self, env: Any) -> None:
        base = env.unwrapped if hasattr(env, "unwrapped") else env
        core = base.core
        self.obs_scales = base.obs_scales
        self.gear = float(core.cfg.vehicle.gear_ratio)
        self.eta_g = float(core.cfg.vehicle.gear_efficiency)
        self.cfg = core.cfg

    def wheel_torques(self, o: dict[str, np.ndarray]) -> np.ndarray:
        raise NotImplementedError

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(obs, dtype=float)
        batched = obs.ndim == 2
        rows = obs if batched else obs[None]
        out = np.empty((rows.shape[0], 4), np.float32)
        for k, row in enumerate(rows):
            o = S.decode(row, self.obs_scales)
            out[k] = self.to_action(self.wheel_torques(o), o)
        return (out if batched else out[0]), state

    def to_action(self, t_wheel: np.ndarray, o: dict[str, np.ndarray]) -> np.ndarray:
        """Wheel torques [N m] to actions: driving ``T_w = a T_max beta eta_g``, braking
        ``T_w = a T_gen beta / eta_g`` (the plant's convention)."""
        tmax = np.array([o[f"motor_torque_max_{w}"] for w in S.WHEELS])
        tgen = np.array([o[f"motor_regen_max_{w}"] for w in S.WHEELS])
        drive = tmax * self.gear * self.eta_g
        brake = tgen * self.gear / self.eta_g
        a = np.where(t_wheel >= 0, t_wheel / np.maximum(drive, 1e-9), t_wheel / np.maximum(brake, 1e-9))
        return np.clip(a, -1.0, 1.0)
