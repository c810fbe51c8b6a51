"""The run format: one dataclass that writes ``config.json`` and one loader that reads it.

A run directory (``train.py --out DIR``, ``agents/trained/<env>/<run>/``) holds

=========================  ==============================================================
``config.json``            :class:`RunConfig`: the recipe, the run's record and its history
``model.zip``              the stable-baselines3 model (its weights load without pickle)
``normalization.npz``      :class:`NormStats`: the observation statistics as plain arrays
``vecnormalize.pkl``       the pickled ``VecNormalize`` (for ``--resume`` and RL Zoo only;
                           never read to evaluate)
``eval.json``              the headline evaluation (``python -m otd_gym evaluate`` schema)
``comparison.json``        the policy beside ``otd`` and ``even``
``evaluations.csv``        the periodic evaluations during training (one row per step count)
``episodes.csv``           the training episodes (step count, return, length)
``checkpoints/``           ``ckpt_<n>_steps.zip`` + ``ckpt_vecnormalize_<n>_steps.pkl``
=========================  ==============================================================

:meth:`RunConfig.from_recipe` builds a configuration from an RL-Zoo hyperparameter file
entry plus command-line overrides; :meth:`RunConfig.load` is the one reader of
``config.json`` (format :data:`FORMAT`); a file in an older format is a named error that
names the commit whose ``agents.convert_runs`` converts it (5c5e4db). :meth:`RunConfig.from_zoo` reads
the configuration of an RL Zoo log folder (``config.yml``, ``args.yml``) the same way.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = 2
CONFIG, MODEL, NORM, VECNORM = "config.json", "model.zip", "normalization.npz", "vecnormalize.pkl"
ALGOS = ("ppo", "sac")
RESIDUAL_MODES = ("speed", "plan+yaw-grip")  # agents.residual.PRESETS, the committed and reported recipes
#: agents.residual.PARTS, for the command line without importing the residual
RESIDUAL_PARTS = ("planner", "guard", "coast", "coast_head", "keeper", "corridor", "turn_hold", "grip_floor",
                  "yaw_gain")
STATUSES = ("new", "running", "done")
# the learner's implementation: stable-baselines3 (PyTorch), or SBX, its JAX port (the optional
# extra [sbx]; train.py --backend sbx). An SBX run's model.zip is the stable-baselines3 model of
# the same networks (agents.sbx_export.sb3_twin), loaded like any other; its SBX state (pickled
# flax train states) lies in checkpoints/ for --resume only.
BACKENDS = ("sb3", "sbx")

# the project's single-env wrappers and callback as RL Zoo names them in the yml files
W_RESIDUAL = "agents.wrappers.ResidualOnOTD"
W_REPEAT = "agents.wrappers.ActionRepeat"
W_SHAPING = "agents.wrappers.KineticEnergyShaping"
CB_EVAL = "agents.training.callbacks.EvalVsOTD"
WRAPPER_KWARGS = {W_RESIDUAL: ("scale", "mode", "hold", "distance_gain", "without"), W_REPEAT: ("repeat",),
                  W_SHAPING: ("gamma",)}
CALLBACK_KWARGS = {CB_EVAL: ("eval_freq",)}
# recipe keys train.py reads itself (the rest go to the algorithm's constructor)
RECIPE_KEYS = ("n_envs", "n_timesteps", "env_kwargs", "env_wrapper", "callback", "policy", "normalize")
# --hyperparams keys that set a project setting rather than a yml key
PROJECT_KEYS = ("residual", "residual_mode", "action_repeat", "distance_gain", "ke_shaping", "eval_freq",
                "checkpoint_freq", "checkpoint_minutes", "residual_without")


class RunFilesError(ValueError):
    """A run directory lacks a file it needs, or holds one in a form that cannot be read."""


class RecipeError(ValueError):
    """A hyperparameter file entry or an override that is not allowed (the message lists
    what is)."""


def yaml_safe_loader() -> type:
    import yaml

    return getattr(yaml, "CSafeLoader", yaml.SafeLoader)


# -- values --------------------------------------------------------------------------------
_FLOAT = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)$")


def typed(value: Any) -> Any:
    """YAML scalars as their real types: PyYAML (YAML 1.1) reads ``3e-4`` as a string."""
    if isinstance(value, str) and _FLOAT.match(value.strip()):
        return float(value)
    if isinstance(value, dict):
        return {k: typed(v) for k, v in value.items()}
    if isinstance(value, list):
        return [typed(v) for v in value]
    return value


def parse_kwargs_string(text: str, what: str = "policy_kwargs") -> dict[str, Any]:
    """An RL-Zoo keyword string (``"dict(net_arch=[128, 128], log_std_init=-1.5)"`` or a
    dict literal) as a dict, read without ``eval``: only literals are allowed."""
    try:
        node = ast.parse(text.strip(), mode="eval").body
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" \
                and not node.args:
            return {kw.arg: ast.literal_eval(kw.value) for kw in node.keywords if kw.arg is not None}
        value = ast.literal_eval(node)
    except (SyntaxError, ValueError) as exc:
        raise RecipeError(f"{what} = {text!r}: not dict(k=literal, ...) or a dict literal ({exc})") from None
    if not isinstance(value, dict):
        raise RecipeError(f"{what} = {text!r}: not a dict")
    return value


def _without_sde_echo(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """``hyperparams`` without ``policy_kwargs.use_sde`` where it only repeats ``use_sde``.

    Runs written before the model was built from a copy recorded the ``use_sde`` that SB3's
    off-policy algorithms add to ``policy_kwargs``; it says nothing the top-level key does not.
    """
    pk = hyperparams.get("policy_kwargs")
    if not isinstance(pk, dict) or pk.get("use_sde") != hyperparams.get("use_sde", False):
        return hyperparams
    return {**hyperparams, "policy_kwargs": {k: v for k, v in pk.items() if k != "use_sde"}}


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    if obj is None or isinstance(obj, str):
        return obj
    raise TypeError(f"{obj!r} ({type(obj).__name__}) is not a JSON value")


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON so that a kill leaves the old file or the new one, never half of one."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        fh.write(json.dumps(obj, indent=1) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


# -- the policy's interface ----------------------------------------------------------------
@dataclass(frozen=True)
class ResidualSpec:
    """How a policy acts: raw wheel torques (``scale = 0``) or a residual on OTD
    (:class:`agents.residual.Residual`)."""

    scale: float = 0.0
    mode: str = "speed"
    hold: int = 1
    distance_gain: float = 0.0
    without: tuple[str, ...] = ()  # the hand-made parts taken out (agents.residual.without)

    def __post_init__(self) -> None:
        if self.mode not in RESIDUAL_MODES:
            raise RecipeError(f"residual mode = {self.mode!r}; allowed: {', '.join(RESIDUAL_MODES)}")
        if not (isinstance(self.scale, (int, float)) and 0.0 <= self.scale <= 2.0):
            raise RecipeError(f"residual scale = {self.scale!r}; allowed range [0, 2]")

    @property
    def active(self) -> bool:
        return self.scale > 0


@dataclass(frozen=True)
class NormStats:
    """Observation normalisation of a run, as plain arrays (``normalization.npz``):
    ``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)`` when ``norm_obs``."""

    mean: np.ndarray
    var: np.ndarray
    epsilon: float
    clip_obs: float
    norm_obs: bool = True

    @classmethod
    def from_vecnormalize(cls, vn: Any) -> NormStats:
        rms = vn.obs_rms
        return cls(np.array(rms.mean, dtype=np.float64), np.array(rms.var, dtype=np.float64),
                   float(vn.epsilon), float(vn.clip_obs), bool(vn.norm_obs))

    def apply(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        if not self.norm_obs:
            return obs
        std = np.sqrt(self.var + self.epsilon)
        return np.clip((obs - self.mean) / std, -self.clip_obs, self.clip_obs).astype(np.float32)

    def save(self, path: Path) -> None:
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, mean=self.mean, var=self.var, epsilon=np.float64(self.epsilon),
                 clip_obs=np.float64(self.clip_obs), norm_obs=np.bool_(self.norm_obs))
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path) -> NormStats:
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = sorted({"mean", "var", "epsilon", "clip_obs", "norm_obs"} - set(z.files))
                if missing:
                    raise RunFilesError(f"{path}: lacks {', '.join(missing)}")
                return cls(np.asarray(z["mean"], np.float64), np.asarray(z["var"], np.float64),
                           float(z["epsilon"]), float(z["clip_obs"]), bool(z["norm_obs"]))
        except (OSError, ValueError) as exc:
            if isinstance(exc, RunFilesError):
                raise
            raise RunFilesError(f"{path}: not a normalization.npz of plain arrays ({exc})") from None


# -- the run configuration -----------------------------------------------------------------
@dataclass
class RunConfig:
    """One training run: what was trained (the recipe) and what happened (the record).

    Written to ``config.json`` with real types; :meth:`load` reads it back. ``timesteps``
    counts the steps in the last saved model (a checkpoint or the final model);
    ``train_minutes`` sums every invocation's wall time; ``history`` lists each invocation
    (its command, start, steps from and to, minutes, status) and ``command`` stays the first.
    """

    algo: str
    env: str
    seed: int
    env_kwargs: dict[str, Any]
    eval_env_kwargs: dict[str, Any]
    n_envs: int
    target_timesteps: int
    policy: str
    hyperparams: dict[str, Any]
    normalize: dict[str, bool]
    residual: float = 0.0
    residual_mode: str | None = None
    residual_hold: int = 1
    residual_distance_gain: float = 0.0
    residual_without: list[str] = field(default_factory=list)  # written to config.json only where not empty
    action_repeat: int = 1
    ke_shaping: bool = False  # the potential-based shaping gamma Phi(s') - Phi(s) (agents.sb3_vec)
    eval_freq: int = 50000
    checkpoint_freq: int = 50000
    checkpoint_minutes: float = 2.0
    backend: str = "sb3"  # BACKENDS; written to config.json only where it is not the default
    command: str = ""
    timesteps: int = 0
    train_minutes: float = 0.0
    status: str = "new"
    history: list[dict[str, Any]] = field(default_factory=list)
    format: int = FORMAT

    def __post_init__(self) -> None:
        def need(name: str, ok: bool, allowed: str) -> None:
            if not ok:
                raise RecipeError(f"{name} = {getattr(self, name)!r}; allowed: {allowed}")

        def is_int(v: Any) -> bool:
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        def is_num(v: Any) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

        need("algo", self.algo in ALGOS, ", ".join(ALGOS))
        need("env", isinstance(self.env, str) and "/" in self.env, "a namespaced env id (otd_gym/...)")
        need("seed", is_int(self.seed), "an integer")
        need("n_envs", is_int(self.n_envs) and self.n_envs >= 1, "an integer >= 1")
        need("target_timesteps", is_int(self.target_timesteps) and self.target_timesteps >= 1, "an integer >= 1")
        need("timesteps", is_int(self.timesteps) and self.timesteps >= 0, "an integer >= 0")
        for name in ("env_kwargs", "eval_env_kwargs", "hyperparams", "normalize"):
            need(name, isinstance(getattr(self, name), dict), "a mapping")
        need("policy_kwargs", isinstance(self.hyperparams.get("policy_kwargs", {}), dict),
             "a mapping (an RL-Zoo string in the yml is parsed)")
        need("normalize", set(self.normalize) <= {"norm_obs", "norm_reward"}
             and all(isinstance(v, bool) for v in self.normalize.values()), "{norm_obs: bool, norm_reward: bool}")
        need("residual", is_num(self.residual) and 0.0 <= self.residual <= 2.0, "a number in [0, 2]")
        need("residual_mode", (self.residual_mode is None and self.residual == 0)
             or self.residual_mode in RESIDUAL_MODES, f"{', '.join(RESIDUAL_MODES)} (None without a residual)")
        need("residual_hold", is_int(self.residual_hold) and self.residual_hold >= 1, "an integer >= 1")
        need("residual_distance_gain", is_num(self.residual_distance_gain) and self.residual_distance_gain >= 0,
             "a number >= 0")
        need("residual_without", isinstance(self.residual_without, (list, tuple))
             and all(isinstance(p, str) for p in self.residual_without), "a list of part names")
        need("action_repeat", is_int(self.action_repeat) and self.action_repeat >= 1, "an integer >= 1")
        need("action_repeat", self.action_repeat == self.residual_hold,
             f"the residual's hold ({self.residual_hold}): one decision is held for action_repeat steps")
        need("ke_shaping", isinstance(self.ke_shaping, bool), "true or false")
        need("eval_freq", is_int(self.eval_freq) and self.eval_freq >= 1, "an integer >= 1")
        need("checkpoint_freq", is_int(self.checkpoint_freq) and self.checkpoint_freq >= 1, "an integer >= 1")
        need("checkpoint_minutes", is_num(self.checkpoint_minutes) and self.checkpoint_minutes > 0, "a number > 0")
        need("train_minutes", is_num(self.train_minutes) and self.train_minutes >= 0, "a number >= 0")
        need("status", self.status in STATUSES, ", ".join(STATUSES))
        need("backend", self.backend in BACKENDS, ", ".join(BACKENDS))
        need("history", isinstance(self.history, list), "a list")
        need("format", self.format == FORMAT, str(FORMAT))

    # -- derived -----------------------------------------------------------------------
    @property
    def residual_spec(self) -> ResidualSpec:
        if self.residual <= 0:
            return ResidualSpec()
        return ResidualSpec(float(self.residual), str(self.residual_mode), int(self.residual_hold),
                            float(self.residual_distance_gain), tuple(self.residual_without))

    @property
    def gamma(self) -> float:
        return float(self.hyperparams.get("gamma", 0.99))

    @property
    def norm_obs(self) -> bool:
        return bool(self.normalize.get("norm_obs", True))

    RECIPE_FIELDS = ("algo", "env", "seed", "env_kwargs", "eval_env_kwargs", "n_envs", "policy", "hyperparams",
                     "normalize", "residual", "residual_mode", "residual_hold", "residual_distance_gain",
                     "residual_without", "action_repeat", "ke_shaping", "backend")

    def recipe_differences(self, other: RunConfig) -> list[str]:
        """The recipe fields in which ``other`` differs (``'name: a -> b'``)."""
        def recipe(cfg: RunConfig, k: str) -> Any:
            value = _jsonable(getattr(cfg, k))
            return _without_sde_echo(value) if k == "hyperparams" else value

        return [f"{k}: {getattr(self, k)!r} -> {getattr(other, k)!r}" for k in self.RECIPE_FIELDS
                if recipe(self, k) != recipe(other, k)]

    # -- the file ----------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        data = _jsonable(dataclasses.asdict(self))
        if data.get("backend") == "sb3":  # the default: the run files of every SB3 run stay as they were
            del data["backend"]
        if not data.get("residual_without"):  # the same for a residual with all its parts
            data.pop("residual_without", None)
        return data

    def save(self, run_dir: str | Path) -> Path:
        path = Path(run_dir) / CONFIG
        write_json_atomic(path, self.to_json())
        return path

    @classmethod
    def from_json(cls, data: Any, where: str = CONFIG) -> RunConfig:
        if not isinstance(data, dict):
            raise RunFilesError(f"{where}: not a JSON object")
        if data.get("format") != FORMAT:
            raise RunFilesError(f"{where}: run format {data.get('format', 1)!r}, this loader reads format "
                                f"{FORMAT}; convert the run once with python -m agents.convert_runs "
                                f"{Path(where).parent} at commit 5c5e4db (the last with the converter)")
        names = [f.name for f in dataclasses.fields(cls)]
        required = [f.name for f in dataclasses.fields(cls)
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
        unknown = sorted(set(data) - set(names))
        missing = sorted(set(required) - set(data))
        if unknown or missing:
            raise RunFilesError(f"{where}: " + "; ".join(
                ([f"unknown keys {unknown}"] if unknown else []) + ([f"missing keys {missing}"] if missing else []))
                + f"; allowed keys: {', '.join(names)}")
        try:
            return cls(**data)
        except (RecipeError, TypeError) as exc:
            raise RunFilesError(f"{where}: {exc}") from None

    @classmethod
    def load(cls, run_dir: str | Path) -> RunConfig:
        """Read ``run_dir/config.json`` (the one loader of the run format)."""
        path = Path(run_dir) / CONFIG
        if not path.is_file():
            raise RunFilesError(f"{run_dir}: no {CONFIG} (a run directory holds {CONFIG}, {MODEL} and, "
                                f"for normalised observations, {NORM})")
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise RunFilesError(f"{path}: not JSON ({exc})") from None
        return cls.from_json(data, str(path))

    # -- from an RL Zoo log folder -------------------------------------------------------
    @classmethod
    def from_zoo(cls, params_dir: str | Path, timesteps: int | None = None) -> RunConfig:
        """The configuration of a run trained by ``python -m rl_zoo3.train`` from its
        ``config.yml`` (the hyperparameters it used, env_kwargs included) and ``args.yml``
        (algorithm, env id, seed, step budget), read as :meth:`from_recipe` reads a yml entry.
        The ``EvalVsOTD`` callback's ``eval_env_kwargs``, when set, are the run's evaluation
        kwargs; ``timesteps``: the steps in the saved model."""
        d = Path(params_dir)
        missing = [n for n in (ZOO_CONFIG, ZOO_ARGS) if not (d / n).is_file()]
        if missing:
            raise RunFilesError(f"{d}: lacks {', '.join(missing)} (an RL Zoo run folder holds "
                                f"{ZOO_CONFIG} and {ZOO_ARGS})")
        conf, args = read_zoo_yaml(d / ZOO_CONFIG), read_zoo_yaml(d / ZOO_ARGS)
        where = f"{d / ZOO_ARGS}"
        algo, env_id, seed = args.get("algo"), args.get("env"), args.get("seed")
        if algo not in ALGOS:
            raise RunFilesError(f"{where}: algo = {algo!r}; allowed: {', '.join(ALGOS)} (the algorithms this "
                                "project evaluates)")
        recipe = dict(conf)
        norm = recipe.get("normalize")
        if isinstance(norm, str):
            norm = parse_kwargs_string(norm, "normalize")
        if isinstance(norm, dict):  # RL Zoo adds the algorithm's gamma, and may carry VecNormalize keywords
            recipe["normalize"] = {k: bool(norm.get(k, True)) for k in ("norm_obs", "norm_reward")}
        eval_kw: dict[str, Any] = {}
        callbacks = recipe.pop("callback", None) or []
        for item in callbacks if isinstance(callbacks, list) else [callbacks]:
            if isinstance(item, dict) and CB_EVAL in item:
                kw = dict(item[CB_EVAL] or {})
                eval_kw = dict(kw.get("eval_env_kwargs") or {})
                recipe["callback"] = [{CB_EVAL: {"eval_freq": kw["eval_freq"]}}] if "eval_freq" in kw else []
        # RL Zoo uses the hyperparameters' env_kwargs where they have them, else the command line's
        if "env_kwargs" not in recipe:
            recipe["env_kwargs"] = dict(args.get("env_kwargs") or {})
        budget = int(args.get("n_timesteps") or 0)
        command = (d / "command.txt").read_text().strip() if (d / "command.txt").is_file() else ""
        try:
            cfg = cls.from_recipe(str(algo), str(env_id), recipe, seed=int(seed if seed is not None else 0),
                                  timesteps=budget if budget > 0 else None, command=command)
            if eval_kw:
                cfg.eval_env_kwargs = typed(eval_kw)
        except (RecipeError, KeyError, TypeError, ValueError) as exc:
            raise RunFilesError(f"{d / ZOO_CONFIG}: {exc}") from None
        cfg.timesteps = int(timesteps if timesteps is not None else cfg.target_timesteps)
        cfg.status = "done"
        cfg.history = [{"command": command, "started_utc": None, "steps_from": 0, "steps_to": cfg.timesteps,
                        "minutes": None, "status": "done", "note": f"trained by rl_zoo3.train ({d})"}]
        return cfg

    # -- from a hyperparameter file ------------------------------------------------------
    @classmethod
    def from_recipe(cls, algo: str, env_id: str, recipe: dict[str, Any], *, seed: int = 0,
                    overrides: dict[str, Any] | None = None, env_kwargs: dict[str, Any] | None = None,
                    eval_env_kwargs: dict[str, Any] | None = None, timesteps: int | None = None,
                    n_envs: int | None = None, residual: float | None = None,
                    residual_mode: str | None = None, command: str = "") -> RunConfig:
        """A configuration from an RL-Zoo yml entry (``recipe``) and overrides.

        ``overrides`` (``--hyperparams``) may set any recipe key, any keyword of the
        algorithm's constructor, or a project key (:data:`PROJECT_KEYS`); anything else is a
        :class:`RecipeError` listing what is allowed.
        """
        hp = typed(dict(recipe))
        allowed = sorted(set(hp) | set(RECIPE_KEYS) | set(algo_keywords(algo)) | set(PROJECT_KEYS))
        ov = typed(dict(overrides or {}))
        unknown = sorted(set(ov) - set(allowed))
        if unknown:
            raise RecipeError(f"--hyperparams: unknown key{'s' if len(unknown) > 1 else ''} "
                              f"{', '.join(map(repr, unknown))}; allowed: {', '.join(allowed)}")
        project = {k: ov.pop(k) for k in PROJECT_KEYS if k in ov}
        hp.update(ov)
        wrappers = _named_list(hp.pop("env_wrapper", None), "env_wrapper", WRAPPER_KWARGS)
        callbacks = _named_list(hp.pop("callback", None), "callback", CALLBACK_KWARGS)
        res = wrappers.get(W_RESIDUAL, {})
        scale = float(residual if residual is not None else project.get("residual", res.get("scale", 0.0)))
        mode = residual_mode or project.get("residual_mode", res.get("mode", "speed"))
        hold = int(res.get("hold", 1))
        gain = float(project.get("distance_gain", res.get("distance_gain", 0.0)))
        parts = project.get("residual_without", res.get("without", []))
        parts = [parts] if isinstance(parts, str) else list(parts or [])
        repeat = int(project.get("action_repeat", wrappers.get(W_REPEAT, {}).get("repeat", 1)))
        if "action_repeat" in project:
            hold = repeat
        shaping = wrappers.get(W_SHAPING)
        ke = bool(project.get("ke_shaping", shaping is not None))
        if shaping is not None and "gamma" in shaping and float(shaping["gamma"]) != float(hp.get("gamma", 0.99)):
            raise RecipeError(f"{W_SHAPING}: gamma = {shaping['gamma']!r}; allowed: the algorithm's gamma "
                              f"({hp.get('gamma', 0.99)!r}), which the shaping's potential must use")
        eval_freq = int(project.get("eval_freq", callbacks.get(CB_EVAL, {}).get("eval_freq", 50000)))
        ckpt = int(project.get("checkpoint_freq", eval_freq))
        ckpt_min = float(project.get("checkpoint_minutes", 2.0))
        env_kw = dict(hp.pop("env_kwargs", None) or {})
        env_kw.update(typed(env_kwargs or {}))
        normalize = hp.pop("normalize", {"norm_obs": True, "norm_reward": True})
        if isinstance(normalize, str):
            normalize = parse_kwargs_string(normalize, "normalize")
        if normalize is False:
            normalize = {"norm_obs": False, "norm_reward": False}
        if normalize is True:
            normalize = {"norm_obs": True, "norm_reward": True}
        # None (not 0) means "the recipe's": a 0 reaches the checks below and is refused there
        n_env = int(n_envs if n_envs is not None else hp.pop("n_envs", 1))
        hp.pop("n_envs", None)
        target = int(timesteps if timesteps is not None else hp.pop("n_timesteps"))
        hp.pop("n_timesteps", None)
        policy = str(hp.pop("policy", "MlpPolicy"))
        if isinstance(hp.get("policy_kwargs"), str):
            hp["policy_kwargs"] = parse_kwargs_string(hp["policy_kwargs"])
        ev_kw = headline_eval_kwargs(env_id, env_kw)
        ev_kw.update(typed(eval_env_kwargs or {}))
        return cls(algo=algo, env=env_id, seed=int(seed), env_kwargs=env_kw, eval_env_kwargs=ev_kw,
                   n_envs=n_env, target_timesteps=target, policy=policy, hyperparams=hp,
                   normalize={k: bool(v) for k, v in dict(normalize).items()},
                   residual=scale, residual_mode=mode if scale > 0 else None, residual_hold=hold,
                   residual_distance_gain=gain, residual_without=parts if scale > 0 else [], action_repeat=repeat,
                   ke_shaping=ke, eval_freq=eval_freq,
                   checkpoint_freq=ckpt, checkpoint_minutes=ckpt_min, command=command)


# -- RL Zoo log folders ---------------------------------------------------------------------
ZOO_CONFIG, ZOO_ARGS = "config.yml", "args.yml"


def zoo_params_dir(run_dir: str | Path, model_zip: str | Path | None = None) -> Path | None:
    """The folder of an RL Zoo run's ``config.yml`` and ``args.yml`` (RL Zoo writes
    ``LOG/ALGO/ENV_N/ENV.zip`` and ``LOG/ALGO/ENV_N/ENV/{config.yml,args.yml,vecnormalize.pkl}``)
    for the log folder ``run_dir`` (the one holding the model) or ``None``: the folder named
    like ``model_zip``'s stem, else the only subfolder with a ``config.yml``."""
    run_dir = Path(run_dir)
    if model_zip is not None and (run_dir / Path(model_zip).stem / ZOO_CONFIG).is_file():
        return run_dir / Path(model_zip).stem
    subs = [d for d in sorted(run_dir.iterdir()) if (d / ZOO_CONFIG).is_file()] if run_dir.is_dir() else []
    return subs[0] if len(subs) == 1 else None


