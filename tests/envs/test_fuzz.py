"""Every registered id survives every valid action and behaves like a Gymnasium env.

The fuzz drives each id in ``gym.registry`` under ``otd_gym/`` with random, zero,
full-drive (+1), full-brake (-1) and alternating actions, in the single env, in
``gym.make_vec``'s sync vector env and in the native vector env: no step raises, every
observation lies in the observation space, every reward is finite, and the step that ends
an episode (the scenario's end, a loss of control, or a ``max_episode_steps`` truncation)
carries ``episode_metrics``. The default run keeps the episodes short (a window, a
TimeLimit); the whole NEDC and the built-in roads with zero and brake actions are slow.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import otd_gym  # noqa: F401
from otd_gym.metrics import METRIC_KEYS

IDS = sorted(k for k in gym.registry if k.startswith("otd_gym/"))
# per id: keywords and max_episode_steps that keep an episode to a few hundred steps (None:
# the scenario itself ends within them); an id missing here fails test_every_id_is_fuzzed
SHORT: dict[str, tuple[dict, int | None]] = {
    "otd_gym/EVCycle-v0": ({"window_s": 4.0}, None),
    "otd_gym/EVLaneChange-v0": ({}, None),
    "otd_gym/EVDoubleLaneChange-v0": ({}, None),
    "otd_gym/EVSineWithDwell-v0": ({}, None),
    "otd_gym/EVRoute-v0": ({"route": "random"}, 200),
    "otd_gym/EVMixture-v0": ({}, 300),
}
PATTERNS = ("random", "zero", "drive", "brake", "alternate")
SEEDS = {"random": (0, 1, 2, 3), "zero": (0, 1), "drive": (0, 1), "brake": (0, 1), "alternate": (0, 1)}
MANOEUVRE_IDS = {"otd_gym/EVLaneChange-v0", "otd_gym/EVDoubleLaneChange-v0", "otd_gym/EVSineWithDwell-v0"}


def action(pattern: str, k: int, rng: np.random.Generator, shape: tuple[int, ...] = (4,)) -> np.ndarray:
    """The k-th action of a pattern; ``alternate`` flips a full left/right split every step."""
    if pattern == "random":
        return rng.uniform(-1.0, 1.0, shape).astype(np.float32)
    if pattern == "alternate":
        a = np.array([1.0, -1.0, 1.0, -1.0], np.float32) * (1 if k % 2 == 0 else -1)
        return np.broadcast_to(a, shape).copy()
    value = {"zero": 0.0, "drive": 1.0, "brake": -1.0}[pattern]
    return np.full(shape, value, np.float32)


def check_metrics(m: dict) -> None:
    """An episode's metrics: every key, finite energy and distance, a bool trace flag."""
    assert set(METRIC_KEYS) <= set(m), set(METRIC_KEYS) - set(m)
    assert math.isfinite(m["energy_kJ"]) and math.isfinite(m["distance_km"]) and m["distance_km"] >= 0
    assert isinstance(m["trace_valid"], bool)
    for key in METRIC_KEYS:
        assert not (isinstance(m[key], float) and math.isinf(m[key])), key  # NaN = not available, never inf


