"""Longitudinal driver model: PI speed control with feedforward.

It turns the reference speed into the total wheel-torque demand ``Td`` [N m] (the
accelerator/brake pedal of the paper's Fig. 1)::

    Td = r_w [ m_eq (a_ff + Kp e) + Ki I + F_aero(u) + F_roll + F_grade ],   e = v_ref - u,  I = int e dt

with ``m_eq = m + 4 Jw / r_w^2`` (rotating wheels), the feedforward acceleration ``a_ff``
from the reference ``lookahead_s`` ahead, and the road-load feedforward (the slope force
``F_grade = m g sin(theta)`` on a route with hills, as a driver feels it). ``Td`` is
limited to what the four motors can give (``td_min <= Td <= td_max``); the integrator
stops while the demand is saturated (anti-windup). At a standstill reference the driver
never asks to drive: with the reference at 0 now and ahead, ``Td <= 0``, and once the car
is at rest ``Td = 0`` (spec: no creep; on a level road the car stays at rest by itself, on
a grade the plant's hill hold keeps it there while the reference stands still:
:func:`otd_gym.physics.vehicle.hold_substep`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from otd_gym.params import G, VehicleParams, _check


@dataclass(frozen=True)
class DriverParams:
    kp: float = 2.0  # [1/s] proportional gain on speed error (acceleration per m/s)
    ki: float = 0.5  # [1/s^2] integral gain
    lookahead_s: float = 0.3  # [s] feedforward lookahead of the reference

    def __post_init__(self) -> None:
        _check(self, "kp", 0.0, 100.0)
        _check(self, "ki", 0.0, 100.0)
        _check(self, "lookahead_s", 0.0, 5.0)


def driver_vector(vehicle: VehicleParams, driver: DriverParams) -> np.ndarray:
    """Pack the driver's constants: m_eq, r_w, Kp, Ki, 1/2 rho CdA, F_roll."""
    m_eq = vehicle.mass + 4.0 * vehicle.wheel_inertia / vehicle.wheel_radius**2
    cda = 0.5 * vehicle.air_density * vehicle.drag_coefficient * vehicle.frontal_area
    f_roll = vehicle.mass * G * vehicle.rolling_resistance
    return np.array([m_eq, vehicle.wheel_radius, driver.kp, driver.ki, cda, f_roll])


@njit(cache=True)
def driver_torque(
    dv: np.ndarray, u: float, v_now: float, v_ahead: float, lookahead_s: float,
    integ: float, dt: float, td_min: float, td_max: float, f_grade: float = 0.0,
) -> tuple[float, float]:
    """Return ``(Td [N m], new integrator state [m])`` for one control step ``dt``;
    ``f_grade`` [N] the slope force (> 0 uphill)."""
    m_eq, rw, kp, ki, cda, f_roll = dv[0], dv[1], dv[2], dv[3], dv[4], dv[5]
    e = v_now - u
    a_ff = (v_ahead - v_now) / lookahead_s if lookahead_s > 0.0 else 0.0
    moving = u > 0.05 or v_now > 0.0
    road = cda * u * abs(u) + (f_roll + f_grade if moving else 0.0)
    i_new = integ + e * dt
    td = rw * (m_eq * (a_ff + kp * e) + ki * m_eq * i_new + road)
    if td > td_max:
        td = td_max
        if e > 0.0:
            i_new = integ
    elif td < td_min:
        td = td_min
        if e < 0.0:
            i_new = integ
    if v_now <= 0.0 and v_ahead <= 0.0:
        if td > 0.0:
            td = 0.0
        if i_new > 0.0:
            i_new = 0.0
        if u < 0.05:
            td = 0.0
            i_new = 0.0
    return td, i_new


__all__ = ["DriverParams", "driver_torque", "driver_vector"]
