"""Gymnasium adapters: the single env and the native vector env over one compiled core.

The registered ids share the classes (compose, don't multiply): each is a task
(:mod:`otd_gym.envs.tasks`) and a core configuration (:mod:`otd_gym.envs.validation`)
built by its factory in :mod:`otd_gym.envs.registration`:

* ``otd_gym/EVCycle-v0``: follow a drive cycle with the least battery energy;
* ``otd_gym/EVLaneChange-v0``: track the desired yaw rate in a single lane change;
* ``otd_gym/EVDoubleLaneChange-v0``: ISO 3888-1/-2 double lane change, closed-loop steering;
* ``otd_gym/EVSineWithDwell-v0``: FMVSS 126 / ISO 19365 sine with dwell;
* ``otd_gym/EVRoute-v0``: a road (curves, friction, grade, stops) along a speed trace;
* ``otd_gym/EVMixture-v0``: a task drawn per episode from the above (training).

The info dict of every step holds the SI scalars :data:`INFO_SCALARS`, the per-wheel
vectors :data:`INFO_VECTORS` (FL, FR, RL, RR) and ``reward_terms``.
"""

from __future__ import annotations

import sys
import weakref
from collections import deque
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv

from otd_gym.envs import core as C
from otd_gym.envs import layout as L
from otd_gym.envs import spaces as S
from otd_gym.envs.tasks import CycleTask, ManoeuvreTask
from otd_gym.envs.validation import check_range, draw_mu

__all__ = ["INFO_SCALARS", "INFO_VECTORS", "EVEnv", "EVVectorEnv"]

INFO_SCALARS = (
    ("time_s", L.I_T), ("speed_mps", L.I_U), ("speed_ref_mps", L.I_UREF),
    ("yaw_rate", L.I_R), ("yaw_rate_ref", L.I_RREF), ("sideslip", L.I_B),
    ("sideslip_ref", L.I_BREF), ("longitudinal_accel", L.I_AX), ("lateral_accel", L.I_AY),
    ("x_m", L.I_X), ("y_m", L.I_Y), ("x_ref_m", L.I_XD), ("y_ref_m", L.I_YD),
    ("driver_torque_demand_Nm", L.I_TD), ("yaw_moment_demand_Nm", L.I_MYAW),
    ("battery_power_W", L.I_PB), ("battery_energy_J", L.I_EB), ("steer_rad", L.I_DELTA),
    ("path_error_m", L.I_ELAT), ("yaw_angle", L.I_PSI), ("station_m", L.I_STATION),
    ("grade_pct", L.I_GRADE), ("potential_energy_J", L.I_EPOT),
)
INFO_VECTORS = (
    ("motor_torque_Nm", L.I_TQ), ("motor_torque_max_Nm", L.I_TMAX),
    ("motor_regen_max_Nm", L.I_TGEN), ("wheel_speed_radps", L.I_OMEGA), ("wheel_load_N", L.I_FZ),
)


