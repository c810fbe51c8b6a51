"""Throughput figures of the otd_gym envs and of the compiled plant kernel.

Run from the repository root::

    python benchmarks/throughput.py [--json PATH] [--quick] [--routes]

Prints a table with a PASS/FAIL column against the targets (figures only, nothing fails):

* single env (``gym.make``, default wrappers, random actions, reset inside the loop), both
  EVCycle-v0 (``window_s=60``) and EVLaneChange-v0: steps/s, and the ratio to Gymnasium's
  MuJoCo ``HalfCheetah-v5`` measured in the same run with the same loop: target >= 2x;
* the whole NEDC (1180 s at 50 Hz, 59 000 steps) with a constant action through
  ``env.step``: wall time, target <= 1 s;
* a whole built-in route (``EVRoute-v0``: urban, rural, motorway; the trace built from the
  road, a constant action through ``env.step``): simulated seconds per wall second, and
  the ratio to the same figure of EVCycle-v0 on the whole NEDC, measured in the same run
  (the episodes interleaved, best of 5 each): target >= 1.0 (the road table's station
  search, pure pursuit and per-wheel mu cost no more than a cycle step);
* native vector env, 64 envs of EVCycle-v0 (``window_s=60``), random actions:
  env-steps/s, target >= 100 000;
* the plant kernel ``otd_gym.physics.vehicle.integrate`` on 64 cars: substeps x cars per
  second, against a bare compiled loop of the same equations (``benchmarks/_bare.py``):
  ratio kernel_time / bare_time, target <= 2.

Numba compilation is excluded (every path is warmed up first); times are
``time.perf_counter``, best of 3 repeats.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import otd_gym  # noqa: E402,F401  (registers the ids)
from otd_gym.envs.core import CoreConfig, EnvCore  # noqa: E402
from otd_gym.physics import vehicle as V  # noqa: E402

REPEATS = 3


def best_of(fn, repeats=REPEATS):
    """Best wall time [s] of ``fn()`` over ``repeats`` calls."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def single_env_rate(env, n_steps, seed=0):
    """steps/s of env.step with pre-generated random actions (reset on episode end)."""
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    acts = rng.uniform(low, high, size=(n_steps,) + env.action_space.shape).astype(
        env.action_space.dtype)
    env.reset(seed=seed)
    for i in range(min(200, n_steps)):  # warm-up (numba, caches)
        _, _, te, tr, _ = env.step(acts[i])
        if te or tr:
            env.reset()

    def loop():
        env.reset(seed=seed)
        step = env.step
        for i in range(n_steps):
            _, _, te, tr, _ = step(acts[i])
            if te or tr:
                env.reset()

    return n_steps / best_of(loop)


def _warm_up(env, a):
    env.reset(seed=0)
    for _ in range(50):
        env.step(a)


def _episode(env, a):
    """One whole episode from reset with the constant action ``a``: (steps, terminated)."""
    env.reset(seed=0)
    step = env.step
    n = 0
    while True:
        _, _, te, tr, _ = step(a)
        n += 1
        if te or tr:
            return n, te


def nedc_wall_time(env, action_value=0.1):
    """Wall time [s] of one whole episode with a constant action; returns (time, steps)."""
    a = np.full(4, action_value, np.float32)
    _warm_up(env, a)
    counter = {}

    def episode():
        counter["n"] = _episode(env, a)[0]

    return best_of(episode), counter["n"]


def episode_sim_rates(envs, action_value=0.1, repeats=REPEATS):
    """Simulated seconds per wall second of one whole episode of each env (a dict name ->
    env) with a constant action; the episodes are interleaved (round r runs each env once)
    so a load change on the machine reaches them all alike. Returns name -> (rate, wall
    time [s], steps, terminated)."""
    a = np.full(4, action_value, np.float32)
    best = {name: float("inf") for name in envs}
    steps, ended = {}, {}
    for env in envs.values():  # warm-up (numba, caches)
        _warm_up(env, a)
    for _ in range(repeats):
        for name, env in envs.items():
            t0 = time.perf_counter()
            steps[name], ended[name] = _episode(env, a)
            best[name] = min(best[name], time.perf_counter() - t0)
    return {name: (steps[name] * env.unwrapped.core.cfg.control_dt / best[name], best[name], steps[name],
                   ended[name]) for name, env in envs.items()}


