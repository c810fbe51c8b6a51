"""Classical torque-distribution agents, built on :mod:`otd_gym.control`.

Each agent is ``cls(env, **kwargs)`` with stable-baselines3's ``predict(obs, state=None,
episode_start=None, deterministic=True) -> (action, state)``; it reads the car only
through the observation. The command line finds them by name through the entry points
this distribution declares (``pyproject.toml``, group ``otd_gym.agents``; see
:mod:`otd_gym.agent_registry`)::

    even       Even               Td/4 per wheel (the paper's "without control", ED)
    fwd, rwd   FrontWheelDrive,   Td/2 per driven wheel; braking on all four
               RearWheelDrive
    otd        OTD                the paper's real-time optimal torque distribution
    otd-exact  OTDExact           the same objective solved by SLSQP every step
"""

from __future__ import annotations

from baselines.base import Baseline
from baselines.otd import OTD, OTDExact
from baselines.simple import Even, FrontWheelDrive, RearWheelDrive

__all__ = ["OTD", "Baseline", "Even", "FrontWheelDrive", "OTDExact", "RearWheelDrive"]