class EVEnv(gym.Env[np.ndarray, np.ndarray]):
    """Four-in-wheel-motor EV (7-DOF plant) whose action is the four motor torques.

    Description
        The car follows a scenario (:mod:`otd_gym.envs.tasks`): a reference speed (drive
        cycle or constant) and a front-wheel steer angle (open-loop manoeuvre) or a path
        that a pure-pursuit steering driver follows (double lane change), on a road whose
        mu is given per wheel or along the road. A longitudinal driver model gives the
        total wheel-torque demand Td, the upper-layer yaw controller a yaw-moment demand:
        both are observed, and the agent decides the four torques (the job of a
        torque-distribution strategy).

    Action Space
        ``Box(-1, 1, (4,), float32)``, order FL, FR, RL, RR. ``a_i >= 0`` asks motor i for
        ``a_i T_max,i(w_i)``; ``a_i < 0`` brakes the wheel with the generating limit:
        regenerative with ``regen=True``, friction braking (nothing recovered) with
        ``regen=False``. Values outside [-1, 1] are clipped; NaN/inf and any other shape
        than (4,) (a scalar is not broadcast to the four wheels) raise ValueError.

    Observation Space
        ``Box(-10, 10, (48,), float32)``: SI quantities over documented scales, clipped to
        the bounds; the table is ``otd_gym.envs.layout.OBS_FIELDS`` (also
        ``otd_gym.envs.spaces.OBS_FIELDS``, docs/envs.md), ``env.obs_scales`` its scales.

    Rewards
        ``sum_j w_j term_j`` over the seven terms of ``REWARD_TERMS`` (``info["reward_terms"]``):
        ``energy = -P_batt / 10 kW``, ``speed = -huber(v - v_ref [m/s])``, ``yaw =
        -huber((r - r_ref)/0.05 rad/s)``, ``sideslip = -huber(beta/0.05 rad)``,
        ``termination = -1`` on loss of control, ``trace = -1`` at a step outside the
        speed-trace tolerance band (+-2 km/h, +-1 s), ``progress = v - v_ref [m/s]`` (a linear
        price on distance). ``huber(x) = x^2`` for ``|x| <= 1``, ``2|x| - 1`` beyond. The
        weights ``w_*`` are keywords of the factories (trace and progress default to 0).

    Starting State
        At the reference speed of the scenario's first sample, straight, wheels free rolling.

    Episode End
        Terminated when ``|beta| > 0.35 rad`` at more than 2 m/s (loss of control);
        truncated at the scenario's end, or at the step where a
        ``gymnasium.wrappers.TimeLimit`` around the env truncates
        (``gym.make(..., max_episode_steps=N)``; the env finds the wrapper at reset). The
        last step's info carries ``episode_metrics`` and ``energy_audit`` (over the steps
        driven), and for a manoeuvre with standard metrics (double lane change, sine with
        dwell, ...) ``manoeuvre_metrics``: those the run did not reach (a car that lost
        control before the standard's instants) are NaN, see the manoeuvre's ``evaluate``.
        ``step`` after the last step raises RuntimeError until ``reset``.

    Arguments
        See the factories of :mod:`otd_gym.envs.registration`: ``make_cycle``,
        ``make_lane_change``, ``make_double_lane_change`` and ``make_sine_with_dwell``.

    Version History
        v0: first release. Within v0, the hill hold: a car at rest on a grade is held by its
        friction brakes while the trace stands still (:mod:`otd_gym.physics.vehicle`). It
        changes only runs in which a car stands still on a grade (a route CSV with a stop on
        a hill, a cycle driven along a hilly road such as ``rural``); level roads, every
        other id and the built-in roads with their own traces are unchanged to the bit, so
        no id was bumped.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}
    path_history = 2000  # points of (x, y, x_ref, y_ref) kept for rendering

    def __init__(self, task: CycleTask | ManoeuvreTask, cfg: C.CoreConfig, mu: np.ndarray,
                 render_mode: str | None = None, mu_range: tuple[float, float] | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}; allowed: None, 'human', 'rgb_array'")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / cfg.control_dt}
        cones = getattr(task.manoeuvre, "cones", None)
        self.cones: np.ndarray | None = cones() if callable(cones) else None  # drawn by render()
        self._traj: list[np.ndarray] | None = None
        self._path = deque(maxlen=self.path_history) if render_mode is not None else None
        self._renderer: Any = None
        self.task = task
        self.core = C.EnvCore(1, cfg)
        self.core.speed_trace = task.speed_trace
        self._mu = mu
        self.mu_range = check_range(mu_range, "mu_range", 0.05, 1.2)
        self.observation_space = S.observation_space((self.core.n_obs,))
        self.action_space = S.action_space()
        self.obs_scales = self.core.obs_scale  # read-only: the scales the core divides by
        self._action = np.zeros((1, 4))
        self._needs_reset = True
        self._limits: list[weakref.ref] = []  # the TimeLimit wrappers around this env

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        v_ref, steer, path, road = self.task.sample(self.np_random, self.core.cfg.control_dt)
        self.core.load_profile(0, v_ref, steer, draw_mu(self.np_random, self._mu, self.mu_range),
                               path, road)
        self.core.reset_row(0)
        man = self.task.manoeuvre
        self._traj = [] if callable(getattr(man, "evaluate", None)) else None
        if self._traj is not None:
            self._traj.append(self.core.info[0].copy())
        self._needs_reset = False
        self._limits = _time_limits_around(self)
        if self._path is not None:
            self._path.clear()
            self._record()
        info = _info_row(self.core, 0)
        return self.core.obs[0].copy(), info

    def _limit_truncates(self) -> bool:
        """A TimeLimit around the env truncates the episode at the step being taken."""
        for ref in self._limits:
            tl = ref()
            elapsed, limit = getattr(tl, "_elapsed_steps", None), getattr(tl, "_max_episode_steps", None)
            if isinstance(elapsed, int) and isinstance(limit, int) and elapsed + 1 >= limit:
                return True
        return False

    def step(self, action: np.ndarray):
        if self._needs_reset:
            raise RuntimeError("EVEnv.step called before reset() or after the episode ended")
        a = self._action
        shape = np.shape(action)
        if shape != (4,):
            what = "a scalar, not broadcast to the wheels" if shape == () else f"shape {shape}"
            raise ValueError(f"action = {action!r} ({what}); allowed: 4 numbers (FL, FR, RL, RR) in "
                             "[-1, 1], shape (4,)")
        try:
            a[0] = action
        except (ValueError, TypeError):
            raise ValueError(
                f"action = {action!r}; allowed: 4 numbers (FL, FR, RL, RR) in [-1, 1]"
            ) from None
        core = self.core
        bad = core.step(a)
        if bad >= 0:
            raise ValueError(
                f"action {np.asarray(action).tolist()} holds NaN or inf; allowed: finite values in [-1, 1]")
        if self._path is not None:
            self._record()
        term = bool(core.terminated[0])
        trunc = bool(core.truncated[0]) or (not term and self._limit_truncates())
        info = _info_row(core, 0)
        if self._traj is not None:
            self._traj.append(core.info[0].copy())
        if term or trunc:
            info["episode_metrics"] = core.episode_metrics(0)
            info["energy_audit"] = core.energy_audit(0)
            if self._traj is not None:
                info["manoeuvre_metrics"] = self.manoeuvre_metrics()
            self._needs_reset = True
        return core.obs[0].copy(), float(core.reward[0]), term, trunc, info

    def energy_audit(self) -> dict[str, float]:
        """Energy terms since reset [J]: battery, losses, kinetic change and residual."""
        return self.core.energy_audit(0)

    def trajectory(self) -> dict[str, np.ndarray]:
        """The episode so far as time series (SI): t, u, steer, yaw_rate, ay, x, y, psi."""
        if not self._traj:
            raise RuntimeError("no trajectory: the scenario has no evaluate() or reset() was not called")
        a = np.array(self._traj)
        cols = {"t": L.I_T, "u": L.I_U, "steer": L.I_DELTA, "yaw_rate": L.I_R, "ay": L.I_AY,
                "x": L.I_X, "y": L.I_Y, "psi": L.I_PSI, "sideslip": L.I_B}
        out = {k: a[:, j] for k, j in cols.items()}
        out["wheelbase"] = np.float64(self.core.cfg.vehicle.wheelbase)
        return out

    def manoeuvre_metrics(self) -> dict[str, Any]:
        """The manoeuvre's standard metrics (its ``evaluate``) over the episode so far."""
        return self.task.manoeuvre.evaluate(self.trajectory())

    def _record(self) -> None:
        """Append the car's and the reference's position to the path history (rendering only)."""
        i = self.core.info[0]
        self._path.append((i[L.I_X], i[L.I_Y], i[L.I_XD], i[L.I_YD]))
        if self.render_mode == "human":
            self.render()

    def render(self):
        """Top view and gauges (see :mod:`otd_gym.render`).

        ``rgb_array``: a uint8 (480, 640, 3) frame; on a route the top view draws the road
        near the car from the route's table (lane edges, centre line, wet stretches).
        ``human``: shown in a matplotlib window,
        also at every reset/step; headless (no display or a non-interactive backend) it draws
        nothing. Returns None in ``human`` mode and, with a warning, when render_mode is None.
        """
        if self.render_mode is None:
            gym.logger.warn("EVEnv.render() called with render_mode=None; make the env with "
                            "render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from otd_gym.render import EVRenderer

            self._renderer = EVRenderer(human=self.render_mode == "human", fps=self.metadata["render_fps"])
        return self._renderer.render(self.core, self._path, self.cones)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _time_limits_around(env: EVEnv, depth: int = 32) -> list[weakref.ref]:
    """The ``gymnasium.wrappers.TimeLimit`` wrappers of ``env`` on the call stack (those whose
    ``reset`` is resetting it): Gymnasium's ``make`` wraps the env in one for
    ``max_episode_steps`` without telling the env, whose last step must carry the episode's
    metrics all the same."""
    out: list[weakref.ref] = []
    frame = sys._getframe(1)
    for _ in range(depth):
        if frame is None:
            break
        obj = frame.f_locals.get("self")
        if isinstance(obj, gym.wrappers.TimeLimit) and obj.unwrapped is env and \
                all(r() is not obj for r in out):
            out.append(weakref.ref(obj))
        frame = frame.f_back
    return out


def _info_row(core: C.EnvCore, k: int) -> dict[str, Any]:
    row = core.info[k].copy()  # one copy; the per-wheel vectors are slices of it
    vals = row.tolist()
    info: dict[str, Any] = {name: vals[j] for name, j in INFO_SCALARS}
    for name, j in INFO_VECTORS:
        info[name] = row[j:j + 4]
    t = core.terms[k].tolist()
    info["reward_terms"] = dict(zip(L.REWARD_TERMS, t))
    return info


class EVVectorEnv(VectorEnv):
    """Native vector env: N cars in one compiled call per step (same kernel as EVEnv).

    ``autoreset_mode`` NEXT_STEP (Gymnasium's default: the step after an episode ends
    resets that car and ignores its action) or SAME_STEP (reset at once; the last
    observation and info are in ``info["final_obs"]`` / ``info["final_info"]``). Sub-env
    ``i`` draws its scenarios from a generator seeded with ``seed + i``, so it equals a
    single env reset with that seed. ``max_episode_steps``: None, or a car's episode is
    truncated after that many steps (what ``gym.make_vec(..., max_episode_steps=N)`` asks;
    the TimeLimit of a single env), with its ``episode_metrics`` as at the scenario's end.
    ``step`` takes actions of shape ``(num_envs, 4)`` only (nothing is broadcast).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, task: CycleTask | ManoeuvreTask, cfg: C.CoreConfig,
                 mu: np.ndarray, render_mode: str | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 mu_range: tuple[float, float] | None = None, max_episode_steps: int | None = None) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs = {num_envs!r}; allowed: an integer >= 1")
        if max_episode_steps == -1:  # gym.make's "no TimeLimit"
            max_episode_steps = None
        if max_episode_steps is not None and not (isinstance(max_episode_steps, (int, np.integer))
                                                  and not isinstance(max_episode_steps, bool)
                                                  and max_episode_steps >= 1):
            raise ValueError(f"max_episode_steps = {max_episode_steps!r}; allowed: None or an integer >= 1")
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        if render_mode is not None:
            raise ValueError(f"render_mode = {render_mode!r}; allowed: None")
        mode = AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode = DISABLED is not supported; allowed: NextStep, SameStep")
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.num_envs = num_envs
        self.render_mode = None
        self.task = task
        self.core = C.EnvCore(num_envs, cfg)
        self.core.speed_trace = task.speed_trace
        self._mu = mu
        self.mu_range = check_range(mu_range, "mu_range", 0.05, 1.2)
        self.single_observation_space = S.observation_space((self.core.n_obs,))
        self.single_action_space = S.action_space()
        self.observation_space = S.observation_space((num_envs, self.core.n_obs))
        self.action_space = S.action_space((num_envs, 4))
        self.obs_scales = self.core.obs_scale  # read-only: the scales the core divides by
        self._rngs = [np.random.default_rng() for _ in range(num_envs)]
        self._autoreset = np.zeros(num_envs, np.bool_)
        self._action = np.zeros((num_envs, 4))

    def _reset_one(self, k: int) -> None:
        v_ref, steer, path, road = self.task.sample(self._rngs[k], self.core.cfg.control_dt)
        self.core.load_profile(k, v_ref, steer, draw_mu(self._rngs[k], self._mu, self.mu_range),
                               path, road)
        self.core.reset_row(k)

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed has {len(seeds)} entries; allowed: one int or {self.num_envs} ints")
            self._rngs = [np.random.default_rng(s) for s in seeds]
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(seeds[0])
        for k in range(self.num_envs):
            self._reset_one(k)
        self._autoreset[:] = False
        self.core.active[:] = True
        return self.core.obs.copy(), self._infos()

    def step(self, actions: np.ndarray):
        core = self.core
        a = self._action
        shape = np.shape(actions)
        try:
            if shape != a.shape:
                raise ValueError
            a[:] = actions
        except (ValueError, TypeError):
            raise ValueError(
                f"actions of shape {shape}; allowed: numbers of shape ({self.num_envs}, 4) in [-1, 1]"
            ) from None
        reset_now = self._autoreset.copy()
        core.active[:] = ~reset_now
        bad = core.step(a)
        if bad >= 0:
            raise ValueError(f"actions[{bad}] = {a[bad].tolist()} holds NaN or inf; allowed: finite values in [-1, 1]")
        if self.max_episode_steps is not None:
            core.truncated |= ~reset_now & ~core.terminated & (core.kidx >= self.max_episode_steps)
        for k in np.flatnonzero(reset_now):
            self._reset_one(int(k))
            core.reward[k] = 0.0
            core.terminated[k] = False
            core.truncated[k] = False
        term = core.terminated.copy()
        trunc = core.truncated.copy()
        done = term | trunc
        infos = self._infos()
        if done.any():
            self._add_episode_infos(infos, done)
        mode = self.metadata["autoreset_mode"]
        if mode == AutoresetMode.SAME_STEP and done.any():
            final_obs = core.obs.copy()
            final_info = self._infos()
            self._add_episode_infos(final_info, done)
            for k in np.flatnonzero(done):
                self._reset_one(int(k))
            infos = self._infos()
            infos["final_obs"] = np.array([final_obs[k] if done[k] else None for k in range(self.num_envs)],
                                          dtype=object)
            infos["_final_obs"] = done.copy()
            infos["final_info"] = final_info
            infos["_final_info"] = done.copy()
            self._autoreset[:] = False
        else:
            self._autoreset = done
        return core.obs.copy(), core.reward.copy(), term, trunc, infos

    def _infos(self) -> dict[str, Any]:
        info = self.core.info
        out: dict[str, Any] = {}
        ones = np.ones(self.num_envs, np.bool_)
        for name, j in INFO_SCALARS:
            out[name] = info[:, j].copy()
            out["_" + name] = ones
        for name, j in INFO_VECTORS:
            out[name] = info[:, j:j + 4].copy()
            out["_" + name] = ones
        out["reward_terms"] = {n: self.core.terms[:, i].copy() for i, n in enumerate(L.REWARD_TERMS)}
        out["_reward_terms"] = ones
        return out

    def _add_episode_infos(self, infos: dict[str, Any], done: np.ndarray) -> None:
        from otd_gym.metrics import METRIC_KEYS

        rows = {int(k): self.core.episode_metrics(int(k)) for k in np.flatnonzero(done)}
        audits = {k: self.core.energy_audit(k) for k in rows}
        infos["episode_metrics"] = self._masked(rows, METRIC_KEYS, done)
        infos["_episode_metrics"] = done.copy()
        infos["energy_audit"] = self._masked(audits, tuple(next(iter(audits.values()))), done)
        infos["_energy_audit"] = done.copy()

    def _masked(self, rows: dict[int, dict[str, Any]], keys: Sequence[str], done: np.ndarray) -> dict[str, Any]:
        """Per-car dicts as Gymnasium's vector info: one array per key plus its ``_key`` mask."""
        out: dict[str, Any] = {}
        for key in keys:
            arr = np.zeros(self.num_envs, np.bool_ if key == "trace_valid" else float)
            for k, row in rows.items():
                arr[k] = row[key]
            out[key] = arr
            out["_" + key] = done.copy()
        return out
