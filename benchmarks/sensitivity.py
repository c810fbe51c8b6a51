"""Why the Table 3 saving is smaller than the paper's: motor loss map and rolling resistance.

Run from the repository root::

    python benchmarks/sensitivity.py --out docs/paper [--data ../shared/data]

Writes ``OUT/sensitivity.md`` and, when matplotlib is installed,
``OUT/fig_sensitivity.png`` (about 5 minutes on one core). Every run is the whole NEDC in
paper mode (``otd_gym/EVCycle-v0``, ``regen=False``, ``mu=0.8``, seed 0) with the agents
``baselines.otd.OTD``, ``baselines.simple.Even`` (ED) and
``baselines.simple.FrontWheelDrive`` (FWD), each built on an env made with the same
keywords as the one :func:`otd_gym.evaluate.evaluate` builds (OTD builds its offline
economy table for the env's motor model, 1-4 s); the energies are the env's
``episode_metrics`` battery energy [kJ]. Savings are ``100 (E_X - E_OTD) / E_X`` [%].

Cases: four motor models x two rolling-resistance coefficients ``f_r`` (0.012, the
plant default, and 0.008; ``VehicleParams.rolling_resistance``):

* ``synthetic``: the plant default, :meth:`MotorModel.from_params` of ``MotorParams()``
  (``P_loss = k_cu T^2 + P_nl(w)``, ``P_nl = k_fe |w|^1.5 + k_w w^2 + P_0`` while energised);
* ``synthetic variant, P_0 = 100 W`` (for this study, not the plant default): the
  constant loss while energised raised from 30 W to 100 W, everything else equal;
* ``PM32 (UQM), scaled`` and ``PM58, scaled``: the ADVISOR maps in
  ``shared/data/motors`` (:meth:`MotorModel.from_csv` with their ``_max_torque.csv``),
  put on this car's envelope (100 N m to 2387 rpm, 25 kW to 5000 rpm) by
  :meth:`MotorModel.scaled`: the efficiency at each relative point
  ``(T / T_pk, w / w_b)`` is kept, the absolute loss scales with the rating
  ``k_P = P_pk / P_pk,source`` (see ``otd_gym/physics/motor.py``).

Low-load (idle) loss, per model and run:

* ``eta`` at 5, 10 and 50 % of the peak torque at half the base speed, and
  ``L(5 %) / L(50 %)``, the loss power at 5 % of the peak torque over that at 50 %, at half
  the base speed and at the base speed (1 % for a pure copper loss ``~T^2``, 100 % for a
  pure no-load loss);
* the motor loss of a run, ``sum_i P_loss(T_i, w_i) dt`` over the four motors and the
  control steps, on the map at the step's mean motor torque and end speed (an
  approximation of the plant's substep integral), and its share of the battery energy;
* for the synthetic models, the no-load part ``sum P_nl(w_i) dt`` over the energised
  motors (``T_i != 0``). An efficiency map has no such term (its loss
  ``P_mech (1/eta - 1)`` vanishes with the torque), so for the maps the column is empty;
* for the scaled maps, the share of ED's NEDC motor loss at relative points where the
  ADVISOR file has no measurement: below its lowest non-zero torque or speed (there the
  efficiency is interpolated towards the file's placeholder, 0.3 for PM58 and 0.2 for
  PM32, at zero torque or speed), and above the source's own envelope;
* the positive traction work at the wheels of ED's run, ``W+ = sum max(0, (m_eff du/dt +
  f_r m g + rho C_D A_f u^2 / 2) u) dt`` with ``m_eff = m + 4 J_w / r_w^2`` [J], from its
  speed trace (tyre slip ignored).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from baselines.otd import OTD  # noqa: E402
from baselines.simple import Even, FrontWheelDrive  # noqa: E402
from otd_gym.evaluate import evaluate, make_env  # noqa: E402
from otd_gym.params import MotorParams, VehicleParams  # noqa: E402
from otd_gym.physics.motor import MotorModel, envelope_corner  # noqa: E402

ENV_ID = "otd_gym/EVCycle-v0"
AGENTS = (("otd", OTD), ("even", Even), ("fwd", FrontWheelDrive))
F_R = (0.012, 0.008)
VARIANT_P_CONST = 100.0  # [W] the variant's constant loss while energised (default 30 W)
MAPS = (("pm32", "PM32 (UQM), scaled", "advisor_mc_pm32_uqm.csv"),
        ("pm58", "PM58, scaled", "advisor_mc_pm58.csv"))
PAPER = {"otd": 2955.17, "even": 3065.02, "fwd": 3015.24}  # [kJ] Table 3, whole NEDC
GOLDEN = {"otd": 5171.00, "even": 5272.02}  # [kJ] docs/paper/table3.md, paper mode


@dataclasses.dataclass
class Motor:
    key: str
    label: str
    model: MotorModel
    params: MotorParams | None = None  # the synthetic models' loss coefficients
    source: MotorModel | None = None  # the unscaled map (scaled maps only)
    measured_min: tuple[float, float] | None = None  # lowest non-zero torque [N m], speed [rad/s]


def motors(data: Path) -> list[Motor]:
    """The four motor models of the study (module docstring)."""
    p = MotorParams()
    pv = dataclasses.replace(p, p_const=VARIANT_P_CONST)
    out = [
        Motor("synthetic", "synthetic (plant default, P_0 = 30 W)", MotorModel.from_params(p), p),
        Motor("variant", f"synthetic variant, P_0 = {VARIANT_P_CONST:.0f} W", MotorModel.from_params(pv), pv),
    ]
    for key, label, name in MAPS:
        path = data / "motors" / name
        if not path.is_file():
            raise SystemExit(f"motor map {path} is absent; pass --data <shared/data folder>")
        src = MotorModel.from_csv(path)
        rows = np.loadtxt(path, delimiter=",", skiprows=1)
        t_min = float(np.abs(rows[:, 1])[np.abs(rows[:, 1]) > 0].min())
        w_min = float(rows[:, 0][rows[:, 0] > 0].min()) * 2 * np.pi / 60
        out.append(Motor(key, label, src.scaled(p.peak_torque, p.peak_power, p.max_speed),
                         source=src, measured_min=(t_min, w_min)))
    return out


def run_case(m: Motor, f_r: float) -> dict:
    """Energies [kJ] of the three agents, their motor losses and ED's traction work."""
    vehicle = dataclasses.replace(VehicleParams(), rolling_resistance=f_r)
    kwargs = {"regen": False, "motor": m.model, "vehicle": vehicle}
    out: dict = {"energy": {}, "loss_kJ": {}, "no_load_kJ": {}}
    for name, cls in AGENTS:
        env = make_env(ENV_ID, kwargs)
        try:
            agent = cls(env)
        finally:
            env.close()
        res = evaluate(agent, ENV_ID, kwargs, record=True)
        out["energy"][name] = float(res["mean"]["energy_kJ"])
        tr = res["traces"][0]
        tq = tr["motor_torque_Nm"][1:]
        w = tr["wheel_speed_radps"][1:] * vehicle.gear_ratio
        dt = float(np.diff(tr["time_s"])[0])
        loss = m.model.loss_power(tq, w)
        out["loss_kJ"][name] = float(loss.sum() * dt / 1e3)
        if m.params is not None:
            q = m.params
            nl = q.k_iron * np.abs(w) ** 1.5 + q.k_windage * w**2 + q.p_const
            out["no_load_kJ"][name] = float(np.where(tq != 0.0, nl, 0.0).sum() * dt / 1e3)
            if name == "even":  # typical operating point of ED's energised motors
                on = tq != 0.0
                out["ed_median_torque"] = float(np.median(np.abs(tq[on])))
                out["ed_copper_W"] = q.k_copper * out["ed_median_torque"] ** 2
                out["ed_no_load_W"] = float(nl[on].mean())
        if name == "otd":  # share of the driving steps on one axle (two motors idle)
            n_on = (tq != 0.0).sum(axis=1)
            out["otd_one_axle"] = float(np.mean(n_on[n_on > 0] == 2))
        if name == "even":
            out["traction_kJ"] = traction_work(vehicle, tr["speed_mps"], dt) / 1e3
            if m.source is not None:
                out["unmeasured"], out["outside"] = unmeasured_shares(m, tq, w, loss)
    e = out["energy"]
    out["vs_ed"] = 100 * (e["even"] - e["otd"]) / e["even"]
    out["vs_fwd"] = 100 * (e["fwd"] - e["otd"]) / e["fwd"]
    out["loss_share"] = out["loss_kJ"]["even"] / e["even"]  # ED's motor loss / ED's energy
    return out


