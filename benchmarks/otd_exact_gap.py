"""Energy gap of the real-time OTD (``otd``) to the exact one (``otd-exact``, SLSQP every step).

Run from the repository root::

    python benchmarks/otd_exact_gap.py [--whole] [--jobs N] [--json PATH]

Paper mode (``regen=False``, ``mu=0.8``). ``otd-exact`` is slow, so its time per control
step is measured first (1000 steps of EUDC driving, 20-40 s) and the whole-NEDC time
extrapolated from it. By default (and whenever that estimate exceeds 8 minutes without
``--whole``) both controllers run on

* the urban part ``nedc_urban`` (4 x ECE-15, 780 s) and
* a 200 s window of the extra-urban part, EUDC 180-380 s (50 -> 70 -> 100 -> 120 km/h and
  the final deceleration: the high-speed part),

and with ``--whole`` on the whole NEDC. The runs go in parallel over ``--jobs`` processes
(default: the CPU count, at most 4). Printed per part: energies [kJ], the gap
``100 (E_otd - E_exact) / E_exact`` [%] (goal <= 0.5 %: the table-based real-time
solution loses at most 0.5 % to SLSQP on the true map) and the wall times.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

GOAL_PCT = 0.5
LIMIT_S = 8 * 60.0
NEDC_STEPS = 59000  # 1180 s at 50 Hz
MODE = {"regen": False, "mu": 0.8}
EUDC_WINDOW = (180.0, 200.0)  # start [s], length [s]


def _cycle(part: str):
    from otd_gym.scenarios.cycles import eudc

    if part == "eudc_window":
        return eudc().window(*EUDC_WINDOW)
    return part  # a built-in name


def run(job: tuple[str, str]) -> dict:
    """One episode of ``agent`` on ``part``; energy [kJ], steps, wall time [s]."""
    agent_name, part = job
    import numpy as np

    from otd_gym.agent_registry import make_agent
    from otd_gym.evaluate import make_env

    env = make_env("otd_gym/EVCycle-v0", {"cycle": _cycle(part), **MODE})
    agent = make_agent(agent_name, env)
    obs, _ = env.reset(seed=0)
    t0 = time.perf_counter()
    steps = 0
    while True:
        action, _ = agent.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(action)
        steps += 1
        if term or trunc:
            break
    wall = time.perf_counter() - t0
    env.close()
    m = info["episode_metrics"]
    return {"agent": agent_name, "part": part, "energy_kJ": float(m["energy_kJ"]),
            "trace_valid": bool(m["trace_valid"]), "steps": steps, "wall_s": wall,
            "us_per_step": wall / steps * 1e6, "speed_rmse_kmh": float(np.float64(m["speed_rmse_kmh"]))}


def exact_step_time(n: int = 1000) -> float:
    """Seconds per control step of ``otd-exact`` (plant included) on EUDC driving, 20-40 s."""
    from otd_gym.agent_registry import make_agent
    from otd_gym.evaluate import make_env
    from otd_gym.scenarios.cycles import eudc

    env = make_env("otd_gym/EVCycle-v0", {"cycle": eudc().window(20.0, 40.0), **MODE})
    agent = make_agent("otd-exact", env)
    obs, _ = env.reset(seed=0)
    for _ in range(20):  # warm-up
        a, _ = agent.predict(obs, deterministic=True)
        obs, *_ = env.step(a)
    t0 = time.perf_counter()
    steps = 0
    for _ in range(n):
        a, _ = agent.predict(obs, deterministic=True)
        obs, _, term, trunc, _ = env.step(a)
        steps += 1
        if term or trunc:
            break
    env.close()
    return (time.perf_counter() - t0) / steps


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--whole", action="store_true", help="run the whole NEDC (slow)")
    ap.add_argument("--jobs", type=int, default=min(os.cpu_count() or 1, 4), help="parallel processes")
    ap.add_argument("--json", default=None, help="also write the figures as JSON")
    args = ap.parse_args()

    t_all = time.perf_counter()
    per_step = exact_step_time()
    est = per_step * NEDC_STEPS
    print(f"otd-exact: {per_step * 1e3:.2f} ms per control step (EUDC driving, plant included); "
          f"whole NEDC estimated at {est:.0f} s ({est / 60:.1f} min, an upper bound: idle steps are "
          "cheaper)")
    if args.whole:
        parts = ["nedc"]
        print("--whole: running the whole NEDC")
    else:
        parts = ["nedc_urban", "eudc_window"]
        why = "> 8 min" if est > LIMIT_S else "<= 8 min, but --whole not given"
        print(f"whole-NEDC estimate {why}: running nedc_urban and the EUDC window "
              f"{EUDC_WINDOW[0]:g}-{EUDC_WINDOW[0] + EUDC_WINDOW[1]:g} s")
    jobs = [("otd-exact", p) for p in parts] + [("otd", p) for p in parts]  # slow ones first
    ctx = mp.get_context("spawn")
    with ctx.Pool(max(1, min(args.jobs, len(jobs)))) as pool:
        results = pool.map(run, jobs, chunksize=1)
    by = {(r["agent"], r["part"]): r for r in results}

    print()
    head = (f"{'part':<14} {'E otd [kJ]':>11} {'E exact [kJ]':>12} {'gap [%]':>8} {'goal':>5} "
            f"{'otd wall [s]':>12} {'exact wall [s]':>14} {'exact ms/step':>13}")
    print(head)
    print("-" * len(head))
    rows = []
    e_otd = e_exact = 0.0
    for p in parts:
        a, b = by[("otd", p)], by[("otd-exact", p)]
        gap = 100.0 * (a["energy_kJ"] - b["energy_kJ"]) / b["energy_kJ"]
        e_otd += a["energy_kJ"]
        e_exact += b["energy_kJ"]
        valid = a["trace_valid"] and b["trace_valid"]
        rows.append({"part": p, "otd": a, "otd_exact": b, "gap_pct": gap, "valid": valid,
                     "pass": valid and gap <= GOAL_PCT})
        mark = ("PASS" if gap <= GOAL_PCT else "FAIL") if valid else "INVAL"
        print(f"{p:<14} {a['energy_kJ']:11.2f} {b['energy_kJ']:12.2f} {gap:8.3f} "
              f"{mark:>5} {a['wall_s']:12.1f} {b['wall_s']:14.1f} "
              f"{b['us_per_step'] / 1e3:13.2f}")
    if len(parts) > 1:
        gap = 100.0 * (e_otd - e_exact) / e_exact
        mark = "PASS" if gap <= GOAL_PCT else "FAIL"
        print(f"{'sum':<14} {e_otd:11.2f} {e_exact:12.2f} {gap:8.3f} {mark:>5}")
    else:
        gap = rows[0]["gap_pct"]
    wall = time.perf_counter() - t_all
    ok = gap <= GOAL_PCT and all(r["valid"] for r in rows)
    print(f"\ngap otd vs otd-exact: {gap:.3f} % -> {'PASS' if ok else 'FAIL'} (goal <= {GOAL_PCT:g} %); "
          f"wall time {wall:.0f} s with {min(args.jobs, len(jobs))} process(es)")
    for r in rows:
        for key in ("otd", "otd_exact"):
            if not r[key]["trace_valid"]:
                print(f"warning: {r[key]['agent']} on {r['part']} left the speed-trace tolerance "
                      f"(speed RMSE {r[key]['speed_rmse_kmh']:.2f} km/h): energies not comparable, "
                      "FAIL")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"mode": MODE, "exact_s_per_step": per_step, "parts": rows, "gap_pct": gap,
                       "pass": ok, "wall_s": wall}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
