"""Fixed splits of the driver's torque demand: even (the paper's "without control"),
front-wheel drive and rear-wheel drive. None applies a yaw moment."""

from __future__ import annotations

import numpy as np

from baselines.base import Baseline


class Even(Baseline):
    """Td / 4 on every wheel (paper: ED, "without control")."""

    name = "even"

    def wheel_torques(self, o):
        return np.full(4, o["driver_torque_demand"] / 4.0)


class FrontWheelDrive(Baseline):
    """Td / 2 on each front wheel; braking split evenly over all four wheels."""

    name = "fwd"

    def wheel_torques(self, o):
        td = float(o["driver_torque_demand"])
        if td < 0:
            return np.full(4, td / 4.0)
        return np.array([td / 2, td / 2, 0.0, 0.0])


class RearWheelDrive(Baseline):
    """Td / 2 on each rear wheel; braking split evenly over all four wheels."""

    name = "rwd"

    def wheel_torques(self, o):
        td = float(o["driver_torque_demand"])
        if td < 0:
            return np.full(4, td / 4.0)
        return np.array([0.0, 0.0, td / 2, td / 2])
