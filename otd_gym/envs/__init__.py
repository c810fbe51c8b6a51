"""Gymnasium adapters over the batched core.

Modules, each importing only those above it:

* ``layout``: the array layouts (state columns, observation table, info vector, ...);
* ``core``: the compiled step of a batch of cars (``EnvCore``);
* ``spaces``: the observation and action spaces and the observation decoder;
* ``validation``: the factories' argument checks and the core configuration;
* ``tasks``: what an episode drives (drive cycle, manoeuvre);
* ``ev_env``: the single env and the native vector env;
* ``registration``: the factories behind the registered ids.

``EVEnv`` and ``EVVectorEnv`` are loaded on first use, so that importing the layout (as
the renderer does) does not load the core.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from otd_gym.envs.ev_env import EVEnv, EVVectorEnv

__all__ = ["EVEnv", "EVVectorEnv"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from otd_gym.envs import ev_env

        return getattr(ev_env, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
