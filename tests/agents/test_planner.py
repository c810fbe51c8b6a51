"""The eco speed planner distilled from the dp oracle, and the residual and agents on top of it."""

from __future__ import annotations

import numpy as np
import pytest


def _planner(width: int = 8, seed: int = 0):
    from agents.planner import FEATURES, Planner

    rng = np.random.default_rng(seed)
    n = len(FEATURES)
    w = [rng.normal(0, 0.5, (width, n)), rng.normal(0, 0.1, width), rng.normal(0, 0.5, (1, width)), np.zeros(1)]
    return Planner(w, rng.normal(0, 0.1, n), np.ones(n))


def test_planner_reads_the_look_ahead_of_the_trace_only():
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.planner import FEATURE_INDEX
    from otd_gym.envs import layout as L

    names = [L.OBS_FIELDS_PREVIEW[j][0] for j in FEATURE_INDEX]
    assert all(n.startswith(("speed_ref", "band_")) for n in names) and len(set(names)) == 13
    p = _planner()
    env = gym.make("otd_gym/EVCycle-v0", preview=True, cycle="nedc", window_s=30.0)
    obs, _ = env.reset(seed=0)
    other = obs.copy()
    other[[j for j in range(obs.size) if j not in set(FEATURE_INDEX)]] = 0.7  # the car's state changed
    assert p.offset(obs) == p.offset(other)
    with pytest.raises(ValueError, match="preview=True"):
        p.offset(obs[:L.N_OBS])


def test_guard_keeps_the_target_inside_the_band_the_look_ahead_shows():
    from agents.planner import GUARD_MARGIN_KMH, Planner
    from otd_gym.envs import layout as L

    def at(u: float) -> np.ndarray:
        obs = np.zeros(L.N_OBS_PREVIEW, np.float32)
        for name, v in (("speed", u), ("speed_ref", 10.0), ("speed_ref_0.5s", 10.5), ("speed_ref_1s", 11.0)):
            obs[L.obs_index(name)] = v / float(L.OBS_FIELDS_PREVIEW[L.obs_index(name)][1])
        return obs

    w = (2.0 - GUARD_MARGIN_KMH) / 3.6
    shifts = np.array([-5.0, -w + 0.01, 0.0, 1.0 + w - 0.01, 5.0])
    g = Planner.guard(np.tile(at(10.2), (5, 1)), shifts)  # the car inside the guarded range
    assert g[0] == pytest.approx(-w) and g[-1] == pytest.approx(1.0 + w)
    assert np.allclose(g[1:4], shifts[1:4])  # inside: unchanged
    # the band (+-2 km/h around the trace within +-1 s) holds every guarded target
    assert np.all(10.0 + g >= 10.0 - 2 / 3.6) and np.all(10.0 + g <= 11.0 + 2 / 3.6)
    # a car past the range's top by 0.1 m/s: both limits move 0.1 m/s down (and up below it)
    above = Planner.guard(np.tile(at(11.0 + w + 0.1), (5, 1)), shifts)
    assert above[0] == pytest.approx(-w - 0.1) and above[-1] == pytest.approx(1.0 + w - 0.1)
    below = Planner.guard(np.tile(at(10.0 - w - 0.1), (5, 1)), shifts)
    assert below[0] == pytest.approx(-w + 0.1) and below[-1] == pytest.approx(1.0 + w + 0.1)


def test_planner_file_round_trip(tmp_path):
    from agents.planner import Planner

    p = _planner()
    p.meta = {"command": "test"}
    p.save(tmp_path)
    q = Planner.load(tmp_path)
    x = np.random.default_rng(1).normal(0, 1, (7, 69)).astype(np.float32)
    assert np.array_equal(p.offset(x), q.offset(x)) and q.meta == {"command": "test"}
    with pytest.raises(FileNotFoundError, match="python -m agents.planner"):
        Planner.load(tmp_path / "none")


