"""The scenario table: every standard manoeuvre, road and fault, the drive cycles and the
built-in routes (``otd_gym/EVRoute-v0``), run with every agent (``python -m otd_gym
scenarios --agents otd,even,fwd[,MODEL...] --out DIR``).

Writes ``DIR/scenarios.md`` (one table: a row per scenario and headline metric, a column
per agent), ``DIR/scenarios.json`` (every metric of every run, with the command) and
``DIR/figures/<scenario>.png`` (yaw rate over time and the path, with the cones, for each
agent). Each run is one deterministic episode, seed 0, the same env for every agent.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import otd_gym  # noqa: F401  (registers the ids)
from otd_gym.agent_registry import make_agent
from otd_gym.rollout import rollout
from otd_gym.scenarios import manoeuvres as MN
from otd_gym.scenarios.cycles import BUILTIN_CYCLES, available_cycles, register_cycle_dir
from otd_gym.scenarios.routes import BUILTIN_ROUTES


@dataclass(frozen=True)
class Scenario:
    name: str
    what: str  # one line for the table
    env_id: str
    env_kwargs: dict[str, Any]
    headline: tuple[tuple[str, str, str], ...]  # (label, metric key, format)
    wrapper: Callable[[gym.Env], gym.Env] | None = None
    wrapper_text: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


_LC = (("yaw-rate RMSE [rad/s]", "yaw_rate_rmse", "{:.4f}"), ("peak sideslip [rad]", "max_abs_sideslip_rad", "{:.4f}"),
       ("speed RMSE [km/h]", "speed_rmse_kmh", "{:.2f}"))
_DLC = (("cones hit", "cone_hits", "{:d}"), ("gates missed", "missed_gates", "{:d}"),
        ("centre-line RMSE [m]", "centreline_rmse_m", "{:.3f}"),
        ("peak sideslip [rad]", "max_abs_sideslip_rad", "{:.4f}"))
_SWD = (("yaw ratio 1.0 s (<= 0.35)", "ratio_1s", "{:.3f}"), ("yaw ratio 1.75 s (<= 0.20)", "ratio_1_75s", "{:.3f}"),
        ("lateral 1.07 s [m] (>= 1.83)", "lateral_displacement_1_07s", "{:.2f}"), ("FMVSS 126 pass", "passed", "{}"))
_LINE = (("mean accel [m/s^2]", "mean_accel", "{:.2f}"), ("heading change [deg]", "heading_change_deg", "{:.2f}"),
         ("lateral drift [m]", "lateral_drift_m", "{:.2f}"))
_CYC = (("energy [Wh/km]", "wh_per_km", "{:.2f}"), ("trace valid", "trace_valid", "{}"))
_ROUTE = (*_CYC, ("yaw-rate RMSE [rad/s]", "yaw_rate_rmse", "{:.4f}"), ("path RMSE [m]", "path_rmse_m", "{:.3f}"),
          ("peak lateral accel [m/s^2]", "max_abs_lateral_accel_mps2", "{:.2f}"))
_ROUTE_WHAT = {
    "urban": "urban road: 90 degree turns of 12-25 m radius, stops, 50 km/h, mu 0.8",
    "rural": "rural road: curves of 80-400 m radius, 70-100 km/h, mu 0.8 with a wet stretch (0.5), hills up to 6 %",
    "motorway": "motorway: radii 1000-3000 m, 120-130 km/h, lane changes, mu 0.8",
}


def _fault(mode: str) -> Callable[[gym.Env], gym.Env]:
    from otd_gym.wrappers import MotorFault

    if mode == "zero":
        return lambda env: MotorFault(env, wheel="fl", at_s=1.0, remaining=0.0)
    return lambda env: MotorFault(env, wheel="fl", at_s=1.0, mode="stuck", stuck_at=1.0)


def scenarios(cycle_dirs: Sequence[str | Path] = ()) -> list[Scenario]:
    """The scenarios of the table; the cycles of the registered folders are added by name."""
    lc = "otd_gym/EVLaneChange-v0"
    brake = MN.StraightLine(speed_kmh=80.0, speed_end_kmh=10.0, accel=-4.0)
    accel = MN.StraightLine(speed_kmh=10.0, speed_end_kmh=80.0, accel=3.0)
    out = [
        Scenario("lane_change_mu055", "paper lane change, 40 km/h, mu 0.55", lc, {"mu": 0.55}, _LC),
        Scenario("lane_change_mu08", "paper lane change, 40 km/h, mu 0.8", lc, {"mu": 0.8}, _LC),
        Scenario("dlc_iso3888_1_60", "ISO 3888-1 double lane change, 60 km/h, dry",
                 "otd_gym/EVDoubleLaneChange-v0", {"speed_kmh": 60.0}, _DLC),
        Scenario("dlc_iso3888_1_80", "ISO 3888-1 double lane change, 80 km/h, dry",
                 "otd_gym/EVDoubleLaneChange-v0", {"speed_kmh": 80.0}, _DLC),
        Scenario("dlc_iso3888_1_60_wet", "ISO 3888-1 double lane change, 60 km/h, wet asphalt",
                 "otd_gym/EVDoubleLaneChange-v0", {"speed_kmh": 60.0, "mu": "wet_asphalt"}, _DLC),
        Scenario("obstacle_iso3888_2_60", "ISO 3888-2 obstacle avoidance, 60 km/h, dry",
                 "otd_gym/EVDoubleLaneChange-v0", {"standard": "iso3888-2", "speed_kmh": 60.0}, _DLC),
        Scenario("sine_with_dwell", "FMVSS 126 sine with dwell, 80 km/h, 6.5 x SIS(0.3 g), dry",
                 "otd_gym/EVSineWithDwell-v0", {}, _SWD),
        Scenario("step_steer", "ISO 7401 step steer 0.03 rad, 80 km/h, dry", lc,
                 {"manoeuvre": MN.StepSteer(), "mu": "dry_asphalt"},
                 (("response time 90 % [s]", "response_time", "{:.3f}"), ("overshoot [-]", "overshoot", "{:.3f}"),
                  ("steady yaw rate [rad/s]", "steady_yaw_rate", "{:.4f}"))),
        Scenario("steady_state_circular", "ISO 4138 constant steer 0.04 rad, 20-70 km/h, dry", lc,
                 {"manoeuvre": MN.SteadyStateCircular(), "mu": "dry_asphalt"},
                 (("understeer gradient [rad/(m/s^2)]", "understeer_gradient", "{:.2e}"),
                  ("max lateral accel [m/s^2]", "max_lateral_accel", "{:.2f}"))),
        Scenario("split_mu_brake", "braking 80-10 km/h at 4 m/s^2, dry left / snow right, no regen", lc,
                 {"manoeuvre": brake, "road": MN.Road.split("dry_asphalt", "snow"), "regen": False}, _LINE),
        Scenario("split_mu_accel", "acceleration 10-80 km/h at 3 m/s^2, dry left / snow right", lc,
                 {"manoeuvre": accel, "road": MN.Road.split("dry_asphalt", "snow")}, _LINE),
        Scenario("mu_step_brake", "braking 80-10 km/h at 4 m/s^2 onto ice at 30 m", lc,
                 {"manoeuvre": brake, "road": MN.Road.step(30.0, "dry_asphalt", "ice")}, _LINE),
        Scenario("fault_zero_lane_change", "lane change mu 0.8, FL motor fails (zero torque) at 1 s", lc,
                 {"mu": 0.8}, _LC, _fault("zero"), "MotorFault(wheel='fl', at_s=1.0, remaining=0.0)"),
        Scenario("fault_stuck_lane_change", "lane change mu 0.8, FL motor stuck at full torque at 1 s", lc,
                 {"mu": 0.8}, _LC, _fault("stuck"), "MotorFault(wheel='fl', at_s=1.0, mode='stuck', stuck_at=1.0)"),
        Scenario("nedc", "whole NEDC, mu 0.8, regen", "otd_gym/EVCycle-v0", {}, _CYC),
    ]
    for name in BUILTIN_ROUTES:  # every built-in road, along the trace built from it
        what = _ROUTE_WHAT.get(name, f"{name} road")
        out.append(Scenario(f"route_{name}", f"built-in {what}, regen", "otd_gym/EVRoute-v0",
                            {"route": name}, _ROUTE))
    for d in cycle_dirs:
        register_cycle_dir(d)
    for name in available_cycles():
        if name in BUILTIN_CYCLES or name == "random":
            continue
        out.append(Scenario(f"cycle_{name}", f"whole {name} (registered folder), mu 0.8, regen",
                            "otd_gym/EVCycle-v0", {"cycle": name}, _CYC))
    return out


def _label(agent: str) -> str:
    p = Path(agent)
    if p.suffix == ".zip":
        return f"{p.parent.name} ({p.parent.parent.name})"
    return agent


def run_one(sc: Scenario, agent: str, allow_env_mismatch: bool = False) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """One deterministic episode (seed 0): its metrics and its time series (with the
    scenario's ``cones`` where it has them)."""
    env = gym.make(sc.env_id, **sc.env_kwargs)
    if sc.wrapper is not None:
        env = sc.wrapper(env)
    try:
        is_model = Path(agent).suffix == ".zip" or Path(agent).is_dir()
        pol = make_agent(agent, env, allow_env_mismatch=True) if (is_model and allow_env_mismatch) else \
            make_agent(agent, env)
        keys = ("time_s", "yaw_rate", "yaw_rate_ref", "x_m", "y_m", "speed_mps")
        rows: dict[str, list[float]] = {k: [] for k in keys}

        def keep(step: int, obs: Any, action: Any, reward: float, info: Any) -> None:
            for k in keys:
                rows[k].append(float(info[k]))

        episode = rollout(pol, env, seed=0, on_step=keep)
        metrics: dict[str, Any] = dict(episode.metrics)
        metrics.update(episode.manoeuvre_metrics)
        metrics["terminated"] = episode.terminated
        series = {k: np.array(v, float) for k, v in rows.items()}
        if env.unwrapped.cones is not None:
            series["cones"] = env.unwrapped.cones
    finally:
        env.close()
    return metrics, series


def _cell(value: Any, fmt: str) -> str:
    if value is None:
        return "–"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, float) and not math.isfinite(value):
        return "–"
    if fmt == "{:d}":
        return str(int(value))
    return fmt.format(value)


