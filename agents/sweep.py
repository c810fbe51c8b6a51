"""Seeds and hyperparameter sweeps of ``train.py`` on Ray Tune, with Optuna as the search.

    python -m agents.sweep --config agents/sweeps/lane_change_seeds.yml
                           [--address ADDR] [--num-cpus N] [--resume] [--max-concurrent N] [--out DIR]

The configuration (``agents/sweeps/<name>.yml``)::

    algo: ppo                          # ppo or sac
    env: otd_gym/EVLaneChange-v0       # a registered id with a recipe in agents/hyperparams/<algo>.yml
    env_kwargs: {}                     # on top of the recipe's (train.py --env-kwargs)
    timesteps: 1500000                 # train.py --timesteps (omitted: the recipe's n_timesteps)
    seeds: [0, 1, 2]
    hyperparams: {}                    # fixed overrides (train.py --hyperparams)
    search:                            # optional: Optuna samples these
      learning_rate: {loguniform: [1.0e-4, 1.0e-3]}
      ent_coef: {choice: [0.0, 0.001, 0.01]}
    num_samples: 1                     # configurations Optuna samples (each run for every seed)
    metric: yaw_rate_rmse              # a key of eval.json's "mean" (otd_gym.metrics.METRIC_KEYS)
    mode: min                          # min or max
    cpus_per_trial: 1                  # optional: the CPUs Tune reserves for one trial
    name: lane_change_seeds            # optional: the sweep's folder name (default: the file's stem)

Distributions (Tune's names; Optuna samples them through ``OptunaSearch``):
``uniform: [lo, hi]``, ``loguniform: [lo, hi]`` (``lo > 0``), ``quniform: [lo, hi, q]``,
``randint: [lo, hi]`` (integers, ``hi`` excluded, as ``tune.randint``) and
``choice: [a, b, ...]`` (numbers, strings or booleans; a network shape is a string such as
``"dict(net_arch=[64, 64])"``, as in the RL Zoo files). Write floats with a dot (``1.0e-4``):
YAML reads ``1e-4`` as text, and the error says so.

Trials. Each trial is exactly one ``train.py`` run (a subprocess)::

    python train.py --algo A --env ID --seed S [--timesteps N] [--env-kwargs ...] [--hyperparams ...]
                    --out DIR/<sweep>/<trial>/ --no-progress [--resume]

with its output in ``DIR/<sweep>/<trial>/train.log`` (appended; a line before each attempt
names its command, one after it the exit status, wall time, CPU-seconds and peak RSS).
A trial directory is an ordinary run directory, so ``python -m otd_gym evaluate --agent
DIR/<sweep>/<trial>/model.zip`` and ``python -m agents.report`` read it unchanged (a sweep
named after the env's folder, ``name: EVLaneChange-v0``, makes ``DIR`` a ``--trained``
folder for the report, as the committed seed sweeps are named). The sweep's own records
stay out of it (a fresh run directory must be empty for train.py):
``DIR/<sweep>/.trials/<trial>.json`` (id, seed, parameters), ``<trial>.lock``, and the log
of a first attempt until train.py has written the run's ``config.json``, when the log moves
to ``train.log`` (the open file follows; a run that failed earlier leaves it there).
Without ``search`` the trials are the seeds (a grid; ids ``ppo-seed0``, ``ppo-seed1``, ...). With
``search``, Optuna (``OptunaSearch``, TPE, sampler seed 0) samples ``num_samples``
configurations and each is trained once per seed (ids ``cfg0-seed0``, ``cfg0-seed1``, ...):
the seed is not a search dimension. Tune's ``Repeater`` does this: it asks Optuna for one
configuration, repeats it once per seed and tells Optuna the mean of the metric over the
seeds, so Optuna ranks configurations, not lucky seeds. The RL Zoo's ``--optimize`` scores a
trial on one seed; the repeat over seeds is the change from that. ``--max-concurrent N``
wraps the search in Tune's ``ConcurrencyLimiter`` (``TuneConfig.max_concurrent_trials``
for the grid); the trials run as Ray's CPUs allow otherwise.

The metric reported to Tune is the value in the trial's ``eval.json`` ``"mean"``, with
``otd``'s from its ``comparison.json`` beside it. When the sweep ends it writes
``DIR/<sweep>/results.md`` and ``results.json``: configurations ranked by the mean of the
metric over the seeds (± the 95 % interval, Student t), every trial ranked beside ``otd``
on the same env and seed, and the training cost (``train_minutes`` of each ``config.json``).

Resuming. ``--resume`` continues a sweep whose driver was stopped or killed: Tune's own
experiment state (``DIR/<sweep>/ray/``) is restored with ``Tuner.restore`` when
``Tuner.can_restore`` says it can (the search state and the sampled configurations with
it); otherwise the sweep starts its Tune experiment again. Either way is safe because the
trial itself is idempotent: a run directory whose ``config.json`` says ``"status": "done"``
and that holds ``eval.json`` and ``comparison.json`` is reported, not retrained; one that
was started is continued with ``train.py --resume`` (from its last checkpoint); a trial
whose record (``.trials/<trial>.json``) names other parameters is refused, not overwritten. ``train.py`` dies
with the Ray worker that started it (Linux ``PR_SET_PDEATHSIG``), is interrupted (SIGINT)
when the trial sees that the driver on its machine has died, and holds the trial's lock
(``flock``) while it runs, so a resumed sweep never has two writers in one directory.
Without ``--resume`` an existing sweep folder is an error, and ``--resume`` refuses a
configuration other than the one the sweep started with (``DIR/<sweep>/sweep.json``). A
restored experiment keeps the ``--max-concurrent`` it started with (Tune restores its search
wrappers); ``--address`` and ``--num-cpus`` may change.

Ray. Without ``--address`` the sweep starts Ray on this machine (``ray.init`` with the
cores it has, or ``--num-cpus``); ``--address auto`` joins the cluster started here with
``ray start``, ``--address ray://HOST:10001`` one elsewhere through Ray Client. Every node
needs this package installed (``pip install -e ".[train,sweep]"``) and ``DIR`` on a file
system that every node and the driver see under the same path.

Exit status: 0 when every trial finished, 1 when a trial failed or is unfinished (the
results are written all the same, the missing trials named), 2 for a bad configuration or
command line (nothing started).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import fcntl
import json
import math
import os
import re
import resource
import shlex
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import yaml

from otd_gym.metrics import METRIC_KEYS

ROOT = Path(__file__).resolve().parents[1]
TRAIN_PY = ROOT / "train.py"
HYPER = ROOT / "agents" / "hyperparams"
DEFAULT_OUT = ROOT / "runs" / "sweeps"
ALGOS = ("ppo", "sac")
MODES = ("min", "max")
REQUIRED_KEYS = ("algo", "env", "seeds", "metric", "mode")
OPTIONAL_KEYS = ("name", "env_kwargs", "timesteps", "hyperparams", "search", "num_samples", "cpus_per_trial")
CONFIG_KEYS = REQUIRED_KEYS + OPTIONAL_KEYS
# distribution -> number of arguments (None: a non-empty list of any length)
DISTRIBUTIONS: dict[str, int | None] = {"uniform": 2, "loguniform": 2, "quniform": 3, "randint": 2, "choice": None}
# keys train.py takes from its own options, not from --hyperparams
RESERVED_HYPERPARAMS = {"env_kwargs": "env_kwargs", "n_timesteps": "timesteps", "seed": "seeds"}
CFG_INDEX = "__cfg__"  # the configuration's number, set by SeedRepeater
TRIAL_INDEX = "__trial_index__"  # the repeat's number (ray.tune.search.repeater.TRIAL_INDEX): the seed's index
BOOK = ".trials"  # DIR/<sweep>/.trials/<trial>.json, .lock and (until train.py made the run dir) .log


class SweepConfigError(ValueError):
    """A bad sweep configuration: the message names the key, the value and what is allowed."""


# -- configuration -------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepConfig:
    """One sweep, validated (see the module docstring for the keys)."""

    name: str
    algo: str
    env: str
    seeds: tuple[int, ...]
    metric: str
    mode: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    timesteps: int | None = None
    hyperparams: dict[str, Any] = field(default_factory=dict)
    search: dict[str, dict[str, list[Any]]] = field(default_factory=dict)
    num_samples: int = 1
    cpus_per_trial: float = 1.0

    @property
    def n_trials(self) -> int:
        return self.num_samples * len(self.seeds) if self.search else len(self.seeds)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["seeds"] = list(self.seeds)
        return d


def _fail(msg: str) -> NoReturn:
    raise SweepConfigError(msg)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number_hint(v: Any) -> str:
    if isinstance(v, str):
        try:
            float(v)
        except ValueError:
            return ""
        return f" (YAML reads {v} as text; write it with a dot, e.g. 1.0e-4)"
    return ""


def yaml_arg(value: Any, what: str) -> str:
    """``value`` as the text after ``k=`` on train.py's command line, which reads it back
    with ``yaml.safe_load``; raises :class:`SweepConfigError` when it would not come back equal."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30).strip()
    if text.endswith("\n..."):
        text = text[: -len("\n...")].strip()
    back = yaml.safe_load(text)
    same = back == value or (isinstance(value, float) and math.isnan(value) and isinstance(back, float)
                             and math.isnan(back))
    if not same or "\n" in text:
        _fail(f"{what}: {value!r} cannot be passed to train.py as one YAML value; allowed: numbers, "
              "strings, booleans and flat lists/mappings of them")
    return text


