"""otd_gym: learned vs optimal torque distribution on a four-in-wheel-motor EV.

Importing the package registers the environments (idempotent)::

    otd_gym/EVCycle-v0        drive-cycle energy task
    otd_gym/EVLaneChange-v0   lane-change yaw-tracking task
    otd_gym/EVDoubleLaneChange-v0  ISO 3888-1/-2 double lane change, closed-loop steering
    otd_gym/EVSineWithDwell-v0     FMVSS 126 / ISO 19365 sine with dwell
    otd_gym/EVRoute-v0        a road (curves, friction, hills) along a speed trace
    otd_gym/EVMixture-v0      a task drawn per episode (cycles, roads, lane changes): training
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

_ENVS = {
    "otd_gym/EVCycle-v0": ("make_cycle", "make_cycle_vec"),
    "otd_gym/EVLaneChange-v0": ("make_lane_change", "make_lane_change_vec"),
    "otd_gym/EVDoubleLaneChange-v0": ("make_double_lane_change", "make_double_lane_change_vec"),
    "otd_gym/EVSineWithDwell-v0": ("make_sine_with_dwell", "make_sine_with_dwell_vec"),
    "otd_gym/EVRoute-v0": ("make_route", "make_route_vec"),
    "otd_gym/EVMixture-v0": ("make_mixture", "make_mixture_vec"),
}


def register_envs() -> None:
    """Register the ids with Gymnasium; a second call changes nothing."""
    for env_id, (single, vector) in _ENVS.items():
        if env_id in registry:
            continue
        register(
            id=env_id,
            entry_point=f"otd_gym.envs.registration:{single}",
            vector_entry_point=f"otd_gym.envs.registration:{vector}",
            disable_env_checker=False,
        )


register_envs()

__all__ = ["__version__", "register_envs"]
