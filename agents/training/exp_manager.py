"""Build and run one training run from a :class:`agents.run_config.RunConfig` (RL Zoo's
``exp_manager.py`` role): the run directory, the env, the model, the callbacks, the final
files and the summary.

The run directory holds one run. A fresh run needs an empty (or new) directory;
``replace`` clears a used run directory first; ``resume`` continues it from its newest
checkpoint (the CSVs cut back to that step, the history extended, the time before a kill
kept) or, when it is finished and its target reached, leaves it alone.
"""

from __future__ import annotations

import copy
import datetime as _dt
import json
import math
import shlex
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from agents.run_config import CONFIG, MODEL, NORM, VECNORM, NormStats, RunConfig, write_json_atomic
from otd_gym.metrics import J2951_KEYS, METRIC_KEYS

LOWER_IS_BETTER = ("energy_kJ", "energy_kJ_ke", "wh_per_km", "speed_rmse_kmh", "yaw_rate_rmse",
                   "max_abs_sideslip_rad", "path_rmse_m")
HIGHER_IS_BETTER = ("trace_valid",)
# neither better nor worse in itself: the task sets the distance and the manoeuvre the lateral acceleration
NEITHER = ("distance_km", "max_abs_lateral_accel_mps2")
# figures that say nothing once the car has left the speed trace (it drove another, cheaper, cycle)
NEEDS_TRACE = ("energy_kJ", "energy_kJ_ke", "wh_per_km")
# what each kind of task is judged on (the verdict's last line): on a speed trace (a cycle, a
# route) the energy at the trace; on a manoeuvre the yaw tracking and the sideslip
TRACE_TASK = ("energy_kJ", "wh_per_km")
MANOEUVRE_TASK = ("yaw_rate_rmse", "max_abs_sideslip_rad")


class RunDirError(ValueError):
    """The run directory is not in a state the request allows (the message says which)."""


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def evaluate_command(cfg: RunConfig, out: Path) -> str:
    """The exact command that evaluates the run like its ``eval.json``."""
    kw = [f"{k}={json.dumps(v, separators=(',', ':'))}" for k, v in cfg.eval_env_kwargs.items()]
    return shlex.join(["python", "-m", "otd_gym", "evaluate", "--agent", str(out / MODEL), "--env", cfg.env,
                       *(["--env-kwargs", *kw] if kw else []), "--seed", str(cfg.seed)])


def _value(row: dict[str, Any], key: str) -> float:
    v = row.get(key)
    return float("nan") if v is None else float(v)


def _columns(rows: dict[str, dict[str, Any]]) -> list[str]:
    """The evaluate schema's keys; the J2951 ratings only where the env has a speed trace."""
    has_trace = any(math.isfinite(_value(r, "er_pct")) for r in rows.values())
    return [k for k in METRIC_KEYS if has_trace or k not in J2951_KEYS]


def comparison_table(rows: dict[str, dict[str, Any]]) -> str:
    """One table, the evaluate schema's metric names as columns, one row per agent."""
    keys = _columns(rows)
    width = max(len(k) for k in keys) + 2
    lines = [f"{'agent':<8}" + "".join(f"{k:>{width}}" for k in keys)]
    for name, row in rows.items():
        lines.append(f"{name:<8}" + "".join(f"{_value(row, k):>{width}.6g}" for k in keys))
    return "\n".join(lines)


def _difference(k: str, p: float, o: float) -> str:
    """``k`` of the policy against OTD's: a percentage where both have one sign, else the
    absolute difference (a percentage of a value that crosses zero means nothing)."""
    if p == o:
        return f"{k} equal ({p:.4g})"
    if k in NEITHER:
        rel = f"{100.0 * (p / o - 1.0):+.2f} %" if o and p * o > 0 else f"{p - o:+.4g} ({p:.4g} vs {o:.4g})"
        return f"{k} {rel} (neither: the task sets it)"
    better = (p < o) if k in LOWER_IS_BETTER else (p > o)
    word = "better" if better else "worse"
    if k == "trace_valid":  # a fraction of episodes: the two values say it
        return f"{k} {p:.2f} vs {o:.2f}, {word}"
    if o != 0 and p * o > 0:
        return f"{k} {abs(100.0 * (p / o - 1.0)):.2f} % {word}"
    if o == 0:
        return f"{k} {p:.4g} vs 0, {word}"
    return (f"{k} {p:.4g} vs {o:.4g}, {word} by {abs(p - o):.4g} (no percentage: from {o:.4g} to {p:.4g} "
            "crosses zero)")


