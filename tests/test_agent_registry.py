"""The agent registry: names and model paths to agents, entry points imported on demand."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import pytest

import otd_gym  # noqa: F401
from otd_gym import agent_registry as R
from otd_gym.evaluate import ConfigError, evaluate

CYCLE = "otd_gym/EVCycle-v0"


def test_installed_baselines_are_registered_as_strings():
    names = R.registered_agents()
    assert {"even", "fwd", "rwd", "otd", "otd-exact"} <= set(names)
    assert names["otd"].entry_point == "baselines.otd:OTD"


@pytest.mark.slow
def test_listing_the_registry_imports_no_agent_package():
    code = ("import sys, otd_gym, otd_gym.evaluate, otd_gym.agent_registry as R; R.registered_agents(); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('baselines', 'agents', 'torch', "
            "'stable_baselines3')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_make_agent_by_name_and_errors():
    env = gym.make(CYCLE, window_s=5)
    assert R.make_agent("even", env).name == "even"
    assert R.make_agent("EVEN", env).name == "even"  # names are case-insensitive
    with pytest.raises(R.AgentError, match=r"unknown agent 'nosuch'; allowed: .*even.*fwd.*otd"):
        R.make_agent("nosuch", env)
    with pytest.raises(R.AgentError, match="not found"):
        R.make_agent("/nonexistent/model.zip", env)
    with pytest.raises(R.AgentError, match=r"agent 'even': unknown keyword 'bogus'; allowed: none"):
        R.make_agent("even", env, bogus=1)


def test_register_agent_at_run_time_and_conflicts(monkeypatch):
    monkeypatch.setattr(R, "_AGENTS", dict(R.registered_agents()))  # leave the process's registry as it was
    R.register_agent("test-even-alias", "baselines.simple:Even")
    R.register_agent("test-even-alias", "baselines.simple:Even")  # the same again: harmless
    with pytest.raises(R.AgentError, match="already registered"):
        R.register_agent("test-even-alias", "baselines.simple:FrontWheelDrive")
    with pytest.raises(R.AgentError, match="entry_point = 'no_colon'"):
        R.register_agent("bad", "no_colon")
    env = gym.make(CYCLE, window_s=5)
    assert R.make_agent("test-even-alias", env).name == "even"
    R.register_agent("test-missing", "baselines.nosuchmodule:X")
    with pytest.raises(R.AgentError, match="cannot import 'baselines.nosuchmodule:X'"):
        R.make_agent("test-missing", env)


def test_evaluate_reports_agent_errors_as_config_errors():
    with pytest.raises(ConfigError, match="unknown agent"):
        evaluate("nosuch", CYCLE, {"window_s": 5})
    with pytest.raises(ConfigError, match="unknown keyword"):
        evaluate("even", CYCLE, {"window_s": 5}, agent_kwargs={"bogus": 1})


@pytest.mark.slow
def test_cli_errors_are_one_line_without_usage_block():
    proc = subprocess.run([sys.executable, "-m", "otd_gym", "evaluate", "--agent", "nosuch", "--env", CYCLE],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "usage:" not in proc.stderr and "Traceback" not in proc.stderr
    assert "unknown agent 'nosuch'; allowed:" in proc.stderr.splitlines()[0]


def test_an_oracle_is_labelled_in_the_result_and_the_table():
    from otd_gym.evaluate import format_table

    res = evaluate("dp", CYCLE, {"window_s": 40}, episodes=1, seed=3)
    assert res["oracle"] is True
    assert "ORACLE" in format_table(res).splitlines()[0]
    assert "oracle" not in evaluate("otd", CYCLE, {"window_s": 5})


@pytest.mark.slow
def test_the_core_evaluates_baselines_without_the_training_stack():
    """A plain install (no [train] extra) has no torch or stable-baselines3: evaluating the
    classical agents must not need them."""
    code = ("import sys\nfor m in ('torch', 'stable_baselines3', 'tensorboard'):\n    sys.modules[m] = None\n"
            "from otd_gym.evaluate import evaluate\n"
            "for a in ('otd', 'even', 'mpc'):\n"
            "    r = evaluate(a, 'otd_gym/EVCycle-v0', {'window_s': 5})\n"
            "    assert r['mean']['energy_kJ'] == r['mean']['energy_kJ']\n"
            "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "ok"


def test_resolves_names_and_model_paths_without_loading():
    run = "agents/trained/EVLaneChange-v0/ppo-seed0"
    assert R.resolves("otd") and R.resolves("OTD")
    assert R.resolves(run) and R.resolves(f"{run}/model.zip") and R.resolves(f"{run}/model")
    assert not R.resolves("nosuch") and not R.resolves("/nonexistent/model.zip")
