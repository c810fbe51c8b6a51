"""Geometry and metrics of standard vehicle-dynamics tests (pure numpy, no env dependency).

Standards: ISO 3888-1:2018 (double lane change, :func:`iso3888_1`); ISO 3888-2:2011 (obstacle
avoidance, :func:`iso3888_2`); FMVSS No. 126 (49 CFR 571.126) sine with dwell, S5.2 yaw-rate
ratios, S5.3 lateral responsiveness, S7.6 slowly increasing steer, S7.7/S7.9 manoeuvre and BOS/COS
(the same manoeuvre as ISO 19365:2016); ISO 7401:2011 step steer; ISO 4138:2021 steady-state
circular driving (understeer gradient).

Axes are ISO 8855: x forward along the course, y to the left, steer and yaw rate positive to the
left. SI units; steer in rad (the sine-with-dwell and step-steer metrics take any one unit).

Decisions where the standards leave freedom (or where this module simplifies):
 1. Courses start at x = 0, the lane of section 1 centred on y = 0, and change lane to the left
    (+y) first. Sections 1, 5 (and 6) share their right-hand cone line y = -w1/2.
 2. ISO 3888-1 lateral offset 3.5 m: from the right-hand cone line of section 1 to the
    right-hand cone line of section 3 (section 3 centred at -w1/2 + 3.5 + w3/2).
 3. ISO 3888-2 lateral offset: the right-hand cone line of section 3 lies 1 m left of the
    left-hand cone line of section 1 (offset between the right-hand lines = w1 + 1 m).
 4. Transition sections have no lane (width 0, y_centre the mean of the neighbours); the
    centreline blends the neighbouring lane centres there by a half-cosine. It is a target path
    for a driver model, not one the standards prescribe.
 5. Cones: both lane edges at each gated section's start and end, plus evenly spaced cones at
    most CONE_SPACING = 3 m apart; the lane width is the clear width between the cones, so a
    cone's centre lies CONE_RADIUS outside its lane edge; coincident cones of abutting sections (ISO 3888-1 sections
    5/6) are merged. The standards' cone tables differ in detail.
 6. A cone is a disc of radius CONE_RADIUS = 0.15 m, hit when it overlaps the vehicle rectangle
    at some sample, counted once. Samples must be dense enough that the vehicle moves less than
    a cone diameter between them. A run past the cones (not through the lanes) hits none:
    :func:`missed_gates` (the vehicle centre leaving a gated lane) catches it.
 7. Sine with dwell: amplitude > 0 steers left first (FMVSS runs both directions: pass +A and
    -A). BOS/COS are the first/last instants with |steer| >= 5 % of max |steer|, interpolated
    between samples (FMVSS: BOS at 5 deg handwheel, COS at the zero crossing, so COS here is
    asin(0.05)/(2 pi f), 11 ms at 0.7 Hz, early).
 8. Reference yaw rate, as FMVSS 126 S5.2.1: "the first peak value of yaw rate recorded after the
    steering wheel angle changes sign", i.e. the first local peak in the dwell direction. The
    ratios r(COS + 1 s)/peak, r(COS + 1.75 s)/peak are signed: a car still yawing in the dwell
    direction gives a large ratio. Signals are taken as filtered (FMVSS: 6 Hz yaw rate).
 9. Lateral displacement: of the c.g. along y (initial path along x), 1.07 s after BOS. With
    amplitude_steer_for_lateral_check (the SIS amplitude A) the check applies only when
    max |steer| >= 5 A (S5.3) and passes otherwise; with None it always applies.
10. SIS amplitude: linear regression of |steer| on |ay| (both turn directions pooled).
11. Step steer: final steer and steady yaw rate are the means over the last 1 s of data.
12. ISO 4138: linear range |ay| <= 4 m/s^2; steer is the road-wheel angle (steering-wheel angle
    over the overall steering ratio); radius signed like ay (positive to the left).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from otd_gym.params import G

CONE_RADIUS = 0.15  # [m] decision 6
CONE_SPACING = 3.0  # [m] decision 5, largest gap between cones of one lane edge
BOS_COS_FRACTION = 0.05  # decision 7
LINEAR_AY_LIMIT = 4.0  # [m/s^2] decision 12


def _positive(name: str, value: float, unit: str, *, zero_ok: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
        raise ValueError(f"{name} = {value!r}; allowed: {'>=' if zero_ok else '>'} 0 {unit}".rstrip())
    return v


def _signals(t: np.ndarray, min_size: int = 3, **signals: np.ndarray) -> tuple[np.ndarray, ...]:
    """``t`` and the named signals as float arrays; t 1-D strictly increasing, signals alike."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < min_size or not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0):
        raise ValueError(f"t has shape {t.shape}; allowed: 1-D, >= {min_size} finite strictly increasing samples")
    out = [t]
    for name, s in signals.items():
        a = np.asarray(s, dtype=float)
        if a.shape != t.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"{name} has shape {a.shape}; allowed: finite values of the shape of t {t.shape}")
        out.append(a)
    return tuple(out)


