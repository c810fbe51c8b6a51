"""Build ``agents/trained/REPORT.md``: trained policies against OTD, even and FWD.

    python -m agents.report [--trained agents/trained] [--quick]

For every task folder ``agents/trained/<EnvName-vN>/<algo>-seed<k>/`` it evaluates each
policy (deterministic, seed 0, the same env configuration as the baselines) on the
headline configuration and on the secondary and generalisation configurations, and writes
``REPORT.md``, ``report.json`` and ``learning_curves_<task>.png``. Mean and 95 % interval
over seeds use Student's t. ``--quick`` skips the generalisation runs. The headline also shows,
per group of runs, the best constant of its own structure (:func:`best_constants`, no learning)
and says whether every seed beats it.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from agents.policy import load_policy
from agents.run_config import RunConfig
from otd_gym.evaluate import evaluate, make_env
from otd_gym.metrics import J2951_KEYS

ROOT = Path(__file__).resolve().parents[1]
SHARED_CYCLES = ROOT.parent / "shared" / "data" / "cycles"
BASELINES = ("otd", "even", "fwd")
T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571}

TASKS: dict[str, dict[str, Any]] = {
    "EVLaneChange-v0": {
        "env": "otd_gym/EVLaneChange-v0",
        "headline": ("lane change, mu 0.55, 40 km/h", {"mu": 0.55}),
        "metric": "yaw_rate_rmse",
        "row": "lane_change",  # the judge's row kind for the best constant: a manoeuvre
        "secondary": [("lane change, mu 0.8", {"mu": 0.8})],
        "general": [("lane change, mu 0.3", {"mu": 0.3}), ("lane change, 60 km/h, mu 0.55",
                                                           {"mu": 0.55, "speed_kmh": 60.0})],
    },
    "EVCycle-v0": {
        "env": "otd_gym/EVCycle-v0",
        "headline": ("whole NEDC, mu 0.8, regen on", {"cycle": "nedc"}),
        "metric": "energy_kJ",
        "row": "nedc",  # a speed trace
        "secondary": [("whole NEDC, paper mode (regen off)", {"cycle": "nedc", "regen": False})],
        "general": "cycles",
    },
}
KEYS = ("energy_kJ", "energy_kJ_ke", "wh_per_km", "distance_km", "speed_rmse_kmh", "trace_valid", "yaw_rate_rmse",
        "max_abs_sideslip_rad", "path_rmse_m")


def policy_kind(cfg: RunConfig) -> str:
    """How the policy acts: raw wheel torques, or a residual on OTD (its mode and scale)."""
    r = cfg.residual_spec
    if not r.active:
        return "raw torques"
    return (f"residual on OTD, mode {r.mode}, scale {r.scale:g}"
            + (f", decision every {r.hold} steps" if r.hold > 1 else "")
            + (f", distance keeper {r.distance_gain:g} 1/s" if r.distance_gain > 0 else ""))


def mean_ci(values: list[float]) -> tuple[float, float]:
    v = np.asarray(values, float)
    if v.size < 2:
        return float(v.mean()), float("nan")
    return float(v.mean()), float(T975.get(v.size - 1, 1.96) * v.std(ddof=1) / math.sqrt(v.size))


def policies(task_dir: Path) -> dict[str, list[Path]]:
    out: dict[str, list[Path]] = {}
    for run in sorted(task_dir.glob("*-seed*")):
        if (run / "model.zip").is_file():
            out.setdefault(run.name.split("-seed")[0], []).append(run)
    return out


def run_config(env: str, kwargs: dict, runs: dict[str, list[Path]]) -> dict[str, Any]:
    res: dict[str, Any] = {"baselines": {}, "policies": {}}
    for b in BASELINES:
        res["baselines"][b] = evaluate(b, env, kwargs, episodes=1, seed=0)["mean"]
    for algo, dirs in runs.items():
        res["policies"][algo] = {d.name: _evaluate_run(d, env, kwargs) for d in dirs}
    return res


def best_constants(env: str, kwargs: dict, runs: dict[str, list[Path]], otd: dict[str, Any],
                   row: str, trace_km: float | None = None) -> dict[str, dict[str, Any]]:
    """Per group of runs, the best constant of its own structure on this configuration: the
    judge's ablation of the learning (:mod:`agents.judge`): the run's structure with the policy's
    output held at each corner and the centre of its action box, the best by the row's own
    criterion (:func:`agents.judge.best_constant`: on a speed trace the lowest Wh/km among those
    that keep control and the trace, within 0.5 % of the trace's distance ``trace_km`` where given,
    on a manoeuvre the lowest yaw-rate RMSE among those that
    keep control with ``energy_kJ_ke`` <= otd's). Groups of one structure share the cells."""
    from agents import judge as J

    out: dict[str, dict[str, Any]] = {}
    done: dict[str, dict[str, Any]] = {}
    for group, dirs in runs.items():
        model = dirs[0] / "model.zip"
        key = J.structure_of(model)
        if key not in done:
            cells = {J.constant_key(c): evaluate(str(model), env, kwargs, episodes=1, seed=0,
                                                 agent_kwargs={"constant": list(c)})["episodes"][0]
                     for c in J.constant_set(*J.recipe_box(model), floor_row=False)}
            best = J.best_constant(row, cells, otd, trace_km)
            done[key] = {**best, "metrics": cells.get(best["best"]) if best["best"] else None}
        out[group] = done[key]
    return out


def _evaluate_run(run: Path, env_id: str, kwargs: dict) -> dict[str, Any]:
    env = make_env(env_id, kwargs)
    try:
        return evaluate(load_policy(run, env), env_id, kwargs, episodes=1, seed=0)["mean"]
    finally:
        env.close()


def _fmt(x: float, key: str) -> str:
    if not math.isfinite(x):
        return "–"
    if key == "trace_valid":
        return f"{x:.2f}"
    return f"{x:.5g}"


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def table(res: dict[str, Any], keys=KEYS) -> list[str]:
    if any(math.isfinite(_num(r.get("er_pct"))) for r in res["baselines"].values()):
        keys = tuple(keys) + J2951_KEYS  # a speed trace: the SAE J2951 ratings beside the energy
    lines = ["| agent | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for algo, seeds in res["policies"].items():
        cells = []
        for k in keys:
            m, ci = mean_ci([_num(s.get(k)) for s in seeds.values()])
            cells.append(f"{_fmt(m, k)} ± {ci:.2g}" if math.isfinite(ci) else _fmt(m, k))
        lines.append(f"| **{algo}** (mean ± 95 %, {len(seeds)} seeds) | " + " | ".join(cells) + " |")
        for name, s in seeds.items():
            lines.append(f"| {name} | " + " | ".join(_fmt(_num(s.get(k)), k) for k in keys) + " |")
    from agents.judge import CONST_LABEL

    for group, b in res.get("constants", {}).items():
        m = b["metrics"]
        cells = [_fmt(_num(m.get(k)), k) for k in keys] if m else ["–"] * len(keys)
        lines.append(f"| {group} {CONST_LABEL} {b['best'] or '(none qualifies)'} | " + " | ".join(cells) + " |")
    for b, row in res["baselines"].items():
        lines.append(f"| {b} | " + " | ".join(_fmt(_num(row.get(k)), k) for k in keys) + " |")
    return lines


def verdict(task: str, res: dict[str, Any], cycle_distance_km: float | None) -> list[str]:
    from agents import judge as J

    spec = TASKS[task]
    metric = spec["metric"]
    otd = res["baselines"]["otd"]
    lines = []

    def held(s: dict[str, Any]) -> bool:
        """The conditions a seed keeps for its figure to count, against otd and against its constant:
        the trace and its distance on a cycle, the speed and otd's peak sideslip on a manoeuvre."""
        if metric == "energy_kJ":
            return bool(s["trace_valid"]) and J.keeps_distance(s, cycle_distance_km)
        return float(s["speed_rmse_kmh"]) <= 2.0 and \
            float(s["max_abs_sideslip_rad"]) <= float(otd["max_abs_sideslip_rad"])

    for algo, seeds in res["policies"].items():
        ok_all = True
        gains = []
        for s in seeds.values():
            ok = float(s[metric]) < float(otd[metric]) and held(s)
            ok_all &= ok
            gains.append(100.0 * (float(s[metric]) / float(otd[metric]) - 1.0))
        g, ci = mean_ci(gains)
        lines.append(f"- {algo}: {metric} {g:+.2f} % vs OTD (lower is better; 95 % ± {ci:.2g}); every seed "
                     f"strictly better with the conditions held: **{'yes' if ok_all else 'no'}**")
        b = res.get("constants", {}).get(algo)
        if b is not None:
            # the learned result counts only against its structure's best constant, by that row's criterion
            key = "wh_per_km" if J.is_trace_row(spec["row"]) else "yaw_rate_rmse"
            if b["metrics"] is None:
                said = f"no constant of its structure qualifies ({b['criterion']})"
            else:
                ref = float(b["metrics"][key])
                beats = all(float(s[key]) < ref and held(s) for s in seeds.values())
                said = (f"every seed's {key} below its structure's best constant {b['best']} ({ref:.5g}; "
                        f"{b['criterion']}, {b['eligible']} of {b['run']} constants eligible), with the "
                        f"conditions held: **{'yes' if beats else 'no'}**")
            lines.append(f"- {algo}: {said}")
    return lines


def curves(task_dir: Path, task: str, runs: dict[str, list[Path]], otd: dict) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metric = TASKS[task]["metric"]
    fig, ax = plt.subplots(figsize=(7, 4))
    any_line = False
    for dirs in runs.values():
        for d in dirs:
            f = d / "evaluations.csv"
            if not f.is_file():
                continue
            rows = list(csv.DictReader(f.open()))
            ax.plot([int(r["timesteps"]) for r in rows], [float(r[metric]) for r in rows],
                    marker=".", label=d.name)
            any_line = True
    if not any_line:
        plt.close(fig)
        return None
    ax.axhline(float(otd[metric]), color="k", ls="--", label="otd")
    ax.set(xlabel="env steps", ylabel=metric, title=f"{task}: deterministic evaluation during training")
    ax.legend(fontsize=7)
    fig.tight_layout()
    name = f"learning_curves_{task}.png"
    fig.savefig(task_dir.parent / name, dpi=100)
    plt.close(fig)
    return name


def generalist_section(trained: Path) -> list[str]:
    """The generalist's judgement (``python -m agents.judge`` writes ``generalist/JUDGE.md``:
    every scenario row and shared cycle, the floors per seed of the reported recipe, J2951
    beside energy), its headings one level down, a pointer to the recipes tried before it
    (``docs/experiments.md``) and the lane-change Pareto figure where it has been drawn."""
    judge = trained / "generalist" / "JUDGE.md"
    if not judge.is_file():
        return []
    lines = [("#" + ln if ln.startswith("#") else ln) for ln in judge.read_text().splitlines()]
    out = [lines[0].replace("## ", "## Generalist: ", 1) if lines else "## Generalist", *lines[1:], ""]
    out += ["The recipes tried before the reported one, with their headline figures and the commit that "
            "holds their runs: [`docs/experiments.md`](../../docs/experiments.md).", ""]
    pareto = ROOT / "docs" / "pareto" / "pareto.png"
    if pareto.is_file():
        out += ["Energy against yaw-rate RMSE on the lane change, with OTD's w-front "
                "(`docs/pareto/pareto.md` for its command and table):", "",
                "![lane-change Pareto](../../docs/pareto/pareto.png)", ""]
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trained", default=str(ROOT / "agents" / "trained"))
    p.add_argument("--quick", action="store_true")
    p.add_argument("--generalist-only", action="store_true",
                   help="rewrite only the generalist section of an existing REPORT.md (from JUDGE.md)")
    args = p.parse_args(argv)
    trained = Path(args.trained)
    if args.generalist_only:
        path = trained / "REPORT.md"
        text = path.read_text() if path.is_file() else ""
        head = text.split("\n## Generalist: ", 1)[0].rstrip("\n")
        section = generalist_section(trained)
        path.write_text(head + ("\n\n" + "\n".join(section) if section else "") + "\n")
        print("\n".join(section))
        return 0
    md = ["# Trained policies against OTD", "",
          "Generated by `python -m agents.report` (evaluation: deterministic actions, seed 0, the same "
          "env configuration for every agent; the policies see only their observation).", ""]
    report: dict[str, Any] = {}
    from otd_gym.scenarios.cycles import load_cycle

    for task, spec in TASKS.items():
        task_dir = trained / task
        runs = policies(task_dir) if task_dir.is_dir() else {}
        if not runs:
            continue
        env = spec["env"]
        md += [f"## {task}", ""]
        kinds = sorted({f"{d.name.split('-seed')[0]}: {policy_kind(RunConfig.load(d))}"
                        for dirs in runs.values() for d in dirs})
        md += ["Policies: " + "; ".join(kinds) + ".", ""]
        title, kw = spec["headline"]
        head = run_config(env, kw, runs)
        dist = load_cycle("nedc").distance_km if task == "EVCycle-v0" else None
        head["constants"] = best_constants(env, kw, runs, head["baselines"]["otd"], spec["row"], dist)
        report[task] = {"headline": {"title": title, "env_kwargs": kw, **head}}
        md += [f"### Headline: {title} (`{env}`, {kw})", "", *table(head), "", *verdict(task, head, dist), ""]
        for title2, kw2 in spec["secondary"]:
            sec = run_config(env, kw2, runs)
            report[task].setdefault("secondary", []).append({"title": title2, "env_kwargs": kw2, **sec})
            md += [f"### {title2} ({kw2})", "", *table(sec), ""]
        if not args.quick:
            gens = []
            if spec["general"] == "cycles":
                if SHARED_CYCLES.is_dir():
                    gens = [(f"cycle {c.stem}", {"cycle": str(c)}) for c in sorted(SHARED_CYCLES.glob("*.csv"))
                            if c.stem != "nedc"]
            else:
                gens = spec["general"]
            if gens:
                train_kw = sorted({json.dumps({k: v for k, v in RunConfig.load(d).env_kwargs.items()
                                               if not k.startswith("w_")})
                                   for dirs in runs.values() for d in dirs})
                md += ["### Other configurations", "",
                       f"The policies were trained with env kwargs {', '.join(train_kw)} (reward weights "
                       "left out); a configuration inside those ranges is not a held-out one.", "",
                       "| configuration | agent | wh_per_km | vs OTD | distance vs trace | trace_valid | "
                       "yaw_rate_rmse | max_abs_sideslip_rad |", "|---|---|---|---|---|---|---|---|"]
            for title3, kw3 in gens:
                g = run_config(env, kw3, runs)
                d_ref = load_cycle(kw3["cycle"]).distance_km if "cycle" in kw3 else None
                report[task].setdefault("generalisation", []).append({"title": title3, "env_kwargs": kw3, **g})
                otd = g["baselines"]["otd"]
                rows = [(b, r) for b, r in g["baselines"].items()]
                rows += [(name, s) for seeds in g["policies"].values() for name, s in seeds.items()]
                for name, r in rows:
                    rel = 100.0 * (float(r["wh_per_km"]) / float(otd["wh_per_km"]) - 1.0)
                    dd = f"{100.0 * (float(r['distance_km']) / d_ref - 1.0):+.2f} %" if d_ref else "–"
                    md.append(f"| {title3} | {name} | {float(r['wh_per_km']):.2f} | {rel:+.2f} % | {dd} | "
                              f"{bool(r['trace_valid'])} | {float(r['yaw_rate_rmse']):.5f} | "
                              f"{float(r['max_abs_sideslip_rad']):.4f} |")
            md.append("")
        img = curves(task_dir, task, runs, head["baselines"]["otd"])
        if img:
            md += [f"![learning curves]({img})", ""]
        md += ["### Training cost", "", "Steps are the policy's decisions (with a held decision, "
               "`residual_hold` control steps each).", "",
               "| run | steps | minutes | policy | command |", "|---|---|---|---|---|"]
        for dirs in runs.values():
            for d in dirs:
                cfg = RunConfig.load(d)
                md.append(f"| {task}/{d.name} | {cfg.timesteps} | {cfg.train_minutes} | "
                          f"{policy_kind(cfg)} | `{cfg.command}` |")
        md.append("")
    md += generalist_section(trained)
    (trained / "REPORT.md").write_text("\n".join(md) + "\n")
    (trained / "report.json").write_text(json.dumps(report, indent=1, default=float) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
