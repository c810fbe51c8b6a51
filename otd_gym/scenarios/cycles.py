"""Drive cycles: NEDC from the UNECE R83 breakpoints, CSV cycles, windows, random cycles.

A :class:`DriveCycle` is a speed trace ``v(t)`` (km/h at time s, linear in between). The
env samples it on its control grid with :meth:`DriveCycle.profile`.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# UNECE R83 breakpoints (t [s], v [km/h]), spec §10
ECE15_BREAKPOINTS = (
    (0, 0), (11, 0), (15, 15), (23, 15), (25, 10), (28, 0), (49, 0), (54, 15), (56, 15),
    (61, 32), (85, 32), (93, 10), (96, 0), (117, 0), (122, 15), (124, 15), (133, 35),
    (135, 35), (143, 50), (155, 50), (163, 35), (176, 35), (178, 35), (185, 10), (188, 0),
    (195, 0),
)
EUDC_BREAKPOINTS = (
    (0, 0), (20, 0), (25, 15), (27, 15), (36, 35), (38, 35), (46, 50), (48, 50), (61, 70),
    (111, 70), (119, 50), (188, 50), (201, 70), (251, 70), (286, 100), (316, 100),
    (336, 120), (346, 120), (362, 80), (370, 50), (380, 0), (400, 0),
)


@dataclass(frozen=True, eq=False)
class DriveCycle:
    """A speed trace: ``time_s`` strictly increasing from 0, ``speed_kmh`` >= 0."""

    name: str
    time_s: np.ndarray = field(repr=False)
    speed_kmh: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        t, v = np.asarray(self.time_s, float), np.asarray(self.speed_kmh, float)
        if t.ndim != 1 or t.shape != v.shape or t.size < 2:
            raise ValueError(
                f"cycle {self.name!r}: time_s and speed_kmh must be 1-D of equal length >= 2, "
                f"got {t.shape} and {v.shape}"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ValueError(f"cycle {self.name!r}: non-finite time or speed")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise ValueError(f"cycle {self.name!r}: time_s must start at 0 and strictly increase")
        if np.any(v < 0) or np.any(v > 250):
            raise ValueError(f"cycle {self.name!r}: speed_kmh must lie in [0, 250]")
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "speed_kmh", v)

    @property
    def duration(self) -> float:
        """[s]"""
        return float(self.time_s[-1])

    @property
    def distance_km(self) -> float:
        """Distance of the trace [km] (exact for the piecewise-linear trace)."""
        return float(np.trapezoid(self.speed_kmh, self.time_s) / 3600.0)

    def speed_at(self, t: np.ndarray | float) -> np.ndarray:
        """Reference speed [m/s] at times t [s] (held at the ends)."""
        return np.interp(t, self.time_s, self.speed_kmh) / 3.6

    def window(self, start_s: float, length_s: float) -> DriveCycle:
        """The part [start, start + length] of the cycle, re-timed to start at 0."""
        if not (0.0 <= start_s and length_s > 0 and start_s + length_s <= self.duration + 1e-9):
            raise ValueError(
                f"window [{start_s}, {start_s + length_s}] s is outside cycle {self.name!r} "
                f"of {self.duration} s"
            )
        inner = (self.time_s > start_s) & (self.time_s < start_s + length_s)
        t = np.concatenate([[start_s], self.time_s[inner], [start_s + length_s]])
        return DriveCycle(f"{self.name}[{start_s:g}+{length_s:g}]", t - start_s,
                          np.interp(t, self.time_s, self.speed_kmh))

    def profile(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference speed [m/s] and steer [rad] on the grid ``k dt``, k = 0..n."""
        n = int(math.floor(self.duration / dt + 1e-9))
        t = np.arange(n + 1) * dt
        return self.speed_at(t), np.zeros(n + 1)

    # -- constructors ---------------------------------------------------------------------
    @classmethod
    def from_breakpoints(cls, name: str, points: tuple[tuple[float, float], ...]) -> DriveCycle:
        t, v = zip(*points)
        return cls(name, np.array(t, float), np.array(v, float))

    @classmethod
    def from_csv(cls, path: str | Path) -> DriveCycle:
        """Load ``time_s,speed_kmh``; a malformed file raises ValueError with the line."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"cycle file {str(path)!r} does not exist")
        t: list[float] = []
        v: list[float] = []
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            head = next(reader, None)
            if head is None or [h.strip() for h in head] != ["time_s", "speed_kmh"]:
                raise ValueError(f"{path}: line 1: header {head!r}; expected 'time_s,speed_kmh'")
            for lineno, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != 2:
                    raise ValueError(f"{path}: line {lineno}: {len(row)} fields; expected 2")
                try:
                    ti, vi = float(row[0]), float(row[1])
                except ValueError:
                    raise ValueError(f"{path}: line {lineno}: non-numeric value in {row!r}") from None
                if not (math.isfinite(ti) and math.isfinite(vi)):
                    raise ValueError(f"{path}: line {lineno}: non-finite value in {row!r}")
                if vi < 0 or vi > 250:
                    raise ValueError(f"{path}: line {lineno}: speed_kmh = {vi}; allowed: 0 to 250")
                if t and ti <= t[-1]:
                    raise ValueError(
                        f"{path}: line {lineno}: time_s = {ti} does not increase (previous {t[-1]})"
                    )
                if not t and ti != 0.0:
                    raise ValueError(f"{path}: line {lineno}: first time_s = {ti}; must be 0")
                t.append(ti)
                v.append(vi)
        if len(t) < 2:
            raise ValueError(f"{path}: needs at least two samples, found {len(t)}")
        return cls(path.stem, np.array(t), np.array(v))


def _concat(name: str, parts: list[DriveCycle]) -> DriveCycle:
    ts: list[np.ndarray] = []
    vs: list[np.ndarray] = []
    offset = 0.0
    for i, c in enumerate(parts):
        sl = slice(1, None) if i else slice(None)
        ts.append(c.time_s[sl] + offset)
        vs.append(c.speed_kmh[sl])
        offset += c.duration
    return DriveCycle(name, np.concatenate(ts), np.concatenate(vs))


def ece15() -> DriveCycle:
    """One ECE-15 urban block (195 s)."""
    return DriveCycle.from_breakpoints("ece15", ECE15_BREAKPOINTS)


def eudc() -> DriveCycle:
    """The extra-urban driving cycle (400 s, 120 km/h top)."""
    return DriveCycle.from_breakpoints("nedc_extra_urban", EUDC_BREAKPOINTS)


def nedc_urban() -> DriveCycle:
    """The urban part of NEDC: 4 x ECE-15 (780 s)."""
    return _concat("nedc_urban", [ece15()] * 4)


def nedc() -> DriveCycle:
    """NEDC (R83): 4 x ECE-15 + EUDC, 1180 s, ~11.0 km."""
    return _concat("nedc", [ece15()] * 4 + [eudc()])


def random_cycle(rng: np.random.Generator, duration_s: float = 600.0) -> DriveCycle:
    """A synthetic cycle: stops, accelerations of 0.3-1.5 m/s^2 to speeds of 10-130 km/h,
    cruises of 5-60 s and decelerations of 0.3-1.5 m/s^2, ending at rest."""
    t, v = [0.0], [0.0]
    t.append(float(rng.uniform(2, 10)))
    v.append(0.0)
    while t[-1] < duration_s:
        target = 0.0 if (v[-1] > 0 and rng.random() < 0.3) else float(rng.uniform(10, 130))
        acc = float(rng.uniform(0.3, 1.5)) * 3.6  # km/h per s
        t.append(t[-1] + max(abs(target - v[-1]) / acc, 1.0))
        v.append(target)
        t.append(t[-1] + float(rng.uniform(5, 60) if target > 0 else rng.uniform(2, 20)))
        v.append(target)
    if v[-1] > 0:
        t.append(t[-1] + v[-1] / (1.0 * 3.6))
        v.append(0.0)
    t.append(t[-1] + 2.0)
    v.append(0.0)
    c = DriveCycle("random", np.array(t), np.array(v))
    return c.window(0.0, min(duration_s, c.duration))


BUILTIN_CYCLES = {
    "nedc": nedc,
    "nedc_urban": nedc_urban,
    "nedc_extra_urban": eudc,
    "ece15": ece15,
}

#: Folders whose ``<name>.csv`` files are cycles by name (see :func:`register_cycle_dir`).
CYCLE_DIRS: list[Path] = []
CYCLE_DIR_ENV = "OTD_GYM_CYCLE_DIR"  # an os.pathsep-separated list of such folders


def register_cycle_dir(path: str | Path) -> list[str]:
    """Make every ``<name>.csv`` (``time_s,speed_kmh``) in ``path`` loadable by its name,
    e.g. ``register_cycle_dir("../shared/data/cycles")`` then ``cycle="udds"``. The files
    are read where they are (nothing is copied). Returns the names found."""
    folder = Path(path)
    if not folder.is_dir():
        raise ValueError(f"cycle folder {str(folder)!r} does not exist")
    if folder not in CYCLE_DIRS:
        CYCLE_DIRS.append(folder)
    return sorted(p.stem for p in folder.glob("*.csv"))


def _cycle_dirs() -> list[Path]:
    extra = [Path(p) for p in os.environ.get(CYCLE_DIR_ENV, "").split(os.pathsep) if p]
    return CYCLE_DIRS + [d for d in extra if d.is_dir()]


def available_cycles() -> list[str]:
    """Built-in names and the names in the registered folders."""
    names = set(BUILTIN_CYCLES)
    for d in _cycle_dirs():
        names.update(p.stem for p in d.glob("*.csv"))
    return sorted(names)


def load_cycle(spec: str | Path | DriveCycle) -> DriveCycle:
    """A built-in name (``nedc``, ``nedc_urban``, ``nedc_extra_urban``, ``ece15``), the name
    of a CSV in a registered folder (:func:`register_cycle_dir`, or the ``OTD_GYM_CYCLE_DIR``
    environment variable), a CSV path or a :class:`DriveCycle`."""
    if isinstance(spec, DriveCycle):
        return spec
    s = str(spec)
    if s in BUILTIN_CYCLES:
        return BUILTIN_CYCLES[s]()
    for d in _cycle_dirs():
        if (d / f"{s}.csv").is_file():
            return DriveCycle.from_csv(d / f"{s}.csv")
    if s.endswith(".csv") or Path(s).exists():
        return DriveCycle.from_csv(s)
    raise ValueError(
        f"cycle = {spec!r} is neither a known name {available_cycles() + ['random']} "
        f"nor an existing CSV path; to load the CSVs of a folder by name, call "
        f"otd_gym.scenarios.cycles.register_cycle_dir(FOLDER) or set {CYCLE_DIR_ENV}=FOLDER "
        f"(e.g. the folder of wltc_3b.csv, udds.csv, ...)"
    )
