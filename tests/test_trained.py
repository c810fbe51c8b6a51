"""The committed policies load and beat OTD on the two headline metrics.

A change to the plant, reward or observation that invalidates them fails here until they
are retrained (and the env's version is bumped).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from otd_gym.evaluate import evaluate
from otd_gym.scenarios.cycles import load_cycle

TRAINED = Path(__file__).resolve().parents[1] / "agents" / "trained"
HEADLINE = {
    "EVLaneChange-v0": ("otd_gym/EVLaneChange-v0", {"mu": 0.55}),
    "EVCycle-v0": ("otd_gym/EVCycle-v0", {"cycle": "nedc"}),
}


def _runs(task: str) -> dict[str, list[Path]]:
    out: dict[str, list[Path]] = {}
    for d in sorted((TRAINED / task).glob("*-seed*")):
        if (d / "model.zip").is_file():
            out.setdefault(d.name.split("-seed")[0], []).append(d)
    return out


def _beats(task: str, m: dict, otd: dict) -> bool:
    if task == "EVLaneChange-v0":
        return (m["yaw_rate_rmse"] < otd["yaw_rate_rmse"] and m["trace_valid"] == 1.0
                and m["max_abs_sideslip_rad"] <= otd["max_abs_sideslip_rad"])
    dist = load_cycle("nedc").distance_km
    return (m["energy_kJ"] < otd["energy_kJ"] and m["trace_valid"] == 1.0
            and abs(m["distance_km"] - dist) <= 0.005 * dist)


@pytest.mark.parametrize("task", sorted(HEADLINE))
def test_every_seed_of_some_algorithm_beats_otd(task):
    runs = _runs(task)
    if not runs:
        pytest.skip(f"no trained policies committed under {TRAINED / task}")
    env_id, kw = HEADLINE[task]
    otd = evaluate("otd", env_id, kw, episodes=1, seed=0)["mean"]
    winners = []
    for algo, dirs in runs.items():
        results = [evaluate(str(d / "model.zip"), env_id, kw, episodes=1, seed=0)["mean"] for d in dirs]
        if len(dirs) >= 3 and all(_beats(task, m, otd) for m in results):
            winners.append(algo)
    assert winners, f"no algorithm with >= 3 seeds beats OTD on every seed in {task}"
