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
