"""What the yaw gain of the residual preset ``plan+yaw-grip`` does alone, with no policy, and what its grip floor adds.

Run from the repository root::

    python benchmarks/yaw_gain.py

The preset on the committed coast planner (``agents/trained/generalist/planner-coast``) without
its grip floor (``nofloor``: the spec with ``grip_floor=None``; the removed mode ``plan+yaw-gain``
was this with a 0.3 % corridor) is driven with fixed outputs: the speed output at 0 (the
planner's profile) and the yaw gain at its bottom (``a_1 = -1``: OTD's own yaw moment) and at
its top (``a_1 = +1``: 4000 N m at 0.02 rad/s of yaw-rate error), beside ``otd``; then the speed
output at its bottom (``a_0 = -1``: the slowest target the guard allows) with the full gain,
without and with the floor (``grip`` keeps the trace's speed near the friction limit). One
deterministic episode (seed 0) per row, with the look-ahead: the mu 0.55 lane change and the
three built-in routes. Printed per row and controller: battery energy [kJ], Wh/km, yaw-rate
RMSE [rad/s], peak |sideslip| [rad] and whether the trace was kept.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ROWS = (("lane change mu 0.55", "otd_gym/EVLaneChange-v0", {"mu": 0.55}),
        ("route urban", "otd_gym/EVRoute-v0", {"route": "urban"}),
        ("route rural", "otd_gym/EVRoute-v0", {"route": "rural"}),
        ("route motorway", "otd_gym/EVRoute-v0", {"route": "motorway"}))


def main() -> int:
    from dataclasses import replace

    from agents.residual import Residual, preset
    from otd_gym.evaluate import _make_agent, make_env, run_episode

    print(f"{'row':20s} {'controller':18s} {'energy_kJ':>9s} {'Wh/km':>8s} {'yaw_rmse':>9s} "
          f"{'peak_beta':>9s} {'trace':>5s}")
    for label, env_id, kw in ROWS:
        env = make_env(env_id, {**kw, "preview": True})
        m, _ = run_episode(_make_agent("otd", env, {}), env, 0, record=False)
        rows = [("otd", m)]
        grip = preset("plan+yaw-grip", 0.5, distance_gain=0.005)
        nofloor = replace(grip, name="nofloor", grip_floor=None)
        for spec, a0, a1 in ((nofloor, 0.0, -1.0), (nofloor, 0.0, 1.0), (nofloor, -1.0, 1.0), (grip, -1.0, 1.0)):
            env = make_env(env_id, {**kw, "preview": True})
            res = Residual(env.unwrapped, spec=spec)
            obs, _ = env.reset(seed=0)
            done = False
            while not done:
                obs, _, term, trunc, info = env.step(res.act(obs, np.array([a0, a1])))
                done = term or trunc
            name = spec.name.split("-")[-1] + (f" a0={a0:+.0f}" if a0 else "")
            rows.append((f"{name} a1={a1:+.0f}", info["episode_metrics"]))
        for name, m in rows:
            print(f"{label:20s} {name:18s} {m['energy_kJ']:9.2f} {m['wh_per_km']:8.2f} {m['yaw_rate_rmse']:9.5f} "
                  f"{m['max_abs_sideslip_rad']:9.4f} {str(bool(m.get('trace_valid'))):>5s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
