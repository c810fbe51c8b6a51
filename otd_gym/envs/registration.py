"""Factories behind the registered ids (entry points and vector entry points).

Each factory has an explicit keyword-only signature; an unknown keyword raises
``TypeError`` naming the env id and listing the allowed keywords (:func:`_keywords`), and
every value is validated and a bad one raises ``ValueError`` naming it.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from otd_gym.envs.core import RewardWeights
from otd_gym.envs.ev_env import EVEnv, EVVectorEnv
from otd_gym.envs.tasks import CycleTask, ManoeuvreTask, MixtureTask, RouteTask
from otd_gym.envs.validation import build_config
from otd_gym.params import SimParams
from otd_gym.scenarios import manoeuvres as MN
from otd_gym.scenarios.cycles import DriveCycle
from otd_gym.scenarios.manoeuvres import LaneChange
from otd_gym.scenarios.routes import BUILTIN_ROUTES

_PHYS_DT = SimParams().physics_dt


def _keyword_only(fn: Callable[..., Any]) -> list[str]:
    return [n for n, p in inspect.signature(fn).parameters.items() if p.kind is p.KEYWORD_ONLY]


def _keywords(env_id: str, forwards_to: Callable[..., Any] | None = None,
              fixed: tuple[str, ...] = ()) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Check a factory's keywords before calling it: an unknown one is a ``TypeError``
    that names ``env_id`` and lists the allowed keywords (not Python's message about an
    internal function). A factory that passes ``**kwargs`` on to ``forwards_to`` also
    takes that one's keywords, except the ``fixed`` ones it sets itself."""
    def wrap(make: Callable[..., Any]) -> Callable[..., Any]:
        allowed = _keyword_only(make)
        if forwards_to is not None:
            allowed += [n for n in _keyword_only(forwards_to) if n not in allowed and n not in fixed]

        @functools.wraps(make)
        def checked(*args: Any, **kwargs: Any) -> Any:
            unknown = sorted(set(kwargs) - set(allowed))
            if args or unknown:
                what = f"positional arguments {args!r}" if args else \
                    f"unknown keyword{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}"
                raise TypeError(f"{env_id}: {what}; allowed keywords: {', '.join(allowed)}")
            return make(**kwargs)
        return checked
    return wrap


def _cycle_parts(cycle: str | Path | DriveCycle, window_s: float | None, mu: Any, regen: bool,
                 control_dt: float, physics_dt: float, vehicle: Any, tyre: Any, motor: Any,
                 weights: RewardWeights, road: Any = None, preview: Any = False):
    cfg, mu_arr = build_config(mu=mu, regen=regen, control_dt=control_dt, physics_dt=physics_dt,
                               vehicle=vehicle, tyre=tyre, motor=motor, weights=weights, preview=preview)
    return CycleTask(cycle, window_s, road), cfg, mu_arr


def _weights(w_energy: float, w_speed: float, w_yaw: float, w_sideslip: float,
             w_termination: float, w_trace: float, w_progress: float = 0.0) -> RewardWeights:
    return RewardWeights(energy=w_energy, speed=w_speed, yaw=w_yaw, sideslip=w_sideslip,
                         termination=w_termination, trace=w_trace, progress=w_progress)


