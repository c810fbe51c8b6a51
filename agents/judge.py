"""Judge the generalist: one learned controller against OTD on every env the project has.

    python -m agents.judge [--runs agents/trained/generalist] [--agents otd,even] [--with-dp]
        [--reuse JSON [--rerun AGENTS]]

Every run folder ``<recipe>-seed<k>`` under ``--runs`` (a policy trained on
``otd_gym/EVMixture-v0``; the committed ones are the reported recipe's seeds,
``sac_gripnoke-seed0/1/2``, and ``docs/experiments.md`` lists the recipes tried before it)
and the baselines drive, one deterministic episode each (seed 0, the same env for every
agent, the look-ahead option on for all so that every agent sees the same observation):

* every row of ``python -m otd_gym scenarios`` (manoeuvres, faults, split-mu, mu steps,
  NEDC, the built-in routes);
* every cycle in ``../shared/data/cycles/`` (``EVCycle-v0``, mu 0.8, regen on).

It then checks the issue's floors for each seed and writes ``JUDGE.md`` and
``judge.json`` into ``--runs``:

1. wherever ``otd`` keeps control (and, with a trace, the trace) the policy does too;
2. whole NEDC at least 2 % below ``otd``'s energy, trace valid, distance within 0.5 % of
   the trace's; Wh/km below ``otd`` on every shared cycle and every built-in route;
3. lane change mu 0.55 / 40 km/h: yaw-rate RMSE <= 0.75 x ``otd``'s, energy <= ``otd``'s,
   speed RMSE <= 1 km/h, peak sideslip <= ``otd``'s; on every built-in route yaw-rate RMSE
   and Wh/km both below ``otd``'s.

``--with-dp`` adds the ``dp`` oracle (it knows the whole trace: labelled as such) on NEDC
and WLTC and the share of its saving each policy reaches.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from otd_gym.metrics import J2951_KEYS
from otd_gym.scenario_table import Scenario, run_one, scenarios

ROOT = Path(__file__).resolve().parents[1]
SHARED_CYCLES = ROOT.parent / "shared" / "data" / "cycles"
LANE_CHANGE = "lane_change_mu055"
DEFAULT_RUNS = ROOT / "agents" / "trained" / "generalist"
ROUTE_ROWS = ("route_urban", "route_rural", "route_motorway")
TRACE_ROWS = ("nedc", "cycle_", "shared_", "route_")  # rows with a speed trace


def rows(cycle_dir: Path = SHARED_CYCLES) -> list[Scenario]:
    """The judged rows: the scenario table's and the shared cycles, all with the look-ahead."""
    out = [replace(sc, env_kwargs={**sc.env_kwargs, "preview": True}) for sc in scenarios()]
    if cycle_dir.is_dir():
        for c in sorted(cycle_dir.glob("*.csv")):
            out.append(Scenario(f"shared_{c.stem}", f"whole {c.stem} (shared/data/cycles), mu 0.8, regen",
                                "otd_gym/EVCycle-v0", {"cycle": str(c), "preview": True}, ()))
    return out


def _num(m: dict[str, Any], key: str) -> float:
    v = m.get(key)
    return float("nan") if v is None else float(v)