def test_fit_recovers_a_function_of_the_features():
    from agents.planner import FEATURES, fit

    rng = np.random.default_rng(0)
    x = rng.normal(10.0, 3.0, (20000, len(FEATURES))).astype(np.float32)
    y = (0.3 * np.tanh((x[:, 4] - x[:, 0]) / 3.0)).astype(np.float32)
    planner, stats = fit(x, y, epochs=40)
    assert stats["val_rmse_mps"] < 0.1 * float(np.std(y))


def test_collect_labels_are_the_dp_profile_minus_the_trace():
    from agents.planner import collect

    x, y, coast, skipped = collect("nedc", range(1))
    assert skipped == 0 and x.shape == (6000, 13) and y.shape == (6000,) and coast.shape == (6000,)
    # the dp coasts on part of a 120 s NEDC window (23 % of window 0), only where the trace moves
    assert 0.05 < coast.mean() < 0.6 and not coast[x[:, 0] == 0.0].any()
    # the profile stays inside the band shrunk by the dp's margin: |offset| within the band's
    # reach (2 km/h plus the trace's change over 1 s, at most a few m/s on NEDC)
    assert np.abs(y).max() < 2.0 and np.abs(y).mean() > 0.05


def test_planner_agent_drives_the_guarded_planner_profile_with_otds_allocation():
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.planner import AGENT_DISTANCE_GAIN, Planner
    from agents.residual import PlannerAgent
    from baselines.otd import OTD

    env = gym.make("otd_gym/EVCycle-v0", preview=True, cycle="nedc", window_s=60.0)
    try:
        agent = PlannerAgent(env.unwrapped)
    except FileNotFoundError as exc:
        pytest.fail(f"the committed planner is missing: {exc}")
    r = agent._res
    assert r.action_space.shape == (0,) and r.observation_space().shape == (69 + 4 + 1,)
    otd = OTD(env.unwrapped)
    obs, _ = env.reset(seed=0)
    for _ in range(400):
        e = float(r.distance_error()[0])
        a = agent.predict(obs)[0]
        assert np.array_equal(a, otd.predict(obs)[0])  # no coast head: OTD's allocation
        want = Planner.guard(obs, r.planner.offset(obs) - AGENT_DISTANCE_GAIN * e)
        assert env.unwrapped.core.v_offset[0] == pytest.approx(float(want))
        x = r.observe(obs)
        assert x[-1] == pytest.approx(float(r.planner.offset(obs)))
        obs, *_ = env.step(a)
    with pytest.raises(ValueError, match="preview=True"):
        PlannerAgent(gym.make("otd_gym/EVCycle-v0").unwrapped)


def test_planner_agent_is_registered_and_needs_the_look_ahead():
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from otd_gym.agent_registry import make_agent

    env = gym.make("otd_gym/EVCycle-v0", preview=True, cycle="nedc", window_s=20.0)
    obs, _ = env.reset(seed=0)
    agent = make_agent("planner", env)
    a, state = agent.predict(obs)
    assert a.shape == (4,) and a.dtype == np.float32 and state is None and env.action_space.contains(a)
    with pytest.raises(ValueError, match="preview=True"):
        make_agent("planner", gym.make("otd_gym/EVCycle-v0", window_s=20.0))