@_keywords("otd_gym/EVCycle-v0")
def make_cycle(
    *, cycle: str | Path | DriveCycle = "nedc", window_s: float | None = None, mu: Any = 0.8,
    mu_range: tuple[float, float] | None = None,
    regen: bool = True, control_dt: float = 0.02, physics_dt: float = _PHYS_DT,
    w_energy: float = 1.0, w_speed: float = 1.0, w_yaw: float = 0.1, w_sideslip: float = 0.1,
    w_termination: float = 100.0, w_trace: float = 0.0, w_progress: float = 0.0,
    vehicle: Any = None, tyre: Any = None,
    motor: Any = None, road: Any = None, preview: bool = False,
    render_mode: str | None = None,
) -> EVEnv:
    """``otd_gym/EVCycle-v0``: drive a cycle on the least battery energy.

    Parameters
    ----------
    cycle : built-in name (``nedc``, ``nedc_urban``, ``nedc_extra_urban``, ``ece15``,
        ``random`` for a new synthetic cycle each episode), a CSV path
        (``time_s,speed_kmh``) or a DriveCycle
    window_s : None for the whole cycle, or the length [s] of a random window drawn at reset
        (for ``random``: the cycle length, default 600 s)
    mu : road friction, a number in (0, 1.2], a surface name, or four (FL, FR, RL, RR)
    mu_range : None, or (low, high): a road mu drawn uniformly at each reset (all wheels);
        overrides ``mu`` (training over roads)
    regen : True: negative actions regenerate; False (paper mode): friction braking
    control_dt : control step [s]; physics_dt : integrator substep [s], divides control_dt
    w_energy, w_speed, w_yaw, w_sideslip, w_termination, w_trace : reward weights (>= 0);
        ``trace`` is -1 at each step outside the speed-trace tolerance band (+-2 km/h, +-1 s)
    w_progress : weight (>= 0) of ``progress = v - v_ref [m/s]``, a linear price on distance
        (the multiplier of a distance constraint when the energy is minimised; default 0)
    vehicle, tyre : VehicleParams / TyreParams (default: paper Table 2)
    motor : MotorParams, MotorModel or a motor-map CSV path (default: synthetic map)
    road : None, or friction along the road (``otd_gym.scenarios.manoeuvres.Road``, a dict
        of its fields, a surface name or a mu): each wheel's mu then follows its position
        (split-mu, a mu step); overrides ``mu``
    preview : True adds the look-ahead fields to the observation (the trace and its band 5,
        10, 20 s ahead; curvature, mu and grade 25-200 m ahead: ``layout.PREVIEW_FIELDS``,
        docs/envs.md), as a navigation system's electronic horizon gives them; default False
    """
    w = _weights(w_energy, w_speed, w_yaw, w_sideslip, w_termination, w_trace, w_progress)
    task, cfg, mu_arr = _cycle_parts(cycle, window_s, mu, regen, control_dt, physics_dt,
                                     vehicle, tyre, motor, w, road, preview)
    return EVEnv(task, cfg, mu_arr, render_mode=render_mode, mu_range=mu_range)


def _vec(make: Any) -> Any:
    """The vector entry point of a single-env factory: the factory validates every keyword
    exactly as for the single env, and the vector env runs its task and configuration."""
    def make_vec(*, num_envs: int = 1, autoreset_mode: Any = "NextStep", max_episode_steps: int | None = None,
                 **kwargs: Any) -> EVVectorEnv:
        env = make(**kwargs)
        return EVVectorEnv(num_envs, env.task, env.core.cfg, env._mu, autoreset_mode=autoreset_mode,
                           mu_range=env.mu_range, max_episode_steps=max_episode_steps)
    make_vec.__doc__ = (f"Vector entry point of :func:`{make.__name__}` (same keywords); "
                        "``max_episode_steps`` (None or >= 1) truncates each car's episode after that many steps.")
    return make_vec


make_cycle_vec = _vec(make_cycle)


@_keywords("otd_gym/EVLaneChange-v0")
def make_lane_change(
    *, mu: Any = 0.55, speed_kmh: float = 40.0, mu_range: tuple[float, float] | None = None,
    speed_range_kmh: tuple[float, float] | None = None, regen: bool = True, control_dt: float = 0.02,
    physics_dt: float = _PHYS_DT, amplitude: float = 0.1, w_energy: float = 0.05,
    w_speed: float = 0.5, w_yaw: float = 1.0, w_sideslip: float = 0.5,
    w_termination: float = 100.0, w_trace: float = 0.0, w_progress: float = 0.0,
    vehicle: Any = None, tyre: Any = None,
    motor: Any = None, road: Any = None, manoeuvre: Any = None, preview: bool = False,
    render_mode: str | None = None,
) -> EVEnv:
    """``otd_gym/EVLaneChange-v0``: single lane change at constant speed (paper §5).

    Parameters
    ----------
    mu : road friction (default 0.55, wet earth); see :func:`make_cycle`
    speed_kmh : constant reference speed [km/h]
    mu_range, speed_range_kmh : None, or (low, high) drawn uniformly at each reset (training over
        roads and speeds); they override ``mu`` and ``speed_kmh``
    amplitude : steer amplitude [rad] (paper 0.1)
    manoeuvre : None (the lane change), or any scenario object of
        :mod:`otd_gym.scenarios.manoeuvres` (then ``speed_kmh`` and ``amplitude`` are its own)
    others : as in :func:`make_cycle`
    """
    if manoeuvre is None:
        if not isinstance(speed_kmh, (int, float)) or isinstance(speed_kmh, bool):
            raise ValueError(f"speed_kmh = {speed_kmh!r}; allowed: a number in [5, 200]")
        try:
            manoeuvre = LaneChange(speed_kmh=float(speed_kmh), amplitude=float(amplitude))
        except ValueError as exc:
            raise ValueError(f"speed_kmh/amplitude: {exc}") from None
    w = _weights(w_energy, w_speed, w_yaw, w_sideslip, w_termination, w_trace, w_progress)
    cfg, mu_arr = build_config(mu=mu, regen=regen, control_dt=control_dt, physics_dt=physics_dt,
                               vehicle=vehicle, tyre=tyre, motor=motor, weights=w, preview=preview)
    task = ManoeuvreTask(manoeuvre, speed_range_kmh, road)
    return EVEnv(task, cfg, mu_arr, render_mode=render_mode, mu_range=mu_range)


