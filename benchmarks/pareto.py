"""Energy vs yaw-rate tracking on the lane change: OTD's trade-off front and the others.

Run from the repository root::

    python benchmarks/pareto.py [--mu 0.55 0.8] [--agents PATH_OR_LABEL=PATH ...] [--out docs/pareto]

Evaluates on ``otd_gym/EVLaneChange-v0`` (40 km/h, one episode, seed 0) at each road mu:

* ``otd`` with a fixed weight ``w = 0, 0.1, ..., 1`` of eq. (26), ``J = w Js_hat + (1 - w)
  Je_hat`` (``baselines.otd.OTD(env, w=...)``), and with the paper's fuzzy weight;
* ``even`` (:class:`baselines.simple.Even`), ``fwd`` (:class:`baselines.simple.FrontWheelDrive`)
  and ``mpc`` (:class:`baselines.mpc.MPC`, its defaults), plus the MPC at a few other
  yaw weights / energy prices / demand weights (:data:`MPC_FRONT`), its own trade-off front;
* any extra agents given with ``--agents`` (a trained model's ``.zip`` path, optionally
  ``label=path``), evaluated through :func:`otd_gym.evaluate.evaluate` as given.

Writes ``OUT/pareto.md`` (the command, one table per mu: battery energy [kJ], yaw-rate
RMSE [rad/s], peak sideslip [rad], speed RMSE [km/h]) and ``OUT/pareto.png`` (energy vs
yaw-rate RMSE, OTD's w-front as a line), and prints the tables.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from baselines.mpc import MPC  # noqa: E402
from baselines.otd import OTD  # noqa: E402
from baselines.simple import Even, FrontWheelDrive  # noqa: E402
from otd_gym.evaluate import evaluate, make_env  # noqa: E402

ENV_ID = "otd_gym/EVLaneChange-v0"
WEIGHTS = tuple(round(0.1 * k, 1) for k in range(11))
#: MPC variants (yaw weight q_r, energy price lam_e, demand weight q_td) beside the defaults
#: (1e6, 1e-2, 1e-4): its own trade-off front
MPC_FRONT = ((3e6, 3e-2, 1e-4), (7e5, 3e-2, 1e-4), (5e5, 3e-2, 1e-4), (3e5, 3e-2, 1e-4),
             (7e5, 3e-2, 1e-3), (5e5, 3e-2, 1e-3))
KEYS = (("energy_kJ", "energy [kJ]", "{:.3f}"), ("yaw_rate_rmse", "yaw RMSE [rad/s]", "{:.5f}"),
        ("max_abs_sideslip_rad", "peak |beta| [rad]", "{:.5f}"),
        ("speed_rmse_kmh", "speed RMSE [km/h]", "{:.3f}"))


def parse_extra(items: list[str]) -> list[tuple[str, str]]:
    out = []
    for item in items:
        label, sep, path = item.partition("=")
        if not sep:
            label, path = Path(item).stem, item
        if not (Path(path).is_file() or Path(path + ".zip").is_file() or (Path(path) / "model.zip").is_file()):
            raise SystemExit(f"--agents {item!r}: no model file {path!r}")
        out.append((label, path))
    return out


def run_mu(mu: float, extra: list[tuple[str, str]], preview: bool = False) -> list[dict]:
    """One row per agent: label, kind (otd-w / other), w, and the metrics; ``preview``: the
    env with the look-ahead observation for every agent (a policy without it reads the base
    fields, which are the plain env's observation)."""
    kwargs = {"mu": mu, "preview": True} if preview else {"mu": mu}
    env = make_env(ENV_ID, kwargs)
    rows = []

    def add(label: str, kind: str, agent, w: float | None = None, agent_kwargs: dict | None = None) -> None:
        m = evaluate(agent, ENV_ID, kwargs, agent_kwargs=agent_kwargs)["mean"]
        rows.append({"label": label, "kind": kind, "w": w, **{k: m[k] for k, _, _ in KEYS}})
        print(f"  mu {mu}: {label:<12} " + "  ".join(f"{k} {m[k]:.5g}" for k, _, _ in KEYS), flush=True)

    for w in WEIGHTS:
        add(f"otd w={w:g}", "otd-w", OTD(env, w=w), w)
    add("otd (fuzzy)", "otd", OTD(env))
    add("even", "other", Even(env))
    add("fwd", "other", FrontWheelDrive(env))
    add("mpc", "mpc", MPC(env))
    for q_r, lam_e, q_td in MPC_FRONT:
        add(f"mpc q_r={q_r:g} lam_e={lam_e:g} q_td={q_td:g}", "mpc-front",
            MPC(env, q_r=q_r, lam_e=lam_e, q_td=q_td))
    for label, path in extra:
        # a policy trained on another env (the energy policies) is evaluated here on purpose
        add(label, "model", path, agent_kwargs={"allow_env_mismatch": True})
    env.close()
    return rows


def table(rows: list[dict]) -> str:
    head = "| agent | " + " | ".join(h for _, h, _ in KEYS) + " |"
    lines = [head, "|" + "---|" * (len(KEYS) + 1)]
    for r in rows:
        lines.append(f"| {r['label']} | " + " | ".join(f.format(r[k]) for k, _, f in KEYS) + " |")
    return "\n".join(lines)


def plot(results: dict[float, list[dict]], path: Path) -> None:
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5 * len(results), 9.0), layout="constrained")
    FigureCanvasAgg(fig)
    axs = np.array(fig.subplots(2, len(results))).reshape(2, -1)
    markers = {"otd": ("*", "C1"), "mpc": ("D", "C3"), "even": ("s", "C2"), "fwd": ("^", "C4")}
    # extra agents: a marker per group (the label's part before "/") and a colour each
    extra = list(dict.fromkeys(r["label"] for rows in results.values() for r in rows
                               if r["kind"] not in ("otd-w", "mpc-front") and r["label"].split()[0] not in markers))
    shapes = ["P", "o", "v", "X", "h", "<", ">"]
    group = [lab.split("/")[0] if "/" in lab else "" for lab in extra]
    order = list(dict.fromkeys(group))
    cmap = matplotlib.colormaps["tab20"]
    for i, lab in enumerate(extra):
        markers[lab] = (shapes[order.index(group[i]) % len(shapes)], cmap(i % 20))
    for col, (mu, rows) in enumerate(results.items()):
        for row in range(2):
            ax = axs[row, col]
            front = [r for r in rows if r["kind"] == "otd-w"]
            ax.plot([r["yaw_rate_rmse"] for r in front], [r["energy_kJ"] for r in front], "o-",
                    color="C0", ms=4, lw=1.2, label="otd, fixed w = 0, 0.1, ..., 1 (eq. 26)")
            for r in front:
                if r["w"] in (0.0, 1.0):
                    ax.annotate(f"w={r['w']:g}", (r["yaw_rate_rmse"], r["energy_kJ"]), fontsize=8,
                                textcoords="offset points", xytext=(5, -10 if r["w"] == 0 else 5))
            mf = [r for r in rows if r["kind"] in ("mpc", "mpc-front")]
            ax.plot([r["yaw_rate_rmse"] for r in mf], [r["energy_kJ"] for r in mf], "x", color="C3",
                    ms=6, label="mpc, other q_r / lam_e / q_td")
            for r in rows:
                if r["kind"] in ("otd-w", "mpc-front"):
                    continue
                key = r["label"].split()[0]
                mk, colr = markers[key] if key in markers else markers[r["label"]]
                ax.plot(r["yaw_rate_rmse"], r["energy_kJ"], mk, color=colr, ms=9, ls="none",
                        label=r["label"] + (" (defaults)" if key == "mpc" else ""))
            if row == 1:  # zoom on OTD, the MPC and whoever lies near them (yaw <= 1.5x, energy <= 1.25x OTD's)
                ref = [r for r in rows if r["kind"] in ("otd-w", "otd", "mpc", "mpc-front")]
                r_max = 1.5 * max(r["yaw_rate_rmse"] for r in ref)
                e_max = 1.25 * max(r["energy_kJ"] for r in ref)
                pts = ref + [r for r in rows if r["yaw_rate_rmse"] <= r_max and r["energy_kJ"] <= e_max]
                xs = [r["yaw_rate_rmse"] for r in pts]
                ys = [r["energy_kJ"] for r in pts]
                dx, dy = max(xs) - min(xs), max(ys) - min(ys)
                ax.set_xlim(min(xs) - 0.1 * dx, max(xs) + 0.1 * dx)
                ax.set_ylim(min(ys) - 0.1 * dy, max(ys) + 0.1 * dy)
            ax.set(xlabel="yaw-rate RMSE [rad/s]", ylabel="battery energy [kJ]",
                   title=f"lane change 40 km/h, mu = {mu:g}" + (" (zoom)" if row else ""))
            ax.grid(True, lw=0.3)
            ax.legend(loc="best", fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mu", type=float, nargs="+", default=[0.55, 0.8])
    ap.add_argument("--agents", nargs="*", default=[], metavar="PATH_OR_LABEL=PATH",
                    help="extra trained agents (model .zip paths), optionally label=path")
    ap.add_argument("--out", default="docs/pareto")
    ap.add_argument("--preview", action="store_true",
                    help="the env with the look-ahead observation for every agent (a generalist needs it)")
    args = ap.parse_args(argv)
    for mu in args.mu:
        if not (0.0 < mu <= 1.2):
            raise SystemExit(f"--mu {mu}: allowed range (0, 1.2]")
    extra = parse_extra(args.agents)
    cmd = "python benchmarks/pareto.py " + " ".join(
        ["--mu", *map(str, args.mu)] + (["--agents", *args.agents] if args.agents else [])
        + ["--out", args.out] + (["--preview"] if args.preview else []))
    print(cmd)
    results = {mu: run_mu(mu, extra, args.preview) for mu in args.mu}
    out = Path(args.out)
    md = ["# Energy vs yaw-rate tracking on the lane change", "",
          "Written by:", "", "```", shlex.join(shlex.split(cmd)), "```", "",
          f"`{ENV_ID}` at 40 km/h, one episode (seed 0), regenerative braking on. `otd w=...`: "
          "OTD with the fixed weight of eq. (26) (0 = economy, 1 = tyre workload) instead of the "
          "fuzzy one; `otd (fuzzy)`: the paper's OTD. Energy: battery energy over the manoeuvre. "
          "Figure: `pareto.png` (OTD's w-front as a line).", ""]
    for mu, rows in results.items():
        md += [f"## mu = {mu:g}", "", table(rows), ""]
    out.mkdir(parents=True, exist_ok=True)
    (out / "pareto.md").write_text("\n".join(md))
    plot(results, out / "pareto.png")
    print("\n".join(md))
    print(f"wrote {out / 'pareto.md'} and {out / 'pareto.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
