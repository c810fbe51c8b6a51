"""Room for a learned output in the generalist's structure, and what its training reward pays for:
the structure with its target-shift output set by a rule of the trace's speed, beside its constants.

Run from the repository root::

    python benchmarks/speed_rule.py [--episodes 10] [--env-kwargs w_speed=0.0 w_progress=0.024 ...]

The structure is the residual preset ``plan+yaw-grip`` as the reported recipe's run
``agents/trained/generalist/sac_gripnoke-seed0`` builds it, through the judge's ablation of the
learning (``load_policy(..., constant=...)``). The cases:

* the constants (0, 0), (-0.5, 0) and (-1, 0) (the yaw gain at 0: on a straight trace it does
  nothing; the best constant on whole NEDC is (0, 0), on WLTC 3b (-0.5, *), JUDGE.md);
* the rule: output 0 at -1 (the lowest target the guard allows) where the trace's speed now is
  above ``--rule-speed`` m/s (18 by default, 65 km/h), at 0 below; output 1 at 0. The rule is a
  state-dependent output that no constant of the structure is: slower where the air drag is
  large, the planner's profile where it is not.

Printed per case: whole NEDC and whole WLTC 3b (``otd_gym/EVCycle-v0``, the look-ahead, seed 0, as
the judge drives them): Wh/km, distance [km] and its deviation from the trace's, trace kept; then
the training reward's return, summed over ``--episodes`` episodes of the ``EVMixture-v0`` trace
tasks (NEDC windows, synthetic cycles, random roads; seeds 1000, 1001, ...; the recipe's env with
``--env-kwargs`` on top, as ``benchmarks/reward_returns.py``), its terms, the pooled Wh/km, and
against (0, 0) the mean paired difference in return and the share of episodes on which it is the
higher one. A learner maximises this return: an output it ranks below a constant is one no
learner of this reward is paid to find. Each ``--env-kwargs`` set is a separate run.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from reward_returns import WITH_PLANNER, trace_returns  # noqa: E402

SHARED_WLTC = os.path.join(os.path.dirname(ROOT), "shared", "data", "cycles", "wltc_3b.csv")
CONSTANTS = ((0.0, 0.0), (-0.5, 0.0), (-1.0, 0.0))


class SpeedRule:
    """The structure's agent with its output set each step by the trace's speed now (module
    docstring): ``(a_high, 0)`` above ``speed`` [m/s], ``(0, 0)`` at or below it."""

    def __init__(self, env, speed: float, a_high: float = -1.0) -> None:
        from agents.policy import load_policy

        self.agent = load_policy(WITH_PLANNER, env, constant=(0.0, 0.0))
        self.speed, self.a_high = float(speed), float(a_high)
        self.name = f"rule: ({a_high:g}, 0) above {speed:g} m/s, (0, 0) below"

    def bind(self, env) -> None:
        self.agent.bind(env)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        from otd_gym.envs import layout as L

        j = L.obs_index("speed_ref")
        v_ref = float(np.asarray(obs, float)[..., j]) * float(L.OBS_FIELDS_PREVIEW[j][1])
        self.agent.constant = np.array([self.a_high if v_ref > self.speed else 0.0, 0.0])
        return self.agent.predict(obs, state, episode_start, deterministic)


def make(label: str, env, rule_speed: float):
    from agents.policy import load_policy

    if label == "rule":
        return SpeedRule(env, rule_speed)
    return load_policy(WITH_PLANNER, env, constant={str(c): c for c in CONSTANTS}[label])


def cycle_row(label: str, cycle: str, rule_speed: float) -> str:
    from otd_gym.evaluate import evaluate, make_env
    from otd_gym.scenarios.cycles import load_cycle

    kw = {"cycle": cycle, "preview": True}
    env = make_env("otd_gym/EVCycle-v0", kw)
    try:
        m = evaluate(make(label, env, rule_speed), "otd_gym/EVCycle-v0", kw)["episodes"][0]
    finally:
        env.close()
    km = load_cycle(cycle).distance_km
    return (f"{m['wh_per_km']:7.2f} Wh/km, {m['distance_km']:.4f} km ({100 * (m['distance_km'] / km - 1):+.2f} %), "
            f"trace {'kept' if m['trace_valid'] else 'LOST'}")


def main(argv: list[str] | None = None) -> int:
    from otd_gym.evaluate import parse_env_kwargs

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--rule-speed", type=float, default=18.0, help="[m/s] the rule's speed (module docstring)")
    p.add_argument("--env-kwargs", nargs="*", default=None, metavar="K=V",
                   help="reward weights of EVMixture-v0 on top of the recipe's (w_speed=0.0, w_progress=0.024, ...)")
    p.add_argument("--no-cycles", action="store_true", help="the returns only (the cycles do not depend on the reward)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        raise SystemExit(f"--episodes = {args.episodes}; allowed: an integer >= 1")
    if not 0.0 < args.rule_speed < 60.0:
        raise SystemExit(f"--rule-speed = {args.rule_speed}; allowed: (0, 60) m/s")
    kw = parse_env_kwargs(args.env_kwargs)
    labels = [str(c) for c in CONSTANTS] + ["rule"]
    cycles = [("whole NEDC", "nedc")] + ([("whole WLTC 3b", SHARED_WLTC)] if os.path.isfile(SHARED_WLTC) else [])
    if not args.no_cycles:
        for name, cycle in cycles:
            for label in labels:
                t0 = time.perf_counter()
                print(f"{name:14s} {label:12s} {cycle_row(label, cycle, args.rule_speed)}  "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
    print(f"EVMixture-v0 trace tasks, {args.episodes} episodes (seeds 1000..), env kwargs "
          f"{ {'preview': True, 'w_sideslip': 3.0, **kw} }; rule speed {args.rule_speed:g} m/s")
    got = {}
    for label in labels:
        t0 = time.perf_counter()
        ret, terms, _, whkm = trace_returns(lambda env, label=label: make(label, env, args.rule_speed),
                                            args.episodes, kw)
        got[label] = ret
        shown = " ".join(f"{k} {v:9.2f}" for k, v in terms.items() if abs(v) > 0.005)
        print(f"{label:12s} return {ret.mean():9.2f}  pooled Wh/km {whkm:7.2f}  per episode: {shown}  "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    base = got[labels[0]]
    for label in labels[1:]:
        d = got[label] - base
        print(f"{label:12s} minus {labels[0]}: return {d.mean():+8.2f} per episode, higher on "
              f"{100 * np.mean(d > 0):.0f} % of the episodes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
