"""Training callbacks: evaluation against OTD, checkpoints by steps and by wall clock,
the episode log, the run record and a progress bar that counts from the resumed step.

:class:`EvalVsOTD` is also RL Zoo's ``callback`` in ``agents/hyperparams/*.yml``: built
there with ``eval_freq`` alone, it reads the env id, its kwargs and the residual from the
training env (its :class:`agents.wrappers.ResidualOnOTD`, or train.py's
:class:`agents.sb3_vec.SB3VecEnv`).
"""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

from agents.policy import SB3Agent
from agents.run_config import NormStats, ResidualSpec, headline_eval_kwargs
from otd_gym.metrics import METRIC_KEYS

LOGGED = ("energy_kJ", "yaw_rate_rmse", "speed_rmse_kmh", "max_abs_sideslip_rad", "trace_valid", "distance_km")


def append_row(path: Path, header: list[str], row: list[Any]) -> None:
    """Append one CSV row (the header first in a new file); flushed at once. A file written
    with another set of columns (a run resumed after a metric was added) gets the row under
    its own header's names: a column it lacks is left out and one it has but the row lacks
    is empty, so no value lands under another column's name."""
    new = not path.exists() or path.stat().st_size == 0
    if not new:
        with path.open(newline="") as fh:
            have = next(csv.reader(fh), header)
        if have != header:
            values = dict(zip(header, row))
            header, row = have, [values.get(name, "") for name in have]
    with path.open("a", newline="") as fh:
        w = csv.writer(fh)
        if new:
            w.writerow(header)
        w.writerow(row)


def truncate_rows(path: Path, max_step: int) -> int:
    """Keep the rows of a step-indexed CSV (first column ``timesteps``) up to ``max_step``:
    after a resume from a checkpoint the rows past it belong to lost work. Returns the
    number of rows dropped."""
    if not path.exists():
        return 0
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return 0
    head, body = rows[0], rows[1:]
    keep = [r for r in body if int(float(r[0])) <= max_step]
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        csv.writer(fh).writerows([head, *keep])
    os.replace(tmp, path)
    return len(body) - len(keep)


def describe_training_env(venv: Any) -> tuple[str, dict[str, Any], ResidualSpec]:
    """The env id, its kwargs and the policy's residual of a training vector env."""
    from agents.sb3_vec import SB3VecEnv
    from agents.wrappers import ResidualOnOTD, _find

    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    if isinstance(venv, SB3VecEnv):
        r = venv.res
        spec = ResidualSpec() if r is None else ResidualSpec(r.scale, r.mode, r.hold, r.distance_gain)
        return venv.env_id, dict(venv.env_kwargs), spec
    envs = getattr(venv, "envs", None)
    if not envs:
        raise ValueError(f"EvalVsOTD: cannot see inside a {type(venv).__name__}; pass env_id, "
                         "eval_env_kwargs and residual explicitly")
    env = envs[0]
    spec = env.unwrapped.spec
    w = _find(env, ResidualOnOTD)
    res = ResidualSpec() if w is None else ResidualSpec(w.res.scale, w.res.mode, w.res.hold, w.res.distance_gain)
    return spec.id, dict(spec.kwargs), res