def test_distance_keeper_takes_the_runs_gain_and_the_agent_its_own():
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.planner import AGENT_DISTANCE_GAIN, COAST_DIR, Planner
    from agents.residual import PlannerAgent, Residual

    env = gym.make("otd_gym/EVCycle-v0", preview=True, cycle="nedc", window_s=120.0)
    planner = Planner.load(COAST_DIR)
    strong = Residual(env.unwrapped, 0.5, "plan+yaw-grip", distance_gain=0.02, planner=planner)
    weak = Residual(env.unwrapped, 0.5, "plan+yaw-grip", distance_gain=0.005, planner=planner)
    assert strong.plan_gain == 0.02 and weak.plan_gain == 0.005
    assert weak.observation_space().shape == strong.observation_space().shape  # no extra entry
    agent = PlannerAgent(env.unwrapped)
    obs, _ = env.reset(seed=0)
    for _ in range(3500):  # into the 32 km/h cruise of NEDC, the car off the trace's distance
        obs, *_ = env.step(agent.predict(obs)[0])
    e = float(strong.distance_error()[0])
    assert abs(e) > 0.05
    wants = [float(Planner.guard(obs, planner.offset(obs) - g * e)) for g in (0.02, 0.005)]
    assert wants[0] != pytest.approx(wants[1])  # the two gains ask for different targets here
    for r, g in ((strong, 0.02), (weak, 0.005)):
        r.act(obs, np.zeros(2))
        want = Planner.guard(obs, planner.offset(obs) - g * e)  # inside the corridor: the proportional pull
        assert env.unwrapped.core.v_offset[0] == pytest.approx(float(want))
    assert agent._res.plan_gain == AGENT_DISTANCE_GAIN
    assert PlannerAgent(env.unwrapped, distance_gain=0.005)._res.plan_gain == 0.005
    assert PlannerAgent(env.unwrapped, distance_gain=0.0)._res.plan_gain == 0.0  # no keeper
    with pytest.raises(ValueError, match="distance_gain"):
        PlannerAgent(env.unwrapped, distance_gain=-0.01)


def test_planner_refuses_another_input_width():
    from agents.planner import Planner

    with pytest.raises(ValueError, match="input width 14; allowed: 13"):
        Planner([np.zeros((4, 14)), np.zeros(4), np.zeros((1, 4)), np.zeros(1)], np.zeros(14), np.ones(14))

def _coast_planner(verdict: float = 1.0):
    """A planner whose coast head says ``verdict`` (> 0: coast) everywhere."""
    from agents.planner import FEATURES, Planner

    p = _planner()
    n = len(FEATURES)
    return Planner(p.weights, p.mean, p.std, coast_weights=[np.zeros((3, n)), np.zeros(3), np.zeros((1, 3)),
                                                            np.array([verdict])])


def test_coast_guard_lets_the_car_coast_only_inside_the_band_on_a_straight_moving_road():
    from agents.planner import COAST_MARGIN, COAST_YAW_RATE, GUARD_MARGIN_KMH
    from otd_gym.envs import layout as L

    def at(u: float, ref: float = 10.0, r_ref: float = 0.0, r: float = 0.0) -> np.ndarray:
        obs = np.zeros(L.N_OBS_PREVIEW, np.float32)
        for name, v in (("speed", u), ("speed_ref", ref), ("speed_ref_0.5s", ref), ("speed_ref_1s", ref),
                        ("yaw_rate_ref", r_ref), ("yaw_rate", r)):
            obs[L.obs_index(name)] = v / float(L.OBS_FIELDS_PREVIEW[L.obs_index(name)][1])
        return obs

    w = (2.0 - GUARD_MARGIN_KMH) / 3.6
    p = _coast_planner()
    assert p.has_coast and not _planner().has_coast
    assert bool(p.coast(at(10.0))) and bool(p.coast(at(10.0 - w + COAST_MARGIN + 0.01)))
    assert not p.coast(at(10.0 - w + COAST_MARGIN - 0.01))  # too close to the band's foot
    assert not p.coast(at(10.0 + w + 0.01))  # above the guarded band: the driver pulls back
    assert not p.coast(at(0.0, ref=0.0))  # a standstill: the driver holds the car
    assert not p.coast(at(10.0, r_ref=2 * COAST_YAW_RATE, r=2 * COAST_YAW_RATE))  # a curve
    assert not p.coast(at(10.0, r=2 * COAST_YAW_RATE))  # a yaw-rate error to correct
    assert not _coast_planner(-1.0).coast(at(10.0)) and not _planner().coast(at(10.0))
    batch = np.stack([at(10.0), at(0.0, ref=0.0)])
    assert p.coast(batch).tolist() == [True, False]


