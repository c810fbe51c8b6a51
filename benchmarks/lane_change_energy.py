"""Where a lane change's energy goes: battery energy beside the car's change of kinetic energy.

Run from the repository root::

    python benchmarks/lane_change_energy.py AGENT [AGENT ...] [--env-kwargs K=V ...]

AGENT is a name (``otd``, ``planner``, ...) or a run's ``model.zip``. One deterministic
episode (seed 0) of ``otd_gym/EVLaneChange-v0`` (default: mu 0.55, 40 km/h) with the look-ahead,
the same for every agent. The 5 s episode ends where the car is, not at a standstill: a
car that ends slower than it began has drawn on its kinetic energy, which costs energy
later to restore. Printed per agent:

* ``energy_kJ``: battery energy, as the env reports it (what floor 3 of the generalist compares);
* ``dKE_kJ``: the kinetic energy at the end minus at the start (body translation and yaw, the
  four wheels), the ``kinetic_change`` of the env's energy audit;
* ``energy-dKE_kJ``: the battery energy with the kinetic energy the car gave up added back
  at 100 % efficiency (a lower bound on the battery energy that ends at the start's kinetic
  energy);
* ``u_end_kmh``, the peak ``|sideslip|`` [rad] and the mean longitudinal acceleration while
  turning (``|r_ref| > 0.02 rad/s``) [m/s^2].
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TURNING = 0.02  # [rad/s] |desired yaw rate| above which the car counts as turning


def main(argv: list[str] | None = None) -> int:
    from otd_gym.evaluate import _make_agent, make_env, parse_env_kwargs, run_episode

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("agents", nargs="+", help="agent names or model.zip paths")
    p.add_argument("--env-kwargs", nargs="*", default=["mu=0.55"])
    args = p.parse_args(argv)
    kw = {**parse_env_kwargs(args.env_kwargs), "preview": True}
    print(f"env otd_gym/EVLaneChange-v0 {kw}, seed 0, deterministic")
    print(f"{'agent':48s} {'energy_kJ':>9s} {'dKE_kJ':>7s} {'energy-dKE_kJ':>13s} {'u_end_kmh':>9s} "
          f"{'peak_beta':>9s} {'ax_turning':>10s}")
    for name in args.agents:
        env = make_env("otd_gym/EVLaneChange-v0", kw)
        agent = _make_agent(name, env, {})
        m, tr = run_episode(agent, env, 0, record=True)
        dke = env.unwrapped.energy_audit()["kinetic_change"] / 1000.0  # the episode's end state
        turning = np.abs(np.asarray(tr["yaw_rate_ref"])) > TURNING
        ax = float(np.mean(np.asarray(tr["longitudinal_accel"])[turning])) if turning.any() else float("nan")
        print(f"{str(name)[-48:]:48s} {m['energy_kJ']:9.2f} {dke:7.2f} {m['energy_kJ'] - dke:13.2f} "
              f"{tr['speed_mps'][-1] * 3.6:9.2f} {np.abs(tr['sideslip']).max():9.4f} {ax:+10.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
