"""The residual's time per vector-env step, OTD one call per car (the path before) against
every car in one compiled call (:meth:`baselines.otd.OTD.predict`), measured in one run.

Run from the repository root::

    python benchmarks/residual_batch.py [--steps 300] [--n-envs 4 16]

For each preset (``speed``, ``plan+yaw-grip`` with the look-ahead; both on ``EVMixture-v0``,
the task mixture the generalist trains on) and each number of cars, two identical vector envs
step in lockstep under the same
random policy outputs: one residual with OTD per car (:meth:`baselines.otd.OTD.predict_per_car`),
one batched. Timed per step: what the training adapter calls each step (``act`` on the
observations, then ``observe`` on the next ones), the env step not counted. (Where every
car's observation repeats the last step's, e.g. all cars standing at a cycle's start, OTD's
last action is reused on both paths.) Every step's
actions and target shifts of the two are checked equal to the bit. Printed per row: ms per
step for each path and the ratio.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

CASES = (("speed", "otd_gym/EVMixture-v0", {}, {"hold": 1, "distance_gain": 0.02}),
         ("plan+yaw-grip", "otd_gym/EVMixture-v0", {"preview": True}, {"distance_gain": 0.005}))


def measure(mode: str, env_id: str, kw: dict, res_kw: dict, n: int, steps: int, seed: int = 0) -> dict[str, float]:
    import gymnasium as gym

    import otd_gym  # noqa: F401
    from agents.residual import Residual

    venvs = [gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode="SameStep",
                          **kw) for _ in range(2)]
    res = [Residual(v, 0.5, mode, **res_kw) for v in venvs]
    res[0].otd.predict = res[0].otd.predict_per_car  # the path before: one Python call per car
    obs = [v.reset(seed=seed)[0] for v in venvs]
    for r, o in zip(res, obs):
        r.observe(o)
    rng = np.random.default_rng(seed)
    spent = [0.0, 0.0]
    for k in range(steps):
        a = rng.uniform(-1, 1, (n, res[0].spec.action_size))
        acts = []
        for j in (0, 1) if k % 2 else (1, 0):  # alternate which path goes first
            t0 = time.perf_counter()
            acts.append((j, res[j].act(obs[j], a)))
            spent[j] += time.perf_counter() - t0
        acts = dict(acts)
        if acts[0].tobytes() != acts[1].tobytes() or \
                venvs[0].unwrapped.core.v_offset.tobytes() != venvs[1].unwrapped.core.v_offset.tobytes():
            raise AssertionError(f"{mode}, {n} cars, step {k}: the batched residual differs from the per-car one")
        obs = [v.step(acts[j])[0] for j, v in enumerate(venvs)]
        x = []
        for j in (0, 1):
            t0 = time.perf_counter()
            x.append(res[j].observe(obs[j]))
            spent[j] += time.perf_counter() - t0
        if x[0].tobytes() != x[1].tobytes():
            raise AssertionError(f"{mode}, {n} cars, step {k}: the policy's observations differ")
    for v in venvs:
        v.close()
    return {"per_car_ms": 1e3 * spent[0] / steps, "batched_ms": 1e3 * spent[1] / steps}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=300, help="vector-env steps per row (after a 20-step warm-up)")
    ap.add_argument("--n-envs", type=int, nargs="+", default=[4, 16])
    args = ap.parse_args(argv)
    print(f"{'preset':14s} {'n_envs':>6s} {'per-car ms/step':>15s} {'batched ms/step':>15s} {'speed-up':>8s}")
    for mode, env_id, kw, res_kw in CASES:
        measure(mode, env_id, kw, res_kw, 2, 20)  # warm-up: numba's compiled code, the planner loaded
        for n in args.n_envs:
            m = measure(mode, env_id, kw, res_kw, n, args.steps)
            print(f"{mode:14s} {n:6d} {m['per_car_ms']:15.3f} {m['batched_ms']:15.3f} "
                  f"{m['per_car_ms'] / m['batched_ms']:7.1f}x", flush=True)
    print("(actions, target shifts and policy observations of the two paths equal to the bit at every step)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
