"""Evaluate an agent (a baseline or a trained model) on a registered env.

The figures come from the env's own ``info["episode_metrics"]`` on the last step (see
:mod:`otd_gym.metrics`), so every evaluation reports the same numbers. The result is a
JSON-serialisable dict::

    {"agent": ..., "env": ..., "env_kwargs": {...}, "seed": S,
     "episodes": [{<METRIC_KEYS>..., "seed": s, "steps": n, "terminated": bool}, ...],
     "mean": {<METRIC_KEYS>...}}

Episode ``i`` is reset with seed ``seed + i``. Non-finite floats become ``None`` (strict
JSON). With ``record=True`` the result also holds ``"traces"`` (one dict of numpy arrays
per episode; not JSON, :func:`to_jsonable` drops it) for :func:`plot_trace`. With
``trace=PATH`` the first episode is also written step by step as CSV (:class:`TraceWriter`).
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import uuid
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import otd_gym  # noqa: F401  (registers the env ids)
from otd_gym.agent_registry import AgentError, make_agent
from otd_gym.envs.ev_env import INFO_SCALARS, INFO_VECTORS
from otd_gym.metrics import J2951_KEYS, METRIC_KEYS, mean_metrics
from otd_gym.rollout import Episode, StepHook, rollout


class ConfigError(ValueError):
    """A bad evaluation setting (env id, env keyword, agent): a one-line message."""


# -- argument helpers ----------------------------------------------------------------------
def parse_env_kwargs(items: Iterable[str] | None) -> dict[str, Any]:
    """``["k=v", ...]`` to a dict; each value is read as JSON where it parses (``0.55``,
    ``false``, ``null``, ``[0.8, 0.8, 0.5, 0.5]``), else kept as a string. Only the first
    ``=`` splits (``a=b=c`` gives ``{"a": "b=c"}``); a key given twice is a ValueError."""
    out: dict[str, Any] = {}
    given: dict[str, str] = {}
    for item in items or ():
        key, sep, raw = str(item).partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"env kwarg {item!r} is not of the form key=value")
        if key in given:
            raise ValueError(f"env kwarg {key!r} given twice ({given[key]}, {item}); allowed: each key once")
        given[key] = str(item)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        if isinstance(value, float) and not math.isfinite(value):  # "NaN"/"Infinity": keep the text
            value = raw
        out[key] = value
    return out


def to_jsonable(obj: Any) -> Any:
    """Numpy scalars/arrays and bools to plain Python; NaN/inf to None; drops ``traces``."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items() if k != "traces"}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    return repr(obj)


def _metrics(raw: Mapping[str, Any]) -> dict[str, float | bool]:
    out: dict[str, float | bool] = {}
    for key in METRIC_KEYS:
        v = raw[key]
        out[key] = bool(v) if key == "trace_valid" else float(v)
    return out


