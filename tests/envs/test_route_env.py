"""otd_gym/EVRoute-v0: a road driven along a speed trace (curves, friction, hills).

Physics on purpose-built roads (steady cornering, a climb, a descent, a mu step), the
baselines on the built-in roads, and the env's errors."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import otd_gym  # noqa: F401
from benchmarks.route_physics import drive  # noqa: E402  (the figures the benchmark prints)
from otd_gym.agent_registry import make_agent
from otd_gym.params import G
from otd_gym.physics import vehicle as V
from otd_gym.rollout import rollout
from otd_gym.scenarios.routes import BUILTIN_ROUTES, Route


def column(infos, key: str) -> np.ndarray:
    return np.array([i[key] for i in infos])


def test_steady_cornering_yaw_rate_is_speed_over_radius():
    radius = 100.0
    s = np.array([0.0, 200.0, 200.01, 800.0])
    road = Route("circle", s, np.array([0.0, 0.0, 1 / radius, 1 / radius]), speed_limit_kmh=np.full(4, 50.0))
    _, infos, _ = drive(road)
    st, r, u = column(infos, "station_m"), column(infos, "yaw_rate"), column(infos, "speed_mps")
    arc = (st > 300.0) & (st < 700.0)  # well inside the arc, at the limit speed
    assert np.ptp(u[arc]) < 0.1
    assert np.mean(r[arc]) == pytest.approx(np.mean(u[arc]) / radius, rel=0.03)
    assert np.max(np.abs(column(infos, "path_error_m")[arc])) < 0.3


def hill(grade_pct: float) -> Route:
    s = np.array([0.0, 300.0, 300.01, 1300.0, 1300.01, 1500.0])
    return Route(f"grade{grade_pct:g}", s, np.zeros(6), grade_pct=np.array([0, 0, 1, 1, 0, 0]) * grade_pct,
                 speed_limit_kmh=np.full(6, 50.0))


def over_the_hill(grade_pct: float) -> dict[str, float]:
    """Battery energy, energy reaching the wheels and the work against gravity [J] between
    the foot and the top of the 1000 m hill of :func:`hill`, and the whole audit."""
    env, infos, st = drive(hill(grade_pct))
    stn = column(infos, "station_m")
    i1, i2 = np.searchsorted(stn, 300.01), np.searchsorted(stn, 1300.0)
    batt = st[:, V.S_E_BATT]
    wheel = batt - st[:, V.S_E_MOTOR] - st[:, V.S_E_GEAR]
    audit = env.energy_audit()
    return {"battery": batt[i2] - batt[i1], "wheel": wheel[i2] - wheel[i1],
            "gravity": st[i2, V.S_E_GRADE] - st[i1, V.S_E_GRADE], "residual": audit["residual"] / audit["battery"],
            "mass": env.core.cfg.vehicle.mass, "speed_span": np.ptp(column(infos, "speed_mps")[i1:i2])}


def test_a_climb_costs_m_g_dh_through_the_drivetrain_efficiency():
    flat, up = over_the_hill(0.0), over_the_hill(4.0)
    dh = 1000.0 * math.sin(math.atan(0.04))
    assert up["speed_span"] < 0.2  # constant speed on the climb
    assert up["gravity"] == pytest.approx(up["mass"] * G * dh, rel=0.002)
    eta = up["wheel"] / up["battery"]  # drivetrain (motors and reducers) efficiency on the climb
    assert 0.6 < eta < 0.98
    extra = up["battery"] - flat["battery"]
    assert extra == pytest.approx(up["mass"] * G * dh / eta, rel=0.05)
    assert abs(up["residual"]) < 0.005 and abs(flat["residual"]) < 0.005


def test_a_descent_regenerates_and_friction_braking_does_not():
    down = over_the_hill(-6.0)
    assert down["gravity"] < 0 and down["battery"] < 0  # the motors recover part of m g dh
    assert abs(down["battery"]) < abs(down["gravity"])
    env, _, st = drive(hill(-6.0), regen=False)
    i = np.argmax(st[:, V.S_E_BRAKE] > 0)
    assert st[-1, V.S_E_BRAKE] > 0.5 * abs(down["gravity"]) and i > 0


def stop_on_a_grade(grade_pct: float) -> Route:
    """One grade throughout: the car starts at rest on it (the trace's 2 s at rest), stops
    150 m in (5 s at rest) and drives on to the end, 300 m in."""
    s = np.array([0.0, 149.0, 150.0, 151.0, 300.0])
    return Route(f"stop{grade_pct:g}", s, np.zeros(5), grade_pct=np.full(5, grade_pct),
                 speed_limit_kmh=np.array([50.0, 50.0, 0.0, 50.0, 50.0]))


@pytest.mark.parametrize("grade_pct", [8.0, -8.0])
def test_a_car_with_no_torque_is_held_on_a_grade_while_the_trace_stands_still(grade_pct):
    env = gym.make("otd_gym/EVRoute-v0", route=stop_on_a_grade(grade_pct)).unwrapped
    _, info = env.reset(seed=0)
    infos = [info]
    while infos[-1]["time_s"] < 4.0:  # the 2 s at rest and 2 s after the trace moves off
        infos.append(env.step(np.zeros(4))[4])
    u, ref, x = column(infos, "speed_mps"), column(infos, "speed_ref_mps"), column(infos, "x_m")
    still = np.flatnonzero(ref <= 0.0)
    assert still.size == 101  # t = 0 ... 2 s
    assert np.ptp(x[still]) < 0.05 and np.max(np.abs(u[still])) < 0.01 / 3.6
    assert all(i["energy_audit"]["battery"] == 0.0 for i in infos if "energy_audit" in i)
    # the hold lets go when the trace moves off: down the hill the car rolls off with it;
    # up the hill, with no torque, it rolls back (a hold, not a parking brake)
    moved = u[still[-1] + 50]  # 1 s after
    assert (moved > 0.3) if grade_pct < 0 else (moved < -0.3)


@pytest.mark.parametrize("grade_pct", [8.0, 3.6, -3.6, -8.0])
def test_otd_holds_a_stop_on_a_grade_and_moves_off_with_the_trace(grade_pct):
    """Without the hill hold otd rolled back at up to 3.3 km/h at the stop on 3.6 % (9.8 km/h
    on 8 %) while the trace stood still, and lost the trace."""
    env, infos, st = drive(stop_on_a_grade(grade_pct), agent="otd")
    u, ref, x = column(infos, "speed_mps"), column(infos, "speed_ref_mps"), column(infos, "x_m")
    m = infos[-1]["episode_metrics"]
    assert m["trace_valid"] and m["distance_km"] * 1000 == pytest.approx(300.0, abs=1.0)
    assert u.min() > -0.01 / 3.6  # it never rolls back
    # the two standstills of the trace (the start and the stop): from the car at rest until
    # the driver's look-ahead sees the trace move off (it sets off that much early, as on a
    # level road), the car stays where it stopped
    look = int(round(env.core.cfg.driver.lookahead_s / env.core.cfg.control_dt))
    n = ref.size
    ahead = np.array([ref[min(j + look, n - 1)] for j in range(n)])
    blocks = np.split(np.arange(n), np.flatnonzero(np.diff((ref <= 0.0).astype(int))) + 1)
    stops = [b for b in blocks if ref[b[0]] <= 0.0 and b.size > 50]
    assert len(stops) == 2
    for b in stops:
        rest = b[np.argmax(u[b] == 0.0)]  # the hold has it
        win = np.arange(rest, b[-1] + 1)
        win = win[ahead[win] <= 0.0]
        assert win.size * env.core.cfg.control_dt > 1.5
        assert np.ptp(x[win]) < 0.05 and np.max(np.abs(u[win])) < 0.01 / 3.6
        # and it moves off with the trace: 2 s after the trace does, at its speed
        j = b[-1] + 100
        assert u[j] == pytest.approx(ref[j], abs=0.5 / 3.6)
    # the friction brakes took the last of the motion (a few joules), the audit closes
    audit = infos[-1]["energy_audit"]
    assert 0.0 < audit["friction_brake"] < 20.0
    assert abs(audit["residual"]) < 1e-6 * abs(audit["battery"])


@pytest.mark.slow
def test_otd_keeps_the_trace_with_nedc_driven_along_the_rural_road():
    """NEDC's stops fall on the rural road's hills (up to 5.1 %): without the hill hold otd
    rolled back at up to 25.8 km/h while the trace stood still and lost the trace."""
    env = gym.make("otd_gym/EVRoute-v0", route="rural", cycle="nedc").unwrapped
    rows = []
    ep = rollout(make_agent("otd", env), env, seed=0,
                 on_step=lambda k, o, a, r, info: rows.append((info["speed_mps"], info["grade_pct"])))
    u, grade = np.array(rows).T
    assert np.max(np.abs(grade)) > 5.0 and u.min() > -0.01 / 3.6
    assert ep.metrics["trace_valid"]
    audit = ep.last_info["energy_audit"]
    assert abs(audit["residual"]) < 0.005 * abs(audit["battery"])


def test_wheels_meet_a_friction_change_at_their_own_station():
    s = np.array([0.0, 200.0, 200.01, 400.0])
    road = Route("wet", s, np.zeros(4), mu=np.array([0.8, 0.8, 0.3, 0.3]), speed_limit_kmh=np.full(4, 40.0))
    env = gym.make("otd_gym/EVRoute-v0", route=road).unwrapped
    obs, info = env.reset(seed=0)
    j = env.obs_scales
    mu_at = []
    ag = make_agent("even", env)
    while True:
        a, _ = ag.predict(obs)
        obs, _, te, tr, info = env.step(a)
        from otd_gym.envs.layout import O_MU

        mu_at.append((info["station_m"], obs[O_MU:O_MU + 4] * j[O_MU:O_MU + 4]))
        if te or tr:
            break
    veh = env.core.cfg.vehicle
    front_wet = next(st for st, m in mu_at if m[0] < 0.5)
    rear_wet = next(st for st, m in mu_at if m[2] < 0.5)
    assert front_wet == pytest.approx(200.0 - veh.a, abs=0.6)
    assert rear_wet == pytest.approx(200.0 + veh.b, abs=0.6)
    # an explicit mu overrides the road's
    env = gym.make("otd_gym/EVRoute-v0", route=road, mu=0.5).unwrapped
    ep = rollout(make_agent("even", env), env, seed=0)
    assert ep.steps > 0
    from otd_gym.envs.layout import O_MU

    assert np.allclose(env.core.obs_si[0, O_MU:O_MU + 4], 0.5)


@pytest.mark.parametrize("name", sorted(BUILTIN_ROUTES))
def test_otd_drives_every_builtin_route_and_tracks_yaw_better_than_even(name):
    eps = {}
    for agent in ("otd", "even"):
        env = gym.make("otd_gym/EVRoute-v0", route=name).unwrapped
        eps[agent] = rollout(make_agent(agent, env), env, seed=0)
    otd, even = eps["otd"], eps["even"]
    assert not otd.terminated
    m = otd.metrics
    assert m["trace_valid"] and m["path_rmse_m"] < 0.3
    assert m["yaw_rate_rmse"] < even.metrics["yaw_rate_rmse"]
    assert abs(otd.last_info["energy_audit"]["residual"]) < 0.005 * abs(otd.last_info["energy_audit"]["battery"])
    # the metrics of a drive cycle and of a manoeuvre, every episode
    assert math.isfinite(m["er_pct"]) and math.isfinite(m["wh_per_km"])
    assert m["max_abs_lateral_accel_mps2"] > 1.0 and m["max_abs_sideslip_rad"] > 0
    # the car covers the road (the trace ends at rest at its end)
    assert m["distance_km"] * 1000 == pytest.approx(BUILTIN_ROUTES[name]().length_m, rel=0.01)


def test_random_roads_are_new_per_reset_and_seeded():
    env = gym.make("otd_gym/EVRoute-v0", route="random").unwrapped
    lengths = []
    for seed in (0, 1, 0):
        env.reset(seed=seed)
        lengths.append(int(env.core.length[0]))
    assert lengths[0] == lengths[2] and lengths[0] != lengths[1]
    env.reset()
    assert int(env.core.length[0]) not in lengths[:2]


def test_a_cycle_can_be_driven_along_a_road():
    env = gym.make("otd_gym/EVRoute-v0", route="rural", cycle="ece15").unwrapped
    ep = rollout(make_agent("otd", env), env, seed=0)
    assert ep.metrics["trace_valid"] and ep.steps == int(round(195.0 / 0.02))


def _csv(tmp_path, text: str) -> str:
    f = tmp_path / "road.csv"
    f.write_text(text)
    return str(f)


H = "distance_m,curvature_1pm"


@pytest.mark.parametrize("text, match", [
    ("distance_m,speed_limit_kmh\n0,50\n100,50\n", r"missing column curvature_1pm; required: distance_m"),
    (H + ",speed_limit_kmh\n0,0,50\n100,nan,50\n", r"curvature_1pm = nan; allowed: a finite"),
    (H + ",speed_limit_kmh\n0,0,50\n100,0,50\n100,0,50\n", r"distance_m = 100.0 does not increase"),
    (H + ",speed_limit_kmh\n0,0,50\n100,0.25,50\n", r"\|curvature_1pm\| <= 0.2 \(a 5 m radius\)"),
    (H + ",mu,speed_limit_kmh\n0,0,0.8,50\n100,0,1.5,50\n", r"mu = 1.5; allowed: mu in \(0, 1.2\]"),
    (H + ",grade_pct,speed_limit_kmh\n0,0,0,50\n100,0,-31,50\n", r"allowed: grade_pct within \+-30 %"),
    ("distance_m,curvature_1pm\n0,0\n100,0\n", r"no speed_limit_kmh column and no cycle was given"),
])
def test_bad_road_files_are_named_errors(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        gym.make("otd_gym/EVRoute-v0", route=_csv(tmp_path, text))


def test_bad_keywords_are_named_errors(tmp_path):
    with pytest.raises(ValueError, match=r"route = 'nowhere'; allowed: 'urban', 'rural', 'motorway', 'random'"):
        gym.make("otd_gym/EVRoute-v0", route="nowhere")
    with pytest.raises(ValueError, match=r"ay_comfort = 0; allowed: a number in \[0.1, 10\]"):
        gym.make("otd_gym/EVRoute-v0", ay_comfort=0)
    with pytest.raises(ValueError, match=r"mu = 2.0 is outside the allowed range \(0, 1.2\]"):
        gym.make("otd_gym/EVRoute-v0", mu=2.0)
    # a road without limits is fine with a cycle
    path = _csv(tmp_path, "distance_m,curvature_1pm\n0,0\n100,0\n")
    env = gym.make("otd_gym/EVRoute-v0", route=path, cycle="ece15")
    assert env.reset(seed=0)[0].shape == (48,)