def _mapping(raw: Mapping[str, Any], key: str) -> dict[str, Any]:
    v = raw.get(key)
    if v is None:
        return {}
    if not isinstance(v, Mapping) or not all(isinstance(k, str) for k in v):
        _fail(f"{key}: {v!r} is not a mapping of names to values; allowed: a YAML mapping such as {{k: v}}")
    return dict(v)


def _check_distribution(name: str, spec: Any) -> dict[str, list[Any]]:
    where = f"search.{name}"
    if not isinstance(spec, Mapping) or len(spec) != 1:
        _fail(f"{where}: {spec!r} is not one distribution; allowed: a mapping with one of "
              f"{', '.join(DISTRIBUTIONS)}, e.g. {{loguniform: [1.0e-4, 1.0e-3]}}")
    (dist, args), = spec.items()
    if dist not in DISTRIBUTIONS:
        _fail(f"{where}: unknown distribution {dist!r}; allowed: {', '.join(DISTRIBUTIONS)}")
    if not isinstance(args, list) or not args:
        _fail(f"{where}: {dist} takes a list, got {args!r}")
    n = DISTRIBUTIONS[dist]
    if dist == "choice":
        for v in args:
            if not (v is None or isinstance(v, (bool, int, float, str))):
                _fail(f"{where}: choice value {v!r} is not a number, string or boolean (Optuna's categorical "
                      "values); allowed: scalars, e.g. \"dict(net_arch=[64, 64])\" for a network")
        if len(set(map(repr, args))) != len(args):
            _fail(f"{where}: choice {args!r} repeats a value; allowed: distinct values")
        return {dist: list(args)}
    if len(args) != n:
        _fail(f"{where}: {dist} takes {n} numbers ({'[lo, hi, q]' if n == 3 else '[lo, hi]'}), got {args!r}")
    for v in args:
        if not _is_number(v):
            _fail(f"{where}: {dist} bound {v!r} is not a number{_number_hint(v)}; allowed: numbers")
    lo, hi = args[0], args[1]
    if not lo < hi:
        _fail(f"{where}: {dist} bounds {args[:2]!r} need lo < hi")
    if dist == "loguniform" and lo <= 0:
        _fail(f"{where}: loguniform lower bound {lo!r} must be > 0")
    if dist == "randint" and not all(isinstance(v, int) for v in args):
        _fail(f"{where}: randint bounds {args!r} must be integers (hi excluded)")
    if dist == "quniform" and not args[2] > 0:
        _fail(f"{where}: quniform step q = {args[2]!r} must be > 0")
    return {dist: list(args)}


