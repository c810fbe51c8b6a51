"""Observation and action spaces, and the readers of the observation table.

Every observation entry is an SI quantity divided by its scale and clipped to
``[-OBS_CLIP, OBS_CLIP]`` (the clip is the documented bound of the Box). The table
(:data:`OBS_FIELDS`: names, scales, units, descriptions) lives in
:mod:`otd_gym.envs.layout`, where the compiled core takes its positions and scales from;
:func:`decode` turns an observation back into SI values (this is how the baselines read the
car's sensors).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from otd_gym.envs.layout import N_OBS, OBS_CLIP, OBS_FIELDS, OBS_FIELDS_PREVIEW, WHEELS, obs_index, obs_scales

__all__ = ["OBS_CLIP", "OBS_FIELDS", "WHEELS", "action_space", "decode", "index", "markdown_table",
           "observation_space", "scales"]


scales = obs_scales  # numeric scale of every entry for one env configuration
index = obs_index  # position of an observation field


def observation_space(shape: tuple[int, ...] = (N_OBS,)) -> spaces.Box:
    return spaces.Box(-OBS_CLIP, OBS_CLIP, shape=shape, dtype=np.float32)


def action_space(shape: tuple[int, ...] = (4,)) -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=shape, dtype=np.float32)


def decode(obs: np.ndarray, obs_scales: np.ndarray) -> dict[str, np.ndarray]:
    """Observation(s) (..., n_obs) back to SI quantities, keyed by field name (the base
    fields, and the look-ahead ones when the observation has them)."""
    obs = np.asarray(obs, dtype=float)
    n = obs.shape[-1]
    x = obs * np.asarray(obs_scales)[:n]
    return {name: x[..., j] for j, (name, _, _, _) in enumerate(OBS_FIELDS_PREVIEW[:n])}


def markdown_table() -> str:
    """The observation table as Markdown (docs/envs.md)."""
    lines = ["| # | name | unit | scale | description |", "|---|---|---|---|---|"]
    for j, (n, s, u, d) in enumerate(OBS_FIELDS):
        lines.append(f"| {j} | `{n}` | {u} | {s} | {d} |")
    return "\n".join(lines)
