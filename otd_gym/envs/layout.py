"""Array layouts shared by the compiled core, the Gymnasium adapters and the renderer.

A leaf module (it imports only the plant's and the metrics' layouts): what the core writes
and every reader indexes is defined here once.

* state columns ``C_*`` appended after the plant state (``otd_gym.physics.vehicle``);
* the control-parameter vector ``CP_*`` (step, preview, reward weights and scales);
* the observation table :data:`OBS_FIELDS` and the positions ``O_*`` the core writes;
* the info vector ``I_*`` (SI quantities of the step);
* the per-car scenario meta vector ``SM_*`` (path-following driver, road table);
* the reward-term names :data:`REWARD_TERMS`.

The compiled kernels freeze these integers at compilation, and numba's on-disk cache is
keyed on the source file of each kernel only: after editing this file, delete the
``__pycache__`` folders of ``otd_gym/envs`` (or touch ``core.py``) so the kernels compile again.
"""

from __future__ import annotations

import numpy as np

from otd_gym import metrics as M
from otd_gym.params import G
from otd_gym.physics import vehicle as V

WHEELS = ("fl", "fr", "rl", "rr")

# ---- env columns appended to the plant state ------------------------------------------
C_DRV_I = V.N_STATE  # driver integrator [m]
C_TD = C_DRV_I + 1  # driver wheel-torque demand [N m]
C_MYAW = C_DRV_I + 2  # yaw-moment demand [N m]
C_RREF = C_DRV_I + 3  # desired yaw rate [rad/s]
C_BREF = C_DRV_I + 4  # desired sideslip [rad]
C_XD, C_YD, C_PSID = C_DRV_I + 5, C_DRV_I + 6, C_DRV_I + 7  # desired path [m, m, rad]
C_ELAT = C_DRV_I + 8  # lateral error to the desired path [m]
C_STATION = C_DRV_I + 9  # distance along the road of the car's nearest road point [m] (routes)
C_ACC = C_DRV_I + 10  # metrics accumulators (metrics.N_ACC)
N_COLS = C_ACC + M.N_ACC

# ---- control-parameter vector -----------------------------------------------------------
(CP_DT,  # control step [s]
 CP_LOOK,  # driver look-ahead [steps]
 CP_PV1, CP_PV2, CP_PV3,  # speed-reference previews 0.5 s, 1 s, 2 s [steps]
 CP_PS1, CP_PS2,  # steer previews 0.25 s, 0.5 s [steps]
 CP_W_E, CP_W_V, CP_W_R, CP_W_B, CP_W_T,  # reward weights: energy, speed, yaw, sideslip, termination
 CP_BETA_LIM,  # |sideslip| [rad] beyond which control is lost
 CP_P_REF, CP_V_SCALE, CP_R_SCALE, CP_B_SCALE,  # reward scales [W, m/s, rad/s, rad]
 CP_TPEAK,  # peak motor torque of the envelope [N m]
 CP_OBS_CLIP,  # observation bound
 CP_LOOK_S,  # driver look-ahead [s]
 CP_W_TR, CP_W_PG,  # reward weights: trace (tolerance band), progress
 CP_PVT1, CP_PVT2, CP_PVT3,  # look-ahead of the trace 5 s, 10 s, 20 s [steps]
 ) = range(25)
N_CP = 25


# ---- observation table --------------------------------------------------------------------
def _wheels(name: str, scale: float | str, unit: str, text: str) -> list[tuple[str, float | str, str, str]]:
    return [(f"{name}_{w}", scale, unit, f"{text}, {w.upper()}") for w in WHEELS]


OBS_CLIP = 10.0
#: (name, scale, unit, description); "tpeak" / "td" / "fz" scales are resolved per env
#: (:func:`obs_scales`). Every entry is the SI quantity over its scale, clipped to +-OBS_CLIP.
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
N_OBS = len(OBS_FIELDS)