def traction_work(v: VehicleParams, speed: np.ndarray, dt: float) -> float:
    """Positive traction work at the wheels [J] of a speed trace [m/s] at step ``dt`` [s]:
    ``W+ = sum max(0, (m_eff du/dt + f_r m g + rho C_D A_f u^2 / 2) u) dt`` with
    ``m_eff = m + 4 J_w / r_w^2`` (tyre slip and the driver's speed error ignored)."""
    u = 0.5 * (speed[1:] + speed[:-1])
    m_eff = v.mass + 4 * v.wheel_inertia / v.wheel_radius**2
    force = (m_eff * np.diff(speed) / dt + v.rolling_resistance * v.mass * 9.81
             + 0.5 * v.air_density * v.drag_coefficient * v.frontal_area * u**2)
    return float(np.maximum(force * u, 0.0).sum() * dt)


def unmeasured_shares(m: Motor, tq: np.ndarray, w: np.ndarray, loss: np.ndarray) -> tuple[float, float]:
    """Shares of a run's motor loss at source points without a measurement: below the
    file's lowest non-zero torque or speed, and above the source's own envelope."""
    assert m.source is not None and m.measured_min is not None
    t_s, wb_s = envelope_corner(m.source)
    t_pk, wb = envelope_corner(m.model)
    ts, ws = np.abs(tq) * t_s / t_pk, np.abs(w) * wb_s / wb
    on = tq != 0.0
    low = on & ((ts < m.measured_min[0]) | (ws < m.measured_min[1]))
    above = on & (ts > m.source.max_torque(ws) * (1 + 1e-9))
    total = loss.sum()
    return float(loss[low].sum() / total), float(loss[above].sum() / total)


