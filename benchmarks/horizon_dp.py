"""The e-horizon reference: the preview ``dp`` (receding horizon, H s of look-ahead) beside
the whole-trace ``dp`` (oracle) and ``otd`` on whole drive cycles.

Run from the repository root::

    python benchmarks/horizon_dp.py [--cycles nedc,wltc] [--horizons 10,20,40] [--json OUT]

For each cycle (``nedc``: the built-in NEDC; ``wltc``: ``../shared/data/cycles/wltc_3b.csv``,
WLTC class 3b; or any ``cycle=`` value the env takes) it evaluates, one deterministic
episode each (seed 0, ``otd_gym/EVCycle-v0``, mu 0.8, regen on), ``otd``, the whole-trace
``dp`` (its solution from the disk cache when there is one: the time shown is then the
replay's) and ``dp`` with ``horizon_s = H`` for each H, and prints energy [kJ], Wh/km,
distance [km], whether the trace was kept, the share of the whole-trace dp's saving over
otd each reaches (Wh/km), the wall time of the row and the command that gives the same
figures. The preview agent has no cache: its time is the planning (a window every 1 s)
and the replay.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from otd_gym.evaluate import evaluate  # noqa: E402

ENV = "otd_gym/EVCycle-v0"
CYCLES = {"nedc": None, "wltc": "../shared/data/cycles/wltc_3b.csv"}


def _command(agent: str, cycle: str | None, horizon: float | None) -> str:
    cmd = f"python -m otd_gym evaluate --agent {agent} --env {ENV} --baseline none"
    if horizon is not None:
        cmd += f" --agent-kwargs horizon_s={horizon:g}"
    if cycle is not None:
        cmd += f" --env-kwargs cycle={cycle}"
    return cmd


def run(cycles: list[str], horizons: list[float]) -> list[dict]:
    rows = []
    for name in cycles:
        cycle = CYCLES.get(name, name)
        kw = {} if cycle is None else {"cycle": cycle}
        for agent, horizon in [("otd", None), ("dp", None)] + [("dp", h) for h in horizons]:
            t0 = time.perf_counter()
            res = evaluate(agent, ENV, kw, agent_kwargs={"horizon_s": horizon} if horizon is not None else None)
            wall = time.perf_counter() - t0
            m = res["mean"]
            label = ("otd" if agent == "otd" else "dp (oracle: whole trace)" if horizon is None
                     else f"dp (preview {horizon:g} s)")
            rows.append({"cycle": name, "agent": label, "horizon_s": horizon, "oracle": bool(res.get("oracle")),
                         "energy_kJ": m["energy_kJ"], "wh_per_km": m["wh_per_km"],
                         "distance_km": m["distance_km"], "trace_valid": bool(m["trace_valid"] == 1.0),
                         "run_s": wall, "command": _command(agent, cycle, horizon)})
            print(f"  {name} {label}: {m['wh_per_km']:.2f} Wh/km, {m['energy_kJ']:.2f} kJ, {wall:.1f} s",
                  file=sys.stderr, flush=True)
    # the share of the whole-trace dp's saving over otd (Wh/km)
    for name in cycles:
        sub = [r for r in rows if r["cycle"] == name]
        otd = next(r for r in sub if r["agent"] == "otd")["wh_per_km"]
        whole = next(r for r in sub if r["oracle"])["wh_per_km"]
        for r in sub:
            r["share_of_dp_saving"] = (otd - r["wh_per_km"]) / (otd - whole) if otd != whole else float("nan")
    return rows


def table(rows: list[dict]) -> str:
    out = ["| cycle | agent | Wh/km | energy [kJ] | distance [km] | trace valid | share of dp's saving | run time [s] "
           "| command |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['cycle']} | {r['agent']} | {r['wh_per_km']:.2f} | {r['energy_kJ']:.2f} | "
                   f"{r['distance_km']:.4f} | {'yes' if r['trace_valid'] else 'no'} | "
                   f"{100 * r['share_of_dp_saving']:.0f} % | {r['run_s']:.0f} | `{r['command']}` |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", default="nedc,wltc", help="comma-separated: nedc, wltc or a cycle= value")
    ap.add_argument("--horizons", default="10,20,40", help="comma-separated look-aheads [s]")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    args = ap.parse_args(argv)
    cycles = [c.strip() for c in args.cycles.split(",") if c.strip()]
    horizons = [float(h) for h in args.horizons.split(",") if h.strip()]
    rows = run(cycles, horizons)
    print(f"command: python benchmarks/horizon_dp.py --cycles {args.cycles} --horizons {args.horizons}")
    print(table(rows))
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
