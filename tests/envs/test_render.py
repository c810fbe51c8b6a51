"""Rendering of EVEnv: rgb_array frames, human mode headless, the render API contract."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import otd_gym  # noqa: F401  (registers the ids)
from otd_gym import render as R
from otd_gym.envs import core as C

LC = "otd_gym/EVLaneChange-v0"
ACTION = np.full(4, 0.2, np.float32)


def _frames(env, steps):
    env.reset(seed=0)
    first = env.render()
    for _ in range(steps):
        env.step(ACTION)
    return first, env.render()


def test_rgb_array_frame_is_uint8_hw3():
    env = gym.make(LC, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.ndim == 3 and frame.shape == (480, 640, 3)
    assert env.metadata["render_fps"] == pytest.approx(50.0)
    env.close()


def test_frame_changes_after_100_steps_and_path_is_recorded():
    env = gym.make(LC, render_mode="rgb_array")
    first, later = _frames(env, 100)
    assert first.shape == later.shape
    assert not np.array_equal(first, later)
    assert (first != later).any(axis=2).mean() > 0.005  # more than a few pixels moved
    assert len(env.unwrapped._path) == 101
    env.reset(seed=0)
    assert len(env.unwrapped._path) == 1  # reset starts a new history


def test_path_history_is_bounded():
    env = gym.make("otd_gym/EVCycle-v0", window_s=50.0, render_mode="rgb_array")
    env.reset(seed=0)
    n = env.unwrapped.path_history
    for _ in range(n + 100):
        *_, te, tr, _ = env.step(ACTION)
        if te or tr:
            break
    assert len(env.unwrapped._path) == n
    assert env.render().shape == (480, 640, 3)


def test_render_mode_none_returns_none_and_records_nothing():
    env = gym.make(LC)
    env.reset(seed=0)
    env.step(ACTION)
    assert env.unwrapped._path is None
    with pytest.warns(UserWarning, match="render_mode=None"):
        assert env.unwrapped.render() is None


def test_unknown_render_mode_raises_naming_the_allowed_modes():
    with pytest.raises(ValueError, match="render_mode.*None, 'human', 'rgb_array'"):
        gym.make(LC, render_mode="ascii")


def test_rendering_changes_no_step_or_reset_output():
    rng = np.random.default_rng(3)
    acts = rng.uniform(-1, 1, (150, 4)).astype(np.float32)
    outs = []
    for mode in (None, "rgb_array"):
        env = gym.make(LC, render_mode=mode)
        obs, info = env.reset(seed=4)
        seq = [obs, info["yaw_rate"]]
        for a in acts:
            obs, r, te, tr, info = env.step(a)
            seq += [obs, r, te, tr, info["x_m"], info["motor_torque_Nm"]]
            if mode is not None:
                env.render()
        outs.append(seq)
    assert len(outs[0]) == len(outs[1])
    assert all(np.array_equal(x, y) for x, y in zip(*outs))


def test_check_env_passes_with_render_check():
    env = gym.make(LC, render_mode="rgb_array")
    check_env(env.unwrapped)  # also makes and renders a "human" env (headless here)


def test_human_mode_headless_returns_none(monkeypatch):
    monkeypatch.setattr(R, "display_available", lambda: False)
    env = gym.make(LC, render_mode="human")
    env.reset(seed=0)
    for _ in range(3):
        env.step(ACTION)
    assert env.render() is None
    env.close()
    env.close()  # closing twice is harmless


def test_cones_are_drawn_as_orange_triangles():
    env = gym.make(LC, render_mode="rgb_array")
    env.reset(seed=0)
    plain = env.render()
    u = env.unwrapped
    x, y = u.core.info[0, C.I_X], u.core.info[0, C.I_Y]
    u.cones = np.array([[x + 5.0, y + 2.0], [x + 6.0, y - 2.0], [x + 500.0, y]])
    with_cones = env.render()
    orange = (with_cones[..., 0] > 240) & (np.abs(with_cones[..., 1].astype(int) - 140) < 10) & (
        with_cones[..., 2] < 20)
    assert orange.sum() > 20
    assert not np.array_equal(plain, with_cones)


def test_render_time(capsys):
    env = gym.make(LC, render_mode="rgb_array")
    _frames(env, 100)
    ts = []
    for _ in range(20):
        t0 = time.perf_counter()
        env.render()
        ts.append(time.perf_counter() - t0)
    with capsys.disabled():
        print(f"\n[EVEnv.render rgb_array 480x640] median {1e3 * np.median(ts):.2f} ms, "
              f"max {1e3 * max(ts):.2f} ms per frame")


def test_record_video_writes_a_file(tmp_path):
    pytest.importorskip("moviepy", reason="moviepy is not installed (RecordVideo needs it)")
    env = gym.wrappers.RecordVideo(gym.make(LC, render_mode="rgb_array"), video_folder=str(tmp_path),
                                   episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    for _ in range(50):
        env.step(ACTION)
    env.close()
    assert list(tmp_path.glob("*.mp4"))