def route_rows(fig, rows):
    """The route figure: every built-in route against EVCycle-v0 on the whole NEDC."""
    from otd_gym.scenarios.routes import BUILTIN_ROUTES

    envs = {"nedc": gym.make("otd_gym/EVCycle-v0", cycle="nedc", window_s=None)}
    for name in BUILTIN_ROUTES:
        envs[name] = gym.make("otd_gym/EVRoute-v0", route=name)
    rates = episode_sim_rates(envs, repeats=5)
    for env in envs.values():
        env.close()
    base, t_base, n_base, _ = rates.pop("nedc")
    fig["route_nedc_sim_s_per_wall_s"] = base
    rows.append((f"whole NEDC, EVCycle-v0, {n_base} steps", base, "sim s / s", "", None))
    for name, (rate, t, n, term) in rates.items():
        fig[f"route_{name}_sim_s_per_wall_s"] = rate
        fig[f"route_{name}_wall_s"], fig[f"route_{name}_steps"] = t, n
        fig[f"route_{name}_vs_cycle"] = rate / base
        what = " (terminated)" if term else ""
        rows.append((f"whole route {name}, {n} steps{what}", rate, "sim s / s", "", None))
        rows.append(("  ratio to EVCycle-v0 (NEDC)", rate / base, "x", ">= 1.0 x EVCycle", rate >= base))


def vector_rate(num_envs, n_steps, **kw):
    venv = gym.make_vec("otd_gym/EVCycle-v0", num_envs=num_envs,
                        vectorization_mode="vector_entry_point", **kw)
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, size=(n_steps, num_envs, 4)).astype(np.float32)
    venv.reset(seed=0)
    for i in range(50):
        venv.step(acts[i])

    def loop():
        venv.reset(seed=0)
        step = venv.step
        for i in range(n_steps):
            step(acts[i])

    rate = num_envs * n_steps / best_of(loop)
    venv.close()
    return rate


