"""The MPC torque-vectoring baseline (baselines/mpc.py): limits, balances, quality, errors."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import otd_gym  # noqa: F401
from baselines.mpc import MPC
from baselines.otd import OTD
from otd_gym.envs import spaces as S
from otd_gym.evaluate import evaluate

LC = "otd_gym/EVLaneChange-v0"
NAMES = [n for n, _, _, _ in S.OBS_FIELDS]


@pytest.fixture(scope="module")
def env():
    return gym.make(LC)


@pytest.fixture(scope="module")
def base_obs(env):
    """Observations of a real lane change (OTD driving): every 10th step."""
    agent = OTD(env)
    obs, _ = env.reset(seed=0)
    out = [obs]
    for k in range(200):
        obs, _, te, tr, _ = env.step(agent.predict(obs)[0])
        if k % 10 == 0:
            out.append(obs)
        if te or tr:
            break
    return out


def encode(o: dict, scales: np.ndarray) -> np.ndarray:
    return np.array([float(o[n]) for n in NAMES]) / scales


def random_state(o: dict, rng: np.random.Generator) -> dict:
    """A perturbed observation: loads, mu, motor limits, demand, lateral state, steer."""
    o = dict(o)
    mu = rng.uniform(0.15, 1.0)
    for w in S.WHEELS:
        o[f"load_{w}"] = rng.uniform(1500.0, 4500.0)
        o[f"mu_{w}"] = mu
        o[f"motor_torque_max_{w}"] = rng.uniform(20.0, 100.0)
        o[f"motor_regen_max_{w}"] = rng.uniform(20.0, 100.0)
        o[f"slip_angle_{w}"] = rng.uniform(-0.05, 0.05)
    o["driver_torque_demand"] = rng.uniform(-2000.0, 2000.0)
    o["accel_y"] = rng.uniform(-1.0, 1.0) * mu * 9.81
    o["yaw_rate"] = rng.uniform(-0.4, 0.4)
    o["sideslip"] = rng.uniform(-0.05, 0.05)
    for k in ("steer", "steer_0.25s", "steer_0.5s"):
        o[k] = rng.uniform(-0.1, 0.1)
    return o


def test_qp_respects_motor_envelope_and_friction_polygon(env, base_obs):
    agent = MPC(env)
    rng = np.random.default_rng(1)
    rw = agent.rw
    binding = 0
    statuses: dict[str, int] = {}
    for trial in range(60):
        o0 = S.decode(np.asarray(base_obs[trial % len(base_obs)], float), agent.obs_scales)
        o = random_state(o0, rng)
        agent.reset()
        t, d = agent.solve(o)
        assert agent.last_z is not None, agent.last_status
        raw = agent.qp_torques(agent.last_z)  # the QP's solution, before any clip
        slack = agent.last_z[agent.nt:agent.nt + 4]
        solved = agent.last_status == "solved"
        statuses[agent.last_status] = statuses.get(agent.last_status, 0) + 1
        tol = 5e-3 * np.maximum(d["hi"] - d["lo"], 1.0)  # OSQP eps 1e-3: the QP to 0.5 %
        # the motor envelope as the plant applies it (Baseline.to_action's conversion)
        tmax = np.array([o[f"motor_torque_max_{w}"] for w in S.WHEELS]) * agent.gear * agent.eta_g
        tgen = np.array([o[f"motor_regen_max_{w}"] for w in S.WHEELS]) * agent.gear / agent.eta_g
        assert np.all(t[0] <= tmax + 1e-9) and np.all(t[0] >= -tgen - 1e-9)  # applied: exact
        if solved:  # the QP itself, every block
            assert np.all(raw <= tmax + tol) and np.all(raw >= -tgen - tol)
        # the applied block: its lateral force is the OTD estimate, so the friction circle
        # itself (eq. 21) bounds it, in the QP and in the clip
        fx, fy, cap = t[0] / rw, d["fy_est"], d["cap"]
        for i in range(4):
            if abs(fy[i]) >= cap[i]:
                assert fx[i] == 0.0  # lateral force alone beyond the circle: no torque
                continue
            assert fx[i] ** 2 + fy[i] ** 2 <= (cap[i] * (1 + 1e-6)) ** 2
            if solved and slack[i] < 1e-3:
                fxr = raw[0, i] / rw
                assert fxr ** 2 + fy[i] ** 2 <= (cap[i] * (1 + 5e-3)) ** 2
            grip = math.sqrt(max(cap[i] ** 2 - fy[i] ** 2, 0.0)) * rw
            binding += grip < min(tmax[i], tgen[i])
        a = agent.to_action(t[0], o)
        assert np.all(np.abs(a) <= 1.0)
    assert binding > 10  # the friction limit, not only the motors, was tested
    assert statuses.get("solved", 0) >= 45, statuses


def test_friction_limits_torque_below_the_motor_envelope(env, base_obs):
    """Ice, a large demand: the torque is held by the friction polygon, not the motor."""
    agent = MPC(env)
    o = S.decode(np.asarray(base_obs[0], float), agent.obs_scales)
    for w in S.WHEELS:
        o[f"mu_{w}"] = 0.1
    o["driver_torque_demand"] = 2500.0
    t, d = agent.solve(o)
    fx_cap = d["cap"] * agent.rw  # [N m] friction circle at Fy ~ 0
    assert np.all(d["hi"] > 2.0 * fx_cap)  # the motors could give far more
    assert np.all(agent.qp_torques(agent.last_z)[0] <= fx_cap * 1.01 + 1.0)
    assert t[0].sum() <= fx_cap.sum() * 1.01 + 1.0 < 2500.0


def straight(agent: MPC, o: dict, speed: float) -> dict:
    """A straight road at constant speed: no steer, no yaw, no lateral force."""
    o = dict(o)
    o["speed"] = speed
    for k in ("speed_ref", "speed_ref_0.5s", "speed_ref_1s", "speed_ref_2s"):
        o[k] = speed
    for k in ("steer", "steer_0.25s", "steer_0.5s", "yaw_rate", "yaw_rate_ref", "sideslip",
              "sideslip_ref", "accel_y", "accel_x"):
        o[k] = 0.0
    for w in S.WHEELS:
        o[f"slip_angle_{w}"] = 0.0
        o[f"wheel_speed_{w}"] = speed
    # the demand that holds the speed: road load F = 1/2 rho C_D A u^2 + m g f_r at the wheels
    o["driver_torque_demand"] = agent.rw * (agent.cda * speed**2 + agent.f_roll)
    return o


@pytest.mark.parametrize("speed", [8.0, 11.1, 25.0])
def test_straight_constant_speed_meets_the_demand_with_no_yaw_moment(env, base_obs, speed):
    agent = MPC(env)
    o = straight(agent, S.decode(np.asarray(base_obs[0], float), agent.obs_scales), speed)
    t, d = agent.solve(o)
    td = o["driver_torque_demand"]
    m_yaw = float(agent.kM @ t[0])
    assert abs(m_yaw) < 2.0  # [N m]
    assert t[0].sum() == pytest.approx(td, abs=0.01 * td + 1.0)
    # unconstrained: the longitudinal balance holds and the split is the economy split
    assert t[0] == pytest.approx(d["te"], abs=0.02 * td + 1.0)
    # below the reference speed the MPC adds torque to the driver's demand
    agent.reset()
    slow = dict(o, speed=speed - 1.0)
    t_slow, _ = agent.solve(slow)
    assert t_slow[0].sum() > td + 10.0


def test_kernel_writes_only_the_fixed_sparsity_pattern(env, base_obs):
    agent = MPC(env)
    rng = np.random.default_rng(2)
    pat_p = np.zeros((agent.nz, agent.nz), bool)
    pat_p[agent._p_rows, agent._p_cols] = True
    pat_a = np.zeros((agent.n_con, agent.nz), bool)
    pat_a[agent._a_rows, agent._a_cols] = True
    for k in range(10):
        o = random_state(S.decode(np.asarray(base_obs[k], float), agent.obs_scales), rng)
        d = agent.qp_data(o)
        assert not np.any(np.triu(d["P"])[~pat_p])
        assert not np.any(d["A"][~pat_a])
        assert np.allclose(d["P"], d["P"].T)
        assert np.all(np.linalg.eigvalsh(d["P"][:agent.nt, :agent.nt]) > 0)


def test_bind_reads_the_new_env():
    from otd_gym.params import VehicleParams

    a = MPC(gym.make(LC))
    heavy = gym.make(LC, vehicle=VehicleParams(mass=1600.0))
    a.bind(heavy)
    assert a.m == 1600.0
    assert np.array_equal(a.obs_scales, heavy.unwrapped.obs_scales)


def test_lane_change_beats_otd_yaw_rate_tracking():
    """The headline case (mu 0.55, 40 km/h): lower yaw-rate RMSE than OTD, no larger peak
    sideslip, the speed held."""
    env = gym.make(LC)
    mpc = evaluate(MPC(env), LC, {})["mean"]
    otd = evaluate("otd", LC, {})["mean"]
    assert mpc["yaw_rate_rmse"] < otd["yaw_rate_rmse"]
    assert mpc["max_abs_sideslip_rad"] <= otd["max_abs_sideslip_rad"]
    assert mpc["speed_rmse_kmh"] <= otd["speed_rmse_kmh"] + 1.0
    assert mpc["trace_valid"]


def lane_change_figures(mu: float, speed_kmh: float) -> tuple[dict, dict]:
    kw = {"mu": mu, "speed_kmh": speed_kmh}
    return evaluate("mpc", LC, kw)["mean"], evaluate("otd", LC, kw)["mean"]


def test_low_mu_lane_change_yaw_rate_at_least_otd():
    """mu 0.4, 50 km/h: the tyres saturate (the reference at mu g / u); the prediction
    follows the friction the car reads, so the yaw rate is tracked at least as well as
    OTD's (it was 0.0460 rad/s against OTD's 0.0321 with a model linearised once)."""
    mpc, otd = lane_change_figures(0.4, 50.0)
    assert mpc["yaw_rate_rmse"] <= otd["yaw_rate_rmse"]
    assert mpc["trace_valid"] and mpc["speed_rmse_kmh"] <= otd["speed_rmse_kmh"] + 1.0


@pytest.mark.slow
@pytest.mark.parametrize("mu", [0.3, 0.4, 0.55])
@pytest.mark.parametrize("speed_kmh", [40.0, 50.0, 60.0])
def test_low_mu_lane_changes_yaw_rate_at_least_otd(mu, speed_kmh):
    mpc, otd = lane_change_figures(mu, speed_kmh)
    assert mpc["yaw_rate_rmse"] <= otd["yaw_rate_rmse"]
    assert mpc["max_abs_sideslip_rad"] < 0.05  # kept control


def test_prediction_stiffness_follows_the_road_friction(env, base_obs):
    """The small-angle cornering stiffness ``B_0 C Fz`` is the tyre's (the same on every
    road); at a slip angle of 0.04 rad the tyres of a mu 0.3 road are past their peak
    (no stiffness left) while dry ones are still nearly linear."""
    agent = MPC(env)
    o = straight(agent, S.decode(np.asarray(base_obs[0], float), agent.obs_scales), 11.1)
    for w in S.WHEELS:
        o[f"slip_ratio_{w}"] = 0.0
    fz = np.array([o[f"load_{w}"] for w in S.WHEELS])
    c0 = agent.cfg.tyre.by * agent.cfg.tyre.cy * fz
    cf = {}
    for mu, alpha in ((0.3, 0.0), (1.0, 0.0), (0.3, 0.04), (1.0, 0.04)):
        agent.reset()
        oo = dict(o)
        for w in S.WHEELS:
            oo[f"mu_{w}"] = mu
            oo[f"slip_angle_{w}"] = alpha
        oo["steer"] = oo["steer_0.25s"] = oo["steer_0.5s"] = alpha  # the car holds it
        cf[mu, alpha] = agent.qp_data(oo)["cf"]
    assert cf[0.3, 0.0] == pytest.approx(c0[:2].sum(), rel=0.02)
    assert cf[1.0, 0.0] == pytest.approx(c0[:2].sum(), rel=0.02)
    assert cf[1.0, 0.04] > 0.6 * c0[:2].sum()
    assert cf[0.3, 0.04] < 0.05 * c0[:2].sum()


@pytest.mark.parametrize("row, before", [("split_mu_brake", 0.00074), ("split_mu_accel", 0.00022)])
def test_split_mu_straight_line_yaw_rate_at_least_otd(row, before):
    """Dry left / snow right, braking 80-10 km/h at 4 m/s^2 (no regeneration) or
    accelerating 10-80 km/h at 3 m/s^2: beyond the snow side's grip, so the demand and the
    reference speed are out of reach. With the reach taken out of the demand and the
    speed term, and the yaw weighted high while the tyres have lateral room, the car goes
    straight at least as well as OTD's (``before``: the yaw-rate RMSE with one weight and
    the unreachable demand priced, against OTD's 0.00008 / 0.00004 rad/s)."""
    from otd_gym.scenario_table import scenarios

    sc = next(s for s in scenarios() if s.name == row)
    mpc = evaluate("mpc", sc.env_id, sc.env_kwargs)["mean"]
    otd = evaluate("otd", sc.env_id, sc.env_kwargs)["mean"]
    assert mpc["yaw_rate_rmse"] <= otd["yaw_rate_rmse"] < before / 5.0


