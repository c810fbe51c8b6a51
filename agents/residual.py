"""Residual policy on top of OTD (a documented option, labelled "residual" in reports).

The policy sees the env's observation with the OTD action appended (52 entries) and
outputs a correction; the car receives ``clip(a_otd + scale * a_policy, -1, 1)``. With
``scale = 0`` it is OTD exactly; the policy can only learn what OTD leaves on the table.

``symmetric=True`` averages the correction over each axle's two wheels (FL with FR, RL
with RR) before adding it: the correction then carries no yaw moment, so on a drive cycle
it can reshape the drive torque and its front/rear split while OTD alone keeps the car
straight. (An asymmetric correction on a cycle yaws the car; OTD's yaw controller then
spends the torque fighting it.)
The OTD here is the baseline ``otd`` reading the same observation (nothing else).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from otd_gym.envs import spaces as S


def residual_observation_space(n_envs: int | None = None) -> spaces.Box:
    n = len(S.OBS_FIELDS) + 4
    shape = (n,) if n_envs is None else (n_envs, n)
    return spaces.Box(-S.OBS_CLIP, S.OBS_CLIP, shape=shape, dtype=np.float32)


def augment(obs: np.ndarray, a_otd: np.ndarray) -> np.ndarray:
    """Observation(s) with the OTD action appended."""
    return np.concatenate([obs, a_otd], axis=-1).astype(np.float32)


def combine(a_otd: np.ndarray, a_policy: np.ndarray, scale: float, symmetric: bool = False) -> np.ndarray:
    """The action the car receives."""
    corr = np.asarray(a_policy, float)
    if symmetric:
        corr = corr.copy()
        front = 0.5 * (corr[..., 0] + corr[..., 1])
        rear = 0.5 * (corr[..., 2] + corr[..., 3])
        corr[..., 0] = corr[..., 1] = front
        corr[..., 2] = corr[..., 3] = rear
    return np.clip(a_otd + scale * corr, -1.0, 1.0).astype(np.float32)