def floors(res: dict[str, dict[str, dict[str, Any]]], policy: str, trace_km: dict[str, float]) -> list[dict[str, Any]]:
    """The floors of the issue for one policy: a list of ``{floor, row, ok, detail}``."""
    out: list[dict[str, Any]] = []

    def add(floor: str, row: str, ok: bool, detail: str) -> None:
        out.append({"floor": floor, "row": row, "ok": bool(ok), "detail": detail})

    for row, runs in res.items():
        otd, pol = runs["otd"], runs[policy]
        if otd.get("terminated"):
            continue
        keeps = not pol.get("terminated")
        if otd.get("trace_valid") is True and row.startswith(TRACE_ROWS):
            keeps = keeps and pol.get("trace_valid") is True
        add("1 control and trace", row, keeps,
            f"terminated {pol.get('terminated')}, trace_valid {pol.get('trace_valid')}")
    if "nedc" in res:
        otd, pol = res["nedc"]["otd"], res["nedc"][policy]
        rel = _num(pol, "energy_kJ") / _num(otd, "energy_kJ") - 1.0
        dist = _num(pol, "distance_km") / trace_km["nedc"] - 1.0 if "nedc" in trace_km else float("nan")
        add("2 NEDC energy -2 %", "nedc", rel <= -0.02 and pol.get("trace_valid") is True and abs(dist) <= 0.005,
            f"energy {100 * rel:+.2f} % vs otd, trace_valid {pol.get('trace_valid')}, distance {100 * dist:+.2f} %")
    for row, runs in res.items():
        if row.startswith(("shared_", "route_")):
            otd, pol = runs["otd"], runs[policy]
            rel = _num(pol, "wh_per_km") / _num(otd, "wh_per_km") - 1.0
            add("2 Wh/km below otd", row, rel < 0,
                f"Wh/km {_num(pol, 'wh_per_km'):.2f} vs {_num(otd, 'wh_per_km'):.2f} ({100 * rel:+.2f} %)")
    if LANE_CHANGE in res:
        otd, pol = res[LANE_CHANGE]["otd"], res[LANE_CHANGE][policy]
        y = _num(pol, "yaw_rate_rmse") / _num(otd, "yaw_rate_rmse")
        e = _num(pol, "energy_kJ") / _num(otd, "energy_kJ")
        ok = (y <= 0.75 and e <= 1.0 and _num(pol, "speed_rmse_kmh") <= 1.0
              and _num(pol, "max_abs_sideslip_rad") <= _num(otd, "max_abs_sideslip_rad"))
        add("3 lane change yaw and energy", LANE_CHANGE, ok,
            f"yaw RMSE x{y:.3f} of otd, energy x{e:.4f}, speed RMSE {_num(pol, 'speed_rmse_kmh'):.2f} km/h, "
            f"sideslip {_num(pol, 'max_abs_sideslip_rad'):.4f} vs {_num(otd, 'max_abs_sideslip_rad'):.4f} rad")
    for row in ROUTE_ROWS:
        if row in res:
            otd, pol = res[row]["otd"], res[row][policy]
            ok = (_num(pol, "yaw_rate_rmse") < _num(otd, "yaw_rate_rmse")
                  and _num(pol, "wh_per_km") < _num(otd, "wh_per_km"))
            add("3 route yaw and Wh/km", row, ok, f"yaw RMSE {_num(pol, 'yaw_rate_rmse'):.5f} vs "
                f"{_num(otd, 'yaw_rate_rmse'):.5f}, Wh/km {_num(pol, 'wh_per_km'):.2f} vs {_num(otd, 'wh_per_km'):.2f}")
    return out


