"""Judge the generalist: one learned controller against OTD on every env the project has.

    python -m agents.judge [--runs agents/trained/generalist] [--agents otd,even] [--with-dp]
        [--only ROWS] [--reuse JSON [--rerun AGENTS] [--skip-missing]] [--jobs N]

Every run folder ``<recipe>-seed<k>`` under ``--runs`` (a policy trained on
``otd_gym/EVMixture-v0``; the committed ones are the seeds of the reported recipes, SAC's
``sac_gripnoke-seed0/1/2`` and PPO's ``ppo_gripnoke-seed0/1/2`` on one structure, and
``docs/experiments.md`` lists the recipes tried before them)
and the baselines drive, one deterministic episode each (seed 0, the same env for every
agent, the look-ahead option on for all so that every agent sees the same observation):

* every row of ``python -m otd_gym scenarios`` (manoeuvres, faults, split-mu, mu steps,
  NEDC, the built-in routes);
* every cycle in ``../shared/data/cycles/`` (``EVCycle-v0``, mu 0.8, regen on).

The ablation of the learning (issue 24): for every recipe, its own structure (residual,
planner, wrappers) drives with the policy's output replaced by constants of its action box
(``python -m otd_gym evaluate --agent RUN/model.zip --agent-kwargs constant=A0,A1``): every
corner and the centre on every row, and a 5-point grid per axis (recipes with at most 2
outputs) on the floor rows (:data:`FLOOR_ROWS`, each built-in route). Per row the best of
them by the row's own criterion (:func:`best_constant`) stands beside the seeds, labelled
"constant (no learning)". Recipes of one structure (:func:`structure_of`: the same residual,
whatever the learner did) share these cells. The seeds' own outputs are recorded: per row, the
share of steps at which each output is within 0.05 of a bound of the box (:func:`bound_share`).

The ablation of the hand-made parts (issue 24 item 5): a recipe trained without some of its
parts (``train.py --residual-without PART``, :func:`ablated_parts`) runs the constants of its
own structure (the parts taken out) at the corners and the centre of its box on the rows of
the ablation section (:data:`ABLATION_ROWS`) only; its seeds and that best constant stand in
an ablation section beside the seeds of the whole recipe (the one of the same structure with
every part in).

It then checks the issue's floors for each seed and writes ``JUDGE.md`` and
``judge.json`` into ``--runs`` (after every cell, so that a stopped run resumes with
``--reuse``):

1. wherever ``otd`` keeps control (and, with a trace, the trace) the policy does too;
2. whole NEDC at least 2 % below ``otd``'s energy, trace valid, distance within 0.5 % of
   the trace's; Wh/km below ``otd`` on every shared cycle and every built-in route;
3. lane change mu 0.55 / 40 km/h: yaw-rate RMSE <= 0.75 x ``otd``'s, energy <= ``otd``'s,
   speed RMSE <= 1 km/h, peak sideslip <= ``otd``'s; on every built-in route yaw-rate RMSE
   and Wh/km both below ``otd``'s;
4. against the best constant of its own structure (issue 24 item 4): whole NEDC and WLTC
   Wh/km <= 0.99 x its; lane change yaw-rate RMSE <= 0.9 x its; each route Wh/km <= its.

``--with-dp`` adds the ``dp`` oracle (it knows the whole trace: labelled as such) on NEDC
and WLTC and the share of its saving each policy reaches.

``--reuse JSON`` takes the cells of an earlier judge.json as they are (row, agent; row,
recipe, constant) and runs only the missing ones; with ``--only`` the rows of that file
outside the selection are kept as they are. A policy's cell without its recorded outputs, or
a manoeuvre cell without ``energy_kJ_ke``, runs again (the runs are deterministic: the same
figures, now complete). ``--skip-missing`` runs nothing and lists the missing cells.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from otd_gym.metrics import J2951_KEYS
from otd_gym.scenario_table import Scenario, scenarios

ROOT = Path(__file__).resolve().parents[1]
SHARED_CYCLES = ROOT.parent / "shared" / "data" / "cycles"
LANE_CHANGE = "lane_change_mu055"
DEFAULT_RUNS = ROOT / "agents" / "trained" / "generalist"
ROUTE_ROWS = ("route_urban", "route_rural", "route_motorway")
TRACE_ROWS = ("nedc", "cycle_", "shared_", "route_")  # rows with a speed trace
#: the rows of the floors of issue 24 item 4 (and every built-in route, ``route_*``): the
#: constants of the action box run there on a grid, elsewhere at the corners and the centre
FLOOR_ROWS = ("nedc", "shared_wltc_3b", LANE_CHANGE)
CYCLE_FLOOR_ROWS = ("nedc", "shared_wltc_3b")
#: the rows of the ablation section, where an ablated structure's constants run (corners and centre)
ABLATION_ROWS = (*FLOOR_ROWS, *ROUTE_ROWS)
GRID = 5  # points per axis of the constants' grid on the floor rows
GRID_MAX_OUTPUTS = 2  # the grid only for recipes with at most this many outputs
BOUND_TOL = 0.05  # an output within this of a bound of its box "sits at the bound"
CONST_LABEL = "constant (no learning)"


def rows(cycle_dir: Path = SHARED_CYCLES) -> list[Scenario]:
    """The judged rows: the scenario table's and the shared cycles, all with the look-ahead."""
    out = [replace(sc, env_kwargs={**sc.env_kwargs, "preview": True}) for sc in scenarios()]
    if cycle_dir.is_dir():
        for c in sorted(cycle_dir.glob("*.csv")):
            out.append(Scenario(f"shared_{c.stem}", f"whole {c.stem} (shared/data/cycles), mu 0.8, regen",
                                "otd_gym/EVCycle-v0", {"cycle": str(c), "preview": True}, ()))
    return out


def is_floor_row(row: str) -> bool:
    return row in FLOOR_ROWS or row.startswith("route_")


def is_trace_row(row: str) -> bool:
    return row.startswith(TRACE_ROWS)


def cell_kept(row: str, m: dict[str, Any], trace: bool = True) -> bool:
    """Whether a cell kept control (not terminated) and, on a speed-trace row where the trace is
    asked of it (``trace``; floor 1 asks it where ``otd`` keeps it), the trace."""
    return not m.get("terminated") and (not trace or not is_trace_row(row) or m.get("trace_valid") is True)