def _path(**arrays: np.ndarray) -> list[np.ndarray]:
    """Vehicle path arrays: 1-D, finite, all of one shape."""
    out = [np.atleast_1d(np.asarray(v, dtype=float)) for v in arrays.values()]
    if any(a.ndim != 1 or a.shape != out[0].shape or not np.all(np.isfinite(a)) for a in out):
        shapes = ", ".join(f"{k} {a.shape}" for k, a in zip(arrays, out))
        raise ValueError(f"shapes {shapes}; allowed: finite 1-D arrays of one shape")
    return out


def _first_reach(t: np.ndarray, z: np.ndarray, level: float, start: int = 0) -> float:
    """First time (index >= start) where z reaches level, interpolated; nan if never."""
    idx = np.flatnonzero(z[start:] >= level)
    if idx.size == 0:
        return math.nan
    i = start + int(idx[0])
    if i == 0 or z[i - 1] >= level:
        return float(t[i])
    return float(t[i - 1] + (level - z[i - 1]) / (z[i] - z[i - 1]) * (t[i] - t[i - 1]))


def _last_reach(t: np.ndarray, z: np.ndarray, level: float) -> float:
    """Last time where z is >= level, interpolated to where it drops below."""
    j = int(np.flatnonzero(z >= level)[-1])
    if j == t.size - 1:
        return float(t[j])
    return float(t[j] + (z[j] - level) / (z[j] - z[j + 1]) * (t[j + 1] - t[j]))


def _at(t: np.ndarray, z: np.ndarray, tq: float, what: str) -> float:
    if not t[0] <= tq <= t[-1]:
        raise ValueError(f"t spans [{t[0]:g}, {t[-1]:g}] s; allowed: it must cover {what} = {tq:g} s")
    return float(np.interp(tq, t, z))


# --- ISO 3888 cone courses ---------------------------------------------------------------------


@dataclass(frozen=True)
class Section:
    x0: float  # [m] start along the course
    length: float  # [m]
    y_centre: float  # [m] lane centre (transition: mean of the neighbours)
    width: float  # [m] lane width between the cone lines (transition: 0)
    gated: bool  # False for the free transition sections

    @property
    def x1(self) -> float:
        return self.x0 + self.length


@dataclass(frozen=True)
class ConeCourse:
    name: str
    sections: tuple[Section, ...]

    @property
    def length(self) -> float:
        return self.sections[-1].x1 - self.sections[0].x0

    def _ends(self, k: int) -> tuple[float, float]:
        s = self.sections[k]
        if s.gated:
            return s.y_centre, s.y_centre
        before = [p.y_centre for p in self.sections[:k] if p.gated]
        after = [p.y_centre for p in self.sections[k + 1 :] if p.gated]
        y0 = before[-1] if before else after[0]
        return y0, after[0] if after else y0

    def centreline(self, x: np.ndarray) -> np.ndarray:
        """Lane centre in gated sections, half-cosine blend in transitions, end values held."""
        x = np.asarray(x, dtype=float)
        y = np.full(x.shape, self._ends(0)[0])
        for k, s in enumerate(self.sections):
            y0, y1 = self._ends(k)
            u = np.clip((x - s.x0) / s.length, 0.0, 1.0)
            y = np.where(x >= s.x0, y0 + (y1 - y0) * 0.5 * (1.0 - np.cos(np.pi * u)), y)
        return y

    def cones(self) -> np.ndarray:
        """Cone centres (n, 2) = (x, y) just outside both edges of every gated lane (decision 5)."""
        pts = []
        for s in self.sections:
            if s.gated:
                xs = np.linspace(s.x0, s.x1, max(1, math.ceil(s.length / CONE_SPACING - 1e-9)) + 1)
                for side in (-0.5, 0.5):
                    yc = s.y_centre + side * s.width + math.copysign(CONE_RADIUS, side)
                    pts.append(np.column_stack([xs, np.full(xs.shape, yc)]))
        return np.unique(np.round(np.concatenate(pts), 9), axis=0)