def load_ratio(model: MotorModel, w_rel: float) -> float:
    """``L(0.05 T_pk) / L(0.5 T_pk)`` at ``w = w_rel w_b``."""
    t_pk, wb = envelope_corner(model)
    return float(model.loss_power(0.05 * t_pk, w_rel * wb) / model.loss_power(0.5 * t_pk, w_rel * wb))


def eta_at(model: MotorModel, t_rel: float, w_rel: float = 0.5) -> float:
    """Motoring efficiency at ``T = t_rel T_pk``, ``w = w_rel w_b``."""
    t_pk, wb = envelope_corner(model)
    return float(model.efficiency(t_rel * t_pk, w_rel * wb))


def factors(m: Motor) -> tuple[float, float, float] | None:
    """(k_T, k_w, k_P) of a scaled map."""
    if m.source is None:
        return None
    t_s, wb_s = envelope_corner(m.source)
    t_pk, wb = envelope_corner(m.model)
    return t_pk / t_s, wb / wb_s, t_pk * wb / (t_s * wb_s)


def figure(ms: list[Motor], results: dict, path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    shown = [m for m in ms if m.key != "variant"]
    fig, axes = plt.subplots(1, len(shown) + 1, figsize=(4.2 * (len(shown) + 1), 3.8))
    levels = [0.5, 0.6, 0.7, 0.8, 0.85, 0.88, 0.9, 0.92, 0.94, 0.96]
    for ax, m in zip(axes, shown):
        w = np.linspace(0.0, m.model.speed_max, 120)[1:]
        t = np.linspace(0.0, 100.0, 80)[1:]
        ww, tt = np.meshgrid(w, t)
        eta = m.model.efficiency(tt, ww)
        eta = np.where(tt <= m.model.max_torque(ww) + 1e-9, eta, np.nan)
        cs = ax.contour(ww * 60 / (2 * np.pi), tt, eta, levels=levels, cmap="viridis")
        ax.clabel(cs, fontsize=6, fmt="%.2f")
        ax.plot(w * 60 / (2 * np.pi), m.model.max_torque(w), "k-", lw=1)
        ax.set_title(m.label, fontsize=9)
        ax.set_xlabel("motor speed [rpm]")
        ax.set_ylabel("motor torque [N m]")
    ax = axes[-1]
    for c, m in enumerate(ms):
        for f_r, mark in zip(F_R, ("o", "s")):
            r = results[(m.key, f_r)]
            ax.plot(100 * r["loss_share"], r["vs_ed"], mark, color=f"C{c}", label=f"{m.key}, f_r = {f_r}")
    ax.axhline(100 * (PAPER["even"] - PAPER["otd"]) / PAPER["even"], color="k", ls="--", lw=0.8,
               label="paper 3.58 %")
    ax.set_xlabel("ED's NEDC motor loss / ED's battery energy [%]")
    ax.set_ylabel("OTD saving vs ED [%]")
    ax.set_title("saving vs loss share (NEDC, paper mode)", fontsize=9)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _pct(x: float, nd: int = 1) -> str:
    return f"{100 * x:.{nd}f} %"


def markdown(ms: list[Motor], results: dict, wall_s: float, fig_name: str | None) -> str:
    paper_ed = 100 * (PAPER["even"] - PAPER["otd"]) / PAPER["even"]
    paper_fwd = 100 * (PAPER["fwd"] - PAPER["otd"]) / PAPER["fwd"]
    base_rpm = MotorParams().base_speed_rpm
    lines = [
        "# Sensitivity of Table 3: motor loss map and rolling resistance",
        "",
        "Generated by `python benchmarks/sensitivity.py --out docs/paper`; env "
        f"`{ENV_ID}`, whole NEDC, paper mode (`regen=False`, mu = 0.8), seed 0. Agents: "
        "`baselines.otd.OTD` (its offline economy table p(n, Td) is built for each motor "
        "model), `baselines.simple.Even` (ED) and `baselines.simple.FrontWheelDrive` (FWD), "
        "run through `otd_gym.evaluate.evaluate` with env kwargs `regen=False, motor=<model>, "
        "vehicle=dataclasses.replace(VehicleParams(), rolling_resistance=f_r)`. Energies are "
        "the battery energy [kJ]; savings are 100 (E_X - E_OTD) / E_X. "
        f"Paper (Table 3, whole NEDC): OTD {PAPER['otd']:.2f}, ED {PAPER['even']:.2f}, "
        f"FWD {PAPER['fwd']:.2f} kJ; {paper_ed:.2f} % vs ED, {paper_fwd:.2f} % vs FWD.",
        "",
        "## Motor models",
        "",
        "* **synthetic** (plant default, `MotorModel.from_params(MotorParams())`): "
        "P_loss = k_cu T^2 + P_nl(w) while energised, no-load loss P_nl = k_fe |w|^1.5 + "
        "k_w w^2 + P_0, with k_cu = 0.08 W/(N m)^2, k_fe = 0.025 W/(rad/s)^1.5, k_w = 5e-4 "
        "W/(rad/s)^2, P_0 = 30 W; an idle motor (T = 0) draws nothing.",
        f"* **synthetic variant, P_0 = {VARIANT_P_CONST:.0f} W**: the same with the constant "
        "loss while energised raised (`dataclasses.replace(MotorParams(), p_const="
        f"{VARIANT_P_CONST:.0f})`). A variant for this study only; the plant default is unchanged.",
        "* **PM32 (UQM), scaled** and **PM58, scaled**: the ADVISOR motor + inverter maps "
        "(`shared/data/motors/advisor_mc_pm32_uqm.csv`, `advisor_mc_pm58.csv`, each with its "
        "`_max_torque.csv`; `shared/data/SOURCES.md`), loaded by `MotorModel.from_csv` and "
        "put on this car's envelope by `MotorModel.scaled(100, 25e3, 5000 rpm)`.",
        "",
        "Scaling (`otd_gym/physics/motor.py`, `MotorModel.scaled`): the source's envelope "
        "corner is its peak torque T_pk,s = max T_max,s(w) and base speed w_b,s = P_pk,s / "
        "T_pk,s (P_pk,s = max T_max,s(w) w); the torque axis is multiplied by k_T = 100 N m / "
        "T_pk,s and the speed axis by k_w = w_b / w_b,s (w_b = 25 kW / 100 N m = 250 rad/s = "
        f"{base_rpm:.0f} rpm), so that eta(w, T) = eta_s(w / k_w, T / k_T): the efficiency at "
        "each relative operating point (T / T_pk, w / w_b) is kept, and the loss power is "
        "P_loss(w, T) = k_T k_w P_loss,s(w / k_w, T / k_T). The envelope is this car's "
        f"(100 N m to {base_rpm:.0f} rpm, then 25 kW to 5000 rpm). Beyond the source's "
        "tabulated speed the efficiency of the edge is held.",
        "",
        "What the scaling keeps: the shape of the map relative to the envelope (where the "
        "sweet spot and the poor low-load corner lie), hence the efficiency and the ratio of "
        "low-load to high-load loss at each relative point, which is what the torque split "
        "acts on. What it does not keep: the absolute loss follows the rating (k_P = k_T k_w), "
        "not the physics of a motor of this size (copper loss follows the winding, iron loss "
        "the lamination volume and the frequency, an inverter's fixed loss hardly changes); "
        "nor the source's own envelope shape, speed range, mass or inertia.",
        "",
        "| motor | T_pk,s [N m] | n_b,s [rpm] | n_max,s [rpm] | k_T | k_w | k_P | source speed range on this car |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in ms:
        k = factors(m)
        if k is None or m.source is None:
            continue
        t_s, wb_s = envelope_corner(m.source)
        cover = m.source.speed_max / wb_s  # source top speed / its base speed
        lines.append(
            f"| {m.label} | {t_s:.1f} | {wb_s * 60 / (2 * np.pi):.0f} | "
            f"{m.source.speed_max * 60 / (2 * np.pi):.0f} | {k[0]:.3f} | {k[1]:.3f} | {k[2]:.3f} | "
            f"up to {cover:.2f} w_b = {cover * base_rpm:.0f} rpm (of 5000) |"
        )
    v = VehicleParams()
    kmh = 3.6 * v.wheel_radius / v.gear_ratio * 2 * np.pi / 60  # [km/h per motor rpm]
    for m in ms:
        if m.source is not None:
            t_s, wb_s = envelope_corner(m.source)
            top = m.source.speed_max / wb_s * base_rpm  # [rpm] on this car
            if top < 120.0 / kmh:
                lines += ["", f"The NEDC's 120 km/h is {120.0 / kmh:.0f} rpm at the motor; above "
                          f"{top:.0f} rpm ({top * kmh:.0f} km/h) the scaled {m.label.split(',')[0]} "
                          "map holds the efficiency of its top-speed row."]
    lines += [
        "",
        "## OTD, ED and FWD on the whole NEDC (paper mode)",
        "",
        "| motor | f_r | OTD kJ | ED kJ | FWD kJ | OTD saving vs ED | OTD saving vs FWD | "
        "saved vs ED / vs FWD [kJ] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in ms:
        for f_r in F_R:
            r = results[(m.key, f_r)]
            e = r["energy"]
            lines.append(
                f"| {m.label} | {f_r} | {e['otd']:.2f} | {e['even']:.2f} | {e['fwd']:.2f} | "
                f"{r['vs_ed']:.3f} % | {r['vs_fwd']:.3f} % | {e['even'] - e['otd']:.1f} / "
                f"{e['fwd'] - e['otd']:.1f} |"
            )
    lines.append(
        f"| paper (Table 3) | – | {PAPER['otd']:.2f} | {PAPER['even']:.2f} | {PAPER['fwd']:.2f} | "
        f"{paper_ed:.3f} % | {paper_fwd:.3f} % | {PAPER['even'] - PAPER['otd']:.1f} / "
        f"{PAPER['fwd'] - PAPER['otd']:.1f} |"
    )
    d = results[("synthetic", 0.012)]["energy"]
    same = all(abs(d[k] - GOLDEN[k]) <= 0.011 for k in GOLDEN)
    lines += [
        "",
        f"Cross-check: the plant default (synthetic, f_r = 0.012) gives OTD {d['otd']:.2f} kJ and "
        f"ED {d['even']:.2f} kJ, "
        + ("the figures of `docs/paper/table3.md` (5171.00, 5272.02 kJ)." if same else
           "which DIFFERS from `docs/paper/table3.md` (5171.00, 5272.02 kJ)."),
        "",
        "## Low-load (idle) loss",
        "",
        "Per model, at half the base speed (1194 rpm, 39 km/h): the efficiency at 5, 10 and "
        "50 % of the peak torque, and L(5 %)/L(50 %), the loss power at 5 % of the peak torque "
        "over that at 50 % (also at the base speed; 1 % for a pure copper loss ~T^2, 100 % for "
        "a pure no-load loss).",
        "",
        "| motor | eta at 5 / 10 / 50 % T_pk, 0.5 w_b | L(5 %)/L(50 %) at 0.5 w_b | at w_b |",
        "|---|---|---|---|",
    ]
    for m in ms:
        lines.append(
            f"| {m.label} | {eta_at(m.model, 0.05):.3f} / {eta_at(m.model, 0.10):.3f} / "
            f"{eta_at(m.model, 0.5):.3f} | {_pct(load_ratio(m.model, 0.5))} | {_pct(load_ratio(m.model, 1.0))} |"
        )
    lines += [
        "",
        "Per run (NEDC): W+, the positive traction work at the wheels of ED's run, sum max(0, "
        "(m_eff du/dt + f_r m g + rho C_D A_f u^2 / 2) u) dt with m_eff = m + 4 J_w / r_w^2 "
        "(from the speed trace); the motor loss sum P_loss(T_i, w_i) dt over the four motors "
        "(on the map at each control step's mean torque: approximate, it does not close the "
        "battery balance exactly) and its share of the battery energy; for the synthetic models "
        "the no-load part sum P_nl(w_i) dt over the energised motors (an efficiency map has no "
        "such term: its loss P_mech (1/eta - 1) vanishes with the torque). The rest of the "
        "battery energy is mostly the reducer (eta_g = 0.9). Unmeasured: the share of ED's "
        "motor loss at relative points where the ADVISOR file has no measurement, below its "
        "lowest non-zero torque or speed (the efficiency is interpolated there towards the "
        "file's placeholder at zero torque or speed, 0.3 for PM58, 0.2 for PM32) / above the "
        "source's own envelope.",
        "",
        "| motor | f_r | ED: W+ [kJ] | ED motor loss [kJ] (of ED energy) | ED no-load loss [kJ] "
        "(of ED motor loss) | OTD motor loss [kJ] | OTD no-load loss [kJ] | ED loss unmeasured: "
        "low T or n / above source envelope |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in ms:
        for f_r in F_R:
            r = results[(m.key, f_r)]
            unm = (f"{_pct(r['unmeasured'])} / {_pct(r['outside'])}" if "unmeasured" in r else "–")
            nl = r["no_load_kJ"]
            nl_ed = (f"{nl['even']:.1f} ({_pct(nl['even'] / r['loss_kJ']['even'])})" if nl else "–")
            nl_otd = f"{nl['otd']:.1f}" if nl else "–"
            lines.append(
                f"| {m.label} | {f_r} | {r['traction_kJ']:.0f} | {r['loss_kJ']['even']:.1f} "
                f"({_pct(r['loss_share'])}) | {nl_ed} | {r['loss_kJ']['otd']:.1f} | {nl_otd} | {unm} |"
            )
    if fig_name:
        lines += ["", f"![efficiency maps on the car's envelope; saving vs loss share]({fig_name})",
                  "", f"`{fig_name}`: the three maps on this car's envelope (efficiency contours, "
                  "motoring) and OTD's saving vs ED against ED's NEDC motor loss as a share of "
                  "ED's battery energy, for all eight cases."]
    lines += ["", "## Conclusion", ""] + conclusion(ms, results, paper_ed, paper_fwd)
    lines += ["", f"Wall time of the command: {wall_s:.0f} s.", ""]
    return "\n".join(lines)


def conclusion(ms: list[Motor], results: dict, paper_ed: float, paper_fwd: float) -> list[str]:
    """Sentences built from the numbers (orderings are checked, not assumed)."""
    base = results[("synthetic", 0.012)]
    var = results[("variant", 0.012)]
    lo = results[("synthetic", 0.008)]
    e = base["energy"]
    saved = e["even"] - e["otd"]
    paper_saved = PAPER["even"] - PAPER["otd"]
    nl = base["no_load_kJ"]["even"]
    rows = sorted((r["loss_share"], r["vs_ed"]) for r in results.values())
    monotone = all(b[1] > a[1] for a, b in zip(rows, rows[1:]))
    etas = sorted((eta_at(m.model, 0.05), results[(m.key, 0.012)]["vs_ed"]) for m in ms)
    eta_mono = all(b[1] < a[1] for a, b in zip(etas, etas[1:]))
    ratios = sorted((load_ratio(m.model, 0.5), results[(m.key, 0.012)]["vs_ed"]) for m in ms)
    ratio_mono = all(b[1] > a[1] for a, b in zip(ratios, ratios[1:]))
    out = [
        f"* **The idle share of the plant default is not small.** The no-load loss is "
        f"{nl:.0f} kJ, {_pct(nl / base['loss_kJ']['even'])} of ED's NEDC motor loss "
        f"({base['loss_kJ']['even']:.0f} kJ): ED's median motor torque while energised is "
        f"{base['ed_median_torque']:.1f} N m (copper loss {base['ed_copper_W']:.1f} W) against a "
        f"mean no-load loss of {base['ed_no_load_W']:.0f} W per energised motor. OTD drives on two "
        f"of its four motors in {_pct(base['otd_one_axle'])} of its driving steps.",
        f"* **In kJ the default already saves about what the paper saves; the percentage is "
        f"halved by the larger denominator.** OTD saves {saved:.1f} kJ vs ED (paper "
        f"{paper_saved:.1f} kJ, {100 * saved / paper_saved:.0f} % of it), but ED needs "
        f"{e['even']:.0f} kJ here against {PAPER['even']:.0f} kJ in the paper "
        f"({e['even'] / PAPER['even']:.2f} x). Set against the paper's ED energy our "
        f"{saved:.1f} kJ would be {100 * saved / PAPER['even']:.2f} % (paper {paper_ed:.2f} %). "
        f"ED's positive traction work at the wheels alone is {base['traction_kJ']:.0f} kJ here "
        f"(divided by the reducer's 0.9: {base['traction_kJ'] / 0.9:.0f} kJ), "
        + (f"already more than the paper's {PAPER['even']:.0f} kJ for ED, so the paper's car (or "
           "its cycle, or its accounting) needs far less energy per NEDC than this one; the paper "
           "does not give the data to say which." if base["traction_kJ"] / 0.9 > PAPER["even"] else
           f"below the paper's {PAPER['even']:.0f} kJ for ED."),
        f"* **Rolling resistance** is only a small part of that: f_r 0.012 -> 0.008 lowers ED's "
        f"energy from {e['even']:.0f} to {lo['energy']['even']:.0f} kJ; the saving stays "
        f"{lo['energy']['even'] - lo['energy']['otd']:.1f} kJ and rises from {base['vs_ed']:.2f} % "
        f"to {lo['vs_ed']:.2f} % vs ED (vs FWD {base['vs_fwd']:.2f} % -> {lo['vs_fwd']:.2f} %).",
        f"* **A larger idle loss closes the gap vs ED but not vs FWD.** With P_0 = "
        f"{VARIANT_P_CONST:.0f} W (variant) OTD saves {var['vs_ed']:.2f} % vs ED "
        f"({var['energy']['even'] - var['energy']['otd']:.0f} kJ, paper {paper_ed:.2f} %) but only "
        f"{var['vs_fwd']:.2f} % vs FWD (default {base['vs_fwd']:.2f} %, paper {paper_fwd:.2f} %): "
        "a larger no-load loss makes the two-motor FWD better too (OTD on two motors in "
        f"{_pct(var['otd_one_axle'])} of its driving steps, default {_pct(base['otd_one_axle'])}). "
        "The paper's FWD costs more than its ED in the urban part (1431.29 vs 1406.36 kJ), which "
        "needs a loss that grows steeply with torque at urban loads: a larger idle share moves "
        "the other way.",
    ]
    for m in ms[2:]:
        r = results[(m.key, 0.012)]
        out.append(
            f"* **{m.label}**: eta = {eta_at(m.model, 0.05):.2f} at 5 % of the peak torque (default "
            f"{eta_at(ms[0].model, 0.05):.2f}); ED {r['energy']['even']:.0f} kJ, OTD saves "
            f"{r['vs_ed']:.2f} % vs ED and {r['vs_fwd']:.2f} % vs FWD. The map's poor low-load "
            f"efficiency makes ED's motor loss {_pct(r['loss_share'])} of its energy (default "
            f"{_pct(base['loss_share'])}); {_pct(r['unmeasured'])} of that loss lies below the "
            "file's lowest measured torque or speed, where its efficiency is an interpolation "
            "towards the placeholder, so part of this saving rests on unmeasured data."
        )
    out.append(
        "* **What orders the saving vs ED**: across the eight cases it "
        + ("rises" if monotone else "does not rise")
        + " monotonically with ED's motor loss as a share of ED's energy "
        f"({_pct(rows[0][0])} -> {rows[0][1]:.2f} %, ..., {_pct(rows[-1][0])} -> {rows[-1][1]:.2f} %); "
        "over the four models (f_r = 0.012) it "
        + ("falls" if eta_mono else "does not fall")
        + " monotonically with the efficiency at 5 % torque and "
        + ("rises" if ratio_mono else "does not rise")
        + " monotonically with L(5 %)/L(50 %)."
    )
    out.append(
        "* **Verdict**: the note's explanation, a small idle share, does not hold as stated: "
        f"the default's no-load loss is already {_pct(nl / base['loss_kJ']['even'])} of its NEDC "
        f"motor loss, and OTD's saving in kJ is {100 * saved / paper_saved:.0f} % of the paper's. "
        f"What halves the percentage is mainly the denominator: this car needs "
        f"{e['even'] / PAPER['even']:.2f} x the paper's NEDC energy. A lossier low-load corner "
        "(the 100 W variant, the measured maps) raises the percentage, to "
        f"{min(r['vs_ed'] for k, r in results.items() if k[0] != 'synthetic'):.1f}-"
        f"{max(r['vs_ed'] for r in results.values()):.1f} % vs ED, and the variant matches the "
        f"paper's {paper_ed:.2f} % within {abs(var['vs_ed'] - paper_ed):.2f} points, but only by "
        f"saving {var['energy']['even'] - var['energy']['otd']:.0f} kJ "
        f"({(var['energy']['even'] - var['energy']['otd']) / paper_saved:.1f} x the paper's "
        f"{paper_saved:.0f} kJ). The paper does not give its map, and the saving vs FWD stays "
        "below the paper's in every case (at most "
        f"{max(r['vs_fwd'] for r in results.values()):.2f} % against {paper_fwd:.2f} %)."
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "paper", help="output folder")
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data",
                    help="the shared data folder (holds motors/*.csv)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    ms = motors(args.data)
    results = {}
    for m in ms:
        for f_r in F_R:
            t = time.perf_counter()
            r = results[(m.key, f_r)] = run_case(m, f_r)
            e = r["energy"]
            print(f"{m.label:40s} f_r={f_r}: OTD {e['otd']:.2f}  ED {e['even']:.2f}  FWD {e['fwd']:.2f} kJ  "
                  f"vs ED {r['vs_ed']:.3f} %  vs FWD {r['vs_fwd']:.3f} %  ED loss/energy "
                  f"{_pct(r['loss_share'])}  ({time.perf_counter() - t:.0f} s)", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    fig = "fig_sensitivity.png"
    fig_ok = figure(ms, results, args.out / fig)
    text = markdown(ms, results, time.perf_counter() - t0, fig if fig_ok else None)
    (args.out / "sensitivity.md").write_text(text)
    print(f"wrote {args.out / 'sensitivity.md'}" + (f" and {args.out / fig}" if fig_ok else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