make_lane_change_vec = _vec(make_lane_change)


@_keywords("otd_gym/EVDoubleLaneChange-v0", forwards_to=make_lane_change, fixed=("manoeuvre", "amplitude"))
def make_double_lane_change(
    *, standard: str = "iso3888-1", speed_kmh: float = 80.0, mu: Any = "dry_asphalt",
    road: Any = None, speed_range_kmh: tuple[float, float] | None = None,
    mu_range: tuple[float, float] | None = None, vehicle_width: float = 1.8,
    w_energy: float = 0.05, w_speed: float = 0.5, w_yaw: float = 1.0, w_sideslip: float = 0.5,
    **kwargs: Any,
) -> EVEnv:
    """``otd_gym/EVDoubleLaneChange-v0``: ISO 3888-1 double lane change (or ``standard=
    "iso3888-2"``, obstacle avoidance) at constant speed with a pure-pursuit steering
    driver; ``info["manoeuvre_metrics"]`` on the last step counts the cones hit. Other
    keywords as in :func:`make_lane_change`."""
    try:
        man = MN.DoubleLaneChange(standard=standard, speed_kmh=float(speed_kmh),
                                  vehicle_width=float(vehicle_width))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"double lane change: {exc}") from None
    return make_lane_change(manoeuvre=man, mu=mu, road=road, speed_range_kmh=speed_range_kmh,
                            mu_range=mu_range, w_energy=w_energy, w_speed=w_speed, w_yaw=w_yaw,
                            w_sideslip=w_sideslip, **kwargs)


def sis_steer_at_0_3g(env: EVEnv) -> float:
    """The slowly-increasing-steer angle [rad] at 0.3 g of the env's car and road (FMVSS 126
    S7.6), with the torque split evenly (run on a copy of the env's configuration)."""
    from otd_gym.envs import layout as L
    from otd_gym.envs.core import EnvCore
    from otd_gym.physics import vehicle as V
    from otd_gym.scenarios import standards as SD

    core = EnvCore(1, env.core.cfg)
    task = ManoeuvreTask(MN.SlowlyIncreasingSteer(), None, env.task.road)
    v, steer, path, road = task.sample(np.random.default_rng(0), core.cfg.control_dt)
    core.load_profile(0, v, steer, env._mu, path, road)
    core.reset_row(0)
    gear, eta = core.cfg.vehicle.gear_ratio, core.cfg.vehicle.gear_efficiency
    act = np.zeros((1, 4))
    d, ay = [], []
    while not (core.truncated[0] or core.terminated[0]):
        st = core.state[0]
        td = st[L.C_TD]
        for i in range(4):
            cap = st[V.S_TMAX + i] * gear * eta if td >= 0 else st[V.S_TGEN + i] * gear / eta
            act[0, i] = 0.25 * td / max(cap, 1e-9)
        core.step(act)
        d.append(core.info[0, L.I_DELTA])
        ay.append(core.info[0, L.I_AY])
    return float(SD.sis_steer_at_ay(np.array(d), np.array(ay)))


