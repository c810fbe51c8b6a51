"""Routes: a road (curvature, friction, grade and speed limit along the distance driven)
and the speed trace a driver keeps on it.

A :class:`Route` holds its rows as arrays over ``distance_m`` (strictly increasing from
0), linear in distance between rows:

* ``curvature_1pm`` [1/m], positive to the left; ``|kappa| <= 1/5 m`` (a 5 m radius is
  tighter than any public road's);
* ``mu`` [-] in (0, 1.2] (optional; default 0.8);
* ``grade_pct`` [%], rise over run, within +-30 % (optional; default 0);
* ``speed_limit_kmh`` [km/h] (optional); a row with 0 is a stop (a stop sign, a red
  light): the trace comes to rest there for ``stop_s`` seconds.

Geometry (:meth:`Route.geometry`): heading ``psi(s) = int kappa ds``, ``x = int cos psi
ds``, ``y = int sin psi ds`` (trapezoidal on a uniform grid), elevation ``z = int
sin(theta) ds`` with ``tan(theta) = grade / 100``.

The trace (:func:`speed_trace`), as route-based energy estimators build one: the speed
limit, the curvature limit ``v^2 |kappa| <= ay_comfort`` (default 2.0 m/s^2), stops, and
forward / backward passes over distance that bound acceleration and deceleration
(``v^2(s + ds) <= v^2(s) + 2 a ds``); then mapped to time (``dt = 2 ds / (v_i + v_{i+1})``)
and resampled on a uniform time grid as a :class:`~otd_gym.scenarios.cycles.DriveCycle`.

Built-in roads, generated in code (:data:`BUILTIN_ROUTES`): ``urban`` (stops, 90 degree
turns of 12-25 m radius at intersections, 50 km/h), ``rural`` (curves of 80-400 m radius,
70-100 km/h, a wet stretch, hills up to 6 %), ``motorway`` (large radii, 120-130 km/h,
lane changes). :func:`random_route` draws from the same families with seeded variety.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from otd_gym.scenarios.cycles import DriveCycle

MAX_CURVATURE = 0.2  # [1/m] a 5 m radius
MAX_GRADE_PCT = 30.0
MU_RANGE = (0.0, 1.2)
REQUIRED_COLUMNS = ("distance_m", "curvature_1pm")
OPTIONAL_COLUMNS = ("mu", "grade_pct", "speed_limit_kmh")


@dataclass(frozen=True, eq=False)
class Route:
    """A road along the distance driven (see the module docstring for units and ranges)."""

    name: str
    distance_m: np.ndarray = field(repr=False)
    curvature_1pm: np.ndarray = field(repr=False)
    mu: np.ndarray | None = field(default=None, repr=False)
    grade_pct: np.ndarray | None = field(default=None, repr=False)
    speed_limit_kmh: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        s = np.asarray(self.distance_m, float)
        if s.ndim != 1 or s.size < 2:
            raise ValueError(f"route {self.name!r}: distance_m must be 1-D with >= 2 rows, got shape {s.shape}")
        cols = {"distance_m": s}
        for name in ("curvature_1pm", *OPTIONAL_COLUMNS):
            v = getattr(self, name)
            if v is None:
                continue
            arr = np.asarray(v, float)
            if arr.shape != s.shape:
                raise ValueError(f"route {self.name!r}: {name} has shape {arr.shape}; allowed: {s.shape} "
                                 "(one value per distance_m row)")
            cols[name] = arr
        for name, arr in cols.items():
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise ValueError(f"route {self.name!r}: row {bad[0]}: {name} = {arr[bad[0]]}; allowed: a finite number")
        _check_rows(self.name, cols, lambda i: f"row {i}")
        for name, arr in cols.items():
            object.__setattr__(self, name, arr)

    @property
    def length_m(self) -> float:
        return float(self.distance_m[-1] - self.distance_m[0])

    def at(self, name: str, s: np.ndarray | float, default: float = 0.0) -> np.ndarray:
        """Column ``name`` at distances ``s`` [m] (linear between rows, held beyond)."""
        col = getattr(self, name)
        if col is None:
            return np.full(np.shape(s), float(default))
        return np.interp(s, self.distance_m, col)

    def geometry(self, ds: float = 0.5) -> dict[str, np.ndarray]:
        """The road on a uniform grid of ``ds`` [m]: ``s, x, y, psi, z, curvature, mu,
        grade_pct`` (x, y, z [m], psi [rad])."""
        if not (ds > 0 and math.isfinite(ds)):
            raise ValueError(f"ds = {ds!r}; allowed: a positive number of metres")
        n = int(math.ceil(self.length_m / ds)) + 1
        s = self.distance_m[0] + np.minimum(np.arange(n) * ds, self.length_m)
        kappa = self.at("curvature_1pm", s)
        psi = _cumtrapz(kappa, s)
        x = _cumtrapz(np.cos(psi), s)
        y = _cumtrapz(np.sin(psi), s)
        grade = self.at("grade_pct", s)
        z = _cumtrapz(np.sin(np.arctan(grade / 100.0)), s)
        return {"s": s, "x": x, "y": y, "psi": psi, "z": z, "curvature": kappa,
                "mu": self.at("mu", s, 0.8), "grade_pct": grade}

    @classmethod
    def from_csv(cls, path: str | Path) -> Route:
        """Load ``distance_m,curvature_1pm[,mu][,grade_pct][,speed_limit_kmh]`` (any column
        order); a malformed file raises ValueError naming the file, the line, the column,
        the value and what is allowed."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"route file {str(path)!r} does not exist")
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            head = [h.strip() for h in next(reader, [])]
            twice = sorted({c for c in head if head.count(c) > 1})
            if twice:
                raise ValueError(f"{path}: line 1: column{'s' if len(twice) > 1 else ''} {', '.join(twice)} "
                                 "given more than once; allowed: each column once")
            missing = [c for c in REQUIRED_COLUMNS if c not in head]
            if missing:
                raise ValueError(f"{path}: line 1: missing column{'s' if len(missing) > 1 else ''} "
                                 f"{', '.join(missing)}; required: {', '.join(REQUIRED_COLUMNS)}; optional: "
                                 f"{', '.join(OPTIONAL_COLUMNS)}")
            unknown = [c for c in head if c not in REQUIRED_COLUMNS + OPTIONAL_COLUMNS]
            if unknown:
                raise ValueError(f"{path}: line 1: unknown column(s) {', '.join(unknown)}; allowed: "
                                 f"{', '.join(REQUIRED_COLUMNS + OPTIONAL_COLUMNS)}")
            rows: list[list[float]] = []
            lines: list[int] = []
            for lineno, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != len(head):
                    raise ValueError(f"{path}: line {lineno}: {len(row)} fields; "
                                     f"expected {len(head)} ({','.join(head)})")
                vals = []
                for name, cell in zip(head, row):
                    try:
                        v = float(cell)
                    except ValueError:
                        raise ValueError(f"{path}: line {lineno}: {name} = {cell.strip()!r}; "
                                         "allowed: a number") from None
                    if not math.isfinite(v):
                        raise ValueError(f"{path}: line {lineno}: {name} = {cell.strip()}; allowed: a finite number")
                    vals.append(v)
                rows.append(vals)
                lines.append(lineno)
        if len(rows) < 2:
            raise ValueError(f"{path}: needs at least two rows, found {len(rows)}")
        data = np.array(rows)
        cols = {name: data[:, j] for j, name in enumerate(head)}
        _check_rows(str(path), cols, lambda i: f"line {lines[i]}")
        return cls(path.stem, **cols)


