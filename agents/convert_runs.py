"""Convert run directories from run format 1 to the current one (once, in place).

    python -m agents.convert_runs [RUN_DIR ...]      (default: agents/trained/*/*)

Format 1 (``train.py`` before :mod:`agents.run_config`) kept the residual's hold and
distance gain only when set, no ``action_repeat``, no evaluation or checkpoint interval and
no history, and kept the observation statistics only in the pickled ``vecnormalize.pkl``.
This script writes each ``config.json`` in format 2 (the interval inferred from the first
row of ``evaluations.csv``; one history entry holding the recorded command, steps and
minutes) and writes ``normalization.npz`` from ``vecnormalize.pkl``. It unpickles that
file: run it only on run directories you trust (the committed ones are this project's own).
A directory already in format 2 only gets a missing ``normalization.npz``.
"""

from __future__ import annotations

import argparse
import csv
import json
import pickle
import sys
from pathlib import Path
from typing import Any

from agents.run_config import CONFIG, FORMAT, NORM, VECNORM, NormStats, RunConfig, typed

ROOT = Path(__file__).resolve().parents[1]


def _first_eval_step(run_dir: Path) -> int | None:
    path = run_dir / "evaluations.csv"
    if not path.is_file():
        return None
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    return int(float(rows[0]["timesteps"])) if rows else None


def from_format1(data: dict[str, Any], run_dir: Path) -> RunConfig:
    """A format-1 ``config.json`` (a dict) as a :class:`RunConfig`."""
    hold = int(data.get("residual_hold", 1) or 1)
    freq = _first_eval_step(run_dir) or 50000
    minutes = float(data.get("train_minutes", 0.0) or 0.0)
    steps = int(data["timesteps"])
    return RunConfig(
        algo=str(data["algo"]), env=str(data["env"]), seed=int(data["seed"]),
        env_kwargs=typed(dict(data["env_kwargs"])), eval_env_kwargs=typed(dict(data["eval_env_kwargs"])),
        n_envs=int(data["n_envs"]), target_timesteps=int(data["target_timesteps"]),
        policy=str(data.get("policy", "MlpPolicy")), hyperparams=typed(dict(data["hyperparams"])),
        normalize={k: bool(v) for k, v in dict(data["normalize"]).items()},
        residual=float(data.get("residual", 0.0) or 0.0), residual_mode=data.get("residual_mode"),
        residual_hold=hold, residual_distance_gain=float(data.get("residual_distance_gain", 0.0) or 0.0),
        action_repeat=hold, ke_shaping=bool(data.get("ke_shaping", False)), eval_freq=freq,
        checkpoint_freq=freq, command=str(data["command"]), timesteps=steps, train_minutes=minutes,
        status=str(data.get("status", "done")),
        history=[{"command": str(data["command"]), "started_utc": None, "steps_from": 0, "steps_to": steps,
                  "minutes": minutes, "status": str(data.get("status", "done")),
                  "note": "converted from run format 1, which kept one record for all invocations"}],
    )


def convert(run_dir: Path) -> list[str]:
    """Convert one run directory; returns what was written."""
    done = []
    data = json.loads((run_dir / CONFIG).read_text())
    if data.get("format") != FORMAT:
        from_format1(data, run_dir).save(run_dir)
        done.append(CONFIG)
    cfg = RunConfig.load(run_dir)
    if cfg.norm_obs and not (run_dir / NORM).is_file():
        if not (run_dir / VECNORM).is_file():
            raise SystemExit(f"convert_runs: error: {run_dir} lacks {VECNORM}; cannot write {NORM}")
        with open(run_dir / VECNORM, "rb") as fh:
            vn = pickle.load(fh)  # our own trusted file (see the module docstring)
        NormStats.from_vecnormalize(vn).save(run_dir / NORM)
        done.append(NORM)
    return done


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="*", type=Path)
    args = p.parse_args(argv)
    runs = args.runs or sorted(d for d in (ROOT / "agents" / "trained").glob("*/*") if (d / CONFIG).is_file())
    for d in runs:
        if not (d / CONFIG).is_file():
            p.exit(2, f"convert_runs: error: {d} has no {CONFIG}\n")
        wrote = convert(d)
        print(f"{d}: {'wrote ' + ', '.join(wrote) if wrote else 'already current'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