def test_coast_head_round_trips_and_the_coast_idles_the_motors(tmp_path):
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.planner import Planner
    from agents.residual import CoastPlannerAgent, Residual, planner_spec, preset
    from otd_gym.envs import layout as L

    p = _coast_planner()
    p.save(tmp_path)
    q = Planner.load(tmp_path)
    x = np.random.default_rng(2).normal(0, 1, (5, 69)).astype(np.float32)
    assert q.has_coast and np.array_equal(q.coasting(x), p.coasting(x)) and np.array_equal(q.offset(x), p.offset(x))
    env = gym.make("otd_gym/EVCycle-v0", preview=True, cycle="nedc", window_s=60.0)
    coast = Residual(env.unwrapped, spec=planner_spec(), planner=p)
    plain = Residual(env.unwrapped, spec=planner_spec(), planner=_planner())
    obs, _ = env.reset(seed=0)
    seen = set()
    for _ in range(1500):
        a = coast.act(obs, np.zeros(0))
        said = bool(p.coast(obs))
        seen.add(said)
        if said:  # all motors idle, and the driver's target is the car's own speed (no wind-up)
            assert np.array_equal(a, np.zeros(4, np.float32))
            u, ref = (float(obs[L.obs_index(n)]) * float(L.OBS_FIELDS_PREVIEW[L.obs_index(n)][1])
                      for n in ("speed", "speed_ref"))
            assert env.unwrapped.core.v_offset[0] == pytest.approx(u - ref, abs=1e-5)
        else:
            assert np.array_equal(a, plain.act(obs, np.zeros(0)))  # OTD's allocation, as without the head
        obs, *_ = env.step(a)
    assert seen == {True, False}
    with pytest.raises(ValueError, match="no coast head"):
        Residual(env.unwrapped, spec=preset("plan+yaw-grip", 0.5, distance_gain=0.005), planner=_planner())
    _planner().save(tmp_path / "plain")
    with pytest.raises(ValueError, match="no coast head"):
        CoastPlannerAgent(env.unwrapped, path=tmp_path / "plain")


def test_the_committed_coast_planner_is_the_planner_with_a_head():
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.planner import COAST_DIR, Planner
    from agents.residual import CoastPlannerAgent, PlannerAgent
    from otd_gym.agent_registry import make_agent

    plain, coast = Planner.load(), Planner.load(COAST_DIR)
    assert coast.has_coast and not plain.has_coast
    assert all(np.array_equal(a, b) for a, b in zip(plain.weights, coast.weights))
    env = gym.make("otd_gym/EVCycle-v0", preview=True, cycle="nedc", window_s=20.0)
    env.reset(seed=0)
    assert isinstance(make_agent("planner-coast", env), CoastPlannerAgent)
    assert type(make_agent("planner", env)) is PlannerAgent