def _dp_rows(res: dict[str, Any], agents: list[str], old: dict[str, Any] | None = None) -> list[str]:
    """The oracle's NEDC and WLTC figures and the share of its saving each agent reaches."""
    from otd_gym.evaluate import evaluate

    lines = ["", "## Against the `dp` energy limit [ORACLE: knows the whole trace]", "",
             "| cycle | dp [kJ] | otd [kJ] | " + " | ".join(f"{a} [kJ] (share of dp's saving)" for a in agents) + " |",
             "|---|---|---|" + "---|" * len(agents)]
    for row, kw in (("nedc", {"cycle": "nedc"}), ("shared_wltc_3b", {"cycle": str(SHARED_CYCLES / "wltc_3b.csv")})):
        if row not in res:
            continue
        dp = (old or {}).get(row, {}).get("dp") or evaluate("dp", "otd_gym/EVCycle-v0", {**kw, "preview": True})["mean"]
        res[row]["dp"] = {**dp, "oracle": True}
        e_otd = float(res[row]["otd"]["energy_kJ"])
        cells = []
        for a in agents:
            e = float(res[row][a]["energy_kJ"])
            share = (e_otd - e) / (e_otd - float(dp["energy_kJ"]))
            cells.append(f"{e:.2f} ({100 * share:.0f} %)")
        lines.append(f"| {row} | {float(dp['energy_kJ']):.2f} | {e_otd:.2f} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", default=str(DEFAULT_RUNS))
    p.add_argument("--agents", default="otd,even,planner,planner-coast",
                   help="baselines beside the policies (otd first; planner: OTD on the speed profile "
                        "distilled from dp, agents.planner; planner-coast: the same with its coast head)")
    p.add_argument("--only", default=None, help="comma-separated row names (default: all)")
    p.add_argument("--with-dp", action="store_true", help="add the dp oracle on NEDC and WLTC")
    p.add_argument("--reuse", default=None, metavar="JSON",
                   help="a judge.json of an earlier run: its cells (row, agent) are taken as they are and "
                        "only the missing ones run (the runs are deterministic)")
    p.add_argument("--rerun", default="", metavar="AGENTS",
                   help="comma-separated agents or policies whose cells run again despite --reuse "
                        "(one whose code or defaults changed)")
    args = p.parse_args(argv)
    old: dict[str, dict[str, Any]] = {}
    if args.reuse:
        old = json.loads(Path(args.reuse).read_text())["results"]
        again = {a for a in args.rerun.split(",") if a}
        old = {row: {a: m for a, m in cells.items() if a not in again} for row, cells in old.items()}
    runs_dir = Path(args.runs)
    policies = {d.name: str(d / "model.zip") for d in sorted(runs_dir.glob("*-seed*")) if (d / "model.zip").is_file()}
    if not policies:
        p.error(f"--runs {runs_dir}: no <algo>-seed<k>/model.zip there")
    baselines = [a for a in args.agents.split(",") if a]
    if baselines[:1] != ["otd"]:
        p.error(f"--agents {args.agents!r}: the first agent must be otd (the floors are against it)")
    scs = rows()
    if args.only:
        want = set(args.only.split(","))
        scs = [s for s in scs if s.name in want]
    from otd_gym.scenarios.cycles import load_cycle

    res: dict[str, dict[str, dict[str, Any]]] = {}
    t0 = time.time()
    for sc in scs:
        res[sc.name] = {}
        for label, agent in [(b, b) for b in baselines] + list(policies.items()):
            if label in old.get(sc.name, {}):
                res[sc.name][label] = old[sc.name][label]
                continue
            metrics, _ = run_one(sc, agent)
            res[sc.name][label] = metrics
        print(f"  {sc.name:28s} " + " ".join(f"{a}:{_num(m, 'energy_kJ'):.2f}kJ/{_num(m, 'yaw_rate_rmse'):.4f}"
                                             + ("†" if m.get("terminated") else "")
                                             for a, m in res[sc.name].items()), flush=True)
    trace_km = {"nedc": load_cycle("nedc").distance_km}
    planners = [b for b in baselines if b.startswith("planner")]  # no RL, judged as the policies are
    verdicts = {name: floors(res, name, trace_km) for name in [*planners, *policies]}
    cmd = "python -m agents.judge " + " ".join(argv if argv is not None else __import__("sys").argv[1:])
    md = ["# The generalist against OTD", "",
          f"Generated by `{cmd.strip()}` ({time.time() - t0:.0f} s). One deterministic episode per cell "
          "(seed 0), the same env and the look-ahead observation (`preview=True`) for every agent; a "
          "terminated run (loss of control) is marked †. Each cell is the one `python -m otd_gym evaluate "
          "--agent AGENT --env ENV --env-kwargs ... preview=true` prints.", "",
          "## Policies", "", "| policy | algo | acts as | steps | training [min] |", "|---|---|---|---|---|"]
    for name, zip_path in policies.items():
        cfg = json.loads((Path(zip_path).parent / "config.json").read_text())
        mode = f"residual on OTD, mode `{cfg.get('residual_mode')}`" if cfg.get("residual", 0) else "raw torques"
        if not cfg.get("ke_shaping", False):
            mode += " (trained without kinetic-energy shaping)"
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
        md += ["", "These are the seeds of the reported recipe; the recipes tried before it, their headline "
               "figures and the commit that holds their runs are in `docs/experiments.md`."]
    md += ["", "## Floors", "", "| policy | floor | rows passed | failed rows |", "|---|---|---|---|"]
    for name, v in verdicts.items():
        for floor in dict.fromkeys(x["floor"] for x in v):
            items = [x for x in v if x["floor"] == floor]
            bad = [f"{x['row']} ({x['detail']})" for x in items if not x["ok"]]
            md.append(f"| {name} | {floor} | {sum(x['ok'] for x in items)}/{len(items)} | "
                      f"{'; '.join(bad) if bad else '–'} |")
    labels = baselines + list(policies)
    md += ["", "## Every row", "", "Energy [kJ] / Wh/km / yaw-rate RMSE [rad/s] / trace valid (cycles and roads).",
           "", "| row | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
    for row, runs in res.items():
        cells = []
        for a in labels:
            m = runs[a]
            tv = "" if not row.startswith(TRACE_ROWS) else \
                (" ✓" if m.get("trace_valid") else " ✗")
            cells.append(f"{_num(m, 'energy_kJ'):.2f} / {_num(m, 'wh_per_km'):.1f} / {_num(m, 'yaw_rate_rmse'):.4f}{tv}"
                         + (" †" if m.get("terminated") else ""))
        md.append(f"| {row} | " + " | ".join(cells) + " |")
    md += ["", "## Drive quality (SAE J2951) beside energy, whole NEDC", "",
           "| agent | energy [kJ] | er_pct | dr_pct | eer_pct | ascr_pct | iwr_pct | rmsse_kmh |",
           "|---|---|---|---|---|---|---|---|"]
    if "nedc" in res:
        for a in labels:
            m = res["nedc"][a]
            md.append(f"| {a} | {_num(m, 'energy_kJ'):.2f} | "
                      + " | ".join(f"{_num(m, k):+.2f}" for k in J2951_KEYS) + " |")
    if args.with_dp:
        md += _dp_rows(res, planners + list(policies), old)
    md.append("")
    (runs_dir / "JUDGE.md").write_text("\n".join(md))
    from otd_gym.evaluate import to_jsonable

    (runs_dir / "judge.json").write_text(json.dumps(to_jsonable({"command": cmd, "results": res, "floors": verdicts}),
                                                    indent=1) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
