"""Rendering of EVEnv: rgb_array frames, human mode headless, the render API contract, the road
of a route."""

from __future__ import annotations

import math
import time

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import otd_gym  # noqa: F401  (registers the ids)
from otd_gym import render as R
from otd_gym.envs import core as C
from otd_gym.envs import layout as L
from otd_gym.physics import vehicle as V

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


def _print_frame_times(env, label, capsys):
    """Time 20 frames after 100 steps and print the median and the worst (a figure, not a bound)."""
    _frames(env, 100)
    ts = []
    for _ in range(20):
        t0 = time.perf_counter()
        env.render()
        ts.append(time.perf_counter() - t0)
    with capsys.disabled():
        print(f"\n[EVEnv.render rgb_array 480x640{label}] median {1e3 * np.median(ts):.2f} ms, "
              f"max {1e3 * max(ts):.2f} ms per frame")


def test_render_time(capsys):
    _print_frame_times(gym.make(LC, render_mode="rgb_array"), "", capsys)


def test_record_video_writes_a_file(tmp_path):
    pytest.importorskip("moviepy", reason="moviepy is not installed (RecordVideo needs it)")
    env = gym.wrappers.RecordVideo(gym.make(LC, render_mode="rgb_array"), video_folder=str(tmp_path),
                                   episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    for _ in range(50):
        env.step(ACTION)
    env.close()
    assert list(tmp_path.glob("*.mp4"))


# -- routes: the road drawn from the route's table ----------------------------------------------
ROUTE = "otd_gym/EVRoute-v0"


def _colour(frame, px, colour):
    """Whether the pixels at px (n, 2) all have exactly this colour."""
    ij = np.round(px).astype(int)
    return [tuple(int(c) for c in frame[j, i]) == colour for i, j in ij]


def _road_probes(env, ahead_m=(-7.0, -5.0, 5.0, 7.0)):
    """Pixels of points on the road near the car (0.9 m left and right of the centre line,
    inside the lane, clear of its markings) and off it (3 m out, beyond the edges), at
    stations ``ahead_m`` from the car's, taken from the road table; those outside the top
    view (or under its text bars) are left out."""
    u = env.unwrapped
    sm = u.core.sm[0]
    n, ds = int(sm[L.SM_PATH_N]), float(sm[L.SM_PATH_DX])
    table = u.core.path[0, :n * L.RT_N].reshape(n, L.RT_N)
    s = u.core.info[0, L.I_STATION] + np.array(ahead_m)
    pts = {}
    for name, off in (("on", (-0.9, 0.9)), ("off", (-3.0, 3.0))):
        rows = []
        for o in off:
            j = np.clip(np.round(s / ds).astype(int), 0, n - 1)
            psi = table[j, L.RT_PSI]
            rows.append(np.column_stack((table[j, L.RT_X] - o * np.sin(psi), table[j, L.RT_Y] + o * np.cos(psi))))
        st = u.core.state[0]
        px = u._renderer._px(np.concatenate(rows), float(st[V.S_X]), float(st[V.S_Y]))
        seen = (px[:, 0] >= 2) & (px[:, 0] <= 637) & (px[:, 1] >= 22) & (px[:, 1] <= 480 - 96 - 24)
        assert seen.sum() >= px.shape[0] // 2  # most probes inside the top view, off its bars
        pts[name] = px[seen]
    return pts


def test_route_frame_draws_the_road_where_a_cycle_frame_has_none():
    cyc = gym.make("otd_gym/EVCycle-v0", render_mode="rgb_array")
    cyc.reset(seed=0)
    plain = cyc.render()
    env = gym.make(ROUTE, route="urban", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (480, 640, 3)
    top = slice(20, 480 - 96 - 22)  # the top view without the overlay bars
    verge = (frame[top] == R.VERGE).all(axis=2)
    assert not (plain[top] == R.VERGE).all(axis=2).any()  # a cycle has no verge
    assert 0.3 < verge.mean() < 0.9  # the road is a lane across a verge
    probes = _road_probes(env, ahead_m=(5.0, 6.0, 7.0))  # the road starts under the car
    assert all(_colour(frame, probes["on"], R.BG_ROAD))  # the lane, both sides of the centre line
    assert all(_colour(frame, probes["off"], R.VERGE))  # beyond its edges


def test_route_render_inside_a_90_degree_turn_follows_the_road():
    from otd_gym.agent_registry import make_agent

    env = gym.make(ROUTE, route="urban", render_mode="rgb_array")
    u = env.unwrapped
    agent = make_agent("even", u)
    obs, _ = env.reset(seed=0)
    sm = u.core.sm[0]
    n, ds = int(sm[L.SM_PATH_N]), float(sm[L.SM_PATH_DX])
    psi = u.core.path[0, :n * L.RT_N].reshape(n, L.RT_N)[:, L.RT_PSI]
    mid_turn = np.flatnonzero(np.abs(psi - psi[0]) > math.pi / 4)[0] * ds  # half way round the first turn
    while u.core.info[0, L.I_STATION] < mid_turn:
        a, _ = agent.predict(obs, deterministic=True)
        obs, _, te, tr, _ = env.step(a)
        assert not (te or tr)
    heading = abs(u.core.info[0, L.I_PSI] - psi[0])
    assert math.radians(30) < heading < math.radians(60)  # inside the turn
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (480, 640, 3)
    probes = _road_probes(env, ahead_m=(-6.0, -4.5, 4.5, 6.0))  # before and after the car, along the bend
    assert all(_colour(frame, probes["on"], R.BG_ROAD))
    assert all(_colour(frame, probes["off"], R.VERGE))


def test_route_wet_stretch_is_tinted_only_when_the_road_sets_mu():
    from otd_gym.scenarios.routes import Route

    wet = Route("wet", np.array([0.0, 400.0]), np.zeros(2), mu=np.full(2, 0.5), speed_limit_kmh=np.full(2, 50.0))
    for mu, colour in ((None, R.WET_ROAD), (0.8, R.BG_ROAD)):  # mu=0.8 overrides the road's
        env = gym.make(ROUTE, route=wet, mu=mu, render_mode="rgb_array")
        env.reset(seed=0)
        for _ in range(50):
            env.step(ACTION)
        frame = env.render()
        probes = _road_probes(env, ahead_m=(4.5, 6.0))
        assert all(_colour(frame, probes["on"], colour))


def test_route_render_time(capsys):
    _print_frame_times(gym.make(ROUTE, route="urban", render_mode="rgb_array"), ", route urban", capsys)