def test_corridor_holds_a_lagging_car_nearer_the_trace_and_shows_it_the_distance():
    import dataclasses

    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.planner import COAST_DIR, Planner
    from agents.residual import Residual, preset

    p = Planner.load(COAST_DIR)
    grip = preset("plan+yaw-grip", 0.5, distance_gain=0.005)
    c = grip.keeper.corridor
    envs = [gym.make("otd_gym/EVCycle-v0", preview=True, cycle="nedc", window_s=120.0) for _ in range(2)]
    free, corridor = (Residual(e.unwrapped, spec=s, planner=p) for e, s in zip(
        envs, (dataclasses.replace(grip, keeper=dataclasses.replace(grip.keeper, corridor=None)), grip)))
    obs = [e.reset(seed=0)[0] for e in envs]
    inside, done = True, False
    while not done:
        x = corridor.observe(obs[1])
        assert x.shape == (free.observe(obs[0]).size,) == (69 + 4 + 2,)
        assert x[-1] == pytest.approx(corridor.distance_error()[0] / 10.0, abs=1e-5)
        d, d_ref = corridor._distances()
        inside = inside and abs(d[0] - d_ref[0]) <= c.frac * d_ref[0] + c.m
        slow = np.array([-1.0, -1.0])  # a policy that wants the slowest speed the guard allows
        a = [free.act(obs[0], slow), corridor.act(obs[1], slow)]
        if inside:  # the same car, the same action: the corridor pulls only outside it
            assert np.array_equal(a[0], a[1])
        out = [e.step(ai) for e, ai in zip(envs, a)]
        obs = [o[0] for o in out]
        done = out[0][2] or out[0][3]
    assert not inside  # the slow policy left the corridor
    e_free, e_corr = free.distance_error()[0], corridor.distance_error()[0]
    assert e_free < e_corr < 0 and e_corr - e_free > 1.0  # [m]: the corridor's pull made up part of the lag
    assert out[1][4]["episode_metrics"]["trace_valid"]


def test_yaw_gain_corrects_the_yaw_rate_error_and_the_turn_hold_holds_the_target():
    import dataclasses

    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.planner import COAST_DIR, Planner
    from agents.residual import Residual, preset

    p = Planner.load(COAST_DIR)
    grip = preset("plan+yaw-grip", 0.5, distance_gain=0.005)
    nofloor = dataclasses.replace(grip, grip_floor=None)
    # lane change mu 0.55: the full gain tracks the desired yaw rate closer than none
    rmse = {}
    for a1 in (-1.0, 1.0):
        env = gym.make("otd_gym/EVLaneChange-v0", preview=True)
        res = Residual(env.unwrapped, spec=nofloor, planner=p)
        obs, _ = env.reset(seed=0)
        done, turns = False, 0
        while not done:
            before = res.core.v_offset.copy()
            u = np.array([np.sign(np.sin(0.3 * turns)), a1])  # a policy's speed output that jumps
            a = res.act(obs, u)
            if nofloor.turn_hold.turning(obs):  # in a turn: the target is held
                turns += 1
                assert np.array_equal(res.core.v_offset, np.asarray(p.guard(obs, before)).reshape(-1))
            obs, _, term, trunc, info = env.step(a)
            done = term or trunc
        assert turns > 50 and info["episode_metrics"]["trace_valid"]
        rmse[a1] = info["episode_metrics"]["yaw_rate_rmse"]
    assert rmse[1.0] < 0.6 * rmse[-1.0]


def test_grip_floor_keeps_the_trace_speed_near_the_friction_limit_and_sideslips_less():
    import dataclasses

    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.planner import COAST_DIR, Planner
    from agents.residual import Residual, near_grip_limit, preset

    p = Planner.load(COAST_DIR)
    grip = preset("plan+yaw-grip", 0.5, distance_gain=0.005)
    peak, near = {}, 0
    for spec in (dataclasses.replace(grip, name="nofloor", grip_floor=None), grip):
        env = gym.make("otd_gym/EVLaneChange-v0", preview=True, mu=0.55)
        res = Residual(env.unwrapped, spec=spec, planner=p)
        obs, _ = env.reset(seed=0)
        done = False
        while not done:
            a = res.act(obs, np.array([-1.0, 1.0]))  # a policy that always wants the slowest speed
            if spec.grip_floor is not None and near_grip_limit(obs):
                near += 1
                assert res.core.v_offset[0] >= 0.0  # not below the trace's speed
            obs, _, term, trunc, info = env.step(a)
            done = term or trunc
        assert not term and info["episode_metrics"]["trace_valid"]
        peak[spec.name] = info["episode_metrics"]["max_abs_sideslip_rad"]
    assert near > 20
    # slowing in the turn is what raised the sideslip: without it the peak is lower
    assert peak["plan+yaw-grip"] < 0.9 * peak["nofloor"]