def test_yaw_weight_falls_with_the_lateral_friction_utilisation(env, base_obs):
    """``q_r`` on a straight road (no lateral acceleration, none in the reference over the
    horizon), ``q_r_sat`` at ``a_y = mu g``, and the reference's lateral acceleration over
    the horizon (the steer preview) lowers it before the car corners."""
    agent = MPC(env)
    o = straight(agent, S.decode(np.asarray(base_obs[0], float), agent.obs_scales), 11.1)
    mu = float(o["mu_fl"])
    d = agent.qp_data(o)
    assert d["eta"] == 0.0 and d["q_r_eff"] == pytest.approx(agent.q_r)
    agent.reset()
    d = agent.qp_data(dict(o, accel_y=mu * 9.81))
    assert d["eta"] == 1.0 and d["q_r_eff"] == pytest.approx(agent.q_r_sat)
    agent.reset()
    d = agent.qp_data(dict(o, **{"steer_0.5s": 0.02}))  # straight now, a curve 0.5 s ahead
    assert 0.1 < d["eta"] < 1.0 and agent.q_r_sat < d["q_r_eff"] < agent.q_r


def test_unreachable_demand_does_not_buy_torque_against_the_yaw(env, base_obs):
    """Braking beyond the wheels' reach on a split road (dry left, snow right; the reference
    decelerating at 4 m/s^2): the demand and the reference count only as far as the bounds
    reach, so the dry side brakes as far as the snow side allows without a yaw moment (the
    model of one weight and the plain demand braked it further: 137 N m of yaw moment)."""
    agent = MPC(env)
    o = straight(agent, S.decode(np.asarray(base_obs[0], float), agent.obs_scales), 20.0)
    for w in ("fr", "rr"):
        o[f"mu_{w}"] = 0.3
    for w in ("fl", "rl"):
        o[f"mu_{w}"] = 1.0
    o.update({"speed_ref_0.5s": 18.0, "speed_ref_1s": 16.0, "speed_ref_2s": 12.0})
    o["driver_torque_demand"] = -4000.0
    o["regen"] = 0.0
    t, d = agent.solve(o)
    lo0, _ = agent.applied_bounds(d)
    assert lo0.sum() > -4000.0  # out of reach
    snow = -(lo0[1] + lo0[3])  # [N m] what the snow side can brake
    assert lo0[0] + lo0[2] < -1.2 * snow  # the dry side could brake more
    assert abs(float(agent.kM @ t[0])) < 0.05 * abs(float(agent.kM @ lo0))
    assert t[0].sum() < -0.95 * 2.0 * snow  # and the yaw-neutral braking is given