def run_single(env: gym.Env, pattern: str, seed: int, limit: int) -> tuple[int, bool, bool, dict]:
    """One episode; every step checked. Returns (steps, terminated, truncated, last info)."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    assert env.observation_space.contains(obs)
    for k in range(limit):
        obs, reward, term, trunc, info = env.step(action(pattern, k, rng))
        assert env.observation_space.contains(obs), (k, obs)
        assert isinstance(reward, float) and math.isfinite(reward), (k, reward)
        if term or trunc:
            return k + 1, term, trunc, info
        assert "episode_metrics" not in info
    raise AssertionError(f"no episode end within {limit} steps")


def test_every_id_is_fuzzed():
    assert IDS and set(IDS) == set(SHORT), f"registered {IDS}; fuzzed {sorted(SHORT)}"


@pytest.mark.parametrize("pattern", PATTERNS)
@pytest.mark.parametrize("env_id", IDS)
def test_single_env_never_raises_and_ends_with_metrics(env_id, pattern):
    kwargs, max_steps = SHORT[env_id]
    env = gym.make(env_id, max_episode_steps=max_steps, **kwargs)
    for seed in SEEDS[pattern]:
        n, term, trunc, info = run_single(env, pattern, seed, 2000)
        check_metrics(info["episode_metrics"])
        assert set(info["energy_audit"]) >= {"battery", "residual"}
        if trunc and (max_steps is None or n < max_steps):  # the scenario's own end
            assert n == int(env.unwrapped.core.length[0])
        if max_steps is not None:
            assert n <= max_steps
        if env_id in MANOEUVRE_IDS:
            assert info["manoeuvre_metrics"]
    env.close()


@pytest.mark.parametrize("mode", ["sync", "vector_entry_point"])
@pytest.mark.parametrize("env_id", IDS)
def test_vector_envs_never_raise_and_end_with_metrics(env_id, mode):
    """Both vector envs, each pattern on 3 cars until every car has ended an episode: each
    ending car's slot of ``episode_metrics`` is filled (its ``_episode_metrics`` mask set)."""
    kwargs, max_steps = SHORT[env_id]
    n = 3
    for pattern in PATTERNS:
        venv = gym.make_vec(env_id, num_envs=n, vectorization_mode=mode, max_episode_steps=max_steps, **kwargs)
        rng = np.random.default_rng(7)
        obs, _ = venv.reset(seed=11)
        ended = np.zeros(n, bool)
        for k in range(2000):
            obs, reward, term, trunc, info = venv.step(action(pattern, k, rng, (n, 4)))
            assert obs.shape == (n, venv.single_observation_space.shape[0])
            assert np.all(np.abs(obs) <= venv.single_observation_space.high) and np.isfinite(reward).all()
            done = term | trunc
            if done.any():
                np.testing.assert_array_equal(info["_episode_metrics"], done)
                for i in np.flatnonzero(done):
                    check_metrics({key: (bool(v[i]) if v.dtype == bool else float(v[i]))
                                   for key, v in info["episode_metrics"].items() if not key.startswith("_")})
                ended |= done
            if ended.all():
                break
        assert ended.all(), f"{pattern}: cars {np.flatnonzero(~ended)} never ended an episode"
        venv.close()


@pytest.mark.parametrize("env_id", IDS)
def test_time_limit_truncation_carries_episode_metrics(env_id):
    """``gym.make(..., max_episode_steps=N)`` truncates at step N with the metrics of the N
    steps, and the native vector env with ``max_episode_steps=N`` gives the same figures;
    a TimeLimit added by hand does the same."""
    kwargs, _ = SHORT[env_id]
    n_steps = 25
    env = gym.make(env_id, max_episode_steps=n_steps, **kwargs)
    n, term, trunc, info = run_single(env, "drive", 3, n_steps)
    assert (n, term, trunc) == (n_steps, False, True)
    m = info["episode_metrics"]
    check_metrics(m)
    assert info["time_s"] == pytest.approx(n_steps * env.unwrapped.core.cfg.control_dt)
    if env_id in MANOEUVRE_IDS:
        assert info["manoeuvre_metrics"]
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.unwrapped.step(np.zeros(4, np.float32))

    by_hand = gym.wrappers.TimeLimit(gym.make(env_id, **kwargs).unwrapped, n_steps)
    _, _, trunc2, info2 = run_single(by_hand, "drive", 3, n_steps)
    assert trunc2 and info2["episode_metrics"]["energy_kJ"] == m["energy_kJ"]

    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", max_episode_steps=n_steps,
                        **kwargs)
    venv.reset(seed=[3, 4])
    for _ in range(n_steps):
        _, _, vterm, vtrunc, vinfo = venv.step(np.ones((2, 4), np.float32))
    assert not vterm.any() and vtrunc.all()
    for key in ("energy_kJ", "distance_km", "speed_rmse_kmh", "yaw_rate_rmse"):
        assert vinfo["episode_metrics"][key][0] == pytest.approx(m[key], rel=1e-12, abs=1e-12), key


