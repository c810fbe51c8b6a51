"""RunConfig: one typed configuration from the yml plus overrides, written and read back."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from agents.run_config import RecipeError, RunConfig, RunFilesError, parse_kwargs_string

ROOT = Path(__file__).resolve().parents[2]
HYPER = ROOT / "agents" / "hyperparams"
RECIPES = [(a, e) for a in ("ppo", "sac") for e in ("otd_gym/EVLaneChange-v0", "otd_gym/EVCycle-v0")]


def recipe(algo: str, env: str) -> dict:
    return yaml.safe_load((HYPER / f"{algo}.yml").read_text())[env]


def _no_strings_but(obj, allowed=("auto",)):
    if isinstance(obj, dict):
        return all(_no_strings_but(v, allowed) for v in obj.values())
    if isinstance(obj, list):
        return all(_no_strings_but(v, allowed) for v in obj)
    return not isinstance(obj, str) or obj in allowed


@pytest.mark.parametrize("algo,env", RECIPES)
def test_recipe_round_trips_with_real_types(tmp_path, algo, env):
    cfg = RunConfig.from_recipe(algo, env, recipe(algo, env), seed=3, command="python train.py")
    cfg.save(tmp_path)
    raw = json.loads((tmp_path / "config.json").read_text())
    assert isinstance(raw["hyperparams"]["policy_kwargs"], dict)
    assert raw["hyperparams"]["policy_kwargs"]["net_arch"] == [128, 128]
    assert _no_strings_but(raw["hyperparams"])
    assert RunConfig.load(tmp_path) == cfg


def test_the_cycle_recipes_carry_their_residual_repeat_and_shaping():
    ppo = RunConfig.from_recipe("ppo", "otd_gym/EVCycle-v0", recipe("ppo", "otd_gym/EVCycle-v0"))
    sac = RunConfig.from_recipe("sac", "otd_gym/EVCycle-v0", recipe("sac", "otd_gym/EVCycle-v0"))
    assert (ppo.residual, ppo.residual_mode, ppo.residual_hold, ppo.action_repeat, ppo.ke_shaping) == \
        (0.5, "speed", 10, 10, True)
    assert sac.residual_distance_gain == 0.02 and ppo.residual_distance_gain == 0.0
    assert ppo.eval_freq == 50000 and sac.eval_freq == 25000 and ppo.eval_env_kwargs == {"cycle": "nedc",
                                                                                         "window_s": None}


def test_the_default_recipe_is_the_committed_lane_change_one():
    cfg = RunConfig.from_recipe("ppo", "otd_gym/EVLaneChange-v0", recipe("ppo", "otd_gym/EVLaneChange-v0"))
    committed = RunConfig.load(ROOT / "agents" / "trained" / "EVLaneChange-v0" / "ppo-seed0")
    assert cfg.target_timesteps == committed.target_timesteps == 1_500_000
    assert cfg.recipe_differences(committed) == []


@pytest.mark.parametrize("run", sorted((ROOT / "agents" / "trained").glob("*/*-seed*")), ids=lambda d: d.name)
def test_committed_configs_load_with_real_types(run):
    cfg = RunConfig.load(run)
    assert _no_strings_but(cfg.hyperparams) and cfg.status == "done" and cfg.history
    assert cfg.history[0]["command"] == cfg.command and cfg.timesteps >= cfg.target_timesteps


def test_overrides_are_typed_and_unknown_keys_list_the_allowed_ones():
    r = recipe("ppo", "otd_gym/EVLaneChange-v0")
    cfg = RunConfig.from_recipe("ppo", "otd_gym/EVLaneChange-v0", r,
                                overrides={"learning_rate": "3e-4", "policy_kwargs": "dict(net_arch=[64])"})
    assert cfg.hyperparams["learning_rate"] == 3e-4 and cfg.hyperparams["policy_kwargs"] == {"net_arch": [64]}
    with pytest.raises(RecipeError, match=r"unknown key 'n_stepz'; allowed: .*n_steps"):
        RunConfig.from_recipe("ppo", "otd_gym/EVLaneChange-v0", r, overrides={"n_stepz": 3})
    with pytest.raises(RecipeError, match=r"unknown key 'seed'"):  # --seed sets it, once
        RunConfig.from_recipe("ppo", "otd_gym/EVLaneChange-v0", r, overrides={"seed": 3})


def test_a_wrapper_train_py_cannot_apply_is_a_named_error():
    r = dict(recipe("ppo", "otd_gym/EVLaneChange-v0"), env_wrapper="gymnasium.wrappers.ClipAction")
    with pytest.raises(RecipeError, match=r"not one train.py applies.*allowed: agents.wrappers.ResidualOnOTD"):
        RunConfig.from_recipe("ppo", "otd_gym/EVLaneChange-v0", r)


def test_shaping_gamma_must_be_the_algorithms():
    r = recipe("ppo", "otd_gym/EVCycle-v0")
    with pytest.raises(RecipeError, match="gamma"):
        RunConfig.from_recipe("ppo", "otd_gym/EVCycle-v0", r, overrides={"gamma": 0.95})


def test_policy_kwargs_are_read_without_eval():
    assert parse_kwargs_string("dict(net_arch=[128, 128], log_std_init=-1.5)") == {"net_arch": [128, 128],
                                                                                   "log_std_init": -1.5}
    with pytest.raises(RecipeError):
        parse_kwargs_string("dict(a=__import__('os').getcwd())")


def test_a_bad_value_in_config_json_names_the_field(tmp_path):
    cfg = RunConfig.from_recipe("ppo", "otd_gym/EVLaneChange-v0", recipe("ppo", "otd_gym/EVLaneChange-v0"))
    data = cfg.to_json()
    data["n_envs"] = "8"
    (tmp_path / "config.json").write_text(json.dumps(data))
    with pytest.raises(RunFilesError, match=r"n_envs = '8'; allowed: an integer >= 1"):
        RunConfig.load(tmp_path)
    data["n_envs"], data["extra"] = 8, 1
    (tmp_path / "config.json").write_text(json.dumps(data))
    with pytest.raises(RunFilesError, match=r"unknown keys \['extra'\]"):
        RunConfig.load(tmp_path)


def test_run_config_knows_every_residual_mode():
    from agents.residual import MODES
    from agents.run_config import RESIDUAL_MODES

    assert RESIDUAL_MODES == MODES  # run_config keeps its own copy to stay free of gymnasium and the planner


def test_building_an_off_policy_model_leaves_the_recorded_recipe_as_it_was(tmp_path):
    # SB3's SAC writes use_sde into the policy_kwargs it is given; the run's recipe must not change
    from agents.training.exp_manager import ExperimentManager

    cfg = RunConfig.from_recipe("sac", "otd_gym/EVLaneChange-v0", recipe("sac", "otd_gym/EVLaneChange-v0"),
                                seed=0, command="python train.py")
    cfg.n_envs = 1
    before = json.loads(json.dumps(cfg.to_json()["hyperparams"]))
    em = ExperimentManager(cfg, tmp_path)
    em.create_env()
    model = em.create_model()
    assert model.policy_kwargs.get("use_sde") is False  # what SB3 added, on its own copy
    assert cfg.to_json()["hyperparams"] == before
    em.venv.close()


def test_a_recorded_use_sde_echo_is_no_recipe_difference():
    base = RunConfig.from_recipe("sac", "otd_gym/EVCycle-v0", recipe("sac", "otd_gym/EVCycle-v0"))
    echoed = RunConfig.from_json({**base.to_json(), "hyperparams": {
        **base.hyperparams, "policy_kwargs": {**base.hyperparams["policy_kwargs"], "use_sde": False}}})
    assert base.recipe_differences(echoed) == [] and echoed.recipe_differences(base) == []
    sde = RunConfig.from_json({**base.to_json(), "hyperparams": {
        **base.hyperparams, "policy_kwargs": {**base.hyperparams["policy_kwargs"], "use_sde": True}}})
    assert [d.split(":")[0] for d in base.recipe_differences(sde)] == ["hyperparams"]
