"""Reproduce the paper's results: Table 3 and Figs. 5, 6, 9, 10, 12-16 (``reproduce-paper``).

``python -m otd_gym reproduce-paper --out DIR`` (default ``docs/paper``) writes

* ``table3.md`` / ``table3.json``: battery energy [kJ] of OTD, ED (agent ``even``) and FWD
  (agent ``fwd``) on the urban part of NEDC (4 x ECE-15, ``cycle="nedc_urban"``), the
  extra-urban part (``"nedc_extra_urban"``) and the whole NEDC (``"nedc"``), with the
  savings of OTD, beside the paper's figures. Paper mode: ``regen=False`` (friction
  braking, as in the paper), ``mu=0.8``. A second table repeats it with ``regen=True``
  (this project's extension). The Markdown states, computed from the figures, whether
  the reproduction targets hold (:data:`TARGETS`);
* the figures ``fig05_efficiency_map.png`` ... ``fig16_lane_change_mu055.png``;
* ``README.md``: the list of files and the command that made them.

Savings are ``100 (E_other - E_otd) / E_other`` [%] (positive: OTD uses less energy).
Energies are the env's own ``info["episode_metrics"]["energy_kJ"]`` (the battery energy
drawn over the episode), so they equal ``python -m otd_gym evaluate``'s.

The motor + reducer loss power of Figs. 13-14 is read from the plant's energy audit
(motor and gear loss accumulators, :meth:`otd_gym.envs.core` state), differenced per
control step: it is exact, not reconstructed from torques.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from otd_gym.agent_registry import make_agent
from otd_gym.evaluate import make_env, to_jsonable
from otd_gym.physics import vehicle as V
from otd_gym.rollout import progress, rollout

CYCLE_ENV = "otd_gym/EVCycle-v0"
LANE_ENV = "otd_gym/EVLaneChange-v0"
DEFAULT_OUT = Path("docs/paper")
COMMAND = "python -m otd_gym reproduce-paper --out docs/paper"

#: Table 3 agents: key in the table -> baseline name (OTD, ED = even split, FWD)
AGENTS: dict[str, str] = {"otd": "otd", "ed": "even", "fwd": "fwd"}
LABELS: dict[str, str] = {"otd": "OTD", "ed": "ED", "fwd": "FWD"}

#: Table 3 stages: key -> (label, cycle name of EVCycle-v0)
STAGES: dict[str, tuple[str, str]] = {
    "urban": ("urban part (4 x ECE-15)", "nedc_urban"),
    "extra_urban": ("extra-urban part (EUDC)", "nedc_extra_urban"),
    "whole": ("whole NEDC", "nedc"),
}

#: The paper's Table 3 (spec §9): kJ and savings in %.
PAPER_TABLE3: dict[str, dict[str, float]] = {
    "urban": {"otd": 1373.35, "ed": 1406.36, "fwd": 1431.29,
              "saving_vs_ed_pct": 2.347, "saving_vs_fwd_pct": 4.048},
    "extra_urban": {"otd": 1581.82, "ed": 1658.66, "fwd": 1583.95,
                    "saving_vs_ed_pct": 4.632, "saving_vs_fwd_pct": 0.134},
    "whole": {"otd": 2955.17, "ed": 3065.02, "fwd": 3015.24,
              "saving_vs_ed_pct": 3.584, "saving_vs_fwd_pct": 1.992},
}

#: Reproduction targets on the whole NEDC in paper mode: saving ranges [%].
TARGETS: dict[str, tuple[float, float]] = {
    "saving_vs_ed_pct": (2.0, 6.0),
    "saving_vs_fwd_pct": (0.5, 4.0),
}

PAPER_MODE: dict[str, Any] = {"regen": False, "mu": 0.8}
LANE_MUS: tuple[tuple[float, str], ...] = ((0.8, "fig15_lane_change_mu080.png"),
                                          (0.55, "fig16_lane_change_mu055.png"))
LANE_SPEED_KMH = 40.0

# file name -> what it shows (README and the order of writing)
FILES: dict[str, str] = {
    "table3.md": "Table 3 (paper mode and regen=True), beside the paper, with the target check",
    "table3.json": "the same figures as JSON (plus the lane-change metrics)",
    "fig05_efficiency_map.png": "Fig. 5: motor efficiency map with the torque envelope",
    "fig06_p_table.png": "Fig. 6: economy front share p over motor speed and total motor torque",
    "fig09_fuzzy_surface.png": "Fig. 9: fuzzy weight w over abs(beta/beta_max) and abs(a_y/a_y,max)",
    "fig10_nedc.png": "Fig. 10: NEDC speed trace (reference and the OTD car)",
    "fig12_total_power.png": "Fig. 12: battery power and cumulative energy, OTD / ED / FWD, NEDC",
    "fig13_loss_power.png": "Fig. 13: motor + reducer loss ('thermal') power, OTD / ED / FWD, NEDC",
    "fig14_efficiency_improvement.png":
        "Fig. 14: average drive efficiency and improvement rate of OTD vs ED and FWD, NEDC",
    "fig15_lane_change_mu080.png": "Fig. 15: lane change at 40 km/h on mu = 0.8, OTD vs even",
    "fig16_lane_change_mu055.png": "Fig. 16: lane change at 40 km/h on mu = 0.55, OTD vs even",
}


# -- running -------------------------------------------------------------------------------
def saving_pct(e_other: float, e_otd: float) -> float:
    """Saving of OTD against another distribution [%]: ``100 (E_other - E_otd) / E_other``."""
    return 100.0 * (e_other - e_otd) / e_other


def run_recorded(agent_name: str, env_id: str, env_kwargs: Mapping[str, Any], seed: int = 0,
                 record: bool = False) -> tuple[dict[str, Any], dict[str, np.ndarray] | None]:
    """One deterministic episode of baseline ``agent_name``; the env's episode metrics and,
    with ``record``, a compact trace (row 0 = the state at reset):

    ``time_s, speed_mps, speed_ref_mps, battery_power_W, battery_energy_J, loss_energy_J``
    (motor + reducer losses since reset, from the plant's energy audit), ``yaw_rate``,
    ``yaw_rate_ref``, ``sideslip``, ``sideslip_ref``, ``x_m, y_m, x_ref_m, y_ref_m``,
    ``motor_torque_Nm`` ``(n, 4)`` and, for an agent with ``last_w`` (OTD), the fuzzy
    weight ``w`` of each step (NaN at row 0).
    """
    env = make_env(env_id, dict(env_kwargs))
    try:
        agent = make_agent(agent_name, env)
        core = env.unwrapped.core
        scalars = ("time_s", "speed_mps", "speed_ref_mps", "battery_power_W", "battery_energy_J",
                   "yaw_rate", "yaw_rate_ref", "sideslip", "sideslip_ref", "x_m", "y_m", "x_ref_m",
                   "y_ref_m")
        has_w = hasattr(agent, "last_w")
        rows: dict[str, list[Any]] = {k: [] for k in (*scalars, "motor_torque_Nm", "loss_energy_J", "w")}
        loss0 = [0.0]

        def keep(step: int, obs: Any, action: Any, reward: float, info: Mapping[str, Any]) -> None:
            loss = float(core.state[0, V.S_E_MOTOR] + core.state[0, V.S_E_GEAR])
            if step == 0:
                loss0[0] = loss
            if not record:
                return
            for k in scalars:
                rows[k].append(float(info[k]))
            rows["motor_torque_Nm"].append(np.asarray(info["motor_torque_Nm"], float))
            rows["loss_energy_J"].append(loss - loss0[0])
            rows["w"].append(float(agent.last_w) if (has_w and step > 0) else math.nan)

        episode = rollout(agent, env, seed, on_step=keep)
    finally:
        env.close()
    metrics = to_jsonable(dict(episode.metrics))
    metrics["terminated"] = episode.terminated
    if not record:
        return metrics, None
    trace = {k: np.asarray(v, float) for k, v in rows.items()}
    if not has_w:
        trace.pop("w")
    return metrics, trace


def _progress(total: int, enabled: bool | None) -> Any:
    return progress(total, "reproduce-paper", enabled, unit="run")


class _NoBar:
    def update(self, n: int = 1) -> None: ...
    def set_postfix_str(self, s: str) -> None: ...
    def close(self) -> None: ...


def build_table3(stages: Mapping[str, tuple[str, str]] | None = None, regen: bool = False,
                 mu: float = 0.8, seed: int = 0, bar: Any = None,
                 record: Iterable[str] = (), runner: Callable[..., Any] = run_recorded
                 ) -> tuple[dict[str, Any], dict[tuple[str, str], dict[str, np.ndarray]]]:
    """Run OTD, ED and FWD on each stage; returns the table and the traces of the stages
    named in ``record`` (keyed ``(stage, agent)``, agent in :data:`AGENTS`).

    The table::

        {"env": ..., "regen": bool, "mu": float, "seed": int,
         "rows": [{"stage", "label", "cycle", "energy_kJ": {"otd", "ed", "fwd"},
                   "distance_km", "trace_valid": {...}, "saving_vs_ed_pct",
                   "saving_vs_fwd_pct", "paper": {...} | None}, ...]}
    """
    stages = STAGES if stages is None else stages
    bar = bar or _NoBar()
    record = set(record)
    rows: list[dict[str, Any]] = []
    traces: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    for key, (label, cycle) in stages.items():
        energy: dict[str, float] = {}
        valid: dict[str, bool] = {}
        dist = math.nan
        for ak, name in AGENTS.items():
            bar.set_postfix_str(f"{name} {cycle} regen={regen}")
            metrics, trace = runner(name, CYCLE_ENV, {"cycle": cycle, "regen": regen, "mu": mu},
                                    seed=seed, record=key in record)
            energy[ak] = float(metrics["energy_kJ"])
            valid[ak] = bool(metrics["trace_valid"])
            dist = float(metrics["distance_km"])
            if trace is not None:
                traces[(key, ak)] = trace
            bar.update(1)
        rows.append({
            "stage": key, "label": label, "cycle": cycle, "energy_kJ": energy,
            "distance_km": dist, "trace_valid": valid,
            "saving_vs_ed_pct": saving_pct(energy["ed"], energy["otd"]),
            "saving_vs_fwd_pct": saving_pct(energy["fwd"], energy["otd"]),
            "paper": PAPER_TABLE3.get(key),
        })
    table = {"env": CYCLE_ENV, "regen": bool(regen), "mu": float(mu), "seed": int(seed), "rows": rows}
    return table, traces


def check_targets(table: Mapping[str, Any], stage: str = "whole") -> dict[str, Any]:
    """The reproduction targets on ``stage``: ordering OTD < FWD < ED and the saving ranges
    of :data:`TARGETS`. Each check has its value, target and ``passed``; ``all_passed``."""
    row = next((r for r in table["rows"] if r["stage"] == stage), None)
    if row is None:
        return {"stage": stage, "checks": [], "all_passed": False}
    e = row["energy_kJ"]
    checks = [{"name": "ordering OTD < FWD < ED",
               "value": f"{e['otd']:.2f} / {e['fwd']:.2f} / {e['ed']:.2f} kJ",
               "target": "OTD < FWD < ED", "passed": bool(e["otd"] < e["fwd"] < e["ed"])}]
    for k, (lo, hi) in TARGETS.items():
        v = float(row[k])
        checks.append({"name": k, "value": v, "target": [lo, hi], "passed": bool(lo <= v <= hi)})
    return {"stage": stage, "checks": checks, "all_passed": all(c["passed"] for c in checks)}


# -- Markdown ------------------------------------------------------------------------------
def _f(v: Any, fmt: str) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)


def table_markdown(table: Mapping[str, Any], with_paper: bool = True) -> str:
    """One Table 3 as Markdown: ours (kJ, %) and, with ``with_paper``, the paper's beside."""
    head = ["stage", "OTD kJ", "ED kJ", "FWD kJ", "saving vs ED", "saving vs FWD"]
    if with_paper:
        head += ["paper OTD/ED/FWD kJ", "paper vs ED", "paper vs FWD"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table["rows"]:
        e = r["energy_kJ"]
        cells = [r["label"], f"{e['otd']:.2f}", f"{e['ed']:.2f}", f"{e['fwd']:.2f}",
                 f"{r['saving_vs_ed_pct']:.3f} %", f"{r['saving_vs_fwd_pct']:.3f} %"]
        if with_paper:
            p = r.get("paper")
            if p:
                cells += [f"{p['otd']:.2f} / {p['ed']:.2f} / {p['fwd']:.2f}",
                          f"{p['saving_vs_ed_pct']:.3f} %", f"{p['saving_vs_fwd_pct']:.3f} %"]
            else:
                cells += ["–", "–", "–"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def targets_paragraph(check: Mapping[str, Any], table: Mapping[str, Any]) -> str:
    """The automatically filled verdict on the targets (nothing here is written by hand)."""
    row = next(r for r in table["rows"] if r["stage"] == check["stage"])
    e = row["energy_kJ"]
    order = sorted(AGENTS, key=lambda k: e[k])
    parts = []
    for c in check["checks"]:
        mark = "holds" if c["passed"] else "does NOT hold"
        if c["name"].startswith("ordering"):
            parts.append(f"the ordering OTD < FWD < ED {mark} (measured: "
                         + " < ".join(f"{LABELS[k]} {e[k]:.2f} kJ" for k in order) + ")")
        else:
            lo, hi = c["target"]
            who = "ED" if "ed" in c["name"] else "FWD"
            parts.append(f"the saving vs {who} of {c['value']:.3f} % {mark} against the target "
                         f"{lo:g}–{hi:g} % (paper: {row['paper'][c['name']]:.3f} %)"
                         if row.get("paper") else
                         f"the saving vs {who} of {c['value']:.3f} % {mark} against {lo:g}–{hi:g} %")
    verdict = "**All targets hold.**" if check["all_passed"] else "**Not all targets hold.**"
    return (f"{verdict} On the whole NEDC in paper mode (regen={table['regen']}, mu={table['mu']:g}): "
            + "; ".join(parts) + ".")


def regen_paragraph(table: Mapping[str, Any]) -> str:
    row = next(r for r in table["rows"] if r["stage"] == "whole")
    e = row["energy_kJ"]
    order = sorted(AGENTS, key=lambda k: e[k])
    return ("With regeneration the whole-NEDC ordering is "
            + " < ".join(f"{LABELS[k]} {e[k]:.2f} kJ" for k in order)
            + f"; OTD saves {row['saving_vs_ed_pct']:.3f} % vs ED and {row['saving_vs_fwd_pct']:.3f} % "
              "vs FWD (no paper figures: the paper does not regenerate).")


def lane_markdown(lane: Sequence[Mapping[str, Any]]) -> str:
    head = ["mu", "agent", "yaw-rate RMSE [rad/s]", "path RMSE [m]", "max abs sideslip [rad]",
            "energy [kJ]", "max abs motor torque [N m]", "max w"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in lane:
        m = r["metrics"]
        lines.append("| " + " | ".join([
            f"{r['mu']:g}", r["label"], _f(m["yaw_rate_rmse"], "{:.4f}"), _f(m["path_rmse_m"], "{:.3f}"),
            _f(m["max_abs_sideslip_rad"], "{:.4f}"), _f(m["energy_kJ"], "{:.2f}"),
            _f(r["max_abs_torque_Nm"], "{:.1f}"), _f(r.get("max_w"), "{:.3f}")]) + " |")
    return "\n".join(lines)


def table3_markdown(result: Mapping[str, Any]) -> str:
    paper, regen = result["paper_mode"], result["regen_mode"]
    out = [
        "# Table 3: energy on NEDC, OTD vs ED (even split) and FWD",
        "",
        f"Generated by `{COMMAND}`; env `{CYCLE_ENV}`, seed {paper['seed']}. Energies are the "
        "battery energy over the run; savings are 100 (E_other − E_OTD) / E_other. The urban and "
        "extra-urban parts are separate runs (`cycle=\"nedc_urban\"`, `\"nedc_extra_urban\"`).",
        "",
        f"## Paper mode (regen={paper['regen']}, mu={paper['mu']:g}), beside the paper",
        "",
        table_markdown(paper, with_paper=True),
        "",
        targets_paragraph(result["targets"], paper),
        "",
        "Absolute kJ are not a target: they depend on vehicle and motor details the paper does "
        "not give (spec §9); the ordering and the size of the savings are.",
        "",
        f"## Extension: regen={regen['regen']}, mu={regen['mu']:g}",
        "",
        table_markdown(regen, with_paper=False),
        "",
        regen_paragraph(regen),
        "",
        f"## Lane change at {LANE_SPEED_KMH:g} km/h (Figs. 15–16), regen=False",
        "",
        lane_markdown(result["lane_change"]),
        "",
        f"Wall time of the command: {result['wall_s']:.1f} s.",
        "",
    ]
    return "\n".join(out)


def readme_markdown(result: Mapping[str, Any]) -> str:
    lines = ["# Reproduction of Zhang & Göhlich (2015): outputs", "",
             "Made by", "", "```", COMMAND, "```", "",
             f"(wall time {result['wall_s']:.0f} s on the machine that made them). Paper mode: "
             "regen=False, mu=0.8 for the cycles; the lane changes at 40 km/h with regen=False. "
             "See `table3.md` for the figures and the target check.", "", "| file | content |",
             "|---|---|"]
    lines += [f"| [`{f}`]({f}) | {d} |" for f, d in FILES.items()]
    return "\n".join(lines) + "\n"


# -- figures -------------------------------------------------------------------------------
def _figure(figsize: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def fig_efficiency_map(path: Path) -> Path:
    """Fig. 5: efficiency of :meth:`MotorModel.from_params` over 0-4000 rpm x 0-100 N m."""
    from otd_gym.physics.motor import RPM, MotorModel

    m = MotorModel.from_params()
    rpm = np.linspace(0.0, 4000.0, 161)
    tq = np.linspace(0.0, 100.0, 101)
    rr, tt = np.meshgrid(rpm, tq)
    eta = m.efficiency(tt, rr * RPM)
    env = m.max_torque(rpm * RPM)
    eta = np.where((tt <= env[None, :] + 1e-9) & (eta > 0), eta, np.nan)
    fig = _figure((8, 5.5))
    ax = fig.subplots()
    levels = [0.5, 0.6, 0.7, 0.8, 0.85, 0.88, 0.9, 0.92, 0.94, 0.95, 0.96, 0.97]
    cf = ax.contourf(rr, tt, eta, levels=[0.0] + levels + [1.0], cmap="viridis")
    cs = ax.contour(rr, tt, eta, levels=levels, colors="k", linewidths=0.5)
    ax.clabel(cs, fmt="%.2f", fontsize=7)
    ax.plot(rpm, env, "r", lw=2, label="torque envelope")
    fig.colorbar(cf, ax=ax, label="efficiency [-]")
    ax.set(xlabel="motor speed [rpm]", ylabel="motor torque [N m]", xlim=(0, 4000), ylim=(0, 105),
           title="Motor efficiency map (synthetic, MotorModel.from_params)")
    ax.legend(loc="upper right")
    return _save(fig, path)


def fig_p_table(path: Path) -> Path:
    """Fig. 6: the economy table's front share p (motoring side) over motor speed and the
    total motor torque ``f 4 T_max(n)``."""
    from otd_gym.control.economy import economy_split
    from otd_gym.physics.motor import RPM, MotorModel

    m = MotorModel.from_params()
    t = economy_split(m)
    n_rpm = t.speed / RPM
    tmax = m.max_torque(t.speed)
    nn, ff = np.meshgrid(n_rpm, t.frac, indexing="ij")
    total = ff * 4.0 * tmax[:, None]
    fig = _figure((12, 5))
    ax = fig.add_subplot(1, 2, 1)
    pc = ax.pcolormesh(nn, total, t.p[0], cmap="coolwarm", shading="gouraud", vmin=0.5, vmax=1.0)
    ax.plot(n_rpm, 4.0 * tmax, "k", lw=1, label="4 x T_max")
    fig.colorbar(pc, ax=ax, label="front share p [-]")
    ax.set(xlabel="motor speed [rpm]", ylabel="total motor torque T_m [N m]",
           title="Economy split p(n, T_m), motoring (p=1: rear motors off)")
    ax.legend(loc="upper right")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    ax3.plot_surface(nn, total, t.p[0], cmap="coolwarm", vmin=0.5, vmax=1.0, linewidth=0)
    ax3.set(xlabel="speed [rpm]", ylabel="T_m [N m]", zlabel="p [-]", title="p table (3-D)")
    ax3.view_init(elev=30, azim=-130)
    return _save(fig, path)


def fig_fuzzy_surface(path: Path) -> Path:
    """Fig. 9: the fuzzy weight table w(x1, x2)."""
    from otd_gym.control.fuzzy import fuzzy_table

    w = np.asarray(fuzzy_table())
    g = np.linspace(0.0, 1.0, w.shape[0])
    x1, x2 = np.meshgrid(g, g, indexing="ij")
    fig = _figure((12, 5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax3.plot_surface(x2, x1, w, cmap="viridis", linewidth=0)
    ax3.set(xlabel="x2 = |a_y / a_y,max|", ylabel="x1 = |beta / beta_max|", zlabel="w",
            title="Fuzzy weight w (Mamdani, tabulated 41 x 41)")
    ax3.view_init(elev=28, azim=-135)
    ax = fig.add_subplot(1, 2, 2)
    cf = ax.contourf(x2, x1, w, levels=np.linspace(0, 1, 21), cmap="viridis")
    ax.contour(x2, x1, w, levels=[0.25, 0.5, 0.75], colors="k", linewidths=0.6)
    fig.colorbar(cf, ax=ax, label="w [-]")
    ax.set(xlabel="x2 = |a_y / a_y,max|", ylabel="x1 = |beta / beta_max|", title="w contours")
    return _save(fig, path)


def fig_nedc(path: Path, trace: Mapping[str, np.ndarray] | None) -> Path:
    """Fig. 10: the NEDC speed trace (reference, and the OTD car where a trace is given)."""
    from otd_gym.scenarios.cycles import nedc

    c = nedc()
    fig = _figure((10, 4))
    ax = fig.subplots()
    ax.plot(c.time_s, c.speed_kmh, "k", lw=1.2, label=f"NEDC reference ({c.distance_km:.2f} km)")
    if trace is not None:
        ax.plot(trace["time_s"], trace["speed_mps"] * 3.6, "C1--", lw=0.8, label="OTD car")
    ax.axvline(780.0, color="0.5", lw=0.6, ls=":")
    ax.text(390, 125, "urban part (4 x ECE-15)", ha="center")
    ax.text(980, 125, "extra-urban (EUDC)", ha="center")
    ax.set(xlabel="time [s]", ylabel="speed [km/h]", ylim=(0, 135), xlim=(0, c.duration),
           title="NEDC speed trace")
    ax.legend(loc="upper left")
    ax.grid(True, lw=0.3)
    return _save(fig, path)


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return x
    k = np.ones(n) / n
    return np.convolve(x, k, mode="same")


def _step_power(trace: Mapping[str, np.ndarray], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Mean power over each control step [W] from a cumulative energy [J] (rows 1..n)."""
    t = trace["time_s"]
    return t[1:], np.diff(trace[key]) / np.diff(t)


_STYLE = {"otd": ("C3", "-"), "ed": ("C0", "-"), "fwd": ("C2", "-")}


def _z(k: str) -> int:
    return 3 if k == "otd" else 2  # OTD drawn on top


def fig_total_power(path: Path, traces: Mapping[str, Mapping[str, np.ndarray]]) -> Path:
    """Fig. 12: battery power [kW] and cumulative battery energy [kJ] on the whole NEDC."""
    fig = _figure((11, 7))
    axs = fig.subplots(3, 1)
    for k, tr in traces.items():
        c, ls = _STYLE[k]
        axs[0].plot(tr["time_s"], tr["battery_power_W"] / 1e3, color=c, zorder=_z(k), ls=ls, lw=0.6,
                    label=LABELS[k])
        sel = tr["time_s"] >= 1000.0
        axs[1].plot(tr["time_s"][sel], tr["battery_power_W"][sel] / 1e3, color=c, zorder=_z(k), lw=0.8,
                    label=LABELS[k])
        axs[2].plot(tr["time_s"], tr["battery_energy_J"] / 1e3, color=c, zorder=_z(k), lw=1.0,
                    label=f"{LABELS[k]}: {tr['battery_energy_J'][-1] / 1e3:.1f} kJ")
    axs[0].set(ylabel="battery power [kW]", title="Total (battery) power on NEDC")
    axs[1].set(ylabel="battery power [kW]", title="zoom: 1000-1180 s (EUDC high speed)")
    axs[2].set(xlabel="time [s]", ylabel="battery energy [kJ]", title="Cumulative battery energy")
    for a in axs:
        a.grid(True, lw=0.3)
        a.legend(loc="upper left")
    return _save(fig, path)


def fig_loss_power(path: Path, traces: Mapping[str, Mapping[str, np.ndarray]]) -> Path:
    """Fig. 13: motor + reducer loss power [kW] (1 s moving mean) and cumulative loss [kJ]."""
    fig = _figure((11, 6.5))
    axs = fig.subplots(2, 1)
    for k, tr in traces.items():
        c, _ = _STYLE[k]
        t, p = _step_power(tr, "loss_energy_J")
        n = max(int(round(1.0 / float(np.median(np.diff(t))))), 1)
        axs[0].plot(t, _smooth(p, n) / 1e3, color=c, zorder=_z(k), lw=0.7, label=LABELS[k])
        axs[1].plot(tr["time_s"], tr["loss_energy_J"] / 1e3, color=c, zorder=_z(k), lw=1.0,
                    label=f"{LABELS[k]}: {tr['loss_energy_J'][-1] / 1e3:.1f} kJ")
    axs[0].set(ylabel="loss power [kW]",
               title="Thermal (motor + reducer loss) power on NEDC, 1 s moving mean")
    axs[1].set(xlabel="time [s]", ylabel="loss energy [kJ]", title="Cumulative loss energy")
    for a in axs:
        a.grid(True, lw=0.3)
        a.legend(loc="upper left")
    return _save(fig, path)


def fig_efficiency_improvement(path: Path, traces: Mapping[str, Mapping[str, np.ndarray]]) -> Path:
    """Fig. 14: average drive efficiency ``1 - E_loss(t) / E_batt(t)`` (motor + reducer,
    cumulative) and improvement rate ``100 (E_x(t) - E_otd(t)) / E_x(t)`` along the cycle."""
    fig = _figure((11, 6.5))
    axs = fig.subplots(2, 1)
    e_min = 20e3  # [J] start the ratios once 20 kJ are drawn (they are 0/0 at the start)
    for k, tr in traces.items():
        c, _ = _STYLE[k]
        eb = tr["battery_energy_J"]
        sel = eb > e_min
        eta = 1.0 - tr["loss_energy_J"][sel] / eb[sel]
        axs[0].plot(tr["time_s"][sel], eta, color=c, zorder=_z(k), lw=1.0,
                    label=f"{LABELS[k]}: {eta[-1]:.4f}")
    otd = traces["otd"]
    for k in ("ed", "fwd"):
        if k not in traces:
            continue
        e_x = np.interp(otd["time_s"], traces[k]["time_s"], traces[k]["battery_energy_J"])
        sel = e_x > e_min
        rate = 100.0 * (e_x[sel] - otd["battery_energy_J"][sel]) / e_x[sel]
        axs[1].plot(otd["time_s"][sel], rate, color=_STYLE[k][0], lw=1.0,
                    label=f"OTD vs {LABELS[k]}: {rate[-1]:.3f} % at the end")
    axs[0].set(ylabel="average efficiency [-]",
               title="Average drive efficiency (battery to wheel, cumulative)")
    axs[1].axhline(0.0, color="k", lw=0.5)
    axs[1].set(xlabel="time [s]", ylabel="improvement rate [%]",
               title="Improvement rate: cumulative energy saving of OTD")
    for a in axs:
        a.grid(True, lw=0.3)
        a.legend(loc="best")
    return _save(fig, path)


def fig_lane_change(path: Path, mu: float, with_ctrl: Mapping[str, np.ndarray],
                    without: Mapping[str, np.ndarray]) -> Path:
    """Figs. 15-16: lane change with control (OTD) and without (even split)."""
    fig = _figure((12, 11))
    axs = fig.subplots(3, 2)
    fig.suptitle(f"Single lane change at {LANE_SPEED_KMH:g} km/h, mu = {mu:g}")
    runs = (("with control (OTD)", with_ctrl, "C3"), ("without control (even)", without, "C0"))
    ax = axs[0, 0]
    ax.plot(with_ctrl["time_s"], with_ctrl["yaw_rate_ref"], "k--", lw=1.2, label="desired", zorder=3)
    for lab, tr, c in runs:
        ax.plot(tr["time_s"], tr["yaw_rate"], color=c, lw=1, label=lab)
    ax.set(xlabel="time [s]", ylabel="yaw rate [rad/s]", title="Yaw rate")
    ax = axs[0, 1]
    ax.plot(with_ctrl["x_ref_m"], with_ctrl["y_ref_m"], "k--", lw=1.2, label="desired", zorder=3)
    for lab, tr, c in runs:
        ax.plot(tr["x_m"], tr["y_m"], color=c, lw=1, label=lab)
    ax.set(xlabel="X [m]", ylabel="Y [m]", title="Path")
    ax = axs[1, 0]
    ax.plot(with_ctrl["time_s"], with_ctrl["sideslip_ref"], "k--", lw=1.2, label="desired", zorder=3)
    for lab, tr, c in runs:
        ax.plot(tr["time_s"], tr["sideslip"], color=c, lw=1, label=lab)
    ax.set(xlabel="time [s]", ylabel="sideslip [rad]", title="Sideslip angle")
    ax = axs[1, 1]
    if "w" in with_ctrl:
        ax.plot(with_ctrl["time_s"], with_ctrl["w"], color="C3", lw=1, label="w (OTD)")
    ax.set(xlabel="time [s]", ylabel="w [-]", ylim=(-0.02, 1.02),
           title="Fuzzy weight w (0 = economy, 1 = stability)")
    for j, (lab, tr, _) in enumerate(runs):
        ax = axs[2, j]
        for i, wheel in enumerate(("FL", "FR", "RL", "RR")):
            ax.plot(tr["time_s"], tr["motor_torque_Nm"][:, i], lw=1, label=wheel)
        ax.set(xlabel="time [s]", ylabel="motor torque [N m]", title=f"Motor torques, {lab}")
    for a in axs.flat:
        a.grid(True, lw=0.3)
        a.legend(loc="best", fontsize=8)
    return _save(fig, path)


# -- the command ---------------------------------------------------------------------------
def reproduce(out_dir: str | Path = DEFAULT_OUT, seed: int = 0, progress: bool | None = True
              ) -> dict[str, Any]:
    """Run everything and write the files of :data:`FILES` into ``out_dir``; returns the
    JSON result (also written as ``table3.json``)."""
    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_runs = 2 * len(STAGES) * len(AGENTS) + 2 * len(LANE_MUS)
    bar = _progress(n_runs, progress)
    try:
        paper, traces = build_table3(STAGES, seed=seed, bar=bar, record=("whole",), **PAPER_MODE)
        regen, _ = build_table3(STAGES, regen=True, mu=PAPER_MODE["mu"], seed=seed, bar=bar)
        lane: list[dict[str, Any]] = []
        lane_traces: dict[float, dict[str, dict[str, np.ndarray]]] = {}
        for mu, _ in LANE_MUS:
            for key, name, label in (("otd", "otd", "OTD (with control)"),
                                     ("even", "even", "even (without control)")):
                bar.set_postfix_str(f"{name} lane change mu={mu:g}")
                m, tr = run_recorded(name, LANE_ENV, {"mu": mu, "speed_kmh": LANE_SPEED_KMH,
                                                      "regen": False}, seed=seed, record=True)
                assert tr is not None
                lane_traces.setdefault(mu, {})[key] = tr
                lane.append({"mu": mu, "agent": name, "label": label, "metrics": m,
                             "max_abs_torque_Nm": float(np.max(np.abs(tr["motor_torque_Nm"]))),
                             "max_w": float(np.nanmax(tr["w"])) if "w" in tr else None})
                bar.update(1)
    finally:
        bar.close()

    whole = {k: traces[("whole", k)] for k in AGENTS}
    fig_efficiency_map(out / "fig05_efficiency_map.png")
    fig_p_table(out / "fig06_p_table.png")
    fig_fuzzy_surface(out / "fig09_fuzzy_surface.png")
    fig_nedc(out / "fig10_nedc.png", whole["otd"])
    fig_total_power(out / "fig12_total_power.png", whole)
    fig_loss_power(out / "fig13_loss_power.png", whole)
    fig_efficiency_improvement(out / "fig14_efficiency_improvement.png", whole)
    for mu, name in LANE_MUS:
        fig_lane_change(out / name, mu, lane_traces[mu]["otd"], lane_traces[mu]["even"])

    result: dict[str, Any] = {
        "command": COMMAND,
        "saving_definition": "100 * (E_other - E_otd) / E_other [%]",
        "agents": {LABELS[k]: v for k, v in AGENTS.items()},
        "paper_mode": paper,
        "regen_mode": regen,
        "paper_table3": PAPER_TABLE3,
        "targets": check_targets(paper),
        "target_ranges_pct": {k: list(v) for k, v in TARGETS.items()},
        "lane_change": lane,
        "wall_s": time.perf_counter() - t_start,
    }
    result = to_jsonable(result)
    (out / "table3.json").write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
    (out / "table3.md").write_text(table3_markdown(result))
    (out / "README.md").write_text(readme_markdown(result))
    return result


__all__ = ["AGENTS", "PAPER_TABLE3", "STAGES", "TARGETS", "build_table3", "check_targets",
           "reproduce", "run_recorded", "saving_pct", "table3_markdown", "table_markdown"]
