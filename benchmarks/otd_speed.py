"""Speed of the real-time OTD controller call (baselines/otd.py).

Run from the repository root::

    python benchmarks/otd_speed.py [--repeat N] [--json PATH]

Prints microseconds per controller call, best of 5 timeit repeats after a warm-up (numba
compilation excluded), for states recorded from real runs (OTD driving, paper mode):

* (a) the compiled core ``otd_allocate`` alone, inputs already decoded: target <= 50 us
  per call, PASS/FAIL per state;
* (b) the full ``OTD.predict(obs)`` Python path (decode the observation, build the
  inputs, call the core, scale to actions): reported, no target.

States: EUDC accelerating from 70 to 100 km/h (``nedc_extra_urban``, t = 270 s), EUDC cruise
at 120 km/h (t = 340 s), lane change on mu = 0.55 at the yaw-rate peak (t = 1.1 s) and at
the second peak (t = 2.3 s).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import timeit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from baselines.otd import otd_allocate  # noqa: E402
from otd_gym.agent_registry import make_agent  # noqa: E402
from otd_gym.envs import spaces as S  # noqa: E402
from otd_gym.evaluate import make_env  # noqa: E402

TARGET_US = 50.0

# (label, env id, env kwargs, times [s] at which the observation is taken)
SCENARIOS = (
    ("EUDC", "otd_gym/EVCycle-v0", {"cycle": "nedc_extra_urban", "regen": False, "mu": 0.8},
     (270.0, 340.0)),
    ("lane change mu=0.55", "otd_gym/EVLaneChange-v0", {"mu": 0.55, "regen": False}, (1.1, 2.3)),
)


def record_states() -> list[tuple[str, object, np.ndarray]]:
    """Drive OTD through each scenario; keep (label, agent, observation) at the given times."""
    states = []
    for label, env_id, kwargs, times in SCENARIOS:
        env = make_env(env_id, kwargs)
        agent = make_agent("otd", env)
        obs, info = env.reset(seed=0)
        pending = list(times)
        while pending:
            if info["time_s"] >= pending[0] - 1e-9:
                states.append((f"{label} t={pending.pop(0):g}s", agent, obs.copy()))
                continue
            action, _ = agent.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(action)
            if term or trunc:
                break
        env.close()
    return states


def bench(fn, repeat: int, number: int) -> float:
    """Best microseconds per call of ``fn`` over ``repeat`` runs of ``number`` calls."""
    return min(timeit.repeat(fn, repeat=repeat, number=number)) / number * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="timeit repeats (best is kept)")
    ap.add_argument("--json", default=None, help="also write the figures as JSON")
    args = ap.parse_args()

    rows = []
    for label, agent, obs in record_states():
        o = S.decode(np.asarray(obs, float), agent.obs_scales)
        inputs = agent.inputs(o)
        t = agent.table
        call_args = (*inputs, *agent.consts, agent.fuzzy, t.p, t.envelope, t.loss, t.speed_max,
                     t.torque_max, agent._out)

        def core(call_args=call_args):
            return otd_allocate(*call_args)

        def full(agent=agent, obs=obs):
            return agent.predict(obs, deterministic=True)

        for _ in range(200):  # warm-up (compilation, caches)
            core()
            full()
        w = core()
        us_core = bench(core, args.repeat, 20000)
        us_full = bench(full, args.repeat, 2000)
        rows.append({"state": label, "td_Nm": inputs[0], "myaw_Nm": inputs[1], "w": float(w),
                     "core_us": us_core, "predict_us": us_full,
                     "core_pass": bool(us_core <= TARGET_US)})

    print(f"OTD controller call, best of {args.repeat} (target: core <= {TARGET_US:g} us)")
    head = f"{'state':<28} {'Td [N m]':>9} {'M_yaw [N m]':>11} {'w':>6} {'(a) core us':>11} " \
           f"{'PASS':>5} {'(b) predict us':>14}"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['state']:<28} {r['td_Nm']:9.1f} {r['myaw_Nm']:11.1f} {r['w']:6.3f} "
              f"{r['core_us']:11.2f} {'PASS' if r['core_pass'] else 'FAIL':>5} {r['predict_us']:14.2f}")
    worst = max(r["core_us"] for r in rows)
    ok = all(r["core_pass"] for r in rows)
    print(f"(a) compiled core otd_allocate: worst {worst:.2f} us per call -> "
          f"{'PASS' if ok else 'FAIL'} (target <= {TARGET_US:g} us)")
    print(f"(b) full OTD.predict(obs) path: worst {max(r['predict_us'] for r in rows):.2f} us per call "
          "(reported, no target)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"target_us": TARGET_US, "rows": rows, "core_pass": ok}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