def kernel_vs_bare(n_cars, n_calls):
    """(kernel car-substeps/s, bare car-substeps/s) on a moving, steering batch."""
    from _bare import bare_integrate, bare_params

    core = EnvCore(n_cars, CoreConfig())
    u0 = 20.0
    rng = np.random.default_rng(2)
    act = rng.uniform(-0.3, 0.3, size=(n_cars, 4))  # both motoring and regenerating wheels
    delta = rng.uniform(-0.03, 0.03, size=n_cars)
    mu = np.full((n_cars, 4), 0.8)
    p, env_, loss, avail = core.p, core.envelope, core.loss, core.avail
    smax, tmax, n_sub, h = core.speed_max, core.torque_max, core.n_sub, core.h
    t_peak = float(core.envelope[0].max())
    bp = bare_params(p)

    def fresh_kernel_state():
        st = np.zeros_like(core.state)
        st[:, V.S_U] = u0
        st[:, V.S_OMEGA:V.S_OMEGA + 4] = u0 / 0.3
        return st

    def fresh_bare_state():
        st = np.zeros((n_cars, 12))
        st[:, 0] = u0
        st[:, 3:7] = u0 / 0.3
        return st

    # warm-up (compile) both
    V.integrate(fresh_kernel_state(), act, delta, mu, True, p, env_, loss, smax, tmax, n_sub, h, avail)
    bare_integrate(fresh_bare_state(), act, delta, mu, bp, t_peak, n_sub, h)

    def run_kernel():
        st = fresh_kernel_state()
        for _ in range(n_calls):
            V.integrate(st, act, delta, mu, True, p, env_, loss, smax, tmax, n_sub, h, avail)
        run_kernel.final = st

    def run_bare():
        st = fresh_bare_state()
        for _ in range(n_calls):
            bare_integrate(st, act, delta, mu, bp, t_peak, n_sub, h)
        run_bare.final = st

    tk = best_of(run_kernel)
    tb = best_of(run_bare)
    work = n_cars * n_calls * n_sub
    # check that both loops integrate the same equations: with zero motor torque (no
    # table lookups involved) 2 s of steering must give the same plant state
    zero = np.zeros_like(act)
    sk, sb = fresh_kernel_state(), fresh_bare_state()
    for _ in range(100):
        V.integrate(sk, zero, delta, mu, True, p, env_, loss, smax, tmax, n_sub, h, avail)
        bare_integrate(sb, zero, delta, mu, bp, t_peak, n_sub, h)
    du = float(np.max(np.abs(sk[:, :12] - sb)))
    return work / tk, work / tb, du, n_sub


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="PATH", help="write the figures to this JSON file")
    ap.add_argument("--quick", action="store_true", help="fewer steps (a smoke run)")
    ap.add_argument("--routes", action="store_true",
                    help="only the route figure (every built-in route against EVCycle-v0 on the NEDC)")
    args = ap.parse_args(argv)
    scale = 0.2 if args.quick else 1.0
    n_single = int(20000 * scale)
    n_vec = int(1000 * scale)
    n_calls = int(1000 * scale)

    fig = {}
    rows = []  # (name, value, unit, target text, pass or None)
    if args.routes:
        route_rows(fig, rows)
        _report(fig, rows, args.json)
        return

    env = gym.make("otd_gym/EVCycle-v0", cycle="nedc", window_s=60)
    fig["cycle_single_steps_per_s"] = single_env_rate(env, n_single)
    env.close()
    env = gym.make("otd_gym/EVLaneChange-v0", mu=0.55, speed_kmh=40.0)
    fig["lane_single_steps_per_s"] = single_env_rate(env, n_single)
    env.close()

    peak = None
    try:
        import mujoco  # noqa: F401

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            hc = gym.make("HalfCheetah-v5")
            peak = single_env_rate(hc, n_single)
            hc.close()
    except Exception as exc:  # noqa: BLE001 - any failure: report and skip the peer
        print(f"[peer skipped] HalfCheetah-v5 unavailable: {type(exc).__name__}: {exc}")
    fig["halfcheetah_steps_per_s"] = peak

    for key, label in (("cycle", "EVCycle-v0 single (window 60 s)"),
                       ("lane", "EVLaneChange-v0 single")):
        rate = fig[f"{key}_single_steps_per_s"]
        rows.append((label, rate, "steps/s", "", None))
        if peak:
            ratio = rate / peak
            fig[f"{key}_vs_halfcheetah"] = ratio
            rows.append(("  ratio to HalfCheetah-v5", ratio, "x", ">= 2", ratio >= 2.0))
    if peak:
        rows.append(("HalfCheetah-v5 single (peer)", peak, "steps/s", "", None))

    env = gym.make("otd_gym/EVCycle-v0", cycle="nedc", window_s=None, mu=0.8, regen=True,
                   control_dt=0.02, physics_dt=0.002)
    t_nedc, n_nedc = nedc_wall_time(env)
    fig["nedc_wall_s"], fig["nedc_steps"] = t_nedc, n_nedc
    rows.append((f"whole NEDC, {n_nedc} steps, gym.make", t_nedc, "s", "<= 1", t_nedc <= 1.0))
    t_raw, _ = nedc_wall_time(env.unwrapped)
    fig["nedc_wall_s_unwrapped"] = t_raw
    rows.append(("  same, env.unwrapped (info)", t_raw, "s", "", None))
    env.close()

    route_rows(fig, rows)

    vr = vector_rate(64, n_vec, cycle="nedc", window_s=60)
    fig["vector64_env_steps_per_s"] = vr
    rows.append(("vector env, 64 x EVCycle-v0", vr, "env-steps/s", ">= 100000", vr >= 1e5))

    k_rate, b_rate, du, n_sub = kernel_vs_bare(64, n_calls)
    fig["kernel_car_substeps_per_s"] = k_rate
    fig["bare_car_substeps_per_s"] = b_rate
    fig["kernel_over_bare_time"] = b_rate / k_rate
    fig["kernel_bare_final_speed_diff_mps"] = du
    rows.append((f"integrate, 64 cars x {n_sub} substeps", k_rate, "car-substeps/s", "", None))
    rows.append(("bare loop, same equations", b_rate, "car-substeps/s", "", None))
    rows.append(("  kernel_time / bare_time", b_rate / k_rate, "x", "<= 2", b_rate / k_rate <= 2.0))
    rows.append(("  max |state diff| kernel-bare, act=0, 2 s", du, "(SI)", "~0", du < 1e-9))
    _report(fig, rows, args.json)


def _report(fig, rows, json_path):
    print()
    print(f"{'figure':<42} {'value':>14} {'unit':<15} {'target':<17} result")
    print("-" * 97)
    for name, val, unit, target, ok in rows:
        res = "" if ok is None else ("PASS" if ok else "FAIL")
        sval = f"{val:,.0f}" if abs(val) >= 100 else f"{val:.3g}"
        print(f"{name:<42} {sval:>14} {unit:<15} {target:<17} {res}")
    if json_path:
        with open(json_path, "w") as fh:
            json.dump(fig, fh, indent=2)
        print(f"\nfigures written to {json_path}")


if __name__ == "__main__":
    main()
