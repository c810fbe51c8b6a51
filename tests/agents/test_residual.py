"""The residual on OTD, its held decisions and distance keeper, and the kinetic-energy shaping."""

from __future__ import annotations

import pytest


def test_speed_residual_shifts_the_driver_target_not_the_trace():
    import gymnasium as gym
    import numpy as np

    import otd_gym  # noqa: F401
    from agents.residual import Residual

    res = {}
    for shift in (0.0, -1.0):
        env = gym.make("otd_gym/EVLaneChange-v0", mu=0.8, amplitude=0.0001)
        r = Residual(env.unwrapped, 0.5, "speed")
        obs, _ = env.reset(seed=0)
        while True:  # the whole 5 s episode
            obs, _, te, tr, info = env.step(r.act(obs, np.array([shift])))
            if te or tr:
                break
        res[shift] = info
        env.reset(seed=0)
        assert env.unwrapped.core.v_offset[0] == 0.0  # cleared at reset
    # a = -1 with scale 0.5: the driver settles 0.5 m/s under the reference, which is unchanged
    assert res[-1.0]["speed_ref_mps"] == res[0.0]["speed_ref_mps"]
    assert res[-1.0]["speed_mps"] - res[0.0]["speed_mps"] == pytest.approx(-0.5, abs=0.05)
    assert res[-1.0]["episode_metrics"]["speed_rmse_kmh"] > 1.0


def test_kinetic_energy_shaping_telescopes():
    import numpy as np

    from agents.sb3_vec import SB3VecEnv

    kw = {"cycle": "ece15", "window_s": 20.0}
    total = {}
    for shaped in (False, True):
        env = SB3VecEnv("otd_gym/EVCycle-v0", 1, kw, ke_shaping=shaped, gamma=1.0)
        env.seed(3)
        obs = env.reset()
        u0 = float(obs[0, 0]) * 30.0
        s = 0.0
        while True:
            obs, rew, done, infos = env.step(np.full((1, 4), 0.1, np.float32))
            s += float(rew[0])
            if done[0]:
                u_end = float(infos[0]["terminal_observation"][0]) * 30.0
                break
        total[shaped] = s
        phi = env._phi_scale / 30.0**2 if shaped else None
    # with gamma = 1 the shaping sums to Phi(end) - Phi(start), Phi = w_e m u^2 / 2 / (P_ref dt)
    assert total[True] - total[False] == pytest.approx(phi * (u_end**2 - u0**2), rel=1e-5, abs=1e-6)
    assert phi > 0


def test_speed_residual_holds_its_decision_and_training_repeats_it():
    import gymnasium as gym
    import numpy as np

    import otd_gym  # noqa: F401
    from agents.residual import Residual
    from agents.sb3_vec import SB3VecEnv

    env = gym.make("otd_gym/EVCycle-v0", cycle="ece15")
    r = Residual(env.unwrapped, 0.5, "speed", hold=5)
    obs, _ = env.reset(seed=0)
    offsets = []
    for j in range(12):
        obs, *_ = env.step(r.act(obs, np.array([j / 12.0])))
        offsets.append(float(env.unwrapped.core.v_offset[0]))
    # decided at steps 0, 5, 10 only
    assert offsets == pytest.approx([0.0] * 5 + [0.5 * 5 / 12] * 5 + [0.5 * 10 / 12] * 2)
    with pytest.raises(ValueError, match="hold"):
        Residual(env.unwrapped, 0.5, "demand", hold=5)
    with pytest.raises(ValueError, match="action_repeat"):
        SB3VecEnv("otd_gym/EVCycle-v0", 1, {"cycle": "ece15"}, action_repeat=4)
    venv = SB3VecEnv("otd_gym/EVCycle-v0", 2, {"cycle": "ece15", "window_s": 10.0}, residual=0.5,
                     residual_mode="speed", action_repeat=5)
    venv.seed(0)
    venv.reset()
    venv.step(np.zeros((2, 1), np.float32))
    assert list(venv.venv.unwrapped.core.kidx) == [5, 5]  # one decision = five control steps


