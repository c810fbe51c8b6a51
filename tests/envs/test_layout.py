"""The layout contract: the observation table, the compiled core and the info tables agree.

The observation is written by the kernel at the positions ``layout.O_*`` with the scales of
``layout.OBS_FIELDS``; these tests decode it with the table alone and compare every field
with the SI quantity its description names, read from the info dict, the state or the
scenario. A field added to the table but not to the kernel (or the reverse, or a field
written at another's position or with another scale) fails here.
"""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import otd_gym  # noqa: F401  (registers the ids)
from otd_gym.envs import core as C
from otd_gym.envs import layout as L
from otd_gym.envs import spaces as S
from otd_gym.envs.ev_env import INFO_SCALARS, INFO_VECTORS
from otd_gym.params import G
from otd_gym.physics import vehicle as V


def _expected_si(env, info) -> dict[str, float]:
    """The SI quantity each observation field's description names, from the info dict, the
    state and the scenario (never from the observation)."""
    u = env.unwrapped
    core, cfg = u.core, u.core.cfg
    dt = cfg.control_dt
    st = core.state[0]
    k = int(round(info["time_s"] / dt))  # the step index the observation belongs to

    def ahead(profile: np.ndarray, seconds: float) -> float:  # the nearest control step ahead
        return float(profile[min(k + round(seconds / dt), profile.size - 1)])

    q = {
        "speed": info["speed_mps"],
        "speed_ref": info["speed_ref_mps"],
        "speed_ref_0.5s": ahead(core.vref[0], 0.5),
        "speed_ref_1s": ahead(core.vref[0], 1.0),
        "speed_ref_2s": ahead(core.vref[0], 2.0),
        "steer": info["steer_rad"],
        "steer_0.25s": ahead(core.steer[0], 0.25),
        "steer_0.5s": ahead(core.steer[0], 0.5),
        "yaw_rate": info["yaw_rate"],
        "yaw_rate_ref": info["yaw_rate_ref"],
        "sideslip": info["sideslip"],
        "sideslip_ref": info["sideslip_ref"],
        "accel_x": info["longitudinal_accel"],
        "accel_y": info["lateral_accel"],
        "driver_torque_demand": info["driver_torque_demand_Nm"],
        "yaw_moment_demand": info["yaw_moment_demand_Nm"],
        "path_error": info["path_error_m"],
        "heading_error": info["yaw_angle"] - st[L.C_PSID],
        "regen": 1.0 if cfg.regen else 0.0,
        "time_left": core.length[0] * dt - info["time_s"],
    }
    for i, w in enumerate(L.WHEELS):
        q[f"wheel_speed_{w}"] = info["wheel_speed_radps"][i] * cfg.vehicle.wheel_radius
        q[f"slip_ratio_{w}"] = st[V.S_KAPPA + i]
        q[f"slip_angle_{w}"] = st[V.S_ALPHA + i]
        q[f"load_{w}"] = info["wheel_load_N"][i]
        q[f"mu_{w}"] = core.mu[0, i]
        q[f"motor_torque_max_{w}"] = info["motor_torque_max_Nm"][i]
        q[f"motor_regen_max_{w}"] = info["motor_regen_max_Nm"][i]
    return q


def _samples():
    """(env, obs, info) along two episodes that exercise every field: a cycle window on a
    road with a different mu under each wheel and friction braking, and a lane change
    (regenerative) with a left/right torque difference."""
    runs = [
        gym.make("otd_gym/EVCycle-v0", cycle="nedc", window_s=120, mu=[0.8, 0.7, 0.6, 0.5], regen=False),
        gym.make("otd_gym/EVLaneChange-v0"),
    ]
    for env in runs:
        obs, info = env.reset(seed=4)
        yield env, obs, info
        for n in range(1, 301):
            s = 0.2 * math.sin(0.05 * n)
            a = np.array([0.3 + s, 0.3 - s, -0.1 + s, 0.1 - s], np.float32)
            obs, _, te, tr, info = env.step(a)
            assert not te, "lost control: the samples would end early"
            if n % 10 == 0 or tr:
                yield env, obs, info
            if tr:
                break


