"""The recipe files hold the reported recipes: ``python train.py --algo sac --env
otd_gym/EVMixture-v0 --seed K`` resolves to exactly the configuration of the committed
generalist ``sac_gripnoke-seedK`` and its ``--algo ppo`` twin ``ppo_gripnoke-seedK`` (in
process, nothing trained), and ``python -m
rl_zoo3.train`` reads the same entry (a tiny budget, slow)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from agents.run_config import RunConfig
from agents.training.train import HYPER

ROOT = Path(__file__).resolve().parents[2]
MIXTURE = "otd_gym/EVMixture-v0"
GENERALIST = ROOT / "agents" / "trained" / "generalist"
# what a run records about itself rather than about its recipe
RECORD = ("command", "timesteps", "train_minutes", "status", "history")


def resolved(monkeypatch, tmp_path, *argv: str) -> RunConfig:
    """The configuration ``train.py argv`` would train, caught where the run directory is
    prepared (nothing is written, nothing trained)."""
    import agents.training.exp_manager as em
    from agents.training.train import main

    seen: list[RunConfig] = []

    class Caught:
        def __init__(self, cfg: RunConfig, out: Path, **kw) -> None:
            seen.append(cfg)

        def prepare(self) -> bool:
            return False  # as for a finished run: train.py stops here

    monkeypatch.setattr(em, "ExperimentManager", Caught)
    assert main([*argv, "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    assert not (tmp_path / "run").exists()
    return seen[0]


def recipe(cfg: RunConfig) -> dict:
    return {k: v for k, v in cfg.to_json().items() if k not in RECORD}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_train_py_on_the_mixture_trains_the_committed_generalist(monkeypatch, tmp_path, seed):
    committed = RunConfig.load(GENERALIST / f"sac_gripnoke-seed{seed}")
    cfg = resolved(monkeypatch, tmp_path, "--algo", "sac", "--env", MIXTURE, "--seed", str(seed))
    assert committed.recipe_differences(cfg) == []
    assert recipe(cfg) == recipe(committed)  # the step budget, evaluation and checkpoints too
    assert cfg.residual_mode == "plan+yaw-grip" and cfg.ke_shaping is False


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_ppo_entry_on_the_mixture_trains_the_committed_ppo_generalist(monkeypatch, tmp_path, seed):
    committed = RunConfig.load(GENERALIST / f"ppo_gripnoke-seed{seed}")
    cfg = resolved(monkeypatch, tmp_path, "--algo", "ppo", "--env", MIXTURE, "--seed", str(seed))
    assert committed.recipe_differences(cfg) == []
    assert recipe(cfg) == recipe(committed)
    # the SAC generalist's env and structure, another learner
    sac = RunConfig.load(GENERALIST / f"sac_gripnoke-seed{seed}")
    assert cfg.residual_spec == sac.residual_spec and cfg.env_kwargs == sac.env_kwargs and cfg.ke_shaping is False
    assert cfg.algo == "ppo" and committed.algo == "ppo"


@pytest.mark.slow
def test_rl_zoo_reads_the_mixture_recipe(tmp_path):
    """RL Zoo takes the entry as it is (the residual as its env_wrapper, the OTD evaluation
    as its callback) and trains the committed generalist's policy interface."""
    from stable_baselines3 import SAC

    import otd_gym  # noqa: F401
    from agents.policy import policy_spaces
    from otd_gym.evaluate import make_env

    n = 200
    hp = ["learning_starts:100", "batch_size:64", "n_envs:1",
          "callback:[{'agents.training.callbacks.EvalVsOTD': {'eval_freq': 200}}]"]
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "sac", "--env", MIXTURE, "--gym-packages", "otd_gym",
           "--conf-file", str(HYPER / "sac.yml"), "-n", str(n), "-f", str(tmp_path), "-tb", str(tmp_path / "tb"),
           "--eval-freq", "-1", "--seed", "1", "--hyperparams", *hp]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-3000:])
    name = MIXTURE.replace("/", "-")
    model = next(tmp_path.glob(f"sac/{name}_*/{name}.zip"))
    assert list((tmp_path / "tb").rglob("evaluations.csv"))  # the OTD callback ran
    committed = RunConfig.load(GENERALIST / "sac_gripnoke-seed1")
    zoo = RunConfig.from_zoo(model.parent / name)
    assert zoo.residual_spec == committed.residual_spec and zoo.ke_shaping is False
    assert zoo.env_kwargs == committed.env_kwargs and zoo.hyperparams == {
        **committed.hyperparams, "learning_starts": 100, "batch_size": 64}
    m = SAC.load(model, device="cpu")  # our own file, just written
    obs_space, act_space = policy_spaces(committed, make_env(MIXTURE, committed.eval_env_kwargs))
    assert m.observation_space == obs_space and m.action_space == act_space
