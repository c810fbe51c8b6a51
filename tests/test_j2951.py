"""SAE J2951 drive-quality ratings on synthetic traces with closed-form answers."""

from __future__ import annotations

import numpy as np
import pytest

from otd_gym.metrics import J2951_KEYS, j2951_ratings

DT = 0.02


def trapezoid(v_max: float = 15.0, accel: float = 1.0, cruise_s: float = 20.0) -> np.ndarray:
    """Rest, ramp up, cruise, ramp down, rest [m/s] on the DT grid."""
    ramp = np.arange(0.0, v_max, accel * DT)
    return np.concatenate([np.zeros(100), ramp, np.full(int(cruise_s / DT), v_max), ramp[::-1], np.zeros(100)])


def test_identical_traces_rate_zero():
    v = trapezoid()
    r = j2951_ratings(DT, v, v, 150.0, 0.0, 0.4, 1200.0)
    assert set(r) == set(J2951_KEYS)
    for k in J2951_KEYS:
        assert r[k] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("k", [0.98, 1.03])
def test_uniformly_scaled_speed_pure_inertia(k):
    """With no road load, v_d = k v_t scales distance and ASC by k and inertial work (then
    also the cycle energy) by k^2: DR = ASCR = k - 1, IWR = ER = k^2 - 1, EER = 1 - 1/k."""
    v = trapezoid()
    r = j2951_ratings(DT, k * v, v, 0.0, 0.0, 0.0, 1200.0)
    assert r["dr_pct"] == pytest.approx(100 * (k - 1), rel=1e-9)
    assert r["ascr_pct"] == pytest.approx(100 * (k - 1), rel=1e-9)
    assert r["iwr_pct"] == pytest.approx(100 * (k * k - 1), rel=1e-9)
    assert r["er_pct"] == pytest.approx(100 * (k * k - 1), rel=1e-9)
    assert r["eer_pct"] == pytest.approx(100 * (1 - 1 / k), rel=1e-9)


def test_constant_speed_offset():
    """Cruising 0.5 m/s above a constant 20 m/s target: RMSSE 1.8 km/h, DR +2.5 %, ER from
    the road load alone, no acceleration (ASCR and IWR undefined: NaN)."""
    v = np.full(3000, 20.0)
    f0, f2 = 150.0, 0.4
    r = j2951_ratings(DT, v + 0.5, v, f0, 0.0, f2, 1200.0)
    assert r["rmsse_kmh"] == pytest.approx(1.8, rel=1e-9)
    assert r["dr_pct"] == pytest.approx(2.5, rel=1e-9)
    ce_ratio = (f0 + f2 * 20.5**2) * 20.5 / ((f0 + f2 * 20.0**2) * 20.0)
    assert r["er_pct"] == pytest.approx(100 * (ce_ratio - 1), rel=1e-9)
    assert np.isnan(r["ascr_pct"]) and np.isnan(r["iwr_pct"])


def test_braking_harder_than_the_target_adds_no_tractive_energy():
    """Only positive tractive work counts: braking twice as hard leaves the inertial work
    unchanged, and the absolute speed change too (15 m/s up and 15 m/s down either way);
    the car covers less distance while braking."""
    v = trapezoid(accel=1.0)
    ramp_fast = np.arange(0.0, 15.0, 2.0 * DT)
    vd = np.concatenate([np.zeros(100), np.arange(0.0, 15.0, DT), np.full(1000, 15.0), ramp_fast[::-1],
                         np.zeros(100 + v.size - 200 - 750 - 1000 - ramp_fast.size)])
    r = j2951_ratings(DT, vd, v, 0.0, 0.0, 0.0, 1200.0)
    assert r["iwr_pct"] == pytest.approx(0.0, abs=0.2)
    assert r["ascr_pct"] == pytest.approx(0.0, abs=0.5)
    assert r["dr_pct"] < 0


def test_no_tractive_work_rates_eer_nan_and_never_raises():
    """A car that stood still (or braked from the start) against a trace did no tractive work:
    CE_d = 0, so ER = -100 % and EER, whose denominator 1 + ER is then 0, is not defined (NaN,
    as a rating whose target is 0); DR is -100 % (no distance), ASCR and IWR -100 %."""
    v = trapezoid()
    r = j2951_ratings(DT, np.zeros_like(v), v, 150.0, 0.0, 0.4, 1200.0)
    assert r["er_pct"] == -100.0 and r["dr_pct"] == -100.0
    assert r["ascr_pct"] == -100.0 and r["iwr_pct"] == -100.0
    assert np.isnan(r["eer_pct"])


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="two 1-D arrays of one length"):
        j2951_ratings(DT, np.zeros(3), np.zeros(4), 0, 0, 0, 1.0)
    with pytest.raises(ValueError, match="dt = -1"):
        j2951_ratings(-1, np.zeros(3), np.zeros(3), 0, 0, 0, 1.0)


def _run_single(env_id, **kw):
    import gymnasium as gym

    import otd_gym  # noqa: F401

    env = gym.make(env_id, **kw)
    env.reset(seed=4)
    while True:
        _, _, term, trunc, info = env.step(np.full(4, 0.2, np.float32))
        if term or trunc:
            return info["episode_metrics"]


def test_env_rates_the_cycle_driven_and_not_the_manoeuvres():
    """The env's J2951 ratings are those of the speed it drove against its trace (the pure
    function on the recorded speeds); the lane change has none."""
    import gymnasium as gym

    import otd_gym  # noqa: F401

    env = gym.make("otd_gym/EVCycle-v0", window_s=30)
    env.reset(seed=4)
    u, vref = [env.unwrapped.core.state[0, 0]], [env.unwrapped.core.vref[0, 0]]
    while True:
        _, _, term, trunc, info = env.step(np.full(4, 0.2, np.float32))
        u.append(info["speed_mps"])
        vref.append(info["speed_ref_mps"])
        if term or trunc:
            break
    m = info["episode_metrics"]
    veh = env.unwrapped.core.cfg.vehicle
    expect = j2951_ratings(env.unwrapped.core.cfg.control_dt, np.array(u), np.array(vref),
                           veh.mass * 9.81 * veh.rolling_resistance, 0.0,
                           0.5 * veh.air_density * veh.drag_coefficient * veh.frontal_area, veh.mass)
    for k in J2951_KEYS:
        assert m[k] == pytest.approx(expect[k], rel=1e-3, abs=1e-6), k
    assert all(np.isfinite(m[k]) for k in ("er_pct", "dr_pct", "rmsse_kmh")) and m["rmsse_kmh"] > 0
    lc = _run_single("otd_gym/EVLaneChange-v0")
    assert all(np.isnan(lc[k]) for k in J2951_KEYS)


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_vector_env_reports_the_same_ratings(mode):
    import gymnasium as gym

    import otd_gym  # noqa: F401

    single = _run_single("otd_gym/EVCycle-v0", window_s=20)
    venv = gym.make_vec("otd_gym/EVCycle-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode=mode, window_s=20)
    venv.reset(seed=[4, 9])
    for _ in range(5000):
        _, _, term, trunc, infos = venv.step(np.full((2, 4), 0.2, np.float32))
        src = infos.get("final_info", infos) if mode == "SameStep" else infos
        if (term | trunc)[0]:
            got = {k: src["episode_metrics"][k][0] for k in J2951_KEYS}
            break
    for k in J2951_KEYS:
        assert got[k] == pytest.approx(single[k], rel=1e-9, abs=1e-12), k
