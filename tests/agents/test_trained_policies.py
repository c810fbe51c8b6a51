"""The committed policies load from their run files alone (no pickle), reproduce their
``eval.json`` within the drift another install can cause (to the bit twice in one process),
and beat OTD on the two headline metrics.

A change to the plant, reward or observation that invalidates them fails here until they
are retrained (and the env's version is bumped).
"""

from __future__ import annotations

import base64
import json
import pickle
import zipfile
from pathlib import Path

import cloudpickle
import pytest
import stable_baselines3  # noqa: F401  (imported before pickle is patched below)

from agents.policy import _custom_objects, load_policy, policy_spaces
from agents.run_config import RunConfig
from otd_gym.evaluate import evaluate, make_env
from otd_gym.metrics import J2951_KEYS
from otd_gym.scenarios.cycles import load_cycle

TRAINED = Path(__file__).resolve().parents[2] / "agents" / "trained"
RUNS = sorted(d for d in TRAINED.glob("*/*-seed*") if (d / "model.zip").is_file())
HEADLINE = {
    "EVLaneChange-v0": ("otd_gym/EVLaneChange-v0", {"mu": 0.55}),
    "EVCycle-v0": ("otd_gym/EVCycle-v0", {"cycle": "nedc"}),
}


def _id(d: Path) -> str:
    return f"{d.parent.name}/{d.name}"


def test_thirteen_committed_specialist_runs_and_the_generalists():
    """The reported runs and nothing else: the 13 specialists, every seed of the reported
    generalist recipes (SAC and PPO on one structure), the two planners it drives with and the ablation of its parts
    (docs/experiments.md lists the recipes that left the tree)."""
    assert len([d for d in RUNS if d.parent.name in HEADLINE]) == 13, [_id(d) for d in RUNS]
    assert {d.parent.name for d in RUNS} <= {*HEADLINE, "generalist"}
    seeds = [f"{algo}_gripnoke-seed{k}" for algo in ("ppo", "sac") for k in range(3)]
    assert [d.name for d in RUNS if d.parent.name == "generalist"] == seeds
    generalist = TRAINED / "generalist"
    assert sorted(d.name for d in generalist.iterdir() if d.is_dir()) == ["ablations", "planner", "planner-coast",
                                                                          *seeds]
    # the ablation of the recipe's hand-made parts (docs/generalist.md): the whole recipe's seeds
    # and one run per part (three without the turn hold, three without the planner), each judged
    # there, and three seeds of the reported recipe's own settings without the turn hold and three
    # without the coast head
    from agents.residual import PARTS

    abl = sorted(d.name for d in (generalist / "ablations").iterdir() if (d / "model.zip").is_file())
    assert abl == sorted([f"sac_fast16-seed{k}" for k in range(3)]
                         + [f"sac_fast16_no-{p}-seed0" for p in PARTS if p != "coast_head"]
                         + [f"sac_fast16_no-{p}-seed{k}" for p in ("turn_hold", "planner") for k in (1, 2)]
                         + [f"sac_no-{p}-seed{k}" for p in ("turn_hold", "coast_head") for k in range(3)])
    assert (generalist / "ablations" / "JUDGE.md").is_file()
    assert all((generalist / p / "planner.npz").is_file() for p in ("planner", "planner-coast"))