@pytest.mark.parametrize("kwargs, name", [
    ({"horizon_s": 0.1}, "horizon_s"), ({"horizon_s": "long"}, "horizon_s"),
    ({"n_steps": 1}, "n_steps"), ({"n_steps": 2.5}, "n_steps"), ({"n_blocks": 0}, "n_blocks"),
    ({"n_blocks": 20}, "n_blocks"), ({"q_r": 0.0}, "q_r"), ({"q_beta": -1.0}, "q_beta"),
    ({"lam_e": float("nan")}, "lam_e"), ({"q_u": True}, "q_u"), ({"n_facets": 7}, "n_facets"),
    ({"n_facets": 2}, "n_facets"), ({"rho_slack": 0.0}, "rho_slack"), ({"q_r_sat": 0.0}, "q_r_sat"),
    ({"band_kmh": -1.0}, "band_kmh"), ({"rho_u": float("inf")}, "rho_u"),
])
def test_bad_kwargs_are_named_errors(env, kwargs, name):
    with pytest.raises(ValueError, match=name) as exc:
        MPC(env, **kwargs)
    value = next(iter(kwargs.values()))
    assert repr(value) in str(exc.value) and ("allowed" in str(exc.value))
    with pytest.raises(TypeError):
        MPC(env, horizon=0.5)


def test_one_car_only(env, base_obs):
    agent = MPC(env)
    a, _ = agent.predict(np.stack([base_obs[0]]))
    assert a.shape == (1, 4)
    with pytest.raises(ValueError, match="one car"):
        agent.predict(np.stack([base_obs[0], base_obs[1]]))
