"""Does a changed learner "learn as well" as a recipe? A rule judged on the recipe against itself.

Run from the repository root::

    python benchmarks/learns_as_well.py --reference 'DIR_OR_JSON:PATTERN' [...] [--candidate 'DIR_OR_JSON:PATTERN' ...]

Each ``--reference`` / ``--candidate`` names a judge.json (``python -m agents.judge``; a folder is
its ``judge.json``; ``git show COMMIT:PATH > FILE`` brings one from history) and a regular
expression of the runs in it (``sac_gripnoke-seed\\d``). From every run the twelve figures of issue
26's comparison are read: whole NEDC and WLTC 3b Wh/km, the mu 0.55 lane change's
``energy_kJ_ke``, yaw-rate RMSE, peak sideslip and speed RMSE, and each built-in route's Wh/km and
yaw-rate RMSE (all lower is better), and whether the run keeps control and the trace on each row.

The clause on the rows, **rows**: every candidate seed keeps each row every reference seed keeps.
Three rules on the figures for "the candidate seeds learn as well as the reference seeds":

* **max**: every candidate seed is at most the largest reference seed on each figure (with the
  rows clause, the rule the SBX and learner-knob trials were held to);
* **mean**: the candidates' mean is at most the largest reference seed on each figure;
* **spread**: on no figure is the candidates' mean worse than the reference's by more than the
  seeds' spread explains: Welch's one-sided t-test (``scipy.stats.ttest_ind``, ``equal_var=False``,
  ``alternative="greater"``) at ``alpha / 12`` per figure (Bonferroni: at most ``alpha``, default
  0.10, that an identical learner fails any of the twelve by chance).

A rule is only worth its verdict if a learner identical to the reference passes it. So each rule
is first applied to the reference against itself: every split of the reference seeds into as many
"candidates" as ``--candidate`` has (default 3) and the rest as the reference, and the share of
splits that pass is printed (with fewer references than the real comparison has, each split is a
stricter test than that one). Then the candidates' verdict under both rules, with every figure
where a rule fails.
"""

from __future__ import annotations

import argparse
import itertools
import json
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FIGURES = [("nedc", "wh_per_km"), ("shared_wltc_3b", "wh_per_km"), ("lane_change_mu055", "energy_kJ_ke"),
           ("lane_change_mu055", "yaw_rate_rmse"), ("lane_change_mu055", "max_abs_sideslip_rad"),
           ("lane_change_mu055", "speed_rmse_kmh")] + [
    (f"route_{r}", m) for r in ("urban", "rural", "motorway") for m in ("wh_per_km", "yaw_rate_rmse")]


def runs(spec: str) -> dict[str, dict[str, dict]]:
    """``{run: {row: metrics}}`` of the runs matching ``spec``'s pattern in its judge.json."""
    where, _, pattern = spec.rpartition(":")
    if not where or not pattern:
        raise SystemExit(f"learns_as_well: {spec!r}: allowed: PATH:PATTERN (a judge.json or its folder, a regex)")
    path = Path(where)
    path = path / "judge.json" if path.is_dir() else path
    if not path.is_file():
        raise SystemExit(f"learns_as_well: {path}: no such judge.json")
    out: dict[str, dict[str, dict]] = {}
    for row, cells in json.loads(path.read_text())["results"].items():
        for name, m in cells.items():
            if re.fullmatch(pattern, name) and "constant" not in m:
                out.setdefault(name, {})[row] = m
    if not out:
        raise SystemExit(f"learns_as_well: {path} holds no run matching {pattern!r}")
    return out


def verdict(cands: dict[str, dict], refs: dict[str, dict], alpha: float = 0.10) -> dict[str, list[str]]:
    """Each rule's failures (empty: it passes)."""
    from scipy.stats import ttest_ind

    from agents.judge import cell_kept as kept

    rows = set.intersection(*(set(r) for r in (*cands.values(), *refs.values())))
    lost = [f"{c} loses {row}" for row in sorted(rows) if all(kept(row, r[row]) for r in refs.values())
            for c, cm in cands.items() if not kept(row, cm[row])]
    tested = len(cands) > 1 and len(refs) > 1
    out: dict[str, list[str]] = {"rows": lost, "max": [], "mean": [],
                                 "spread": [] if tested else ["needs 2 runs a side"]}
    for row, key in FIGURES:
        if row not in rows:
            raise SystemExit(f"learns_as_well: row {row!r} is not judged for every run; allowed: judge.json files "
                             "with the twelve figures' rows (agents.judge --only nedc,shared_wltc_3b,"
                             "lane_change_mu055,route_urban,route_rural,route_motorway)")
        top = max(r[row][key] for r in refs.values())
        vals = {c: cm[row][key] for c, cm in cands.items()}
        out["max"] += [f"{c} {row} {key} {v:.6g} > {top:.6g}" for c, v in vals.items() if v > top]
        mean = sum(vals.values()) / len(vals)
        if mean > top:
            out["mean"].append(f"mean {row} {key} {mean:.6g} > {top:.6g}")
        ref = [r[row][key] for r in refs.values()]
        if tested:
            pv = float(ttest_ind(list(vals.values()), ref, equal_var=False, alternative="greater").pvalue)
            if pv < alpha / len(FIGURES):
                out["spread"].append(f"{row} {key} mean {mean:.6g} against {sum(ref) / len(ref):.6g}, "
                                     f"p = {pv:.2g} < {alpha / len(FIGURES):.2g}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reference", action="append", required=True, help="PATH:PATTERN (repeatable)")
    p.add_argument("--candidate", action="append", default=[], help="PATH:PATTERN (repeatable)")
    p.add_argument("--alpha", type=float, default=0.10, help="rule spread: the family-wise chance that an "
                   "identical learner fails (default 0.10)")
    p.add_argument("--split", type=int, default=None, help="candidates per split of the reference against itself "
                   "(default: as many as --candidate has, else 3)")
    args = p.parse_args(argv)
    refs = {k: v for s in args.reference for k, v in runs(s).items()}
    cands = {k: v for s in args.candidate for k, v in runs(s).items()}
    k = args.split or len(cands) or 3
    if not 1 <= k < len(refs):
        p.error(f"--split {k}: allowed: 1 to {len(refs) - 1} (the reference has {len(refs)} runs)")
    print(f"reference: {', '.join(sorted(refs))}")
    print("| run | " + " | ".join(f"{row} {key}" for row, key in FIGURES) + " |")
    print("|---|" + "---|" * len(FIGURES))
    for name, m in sorted({**refs, **cands}.items()):
        print(f"| {name} | " + " | ".join(f"{m[row][key]:.6g}" for row, key in FIGURES) + " |")
    names = sorted(refs)
    splits = list(itertools.combinations(names, k))
    if not 0 < args.alpha < 1:
        p.error(f"--alpha {args.alpha}: allowed: a number in (0, 1)")
    for rule in ("rows", "max", "mean", "spread"):
        fails = [len(verdict({n: refs[n] for n in s}, {n: refs[n] for n in names if n not in s}, args.alpha)[rule])
                 for s in splits]
        passed = sum(f == 0 for f in fails)
        print(f"rule {rule}: the reference against itself, {k} of its runs against the other {len(names) - k}: "
              f"{passed} of {len(splits)} splits pass (failures per split {min(fails)}-{max(fails)})")
    if cands:
        print(f"candidates: {', '.join(sorted(cands))}")
        for rule, fails in verdict(cands, refs, args.alpha).items():
            print(f"rule {rule}: " + ("passes" if not fails else f"fails on {len(fails)}: " + "; ".join(fails)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