def _course(name: str, spec: list[tuple[float, float | None, float | None]]) -> ConeCourse:
    """Sections from (length, width, y_centre); width None marks a transition."""
    sections, x0 = [], 0.0
    for k, (length, width, yc) in enumerate(spec):
        if width is None:
            width, yc = 0.0, 0.5 * (spec[k - 1][2] + spec[k + 1][2])
        sections.append(Section(x0, length, yc, width, width > 0))
        x0 += length
    return ConeCourse(name, tuple(sections))


def iso3888_1(vehicle_width: float) -> ConeCourse:
    """ISO 3888-1:2018 double lane change for a vehicle of width ``vehicle_width`` [m]."""
    b = _positive("vehicle_width", vehicle_width, "m")
    w1, w3, w5 = 1.1 * b + 0.25, 1.2 * b + 0.25, 1.3 * b + 0.25
    right = -w1 / 2  # common right-hand line of sections 1, 5, 6 (decision 1)
    y3, y5 = right + 3.5 + w3 / 2, right + w5 / 2  # decision 2
    return _course("ISO 3888-1", [(15.0, w1, 0.0), (30.0, None, None), (25.0, w3, y3), (25.0, None, None),
                                  (15.0, w5, y5), (15.0, w5, y5)])


def iso3888_2(vehicle_width: float) -> ConeCourse:
    """ISO 3888-2:2011 obstacle avoidance for a vehicle of width ``vehicle_width`` [m]."""
    b = _positive("vehicle_width", vehicle_width, "m")
    w1, w3, w5 = 1.1 * b + 0.25, b + 1.0, max(1.3 * b + 0.25, 3.0)
    right = -w1 / 2
    y3, y5 = right + (w1 + 1.0) + w3 / 2, right + w5 / 2  # decision 3
    return _course("ISO 3888-2", [(12.0, w1, 0.0), (13.5, None, None), (11.0, w3, y3), (12.5, None, None),
                                  (12.0, w5, y5)])


def cone_hits(course: ConeCourse, x: np.ndarray, y: np.ndarray, psi: np.ndarray, length: float,
              width: float) -> int:
    """Number of distinct cones touched by the vehicle rectangle (centre x, y, heading psi)."""
    x, y, psi = _path(x=x, y=y, psi=psi)
    half_l, half_w = _positive("length", length, "m") / 2, _positive("width", width, "m") / 2
    c = course.cones()
    hit = np.zeros(len(c), dtype=bool)
    for k in range(0, x.size, 2048):  # chunks bound the (samples x cones) arrays
        dx, dy = c[None, :, 0] - x[k : k + 2048, None], c[None, :, 1] - y[k : k + 2048, None]
        cs, sn = np.cos(psi[k : k + 2048, None]), np.sin(psi[k : k + 2048, None])
        qx = np.maximum(np.abs(cs * dx + sn * dy) - half_l, 0.0)
        qy = np.maximum(np.abs(-sn * dx + cs * dy) - half_w, 0.0)
        hit |= (qx**2 + qy**2 <= CONE_RADIUS**2).any(axis=0)
    return int(hit.sum())


def missed_gates(course: ConeCourse, x: np.ndarray, y: np.ndarray) -> int:
    """Gated sections the vehicle centre leaves (or never reaches) while passing them."""
    x, y = _path(x=x, y=y)
    n = 0
    for s in course.sections:
        m = (x >= s.x0) & (x <= s.x1)
        n += s.gated and (not m.any() or bool(np.any(np.abs(y[m] - s.y_centre) > s.width / 2)))
    return n


# --- FMVSS 126 / ISO 19365 sine with dwell -----------------------------------------------------