def _registered_envs() -> list[str]:
    import gymnasium as gym

    import otd_gym  # noqa: F401  (registers the env ids)

    return sorted(gym.registry)


def validate(raw: Any, name: str) -> SweepConfig:
    """The :class:`SweepConfig` of a parsed YAML document; :class:`SweepConfigError` otherwise."""
    if not isinstance(raw, Mapping):
        _fail(f"the configuration is {type(raw).__name__} {raw!r}; allowed: a YAML mapping with keys "
              f"{', '.join(CONFIG_KEYS)}")
    unknown = [k for k in raw if k not in CONFIG_KEYS]
    if unknown:
        _fail(f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))} "
              f"(value {raw[unknown[0]]!r}); allowed: {', '.join(CONFIG_KEYS)}")
    missing = [k for k in REQUIRED_KEYS if k not in raw]
    if missing:
        _fail(f"missing key{'s' if len(missing) > 1 else ''} {', '.join(map(repr, missing))}; required: "
              f"{', '.join(REQUIRED_KEYS)}")
    name = raw.get("name", name)
    if not isinstance(name, str) or not name or any(c in name for c in "/\\ ") or name.startswith("."):
        _fail(f"name: {name!r} is not a folder name; allowed: letters, digits, '_', '-', '.' (no '/', no spaces)")
    algo = raw["algo"]
    if algo not in ALGOS:
        _fail(f"algo: {algo!r}; allowed: {', '.join(ALGOS)}")
    env = raw["env"]
    envs = _registered_envs()
    if not isinstance(env, str) or env not in envs:
        _fail(f"env: {env!r} is not registered; allowed: {', '.join(e for e in envs if e.startswith('otd_gym/'))}")
    recipes = yaml.safe_load((HYPER / f"{algo}.yml").read_text()) or {}
    if env not in recipes:
        _fail(f"env: {env!r} has no {algo} recipe in {HYPER / f'{algo}.yml'}; allowed: {', '.join(sorted(recipes))}")
    metric = raw["metric"]
    if metric not in METRIC_KEYS:
        _fail(f"metric: {metric!r} is not a key of the evaluate schema's mean; allowed: {', '.join(METRIC_KEYS)}")
    mode = raw["mode"]
    if mode not in MODES:
        _fail(f"mode: {mode!r}; allowed: {', '.join(MODES)}")
    seeds = raw["seeds"]
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        _fail(f"seeds: {seeds!r}; allowed: a non-empty list of integers >= 0, e.g. [0, 1, 2]")
    if len(set(seeds)) != len(seeds):
        _fail(f"seeds: {seeds!r} repeats a seed; allowed: distinct seeds")
    timesteps = raw.get("timesteps")
    if timesteps is not None and (not isinstance(timesteps, int) or isinstance(timesteps, bool) or timesteps < 1):
        _fail(f"timesteps: {timesteps!r}; allowed: an integer >= 1 (or leave it out: the recipe's n_timesteps)")
    env_kwargs = _mapping(raw, "env_kwargs")
    hyperparams = _mapping(raw, "hyperparams")
    search_raw = _mapping(raw, "search")
    for where, table in (("hyperparams", hyperparams), ("search", search_raw)):
        for k in table:
            if k in RESERVED_HYPERPARAMS:
                _fail(f"{where}.{k}: {table[k]!r} is set by the sweep's own key; allowed: put it in "
                      f"{RESERVED_HYPERPARAMS[k]!r}")
    for k, v in env_kwargs.items():
        yaml_arg(v, f"env_kwargs.{k}")
    for k, v in hyperparams.items():
        yaml_arg(v, f"hyperparams.{k}")
    both = sorted(set(hyperparams) & set(search_raw))
    if both:
        _fail(f"search.{both[0]}: also fixed in hyperparams ({hyperparams[both[0]]!r}); allowed: one of the two")
    search = {k: _check_distribution(k, v) for k, v in search_raw.items()}
    num_samples = raw.get("num_samples", 1)
    if not isinstance(num_samples, int) or isinstance(num_samples, bool) or num_samples < 1:
        _fail(f"num_samples: {num_samples!r}; allowed: an integer >= 1")
    if num_samples != 1 and not search:
        _fail(f"num_samples: {num_samples!r} without a search block; allowed: 1 (without search the trials "
              "are the seeds)")
    cpus = raw.get("cpus_per_trial", 1)
    if not _is_number(cpus) or not cpus > 0:
        _fail(f"cpus_per_trial: {cpus!r}; allowed: a number > 0")
    return SweepConfig(name=name, algo=algo, env=env, seeds=tuple(seeds), metric=metric, mode=mode,
                       env_kwargs=env_kwargs, timesteps=timesteps, hyperparams=hyperparams, search=search,
                       num_samples=num_samples, cpus_per_trial=float(cpus))