class EvalVsOTD(BaseCallback):
    """Every ``eval_freq`` steps: the live policy, deterministic, on the headline
    evaluation env, logged to the SB3 logger (``eval/*`` beside ``eval_otd/*``) and as a row
    of ``evaluations.csv`` in ``log_path`` (train.py: the run directory; RL Zoo: the
    logger's folder when it has one)."""

    def __init__(self, eval_freq: int = 50000, env_id: str | None = None,
                 eval_env_kwargs: dict[str, Any] | None = None, residual: ResidualSpec | None = None,
                 seed: int | None = None, log_path: str | Path | None = None,
                 baseline_rows: dict[str, dict[str, Any]] | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.eval_freq = max(int(eval_freq), 1)
        self.env_id, self.eval_env_kwargs, self.residual = env_id, eval_env_kwargs, residual
        self.seed, self.log_path, self.baseline_rows = seed, log_path, baseline_rows
        self.next_at = 0

    def _init_callback(self) -> None:
        if self.env_id is None or self.eval_env_kwargs is None or self.residual is None:
            env_id, kwargs, res = describe_training_env(self.training_env)
            self.env_id = self.env_id or env_id
            if self.eval_env_kwargs is None:
                self.eval_env_kwargs = headline_eval_kwargs(env_id, kwargs)
            self.residual = self.residual if self.residual is not None else res
        if self.seed is None:
            self.seed = int(self.model.seed or 0)
        if self.log_path is None and self.logger is not None and self.logger.get_dir():
            self.log_path = self.logger.get_dir()
        if self.baseline_rows is None:
            self.baseline_rows = baseline_rows(self.env_id, self.eval_env_kwargs, self.seed)

    def _on_training_start(self) -> None:
        self.next_at = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq

    def evaluate_now(self) -> dict[str, Any]:
        from otd_gym.evaluate import evaluate, make_env

        vn = self.model.get_vec_normalize_env()
        norm = NormStats.from_vecnormalize(vn) if vn is not None and vn.norm_obs else None
        env = make_env(self.env_id, self.eval_env_kwargs)
        try:
            agent = SB3Agent.from_model(self.model, norm, self.residual, env)
            return evaluate(agent, self.env_id, self.eval_env_kwargs, episodes=1, seed=self.seed)["mean"]
        finally:
            env.close()

    def _on_step(self) -> bool:
        if self.num_timesteps < self.next_at:
            return True
        self.next_at = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
        res = self.evaluate_now()
        for key in LOGGED:
            self.logger.record(f"eval/{key}", float(res[key]))
            self.logger.record(f"eval_otd/{key}", float(self.baseline_rows["otd"][key]))
        if self.log_path is not None:
            append_row(Path(self.log_path) / "evaluations.csv", ["timesteps", *METRIC_KEYS],
                       [self.num_timesteps, *(res[k] for k in METRIC_KEYS)])
        return True


def baseline_rows(env_id: str, eval_env_kwargs: dict[str, Any], seed: int) -> dict[str, dict[str, Any]]:
    """OTD and the even split on the evaluation env (their rows of the comparison: the mean
    metrics and whether an episode ended in a loss of control, ``terminated``)."""
    from otd_gym.evaluate import evaluate

    rows = {}
    for name in ("otd", "even"):
        res = evaluate(name, env_id, eval_env_kwargs, episodes=1, seed=seed)
        rows[name] = {**res["mean"], "terminated": any(e["terminated"] for e in res["episodes"])}
    return rows


class Checkpoints(BaseCallback):
    """``checkpoints/ckpt_<n>_steps.zip`` with ``ckpt_vecnormalize_<n>_steps.pkl`` every
    ``step_freq`` steps and every ``minutes`` of wall clock, whichever comes first; each
    file written under a temporary name and renamed, so a kill never leaves half of one.
    ``on_save(n)`` runs after each (train.py records the run there)."""

    def __init__(self, folder: Path, step_freq: int, minutes: float,
                 on_save: Callable[[int], None] | None = None) -> None:
        super().__init__()
        self.folder = Path(folder)
        self.step_freq, self.seconds = max(int(step_freq), 1), float(minutes) * 60.0
        self.on_save = on_save
        self.last_step, self.last_t = 0, time.monotonic()

    def _on_training_start(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        self.last_step, self.last_t = self.num_timesteps, time.monotonic()

    def save(self) -> int:
        n = self.model.num_timesteps  # (also where no step ran: a resumed run already at its target)
        vn = self.model.get_vec_normalize_env()
        if vn is not None:
            tmp = self.folder / "tmp_vecnormalize.pkl"
            vn.save(str(tmp))
            os.replace(tmp, self.folder / f"ckpt_vecnormalize_{n}_steps.pkl")
        tmp = self.folder / "tmp_model.zip"
        self.model.save(str(tmp))
        os.replace(tmp, self.folder / f"ckpt_{n}_steps.zip")
        self.last_step, self.last_t = n, time.monotonic()
        if self.on_save is not None:
            self.on_save(n)
        return n

    def _on_step(self) -> bool:
        if self.num_timesteps - self.last_step >= self.step_freq or time.monotonic() - self.last_t >= self.seconds:
            self.save()
        return True


def latest_checkpoint(folder: Path) -> tuple[int, Path, Path | None] | None:
    """``(steps, model, vecnormalize or None)`` of the newest complete checkpoint."""
    models = sorted(Path(folder).glob("ckpt_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1]))
    for m in reversed(models):
        n = int(m.stem.split("_")[1])
        vn = m.with_name(f"ckpt_vecnormalize_{n}_steps.pkl")
        return n, m, (vn if vn.is_file() else None)
    return None


class EpisodeLog(BaseCallback):
    """``episodes.csv``: one row per finished training episode (step count at its end,
    return, length, wall time), from ``VecMonitor``'s ``info["episode"]``."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = Path(path)

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            ep = info.get("episode")
            if ep is not None:
                append_row(self.path, ["timesteps", "return", "length", "time_s"],
                           [self.num_timesteps, float(ep["r"]), int(ep["l"]), float(ep["t"])])
        return True


class Heartbeat(BaseCallback):
    """Calls ``fn(num_timesteps)`` every ``seconds`` of wall clock (the run record)."""

    def __init__(self, fn: Callable[[int], None], seconds: float = 30.0) -> None:
        super().__init__()
        self.fn, self.seconds, self.last = fn, float(seconds), time.monotonic()

    def _on_step(self) -> bool:
        if time.monotonic() - self.last >= self.seconds:
            self.last = time.monotonic()
            self.fn(self.num_timesteps)
        return True


class ProgressBar(BaseCallback):
    """A tqdm bar over the whole run: starts at the resumed step, ends at ``target``."""

    def __init__(self, target: int) -> None:
        super().__init__()
        self.target = int(target)
        self.bar: Any = None

    def _on_training_start(self) -> None:
        from otd_gym.rollout import progress

        self.bar = progress(self.target, "train", True, initial=self.num_timesteps, leave=True)
        self._n = self.num_timesteps

    def _on_step(self) -> bool:
        self.bar.update(self.num_timesteps - self._n)
        self._n = self.num_timesteps
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()