# -- env and agent -------------------------------------------------------------------------
def make_env(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> gym.Env:
    """``gym.make(env_id, **env_kwargs)``; a bad id or keyword raises :class:`ConfigError`."""
    kwargs = dict(env_kwargs or {})
    try:
        return gym.make(env_id, **kwargs)
    except (TypeError, ValueError, gym.error.Error) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        msg = msg.split(" was raised from the environment creator")[0]  # gymnasium's suffix
        raise ConfigError(f"env {env_id!r} with kwargs {kwargs}: {msg}") from exc


def _make_agent(agent: Any, env: gym.Env, agent_kwargs: Mapping[str, Any] | None = None) -> Any:
    """An object with ``predict`` as it is; a name or a model path through the agent
    registry (:mod:`otd_gym.agent_registry`), built on ``env``."""
    if hasattr(agent, "predict"):
        if agent_kwargs:
            raise ConfigError(f"agent kwargs {dict(agent_kwargs)} given with an agent object; "
                              "allowed: kwargs only with an agent name or model path")
        return agent
    try:
        return make_agent(agent, env, **dict(agent_kwargs or {}))
    except (AgentError, TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from exc


# -- episodes ------------------------------------------------------------------------------
def run_episode(agent: Any, env: gym.Env, seed: int | None, record: bool = False,
                progress: bool | None = False, desc: str = "episode"
                ) -> tuple[dict[str, float | bool], dict[str, np.ndarray] | None]:
    """Run one episode (deterministic actions) from ``env.reset(seed=seed)``.

    Returns the env's episode metrics (plain Python values, :data:`METRIC_KEYS`) and, with
    ``record=True``, a trace: one numpy array per info key (``INFO_SCALARS`` as ``(n,)``,
    ``INFO_VECTORS`` as ``(n, 4)``), plus ``action`` ``(n, 4)`` and ``reward`` ``(n,)``;
    row 0 is the state at reset (action and reward NaN there), row j the state after step j.
    ``trace["steps"]`` and ``trace["terminated"]`` are 0-d arrays.
    """
    episode, trace = _run_episode(agent, env, seed, record, progress, desc)
    return _metrics(episode.metrics), trace


class _Recorder:
    """Per-step hook of :func:`otd_gym.rollout.rollout` keeping the info rows."""

    def __init__(self) -> None:
        self.rows: list[Mapping[str, Any]] = []
        self.actions: list[np.ndarray] = []
        self.rewards: list[float] = []

    def __call__(self, step: int, obs: np.ndarray, action: np.ndarray | None, reward: float,
                 info: Mapping[str, Any]) -> None:
        self.rows.append(info)
        self.actions.append(np.full(4, np.nan) if action is None else np.asarray(action, float).reshape(4))
        self.rewards.append(reward)

    def trace(self, episode: Episode) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for name, _ in INFO_SCALARS:
            out[name] = np.array([r[name] for r in self.rows], dtype=float)
        for name, _ in INFO_VECTORS:
            out[name] = np.array([np.asarray(r[name], dtype=float) for r in self.rows])
        out["action"] = np.array(self.actions)
        out["reward"] = np.array(self.rewards)
        out["steps"] = np.array(episode.steps)
        out["terminated"] = np.array(episode.terminated)
        return out


def _run_episode(agent: Any, env: gym.Env, seed: int | None, record: bool, progress: bool | None,
                 desc: str, on_step: StepHook | None = None) -> tuple[Episode, dict[str, np.ndarray] | None]:
    rec = _Recorder() if record else None
    hooks = [h for h in (rec, on_step) if h is not None]

    def both(*args: Any) -> None:
        for h in hooks:
            h(*args)

    hook = both if len(hooks) > 1 else (hooks[0] if hooks else None)
    episode = rollout(agent, env, seed, on_step=hook, progress_bar=progress, desc=desc)
    return episode, (rec.trace(episode) if rec is not None else None)


# -- step trace (CSV) ----------------------------------------------------------------------
_WHEELS = ("fl", "fr", "rl", "rr")


def _is_scalar(v: Any) -> bool:
    return isinstance(v, (bool, int, float, np.bool_, np.integer, np.floating)) or (
        isinstance(v, np.ndarray) and v.ndim == 0 and v.dtype.kind in "biuf")


def _suffixes(n: int) -> tuple[str, ...]:
    return _WHEELS if n == 4 else tuple(str(j) for j in range(n))


def _cell_csv(v: Any) -> str:
    """Full precision: ``repr`` of the float (shortest round trip), ints as they are,
    booleans 0/1, a missing value empty."""
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)) or (isinstance(v, np.ndarray) and v.dtype.kind == "b"):
        return "1" if bool(v) else "0"
    if isinstance(v, (int, np.integer)) or (isinstance(v, np.ndarray) and v.dtype.kind in "iu"):
        return str(int(v))
    return repr(float(v))