def _task_verdict(policy: dict[str, Any], otd: dict[str, Any], has_trace: bool) -> str:
    """The last line: better than OTD on the task's metrics or not, and why."""
    task = TRACE_TASK if has_trace else MANOEUVRE_TASK
    if policy.get("terminated") and not otd.get("terminated"):
        return "verdict: not better than OTD: the policy lost control (its episode ended early), OTD did not"
    pv, ov = _value(policy, "trace_valid"), _value(otd, "trace_valid")
    if pv < ov:
        return (f"verdict: not better than OTD: the policy left the speed trace (trace_valid {pv:.2f} vs OTD's "
                f"{ov:.2f}), so its {' and '.join(NEEDS_TRACE)} do not count")
    if has_trace and pv < 1.0:
        return (f"verdict: not better than OTD: neither kept the speed trace (trace_valid {pv:.2f}, OTD {ov:.2f}); "
                f"{' and '.join(NEEDS_TRACE)} are not comparable")
    vals = {k: (_value(policy, k), _value(otd, k)) for k in task}
    missing = [k for k, (p, o) in vals.items() if not (math.isfinite(p) and math.isfinite(o))]
    if missing:
        return f"verdict: cannot say: {', '.join(missing)} not available"
    worse = [k for k, (p, o) in vals.items() if p > o]
    better = [k for k, (p, o) in vals.items() if p < o]
    said = "; ".join(_difference(k, *vals[k]) for k in task)
    if worse:
        return f"verdict: not better than OTD on its task's metrics ({said}): worse on {', '.join(worse)}"
    if not better:
        return f"verdict: not better than OTD on its task's metrics ({said}): equal"
    kept = "with the trace kept" if has_trace else "kept control and the speed trace"
    return f"verdict: better than OTD on its task's metrics ({said}), {kept}"


def verdict(policy: dict[str, Any], otd: dict[str, Any]) -> str:
    """The policy against OTD: one line on each metric, the SAE J2951 drive quality where the
    env has a speed trace, and the last line: better than OTD on the task's metrics or not,
    and why. A metric of :data:`NEEDS_TRACE` is not counted when the policy left the trace
    or lost control (``terminated``, where the row has it); a value that crosses zero gets its absolute
    difference, not a percentage."""
    parts = []
    drive = []
    cols = _columns({"policy": policy, "otd": otd})
    has_trace = any(k in J2951_KEYS for k in cols)
    lost = bool(policy.get("terminated")) or not _value(policy, "trace_valid") >= 1.0
    for k in cols:
        p, o = _value(policy, k), _value(otd, k)
        if k in J2951_KEYS:  # how it drove against the trace: neither better nor worse in itself
            drive.append(f"{k} {p:+.3g} vs {o:+.3g}")
            continue
        if k in NEEDS_TRACE and lost:
            parts.append(f"{k} {p:.4g} vs {o:.4g}, not counted (the policy left the trace)")
            continue
        parts.append(_difference(k, p, o))
    line = "vs OTD: " + "; ".join(parts)
    if drive:
        line += "\nSAE J2951 drive quality (policy vs OTD): " + "; ".join(drive)
    return line + "\n" + _task_verdict(policy, otd, has_trace)