def sine_with_dwell_steer(t: np.ndarray, amplitude: float, start: float = 1.0, freq_hz: float = 0.7,
                          dwell: float = 0.5) -> np.ndarray:
    """A sin(2 pi f tau) for 3/4 period, -A for ``dwell`` s, last quarter period back to 0."""
    f = _positive("freq_hz", freq_hz, "Hz")
    dwell = _positive("dwell", dwell, "s", zero_ok=True)
    if not (math.isfinite(amplitude) and math.isfinite(start)):
        raise ValueError(f"amplitude = {amplitude!r}, start = {start!r}; allowed: finite numbers")
    tau = np.asarray(t, dtype=float) - start
    w, t34 = 2 * math.pi * f, 0.75 / f
    out = np.zeros(tau.shape)
    a = (tau >= 0) & (tau < t34)
    out[a] = amplitude * np.sin(w * tau[a])
    out[(tau >= t34) & (tau < t34 + dwell)] = -amplitude
    c = (tau >= t34 + dwell) & (tau <= 1 / f + dwell)
    out[c] = amplitude * np.sin(w * (tau[c] - dwell))
    return out


@dataclass(frozen=True)
class SineWithDwellResult:
    bos: float  # [s] beginning of steer
    cos: float  # [s] completion of steer
    first_peak_yaw_rate: float  # first yaw-rate peak after the steer changes sign (signed)
    ratio_1s: float  # r(COS + 1 s) / peak
    ratio_1_75s: float  # r(COS + 1.75 s) / peak
    lateral_displacement_1_07s: float  # [m] |y(BOS + 1.07 s) - y(BOS)|
    passed_ratio_1s: bool  # ratio_1s <= 0.35
    passed_ratio_1_75s: bool  # ratio_1_75s <= 0.20
    passed_lateral: bool  # >= 1.83 m (GVWR <= 3500 kg), or not applicable (decision 9)
    passed: bool
    # every quantity above was measured; False only with ``partial=True`` (the run ended before
    # an instant a criterion needs): those quantities are NaN and their criteria fail
    complete: bool = True


def sine_with_dwell_metrics(t: np.ndarray, steer: np.ndarray, yaw_rate: np.ndarray, y_lateral: np.ndarray,
                            amplitude_steer_for_lateral_check: float | None = None, *,
                            steer_command: tuple[np.ndarray, np.ndarray] | None = None,
                            partial: bool = False) -> SineWithDwellResult:
    """FMVSS 126 S5.2/S5.3 metrics of one sine-with-dwell run (decisions 7-9).

    ``steer_command``: None (BOS, COS and the steer's sign change come from the recorded
    ``steer``), or ``(t, steer)`` of the whole commanded steer, for a run recorded only in
    part. ``partial``: False, the recorded run must cover every instant a criterion needs
    (BOS to COS + 1.75 s; else ``ValueError``). True, the run may end early (a car that lost
    control, an episode truncated): a quantity the run does not give is NaN, i.e. the
    yaw-rate ratio at an instant beyond its end, the lateral displacement when it ends
    before BOS + 1.07 s, the first yaw-rate peak when the run shows none after the steer's
    sign change (and then both ratios); a criterion on a NaN quantity fails (``passed_*``
    False, ``passed`` False: a run that never reached the check cannot pass it) and
    ``complete`` is False. ``t`` then needs 1 sample or more.
    """
    t, steer, r, yl = _signals(t, 1 if partial else 3, steer=steer, yaw_rate=yaw_rate, y_lateral=y_lateral)
    if steer_command is None:
        tc, sc = t, steer
    else:
        tc, sc = _signals(steer_command[0], steer_command=steer_command[1])
    mag = np.abs(sc)
    level = BOS_COS_FRACTION * mag.max()
    if level == 0:
        raise ValueError("steer is all zero; allowed: a sine-with-dwell steer trace")
    bos, cos_ = _first_reach(tc, mag, level), _last_reach(tc, mag, level)
    i_bos = int(np.flatnonzero(mag >= level)[0])
    first = np.sign(sc[i_bos])
    reversed_ = np.flatnonzero(first * sc[i_bos:] <= -level)
    if reversed_.size == 0:
        raise ValueError("steer never changes sign; allowed: a sine-with-dwell steer trace")
    j_rev = i_bos + int(reversed_[0])
    if steer_command is not None:  # the same instant on the recorded run's grid
        j_rev = int(np.searchsorted(t, tc[j_rev] - 1e-9 * max(1.0, abs(tc[j_rev]))))
    nan = math.nan
    z = -first * r[j_rev:]  # positive in the dwell direction
    local = np.flatnonzero((z[:-1] > 0) & (z[:-1] >= z[1:]))
    covered = t[-1] >= cos_ + 1.75  # the run reaches the last check
    if local.size:
        peak = -first * z[int(local[0])]
    elif z.size and (covered or not partial):
        i_pk = int(np.argmax(z))
        peak = -first * z[i_pk] if z[i_pk] > 0 else nan
    else:
        peak = nan
    if not partial and not math.isfinite(peak):
        raise ValueError("yaw_rate never turns in the dwell direction after the steer changes sign; "
                         "allowed: a yaw-rate trace of the run")

    def at(z_: np.ndarray, tq: float, what: str) -> float:
        if partial and not t[0] <= tq <= t[-1]:
            return nan
        return _at(t, z_, tq, what)

    ratio_1 = at(r, cos_ + 1.0, "COS + 1 s") / peak
    ratio_175 = at(r, cos_ + 1.75, "COS + 1.75 s") / peak
    lateral = abs(at(yl, bos + 1.07, "BOS + 1.07 s") - at(yl, bos, "BOS"))
    applies = True
    if amplitude_steer_for_lateral_check is not None:
        a_sis = _positive("amplitude_steer_for_lateral_check", amplitude_steer_for_lateral_check, "")
        applies = mag.max() >= 5.0 * a_sis * (1 - 1e-9)
    ok1, ok175, ok_lat = ratio_1 <= 0.35, ratio_175 <= 0.20, (not applies) or lateral >= 1.83
    complete = all(math.isfinite(x) for x in (peak, ratio_1, ratio_175, lateral))
    return SineWithDwellResult(bos, cos_, float(peak), float(ratio_1), float(ratio_175), float(lateral),
                               bool(ok1), bool(ok175), bool(ok_lat), bool(ok1 and ok175 and ok_lat), complete)


