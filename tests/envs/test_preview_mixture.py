"""The look-ahead observation option (``preview=True``) and the task mixture env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import otd_gym  # noqa: F401
from otd_gym.envs import layout as L
from otd_gym.scenarios.routes import Route


def ahead(env) -> dict[str, float]:
    """The look-ahead fields of the last observation, in SI (decoded by the table's scales)."""
    obs = env.unwrapped.core.obs[0]
    scale = env.unwrapped.obs_scales
    return {name: float(obs[L.N_OBS + j] * scale[L.N_OBS + j]) for j, (name, *_) in enumerate(L.PREVIEW_FIELDS)}


def test_preview_appends_the_horizon_and_keeps_the_base_observation():
    base = gym.make("otd_gym/EVCycle-v0", cycle="nedc")
    look = gym.make("otd_gym/EVCycle-v0", cycle="nedc", preview=True)
    assert look.observation_space.shape == (L.N_OBS + L.N_PREVIEW,) == (69,)
    o1, _ = base.reset(seed=0)
    o2, _ = look.reset(seed=0)
    for _ in range(400):
        o1, *_ = base.step(np.full(4, 0.3))
        o2, *_ = look.step(np.full(4, 0.3))
        assert np.array_equal(o1, o2[:L.N_OBS])
    core = look.unwrapped.core
    k = int(core.kidx[0])
    got = ahead(look)
    for t in L.PREVIEW_TIMES_S:
        kk = k + int(round(t / 0.02))
        assert got[f"speed_ref_{t:g}s"] == pytest.approx(core.vref[0, kk], abs=1e-5)
        assert got[f"band_hi_{t:g}s"] == pytest.approx(core.band_hi[0, kk], abs=1e-5)
    assert got["curvature_100m"] == 0.0 and got["grade_200m"] == 0.0 and got["mu_50m"] == pytest.approx(0.8)
    check_env(look.unwrapped, skip_render_check=True)


def test_preview_sees_the_road_ahead_on_a_route():
    s = np.array([0.0, 150.0, 150.01, 400.0])
    road = Route("bend", s, np.array([0.0, 0.0, 0.01, 0.01]), mu=np.array([0.8, 0.8, 0.4, 0.4]),
                 grade_pct=np.array([0.0, 0.0, 3.0, 3.0]), speed_limit_kmh=np.full(4, 40.0))
    env = gym.make("otd_gym/EVRoute-v0", route=road, preview=True)
    env.reset(seed=0)
    while env.unwrapped.core.info[0, L.I_STATION] < 110.0:
        env.step(np.full(4, 0.3))
    got = ahead(env)  # the bend, the wet and the hill start 40 m ahead
    assert got["curvature_25m"] == 0.0 and got["curvature_50m"] == pytest.approx(0.01, rel=1e-3)
    assert got["mu_25m"] == pytest.approx(0.8) and got["mu_100m"] == pytest.approx(0.4)
    assert got["grade_25m"] == 0.0 and got["grade_200m"] == pytest.approx(3.0, rel=1e-3)


def test_preview_sees_the_double_lane_change_course_bend():
    env = gym.make("otd_gym/EVDoubleLaneChange-v0", preview=True)
    env.reset(seed=0)
    curv = []
    for _ in range(150):
        env.step(np.full(4, 0.2))
        curv.append(ahead(env)["curvature_25m"])
    assert max(np.abs(curv)) > 0.005  # the course's offset lane shows ahead before the car is there


def test_mixture_draws_every_task_seeded_and_validates_weights():
    env = gym.make("otd_gym/EVMixture-v0", preview=True).unwrapped
    seen = []
    for seed in range(400):
        env.reset(seed=seed)
        seen.append(env.task.last)
    assert set(seen) == {"nedc_window", "random_cycle", "random_route", "lane_change", "double_lane_change"}
    env.reset(seed=3)
    a = (env.task.last, int(env.core.length[0]))
    env.reset(seed=3)
    assert (env.task.last, int(env.core.length[0])) == a
    only = gym.make("otd_gym/EVMixture-v0", weights={k: 0 for k in ("nedc_window", "random_cycle", "random_route",
                                                                      "double_lane_change")}).unwrapped
    only.reset(seed=0)
    assert only.task.last == "lane_change"
    with pytest.raises(ValueError, match="weights: unknown task 'ice'; allowed: nedc_window"):
        gym.make("otd_gym/EVMixture-v0", weights={"ice": 1.0})
    with pytest.raises(ValueError, match="every task has weight 0"):
        gym.make("otd_gym/EVMixture-v0", weights={k: 0 for k in ("nedc_window", "random_cycle", "random_route",
                                                                   "lane_change", "double_lane_change")})


def test_mixture_vector_env_equals_single_envs():
    n = 3
    venv = gym.make_vec("otd_gym/EVMixture-v0", num_envs=n, vectorization_mode="vector_entry_point", preview=True)
    vobs, _ = venv.reset(seed=7)
    singles = [gym.make("otd_gym/EVMixture-v0", preview=True) for _ in range(n)]
    sobs = np.stack([e.reset(seed=7 + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(vobs, sobs)
    act = np.full((n, 4), 0.2, np.float32)
    for _ in range(100):
        vobs, *_ = venv.step(act)
        sobs = np.stack([e.step(act[i])[0] for i, e in enumerate(singles)])
        assert np.array_equal(vobs, sobs)