#: horizon of the look-ahead option (``preview=True``): the trace and the road ahead, as a
#: navigation system's electronic horizon gives them; appended after :data:`OBS_FIELDS`.
PREVIEW_TIMES_S = (5.0, 10.0, 20.0)
PREVIEW_DISTANCES_M = (25.0, 50.0, 100.0, 200.0)
PREVIEW_FIELDS: list[tuple[str, float | str, str, str]] = [
    *[(f"speed_ref_{t:g}s", 30.0, "m/s", f"reference speed {t:g} s ahead") for t in PREVIEW_TIMES_S],
    *[(f"band_lo_{t:g}s", 30.0, "m/s", f"lower limit of the trace's tolerance band {t:g} s ahead")
      for t in PREVIEW_TIMES_S],
    *[(f"band_hi_{t:g}s", 30.0, "m/s", f"upper limit of the trace's tolerance band {t:g} s ahead")
      for t in PREVIEW_TIMES_S],
    *[(f"curvature_{d:g}m", 0.05, "1/m", f"road curvature {d:g} m ahead (> 0 left; 0 off a road or path)")
      for d in PREVIEW_DISTANCES_M],
    *[(f"mu_{d:g}m", 1.0, "-", f"road friction {d:g} m ahead (mean of the two sides)") for d in PREVIEW_DISTANCES_M],
    *[(f"grade_{d:g}m", 10.0, "%", f"road grade {d:g} m ahead (> 0 uphill)") for d in PREVIEW_DISTANCES_M],
]
N_PREVIEW = len(PREVIEW_FIELDS)
OBS_FIELDS_PREVIEW = OBS_FIELDS + PREVIEW_FIELDS  # the observation with preview=True
N_OBS_PREVIEW = len(OBS_FIELDS_PREVIEW)


def obs_fields(preview: bool = False) -> list[tuple[str, float | str, str, str]]:
    """The observation table of an env made with ``preview``."""
    return OBS_FIELDS_PREVIEW if preview else OBS_FIELDS


def obs_index(name: str) -> int:
    """Position of an observation field (the look-ahead fields follow the base ones)."""
    for j, (n, _, _, _) in enumerate(OBS_FIELDS_PREVIEW):
        if n == name:
            return j
    raise KeyError(f"no observation field {name!r}")


def _wheel_block(name: str) -> int:
    """Position of the FL entry of a per-wheel field; FR, RL, RR follow it."""
    j = obs_index(f"{name}_fl")
    if [obs_index(f"{name}_{w}") for w in WHEELS] != list(range(j, j + 4)):
        raise ValueError(f"observation fields {name}_fl.._rr must be consecutive, FL, FR, RL, RR")
    return j


def obs_scales(tpeak: float, gear_ratio: float, mass: float, preview: bool = False) -> np.ndarray:
    """Numeric scale of every observation entry for one configuration: ``tpeak`` the motors'
    peak torque [N m], ``gear_ratio`` the wheel-hub reduction, ``mass`` the nominal mass [kg]
    (the load scale is the static wheel load m g / 4); ``preview``: with the look-ahead."""
    named = {"tpeak": tpeak, "td": 4.0 * tpeak * gear_ratio, "fz": mass * G / 4.0}
    return np.array([named[s] if isinstance(s, str) else s for _, s, _, _ in obs_fields(preview)])


