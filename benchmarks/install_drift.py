"""How far a committed policy's figures move when one thing about the install changes.

Run from the repository root::

    python benchmarks/install_drift.py [RUN ...] [--json PATH]

A committed run's ``eval.json`` was written on one install (``requirements-lock.txt``); a
fresh install on another machine differs in what its compiled code does with the last bits
of a float: which SIMD kernels numpy dispatches to, what machine code numba/LLVM emits
(fused multiply-adds or not) and which kernels torch picks for the policy's matmuls. Each
row below re-evaluates the runs in a subprocess with one such difference forced by an
environment variable the library documents, and prints the largest relative change of each
metric against the committed ``eval.json`` (0 = identical to the bit):

* ``this install``: nothing forced (is the committed file reproduced to the bit here?);
* ``NUMBA_CPU_NAME=generic``: the plant and OTD compiled for a generic x86-64 (no FMA,
  no AVX), as another CPU or another llvmlite build gives;
* ``NPY_DISABLE_CPU_FEATURES``: numpy without its AVX-512 kernels (an AVX2 machine);
* ``ATEN_CPU_CAPABILITY=default``: torch's kernels without AVX2/AVX-512 (the policy
  forward);
* ``MKL_CBWR=COMPATIBLE``: torch's MKL and oneDNN on their SSE code paths (what an older
  CPU or another MKL build does to the policy's matmuls);
* ``OMP_NUM_THREADS=1``: torch and BLAS on one thread (another reduction order).

The tolerance of ``tests/agents/test_trained_policies.py`` is set from these figures.
Default runs: the lane-change specialists' ``sac-seed0`` and ``ppo-seed0`` and the
generalist ``sac_gripnoke-seed0`` (each one deterministic episode as in its ``eval.json``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TRAINED = ROOT / "agents" / "trained"
DEFAULT_RUNS = ("EVLaneChange-v0/sac-seed0", "EVLaneChange-v0/ppo-seed0", "generalist/sac_gripnoke-seed0")
FACTORS = (
    ("this install", {}),
    ("NUMBA_CPU_NAME=generic", {"NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": "{tmp}/numba-generic"}),
    ("NPY_DISABLE_CPU_FEATURES=AVX-512", {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}),
    ("ATEN_CPU_CAPABILITY=default", {"ATEN_CPU_CAPABILITY": "default"}),
    ("MKL_CBWR=COMPATIBLE", {"MKL_CBWR": "COMPATIBLE", "DNNL_MAX_CPU_ISA": "SSE41"}),
    ("OMP_NUM_THREADS=1", {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}),
)
METRICS = ("energy_kJ", "wh_per_km", "distance_km", "speed_rmse_kmh", "yaw_rate_rmse", "max_abs_sideslip_rad",
           "path_rmse_m")

_CHILD = """
import json, sys
from agents.policy import load_policy
from otd_gym.evaluate import evaluate, make_env
run = sys.argv[1]
ref = json.load(open(run + "/eval.json"))
env = make_env(ref["env"], ref["env_kwargs"])
agent = load_policy(run + "/model.zip", env)
res = evaluate(agent, ref["env"], ref["env_kwargs"], episodes=len(ref["episodes"]), seed=ref["seed"])
print(json.dumps(res["episodes"]))
"""


def rel(a: float, b: float) -> float:
    if a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)):
        return 0.0
    return abs(a - b) / max(abs(b), 1e-12)


def evaluate_in_child(run: Path, env_extra: dict[str, str], tmp: str) -> list[dict]:
    env = dict(os.environ)
    env.update({k: v.format(tmp=tmp) for k, v in env_extra.items()})
    out = subprocess.run([sys.executable, "-c", _CHILD, str(run)], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"evaluating {run} with {env_extra} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", default=list(DEFAULT_RUNS),
                    help="run folders under agents/trained (e.g. EVLaneChange-v0/sac-seed0)")
    ap.add_argument("--factors", nargs="+", choices=[f for f, _ in FACTORS], default=[f for f, _ in FACTORS],
                    metavar="FACTOR", help="rows to run (default: all): " + "; ".join(f for f, _ in FACTORS))
    ap.add_argument("--json", type=Path, help="also write the figures to this file")
    args = ap.parse_args(argv)
    import tempfile

    runs = [TRAINED / r if not Path(r).is_dir() else Path(r) for r in args.runs]
    for r in runs:
        if not (r / "eval.json").is_file():
            raise SystemExit(f"run {r}: no eval.json; allowed: a committed run folder under {TRAINED}")
    table: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra in FACTORS:
            if label not in args.factors:
                continue
            worst = dict.fromkeys(METRICS, 0.0)
            for r in runs:
                ref = json.loads((r / "eval.json").read_text())["episodes"]
                got = evaluate_in_child(r, extra, tmp)
                per_run = dict.fromkeys(METRICS, 0.0)
                for g, w in zip(got, ref):
                    for m in METRICS:
                        if m in w:
                            per_run[m] = max(per_run[m], rel(float(g[m]), float(w[m])))
                if len(runs) > 1:
                    print(f"  {label} {r.relative_to(TRAINED)}: " + "  ".join(
                        f"{m} {v:.1e}" for m, v in per_run.items()), flush=True)
                worst = {m: max(worst[m], per_run[m]) for m in METRICS}
            table[label] = worst
            print(f"{label:34s} " + "  ".join(f"{m} {v:.1e}" for m, v in worst.items()), flush=True)
    if args.json:
        args.json.write_text(json.dumps({"runs": [str(r.relative_to(TRAINED)) for r in runs], "max_rel": table},
                                        indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