class ExperimentManager:
    """One run of ``cfg`` in ``out`` (see the module docstring)."""

    def __init__(self, cfg: RunConfig, out: Path, *, resume: bool = False, replace: bool = False,
                 progress: bool = True, log: Any = None) -> None:
        if resume and replace:
            raise RunDirError("--resume and --replace exclude each other")
        self.cfg, self.out = cfg, Path(out)
        self.resume, self.replace, self.progress = resume, replace, progress
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.start_step = 0
        self.checkpoint: tuple[int, Path, Path | None] | None = None
        self._t0 = 0.0
        self._minutes_before = 0.0

    # -- the directory ---------------------------------------------------------------------
    def prepare(self) -> bool:
        """Make the directory ready; False when a finished run asked to resume is left alone."""
        from agents.training.callbacks import latest_checkpoint, truncate_rows

        out = self.out
        this_command = self.cfg.command
        used = out.is_dir() and any(out.iterdir())
        if used and not (out / CONFIG).is_file():
            raise RunDirError(f"{out} is not empty and holds no {CONFIG} (not a run directory); "
                              "choose another --out")
        if used and self.replace:
            for child in out.iterdir():
                shutil.rmtree(child) if child.is_dir() and not child.is_symlink() else child.unlink()
            self.log(f"train.py: cleared {out} (--replace)")
            used = False
        if used and not self.resume:
            prev = RunConfig.load(out)
            raise RunDirError(f"{out} holds a run ({prev.status}, {prev.timesteps} steps of "
                              f"{prev.target_timesteps}); --resume continues it, --replace clears it first")
        history: list[dict[str, Any]] = []
        if used:  # resume
            prev = RunConfig.load(out)
            diffs = prev.recipe_differences(self.cfg)
            if diffs:
                raise RunDirError(f"--resume: {out} was trained with other settings ({'; '.join(diffs)}); "
                                  "resume with the same ones, or --replace")
            if prev.status == "done" and self.cfg.target_timesteps <= prev.timesteps:
                self.log(f"train.py: {out} is finished ({prev.timesteps} steps, {prev.train_minutes} min); "
                         "nothing to do (a larger --timesteps trains it further)")
                print(f"finished run, left as it is: {out}\nevaluate it: {evaluate_command(prev, out)}", flush=True)
                return False
            self.cfg.command = prev.command
            self._minutes_before = prev.train_minutes
            history = [dict(h) for h in prev.history]
            for h in history:
                if h.get("status") == "running":
                    h["status"] = "killed"  # it never recorded its end
            self.checkpoint = latest_checkpoint(out / "checkpoints")
            self.start_step = self.checkpoint[0] if self.checkpoint else 0
            if self.checkpoint is None:
                self.log(f"train.py: no checkpoint in {out / 'checkpoints'}; training again from step 0 "
                         f"(the {prev.train_minutes} min before are kept in train_minutes)")
            dropped = sum(truncate_rows(out / f, self.start_step) for f in ("evaluations.csv", "episodes.csv"))
            if dropped:
                self.log(f"train.py: dropped {dropped} CSV rows past step {self.start_step} (lost with the kill)")
        elif self.resume:
            self.log(f"train.py: nothing to resume in {out}; starting afresh")
        out.mkdir(parents=True, exist_ok=True)
        history.append({"command": this_command, "started_utc": _now(), "steps_from": self.start_step,
                        "steps_to": self.start_step, "minutes": 0.0, "status": "running"})
        self.cfg.history = history
        self.cfg.train_minutes = self._minutes_before
        self.cfg.timesteps = self.start_step
        self.cfg.status = "running"
        self.cfg.save(out)  # now already, so that a killed run still says what it was
        return True

    def record(self, steps_now: int, saved: int | None = None, status: str = "running") -> None:
        """Update ``config.json``: steps saved, time spent, this invocation's entry."""
        minutes = (time.monotonic() - self._t0) / 60.0 if self._t0 else 0.0
        if saved is not None:
            self.cfg.timesteps = int(saved)
        h = self.cfg.history[-1]
        h["steps_to"], h["minutes"], h["status"] = int(steps_now), round(minutes, 3), status
        base = getattr(self, "base", None)
        if base is not None and minutes > 0:
            # training throughput of this invocation: env steps per second of wall time and the
            # share of that time spent in the env (the rest: the learner, callbacks, evaluation)
            wall = minutes * 60.0
            h["env_steps_per_s"] = round(base.env_steps / wall, 1)
            h["env_time_share"] = round(min(base.env_seconds / wall, 1.0), 4)
        self.cfg.train_minutes = round(self._minutes_before + minutes, 3)
        self.cfg.status = "done" if status == "done" else "running"
        self.cfg.save(self.out)

    # -- env, model, callbacks -------------------------------------------------------------
    def create_env(self) -> Any:
        from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

        from agents.sb3_vec import SB3VecEnv

        c = self.cfg
        spec = c.residual_spec
        self.base = SB3VecEnv(c.env, c.n_envs, c.env_kwargs, residual=spec.scale, residual_mode=spec.mode,
                              ke_shaping=c.ke_shaping, gamma=c.gamma, action_repeat=c.action_repeat,
                              distance_gain=spec.distance_gain, residual_without=spec.without)
        self.base.seed(c.seed)
        venv = VecMonitor(self.base)
        if self.checkpoint is not None:
            if self.checkpoint[2] is None:
                raise RunDirError(f"{self.checkpoint[1]} has no ckpt_vecnormalize file beside it")
            venv = VecNormalize.load(str(self.checkpoint[2]), venv)  # our own checkpoint (resume only)
            venv.training = True
        else:
            venv = VecNormalize(venv, gamma=c.gamma, **c.normalize)
        self.venv = venv
        return venv

    def create_model(self) -> Any:
        from agents import speedups
        from agents.run_config import algorithm_class

        c = self.cfg
        cls = algorithm_class(c.algo, c.backend)
        tb = str(self.out / "tb")
        if self.checkpoint is not None:
            self.model = cls.load(str(self.checkpoint[1]), env=self.venv, device="cpu", tensorboard_log=tb)
            self.log(f"resuming from {self.checkpoint[1].name} at {self.model.num_timesteps} steps")
        else:
            # a deep copy: SB3's off-policy algorithms write use_sde into the policy_kwargs they are
            # given, which would otherwise change the recipe that config.json records
            self.model = cls(c.policy, self.venv, seed=c.seed, device="cpu", verbose=0, tensorboard_log=tb,
                             **copy.deepcopy(c.hyperparams))
        if c.backend == "sb3":
            speedups.apply(self.model)  # the same numbers to the bit, less time (agents/speedups.py)
        return self.model

    def create_callbacks(self) -> list[Any]:
        from agents.training.callbacks import Checkpoints, EpisodeLog, EvalVsOTD, Heartbeat, ProgressBar, baseline_rows

        c = self.cfg
        self.baselines = baseline_rows(c.env, c.eval_env_kwargs, c.seed)
        self.ckpt = Checkpoints(self.out / "checkpoints", c.checkpoint_freq, c.checkpoint_minutes,
                                on_save=lambda n: self.record(n, saved=n))
        cbs = [self.ckpt, EpisodeLog(self.out / "episodes.csv"),
               EvalVsOTD(c.eval_freq, c.env, c.eval_env_kwargs, c.residual_spec, c.seed, self.out, self.baselines),
               Heartbeat(lambda n: self.record(n))]
        if self.progress:
            cbs.append(ProgressBar(c.target_timesteps))
        return cbs

    # -- the run ---------------------------------------------------------------------------
    def learn(self) -> None:
        from agents.training.train import collection_size

        callbacks = self.create_callbacks()
        remaining = max(self.cfg.target_timesteps - self.model.num_timesteps, 0)
        size, why = collection_size(self.cfg)
        if remaining > 0 and size is not None and remaining % size:
            end = self.model.num_timesteps + (remaining // size + 1) * size
            self.log(f"train.py: {why}: the run ends at {end} steps, not {self.cfg.target_timesteps} "
                     f"({remaining} steps from {self.model.num_timesteps} are not a whole number of them)")
        self._t0 = time.monotonic()
        try:
            if remaining > 0:
                self.model.learn(total_timesteps=remaining, callback=callbacks,
                                 reset_num_timesteps=self.checkpoint is None, progress_bar=False, tb_log_name="run")
            else:  # a resumed run already at its target (stopped past it): saved as it is
                self.ckpt.init_callback(self.model)
        except KeyboardInterrupt:
            n = self.ckpt.save()
            self.record(n, saved=n)
            self.log(f"train.py: interrupted at {n} steps, checkpoint saved; continue with --resume")
            raise

    def finish(self) -> dict[str, Any]:
        """Save the model and its statistics, evaluate, write the reports; returns the
        comparison (policy, otd, even)."""
        from agents.policy import load_policy
        from agents.training.curves import plot_curves
        from otd_gym.evaluate import evaluate, make_env

        out, c = self.out, self.cfg
        n = self.ckpt.save()  # the final state as a checkpoint too (a larger target resumes from it)
        tmp = out / "tmp_model.zip"
        if c.backend == "sbx":  # the stable-baselines3 model of the same networks: loadable without a pickle
            from agents.sbx_export import sb3_twin

            sb3_twin(self.model).save(str(tmp))
        else:
            self.model.save(str(tmp))
        tmp.replace(out / MODEL)
        self.venv.save(str(out / VECNORM))
        NormStats.from_vecnormalize(self.venv).save(out / NORM)
        self.record(n, saved=n, status="done")
        env = make_env(c.env, c.eval_env_kwargs)
        try:
            agent = load_policy(out, env)  # the saved files, as `evaluate --agent` reads them
            result = evaluate(agent, c.env, c.eval_env_kwargs, episodes=1, seed=c.seed)
        finally:
            env.close()
        result["agent"] = str(out / MODEL)
        write_json_atomic(out / "eval.json", result)
        comparison = {"policy": {**result["mean"], "terminated": any(e["terminated"] for e in result["episodes"])},
                      **self.baselines}
        write_json_atomic(out / "comparison.json", comparison)
        plot_curves(out, self.baselines)
        self.base.close()
        return comparison

    def summary(self, comparison: dict[str, dict[str, Any]]) -> str:
        from agents.training.train import collection_size

        c = self.cfg
        steps = f"{c.timesteps} steps"
        if c.timesteps != c.target_timesteps:
            steps += f" (asked {c.target_timesteps}: {collection_size(c)[1]})"
        return "\n".join([
            f"{c.algo} on {c.env} {c.eval_env_kwargs}, seed {c.seed}: {steps}, {c.train_minutes} min",
            comparison_table(comparison), verdict(comparison["policy"], comparison["otd"]),
            *self._throughput_line(),
            f"run: {self.out}", f"evaluate: {evaluate_command(c, self.out)}"])

    def _throughput_line(self) -> list[str]:
        h = self.cfg.history[-1] if self.cfg.history else {}
        if "env_steps_per_s" not in h:
            return []
        return [f"throughput: {h['env_steps_per_s']:.0f} env steps/s; {100.0 * h['env_time_share']:.0f} % of "
                "the wall time in the env, the rest in the learner, callbacks and evaluation"]

