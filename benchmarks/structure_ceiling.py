"""How far the reported generalist's structure can go on energy: its speed output set each step
from a preview ``dp`` (a teacher that knows the next H s of the trace), beside the same structure
with the output held at its best constant.

Run from the repository root::

    python benchmarks/structure_ceiling.py [--cycles nedc,wltc] [--horizons 10,20,40] [--json OUT]

The structure is the residual preset ``plan+yaw-grip`` as the reported recipe builds it (scale
0.5 m/s, distance keeper 0.005 1/s, the committed coast planner): the distilled planner's target,
the policy's shift of it, the keeper and corridor, the guard, the turn hold, the grip floor and
the coast head. For each cycle and horizon one deterministic episode (seed 0,
``otd_gym/EVCycle-v0`` with the look-ahead, mu 0.8, regen on) is driven these ways:

- ``constant (0, 0)``: the speed output at 0 and the yaw gain at its middle, the best constant
  of this structure on whole NEDC in ``agents/trained/generalist/JUDGE.md``;
- ``constant (0, 0), never coast`` and ``constant (0, 0), coast at the guard``: the same constant
  without the coast head's coasting (``without=("coast",)``) and with the head's verdict taken as
  yes, the coast guard alone deciding (``without=("coast_head",)``): the two constant ends of a
  coast decision;
- ``teacher (preview H s)``: the speed output chosen each control step so that the structure's
  target shift before its guard is the preview ``dp``'s own (``baselines.dp.DP.target_shift``:
  its plan's speed and the driver's integral state), clipped to the output's range; the yaw
  gain at its middle. The guard, turn hold, grip floor and coast head still act, as they do on
  any policy's output. It knows the next H s of the trace: no oracle beyond H, and no policy
  sees that much (the observation holds 13 samples of it);
- ``dp (preview H s)``: the preview ``dp`` driving its plan itself (its own coast arcs).

Printed per row: Wh/km, energy [kJ], distance against the trace's [%], whether the trace was
kept, the share of the steps at which the teacher's speed output sits at a bound of its range,
and the run time. The teacher's Wh/km is what a policy of this structure reaches if its speed
output does what a car that knows the next H s would do: the structure's ceiling with that
look-ahead (not a bound for a policy that prices distance better than the window does).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

ENV = "otd_gym/EVCycle-v0"
CYCLES = {"nedc": None, "wltc": "../shared/data/cycles/wltc_3b.csv"}
YAW = 0.0  # the yaw gain's output (its middle: the best constant's on whole NEDC)


class _Agent:
    """``policy(obs) -> action`` as an agent of :func:`otd_gym.rollout.rollout`."""

    def __init__(self, policy) -> None:
        self.policy = policy

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.policy(obs), state


def _drive(env, policy) -> tuple[dict, float]:
    """One deterministic episode (seed 0) with ``policy(obs) -> action`` through the project's
    rollout loop; its metrics and wall time."""
    from otd_gym.rollout import rollout

    t0 = time.perf_counter()
    episode = rollout(_Agent(policy), env, seed=0)
    return dict(episode.metrics), time.perf_counter() - t0


def _teacher(res, dp, own_coast: bool):
    """The teacher's policy for one car: the speed output that makes the structure's shift before
    its guard the preview dp's (clipped to the output's range), the yaw output at ``YAW``; with
    ``own_coast`` all motors idle on the dp's coast arcs. Also the list its outputs go to."""
    scale = res.spec.shift.scale
    log: list[float] = []

    def policy(o):
        want = dp.target_shift(0)  # the preview dp's driver target shift [m/s]
        base = float(np.asarray(res.plan_offset(o)).reshape(-1)[0]) - float(res.keeper_pull()[0])
        a0 = float(np.clip((want - base) / scale, -1.0, 1.0))
        log.append(a0)
        action = res.act(o, np.array([a0, YAW]))
        return np.zeros_like(action) if own_coast and dp.coasting(0) else action

    return policy, log


def rows_for(cycle: str | None, horizons: list[float]) -> list[dict]:
    from agents.residual import Residual, preset, without
    from baselines.dp import DP
    from otd_gym.evaluate import make_env

    kw = {"preview": True, **({} if cycle is None else {"cycle": cycle})}
    spec = preset("plan+yaw-grip", 0.5, distance_gain=0.005)
    out = []

    # the constant, and what a coast decision of its own is worth at its two constant ends: never
    # (the structure without its coast head) and wherever the coast guard holds (the head's
    # verdict always yes)
    for label, sp in (("constant (0, 0)", spec), ("constant (0, 0), never coast", without(spec, ["coast"])),
                      ("constant (0, 0), coast at the guard", without(spec, ["coast_head"]))):
        env = make_env(ENV, kw)
        res = Residual(env.unwrapped, spec=sp)
        m, wall = _drive(env, lambda o, res=res: res.act(o, np.array([0.0, YAW])))
        out.append({"agent": label, "metrics": m, "at_bound": float("nan"), "run_s": wall})

    for h in horizons:
        for label, sp, own_coast in (("teacher", spec, False), ("teacher+coast", without(spec, ["coast"]), True)):
            env = make_env(ENV, kw)
            res = Residual(env.unwrapped, spec=sp)
            policy, a0_log = _teacher(res, DP(env, horizon_s=h, cache=False), own_coast)
            m, wall = _drive(env, policy)
            out.append({"agent": f"{label} (preview {h:g} s)", "metrics": m,
                        "at_bound": float(np.mean(np.abs(np.asarray(a0_log)) > 0.95)), "run_s": wall})
        env = make_env(ENV, kw)
        dp = DP(env, horizon_s=h, cache=False)
        m, wall = _drive(env, lambda o, dp=dp: dp.predict(o)[0])
        out.append({"agent": f"dp (preview {h:g} s)", "metrics": m, "at_bound": float("nan"), "run_s": wall})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cycles", default="nedc,wltc")
    p.add_argument("--horizons", default="10,20,40")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    from otd_gym.scenarios.cycles import load_cycle

    horizons = [float(x) for x in args.horizons.split(",") if x]
    print(f"{'cycle':6s} {'agent':30s} {'Wh/km':>8s} {'kJ':>9s} {'dist %':>7s} {'trace':>5s} {'at bound':>8s} "
          f"{'run s':>6s}")
    allrows = []
    for name in [c for c in args.cycles.split(",") if c]:
        if name not in CYCLES:
            raise SystemExit(f"--cycles: {name!r} is not a cycle here; allowed: {', '.join(CYCLES)}")
        trace_km = load_cycle(CYCLES[name] or "nedc").distance_km
        for r in rows_for(CYCLES[name], horizons):
            m = r["metrics"]
            dist = 100.0 * (m["distance_km"] / trace_km - 1.0)
            ab = "" if np.isnan(r["at_bound"]) else f"{100 * r['at_bound']:.0f} %"
            print(f"{name:6s} {r['agent']:30s} {m['wh_per_km']:8.2f} {m['energy_kJ']:9.2f} {dist:+7.2f} "
                  f"{str(bool(m.get('trace_valid'))):>5s} {ab:>8s} {r['run_s']:6.0f}", flush=True)
            allrows.append({"cycle": name, "agent": r["agent"], "wh_per_km": m["wh_per_km"],
                            "energy_kJ": m["energy_kJ"], "distance_pct": dist,
                            "trace_valid": bool(m.get("trace_valid")), "at_bound": r["at_bound"],
                            "run_s": r["run_s"]})
    if args.json:
        args.json.write_text(json.dumps(allrows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
