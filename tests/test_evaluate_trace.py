"""``evaluate(..., trace=PATH)`` and ``python -m otd_gym evaluate --trace FILE.csv``: the
first episode written step by step as CSV."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import otd_gym  # noqa: F401  (registers the env ids)
from otd_gym import evaluate as E
from otd_gym.evaluate import ConfigError, TraceWriter, evaluate

ROOT = Path(__file__).resolve().parents[1]
LANE = "otd_gym/EVLaneChange-v0"
REQUIRED = ("time_s", "speed_mps", "speed_ref_mps", "yaw_rate", "yaw_rate_ref", "sideslip", "x_m", "y_m",
            "battery_power_W")
# short scenarios per env id; an id not listed runs with its defaults
SHORT = {"otd_gym/EVCycle-v0": {"window_s": 5}, "otd_gym/EVDoubleLaneChange-v0": {"speed_kmh": 60.0}}


def _read(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as fh:
        header, *rows = list(csv.reader(fh))
    return header, rows


def _column(header: list[str], rows: list[list[str]], name: str) -> np.ndarray:
    j = header.index(name)
    return np.array([float(r[j]) for r in rows])


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, "-m", "otd_gym", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_trace_rows_columns_time_and_energy(tmp_path):
    path = tmp_path / "trace.csv"
    dt = 0.04  # not the default 0.02: the time column follows the env's control step
    res = evaluate("otd", LANE, {"control_dt": dt}, episodes=2, seed=5, record=True, trace=path)
    header, rows = _read(path)
    assert set(REQUIRED) <= set(header) and len(set(header)) == len(header)
    # scalars in the env's own order first, then the wheel vectors, reward terms, reward, action
    assert header[:3] == ["time_s", "speed_mps", "speed_ref_mps"]
    assert [f"motor_torque_Nm_{w}" for w in ("fl", "fr", "rl", "rr")] == \
        header[header.index("motor_torque_Nm_fl"):header.index("motor_torque_Nm_fl") + 4]
    assert any(h.startswith("reward_") for h in header) and header[-5:] == [
        "reward", "action_fl", "action_fr", "action_rl", "action_rr"]
    assert all(len(r) == len(header) for r in rows)
    first = res["episodes"][0]
    assert len(rows) == first["steps"] + 1  # the reset row and one row per control step
    t = _column(header, rows, "time_s")
    assert t[0] == 0.0 and np.allclose(np.diff(t), dt, rtol=0, atol=1e-9)
    energy_j = _column(header, rows, "battery_energy_J")[-1]
    assert energy_j == pytest.approx(first["energy_kJ"] * 1000.0, rel=1e-12)
    # full precision: every value reads back bit for bit as the recorded trace of that episode
    rec = res["traces"][0]
    for name in ("time_s", "speed_mps", "yaw_rate", "sideslip", "x_m", "battery_power_W", "battery_energy_J"):
        assert np.array_equal(_column(header, rows, name), rec[name]), name
    assert np.array_equal(np.column_stack([_column(header, rows, f"motor_torque_Nm_{w}")
                                           for w in ("fl", "fr", "rl", "rr")]), rec["motor_torque_Nm"])
    assert math.isnan(_column(header, rows, "reward")[0]) and np.isfinite(_column(header, rows, "reward")[1:]).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trace.csv"]  # no temporary left behind


@pytest.mark.parametrize("env_id", sorted(i for i in gym.registry if i.startswith("otd_gym/")))
def test_trace_every_registered_env(tmp_path, env_id):
    path = tmp_path / "t.csv"
    res = evaluate("even", env_id, SHORT.get(env_id, {}), episodes=1, seed=0, trace=path)
    header, rows = _read(path)
    assert set(REQUIRED) <= set(header)
    assert len(rows) == res["episodes"][0]["steps"] + 1
    assert _column(header, rows, "battery_energy_J")[-1] == pytest.approx(
        res["episodes"][0]["energy_kJ"] * 1000.0, rel=1e-12)


def test_trace_header_follows_the_info_dict(tmp_path):
    """Columns come from the info dict, not a fixed list: a new scalar, an int, a bool, a
    vector, a dict of terms (a string is no column); a key a later step lacks is empty."""
    writer = TraceWriter(tmp_path / "t.csv")
    info = {"time_s": 0.0, "station_m": 1.5, "lap": 2, "flag": True, "tq": np.arange(4.0),
            "reward_terms": {"energy": -0.5}, "name": "not a column"}
    writer(0, np.zeros(3), None, float("nan"), info)
    writer(1, np.zeros(3), np.array([0.1, 0.2, 0.3, 0.4]), 1 / 3,
           {**info, "time_s": 0.02, "flag": np.bool_(False), "station_m": np.float64(1 / 3), "lap": None})
    header, rows = _read(writer.commit())
    assert header == ["time_s", "station_m", "lap", "flag", "tq_fl", "tq_fr", "tq_rl", "tq_rr", "reward_energy",
                      "reward", "action_fl", "action_fr", "action_rl", "action_rr"]
    assert rows == [["0.0", "1.5", "2", "1", "0.0", "1.0", "2.0", "3.0", "-0.5", "nan", "nan", "nan", "nan", "nan"],
                    ["0.02", repr(1 / 3), "", "0", "0.0", "1.0", "2.0", "3.0", "-0.5", repr(1 / 3),
                     "0.1", "0.2", "0.3", "0.4"]]


def test_trace_bad_folder_is_a_config_error_before_any_simulation(tmp_path, monkeypatch):
    def no_rollout(*args, **kwargs):
        raise AssertionError("simulated although the trace path is bad")

    monkeypatch.setattr(E, "rollout", no_rollout)
    missing = tmp_path / "no_such_dir"
    with pytest.raises(ConfigError, match="no_such_dir.*does not exist"):
        evaluate("even", LANE, trace=missing / "t.csv")
    with pytest.raises(ConfigError, match="is a folder"):
        evaluate("even", LANE, trace=tmp_path)
    assert not missing.exists() and list(tmp_path.iterdir()) == []


class _Crash:
    """Drives ten steps evenly, then fails."""

    def __init__(self) -> None:
        self.calls = 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        if self.calls > 10:
            raise RuntimeError("agent crashed")
        return np.zeros(4, dtype=np.float32), state


def test_failed_run_loses_nothing(tmp_path):
    path = tmp_path / "trace.csv"
    path.write_text("old trace\n")
    with pytest.raises(RuntimeError, match="agent crashed"):
        evaluate(_Crash(), LANE, trace=path)
    assert path.read_text() == "old trace\n"  # the previous file stays whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trace.csv"]  # and no temporary is left


@pytest.mark.slow
def test_cli_trace(tmp_path):
    path, out = tmp_path / "lane.csv", tmp_path / "out.json"
    proc = _cli("evaluate", "--agent", "otd", "--env", LANE, "--trace", str(path), "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert f"wrote {path}" in proc.stdout
    header, rows = _read(path)
    assert set(REQUIRED) <= set(header)
    first = json.loads(out.read_text())["episodes"][0]
    assert len(rows) == first["steps"] + 1
    assert _column(header, rows, "battery_energy_J")[-1] == pytest.approx(first["energy_kJ"] * 1000.0, rel=1e-12)

    bad = _cli("evaluate", "--agent", "otd", "--env", LANE, "--trace", str(tmp_path / "missing" / "t.csv"))
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    errors = [ln for ln in bad.stderr.splitlines() if "error" in ln]
    assert len(errors) == 1 and "--trace" in errors[0] and "missing" in errors[0] and "does not exist" in errors[0]
