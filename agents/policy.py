"""The one policy agent: a stable-baselines3 model behind the baseline interface.

:class:`SB3Agent` maps the env's observation to the policy's (the residual's augmented
observation, then the run's normalisation) and the policy's output to the car's action
(a residual on OTD, or raw wheel torques). :func:`load_policy` builds it from a run
directory without unpickling anything; training's evaluation callback builds it around
the live model with :meth:`SB3Agent.from_model`.
"""

from __future__ import annotations

import json
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agents.run_config import (
    CONFIG,
    MODEL,
    NORM,
    VECNORM,
    NormStats,
    ResidualSpec,
    RunConfig,
    RunFilesError,
    zoo_params_dir,
)


class EnvMismatchError(ValueError):
    """A policy evaluated on an env other than the one its run names."""


class SB3Agent:
    """A stable-baselines3 model behind ``predict(obs, state, episode_start,
    deterministic) -> (action, state)``, with its normalisation and its residual."""

    def __init__(self, model: Any, norm: NormStats | None, residual: ResidualSpec, env: Any,
                 name: str = "policy", n_obs: int | None = None, constant: np.ndarray | None = None) -> None:
        self.model = model
        if model is not None and hasattr(model, "policy"):
            from agents.speedups import cache_training_mode

            cache_training_mode(model.policy)  # no walk over the modules at every predict; same actions
        self.norm = norm
        self.residual = residual
        self.name = name
        self.n_obs = n_obs  # the policy reads the first n_obs entries (None: all)
        # the ablation: the policy's output replaced by this constant, the rest of the
        # structure (residual, planner, normalisation) kept; see check_constant
        self.constant = constant
        if constant is not None:
            self.name = f"{name} constant=({','.join(f'{c:g}' for c in constant)}) (no learning)"
        # an optional observer of the policy's own output (before the residual maps it onto
        # the car): called with ``a_pol`` at every predict; it changes nothing (agents.judge
        # records the share of steps at the bounds of the action box with it)
        self.on_output: Callable[[np.ndarray], None] | None = None
        self._res = None
        if residual.active:
            from agents.residual import Residual

            if env is None:
                raise ValueError(f"{name}: a residual policy needs the env to build its OTD")
            self._res = Residual(env, residual.scale, residual.mode, residual.hold, residual.distance_gain,
                                 without_parts=residual.without)

    @classmethod
    def from_model(cls, model: Any, norm_stats: NormStats | None, config: RunConfig | ResidualSpec,
                   env: Any, name: str = "policy") -> SB3Agent:
        """The agent around a model in memory (the one being trained)."""
        spec = config.residual_spec if isinstance(config, RunConfig) else config
        return cls(model, norm_stats, spec, env, name)

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs) if self.norm is None else self.norm.apply(obs)

    def bind(self, env: Any) -> None:
        """Act on ``env`` from now on (a speed residual writes into its core)."""
        if self._res is not None:
            self._res.bind(env)

    def _output_unused(self) -> bool:
        """Whether the policy's output changes nothing this step: a residual that holds its
        decisions (``hold`` > 1: the outputs are taken only where a car decides and held in
        between, :class:`agents.residual.DecisionHold`) between two decisions of every car, and
        no observer of the output. The action is then the held decision's, whatever the output;
        :meth:`predict` skips the policy's forward pass (same actions, to the bit)."""
        r = self._res
        if r is None or self.on_output is not None or r.spec.hold.k <= 1 or r.core is None:
            return False
        return not bool(np.any(r.spec.hold.decides(r.core.kidx)))

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        if self.n_obs is not None:  # the base fields of a look-ahead observation
            obs = np.asarray(obs)[..., :self.n_obs]
        if deterministic and self._output_unused():  # (a stochastic output would draw from the RNG)
            obs = np.asarray(obs)
            a_any = np.zeros((*obs.shape[:-1], self._res.spec.action_size), np.float32)
            return self._res.act(obs, a_any), state
        pol_obs = np.asarray(obs) if self._res is None else self._res.observe(np.asarray(obs))
        if self.constant is not None:
            batch = pol_obs.shape[:-1]
            a_pol = np.broadcast_to(self.constant.astype(np.float32), (*batch, self.constant.size)).copy()
        else:
            a_pol, state = self.model.predict(self.normalize_obs(pol_obs), state=state,
                                              episode_start=episode_start, deterministic=deterministic)
        if self.on_output is not None:
            self.on_output(np.array(a_pol, dtype=float))
        if self._res is None:
            return a_pol, state
        return self._res.act(obs, a_pol), state


