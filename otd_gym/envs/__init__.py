"""Gymnasium adapters over the batched core."""

from otd_gym.envs.ev_env import EVEnv, EVVectorEnv

__all__ = ["EVEnv", "EVVectorEnv"]
