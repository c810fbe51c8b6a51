"""OTD acts on every car of a batch in one compiled call (``otd_allocate_batch`` on the rows
decoded at once), bit-identical to one ``otd_allocate`` call per car."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import otd_gym  # noqa: F401


def _random_rows(env, n: int, seed: int) -> np.ndarray:
    """``n`` observations of a lane change driven by OTD, each perturbed at random (every field,
    so inputs a car never sees are in the batch too)."""
    from baselines.otd import OTD

    otd = OTD(env.unwrapped)
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    for _ in range(n - 1):
        obs, *_ = env.step(otd.predict(obs)[0])
        rows.append(obs)
    rng = np.random.default_rng(seed)
    x = np.array(rows, np.float32)
    return (x + rng.normal(0, 0.2, x.shape) * rng.integers(0, 2, x.shape)).astype(np.float32)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batched_otd_equals_one_call_per_car_to_the_bit(seed):
    from baselines.otd import OTD, decode_rows
    from otd_gym.envs import spaces as S

    env = gym.make("otd_gym/EVLaneChange-v0", mu=0.55, preview=True)
    rows = _random_rows(env, 64, seed)
    for w in (None, 0.3):
        otd = OTD(env.unwrapped, w=w)
        batched = otd.predict(rows)[0]
        per_car = otd.predict_per_car(rows)[0]
        assert batched.dtype == per_car.dtype == np.float32 and batched.shape == (64, 4)
        assert batched.tobytes() == per_car.tobytes()
        assert otd.predict(rows[5])[0].tobytes() == per_car[5].tobytes()
    o, one = decode_rows(rows, otd.obs_scales), S.decode(rows[7], otd.obs_scales)
    assert o["load"][7].tolist() == [one[f"load_{w}"] for w in S.WHEELS] and o["regen"][7] == (one["regen"] > 0.5)




def test_a_subclass_with_its_own_wheel_torques_keeps_the_per_car_path():
    from baselines.otd import OTD, OTDExact

    env = gym.make("otd_gym/EVLaneChange-v0", mu=0.55)
    rows = _random_rows(env, 3, 0)
    exact = OTDExact(env.unwrapped)
    calls = []
    orig = OTDExact.wheel_torques

    def counting(self, o):
        calls.append(1)
        return orig(self, o)

    exact.wheel_torques = counting.__get__(exact)
    assert type(exact).wheel_torques is not OTD.wheel_torques
    a = exact.predict(rows)[0]
    assert a.shape == (3, 4) and len(calls) == 3  # one SLSQP per car