def load_config(path: str | Path) -> SweepConfig:
    """Read and validate a sweep file (the sweep's name defaults to the file's stem)."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except OSError as exc:
        _fail(f"--config {str(path)!r}: {exc.strerror or exc}")
    except yaml.YAMLError as exc:
        _fail(f"--config {str(path)!r} is not valid YAML: {str(exc).splitlines()[0]}")
    return validate(raw, path.stem)


# -- one trial -----------------------------------------------------------------------------
def trial_id(algo: str, seed: int, cfg: int | None) -> str:
    """``<algo>-seed<S>`` in a grid over seeds (``ppo-seed0``, the name of the committed runs
    in ``agents/trained``), ``cfg<K>-seed<S>`` for Optuna's configuration K: ``agents.report``
    groups ``<label>-seed<S>`` folders by label."""
    return f"{algo}-seed{seed}" if cfg is None else f"cfg{cfg}-seed{seed}"


def trial_of(config: Mapping[str, Any], seeds: Sequence[int], algo: str
             ) -> tuple[str, int, int | None, dict[str, Any]]:
    """(trial id, seed, configuration number, sampled parameters) of a Tune trial config."""
    if CFG_INDEX in config:
        cfg = int(config[CFG_INDEX])
        seed = int(seeds[int(config[TRIAL_INDEX])])
        params = {k: v for k, v in config.items() if k not in (CFG_INDEX, TRIAL_INDEX)}
    else:
        cfg, seed, params = None, int(config["seed"]), {}
    return trial_id(algo, seed, cfg), seed, cfg, params


def train_command(sweep: Mapping[str, Any], seed: int, params: Mapping[str, Any], out: Path,
                  resume: bool) -> list[str]:
    """The train.py command line of one trial."""
    cmd = [sys.executable, str(TRAIN_PY), "--algo", sweep["algo"], "--env", sweep["env"], "--seed", str(seed)]
    if sweep["timesteps"] is not None:
        cmd += ["--timesteps", str(sweep["timesteps"])]
    if sweep["env_kwargs"]:
        cmd += ["--env-kwargs", *(f"{k}={yaml_arg(v, f'env_kwargs.{k}')}" for k, v in sweep["env_kwargs"].items())]
    hp = {**sweep["hyperparams"], **params}
    if hp:
        cmd += ["--hyperparams", *(f"{k}={yaml_arg(v, f'hyperparams.{k}')}" for k, v in hp.items())]
    cmd += ["--out", str(out), "--no-progress"]
    if resume:
        cmd.append("--resume")
    return cmd


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def finished(run_dir: Path) -> bool:
    """A run train.py finished: config.json says done, eval.json and comparison.json are there."""
    cfg = _read_json(run_dir / "config.json")
    return (isinstance(cfg, dict) and cfg.get("status") == "done"
            and isinstance(_read_json(run_dir / "eval.json"), dict)
            and isinstance(_read_json(run_dir / "comparison.json"), dict))


@contextlib.contextmanager
def _trial_lock(path: Path) -> Iterator[int]:
    """An exclusive ``flock`` on the trial's lock file, its descriptor handed to train.py too, so
    the trial stays locked while any process of an earlier attempt still runs."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            print(f"agents.sweep: {path} is held: waiting for an earlier train.py of this trial to exit",
                  file=sys.stderr, flush=True)
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield fd
    finally:
        os.close(fd)


