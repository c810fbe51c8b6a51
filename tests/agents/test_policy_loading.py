"""load_policy: named errors for a wrong env and for missing run files; SB3Agent around
a live model acts exactly like the loaded one."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

from agents.policy import EnvMismatchError, SB3Agent, load_policy
from agents.run_config import NORM, RunConfig, RunFilesError
from otd_gym.evaluate import make_env

TRAINED = Path(__file__).resolve().parents[2] / "agents" / "trained"
LANE = TRAINED / "EVLaneChange-v0" / "ppo-seed0"
CYCLE = TRAINED / "EVCycle-v0" / "sac-seed0"


def test_a_lane_change_model_on_the_cycle_env_is_a_named_error():
    env = make_env("otd_gym/EVCycle-v0", {"cycle": "ece15"})
    with pytest.raises(EnvMismatchError, match=r"trained on 'otd_gym/EVLaneChange-v0'.*not 'otd_gym/EVCycle-v0'"):
        load_policy(LANE / "model.zip", env)
    with pytest.warns(UserWarning, match="evaluating it anyway"):
        agent = load_policy(LANE, env, allow_env_mismatch=True)
    obs, _ = env.reset(seed=0)
    assert agent.predict(obs)[0].shape == (4,)


def test_the_right_env_loads_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_policy(LANE, make_env("otd_gym/EVLaneChange-v0"))


def test_missing_normalisation_statistics_are_a_named_error(tmp_path):
    run = tmp_path / "run"
    shutil.copytree(LANE, run)
    (run / NORM).unlink()
    with pytest.raises(RunFilesError, match=r"normalised.*lacks normalization\.npz.*mean, var, epsilon, clip_obs"
                                            r".*agents\.convert_runs"):
        load_policy(run / "model.zip", make_env("otd_gym/EVLaneChange-v0"))


def test_a_model_without_its_run_files_says_what_is_missing(tmp_path):
    shutil.copy(LANE / "model.zip", tmp_path / "model.zip")
    with pytest.raises(RunFilesError, match=r"lacks config\.json"):
        load_policy(tmp_path / "model.zip", make_env("otd_gym/EVLaneChange-v0"))
    with pytest.raises(RunFilesError, match=r"lacks config\.json, model\.zip"):
        load_policy(tmp_path / "nothing", make_env("otd_gym/EVLaneChange-v0"))


def test_an_old_format_config_is_a_named_error(tmp_path):
    run = tmp_path / "run"
    shutil.copytree(LANE, run)
    (run / "config.json").write_text('{"algo": "ppo", "env": "otd_gym/EVLaneChange-v0"}')
    with pytest.raises(RunFilesError, match=r"run format 1.*python -m agents\.convert_runs .* at commit 5c5e4db"):
        load_policy(run, make_env("otd_gym/EVLaneChange-v0"))


@pytest.mark.parametrize("run", [LANE, CYCLE], ids=lambda d: d.parent.name)
def test_from_model_acts_like_load_policy(run):
    cfg = RunConfig.load(run)
    env = make_env(cfg.env, {"cycle": "ece15"} if "Cycle" in cfg.env else {})
    loaded = load_policy(run, env)
    live = SB3Agent.from_model(loaded.model, loaded.norm, cfg, env)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        a1, _ = loaded.predict(obs)
        v1 = env.unwrapped.core.v_offset.copy()
        a2, _ = live.predict(obs)
        assert np.array_equal(a1, a2) and np.array_equal(v1, env.unwrapped.core.v_offset)
        obs, *_ = env.step(a1)


GENERALIST = Path(__file__).resolve().parents[2] / "agents" / "trained" / "generalist" / "sac_gripnoke-seed0"


def test_a_constant_replaces_the_policy_output_and_keeps_the_structure(monkeypatch):
    """The ablation drives the run's own residual with the constant: the network is never
    asked, the residual gets exactly the constant, and the agent says it learned nothing."""
    env = make_env("otd_gym/EVLaneChange-v0", {"mu": 0.55, "preview": True})
    agent = load_policy(GENERALIST / "model.zip", env, constant="-1,1")
    assert "constant=(-1,1) (no learning)" in agent.name
    monkeypatch.setattr(agent.model, "predict", lambda *a, **k: pytest.fail("the network was asked"))
    seen = []
    act = agent._res.act
    monkeypatch.setattr(agent._res, "act", lambda obs, a: (seen.append(np.array(a)), act(obs, a))[1])
    obs, _ = env.reset(seed=0)
    a, _ = agent.predict(obs)
    assert a.shape == (4,) and np.all(np.abs(a) <= 1.0)
    np.testing.assert_array_equal(seen[0], [-1.0, 1.0])


@pytest.mark.parametrize("constant,match", [("-1,1,0", "has 3 value.*exactly 2"), ("0,2", "output 1 = 2.0 is outside"),
                                            ("a,b", "not a list of numbers"), ([0.5], "has 1 value")])
def test_a_wrong_constant_is_a_named_error(constant, match):
    env = make_env("otd_gym/EVLaneChange-v0", {"mu": 0.55, "preview": True})
    with pytest.raises(ValueError, match=match):
        load_policy(GENERALIST / "model.zip", env, constant=constant)


def test_a_raw_torque_policy_takes_four_constants():
    env = make_env("otd_gym/EVLaneChange-v0", {})
    run = Path(__file__).resolve().parents[2] / "agents" / "trained" / "EVLaneChange-v0" / "sac-seed0"
    agent = load_policy(run / "model.zip", env, constant=[0.1, 0.1, 0.1, 0.1])
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(agent.predict(obs)[0], 0.1, rtol=1e-6)
