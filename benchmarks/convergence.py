"""Convergence of the fixed-step integrator: halving the physics substep.

Run from the repository root::

    python benchmarks/convergence.py [--json PATH]

Closed-loop runs (the controller reads the driver demand from the observation):

* EVCycle-v0, whole NEDC, Even baseline, ``physics_dt`` = 0.004 (information), 0.002
  (default) and 0.001: ``energy_kJ`` and its change relative to the 0.001 s run; target
  ``|E(0.002) - E(0.001)| / |E(0.001)| < 0.2 %``. Also the energy-audit residual
  ``info["energy_audit"]["residual"] / ["battery"]`` of every run;
* EVLaneChange-v0 at mu 0.55, 40 km/h, with the Even baseline and with a direct-yaw-moment
  controller (the observed ``yaw_moment_demand`` applied as a left/right wheel-torque
  difference on top of the even split, eq. (18)): ``yaw_rate_rmse`` and its change;
  target < 1 % between 0.002 and 0.001 s.

Prints figures with a PASS/FAIL column; nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import otd_gym  # noqa: E402,F401  (registers the ids)
from baselines.base import Baseline  # noqa: E402
from baselines.simple import Even  # noqa: E402

DTS = (0.004, 0.002, 0.001)
REF_DT, TEST_DT = 0.001, 0.002


class EvenPlusYawMoment(Baseline):
    """Td/4 per wheel plus the observed yaw-moment demand as a side torque difference.

    Eq. (18) in wheel torques: ``(-T_FL - T_RL + T_FR + T_RR) B / (2 r_w) = M``. Adding
    ``-dT`` to each left wheel and ``+dT`` to each right wheel gives ``4 dT B / (2 r_w) =
    M``, i.e. ``dT = M r_w / (2 B)``.
    """

    name = "even+dyc"

    def __init__(self, env):
        super().__init__(env)
        self.rw = float(self.cfg.vehicle.wheel_radius)
        self.track = float(self.cfg.vehicle.track)

    def wheel_torques(self, o):
        t = np.full(4, float(o["driver_torque_demand"]) / 4.0)
        dt = float(o["yaw_moment_demand"]) * self.rw / (2.0 * self.track)
        t += np.array([-dt, dt, -dt, dt])  # FL, FR, RL, RR
        return t


def run_episode(env, policy_cls, seed=0):
    """One closed-loop episode; returns (episode_metrics, energy_audit, steps)."""
    pol = policy_cls(env)
    obs, _ = env.reset(seed=seed)
    n = 0
    while True:
        act, _ = pol.predict(obs)
        obs, _, term, trunc, info = env.step(act)
        n += 1
        if term or trunc:
            return info["episode_metrics"], info["energy_audit"], n, bool(term)


def rel(x, ref):
    return abs(x - ref) / abs(ref) if ref else float("nan")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="PATH", help="write the figures to this JSON file")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    fig = {"nedc": {}, "lane_change": {}}

    # ---- NEDC energy -----------------------------------------------------------------
    for dt in DTS:
        env = gym.make("otd_gym/EVCycle-v0", cycle="nedc", window_s=None, mu=0.8, regen=True,
                       control_dt=0.02, physics_dt=dt)
        em, audit, n, term = run_episode(env, Even)
        env.close()
        fig["nedc"][dt] = {
            "energy_kJ": em["energy_kJ"], "speed_rmse_kmh": em["speed_rmse_kmh"],
            "trace_valid": bool(em["trace_valid"]), "steps": n, "terminated": term,
            "audit_residual_J": audit["residual"], "audit_battery_J": audit["battery"],
            "audit_rel": audit["residual"] / audit["battery"] if audit["battery"] else float("nan"),
        }

    # ---- lane change yaw-rate tracking ---------------------------------------------------
    for pol in (Even, EvenPlusYawMoment):
        res = {}
        for dt in DTS:
            env = gym.make("otd_gym/EVLaneChange-v0", mu=0.55, speed_kmh=40.0, physics_dt=dt)
            em, audit, n, term = run_episode(env, pol)
            env.close()
            res[dt] = {"yaw_rate_rmse": em["yaw_rate_rmse"],
                       "max_abs_sideslip_rad": em["max_abs_sideslip_rad"],
                       "path_rmse_m": em["path_rmse_m"], "steps": n, "terminated": term,
                       "audit_rel": audit["residual"] / audit["battery"]}
        fig["lane_change"][pol.name] = res

    # ---- tables ---------------------------------------------------------------------------
    print()
    print("NEDC, Even baseline, control_dt 0.02 s (change relative to physics_dt = 0.001 s)")
    print(f"{'physics_dt':>10} {'energy_kJ':>11} {'rel.change':>11} {'target':>8} {'result':>6}"
          f"  {'audit res [J]':>13} {'res/battery':>11} {'speed_rmse':>10} {'valid':>5}")
    e_ref = fig["nedc"][REF_DT]["energy_kJ"]
    for dt in DTS:
        r = fig["nedc"][dt]
        ch = rel(r["energy_kJ"], e_ref)
        r["rel_change"] = ch
        tgt, res = ("", "")
        if dt == TEST_DT:
            tgt, res = "< 0.2%", ("PASS" if ch < 0.002 else "FAIL")
        ch_s = "ref" if dt == REF_DT else f"{100 * ch:.4f}%"
        print(f"{dt:>10.3f} {r['energy_kJ']:>11.3f} {ch_s:>11} {tgt:>8} {res:>6}"
              f"  {r['audit_residual_J']:>13.3e} {r['audit_rel']:>11.2e} {r['speed_rmse_kmh']:>10.3f} "
              f"{str(r['trace_valid']):>5}")
    print()
    print("EVLaneChange-v0, mu 0.55, 40 km/h: yaw_rate_rmse [rad/s] "
          "(change relative to physics_dt = 0.001 s)")
    print(f"{'controller':<10} {'physics_dt':>10} {'yaw_rmse':>10} {'rel.change':>11} "
          f"{'target':>7} {'result':>6} {'max|beta|':>10} {'path_rmse':>9} {'term':>5} "
          f"{'audit res/batt':>14}")
    for name, res in fig["lane_change"].items():
        y_ref = res[REF_DT]["yaw_rate_rmse"]
        for dt in DTS:
            r = res[dt]
            ch = rel(r["yaw_rate_rmse"], y_ref)
            r["rel_change"] = ch
            tgt, ok = ("< 1%", ("PASS" if ch < 0.01 else "FAIL")) if dt == TEST_DT else ("", "")
            ch_s = "ref" if dt == REF_DT else f"{100 * ch:.4f}%"
            print(f"{name:<10} {dt:>10.3f} {r['yaw_rate_rmse']:>10.5f} {ch_s:>11} {tgt:>7} "
                  f"{ok:>6} {r['max_abs_sideslip_rad']:>10.4f} {r['path_rmse_m']:>9.4f} "
                  f"{str(r['terminated']):>5} {r['audit_rel']:>14.2e}")
    print(f"\n(total wall time {time.perf_counter() - t_start:.1f} s)")
    if args.json:
        out = {k: {str(kk): vv for kk, vv in v.items()} for k, v in fig.items()}
        out["lane_change"] = {n: {str(d): r for d, r in res.items()}
                              for n, res in fig["lane_change"].items()}
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
        print(f"figures written to {args.json}")


if __name__ == "__main__":
    main()