# What another install moves a committed figure by. ``python benchmarks/install_drift.py``
# re-evaluates the runs with one difference forced at a time: the plant and OTD (numba, numpy)
# give the same bits on a generic x86-64 build, without AVX-512 and on one thread; the
# policy's matmuls on another MKL/oneDNN code path (another CPU, another torch build) move the
# figures, and a closed loop carries that on to the episode's end: up to 2.9e-4 relative on
# energy (a generalist, whose residual switches on thresholds), 1.6e-4 on speed RMSE, < 1e-6 on
# yaw and sideslip. Another machine's fresh install has been seen 0.5 % off on a generalist's
# energy. The tolerances are twice that and over 30x the measured drift (docs/reproducing.md);
# a lock-file install (requirements-lock.txt) reproduces the figures to the bit.
REL_TOL = {
    "energy_kJ": 0.01, "energy_kJ_ke": 0.01, "wh_per_km": 0.01, "distance_km": 1e-3, "speed_rmse_kmh": 0.02,
    "yaw_rate_rmse": 0.02, "max_abs_sideslip_rad": 0.02, "path_rmse_m": 0.02,
    "max_abs_lateral_accel_mps2": 0.02, "rmsse_kmh": 0.02,
    # a manoeuvre's own figures (eval.json's "manoeuvre_metrics"): yaw and path, as above
    "peak_yaw_rate": 0.02, "lateral_offset_m": 0.02,
}
# The J2951 ratings are differences of two cycle figures in percent, near 0: an absolute
# tolerance in percentage points (their drift is that of the driven speed, speed_rmse_kmh).
ABS_TOL = {"er_pct": 0.2, "dr_pct": 0.05, "eer_pct": 0.2, "ascr_pct": 0.5, "iwr_pct": 0.5}
EXACT = ("trace_valid", "steps", "terminated", "seed")  # a different episode is not drift


def assert_figures_match(got: dict, want: dict, where: str) -> None:
    for k, w in want.items():
        g = got[k]
        if isinstance(w, dict):  # a group of figures (a manoeuvre's own), each with its tolerance
            assert isinstance(g, dict), f"{where}: {k} = {g!r}, committed {w!r}"
            assert_figures_match(g, w, f"{where} {k}")
        elif k in EXACT or w is None or isinstance(w, bool):
            assert g == w or (w is None and (g is None or g != g)), f"{where}: {k} = {g!r}, committed {w!r}"
        elif k in REL_TOL:
            assert g == pytest.approx(w, rel=REL_TOL[k], abs=1e-9), f"{where}: {k} = {g!r}, committed {w!r}"
        elif k in ABS_TOL:
            assert g == pytest.approx(w, abs=ABS_TOL[k]), f"{where}: {k} = {g!r}, committed {w!r}"
        else:
            raise AssertionError(f"{where}: {k} has no stated tolerance; add it to REL_TOL or ABS_TOL")


def _load_without_unpickling(run: Path, env, monkeypatch):
    def no_unpickling(*a, **k):
        raise AssertionError("loading a run unpickled something")

    load_policy(run, env)  # once unpatched: numba's cache is read with pickle
    with monkeypatch.context() as m:  # the loader reads config.json, normalization.npz, the zip's weights
        m.setattr(pickle, "load", no_unpickling)
        m.setattr(pickle, "loads", no_unpickling)
        m.setattr(cloudpickle, "loads", no_unpickling)
        m.setattr(cloudpickle, "load", no_unpickling)
        return load_policy(run / "model.zip", env)


@pytest.mark.parametrize("run", [pytest.param(d, id=_id(d), marks=[pytest.mark.slow] if "Cycle" in d.parent.name
                                              else []) for d in RUNS])
def test_committed_policy_reproduces_its_eval_json(run, monkeypatch):
    ref = json.loads((run / "eval.json").read_text())
    assert ref["env_kwargs"] == RunConfig.load(run).eval_env_kwargs
    env = make_env(ref["env"], ref["env_kwargs"])
    agent = _load_without_unpickling(run, env, monkeypatch)
    res = evaluate(agent, ref["env"], ref["env_kwargs"], episodes=len(ref["episodes"]), seed=ref["seed"])
    for i, (got, want) in enumerate(zip(res["episodes"] + [res["mean"]], ref["episodes"] + [ref["mean"]])):
        assert_figures_match(got, want, f"{_id(run)} episode {i}" if i < len(ref["episodes"]) else "mean")
        assert set(J2951_KEYS) <= set(got)


DETERMINISM_RUNS = [d for d in RUNS if _id(d) in ("EVLaneChange-v0/sac-seed0", "EVLaneChange-v0/ppo-seed0",
                                                   "generalist/sac_gripnoke-seed0")]


