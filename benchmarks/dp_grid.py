"""Grid convergence of the ``dp (oracle)`` reference (baselines/dp.py).

Run from the repository root::

    python benchmarks/dp_grid.py [--cycle nedc|PATH] [--replay] [--otd-kj E] [--json PATH]

For the agent's default grid (``dv = 0.125 km/h``, ``dt = 0.5 s``) and the halved one
(``0.0625 km/h``, ``0.25 s``) it prints the solve time (no cache), the quasi-static
DP's predicted saving (``1 - E_dp / E_trace``, both on the quasi-static model and grid)
and the end-distance error; with ``--replay`` also the plant replay's battery energy, its
saving vs OTD (OTD evaluated on the same env, or ``--otd-kj``), ``trace_valid`` and the
distance error vs the trace. PASS when halving the grid moves each saving by less than
0.3 percentage points.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from baselines.dp import DP, solve  # noqa: E402
from otd_gym.evaluate import evaluate, make_env  # noqa: E402

GRIDS = ((0.125, 0.5), (0.0625, 0.25))  # (dv_kmh, dt_s): the agent's default, halved
TOL_PP = 0.3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycle", default="nedc", help="built-in cycle name or a time_s,speed_kmh CSV")
    ap.add_argument("--replay", action="store_true", help="also replay each profile in the 7-DOF plant")
    ap.add_argument("--otd-kj", type=float, default=None, help="OTD's energy on this env [kJ] (skips its run)")
    ap.add_argument("--json", default=None, help="write the figures to this file")
    args = ap.parse_args()
    kw = {"cycle": args.cycle}
    env = make_env("otd_gym/EVCycle-v0", kw)
    env.reset(seed=0)
    core = env.unwrapped.core
    cfg = core.cfg
    v_ref = core.vref[0, : int(core.length[0]) + 1].copy()
    dt_ctrl = cfg.control_dt
    d_trace_km = float(np.sum(v_ref[1:]) * dt_ctrl) / 1000.0
    otd_kj = args.otd_kj
    if args.replay and otd_kj is None:
        otd_kj = float(evaluate("otd", "otd_gym/EVCycle-v0", kw)["episodes"][0]["energy_kJ"])
    rows = []
    print(f"cycle {args.cycle}: {v_ref.size - 1} control steps, trace {d_trace_km:.4f} km"
          + (f", OTD {otd_kj:.2f} kJ" if otd_kj is not None else ""))
    for dv, dt in GRIDS:
        agent = DP(None, dv_kmh=dv, dt_s=dt, cache=False)
        solve(v_ref[: int(5 / dt_ctrl) + 1], dt_ctrl, cfg.vehicle, cfg.motor, cfg.regen, dv_kmh=dv,
              dt_s=dt)  # compile outside the timing
        t0 = time.perf_counter()
        sol = solve(v_ref, dt_ctrl, cfg.vehicle, cfg.motor, cfg.regen, **agent.options)
        row = {"dv_kmh": dv, "dt_s": dt, "margin_kmh": agent.options["margin_kmh"],
               "solve_s": time.perf_counter() - t0, "dp_energy_kJ": sol.energy_J / 1e3,
               "trace_energy_qs_kJ": sol.energy_ref_J / 1e3, "predicted_saving_pct": 100 * sol.saving,
               "dp_distance_pct": 100 * sol.distance_error, "lambda_N": sol.lam}
        line = (f"dv {dv:6.4f} km/h  dt {dt:4.2f} s  solve {row['solve_s']:6.2f} s  "
                f"E_dp {row['dp_energy_kJ']:8.2f} kJ (trace {row['trace_energy_qs_kJ']:8.2f})  "
                f"predicted saving {row['predicted_saving_pct']:5.2f} %  distance {row['dp_distance_pct']:+.3f} %")
        if args.replay:
            res = evaluate(agent, "otd_gym/EVCycle-v0", kw)
            ep = res["episodes"][0]
            row.update(replay_energy_kJ=ep["energy_kJ"], replay_saving_pct=100 * (1 - ep["energy_kJ"] / otd_kj),
                       trace_valid=ep["trace_valid"], replay_distance_pct=100 * (ep["distance_km"] / d_trace_km - 1))
            line += (f"  | replay {ep['energy_kJ']:8.2f} kJ  saving vs OTD {row['replay_saving_pct']:5.2f} %  "
                     f"valid {ep['trace_valid']}  distance {row['replay_distance_pct']:+.3f} %")
        print(line, flush=True)
        rows.append(row)
    ok = True
    for key in ("predicted_saving_pct", "replay_saving_pct"):
        if key in rows[0]:
            d = abs(rows[1][key] - rows[0][key])
            good = d < TOL_PP
            ok &= good
            print(f"halving the grid moves the {key.split('_')[0]} saving by {d:.3f} pp "
                  f"(< {TOL_PP} pp): {'PASS' if good else 'FAIL'}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"cycle": args.cycle, "otd_kJ": otd_kj, "grids": rows}, fh, indent=1)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
