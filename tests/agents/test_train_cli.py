"""train.py refuses what it would not do as asked (in process, nothing trained): an out-of-
range flag, a step count below the smallest run that learns, a key given twice; and the
run-end verdict against OTD (a figure that needs the trace does not count without it, no
percentage across zero, one last line that says better or not and why)."""

from __future__ import annotations

import math

import pytest

from agents.run_config import RecipeError, RunConfig
from agents.training.exp_manager import verdict
from agents.training.train import HYPER, collection_size, load_recipe, main
from otd_gym.metrics import J2951_KEYS, METRIC_KEYS


def refused(capsys, tmp_path, *argv: str) -> str:
    """train.py's stderr for ``argv``; it must exit 2 with one line and leave no run directory."""
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        main(["--out", str(out), "--no-progress", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("train.py: error: ") and len(err.strip().splitlines()) == 1, err
    assert "usage:" not in err and "Traceback" not in err
    assert not out.exists()
    return err


@pytest.mark.parametrize("argv,says", [
    (["--timesteps", "0"], "argument --timesteps: 0 is out of range; allowed: an integer >= 1"),
    (["--timesteps", "-5"], "argument --timesteps: -5 is out of range; allowed: an integer >= 1"),
    (["--n-envs", "0"], "argument --n-envs: 0 is out of range; allowed: an integer >= 1"),
    (["--seed", "-3"], "argument --seed: -3 is out of range; allowed: an integer in [0, 4294967295]"),
    (["--residual", "3"], "argument --residual: 3 is out of range; allowed: a number in [0, 2]"),
    (["--residual", "nan"], "argument --residual: nan is out of range; allowed: a number in [0, 2]"),
    (["--hyperparams", "n_envs=0"], "n_envs = 0; allowed: an integer >= 1"),
])
def test_an_out_of_range_flag_is_refused_with_the_allowed_range(capsys, tmp_path, argv, says):
    assert says in refused(capsys, tmp_path, *argv)


def test_a_step_count_below_one_rollout_is_refused_with_the_reason(capsys, tmp_path):
    # the committed PPO recipe: 8 envs x 250 steps per rollout; PPO learns from whole rollouts
    err = refused(capsys, tmp_path, "--timesteps", "10")
    assert "--timesteps 10: below the smallest run that learns, 2000 steps" in err
    assert "n_steps x n_envs = 250 x 8" in err and "allowed: an integer >= 2000" in err
    err = refused(capsys, tmp_path, "--timesteps", "100", "--n-envs", "2")
    assert "below the smallest run that learns, 500 steps" in err
    # SAC updates nothing before learning_starts (2000 in the recipe), collecting 4 x 4 steps at a time
    err = refused(capsys, tmp_path, "--algo", "sac", "--timesteps", "2000")
    assert "--timesteps 2000: below the smallest run that learns, 2016 steps" in err
    assert "learning_starts = 2000" in err
    err = refused(capsys, tmp_path, "--hyperparams", "n_timesteps=10")
    assert "--hyperparams n_timesteps 10: below the smallest run that learns" in err


def test_the_collection_size_is_the_granularity_of_a_run():
    cfg = RunConfig.from_recipe("ppo", "otd_gym/EVLaneChange-v0",
                                load_recipe(HYPER / "ppo.yml", "otd_gym/EVLaneChange-v0"))
    assert collection_size(cfg)[0] == 250 * 8
    sac = RunConfig.from_recipe("sac", "otd_gym/EVCycle-v0", load_recipe(HYPER / "sac.yml", "otd_gym/EVCycle-v0"))
    assert collection_size(sac)[0] == 8 * 4  # train_freq x n_envs


@pytest.mark.parametrize("argv,says", [
    (["--env-kwargs", "mu=0.55", "mu=0.9"], "--env-kwargs: mu given twice (mu=0.55, mu=0.9); allowed: each key once"),
    (["--env-kwargs", "mu=0.55", "--env-kwargs", "mu=0.9"], "--env-kwargs: mu given twice"),
    (["--eval-env-kwargs", "mu=0.55", "mu=0.9"], "--eval-env-kwargs: mu given twice"),
    (["--hyperparams", "gamma=0.9", "gamma=0.95"], "--hyperparams: gamma given twice"),
    (["--timesteps", "4000", "--hyperparams", "n_timesteps=2000"],
     "--timesteps and --hyperparams n_timesteps= both given; allowed: one of them"),
    (["--n-envs", "2", "--hyperparams", "n_envs=4"], "--n-envs and --hyperparams n_envs= both given"),
])
def test_a_key_given_twice_is_a_named_error(capsys, tmp_path, argv, says):
    assert says in refused(capsys, tmp_path, *argv)


def test_zero_is_not_the_recipes_default():
    recipe = load_recipe(HYPER / "ppo.yml", "otd_gym/EVLaneChange-v0")
    with pytest.raises(RecipeError, match="target_timesteps = 0"):
        RunConfig.from_recipe("ppo", "otd_gym/EVLaneChange-v0", recipe, timesteps=0)
    with pytest.raises(RecipeError, match="n_envs = 0"):
        RunConfig.from_recipe("ppo", "otd_gym/EVLaneChange-v0", recipe, n_envs=0)


# -- the verdict -----------------------------------------------------------------------------
NAN = math.nan
OTD = {**{k: NAN for k in METRIC_KEYS}, "energy_kJ": 25.9, "wh_per_km": 129.6, "distance_km": 0.0555,
       "speed_rmse_kmh": 0.09, "trace_valid": 1.0, "yaw_rate_rmse": 0.0126, "max_abs_sideslip_rad": 0.0129,
       "path_rmse_m": 0.086, "max_abs_lateral_accel_mps2": 4.8, "terminated": False}
CYCLE_OTD = {**OTD, **{k: 0.1 for k in J2951_KEYS}}


def last(text: str) -> str:
    return text.splitlines()[-1]


def test_energy_does_not_count_when_the_policy_left_the_trace():
    # the untrained policy of the issue: far less energy, because it did not drive the speed asked
    pol = {**OTD, "energy_kJ": 1.62, "wh_per_km": 30.0, "trace_valid": 0.0, "speed_rmse_kmh": 9.0}
    v = verdict(pol, OTD)
    assert "energy_kJ 1.62 vs 25.9, not counted (the policy left the trace)" in v
    assert "wh_per_km 30 vs 129.6, not counted" in v and "energy_kJ 93" not in v
    assert last(v).startswith("verdict: not better than OTD: the policy left the speed trace")
    assert "better than OTD on" not in v


def test_a_value_crossing_zero_gets_its_absolute_difference_not_a_percentage():
    pol = {**OTD, "energy_kJ": -5.86, "wh_per_km": -30.0}
    v = verdict(pol, OTD).splitlines()[0]
    part = next(p for p in v.split("; ") if "energy_kJ" in p)
    assert "%" not in part and "-5.86 vs 25.9" in part and "by 31.76" in part and "crosses zero" in part


def test_the_last_line_says_better_on_the_tasks_metrics_or_not_and_why():
    good = {**OTD, "yaw_rate_rmse": 0.010, "max_abs_sideslip_rad": 0.0120, "energy_kJ": 30.0}
    v = verdict(good, OTD)
    assert last(v).startswith("verdict: better than OTD on its task's metrics (yaw_rate_rmse 20.63 % better; "
                              "max_abs_sideslip_rad")
    bad = {**good, "max_abs_sideslip_rad": 0.02}
    assert last(verdict(bad, OTD)).endswith("worse on max_abs_sideslip_rad")
    spun = {**good, "terminated": True}
    assert last(verdict(spun, OTD)).startswith("verdict: not better than OTD: the policy lost control")
    # on a speed trace the task is the energy at the trace
    saver = {**CYCLE_OTD, "energy_kJ": 25.0, "wh_per_km": 125.0}
    v = verdict(saver, CYCLE_OTD)
    assert "SAE J2951 drive quality" in v
    assert last(v).startswith("verdict: better than OTD on its task's metrics (energy_kJ 3.47 % better")
    lost = {**saver, "trace_valid": 0.0}
    assert last(verdict(lost, CYCLE_OTD)).startswith("verdict: not better than OTD: the policy left the speed trace")
    assert last(verdict(CYCLE_OTD, CYCLE_OTD)).endswith("equal")


def test_every_metric_has_a_direction():
    """A metric added to the schema says which way is better (or that the task sets it): an
    unclassified key would be read as higher-is-better."""
    from agents.training.exp_manager import HIGHER_IS_BETTER, LOWER_IS_BETTER, NEITHER

    for k in METRIC_KEYS:
        assert k in J2951_KEYS or (k in LOWER_IS_BETTER) + (k in HIGHER_IS_BETTER) + (k in NEITHER) == 1, k
    more = {**OTD, "energy_kJ_ke": 32.9}
    v = verdict(more, {**OTD, "energy_kJ_ke": 25.7})
    assert "energy_kJ_ke 28.02 % worse" in v
