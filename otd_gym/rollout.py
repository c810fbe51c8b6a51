"""The one episode loop: evaluation, the paper's figures, the scenario table and the
training callback all run an agent through :func:`rollout`.

An agent is any object with stable-baselines3's ``predict(obs, state=None,
episode_start=None, deterministic=True) -> (action, state)``; one with ``bind(env)`` is
bound to the env it steps first (a speed residual writes into that env's core). Actions
are deterministic. A per-step hook sees every step (and the reset, as step 0) for
recording.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

# hook(step, obs, action, reward, info): step 0 is the reset (action None, reward NaN)
StepHook = Callable[[int, np.ndarray, "np.ndarray | None", float, Mapping[str, Any]], None]


@dataclass
class Episode:
    """What one episode ends with: the env's ``episode_metrics`` and, where it has them,
    ``manoeuvre_metrics`` (as the env gives them; :func:`otd_gym.evaluate.to_jsonable`
    makes them plain), the number of steps, whether it was terminated (loss of control)
    and the last step's info."""

    metrics: dict[str, Any]
    steps: int
    terminated: bool
    manoeuvre_metrics: dict[str, Any] = field(default_factory=dict)
    last_info: Mapping[str, Any] = field(default_factory=dict)


def progress(total: int | None, desc: str, enabled: bool | None, unit: str = "step", initial: int = 0,
             leave: bool = False) -> Any:
    """The project's one progress bar (tqdm on stderr), for episodes, runs and training.
    ``enabled=None``: on only when stderr is a terminal (tqdm's own rule for
    ``disable=None``); ``initial``: where a resumed count starts."""
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=leave, initial=initial,
                disable=(None if enabled is None else not enabled), mininterval=0.5)


def episode_length(env: gym.Env) -> int | None:
    """Control steps of the scenario loaded in ``env`` (for a progress bar), if known."""
    try:
        return int(env.unwrapped.core.length[0])
    except (AttributeError, IndexError, TypeError):
        return None


def rollout(agent: Any, env: gym.Env, seed: int | None = None, on_step: StepHook | None = None,
            progress_bar: bool | None = False, desc: str = "episode") -> Episode:
    """Run one episode of ``agent`` on ``env`` from ``env.reset(seed=seed)``.

    Raises RuntimeError if the env's last step carries no ``info["episode_metrics"]``."""
    if callable(getattr(agent, "bind", None)):
        agent.bind(env)
    obs, info = env.reset(seed=seed)
    if on_step is not None:
        on_step(0, obs, None, float("nan"), info)
    state: Any = None
    episode_start = np.ones(1, dtype=bool)
    steps = 0
    terminated = False
    bar = progress(episode_length(env), desc, progress_bar)
    try:
        while True:
            action, state = agent.predict(obs, state=state, episode_start=episode_start, deterministic=True)
            episode_start = np.zeros(1, dtype=bool)
            obs, reward, terminated, truncated, info = env.step(action)
            steps += 1
            bar.update(1)
            if on_step is not None:
                on_step(steps, obs, np.asarray(action, dtype=float).reshape(-1), float(reward), info)
            if terminated or truncated:
                break
    finally:
        bar.close()
    if "episode_metrics" not in info:
        raise RuntimeError("the env's last step carries no info['episode_metrics']")
    return Episode(dict(info["episode_metrics"]), steps, bool(terminated), dict(info.get("manoeuvre_metrics", {})),
                   info)


__all__ = ["Episode", "StepHook", "episode_length", "progress", "rollout"]
