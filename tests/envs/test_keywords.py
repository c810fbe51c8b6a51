"""An unknown env keyword names the env id and lists the allowed keywords."""

from __future__ import annotations

import gymnasium as gym
import pytest

import otd_gym  # noqa: F401

IDS = ["otd_gym/EVCycle-v0", "otd_gym/EVLaneChange-v0", "otd_gym/EVDoubleLaneChange-v0",
       "otd_gym/EVSineWithDwell-v0", "otd_gym/EVRoute-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_unknown_keyword_lists_the_allowed_ones(env_id):
    with pytest.raises(TypeError, match=rf"{env_id}: unknown keyword 'no_such_kw'; allowed keywords: .*\bmu\b.*regen"):
        gym.make(env_id, no_such_kw=1)
    with pytest.raises(TypeError, match=rf"{env_id}: unknown keyword 'no_such_kw'"):
        gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", no_such_kw=1)


def test_a_lane_change_keyword_on_the_cycle_env_is_named():
    with pytest.raises(TypeError, match="unknown keyword 'speed_kmh'; allowed keywords: cycle, window_s"):
        gym.make("otd_gym/EVCycle-v0", speed_kmh=40.0)
