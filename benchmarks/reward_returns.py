"""What the generalist's training reward prefers: the reward's terms summed over episodes of the
``otd_gym/EVMixture-v0`` trace tasks, for the generalist's structure driven at constant outputs,
with and without the distilled planner's profile.

Run from the repository root::

    python benchmarks/reward_returns.py [--episodes 20] [--env-kwargs w_speed=0.0 ...]

The env is the recipe's (``EVMixture-v0`` with the look-ahead and a 3x sideslip weight; the other
weights the env's defaults, or ``--env-kwargs``), with its task weights set to draw only the
tasks whose energy the floors judge in Wh/km: NEDC windows, synthetic cycles and random roads
(the lane changes are left out). The structure is the residual preset ``plan+yaw-grip`` as the
reported recipe's run ``agents/trained/generalist/sac_gripnoke-seed0`` builds it (scale 0.5 m/s,
keeper 0.005 1/s, the committed coast planner), and the same without the planner's profile as its
ablation's run ``ablations/sac_fast16_no-planner-seed0`` builds it (``--residual-without planner``),
each through the judge's ablation of the learning (``load_policy(..., constant=...)``). Each is driven with its output
held at (0, 0) (the target where the structure puts it) and at (-1, 0) (the lowest target the
guard allows, where the trained seeds sit), one episode per seed 1000, 1001, ..., the same seeds
for every case.

Printed per case: the mean return (the undiscounted sum of the reward, as the learner's
``gamma`` -> 1 sees it), each term's share of it (weight x term, summed over the episode), the
mean Wh/km over the episodes and, against the last case, the mean paired difference in return
and the share of episodes on which the case's return is the higher one. A learner maximises
this return (discounted); a profile that saves energy but that the return ranks lower is one
no learner of this reward is paid to find.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

TRACE_TASKS = {"nedc_window": 1.0, "random_cycle": 1.0, "random_route": 1.0, "lane_change": 0.0,
               "double_lane_change": 0.0}
# the structures as their committed runs build them (config.json's residual), the policy's output
# replaced by the constant: the judge's ablation of the learning (agents.policy.load_policy)
GENERALIST = os.path.join(ROOT, "agents", "trained", "generalist")
WITH_PLANNER = os.path.join(GENERALIST, "sac_gripnoke-seed0")
NO_PLANNER = os.path.join(GENERALIST, "ablations", "sac_fast16_no-planner-seed0")
CASES = (("planner, (0, 0)", WITH_PLANNER, (0.0, 0.0)), ("planner, (-1, 0)", WITH_PLANNER, (-1.0, 0.0)),
         ("no planner, (0, 0)", NO_PLANNER, (0.0, 0.0)), ("no planner, (-1, 0)", NO_PLANNER, (-1.0, 0.0)))


def trace_returns(make_agent, episodes: int,
                  env_kwargs: dict) -> tuple[np.ndarray, dict[str, float], float, float]:
    """The agent ``make_agent(env)`` on the recipe's ``EVMixture-v0`` trace tasks (``env_kwargs``
    on top): its return on each of ``episodes`` episodes (seeds 1000, 1001, ...), the weighted
    terms summed per episode, the mean of the episodes' Wh/km and the pooled Wh/km (all energy
    over all distance)."""
    import gymnasium as gym

    import otd_gym  # noqa: F401  (registers the envs)
    from otd_gym.envs import layout as L
    from otd_gym.rollout import rollout

    env = gym.make("otd_gym/EVMixture-v0", **{"preview": True, "w_sideslip": 3.0, **env_kwargs},
                   weights=TRACE_TASKS)
    w = env.unwrapped.core.cfg.weights
    returns, terms, whkm, e_kj, d_km = [], dict.fromkeys(L.REWARD_TERMS, 0.0), [], 0.0, 0.0
    total = [0.0]

    def on_step(step, obs, action, reward, info):
        if step:  # the reset's call carries no reward
            total[0] += reward
            for name, v in info["reward_terms"].items():
                terms[name] += float(getattr(w, name)) * float(v)

    try:
        agent = make_agent(env)
        for ep in range(episodes):
            total[0] = 0.0
            m = rollout(agent, env, seed=1000 + ep, on_step=on_step).metrics
            returns.append(total[0])
            whkm.append(float(m["wh_per_km"]))
            e_kj += float(m["energy_kJ"])
            d_km += float(m["distance_km"])
    finally:
        env.close()
    return (np.asarray(returns), {k: v / episodes for k, v in terms.items()}, float(np.mean(whkm)),
            e_kj / d_km / 3.6)


def main(argv: list[str] | None = None) -> int:
    from agents.policy import load_policy
    from otd_gym.evaluate import parse_env_kwargs

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--env-kwargs", nargs="*", default=None, metavar="K=V",
                   help="reward weights of EVMixture-v0 (w_speed=0.0, ...)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        raise SystemExit(f"--episodes = {args.episodes}; allowed: an integer >= 1")
    kw = parse_env_kwargs(args.env_kwargs)
    print(f"EVMixture-v0 trace tasks, {args.episodes} episodes (seeds 1000..), env kwargs "
          f"{ {'preview': True, 'w_sideslip': 3.0, **kw} }")
    rows = []
    for label, run, const in CASES:
        t0 = time.perf_counter()
        ret, terms, whkm, _ = trace_returns(lambda env, run=run, const=const: load_policy(run, env, constant=const),
                                            args.episodes, kw)
        rows.append((label, ret))
        shown = " ".join(f"{k} {v:9.2f}" for k, v in terms.items() if abs(v) > 0.005)
        print(f"{label:20s} return {ret.mean():9.2f}  Wh/km {whkm:7.2f}  per episode: {shown}  "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    base_label, base = rows[-1]
    for label, ret in rows[:-1]:
        d = ret - base
        print(f"{label:20s} minus {base_label}: return {d.mean():+9.2f} per episode, higher on "
              f"{100 * np.mean(d > 0):.0f} % of the episodes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
