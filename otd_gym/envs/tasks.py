"""Tasks: what a new episode drives. Each ``sample(rng, dt)`` gives the episode's
``(v_ref, steer, path, road)`` for :meth:`otd_gym.envs.core.EnvCore.load_profile`.

* :class:`CycleTask`: a drive cycle (whole, a random window of it, or a new random cycle);
* :class:`ManoeuvreTask`: a steering manoeuvre of :mod:`otd_gym.scenarios.manoeuvres`
  (fixed, or at a speed drawn at each reset);
* :class:`RouteTask`: a road of :mod:`otd_gym.scenarios.routes` (built-in, a CSV, or a new
  random one each episode) driven along a speed trace (the road's own, or a cycle).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from otd_gym.envs import layout as L
from otd_gym.envs.core import RoadPath
from otd_gym.envs.validation import check_range, check_road
from otd_gym.scenarios.cycles import DriveCycle, load_cycle, random_cycle
from otd_gym.scenarios.manoeuvres import Road
from otd_gym.scenarios.routes import Route, load_route, random_route, speed_trace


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


class RouteTask:
    """A road driven along a speed trace: the pure-pursuit driver steers along the centre
    line, and each wheel's mu and the grade come from the car's station along it.

    ``route``: a built-in name, ``"random"`` (a new road from the episode's generator at
    each reset) or a CSV path / :class:`~otd_gym.scenarios.routes.Route`; ``cycle``: None
    (the trace is built from the road, :func:`~otd_gym.scenarios.routes.speed_trace`
    with ``trace_kwargs``) or a drive cycle (name, CSV, DriveCycle) driven along the road;
    ``mu_from_road``: False when the env's ``mu`` overrides the road's friction. Beyond
    its last row the road runs on straight (same mu and grade) as far as the trace goes."""

    manoeuvre = None
    speed_trace = True
    DS = 0.5  # [m] road-table grid
    RUN_OUT = 100.0  # [m] of straight road kept beyond the distance the trace covers (at least)

    def __init__(self, route: str | Path | Route, cycle: str | Path | DriveCycle | None = None,
                 mu_from_road: bool = True, preview_s: float = 0.5, preview_min: float = 3.0,
                 trace_kwargs: dict[str, float] | None = None) -> None:
        self.random = isinstance(route, str) and route == "random"
        self.route = None if self.random else load_route(route)
        self.cycle = None if cycle is None else load_cycle(cycle)
        self.mu_from_road = bool(mu_from_road)
        self.preview_s, self.preview_min = float(preview_s), float(preview_min)
        self.trace_kwargs = dict(trace_kwargs or {})
        self._fixed: dict[float, tuple] = {}
        if self.route is not None:  # a bad road or trace is an error now, not at reset
            self._trace(self.route)

    def _trace(self, route: Route) -> DriveCycle:
        return self.cycle if self.cycle is not None else speed_trace(route, **self.trace_kwargs)

    def road_path(self, route: Route, length_m: float) -> RoadPath:
        """The core's road table of ``route`` on the :attr:`DS` grid, run on straight to
        ``length_m`` [m] when the road is shorter."""
        g = route.geometry(self.DS)
        s_end = float(g["s"][-1])
        extra = max(0.0, length_m - s_end)
        n_ext = int(math.ceil(extra / self.DS))
        ext = s_end + self.DS * np.arange(1, n_ext + 1)
        psi_end = float(g["psi"][-1])
        cols = {
            L.RT_X: np.concatenate([g["x"], g["x"][-1] + math.cos(psi_end) * (ext - s_end)]),
            L.RT_Y: np.concatenate([g["y"], g["y"][-1] + math.sin(psi_end) * (ext - s_end)]),
            L.RT_PSI: np.concatenate([g["psi"], np.full(n_ext, psi_end)]),
            L.RT_KAPPA: np.concatenate([g["curvature"], np.zeros(n_ext)]),
            L.RT_MU: np.concatenate([g["mu"], np.full(n_ext, g["mu"][-1])]),
            L.RT_SIN_GRADE: np.sin(np.arctan(np.concatenate([g["grade_pct"], np.full(n_ext, g["grade_pct"][-1])])
                                             / 100.0)),
        }
        table = np.empty((g["s"].size + n_ext, L.RT_N))
        for j, col in cols.items():
            table[:, j] = col
        return RoadPath(table, self.DS, self.preview_s, self.preview_min, self.mu_from_road)

    def build(self, route: Route, dt: float) -> tuple:
        trace = self._trace(route)
        v_ref, steer = trace.profile(dt)
        dist = float(np.sum(v_ref) * dt)
        # a car that drives ahead of its trace still finds road: a run-out of 100 m or 20 %
        run_out = max(self.RUN_OUT, 0.2 * dist)
        return v_ref, steer, self.road_path(route, max(dist, route.length_m) + run_out), None

    def sample(self, rng: np.random.Generator, dt: float) -> tuple:
        """``(v_ref, steer, path, road)`` of a new episode (see ``EnvCore.load_profile``):
        ``path`` is the road (:class:`~otd_gym.envs.core.RoadPath`)."""
        if self.random:
            return self.build(random_route(rng), dt)
        assert self.route is not None
        if dt not in self._fixed:
            self._fixed[dt] = self.build(self.route, dt)
        return self._fixed[dt]


class MixtureTask:
    """A task drawn per episode from weighted sub-tasks (training one controller for every
    situation). ``entries``: ``(name, weight, task, mu_range)``; a sub-task without a road of
    its own drives on one mu drawn from its ``mu_range`` (None: the env's mu)."""

    manoeuvre = None
    speed_trace = True

    def __init__(self, entries: list[tuple[str, float, Any, tuple[float, float] | None]]) -> None:
        if not entries:
            raise ValueError("a task mixture needs at least one task with a weight > 0")
        self.names = [e[0] for e in entries]
        w = np.array([float(e[1]) for e in entries])
        self.p = w / w.sum()
        self.tasks = [e[2] for e in entries]
        self.mu_ranges = [e[3] for e in entries]
        self.last = ""  # the name of the task drawn last

    def sample(self, rng: np.random.Generator, dt: float) -> tuple:
        j = int(rng.choice(len(self.tasks), p=self.p))
        self.last = self.names[j]
        v_ref, steer, path, road = self.tasks[j].sample(rng, dt)
        lo_hi = self.mu_ranges[j]
        if road is None and lo_hi is not None and not isinstance(path, RoadPath):
            mu = float(rng.uniform(*lo_hi))
            road = np.array([[0.0], [mu], [mu]])
        return v_ref, steer, path, road