@_keywords("otd_gym/EVSineWithDwell-v0", forwards_to=make_lane_change, fixed=("manoeuvre",))
def make_sine_with_dwell(
    *, speed_kmh: float = 80.0, mu: Any = "dry_asphalt", road: Any = None,
    amplitude: float | None = None, amplitude_factor: float = 6.5, direction: int = 1,
    w_energy: float = 0.05, w_speed: float = 0.5, w_yaw: float = 1.0, w_sideslip: float = 0.5,
    **kwargs: Any,
) -> EVEnv:
    """``otd_gym/EVSineWithDwell-v0``: FMVSS 126 / ISO 19365 sine with dwell. ``amplitude``
    [rad] None: ``amplitude_factor`` times the slowly-increasing-steer angle at 0.3 g of this
    car on this road (computed at construction, :func:`sis_steer_at_0_3g`).
    ``info["manoeuvre_metrics"]`` on the last step holds the yaw-rate ratios at 1.0 s and
    1.75 s after the completion of steer, the lateral displacement at 1.07 s and the
    pass/fail of each criterion. Other keywords as in :func:`make_lane_change`."""
    if not (isinstance(amplitude_factor, (int, float)) and 0.1 <= amplitude_factor <= 20.0):
        raise ValueError(f"amplitude_factor = {amplitude_factor!r}; allowed range [0.1, 20]")
    try:
        man = MN.SineWithDwell(amplitude=0.1 if amplitude is None else float(amplitude),
                               speed_kmh=float(speed_kmh), direction=direction)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"sine with dwell: {exc}") from None
    env = make_lane_change(manoeuvre=man, mu=mu, road=road, w_energy=w_energy, w_speed=w_speed,
                           w_yaw=w_yaw, w_sideslip=w_sideslip, **kwargs)
    if amplitude is None:
        a = min(amplitude_factor * sis_steer_at_0_3g(env), 0.6)
        env.task.manoeuvre = replace(man, amplitude=a)
    return env


make_double_lane_change_vec = _vec(make_double_lane_change)
make_sine_with_dwell_vec = _vec(make_sine_with_dwell)


@_keywords("otd_gym/EVRoute-v0")
def make_route(
    *, route: Any = "rural", cycle: str | Path | DriveCycle | None = None, mu: Any = None,
    mu_range: tuple[float, float] | None = None, regen: bool = True,
    ay_comfort: float = 2.0, accel: float = 1.0, decel: float = 1.5, stop_s: float = 5.0,
    preview_s: float = 0.5, preview_min: float = 3.0,
    control_dt: float = 0.02, physics_dt: float = _PHYS_DT,
    w_energy: float = 1.0, w_speed: float = 1.0, w_yaw: float = 0.5, w_sideslip: float = 0.1,
    w_termination: float = 100.0, w_trace: float = 0.0, w_progress: float = 0.0,
    vehicle: Any = None, tyre: Any = None, motor: Any = None, preview: bool = False,
    render_mode: str | None = None,
) -> EVEnv:
    """``otd_gym/EVRoute-v0``: drive a road (curves, friction, hills) along a speed trace;
    energy and yaw tracking both count.

    Parameters
    ----------
    route : a built-in road (``urban``, ``rural``, ``motorway``), ``random`` (a new road per
        reset from the env's generator, drawn from the same families) or the path of a CSV
        with columns ``distance_m,curvature_1pm`` and optional ``mu``, ``grade_pct``,
        ``speed_limit_kmh`` (:class:`otd_gym.scenarios.routes.Route`)
    cycle : None (the trace is built from the road's speed limits, curvature and stops:
        ``ay_comfort``, ``accel``, ``decel`` [m/s^2], ``stop_s`` [s], see
        :func:`otd_gym.scenarios.routes.speed_trace`), or a cycle as in ``EVCycle-v0``
        driven along the road (the road runs on straight beyond its end)
    mu : None (the road's own friction under each wheel), or a number in (0, 1.2], a
        surface name or four of them, overriding the road's friction
    mu_range : None, or (low, high): one mu drawn at each reset, overriding the road's
    preview_s, preview_min : the pure-pursuit steering driver's preview: ``max(preview_min,
        u preview_s)`` [m] ahead of the front axle
    others : as in :func:`make_cycle` (the yaw weight defaults to 0.5: both count)
    """
    for name, value, lo, hi in (("ay_comfort", ay_comfort, 0.1, 10.0), ("accel", accel, 0.1, 10.0),
                                ("decel", decel, 0.1, 10.0), ("stop_s", stop_s, 0.0, 600.0),
                                ("preview_s", preview_s, 0.05, 3.0), ("preview_min", preview_min, 0.5, 50.0)):
        if not (isinstance(value, (int, float)) and not isinstance(value, bool) and lo <= value <= hi):
            raise ValueError(f"{name} = {value!r}; allowed: a number in [{lo:g}, {hi:g}]")
    names = (*BUILTIN_ROUTES, "random")
    if isinstance(route, (str, Path)) and str(route) not in names and not Path(route).is_file():
        raise ValueError(f"route = {route!r}; allowed: {', '.join(map(repr, names))}, or the path of an existing "
                         "CSV (distance_m,curvature_1pm[,mu][,grade_pct][,speed_limit_kmh])")
    w = _weights(w_energy, w_speed, w_yaw, w_sideslip, w_termination, w_trace, w_progress)
    cfg, mu_arr = build_config(mu=0.8 if mu is None else mu, regen=regen, control_dt=control_dt,
                               physics_dt=physics_dt, vehicle=vehicle, tyre=tyre, motor=motor, weights=w,
                               preview=preview)
    task = RouteTask(route, cycle, mu_from_road=mu is None and mu_range is None, preview_s=preview_s,
                     preview_min=preview_min,
                     trace_kwargs={"ay_comfort": ay_comfort, "accel": accel, "decel": decel, "stop_s": stop_s})
    return EVEnv(task, cfg, mu_arr, render_mode=render_mode, mu_range=mu_range)


