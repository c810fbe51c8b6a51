"""Tasks: what a new episode drives. Each ``sample(rng, dt)`` gives the episode's
``(v_ref, steer, path, road)`` for :meth:`otd_gym.envs.core.EnvCore.load_profile`.

* :class:`CycleTask`: a drive cycle (whole, a random window of it, or a new random cycle);
* :class:`ManoeuvreTask`: a steering manoeuvre of :mod:`otd_gym.scenarios.manoeuvres`
  (fixed, or at a speed drawn at each reset).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from otd_gym.envs.validation import check_range, check_road
from otd_gym.scenarios.cycles import DriveCycle, load_cycle, random_cycle
from otd_gym.scenarios.manoeuvres import Road


class CycleTask:
    """Drive-cycle scenario: a whole cycle, a random window of it, or a random cycle."""

    manoeuvre = None
    speed_trace = True  # metrics rate the speed driven against the trace (SAE J2951)

    def __init__(self, cycle: str | Path | DriveCycle, window_s: float | None,
                 road: Road | None = None) -> None:
        self.road = check_road(road)
        self.random = isinstance(cycle, str) and cycle == "random"
        self.cycle = None if self.random else load_cycle(cycle)
        if window_s is not None:
            if not (isinstance(window_s, (int, float)) and math.isfinite(window_s) and window_s > 0):
                raise ValueError(f"window_s = {window_s!r}; allowed: None or a number > 0")
            if self.cycle is not None and window_s > self.cycle.duration:
                raise ValueError(
                    f"window_s = {window_s!r} exceeds the duration of cycle "
                    f"{self.cycle.name!r} ({self.cycle.duration} s)"
                )
        self.window_s = window_s

    def sample(self, rng: np.random.Generator, dt: float) -> tuple:
        """``(v_ref, steer, path, road)`` of a new episode (see ``EnvCore.load_profile``)."""
        if self.random:
            c = random_cycle(rng, self.window_s or 600.0)
        else:
            assert self.cycle is not None
            c = self.cycle
            if self.window_s is not None:
                start = float(rng.uniform(0.0, c.duration - self.window_s))
                c = c.window(start, self.window_s)
        return (*c.profile(dt), None, None if self.road is None else self.road.table())


class ManoeuvreTask:
    """A steering manoeuvre: the same profile every episode, or at a speed drawn uniformly
    from ``speed_range_kmh`` at each reset."""

    speed_trace = False  # a manoeuvre's speed is a set point, not a trace to rate

    def __init__(self, manoeuvre: Any, speed_range_kmh: tuple[float, float] | None = None,
                 road: Road | None = None) -> None:
        if not callable(getattr(manoeuvre, "profile", None)):
            raise ValueError(f"manoeuvre = {manoeuvre!r}; allowed: a scenario object with "
                             "profile(dt) (otd_gym.scenarios.manoeuvres)")
        self.manoeuvre = manoeuvre
        self.speed_range_kmh = check_range(speed_range_kmh, "speed_range_kmh", 5.0, 200.0)
        self.road = check_road(road if road is not None else getattr(manoeuvre, "road", None))

    def sample(self, rng: np.random.Generator, dt: float) -> tuple:
        """``(v_ref, steer, path, road)`` of a new episode (see ``EnvCore.load_profile``)."""
        man = self.manoeuvre
        if self.speed_range_kmh is not None:
            lo, hi = self.speed_range_kmh
            man = replace(man, speed_kmh=float(rng.uniform(lo, hi)))
        v, steer = man.profile(dt)
        path = man.path_spec() if hasattr(man, "path_spec") else None
        return v, steer, path, None if self.road is None else self.road.table()
