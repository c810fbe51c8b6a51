"""agents.sweep: configuration errors (fast, before Ray starts), the results table, and
sweeps of tiny train.py runs on a local Ray of 2 CPUs (slow): a two-trial grid over seeds,
and an Optuna sweep whose driver is killed (SIGKILL) after its first trial and resumed."""

from __future__ import annotations

import fcntl
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

from agents import sweep
from otd_gym.metrics import METRIC_KEYS

ROOT = Path(__file__).resolve().parents[2]
# the smallest PPO run that trains, checkpoints and evaluates (n_steps x n_envs = one rollout of 500)
TINY_HP = {"n_envs": 2, "n_steps": 250, "batch_size": 250, "n_epochs": 2, "eval_freq": 100000,
           "checkpoint_freq": 500}
BASE = {"algo": "ppo", "env": "otd_gym/EVLaneChange-v0", "timesteps": 500, "seeds": [0, 1],
        "hyperparams": TINY_HP, "metric": "yaw_rate_rmse", "mode": "min"}


def write(tmp_path: Path, name: str, **changes) -> Path:
    cfg = {**BASE, **changes}
    cfg = {k: v for k, v in cfg.items() if v is not None}
    path = tmp_path / f"{name}.yml"
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def sweep_cmd(config: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "agents.sweep", "--config", str(config), "--out", str(out), "--num-cpus", "2",
            *extra]


def env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}