# positions the core writes (a name missing from the table fails at import)
O_SPEED = obs_index("speed")
O_SPEED_REF = obs_index("speed_ref")
O_SPEED_REF_0_5S = obs_index("speed_ref_0.5s")
O_SPEED_REF_1S = obs_index("speed_ref_1s")
O_SPEED_REF_2S = obs_index("speed_ref_2s")
O_STEER = obs_index("steer")
O_STEER_0_25S = obs_index("steer_0.25s")
O_STEER_0_5S = obs_index("steer_0.5s")
O_YAW_RATE = obs_index("yaw_rate")
O_YAW_RATE_REF = obs_index("yaw_rate_ref")
O_SIDESLIP = obs_index("sideslip")
O_SIDESLIP_REF = obs_index("sideslip_ref")
O_ACCEL_X = obs_index("accel_x")
O_ACCEL_Y = obs_index("accel_y")
O_WHEEL_SPEED = _wheel_block("wheel_speed")
O_SLIP_RATIO = _wheel_block("slip_ratio")
O_SLIP_ANGLE = _wheel_block("slip_angle")
O_LOAD = _wheel_block("load")
O_MU = _wheel_block("mu")
O_TD = obs_index("driver_torque_demand")
O_MYAW = obs_index("yaw_moment_demand")
O_TMAX = _wheel_block("motor_torque_max")
O_TGEN = _wheel_block("motor_regen_max")
O_PATH_ERROR = obs_index("path_error")
O_HEADING_ERROR = obs_index("heading_error")
O_REGEN = obs_index("regen")
O_TIME_LEFT = obs_index("time_left")
O_PV_SPEED = obs_index("speed_ref_5s")  # then 10 s, 20 s
O_PV_BAND_LO = obs_index("band_lo_5s")
O_PV_BAND_HI = obs_index("band_hi_5s")
O_PV_CURV = obs_index("curvature_25m")  # then 50, 100, 200 m
O_PV_MU = obs_index("mu_25m")
O_PV_GRADE = obs_index("grade_25m")

# ---- info vector layout (SI) ----------------------------------------------------------------
(I_T,  # time [s]
 I_U, I_UREF,  # speed, reference speed [m/s]
 I_R, I_RREF,  # yaw rate, desired yaw rate [rad/s]
 I_B, I_BREF,  # sideslip, desired sideslip [rad]
 I_AX, I_AY,  # accelerations [m/s^2]
 I_X, I_Y, I_XD, I_YD,  # position and desired position [m]
 I_TD, I_MYAW,  # driver torque demand, yaw-moment demand [N m]
 I_PB, I_EB,  # battery power [W] and net energy since reset [J]
 I_DELTA,  # steer [rad]
 I_ELAT,  # lateral error to the desired path [m]
 ) = range(19)
# per-wheel blocks FL, FR, RL, RR: mean motor torque, motoring and generating limits [N m],
# wheel speed [rad/s], vertical load [N]
I_TQ, I_TMAX, I_TGEN, I_OMEGA, I_FZ = 19, 23, 27, 31, 35
I_PSI = 39  # yaw angle [rad]
I_STATION = 40  # distance along the road [m] (routes; the distance driven elsewhere)
I_GRADE = 41  # road grade under the car [%] (> 0 uphill)
I_EPOT = 42  # potential-energy change since reset m g dz [J]
N_INFO = 43

# ---- scenario meta vector per car (closed-loop steering path, road friction along x) -----
(SM_PATH_ON, SM_PATH_X0, SM_PATH_DX, SM_PATH_N, SM_ROAD_N, SM_PREVIEW_S, SM_PREVIEW_MIN,
 SM_PATH_MODE,  # 0: the path is y(x) on a uniform x grid; 1: a road table (RT_*) along distance
 SM_ROAD_MU,  # road table: 1 when the wheels' mu comes from the table's RT_MU column
 ) = range(9)
N_SM = 9

# ---- road table (SM_PATH_MODE 1): per grid point j (distance j SM_PATH_DX), RT_N values
# at path[j RT_N + RT_*]: centre line x, y [m], heading [rad], curvature [1/m] (> 0 left),
# mu [-], sine of the grade (> 0 uphill)
RT_X, RT_Y, RT_PSI, RT_KAPPA, RT_MU, RT_SIN_GRADE = range(6)
RT_N = 6

# ---- reward terms -------------------------------------------------------------------------
REWARD_TERMS = ("energy", "speed", "yaw", "sideslip", "termination", "trace", "progress")