make_route_vec = _vec(make_route)


#: the tasks of ``otd_gym/EVMixture-v0`` and their default weights (per episode drawn)
MIXTURE_TASKS = {  # per-episode weights; as shares of the control steps about 20/15/25/28/12 %
    "nedc_window": 0.023,  # a 120 s window of NEDC, mu 0.8
    "random_cycle": 0.010,  # a new synthetic 200 s cycle, mu 0.8
    "random_route": 0.015,  # a new road (urban, rural or motorway family) with its own trace
    "lane_change": 0.765,  # single lane change, 30-70 km/h, mu 0.3-1.0 (5 s)
    "double_lane_change": 0.187,  # ISO 3888-1, 60-90 km/h, mu 0.7-1.0
}


@_keywords("otd_gym/EVMixture-v0")
def make_mixture(
    *, weights: dict[str, float] | None = None, regen: bool = True, preview: bool = False,
    control_dt: float = 0.02, physics_dt: float = _PHYS_DT,
    w_energy: float = 0.5, w_speed: float = 0.3, w_yaw: float = 2.0, w_sideslip: float = 1.0,
    w_termination: float = 100.0, w_trace: float = 1.0, w_progress: float = 0.0,
    vehicle: Any = None, tyre: Any = None, motor: Any = None, render_mode: str | None = None,
) -> EVEnv:
    """``otd_gym/EVMixture-v0``: a task drawn per episode from :data:`MIXTURE_TASKS` (drive
    cycles, roads, lane changes), one reward for all (training a single controller for
    every situation; the exact built-in roads and the cycles of ``shared/data`` are never
    drawn: windows of NEDC, synthetic cycles and ``random`` roads only).

    ``weights``: task name -> weight >= 0 (missing names keep their defaults; 0 drops a
    task); ``render_mode`` None, ``"rgb_array"`` or ``"human"``; the other keywords as in
    :func:`make_cycle`.
    """
    w_tasks = dict(MIXTURE_TASKS)
    if weights is not None:
        if not isinstance(weights, dict):
            raise ValueError(f"weights = {weights!r}; allowed: a dict of task name -> weight >= 0 "
                             f"({', '.join(MIXTURE_TASKS)})")
        for name, val in weights.items():
            if name not in MIXTURE_TASKS:
                raise ValueError(f"weights: unknown task {name!r}; allowed: {', '.join(MIXTURE_TASKS)}")
            if not (isinstance(val, (int, float)) and not isinstance(val, bool) and val >= 0):
                raise ValueError(f"weights[{name!r}] = {val!r}; allowed: a number >= 0")
            w_tasks[name] = float(val)
    if sum(w_tasks.values()) <= 0:
        raise ValueError(f"weights = {weights!r}: every task has weight 0; allowed: at least one > 0")
    w = _weights(w_energy, w_speed, w_yaw, w_sideslip, w_termination, w_trace, w_progress)
    cfg, mu_arr = build_config(mu=0.8, regen=regen, control_dt=control_dt, physics_dt=physics_dt,
                               vehicle=vehicle, tyre=tyre, motor=motor, weights=w, preview=preview)
    build = {
        "nedc_window": lambda: (CycleTask("nedc", 120.0), None),
        "random_cycle": lambda: (CycleTask("random", 200.0), None),
        "random_route": lambda: (RouteTask("random"), None),
        "lane_change": lambda: (ManoeuvreTask(LaneChange(speed_kmh=40.0), (30.0, 70.0)), (0.3, 1.0)),
        "double_lane_change": lambda: (ManoeuvreTask(MN.DoubleLaneChange(speed_kmh=80.0), (60.0, 90.0)),
                                       (0.7, 1.0)),
    }
    entries = [(name, wt, *build[name]()) for name, wt in w_tasks.items() if wt > 0]
    return EVEnv(MixtureTask(entries), cfg, mu_arr, render_mode=render_mode)


make_mixture_vec = _vec(make_mixture)