def _check_rows(where: str, cols: dict[str, np.ndarray], row: Callable[[int], str]) -> None:
    s = cols["distance_m"]
    if s[0] != 0.0:
        raise ValueError(f"{where}: {row(0)}: distance_m = {s[0]}; the first row must be at 0")
    step = np.flatnonzero(np.diff(s) <= 0)
    if step.size:
        i = int(step[0]) + 1
        raise ValueError(f"{where}: {row(i)}: distance_m = {s[i]} does not increase (previous {s[i - 1]})")
    checks = {
        "curvature_1pm": (lambda v: np.abs(v) <= MAX_CURVATURE, f"|curvature_1pm| <= {MAX_CURVATURE} (a 5 m radius)"),
        "mu": (lambda v: (v > MU_RANGE[0]) & (v <= MU_RANGE[1]), "mu in (0, 1.2]"),
        "grade_pct": (lambda v: np.abs(v) <= MAX_GRADE_PCT, f"grade_pct within +-{MAX_GRADE_PCT:g} %"),
        "speed_limit_kmh": (lambda v: (v >= 0) & (v <= 250), "speed_limit_kmh in [0, 250]"),
    }
    for name, (ok, allowed) in checks.items():
        if name in cols:
            bad = np.flatnonzero(~ok(cols[name]))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"{where}: {row(i)}: {name} = {cols[name][i]}; allowed: {allowed}")


