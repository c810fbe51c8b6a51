"""train.py and rl_zoo3.train smoke runs (subprocess, tiny budgets), --resume, --replace,
a kill and its resume, the final summary and the error messages."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from otd_gym.metrics import J2951_KEYS, METRIC_KEYS

ROOT = Path(__file__).resolve().parents[2]
PPO_SMALL = ["n_steps=250", "batch_size=100"]
pytestmark = pytest.mark.slow


def train(out: Path, *extra: str, progress: bool = False, timeout: int = 600) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "train.py"), "--out", str(out), "--seed", "1", "--n-envs", "2",
           *([] if progress else ["--no-progress"]), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=timeout)


def ppo(out: Path, steps: int, *extra: str, **kw) -> subprocess.CompletedProcess:
    return train(out, "--algo", "ppo", "--timesteps", str(steps), "--hyperparams", *PPO_SMALL,
                 "eval_freq=500", "checkpoint_freq=500", *extra, **kw)


def steps_column(path: Path) -> list[int]:
    with path.open(newline="") as fh:
        return [int(float(r["timesteps"])) for r in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("run")
    res = ppo(out, 1000)
    assert res.returncode == 0, res.stderr[-3000:]
    return out, res


def test_a_run_writes_its_files_one_table_a_verdict_and_the_command(finished):
    out, res = finished
    for f in ("model.zip", "vecnormalize.pkl", "normalization.npz", "config.json", "eval.json", "comparison.json",
              "learning_curves.png", "evaluations.csv", "episodes.csv"):
        assert (out / f).is_file(), f
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["algo"] == "ppo" and cfg["env"] == "otd_gym/EVLaneChange-v0" and cfg["seed"] == 1
    assert cfg["status"] == "done" and cfg["timesteps"] == 1000 and cfg["command"].startswith("python train.py")
    assert isinstance(cfg["hyperparams"]["policy_kwargs"], dict) and cfg["hyperparams"]["n_steps"] == 250
    lines = res.stdout.splitlines()
    heads = [i for i, line in enumerate(lines) if line.split()[:1] == ["agent"]]
    assert len(heads) == 1, res.stdout  # ONE table
    h = heads[0]
    lane_keys = [k for k in METRIC_KEYS if k not in J2951_KEYS]  # no speed trace: no J2951 columns
    assert lines[h].split() == ["agent", *lane_keys]
    assert [line.split()[0] for line in lines[h + 1:h + 4]] == ["policy", "otd", "even"]
    comp = json.loads((out / "comparison.json").read_text())
    assert float(lines[h + 2].split()[1]) == pytest.approx(comp["otd"]["energy_kJ"], rel=1e-5)
    verdict = next(line for line in lines if line.startswith("vs OTD: "))
    for k in lane_keys:
        assert k in verdict
    assert any(w in verdict for w in ("better", "worse")) and "%" in verdict
    # the verdict ends with one line: better than OTD on the task's metrics, or not, and why
    i = lines.index(verdict)
    final = next(line for line in lines[i:] if line.startswith("verdict: "))
    assert final.startswith(("verdict: better than OTD", "verdict: not better than OTD", "verdict: cannot say"))
    assert lines.index(final) < lines.index(f"run: {out}")
    assert isinstance(comp["policy"]["terminated"], bool) and comp["otd"]["terminated"] is False
    ev = next(line for line in lines if line.startswith("evaluate: "))[len("evaluate: "):]
    assert f"run: {out}" in lines
    cli = subprocess.run([*ev.replace("python", sys.executable, 1).split(), "--json", str(out / "cli.json")],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert cli.returncode == 0, cli.stderr[-2000:]
    np.testing.assert_equal(json.loads((out / "cli.json").read_text())["mean"],
                            json.loads((out / "eval.json").read_text())["mean"])


def test_resume_on_a_finished_run_leaves_it_alone(finished):
    out, _ = finished
    before = {f: (out / f).read_bytes() for f in ("model.zip", "eval.json", "comparison.json", "config.json",
                                                 "evaluations.csv")}
    res = ppo(out, 1000, "--resume")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "is finished (1000 steps" in res.stderr and "nothing to do" in res.stderr
    assert "evaluate it: python -m otd_gym evaluate" in res.stdout
    assert {f: (out / f).read_bytes() for f in before} == before


def test_a_plain_rerun_refuses_and_replace_clears_first(finished, tmp_path):
    out, _ = finished
    res = ppo(out, 1000)
    assert res.returncode == 2
    assert "holds a run (done, 1000 steps of 1000); --resume continues it, --replace clears it" in res.stderr
    assert "usage:" not in res.stderr
    other = tmp_path / "r"
    assert ppo(other, 500).returncode == 0
    res = ppo(other, 500, "--replace")
    assert res.returncode == 0, res.stderr[-3000:]
    assert steps_column(other / "evaluations.csv") == [500]  # one run's rows, not two
    cfg = json.loads((other / "config.json").read_text())
    assert len(cfg["history"]) == 1 and "--replace" in cfg["command"]
    (tmp_path / "notarun").mkdir()
    (tmp_path / "notarun" / "keep.txt").write_text("x")
    res = ppo(tmp_path / "notarun", 500, "--replace")
    assert res.returncode == 2 and "not a run directory" in res.stderr
    assert (tmp_path / "notarun" / "keep.txt").read_text() == "x"


def test_resume_extends_a_run_and_keeps_one_set_of_rows(finished, tmp_path):
    out = tmp_path / "r"
    assert ppo(out, 1000).returncode == 0
    res = ppo(out, 2000, "--resume", progress=True)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "resuming from ckpt_1000_steps.zip at 1000 steps" in res.stderr
    assert "1000/2000" in res.stderr  # the bar counts from the resumed step
    assert steps_column(out / "evaluations.csv") == [500, 1000, 1500, 2000]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["timesteps"] == 2000 and [h["steps_from"] for h in cfg["history"]] == [0, 1000]
    assert "--resume" not in cfg["command"] and "--resume" in cfg["history"][1]["command"]


def _killed_run(out: Path) -> None:
    """A PPO run of 400 000 steps killed (SIGKILL) after its second wall-clock checkpoint."""
    cmd = [sys.executable, str(ROOT / "train.py"), "--out", str(out), "--seed", "1", "--n-envs", "2",
           "--no-progress", "--timesteps", "400000", "--hyperparams", *PPO_SMALL, "eval_freq=1000",
           "checkpoint_freq=1000000", "checkpoint_minutes=0.04"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    try:
        while time.time() - t0 < 300:
            time.sleep(0.5)
            if len(list((out / "checkpoints").glob("ckpt_*_steps.zip"))) >= 2 and \
                    (out / "evaluations.csv").is_file():
                break
        time.sleep(1.0)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()


def test_a_killed_run_resumed_at_a_target_it_has_reached_is_saved_as_it_is(tmp_path):
    out = tmp_path / "r"
    _killed_run(out)
    ckpts = sorted(int(p.stem.split("_")[1]) for p in (out / "checkpoints").glob("ckpt_*_steps.zip"))
    res = train(out, "--algo", "ppo", "--timesteps", str(ckpts[-1]), "--resume", "--hyperparams", *PPO_SMALL,
                "eval_freq=1000", "checkpoint_freq=1000000", "checkpoint_minutes=0.04")
    assert res.returncode == 0, res.stderr[-3000:]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["status"] == "done" and cfg["timesteps"] == ckpts[-1] and (out / "model.zip").is_file()
    assert cfg["history"][-1]["steps_from"] == cfg["history"][-1]["steps_to"] == ckpts[-1]


def test_a_killed_run_resumes_with_its_time_history_and_rows(tmp_path):
    out = tmp_path / "r"
    _killed_run(out)
    killed = json.loads((out / "config.json").read_text())
    ckpts = sorted(int(p.stem.split("_")[1]) for p in (out / "checkpoints").glob("ckpt_*_steps.zip"))
    assert len(ckpts) >= 2 and all(n % 1000000 for n in ckpts)  # wall-clock checkpoints, not step ones
    assert killed["status"] == "running" and killed["timesteps"] == ckpts[-1]
    assert killed["train_minutes"] > 0 and steps_column(out / "evaluations.csv")  # flushed while running
    target = ckpts[-1] + 1000
    res = train(out, "--algo", "ppo", "--timesteps", str(target), "--resume", "--hyperparams", *PPO_SMALL,
                "eval_freq=1000", "checkpoint_freq=1000000", "checkpoint_minutes=0.04")
    assert res.returncode == 0, res.stderr[-3000:]
    cfg = json.loads((out / "config.json").read_text())
    first, second = cfg["history"]
    assert first["status"] == "killed" and first["command"] == cfg["command"] and "400000" in cfg["command"]
    assert second["status"] == "done" and second["steps_from"] == ckpts[-1] and "--resume" in second["command"]
    assert cfg["train_minutes"] == pytest.approx(first["minutes"] + second["minutes"], abs=2e-3)
    assert cfg["train_minutes"] >= killed["train_minutes"] and cfg["timesteps"] >= target
    ev = steps_column(out / "evaluations.csv")
    assert ev == sorted(set(ev)) and ev[-1] <= cfg["timesteps"]  # one row per step count, no second set
    ep = steps_column(out / "episodes.csv")
    assert ep == sorted(ep)


def test_residual_policy_round_trips(tmp_path):
    res = train(tmp_path, "--algo", "ppo", "--timesteps", "500", "--residual", "0.2", "--hyperparams", *PPO_SMALL)
    assert res.returncode == 0, res.stderr[-3000:]
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["residual"] == 0.2 and cfg["residual_mode"] == "speed"  # the preset without a planner


@pytest.mark.parametrize("args,message", [
    (["--hyperparams", "n_stepz=3"], "train.py: error: --hyperparams: unknown key 'n_stepz'; allowed: "),
    (["--env-kwargs", "muu=0.5"], "train.py: error: --env-kwargs / the yml's env_kwargs: otd_gym/EVLaneChange-v0 "
                                  "has no keyword 'muu'; allowed: "),
    (["--eval-env-kwargs", "muu=0.5"], "has no keyword 'muu'; allowed: "),
])
def test_bad_keys_are_one_line_errors_listing_what_is_allowed(tmp_path, args, message):
    res = train(tmp_path / "r", *args, timeout=120)
    assert res.returncode == 2
    assert message in res.stderr and "usage:" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


RECIPES = [(a, e) for a in ("ppo", "sac") for e in ("otd_gym/EVLaneChange-v0", "otd_gym/EVCycle-v0")]
SMALL = {"ppo": {"n_steps": 64, "batch_size": 64}, "sac": {"learning_starts": 100, "batch_size": 64}}
CYCLE_KW = {"cycle": "ece15", "window_s": 20.0}


@pytest.mark.parametrize("algo,env", RECIPES)
def test_every_recipe_runs_under_train_py(tmp_path, algo, env):
    small = [f"{k}={v}" for k, v in SMALL[algo].items()]
    extra = ["--env-kwargs", "cycle=ece15", "window_s=20", "--eval-env-kwargs", "cycle=ece15",
             "window_s=20"] if "Cycle" in env else []
    n = 300 if "Cycle" in env else 2000
    res = train(tmp_path, "--algo", algo, "--env", env, "--timesteps", str(n), *extra, "--hyperparams", *small,
                f"eval_freq={n}")
    assert res.returncode == 0, res.stderr[-3000:]
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["timesteps"] >= n and steps_column(tmp_path / "evaluations.csv")


@pytest.mark.parametrize("algo,env", RECIPES)
def test_every_recipe_runs_under_rl_zoo(tmp_path, algo, env):
    """RL Zoo reads the yml as it is: the wrappers and the OTD callback included."""
    from stable_baselines3 import PPO, SAC

    import otd_gym  # noqa: F401
    from agents.policy import policy_spaces
    from agents.run_config import RunConfig
    from agents.training.train import load_recipe
    from otd_gym.evaluate import make_env

    n = 300 if "Cycle" in env else 2000
    cb = {"eval_freq": n // 2}
    hp = [f"{k}:{v}" for k, v in SMALL[algo].items()] + ["n_envs:2"]
    env_kw: list[str] = []
    if "Cycle" in env:
        cb["eval_env_kwargs"] = CYCLE_KW
        env_kw = ["--env-kwargs", "cycle:'ece15'", "window_s:20.0"]
    hp.append(f"callback:[{{'agents.training.callbacks.EvalVsOTD': {cb!r}}}]")
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", env, "--gym-packages", "otd_gym",
           "--conf-file", str(ROOT / "agents" / "hyperparams" / f"{algo}.yml"), "-n", str(n), "-f", str(tmp_path),
           "-tb", str(tmp_path / "tb"), "--eval-freq", "-1", "--seed", "1", "--hyperparams", *hp, *env_kw]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-3000:])
    name = env.replace("/", "-")
    model = next(tmp_path.glob(f"{algo}/{name}_*/{name}.zip"))
    evals = list((tmp_path / "tb").rglob("evaluations.csv"))
    assert evals and steps_column(evals[0])  # the OTD callback ran
    cfg = RunConfig.from_recipe(algo, env, load_recipe(ROOT / "agents" / "hyperparams" / f"{algo}.yml", env))
    m = {"ppo": PPO, "sac": SAC}[algo].load(model, device="cpu")  # our own file, just written
    obs_space, act_space = policy_spaces(cfg, make_env(env, CYCLE_KW if "Cycle" in env else {}))
    assert m.observation_space == obs_space and m.action_space == act_space  # train.py's policy interface
    # the project's evaluate reads the RL Zoo folder once its statistics are plain arrays
    from agents.convert_runs import main as convert
    from otd_gym.evaluate import evaluate

    assert convert([str(model.parent)]) == 0
    zoo = RunConfig.from_zoo(model.parent / name)
    assert zoo.residual_spec == cfg.residual_spec and zoo.action_repeat == cfg.action_repeat
    assert zoo.ke_shaping == cfg.ke_shaping and zoo.n_envs == 2 and zoo.target_timesteps == n
    res = evaluate(str(model.parent), env, CYCLE_KW if "Cycle" in env else {})
    assert res["episodes"][0]["steps"] > 0


def test_a_run_records_its_training_throughput(finished):
    """Each invocation's entry in config.json says how fast the env ran and how much of
    the wall time it took; the summary prints it."""
    out, res = finished
    h = json.loads((out / "config.json").read_text())["history"][-1]
    assert h["env_steps_per_s"] > 0 and 0.0 < h["env_time_share"] <= 1.0
    # the steps per second times the minutes are the steps this invocation took, to the
    # rounding of the minutes (3 decimals: +-0.03 s, a tenth of a short run on a fast machine)
    steps = h["steps_to"] - h["steps_from"]
    assert h["env_steps_per_s"] * h["minutes"] * 60.0 == pytest.approx(
        steps, rel=0.05, abs=h["env_steps_per_s"] * 0.0005 * 60.0)
    assert any(line.startswith("throughput: ") for line in res.stdout.splitlines())