# -- configuration errors: named, exit 2, nothing started ----------------------------------
BAD = {
    "unknown key": ({"learning_rat": 0.001}, ["'learning_rat'", "0.001", "allowed:", "hyperparams"]),
    "unknown distribution": ({"search": {"learning_rate": {"lognormal": [1.0e-4, 1.0e-3]}}},
                             ["search.learning_rate", "'lognormal'", "allowed:", "loguniform", "choice"]),
    "metric": ({"metric": "reward"}, ["metric", "'reward'", "allowed:", *METRIC_KEYS]),
    "mode": ({"mode": "minimise"}, ["mode", "'minimise'", "allowed: min, max"]),
    "env": ({"env": "otd_gym/EVDrift-v0"}, ["env", "'otd_gym/EVDrift-v0'", "not registered", "allowed:",
                                             "otd_gym/EVLaneChange-v0"]),
    "algo": ({"algo": "td3"}, ["algo", "'td3'", "allowed: ppo, sac"]),
    "bound as text": ({"search": {"learning_rate": {"loguniform": ["1e-4", 1.0e-3]}}},
                      ["search.learning_rate", "'1e-4'", "with a dot"]),
    "num_samples without search": ({"num_samples": 4}, ["num_samples", "4", "without a search block"]),
    "reserved hyperparameter": ({"hyperparams": {"n_timesteps": 10}}, ["hyperparams.n_timesteps", "'timesteps'"]),
    "seeds": ({"seeds": [0, 0]}, ["seeds", "[0, 0]", "distinct"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_config_is_a_named_error_before_anything_starts(tmp_path, capsys, case):
    changes, words = BAD[case]
    config = write(tmp_path, "bad", **changes)
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        sweep.main(["--config", str(config), "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m agents.sweep: error: ") and err.count("\n") == 1, err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists()  # nothing written, no Ray started


def test_bad_config_exits_2_on_the_command_line(tmp_path):
    config = write(tmp_path, "bad", mode="best")
    res = subprocess.run(sweep_cmd(config, tmp_path / "out"), capture_output=True, text=True, cwd=ROOT, env=env(),
                         timeout=120)
    assert res.returncode == 2, res.stderr[-2000:]
    assert "mode: 'best'; allowed: min, max" in res.stderr
    assert not (tmp_path / "out").exists()


def test_an_existing_sweep_needs_resume_and_the_same_config(tmp_path, capsys):
    config = write(tmp_path, "s")
    root = tmp_path / "out" / "s"
    root.mkdir(parents=True)
    (root / "sweep.json").write_text(json.dumps({"config": sweep.load_config(config).to_dict()}))
    with pytest.raises(SystemExit) as exc:
        sweep.main(["--config", str(config), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and f"{root} exists" in err and "--resume" in err, err
    changed = write(tmp_path, "s", timesteps=900)
    with pytest.raises(SystemExit) as exc:
        sweep.main(["--config", str(changed), "--out", str(tmp_path / "out"), "--resume"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "changes 'timesteps' from 500 to 900" in err, err


def test_committed_sweeps_are_the_committed_recipes():
    lane = sweep.load_config(ROOT / "agents" / "sweeps" / "lane_change_seeds.yml")
    assert (lane.algo, lane.env, lane.timesteps, lane.seeds, lane.search) == (
        "ppo", "otd_gym/EVLaneChange-v0", 1500000, (0, 1, 2), {})
    cycle = sweep.load_config(ROOT / "agents" / "sweeps" / "cycle_seeds.yml")
    assert (cycle.algo, cycle.env, cycle.timesteps, cycle.seeds) == ("sac", "otd_gym/EVCycle-v0", 250000, (0, 1, 2))
    assert (lane.name, cycle.name) == ("EVLaneChange-v0", "EVCycle-v0")  # agents.report's task folders
    searches = [sweep.load_config(p) for p in sorted((ROOT / "agents" / "sweeps").glob("*.yml"))]
    assert any(s.search for s in searches)
    for s in searches:
        assert s.n_trials == (s.num_samples if s.search else 1) * len(s.seeds)


def test_values_reach_train_py_as_yaml_that_reads_back_equal(tmp_path):
    cfg = sweep.load_config(write(tmp_path, "v", env_kwargs={"mu_range": [0.3, 1.0]},
                                  hyperparams={"policy_kwargs": "dict(net_arch=[64, 64])", "ent_coef": "auto"}))
    cmd = sweep.train_command({**cfg.to_dict()}, 1, {"learning_rate": 1e-05}, tmp_path / "t", resume=True)
    assert cmd[1] == str(ROOT / "train.py") and cmd[-1] == "--resume" and "--no-progress" in cmd
    assert cmd[cmd.index("--seed") + 1] == "1" and cmd[cmd.index("--out") + 1] == str(tmp_path / "t")
    pairs = dict(a.split("=", 1) for a in cmd if "=" in a)
    assert yaml.safe_load(pairs["learning_rate"]) == 1e-05  # not the string "1e-05"
    assert yaml.safe_load(pairs["mu_range"]) == [0.3, 1.0]
    assert yaml.safe_load(pairs["policy_kwargs"]) == "dict(net_arch=[64, 64])"
    assert yaml.safe_load(pairs["ent_coef"]) == "auto" and "n_envs" not in pairs  # the file's own dict, as given


def fake_run(root: Path, tid: str, seed: int, cfg: int | None, value: float | None, otd: float = 2.0,
             minutes: float = 1.5) -> None:
    d = root / tid
    d.mkdir(parents=True)
    (root / sweep.BOOK).mkdir(exist_ok=True)
    (root / sweep.BOOK / f"{tid}.json").write_text(json.dumps({"trial": tid, "seed": seed, "cfg": cfg, "params": {}}))
    (d / "config.json").write_text(json.dumps({"status": "done" if value is not None else "running",
                                               "train_minutes": minutes, "timesteps": 10}))
    if value is not None:
        mean = dict.fromkeys(METRIC_KEYS, 0.0) | {"yaw_rate_rmse": value}
        (d / "eval.json").write_text(json.dumps({"mean": mean}))
        (d / "comparison.json").write_text(json.dumps({"policy": mean, "otd": {"yaw_rate_rmse": otd},
                                                       "even": {"yaw_rate_rmse": 5.0}}))


def test_agents_report_groups_the_trial_folders_as_it_groups_the_committed_runs(tmp_path):
    from agents.report import policies

    for tid, seed, cfg in (("ppo-seed0", 0, None), ("ppo-seed1", 1, None), ("cfg0-seed0", 0, 0), ("cfg0-seed1", 1, 0)):
        fake_run(tmp_path, tid, seed, cfg, 1.0)
        (tmp_path / tid / "model.zip").write_bytes(b"")
    assert sweep.trial_id("ppo", 1, None) == "ppo-seed1" and sweep.trial_id("sac", 2, 3) == "cfg3-seed2"
    assert {k: [p.name for p in v] for k, v in policies(tmp_path).items()} == {
        "ppo": ["ppo-seed0", "ppo-seed1"], "cfg0": ["cfg0-seed0", "cfg0-seed1"]}


@pytest.mark.parametrize("mode", ["min", "max"])
def test_results_rank_by_the_metric_with_a_student_t_interval(tmp_path, mode):
    cfg = sweep.load_config(write(tmp_path, "r", seeds=[0, 1, 2], mode=mode,
                                  search={"learning_rate": {"loguniform": [1.0e-4, 1.0e-3]}}, num_samples=2))
    root = tmp_path / "r"
    for seed, v in enumerate((1.0, 2.0, 3.0)):
        fake_run(root, f"cfg0-seed{seed}", seed, 0, v)
    fake_run(root, "cfg1-seed0", 0, 1, 0.5)
    fake_run(root, "cfg1-seed1", 1, 1, None)  # cut: not a result
    res = sweep.write_results(cfg, root)
    g = {c["cfg"]: c for c in res["configurations"]}
    assert g[0]["mean"] == pytest.approx(2.0)
    assert g[0]["ci95"] == pytest.approx(4.302653 * 1.0 / math.sqrt(3), rel=1e-5)  # t(0.975, 2) s / sqrt(n)
    assert g[0]["vs_otd_pct"] == pytest.approx(0.0) and g[0]["minutes_per_trial"] == pytest.approx(1.5)
    assert g[1]["ci95"] is None and g[1]["seeds_done"] == [0] and g[1]["seeds_unfinished"] == [1]
    order = [t["trial"] for t in res["trials"]]
    ranked = ["cfg1-seed0", "cfg0-seed0", "cfg0-seed1", "cfg0-seed2"]
    assert order == (ranked if mode == "min" else ranked[::-1]) + ["cfg1-seed1"]
    assert [c["cfg"] for c in res["configurations"]] == ([1, 0] if mode == "min" else [0, 1])
    assert res["finished_trials"] == 4 and res["expected_trials"] == 6 and not res["complete"]
    md = (root / "results.md").read_text()
    assert "2 ± 2.5" in md and "| otd |" in md and "unfinished" in md
    assert json.loads((root / "results.json").read_text()) == json.loads(json.dumps(res))


class Trainer:
    """Stands in for train.py in the trial function: records the command, writes a finished run."""

    def __init__(self, monkeypatch):
        self.commands: list[list[str]] = []
        self.reports: list[dict] = []
        monkeypatch.setattr(sweep, "subprocess", SimpleNamespace(Popen=self.Popen, STDOUT=subprocess.STDOUT))
        monkeypatch.setattr("ray.tune.report", lambda metrics, **kw: self.reports.append(metrics))

    def Popen(self, cmd, stdout, **kw):
        self.commands.append(cmd)
        out = Path(cmd[cmd.index("--out") + 1])
        if "--resume" not in cmd:  # train.py starts a fresh run only in an empty (or new) directory
            assert not out.exists() or not any(out.iterdir()), sorted(out.iterdir())
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps({"status": "done", "train_minutes": 0.5, "timesteps": 10}))
        mean = dict.fromkeys(METRIC_KEYS, 0.0) | {"yaw_rate_rmse": 0.25}
        (out / "eval.json").write_text(json.dumps({"mean": mean}))
        (out / "comparison.json").write_text(json.dumps({"policy": mean, "otd": mean, "even": mean}))
        stdout.write("fake train.py output\n")
        return subprocess.Popen(["true"])


def spec(tmp_path: Path) -> dict:
    return {**sweep.load_config(write(tmp_path, "t")).to_dict(), "root": str(tmp_path / "t")}


def test_a_finished_trial_is_reported_not_retrained(tmp_path, monkeypatch):
    fake_run(tmp_path / "t", "ppo-seed0", 0, None, 0.125, otd=0.5, minutes=4.0)
    before = {f.name: f.read_bytes() for f in (tmp_path / "t" / "ppo-seed0").iterdir()}
    trainer = Trainer(monkeypatch)
    sweep.run_trial({"seed": 0}, spec(tmp_path))
    assert trainer.commands == []
    (rep,) = trainer.reports
    assert (rep["yaw_rate_rmse"], rep["otd"], rep["train_minutes"], rep["trial"], rep["skipped"]) == (
        0.125, 0.5, 4.0, "ppo-seed0", True)
    assert rep["vs_otd_pct"] == pytest.approx(-75.0)
    after = {f.name: f.read_bytes() for f in (tmp_path / "t" / "ppo-seed0").iterdir() if f.name in before}
    assert after == before
    assert "finished before: reported, not retrained" in (tmp_path / "t" / "ppo-seed0" / "train.log").read_text()


def test_a_started_trial_resumes_and_a_new_one_starts(tmp_path, monkeypatch):
    trainer = Trainer(monkeypatch)
    fake_run(tmp_path / "t", "ppo-seed1", 1, None, None)  # config.json "running": cut
    sweep.run_trial({"seed": 1}, spec(tmp_path))
    sweep.run_trial({"seed": 0}, spec(tmp_path))
    resumed, fresh = trainer.commands
    assert resumed[-1] == "--resume" and "--resume" not in fresh
    assert [r["trial"] for r in trainer.reports] == ["ppo-seed1", "ppo-seed0"] and not trainer.reports[0]["skipped"]
    assert json.loads((tmp_path / "t" / sweep.BOOK / "ppo-seed0.json").read_text()) == {
        "trial": "ppo-seed0", "seed": 0, "cfg": None, "params": {}}
    for tid in ("ppo-seed0", "ppo-seed1"):  # the log moved into the run directory
        assert "fake train.py output" in (tmp_path / "t" / tid / "train.log").read_text()
        assert not (tmp_path / "t" / sweep.BOOK / f"{tid}.log").exists()


def test_a_trial_dir_of_other_parameters_is_refused_untouched(tmp_path, monkeypatch):
    trainer = Trainer(monkeypatch)
    record = tmp_path / "t" / sweep.BOOK / "cfg0-seed0.json"
    record.parent.mkdir(parents=True)
    record.write_text(json.dumps({"trial": "cfg0-seed0", "seed": 0, "cfg": 0, "params": {"learning_rate": 0.001}}))
    with pytest.raises(RuntimeError, match="holds trial"):
        sweep.run_trial({"learning_rate": 0.0002, sweep.CFG_INDEX: 0, sweep.TRIAL_INDEX: 0}, spec(tmp_path))
    assert trainer.commands == [] and json.loads(record.read_text())["params"] == {"learning_rate": 0.001}


def test_a_failed_train_py_fails_the_trial_with_its_log(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep, "subprocess", SimpleNamespace(STDOUT=subprocess.STDOUT, Popen=lambda cmd, stdout, **kw: (
        stdout.write("Traceback: boom\n"), subprocess.Popen(["sh", "-c", "exit 3"]))[1]))
    with pytest.raises(RuntimeError, match=r"(?s)train.py exited 3.*boom"):
        sweep.run_trial({"seed": 0}, spec(tmp_path))
    # it failed before train.py made a run directory: the log stays in the sweep's records
    assert "boom" in (tmp_path / "t" / sweep.BOOK / "ppo-seed0.log").read_text()
    assert not (tmp_path / "t" / "ppo-seed0").exists()


# -- sweeps on a local Ray -------------------------------------------------------------------
def assert_done(run: Path, seed: int, timesteps: int) -> dict:
    cfg = json.loads((run / "config.json").read_text())
    # a run resumed from a checkpoint between rollouts ends on a rollout boundary past its target
    assert cfg["status"] == "done" and cfg["seed"] == seed and cfg["target_timesteps"] == timesteps, cfg
    assert timesteps <= cfg["timesteps"] < timesteps + 500, cfg
    assert f"--out {run}" in cfg["command"] and "--no-progress" in cfg["command"]
    ev = json.loads((run / "eval.json").read_text())
    assert set(METRIC_KEYS) <= set(ev["mean"])
    assert (run / "model.zip").is_file() and "train.py exited 0" in (run / "train.log").read_text()
    return ev


@pytest.mark.slow
def test_two_trial_sweep_writes_both_runs_and_the_results_table(tmp_path):
    config = write(tmp_path, "two")
    res = subprocess.run(sweep_cmd(config, tmp_path / "out"), capture_output=True, text=True, cwd=ROOT, env=env(),
                         timeout=900)
    assert res.returncode == 0, res.stderr[-4000:]
    root = tmp_path / "out" / "two"
    values = {}
    for seed in (0, 1):
        run = root / f"ppo-seed{seed}"
        ev = assert_done(run, seed, 500)
        comp = json.loads((run / "comparison.json").read_text())
        values[f"ppo-seed{seed}"] = (ev["mean"]["yaw_rate_rmse"], comp["otd"]["yaw_rate_rmse"])
    table = json.loads((root / "results.json").read_text())
    assert table["complete"] and [t["trial"] for t in table["trials"]] == sorted(values, key=lambda k: values[k][0])
    for t in table["trials"]:
        assert (t["value"], t["otd"]) == pytest.approx(values[t["trial"]]) and t["train_minutes"] is not None
    (g,) = table["configurations"]
    assert g["mean"] == pytest.approx(sum(v for v, _ in values.values()) / 2) and g["ci95"] is not None
    md = (root / "results.md").read_text()
    assert "`ppo-seed0`" in md and "`ppo-seed1`" in md and "± " in md
    assert (root / "ray").is_dir()  # Tune's experiment state


def locked(root: Path, tid: str) -> bool:
    fd = os.open(root / sweep.BOOK / f"{tid}.lock", os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


@pytest.mark.slow
def test_killed_sweep_resumes_without_rerunning_the_finished_trial(tmp_path):
    # long enough that the cut trial's train.py, which outlives the killed driver by a moment,
    # cannot finish in that moment on a fast machine (3000 steps did: 0.6 s of PPO)
    config = write(tmp_path, "cut", timesteps=20000, search={"learning_rate": {"loguniform": [1.0e-4, 1.0e-3]}})
    out, root = tmp_path / "out", tmp_path / "out" / "cut"
    first, second = root / "cfg0-seed0", root / "cfg0-seed1"
    log = (tmp_path / "driver.log").open("w")
    driver = subprocess.Popen(sweep_cmd(config, out, "--max-concurrent", "1"), stdout=log, stderr=subprocess.STDOUT,
                              cwd=ROOT, env=env())
    t0 = time.time()
    try:
        while not (sweep.finished(first) and list((second / "checkpoints").glob("ckpt_*_steps.zip"))):
            assert driver.poll() is None, (tmp_path / "driver.log").read_text()[-3000:]
            assert time.time() - t0 < 600, "the first trial did not finish in 10 min"
            time.sleep(0.2)
    finally:
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait()
        log.close()
    assert not sweep.finished(second)  # cut mid-run, after a checkpoint
    before = {f: (first / f).read_bytes() for f in ("config.json", "eval.json", "comparison.json", "train.log")}
    model_mtime = (first / "model.zip").stat().st_mtime_ns
    params = json.loads((root / sweep.BOOK / "cfg0-seed1.json").read_text())["params"]
    t1 = time.time()
    while locked(root, "cfg0-seed1"):  # train.py dies with its Ray worker: no writer is left behind
        assert time.time() - t1 < 120, "train.py of the cut trial outlived the killed sweep"
        time.sleep(0.5)

    res = subprocess.run(sweep_cmd(config, out, "--max-concurrent", "1", "--resume"), capture_output=True, text=True,
                         cwd=ROOT, env=env(), timeout=900)
    assert res.returncode == 0, res.stderr[-4000:]
    assert "restoring the Tune experiment" in res.stderr
    # the finished trial was not rerun: nothing of it rewritten
    assert (first / "model.zip").stat().st_mtime_ns == model_mtime
    assert {f: (first / f).read_bytes() for f in before} == before
    # the cut trial resumed from its checkpoint with the same sampled configuration
    assert json.loads((root / sweep.BOOK / "cfg0-seed1.json").read_text())["params"] == params
    assert_done(second, 1, 20000)
    text = (second / "train.log").read_text()
    assert text.count("start: ") == 1 and text.count("resume: ") == 1 and "resuming from ckpt_" in text
    assert f"learning_rate={sweep.yaml_arg(params['learning_rate'], 'lr')}" in text
    table = json.loads((root / "results.json").read_text())
    assert table["complete"] and sorted(t["trial"] for t in table["trials"]) == ["cfg0-seed0", "cfg0-seed1"]
    (g,) = table["configurations"]
    assert g["cfg"] == 0 and g["params"] == params and g["seeds_done"] == [0, 1]
