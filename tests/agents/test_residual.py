"""The residual on OTD: each part of a policy's spec (its rule), the presets of the committed
recipes, the composition's order, OTD batched over the cars, and the kinetic-energy shaping."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from otd_gym.envs import layout as L


def _obs(n: int = 1, **fields: float) -> np.ndarray:
    """Look-ahead observations ``(n, 69)``, zero but for ``fields`` given in SI units."""
    obs = np.zeros((n, L.N_OBS_PREVIEW), np.float32)
    for name, v in fields.items():
        j = L.obs_index(name)
        obs[:, j] = np.asarray(v, float) / float(L.OBS_FIELDS_PREVIEW[j][1])
    return obs


# -- the parts, one rule each ------------------------------------------------------------------
def test_target_shift_output_is_scale_metres_per_second_at_full_output_and_clipped_beyond():
    from agents.residual import TargetShift

    np.testing.assert_array_equal(TargetShift(0.5)(np.array([-3.0, -1.0, 0.0, 0.4, 1.0, 7.0])),
                                  [-0.5, -0.5, 0.0, 0.2, 0.5, 0.5])


def test_trace_target_limits_the_shift_to_the_outputs_range():
    from agents.residual import TraceTarget

    shift = np.array([-0.9, -0.5, 0.1, 0.5, 2.0])
    np.testing.assert_array_equal(TraceTarget(0.5).limit_shift(_obs(5), shift), [-0.5, -0.5, 0.1, 0.5, 0.5])


def test_planner_target_limits_the_shift_to_the_guard_and_demands_a_coast_head():
    from agents.planner import COAST_DIR, DEFAULT_DIR, GUARD_MARGIN_KMH, Planner
    from agents.residual import PlannerTarget

    obs = _obs(3, speed=10.0, speed_ref=10.0, **{"speed_ref_0.5s": 10.5, "speed_ref_1s": 11.0})
    shift = np.array([-5.0, 0.3, 5.0])
    w = (2.0 - GUARD_MARGIN_KMH) / 3.6
    got = PlannerTarget().limit_shift(obs, shift)
    np.testing.assert_array_equal(got, Planner.guard(obs, shift))
    assert got == pytest.approx([-w, 0.3, 1.0 + w])  # the band of the look-ahead: 10 .. 11 m/s, +-w
    assert PlannerTarget(str(COAST_DIR), coast=True).load().has_coast
    with pytest.raises(ValueError, match="no coast head"):
        PlannerTarget(str(DEFAULT_DIR), coast=True).load()
    assert not PlannerTarget(str(DEFAULT_DIR), coast=False).load().has_coast


def test_yaw_gain_raises_the_yaw_moment_demand_by_its_moment_at_full_output_and_error():
    from agents import residual as R

    g = R.YawGain()
    err = np.array([0.0, 0.5 * R.YAW_ERROR_GATE, R.YAW_ERROR_GATE, 3 * R.YAW_ERROR_GATE, -3 * R.YAW_ERROR_GATE])
    obs = _obs(5, yaw_rate_ref=0.1, yaw_rate=0.1 - err, yaw_moment_demand=200.0)
    for a, k in ((-1.0, 0.0), (0.0, 0.5), (1.0, 1.0), (5.0, 1.0)):
        shifted = g.shifted(obs, np.full(5, a))
        added = (shifted[:, R._MYAW] - obs[:, R._MYAW]) * R._MYAW_SCALE  # [N m]
        # moment x gain x clip(error / gate): the sign of r_ref - r, saturating at the gate
        assert added == pytest.approx(k * R.YAW_GAIN_MOMENT * np.array([0.0, 0.5, 1.0, 1.0, -1.0]), abs=0.5)
        np.testing.assert_array_equal(np.delete(shifted, R._MYAW, axis=1), np.delete(obs, R._MYAW, axis=1))
    np.testing.assert_array_equal(g.shifted(obs, np.full(5, -1.0)), obs)  # a = -1: OTD's own demand


def test_corridor_pulls_only_outside_and_by_its_gain_per_metre_of_excess():
    from agents.residual import CORRIDOR_GAIN, CORRIDOR_M, Corridor

    c = Corridor(0.004, CORRIDOR_M, CORRIDOR_GAIN)
    d_ref = np.full(5, 10000.0)
    edge = 0.004 * 10000.0 + CORRIDOR_M  # 42 m
    e = np.array([0.0, edge - 1.0, -edge, edge + 10.0, -edge - 4.0])
    assert c.pull(e, d_ref) == pytest.approx([0.0, 0.0, 0.0, CORRIDOR_GAIN * 10.0, -CORRIDOR_GAIN * 4.0])
    assert Corridor(0.003).pull(np.array([-edge]), d_ref[:1])[0] == pytest.approx(-CORRIDOR_GAIN * 10.0)


def test_distance_keeper_pulls_in_proportion_to_the_error_plus_its_corridor():
    from agents.residual import Corridor, DistanceKeeper

    e, d_ref = np.array([-50.0, -3.0, 0.0, 3.0]), np.full(4, 1000.0)
    assert DistanceKeeper(0.02).pull(e, d_ref) == pytest.approx(0.02 * e)
    c = Corridor()
    np.testing.assert_array_equal(DistanceKeeper(0.005, c).pull(e, d_ref), 0.005 * e + c.pull(e, d_ref))
    assert DistanceKeeper(0.005, c).pull(e, d_ref)[0] < 0.005 * e[0]  # -50 m is outside 0.4 % + 2 m


def test_decision_hold_decides_every_k_steps():
    from agents.residual import DecisionHold

    assert np.flatnonzero(DecisionHold(5).decides(np.arange(12))).tolist() == [0, 5, 10]
    assert DecisionHold(1).decides(np.arange(4)).all()


def test_turn_hold_is_on_from_its_desired_yaw_rate():
    from agents.residual import TURN_YAW_RATE, TurnHold

    obs = _obs(4, yaw_rate_ref=np.array([0.0, 0.9, 1.1, -1.1]) * TURN_YAW_RATE)
    assert TurnHold().turning(obs).tolist() == [False, False, True, True]


def test_grip_floor_is_on_from_its_share_of_the_friction_limit_and_floors_at_the_trace():
    from agents.residual import GRIP_FRAC, GripFloor
    from otd_gym.params import G

    mu = np.array([0.55, 0.55, 0.8, 0.8])
    u, r_ref = 20.0, GRIP_FRAC * G * 0.55 / 20.0  # |u r_ref| = GRIP_FRAC g 0.55
    obs = _obs(4, speed=u, yaw_rate_ref=np.array([0.95, 1.05, 1.05, -1.5]) * r_ref,
               **{f"mu_{w}": mu for w in ("fl", "fr", "rl", "rr")})
    obs[1, L.obs_index("mu_rr")] = obs[2, L.obs_index("mu_rr")]  # the lowest wheel decides
    assert GripFloor().near(obs).tolist() == [False, True, False, True]
    np.testing.assert_array_equal(GripFloor.floor(np.array([-0.3, 0.0, 0.2])), [0.0, 0.0, 0.2])


# -- the spec and its presets ------------------------------------------------------------------
def test_presets_are_the_committed_recipes_and_their_parts():
    from agents import residual as R
    from agents.planner import COAST_DIR
    from agents.run_config import RESIDUAL_MODES, RESIDUAL_PARTS

    assert R.MODES == RESIDUAL_MODES == ("speed", "plan+yaw-grip")
    assert R.PARTS == RESIDUAL_PARTS  # the command line's list is the residual's
    speed = R.preset("speed", 0.5, hold=10, distance_gain=0.02)
    assert speed == R.PolicySpec("speed", R.TraceTarget(0.5), (R.TargetShift(0.5),), R.DistanceKeeper(0.02),
                                 R.DecisionHold(10))
    assert (speed.action_size, speed.extra_obs) == (1, 1)
    assert R.preset("speed", 0.5, hold=10).keeper is None and R.preset("speed", 0.5).extra_obs == 0
    grip = R.preset("plan+yaw-grip", 0.5, distance_gain=0.005)
    assert grip == R.PolicySpec("plan+yaw-grip", R.PlannerTarget(str(COAST_DIR), True),
                                (R.TargetShift(0.5), R.YawGain(4000.0, 0.02)),
                                R.DistanceKeeper(0.005, R.Corridor(0.004, 2.0, 0.05)), R.DecisionHold(1),
                                R.TurnHold(0.05), R.GripFloor(0.3))
    assert (grip.action_size, grip.extra_obs) == (2, 2)
    with pytest.raises(ValueError, match="distance_gain = 0 for mode 'plan\\+yaw-grip'; allowed: \\(0, 1\\]"):
        R.preset("plan+yaw-grip", 0.5)  # its keeper has no gain of its own to fall back on
    assert R.preset("plan+yaw-grip", 0.5, without_parts=["keeper"]).keeper is None
    assert R.preset("speed", 0.5, distance_gain=0.02).extra_obs == 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        grip.keeper = None
    hash(grip)  # frozen: a value
    with pytest.raises(ValueError, match="allowed: speed, plan\\+yaw-grip.*docs/experiments.md"):
        R.preset("plan+yaw-gain", 0.5)
    for kw, word in (({"scale": 0.0}, "scale"), ({"hold": 0, "mode": "plan+yaw-grip"}, "hold"),
                     ({"distance_gain": 2.0}, "distance_gain")):
        with pytest.raises(ValueError, match=word):
            R.preset(**{"mode": "speed", "scale": 0.5, **kw})
    with pytest.raises(ValueError, match="outputs"):
        R.PolicySpec("x", R.TraceTarget(0.5), (R.YawGain(),))
    with pytest.raises(ValueError, match="outputs"):
        R.PolicySpec("x", R.TraceTarget(0.5), ())
    with pytest.raises(ValueError, match="hold"):  # nothing learned, nothing to hold
        dataclasses.replace(R.planner_spec(), hold=R.DecisionHold(3))


def test_the_planner_agents_are_the_planner_target_with_no_output():
    from agents import residual as R
    from agents.planner import AGENT_DISTANCE_GAIN, DEFAULT_DIR

    s = R.planner_spec()
    assert s == R.PolicySpec("planner", R.PlannerTarget(str(DEFAULT_DIR), False), (),
                             R.DistanceKeeper(AGENT_DISTANCE_GAIN, observed=False))
    assert s.action_size == 0 and s.extra_obs == 1  # the planner's offset, no distance entry
    with pytest.raises(ValueError, match="distance_gain"):
        R.planner_spec(distance_gain=-0.01)


def test_grip_preset_applies_its_parts_in_the_documented_order():
    """Steps 1-7 and 9 of agents.residual, spelled out from the parts, on the mu 0.55 lane change
    (turns, the friction limit) with a policy whose outputs jump."""
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.planner import speed_excess
    from agents.residual import Residual, preset

    env = gym.make("otd_gym/EVLaneChange-v0", preview=True, mu=0.55)
    res = Residual(env.unwrapped, spec=preset("plan+yaw-grip", 0.5, distance_gain=0.005))
    s, p = res.spec, res.planner
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(1)
    seen = set()
    done = False
    while not done:
        a = rng.uniform(-1, 1, 2)
        last = res.core.v_offset.copy()
        e, d_ref = res.distance_error(), res._distances()[1]
        want = p.guard(obs, p.offset(obs) + 0.5 * np.clip(a[0], -1, 1) - s.keeper.pull(e, d_ref)[0])
        if s.turn_hold.turning(obs):
            want, _ = p.guard(obs, last[0]), seen.add("turn")
        if s.grip_floor.near(obs):
            want, _ = p.guard(obs, max(float(want), 0.0)), seen.add("grip")
        coast = bool(p.coast(obs, want))
        if coast:
            want, _ = speed_excess(obs), seen.add("coast")
        action = res.act(obs, a)
        assert res.core.v_offset[0] == want
        np.testing.assert_array_equal(action, np.zeros(4, np.float32) if coast else
                                      res.otd.predict(s.yaw.shifted(obs, np.float64(a[1])))[0])
        obs, _, term, trunc, _ = env.step(action)
        done = term or trunc
    assert {"turn", "grip"} <= seen


# -- the speed preset on the car -----------------------------------------------------------------
def test_speed_residual_shifts_the_driver_target_not_the_trace():
    import gymnasium as gym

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
    with pytest.raises(ValueError, match="ke_shaping = 'yes'; allowed: true or false"):
        SB3VecEnv("otd_gym/EVCycle-v0", 1, kw, ke_shaping="yes")


def test_speed_residual_holds_its_decision_and_training_repeats_it():
    import gymnasium as gym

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
    # a hold holds every output (the yaw gain too): an output that changes between two
    # decisions gives the very actions of the decision's output held
    acts = []
    for held in (False, True):
        lane = gym.make("otd_gym/EVLaneChange-v0", preview=True, mu=0.55)
        rg = Residual(lane.unwrapped, 0.5, "plan+yaw-grip", hold=5, distance_gain=0.005)
        obs, _ = lane.reset(seed=0)
        out = []
        for j in range(100):
            t = 5 * (j // 5) if held else j
            a = rg.act(obs, np.array([np.sin(0.3 * t), np.cos(0.2 * t)]))
            out.append(a)
            obs, *_ = lane.step(a)
        acts.append(np.array(out))
        lane.close()
    assert np.array_equal(acts[0], acts[1]) and np.ptp(acts[0], axis=0).max() > 0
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
        Residual(env.unwrapped, 0.5, "speed", distance_gain=-0.02)


def test_residual_reuses_otd_only_for_the_same_observation():
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.residual import Residual
    from baselines.otd import OTD

    env = gym.make("otd_gym/EVLaneChange-v0", mu=0.8, preview=True)
    r = Residual(env.unwrapped, 0.5, "plan+yaw-grip", distance_gain=0.005)
    fresh = OTD(env.unwrapped)
    obs, _ = env.reset(seed=0)
    shifted_seen = 0
    for _ in range(120):  # into the manoeuvre: the yaw gain changes OTD's input
        x = r.observe(obs)
        a_obs = fresh.predict(obs)[0]
        np.testing.assert_array_equal(x[L.N_OBS_PREVIEW:L.N_OBS_PREVIEW + 4], a_obs)  # observe: OTD for obs
        x[:] = 9.0  # the caller's copy, not the kept one
        a = r.act(obs, np.array([0.0, 1.0]))
        shifted = r.spec.yaw.shifted(obs, np.float64(1.0))
        if not np.array_equal(shifted, obs) and not r.planner.coast(obs).any():
            np.testing.assert_array_equal(a, fresh.predict(shifted)[0])  # OTD on the shifted obs
            shifted_seen += 1
        if not r.planner.coast(obs).any():
            np.testing.assert_array_equal(r.act(obs, np.array([0.0, -1.0])), a_obs)  # the kept one, not 9
        obs, *_ = env.step(a)
    assert shifted_seen > 20


# -- batched: every car in one call ---------------------------------------------------------------
def test_residual_act_on_a_batch_equals_otd_per_car_to_the_bit(monkeypatch):
    """The residual's parts act on the whole batch (numpy, one OTD call); with OTD run one car
    at a time instead the cars get the same bits."""
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.residual import Residual
    from baselines.otd import OTD

    venv = gym.make_vec("otd_gym/EVMixture-v0", num_envs=8, vectorization_mode="vector_entry_point", preview=True)
    obs, _ = venv.reset(seed=3)
    rng = np.random.default_rng(0)
    for mode, kw, n_out in (("plan+yaw-grip", {"distance_gain": 0.005}, 2), ("speed", {"distance_gain": 0.02}, 1)):
        res = Residual(venv, 0.5, mode, **kw)
        ref = Residual(venv, 0.5, mode, **kw)
        monkeypatch.setattr(ref.otd, "predict", ref.otd.predict_per_car)
        assert type(ref.otd).predict is OTD.predict
        o = obs
        for _ in range(60):
            x = o + (rng.normal(0, 0.05, o.shape) * (rng.random(o.shape) < 0.1)).astype(np.float32)
            a = rng.uniform(-1.2, 1.2, (8, n_out))
            before = venv.unwrapped.core.v_offset.copy()
            got = res.act(x, a)
            shift_got = venv.unwrapped.core.v_offset.copy()
            venv.unwrapped.core.v_offset[:] = before
            want = ref.act(x, a)
            assert got.tobytes() == want.tobytes() and shift_got.tobytes() == venv.unwrapped.core.v_offset.tobytes()
            assert res.observe(x).tobytes() == ref.observe(x).tobytes()
            o, *_ = venv.step(got)


def test_a_preset_without_a_part_lacks_that_part_only():
    """The ablation of issue 24: each hand-made part can be taken out alone; the rest of the
    spec stays as it is, and a part the spec does not have is refused by name."""
    from agents import residual as R

    grip = R.preset("plan+yaw-grip", 0.5, distance_gain=0.005)
    have = [p for p in R.PARTS if R._has(grip, p)]
    assert have == list(R.PARTS)
    for part in R.PARTS:
        spec = R.preset("plan+yaw-grip", 0.5, distance_gain=0.005, without_parts=[part])
        gone = {"keeper": ("corridor",), "coast": ("coast_head",)}.get(part, ())  # parts of the part
        assert [p for p in R.PARTS if R._has(spec, p)] == [p for p in R.PARTS if p != part and p not in gone]
        assert spec.name == f"plan+yaw-grip without {part}"
    assert R.preset("plan+yaw-grip", 0.5, distance_gain=0.005, without_parts=["yaw_gain"]).action_size == 1
    assert R.preset("plan+yaw-grip", 0.5, without_parts=["keeper"]).extra_obs == 1  # the offset, no distance
    with pytest.raises(ValueError, match="'coast': not a part of 'speed'; allowed: keeper"):
        R.preset("speed", 0.5, distance_gain=0.02, without_parts=["coast"])
    bare = R.preset("plan+yaw-grip", 0.5, distance_gain=0.005, without_parts=["planner"])
    assert bare.extra_obs == 1  # the distance, no offset
    with pytest.raises(ValueError, match="allowed: planner, guard, coast"):
        R.preset("plan+yaw-grip", 0.5, distance_gain=0.005, without_parts=["brakes"])
    with pytest.raises(ValueError, match="not a part"):  # the corridor went with the keeper
        R.preset("plan+yaw-grip", 0.5, without_parts=["keeper", "corridor"])


def test_without_the_planner_the_target_is_the_trace_guarded_and_the_offset_unobserved():
    """``without=("planner",)``: the planner's offset is neither added to the target nor in the
    policy's observation; the guard, keeper and coast head act as with it."""
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents import residual as R
    from agents.planner import Planner

    env = gym.make("otd_gym/EVCycle-v0", preview=True)
    full = R.Residual(env.unwrapped, 0.5, "plan+yaw-grip", distance_gain=0.005)
    bare = R.Residual(env.unwrapped, 0.5, "plan+yaw-grip", distance_gain=0.005, without_parts=("planner",))
    o, _ = env.reset(seed=0)
    offsets, coasts = [], 0
    for _ in range(1500):
        x_full, x_bare = full.observe(o), bare.observe(o)
        assert x_bare.shape[-1] == x_full.shape[-1] - 1
        np.testing.assert_array_equal(x_bare, np.delete(x_full, -2, axis=-1))  # the offset's entry gone
        a = np.array([0.3, 0.0])
        shift, coast = bare.target_shift(o, a)
        want = Planner.guard(o, 0.15 - bare.keeper_pull())
        turn, near = bare.spec.turn_hold.turning(o), bare.spec.grip_floor.near(o)
        if not (turn or near or coast):
            np.testing.assert_allclose(shift, want.reshape(np.shape(shift)), rtol=0, atol=1e-12)
        offsets.append(float(np.asarray(full.plan_offset(o)).reshape(-1)[0]))
        coasts += int(np.any(coast))
        o, *_ = env.step(bare.act(o, a))
    env.close()
    assert np.max(np.abs(offsets)) > 0.1  # the planner would have moved the target here
    assert coasts > 0  # the coast head still acts