def check_trace_path(path: str | Path, name: str = "trace") -> Path:
    """``path`` as a :class:`~pathlib.Path` if a trace can be written there (its folder
    exists and it is no folder itself); else :class:`ConfigError` (one line, starting with
    ``name``)."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{name}: {str(p)!r} is a folder; allowed: a file path (e.g. trace.csv)")
    if not p.parent.is_dir():
        raise ConfigError(f"{name}: folder {str(p.parent)!r} of {str(p)!r} does not exist; allowed: a file in "
                          "an existing folder")
    return p


class TraceWriter:
    """Per-step hook of :func:`otd_gym.rollout.rollout` writing one episode as CSV.

    Columns, taken from the first info the hook sees (the reset's), so nothing is
    env-specific: every scalar key of the info dict (plain or numpy ints, floats and
    booleans) in the env's own order (``time_s, speed_mps, ..., battery_energy_J, ...``),
    then every 1-D numeric vector as one column per element (``motor_torque_Nm_fl, _fr,
    _rl, _rr`` for the four wheels; ``_0, _1, ...`` for another length), then every dict of
    scalars flattened (``reward_terms`` as ``reward_<term>``, another dict ``d`` as
    ``d_<key>``), then ``reward`` and the action (``action_fl`` ... ``action_rr``). One row
    per call: the reset (time 0; reward and action ``nan``), then one per control step
    up to the last. Floats are written with ``repr`` (full precision), booleans as 0/1, a
    key missing from a later step's info as an empty cell; keys that only a later step
    carries (``episode_metrics`` on the last) are not columns.

    The rows go to a temporary file in the target's folder (created at construction, so
    an unwritable folder fails before any simulation); :meth:`commit` renames it onto
    ``path`` (replacing a file there), :meth:`discard` removes it. A missing folder
    raises :class:`ConfigError`. Usage::

        writer = TraceWriter("trace.csv")
        try:
            rollout(agent, env, seed, on_step=writer)
            writer.commit()
        finally:
            writer.discard()  # nothing left behind after a failure; a no-op after commit
    """

    def __init__(self, path: str | Path) -> None:
        self.path = check_trace_path(path)
        self.rows = 0
        self._plan: list[tuple[str, str, Any]] | None = None
        self._n_act = 4
        self._tmp: Path | None = self.path.parent / f".{self.path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
        try:
            self._fh = open(self._tmp, "x", newline="", encoding="utf-8")  # closed in commit/discard
        except OSError as exc:
            self._tmp = None
            raise ConfigError(f"trace: cannot write in folder {str(self.path.parent)!r}: "
                              f"{exc.strerror or type(exc).__name__}") from exc
        self._csv = csv.writer(self._fh, lineterminator="\n")

    def _columns(self, info: Mapping[str, Any], action: np.ndarray | None) -> list[str]:
        scalars, vectors, dicts = [], [], []
        for key, v in info.items():
            if _is_scalar(v):
                scalars.append((str(key), "s", None))
            elif isinstance(v, np.ndarray) and v.ndim == 1 and v.dtype.kind in "biuf":
                vectors.append((str(key), "v", _suffixes(v.shape[0])))
            elif isinstance(v, Mapping):
                subs = tuple(str(k) for k, x in v.items() if _is_scalar(x))
                if subs:
                    dicts.append((str(key), "d", subs))
        self._plan = scalars + vectors + dicts
        header: list[str] = []
        for key, kind, subs in self._plan:
            if kind == "s":
                header.append(key)
            elif kind == "v":
                header += [f"{key}_{s}" for s in subs]
            else:
                prefix = "reward" if key == "reward_terms" else key
                header += [f"{prefix}_{s}" for s in subs]
        if action is not None:
            self._n_act = int(np.asarray(action).size)
        header += ["reward"] + [f"action_{s}" for s in _suffixes(self._n_act)]
        return header

    def __call__(self, step: int, obs: np.ndarray, action: np.ndarray | None, reward: float,
                 info: Mapping[str, Any]) -> None:
        if self._plan is None:
            self._csv.writerow(self._columns(info, action))
        row: list[str] = []
        for key, kind, subs in self._plan:  # type: ignore[union-attr]
            v = info.get(key)
            if kind == "s":
                row.append(_cell_csv(v))
            elif kind == "v":
                arr = np.asarray(v).reshape(-1) if v is not None else ()
                row += [_cell_csv(arr[j]) if j < len(arr) else "" for j in range(len(subs))]
            else:
                d = v if isinstance(v, Mapping) else {}
                row += [_cell_csv(d.get(s)) for s in subs]
        row.append(_cell_csv(reward))
        act = np.full(self._n_act, np.nan) if action is None else np.asarray(action, dtype=float).reshape(-1)
        row += [_cell_csv(act[j]) if j < act.size else "" for j in range(self._n_act)]
        self._csv.writerow(row)
        self.rows += 1

    def commit(self) -> Path:
        """Close the temporary file and rename it onto :attr:`path`; returns the path."""
        if self._tmp is None:
            raise RuntimeError("TraceWriter.commit() after commit() or discard()")
        self._fh.close()
        os.replace(self._tmp, self.path)
        self._tmp = None
        return self.path

    def discard(self) -> None:
        """Close and remove the temporary file (a no-op after :meth:`commit`)."""
        if self._tmp is None:
            return
        self._fh.close()
        self._tmp.unlink(missing_ok=True)
        self._tmp = None


def evaluate(agent_name: Any, env_id: str, env_kwargs: Mapping[str, Any] | None = None,
             episodes: int = 1, seed: int = 0, record: bool = False,
             progress: bool | None = False, agent_kwargs: Mapping[str, Any] | None = None,
             trace: str | Path | None = None) -> dict[str, Any]:
    """Evaluate ``agent_name`` (a registered agent name, a model path or an object with
    ``predict``) on ``env_id`` over ``episodes`` episodes seeded ``seed, seed + 1, ...``.
    ``agent_kwargs`` go to the agent's factory (e.g. ``{"w": 0.3}`` for ``otd``; for a
    model, ``{"allow_env_mismatch": True}`` evaluates it on another env than it was
    trained on, with a warning). Each episode row holds the env's ``manoeuvre_metrics``
    where it reports them.

    ``trace``: a CSV path; the first episode (seed ``seed``) is written there step by step
    (the columns of :class:`TraceWriter`: the info dict's scalars, the per-wheel vectors,
    ``reward_<term>``, reward and action; ``steps + 1`` rows from the reset to the last
    step), through a temporary file in the same folder renamed when that episode ends, so
    a failed run leaves no partial file. Its folder must exist: checked, like the other
    arguments, before any simulation runs.

    Returns the result dict of the module docstring (JSON-serialisable without
    ``"traces"``). A bad env id, env keyword, agent or trace path raises
    :class:`ConfigError`.
    """
    if not (isinstance(episodes, int) and not isinstance(episodes, bool) and episodes >= 1):
        raise ConfigError(f"episodes = {episodes!r}; allowed: an integer >= 1")
    if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0):
        raise ConfigError(f"seed = {seed!r}; allowed: an integer >= 0 (Gymnasium seeds are non-negative)")
    seed = int(seed)
    kwargs = dict(env_kwargs or {})
    writer = TraceWriter(trace) if trace is not None else None
    try:
        env = make_env(env_id, kwargs)
        try:
            agent = _make_agent(agent_name, env, agent_kwargs)
            rows: list[dict[str, Any]] = []
            traces: list[dict[str, np.ndarray]] = []
            for i in range(episodes):
                s = seed + i
                episode, rec = _run_episode(agent, env, s, record, progress, f"episode {i + 1}/{episodes} (seed {s})",
                                            on_step=writer if i == 0 else None)
                if i == 0 and writer is not None:
                    writer.commit()
                row: dict[str, Any] = {**_metrics(episode.metrics), "seed": s, "steps": episode.steps,
                                       "terminated": episode.terminated}
                if episode.manoeuvre_metrics:
                    row["manoeuvre_metrics"] = episode.manoeuvre_metrics
                rows.append(row)
                if rec is not None:
                    traces.append(rec)
        finally:
            env.close()
    finally:
        if writer is not None:
            writer.discard()
    name = agent_name if isinstance(agent_name, (str, Path)) else getattr(agent_name, "name",
                                                                           type(agent_name).__name__)
    constant = getattr(agent, "constant", None)
    if constant is not None and isinstance(agent_name, (str, Path)):  # the ablation: say it in every table
        name = f"{name} constant=({','.join(f'{float(c):g}' for c in constant)}) (no learning)"
    result: dict[str, Any] = {
        "agent": str(name),
        # an oracle (e.g. ``dp``) knows the future: a bound, never a peer (labelled in every table)
        **({"oracle": True} if getattr(agent, "oracle", False) else {}),
        # a preview reference (e.g. ``dp`` with ``horizon_s``) knows the trace that far ahead
        **({"preview_s": float(agent.preview_s)} if getattr(agent, "preview_s", None) else {}),
        "env": env_id,
        "env_kwargs": kwargs,
        **({"agent_kwargs": dict(agent_kwargs)} if agent_kwargs else {}),
        "seed": seed,
        "episodes": rows,
        "mean": mean_metrics(rows),
    }
    result = to_jsonable(result)
    if record:
        result["traces"] = traces
    return result


# -- reporting -----------------------------------------------------------------------------
_COLUMNS = (
    ("energy_kJ", "energy_kJ", "{:.2f}"), ("energy_kJ_ke", "energy_kJ_ke", "{:.2f}"),
    ("wh_per_km", "wh_per_km", "{:.2f}"),
    ("distance_km", "distance_km", "{:.4f}"), ("speed_rmse_kmh", "speed_rmse_kmh", "{:.4f}"),
    ("trace_valid", "trace_valid", None), ("yaw_rate_rmse", "yaw_rate_rmse", "{:.5f}"),
    ("max_abs_sideslip_rad", "max_abs_sideslip_rad", "{:.5f}"), ("path_rmse_m", "path_rmse_m", "{:.4f}"),
    ("max_abs_lateral_accel_mps2", "max_abs_ay", "{:.3f}"),
)
# the SAE J2951 ratings: shown where the env has a speed trace (NaN, hence None, elsewhere)
_J2951_COLUMNS = tuple((k, k, "{:.3f}") for k in J2951_KEYS)


def _cell(value: Any, fmt: str | None, is_mean: bool) -> str:
    if value is None:
        return "nan"
    if fmt is None:  # trace_valid: yes/no per episode, the valid fraction in the mean
        return f"{float(value):.2f}" if is_mean else ("yes" if value else "no")
    return fmt.format(float(value))


def format_table(result: Mapping[str, Any]) -> str:
    """A text table: one row per episode (by seed) and the mean; the columns are the
    evaluate schema's keys (:data:`otd_gym.metrics.METRIC_KEYS`; the J2951 ratings only
    where the env has a speed trace)."""
    kw = " ".join(f"{k}={json.dumps(to_jsonable(v))}" for k, v in result.get("env_kwargs", {}).items())
    label = f"{result['agent']} [ORACLE: knows the whole trace in advance]" if result.get("oracle") else (
        f"{result['agent']} [preview {result['preview_s']:g} s: knows the next {result['preview_s']:g} s of the "
        "trace]" if result.get("preview_s") else result["agent"])
    lines = [f"agent: {label}   env: {result['env']}" + (f"   kwargs: {kw}" if kw else "")]
    cols = _COLUMNS + (_J2951_COLUMNS if result["mean"].get("er_pct") is not None else ())
    header = ["seed"] + [h for _, h, _ in cols]
    body = []
    for row in result["episodes"]:
        body.append([str(row.get("seed", ""))] + [_cell(row.get(k), f, False) for k, _, f in cols])
    body.append(["mean"] + [_cell(result["mean"].get(k), f, True) for k, _, f in cols])
    widths = [max(len(r[j]) for r in [header] + body) for j in range(len(header))]

    def fmt(r: list[str]) -> str:
        return "  ".join(c.rjust(w) for c, w in zip(r, widths))

    rule = "-" * len(fmt(header))
    lines += [fmt(header), rule] + [fmt(r) for r in body[:-1]] + [rule, fmt(body[-1])]
    return "\n".join(lines)


def format_comparison(results: list[Mapping[str, Any]]) -> str:
    """One table of the mean of each result (one row per agent), for results on the same
    env, kwargs and seeds: the agent beside its baselines (the columns of :func:`format_table`)."""
    first = results[0]
    seeds = [row.get("seed") for row in first["episodes"]]
    span = f"seed {seeds[0]}" if len(seeds) == 1 else f"seeds {seeds[0]}..{seeds[-1]}"
    has_trace = any(r["mean"].get("er_pct") is not None for r in results)
    cols = _COLUMNS + (_J2951_COLUMNS if has_trace else ())
    header = ["agent"] + [h for _, h, _ in cols]
    body = []
    for r in results:
        name = str(r["agent"]) + (" [ORACLE]" if r.get("oracle") else
                                  f" [preview {r['preview_s']:g} s]" if r.get("preview_s") else "")
        body.append([name] + [_cell(r["mean"].get(k), f, True) for k, _, f in cols])
    widths = [max(len(row[j]) for row in [header] + body) for j in range(len(header))]

    def fmt(row: list[str]) -> str:
        return "  ".join([row[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(row[1:], widths[1:])])

    lines = [f"side by side (mean over {len(seeds)} episode{'s' if len(seeds) > 1 else ''}, {span}, "
             f"the same env and kwargs):", fmt(header), "-" * len(fmt(header))]
    return "\n".join(lines + [fmt(row) for row in body])


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "trace"


def plot_trace(trace: Mapping[str, np.ndarray], out_dir: str | Path, title: str) -> list[Path]:
    """Write the time-series figure of one episode as ``out_dir/<title>.png``: speed and
    reference, the four motor torques, battery power, yaw rate vs reference, sideslip and
    the X-Y path vs the reference path. Returns the written paths (Agg backend, no
    pyplot state touched)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(trace["time_s"])
    fig = Figure(figsize=(14, 11), layout="constrained")
    FigureCanvasAgg(fig)
    axs = fig.subplots(3, 2)
    fig.suptitle(title)

    ax = axs[0, 0]
    ax.plot(t, np.asarray(trace["speed_ref_mps"]) * 3.6, "k--", lw=1, label="reference", zorder=3)
    ax.plot(t, np.asarray(trace["speed_mps"]) * 3.6, lw=1, label="speed")
    ax.set(xlabel="time [s]", ylabel="speed [km/h]", title="Speed")
    ax.legend(loc="best")

    ax = axs[0, 1]
    tq = np.asarray(trace["motor_torque_Nm"])
    for j, w in enumerate(("FL", "FR", "RL", "RR")):
        ax.plot(t, tq[:, j], lw=1, label=w)
    ax.set(xlabel="time [s]", ylabel="motor torque [N m]", title="Motor torques")
    ax.legend(loc="best", ncols=4)

    ax = axs[1, 0]
    ax.plot(t, np.asarray(trace["battery_power_W"]) / 1000.0, lw=1)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel="time [s]", ylabel="battery power [kW]", title="Battery power (+ = drawn)")

    ax = axs[1, 1]
    ax.plot(t, trace["yaw_rate_ref"], "k--", lw=1, label="reference", zorder=3)
    ax.plot(t, trace["yaw_rate"], lw=1, label="yaw rate")
    ax.set(xlabel="time [s]", ylabel="yaw rate [rad/s]", title="Yaw rate")
    ax.legend(loc="best")

    ax = axs[2, 0]
    if "sideslip_ref" in trace:
        ax.plot(t, trace["sideslip_ref"], "k--", lw=1, label="reference", zorder=3)
    ax.plot(t, trace["sideslip"], lw=1, label="sideslip")
    ax.set(xlabel="time [s]", ylabel="sideslip [rad]", title="Sideslip angle")
    ax.legend(loc="best")

    ax = axs[2, 1]
    ax.plot(trace["x_ref_m"], trace["y_ref_m"], "k--", lw=1, label="reference path", zorder=3)
    ax.plot(trace["x_m"], trace["y_m"], lw=1, label="path")
    ax.set(xlabel="X [m]", ylabel="Y [m]", title="Path")
    ax.legend(loc="best")

    for a in axs.flat:
        a.grid(True, lw=0.3)
    path = out / f"{_slug(title)}.png"
    fig.savefig(path, dpi=100)
    return [path]


def plot_result(result: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """Plot every recorded episode of an :func:`evaluate` result (``record=True``)."""
    paths: list[Path] = []
    agent = Path(str(result["agent"])).name
    env = str(result["env"]).split("/")[-1]
    for row, trace in zip(result["episodes"], result.get("traces", [])):
        paths += plot_trace(trace, out_dir, f"{agent} {env} seed {row['seed']}")
    return paths


__all__ = ["ConfigError", "TraceWriter", "check_trace_path", "evaluate", "format_comparison", "format_table",
           "make_env", "parse_env_kwargs", "plot_result", "plot_trace", "run_episode", "to_jsonable"]