class _ZooLoader(yaml_safe_loader()):  # type: ignore[misc]
    """PyYAML's safe loader plus the one Python tag RL Zoo writes (``OrderedDict``, as a
    dict); every other tag stays an error."""


def _ordered_dict(loader: Any, node: Any) -> dict[str, Any]:
    """``!!python/object/apply:collections.OrderedDict [[[k, v], ...]]`` as a plain dict."""
    import yaml

    if isinstance(node, yaml.MappingNode):  # the long form {args: [[[k, v], ...]]}
        args = loader.construct_mapping(node, deep=True).get("args") or [[]]
    else:
        args = loader.construct_sequence(node, deep=True) or [[]]
    pairs = args[0]
    if not (isinstance(pairs, list) and all(isinstance(kv, list) and len(kv) == 2 for kv in pairs)):
        raise yaml.constructor.ConstructorError(None, None, "an OrderedDict that is not a list of [key, value]",
                                                node.start_mark)
    return {k: v for k, v in pairs}


_ZooLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _ordered_dict)


def read_zoo_yaml(path: Path) -> dict[str, Any]:
    """An RL Zoo ``config.yml`` or ``args.yml`` as a dict, read without constructing any
    Python object but an ``OrderedDict`` (a :class:`RunFilesError` names anything else)."""
    import yaml

    try:
        data = yaml.load(path.read_text(), Loader=_ZooLoader)  # noqa: S506 (a safe loader)
    except (OSError, yaml.YAMLError) as exc:
        raise RunFilesError(f"{path}: not an RL Zoo {path.name} ({type(exc).__name__}: "
                            f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    if not isinstance(data, dict):
        raise RunFilesError(f"{path}: not a mapping")
    return data


def _named_list(value: Any, key: str, known: dict[str, tuple[str, ...]]) -> dict[str, dict[str, Any]]:
    """RL Zoo's ``env_wrapper`` / ``callback`` value (a name, ``{name: kwargs}`` or a list of
    them) as ``{name: kwargs}``, for the names train.py implements."""
    if value is None:
        return {}
    out: dict[str, dict[str, Any]] = {}
    for item in value if isinstance(value, list) else [value]:
        name, kwargs = (next(iter(item.items())) if isinstance(item, dict) and len(item) == 1 else (item, {}))
        if name not in known:
            raise RecipeError(f"{key}: {name!r} is not one train.py applies (its native vector env); allowed: "
                              f"{', '.join(known)} (run other wrappers with python -m rl_zoo3.train)")
        kwargs = dict(kwargs or {})
        bad = sorted(set(kwargs) - set(known[name]))
        if bad:
            raise RecipeError(f"{key}: {name} has no keyword {', '.join(bad)}; allowed: {', '.join(known[name])}")
        out[name] = kwargs
    return out


def algorithm_class(algo: str, backend: str = "sb3") -> type:
    """The algorithm's class: stable-baselines3's, or SBX's (JAX) for ``backend="sbx"``."""
    if backend == "sbx":
        try:
            import sbx
        except ImportError:
            raise RecipeError("backend sbx: the package sbx-rl is not installed; allowed: install the optional "
                              "extra (pip install -e '.[sbx]'), or the default backend sb3") from None
        return getattr(sbx, algo.upper())
    import stable_baselines3 as sb3

    return getattr(sb3, algo.upper())


def algo_keywords(algo: str) -> list[str]:
    """The keywords of the stable-baselines3 algorithm's constructor a recipe may set
    (train.py sets the seed, device, TensorBoard folder and verbosity itself)."""
    import inspect

    import stable_baselines3 as sb3

    cls = getattr(sb3, algo.upper())
    return [p for p in inspect.signature(cls.__init__).parameters
            if p not in ("self", "env", "policy", "_init_setup_model", "seed", "device", "tensorboard_log",
                         "verbose")]


def headline_eval_kwargs(env_id: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The headline evaluation: the training env without its reward weights (they change
    no physics) and without its training ranges (``mu_range``, ``speed_range_kmh``: the
    headline road and speed are the env's defaults), and for a cycle env the whole NEDC."""
    kw = {k: v for k, v in env_kwargs.items() if not k.startswith("w_") and "_range" not in k}
    if env_id.startswith("otd_gym/EVCycle"):
        kw["window_s"] = None
        kw["cycle"] = "nedc"
    return kw