def _cumtrapz(f: np.ndarray, s: np.ndarray) -> np.ndarray:
    out = np.zeros_like(s)
    out[1:] = np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(s))
    return out


def speed_trace(route: Route, ay_comfort: float = 2.0, accel: float = 1.0, decel: float = 1.5,
                stop_s: float = 5.0, start_s: float = 2.0, ds: float = 0.5, dt: float = 0.1) -> DriveCycle:
    """The speed trace a driver keeps on ``route`` (see the module docstring).

    ``ay_comfort``, ``accel``, ``decel`` [m/s^2] > 0; ``stop_s`` [s] at rest at each stop
    (a ``speed_limit_kmh = 0`` row) and ``start_s`` at rest before setting off; ``ds``
    [m] the distance grid; ``dt`` [s] the time grid of the result. A route without
    ``speed_limit_kmh`` raises ValueError (there is nothing to build the trace from)."""
    for name, value in (("ay_comfort", ay_comfort), ("accel", accel), ("decel", decel), ("ds", ds), ("dt", dt)):
        if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
            raise ValueError(f"{name} = {value!r}; allowed: a positive number")
    for name, value in (("stop_s", stop_s), ("start_s", start_s)):
        if not (isinstance(value, (int, float)) and value >= 0 and math.isfinite(value)):
            raise ValueError(f"{name} = {value!r}; allowed: a number >= 0 [s]")
    if route.speed_limit_kmh is None:
        raise ValueError(f"route {route.name!r} has no speed_limit_kmh column and no cycle was given; "
                         "allowed: a route with speed_limit_kmh, or pass cycle= (a name or CSV) as its trace")
    lim_rows = route.speed_limit_kmh
    stops_at = route.distance_m[(lim_rows == 0) & (route.distance_m > 0)]
    keep = lim_rows > 0
    if not np.any(keep):
        raise ValueError(f"route {route.name!r}: every speed_limit_kmh row is 0; allowed: some row > 0")
    geo = route.geometry(ds)
    s = geo["s"]
    v_lim = np.interp(s, route.distance_m[keep], lim_rows[keep]) / 3.6
    kappa = np.abs(geo["curvature"])
    v_max = np.minimum(v_lim, np.sqrt(ay_comfort / np.maximum(kappa, 1e-9)))
    v_max[0] = 0.0
    v_max[-1] = 0.0
    stop_idx = np.unique(np.clip(np.searchsorted(s, stops_at), 0, s.size - 1))
    v_max[stop_idx] = 0.0
    v2 = v_max**2
    h = np.diff(s)
    for i in range(1, s.size):  # forward: acceleration
        v2[i] = min(v2[i], v2[i - 1] + 2.0 * accel * h[i - 1])
    for i in range(s.size - 2, -1, -1):  # backward: deceleration
        v2[i] = min(v2[i], v2[i + 1] + 2.0 * decel * h[i])
    v = np.sqrt(v2)
    dts = np.where(v[1:] + v[:-1] > 0, 2.0 * h / np.maximum(v[1:] + v[:-1], 1e-12), 0.0)
    t = np.concatenate([[0.0], np.cumsum(dts)])
    # dwell at rest: at the start and at every stop
    dwell = np.zeros_like(t)
    dwell[stop_idx[(stop_idx > 0) & (stop_idx < s.size - 1)]] = stop_s
    t = t + start_s + np.cumsum(dwell)
    times = [0.0]
    speeds = [0.0]
    for i in range(s.size):
        if dwell[i] > 0:
            times.append(t[i] - dwell[i])
            speeds.append(0.0)
        if t[i] > times[-1]:
            times.append(t[i])
            speeds.append(v[i])
    tt, vv = np.array(times), np.array(speeds)
    grid = np.arange(0.0, (math.ceil(tt[-1] / dt) + 1) * dt + 1e-9, dt)  # ends at rest
    return DriveCycle(f"route_{route.name}", grid, np.interp(grid, tt, vv) * 3.6)


