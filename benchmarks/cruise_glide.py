"""Where the whole-trace ``dp`` saves its energy on NEDC, plateau by plateau and by what the trace
does, beside the reported generalist's structure at its best constant.

Run from the repository root::

    python benchmarks/cruise_glide.py [--cycle nedc]

One deterministic episode each (seed 0, ``otd_gym/EVCycle-v0``, the look-ahead, mu 0.8, regen
on): ``dp`` (ORACLE: it knows the whole trace) and the generalist's structure (residual preset
``plan+yaw-grip`` of ``agents/trained/generalist/sac_gripnoke-seed0``) with its output held at
(0, 0), its best constant on whole NEDC (``agents/trained/generalist/JUDGE.md``). Each is driven
through ``python -m otd_gym evaluate``'s own code path, recorded step by step, and cut at the trace's
plateaus (a constant reference speed above 0.5 m/s for at least 5 s). Printed per plateau:
battery energy [kJ], that energy less the kinetic energy the car gained over the plateau
(translation and the four wheels' spin, the default car's mass and wheel inertia) [kJ],
distance [m], the share of its steps with all four motors at zero torque (gliding), and the
lowest and highest speed [km/h]; then the plateaus' sums and the whole cycle's, and the whole
cycle split by what the trace does at each step (accelerating, constant, decelerating, at a
standstill) in the same three figures.

The kinetic energy matters: a plateau entered faster or left slower is driven on energy bought
before it or paid back after it, so the battery energy alone of a plateau, or of any part of the
cycle, credits one agent with another part's work. Less the kinetic energy gained, each part's
figure is what it spent on the road and in its losses; over the whole cycle (standstill to
standstill) the two are the same.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

ENV = "otd_gym/EVCycle-v0"
STRUCTURE = Path(ROOT) / "agents" / "trained" / "generalist" / "sac_gripnoke-seed0" / "model.zip"


def drive(agent: str, cycle: str, agent_kwargs: dict | None) -> dict[str, np.ndarray]:
    """The recorded trace of one episode: one array per info field, the reset's row first, and
    ``kinetic_J`` (:func:`kinetic_J`)."""
    from otd_gym.evaluate import evaluate

    tr = evaluate(agent, ENV, {"cycle": cycle, "preview": True}, agent_kwargs=agent_kwargs, record=True)["traces"][0]
    return {**tr, "kinetic_J": kinetic_J(tr)}


def plateaus(t: np.ndarray, ref: np.ndarray, v_min: float = 0.5, min_s: float = 5.0) -> list[tuple[int, int]]:
    """Index ranges [i, j] of a constant reference speed above ``v_min`` for ``min_s`` or more."""
    out, i = [], 0
    while i < len(ref):
        j = i
        while j + 1 < len(ref) and ref[j + 1] == ref[i]:
            j += 1
        if ref[i] > v_min and t[j] - t[i] >= min_s:
            out.append((i, j))
        i = j + 1
    return out


def kinetic_J(tr: dict[str, np.ndarray]) -> np.ndarray:
    """The car's kinetic energy [J] per recorded step: translation and the four wheels' spin."""
    from otd_gym.params import VehicleParams

    car = VehicleParams()
    return 0.5 * car.mass * tr["speed_mps"] ** 2 + 0.5 * car.wheel_inertia * (tr["wheel_speed_radps"] ** 2).sum(axis=1)


def segment(tr: dict[str, np.ndarray], i: int, j: int) -> tuple[float, float, float, float, float, float]:
    """Energy [kJ], energy less the kinetic energy gained [kJ], distance [m], gliding share,
    lowest and highest speed [km/h] on steps i..j."""
    e = (tr["battery_energy_J"][j] - tr["battery_energy_J"][i]) / 1e3
    ke = tr["kinetic_J"]
    d = tr["station_m"][j] - tr["station_m"][i]
    torque = np.abs(tr["motor_torque_Nm"][i:j + 1]).sum(axis=1)
    v = tr["speed_mps"][i:j + 1] * 3.6
    return e, e - (ke[j] - ke[i]) / 1e3, d, float(np.mean(torque < 1e-9)), float(v.min()), float(v.max())


def phases(ref: np.ndarray) -> np.ndarray:
    """What the trace does over each step k -> k + 1: "accelerating", "constant", "decelerating"
    or "standstill" (a reference speed of 0.01 m/s or less)."""
    dv = np.diff(ref)
    kind = np.where(np.abs(dv) < 1e-9, "constant", np.where(dv > 0, "accelerating", "decelerating"))
    return np.where(ref[:-1] <= 0.01, "standstill", kind)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cycle", default="nedc")
    args = p.parse_args(argv)
    runs = {"dp [ORACLE]": drive("dp", args.cycle, None),
            "structure (0, 0) (no learning)": drive(str(STRUCTURE), args.cycle, {"constant": "0,0"})}
    ref = runs["dp [ORACLE]"]
    spans = plateaus(ref["time_s"], ref["speed_ref_mps"])
    names = list(runs)
    print(f"{args.cycle}: {len(spans)} plateaus; per agent: energy / less the kinetic energy gained [kJ] / "
          f"distance [m] / gliding [%] / speed range [km/h]")
    print(f"{'plateau':<24}" + "".join(f"{n:>50}" for n in names))
    sums = {n: np.zeros(3) for n in names}
    for i, j in spans:
        cells = []
        for n in names:
            e, e_net, d, g, lo, hi = segment(runs[n], i, j)
            sums[n] += (e, e_net, d)
            cells.append(f"{e:7.1f} / {e_net:7.1f} / {d:5.0f} / {100 * g:3.0f} / {lo:5.1f}-{hi:5.1f}")
        label = f"{ref['time_s'][i]:5.0f}-{ref['time_s'][j]:5.0f} s at {3.6 * ref['speed_ref_mps'][i]:5.1f}"
        print(f"{label:<24}" + "".join(f"{c:>50}" for c in cells))
    for n in names:
        tr = runs[n]
        whole = (tr["battery_energy_J"][-1] - tr["battery_energy_J"][0]) / 1e3
        print(f"{n}: plateaus {sums[n][0]:.1f} kJ, {sums[n][1]:.1f} kJ less the kinetic energy gained, over "
              f"{sums[n][2]:.0f} m; whole cycle {whole:.1f} kJ over {tr['station_m'][-1] - tr['station_m'][0]:.0f} m")
    kind = phases(ref["speed_ref_mps"])
    print("whole cycle by what the trace does: energy / less the kinetic energy gained [kJ] / distance [m]")
    for ph in ("accelerating", "constant", "decelerating", "standstill"):
        sel = kind == ph
        cells = []
        for n in names:
            tr = runs[n]
            e = np.diff(tr["battery_energy_J"])[sel].sum() / 1e3
            e_net = e - np.diff(tr["kinetic_J"])[sel].sum() / 1e3
            cells.append(f"{e:7.1f} / {e_net:7.1f} / {np.diff(tr['station_m'])[sel].sum():5.0f}")
        print(f"{ph:<24}" + "".join(f"{c:>50}" for c in cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