def check_constant(constant: Any, action_space: Any, where: str) -> np.ndarray:
    """The constant of the ablation as an array: ``"A0,A1,..."`` (the command line's
    ``--agent-kwargs constant=-1,1``), a list or a number, one value per policy output, each
    inside the policy's action box. Raises ValueError naming the value and what is allowed."""
    low, high = np.asarray(action_space.low, float), np.asarray(action_space.high, float)
    n = int(np.prod(action_space.shape))
    box = ", ".join(f"[{lo:g}, {hi:g}]" for lo, hi in zip(low.ravel(), high.ravel()))
    try:
        if isinstance(constant, str):
            vals = [float(x) for x in constant.replace("(", "").replace(")", "").split(",") if x.strip()]
        else:
            vals = [float(x) for x in np.atleast_1d(np.asarray(constant, dtype=float)).ravel()]
    except (TypeError, ValueError):
        raise ValueError(f"{where}: constant = {constant!r} is not a list of numbers; allowed: {n} numbers "
                         f"A0,...,A{n - 1} in {box}") from None
    c = np.asarray(vals, float)
    if c.size != n:
        raise ValueError(f"{where}: constant = {constant!r} has {c.size} value(s); allowed: exactly {n} (the "
                         f"policy's outputs), each in {box}")
    bad = ~np.isfinite(c) | (c < low.ravel()) | (c > high.ravel())
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{where}: constant output {i} = {float(c[i])!r} is outside the action box; allowed: "
                         f"[{low.ravel()[i]:g}, {high.ravel()[i]:g}]")
    return c


def zoo_model(log_dir: Path, params_dir: Path) -> Path:
    """The model of an RL Zoo log folder: ``ENV.zip`` beside ``ENV/config.yml``."""
    return log_dir / f"{params_dir.name}.zip"


def run_files(path: str | Path) -> tuple[Path, Path]:
    """``(run_dir, model.zip)`` for a run directory or a model path (for an RL Zoo log
    folder, or the folder of its config.yml: the folder and its ``ENV.zip``)."""
    p = Path(path)
    if p.is_dir() and not (p / MODEL).is_file() and (p / "config.yml").is_file() \
            and (p.parent / f"{p.name}.zip").is_file():  # the ENV/ folder of an RL Zoo run
        return p.parent, p.parent / f"{p.name}.zip"
    if p.is_dir():
        if not (p / MODEL).is_file() and not (p / CONFIG).is_file():
            zoo = zoo_params_dir(p)
            if zoo is not None:
                return p, zoo_model(p, zoo)
        return p, p / MODEL
    if p.suffix.lower() != ".zip" and p.with_name(p.name + ".zip").is_file():  # sb3 style, no ".zip"
        p = p.with_name(p.name + ".zip")
    return p.parent, p


#: a policy trained on one of these drives every otd_gym env (with its own observation option)
GENERALIST_ENVS = ("otd_gym/EVMixture-v0",)


def env_id_of(env: Any) -> str | None:
    spec = getattr(env, "spec", None) or getattr(getattr(env, "unwrapped", None), "spec", None)
    return getattr(spec, "id", None)


def policy_obs_size(cfg: RunConfig) -> int:
    """Entries of the env observation the run was trained on (the look-ahead option adds some)."""
    from otd_gym.envs import layout as L

    return L.N_OBS_PREVIEW if cfg.env_kwargs.get("preview", False) else L.N_OBS


def policy_spaces(cfg: RunConfig, env: Any) -> tuple[Any, Any]:
    """The observation and action spaces the policy was trained on (from the config)."""
    from gymnasium import spaces

    from otd_gym.envs import spaces as S

    n_obs = policy_obs_size(cfg)
    if cfg.residual_spec.active:
        from agents.residual import preset, residual_observation_space

        r = cfg.residual_spec
        spec = preset(r.mode, r.scale, r.hold, r.distance_gain, r.without)
        return (residual_observation_space(None, spec.extra_obs, n_obs),
                spaces.Box(-1.0, 1.0, shape=(spec.action_size,), dtype=np.float32))
    return S.observation_space((n_obs,)), env.action_space


def _zip_data(model_zip: Path) -> dict[str, Any]:
    """The JSON ``data`` entry of a stable-baselines3 model zip (a :class:`RunFilesError`
    saying what is wrong with a file that is none)."""
    try:
        with zipfile.ZipFile(model_zip) as z:
            data = json.loads(z.read("data"))
    except zipfile.BadZipFile as exc:
        raise RunFilesError(f"{model_zip}: not a zip file ({exc}); a model.zip is what stable-baselines3's "
                            "model.save writes") from None
    except KeyError:
        raise RunFilesError(f"{model_zip}: a zip without the 'data' entry: not a stable-baselines3 model") from None
    except (OSError, EOFError, UnicodeDecodeError, json.JSONDecodeError, zipfile.LargeZipFile) as exc:
        raise RunFilesError(f"{model_zip}: unreadable stable-baselines3 model ({type(exc).__name__}: "
                            f"{exc})") from None
    if not isinstance(data, dict):
        raise RunFilesError(f"{model_zip}: its 'data' entry is not a JSON object: not a stable-baselines3 model")
    return data


