"""Physical parameters in SI units, as frozen dataclasses.

Every field carries its unit and its source. ``Table 2`` is the paper's vehicle table
(Zhang & Göhlich, EVS28 2015, see ``shared/spec/PAPER.md`` §8); ``[decision]`` marks a
value the paper does not give, with the reason next to it. Variants are made with
:func:`dataclasses.replace`, which re-runs the validation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

G = 9.81  # [m/s^2] standard gravity


def _check(obj: Any, name: str, lo: float, hi: float, *, lo_open: bool = False) -> None:
    """Raise ``ValueError`` naming the field, its value and the allowed range."""
    value = getattr(obj, name)
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"{type(obj).__name__}.{name} must be a number, got {value!r}"
        ) from None
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        left = "(" if lo_open else "["
        raise ValueError(
            f"{type(obj).__name__}.{name} = {value!r} is outside the allowed range "
            f"{left}{lo}, {hi}]"
        )


@dataclass(frozen=True)
class VehicleParams:
    """Vehicle body, wheels and driveline (paper Table 2 unless marked)."""

    mass: float = 1280.0  # [kg] Table 2
    yaw_inertia: float = 2460.0  # [kg m^2] Table 2
    a: float = 1.2  # [m] CoG to front axle, Table 2
    b: float = 1.3  # [m] CoG to rear axle, Table 2
    frontal_area: float = 2.0  # [m^2] Table 2
    track: float = 1.5  # [m] track width B, Table 2
    drag_coefficient: float = 0.35  # [-] C_D, Table 2
    gear_ratio: float = 3.5  # [-] reducer ratio beta_g, Table 2
    gear_efficiency: float = 0.9  # [-] reducer efficiency, Table 2
    wheel_radius: float = 0.3  # [m] tyre rolling radius r_w, Table 2
    air_density: float = 1.1  # [kg/m^3] Table 2
    cog_height: float = 0.35  # [m] h, Table 2
    wheel_inertia: float = 2.22  # [kg m^2] J_w per wheel incl. rotor, Table 2
    rolling_resistance: float = 0.012  # [-] f_r; lever arm d = f_r r_w [decision, spec §3]

    def __post_init__(self) -> None:
        _check(self, "mass", 100.0, 10000.0)
        _check(self, "yaw_inertia", 10.0, 50000.0)
        _check(self, "a", 0.2, 5.0)
        _check(self, "b", 0.2, 5.0)
        _check(self, "frontal_area", 0.0, 20.0)
        _check(self, "track", 0.5, 3.0)
        _check(self, "drag_coefficient", 0.0, 2.0)
        _check(self, "gear_ratio", 0.1, 50.0)
        _check(self, "gear_efficiency", 0.0, 1.0, lo_open=True)
        _check(self, "wheel_radius", 0.1, 1.0)
        _check(self, "air_density", 0.0, 2.0)
        _check(self, "cog_height", 0.0, 2.0)
        _check(self, "wheel_inertia", 0.01, 50.0)
        _check(self, "rolling_resistance", 0.0, 0.1)

    @property
    def wheelbase(self) -> float:
        """l = a + b [m]."""
        return self.a + self.b

    @property
    def rolling_lever_arm(self) -> float:
        """d = f_r r_w [m], the rolling-resistance lever arm of eq. (6)."""
        return self.rolling_resistance * self.wheel_radius

    @property
    def static_loads(self) -> tuple[float, float, float, float]:
        """Static wheel loads FL, FR, RL, RR [N] (eqs. 11-14 at a_x = a_y = 0)."""
        l = self.wheelbase
        front = self.mass * G * self.b / (2 * l)
        rear = self.mass * G * self.a / (2 * l)
        return (front, front, rear, rear)


@dataclass(frozen=True)
class TyreParams:
    """Magic Formula coefficients (eq. 15) for the pure-slip curves.

    The peak is ``D = mu * Fz``. The slip stiffnesses ``B*C*D`` at ``mu = 1`` are
    properties of the tyre and do not change with the road (as in MF 5.2, where mu
    scales the peak only), so on a low-mu road ``B`` grows as ``1/mu`` and the peak
    moves to smaller slip. Longitudinal values are the commonly used dry set of spec §4;
    lateral values [decision] give a cornering stiffness of ~60 kN/rad per tyre at the
    static front load and a dry peak near 8 deg (paper: 3-10 deg).
    """

    bx: float = 10.0  # [-] longitudinal stiffness factor at mu = 1 (per unit slip ratio), spec §4
    cx: float = 1.9  # [-] longitudinal shape factor, spec §4
    ex: float = 0.97  # [-] longitudinal curvature factor, spec §4
    by: float = 12.0  # [1/rad] lateral stiffness factor at mu = 1 [decision]
    cy: float = 1.6  # [-] lateral shape factor [decision]
    ey: float = 0.3  # [-] lateral curvature factor [decision]

    def __post_init__(self) -> None:
        _check(self, "bx", 0.1, 100.0)
        _check(self, "cx", 1.0, 2.0)
        _check(self, "ex", -10.0, 1.0)
        _check(self, "by", 0.1, 100.0)
        _check(self, "cy", 1.0, 2.0)
        _check(self, "ey", -10.0, 1.0)

    @property
    def slip_stiffness_per_load(self) -> float:
        """C_kappa / F_z = B_x C_x [-] (longitudinal, any mu)."""
        return self.bx * self.cx

    @property
    def cornering_stiffness_per_load(self) -> float:
        """C_alpha / F_z = B_y C_y [1/rad] (any mu)."""
        return self.by * self.cy


@dataclass(frozen=True)
class MotorParams:
    """In-wheel motor: torque envelope and a physical loss model [decision].

    The paper gives neither rating; Fig. 5 spans 0-100 N m and 0-4000 rpm. Envelope:
    ``peak_torque`` up to the base speed ``peak_power / peak_torque``, then constant power
    up to ``max_speed_rpm`` (5000 rpm = 161 km/h through 3.5:1 on r_w = 0.3 m, above the
    135 km/h the plant must reach). Losses while energised (``T != 0``):

        P_loss = k_copper T^2 + k_iron |w|^1.5 + k_windage w^2 + p_const

    which gives a map like Fig. 5: peak ~0.97, >= 0.9 over most of the working area,
    0.5-0.7 at very low torque or speed. An idle motor (``T = 0``) draws nothing (spec §6).
    """

    peak_torque: float = 100.0  # [N m] [decision, Fig. 5 axis]
    peak_power: float = 25e3  # [W] per motor [decision]: base speed 2387 rpm
    max_speed_rpm: float = 5000.0  # [rpm] [decision]
    k_copper: float = 0.08  # [W/(N m)^2] copper loss coefficient [decision]
    k_iron: float = 0.025  # [W/(rad/s)^1.5] iron loss coefficient [decision]
    k_windage: float = 5e-4  # [W/(rad/s)^2] friction and windage coefficient [decision]
    p_const: float = 30.0  # [W] constant loss while energised (inverter) [decision]

    def __post_init__(self) -> None:
        _check(self, "peak_torque", 1.0, 2000.0)
        _check(self, "peak_power", 100.0, 1e6)
        _check(self, "max_speed_rpm", 100.0, 50000.0)
        _check(self, "k_copper", 0.0, 100.0)
        _check(self, "k_iron", 0.0, 100.0)
        _check(self, "k_windage", 0.0, 1.0)
        _check(self, "p_const", 0.0, 1e4)
        if self.base_speed_rpm > self.max_speed_rpm:
            raise ValueError(
                f"MotorParams: base speed peak_power/peak_torque = {self.base_speed_rpm:.0f} rpm "
                f"exceeds max_speed_rpm = {self.max_speed_rpm!r}; allowed: base <= max"
            )

    @property
    def base_speed(self) -> float:
        """Corner of the envelope [rad/s]."""
        return self.peak_power / self.peak_torque

    @property
    def base_speed_rpm(self) -> float:
        return self.base_speed * 60.0 / (2 * math.pi)

    @property
    def max_speed(self) -> float:
        """Top motor speed [rad/s]."""
        return self.max_speed_rpm * 2 * math.pi / 60.0


@dataclass(frozen=True)
class SimParams:
    """Numerics of the fixed-step integrator."""

    physics_dt: float = 0.002  # [s] substep; halving it is checked in benchmarks/convergence.py
    v_low: float = 1.0  # [m/s] floor of the slip denominators (low-speed slip, see physics.tyre)

    def __post_init__(self) -> None:
        _check(self, "physics_dt", 1e-5, 0.01)
        _check(self, "v_low", 0.05, 5.0)


#: Road surfaces by name: peak friction coefficient mu [-] (issue: at least these five).
SURFACES: dict[str, float] = {
    "dry_asphalt": 1.0,
    "dry_concrete": 0.8,
    "wet_asphalt": 0.7,
    "wet_earth": 0.55,
    "gravel": 0.6,
    "snow": 0.3,
    "ice": 0.1,
}


def surface_mu(surface: str | float) -> float:
    """Return mu for a surface name or a number in (0, 1.2]."""
    if isinstance(surface, str):
        if surface not in SURFACES:
            raise ValueError(
                f"surface {surface!r} is unknown; allowed: {sorted(SURFACES)} or a number in (0, 1.2]"
            )
        return SURFACES[surface]
    mu = float(surface)
    if not (math.isfinite(mu) and 0.0 < mu <= 1.2):
        raise ValueError(f"mu = {surface!r} is outside the allowed range (0, 1.2]")
    return mu


def describe(obj: Any) -> dict[str, float]:
    """All fields of a parameter dataclass as a plain dict (for configs and reports)."""
    return {f.name: getattr(obj, f.name) for f in fields(obj)}