def test_without_the_guard_or_the_coast_head_the_target_is_unlimited_or_never_coasts():
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents import residual as R
    from agents.planner import Planner

    obs = _obs(5, speed=10.0, speed_ref=10.0, **{"speed_ref_0.5s": 10.5, "speed_ref_1s": 11.0})
    shift = np.array([-3.0, -0.2, 0.0, 0.2, 3.0])
    guarded = R.PlannerTarget().limit_shift(obs, shift)
    np.testing.assert_array_equal(guarded, Planner.guard(obs, shift))
    assert not np.array_equal(guarded, shift)
    np.testing.assert_array_equal(R.PlannerTarget(guard=False).limit_shift(obs, shift), shift)
    env = gym.make("otd_gym/EVCycle-v0", preview=True)
    coasts = []
    for parts in ((), ("coast",)):
        res = R.Residual(env.unwrapped, 0.5, "plan+yaw-grip", distance_gain=0.005, without_parts=parts)
        o, _ = env.reset(seed=0)
        n = 0
        for _ in range(3000):
            a = res.act(o, np.zeros(2))
            moving = o[L.obs_index("speed")] * float(L.OBS_FIELDS_PREVIEW[L.obs_index("speed")][1]) > 1.0
            n += int(moving and not np.any(a))  # all four motors idle while driving: a coast
            o, *_ = env.step(a)
        coasts.append(n)
    env.close()
    assert coasts[0] > 0 and coasts[1] == 0


def test_without_the_coast_head_the_coast_guard_alone_decides():
    """``without=("coast_head",)``: the head's verdict is taken as yes, so the car coasts
    wherever the head and the guard would have it coast, and where the guard alone allows it;
    never where the guard forbids it (a turn, a standstill, a plan that asks for more speed)."""
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents import residual as R

    env = gym.make("otd_gym/EVCycle-v0", preview=True)
    res = R.Residual(env.unwrapped, 0.5, "plan+yaw-grip", distance_gain=0.005, without_parts=("coast_head",))
    assert res.spec.target.use_coast and not res.spec.target.coast_head
    o, _ = env.reset(seed=0)
    obs = []
    for _ in range(3000):
        obs.append(o)
        o, *_ = env.step(res.act(o, np.zeros(2)))
    env.close()
    obs = np.array(obs)
    target = np.zeros(len(obs))
    with_head = res.planner.coast(obs, target)
    guard_only = res.planner.coast(obs, target, head=False)
    assert np.all(guard_only[with_head])  # every coast of the head's is one of the guard's
    assert guard_only.sum() > with_head.sum() > 0
    np.testing.assert_array_equal(res.planner.coast(obs, target + 1.0, head=False), False)  # the plan asks for more