def test_observation_size_comes_from_the_table():
    env = gym.make("otd_gym/EVLaneChange-v0")
    assert L.N_OBS == len(L.OBS_FIELDS) == env.observation_space.shape[0]
    assert env.unwrapped.core.obs.shape == (1, L.N_OBS)
    assert env.unwrapped.obs_scales.shape == (L.N_OBS,)
    assert S.OBS_FIELDS is L.OBS_FIELDS
    # the kernel's write positions cover every field exactly once (per-wheel blocks: 4)
    blocks = {L.O_WHEEL_SPEED, L.O_SLIP_RATIO, L.O_SLIP_ANGLE, L.O_LOAD, L.O_MU, L.O_TMAX, L.O_TGEN}
    # the look-ahead blocks (after the base fields): 3 times ahead, 4 distances ahead
    ahead = {L.O_PV_SPEED: 3, L.O_PV_BAND_LO: 3, L.O_PV_BAND_HI: 3, L.O_PV_CURV: 4, L.O_PV_MU: 4, L.O_PV_GRADE: 4}
    positions = []
    for name in dir(L):
        if name.startswith("O_"):
            j = getattr(L, name)
            positions += range(j, j + 4) if j in blocks else range(j, j + ahead[j]) if j in ahead else [j]
    assert sorted(positions) == list(range(L.N_OBS_PREVIEW))
    assert L.N_OBS_PREVIEW == L.N_OBS + len(L.PREVIEW_FIELDS) and min(ahead) == L.N_OBS


def test_obs_scales_are_the_tables():
    env = gym.make("otd_gym/EVCycle-v0", window_s=30)
    core = env.unwrapped.core
    veh = core.cfg.vehicle
    tpeak = float(core.cfg.motor.envelope[0].max())
    named = {"tpeak": tpeak, "td": 4.0 * tpeak * veh.gear_ratio, "fz": veh.mass * G / 4.0}
    for j, (name, scale, _, _) in enumerate(L.OBS_FIELDS):
        want = named[scale] if isinstance(scale, str) else scale
        assert env.unwrapped.obs_scales[j] == pytest.approx(want, rel=1e-12), name
    assert env.unwrapped.obs_scales is core.obs_scale  # the core divides by these very scales
    with pytest.raises(ValueError):
        env.unwrapped.obs_scales[0] = 1.0  # read-only: nobody rescales the kernel behind its back


def test_every_observation_field_decodes_to_the_si_quantity_it_names():
    names = [f[0] for f in L.OBS_FIELDS]
    clip = L.OBS_CLIP
    exercised = dict.fromkeys(names, 0.0)
    n = 0
    for env, obs, info in _samples():
        q = _expected_si(env, info)
        assert sorted(q) == sorted(names), "a table field without an SI source (or the reverse)"
        scales = env.unwrapped.obs_scales
        decoded = S.decode(obs, scales)
        for j, name in enumerate(names):
            want = min(max(q[name] / scales[j], -clip), clip)  # what the kernel must have written
            assert float(obs[j]) == pytest.approx(want, rel=1e-6, abs=1e-6), (name, info["time_s"])
            if abs(want) < clip:  # inside the bound the decoder gives the SI value back
                assert decoded[name] == pytest.approx(q[name], rel=1e-6, abs=1e-6 * scales[j]), name
            exercised[name] = max(exercised[name], abs(want))
        n += 1
    assert n >= 40
    idle = [name for name, m in exercised.items() if m < 1e-3]
    assert not idle, f"fields never away from 0 in the samples (the check would be blind): {idle}"


def test_info_tables_cover_the_info_vector_once():
    slots = [j for _, j in INFO_SCALARS]
    for _, j in INFO_VECTORS:
        slots += range(j, j + 4)
    assert sorted(slots) == list(range(L.N_INFO))


def test_the_renderer_reads_the_layout_without_loading_the_core():
    code = ("import sys, otd_gym.render; "
            "assert 'otd_gym.envs.core' not in sys.modules, 'render pulled in the core'")
    subprocess.run([sys.executable, "-c", code], check=True)
    # existing importers keep reading the layout through the core module
    assert (C.C_TD, C.I_DELTA, C.CP_TPEAK, C.REWARD_TERMS) == (L.C_TD, L.I_DELTA, L.CP_TPEAK, L.REWARD_TERMS)


def test_a_replaced_array_or_regen_flag_reaches_the_kernel():
    """The core caches its argument bundles; replacing an array (a new LQR gain table, as
    the yaw-controller tuning does) or switching ``cfg.regen`` must reach the next step."""
    acts = np.array([0.3, 0.1, 0.3, 0.1], np.float32)  # a left/right split: the car yaws

    def run(edit):
        env = gym.make("otd_gym/EVLaneChange-v0")
        env.reset(seed=0)
        edit(env.unwrapped.core)
        for _ in range(60):
            obs, _, _, _, info = env.step(acts)
        return obs, info

    obs0, info0 = run(lambda core: None)
    obs1, info1 = run(lambda core: setattr(core, "gains", np.zeros_like(core.gains)))
    assert info0["yaw_moment_demand_Nm"] != info1["yaw_moment_demand_Nm"]  # the feedback is gone
    assert info0["speed_mps"] == info1["speed_mps"]  # the plant saw the same torques
    obs2, _ = run(lambda core: setattr(core.cfg, "regen", False))
    assert obs0[L.O_REGEN] == 1.0 and obs2[L.O_REGEN] == 0.0
