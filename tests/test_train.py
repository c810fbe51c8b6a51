"""train.py smoke runs (subprocess, tiny budgets) and --resume."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from otd_gym.metrics import METRIC_KEYS

ROOT = Path(__file__).resolve().parents[1]


def train(out: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "train.py"), "--out", str(out), "--no-progress", "--seed", "1",
           "--n-envs", "2", "--hyperparams", "eval_freq=1000", "checkpoint_freq=1000", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_smoke_run_writes_a_loadable_model_and_valid_eval(tmp_path, algo):
    extra = ["learning_starts=100", "batch_size=64"] if algo == "sac" else ["n_steps=250", "batch_size=100"]
    res = train(tmp_path, "--algo", algo, "--timesteps", "1000", "--hyperparams", "eval_freq=1000",
                "checkpoint_freq=1000", *extra)
    assert res.returncode == 0, res.stderr[-3000:]
    for f in ("model.zip", "vecnormalize.pkl", "config.json", "eval.json", "comparison.json",
              "learning_curves.png"):
        assert (tmp_path / f).is_file(), f
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["algo"] == algo and cfg["env"] == "otd_gym/EVLaneChange-v0" and cfg["seed"] == 1
    assert cfg["timesteps"] >= 1000 and "train.py" in cfg["command"]
    ev = json.loads((tmp_path / "eval.json").read_text())
    assert set(METRIC_KEYS) <= set(ev["mean"]) and len(ev["episodes"]) == 1
    # the model evaluates exactly like a baseline through the CLI
    cli = subprocess.run([sys.executable, "-m", "otd_gym", "evaluate", "--agent", str(tmp_path / "model.zip"),
                          "--env", "otd_gym/EVLaneChange-v0", "--seed", "1", "--json", str(tmp_path / "cli.json")],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert cli.returncode == 0, cli.stderr[-2000:]
    assert json.loads((tmp_path / "cli.json").read_text())["mean"] == ev["mean"]


def test_resume_continues_the_step_counter(tmp_path):
    res = train(tmp_path, "--algo", "ppo", "--timesteps", "1000", "--hyperparams", "n_steps=250",
                "batch_size=100", "eval_freq=500", "checkpoint_freq=500")
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((tmp_path / "config.json").read_text())["timesteps"] == 1000
    res = train(tmp_path, "--algo", "ppo", "--timesteps", "2000", "--resume", "--hyperparams", "n_steps=250",
                "batch_size=100", "eval_freq=500", "checkpoint_freq=500")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "resuming from ckpt_1000_steps.zip at 1000 steps" in res.stderr
    assert json.loads((tmp_path / "config.json").read_text())["timesteps"] == 2000
    assert len(list(tmp_path.glob("monitor-*.monitor.csv"))) == 2
    rows = (tmp_path / "evaluations.csv").read_text().splitlines()
    assert [int(r.split(",")[0]) for r in rows[1:]] == [500, 1000, 1500, 2000]


def test_residual_policy_round_trips(tmp_path):
    res = train(tmp_path, "--algo", "ppo", "--timesteps", "500", "--residual", "0.2", "--hyperparams",
                "n_steps=250", "batch_size=100")
    assert res.returncode == 0, res.stderr[-3000:]
    assert json.loads((tmp_path / "config.json").read_text())["residual"] == 0.2