def test_native_vector_env_refuses_a_bad_max_episode_steps():
    for bad in (0, 2.5, True, "10"):
        with pytest.raises(ValueError, match=r"max_episode_steps = .*allowed: None or an integer >= 1"):
            gym.make_vec("otd_gym/EVLaneChange-v0", num_envs=2, vectorization_mode="vector_entry_point",
                         max_episode_steps=bad)


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env_with_render_modes(env_id):
    """Gymnasium's checker on every id, its render check included (it makes the env again in
    each of the metadata's render modes); ``rgb_array`` gives a frame."""
    kwargs, _ = SHORT[env_id]
    env = gym.make(env_id, **kwargs)
    check_env(env.unwrapped)
    assert set(env.metadata["render_modes"]) == {"human", "rgb_array"}
    for mode in env.metadata["render_modes"]:
        gym.make(env_id, render_mode=mode, **kwargs).close()
    env = gym.make(env_id, render_mode="rgb_array", **kwargs)
    env.reset(seed=0)
    env.step(np.zeros(4, np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()


@pytest.mark.parametrize("bad", [0.5, np.float32(1.0), [0.5], np.zeros((1, 4)), np.zeros(3), np.zeros(5)])
def test_an_action_of_another_shape_is_refused(bad):
    """The action is 4 numbers: a scalar is not broadcast to the four wheels, a (1, 4) array
    is not flattened; the error names the action, its shape and what is allowed."""
    env = gym.make("otd_gym/EVLaneChange-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action = .*\(.*\); allowed: 4 numbers \(FL, FR, RL, RR\) in \[-1, 1\], "
                                         r"shape \(4,\)"):
        env.unwrapped.step(bad)
    if np.ndim(bad) == 0:
        with pytest.raises(ValueError, match="a scalar, not broadcast"):
            env.unwrapped.step(bad)
    env.unwrapped.step(np.zeros(4))  # the refused actions stepped nothing: the episode goes on
    assert env.unwrapped.core.kidx[0] == 1
    venv = gym.make_vec("otd_gym/EVLaneChange-v0", num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    for wrong in (0.5, np.zeros(4), np.zeros((1, 4)), np.zeros((2, 3))):
        with pytest.raises(ValueError, match=r"actions of shape .*; allowed: numbers of shape \(2, 4\)"):
            venv.step(wrong)


def test_sine_with_dwell_loss_of_control_ends_with_what_was_reached():
    """Random torques spin the car before COS + 1 s (the episode terminates): the ratios the
    run never reached are NaN and fail, ``complete`` is False; BOS and COS are the commanded
    steer's (5 % of its peak: COS - BOS = 1/f + dwell - 2 asin(0.05) / (2 pi f))."""
    env = gym.make("otd_gym/EVSineWithDwell-v0")
    man = env.unwrapped.task.manoeuvre
    seen = 0
    for seed in range(4):
        n, term, _, info = run_single(env, "random", seed, 2000)
        mm = info["manoeuvre_metrics"]
        if not term:
            continue
        seen += 1
        assert info["time_s"] < mm["cos"] + 1.0
        assert math.isnan(mm["ratio_1s"]) and math.isnan(mm["ratio_1_75s"])
        assert not (mm["passed_ratio_1s"] or mm["passed_ratio_1_75s"] or mm["passed"] or mm["complete"])
        width = 1 / man.freq_hz + man.dwell - 2 * math.asin(0.05) / (2 * math.pi * man.freq_hz)
        assert mm["cos"] - mm["bos"] == pytest.approx(width, abs=0.02)
    assert seen >= 2, "random torques should lose control in most episodes"


@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
def test_many_seeds_of_random_actions(env_id):
    """Random torques over 40 seeds in the single env and 16 cars of the native vector env
    (each through 2 episodes): no step raises, every end carries metrics."""
    kwargs, max_steps = SHORT[env_id]
    env = gym.make(env_id, max_episode_steps=max_steps, **kwargs)
    for seed in range(100, 140):
        check_metrics(run_single(env, "random", seed, 2000)[3]["episode_metrics"])
    n = 16
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", max_episode_steps=max_steps,
                        **kwargs)
    rng = np.random.default_rng(5)
    venv.reset(seed=200)
    ends = np.zeros(n, int)
    for _ in range(5000):
        obs, reward, term, trunc, info = venv.step(rng.uniform(-1, 1, (n, 4)).astype(np.float32))
        assert np.isfinite(obs).all() and np.isfinite(reward).all()
        done = term | trunc
        if done.any():
            np.testing.assert_array_equal(info["_episode_metrics"], done)
            assert np.isfinite(info["episode_metrics"]["energy_kJ"][done]).all()
        ends += done
        if (ends >= 2).all():
            break
    assert (ends >= 2).all()


@pytest.mark.slow
@pytest.mark.parametrize("pattern", ["zero", "brake"])
@pytest.mark.parametrize("env_id, kwargs", [
    ("otd_gym/EVCycle-v0", {}),  # the whole NEDC, 59,000 steps
    ("otd_gym/EVCycle-v0", {"cycle": "ece15"}),
    ("otd_gym/EVRoute-v0", {"route": "urban"}),
    ("otd_gym/EVRoute-v0", {"route": "rural"}),
    ("otd_gym/EVRoute-v0", {"route": "motorway"}),
])
def test_whole_scenarios_with_zero_or_brake_action_end_with_metrics(env_id, kwargs, pattern):
    """A car that never drives reaches the scenario's last step (truncated, not terminated)
    with its metrics: it leaves the trace, and without tractive work (ER = -100 %) J2951's
    EER is NaN (undefined), not a ZeroDivisionError."""
    env = gym.make(env_id, **kwargs)
    n, term, trunc, info = run_single(env, pattern, 0, 200_000)
    assert trunc and not term and n == int(env.unwrapped.core.length[0])
    m = info["episode_metrics"]
    check_metrics(m)
    assert not m["trace_valid"] and m["er_pct"] == -100.0 and math.isnan(m["eer_pct"])