def sis_steer_at_ay(steer: np.ndarray, ay: np.ndarray, target_ay: float = 0.3 * G, *,
                    partial: bool = False) -> float:
    """Slowly-increasing-steer amplitude A: |steer| regressed on |ay| over 0.1-0.375 g, at target_ay.
    ``partial``: a run with fewer than 10 samples in that range (it ended early) gives NaN
    instead of ``ValueError``."""
    target = _positive("target_ay", target_ay, "m/s^2")
    steer, ay = np.asarray(steer, dtype=float), np.asarray(ay, dtype=float)
    if steer.shape != ay.shape or steer.ndim != 1:
        raise ValueError(f"steer has shape {steer.shape}, ay {ay.shape}; allowed: equal 1-D shapes")
    m = (np.abs(ay) >= 0.1 * G) & (np.abs(ay) <= 0.375 * G)
    if m.sum() < 10:
        if partial:
            return math.nan
        raise ValueError(f"ay has {int(m.sum())} samples with 0.1 g <= |ay| <= 0.375 g; allowed: >= 10")
    slope, intercept = np.polyfit(np.abs(ay[m]), np.abs(steer[m]), 1)
    return float(slope * target + intercept)


# --- ISO 7401 step steer -----------------------------------------------------------------------


@dataclass(frozen=True)
class StepSteerResult:
    t50_steer: float  # [s] steer crosses 50 % of its final value
    response_time: float  # [s] t50 to yaw rate first at 90 % of steady (nan if never)
    peak_response_time: float  # [s] t50 to the yaw-rate peak
    steady_yaw_rate: float  # mean over the last 1 s
    peak_yaw_rate: float
    overshoot: float  # (peak - steady) / steady, 0 without overshoot


