"""A policy's own outputs by the trace's speed on a whole cycle: does its output depend on the state?

Run from the repository root::

    python benchmarks/output_by_speed.py RUN [RUN ...] [--cycle nedc] [--edges 5,10,14,18,25]

For each run (a ``train.py`` run folder or its ``model.zip``), one deterministic episode of the
whole cycle (``otd_gym/EVCycle-v0``, ``preview=True``, seed 0, as the judge drives it) with the
outputs the policy gives before the residual maps them onto the car (the observer the judge's
"outputs at the bounds" use) grouped by the trace's speed at that step; the steps where the trace
stands still are left out (the driver holds the car there, whatever the output). Printed per bin:
the steps, and per output its mean and the share of steps within 0.05 of the low and the high bound
of the action box. A constant output has the same figures in every bin; the speed rule of
``benchmarks/speed_rule.py`` (the reported structure's speed output at -1 above 18 m/s of trace
speed, 0 below) is the state-dependent output that beats every constant there. About a minute
per run on the 2-core machine.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def by_speed(run: str, cycle: str, edges: list[float]) -> list[dict]:
    """One row per speed bin: ``lo``, ``hi`` [m/s], and per output ``mean`` and the judge's
    :func:`agents.judge.bound_share` of the bin's steps (``steps``, ``low``, ``high``)."""
    import gymnasium as gym

    import otd_gym  # noqa: F401  (registers the envs)
    from agents.judge import bound_share, drive, recipe_box
    from otd_gym.envs import layout as L

    env = gym.make("otd_gym/EVCycle-v0", cycle=cycle, preview=True)
    j = L.obs_index("speed_ref")
    scale = float(L.OBS_FIELDS_PREVIEW[j][1])
    v_now: list[float] = []
    try:
        # the observation each predict sees is the one the step before returned (step 0: the reset)
        _, a = drive(run, env, record=True, on_step=lambda k, obs, *_: v_now.append(float(obs[j]) * scale))
    except ValueError as exc:
        raise SystemExit(f"output_by_speed: {exc}") from None
    finally:
        env.close()
    low, high = recipe_box(run)
    v = np.array(v_now[: len(a)])
    bounds = [0.0, *edges, np.inf]
    rows = []
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        m = (v > lo if lo == 0.0 else v >= lo) & (v < hi)
        if not m.any():
            continue
        rows.append({"lo": lo, "hi": hi, "mean": a[m].mean(axis=0).tolist(),
                     **bound_share(a[m], low, high)})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="train.py run folders (or their model.zip)")
    p.add_argument("--cycle", default="nedc", help="the EVCycle-v0 cycle (default nedc, the whole cycle)")
    p.add_argument("--edges", default="5,10,14,18,25", help="bin edges of the trace's speed [m/s]")
    args = p.parse_args(argv)
    try:
        edges = sorted(float(x) for x in args.edges.split(","))
    except ValueError:
        p.error(f"--edges {args.edges!r}: allowed: comma-separated speeds in m/s, e.g. 5,10,18")
    if not edges or edges[0] <= 0.0:
        p.error(f"--edges {args.edges!r}: allowed: speeds above 0 m/s")
    for run in args.runs:
        rows = by_speed(run, args.cycle, edges)
        n = len(rows[0]["mean"]) if rows else 0
        print(f"\n{run} on {args.cycle} (seed 0, preview=True): the policy's outputs by the trace's speed")
        head = " | ".join(f"a{i} mean / at low / at high" for i in range(n))
        print(f"| trace speed [m/s] | steps | {head} |")
        print("|---|---|" + "---|" * n)
        for r in rows:
            hi = "" if np.isinf(r["hi"]) else f"{r['hi']:g}"
            cells = " | ".join(f"{r['mean'][i]:+.2f} / {100 * r['low'][i]:.0f} % / {100 * r['high'][i]:.0f} %"
                               for i in range(n))
            print(f"| {r['lo']:g}-{hi} | {r['steps']} | {cells} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