@pytest.mark.parametrize("run", DETERMINISM_RUNS, ids=_id)
def test_the_same_run_twice_in_one_process_is_identical_to_the_bit(run):
    """Determinism, where it is meaningful: one install, one process, two fresh loads."""
    ref = json.loads((run / "eval.json").read_text())
    out = []
    for _ in range(2):
        env = make_env(ref["env"], ref["env_kwargs"])
        res = evaluate(load_policy(run / "model.zip", env), ref["env"], ref["env_kwargs"], episodes=1,
                       seed=ref["seed"])
        out.append(json.dumps(res["episodes"], sort_keys=True))
    assert out[0] == out[1]


def test_the_tolerances_fail_a_real_difference():
    want = {"energy_kJ": 100.0, "trace_valid": True, "er_pct": 1.0, "steps": 250}
    assert_figures_match({"energy_kJ": 100.5, "trace_valid": True, "er_pct": 1.1, "steps": 250}, want, "x")
    for bad in ({"energy_kJ": 102.0}, {"trace_valid": False}, {"er_pct": 1.5}, {"steps": 251}):
        with pytest.raises(AssertionError):
            assert_figures_match({**want, **bad}, want, "x")
    with pytest.raises(AssertionError, match="no stated tolerance"):
        assert_figures_match({"new_metric": 1.0}, {"new_metric": 1.0}, "x")
    nested = {"manoeuvre_metrics": {"peak_yaw_rate": 0.45, "lateral_offset_m": 4.0}}
    assert_figures_match({"manoeuvre_metrics": {"peak_yaw_rate": 0.452, "lateral_offset_m": 4.02}}, nested, "x")
    with pytest.raises(AssertionError, match="x manoeuvre_metrics: lateral_offset_m"):
        assert_figures_match({"manoeuvre_metrics": {"peak_yaw_rate": 0.45, "lateral_offset_m": 4.2}}, nested, "x")


@pytest.mark.parametrize("run", RUNS, ids=_id)
def test_plain_spaces_equal_the_pickled_ones(run):
    """The spaces load_policy gives SB3 instead of unpickling them are the saved ones
    (this test unpickles the project's own committed files to check that)."""
    cfg = RunConfig.load(run)
    with zipfile.ZipFile(run / "model.zip") as z:
        data = json.loads(z.read("data"))
    saved = {k: cloudpickle.loads(base64.b64decode(data[k][":serialized:"].encode()))
             for k in ("observation_space", "action_space")}
    env = make_env(cfg.env, cfg.eval_env_kwargs)
    obs_space, act_space = policy_spaces(cfg, env)
    assert obs_space == saved["observation_space"] and act_space == saved["action_space"]
    serialized = {k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v}
    assert set(_custom_objects(run / "model.zip", cfg, env)) == serialized


def _runs(task: str) -> dict[str, list[Path]]:
    out: dict[str, list[Path]] = {}
    for d in RUNS:
        if d.parent.name == task:
            out.setdefault(d.name.split("-seed")[0], []).append(d)
    return out


def _beats(task: str, m: dict, otd: dict) -> bool:
    if task == "EVLaneChange-v0":
        return (m["yaw_rate_rmse"] < otd["yaw_rate_rmse"] and m["trace_valid"] == 1.0
                and m["max_abs_sideslip_rad"] <= otd["max_abs_sideslip_rad"])
    dist = load_cycle("nedc").distance_km
    return (m["energy_kJ"] < otd["energy_kJ"] and m["trace_valid"] == 1.0
            and abs(m["distance_km"] - dist) <= 0.005 * dist)


@pytest.mark.parametrize("task", [pytest.param("EVLaneChange-v0"),
                                  pytest.param("EVCycle-v0", marks=pytest.mark.slow)])
def test_every_seed_of_some_algorithm_beats_otd(task):
    runs = _runs(task)
    env_id, kw = HEADLINE[task]
    otd = evaluate("otd", env_id, kw, episodes=1, seed=0)["mean"]
    winner = None
    for algo, dirs in runs.items():
        if len(dirs) < 3:
            continue
        env = make_env(env_id, kw)
        # seed by seed, up to the first that does not beat OTD; one such algorithm is enough
        if all(_beats(task, evaluate(load_policy(d, env), env_id, kw, episodes=1, seed=0)["mean"], otd) for d in dirs):
            winner = algo
            break
    assert winner is not None, f"no algorithm with >= 3 seeds beats OTD on every seed in {task}"
