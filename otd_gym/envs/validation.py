"""Validation of the env factories' keyword arguments, and the core configuration built
from them. Each check raises ``ValueError`` naming the argument, its value and what is
allowed."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from otd_gym.envs.core import CoreConfig, RewardWeights
from otd_gym.params import MotorParams, SimParams, TyreParams, VehicleParams, surface_mu
from otd_gym.physics.motor import MotorModel
from otd_gym.scenarios.manoeuvres import Road


def check_road(road: Any) -> Road | None:
    """Friction along the road: None, a Road, a dict of its fields, a surface name or a mu."""
    if road is None or isinstance(road, Road):
        return road
    if isinstance(road, dict):
        try:
            return Road(**road)
        except TypeError as exc:
            raise ValueError(f"road = {road!r}: {exc}; allowed keys: x, left, right") from None
    if isinstance(road, (str, int, float)) and not isinstance(road, bool):
        return Road.uniform(road)
    raise ValueError(f"road = {road!r}; allowed: None, a Road, a dict(x=, left=, right=), "
                     "a surface name or a mu")


def check_range(value: Any, name: str, lo: float, hi: float) -> tuple[float, float] | None:
    """An optional (low, high) range inside [lo, hi]."""
    if value is None:
        return None
    try:
        a, b = (float(x) for x in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}; allowed: None or (low, high) within [{lo}, {hi}]") from None
    if not (lo <= a <= b <= hi):
        raise ValueError(f"{name} = {value!r}; allowed: None or (low, high) with {lo} <= low <= high <= {hi}")
    return a, b


def draw_mu(rng: np.random.Generator, mu: np.ndarray, mu_range: tuple[float, float] | None) -> np.ndarray:
    """The episode's road: ``mu`` as given, or one mu drawn uniformly from ``mu_range``."""
    if mu_range is None:
        return mu
    return np.full(4, float(rng.uniform(*mu_range)))


def mu_per_wheel(mu: Any) -> np.ndarray:
    """The four wheels' mu (FL, FR, RL, RR) from one value or four (numbers or surface names)."""
    if isinstance(mu, (str, int, float)) and not isinstance(mu, bool):
        return np.full(4, surface_mu(mu))
    if isinstance(mu, Sequence) and len(mu) == 4:
        return np.array([surface_mu(m) for m in mu])
    raise ValueError(
        f"mu = {mu!r}; allowed: a number in (0, 1.2], a surface name, or 4 of them (FL, FR, RL, RR)"
    )


def motor_model(motor: Any) -> MotorModel:
    """The motor map: the synthetic one (None), from MotorParams, a MotorModel or a CSV map."""
    if motor is None:
        return MotorModel.from_params()
    if isinstance(motor, MotorModel):
        return motor
    if isinstance(motor, MotorParams):
        return MotorModel.from_params(motor)
    if isinstance(motor, (str, Path)):
        return MotorModel.from_csv(motor)
    raise ValueError(f"motor = {motor!r}; allowed: None, MotorParams, MotorModel or a CSV path")


def build_config(
    *, mu: Any, regen: Any, control_dt: Any, physics_dt: Any, vehicle: Any, tyre: Any,
    motor: Any, weights: RewardWeights, preview: Any = False,
) -> tuple[CoreConfig, np.ndarray]:
    """Validate the common keyword arguments; returns the core configuration and the four
    wheels' mu."""
    if not isinstance(regen, (bool, np.bool_)):
        raise ValueError(f"regen = {regen!r}; allowed: True or False")
    if not isinstance(preview, (bool, np.bool_)):
        raise ValueError(f"preview = {preview!r}; allowed: True (the look-ahead observation fields) or False")
    if not (isinstance(control_dt, (int, float)) and 0.001 <= control_dt <= 0.5):
        raise ValueError(f"control_dt = {control_dt!r}; allowed range [0.001, 0.5] s")
    if vehicle is not None and not isinstance(vehicle, VehicleParams):
        raise ValueError(f"vehicle = {vehicle!r}; allowed: None or VehicleParams")
    if tyre is not None and not isinstance(tyre, TyreParams):
        raise ValueError(f"tyre = {tyre!r}; allowed: None or TyreParams")
    sim = SimParams(physics_dt=min(float(physics_dt), float(control_dt)))
    cfg = CoreConfig(
        vehicle=vehicle or VehicleParams(), tyre=tyre or TyreParams(), motor=motor_model(motor),
        sim=sim, weights=weights, regen=bool(regen), control_dt=float(control_dt), preview=bool(preview),
    )
    return cfg, mu_per_wheel(mu)
