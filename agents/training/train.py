"""Train PPO or SAC (stable-baselines3, CPU) on an otd_gym env and compare with OTD.

    python train.py [--algo {ppo,sac}] [--env ID] [--env-kwargs k=v ...] [--timesteps N]
                    [--seed S] [--n-envs K] [--out DIR] [--resume | --replace]
                    [--residual SCALE] [--residual-mode MODE] [--residual-without PART ...]
                    [--hyperparams k=v ...]
                    [--eval-env-kwargs k=v ...] [--conf-file YML] [--backend {sb3,sbx}] [--no-progress]

With no arguments: the committed lane-change recipe (PPO on ``otd_gym/EVLaneChange-v0``,
1.5 M steps, about 5 minutes on two cores), then the policy against ``otd`` and ``even``.

Hyperparameters come from ``agents/hyperparams/{algo}.yml`` keyed by env id, in RL Zoo's
format (``python -m rl_zoo3.train --conf-file`` reads the same file); ``--hyperparams k=v``
overrides a key of the entry, a keyword of the algorithm or a project key (values read as
YAML). Training runs on the native vector env (:class:`agents.sb3_vec.SB3VecEnv`) with the
recipe's residual, action repeat and shaping (RL Zoo applies the same as single-env
wrappers, :mod:`agents.wrappers`). The run directory's files are listed in
:mod:`agents.run_config`; ``--resume`` continues a killed run from its newest checkpoint
(saved every ``checkpoint_freq`` steps and every ``checkpoint_minutes`` of wall clock) and
leaves a finished one alone; a used directory is refused unless ``--replace`` clears it.
The job ends with one table (policy, otd, even), a verdict against OTD on each metric and
one last line (better than OTD on the task's metrics or not, and why), the run directory and
the command that evaluates it. Out-of-range flags, a step count below the smallest run that
learns (:func:`check_timesteps`) and a key given twice are one-line errors.
"""

from __future__ import annotations

import argparse
import inspect
import shlex
import sys
from pathlib import Path
from typing import Any

from agents.run_config import BACKENDS, RESIDUAL_MODES, RESIDUAL_PARTS
from otd_gym.__main__ import OneLineParser  # the command lines' one parser: errors in one line

ROOT = Path(__file__).resolve().parents[2]  # the checkout: default run directories go to ROOT/runs
HYPER = Path(__file__).resolve().parents[1] / "hyperparams"  # package data of agents
ALGOS = ("ppo", "sac")


def _yaml_value(text: str) -> Any:
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def parse_overrides(items: list[str] | None, what: str) -> dict[str, Any]:
    """``["k=v", ...]`` as a dict (values read as YAML); a key given twice is an error."""
    out: dict[str, Any] = {}
    given: dict[str, str] = {}
    for item in items or []:
        if "=" not in item:
            raise ValueError(f"{what}: item {item!r} is not of the form k=v")
        k, v = item.split("=", 1)
        k = k.strip()
        if k in given:
            raise ValueError(f"{what}: {k} given twice ({given[k]}, {item}); allowed: each key once")
        given[k] = item
        out[k] = _yaml_value(v)
    return out


SEED_MAX = 2**32 - 1  # numpy's legacy seeding (stable-baselines3's set_random_seed) takes [0, 2**32 - 1]


def _int_in(lo: int, hi: int | None = None) -> Any:
    """An argparse type: an integer in [lo, hi] (hi None: no upper bound)."""
    allowed = f"an integer in [{lo}, {hi}]" if hi is not None else f"an integer >= {lo}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer; allowed: {allowed}") from None
        if value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"{value} is out of range; allowed: {allowed}")
        return value

    return parse


