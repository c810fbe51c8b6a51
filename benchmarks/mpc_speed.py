"""Speed of the MPC controller call (baselines/mpc.py).

Run from the repository root::

    python benchmarks/mpc_speed.py [--env-id ID] [--mu MU] [--episodes N] [--compare]

Drives the MPC through the lane change (default ``otd_gym/EVLaneChange-v0``, mu 0.55,
40 km/h) and prints the median and the 95th percentile of the wall time of one
``MPC.predict(obs)`` call [ms] (decode, linearise, update and solve the QP, scale to
actions), the first 5 calls (set-up, numba and OSQP warm-up) excluded; target: median
<= 2 ms. Also the OSQP status counts and iterations.

``--compare`` also prints the quality figures against OTD (seed 0, through
:func:`otd_gym.evaluate.evaluate`): the lane change (mu 0.55, 40 km/h; energy, yaw-rate RMSE,
peak sideslip, speed RMSE) and the ISO 3888-1 double lane change at 80 km/h
(``otd_gym/EVDoubleLaneChange-v0`` defaults: dry asphalt; cones hit, missed gates).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import Counter

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from baselines.mpc import MPC  # noqa: E402
from otd_gym.evaluate import make_env  # noqa: E402

TARGET_MS = 2.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env-id", default="otd_gym/EVLaneChange-v0")
    ap.add_argument("--mu", type=float, default=0.55)
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--compare", action="store_true", help="also print MPC vs OTD quality figures")
    args = ap.parse_args(argv)
    env = make_env(args.env_id, {"mu": args.mu})
    agent = MPC(env)
    times, status, iters = [], Counter(), []
    for ep in range(args.episodes):
        obs, _ = env.reset(seed=ep)
        start = True
        k = 0
        while True:
            t0 = time.perf_counter()
            action, _ = agent.predict(obs, episode_start=np.array([start]))
            dt = time.perf_counter() - t0
            if k >= 5:
                times.append(dt)
            status[agent.last_status] += 1
            iters.append(agent.last_solve_iter)
            start = False
            k += 1
            obs, _, term, trunc, _ = env.step(action)
            if term or trunc:
                break
    ms = np.array(times) * 1e3
    med, p95 = float(np.median(ms)), float(np.percentile(ms, 95))
    print(f"command: python benchmarks/mpc_speed.py --env-id {args.env_id} --mu {args.mu} "
          f"--episodes {args.episodes}" + (" --compare" if args.compare else ""))
    print(f"MPC.predict over {len(ms)} calls: median {med:.3f} ms, p95 {p95:.3f} ms, "
          f"max {ms.max():.3f} ms -> {'PASS' if med <= TARGET_MS else 'FAIL'} (median <= {TARGET_MS} ms)")
    print(f"OSQP status: {dict(status)}; iterations median {np.median(iters):.0f}, max {max(iters)}")
    if args.compare:
        compare()
    return 0 if med <= TARGET_MS else 1


def compare() -> None:
    """MPC vs OTD on the lane change (mu 0.55) and ISO 3888-1 at 80 km/h."""
    from otd_gym.agent_registry import make_agent
    from otd_gym.evaluate import evaluate

    keys = ("energy_kJ", "yaw_rate_rmse", "max_abs_sideslip_rad", "speed_rmse_kmh")
    cases = (("lane change mu 0.55 40 km/h", "otd_gym/EVLaneChange-v0", {"mu": 0.55}),
             ("ISO 3888-1 80 km/h", "otd_gym/EVDoubleLaneChange-v0",
              {"standard": "iso3888-1", "speed_kmh": 80.0}))
    for label, env_id, kwargs in cases:
        print(f"{label} ({env_id} {kwargs}):")
        for name in ("otd", "mpc"):
            env = make_env(env_id, kwargs)
            agent = MPC(env) if name == "mpc" else name
            m = evaluate(agent, env_id, kwargs)["mean"]
            line = f"  {name:<4} " + "  ".join(f"{k} {m[k]:.5f}" for k in keys)
            if "DoubleLaneChange" in env_id:  # the cones are in the last step's info
                ag = MPC(env) if name == "mpc" else make_agent(name, env)
                obs, info = env.reset(seed=0)
                start = True
                while True:
                    action, _ = ag.predict(obs, episode_start=np.array([start]))
                    start = False
                    obs, _, te, tr, info = env.step(action)
                    if te or tr:
                        break
                mm = info["manoeuvre_metrics"]
                line += f"  cone_hits {mm['cone_hits']}  missed_gates {mm['missed_gates']}"
            print(line, flush=True)
            env.close()


if __name__ == "__main__":
    raise SystemExit(main())
