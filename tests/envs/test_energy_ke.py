"""``energy_kJ_ke``: battery energy plus the kinetic energy the car is short of the trace's
end speed, at 100 % (``otd_gym.metrics``): a manoeuvre cannot be won by ending slower."""

from __future__ import annotations

import csv

import gymnasium as gym
import numpy as np
import pytest

import otd_gym  # noqa: F401
from otd_gym.envs.ev_env import EVEnv
from otd_gym.params import VehicleParams


def _drive(action: float, **kw) -> tuple[dict, EVEnv]:
    env = gym.make("otd_gym/EVLaneChange-v0", **kw)
    env.reset(seed=0)
    done, info = False, {}
    while not done:
        _, _, te, tr, info = env.step(np.full(4, action))
        done = te or tr
    return info["episode_metrics"], env.unwrapped


def test_coasting_pays_the_speed_it_gave_up():
    m, env = _drive(0.0)
    veh = VehicleParams()
    core = env.core
    st = core.state[0]
    from otd_gym.physics import vehicle as V

    u_end = float(st[V.S_U])
    v_ref = float(core.vref[0, int(core.kidx[0])])
    assert u_end < v_ref - 0.5  # 5 s without torque: the car has slowed
    # the translational part alone, at least: m (v_ref^2 - u^2) / 2
    assert m["energy_kJ_ke"] - m["energy_kJ"] > 0.5 * veh.mass * (v_ref**2 - u_end**2 - float(st[V.S_V]) ** 2) / 1e3
    assert m["energy_kJ_ke"] - m["energy_kJ"] == pytest.approx(core.kinetic_shortfall(0) / 1e3, rel=1e-12)
    # the wheels add J_w (v_ref/r_w)^2 / 2 - J_w omega^2 / 2 each: a few per cent on top
    assert core.kinetic_shortfall(0) < 1.1 * 0.5 * veh.mass * (v_ref**2 - u_end**2)


def test_ending_faster_is_a_credit():
    m, _ = _drive(1.0)  # full drive: far above the trace at the end
    assert m["energy_kJ_ke"] < m["energy_kJ"]


def test_on_the_trace_the_two_energies_agree():
    """OTD follows the trace: at the end it is within the band, so the shortfall is a small
    fraction of the energy driven."""
    from otd_gym.evaluate import evaluate

    m = evaluate("otd", "otd_gym/EVLaneChange-v0", {}, episodes=1, seed=0)["mean"]
    assert abs(m["energy_kJ_ke"] - m["energy_kJ"]) < 0.05 * m["energy_kJ"]


def test_a_resumed_csv_keeps_its_columns(tmp_path):
    """A metric added since a run began does not shift the values of a resumed run's
    evaluations.csv under another column's name."""
    from agents.training.callbacks import append_row

    path = tmp_path / "evaluations.csv"
    append_row(path, ["timesteps", "energy_kJ", "wh_per_km"], [1, 2.0, 3.0])
    append_row(path, ["timesteps", "energy_kJ", "energy_kJ_ke", "wh_per_km"], [2, 4.0, 5.0, 6.0])
    rows = list(csv.reader(path.open()))
    assert rows == [["timesteps", "energy_kJ", "wh_per_km"], ["1", "2.0", "3.0"], ["2", "4.0", "6.0"]]
