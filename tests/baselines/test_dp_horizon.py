"""The preview ``dp`` (``horizon_s``): a receding-horizon DP that knows the next H s of the trace."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import otd_gym  # noqa: F401  (registers the ids)
from baselines.dp import DP
from otd_gym.agent_registry import make_agent
from otd_gym.evaluate import evaluate, format_comparison, format_table

ENV = "otd_gym/EVCycle-v0"
ECE = {"cycle": "ece15"}  # 195 s


def test_a_horizon_beyond_the_trace_is_the_whole_trace_dp():
    """H >= the trace's length: the first window is the whole trace (the same band, grid,
    start, end and distance target), and a plan whose window reached the trace's end is
    not replanned, so the plan is the oracle's profile to the bit."""
    env = gym.make(ENV, **ECE)
    env.reset(seed=0)
    oracle = DP(env, cache=False).solution(0)
    preview = DP(env, horizon_s=400.0)
    plan = preview.plan(0)
    for f in ("t", "v", "v_ref", "lo", "hi", "coast"):
        assert np.array_equal(getattr(plan, f), getattr(oracle, f)), f
    assert plan.energy_J == oracle.energy_J and plan.lam == oracle.lam
    assert plan.distance_m == oracle.distance_m
    # driving it: the same plan all the way (no replan)
    core = env.unwrapped.core
    obs, _ = env.reset(seed=0)
    for _ in range(3000):
        obs, _, term, trunc, _ = env.step(preview.predict(obs)[0])
        assert preview.plan(0) is plan
        if term or trunc:
            break
    assert int(core.kidx[0]) > 2500


def test_a_horizon_beyond_the_trace_replays_as_the_whole_trace_dp(tmp_path):
    kw = dict(ECE)
    whole = evaluate(DP(None, cache=tmp_path), ENV, kw)["mean"]
    preview = evaluate("dp", ENV, kw, agent_kwargs={"horizon_s": 400})["mean"]
    assert preview["energy_kJ"] == whole["energy_kJ"]
    assert preview["distance_km"] == whole["distance_km"]


def test_a_short_horizon_lies_between_the_whole_trace_dp_and_otd(tmp_path):
    """ECE15, H = 10 s: it cannot beat the oracle of its own model by much (the plant is
    not the model; 0.5 % allowed) and must beat OTD; valid and on distance."""
    kw = dict(ECE)
    whole = evaluate(DP(None, cache=tmp_path), ENV, kw)["mean"]
    otd = evaluate("otd", ENV, kw)["mean"]
    res = evaluate("dp", ENV, kw, agent_kwargs={"horizon_s": 10})
    pv = res["mean"]
    assert 0.995 * whole["energy_kJ"] <= pv["energy_kJ"] < otd["energy_kJ"]
    assert pv["trace_valid"] == 1.0
    assert abs(pv["distance_km"] / whole["distance_km"] - 1.0) < 0.005
    assert res["preview_s"] == 10.0 and "oracle" not in res


def _actions(env, agent, until: int, edit=None) -> np.ndarray:
    """The agent's actions for the first ``until`` steps from reset(seed=0); ``edit(vref)``
    changes the trace right after the reset (before anything reads it)."""
    obs, _ = env.reset(seed=0)
    if edit is not None:
        edit(env.unwrapped.core.vref[0])
    out = []
    for _ in range(until):
        a, _ = agent.predict(obs)
        out.append(np.array(a, copy=True))
        obs, _, term, trunc, _ = env.step(a)
        assert not (term or trunc)
    return np.array(out)


def test_it_never_reads_the_trace_beyond_the_horizon():
    """ECE15, H = 10 s: a trace changed after t + H leaves every action up to t as it was
    (to the bit); changed just inside t + H, the actions before t change."""
    env = gym.make(ENV, **ECE)
    h, dt = 10.0, float(env.unwrapped.core.cfg.control_dt)
    agent = DP(env, horizon_s=h)
    k_t = int(round(60.0 / dt))  # t = 60 s: the second hill of ECE15 lies ahead (65-85 s)
    k_h = k_t + int(round(h / dt))
    base = _actions(env, agent, k_t + 1)

    def beyond(vref):  # faster than the trace everywhere after t + H
        vref[k_h + 1:] *= 1.1

    def inside(vref):  # the same change from 1 s before t + H
        vref[k_h - int(round(1.0 / dt)):] *= 1.1

    assert np.array_equal(_actions(env, agent, k_t + 1, beyond), base)
    changed = _actions(env, agent, k_t + 1, inside)
    assert not np.array_equal(changed, base)


def test_label_kwargs_and_errors():
    agent = DP(None, horizon_s=20)
    assert agent.name == "dp (preview 20 s)" and agent.oracle is False and agent.preview_s == 20.0
    assert DP.oracle is True and DP(None).name == "dp (oracle)"  # the whole-trace dp is still the oracle
    env = gym.make(ENV, **ECE)
    built = make_agent("dp", env, horizon_s=20)  # --agent dp --agent-kwargs horizon_s=20
    assert built.preview_s == 20.0
    with pytest.raises(RuntimeError, match="oracle"):
        built.solution(0)
    for bad in (1, 0.5, 40000, -3, "soon", float("nan"), True):
        with pytest.raises(ValueError, match=r"horizon_s = .*allowed: a number of seconds in \[2, 36000\]"):
            DP(None, horizon_s=bad)
    with pytest.raises(ValueError, match=r"replan_s = 2.*\(0, 1\]"):
        DP(None, horizon_s=20, replan_s=2)
    with pytest.raises(ValueError, match="dt_s"):
        DP(None, horizon_s=20, dt_s=1.0, replan_s=0.5)


def test_tables_name_the_preview():
    """Every table evaluate prints marks the preview (and the oracle) beside the name."""
    row = {"episodes": [{"seed": 0, "energy_kJ": 1.0}], "mean": {"energy_kJ": 1.0}, "env": ENV, "env_kwargs": {}}
    pv = {**row, "agent": "dp", "preview_s": 20.0}
    orc = {**row, "agent": "dp", "oracle": True}
    assert "dp [preview 20 s" in format_table(pv)
    cmp = format_comparison([pv, orc])
    assert "dp [preview 20 s]" in cmp and "dp [ORACLE]" in cmp
