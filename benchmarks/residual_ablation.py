"""Where a residual policy's energy goes: the same run with one of its outputs held at 0.

Run from the repository root::

    python benchmarks/residual_ablation.py RUN_DIR [RUN_DIR ...] [--env ID] [--env-kwargs K=V ...]

For each run (a residual on OTD, e.g. mode ``plan+yaw-grip``, the generalist's) one deterministic
episode (seed 0) on the env (default: whole NEDC with the look-ahead), with the policy as
trained and with each output forced to 0 in turn (output 0: the target-speed correction,
output 1: the yaw-moment shift in the yaw modes, the yaw gain in ``plan+yaw-grip``). A forced
output is no longer the policy that was trained: these are diagnostics, not results. Prints energy, Wh/km, speed RMSE,
yaw-rate RMSE and trace validity per variant.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def force_output(agent, j: int) -> None:
    """Make the loaded agent's model give 0 as its output ``j`` (the model is changed in place)."""
    orig = agent.model.predict

    def predict(obs, state=None, episode_start=None, deterministic=True):
        a, s = orig(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        a = np.array(a, copy=True)
        a[..., j] = 0.0
        return a, s

    agent.model.predict = predict


def main(argv: list[str] | None = None) -> int:
    from agents.policy import load_policy
    from otd_gym.evaluate import make_env, parse_env_kwargs, run_episode

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="run directories (with model.zip)")
    p.add_argument("--env", default="otd_gym/EVCycle-v0")
    p.add_argument("--env-kwargs", nargs="*", default=["cycle=nedc"])
    args = p.parse_args(argv)
    kw = {**parse_env_kwargs(args.env_kwargs), "preview": True}
    print(f"env {args.env} {kw}, seed 0, deterministic")
    print(f"{'run':24s} {'variant':22s} {'energy_kJ':>10s} {'wh_per_km':>9s} {'speed_rmse':>10s} "
          f"{'yaw_rmse':>9s} {'valid':>5s}")
    for run in args.runs:
        for j in (None, 0, 1):
            env = make_env(args.env, kw)
            agent = load_policy(run, env)  # loaded afresh: a forced output changes the model
            if j is not None:
                if j >= agent.model.action_space.shape[0]:
                    continue
                force_output(agent, j)
            variant = "as trained" if j is None else f"output {j} forced to 0"
            m, _ = run_episode(agent, env, 0)
            print(f"{Path(run).name:24s} {variant:22s} {m['energy_kJ']:10.2f} {m['wh_per_km']:9.2f} "
                  f"{m['speed_rmse_kmh']:10.3f} {m['yaw_rate_rmse']:9.5f} {str(bool(m['trace_valid'])):>5s}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
