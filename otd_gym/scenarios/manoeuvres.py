"""Steering manoeuvres at constant reference speed.

Single lane change (paper §5, Fig. 11): one period of a sinusoidal front-wheel steer,
``delta(t) = A sin(2 pi (t - t0) / T)`` for ``t0 <= t <= t0 + T``, 0 otherwise, at a
constant reference speed, in a 5 s episode. With ``A = 0.1 rad`` at 40 km/h the paper's
yaw-rate peaks are about +-0.45 rad/s and the lateral offset about 4 m. The linear
reference model gives a lateral offset ``Y ~ u G A T^2 / (2 pi)`` (G: yaw-rate gain), so
the period ``T = 2.3 s`` (after ``t0 = 0.5 s``) puts the reference path's offset at about
4 m at 40 km/h; ``tests/scenarios`` checks it on the reference model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from otd_gym.params import _check


@dataclass(frozen=True)
class LaneChange:
    speed_kmh: float = 40.0  # [km/h] constant reference speed
    amplitude: float = 0.1  # [rad] front-wheel steer amplitude (paper Fig. 11)
    period: float = 2.3  # [s] one full sine period [decision: 4.1 m reference offset at 40 km/h]
    start: float = 0.5  # [s] straight running before the steer
    duration: float = 5.0  # [s] episode length (paper Fig. 11)
    name: str = "lane_change"

    def __post_init__(self) -> None:
        _check(self, "speed_kmh", 5.0, 200.0)
        _check(self, "amplitude", -0.6, 0.6)
        _check(self, "period", 0.2, 60.0)
        _check(self, "start", 0.0, 60.0)
        _check(self, "duration", 0.1, 3600.0)

    def steer_at(self, t: np.ndarray | float) -> np.ndarray:
        """Front-wheel steer angle [rad] at times t [s]."""
        t = np.asarray(t, float)
        tau = t - self.start
        on = (tau >= 0.0) & (tau <= self.period)
        return np.where(on, self.amplitude * np.sin(2 * math.pi * tau / self.period), 0.0)

    def profile(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference speed [m/s] and steer [rad] on the grid ``k dt``, k = 0..n."""
        n = int(math.floor(self.duration / dt + 1e-9))
        t = np.arange(n + 1) * dt
        return np.full(n + 1, self.speed_kmh / 3.6), self.steer_at(t)