def step_steer_metrics(t: np.ndarray, steer: np.ndarray, yaw_rate: np.ndarray, *,
                       partial: bool = False) -> StepSteerResult:
    """ISO 7401 step-steer response times and overshoot (decision 11). ``partial``: a run
    that ended early (no 1 s of data after the step, no steer or yaw rate at its end) gives
    NaN for every quantity instead of ``ValueError``."""
    t, steer, r = _signals(t, 1 if partial else 3, steer=steer, yaw_rate=yaw_rate)
    nan = math.nan
    if t[-1] - t[0] <= 1.0:
        if partial:
            return StepSteerResult(nan, nan, nan, nan, nan, nan)
        raise ValueError(f"t spans {t[-1] - t[0]:g} s; allowed: > 1 s (the steady state is the last 1 s)")
    last = t >= t[-1] - 1.0
    steer_final, steady = float(steer[last].mean()), float(r[last].mean())
    if steer_final == 0 or steady == 0:
        if partial:
            return StepSteerResult(nan, nan, nan, nan, nan, nan)
        raise ValueError(f"final steer = {steer_final!r}, steady yaw rate = {steady!r}; allowed: non-zero")
    t50 = _first_reach(t, np.sign(steer_final) * steer, 0.5 * abs(steer_final))
    i50 = int(np.searchsorted(t, t50))
    z = np.sign(steady) * r
    response = _first_reach(t, z, 0.9 * abs(steady), start=i50) - t50
    i_pk = i50 + int(np.argmax(z[i50:]))
    peak = float(r[i_pk])
    return StepSteerResult(t50, response, float(t[i_pk] - t50), steady, peak, max((peak - steady) / steady, 0.0))


# --- ISO 4138 steady-state circular driving ----------------------------------------------------


def understeer_gradient(ay: np.ndarray, steer: np.ndarray, wheelbase: float, speed: np.ndarray | float | None = None,
                        radius: np.ndarray | float | None = None, *, ay_limit: float = LINEAR_AY_LIMIT,
                        partial: bool = False) -> float:
    """K = d(delta - L/R)/d(ay) [rad/(m/s^2)] over |ay| <= ay_limit; R from ``radius`` or u^2/ay.
    ``partial``: fewer than 3 distinct samples in the range (a run that ended early) give NaN
    instead of ``ValueError``."""
    ay, steer = np.asarray(ay, dtype=float), np.asarray(steer, dtype=float)
    if ay.shape != steer.shape or ay.ndim != 1 or not np.all(np.isfinite(ay) & np.isfinite(steer)):
        raise ValueError(f"ay has shape {ay.shape}, steer {steer.shape}; allowed: equal 1-D finite arrays")
    wb = _positive("wheelbase", wheelbase, "m")
    lim = _positive("ay_limit", ay_limit, "m/s^2")
    if (speed is None) == (radius is None):
        raise ValueError(f"speed = {speed!r}, radius = {radius!r}; allowed: exactly one of them given")
    if radius is not None:
        rad = np.broadcast_to(np.asarray(radius, dtype=float), ay.shape)
        if not np.all(np.isfinite(rad) & (rad != 0)):
            raise ValueError(f"radius = {radius!r}; allowed: finite non-zero [m], scalar or one per sample")
        ackermann = wb / rad
    else:
        u = np.broadcast_to(np.asarray(speed, dtype=float), ay.shape)
        if not np.all(np.isfinite(u) & (u > 0)):
            raise ValueError(f"speed = {speed!r}; allowed: > 0 m/s, scalar or one per sample")
        ackermann = wb * ay / u**2  # L/R with R = u^2/ay in the steady state
    m = np.abs(ay) <= lim
    if m.sum() < 3 or np.ptp(ay[m]) == 0:
        if partial:
            return math.nan
        raise ValueError(f"ay has {int(m.sum())} samples with |ay| <= {lim:g} m/s^2; allowed: >= 3 distinct")
    return float(np.polyfit(ay[m], steer[m] - ackermann[m], 1)[0])


def linear_bicycle_understeer_gradient(mass: float, a: float, b: float, c_front: float, c_rear: float) -> float:
    """K = (m/L)(b/C_f - a/C_r) [rad/(m/s^2)]; C axle cornering stiffness [N/rad]; K > 0 understeer."""
    m, a_, b_ = _positive("mass", mass, "kg"), _positive("a", a, "m"), _positive("b", b, "m")
    cf, cr = _positive("c_front", c_front, "N/rad"), _positive("c_rear", c_rear, "N/rad")
    return m / (a_ + b_) * (b_ / cf - a_ / cr)
