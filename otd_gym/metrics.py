"""Episode metrics: the one place every evaluation takes its figures from.

The env accumulates running sums in its state row at every control step (compiled, so a
vector env of 64 whole-NEDC episodes keeps no per-step traces) and :func:`finalize`
turns them into the metrics dict that ``info["episode_metrics"]`` carries::

    energy_kJ          net battery energy since reset [kJ], positive = drawn
    energy_kJ_ke       energy_kJ plus the kinetic energy (translation and wheel spin) the car
                       is short of the trace's speed at the episode's end, counted at 100 %
                       (a lower bound on what that speed costs; negative when it ends
                       faster): the energy of a manoeuvre that cannot be won by ending slower
    wh_per_km          energy per distance [Wh/km]
    distance_km        distance driven [km]
    speed_rmse_kmh     RMS of (v - v_ref) [km/h] over the control steps
    trace_valid        v stayed inside the regulation band at every step: +-2 km/h around
                       the trace, allowing +-1 s (UNECE R83 / GTR 15 tolerance)
    yaw_rate_rmse      RMS of (r - r_ref) [rad/s]
    max_abs_sideslip_rad  max |beta| [rad]
    path_rmse_m        RMS lateral distance to the desired path [m], measured across the
                       desired heading (along-track differences are a speed matter); on a
                       route the desired path is the road's centre line
    max_abs_lateral_accel_mps2  peak |a_y| [m/s^2]
    er_pct, dr_pct, eer_pct, ascr_pct, iwr_pct, rmsse_kmh
                       on a speed trace (drive cycles), the SAE J2951 drive-quality
                       ratings of the speed driven against the trace (:func:`j2951_ratings`);
                       NaN on the manoeuvres
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# accumulator offsets inside a metrics block
A_N, A_SSE_V, A_SSE_R, A_MAXB, A_SSE_PATH, A_INVALID, A_DIST, A_KE0, A_DIST_REF, A_MAXAY = range(10)
N_ACC = 10

# SAE J2951 drive-quality ratings against the speed trace (see j2951_ratings; NaN without a trace)
J2951_KEYS = ("er_pct", "dr_pct", "eer_pct", "ascr_pct", "iwr_pct", "rmsse_kmh")
METRIC_KEYS = (
    "energy_kJ", "energy_kJ_ke", "wh_per_km", "distance_km", "speed_rmse_kmh", "trace_valid",
    "yaw_rate_rmse", "max_abs_sideslip_rad", "path_rmse_m", "max_abs_lateral_accel_mps2", *J2951_KEYS,
)


@njit(cache=True)
def accumulate(acc: np.ndarray, off: int, dt: float, u: float, v_ref: float, lo: float,
               hi: float, r: float, r_ref: float, beta: float, e_lat: float, ay: float) -> None:
    """Add one control step to the accumulators ``acc[off:off + N_ACC]``."""
    acc[off + A_N] += 1.0
    dv = (u - v_ref) * 3.6
    acc[off + A_SSE_V] += dv * dv
    de = r - r_ref
    acc[off + A_SSE_R] += de * de
    if abs(beta) > acc[off + A_MAXB]:
        acc[off + A_MAXB] = abs(beta)
    acc[off + A_SSE_PATH] += e_lat * e_lat
    if abs(ay) > acc[off + A_MAXAY]:
        acc[off + A_MAXAY] = abs(ay)
    if u < lo or u > hi:
        acc[off + A_INVALID] += 1.0
    acc[off + A_DIST] += u * dt
    acc[off + A_DIST_REF] += v_ref * dt  # the trace's distance so far, on the same grid


def finalize(acc: np.ndarray, energy_j: float) -> dict[str, float | bool]:
    """Metrics dict from one accumulator block and the net battery energy [J]."""
    n = max(float(acc[A_N]), 1.0)
    dist_km = float(acc[A_DIST]) / 1000.0
    return {
        "energy_kJ": energy_j / 1000.0,
        "wh_per_km": (energy_j / 3600.0) / dist_km if dist_km > 0 else float("nan"),
        "distance_km": dist_km,
        "speed_rmse_kmh": math.sqrt(float(acc[A_SSE_V]) / n),
        "trace_valid": bool(acc[A_INVALID] == 0),
        "yaw_rate_rmse": math.sqrt(float(acc[A_SSE_R]) / n),
        "max_abs_sideslip_rad": float(acc[A_MAXB]),
        "path_rmse_m": math.sqrt(float(acc[A_SSE_PATH]) / n),
        "max_abs_lateral_accel_mps2": float(acc[A_MAXAY]),
    }


def tolerance_band(v_ref: np.ndarray, dt: float, speed_tol_kmh: float = 2.0,
                   time_tol_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper speed bounds [m/s] on the grid: the min/max of the trace within
    +-time_tol_s, minus/plus speed_tol_kmh (the regulation's tolerance band)."""
    w = int(round(time_tol_s / dt))
    n = v_ref.size
    pad_lo = np.concatenate([np.full(w, v_ref[0]), v_ref, np.full(w, v_ref[-1])])
    windows = np.lib.stride_tricks.sliding_window_view(pad_lo, 2 * w + 1)[:n]
    tol = speed_tol_kmh / 3.6
    return windows.min(axis=1) - tol, windows.max(axis=1) + tol


