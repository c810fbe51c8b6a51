"""Factories behind the registered ids (entry points and vector entry points).

Each factory has an explicit keyword-only signature, so an unknown keyword raises
``TypeError``; every value is validated and a bad one raises ``ValueError`` naming it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from otd_gym.envs.core import RewardWeights
from otd_gym.envs.ev_env import CycleTask, EVEnv, EVVectorEnv, ManoeuvreTask, build_config
from otd_gym.params import SimParams
from otd_gym.scenarios.cycles import DriveCycle
from otd_gym.scenarios.manoeuvres import LaneChange

_PHYS_DT = SimParams().physics_dt


def _cycle_parts(cycle: str | Path | DriveCycle, window_s: float | None, mu: Any, regen: bool,
                 control_dt: float, physics_dt: float, vehicle: Any, tyre: Any, motor: Any,
                 weights: RewardWeights):
    cfg, mu_arr = build_config(mu=mu, regen=regen, control_dt=control_dt, physics_dt=physics_dt,
                               vehicle=vehicle, tyre=tyre, motor=motor, weights=weights)
    return CycleTask(cycle, window_s), cfg, mu_arr


def _weights(w_energy: float, w_speed: float, w_yaw: float, w_sideslip: float,
             w_termination: float, w_trace: float) -> RewardWeights:
    return RewardWeights(energy=w_energy, speed=w_speed, yaw=w_yaw, sideslip=w_sideslip,
                         termination=w_termination, trace=w_trace)


def make_cycle(
    *, cycle: str | Path | DriveCycle = "nedc", window_s: float | None = None, mu: Any = 0.8,
    mu_range: tuple[float, float] | None = None,
    regen: bool = True, control_dt: float = 0.02, physics_dt: float = _PHYS_DT,
    w_energy: float = 1.0, w_speed: float = 1.0, w_yaw: float = 0.1, w_sideslip: float = 0.1,
    w_termination: float = 100.0, w_trace: float = 0.0, vehicle: Any = None, tyre: Any = None,
    motor: Any = None,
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
    vehicle, tyre : VehicleParams / TyreParams (default: paper Table 2)
    motor : MotorParams, MotorModel or a motor-map CSV path (default: synthetic map)
    """
    w = _weights(w_energy, w_speed, w_yaw, w_sideslip, w_termination, w_trace)
    task, cfg, mu_arr = _cycle_parts(cycle, window_s, mu, regen, control_dt, physics_dt,
                                     vehicle, tyre, motor, w)
    return EVEnv(task, cfg, mu_arr, render_mode=render_mode, mu_range=mu_range)


def make_cycle_vec(*, num_envs: int = 1, autoreset_mode: Any = "NextStep", **kwargs: Any) -> EVVectorEnv:
    """Vector entry point of ``otd_gym/EVCycle-v0`` (same keywords as :func:`make_cycle`)."""
    env = make_cycle(**kwargs)  # validates every keyword exactly as the single env does
    return EVVectorEnv(num_envs, env.task, env.core.cfg, env._mu, autoreset_mode=autoreset_mode,
                       mu_range=env.mu_range)


def make_lane_change(
    *, mu: Any = 0.55, speed_kmh: float = 40.0, mu_range: tuple[float, float] | None = None,
    speed_range_kmh: tuple[float, float] | None = None, regen: bool = True, control_dt: float = 0.02,
    physics_dt: float = _PHYS_DT, amplitude: float = 0.1, w_energy: float = 0.05,
    w_speed: float = 0.5, w_yaw: float = 1.0, w_sideslip: float = 0.5,
    w_termination: float = 100.0, w_trace: float = 0.0, vehicle: Any = None, tyre: Any = None,
    motor: Any = None,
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
    others : as in :func:`make_cycle`
    """
    if not isinstance(speed_kmh, (int, float)) or isinstance(speed_kmh, bool):
        raise ValueError(f"speed_kmh = {speed_kmh!r}; allowed: a number in [5, 200]")
    try:
        man = LaneChange(speed_kmh=float(speed_kmh), amplitude=float(amplitude))
    except ValueError as exc:
        raise ValueError(f"speed_kmh/amplitude: {exc}") from None
    w = _weights(w_energy, w_speed, w_yaw, w_sideslip, w_termination, w_trace)
    cfg, mu_arr = build_config(mu=mu, regen=regen, control_dt=control_dt, physics_dt=physics_dt,
                               vehicle=vehicle, tyre=tyre, motor=motor, weights=w)
    return EVEnv(ManoeuvreTask(man, speed_range_kmh), cfg, mu_arr, render_mode=render_mode, mu_range=mu_range)


def make_lane_change_vec(*, num_envs: int = 1, autoreset_mode: Any = "NextStep", **kwargs: Any) -> EVVectorEnv:
    """Vector entry point of ``otd_gym/EVLaneChange-v0``."""
    env = make_lane_change(**kwargs)
    return EVVectorEnv(num_envs, env.task, env.core.cfg, env._mu, autoreset_mode=autoreset_mode,
                       mu_range=env.mu_range)
