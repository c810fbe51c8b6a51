"""Standard vehicle-dynamics tests: ISO 3888-1/-2 courses, sine with dwell, ISO 7401, ISO 4138."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from otd_gym.scenarios.standards import (
    CONE_RADIUS,
    CONE_SPACING,
    G,
    cone_hits,
    iso3888_1,
    iso3888_2,
    linear_bicycle_understeer_gradient,
    missed_gates,
    sine_with_dwell_metrics,
    sine_with_dwell_steer,
    sis_steer_at_ay,
    step_steer_metrics,
    understeer_gradient,
)

B = 1.8  # [m] vehicle width


# --- ISO 3888 ----------------------------------------------------------------------------------


def test_iso3888_1_sections():
    c = iso3888_1(B)
    s = c.sections
    assert [x.length for x in s] == [15, 30, 25, 25, 15, 15]
    assert [x.gated for x in s] == [True, False, True, False, True, True]
    assert [round(x.width, 6) for x in s if x.gated] == [2.23, 2.41, 2.59, 2.59]
    assert c.length == pytest.approx(125.0)
    assert all(s[k].x1 == pytest.approx(s[k + 1].x0) for k in range(len(s) - 1))
    right = [x.y_centre - x.width / 2 for x in s]
    assert right[0] == right[4] == right[5] == pytest.approx(-1.115)  # common right-hand line
    assert right[2] - right[0] == pytest.approx(3.5)  # lateral offset of section 3


def test_iso3888_2_sections():
    s = iso3888_2(B).sections
    assert [x.length for x in s] == [12, 13.5, 11, 12.5, 12]
    assert iso3888_2(B).length == pytest.approx(61.0)
    assert [round(x.width, 6) for x in s if x.gated] == [2.23, 2.8, 3.0]  # 1.3 b + 0.25 = 2.59 < 3
    assert iso3888_2(2.2).sections[4].width == pytest.approx(1.3 * 2.2 + 0.25)
    left1, right3 = s[0].y_centre + s[0].width / 2, s[2].y_centre - s[2].width / 2
    assert right3 - left1 == pytest.approx(1.0)
    assert s[4].y_centre - s[4].width / 2 == pytest.approx(s[0].y_centre - s[0].width / 2)


@pytest.mark.parametrize("course", [iso3888_1(B), iso3888_2(B)], ids=lambda c: c.name)
def test_centreline_inside_lanes_and_smooth(course):
    x = np.linspace(-10, course.length + 10, 20001)
    y = course.centreline(x)
    for s in course.sections:
        if s.gated:
            m = (x >= s.x0) & (x <= s.x1)
            assert np.all(np.abs(y[m] - s.y_centre) <= s.width / 2)
    assert y[0] == pytest.approx(course.sections[0].y_centre)
    assert y[-1] == pytest.approx(course.sections[-1].y_centre)
    assert np.max(np.abs(np.diff(y))) < 1e-2  # continuous


@pytest.mark.parametrize("course", [iso3888_1(B), iso3888_2(B)], ids=lambda c: c.name)
def test_cones_on_lane_edges(course):
    cones = course.cones()
    gated = [s for s in course.sections if s.gated]
    for cx, cy in cones:
        # the lane width is the clear width between the cones: centres one radius outside
        assert any(s.x0 - 1e-9 <= cx <= s.x1 + 1e-9
                   and abs(abs(cy - s.y_centre) - s.width / 2 - CONE_RADIUS) < 1e-9 for s in gated)
    for s in gated:
        for edge in (s.y_centre - s.width / 2 - CONE_RADIUS, s.y_centre + s.width / 2 + CONE_RADIUS):
            xs = np.sort(cones[np.isclose(cones[:, 1], edge) & (cones[:, 0] >= s.x0 - 1e-9)
                               & (cones[:, 0] <= s.x1 + 1e-9), 0])
            assert xs[0] == pytest.approx(s.x0) and xs[-1] == pytest.approx(s.x1)
            assert np.max(np.diff(xs)) <= CONE_SPACING + 1e-9
    assert len(np.unique(cones, axis=0)) == len(cones)


def _drive(course, y_of_x):
    x = np.arange(-20.0, course.length + 20.0, 0.05)
    y = y_of_x(x)
    return x, y, np.arctan(np.gradient(y, x))


def test_cone_hits():
    c = iso3888_1(B)
    x, y, psi = _drive(c, c.centreline)
    assert cone_hits(c, x, y, psi, length=4.0, width=0.5) == 0
    assert missed_gates(c, x, y) == 0
    # a straight run drives past the offset lane: no cone touched, but gate 3 missed
    zero = np.zeros_like(x)
    assert cone_hits(c, x, zero, zero, 4.5, B) == 0
    assert missed_gates(c, x, zero) == 1
    # a lane change 10 m late runs over cones
    x, y, psi = _drive(c, lambda x: c.centreline(x - 10.0))
    assert cone_hits(c, x, y, psi, 4.5, B) > 0
    # a straight run on section 3's right-hand cone line touches each of its cones once
    s3 = c.sections[2]
    line = s3.y_centre - s3.width / 2 - CONE_RADIUS
    n_line = np.sum(np.isclose(c.cones()[:, 1], line))
    assert cone_hits(c, x, np.full_like(x, line), np.zeros_like(x), 4.5, 0.2) == n_line
    # a car parked on one cone for many samples counts it once
    cx, cy = c.cones()[0]
    assert cone_hits(c, np.full(50, cx), np.full(50, cy), np.zeros(50), 0.5, 0.2) == 1
    # rotation: a car across the cone line (heading 90 deg) 1 m from a cone touches it
    assert cone_hits(c, np.array([cx]), np.array([cy - 1.0]), np.array([math.pi / 2]), 2.5, 0.5) == 1
    assert cone_hits(c, np.array([cx]), np.array([cy - 1.0]), np.array([0.0]), 2.5, 0.5) == 0


# --- sine with dwell ---------------------------------------------------------------------------

F, DWELL, START = 0.7, 0.5, 1.0
DT = 1e-3


def _swd(amplitude=1.0, t_end=6.0):
    t = np.arange(0.0, t_end, DT)
    return t, sine_with_dwell_steer(t, amplitude, START, F, DWELL)


def test_sine_with_dwell_steer_profile():
    t, d = _swd(2.0)
    nz = t[np.abs(d) > 1e-12]
    assert nz[0] == pytest.approx(START, abs=2 * DT)
    assert nz[-1] - nz[0] == pytest.approx(1 / F + DWELL, abs=2 * DT)
    assert d[t < START].max() == 0 and d[t > START + 1 / F + DWELL + DT].max() == 0
    dwell = (t >= START + 0.75 / F) & (t < START + 0.75 / F + DWELL)
    assert np.all(d[dwell] == -2.0)
    assert d.max() == pytest.approx(2.0, abs=1e-4) and d.min() == -2.0
    assert d[np.searchsorted(t, START + 0.25 / F)] == pytest.approx(2.0, abs=1e-4)  # left first
    assert np.max(np.abs(np.diff(d))) < 2.0 * 2 * math.pi * F * DT * 1.01  # continuous


def _lag(u, tau):
    a = math.exp(-DT / tau)
    out = np.zeros_like(u)
    for k in range(1, u.size):
        out[k] = a * out[k - 1] + (1 - a) * u[k - 1]
    return out


def test_sine_with_dwell_metrics_on_lagged_response():
    t, d = _swd(1.5)
    r = 0.4 * _lag(d, 0.15)
    y = 2.0 * np.clip(t - START, 0, None) ** 2
    res = sine_with_dwell_metrics(t, d, r, y)
    bos = START + math.asin(0.05) / (2 * math.pi * F)
    cos_ = START + 1 / F + DWELL - math.asin(0.05) / (2 * math.pi * F)
    assert res.bos == pytest.approx(bos, abs=1e-4) and res.cos == pytest.approx(cos_, abs=1e-4)
    after = t >= START + 0.5 / F  # the steer changes sign here; the dwell steer is negative
    peak = r[after].min()
    assert res.first_peak_yaw_rate == pytest.approx(peak)
    assert res.ratio_1s == pytest.approx(np.interp(cos_ + 1, t, r) / peak, abs=1e-5)
    assert res.ratio_1_75s == pytest.approx(np.interp(cos_ + 1.75, t, r) / peak, abs=1e-5)
    assert res.lateral_displacement_1_07s == pytest.approx(2.0 * ((bos + 1.07 - START) ** 2 - (bos - START) ** 2))
    assert res.passed_ratio_1s and res.passed_ratio_1_75s and res.passed_lateral and res.passed
    # mirrored run (right first) gives the same ratios
    res_r = sine_with_dwell_metrics(t, -d, -r, -y)
    assert res_r.ratio_1s == pytest.approx(res.ratio_1s) and res_r.first_peak_yaw_rate == pytest.approx(-peak)


def test_sine_with_dwell_held_yaw_rate_fails():
    t, d = _swd(1.5)
    r = 0.4 * _lag(d, 0.15)
    i_pk = np.searchsorted(t, START + 0.5 / F) + int(np.argmin(r[t >= START + 0.5 / F]))
    r[i_pk:] = r[i_pk]  # the car keeps yawing in the dwell direction (spin)
    res = sine_with_dwell_metrics(t, d, r, np.zeros_like(t))
    assert res.ratio_1s == pytest.approx(1.0) and res.ratio_1_75s == pytest.approx(1.0)
    assert not res.passed_ratio_1s and not res.passed_ratio_1_75s and not res.passed


def test_sine_with_dwell_lateral_check_applicability():
    t, d = _swd(1.5)
    r, y = 0.4 * _lag(d, 0.15), np.zeros_like(t)
    assert sine_with_dwell_metrics(t, d, r, y).passed_lateral is False
    assert sine_with_dwell_metrics(t, d, r, y, amplitude_steer_for_lateral_check=0.5).passed_lateral  # 1.5 < 5 A
    assert not sine_with_dwell_metrics(t, d, r, y, amplitude_steer_for_lateral_check=0.3).passed_lateral


def test_sine_with_dwell_run_that_ends_early_gives_what_it_reached():
    """A run cut at COS + 1.3 s (the car lost control, the episode ended): with the
    commanded steer, BOS, COS, the peak, the lateral displacement and the ratio at COS + 1 s
    are those of the whole run; the ratio at COS + 1.75 s is NaN and fails, and so does the
    run (``complete`` False). Cut before COS + 1 s both ratios are NaN."""
    t, d = _swd(1.5)
    r = 0.4 * _lag(d, 0.15)
    y = 2.0 * np.clip(t - START, 0, None) ** 2
    whole = sine_with_dwell_metrics(t, d, r, y)
    assert whole.complete
    cut = int(np.searchsorted(t, whole.cos + 1.3))
    part = sine_with_dwell_metrics(t[:cut], d[:cut], r[:cut], y[:cut], steer_command=(t, d), partial=True)
    for k in ("bos", "cos", "first_peak_yaw_rate", "ratio_1s", "lateral_displacement_1_07s"):
        assert getattr(part, k) == pytest.approx(getattr(whole, k), rel=1e-12), k
    assert math.isnan(part.ratio_1_75s) and not part.passed_ratio_1_75s
    assert part.passed_ratio_1s and part.passed_lateral and not part.passed and not part.complete
    cut = int(np.searchsorted(t, whole.cos + 0.5))
    part = sine_with_dwell_metrics(t[:cut], d[:cut], r[:cut], y[:cut], steer_command=(t, d), partial=True)
    assert math.isnan(part.ratio_1s) and math.isnan(part.ratio_1_75s) and not part.passed_ratio_1s
    assert part.cos == pytest.approx(whole.cos, rel=1e-12)
    # cut inside the dwell: the recorded steer alone would put COS at the cut
    cut = int(np.searchsorted(t, START + 0.75 / F + 0.2))
    part = sine_with_dwell_metrics(t[:cut], d[:cut], r[:cut], y[:cut], steer_command=(t, d), partial=True)
    assert part.cos == pytest.approx(whole.cos, rel=1e-12) and t[cut - 1] < whole.cos
    # cut before the steer changes sign: no first peak, nothing but BOS/COS
    cut = int(np.searchsorted(t, START + 0.4 / F))
    part = sine_with_dwell_metrics(t[:cut], d[:cut], r[:cut], y[:cut], steer_command=(t, d), partial=True)
    assert math.isnan(part.first_peak_yaw_rate) and not part.passed and not part.complete
    cut = int(np.searchsorted(t, whole.cos + 1.3))
    with pytest.raises(ValueError, match="COS \\+ 1.75 s"):  # without partial it stays an error
        sine_with_dwell_metrics(t[:cut], d[:cut], r[:cut], y[:cut])


def test_sis_regression():
    ay = np.linspace(0, 6, 601)
    steer = 0.02 + 0.015 * ay + np.where(ay > 0.375 * G, 0.05 * (ay - 0.375 * G) ** 2, 0.0)
    expected = 0.02 + 0.015 * 0.3 * G
    assert sis_steer_at_ay(steer, ay) == pytest.approx(expected)
    assert sis_steer_at_ay(-steer, -ay) == pytest.approx(expected)
    with pytest.raises(ValueError, match="ay has 0 samples"):
        sis_steer_at_ay(steer[:50], ay[:50])


# --- ISO 7401 step steer -----------------------------------------------------------------------


def test_step_steer_second_order():
    zeta, wn, t0, gain = 0.5, 10.0, 0.5, 0.3
    t = np.arange(0, 5, DT)
    steer = 0.05 * np.clip((t - t0) / 0.1 + 0.5, 0, 1)  # 0.1 s ramp centred on t0
    wd = wn * math.sqrt(1 - zeta**2)

    def step(tt):
        s = np.clip(tt - t0, 0, None)
        return gain * (1 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * s)))

    res = step_steer_metrics(t, steer, step(t))
    assert res.t50_steer == pytest.approx(t0, abs=1e-9)
    assert res.steady_yaw_rate == pytest.approx(gain, rel=1e-6)
    assert res.overshoot == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), rel=0.01)
    t90 = brentq(lambda tt: float(step(tt)) - 0.9 * gain, t0 + 1e-6, t0 + math.pi / wd)
    assert res.response_time == pytest.approx(t90 - t0, abs=DT)
    assert res.peak_response_time == pytest.approx(math.pi / wd, abs=DT)
    assert res.peak_yaw_rate == pytest.approx(gain * (1 + res.overshoot))
    # overdamped: no overshoot; negative steer mirrors
    lag = step_steer_metrics(t, -steer, -gain * (1 - np.exp(-np.clip(t - t0, 0, None) / 0.1)))
    assert lag.overshoot == pytest.approx(0.0, abs=1e-12) and lag.steady_yaw_rate < 0
    assert lag.response_time == pytest.approx(0.1 * math.log(10), abs=DT)


# --- ISO 4138 ----------------------------------------------------------------------------------

L, K = 2.7, 0.004


def test_understeer_gradient_constant_radius():
    ay = np.linspace(0.2, 7.0, 60)
    delta = L / 40.0 + K * ay + np.where(ay > 4, 0.01 * (ay - 4) ** 2, 0)  # non-linear beyond 4 m/s^2
    assert understeer_gradient(ay, delta, L, radius=40.0) == pytest.approx(K)
    assert understeer_gradient(-ay, -delta, L, radius=-40.0) == pytest.approx(K)  # right turns


def test_understeer_gradient_varying_radius_and_speed():
    ay = np.linspace(0.2, 4.0, 40)
    delta = np.full_like(ay, 0.06)  # constant steer, varying speed
    radius = L / (delta - K * ay)
    assert understeer_gradient(ay, delta, L, radius=radius) == pytest.approx(K)
    speed = np.sqrt(ay * radius)
    assert understeer_gradient(ay, delta, L, speed=speed) == pytest.approx(K)
    assert understeer_gradient(ay, delta, L, radius=40.0) == pytest.approx(0.0, abs=1e-12)


def test_linear_bicycle_sign():
    k = linear_bicycle_understeer_gradient(1500.0, 1.2, 1.5, 80e3, 80e3)  # b/Cf > a/Cr
    assert k == pytest.approx(1500.0 / 2.7 * (1.5 - 1.2) / 80e3) and k > 0
    assert linear_bicycle_understeer_gradient(1500.0, 1.5, 1.2, 80e3, 80e3) < 0  # oversteer
    assert linear_bicycle_understeer_gradient(1500.0, 1.35, 1.35, 80e3, 80e3) == 0.0  # neutral


# --- bad inputs --------------------------------------------------------------------------------


def test_bad_inputs():
    with pytest.raises(ValueError, match=r"vehicle_width = 0; allowed: > 0 m"):
        iso3888_1(0)
    with pytest.raises(ValueError, match="vehicle_width = -1.0"):
        iso3888_2(-1.0)
    with pytest.raises(ValueError, match="freq_hz = 0"):
        sine_with_dwell_steer(np.arange(3.0), 1.0, freq_hz=0)
    with pytest.raises(ValueError, match="dwell = -0.1; allowed: >= 0 s"):
        sine_with_dwell_steer(np.arange(3.0), 1.0, dwell=-0.1)
    t, d = _swd(1.0, t_end=3.0)
    with pytest.raises(ValueError, match="COS \\+ 1 s"):
        sine_with_dwell_metrics(t, d, d, d)  # too short for COS + 1 s
    with pytest.raises(ValueError, match="yaw_rate has shape"):
        sine_with_dwell_metrics(t, d, d[:-1], d)
    with pytest.raises(ValueError, match="steer is all zero"):
        sine_with_dwell_metrics(t, 0 * d, d, d)
    with pytest.raises(ValueError, match="strictly increasing"):
        step_steer_metrics(t[::-1], d, d)
    with pytest.raises(ValueError, match="final steer = 0.0"):
        step_steer_metrics(t, np.zeros_like(t), d)
    ay = np.linspace(0.5, 3, 10)
    with pytest.raises(ValueError, match="exactly one"):
        understeer_gradient(ay, ay, L)
    with pytest.raises(ValueError, match="exactly one"):
        understeer_gradient(ay, ay, L, speed=10.0, radius=40.0)
    with pytest.raises(ValueError, match="ay has 2 samples"):
        understeer_gradient(np.array([1.0, 2.0, 9.0]), np.ones(3), L, radius=40.0)
    with pytest.raises(ValueError, match="wheelbase = 0"):
        understeer_gradient(ay, ay, 0, radius=40.0)
    with pytest.raises(ValueError, match="radius = 0"):
        understeer_gradient(ay, ay, L, radius=0)
    with pytest.raises(ValueError, match="c_rear = -1"):
        linear_bicycle_understeer_gradient(1500, 1.2, 1.5, 8e4, -1)
    with pytest.raises(ValueError, match="allowed: finite 1-D arrays of one shape"):
        cone_hits(iso3888_1(B), np.zeros(3), np.zeros(4), np.zeros(3), 4.0, 1.8)
    with pytest.raises(ValueError, match="length = 0"):
        cone_hits(iso3888_1(B), np.zeros(3), np.zeros(3), np.zeros(3), 0, 1.8)