def _schedule_start(value: Any) -> float:
    """A constant or an RL Zoo schedule (``"lin_0.0003"``) as its starting value."""
    if isinstance(value, str) and value.startswith(("lin_", "linear_")):
        value = value.split("_", 1)[1]
    try:
        return float(value)
    except (TypeError, ValueError):
        raise RunFilesError(f"schedule {value!r}: not a number or lin_<number>") from None


def _custom_objects(model_zip: Path, cfg: RunConfig, env: Any) -> dict[str, Any]:
    """Values for every cloudpickled entry of the zip's ``data``, so that none is unpickled."""
    import stable_baselines3 as sb3

    cls = getattr(sb3, cfg.algo.upper())
    obs_space, act_space = policy_spaces(cfg, env)
    known: dict[str, Any] = {
        "policy_class": cls.policy_aliases[cfg.policy],
        "observation_space": obs_space, "action_space": act_space,
        "lr_schedule": None,  # rebuilt from learning_rate by _setup_model
        # RL Zoo saves these as schedules (pickled functions); evaluation uses neither
        "learning_rate": _schedule_start(cfg.hyperparams.get("learning_rate", 3e-4)),
        "clip_range": _schedule_start(cfg.hyperparams.get("clip_range", 0.2)),
        "train_freq": cfg.hyperparams.get("train_freq", 1),
        "rollout_buffer_class": None, "replay_buffer_class": None,
        "_last_obs": None, "_last_episode_starts": None, "_last_original_obs": None,
        "ep_info_buffer": None, "ep_success_buffer": None,
    }
    data = _zip_data(model_zip)
    serialized = [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]
    unknown = sorted(set(serialized) - set(known))
    if unknown:
        raise RunFilesError(f"{model_zip}: pickled entries {unknown} that this loader has no plain value for; "
                            "refusing to unpickle them")
    if isinstance(known["train_freq"], list):
        known["train_freq"] = tuple(known["train_freq"])
    return {k: known[k] for k in serialized}


def load_model(model_zip: Path, cfg: RunConfig, env: Any, device: str = "cpu") -> Any:
    """The stable-baselines3 model in ``model_zip``, nothing unpickled (weights by
    ``torch.load(weights_only=True)``, every pickled ``data`` entry replaced)."""
    import stable_baselines3 as sb3

    try:
        with zipfile.ZipFile(model_zip) as z:
            has_weights = "policy.pth" in z.namelist()
    except (OSError, zipfile.BadZipFile):
        has_weights = True  # _zip_data below names what is wrong with the file
    if not has_weights and cfg.backend != "sb3":
        raise RunFilesError(f"{model_zip}: the {cfg.backend.upper()} model in its own format (its policy pickled), "
                            "which this loader does not unpickle; train.py saves an SBX run's model.zip as the "
                            "stable-baselines3 model of the same networks (agents.sbx_export.sb3_twin)")
    # an SBX run's model.zip is its stable-baselines3 twin: the same loader
    cls = getattr(sb3, cfg.algo.upper())
    objects = _custom_objects(model_zip, cfg, env)
    try:
        return cls.load(str(model_zip), device=device, custom_objects=objects)
    except Exception as exc:  # noqa: BLE001 (whatever a damaged file raises: BadZipFile, UnpicklingError, ...)
        # a truncated or altered file: its weights (policy.pth) missing, corrupt or of another network
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise RunFilesError(f"{model_zip}: the {cfg.algo.upper()} model does not load ({type(exc).__name__}: "
                            f"{first[:300]})") from None


