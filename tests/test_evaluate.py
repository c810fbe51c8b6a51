"""``python -m otd_gym evaluate``: CLI end to end, argument parsing, agents, determinism."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from otd_gym.evaluate import evaluate, format_table, parse_env_kwargs
from otd_gym.metrics import METRIC_KEYS

ROOT = Path(__file__).resolve().parents[1]
CYCLE = "otd_gym/EVCycle-v0"
SHORT = {"window_s": 30, "mu": 0.8}


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, "-m", "otd_gym", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("evaluate")
    out, figs = tmp / "out.json", tmp / "figs"
    proc = _cli("evaluate", "--agent", "even", "--env", CYCLE, "--env-kwargs", "window_s=30", "mu=0.8",
                "--episodes", "2", "--seed", "3", "--json", str(out), "--plot", str(figs))
    return proc, out, figs


@pytest.mark.slow
def test_cli_end_to_end(cli_run):
    proc, out, figs = cli_run
    assert proc.returncode == 0, proc.stderr
    assert "mean" in proc.stdout and "energy_kJ" in proc.stdout
    res = json.loads(out.read_text())
    assert {"agent", "env", "env_kwargs", "episodes", "mean"} <= set(res)
    assert res["agent"] == "even" and res["env"] == CYCLE
    assert res["env_kwargs"] == {"window_s": 30, "mu": 0.8}
    assert isinstance(res["env_kwargs"]["window_s"], int) and isinstance(res["env_kwargs"]["mu"], float)
    assert len(res["episodes"]) == 2
    assert [e["seed"] for e in res["episodes"]] == [3, 4]
    for ep in res["episodes"]:
        assert set(METRIC_KEYS) <= set(ep)
        assert isinstance(ep["trace_valid"], bool)
        for key in METRIC_KEYS:
            if key != "trace_valid":
                assert isinstance(ep[key], float) and math.isfinite(ep[key]), key
        assert ep["distance_km"] > 0
    assert set(res["mean"]) == set(METRIC_KEYS)
    for key in METRIC_KEYS:
        expect = np.mean([float(e[key]) for e in res["episodes"]])
        assert res["mean"][key] == pytest.approx(expect, rel=1e-12, abs=1e-15), key
    pngs = list(figs.glob("*.png"))
    assert len(pngs) >= 1 and all(p.stat().st_size > 1000 for p in pngs)


@pytest.mark.slow
def test_same_seed_same_metrics(cli_run):
    _, out, _ = cli_run
    first = evaluate("even", CYCLE, SHORT, episodes=2, seed=3)
    second = evaluate("even", CYCLE, SHORT, episodes=2, seed=3)
    assert json.dumps(first, sort_keys=True) == json.dumps(second, sort_keys=True)
    cli = json.loads(out.read_text())
    assert cli["episodes"] == first["episodes"] and cli["mean"] == first["mean"]
    other = evaluate("even", CYCLE, SHORT, episodes=1, seed=99)
    assert other["episodes"][0]["energy_kJ"] != first["episodes"][0]["energy_kJ"]  # windows differ


def test_record_trace_and_table():
    res = evaluate("fwd", CYCLE, SHORT, episodes=1, seed=0, record=True)
    (trace,) = res.pop("traces")
    n = res["episodes"][0]["steps"] + 1  # reset row + one row per step
    assert trace["time_s"].shape == (n,) and trace["motor_torque_Nm"].shape == (n, 4)
    assert trace["action"].shape == (n, 4) and np.all(trace["motor_torque_Nm"][1:, 2:] <= 1e-9)
    json.dumps(res, allow_nan=False)
    table = format_table(res)
    assert "fwd" in table and "mean" in table and len(table.splitlines()) == 6


@pytest.mark.parametrize(("item", "value"), [
    ("x=0.55", 0.55), ("x=3", 3), ("x=false", False), ("x=true", True), ("x=null", None),
    ("x=nedc", "nedc"), ("x=b=c", "b=c"), ("x=[0.8,0.8,0.5,0.5]", [0.8, 0.8, 0.5, 0.5]),
    ("x=", ""), ("x=NaN", "NaN"),
])
def test_parse_env_kwargs(item, value):
    out = parse_env_kwargs([item])
    assert out == {"x": value} and type(out["x"]) is type(value)


def test_parse_env_kwargs_several_and_malformed():
    assert parse_env_kwargs(["mu=0.55", "cycle=nedc", "regen=false"]) == {
        "mu": 0.55, "cycle": "nedc", "regen": False}
    assert parse_env_kwargs([]) == {} and parse_env_kwargs(None) == {}
    for bad in ("mu", "=3"):
        with pytest.raises(ValueError, match=repr(bad).replace("[", r"\[")):
            parse_env_kwargs(["a=1", bad])


@pytest.mark.slow
def test_unknown_agent_names_allowed():
    proc = _cli("evaluate", "--agent", "nosuch", "--env", CYCLE, "--env-kwargs", "window_s=5")
    assert proc.returncode != 0
    assert "nosuch" in proc.stderr and all(n in proc.stderr for n in ("even", "fwd", "rwd"))
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_bad_env_kwarg_is_clean_error():
    proc = _cli("evaluate", "--agent", "even", "--env", CYCLE, "--env-kwargs", "no_such_kw=1", "mu=0.8")
    assert proc.returncode == 2
    assert "no_such_kw" in proc.stderr and "Traceback" not in proc.stderr
    assert len([ln for ln in proc.stderr.splitlines() if "error" in ln]) == 1


def test_episode_rows_carry_the_envs_manoeuvre_metrics():
    """The double lane change reports its cones: evaluate keeps them per episode (and the
    JSON written by --json is this dict), so scripts can read cone_hits."""
    res = evaluate("even", "otd_gym/EVDoubleLaneChange-v0", {"speed_kmh": 60.0}, episodes=1, seed=0)
    man = res["episodes"][0]["manoeuvre_metrics"]
    assert isinstance(man["cone_hits"], int) and man["cone_hits"] >= 0
    assert "manoeuvre_metrics" not in res["mean"]
    cyc = evaluate("even", CYCLE, {"window_s": 5}, episodes=1, seed=0)
    assert "manoeuvre_metrics" not in cyc["episodes"][0]  # a cycle has none


# -- bad input: one-line errors naming the thing, the value and what is allowed -------------
def _main_refuses(capsys, *argv: str) -> str:
    from otd_gym.__main__ import main

    with pytest.raises(SystemExit) as exc:
        main(["evaluate", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len([ln for ln in err.splitlines() if "error" in ln]) == 1, err
    return err


def test_a_key_given_twice_is_a_named_error(capsys):
    with pytest.raises(ValueError, match=r"env kwarg 'mu' given twice \(mu=0.55, mu=0.9\); allowed: each key once"):
        parse_env_kwargs(["mu=0.55", "mu=0.9"])
    err = _main_refuses(capsys, "--agent", "even", "--env", CYCLE, "--env-kwargs", "mu=0.55", "mu=0.9")
    assert "--env-kwargs: env kwarg 'mu' given twice" in err


def test_a_negative_seed_is_refused_with_the_allowed_range(capsys):
    err = _main_refuses(capsys, "--agent", "even", "--env", CYCLE, "--seed", "-3")
    assert "argument --seed: -3 < 0; allowed: an integer >= 0" in err
    from otd_gym.evaluate import ConfigError

    with pytest.raises(ConfigError, match=r"seed = -3; allowed: an integer >= 0"):
        evaluate("even", CYCLE, {"window_s": 5}, seed=-3)


def _run_dir_with(tmp_path: Path, model: bytes | None) -> Path:
    run = tmp_path / "run"
    run.mkdir()
    src = ROOT / "agents" / "trained" / "EVLaneChange-v0" / "ppo-seed0"
    for name in ("config.json", "normalization.npz"):
        (run / name).write_bytes((src / name).read_bytes())
    if model is not None:
        (run / "model.zip").write_bytes(model)
    return run


def test_a_corrupt_model_zip_is_a_one_line_error(capsys, tmp_path):
    import io
    import zipfile

    run = _run_dir_with(tmp_path, b"not a zip at all")
    err = _main_refuses(capsys, "--agent", str(run), "--env", "otd_gym/EVLaneChange-v0", "--baseline", "none")
    assert f"{run / 'model.zip'}: not a zip file" in err and "BadZipFile" not in err
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("other", "x")
    (run / "model.zip").write_bytes(buf.getvalue())
    err = _main_refuses(capsys, "--agent", str(run), "--env", "otd_gym/EVLaneChange-v0")
    assert "a zip without the 'data' entry: not a stable-baselines3 model" in err
    good = ROOT / "agents" / "trained" / "EVLaneChange-v0" / "ppo-seed0" / "model.zip"
    (run / "model.zip").write_bytes(good.read_bytes()[: good.stat().st_size // 2])  # cut short
    err = _main_refuses(capsys, "--agent", str(run), "--env", "otd_gym/EVLaneChange-v0")
    assert f"{run / 'model.zip'}: " in err
    with zipfile.ZipFile(good) as z, zipfile.ZipFile(run / "model.zip", "w") as o:  # its weights garbled
        for name in z.namelist():
            o.writestr(name, b"garbage" if name == "policy.pth" else z.read(name))
    err = _main_refuses(capsys, "--agent", str(run), "--env", "otd_gym/EVLaneChange-v0")
    assert f"{run / 'model.zip'}: the PPO model does not load (UnpicklingError: " in err


def test_a_folder_that_is_no_run_says_so(capsys, tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    err = _main_refuses(capsys, "--agent", str(tmp_path), "--env", CYCLE)
    assert f"agent {str(tmp_path)!r}: the folder exists but is no run: it holds no model.zip" in err
    assert "not found" not in err
    err = _main_refuses(capsys, "--agent", str(tmp_path / "nosuch.zip"), "--env", CYCLE)
    assert "not found" in err  # what does not exist is not found


# -- --baseline: the agent beside OTD on the same env and seeds -------------------------------
def test_the_agent_is_shown_beside_otd_on_the_same_env_and_seeds(capsys, tmp_path):
    from otd_gym.__main__ import main

    out = tmp_path / "out.json"
    assert main(["evaluate", "--agent", "even", "--env", CYCLE, "--env-kwargs", "window_s=5", "--seed", "2",
                 "--episodes", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    i = next(j for j, ln in enumerate(lines) if ln.startswith("side by side"))
    assert "mean over 2 episodes, seeds 2..3" in lines[i]
    assert [ln.split()[0] for ln in lines[i + 3:i + 5]] == ["even", "otd"]
    res = json.loads(out.read_text())
    otd = res["baselines"]["otd"]
    assert [e["seed"] for e in otd["episodes"]] == [2, 3] and otd["env_kwargs"] == res["env_kwargs"]
    assert otd["mean"] == evaluate("otd", CYCLE, {"window_s": 5}, episodes=2, seed=2)["mean"]
    assert lines[i + 4].split()[1] == f"{otd['mean']['energy_kJ']:.2f}"

    assert main(["evaluate", "--agent", "even", "--env", CYCLE, "--env-kwargs", "window_s=5",
                 "--baseline", "otd,fwd", "even"]) == 0  # a list; the agent itself is not run twice
    lines = capsys.readouterr().out.splitlines()
    i = next(j for j, ln in enumerate(lines) if ln.startswith("side by side"))
    assert [ln.split()[0] for ln in lines[i + 3:]] == ["even", "otd", "fwd"]
    assert main(["evaluate", "--agent", "even", "--env", CYCLE, "--env-kwargs", "window_s=5",
                 "--baseline", "none"]) == 0
    assert "side by side" not in capsys.readouterr().out


def test_a_bad_baseline_is_a_named_error(capsys):
    err = _main_refuses(capsys, "--agent", "even", "--env", CYCLE, "--baseline", "nosuch")
    assert "--baseline: 'nosuch' is neither a registered agent nor a model file; allowed: " in err
    assert "otd" in err and "none" in err
    err = _main_refuses(capsys, "--agent", "even", "--env", CYCLE, "--baseline", "none", "otd")
    assert "--baseline: none with other names" in err


def test_an_agent_with_kwargs_is_run_beside_the_plain_baseline_of_its_name():
    import argparse

    from otd_gym.__main__ import _baselines

    parser = argparse.ArgumentParser()
    assert _baselines(parser, ["dp,otd"], "dp") == ["otd"]  # the same agent is not run twice
    assert _baselines(parser, ["dp,otd"], "dp", agent_has_kwargs=True) == ["dp", "otd"]
