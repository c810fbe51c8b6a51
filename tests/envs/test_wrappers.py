"""Robustness wrappers: domain randomisation, sensor noise, hidden sideslip and mu."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import otd_gym  # noqa: F401  (registers the ids)
from baselines.simple import Even
from otd_gym.envs import spaces as S
from otd_gym.envs.registration import make_lane_change_vec
from otd_gym.physics import vehicle as V
from otd_gym.wrappers import DEFAULT_SENSOR_STD, DomainRandomization, HiddenSideslipAndMu, SensorNoise

LC = "otd_gym/EVLaneChange-v0"
MU_IDX = [S.index(f"mu_{w}") for w in S.WHEELS]


def lane_change(**kw):
    return gym.make(LC, **kw)


# ---- DomainRandomization ----------------------------------------------------------------
def test_domain_draws_reproducible_per_seed():
    env = DomainRandomization(lane_change(), mu_range=(0.3, 1.0), mu_per_wheel_spread=0.1)
    _, i1 = env.reset(seed=7)
    d2 = DomainRandomization(lane_change(), mu_range=(0.3, 1.0), mu_per_wheel_spread=0.1)
    _, i2 = d2.reset(seed=7)
    _, i3 = env.reset(seed=8)
    a, b, c = i1["domain"], i2["domain"], i3["domain"]
    for key in ("mass_kg", "cog_shift_m", "mu_episode"):
        assert a[key] == b[key]
        assert a[key] != c[key]
    np.testing.assert_array_equal(a["mu"], b["mu"])
    assert not np.array_equal(a["mu"], c["mu"])
    # unseeded resets continue the stream deterministically and redraw
    _, n1 = env.reset(seed=7)
    _, n2 = env.reset()
    _, m1 = d2.reset(seed=7)
    _, m2 = d2.reset()
    assert n2["domain"]["mass_kg"] == m2["domain"]["mass_kg"] != n1["domain"]["mass_kg"]


def test_domain_values_written_into_plant_only():
    env = DomainRandomization(lane_change(), mass_range=(1180, 1480), cog_shift_range=(-0.1, 0.1))
    core = env.unwrapped.core
    p0 = core.p.copy()
    refv, dv, gains = core.refv.copy(), core.dv.copy(), core.gains.copy()
    scales = env.unwrapped.obs_scales.copy()
    for seed in range(5):
        _, info = env.reset(seed=seed)
        d = info["domain"]
        assert 1180 <= d["mass_kg"] <= 1480 and -0.1 <= d["cog_shift_m"] <= 0.1
        assert core.p[V.P_M] == d["mass_kg"]
        assert core.p[V.P_IZ] == pytest.approx(p0[V.P_IZ] * d["mass_kg"] / p0[V.P_M])
        assert core.p[V.P_A] == pytest.approx(p0[V.P_A] + d["cog_shift_m"])
        assert core.p[V.P_A] + core.p[V.P_B] == pytest.approx(p0[V.P_A] + p0[V.P_B])
        np.testing.assert_array_equal(d["mu"], np.full(4, 0.55))  # env's own mu kept
        assert d["mu_episode"] is None
    # controller-side knowledge stays nominal
    np.testing.assert_array_equal(core.refv, refv)
    np.testing.assert_array_equal(core.dv, dv)
    np.testing.assert_array_equal(core.gains, gains)
    np.testing.assert_array_equal(env.unwrapped.obs_scales, scales)
    others = [j for j in range(V.N_PARAMS) if j not in (V.P_M, V.P_IZ, V.P_A, V.P_B)]
    np.testing.assert_array_equal(core.p[others], p0[others])


def _speed_gain(mass: float) -> float:
    env = DomainRandomization(lane_change(), mass_range=(mass, mass), cog_shift_range=(0.0, 0.0))
    _, info = env.reset(seed=0)
    u0 = info["speed_mps"]
    for _ in range(100):  # 2 s at 0.02 s
        _, _, term, trunc, info = env.step(np.full(4, 0.3, np.float32))
        assert not (term or trunc)
    return info["speed_mps"] - u0


def test_heavier_car_accelerates_less():
    light, heavy = _speed_gain(1180.0), _speed_gain(1480.0)
    assert light > heavy > 0
    # F = m a at roughly equal tractive force: the gain scales ~ 1/m (drag and rolling aside)
    assert light / heavy == pytest.approx(1480 / 1180, rel=0.1)


def test_mu_draws_appear_in_observation():
    env = DomainRandomization(lane_change(), mu_range=(0.2, 1.1), mu_per_wheel_spread=0.2)
    seen = []
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        mu = info["domain"]["mu"]
        assert np.all((mu >= 0.05) & (mu <= 1.2))
        assert np.all(np.abs(mu / info["domain"]["mu_episode"] - 1) <= 0.2 + 1e-12)
        np.testing.assert_allclose(obs[MU_IDX], mu, rtol=1e-6)
        obs, *_ = env.step(np.zeros(4, np.float32))
        np.testing.assert_allclose(obs[MU_IDX], mu, rtol=1e-6)
        seen.append(mu)
    assert len({tuple(m) for m in seen}) == 6
    # without spread the four wheels share the episode's mu
    env = DomainRandomization(lane_change(), mu_range=(0.2, 1.1))
    obs, info = env.reset(seed=1)
    np.testing.assert_allclose(obs[MU_IDX], info["domain"]["mu_episode"], rtol=1e-6)


def test_domain_rejects_vector_env():
    venv = make_lane_change_vec(num_envs=2)
    with pytest.raises(TypeError, match="vector"):
        DomainRandomization(venv)


@pytest.mark.parametrize("kw, name", [
    ({"mass_range": (1500, 1400)}, "mass_range"),
    ({"mass_range": (100, 1400)}, "mass_range"),
    ({"mass_range": 1300}, "mass_range"),
    ({"mass_range": (float("nan"), 1300)}, "mass_range"),
    ({"cog_shift_range": (-2.0, 0.1)}, "cog_shift_range"),
    ({"cog_shift_range": (0.1, -0.1)}, "cog_shift_range"),
    ({"mu_range": (0.0, 0.8)}, "mu_range"),
    ({"mu_range": (0.5, 1.5)}, "mu_range"),
    ({"mu_range": (0.5, 0.8), "mu_per_wheel_spread": 1.0}, "mu_per_wheel_spread"),
    ({"mu_range": (0.5, 0.8), "mu_per_wheel_spread": -0.1}, "mu_per_wheel_spread"),
    ({"mu_per_wheel_spread": 0.1}, "mu_per_wheel_spread"),
])
def test_domain_bad_arguments(kw, name):
    with pytest.raises(ValueError, match=name) as exc:
        DomainRandomization(lane_change(), **kw)
    assert "allowed" in str(exc.value)


# ---- SensorNoise --------------------------------------------------------------------------
def test_sensor_noise_mean_and_fields():
    env = SensorNoise(lane_change())
    clean, _ = env.unwrapped.reset(seed=0)
    env.reset(seed=0)
    n = 4000
    noisy = np.array([env.observation(clean) for _ in range(n)], dtype=float)
    named = [S.index(k) for k in DEFAULT_SENSOR_STD]
    others = [j for j in range(len(S.OBS_FIELDS)) if j not in named]
    np.testing.assert_array_equal(noisy[:, others], np.broadcast_to(clean[others], (n, len(others))))
    scales = env.unwrapped.obs_scales
    sigma = np.array([DEFAULT_SENSOR_STD[k] for k in DEFAULT_SENSOR_STD]) / scales[named]
    mean_err = noisy[:, named].mean(axis=0) - clean[named]
    assert np.all(np.abs(mean_err) < 4.5 * sigma / np.sqrt(n))
    np.testing.assert_allclose(noisy[:, named].std(axis=0), sigma, rtol=0.06)


def test_sensor_noise_in_rollout_only_named_fields_and_reproducible():
    std = {"yaw_rate": 0.01, "speed": 0.1}
    env = SensorNoise(lane_change(), std=std)
    base = env.unwrapped
    obs, _ = env.reset(seed=3)
    named = [S.index(k) for k in std]
    others = [j for j in range(len(S.OBS_FIELDS)) if j not in named]
    rows = [obs]
    for _ in range(20):
        obs, *_ = env.step(np.full(4, 0.1, np.float32))
        true = base.core.obs[0]
        np.testing.assert_array_equal(obs[others], true[others])
        assert np.all(obs[named] != true[named])
        assert obs in env.observation_space
        rows.append(obs)
    env2 = SensorNoise(lane_change(), std=std)
    again = [env2.reset(seed=3)[0]] + [env2.step(np.full(4, 0.1, np.float32))[0] for _ in range(20)]
    np.testing.assert_array_equal(np.array(rows), np.array(again))
    other_seed = env2.reset(seed=4)[0]
    assert not np.array_equal(other_seed, rows[0])


def test_sensor_noise_clips_to_box():
    env = SensorNoise(lane_change(), std={"speed": 1000.0})
    env.reset(seed=0)
    for _ in range(20):
        obs = env.step(np.zeros(4, np.float32))[0]
        assert obs in env.observation_space


@pytest.mark.parametrize("std, name", [
    ({"speeed": 0.1}, "speeed"),
    ({"speed": -0.1}, "speed"),
    ({"speed": float("inf")}, "speed"),
    ({"speed": "0.1"}, "speed"),
    (0.1, "std"),
])
def test_sensor_noise_bad_arguments(std, name):
    with pytest.raises(ValueError, match=name) as exc:
        SensorNoise(lane_change(), std=std)
    assert "allowed" in str(exc.value)


def test_sensor_noise_unknown_name_lists_allowed():
    with pytest.raises(ValueError, match="yaw_rate.*sideslip"):
        SensorNoise(lane_change(), std={"bogus": 0.1})


# ---- HiddenSideslipAndMu --------------------------------------------------------------------
def test_hidden_sideslip_and_mu_during_lane_change():
    env = HiddenSideslipAndMu(lane_change(mu=0.8), mu_nominal=0.8)
    agent = Even(env)
    obs, info = env.reset(seed=0)
    ib = S.index("sideslip")
    scale = env.unwrapped.obs_scales[ib]
    est, true = [], []
    while True:
        np.testing.assert_allclose(obs[MU_IDX], 0.8, rtol=1e-6)
        est.append(obs[ib] * scale)
        true.append(info["sideslip"])
        obs, _, term, trunc, info = env.step(agent.predict(obs)[0])
        assert not term
        if trunc:
            break
    est, true = np.array(est), np.array(true)
    assert np.abs(true).max() > 0.01  # the manoeuvre does slip the car
    assert not np.allclose(est, true, atol=1e-4)  # an estimate, not the truth
    assert np.abs(est - true).max() < 0.02


def test_hidden_mu_on_other_roads():
    env = HiddenSideslipAndMu(lane_change(mu=0.3), mu_nominal=0.7)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[MU_IDX], 0.7, rtol=1e-6)
    np.testing.assert_allclose(env.unwrapped.core.obs[0][MU_IDX], 0.3, rtol=1e-6)
    # with domain randomisation inside, the drawn road stays hidden
    env = HiddenSideslipAndMu(DomainRandomization(lane_change(), mu_range=(0.2, 1.0)), mu_nominal=0.8)
    obs, info = env.reset(seed=2)
    np.testing.assert_allclose(obs[MU_IDX], 0.8, rtol=1e-6)
    assert "domain" in info


@pytest.mark.parametrize("kw, name", [
    ({"mu_nominal": 0.0}, "mu_nominal"),
    ({"mu_nominal": 1.3}, "mu_nominal"),
    ({"mu_nominal": True}, "mu_nominal"),
    ({"tau": 0.0}, "tau"),
])
def test_hidden_bad_arguments(kw, name):
    with pytest.raises(ValueError, match=name) as exc:
        HiddenSideslipAndMu(lane_change(), **kw)
    assert "allowed" in str(exc.value)


# ---- all wrappers --------------------------------------------------------------------------
WRAPPERS = {
    "domain": lambda e: DomainRandomization(e, mu_range=(0.3, 1.0), mu_per_wheel_spread=0.1),
    "noise": lambda e: SensorNoise(e),
    "hidden": lambda e: HiddenSideslipAndMu(e),
    "stack": lambda e: HiddenSideslipAndMu(SensorNoise(DomainRandomization(e, mu_range=(0.3, 1.0)))),
}


@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")  # expected: it is wrapped
@pytest.mark.parametrize("which", list(WRAPPERS))
def test_check_env_on_wrapped(which):
    wrapped = WRAPPERS[which](lane_change())
    check_env(wrapped, skip_render_check=True)


@pytest.mark.parametrize("which", ["noise", "hidden"])
def test_vector_env_rejected(which):
    with pytest.raises(TypeError, match="vector"):
        WRAPPERS[which](make_lane_change_vec(num_envs=2))


def test_observed_loads_carry_the_randomised_weight():
    """The load scale is the nominal m g / 4, so a heavier plant shows heavier loads."""
    from otd_gym.wrappers import DomainRandomization

    env = DomainRandomization(gym.make("otd_gym/EVLaneChange-v0"), mass_range=(1480.0, 1480.0))
    obs, _ = env.reset(seed=0)
    o = S.decode(obs, env.unwrapped.obs_scales)
    total = sum(float(o[f"load_{w}"]) for w in S.WHEELS)
    assert total == pytest.approx(1480.0 * 9.81, rel=1e-5)


def test_motor_fault_zeroes_the_motor_and_otd_redistributes():
    from baselines.otd import OTD
    from otd_gym.wrappers import MotorFault

    res = {}
    for name in ("otd", "even"):
        env = MotorFault(gym.make("otd_gym/EVLaneChange-v0", mu=0.8), wheel="fl", at_s=1.0)
        agent = OTD(env) if name == "otd" else Even(env)
        obs, info = env.reset(seed=0)
        assert info["motor_fault"] is False
        while True:
            obs, r, te, tr, info = env.step(agent.predict(obs)[0])
            if info["motor_fault"] and info["time_s"] > 1.05:
                assert info["motor_torque_Nm"][0] == 0.0 and info["motor_torque_max_Nm"][0] == 0.0
                assert obs[S.index("motor_torque_max_fl")] == 0.0
            if te or tr:
                break
        res[name] = info["episode_metrics"]
    # OTD keeps tracking the yaw rate on three motors (it gives the yaw moment priority over
    # the drive torque when both cannot be met, so it may fall behind the speed trace)
    assert res["otd"]["yaw_rate_rmse"] < 0.5 * res["even"]["yaw_rate_rmse"]
    assert res["otd"]["speed_rmse_kmh"] < 2.0
    with pytest.raises(ValueError, match="wheel"):
        MotorFault(gym.make("otd_gym/EVLaneChange-v0"), wheel="front")
    with pytest.raises(ValueError, match="remaining"):
        MotorFault(gym.make("otd_gym/EVLaneChange-v0"), remaining=1.5)
