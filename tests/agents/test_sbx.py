"""The optional SBX backend (the extra ``[sbx]``): ``train.py --backend sbx`` trains a recipe and
saves a model.zip that the project's loader reads, and RL Zoo trains every recipe with SBX's
algorithms by its documented route (``python -m agents.training.zoo_sbx``). Skipped where
sbx-rl is not installed; slow."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sbx")
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
HYPER = ROOT / "agents" / "hyperparams"
MIXTURE = "otd_gym/EVMixture-v0"
CYCLE_KW = {"cycle": "ece15", "window_s": 20.0}
SMALL = {"ppo": {"n_steps": 64, "batch_size": 64}, "sac": {"learning_starts": 100, "batch_size": 64}}
RECIPES = [(a, e) for a in ("ppo", "sac") for e in ("otd_gym/EVLaneChange-v0", "otd_gym/EVCycle-v0")] + \
    [("sac", MIXTURE)]


def _run(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=900,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.mark.parametrize("algo,env", [("sac", MIXTURE), ("ppo", "otd_gym/EVLaneChange-v0")])
def test_train_py_backend_sbx_saves_a_model_that_evaluate_loads(tmp_path, algo, env):
    out = tmp_path / "run"
    n = 256 if algo == "ppo" else 400
    small = [f"{k}={v}" for k, v in SMALL[algo].items()]
    res = _run([sys.executable, str(ROOT / "train.py"), "--algo", algo, "--env", env, "--backend", "sbx",
                "--out", str(out), "--seed", "1", "--n-envs", "2", "--no-progress", "--timesteps", str(n),
                "--hyperparams", *small, f"eval_freq={n // 2}"])
    assert res.returncode == 0, res.stderr[-3000:]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["backend"] == "sbx" and cfg["status"] == "done" and cfg["timesteps"] >= n
    assert (out / "eval.json").is_file() and (out / "evaluations.csv").is_file()
    assert "evaluate: python -m otd_gym evaluate --agent" in res.stdout
    # model.zip is the stable-baselines3 twin (agents.sbx_export): the project's loader reads it,
    # and its evaluation is the one train.py wrote from the same files (one venv: to the bit)
    from agents.policy import load_policy
    from agents.run_config import RunFilesError
    from otd_gym.evaluate import evaluate, make_env

    agent = load_policy(out, make_env(env, cfg["eval_env_kwargs"]))
    assert type(agent.model).__module__.startswith("stable_baselines3")
    got = evaluate(agent, env, cfg["eval_env_kwargs"], episodes=1, seed=cfg["seed"])
    assert got["mean"] == json.loads((out / "eval.json").read_text())["mean"]
    # the SBX state stays for --resume, in SBX's own format, which the loader refuses by name
    ckpt = sorted((out / "checkpoints").glob("ckpt_*_steps.zip"))[-1]
    shutil.copy(ckpt, out / "model.zip")
    with pytest.raises(RunFilesError, match="SBX model in its own format"):
        load_policy(out, make_env(env, cfg["eval_env_kwargs"]))


@pytest.mark.parametrize("algo,env", RECIPES)
def test_rl_zoo_trains_every_recipe_with_sbx(tmp_path, algo, env):
    """RL Zoo's SBX route reads the yml as it is: the wrappers and the OTD callback included."""
    import sbx

    import otd_gym  # noqa: F401
    from agents.policy import policy_spaces
    from agents.run_config import RunConfig
    from agents.training.train import load_recipe
    from otd_gym.evaluate import make_env

    n = 300 if "Cycle" in env else 400
    cb = {"eval_freq": n // 2}
    hp = [f"{k}:{v}" for k, v in SMALL[algo].items()] + ["n_envs:2"]
    env_kw: list[str] = []
    if "Cycle" in env:
        cb["eval_env_kwargs"] = CYCLE_KW
        env_kw = ["--env-kwargs", "cycle:'ece15'", "window_s:20.0"]
    hp.append(f"callback:[{{'agents.training.callbacks.EvalVsOTD': {cb!r}}}]")
    res = _run([sys.executable, "-m", "agents.training.zoo_sbx", "--algo", algo, "--env", env, "--gym-packages",
                "otd_gym", "--conf-file", str(HYPER / f"{algo}.yml"), "-n", str(n), "-f", str(tmp_path), "-tb",
                str(tmp_path / "tb"), "--eval-freq", "-1", "--seed", "1", "--hyperparams", *hp, *env_kw])
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-3000:])
    name = env.replace("/", "-")
    model = next(tmp_path.glob(f"{algo}/{name}_*/{name}.zip"))
    assert list((tmp_path / "tb").rglob("evaluations.csv"))  # the OTD callback ran
    m = getattr(sbx, algo.upper()).load(model)  # our own file, just written
    assert type(m).__module__.startswith("sbx")
    cfg = RunConfig.from_recipe(algo, env, load_recipe(HYPER / f"{algo}.yml", env))
    obs_space, act_space = policy_spaces(cfg, make_env(env, CYCLE_KW if "Cycle" in env else cfg.eval_env_kwargs))
    assert m.observation_space == obs_space and m.action_space == act_space  # train.py's policy interface