def mean_metrics(episodes: list[dict[str, float | bool]]) -> dict[str, float]:
    """Mean over episodes of each metric (``trace_valid`` becomes the valid fraction)."""
    out: dict[str, float] = {}
    for key in METRIC_KEYS:
        vals = [float(e[key]) for e in episodes if key in e]
        out[key] = float(np.mean(vals)) if vals else float("nan")
    return out


# -- SAE J2951 drive-quality ratings -----------------------------------------------------------
J2951_DT = 0.1  # [s] J2951 evaluates both traces at 10 Hz
J2951_MASS_FACTOR = 1.015  # Me = 1.015 ETW: the standard's allowance for rotating inertia


def j2951_ratings(dt: float, v_driven: np.ndarray, v_target: np.ndarray, f0: float, f1: float,
                  f2: float, etw: float) -> dict[str, float]:
    """The SAE J2951 drive-quality ratings of a driven speed trace against its target.

    SAE J2951 (JAN2014), "Drive Quality Evaluation for Chassis Dynamometer Testing", as
    EPA's ALPHA vehicle model computes them (``REVS_SAEJ2951``): both traces [m/s], sampled
    every ``dt`` [s], are resampled to 10 Hz, smoothed by two passes of a centred 5-point
    moving average (edges padded with the end values) and speeds <= 0.03 m/s set to 0.
    With the road load ``F_rl = f0 + f1 v + f2 v^2`` [N], the inertial force ``F_i = Me a``
    (``Me = 1.015 ETW`` [kg], ``a`` by central differences) and ``ds = v dt``:

    * cycle energy ``CE = sum max(F_rl + F_i, 0) ds`` [J] (the positive tractive work);
    * ``ER = (CE_d - CE_t) / CE_t``, energy rating;
    * ``DR = (D_d - D_t) / D_t``, distance rating (``D = sum ds``);
    * ``EER = 1 - (1 + DR) / (1 + ER)``, energy economy rating (the change in tractive
      energy per distance: > 0 means more energy per km than the target asks);
    * ``ASCR = (ASC_d - ASC_t) / ASC_t`` with ``ASC = sum |a| dt``, absolute speed change;
    * ``IWR = (IW_d - IW_t) / IW_t`` with ``IW = sum max(F_i, 0) ds``, inertial work;
    * ``RMSSE = sqrt(mean((v_d - v_t)^2))``, RMS speed error [km/h here; J2951 uses mph].

    The ratings are returned in percent (``er_pct`` ...). A rating whose denominator is 0 is
    NaN, never an error: ER, DR, ASCR and IWR when the target's value is 0 (e.g. ``ascr_pct``
    on a constant-speed trace), EER when the driven cycle energy is 0 (``1 + ER = 0``: a car
    that coasted or braked the whole way did no tractive work, so it has no energy per
    distance to compare; ER is then -100 %).
    """
    vd = np.asarray(v_driven, dtype=float)
    vt = np.asarray(v_target, dtype=float)
    if vd.shape != vt.shape or vd.ndim != 1:
        raise ValueError(f"v_driven {vd.shape} and v_target {vt.shape}; allowed: two 1-D arrays of one length")
    if not (dt > 0 and math.isfinite(dt)) or not (etw > 0):
        raise ValueError(f"dt = {dt!r}, etw = {etw!r}; allowed: both > 0")
    nan = float("nan")
    if vd.size < 2:
        return {k: nan for k in J2951_KEYS}
    from scipy.ndimage import uniform_filter1d

    t = np.arange(vd.size) * dt
    t10 = np.arange(0.0, t[-1] + 1e-9, J2951_DT)
    out_v = []
    for v in (vd, vt):
        v10 = np.interp(t10, t, v)
        v10 = uniform_filter1d(uniform_filter1d(v10, 5, mode="nearest"), 5, mode="nearest")
        v10[v10 <= 0.03] = 0.0
        out_v.append(v10)
    me = J2951_MASS_FACTOR * etw

    def parts(v: np.ndarray) -> tuple[float, float, float, float]:
        a = np.gradient(v, J2951_DT)  # central differences inside, one-sided at the ends
        ds = v * J2951_DT
        f_i = me * a
        ce = float(np.sum(np.maximum(f0 + f1 * v + f2 * v * v + f_i, 0.0) * ds))
        iw = float(np.sum(np.maximum(f_i, 0.0) * ds))
        asc = float(np.sum(np.abs(a)) * J2951_DT)
        return ce, float(np.sum(ds)), asc, iw

    ce_d, d_d, asc_d, iw_d = parts(out_v[0])
    ce_t, d_t, asc_t, iw_t = parts(out_v[1])

    def rating(x: float, ref: float) -> float:
        return 100.0 * (x - ref) / ref if ref > 0 else nan

    er, dr = rating(ce_d, ce_t), rating(d_d, d_t)
    er_1 = 1.0 + er / 100.0  # CE_d / CE_t: 0 when the driven trace did no tractive work
    return {
        "er_pct": er,
        "dr_pct": dr,
        "eer_pct": 100.0 * (1.0 - (1.0 + dr / 100.0) / er_1) if math.isfinite(er + dr) and er_1 > 0 else nan,
        "ascr_pct": rating(asc_d, asc_t),
        "iwr_pct": rating(iw_d, iw_t),
        "rmsse_kmh": 3.6 * float(np.sqrt(np.mean((out_v[0] - out_v[1]) ** 2))),
    }
