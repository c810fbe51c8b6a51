"""Training throughput of each committed recipe and where its time goes, back to back in one run.

Run from the repository root::

    python benchmarks/train_speed.py [--timesteps 30000] [--repeats 2] [--recipes NAME ...]
                                     [--base TREE] [--variants | --knob TEXT ...] [--json PATH]
    python benchmarks/train_speed.py --threads-check | --update-cost | --residual-step [--base TREE]

Each measurement is ``python train.py ARGS --timesteps N`` run in a fresh subprocess (the
code path of a real run: the recipe from ``agents/hyperparams/*.yml``, the native vector env,
the residual, VecNormalize, the callbacks). Setup (numba load, OTD, the baselines' rows,
building the model) is timed apart; the figures are for ``model.learn`` alone, and the final
evaluation and saves are skipped. The recipes (the yml entries), named by algo and env:

* ``sac-lane``, ``ppo-lane``: ``otd_gym/EVLaneChange-v0``;
* ``sac-cycle``, ``ppo-cycle``: ``otd_gym/EVCycle-v0`` (one timestep is one decision of
  10 control steps: the control-step rate is given beside it);
* ``sac-mixture``: the SAC generalist, ``otd_gym/EVMixture-v0``. Its settings are spelt out
  on the command line (look-ahead, sideslip weight, residual mode plan+yaw-grip, distance
  keeper, no kinetic-energy shaping), so that the same command trains the same recipe in a
  tree from before they were the yml's entry (``--base``);
* ``ppo-mixture``: the PPO generalist, the ``otd_gym/EVMixture-v0`` entry of ``ppo.yml`` (a tree
  from before that entry has none: its row there is an error).

The time split comes from timing hooks, exclusive (a part nested in another is counted
once, in the inner one), wrapped around: the vector env's ``step``/``reset`` (the compiled
plant and its Python: *env*); the residual's ``act``/``observe``/``distance_error`` (OTD and
the residual's parts: *residual*); the VecEnv stack above them, VecNormalize, VecMonitor and
the adapter (*wrappers*); the policy's forward pass for the actions (SAC ``_sample_action``,
PPO ``policy.forward`` and ``predict_values``: *policy*); ``model.train`` (*updates*); the
callbacks' ``on_step`` (*callbacks*) and in it the evaluation against OTD (*eval*); the rest
of ``learn`` (*other*: the replay or rollout buffer, logging). The evaluation runs every
``eval_freq`` steps of the recipe (200 000 for the generalist, past a small budget), so one
evaluation is also timed once after ``learn`` and its cost per step at the recipe's
``eval_freq`` printed (*eval/step*).

``steps/s`` is timesteps over the wall time of ``learn``; ``w/ eval`` the same with one
evaluation every ``eval_freq`` steps added (a whole run of the recipe); ``cpu`` over the CPU time the
process spent in it (one torch thread: the work itself, less the time other programs on a
shared machine held the core, which moves the wall figure by 2-3x from one minute to the
next); ``steady`` the wall figure from the end of the first gradient update on (SAC learns
nothing before ``learning_starts``, so a short budget otherwise flatters it; SBX compiles its
update in the first one).

``--base TREE`` (a checkout of another commit, e.g. ``git worktree add /tmp/base 5ec6780``)
runs every recipe there too, alternating with this tree, the same command each time.
``--variants`` adds the practitioner's knobs on the generalist and PPO's lane-change recipe
(``train_freq``/``gradient_steps``, batch size, ``n_envs``, the SBX backend, decisions held
``action_repeat`` control steps), each beside
the recipe as it is: measured only, the recipes stay as they are; ``--knob TEXT`` runs only the
knobs whose label contains TEXT, and with ``--base`` their rate is also given against the recipe's
at the base. ``--threads-check`` times
SAC gradient steps with 1 and 2 torch threads, alternating in one process; ``--update-cost`` what one
SAC gradient step costs at batch 16 to 1,024 (its fixed cost and its arithmetic), SB3 and, where
installed, SBX, and the rate the SAC generalist recipe could reach if everything but its gradient
steps took no time (its ``gradient_steps`` per ``train_freq`` x ``n_envs`` env steps at its batch
size): a ceiling set by the recipe's update arithmetic, not by the code around it.
``--residual-step`` times the SAC generalist's vector env step with its residual
(4 cars, the same seeded random outputs, no learner) here and, with ``--base``, in that tree,
alternating, each in a fresh process, and prints a digest of every step's observations, rewards
and target shifts: equal digests are the same trajectory to the bit. ``uptime`` is printed before
and after: the figures are only comparable within one run on one machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MIXTURE_ARGS = ["--algo", "sac", "--env", "otd_gym/EVMixture-v0", "--env-kwargs", "preview=true", "w_sideslip=3.0",
                "--residual", "0.5", "--residual-mode", "plan+yaw-grip",
                "--hyperparams", "distance_gain=0.005", "ke_shaping=false"]
RECIPES = {
    "sac-mixture": MIXTURE_ARGS,
    "ppo-mixture": ["--algo", "ppo", "--env", "otd_gym/EVMixture-v0"],
    "sac-lane": ["--algo", "sac", "--env", "otd_gym/EVLaneChange-v0"],
    "ppo-lane": ["--algo", "ppo", "--env", "otd_gym/EVLaneChange-v0"],
    "sac-cycle": ["--algo", "sac", "--env", "otd_gym/EVCycle-v0"],
    "ppo-cycle": ["--algo", "ppo", "--env", "otd_gym/EVCycle-v0"],
}
PARTS = ("env", "residual", "wrappers", "policy", "updates", "callbacks", "eval", "other")

# (label, recipe, extra train.py args, torch threads): the knobs a practitioner would turn. Two torch
# threads are not among them: on the 2-core machine shared with other work, OpenMP's threads wait
# on each other and a SAC gradient step took 545-629 ms against 11-13 ms with one (alternating in one
# process, benchmarks/train_speed.py --threads-check); --threads-check measures it again.
VARIANTS = (
    ("train_freq=16 gradient_steps=4", "sac-mixture", ["train_freq=16", "gradient_steps=4"], 1),
    ("gradient_steps=1", "sac-mixture", ["gradient_steps=1"], 1),
    ("batch_size=128", "sac-mixture", ["batch_size=128"], 1),
    ("n_envs=8", "sac-mixture", ["n_envs=8"], 1),
    ("n_envs=16 train_freq=4", "sac-mixture", ["n_envs=16", "train_freq=4"], 1),
    # half / a quarter as many gradient steps per env step, each on a batch two / four times as
    # large: every env step is still sampled 16 times on average, as in the recipe
    ("n_envs=16 train_freq=4 batch_size=512", "sac-mixture", ["n_envs=16", "train_freq=4", "batch_size=512"], 1),
    ("n_envs=16 train_freq=8 batch_size=1024", "sac-mixture",
     ["n_envs=16", "train_freq=8", "batch_size=1024"], 1),
    ("--backend sbx", "sac-mixture", ["--backend", "sbx"], 1),
    # the recipe's 2 gradient steps per 32 env steps, from 16 cars (4x fewer calls of the env,
    # the residual and the policy per env step), SB3 and SBX
    ("n_envs=16 train_freq=2", "sac-mixture", ["n_envs=16", "train_freq=2"], 1),
    ("--backend sbx n_envs=16 train_freq=2", "sac-mixture", ["--backend", "sbx", "n_envs=16", "train_freq=2"], 1),
    # the same ratio, 8 gradient steps in one compiled SBX call per 128 env steps
    ("--backend sbx n_envs=16 train_freq=8 gradient_steps=8", "sac-mixture",
     ["--backend", "sbx", "n_envs=16", "train_freq=8", "gradient_steps=8"], 1),
    # one decision per 10 control steps (both outputs held; a timestep is then a decision)
    ("n_envs=16 action_repeat=10 train_freq=1", "sac-mixture", ["n_envs=16", "action_repeat=10", "train_freq=1"], 1),
    ("n_envs=16", "ppo-lane", ["n_envs=16"], 1),
    # PPO's gradient steps: half as many per rollout (batch 500), or the same rollout of
    # 2,000 steps from 16 cars (n_steps 125), or both
    ("batch_size=500", "ppo-lane", ["batch_size=500"], 1),
    ("n_envs=16 n_steps=125", "ppo-lane", ["n_envs=16", "n_steps=125"], 1),
    ("n_envs=16 n_steps=125 batch_size=500", "ppo-lane", ["n_envs=16", "n_steps=125", "batch_size=500"], 1),
    ("--backend sbx", "ppo-lane", ["--backend", "sbx"], 1),
)


# --------------------------------------------------------------------------------------------
# the worker: one train.py run in this process, with the timing hooks
# --------------------------------------------------------------------------------------------
class Clock:
    """Exclusive time per part: a part called inside another counts only in the inner one."""

    def __init__(self) -> None:
        from time import perf_counter

        self.now = perf_counter
        self.excl = dict.fromkeys(PARTS, 0.0)
        self.stack: list[list] = []

    def wrap(self, fn, part: str):
        excl, stack, now = self.excl, self.stack, self.now

        def timed(*args, **kwargs):
            frame = [0.0]
            stack.append(frame)
            t0 = now()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = now() - t0
                stack.pop()
                excl[part] += dt - frame[0]
                if stack:
                    stack[-1][0] += dt

        return timed


def _worker(tree: Path, argv: list[str], threads: int, out_json: Path) -> None:
    sys.path.insert(0, str(tree))
    os.chdir(tree)
    t_start = time.perf_counter()
    import torch
    from stable_baselines3.common.callbacks import CallbackList

    from agents.training import callbacks as cb_mod
    from agents.training import exp_manager as em_mod
    from agents.training import train as train_mod

    clock = Clock()
    rec: dict = {"tree": str(tree), "argv": argv, "threads": threads}
    EM = em_mod.ExperimentManager
    create_model = EM.create_model

    def hooked_create_model(self):
        model = create_model(self)
        torch.set_num_threads(threads)  # train.py sets 1 before building the manager
        base, venv = self.base, self.venv
        base.venv.step = clock.wrap(base.venv.step, "env")
        base.venv.reset = clock.wrap(base.venv.reset, "env")
        if base.res is not None:
            for name in ("act", "observe", "distance_error"):
                setattr(base.res, name, clock.wrap(getattr(base.res, name), "residual"))
        # on the outer wrapper's class, not the instance: the checkpoints pickle VecNormalize,
        # and a timed closure on the instance would go into the pickle (and cannot)
        outer = type(venv)
        outer.step_wait = clock.wrap(outer.step_wait, "wrappers")
        outer.reset = clock.wrap(outer.reset, "wrappers")
        first = {}
        train = model.train

        def train_marked(*a, **k):
            out = train(*a, **k)
            if not first:  # after the first update: SBX compiles it there
                first.update(t=time.perf_counter(), n=model.num_timesteps)
            return out

        model.train = clock.wrap(train_marked, "updates")
        if self.cfg.algo == "sac":
            model._sample_action = clock.wrap(model._sample_action, "policy")
        else:  # SB3: forward and predict_values; SBX: predict_all
            pol = model.policy
            for name in ("forward", "predict_values", "predict_all"):
                if name in ("forward", "predict_values") and hasattr(pol, "predict_all"):
                    continue
                if hasattr(pol, name):
                    setattr(pol, name, clock.wrap(getattr(pol, name), "policy"))
        learn = model.learn

        def timed_learn(*a, **k):
            rec["setup_s"] = time.perf_counter() - t_start
            t0, c0 = time.perf_counter(), time.process_time()
            n0 = model.num_timesteps
            try:
                return learn(*a, **k)
            finally:
                t1 = time.perf_counter()
                rec["learn_s"] = t1 - t0
                rec["learn_cpu_s"] = time.process_time() - c0
                rec["timesteps"] = model.num_timesteps - n0
                rec["control_steps"] = int(base.env_steps)
                if first:
                    rec["steady_steps_per_s"] = (model.num_timesteps - first["n"]) / max(t1 - first["t"], 1e-9)

        model.learn = timed_learn
        # the checkpoints save the model: its timed methods (instance attributes) stay out
        excluded = model._excluded_save_params
        hooked = ["train", "learn", "_sample_action", "_excluded_save_params"]
        model._excluded_save_params = lambda: [*excluded(), *hooked]
        self._bench = rec
        return model

    EM.create_model = hooked_create_model
    CallbackList.on_step = clock.wrap(CallbackList.on_step, "callbacks")
    cb_mod.EvalVsOTD.evaluate_now = clock.wrap(cb_mod.EvalVsOTD.evaluate_now, "eval")

    def finish(self):  # one evaluation timed, for its cost per step at the recipe's eval_freq
        ev = next((c for c in getattr(self, "_callbacks", []) if isinstance(c, cb_mod.EvalVsOTD)), None)
        if ev is not None:
            t0 = time.perf_counter()
            ev.evaluate_now()
            rec["eval_once_s"] = time.perf_counter() - t0
            rec["eval_freq"] = ev.eval_freq
        return {}

    create_callbacks = EM.create_callbacks

    def keep_callbacks(self):
        self._callbacks = create_callbacks(self)
        return self._callbacks

    EM.create_callbacks = keep_callbacks
    EM.finish = finish
    EM.summary = lambda self, comparison: ""
    with tempfile.TemporaryDirectory() as tmp:
        rc = train_mod.main([*argv, "--out", str(Path(tmp) / "run"), "--no-progress"])
    if rc:
        raise SystemExit(f"train.py {shlex.join(argv)} exited {rc}")
    learn_s = rec["learn_s"]
    excl = dict(clock.excl)
    excl["eval"] = max(excl["eval"] - rec.get("eval_once_s", 0.0), 0.0)  # the one after learn is not in it
    excl["other"] = learn_s - sum(v for k, v in excl.items() if k != "other")
    rec["parts_s"] = excl
    out_json.write_text(json.dumps(rec))


def _mixture_recipe() -> dict:
    """The SAC generalist recipe's yml entry (``agents/hyperparams/sac.yml``, ``otd_gym/EVMixture-v0``)."""
    from agents.run_config import parse_kwargs_string, read_zoo_yaml

    recipe = dict(read_zoo_yaml(ROOT / "agents" / "hyperparams" / "sac.yml")["otd_gym/EVMixture-v0"])
    recipe["policy_kwargs"] = parse_kwargs_string(recipe["policy_kwargs"])
    return recipe


