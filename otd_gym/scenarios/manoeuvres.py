"""Steering manoeuvres and roads.

Every manoeuvre is a frozen dataclass with ``speed_kmh`` and ``profile(dt) -> (v_ref,
steer)``; optional members the envs use when present: ``path_spec()`` (a path for the
closed-loop steering driver), ``road`` (mu along the road, :class:`Road`), ``cones()``
(drawn by the renderer) and ``evaluate(traj)`` (the standard's metrics from the episode's
time series, reported as ``info["manoeuvre_metrics"]`` on the last step of the single env).

The manoeuvres (geometry and metrics in :mod:`otd_gym.scenarios.standards`):

* :class:`LaneChange`, the paper's single lane change (below);
* :class:`DoubleLaneChange`, ISO 3888-1 double lane change / ISO 3888-2 obstacle
  avoidance, steered by a pure-pursuit driver along the course's centre line;
* :class:`SineWithDwell`, FMVSS 126 / ISO 19365 (amplitude from the slowly increasing
  steer, :class:`SlowlyIncreasingSteer`);
* :class:`StepSteer`, ISO 7401; :class:`SteadyStateCircular`, ISO 4138 (constant steer,
  slowly increasing speed);
* :class:`StraightLine`, acceleration or braking in a straight line (split-mu, mu step).

Decisions common to all: the steer is the front-wheel angle (no steering-wheel ratio
except where a standard's hand-wheel figures are converted, ratio 16); the speed is held
by the env's driver (the standards' coasting runs are driven at constant speed instead).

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

from otd_gym.params import _check, surface_mu

STEERING_RATIO = 16.0  # [-] hand wheel to road wheel, to convert the standards' hand-wheel rates


@dataclass(frozen=True)
class Road:
    """Friction along the road: segment ``j`` starts at ``x[j]`` [m] (x[0] is where the
    table starts; before it the first segment applies) with ``left[j]`` under the left
    wheels (FL, RL) and ``right[j]`` under the right ones. Values are numbers in (0, 1.2]
    or surface names (``otd_gym.params.SURFACES``)."""

    x: tuple[float, ...] = (0.0,)
    left: tuple[float | str, ...] = (0.8,)
    right: tuple[float | str, ...] = (0.8,)

    def __post_init__(self) -> None:
        n = len(self.x)
        if n < 1 or len(self.left) != n or len(self.right) != n:
            raise ValueError(f"Road: x, left and right must have the same length >= 1; got "
                             f"{len(self.x)}, {len(self.left)}, {len(self.right)}")
        if any(b <= a for a, b in zip(self.x, self.x[1:])):
            raise ValueError(f"Road.x = {self.x!r}; allowed: strictly increasing positions [m]")
        for side in (self.left, self.right):
            for m in side:
                surface_mu(m)  # raises naming the value

    @classmethod
    def uniform(cls, mu: float | str) -> Road:
        return cls((0.0,), (mu,), (mu,))

    @classmethod
    def split(cls, left: float | str, right: float | str) -> Road:
        """Split-mu: one friction under the left wheels, another under the right."""
        return cls((0.0,), (left,), (right,))

    @classmethod
    def step(cls, x: float, before: float | str, after: float | str) -> Road:
        """A mu step across the whole road at ``x`` [m] (e.g. dry to wet or ice)."""
        return cls((0.0, float(x)), (before, after), (before, after))

    def table(self) -> np.ndarray:
        """(3, n): segment starts, left mu, right mu (the kernel's road table)."""
        return np.array([[float(v) for v in self.x], [surface_mu(m) for m in self.left],
                         [surface_mu(m) for m in self.right]])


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

    def evaluate(self, traj: dict[str, np.ndarray]) -> dict[str, float]:
        """Peak yaw rate and lateral offset of the manoeuvre (the env's metrics hold the rest)."""
        return {"peak_yaw_rate": float(np.max(np.abs(traj["yaw_rate"]))),
                "lateral_offset_m": float(traj["y"][-1] - traj["y"][0])}


def _constant(speed_kmh: float, duration: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n = int(math.floor(duration / dt + 1e-9))
    return np.full(n + 1, speed_kmh / 3.6), np.arange(n + 1) * dt


@dataclass(frozen=True)
class DoubleLaneChange:
    """ISO 3888-1 double lane change (``standard="iso3888-1"``) or ISO 3888-2 obstacle
    avoidance (``"iso3888-2"``) at constant speed, steered by a pure-pursuit driver along
    the course's centre line (:func:`otd_gym.envs.core.pursuit_steer`; preview ``max(4 m,
    preview_s u)``). The course starts ``run_in`` metres ahead of the car and the episode
    ends ``run_out`` metres after it. Cone hits are counted from the car's outline
    (``vehicle_length`` x ``vehicle_width``), which also sizes the lanes."""

    standard: str = "iso3888-1"
    speed_kmh: float = 80.0
    vehicle_width: float = 1.8  # [m] (Table 2 track 1.6 m plus the body)
    vehicle_length: float = 4.5  # [m]
    run_in: float = 30.0  # [m] straight before the first gate
    run_out: float = 30.0  # [m] after the last gate
    preview_s: float = 0.4  # [s] driver preview time
    road: Road | None = None
    name: str = "double_lane_change"

    def __post_init__(self) -> None:
        if self.standard not in ("iso3888-1", "iso3888-2"):
            raise ValueError(f"standard = {self.standard!r}; allowed: 'iso3888-1', 'iso3888-2'")
        _check(self, "speed_kmh", 5.0, 200.0)
        _check(self, "vehicle_width", 1.0, 3.0)
        _check(self, "vehicle_length", 2.0, 8.0)
        _check(self, "run_in", 0.0, 500.0)
        _check(self, "run_out", 0.0, 500.0)
        _check(self, "preview_s", 0.05, 3.0)

    def course(self):
        from otd_gym.scenarios import standards as SD

        make = SD.iso3888_1 if self.standard == "iso3888-1" else SD.iso3888_2
        return make(self.vehicle_width)

    @property
    def duration(self) -> float:
        return (self.run_in + self.course().length + self.run_out) / (self.speed_kmh / 3.6)

    def profile(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        v, _ = _constant(self.speed_kmh, self.duration, dt)
        return v, np.zeros_like(v)

    def path_spec(self) -> tuple[np.ndarray, float, float, float, float]:
        """Centre line ``y(x)`` in car coordinates (the car starts at x = 0), every 0.25 m."""
        dx = 0.25
        x = np.arange(-10.0, self.run_in + self.course().length + self.run_out + 60.0, dx)
        return self.course().centreline(x - self.run_in), float(x[0]), dx, self.preview_s, 4.0

    def cones(self) -> np.ndarray:
        c = self.course().cones().copy()
        c[:, 0] += self.run_in
        return c

    def evaluate(self, traj: dict[str, np.ndarray]) -> dict[str, float]:
        from otd_gym.scenarios import standards as SD

        course = self.course()
        hits = SD.cone_hits(course, traj["x"] - self.run_in, traj["y"], traj["psi"],
                            self.vehicle_length, self.vehicle_width)
        inside = (traj["x"] >= self.run_in) & (traj["x"] <= self.run_in + course.length)
        dev = traj["y"][inside] - course.centreline(traj["x"][inside] - self.run_in)
        missed = SD.missed_gates(course, traj["x"] - self.run_in, traj["y"])
        return {"cone_hits": int(hits), "missed_gates": int(missed), "passed": bool(hits == 0 and missed == 0),
                "centreline_rmse_m": float(np.sqrt(np.mean(dev ** 2))) if dev.size else float("nan"),
                "peak_yaw_rate": float(np.max(np.abs(traj["yaw_rate"]))),
                "peak_lateral_accel": float(np.max(np.abs(traj["ay"]))),
                "exit_speed_kmh": float(traj["u"][-1] * 3.6)}


@dataclass(frozen=True)
class SlowlyIncreasingSteer:
    """FMVSS 126 S7.6 slowly increasing steer: at 80 km/h the steer ramps at 13.5 deg/s at
    the hand wheel (``13.5 / STEERING_RATIO`` deg/s at the road wheel) after ``start``; its
    steer at 0.3 g (:func:`otd_gym.scenarios.standards.sis_steer_at_ay`) sizes the sine
    with dwell."""

    speed_kmh: float = 80.0
    rate: float = math.radians(13.5) / STEERING_RATIO  # [rad/s] road-wheel steer rate
    start: float = 1.0
    duration: float = 8.0
    road: Road | None = None
    name: str = "slowly_increasing_steer"

    def __post_init__(self) -> None:
        _check(self, "speed_kmh", 5.0, 200.0)
        _check(self, "rate", 1e-4, 1.0)
        _check(self, "duration", 1.0, 600.0)

    def profile(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        v, t = _constant(self.speed_kmh, self.duration, dt)
        return v, np.clip(self.rate * (t - self.start), 0.0, 0.6)

    def evaluate(self, traj: dict[str, np.ndarray]) -> dict[str, float]:
        from otd_gym.scenarios import standards as SD

        return {"steer_at_0_3g": float(SD.sis_steer_at_ay(traj["steer"], traj["ay"], partial=True))}


@dataclass(frozen=True)
class SineWithDwell:
    """FMVSS 126 S7.7 / ISO 19365 sine with dwell at 80 km/h: 0.7 Hz, a 500 ms dwell at the
    second peak, amplitude ``amplitude`` [rad] (the registered env sets it to
    ``amplitude_factor`` times the slowly-increasing-steer angle at 0.3 g, 6.5 by default,
    the standard's largest multiple below 270 deg). ``direction`` +1 steers left first."""

    amplitude: float = 0.15  # [rad]
    speed_kmh: float = 80.0
    start: float = 1.0
    freq_hz: float = 0.7
    dwell: float = 0.5
    after: float = 2.5  # [s] after the completion of steer (>= 1.75 s, the last check)
    direction: int = 1
    road: Road | None = None
    name: str = "sine_with_dwell"

    def __post_init__(self) -> None:
        _check(self, "amplitude", 1e-4, 0.6)
        _check(self, "speed_kmh", 5.0, 200.0)
        _check(self, "freq_hz", 0.05, 5.0)
        _check(self, "dwell", 0.0, 5.0)
        _check(self, "after", 1.8, 30.0)
        if self.direction not in (1, -1):
            raise ValueError(f"direction = {self.direction!r}; allowed: 1 (left first) or -1")

    @property
    def duration(self) -> float:
        return self.start + 1.0 / self.freq_hz + self.dwell + self.after

    def profile(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        from otd_gym.scenarios import standards as SD

        v, t = _constant(self.speed_kmh, self.duration, dt)
        d = SD.sine_with_dwell_steer(t, self.direction * self.amplitude, start=self.start,
                                     freq_hz=self.freq_hz, dwell=self.dwell)
        return v, d

    def evaluate(self, traj: dict[str, np.ndarray]) -> dict[str, float]:
        """FMVSS 126 metrics of the run (:func:`otd_gym.scenarios.standards.sine_with_dwell_metrics`,
        ``partial=True``): a run that ended before the standard's instants (the car lost
        control and the episode terminated, or it was truncated) has NaN for each quantity
        it does not reach (ratios at COS + 1 s / 1.75 s, lateral displacement at BOS + 1.07
        s, first yaw-rate peak), ``False`` for the criteria on them and ``complete`` False;
        BOS and COS then come from the commanded steer of the whole manoeuvre."""
        from dataclasses import asdict

        from otd_gym.scenarios import standards as SD

        t = traj["t"]
        command = None
        if t.size >= 2:
            dt = float(t[1] - t[0])
            _, steer = self.profile(dt)
            if t.size < steer.size:  # the run ended before the manoeuvre did
                command = (np.arange(steer.size) * dt, steer)
        res = SD.sine_with_dwell_metrics(t, traj["steer"], traj["yaw_rate"], traj["y"], steer_command=command,
                                         partial=True)
        return {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v)) for k, v in asdict(res).items()}


@dataclass(frozen=True)
class StepSteer:
    """ISO 7401 step steer at constant speed: the steer rises linearly to ``amplitude`` in
    ``rise_time`` (the standard asks for 0.2 s or less; 0.15 s here) after ``start``."""

    amplitude: float = 0.03  # [rad] (about 4 m/s^2 at 80 km/h on dry asphalt)
    speed_kmh: float = 80.0
    start: float = 1.0
    rise_time: float = 0.15
    duration: float = 5.0
    road: Road | None = None
    name: str = "step_steer"

    def __post_init__(self) -> None:
        _check(self, "amplitude", -0.6, 0.6)
        _check(self, "speed_kmh", 5.0, 200.0)
        _check(self, "rise_time", 0.0, 2.0)
        _check(self, "duration", self.start + self.rise_time + 1.5, 600.0)

    def profile(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        v, t = _constant(self.speed_kmh, self.duration, dt)
        ramp = np.clip((t - self.start) / max(self.rise_time, 1e-9), 0.0, 1.0)
        return v, self.amplitude * ramp

    def evaluate(self, traj: dict[str, np.ndarray]) -> dict[str, float]:
        from dataclasses import asdict

        from otd_gym.scenarios import standards as SD

        res = SD.step_steer_metrics(traj["t"], traj["steer"], traj["yaw_rate"], partial=True)
        return {k: float(v) for k, v in asdict(res).items()}


@dataclass(frozen=True)
class SteadyStateCircular:
    """ISO 4138 steady-state circular driving, constant-steer-angle method: the steer is
    held at ``steer`` while the reference speed rises slowly from ``speed_kmh`` to
    ``speed_end_kmh`` (quasi-steady); the understeer gradient is fitted on the samples up
    to 4 m/s^2 with the radius ``R = u / r`` of each sample."""

    steer: float = 0.04  # [rad]
    speed_kmh: float = 20.0
    speed_end_kmh: float = 70.0
    settle: float = 3.0  # [s] at the first speed before the ramp
    duration: float = 60.0
    road: Road | None = None
    name: str = "steady_state_circular"

    def __post_init__(self) -> None:
        _check(self, "steer", 0.005, 0.6)
        _check(self, "speed_kmh", 5.0, 200.0)
        _check(self, "speed_end_kmh", self.speed_kmh, 200.0)
        _check(self, "duration", self.settle + 5.0, 3600.0)

    def profile(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        _, t = _constant(self.speed_kmh, self.duration, dt)
        frac = np.clip((t - self.settle) / (self.duration - self.settle), 0.0, 1.0)
        v = (self.speed_kmh + frac * (self.speed_end_kmh - self.speed_kmh)) / 3.6
        return v, np.full_like(v, self.steer)

    def evaluate(self, traj: dict[str, np.ndarray]) -> dict[str, float]:
        from otd_gym.scenarios import standards as SD

        keep = (traj["t"] >= self.settle) & (np.abs(traj["yaw_rate"]) > 1e-3)
        radius = traj["u"][keep] / traj["yaw_rate"][keep]
        k = SD.understeer_gradient(traj["ay"][keep], traj["steer"][keep], float(traj["wheelbase"]),
                                  radius=radius, partial=True)
        return {"understeer_gradient": float(k), "max_lateral_accel": float(np.max(np.abs(traj["ay"])))}


@dataclass(frozen=True)
class StraightLine:
    """Straight-line acceleration (``accel > 0``) or braking (``accel < 0``): the reference
    speed ramps at ``accel`` [m/s^2] from ``speed_kmh`` to ``speed_end_kmh`` after
    ``start``, the steer is held straight (hands fixed). On a split-mu or a mu-step road
    (:class:`Road`) it reports the acceleration reached, the yaw and the drift."""

    speed_kmh: float = 20.0
    speed_end_kmh: float = 80.0
    accel: float = 3.0
    start: float = 0.5
    after: float = 1.0
    road: Road | None = None
    name: str = "straight_line"

    def __post_init__(self) -> None:
        _check(self, "speed_kmh", 1.0, 200.0)
        _check(self, "speed_end_kmh", 1.0, 200.0)
        _check(self, "accel", -12.0, 12.0)
        if self.accel == 0 or (self.speed_end_kmh > self.speed_kmh) != (self.accel > 0):
            raise ValueError(f"accel = {self.accel!r}: its sign must take speed_kmh = "
                             f"{self.speed_kmh} to speed_end_kmh = {self.speed_end_kmh}")

    @property
    def duration(self) -> float:
        return self.start + abs(self.speed_end_kmh - self.speed_kmh) / 3.6 / abs(self.accel) + self.after

    def profile(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        _, t = _constant(self.speed_kmh, self.duration, dt)
        v0, v1 = self.speed_kmh / 3.6, self.speed_end_kmh / 3.6
        v = np.clip(v0 + self.accel * np.maximum(t - self.start, 0.0), min(v0, v1), max(v0, v1))
        return v, np.zeros_like(v)

    def evaluate(self, traj: dict[str, np.ndarray]) -> dict[str, float]:
        t, u = traj["t"], traj["u"]
        on = t >= self.start
        dur = float(t[-1] - self.start)
        u0 = u[on][0] if on.any() else math.nan  # NaN: the run ended before the ramp's start
        return {"mean_accel": float((u[-1] - u0) / max(dur, 1e-9)),
                "speed_change_kmh": float((u[-1] - u0) * 3.6),
                "peak_yaw_rate": float(np.max(np.abs(traj["yaw_rate"]))),
                "lateral_drift_m": float(traj["y"][-1] - traj["y"][0]),
                "heading_change_deg": float(math.degrees(traj["psi"][-1] - traj["psi"][0]))}


MANOEUVRES = {
    "lane_change": LaneChange, "double_lane_change": DoubleLaneChange,
    "slowly_increasing_steer": SlowlyIncreasingSteer, "sine_with_dwell": SineWithDwell,
    "step_steer": StepSteer, "steady_state_circular": SteadyStateCircular,
    "straight_line": StraightLine,
}
