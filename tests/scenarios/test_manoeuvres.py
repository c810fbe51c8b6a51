"""The standard manoeuvres, roads and faults as env scenarios (the standards' numbers are
checked on synthetic signals in test_standards.py; here the plant runs them)."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import otd_gym  # noqa: F401
from baselines.otd import OTD
from baselines.simple import Even
from otd_gym.control.reference import axle_cornering_stiffness
from otd_gym.envs import spaces as S
from otd_gym.envs.registration import sis_steer_at_0_3g
from otd_gym.params import TyreParams, VehicleParams
from otd_gym.scenarios import manoeuvres as MN
from otd_gym.scenarios import standards as SD


def _run(env, agent_cls=OTD, record=None):
    agent = agent_cls(env)
    obs, info = env.reset(seed=0)
    rows = [info]
    while True:
        obs, _, te, tr, info = env.step(agent.predict(obs)[0])
        rows.append(info)
        if record is not None:
            record.append(obs)
        if te or tr:
            return info, rows


def test_double_lane_change_is_steered_through_the_cones():
    env = gym.make("otd_gym/EVDoubleLaneChange-v0", speed_kmh=60.0)
    info, rows = _run(env)
    m = info["manoeuvre_metrics"]
    # at 60 km/h the pure-pursuit driver keeps the car inside every gate of ISO 3888-1
    assert m["cone_hits"] == 0 and m["missed_gates"] == 0 and m["passed"]
    assert m["centreline_rmse_m"] < 0.2
    course = env.unwrapped.task.manoeuvre.course()
    y = np.array([r["y_m"] for r in rows])
    assert y.max() > course.sections[2].y_centre - 0.3  # it really changed lanes (3.6 m)
    assert abs(m["exit_speed_kmh"] - 60.0) < 2.0
    assert env.unwrapped.cones is not None and len(env.unwrapped.cones) > 20
    # an open-loop car (steer held at zero) misses the offset lane
    obs, _ = env.reset(seed=0)
    env.unwrapped.core.sm[0, 0] = 0.0  # switch the path-following driver off
    env.unwrapped.core.steer[:] = 0.0
    while True:
        obs, _, te, tr, info = env.step(np.zeros(4))
        if te or tr:
            break
    assert info["manoeuvre_metrics"]["missed_gates"] >= 1


def test_obstacle_avoidance_course_is_iso3888_2():
    env = gym.make("otd_gym/EVDoubleLaneChange-v0", standard="iso3888-2", speed_kmh=50.0)
    man = env.unwrapped.task.manoeuvre
    assert man.course().length == pytest.approx(61.0)
    info, _ = _run(env)
    assert info["manoeuvre_metrics"]["missed_gates"] == 0
    with pytest.raises(ValueError, match="standard"):
        gym.make("otd_gym/EVDoubleLaneChange-v0", standard="iso9999")


def test_sine_with_dwell_amplitude_and_criteria():
    env = gym.make("otd_gym/EVSineWithDwell-v0")
    man = env.unwrapped.task.manoeuvre
    a03 = sis_steer_at_0_3g(env.unwrapped)
    # the SIS steer at 0.3 g is near the linear bicycle's steady-state steer (Table 2 car:
    # neutral, K = 0); the ramp leads the lateral acceleration by the yaw response's lag
    # (about 0.2 s, 0.003 rad at 0.0147 rad/s), so the SIS value lies above it
    u = 80 / 3.6
    steady = 2.5 * 0.3 * 9.81 / u**2
    assert steady < a03 < 1.3 * steady
    assert man.amplitude == pytest.approx(6.5 * a03)
    assert man.duration == pytest.approx(1.0 + 1 / 0.7 + 0.5 + 2.5)
    res = {}
    for cls in (OTD, Even):
        info, _ = _run(env, cls)
        res[cls.__name__] = info["manoeuvre_metrics"]
    m = res["OTD"]
    assert m["cos"] - m["bos"] == pytest.approx(1 / 0.7 + 0.5, abs=0.05)
    assert m["lateral_displacement_1_07s"] >= 1.83 and m["passed_lateral"]
    # OTD's yaw-moment control stops the yaw after the steer (an ESC's job): it passes the
    # yaw-rate ratios that an even split fails at 1 s
    assert m["passed"] and not res["Even"]["passed_ratio_1s"]
    assert abs(m["ratio_1s"]) < abs(res["Even"]["ratio_1s"])


def test_step_steer_settles_on_the_bicycle_yaw_rate():
    env = gym.make("otd_gym/EVLaneChange-v0", manoeuvre=MN.StepSteer(amplitude=0.02), mu=1.0)
    info, _ = _run(env, Even)
    m = info["manoeuvre_metrics"]
    u = 80 / 3.6
    # neutral steer (K = 0): r_ss = u delta / L
    assert m["steady_yaw_rate"] == pytest.approx(u * 0.02 / 2.5, rel=0.04)
    assert m["t50_steer"] == pytest.approx(1.0 + 0.075, abs=0.021)
    assert 0.0 < m["response_time"] < 0.6
    assert m["overshoot"] >= 0.0


@pytest.mark.parametrize("ab", [(1.2, 1.3), (1.0, 1.5)])
def test_steady_state_circular_understeer_gradient_matches_bicycle(ab):
    v = dataclasses.replace(VehicleParams(), a=ab[0], b=ab[1])
    cf, cr = axle_cornering_stiffness(v, TyreParams())
    k_lin = SD.linear_bicycle_understeer_gradient(v.mass, v.a, v.b, cf, cr)
    man = MN.SteadyStateCircular(steer=0.02, duration=40.0)
    env = gym.make("otd_gym/EVLaneChange-v0", manoeuvre=man, mu=1.0, vehicle=v)
    info, _ = _run(env, Even)
    m = info["manoeuvre_metrics"]
    assert m["max_lateral_accel"] > 2.5
    # within 5e-4 rad/(m/s^2) (0.03 deg per m/s^2; passenger cars: 0.1-0.3 deg per m/s^2)
    assert abs(m["understeer_gradient"] - k_lin) < 5e-4


def test_mu_step_along_the_road_reaches_each_axle_in_turn():
    man = MN.StraightLine(speed_kmh=40.0, speed_end_kmh=30.0, accel=-1.0, after=2.0)
    env = gym.make("otd_gym/EVLaneChange-v0", manoeuvre=man, road=MN.Road.step(10.0, 1.0, "ice"))
    p = VehicleParams()
    obs, info = env.reset(seed=0)
    i_fl, i_rl = S.index("mu_fl"), S.index("mu_rl")
    seen_front_only = False
    while True:
        x = info["x_m"]
        front, rear = x + p.a, x - p.b
        assert obs[i_fl] == pytest.approx(0.1 if front >= 10.0 else 1.0)
        assert obs[i_rl] == pytest.approx(0.1 if rear >= 10.0 else 1.0)
        seen_front_only |= front >= 10.0 > rear
        obs, _, te, tr, info = env.step(np.zeros(4))
        if te or tr:
            break
    assert seen_front_only


def test_split_mu_braking_yaws_an_even_split_and_otd_holds_it():
    man = MN.StraightLine(speed_kmh=80.0, speed_end_kmh=10.0, accel=-4.0)
    kw = dict(manoeuvre=man, road=MN.Road.split("dry_asphalt", "snow"), regen=False)
    env = gym.make("otd_gym/EVLaneChange-v0", **kw)
    obs, _ = env.reset(seed=0)
    assert [obs[S.index(f"mu_{w}")] for w in S.WHEELS] == pytest.approx([1.0, 0.3, 1.0, 0.3])
    res = {cls.__name__: _run(env, cls)[0]["manoeuvre_metrics"] for cls in (OTD, Even)}
    # the even split brakes harder on the left (grip) side and yaws the car left
    assert res["Even"]["heading_change_deg"] > 0.5
    assert abs(res["OTD"]["heading_change_deg"]) < 0.5 * abs(res["Even"]["heading_change_deg"])
    assert res["OTD"]["mean_accel"] < -1.5


def test_stuck_motor_fault_holds_the_command():
    from otd_gym.wrappers import MotorFault

    res = {}
    for cls in (OTD, Even):
        env = MotorFault(gym.make("otd_gym/EVLaneChange-v0", mu=0.8), wheel="fl", at_s=1.0,
                         mode="stuck", stuck_at=1.0)
        info, rows = _run(env, cls)
        late = [r for r in rows if r.get("motor_fault") and r["time_s"] > 1.1]
        assert late and all(r["motor_torque_Nm"][0] == pytest.approx(r["motor_torque_max_Nm"][0]) for r in late)
        res[cls.__name__] = info["episode_metrics"]
    # the undetected runaway motor: OTD's yaw feedback absorbs it better than an even split
    assert res["OTD"]["yaw_rate_rmse"] < 0.5 * res["Even"]["yaw_rate_rmse"]
    with pytest.raises(ValueError, match="mode"):
        MotorFault(gym.make("otd_gym/EVLaneChange-v0"), mode="broken")
    with pytest.raises(ValueError, match="stuck_at"):
        MotorFault(gym.make("otd_gym/EVLaneChange-v0"), mode="stuck", stuck_at=2.0)


@pytest.mark.parametrize("env_id", ["otd_gym/EVDoubleLaneChange-v0", "otd_gym/EVSineWithDwell-v0"])
def test_registered_manoeuvre_ids_pass_the_checker(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    obs, _ = venv.reset(seed=0)
    single, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[0], single)
    obs, *_ = venv.step(np.zeros((2, 4)))
    assert np.all(np.isfinite(obs))


def test_scenario_objects_and_roads_validate():
    with pytest.raises(ValueError, match="same length"):
        MN.Road(x=(0.0, 5.0), left=(1.0,), right=(1.0, 0.5))
    with pytest.raises(ValueError, match="increasing"):
        MN.Road(x=(0.0, 0.0), left=(1.0, 1.0), right=(1.0, 1.0))
    with pytest.raises(ValueError, match="surface"):
        MN.Road.split("tarmac", 0.5)
    with pytest.raises(ValueError, match="sign"):
        MN.StraightLine(speed_kmh=20.0, speed_end_kmh=80.0, accel=-3.0)
    with pytest.raises(ValueError, match="road"):
        gym.make("otd_gym/EVCycle-v0", road=[1, 2])
    with pytest.raises(ValueError, match="manoeuvre"):
        gym.make("otd_gym/EVLaneChange-v0", manoeuvre="moose")
    with pytest.raises(ValueError, match="amplitude_factor"):
        gym.make("otd_gym/EVSineWithDwell-v0", amplitude_factor=0.0)
    # a road on a drive cycle: the wheels read it (a split road, here by dict)
    env = gym.make("otd_gym/EVCycle-v0", cycle="ece15", road={"x": [0.0], "left": [0.8], "right": ["ice"]})
    obs, _ = env.reset(seed=0)
    assert obs[S.index("mu_fr")] == pytest.approx(0.1) and obs[S.index("mu_fl")] == pytest.approx(0.8)
    assert math.isfinite(float(obs.sum()))


def test_double_lane_change_renders_its_cones():
    env = gym.make("otd_gym/EVDoubleLaneChange-v0", speed_kmh=60.0, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(100):
        env.step(np.zeros(4))
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.shape == first.shape
    assert not np.array_equal(first, frame)


def test_scenarios_command_writes_the_table(tmp_path):
    import json

    from otd_gym.__main__ import main

    out = tmp_path / "sc"
    rc = main(["scenarios", "--agents", "otd,even", "--only", "step_steer,split_mu_brake", "--out", str(out)])
    assert rc == 0
    res = json.loads((out / "scenarios.json").read_text())
    assert set(res["scenarios"]) == {"step_steer", "split_mu_brake"}
    assert set(res["scenarios"]["step_steer"]["runs"]) == {"otd", "even"}
    md = (out / "scenarios.md").read_text()
    assert "| **step_steer**" in md and "python -m otd_gym scenarios" in md
    assert (out / "figures" / "split_mu_brake.png").stat().st_size > 1000
    with pytest.raises(SystemExit):
        main(["scenarios", "--agents", "otd,nobody", "--out", str(out)])
    with pytest.raises(SystemExit):
        main(["scenarios", "--only", "moose_test", "--out", str(out)])
    from otd_gym.scenario_table import scenarios

    routes = {s.name: s for s in scenarios() if s.env_id == "otd_gym/EVRoute-v0"}
    assert {n: (s.env_kwargs, [h[1] for h in s.headline]) for n, s in routes.items()} == {
        f"route_{r}": ({"route": r}, ["wh_per_km", "trace_valid", "yaw_rate_rmse", "path_rmse_m",
                                      "max_abs_lateral_accel_mps2"]) for r in ("urban", "rural", "motorway")}
