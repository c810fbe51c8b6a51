"""RL Zoo runs are first-class: ``python -m otd_gym evaluate`` reads an RL Zoo log folder
(its ``config.yml`` and ``args.yml``), refuses its pickled ``vecnormalize.pkl`` with the one
command that converts it, and ``python -m agents.convert_runs`` writes the plain statistics
(or a train.py run directory) without running code from the pickle."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.convert_runs import main as convert_main
from agents.convert_runs import read_vecnormalize
from agents.run_config import NORM, NormStats, RunConfig, RunFilesError, read_zoo_yaml

ROOT = Path(__file__).resolve().parents[2]
TRAINED = ROOT / "agents" / "trained"
ENV = "otd_gym/EVLaneChange-v0"


def test_the_zoo_yaml_reader_takes_its_ordered_dicts_and_nothing_else(tmp_path):
    ok = tmp_path / "config.yml"
    ok.write_text("!!python/object/apply:collections.OrderedDict\n- - - n_envs\n    - 2\n  - - policy_kwargs\n"
                  "    - dict(net_arch=[64])\n")
    assert read_zoo_yaml(ok) == {"n_envs": 2, "policy_kwargs": "dict(net_arch=[64])"}
    bad = tmp_path / "args.yml"
    marker = tmp_path / "ran"
    bad.write_text(f"!!python/object/apply:os.system ['touch {marker}']\n")
    with pytest.raises(RunFilesError, match="args.yml: not an RL Zoo args.yml"):
        read_zoo_yaml(bad)
    assert not marker.exists()


def test_the_vecnormalize_reader_builds_arrays_only(tmp_path):
    run = TRAINED / "EVLaneChange-v0" / "ppo-seed0"
    got, want = read_vecnormalize(run / "vecnormalize.pkl"), NormStats.load(run / NORM)
    assert np.array_equal(got.mean, want.mean) and np.array_equal(got.var, want.var)
    assert (got.epsilon, got.clip_obs, got.norm_obs) == (want.epsilon, want.clip_obs, want.norm_obs)

    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    evil = tmp_path / "vecnormalize.pkl"
    evil.write_bytes(pickle.dumps(Evil()))
    with pytest.raises(RunFilesError, match=r"names posix.system|names nt.system"):
        read_vecnormalize(evil)
    assert not marker.exists()


def _zoo_train(log: Path) -> Path:
    """A tiny RL Zoo run of the committed PPO recipe (the OTD callback off: nothing to check here)."""
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", ENV, "--gym-packages", "otd_gym",
           "--conf-file", str(ROOT / "agents" / "hyperparams" / "ppo.yml"), "-n", "256", "-f", str(log),
           "--eval-freq", "-1", "--seed", "3", "--hyperparams", "n_steps:64", "batch_size:64", "n_envs:2",
           "callback:[]"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-3000:])
    (run,) = (log / "ppo").glob("otd_gym-EVLaneChange-v0_*")
    return run


@pytest.mark.slow
def test_an_rl_zoo_run_is_evaluated_like_a_train_py_run(tmp_path, capsys):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from agents.policy import load_policy
    from otd_gym.__main__ import main as cli
    from otd_gym.evaluate import evaluate, make_env

    run = _zoo_train(tmp_path / "logs")
    params = run / "otd_gym-EVLaneChange-v0"
    # evaluate reads the folder but not its pickle: a one-line error giving the one command
    with pytest.raises(SystemExit) as exc:
        cli(["evaluate", "--agent", str(run), "--env", ENV])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "vecnormalize.pkl is a pickle, which evaluation never reads" in err
    assert f"python -m agents.convert_runs {run}" in err and "Traceback" not in err

    assert convert_main([str(run)]) == 0
    assert (params / NORM).is_file()
    cfg = RunConfig.from_zoo(params)
    assert (cfg.algo, cfg.env, cfg.seed, cfg.n_envs, cfg.target_timesteps) == ("ppo", ENV, 3, 2, 256)
    assert cfg.hyperparams["n_steps"] == 64 and cfg.env_kwargs["w_yaw"] == 4.0

    # the policy acts as RL Zoo's own model with its own VecNormalize would (our file, just written)
    env = make_env(ENV, {"mu": 0.55})
    agent = load_policy(run, env)
    model = PPO.load(run / "otd_gym-EVLaneChange-v0.zip", device="cpu")
    vn = VecNormalize.load(str(params / "vecnormalize.pkl"), DummyVecEnv([lambda: make_env(ENV)]))
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        a, _ = agent.predict(obs, deterministic=True)
        b, _ = model.predict(vn.normalize_obs(obs), deterministic=True)
        np.testing.assert_array_equal(a, b)
        obs, *_ = env.step(a)
    env.close()

    # the command line, beside OTD; the same figures from the folder, its ENV/ folder and its zip
    out = tmp_path / "zoo.json"
    assert cli(["evaluate", "--agent", str(run), "--env", ENV, "--env-kwargs", "mu=0.55", "--json", str(out)]) == 0
    assert "side by side" in capsys.readouterr().out
    res = json.loads(out.read_text())
    assert "otd" in res["baselines"]
    for path in (params, run / "otd_gym-EVLaneChange-v0.zip"):
        assert evaluate(str(path), ENV, {"mu": 0.55})["mean"] == res["mean"]

    # --out: a train.py run directory, which agents.report and agents.judge read like any other
    conv = tmp_path / "trained" / "EVLaneChange-v0" / "zoo_ppo-seed3"
    assert convert_main([str(run), "--out", str(conv)]) == 0
    assert {p.name for p in conv.iterdir()} == {"config.json", "model.zip", NORM}
    loaded = RunConfig.load(conv)
    assert loaded.status == "done" and loaded.timesteps == 256 and "rl_zoo3.train" in loaded.command
    assert evaluate(str(conv), ENV, {"mu": 0.55})["mean"] == res["mean"]
    from agents.report import policies

    assert policies(conv.parent) == {"zoo_ppo": [conv]}