def _figure(sc: Scenario, series: dict[str, dict[str, np.ndarray]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.5))
    for k, (agent, s) in enumerate(series.items()):
        if k == 0:
            ax1.plot(s["time_s"], s["yaw_rate_ref"], "k--", lw=1, label="reference (first agent's run)")
        ax1.plot(s["time_s"], s["yaw_rate"], lw=1.2, label=agent)
        ax2.plot(s["x_m"], s["y_m"], lw=1.2, label=agent)
    cones = next(iter(series.values())).get("cones")
    if cones is not None:
        ax2.plot(cones[:, 0], cones[:, 1], "^", color="tab:orange", ms=4, label="cones")
    ax1.set_xlabel("time [s]")
    ax1.set_ylabel("yaw rate [rad/s]")
    ax1.legend(fontsize=7)
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    ax2.legend(fontsize=7)
    ax1.set_title(sc.what, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run_table(agents: Sequence[str], out: Path, command: str, only: Sequence[str] | None = None,
              cycle_dirs: Sequence[str | Path] = (), progress: bool = True,
              env_kwargs: dict[str, Any] | None = None, allow_env_mismatch: bool = False) -> dict[str, Any]:
    """Run every scenario (or those named in ``only``) with every agent; write the outputs.
    ``env_kwargs`` are added to every scenario's env (e.g. ``{"preview": True}``);
    ``allow_env_mismatch``: trained models run on envs other than their own (with a warning)."""
    scs = scenarios(cycle_dirs)
    if env_kwargs:
        from dataclasses import replace

        scs = [replace(s, env_kwargs={**s.env_kwargs, **env_kwargs}) for s in scs]
    if only:
        known = {s.name for s in scs}
        bad = [n for n in only if n not in known]
        if bad:
            raise ValueError(f"scenario(s) {bad} unknown; allowed: {', '.join(sorted(known))}")
        scs = [s for s in scs if s.name in only]
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    result: dict[str, Any] = {"command": command, "agents": [_label(a) for a in agents], "scenarios": {}}
    for sc in scs:
        runs, series = {}, {}
        for agent in agents:
            t = time.time()
            metrics, s = run_one(sc, agent, allow_env_mismatch)
            metrics["wall_s"] = round(time.time() - t, 2)
            runs[_label(agent)] = metrics
            series[_label(agent)] = s
            if progress:
                print(f"  {sc.name:26s} {_label(agent):32s} {metrics['wall_s']:6.1f} s", flush=True)
        _figure(sc, series, out / "figures" / f"{sc.name}.png")
        kw = {k: (repr(v) if not isinstance(v, (int, float, str, bool)) else v) for k, v in sc.env_kwargs.items()}
        result["scenarios"][sc.name] = {"what": sc.what, "env_id": sc.env_id, "env_kwargs": kw,
                                        "wrapper": sc.wrapper_text or None, "runs": runs,
                                        "headline": [list(h) for h in sc.headline]}
    result["wall_s"] = round(time.time() - t0, 1)
    from otd_gym.evaluate import to_jsonable

    (out / "scenarios.json").write_text(json.dumps(to_jsonable(result), indent=1, allow_nan=False) + "\n")
    (out / "scenarios.md").write_text(markdown(result))
    return result


def markdown(result: dict[str, Any]) -> str:
    agents = result["agents"]
    lines = [
        "# Scenario table", "",
        f"Generated by `{result['command']}` ({result['wall_s']} s). One deterministic episode per cell "
        "(seed 0), the same env for every agent; `scenarios.json` holds every metric, "
        "`figures/` the yaw rate and path of each scenario. A terminated run (loss of control) is marked †.",
        "", "| scenario | metric | " + " | ".join(agents) + " |",
        "|---|---|" + "---|" * len(agents),
    ]
    for name, sc in result["scenarios"].items():
        for k, (label, key, fmt) in enumerate(sc["headline"]):
            cells = []
            for a in agents:
                m = sc["runs"][a]
                c = _cell(m.get(key), fmt)
                cells.append(c + (" †" if m.get("terminated") and k == 0 else ""))
            first = f"**{name}**: {sc['what']}" + (f" ({sc['wrapper']})" if sc["wrapper"] and k == 0 else "")
            lines.append(f"| {first if k == 0 else ''} | {label} | " + " | ".join(cells) + " |")
    lines += ["", "Decisions: the steer is the front-wheel angle; the driver holds the speed (the standards' "
              "coasting runs are driven at constant speed); the double lane changes are steered by a "
              "pure-pursuit driver (preview max(4 m, 0.4 s u)) along a half-cosine centre line; "
              "see `otd_gym/scenarios/manoeuvres.py` and `otd_gym/scenarios/standards.py`.", ""]
    return "\n".join(lines)
