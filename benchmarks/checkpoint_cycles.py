"""A run's checkpoints on whole cycles: what its policy drove at each point of its training.

Run from the repository root::

    python benchmarks/checkpoint_cycles.py RUN [RUN ...] [--cycles nedc,PATH.csv] [--every 200000 | --at N,N]
        [--validation 6] [--jobs 2]

``RUN`` is a ``train.py`` run folder that still holds its ``checkpoints/`` (train.py writes
``ckpt_<n>_steps.zip`` with ``ckpt_vecnormalize_<n>_steps.pkl`` every ``checkpoint_freq`` steps and
every ``checkpoint_minutes``; the committed runs do not keep them: retrain with the command in the
run's ``config.json``). From the checkpoints at least ``--every`` steps apart (and the last one), or
those at the step counts ``--at``, each is driven as the run's own policy (its ``config.json``:
residual, planner, wrappers; the statistics of its own ``ckpt_vecnormalize`` file) for one
deterministic episode of each whole cycle (``otd_gym/EVCycle-v0``, ``preview=True``, seed 0, as the
judge drives it). Printed per checkpoint and cycle: Wh/km, the distance against the trace's (the
judge's criterion: within 0.5 %), whether the trace was kept, and the share of the steps at which each
output sits within 0.05 of its low / high bound (:func:`agents.judge.bound_share`). About 30 s per
whole NEDC and 50 s per WLTC 3b on the 2-core machine, ``--jobs`` at a time.

``--validation N`` also drives each checkpoint on N synthetic 200 s cycles (``cycle="random"``, the
mixture's own kind of trace task, seeds from ``--validation-seed``, 10000 by default: none of the
judged rows) and prints their pooled Wh/km, distance and whether every trace was kept, and the
checkpoint they select: the lowest pooled Wh/km with every trace kept and the distance within
0.5 %. That is the selection a practitioner would make on held-out data (RL Zoo's best model on its
evaluation env), here on the energy the judge counts.

It answers whether a run passes through a policy that its final one is not (for the generalist: its
speed output at both ends of the box, the speed rule of ``benchmarks/speed_rule.py``), and whether
held-out data of the training distribution would select it.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CKPT = re.compile(r"ckpt_(\d+)_steps\.zip$")


def checkpoints(run: Path, every: int, at: set[int] | None = None) -> list[tuple[int, Path, Path]]:
    """``(steps, model, vecnormalize)`` of the run's checkpoints at least ``every`` steps apart,
    the first and the last included; with ``at``, those at these step counts instead."""
    found = []
    for p in (run / "checkpoints").glob("ckpt_*_steps.zip"):
        m = CKPT.search(p.name)
        vn = p.with_name(f"ckpt_vecnormalize_{m.group(1)}_steps.pkl") if m else None
        if m and vn.is_file():
            found.append((int(m.group(1)), p, vn))
    found.sort()
    if not found:
        raise SystemExit(f"checkpoint_cycles: {run}/checkpoints holds no ckpt_<n>_steps.zip with its "
                         "ckpt_vecnormalize_<n>_steps.pkl; allowed: a train.py run folder that kept them")
    if at:
        keep = [c for c in found if c[0] in at]
        if not keep:
            raise SystemExit(f"checkpoint_cycles: {run}/checkpoints has none at {sorted(at)} steps; allowed: "
                             + ", ".join(str(c[0]) for c in found))
        return keep
    keep = [found[0]]
    for c in found[1:-1]:
        if c[0] - keep[-1][0] >= every:
            keep.append(c)
    if found[-1] is not keep[-1]:
        keep.append(found[-1])
    return keep


def one(run: str, steps: int, model: str, vecnorm: str, label: str, kwargs: dict, seed: int) -> dict:
    """One checkpoint on one episode of ``otd_gym/EVCycle-v0`` with ``kwargs`` from ``reset(seed)``
    (a temporary run folder: the run's config.json, the checkpoint as model.zip, the checkpoint's
    statistics as normalization.npz)."""
    import gymnasium as gym

    import otd_gym  # noqa: F401  (registers the envs)
    from agents.convert_runs import read_vecnormalize
    from agents.judge import drive
    from agents.run_config import CONFIG, MODEL, NORM
    from otd_gym import metrics as M
    from otd_gym.envs import layout as L

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        shutil.copy(Path(run) / CONFIG, d / CONFIG)
        shutil.copy(model, d / MODEL)
        read_vecnormalize(Path(vecnorm)).save(d / NORM)
        env = gym.make("otd_gym/EVCycle-v0", **kwargs)
        try:
            m, _ = drive(str(d), env, record=True, seed=seed)
            share = m["bound_share"]
            # the trace's distance on the env's grid, as the residual's keeper counts it
            ref_km = float(env.unwrapped.core.state[0, L.C_ACC + M.A_DIST_REF]) / 1000.0
        finally:
            env.close()
    return {"run": run, "steps": steps, "task": label, "energy_kJ": float(m["energy_kJ"]),
            "wh_per_km": float(m["wh_per_km"]), "distance_km": float(m["distance_km"]), "distance_ref_km": ref_km,
            "trace_valid": bool(m["trace_valid"]), "low": share["low"], "high": share["high"]}


def pooled(rows: list[dict]) -> dict:
    """Energy per km over ``rows`` together (sum of energy over sum of distance), every trace kept,
    and the distance against the traces' together."""
    e, d, ref = (sum(r[k] for r in rows) for k in ("energy_kJ", "distance_km", "distance_ref_km"))
    return {"wh_per_km": e / 3.6 / d, "distance": d / ref - 1.0, "kept": all(r["trace_valid"] for r in rows)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="train.py run folders with their checkpoints/")
    p.add_argument("--cycles", default=None, help="comma-separated EVCycle-v0 cycles, names or CSV paths (default: "
                   "nedc and the shared WLTC 3b, the judge's floor-2 cycles)")
    p.add_argument("--validation", type=int, default=0,
                   help="also N synthetic 200 s cycles (EVCycle-v0 cycle=random), pooled, and the checkpoint "
                        "they select")
    p.add_argument("--validation-seed", type=int, default=10000, help="the first validation cycle's seed")
    p.add_argument("--every", type=int, default=200000, help="least steps between the checkpoints driven")
    p.add_argument("--at", default=None, help="comma-separated step counts: only the checkpoints there")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--json", help="write every row to this file")
    args = p.parse_args(argv)
    if args.every < 1 or args.jobs < 1 or args.validation < 0 or args.validation_seed < 0:
        p.error(f"--every {args.every}, --jobs {args.jobs}, --validation {args.validation}, --validation-seed "
                f"{args.validation_seed}: allowed: integers >= 1, >= 1, >= 0, >= 0")
    from agents.judge import DISTANCE_TOL, SHARED_CYCLES

    cycles = [c for c in args.cycles.split(",") if c] if args.cycles is not None else \
        ["nedc", str(SHARED_CYCLES / "wltc_3b.csv")]
    tasks = [(Path(c).stem, {"cycle": c, "preview": True}, 0) for c in cycles]
    val = [f"random seed {k}" for k in range(args.validation_seed, args.validation_seed + args.validation)]
    tasks += [(v, {"cycle": "random", "window_s": 200.0, "preview": True}, args.validation_seed + i)
              for i, v in enumerate(val)]
    if not tasks:
        p.error("no cycles and no validation cycles: nothing to drive")
    try:
        at = {int(x) for x in args.at.split(",") if x} if args.at else None
    except ValueError:
        p.error(f"--at {args.at!r}: allowed: comma-separated step counts")
    jobs = [(run, n, str(m), str(vn), *t) for run in args.runs
            for n, m, vn in checkpoints(Path(run), args.every, at) for t in tasks]
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, *zip(*jobs)))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    names = [t[0] for t in tasks if t[0] not in val]
    for run in args.runs:
        print(f"\n{run}: its checkpoints (seed 0 on the whole cycles, preview=True)")
        head = [f"{c}: Wh/km / distance / trace / outputs at low, high" for c in names]
        if val:
            head.append(f"validation, {len(val)} synthetic 200 s cycles (seeds {args.validation_seed}-"
                        f"{args.validation_seed + len(val) - 1}): Wh/km / distance / traces")
        print("| steps | " + " | ".join(head) + " |")
        print("|---|" + "---|" * len(head))
        mine = [r for r in rows if r["run"] == run]
        best = None
        for n in sorted({r["steps"] for r in mine}):
            cells = []
            for c in names:
                r = next(x for x in mine if x["steps"] == n and x["task"] == c)
                dist = 100.0 * (r["distance_km"] / r["distance_ref_km"] - 1.0)
                at = ", ".join(f"{100 * lo:.0f}/{100 * hi:.0f} %" for lo, hi in zip(r["low"], r["high"]))
                cells.append(f"{r['wh_per_km']:.2f} / {dist:+.2f} % / {'kept' if r['trace_valid'] else 'lost'} / {at}")
            if val:
                v = pooled([x for x in mine if x["steps"] == n and x["task"] in val])
                cells.append(f"{v['wh_per_km']:.2f} / {100 * v['distance']:+.2f} % / {'kept' if v['kept'] else 'lost'}")
                if v["kept"] and abs(v["distance"]) <= DISTANCE_TOL and (best is None or v["wh_per_km"] < best[1]):
                    best = (n, v["wh_per_km"])
            print(f"| {n} | " + " | ".join(cells) + " |")
        if val:
            print(f"selected by validation (lowest pooled Wh/km, every trace kept, distance within "
                  f"{100 * DISTANCE_TOL:g} %): " + (f"{best[0]} steps ({best[1]:.2f} Wh/km)" if best else "none"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
