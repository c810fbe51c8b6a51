"""Write a run's observation statistics as plain arrays (once), and convert RL Zoo log folders.

    python -m agents.convert_runs [RUN_DIR ...]      (default: agents/trained/*/*)
    python -m agents.convert_runs ZOO_LOG_DIR [--out RUN_DIR]

A train.py run directory without ``normalization.npz`` gets it from its ``vecnormalize.pkl``.
(The converter of run format 1, ``train.py`` before :mod:`agents.run_config`, to format 2 lived
until commit 5c5e4db; every committed run is in format 2.)

An RL Zoo log folder (``python -m rl_zoo3.train ... -f LOG`` writes
``LOG/ALGO/ENV_N/ENV.zip`` and ``LOG/ALGO/ENV_N/ENV/{config.yml,args.yml,vecnormalize.pkl}``)
gets ``ENV/normalization.npz``: then ``python -m otd_gym evaluate --agent LOG/ALGO/ENV_N``
reads it (its config from ``config.yml`` and ``args.yml``). With ``--out RUN_DIR`` it is
written as a train.py run directory instead (``config.json``, ``model.zip``,
``normalization.npz``), which ``agents.report`` and ``agents.judge`` read like any other,
e.g. ``--out agents/trained/EVLaneChange-v0/zoo_ppo-seed1``.

``vecnormalize.pkl`` is read by :func:`read_vecnormalize`, an unpickler that builds numpy
arrays and plain values only (stable-baselines3's ``VecNormalize`` and its parts become
inert records): a file that names any other Python object is refused, so no code from the
file runs.
"""

from __future__ import annotations

import argparse
import pickle
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

from agents.run_config import (
    CONFIG,
    MODEL,
    NORM,
    VECNORM,
    NormStats,
    RunConfig,
    RunFilesError,
    zoo_params_dir,
)

ROOT = Path(__file__).resolve().parents[1]