def _num(m: dict[str, Any] | None, key: str) -> float:
    v = (m or {}).get(key)
    return float("nan") if v is None else float(v)


def _key(v: float) -> float:
    """A figure as a sort key: NaN last."""
    return v if math.isfinite(v) else math.inf


# ---------------------------------------------------------------- the constants of the box

def recipe_of(policy: str) -> str:
    """``sac_gripnoke-seed0`` -> ``sac_gripnoke``."""
    return policy.rsplit("-seed", 1)[0]


def constant_set(low: Sequence[float], high: Sequence[float], floor_row: bool,
                 grid: int = GRID) -> list[tuple[float, ...]]:
    """The constants a recipe with the action box ``[low, high]`` drives on a row: every corner
    and the centre; on a floor row (``floor_row``) also the ``grid``-point grid per axis when
    the box has at most :data:`GRID_MAX_OUTPUTS` outputs. Corners and centre first, no repeats."""
    lo, hi = np.asarray(low, float).ravel(), np.asarray(high, float).ravel()
    pts: list[Sequence[float]] = [list(c) for c in itertools.product(*zip(lo, hi))] + [list((lo + hi) / 2)]
    if floor_row and lo.size <= GRID_MAX_OUTPUTS:
        pts += [list(c) for c in itertools.product(*(np.linspace(a, b, grid) for a, b in zip(lo, hi)))]
    # rounded (a grid point is the corner it lands on) and -0.0 as 0.0
    return list(dict.fromkeys(tuple(round(float(v), 6) + 0.0 for v in c) for c in pts))


def constant_key(c: Sequence[float]) -> str:
    """The constant as its cell's name: ``(-1,0.5)`` (what ``--agent-kwargs constant=`` takes)."""
    return "(" + ",".join(f"{float(v) + 0.0:g}" for v in c) + ")"


def _spec(model_zip: str | Path) -> Any:
    from agents.policy import run_files
    from agents.run_config import RunConfig

    return RunConfig.load(run_files(model_zip)[0]).residual_spec


def _structure(spec: Any, whole: bool = False) -> str:
    if whole:
        spec = replace(spec, without=())
    return repr(spec) if spec.active else "raw torques"


def structure_of(model_zip: str | Path, whole: bool = False) -> str:
    """What a constant of a run drives, as a key: its residual (scale, mode, hold, keeper gain,
    the parts taken out; raw torques where there is none); ``whole``: the same with every part
    in (the recipe an ablation takes a part out of). Recipes of one structure share their
    constants' cells (a constant never reads the weights or the observation's normalisation)."""
    return _structure(_spec(model_zip), whole)


def ablated_parts(model_zip: str | Path) -> tuple[str, ...]:
    """The hand-made parts a run was trained without (``train.py --residual-without``)."""
    return tuple(_spec(model_zip).without)


