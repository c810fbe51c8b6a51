"""Observation and action spaces, and the documented observation table.

Every observation entry is an SI quantity divided by its scale and clipped to
``[-OBS_CLIP, OBS_CLIP]`` (the clip is the documented bound of the Box). The order is
fixed by the compiled core (:func:`otd_gym.envs.core.post_step`); :func:`decode` turns an
observation back into SI values (this is how the baselines read the car's sensors).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

OBS_CLIP = 10.0
WHEELS = ("fl", "fr", "rl", "rr")


def _wheels(name: str, scale: float | str, unit: str, text: str) -> list[tuple[str, float | str, str, str]]:
    return [(f"{name}_{w}", scale, unit, f"{text}, {w.upper()}") for w in WHEELS]


#: (name, scale, unit, description); "tpeak" / "td" / "fz" scales are resolved per env.
OBS_FIELDS: list[tuple[str, float | str, str, str]] = [
    ("speed", 30.0, "m/s", "longitudinal speed u"),
    ("speed_ref", 30.0, "m/s", "reference speed now"),
    ("speed_ref_0.5s", 30.0, "m/s", "reference speed 0.5 s ahead"),
    ("speed_ref_1s", 30.0, "m/s", "reference speed 1 s ahead"),
    ("speed_ref_2s", 30.0, "m/s", "reference speed 2 s ahead"),
    ("steer", 0.1, "rad", "front-wheel steer angle delta"),
    ("steer_0.25s", 0.1, "rad", "steer 0.25 s ahead"),
    ("steer_0.5s", 0.1, "rad", "steer 0.5 s ahead"),
    ("yaw_rate", 0.5, "rad/s", "yaw rate r"),
    ("yaw_rate_ref", 0.5, "rad/s", "desired yaw rate (2-DOF reference, saturated by mu g/u)"),
    ("sideslip", 0.05, "rad", "sideslip angle beta = atan(v/u)"),
    ("sideslip_ref", 0.05, "rad", "desired sideslip (2-DOF reference)"),
    ("accel_x", 5.0, "m/s^2", "longitudinal acceleration a_x"),
    ("accel_y", 5.0, "m/s^2", "lateral acceleration a_y"),
    *_wheels("wheel_speed", 30.0, "m/s", "wheel circumferential speed omega r_w"),
    *_wheels("slip_ratio", 0.1, "-", "longitudinal slip ratio kappa"),
    *_wheels("slip_angle", 0.1, "rad", "tyre slip angle alpha"),
    *_wheels("load", "fz", "N", "vertical load F_z (scale m g / 4)"),
    *_wheels("mu", 1.0, "-", "road friction coefficient under the wheel"),
    ("driver_torque_demand", "td", "N m", "driver's total wheel-torque demand Td (scale 4 T_peak beta_g)"),
    ("yaw_moment_demand", 2000.0, "N m", "yaw-moment demand of the upper-layer controller"),
    *_wheels("motor_torque_max", "tpeak", "N m", "motoring torque limit at the wheel's speed"),
    *_wheels("motor_regen_max", "tpeak", "N m", "generating (braking) torque limit"),
    ("path_error", 1.0, "m", "lateral distance to the desired path"),
    ("heading_error", 0.1, "rad", "heading minus desired heading"),
    ("regen", 1.0, "-", "1 when braking regenerates, 0 when it is friction braking"),
    ("time_left", 60.0, "s", "time to the end of the scenario"),
]


def scales(tpeak: float, gear_ratio: float, mass: float) -> np.ndarray:
    """Numeric scale of every observation entry for one env configuration."""
    named = {"tpeak": tpeak, "td": 4.0 * tpeak * gear_ratio, "fz": mass * 9.81 / 4.0}
    return np.array([named[s] if isinstance(s, str) else s for _, s, _, _ in OBS_FIELDS])


def observation_space(shape: tuple[int, ...] = (len(OBS_FIELDS),)) -> spaces.Box:
    return spaces.Box(-OBS_CLIP, OBS_CLIP, shape=shape, dtype=np.float32)


def action_space(shape: tuple[int, ...] = (4,)) -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=shape, dtype=np.float32)


def decode(obs: np.ndarray, obs_scales: np.ndarray) -> dict[str, np.ndarray]:
    """Observation(s) (..., n_obs) back to SI quantities, keyed by field name."""
    x = np.asarray(obs, dtype=float) * obs_scales
    return {name: x[..., j] for j, (name, _, _, _) in enumerate(OBS_FIELDS)}


def index(name: str) -> int:
    """Position of an observation field."""
    for j, (n, _, _, _) in enumerate(OBS_FIELDS):
        if n == name:
            return j
    raise KeyError(f"no observation field {name!r}")


def markdown_table() -> str:
    """The observation table as Markdown (README)."""
    lines = ["| # | name | unit | scale | description |", "|---|---|---|---|---|"]
    for j, (n, s, u, d) in enumerate(OBS_FIELDS):
        lines.append(f"| {j} | `{n}` | {u} | {s} | {d} |")
    return "\n".join(lines)