def test_distance_keeper_bounds_the_lead_and_is_observed():
    import gymnasium as gym
    import numpy as np

    import otd_gym  # noqa: F401
    from agents.residual import Residual

    env = gym.make("otd_gym/EVCycle-v0", cycle="ece15")
    r = Residual(env.unwrapped, 0.5, "speed", hold=10, distance_gain=0.02)
    obs, _ = env.reset(seed=0)
    assert r.observe(obs).shape == (53,) and r.observation_space().shape == (53,)
    lead = []
    while True:  # a policy that always asks for +0.5 m/s
        obs, _, te, tr, info = env.step(r.act(obs, np.array([1.0])))
        lead.append(float(r.distance_error()[0]))
        if te or tr:
            break
    # the keeper's equilibrium is scale / gain = 25 m ahead; the trace's own distance is the
    # reference (the env's distance metric minus the summed reference speed)
    assert 5.0 < max(lead) < 30.0
    dist_ref = env.unwrapped.core.vref[0, 1:env.unwrapped.core.kidx[0] + 1].sum() * 0.02
    assert lead[-1] == pytest.approx(info["episode_metrics"]["distance_km"] * 1000 - dist_ref, abs=1e-6)
    assert r.observe(obs)[-1] == pytest.approx(lead[-1] / 10.0, rel=1e-5)
    with pytest.raises(ValueError, match="distance_gain"):
        Residual(env.unwrapped, 0.5, "demand", distance_gain=0.02)


def test_speed_and_action_residual_is_otd_at_zero_and_does_both():
    import gymnasium as gym
    import numpy as np

    import otd_gym  # noqa: F401
    from agents.residual import ACTION_SCALE, Residual
    from baselines.otd import OTD

    env = gym.make("otd_gym/EVRoute-v0", route="urban", preview=True)
    r = Residual(env.unwrapped, 0.5, "speed+action")
    assert r.action_space.shape == (5,)
    obs, _ = env.reset(seed=0)
    assert r.observe(obs).shape == (69 + 4,) == r.observation_space().shape
    otd = OTD(env.unwrapped)
    for _ in range(300):
        a = r.act(obs, np.zeros(5))
        assert np.array_equal(a, otd.predict(obs)[0]) and env.unwrapped.core.v_offset[0] == 0.0
        obs, *_ = env.step(a)
    corr = np.array([-1.0, 0.4, -0.4, 0.4, -0.4])
    a = r.act(obs, corr)
    assert env.unwrapped.core.v_offset[0] == pytest.approx(-0.5)
    assert np.allclose(a, np.clip(otd.predict(obs)[0] + ACTION_SCALE * corr[1:], -1, 1))


def test_speed_and_yaw_residual_shifts_the_yaw_moment_otd_allocates():
    import gymnasium as gym
    import numpy as np

    import otd_gym  # noqa: F401
    from agents.residual import YAW_SCALE, Residual
    from baselines.otd import OTD
    from otd_gym.envs import spaces as S

    env = gym.make("otd_gym/EVLaneChange-v0", preview=True)
    r = Residual(env.unwrapped, 0.5, "speed+yaw")
    assert r.action_space.shape == (2,)
    obs, _ = env.reset(seed=0)
    otd = OTD(env.unwrapped)
    for _ in range(60):
        obs, *_ = env.step(r.act(obs, np.zeros(2)))
    assert np.array_equal(r.act(obs, np.zeros(2)), otd.predict(obs)[0])
    a = r.act(obs, np.array([0.0, 1.0]))
    shifted = obs.copy()
    j = S.index("yaw_moment_demand")
    shifted[j] += YAW_SCALE / S.OBS_FIELDS[j][1]
    assert np.array_equal(a, otd.predict(shifted)[0])
    # more yaw moment to the left: more torque on the right wheels than OTD gives
    base = otd.predict(obs)[0]
    assert (a[1] + a[3]) - (a[0] + a[2]) > (base[1] + base[3]) - (base[0] + base[2])


def test_residual_reuses_otd_only_for_the_same_observation():
    import gymnasium as gym
    import numpy as np

    import otd_gym  # noqa: F401
    from agents import residual as R
    from agents.residual import Residual
    from baselines.otd import OTD

    env = gym.make("otd_gym/EVLaneChange-v0", mu=0.8)
    r = Residual(env.unwrapped, 0.5, "speed+yaw")
    fresh = OTD(env.unwrapped)
    obs, _ = env.reset(seed=0)
    for _ in range(60):  # into the manoeuvre: the yaw shift changes OTD's input every step
        x = r.observe(obs)
        a_obs = fresh.predict(obs)[0]
        np.testing.assert_array_equal(x[-4:], a_obs)  # observe: OTD's action for obs
        x[-4:] = 9.0  # the caller's copy, not the kept one
        a = r.act(obs, np.array([0.0, 0.7]))
        shifted = obs.copy()
        shifted[R._MYAW] += 0.7 * R.YAW_SCALE / R._MYAW_SCALE
        np.testing.assert_allclose(a, fresh.predict(shifted)[0], rtol=1e-5, atol=1e-7)  # OTD on the shifted obs
        assert np.abs(a - a_obs).max() > 1e-4
        np.testing.assert_array_equal(r.act(obs, np.array([0.0, 0.0])), a_obs)  # the kept one, not 9
        obs, *_ = env.step(a)