class _Record:
    """What an allowed class or constructor of a ``vecnormalize.pkl`` becomes: its
    arguments and its state, nothing else."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args = args

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) == 2 and isinstance(state[0], dict):
            state = state[0]  # (dict, slots)
        self.state = state if isinstance(state, dict) else {"state": state}


# numpy's array and scalar reconstruction (no other effect than building the array)
_NUMPY = {(m, n) for m in ("numpy.core.multiarray", "numpy._core.multiarray") for n in ("_reconstruct", "scalar")} \
    | {("numpy", "ndarray"), ("numpy", "dtype")}
# the classes of a pickled VecNormalize and of its spaces' random generators, kept as records
_RECORDS = {
    ("stable_baselines3.common.vec_env.vec_normalize", "VecNormalize"),
    ("stable_baselines3.common.running_mean_std", "RunningMeanStd"),
    ("gymnasium.spaces.box", "Box"), ("gymnasium.spaces.discrete", "Discrete"),
    ("gymnasium.spaces.dict", "Dict"), ("numpy.random._pickle", "__generator_ctor"),
    ("numpy.random._pickle", "__bit_generator_ctor"), ("numpy.random._pickle", "__randomstate_ctor"),
    ("numpy.random._pcg64", "PCG64"), ("numpy.random.bit_generator", "SeedSequence"),
    ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
}


class _VecNormalizeUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _NUMPY:
            return super().find_class(module, name)
        if (module, name) == ("collections", "OrderedDict"):
            return dict
        if (module, name) in _RECORDS:
            return _Record
        raise pickle.UnpicklingError(f"it names {module}.{name}, which is not part of a VecNormalize; "
                                     "refusing to build it")


def read_vecnormalize(path: Path) -> NormStats:
    """The observation statistics of a stable-baselines3 ``vecnormalize.pkl`` without
    running code from it (see the module docstring); a :class:`RunFilesError` otherwise."""
    try:
        with open(path, "rb") as fh:
            vn = _VecNormalizeUnpickler(fh).load()
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError) as exc:
        raise RunFilesError(f"{path}: not a VecNormalize this reader accepts ({exc})") from None
    state = getattr(vn, "state", None)
    rms = state.get("obs_rms") if isinstance(state, dict) else None
    rms_state = getattr(rms, "state", None)
    if not isinstance(rms_state, dict) or not {"mean", "var"} <= set(rms_state):
        raise RunFilesError(f"{path}: no VecNormalize with observation statistics (obs_rms mean and var)")
    try:
        return NormStats(np.asarray(rms_state["mean"], np.float64), np.asarray(rms_state["var"], np.float64),
                         float(state.get("epsilon", 1e-8)), float(state.get("clip_obs", 10.0)),
                         bool(state.get("norm_obs", True)))
    except (TypeError, ValueError) as exc:
        raise RunFilesError(f"{path}: observation statistics that are not numbers ({exc})") from None


def convert(run_dir: Path) -> list[str]:
    """Convert one run directory; returns what was written."""
    done = []
    cfg = RunConfig.load(run_dir)
    if cfg.norm_obs and not (run_dir / NORM).is_file():
        if not (run_dir / VECNORM).is_file():
            raise SystemExit(f"convert_runs: error: {run_dir} lacks {VECNORM}; cannot write {NORM}")
        read_vecnormalize(run_dir / VECNORM).save(run_dir / NORM)
        done.append(NORM)
    return done


def convert_zoo(log_dir: Path, out: Path | None = None) -> tuple[Path, list[str], RunConfig]:
    """An RL Zoo log folder: ``normalization.npz`` beside its ``vecnormalize.pkl`` or, with
    ``out``, a train.py run directory there. Returns the folder written, what was written
    and the run's configuration."""
    from agents.policy import _zip_data, run_files

    log_dir, model = run_files(log_dir)
    zoo = zoo_params_dir(log_dir, model)
    if zoo is None or not model.is_file():
        raise RunFilesError(f"{log_dir}: not an RL Zoo log folder (ENV.zip beside ENV/config.yml and ENV/args.yml)")
    cfg = RunConfig.from_zoo(zoo, timesteps=_zip_data(model).get("num_timesteps"))
    target = zoo if out is None else out
    if out is not None:
        if out.exists() and any(out.iterdir()) and not (out / CONFIG).is_file():
            raise RunFilesError(f"--out {out}: not empty and no run directory; choose another")
        out.mkdir(parents=True, exist_ok=True)
    done = []
    if cfg.norm_obs and not (target / NORM).is_file():
        if not (zoo / VECNORM).is_file():
            raise RunFilesError(f"{zoo}: config.yml says the observations were normalised, but there is no {VECNORM}")
        read_vecnormalize(zoo / VECNORM).save(target / NORM)
        done.append(NORM)
    if out is not None:
        cfg.save(out)
        shutil.copyfile(model, out / MODEL)
        done += [CONFIG, MODEL]
    return target, done, cfg


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m agents.convert_runs", description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="*", type=Path, help="run directories or RL Zoo log folders")
    p.add_argument("--out", type=Path, default=None,
                   help="with one RL Zoo log folder: write it as a train.py run directory here")
    args = p.parse_args(argv)
    runs = args.runs or sorted(d for d in (ROOT / "agents" / "trained").glob("*/*") if (d / CONFIG).is_file())
    if args.out is not None and len(args.runs) != 1:
        p.exit(2, f"{p.prog}: error: --out takes one RL Zoo log folder; given {len(args.runs)}\n")
    for d in runs:
        try:
            if not (d / CONFIG).is_file():
                from agents.policy import run_files

                if not d.is_dir() or zoo_params_dir(*run_files(d)) is None:
                    p.exit(2, f"{p.prog}: error: {d} is neither a run directory ({CONFIG}) nor an RL Zoo log "
                              "folder (ENV.zip, ENV/config.yml, ENV/args.yml)\n")
                target, wrote, cfg = convert_zoo(d, args.out)
                print(f"{target}: {'wrote ' + ', '.join(wrote) if wrote else 'already current'}; evaluate it: "
                      f"python -m otd_gym evaluate --agent {args.out or d} --env {cfg.env}")
                continue
            if args.out is not None:
                p.exit(2, f"{p.prog}: error: --out applies to an RL Zoo log folder; {d} is a run directory\n")
            wrote = convert(d)
        except RunFilesError as exc:
            p.exit(2, f"{p.prog}: error: {exc}\n")
        print(f"{d}: {'wrote ' + ', '.join(wrote) if wrote else 'already current'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