# run in the child before train.py: die with the parent (the Ray worker), take SIGINT, then become train.py
_LAUNCH = (
    "import ctypes, os, signal, sys\n"
    "try:\n"
    "    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG\n"
    "except (AttributeError, OSError):\n"
    "    pass\n"
    "for sig in (signal.SIGINT, signal.SIGTERM):  # a Ray worker ignores them; train.py must not\n"
    "    signal.signal(sig, signal.SIG_DFL)\n"
    "signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})  # and block them\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit('the sweep worker that started this trial is gone')\n"
    "os.execv(sys.executable, [sys.executable, *sys.argv[2:]])\n"
)


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _tail(path: Path, n: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return ""


def trial_result(run_dir: Path, metric: str) -> dict[str, Any]:
    """What a finished run reports: the metric of eval.json's mean, otd's and even's from
    comparison.json, the training cost from config.json."""
    cfg = _read_json(run_dir / "config.json")
    ev = _read_json(run_dir / "eval.json")
    comp = _read_json(run_dir / "comparison.json")

    def num(v: Any) -> float:
        return float("nan") if v is None else float(v)

    value = num(ev["mean"].get(metric))
    otd = num(comp.get("otd", {}).get(metric))
    return {
        metric: value,
        "otd": otd,
        "even": num(comp.get("even", {}).get(metric)),
        "vs_otd_pct": 100.0 * (value - otd) / abs(otd) if otd != 0.0 and math.isfinite(otd) else float("nan"),
        "train_minutes": float(cfg.get("train_minutes", float("nan"))),
        "timesteps": int(cfg.get("timesteps", 0)),
        **throughput(cfg),
    }


def throughput(cfg: dict[str, Any]) -> dict[str, float]:
    """The run's training throughput from its ``config.json`` history: env steps per second
    of wall time and the share of wall time in the env, weighted by each invocation's
    minutes (NaN where no invocation recorded them)."""
    rows = [h for h in cfg.get("history", []) if isinstance(h, dict) and "env_steps_per_s" in h
            and float(h.get("minutes", 0) or 0) > 0]
    if not rows:
        return {"env_steps_per_s": float("nan"), "env_time_share": float("nan")}
    w = [float(h["minutes"]) for h in rows]
    return {k: sum(wi * float(h[k]) for wi, h in zip(w, rows)) / sum(w) for k in ("env_steps_per_s", "env_time_share")}


def _book(root: Path) -> Path:
    """The sweep's own records of its trials, beside the run directories (train.py wants a
    fresh run directory empty)."""
    return root / BOOK


def _move_log(staging: Path, run_dir: Path) -> Path:
    """Put the first attempt's log into the run directory once train.py has made it a run
    directory (config.json there); the open descriptors follow the file."""
    target = run_dir / "train.log"
    if staging.exists() and (run_dir / "config.json").exists() and not target.exists():
        os.rename(staging, target)
        return target
    return staging if staging.exists() else target


def _process_start(pid: int) -> str | None:
    """The start time of process ``pid`` (clock ticks since boot, /proc/<pid>/stat field 22)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _driver_identity() -> dict[str, Any]:
    return {"host": socket.gethostname(), "pid": os.getpid(), "start": _process_start(os.getpid())}


def _driver_gone(driver: Mapping[str, Any] | None) -> bool:
    """Whether the driver that started this trial has died (known only on the driver's machine)."""
    if not driver or driver.get("start") is None or driver.get("host") != socket.gethostname():
        return False
    return _process_start(int(driver["pid"])) != driver["start"]


def run_trial(config: dict[str, Any], sweep: dict[str, Any]) -> None:
    """Tune's function trainable: one train.py run, idempotent (see the module docstring)."""
    from ray import tune

    tid, seed, cfg, params = trial_of(config, sweep["seeds"], sweep["algo"])
    root = Path(sweep["root"])
    run_dir, book = root / tid, _book(root)
    book.mkdir(parents=True, exist_ok=True)
    with _trial_lock(book / f"{tid}.lock") as lock_fd:
        record = {"trial": tid, "seed": seed, "cfg": cfg, "params": params}
        old = _read_json(book / f"{tid}.json")
        if old is not None and {k: old.get(k) for k in record} != json.loads(json.dumps(record)):
            raise RuntimeError(f"{run_dir} holds trial {old!r}, not {record!r}; it is kept as it is "
                               "(start the sweep in another --out)")
        if old is None:
            (book / f"{tid}.json").write_text(json.dumps(record, indent=1) + "\n")
        started = (run_dir / "config.json").exists()
        staging = book / f"{tid}.log"
        log_path = _move_log(staging, run_dir) if started else staging
        skipped = finished(run_dir)
        cost: dict[str, float] = {}
        with open(log_path, "a", buffering=1) as log:
            if skipped:
                log.write(f"# {_now()} finished before: reported, not retrained\n")
            else:
                cmd = train_command(sweep, seed, params, run_dir, resume=started)
                log.write(f"# {_now()} {'resume' if started else 'start'}: "
                          f"{' '.join(shlex.quote(c) for c in cmd)}\n")
                env = {**os.environ, "PYTHONUNBUFFERED": "1"}
                r0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.monotonic()
                proc = subprocess.Popen([sys.executable, "-c", _LAUNCH, str(os.getpid()), *cmd[1:]], stdout=log,
                                        stderr=subprocess.STDOUT, cwd=str(ROOT), env=env, pass_fds=(lock_fd,))
                while proc.poll() is None:
                    if log_path == staging:
                        log_path = _move_log(staging, run_dir)
                    if _driver_gone(sweep.get("driver")):
                        # Ray takes a while to retire a dead driver's workers; stop now, keep the checkpoints
                        log.write(f"# {_now()} the sweep's driver is gone: train.py interrupted (SIGINT); "
                                  "--resume continues it\n")
                        proc.send_signal(signal.SIGINT)
                        try:
                            proc.wait(timeout=60)
                        except subprocess.TimeoutExpired:
                            proc.kill()
                            proc.wait()
                        break
                    time.sleep(0.5)
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cost = {"attempt_wall_s": round(time.monotonic() - t0, 1),
                        "attempt_cpu_s": round(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime, 1),
                        "train_py_peak_rss_mb": round(r1.ru_maxrss / 1024.0, 1)}  # ru_maxrss in kB (Linux)
                log.write(f"# {_now()} train.py exited {proc.returncode} after {cost['attempt_wall_s']} s wall, "
                          f"{cost['attempt_cpu_s']} CPU-s, peak RSS {cost['train_py_peak_rss_mb']} MB\n")
        log_path = _move_log(staging, run_dir)
        if not skipped and proc.returncode != 0:
            raise RuntimeError(f"trial {tid}: train.py exited {proc.returncode}; log {log_path}:\n"
                               f"{_tail(log_path)}")
        if not finished(run_dir):
            raise RuntimeError(f"trial {tid}: train.py exited 0 but {run_dir} lacks a done config.json, "
                               "eval.json or comparison.json")
        result = trial_result(run_dir, sweep["metric"])
    cost["worker_peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)
    tune.report({**result, **cost, "trial": tid, "seed": seed, "cfg": -1 if cfg is None else cfg,
                 "skipped": skipped})


# -- Tune ----------------------------------------------------------------------------------
def seed_repeater_class() -> type:
    """The ``SeedRepeater`` class (built on first use, so that ray is imported only then)."""
    if "SeedRepeater" in globals():
        return globals()["SeedRepeater"]
    from ray.tune.search import Repeater

    class SeedRepeater(Repeater):
        """Tune's ``Repeater`` (one Optuna configuration, one trial per seed, Optuna told the
        mean over the seeds) that also numbers its configurations (``__cfg__``: 0, 1, ...),
        for the trial ids. Its state, the groups with it, is saved and restored by Tune's
        ``SearchGenerator`` like any search wrapper's."""

        def suggest(self, trial_id: str) -> dict | None:
            config = super().suggest(trial_id)
            if isinstance(config, dict):
                config[CFG_INDEX] = self._groups.index(self._trial_id_to_group[trial_id])
            return config

    SeedRepeater.__module__ = __name__
    SeedRepeater.__qualname__ = "SeedRepeater"
    globals()["SeedRepeater"] = SeedRepeater  # pickled by reference: agents.sweep.SeedRepeater
    return SeedRepeater


def __getattr__(name: str) -> Any:  # unpickling a saved search finds the class here
    if name == "SeedRepeater":
        return seed_repeater_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def param_space(cfg: SweepConfig) -> dict[str, Any]:
    from ray import tune

    if not cfg.search:
        return {"seed": tune.grid_search(list(cfg.seeds))}
    make = {"uniform": tune.uniform, "loguniform": tune.loguniform, "quniform": tune.quniform,
            "randint": tune.randint, "choice": lambda *a: tune.choice(list(a))}
    return {k: make[d](*args) for k, spec in cfg.search.items() for d, args in spec.items()}


def _trainable(cfg: SweepConfig, root: Path) -> Any:
    from ray import tune

    sweep = {**cfg.to_dict(), "root": str(root), "driver": _driver_identity()}
    return tune.with_resources(tune.with_parameters(run_trial, sweep=sweep), {"cpu": cfg.cpus_per_trial})


def _name_creator(cfg: SweepConfig) -> Any:
    seeds, algo = list(cfg.seeds), cfg.algo

    def name(trial: Any) -> str:
        return trial_of(trial.config, seeds, algo)[0]

    return name


def make_tuner(cfg: SweepConfig, root: Path, max_concurrent: int | None) -> Any:
    from ray import tune
    from ray.tune.search import ConcurrencyLimiter
    from ray.tune.search.optuna import OptunaSearch

    search_alg = None
    if cfg.search:
        search_alg = seed_repeater_class()(OptunaSearch(seed=0), repeat=len(cfg.seeds), set_index=True)
        if max_concurrent:
            search_alg = ConcurrencyLimiter(search_alg, max_concurrent=max_concurrent)
    namer = _name_creator(cfg)
    tune_config = tune.TuneConfig(
        metric=cfg.metric, mode=cfg.mode, search_alg=search_alg, num_samples=cfg.n_trials if cfg.search else 1,
        max_concurrent_trials=None if cfg.search else max_concurrent, trial_name_creator=namer,
        trial_dirname_creator=namer)
    run_config = tune.RunConfig(name="ray", storage_path=str(root), verbose=1,
                                failure_config=tune.FailureConfig(max_failures=0))
    return tune.Tuner(_trainable(cfg, root), param_space=param_space(cfg), tune_config=tune_config,
                      run_config=run_config)


# -- results -------------------------------------------------------------------------------
def _t975(dof: int) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def _finite(v: Any) -> float | None:
    return float(v) if v is not None and math.isfinite(float(v)) else None


def collect_results(cfg: SweepConfig, root: Path) -> dict[str, Any]:
    """Every trial the sweep started (its record in ``.trials/``), finished or not, the
    configurations' means over seeds with Student-t 95 % intervals, both ranked by the metric."""
    trials = []
    for tj in sorted(_book(root).glob("*.json")):
        rec = _read_json(tj)
        if not isinstance(rec, dict) or "trial" not in rec:
            continue
        run_dir = root / str(rec["trial"])
        row: dict[str, Any] = {"trial": rec["trial"], "cfg": rec.get("cfg"), "seed": rec.get("seed"),
                               "params": rec.get("params", {}), "run_dir": str(run_dir)}
        if finished(run_dir):
            res = trial_result(run_dir, cfg.metric)
            row.update(status="done", value=_finite(res[cfg.metric]), otd=_finite(res["otd"]),
                       even=_finite(res["even"]), vs_otd_pct=_finite(res["vs_otd_pct"]),
                       train_minutes=_finite(res["train_minutes"]), timesteps=res["timesteps"],
                       env_steps_per_s=_finite(res["env_steps_per_s"]), env_time_share=_finite(res["env_time_share"]))
        else:
            c = _read_json(run_dir / "config.json")
            row.update(status="unfinished", value=None, otd=None, even=None, vs_otd_pct=None,
                       train_minutes=_finite(c.get("train_minutes")) if isinstance(c, dict) else None,
                       timesteps=int(c.get("timesteps", 0)) if isinstance(c, dict) else 0,
                       **{k: _finite(v) for k, v in throughput(c if isinstance(c, dict) else {}).items()})
        trials.append(row)
    sign = 1.0 if cfg.mode == "min" else -1.0

    def key(v: float | None) -> tuple[int, float]:
        return (0, sign * v) if v is not None else (1, 0.0)

    trials.sort(key=lambda r: (key(r["value"]), r["trial"]))
    groups: dict[Any, list[dict[str, Any]]] = {}
    for r in trials:
        groups.setdefault(r["cfg"], []).append(r)
    configs = []
    for c, rows in groups.items():
        vals = [r["value"] for r in rows if r["value"] is not None]
        otds = [r["otd"] for r in rows if r["otd"] is not None]
        mins = [r["train_minutes"] for r in rows if r["status"] == "done" and r["train_minutes"] is not None]
        n = len(vals)
        mean = sum(vals) / n if n else None
        half = None
        if n >= 2:
            sd = math.sqrt(sum((v - mean) ** 2 for v in vals) / (n - 1))
            half = _t975(n - 1) * sd / math.sqrt(n)
        otd = sum(otds) / len(otds) if otds else None
        configs.append({
            "cfg": c, "params": rows[0]["params"],
            "seeds_done": sorted(r["seed"] for r in rows if r["value"] is not None),
            "seeds_unfinished": sorted(r["seed"] for r in rows if r["status"] != "done"),
            "mean": mean, "ci95": half, "otd": otd,
            "vs_otd_pct": 100.0 * (mean - otd) / abs(otd) if mean is not None and otd else None,
            "minutes_per_trial": sum(mins) / len(mins) if mins else None, "minutes_total": sum(mins) if mins else None,
        })
    configs.sort(key=lambda g: (key(g["mean"]), -1 if g["cfg"] is None else g["cfg"]))
    done = sum(r["status"] == "done" for r in trials)
    return {"sweep": cfg.name, "algo": cfg.algo, "env": cfg.env, "env_kwargs": cfg.env_kwargs,
            "timesteps": cfg.timesteps, "metric": cfg.metric, "mode": cfg.mode, "hyperparams": cfg.hyperparams,
            "search": cfg.search, "expected_trials": cfg.n_trials, "finished_trials": done,
            "complete": done >= cfg.n_trials and done == len(trials), "configurations": configs, "trials": trials}


def _fmt(v: Any, spec: str = ".5g") -> str:
    return "–" if v is None else format(v, spec)


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{v:+.2f} %"


def _error_line(err: Any) -> str:
    """The line of a failed trial's error that says what failed (Ray wraps it in its traceback)."""
    lines = [re.sub(r"\x1b\[[0-9;]*m", "", ln).strip() for ln in str(err).splitlines()]
    named = [ln for ln in lines if re.search(r"\btrial \S+: ", ln)]
    return (named or [ln for ln in lines if ln] or [type(err).__name__])[0]


def _params(p: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in p.items()) or "–"


def results_markdown(res: dict[str, Any]) -> str:
    m = res["metric"]
    better = "lower" if res["mode"] == "min" else "higher"
    lines = [f"# Sweep {res['sweep']}: {res['algo']} on `{res['env']}`", "",
             f"Metric `{m}` ({better} is better) of each trial's `eval.json` mean, beside `otd` on the same env "
             f"and seed (its `comparison.json`). {res['finished_trials']} of {res['expected_trials']} trials "
             f"finished{'' if res['complete'] else ' (incomplete: rerun with --resume)'}. Budget "
             f"{res['timesteps'] if res['timesteps'] is not None else 'the recipe'} steps per trial; env kwargs "
             f"{json.dumps(res['env_kwargs'])}; fixed hyperparams {json.dumps(res['hyperparams'])}.", "",
             "## Configurations (mean ± 95 % over seeds, Student t)", "",
             f"| rank | configuration | parameters | seeds | {m} | otd | vs otd | minutes per trial |",
             "|---|---|---|---|---|---|---|---|"]
    for i, g in enumerate(res["configurations"], 1):
        name = "seeds" if g["cfg"] is None else f"cfg{g['cfg']}"
        val = "–" if g["mean"] is None else _fmt(g["mean"]) + (f" ± {_fmt(g['ci95'], '.2g')}" if g["ci95"] else "")
        seeds = ", ".join(map(str, g["seeds_done"])) + (
            f" (unfinished: {', '.join(map(str, g['seeds_unfinished']))})" if g["seeds_unfinished"] else "")
        lines.append(f"| {i} | {name} | {_params(g['params'])} | {seeds} | {val} | {_fmt(g['otd'])} | "
                     f"{_pct(g['vs_otd_pct'])} | {_fmt(g['minutes_per_trial'], '.2f')} |")
    lines += ["", "## Trials", "",
              f"| rank | trial | seed | parameters | {m} | otd | vs otd | even | train minutes | steps | "
              "env steps/s | env share of wall time | status |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for i, r in enumerate(res["trials"], 1):
        lines.append(f"| {i} | `{r['trial']}` | {r['seed']} | {_params(r['params'])} | {_fmt(r['value'])} | "
                     f"{_fmt(r['otd'])} | {_pct(r['vs_otd_pct'])} | {_fmt(r['even'])} | "
                     f"{_fmt(r['train_minutes'], '.2f')} | {r['timesteps']} | "
                     f"{_fmt(r.get('env_steps_per_s'), '.0f')} | "
                     f"{_pct_share(r.get('env_time_share'))} | {r['status']} |")
    lines += ["", "Run directories: `<sweep>/<trial>/` (model.zip, config.json, eval.json, comparison.json, "
              "train.log); evaluate one with `python -m otd_gym evaluate --agent <sweep>/<trial>/model.zip`.", ""]
    return "\n".join(lines)


def _pct_share(v: float | None) -> str:
    return "–" if v is None else f"{100.0 * v:.0f} %"


def write_results(cfg: SweepConfig, root: Path) -> dict[str, Any]:
    res = collect_results(cfg, root)
    (root / "results.json").write_text(json.dumps(res, indent=1) + "\n")
    (root / "results.md").write_text(results_markdown(res))
    return res


# -- command line --------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def _check_out(cfg: SweepConfig, root: Path, resume: bool, config_path: str) -> None:
    saved = root / "sweep.json"
    if not resume:
        if root.exists() and any(root.iterdir()):
            _fail(f"--out: {root} exists (a sweep started there); allowed: --resume to continue it, or another "
                  "--out or name")
        return
    if not root.exists():
        return
    old = _read_json(saved)
    if not isinstance(old, dict) or "config" not in old:
        _fail(f"--resume: {root} holds no sweep.json (not a sweep folder); allowed: a folder a sweep started")
    new = json.loads(json.dumps(cfg.to_dict()))
    diff = sorted(k for k in set(old["config"]) | set(new) if old["config"].get(k) != new.get(k))
    if diff:
        k = diff[0]
        _fail(f"--resume: {config_path} changes {k!r} from {old['config'].get(k)!r} to {new.get(k)!r}; "
              f"allowed: the configuration the sweep started with ({saved})")


def main(argv: Sequence[str] | None = None) -> int:
    p = _Parser(prog="python -m agents.sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, metavar="FILE.yml", help="the sweep (agents/sweeps/*.yml)")
    p.add_argument("--address", default=None,
                   help="join a Ray cluster: 'auto' (started here with ray start) or ray://HOST:10001; "
                        "default: start Ray on this machine")
    p.add_argument("--num-cpus", type=int, default=None,
                   help="CPUs of the local Ray (default: the machine's); not with --address")
    p.add_argument("--resume", action="store_true", help="continue the sweep in --out (after a stop or a kill)")
    p.add_argument("--max-concurrent", type=int, default=None, metavar="N",
                   help="at most N trials at once (default: as Ray's CPUs allow)")
    p.add_argument("--out", default=str(DEFAULT_OUT), metavar="DIR", help="the sweep goes to DIR/<name>/")
    args = p.parse_args(argv)
    if args.max_concurrent is not None and args.max_concurrent < 1:
        p.error(f"--max-concurrent {args.max_concurrent}; allowed: an integer >= 1")
    if args.num_cpus is not None and (args.num_cpus < 1 or args.address):
        p.error(f"--num-cpus {args.num_cpus}; allowed: an integer >= 1, only without --address")
    try:
        cfg = load_config(args.config)
        root = Path(args.out).resolve() / cfg.name
        _check_out(cfg, root, args.resume, args.config)
    except SweepConfigError as exc:
        p.error(str(exc))
    root.mkdir(parents=True, exist_ok=True)
    command = "python -m agents.sweep " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    if not (root / "sweep.json").exists():
        (root / "sweep.json").write_text(json.dumps({"config": cfg.to_dict(), "command": command}, indent=1) + "\n")

    # the experiment state (and the search's) is saved every few seconds, so a killed driver
    # loses little of it; trials take minutes
    os.environ.setdefault("TUNE_GLOBAL_CHECKPOINT_S", "5")
    import ray
    from ray import tune

    if args.address is None:
        # the workers, and the train.py they start, import this checkout
        paths = [str(ROOT), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
        os.environ["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
        ray.init(address="local", num_cpus=args.num_cpus, include_dashboard=False)
    else:
        ray.init(address=args.address)
    try:
        exp = root / "ray"
        if args.resume and tune.Tuner.can_restore(str(exp)):
            print(f"agents.sweep: restoring the Tune experiment {exp}", file=sys.stderr)
            tuner = tune.Tuner.restore(str(exp), trainable=_trainable(cfg, root), resume_unfinished=True,
                                       resume_errored=True, param_space=param_space(cfg))
        else:
            if args.resume:
                print(f"agents.sweep: no Tune experiment state to restore in {exp}; starting it again "
                      "(finished trials are reported from their run directories)", file=sys.stderr)
                if exp.exists():
                    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%S")
                    exp.rename(root / f"ray-unrestorable-{stamp}")  # kept, not overwritten
            tuner = make_tuner(cfg, root, args.max_concurrent)
        try:
            errors = list(tuner.fit().errors)
        except BaseException:
            write_results(cfg, root)  # what finished is in the table all the same
            raise
    finally:
        ray.shutdown()
    res = write_results(cfg, root)
    print(results_markdown(res))
    print(f"wrote {root / 'results.md'} and {root / 'results.json'}", file=sys.stderr)
    if errors or not res["complete"]:
        missing = [r["trial"] for r in res["trials"] if r["status"] != "done"]
        print(f"agents.sweep: {res['finished_trials']} of {res['expected_trials']} trials finished"
              + (f"; unfinished: {', '.join(missing)}" if missing else "")
              + (f"; {len(errors)} failed: {'; '.join(_error_line(e) for e in errors)}" if errors else "")
              + "; continue with --resume", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