def recipe_box(model_zip: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """The bounds of a run's policy output (its action box), read from its config."""
    from agents.policy import policy_spaces, run_files
    from agents.run_config import RunConfig

    run_dir, _ = run_files(model_zip)
    cfg = RunConfig.load(run_dir)
    env = None
    if not cfg.residual_spec.active:  # raw torques: the env's own action box
        import gymnasium as gym

        import otd_gym  # noqa: F401 (registers the envs)

        env = gym.make(cfg.env, **cfg.env_kwargs)
    try:
        box = policy_spaces(cfg, env)[1]
    finally:
        if env is not None:
            env.close()
    return np.asarray(box.low, float).ravel(), np.asarray(box.high, float).ravel()


#: the distance a cycle floor allows against the trace's (floor 2: within 0.5 %), which a constant
#: must keep too to be the best of its structure on that cycle
DISTANCE_TOL = 0.005


def keeps_distance(m: dict[str, Any] | None, trace_km: float | None) -> bool:
    """Whether the episode ``m`` drove within :data:`DISTANCE_TOL` of the trace's distance
    ``trace_km`` (False where it is unknown)."""
    return trace_km is not None and abs(_num(m, "distance_km") / trace_km - 1.0) <= DISTANCE_TOL


def criterion(row: str, trace_km: float | None = None) -> str:
    if is_trace_row(row):
        return ("lowest Wh/km among the constants that keep control and the trace"
                + (f", distance within {100 * DISTANCE_TOL:g} % of the trace's" if trace_km else ""))
    return "lowest yaw-rate RMSE among the constants that keep control with energy_kJ_ke <= otd's"


def best_constant(row: str, cells: dict[str, dict[str, Any]], otd: dict[str, Any] | None,
                  trace_km: float | None = None) -> dict[str, Any]:
    """The best of a recipe's constants on ``row`` by the row's own criterion.

    ``cells``: constant key -> metrics. Cycles and routes (a speed trace): the lowest Wh/km
    among those that keep control and the trace, and where the trace's distance ``trace_km`` is
    given (the cycles of floor 2), drive within :data:`DISTANCE_TOL` of it, as the floor asks of a
    policy: a constant that drives short does not set the bar. Manoeuvres: the lowest yaw-rate RMSE among
    those that keep control with ``energy_kJ_ke`` <= ``otd``'s (any, where otd's is unknown);
    ``lowest_energy`` names the constant of the lowest ``energy_kJ_ke`` beside it. ``best`` is
    None where no constant qualifies."""
    alive = {k: m for k, m in cells.items() if not m.get("terminated")}
    out: dict[str, Any] = {"criterion": criterion(row, trace_km), "run": len(cells)}
    if is_trace_row(row):
        ok = {k: m for k, m in alive.items()
              if m.get("trace_valid") is True and (not trace_km or keeps_distance(m, trace_km))}
        out["best"] = min(ok, key=lambda k: _key(_num(ok[k], "wh_per_km")), default=None)
    else:
        ref = _num(otd, "energy_kJ_ke")
        ok = {k: m for k, m in alive.items() if not math.isfinite(ref) or _num(m, "energy_kJ_ke") <= ref}
        out["best"] = min(ok, key=lambda k: _key(_num(ok[k], "yaw_rate_rmse")), default=None)
        out["lowest_energy"] = min(alive, key=lambda k: _key(_num(alive[k], "energy_kJ_ke")), default=None)
    out["eligible"] = len(ok)
    return out


def bound_share(outputs: Any, low: Sequence[float], high: Sequence[float], tol: float = BOUND_TOL) -> dict[str, Any]:
    """Per output of a policy, the share of steps within ``tol`` of the low and of the high bound
    of its box (``outputs``: one row per step)."""
    lo, hi = np.asarray(low, float).ravel(), np.asarray(high, float).ravel()
    a = np.asarray(outputs, float).reshape(-1, lo.size)
    if not len(a):
        return {"steps": 0, "low": [None] * lo.size, "high": [None] * lo.size, "tol": tol}
    return {"steps": int(len(a)), "low": [float(x) for x in (a <= lo + tol).mean(axis=0)],
            "high": [float(x) for x in (a >= hi - tol).mean(axis=0)], "tol": tol}


# ---------------------------------------------------------------- one cell

@functools.lru_cache(maxsize=1)
def _scenarios() -> dict[str, Scenario]:
    return {sc.name: sc for sc in rows()}


def drive(agent: str, env: Any, constant: Sequence[float] | None = None, record: bool = False,
          on_step: Any = None, seed: int = 0) -> tuple[dict[str, Any], np.ndarray]:
    """One deterministic episode (from ``reset(seed)``; the judge's cells use 0) of ``agent`` on
    ``env`` (left open): its metrics (the episode's, the manoeuvre's and ``terminated``) and, with
    ``record``, the policy's own outputs, one row per step, with their ``bound_share`` in the
    metrics (empty without). ``constant``: the ablation of a policy's learning; ``on_step``:
    :func:`otd_gym.rollout.rollout`'s hook. An agent with no output of its own to record is a
    ValueError."""
    from otd_gym.agent_registry import make_agent
    from otd_gym.rollout import rollout

    pol = make_agent(agent, env, **({} if constant is None else {"constant": [float(c) for c in constant]}))
    outs: list[np.ndarray] = []
    if record:
        if not hasattr(pol, "on_output"):
            raise ValueError(f"{agent!r} is not a trained policy (no output to observe); allowed: a train.py "
                             "run folder or its model.zip")
        pol.on_output = outs.append
    episode = rollout(pol, env, seed=seed, on_step=on_step)
    metrics: dict[str, Any] = dict(episode.metrics)
    metrics.update(episode.manoeuvre_metrics)
    metrics["terminated"] = episode.terminated
    if record:
        box = pol.model.action_space
        metrics["bound_share"] = bound_share(outs, box.low, box.high)
    return metrics, (np.asarray(outs, float).reshape(len(outs), -1) if outs else np.zeros((0, 0)))


def run_cell(row: str, agent: str, constant: Sequence[float] | None = None, record: bool = False) -> dict[str, Any]:
    """One deterministic episode (seed 0) of ``agent`` on ``row`` (the scenario table's
    ``run_one`` without its series): its metrics (JSON-ready). ``constant``: the ablation of a
    policy's learning; ``record``: add ``bound_share`` from the policy's own outputs (:func:`drive`)."""
    import gymnasium as gym

    from otd_gym.evaluate import to_jsonable

    sc = _scenarios()[row]
    env = gym.make(sc.env_id, **sc.env_kwargs)
    if sc.wrapper is not None:
        env = sc.wrapper(env)
    try:
        metrics, _ = drive(agent, env, constant, record)
    finally:
        env.close()
    return to_jsonable(metrics)


#: the e-horizon reference beside the whole-trace dp: a dp that knows the next PREVIEW_S of the trace
PREVIEW_S = 20.0
PREVIEW_LABEL = f"dp (preview {PREVIEW_S:g} s)"


def run_dp(row: str, horizon_s: float | None = None) -> dict[str, Any]:
    """The whole-trace dp (an oracle) or, with ``horizon_s``, the receding-horizon dp that
    knows only the next ``horizon_s`` of the trace (labelled preview, not an oracle)."""
    from otd_gym.evaluate import evaluate, to_jsonable

    kw = {"cycle": "nedc"} if row == "nedc" else {"cycle": str(SHARED_CYCLES / "wltc_3b.csv")}
    if horizon_s is None:
        return to_jsonable({**evaluate("dp", "otd_gym/EVCycle-v0", {**kw, "preview": True})["mean"], "oracle": True})
    m = evaluate("dp", "otd_gym/EVCycle-v0", {**kw, "preview": True}, agent_kwargs={"horizon_s": horizon_s})["mean"]
    return to_jsonable({**m, "preview_s": horizon_s})


def _do(job: tuple) -> dict[str, Any]:
    """A job of the judge (a pickled tuple, for a worker process)."""
    kind, row = job[0], job[1]
    if kind == "dp":
        return run_dp(row, job[4])
    if kind == "cell":
        return run_cell(row, job[3], record=job[4])
    return run_cell(row, job[3], constant=job[4])  # "const"


# ---------------------------------------------------------------- the floors

def floors(res: dict[str, dict[str, dict[str, Any]]], policy: str, trace_km: dict[str, float],
           best: dict[str, dict[str, Any]] | None = None) -> list[dict[str, Any]]:
    """The floors of the issue for one policy: a list of ``{floor, row, ok, detail}``.
    ``best``: row -> metrics of the best constant of the policy's recipe (floor 4). Rows
    without otd's or the policy's cell are left out."""
    out: list[dict[str, Any]] = []
    res = {row: runs for row, runs in res.items() if "otd" in runs and policy in runs}

    def add(floor: str, row: str, ok: bool, detail: str) -> None:
        out.append({"floor": floor, "row": row, "ok": bool(ok), "detail": detail})

    for row, runs in res.items():
        otd, pol = runs["otd"], runs[policy]
        if otd.get("terminated"):
            continue
        add("1 control and trace", row, cell_kept(row, pol, trace=otd.get("trace_valid") is True),
            f"terminated {pol.get('terminated')}, trace_valid {pol.get('trace_valid')}")
    for row in CYCLE_FLOOR_ROWS:  # issue 24 item 4: Wh/km <= 0.97 x otd's, distance within 0.5 %
        if row not in res:
            continue
        otd, pol = res[row]["otd"], res[row][policy]
        r = _num(pol, "wh_per_km") / _num(otd, "wh_per_km")
        dist = _num(pol, "distance_km") / trace_km[row] - 1.0 if row in trace_km else float("nan")
        kept = pol.get("trace_valid") is True and keeps_distance(pol, trace_km.get(row))
        add("2 cycle Wh/km <= 0.97 x otd", row, r <= 0.97 and kept,
            f"Wh/km x{r:.4f} of otd, trace_valid {pol.get('trace_valid')}, distance {100 * dist:+.2f} %")
    for row, runs in res.items():
        if row.startswith(("shared_", "route_")):
            otd, pol = runs["otd"], runs[policy]
            rel = _num(pol, "wh_per_km") / _num(otd, "wh_per_km") - 1.0
            add("2 Wh/km below otd", row, rel < 0,
                f"Wh/km {_num(pol, 'wh_per_km'):.2f} vs {_num(otd, 'wh_per_km'):.2f} ({100 * rel:+.2f} %)")
    if LANE_CHANGE in res:
        otd, pol = res[LANE_CHANGE]["otd"], res[LANE_CHANGE][policy]
        y = _num(pol, "yaw_rate_rmse") / _num(otd, "yaw_rate_rmse")
        e = _num(pol, "energy_kJ_ke") / _num(otd, "energy_kJ_ke")  # ending slower is no saving
        ok = (y <= 0.75 and e <= 1.0 and _num(pol, "speed_rmse_kmh") <= 1.0
              and _num(pol, "max_abs_sideslip_rad") <= _num(otd, "max_abs_sideslip_rad"))
        add("3 lane change yaw and energy", LANE_CHANGE, ok,
            f"yaw RMSE x{y:.3f} of otd, energy_kJ_ke x{e:.4f}, speed RMSE {_num(pol, 'speed_rmse_kmh'):.2f} km/h, "
            f"sideslip {_num(pol, 'max_abs_sideslip_rad'):.4f} vs {_num(otd, 'max_abs_sideslip_rad'):.4f} rad")
    for row in ROUTE_ROWS:
        if row in res:
            otd, pol = res[row]["otd"], res[row][policy]
            ok = (_num(pol, "yaw_rate_rmse") < _num(otd, "yaw_rate_rmse")
                  and _num(pol, "wh_per_km") < _num(otd, "wh_per_km"))
            add("3 route yaw and Wh/km", row, ok, f"yaw RMSE {_num(pol, 'yaw_rate_rmse'):.5f} vs "
                f"{_num(otd, 'yaw_rate_rmse'):.5f}, Wh/km {_num(pol, 'wh_per_km'):.2f} vs {_num(otd, 'wh_per_km'):.2f}")
    for row, c in (best or {}).items():
        if row not in res or c is None:
            continue
        pol = res[row][policy]
        if row in CYCLE_FLOOR_ROWS or row.startswith("route_"):
            factor = 0.99 if row in CYCLE_FLOOR_ROWS else 1.0
            r = _num(pol, "wh_per_km") / _num(c, "wh_per_km")
            add("4 beats the best constant", row, r <= factor,
                f"Wh/km {_num(pol, 'wh_per_km'):.2f} vs the constant's {_num(c, 'wh_per_km'):.2f} (x{r:.4f}, "
                f"needs <= {factor:g})")
        elif row == LANE_CHANGE:
            r = _num(pol, "yaw_rate_rmse") / _num(c, "yaw_rate_rmse")
            add("4 beats the best constant", row, r <= 0.9,
                f"yaw RMSE {_num(pol, 'yaw_rate_rmse'):.5f} vs the constant's {_num(c, 'yaw_rate_rmse'):.5f} "
                f"(x{r:.3f}, needs <= 0.9)")
    return out


# ---------------------------------------------------------------- the report

def _dp_rows(res: dict[str, Any], agents: list[str], best: dict[str, dict[str, Any]]) -> list[str]:
    """The oracle's NEDC and WLTC figures and the share of its saving each agent reaches."""
    consts = sorted({r for cells in best.values() for r in cells})
    cols = [*(f"{r} {CONST_LABEL}" for r in consts), *agents]
    cols = [PREVIEW_LABEL, *cols]
    lines = ["", "## Against the `dp` energy limit [ORACLE: knows the whole trace]", "",
             f"Beside it `{PREVIEW_LABEL}`: the receding-horizon dp that knows only the next {PREVIEW_S:g} s "
             "of the trace, replanning every 1 s (what a car with that look-ahead can reach; not an oracle beyond "
             "it).", "",
             "| cycle | dp [kJ] | otd [kJ] | " + " | ".join(f"{a} [kJ] (share of dp's saving)" for a in cols) + " |",
             "|---|---|---|" + "---|" * len(cols)]
    for row in CYCLE_FLOOR_ROWS:
        if row not in res or "dp" not in res[row] or "otd" not in res[row]:
            continue
        dp = res[row]["dp"]
        e_otd = _num(res[row]["otd"], "energy_kJ")
        cells = []
        for a in cols:
            m = best.get(row, {}).get(a[: -len(CONST_LABEL) - 1]) if a.endswith(CONST_LABEL) else res[row].get(a)
            if m is None:
                cells.append("pending")
                continue
            e = _num(m, "energy_kJ")
            share = (e_otd - e) / (e_otd - _num(dp, "energy_kJ"))
            cells.append(f"{e:.2f} ({100 * share:.0f} %)")
        lines.append(f"| {row} | {_num(dp, 'energy_kJ'):.2f} | {e_otd:.2f} | " + " | ".join(cells) + " |")
    return lines


def _fig(row: str, m: dict[str, Any] | None) -> str:
    """A row's own figures: Wh/km / km / yaw RMSE on a trace, energy_kJ_ke / yaw RMSE / peak
    sideslip / energy_kJ on a manoeuvre."""
    if m is None:
        return "pending"
    dag = " †" if m.get("terminated") else ""
    if is_trace_row(row):
        tv = " ✓" if m.get("trace_valid") else " ✗"
        return (f"{_num(m, 'wh_per_km'):.2f} / {_num(m, 'distance_km'):.4f} / {_num(m, 'yaw_rate_rmse'):.5f}"
                + tv + dag)
    return (f"{_num(m, 'energy_kJ_ke'):.2f} / {_num(m, 'yaw_rate_rmse'):.5f} / {_num(m, 'max_abs_sideslip_rad'):.4f}"
            f" / {_num(m, 'energy_kJ'):.2f}" + dag)


def _ablation_rows(res: dict[str, dict[str, Any]], policies: dict[str, str],
                   ablations: dict[str, tuple[tuple[str, ...], str | None]], verdicts: dict[str, list[dict[str, Any]]],
                   trace_km: dict[str, float], best: dict[str, dict[str, Any]] | None = None,
                   same: dict[str, list[str]] | None = None,
                   choice: dict[str, dict[str, Any]] | None = None) -> list[str]:
    """JUDGE.md's ablation section (issue 24 item 5): each recipe trained without some of its
    hand-made parts, seed by seed, and the best constant of its own structure (``best``: row ->
    recipe -> its metrics, with ``constant``; ``choice``: row -> recipe -> :func:`best_constant`),
    beside the seeds of the whole recipe."""
    best, same, choice = best or {}, same or {}, choice or {}

    def cell(row: str, name: str, kind: str) -> str:
        if name.endswith(CONST_LABEL):
            recipe = name[: -len(CONST_LABEL) - 1]
            m = best.get(row, {}).get(recipe)
            if m is None:
                return "none qualifies" if recipe in choice.get(row, {}) else "–"
            return cell_of(row, m, kind) + f" {m['constant']}"
        m = res.get(row, {}).get(name)
        if m is None:
            return "–"
        return cell_of(row, m, kind)

    def cell_of(row: str, m: dict[str, Any], kind: str) -> str:
        dag = " †" if m.get("terminated") else ""
        if kind == "cycle":
            d = (f", {100 * (_num(m, 'distance_km') / trace_km[row] - 1):+.2f} %" if row in trace_km else "")
            return f"{_num(m, 'wh_per_km'):.2f}{d}" + ("" if m.get("trace_valid") else " ✗") + dag
        if kind == "route":
            return f"{_num(m, 'wh_per_km'):.2f} / {_num(m, 'yaw_rate_rmse'):.5f}" + dag
        return (f"{_num(m, 'energy_kJ_ke'):.2f} / {_num(m, 'yaw_rate_rmse'):.5f} / "
                f"{_num(m, 'max_abs_sideslip_rad'):.4f}" + dag)

    def lost(name: str) -> str:
        if name.endswith(CONST_LABEL):
            return "best of the corners and the centre"
        v = [x for x in verdicts.get(name, []) if x["floor"] == "1 control and trace"]
        bad = [x["row"] for x in v if not x["ok"]]
        return f"{len(v) - len(bad)}/{len(v)}" + (f" ({', '.join(bad)})" if bad else "")

    md = ["", "## Ablations: the recipe trained without a hand-made part", "",
          "Each ablation is the recipe trained with the same command plus `--residual-without PART` and judged "
          "on the same rows; beside it the whole recipe's seeds. Rows kept: control and trace kept where otd keeps "
          "them (floor 1). Beside each ablation's seeds, the best constant of its own structure (the part taken "
          f"out too; `{CONST_LABEL}`, per row by the row's own criterion, among the corners and the centre of its "
          "box; the constant after the figures). Cycles: Wh/km, distance against the trace's; routes: Wh/km / "
          "yaw-rate RMSE [rad/s]; lane change μ 0.55: energy_kJ_ke [kJ] / yaw-rate RMSE [rad/s] / peak sideslip "
          "[rad].", "",
          "| policy | without | rows kept | whole NEDC | whole WLTC 3b | lane change μ 0.55 | route urban | "
          "route rural | route motorway |", "|---|---|---|---|---|---|---|---|---|"]
    done: set[str] = set()
    for recipe, (parts, base) in ablations.items():
        names = ([] if base is None or base in done else [p for p in policies if recipe_of(p) == base]) + \
            [p for p in policies if recipe_of(p) == recipe]
        # the structure's constant once, after the first of its recipes (they share the cells)
        if not done & set(same.get(recipe, [recipe])) and any(recipe in c for c in choice.values()):
            names.append(f"{recipe} {CONST_LABEL}")
        done.add(recipe)
        if base is not None:
            done.add(base)
        for name in names:
            w = "–" if recipe_of(name) == base else ", ".join(parts)
            md.append(f"| {name} | {w} | {lost(name)} | {cell('nedc', name, 'cycle')} | "
                      f"{cell('shared_wltc_3b', name, 'cycle')} | {cell(LANE_CHANGE, name, 'lane')} | "
                      + " | ".join(cell(r, name, "route") for r in ROUTE_ROWS) + " |")
    md.append("")
    rows = (("nedc", "cycle"), ("shared_wltc_3b", "cycle"), (LANE_CHANGE, "lane"))
    md.append("otd: " + "; ".join(f"{r} {cell(r, 'otd', k)}" for r, k in rows))
    return md


def _share_cell(bs: dict[str, Any] | None) -> str:
    if not bs:
        return "pending"
    if not bs.get("steps"):
        return "no steps"
    return ", ".join(f"a{i} {100 * lo:.1f} / {100 * hi:.1f}" for i, (lo, hi) in enumerate(zip(bs["low"], bs["high"])))


def report(res: dict[str, dict[str, Any]], consts: dict[str, dict[str, dict[str, Any]]], *,
           baselines: list[str], policies: dict[str, str], recipes: dict[str, Any], runs_dir: Path,
           cmd: str, seconds: float, pending: list[tuple], with_dp: bool, argv_note: str = "",
           same: dict[str, list[str]] | None = None,
           ablations: dict[str, tuple[tuple[str, ...], str | None]] | None = None) -> tuple[str, dict]:
    """JUDGE.md's text and judge.json's object from the cells there are (``pending``: the jobs
    not run yet; ``same``: recipe -> the recipes of its structure, which share its constants;
    ``ablations``: recipe -> (the parts it was trained without, the whole recipe judged beside it))."""
    from otd_gym.scenarios.cycles import load_cycle

    same = same or {}
    ablations = ablations or {}

    trace_km = {"nedc": load_cycle("nedc").distance_km}
    if (SHARED_CYCLES / "wltc_3b.csv").is_file():
        trace_km["shared_wltc_3b"] = load_cycle(SHARED_CYCLES / "wltc_3b.csv").distance_km
    choice: dict[str, dict[str, dict[str, Any]]] = {}  # row -> recipe -> best_constant(...)
    best: dict[str, dict[str, Any]] = {}  # row -> recipe -> metrics of its best constant
    for row, by_recipe in consts.items():
        for recipe, cells in by_recipe.items():
            if not cells:
                continue
            ch = best_constant(row, cells, res.get(row, {}).get("otd"), trace_km.get(row))
            choice.setdefault(row, {})[recipe] = ch
            if ch["best"] is not None:
                best.setdefault(row, {})[recipe] = {**cells[ch["best"]], "constant": ch["best"]}
    planners = [b for b in baselines if b.startswith("planner")]  # no RL, judged as the policies are
    verdicts = {name: floors(res, name, trace_km,
                             {r: b.get(recipe_of(name)) for r, b in best.items()} if name in policies else None)
                for name in [*planners, *policies]}
    md = ["# The generalist against OTD", "",
          f"Generated by `{cmd.strip()}` ({seconds:.0f} s). One deterministic episode per cell "
          "(seed 0), the same env and the look-ahead observation (`preview=True`) for every agent; a "
          "terminated run (loss of control) is marked †. Each cell is the one `python -m otd_gym evaluate "
          "--agent AGENT --env ENV --env-kwargs ... preview=true` prints; a constant's is the one "
          "`--agent RUN/model.zip --agent-kwargs constant=A0,A1` prints." + argv_note, "",
          "## Policies", "", "| policy | algo | acts as | steps | training [min] |", "|---|---|---|---|---|"]
    for name, zip_path in policies.items():
        cfg = json.loads((Path(zip_path).parent / "config.json").read_text())
        mode = f"residual on OTD, mode `{cfg.get('residual_mode')}`" if cfg.get("residual", 0) else "raw torques"
        if cfg.get("residual", 0) and cfg.get("residual_hold", 1) > 1:
            mode += f", one decision per {cfg['residual_hold']} control steps"
        if cfg.get("residual_without"):
            mode += f", without {', '.join(cfg['residual_without'])}"
        ke = cfg.get("ke_shaping", False)
        mode += " (trained without kinetic-energy shaping)" if not ke else ""
        md.append(f"| {name} | {cfg['algo']} | {mode} | {cfg.get('timesteps', 0):,} | "
                  f"{float(cfg.get('train_minutes', 0.0)):.1f} |")
    if "planner" in baselines:
        md += ["", "`planner` is no RL policy: OTD driving the speed profile of `agents.planner` (a network "
               "fitted to the dp oracle's profiles on NEDC windows and synthetic cycles, reading the look-ahead "
               "only); the residual's plan modes learn on top of it."]
    if "planner-coast" in baselines:
        md += ["", "`planner-coast` is no RL policy either: `planner` with the coast head of "
               "`agents/trained/generalist/planner-coast` (all four motors idle where the dp would coast and the "
               "coast guard holds); mode `plan+yaw-grip`, the reported generalist's, learns on top of it."]
    if runs_dir.resolve() == DEFAULT_RUNS.resolve():
        md += ["", "These are the seeds of the reported recipes (SAC and PPO on one structure, `python train.py "
               "--algo ALGO --env otd_gym/EVMixture-v0 --seed K`); the recipes tried before them, their headline "
               "figures and the commit that holds their runs are in `docs/experiments.md`."]
    md += ["", "## Floors", "", "Floor 4 compares each seed with the best constant of its own structure "
           "(next section) on the rows where that constant has run.", "",
           "| policy | floor | rows passed | failed rows |", "|---|---|---|---|"]
    for name, v in verdicts.items():
        for floor in dict.fromkeys(x["floor"] for x in v):
            items = [x for x in v if x["floor"] == floor]
            bad = [f"{x['row']} ({x['detail']})" for x in items if not x["ok"]]
            md.append(f"| {name} | {floor} | {sum(x['ok'] for x in items)}/{len(items)} | "
                      f"{'; '.join(bad) if bad else '–'} |")
    for recipe, (zip_path, low, high) in recipes.items():
        if recipe in ablations:
            continue
        seeds = [p for p in policies if recipe_of(p) == recipe]
        box = " × ".join(f"[{a:g}, {b:g}]" for a, b in zip(low, high))
        md += ["", f"## {recipe}: {CONST_LABEL} beside the seeds", "",
               f"The recipe's own structure with the policy's output replaced by a constant of its action box "
               f"{box} (`python -m otd_gym evaluate --agent {_rel(Path(zip_path))} "
               f"--env ENV --env-kwargs ... preview=true --agent-kwargs constant=A0,A1`): the corners and the centre "
               f"on every row, the {GRID}-point grid per axis on the floor rows"
               + (f" (the same cells as {', '.join(r for r in same[recipe] if r != recipe)}'s: one structure)"
                  if len(same.get(recipe, ())) > 1 else "") + ". The best by the row's own criterion: "
               "on a cycle or a route the lowest Wh/km among the constants that keep control and the trace; on a "
               "manoeuvre the lowest yaw-rate RMSE among those that keep control with `energy_kJ_ke` (battery energy "
               "plus the kinetic energy short of the trace's end speed) <= otd's, and beside it the constant of the "
               "lowest `energy_kJ_ke`.", "",
               "Cycles and routes: Wh/km / distance [km] / yaw-rate RMSE [rad/s] / trace valid. Manoeuvres: "
               "energy_kJ_ke [kJ] / yaw-rate RMSE [rad/s] / peak sideslip [rad] / energy [kJ].", "",
               "| row | constants run (eligible) | best constant (no learning) | lowest energy_kJ_ke constant | "
               + " | ".join(seeds) + " | otd |", "|---|---|---|---|" + "---|" * len(seeds) + "---|"]
        for row, runs in res.items():
            ch = choice.get(row, {}).get(recipe)
            if ch is None:
                continue
            cells = consts[row][recipe]
            b = "none qualifies" if ch["best"] is None else f"{ch['best']}: {_fig(row, cells[ch['best']])}"
            le = ch.get("lowest_energy")
            low_e = "–" if le is None else f"{le}: {_fig(row, cells[le])}"
            md.append(f"| {row} | {ch['run']} ({ch['eligible']}) | {b} | {low_e} | "
                      + " | ".join(_fig(row, runs.get(s)) for s in seeds) + f" | {_fig(row, runs.get('otd'))} |")
        md += ["", f"### {recipe}: the seeds' outputs at the bounds of the action box", "",
               f"Per seed and output a*i*, the share of steps [%] at which the policy's own output (before the "
               f"residual maps it onto the car) is within {BOUND_TOL:g} of the low / the high bound of its box.", "",
               "| row | " + " | ".join(seeds) + " |", "|---|" + "---|" * len(seeds)]
        for row, runs in res.items():
            md.append(f"| {row} | " + " | ".join(_share_cell((runs.get(s) or {}).get("bound_share"))
                                                for s in seeds) + " |")
    if ablations:
        md += _ablation_rows(res, policies, ablations, verdicts, trace_km, best, same, choice)
    # one column per structure: recipes of one structure share their constants' cells
    const_cols: dict[str, str] = {}
    for r in recipes:
        if r in ablations or any(r in same.get(c, ()) for c in const_cols.values()):
            continue
        members = [m for m in same.get(r, [r]) if m in recipes and m not in ablations] or [r]
        const_cols[f"{' / '.join(members)} {CONST_LABEL}"] = r
    labels = [*baselines, *const_cols, *policies]
    md += ["", "## Every row", "", "Energy [kJ] / Wh/km (cycles and roads) or energy_kJ_ke [kJ] (manoeuvres: "
           "`ke` plus the kinetic energy short of the trace's end speed) / yaw-rate RMSE [rad/s] / trace valid "
           f"(cycles and roads). A {CONST_LABEL} column is the best constant of one structure's recipes on the row "
           "(the constant "
           "after its figures; none qualifies on a manoeuvre where none keeps control at otd's energy_kJ_ke or "
           "less).", "", "| row | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for row, runs in res.items():
        cells = []
        for a in labels:
            if a in const_cols:
                recipe = const_cols[a]
                m = best.get(row, {}).get(recipe)
                if m is None and recipe in choice.get(row, {}):
                    cells.append("none qualifies")
                    continue
            else:
                m = runs.get(a)
            if m is None:
                cells.append("pending")
                continue
            mid = f"{_num(m, 'wh_per_km'):.1f}" if is_trace_row(row) else f"ke {_num(m, 'energy_kJ_ke'):.2f}"
            tv = "" if not is_trace_row(row) else (" ✓" if m.get("trace_valid") else " ✗")
            cells.append(f"{_num(m, 'energy_kJ'):.2f} / {mid} / {_num(m, 'yaw_rate_rmse'):.4f}{tv}"
                         + (" †" if m.get("terminated") else "") + (f" {m['constant']}" if "constant" in m else ""))
        md.append(f"| {row} | " + " | ".join(cells) + " |")
    md += ["", "## Drive quality (SAE J2951) beside energy, whole NEDC", "",
           "| agent | energy [kJ] | er_pct | dr_pct | eer_pct | ascr_pct | iwr_pct | rmsse_kmh |",
           "|---|---|---|---|---|---|---|---|"]
    if "nedc" in res:
        for a in labels:
            m = best.get("nedc", {}).get(const_cols[a]) if a in const_cols else res["nedc"].get(a)
            if m is not None:
                md.append(f"| {a} | {_num(m, 'energy_kJ'):.2f} | "
                          + " | ".join(f"{_num(m, k):+.2f}" for k in J2951_KEYS) + " |")
    if with_dp:
        md += _dp_rows(res, planners + list(policies), best)
    if pending:
        count: dict[str, dict[str, int]] = {}
        for job in pending:
            kind = "constants" if job[0] == "const" else ("dp" if job[0] == "dp" else job[2])
            count.setdefault(job[1], {}).setdefault(kind, 0)
            count[job[1]][kind] += 1
        md += ["", "## Pending cells", "", f"{len(pending)} cells have not run yet (a constant's: left out above) or "
               "run again for what the judge now records (a policy's outputs, a manoeuvre's energy_kJ_ke: the cell "
               "above is the earlier judge's, the same figures without it); `python -m agents.judge --reuse "
               + _rel(runs_dir / "judge.json") + (" --with-dp" if with_dp else "") + "` runs them (and only them).", "",
               "| row | pending |", "|---|---|"]
        for row, c in count.items():
            md.append(f"| {row} | " + ", ".join(f"{k} ×{n}" for k, n in c.items()) + " |")
    md.append("")
    obj = {"command": cmd, "results": res, "constants": consts,
           "best_constants": choice, "floors": verdicts,
           "pending": [[j[0], j[1], j[2], constant_key(j[4]) if j[0] == "const" else None] for j in pending]}
    return "\n".join(md), obj


def _rel(p: Path) -> str:
    try:
        return str(p.resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


# ---------------------------------------------------------------- the command

def _executor(jobs: int) -> Any:
    """The worker processes of ``--jobs`` (spawned: each imports the project afresh)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", default=str(DEFAULT_RUNS))
    p.add_argument("--agents", default="otd,even,planner,planner-coast",
                   help="baselines beside the policies (otd first; planner: OTD on the speed profile "
                        "distilled from dp, agents.planner; planner-coast: the same with its coast head)")
    p.add_argument("--only", default=None, help="comma-separated row names (default: all); with --reuse the "
                                                "file's other rows are kept as they are")
    p.add_argument("--with-dp", action="store_true", help="add the dp oracle on NEDC and WLTC")
    p.add_argument("--no-constants", action="store_true",
                   help="run no constant of the recipes' action boxes (reused ones are still shown)")
    p.add_argument("--reuse", default=None, metavar="JSON",
                   help="a judge.json of an earlier run: its cells (row, agent; row, recipe, constant) are taken "
                        "as they are and only the missing ones run (the runs are deterministic)")
    p.add_argument("--rerun", default="", metavar="AGENTS",
                   help="comma-separated agents or policies whose cells run again despite --reuse "
                        "(one whose code or defaults changed); 'constants' for every constant's cell")
    p.add_argument("--skip-missing", action="store_true",
                   help="run nothing: write JUDGE.md/judge.json from the --reuse cells, listing the missing ones")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes for the cells (default 1: the cells run one after another here)")
    args = p.parse_args(argv)
    if args.jobs < 1:
        p.error(f"--jobs {args.jobs}: at least 1")
    old: dict[str, dict[str, Any]] = {}
    old_consts: dict[str, dict[str, dict[str, Any]]] = {}
    again = {a for a in args.rerun.split(",") if a}
    if args.reuse:
        data = json.loads(Path(args.reuse).read_text())
        old, old_consts = data["results"], data.get("constants", {})
    runs_dir = Path(args.runs)
    policies = {d.name: str(d / "model.zip") for d in sorted(runs_dir.glob("*-seed*")) if (d / "model.zip").is_file()}
    if not policies:
        p.error(f"--runs {runs_dir}: no <algo>-seed<k>/model.zip there")
    baselines = [a for a in args.agents.split(",") if a]
    if baselines[:1] != ["otd"]:
        p.error(f"--agents {args.agents!r}: the first agent must be otd (the floors are against it)")
    # one set of constants per structure, run on the first seed of its first recipe (the
    # weights are not used) and shown for every recipe of that structure
    recipes: dict[str, tuple[str, np.ndarray, np.ndarray]] = {}
    specs: dict[str, Any] = {}  # recipe -> its residual spec (config.json, read once)
    groups: dict[str, list[str]] = {}  # structure -> its recipes
    for name, zip_path in policies.items():
        if recipe_of(name) not in recipes:
            recipes[recipe_of(name)] = (zip_path, *recipe_box(zip_path))
            specs[recipe_of(name)] = _spec(zip_path)
            groups.setdefault(_structure(specs[recipe_of(name)]), []).append(recipe_of(name))
    same = {r: members for members in groups.values() for r in members}
    # an ablation (a recipe trained without some of its parts) is judged against its whole
    # recipe's seeds, not against constants of its own
    whole = {_structure(sp): r for r, sp in specs.items() if not sp.without}
    ablations = {r: (tuple(sp.without), whole.get(_structure(sp, whole=True)))
                 for r, sp in specs.items() if sp.without}
    scs = rows()
    known = [s.name for s in scs]
    if args.only:
        want = set(args.only.split(","))
        unknown = sorted(want - set(known))
        if unknown:
            p.error(f"--only: unknown rows {unknown}; allowed: {','.join(known)}")
        scs = [s for s in scs if s.name in want]
    selected = {s.name for s in scs}
    kept = [r for r in old if r not in selected] if args.only else []  # --only with --reuse: the others stay
    order = [r for r in known if r in selected or r in kept] + [r for r in kept if r not in known]
    res: dict[str, dict[str, Any]] = {r: dict(old[r]) if r in kept else {} for r in order}
    consts: dict[str, dict[str, dict[str, Any]]] = {r: {k: dict(v) for k, v in old_consts.get(r, {}).items()}
                                                    if r in kept else {} for r in order}
    jobs: list[tuple] = []
    for sc in scs:
        row, have = sc.name, old.get(sc.name, {})
        for label, agent in [(b, b) for b in baselines] + list(policies.items()):
            cell = have.get(label)
            # a cell of an older judge: the same figures, but without what the judge now records
            stale = cell is not None and ((label in policies and "bound_share" not in cell)
                                          or (not is_trace_row(row) and "energy_kJ_ke" not in cell))
            if cell is not None and label not in again:
                res[row][label] = cell  # shown until its rerun replaces it
            if cell is None or label in again or stale:
                jobs.append(("cell", row, label, agent, label in policies))
        for label, horizon in (("dp", None), (PREVIEW_LABEL, PREVIEW_S)):
            if label in have:
                res[row][label] = have[label]
            elif args.with_dp and row in CYCLE_FLOOR_ROWS:
                jobs.append(("dp", row, label, "dp", horizon))
        for members in groups.values():
            recipe = members[0]
            ablated = recipe in ablations  # its constants on the ablation rows only, no grid
            if ablated and row not in ABLATION_ROWS:
                continue
            zip_path, low, high = recipes[recipe]
            got = [old_consts.get(row, {}).get(r, {}) for r in members]
            redo = "constants" in again or any(r in again for r in members)
            for c in constant_set(low, high, is_floor_row(row) and not ablated):
                k = constant_key(c)
                cell = next((g[k] for g in got if k in g), None)
                if cell is not None and not redo:
                    for r in members:
                        consts[row].setdefault(r, {})[k] = cell
                elif not args.no_constants:
                    jobs.append(("const", row, recipe, zip_path, c))
    cmd = "python -m agents.judge " + " ".join(argv if argv is not None else sys.argv[1:])
    t0 = time.time()

    def write(pending: list[tuple]) -> str:
        note = "" if not kept else (f" Rows outside `--only` are the cells of `{_rel(Path(args.reuse))}` as they were.")
        md, obj = report(res, consts, baselines=baselines, policies=policies, recipes=recipes, runs_dir=runs_dir,
                         cmd=cmd, seconds=time.time() - t0, pending=pending, with_dp=args.with_dp, argv_note=note,
                         same=same, ablations=ablations)
        from otd_gym.evaluate import to_jsonable

        (runs_dir / "JUDGE.md").write_text(md)
        tmp = runs_dir / "judge.json.tmp"
        tmp.write_text(json.dumps(to_jsonable(obj), indent=1) + "\n")
        tmp.replace(runs_dir / "judge.json")
        return md

    def store(job: tuple, m: dict[str, Any], dt: float) -> None:
        kind, row, label = job[0], job[1], job[2]
        if kind == "const":
            for r in same[label]:
                consts[row].setdefault(r, {})[constant_key(job[4])] = m
            label = f"{label} constant={constant_key(job[4])}"
        else:
            res[row][label] = m
        print(f"  {row:24s} {label:40s} {dt:7.1f} s  energy {_num(m, 'energy_kJ'):.2f} kJ, ke "
              f"{_num(m, 'energy_kJ_ke'):.2f}, Wh/km {_num(m, 'wh_per_km'):.2f}, yaw {_num(m, 'yaw_rate_rmse'):.5f}"
              + (" †" if m.get("terminated") else "") + ("" if m.get("trace_valid", True) else " trace ✗"), flush=True)

    todo = [] if args.skip_missing else list(jobs)
    print(f"judge: {len(todo)} cells to run ({sum(j[0] == 'const' for j in todo)} constants), "
          f"{len(jobs) - len(todo)} left pending, {args.jobs} process(es)", flush=True)
    left = list(todo)
    if args.jobs == 1:
        for job in todo:
            t = time.time()
            m = _do(job)
            left.remove(job)
            store(job, m, time.time() - t)
            write(left)
    elif todo:
        from concurrent.futures import as_completed

        with _executor(args.jobs) as pool:
            t = time.time()
            futs = {pool.submit(_do, job): job for job in todo}
            for f in as_completed(futs):
                job = futs[f]
                left.remove(job)
                store(job, f.result(), time.time() - t)
                write(left)
    md = write(jobs if args.skip_missing else left)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
