"""The committed policies load from their run files alone (no pickle), reproduce their
``eval.json`` to the bit, and beat OTD on the two headline metrics.

A change to the plant, reward or observation that invalidates them fails here until they
are retrained (and the env's version is bumped).
"""

from __future__ import annotations

import base64
import json
import pickle
import zipfile
from pathlib import Path

import cloudpickle
import pytest
import stable_baselines3  # noqa: F401  (imported before pickle is patched below)

from agents.policy import _custom_objects, load_policy, policy_spaces
from agents.run_config import RunConfig
from otd_gym.evaluate import evaluate, make_env
from otd_gym.metrics import J2951_KEYS
from otd_gym.scenarios.cycles import load_cycle

TRAINED = Path(__file__).resolve().parents[2] / "agents" / "trained"
RUNS = sorted(d for d in TRAINED.glob("*/*-seed*") if (d / "model.zip").is_file())
HEADLINE = {
    "EVLaneChange-v0": ("otd_gym/EVLaneChange-v0", {"mu": 0.55}),
    "EVCycle-v0": ("otd_gym/EVCycle-v0", {"cycle": "nedc"}),
}


def _id(d: Path) -> str:
    return f"{d.parent.name}/{d.name}"


def test_thirteen_committed_specialist_runs_and_the_generalists():
    assert len([d for d in RUNS if d.parent.name in HEADLINE]) == 13, [_id(d) for d in RUNS]
    assert {d.parent.name for d in RUNS} <= {*HEADLINE, "generalist"}


@pytest.mark.parametrize("run", [pytest.param(d, id=_id(d), marks=[pytest.mark.slow] if "Cycle" in d.parent.name
                                              else []) for d in RUNS])
def test_committed_policy_reproduces_its_eval_json(run, monkeypatch):
    def no_unpickling(*a, **k):
        raise AssertionError("loading a run unpickled something")

    ref = json.loads((run / "eval.json").read_text())
    assert ref["env_kwargs"] == RunConfig.load(run).eval_env_kwargs
    env = make_env(ref["env"], ref["env_kwargs"])
    load_policy(run, env)  # once unpatched: numba's cache (OTD's tables) is read with pickle
    with monkeypatch.context() as m:  # the loader reads config.json, normalization.npz, the zip's weights
        m.setattr(pickle, "load", no_unpickling)
        m.setattr(pickle, "loads", no_unpickling)
        m.setattr(cloudpickle, "loads", no_unpickling)
        m.setattr(cloudpickle, "load", no_unpickling)
        agent = load_policy(run / "model.zip", env)
    res = evaluate(agent, ref["env"], ref["env_kwargs"], episodes=len(ref["episodes"]), seed=ref["seed"])
    # the committed eval.json predates the J2951 ratings: every key it has reproduces to the bit
    for got, want in zip(res["episodes"] + [res["mean"]], ref["episodes"] + [ref["mean"]]):
        assert {k: got[k] for k in want} == want
        assert set(J2951_KEYS) <= set(got)


@pytest.mark.parametrize("run", RUNS, ids=_id)
def test_plain_spaces_equal_the_pickled_ones(run):
    """The spaces load_policy gives SB3 instead of unpickling them are the saved ones
    (this test unpickles the project's own committed files to check that)."""
    cfg = RunConfig.load(run)
    with zipfile.ZipFile(run / "model.zip") as z:
        data = json.loads(z.read("data"))
    saved = {k: cloudpickle.loads(base64.b64decode(data[k][":serialized:"].encode()))
             for k in ("observation_space", "action_space")}
    env = make_env(cfg.env, cfg.eval_env_kwargs)
    obs_space, act_space = policy_spaces(cfg, env)
    assert obs_space == saved["observation_space"] and act_space == saved["action_space"]
    serialized = {k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v}
    assert set(_custom_objects(run / "model.zip", cfg, env)) == serialized


def _runs(task: str) -> dict[str, list[Path]]:
    out: dict[str, list[Path]] = {}
    for d in RUNS:
        if d.parent.name == task:
            out.setdefault(d.name.split("-seed")[0], []).append(d)
    return out


def _beats(task: str, m: dict, otd: dict) -> bool:
    if task == "EVLaneChange-v0":
        return (m["yaw_rate_rmse"] < otd["yaw_rate_rmse"] and m["trace_valid"] == 1.0
                and m["max_abs_sideslip_rad"] <= otd["max_abs_sideslip_rad"])
    dist = load_cycle("nedc").distance_km
    return (m["energy_kJ"] < otd["energy_kJ"] and m["trace_valid"] == 1.0
            and abs(m["distance_km"] - dist) <= 0.005 * dist)


@pytest.mark.parametrize("task", [pytest.param("EVLaneChange-v0"),
                                  pytest.param("EVCycle-v0", marks=pytest.mark.slow)])
def test_every_seed_of_some_algorithm_beats_otd(task):
    runs = _runs(task)
    env_id, kw = HEADLINE[task]
    otd = evaluate("otd", env_id, kw, episodes=1, seed=0)["mean"]
    winners = []
    for algo, dirs in runs.items():
        env = make_env(env_id, kw)
        results = [evaluate(load_policy(d, env), env_id, kw, episodes=1, seed=0)["mean"] for d in dirs]
        if len(dirs) >= 3 and all(_beats(task, m, otd) for m in results):
            winners.append(algo)
    assert winners, f"no algorithm with >= 3 seeds beats OTD on every seed in {task}"