# -- built-in roads ---------------------------------------------------------------------------
class _Builder:
    """Rows of a road built segment by segment: straights, and arcs entered and left
    over clothoids (curvature linear in distance, as the rows are). Friction, grade and
    limit change in steps (a row 1 cm after the segment's start)."""

    STEP = 0.01  # [m]

    def __init__(self) -> None:
        self.s: list[float] = [0.0]
        self.kappa: list[float] = [0.0]
        self.mu: list[float] = []
        self.grade: list[float] = []
        self.limit: list[float] = []

    def _row(self, ds: float, kappa: float) -> None:
        self.s.append(self.s[-1] + ds)
        self.kappa.append(kappa)
        self.mu.append(self.mu[-1])
        self.grade.append(self.grade[-1])
        self.limit.append(self.limit[-1])

    def _begin(self, limit: float, mu: float, grade: float) -> None:
        if not self.limit:  # the first row takes the first segment's values
            self.mu, self.grade, self.limit = [mu], [grade], [limit]
            return
        if (limit, mu, grade) != (self.limit[-1], self.mu[-1], self.grade[-1]):
            self._row(self.STEP, self.kappa[-1])
            self.mu[-1], self.grade[-1], self.limit[-1] = mu, grade, limit

    def straight(self, length: float, limit: float, mu: float = 0.8, grade: float = 0.0) -> None:
        self._begin(limit, mu, grade)
        self._row(length, 0.0)

    def arc(self, radius: float, angle_deg: float, limit: float, mu: float = 0.8, grade: float = 0.0,
            transition: float = 0.0) -> None:
        """An arc of ``radius`` [m] (> 0: to the left) turning ``angle_deg`` in all,
        entered and left over ``transition`` [m] clothoids (each turns k T / 2, so the
        constant-radius part is ``angle / k - T`` long)."""
        self._begin(limit, mu, grade)
        k = 1.0 / radius
        t = max(float(transition), self.STEP)
        arc_len = abs(math.radians(angle_deg) / k) - t
        if arc_len <= 0:
            raise ValueError(f"arc radius {radius} m, angle {angle_deg} deg: transition {transition} m too long")
        self._row(t, k)
        self._row(arc_len, k)
        self._row(t, 0.0)

    def stop(self) -> None:
        """A stop line here (a row with speed limit 0), the limit unchanged after it."""
        limit = self.limit[-1]
        self._row(1.0, 0.0)
        self.limit[-1] = 0.0
        self._row(1.0, 0.0)
        self.limit[-1] = limit

    def build(self, name: str) -> Route:
        return Route(name, np.array(self.s), np.array(self.kappa), np.array(self.mu), np.array(self.grade),
                     np.array(self.limit))


def _urban(rng: np.random.Generator | None = None) -> Route:
    """Blocks of 120-250 m, 90 degree turns of 12-25 m radius at intersections, stops,
    50 km/h."""
    b = _Builder()
    r = rng if rng is not None else np.random.default_rng(1)
    for j in range(6):
        b.straight(float(r.uniform(120, 250)), 50.0)
        if j % 2 == 1:
            b.stop()
        side = 1.0 if r.random() < 0.5 else -1.0
        b.arc(side * float(r.uniform(12, 25)), 90.0, 50.0)
    b.straight(150.0, 50.0)
    return b.build("urban")