def _residual_scale(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number; allowed: a number in [0, 2]") from None
    if not 0.0 <= value <= 2.0:  # NaN fails too
        raise argparse.ArgumentTypeError(f"{text} is out of range; allowed: a number in [0, 2]")
    return value


def _default(algo: str, name: str) -> Any:
    """The default of a keyword of the stable-baselines3 algorithm's constructor."""
    import stable_baselines3 as sb3

    return inspect.signature(getattr(sb3, algo.upper()).__init__).parameters[name].default


def collection_size(cfg: Any) -> tuple[int | None, str]:
    """The steps the algorithm adds between two checks of ``total_timesteps`` (a run's step
    count is always a multiple of it) and why; ``None`` where it counts episodes.

    PPO collects whole rollouts of ``n_steps`` per env; SAC collects ``train_freq`` steps
    per env between updates. Each env step is ``n_envs`` timesteps."""
    hp = cfg.hyperparams
    if cfg.algo == "ppo":
        n = int(hp.get("n_steps", _default("ppo", "n_steps")))
        return n * cfg.n_envs, f"PPO trains whole rollouts of n_steps x n_envs = {n} x {cfg.n_envs} steps"
    tf = hp.get("train_freq", _default(cfg.algo, "train_freq"))
    freq, unit = (tf if isinstance(tf, (list, tuple)) else (tf, "step"))
    if unit != "step":
        return None, f"{cfg.algo.upper()} collects train_freq = {freq} episodes between updates"
    return int(freq) * cfg.n_envs, (f"{cfg.algo.upper()} collects train_freq x n_envs = {int(freq)} x "
                                    f"{cfg.n_envs} steps between updates")


def check_timesteps(cfg: Any, flag: str) -> None:
    """The asked step count (``flag``: where it came from) trains at all: at least one
    :func:`collection_size` (PPO learns from whole rollouts) and for SAC past
    ``learning_starts`` (it updates nothing before); else a ValueError giving the reason and
    the smallest allowed value. A count between two multiples is trained up to the next one
    (said before training, :meth:`ExperimentManager.learn`, and in the summary)."""
    t = cfg.target_timesteps
    size, why = collection_size(cfg)
    if size is None:
        return
    lo, extra = size, ""
    if cfg.algo == "sac":
        starts = int(cfg.hyperparams.get("learning_starts", _default("sac", "learning_starts")))
        lo = (starts // size + 1) * size  # the first multiple past learning_starts
        extra = f"; it updates only past learning_starts = {starts} steps"
    if t < lo:
        raise ValueError(f"{flag} {t}: below the smallest run that learns, {lo} steps ({why}{extra}); "
                         f"allowed: an integer >= {lo} (a multiple of {size} trains exactly that many)")


def load_recipe(conf_file: Path, env_id: str) -> dict[str, Any]:
    import yaml

    table = yaml.safe_load(conf_file.read_text())
    if not isinstance(table, dict) or env_id not in table:
        raise ValueError(f"{conf_file} has no entry for {env_id!r}; allowed: {sorted(table or {})}")
    return dict(table[env_id])


def check_env_kwargs(env_id: str, kwargs: dict[str, Any], what: str) -> None:
    """Every keyword is one the env's constructor takes (else a ValueError listing them)."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    spec = gym.spec(env_id)
    fn = spec.entry_point if callable(spec.entry_point) else load_env_creator(spec.entry_point)
    params = inspect.signature(fn).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    allowed = [n for n, p in params.items() if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
               and n != "render_mode"]
    bad = sorted(set(kwargs) - set(allowed))
    if bad:
        raise ValueError(f"{what}: {env_id} has no keyword {', '.join(map(repr, bad))}; allowed: {', '.join(allowed)}")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="train.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--algo", choices=ALGOS, default="ppo")
    p.add_argument("--env", default="otd_gym/EVLaneChange-v0")
    p.add_argument("--env-kwargs", nargs="+", action="extend", default=None, metavar="K=V")
    p.add_argument("--eval-env-kwargs", nargs="*", default=None, metavar="K=V")
    p.add_argument("--timesteps", type=_int_in(1), default=None,
                   help="training steps, at least one collection (PPO: n_steps x n_envs; SAC: past "
                        "learning_starts); a count that is no multiple of it is trained up to the next one "
                        "(default: the yml's n_timesteps)")
    p.add_argument("--seed", type=_int_in(0, SEED_MAX), default=0, help=f"an integer in [0, {SEED_MAX}] (default 0)")
    p.add_argument("--n-envs", type=_int_in(1), default=None, help="parallel envs, >= 1 (default: the yml's n_envs)")
    p.add_argument("--out", default=None, help="run directory (default runs/<env>/<algo>-seed<seed>)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="continue the run in --out (a finished one is left alone)")
    g.add_argument("--replace", dest="replace", action="store_true",
                   help="clear a used run directory first")
    p.add_argument("--residual", type=_residual_scale, default=None,
                   help="residual scale on top of OTD, in [0, 2] (0: raw torques; see agents/residual.py)")
    p.add_argument("--residual-mode", choices=RESIDUAL_MODES, default=None,
                   help="what the residual corrects (see agents/residual.py)")
    p.add_argument("--residual-without", nargs="+", default=None, metavar="PART",
                   help="train the residual without these hand-made parts (the ablation; agents.residual.PARTS: "
                        f"{', '.join(RESIDUAL_PARTS)})")
    p.add_argument("--hyperparams", nargs="+", action="extend", default=None, metavar="K=V")
    p.add_argument("--conf-file", type=Path, default=None,
                   help="hyperparameter file (default agents/hyperparams/ALGO.yml)")
    p.add_argument("--backend", choices=BACKENDS, default="sb3",
                   help="the learner: stable-baselines3 (default) or SBX, its JAX port (optional extra [sbx]; "
                        "other numerics and initialisation; its model.zip is the stable-baselines3 model of the "
                        "same networks, agents.sbx_export)")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    for stream in (sys.stdout, sys.stderr):  # a log read while the run goes on is up to date
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(line_buffering=True)
    p = build_parser()
    args = p.parse_args(argv)

    def fail(msg: str) -> int:
        p.exit(2, f"train.py: error: {msg}\n")
        return 2

    import gymnasium as gym

    import otd_gym  # noqa: F401  (registers the ids)
    from agents.run_config import RecipeError, RunConfig, RunFilesError
    from agents.training.exp_manager import ExperimentManager, RunDirError

    if args.env not in gym.registry:
        return fail(f"--env {args.env!r} is not registered; allowed: "
                    f"{', '.join(sorted(k for k in gym.registry if k.startswith('otd_gym/')))}")
    command = "python " + shlex.join(["train.py", *(sys.argv[1:] if argv is None else argv)])
    try:
        recipe = load_recipe(args.conf_file or HYPER / f"{args.algo}.yml", args.env)
        overrides = parse_overrides(args.hyperparams, "--hyperparams")
        for flag, key in (("--timesteps", "n_timesteps"), ("--n-envs", "n_envs"), ("--residual", "residual"),
                          ("--residual-mode", "residual_mode"), ("--residual-without", "residual_without")):
            if getattr(args, flag[2:].replace("-", "_")) is not None and key in overrides:
                raise ValueError(f"{flag} and --hyperparams {key}= both given; allowed: one of them")
        if args.residual_without is not None:
            overrides["residual_without"] = list(args.residual_without)
        cfg = RunConfig.from_recipe(
            args.algo, args.env, recipe, seed=args.seed,
            overrides=overrides,
            env_kwargs=parse_overrides(args.env_kwargs, "--env-kwargs"),
            eval_env_kwargs=parse_overrides(args.eval_env_kwargs, "--eval-env-kwargs"),
            timesteps=args.timesteps, n_envs=args.n_envs, residual=args.residual,
            residual_mode=args.residual_mode, command=command)
        if args.backend != "sb3":
            import dataclasses

            from agents.run_config import algorithm_class

            algorithm_class(cfg.algo, args.backend)  # installed, or a one-line error
            cfg = dataclasses.replace(cfg, backend=args.backend)
        check_env_kwargs(cfg.env, cfg.env_kwargs, "--env-kwargs / the yml's env_kwargs")
        check_env_kwargs(cfg.env, cfg.eval_env_kwargs, "--eval-env-kwargs")
        asked = "--timesteps" if args.timesteps is not None else (
            "--hyperparams n_timesteps" if "n_timesteps" in overrides else "the yml's n_timesteps")
        check_timesteps(cfg, asked)
    except (RecipeError, ValueError) as exc:
        return fail(str(exc))
    out = Path(args.out or ROOT / "runs" / args.env.split("/")[-1] / f"{args.algo}-seed{args.seed}")

    import torch

    torch.set_num_threads(1)
    em = ExperimentManager(cfg, out, resume=args.resume, replace=args.replace, progress=not args.no_progress)
    try:
        if not em.prepare():
            return 0
        em.create_env()
        em.create_model()
    except (RunDirError, RunFilesError, RecipeError) as exc:
        return fail(str(exc))
    except (TypeError, ValueError) as exc:  # a keyword the env or the algorithm refuses
        return fail(f"{type(exc).__name__}: {exc}")
    try:
        em.learn()
    except KeyboardInterrupt:
        return 130  # the checkpoint is saved and the run recorded (ExperimentManager.learn)
    comparison = em.finish()
    print(em.summary(comparison))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
