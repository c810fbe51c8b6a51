"""Regenerate the OTD golden file (only when a change is meant to alter OTD's behaviour):

    python tests/data/make_golden.py
"""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import otd_gym  # noqa: F401
from otd_gym.agent_registry import make_agent

SAMPLE_STEPS = (1000, 5000, 20000, 35000, 50000, 57000)
HERE = Path(__file__).resolve().parent


def run(regen: bool) -> dict:
    env = gym.make("otd_gym/EVCycle-v0", regen=regen)
    agent = make_agent("otd", env)
    obs, _ = env.reset(seed=0)
    samples = {}
    k = 0
    while True:
        obs, _, te, tr, info = env.step(agent.predict(obs)[0])
        k += 1
        if k in SAMPLE_STEPS:
            samples[str(k)] = np.round(info["motor_torque_Nm"], 9).tolist()
        if te or tr:
            break
    return {"energy_kJ": info["episode_metrics"]["energy_kJ"], "steps": k, "motor_torque_Nm": samples}


def main() -> None:
    out = {"command": "python tests/data/make_golden.py", "env": "otd_gym/EVCycle-v0 (nedc, mu 0.8)",
           "seed": 0, "regen": run(True), "paper_mode": run(False)}
    (HERE / "golden_otd_nedc.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