def _rural(rng: np.random.Generator | None = None) -> Route:
    """Curves of 80-400 m radius, 70-100 km/h, a wet stretch (mu 0.5), hills up to 6 %."""
    b = _Builder()
    r = rng if rng is not None else np.random.default_rng(2)
    limit = 100.0
    for j in range(7):
        grade = float(r.uniform(-6, 6)) if j in (2, 3, 5) else 0.0
        mu = 0.5 if j == 4 else 0.8
        limit = float(r.choice([70.0, 80.0, 100.0]))
        b.straight(float(r.uniform(200, 500)), limit, mu=mu, grade=grade)
        radius = float(r.uniform(80, 400)) * (1.0 if r.random() < 0.5 else -1.0)
        angle = float(r.uniform(20, 70))
        # 30 m clothoids, or half the curve where it is shorter than that (a tight, short bend)
        length = abs(radius) * math.radians(angle)
        b.arc(radius, angle, limit, mu=mu, grade=grade, transition=30.0 if length > 31.0 else 0.5 * length)
    b.straight(300.0, limit)
    return b.build("rural")


def _motorway(rng: np.random.Generator | None = None) -> Route:
    """Large radii (1000-3000 m), 120-130 km/h and lane changes (3.5 m over ~100 m: an
    S of two opposite arcs)."""
    b = _Builder()
    r = rng if rng is not None else np.random.default_rng(3)
    limit = 120.0
    for _ in range(4):
        limit = float(r.choice([120.0, 130.0]))
        b.straight(float(r.uniform(600, 1200)), limit)
        # a lane change: offset 3.5 m over 2 L = 100 m with two arcs of radius R:
        # offset = 2 R (1 - cos(L / R)) ~ L^2 / R, so R = L^2 / 3.5
        half = 50.0
        radius = half * half / 3.5
        side = 1.0 if r.random() < 0.5 else -1.0
        b.arc(side * radius, math.degrees(half / radius), limit)
        b.arc(-side * radius, math.degrees(half / radius), limit)
        b.straight(float(r.uniform(400, 800)), limit)
        b.arc(float(r.uniform(1000, 3000)) * (1.0 if r.random() < 0.5 else -1.0), float(r.uniform(5, 15)), limit,
              transition=80.0)
    b.straight(500.0, limit)
    return b.build("motorway")


BUILTIN_ROUTES: dict[str, Callable[[], Route]] = {"urban": _urban, "rural": _rural, "motorway": _motorway}
_FAMILIES = (_urban, _rural, _motorway)


def random_route(rng: np.random.Generator) -> Route:
    """A road drawn from the built-in families (uniformly), with seeded variety: the
    family's lengths, radii, turn directions, limits, wet stretches and grades drawn
    from ``rng``. Never one of the built-in roads (those use their own fixed seeds)."""
    family = _FAMILIES[int(rng.integers(len(_FAMILIES)))]
    route = family(rng)
    return Route(f"random_{route.name}", route.distance_m, route.curvature_1pm, route.mu, route.grade_pct,
                 route.speed_limit_kmh)


def load_route(spec: str | Path | Route) -> Route:
    """A built-in name (:data:`BUILTIN_ROUTES`), a CSV path or a :class:`Route`."""
    if isinstance(spec, Route):
        return spec
    key = str(spec)
    if key in BUILTIN_ROUTES:
        return BUILTIN_ROUTES[key]()
    if key.endswith(".csv") or Path(key).exists():
        return Route.from_csv(key)
    raise ValueError(f"route = {spec!r}; allowed: {sorted(BUILTIN_ROUTES)}, 'random', or the path of a CSV "
                     f"with columns {','.join(REQUIRED_COLUMNS)}[,{','.join(OPTIONAL_COLUMNS)}]")


__all__ = ["BUILTIN_ROUTES", "Route", "load_route", "random_route", "speed_trace"]
