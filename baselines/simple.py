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


class _OneAxle(Baseline):
    """Td / 2 on each wheel of the driven axle; braking split evenly over all four wheels."""

    driven = np.zeros(4)

    def wheel_torques(self, o):
        td = float(o["driver_torque_demand"])
        if td < 0:
            return np.full(4, td / 4.0)
        return self.driven * (td / 2.0)


class FrontWheelDrive(_OneAxle):
    """Front-wheel drive (paper: FWD)."""

    name = "fwd"
    driven = np.array([1.0, 1.0, 0.0, 0.0])


class RearWheelDrive(_OneAxle):
    """Rear-wheel drive."""

    name = "rwd"
    driven = np.array([0.0, 0.0, 1.0, 1.0])