def load_policy(path: str | Path, env: Any, *, allow_env_mismatch: bool = False,
                device: str = "cpu", constant: Any = None) -> SB3Agent:
    """The policy of a run (``path``: its ``model.zip`` or its directory) acting on ``env``.

    ``constant``: the ablation of the run's learning. The policy's output is replaced by
    this constant (one value per output, inside its action box: :func:`check_constant`) and
    the run's own structure (its residual on OTD, planner, wrappers) acts on it; the agent is
    named "... (no learning)".

    A run is a train.py run directory (:mod:`agents.run_config`) or an RL Zoo log folder
    (``ENV.zip``, ``ENV/config.yml``, ``ENV/args.yml``: :meth:`RunConfig.from_zoo`); RL Zoo's
    ``vecnormalize.pkl`` is a pickle and never read here: ``python -m agents.convert_runs
    LOG_DIR`` writes the plain ``normalization.npz`` beside it once.

    Raises :class:`RunFilesError` naming what is missing (``config.json``, ``model.zip``, the
    normalisation statistics ``normalization.npz`` of a run with normalised observations)
    and :class:`EnvMismatchError` when ``env`` is not the env the run names, unless
    ``allow_env_mismatch`` (then it warns) or the run was trained on the task mixture
    (:data:`GENERALIST_ENVS`: it is meant for every env), and when the run observes the
    look-ahead fields (``preview``) and the env has not; a run without them reads the base
    fields of a look-ahead env.
    """
    import torch

    run_dir, model_zip = run_files(path)
    zoo = zoo_params_dir(run_dir, model_zip) if not (run_dir / CONFIG).is_file() else None
    if zoo is None:
        missing = [n for n, p in ((CONFIG, run_dir / CONFIG), (MODEL, model_zip)) if not p.is_file()]
        if missing:
            raise RunFilesError(f"{path}: the run lacks {', '.join(missing)} (in {run_dir}); a policy needs "
                                f"{CONFIG} and {MODEL} (and {NORM} when its observations were normalised), or "
                                "an RL Zoo log folder ENV.zip with ENV/config.yml and ENV/args.yml")
        cfg = RunConfig.load(run_dir)
        stats = run_dir
    else:  # an RL Zoo log folder: its config.yml and args.yml, the statistics beside them
        if not model_zip.is_file():
            raise RunFilesError(f"{path}: the RL Zoo run in {run_dir} lacks its model {model_zip.name}")
        cfg = RunConfig.from_zoo(zoo, timesteps=_zip_data(model_zip).get("num_timesteps"))
        stats = zoo
    norm = None
    if cfg.norm_obs:
        if not (stats / NORM).is_file():
            if (stats / VECNORM).is_file():
                hint = (f"; {stats / VECNORM} is a pickle, which evaluation never reads (a pickle can run any "
                        f"code): write {NORM} from it once with python -m agents.convert_runs {run_dir}")
            else:
                hint = ""
            said = CONFIG if zoo is None else f"{zoo / 'config.yml'}"
            raise RunFilesError(f"{path}: {said} says the observations were normalised, but {stats} "
                                f"lacks {NORM} (obs mean, var, epsilon, clip_obs){hint}")
        norm = NormStats.load(stats / NORM)
    got = env_id_of(env)
    wants_preview = bool(cfg.env_kwargs.get("preview", False))
    core = getattr(getattr(env, "unwrapped", env), "core", None)
    has_preview = bool(getattr(getattr(core, "cfg", None), "preview", False))
    if core is not None and wants_preview and not has_preview:
        raise EnvMismatchError(f"{path}: the policy observes the look-ahead fields (preview=True in "
                               "config.json), the env has not; make the env with preview=True")
    # a policy trained without the look-ahead reads the base fields of a look-ahead env
    # (identical to the plain env's observation): every agent compared sees the same env
    n_obs = policy_obs_size(cfg) if (core is not None and has_preview and not wants_preview) else None
    if got != cfg.env and cfg.env in GENERALIST_ENVS and str(got).startswith("otd_gym/"):
        pass  # trained on the task mixture: the one controller for every env
    elif got != cfg.env:
        msg = f"{path}: the policy was trained on {cfg.env!r} (config.json), not {got!r}"
        if not allow_env_mismatch:
            raise EnvMismatchError(msg + "; pass allow_env_mismatch=True (on the command line "
                                   "--allow-env-mismatch) to evaluate it there anyway")
        warnings.warn(msg + "; evaluating it anyway (allow_env_mismatch)", stacklevel=2)
    # a small MLP runs one observation at a time here: more intra-op threads only contend
    torch.set_num_threads(1)
    model = load_model(model_zip, cfg, env, device)
    want = policy_spaces(cfg, env)[0].shape
    if norm is not None and norm.mean.shape != want:
        raise RunFilesError(f"{run_dir / NORM}: statistics for {norm.mean.shape} observations, the policy "
                            f"sees {want}")
    const = None if constant is None else check_constant(constant, model.action_space, f"{path}")
    return SB3Agent(model, norm, cfg.residual_spec, env, name=f"{cfg.algo}:{run_dir.name}", n_obs=n_obs,
                    constant=const)


__all__ = ["EnvMismatchError", "RunFilesError", "SB3Agent", "check_constant", "load_model", "load_policy"]