def _toy_sac(backend: str = "sb3"):
    """A SAC model of the generalist's size (two outputs; the recipe's network, batch size, update
    frequency and cars, :func:`_mixture_recipe`) on an env of random observations, its replay
    buffer filled: gradient steps alone."""
    import gymnasium as gym
    import numpy as np
    from stable_baselines3.common.vec_env import DummyVecEnv

    class Toy(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (47,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

        def reset(self, *, seed=None, options=None):
            return self.observation_space.sample(), {}

        def step(self, action):
            return self.observation_space.sample(), 0.0, False, False, {}

    recipe = _mixture_recipe()
    kw = dict(learning_starts=0, seed=0, policy_kwargs={"net_arch": recipe["policy_kwargs"]["net_arch"]},
              **{k: recipe[k] for k in ("batch_size", "train_freq", "gradient_steps")})
    cars = [Toy] * int(recipe["n_envs"])
    if backend == "sbx":
        from sbx import SAC as SBXSAC

        model = SBXSAC("MlpPolicy", DummyVecEnv(cars), **kw)
    else:
        from stable_baselines3 import SAC

        from agents import speedups

        model = SAC("MlpPolicy", DummyVecEnv(cars), device="cpu", **kw)
        speedups.apply(model)
    model.learn(2000)
    return model


#: run in a tree's root by --residual-step: the SAC generalist's env and residual (SB3VecEnv, the
#: recipe's env and residual settings) stepped with seeded random outputs, no learner
RESIDUAL_STEP = """
import hashlib, sys, time
import numpy as np
sys.path.insert(0, ".")
from agents.sb3_vec import SB3VecEnv
env = SB3VecEnv("otd_gym/EVMixture-v0", 4, {"preview": True, "w_sideslip": 3.0}, residual=0.5,
                residual_mode="plan+yaw-grip", distance_gain=0.005)
env.seed(0)
env.reset()
rng, h = np.random.default_rng(0), hashlib.sha256()
N = int(sys.argv[1])
def run(n):
    for _ in range(n):
        env.step_async(rng.uniform(-1, 1, (4, 2)).astype(np.float32))
        o, r, d, i = env.step_wait()
        h.update(o.tobytes()); h.update(np.asarray(r).tobytes()); h.update(env.res.core.v_offset.tobytes())
run(500)
t0 = time.perf_counter()
run(N)
print(f"{1e3 * (time.perf_counter() - t0) / N:.3f} {h.hexdigest()}")
"""


def residual_step(base: Path | None, rounds: int = 3, steps: int = 6000) -> None:
    """``--residual-step``: ms per vector step (4 cars) and the trajectory's digest, per tree."""
    trees = [("here", ROOT)] + ([("base", base.resolve())] if base else [])
    print(f"load before: {uptime()}")
    print(f"SAC generalist env + residual, 4 cars, {steps} vector steps after 500, seeded random outputs")
    for r in range(rounds):
        for name, tree in trees:
            out = subprocess.run([sys.executable, "-c", RESIDUAL_STEP, str(steps)], cwd=tree,
                                 capture_output=True, text=True, check=True).stdout.split()
            print(f"  #{r + 1} {name:4s} {out[0]} ms/step  digest {out[1][:16]}", flush=True)
    print(f"load after: {uptime()}")


def threads_check(rounds: int = 4, steps: int = 50) -> None:
    """SAC gradient steps of the generalist's size (:func:`_toy_sac`) with 1 and 2 torch
    threads, alternating in one process: ms per gradient step."""
    import torch

    model = _toy_sac()
    print(f"load: {uptime()}")
    for _ in range(rounds):
        line = []
        for n in (1, 2):
            torch.set_num_threads(n)
            t0 = time.perf_counter()
            model.train(gradient_steps=steps, batch_size=256)
            line.append(f"{n} thread(s) {1e3 * (time.perf_counter() - t0) / steps:7.2f} ms")
        print("SAC gradient step: " + ", ".join(line), flush=True)


def update_cost(rounds: int = 2, steps: int = 100) -> None:
    """What a SAC gradient step of the generalist's size costs (:func:`_toy_sac`, one torch
    thread) at batch 16 to 1,024: the time at batch 16 is the step's fixed cost (Python, op
    dispatch, the optimizers), what grows with the batch its arithmetic. The recipe calls
    ``train`` with 2 gradient steps each 8 env steps, so it is timed in calls of 2; SBX (SB3's
    JAX port) beside it where installed, its update compiled before the timing."""
    import importlib.util

    import torch

    torch.set_num_threads(1)
    backends = ["sb3"] + (["sbx"] if importlib.util.find_spec("sbx") else [])
    models = {b: _toy_sac(b) for b in backends}
    recipe = _mixture_recipe()
    per_env_step = recipe["gradient_steps"] / (recipe["train_freq"] * recipe["n_envs"])
    print(f"load: {uptime()}")
    if "sbx" not in backends:
        print("sbx not installed: SB3 alone (pip install -c requirements-lock.txt -e \".[sbx]\")")
    costs: dict[str, float] = {}
    for r in range(rounds):
        for b, model in models.items():
            line = []
            for batch in sorted({16, 64, 256, 1024, int(recipe["batch_size"])}):
                model.train(gradient_steps=2, batch_size=batch)  # SBX compiles each batch size once
                t0 = time.perf_counter()
                for _ in range(steps // 2):
                    model.train(gradient_steps=2, batch_size=batch)
                cost = (time.perf_counter() - t0) / steps
                if batch == recipe["batch_size"]:
                    costs[b] = cost
                line.append(f"batch {batch:4d} {1e3 * cost:6.2f} ms")
            print(f"#{r + 1} {b}: SAC gradient step " + ", ".join(line), flush=True)
            print(f"   the SAC generalist recipe's {recipe['gradient_steps']} steps at batch {recipe['batch_size']} "
                  f"per {recipe['train_freq']} steps of {recipe['n_envs']} cars: at most "
                  f"{1.0 / (per_env_step * costs[b]):,.0f} env steps/s with everything but the updates "
                  "taking no time", flush=True)


# --------------------------------------------------------------------------------------------
# the driver
# --------------------------------------------------------------------------------------------
def run_one(tree: Path, argv: list[str], threads: int, timeout: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "rec.json"
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(tree), "--threads", str(threads),
               "--rec", str(out), "--", *argv]
        env = {**os.environ, "PYTHONPATH": str(tree)}
        res = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
        if res.returncode or not out.is_file():
            return {"error": (res.stderr or res.stdout)[-1500:]}
        return json.loads(out.read_text())


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "uptime: n/a"


def row(label: str, rec: dict) -> str:
    if "error" in rec:
        return f"{label:<52} ERROR {rec['error'].strip().splitlines()[-1] if rec['error'].strip() else ''}"
    t = rec["learn_s"]
    sps = rec["timesteps"] / t
    parts = rec["parts_s"]
    share = " ".join(f"{100 * parts[p] / t:5.1f}" for p in PARTS)
    steady = rec.get("steady_steps_per_s")
    ev = ""
    if "eval_once_s" in rec:
        ev = f"{1e6 * rec['eval_once_s'] / rec['eval_freq']:6.1f}"
    ctrl = rec["control_steps"] / t
    cpu = rec["timesteps"] / rec["learn_cpu_s"]
    return (f"{label:<52} {sps:7.0f} {with_eval(rec):7.0f} {cpu:7.0f} {(steady or float('nan')):7.0f} "
            f"{ctrl:7.0f} {t:6.1f} {rec['setup_s']:5.1f}  {share}  {ev}")


def with_eval(rec: dict) -> float:
    """Steps/s of a whole run of the recipe: learn's, plus one evaluation every eval_freq steps."""
    per_step = rec["learn_s"] / rec["timesteps"] + rec.get("eval_once_s", 0.0) / rec.get("eval_freq", 1)
    return 1.0 / per_step


HEADER = (f"{'run':<52} {'steps/s':>7} {'w/ eval':>7} {'cpu':>7} {'steady':>7} {'ctrl/s':>7} {'learn':>6} "
          f"{'setup':>5}  " + " ".join(f"{p[:5]:>5}" for p in PARTS) + "  eval/step [us]")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--timesteps", type=int, default=30000)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--recipes", nargs="+", choices=list(RECIPES), default=list(RECIPES))
    p.add_argument("--base", type=Path, default=None, help="another checkout, run alternately with this one")
    p.add_argument("--variants", action="store_true", help="the practitioner's knobs (measured, not adopted)")
    p.add_argument("--only-variants", action="store_true", help="the knobs alone, without the recipes' rows")
    p.add_argument("--knob", action="append", default=None, metavar="TEXT",
                   help="only the knobs whose label contains TEXT (repeatable); implies --variants")
    p.add_argument("--threads-check", action="store_true", help="SAC gradient steps with 1 and 2 torch threads")
    p.add_argument("--update-cost", action="store_true", help="a SAC gradient step's cost at batch 16 to 1,024")
    p.add_argument("--residual-step", action="store_true",
                   help="the SAC generalist's env + residual step here (and at --base) and its digest")
    p.add_argument("--json", type=Path, default=None, help="write every figure to this file")
    p.add_argument("--reprint", type=Path, default=None, help="print the table of a file written by --json")
    p.add_argument("--timeout", type=int, default=900)
    p.add_argument("--worker", type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument("--threads", type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--rec", type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument("rest", nargs="*", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker is not None:
        _worker(args.worker.resolve(), args.rest, args.threads, args.rec)
        return 0
    if args.threads_check:
        threads_check()
        return 0
    if args.update_cost:
        update_cost()
        return 0
    if args.residual_step:
        residual_step(args.base)
        return 0
    if args.reprint:
        reprint(args.reprint)
        return 0

    plan: list[tuple[str, Path, list[str], int]] = []
    steps = ["--timesteps", str(args.timesteps)]
    if not args.only_variants:
        for name in args.recipes:
            trees = [("base", args.base.resolve())] if args.base else []
            for tag, tree in [*trees, ("here", ROOT)]:
                plan.append((f"{name} [{tag}]", tree, [*RECIPES[name], *steps], 1))
    if args.variants or args.only_variants or args.knob:
        for name in args.recipes:
            knobs = [v for v in VARIANTS if v[1] == name and (not args.knob or any(t in v[0] for t in args.knob))]
            if not knobs:
                continue
            # the recipe as it is, measured beside its knobs in the same repeat (once: a --base
            # run has it already)
            if args.only_variants or not any(x[0] == f"{name} [here]" for x in plan):
                plan.append((f"{name} [here] recipe", ROOT, [*RECIPES[name], *steps], 1))
            for label, _, extra, threads in knobs:
                hp = [x for x in extra if "=" in x]
                more = [x for x in extra if x not in hp]  # train.py flags (--backend sbx)
                # a second --hyperparams extends the first (train.py's flag is action="extend")
                argv = [*RECIPES[name], *more, *(["--hyperparams", *hp] if hp else [])]
                plan.append((f"{name} [here] {label}", ROOT, [*argv, *steps], threads))

    print(f"load before: {uptime()}")
    print(f"timesteps {args.timesteps} per run, {args.repeats} repeats, each row a fresh `python train.py ...` "
          "process; parts in % of learn's wall time (exclusive timing hooks)")
    for label, _tree, a, threads in plan:
        print(f"  {label}: python train.py {shlex.join(a)}" + (f"  (torch threads {threads})" if threads != 1 else ""))
    print(HEADER)
    results = []
    for r in range(args.repeats):
        for label, tree, a, threads in plan:
            rec = run_one(tree, a, threads, args.timeout)
            rec.update(label=label, repeat=r)
            results.append(rec)
            print(row(f"{label} #{r + 1}", rec), flush=True)
    print(f"load after: {uptime()}")
    if args.base:
        ratios(results, args.recipes, args.repeats)
    if args.json:
        args.json.write_text(json.dumps({"uptime": uptime(), "results": results}, indent=1, default=str))
    return 0


def ratios(results: list[dict], recipes: list[str], repeats: int) -> None:
    print("ratio here / base (steps/s over learn's wall time, with the evaluation, over its CPU time; per repeat, "
          "back to back; a knob's row against the recipe at the base):")
    for name in recipes:
        labels = [f"{name} [here]"] + sorted({x["label"] for x in results
                                             if x["label"].startswith(f"{name} [here] ") and
                                             x["label"] != f"{name} [here] recipe"})
        base = [next((x for x in results if x["label"] == f"{name} [base]" and x["repeat"] == r), None)
                for r in range(repeats)]
        for label in labels:
            for r, b in enumerate(base):
                h = next((x for x in results if x["label"] == label and x["repeat"] == r), None)
                if not (b and h and "error" not in b and "error" not in h):
                    continue
                rb, rh = b["timesteps"] / b["learn_s"], h["timesteps"] / h["learn_s"]
                cb, ch = b["timesteps"] / b["learn_cpu_s"], h["timesteps"] / h["learn_cpu_s"]
                eb, eh = with_eval(b), with_eval(h)
                print(f"  {label.replace(' [here]', '')} #{r + 1}: wall {rh:.0f} / {rb:.0f} = x{rh / rb:.2f}; "
                      f"with evaluation {eh:.0f} / {eb:.0f} = x{eh / eb:.2f}; "
                      f"cpu {ch:.0f} / {cb:.0f} = x{ch / cb:.2f}")


def reprint(path: Path) -> None:
    """The table and the ratios of a run saved with --json."""
    data = json.loads(path.read_text())
    results = data["results"]
    print(f"load at the end: {data.get('uptime', '?')}")
    print(HEADER)
    for rec in results:
        print(row(f"{rec['label']} #{rec['repeat'] + 1}", rec))
    labels = {x["label"] for x in results}
    recipes = [n for n in RECIPES if f"{n} [base]" in labels]
    if recipes:
        ratios(results, recipes, 1 + max(x["repeat"] for x in results))


if __name__ == "__main__":
    raise SystemExit(main())
