"""Magic Formula and combined slip: closed-form facts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from otd_gym.params import TyreParams
from otd_gym.physics.tyre import combined_forces, magic_formula, magic_formula_slope, peak_slip

T = TyreParams()
ARGS = (T.bx, T.cx, T.ex, T.by, T.cy, T.ey)


@pytest.mark.parametrize("mu", [1.0, 0.8, 0.55, 0.3, 0.1])
def test_pure_longitudinal_peak_is_mu_fz(mu):
    fz = 3000.0
    k_peak = peak_slip(T.bx / mu, T.cx, T.ex)
    fx, fy, _ = combined_forces(k_peak, 0.0, fz, mu, *ARGS)
    assert fx == pytest.approx(mu * fz, rel=1e-9)
    assert fy == 0.0
    # slip stiffness B C D does not depend on mu
    fx_small, _, slope = combined_forces(1e-6, 0.0, fz, mu, *ARGS)
    assert fx_small / 1e-6 == pytest.approx(T.bx * T.cx * fz, rel=1e-4)
    assert slope == pytest.approx(T.bx * T.cx * fz, rel=1e-4)


def test_peak_slips_in_the_papers_range():
    # paper Figs 3-4: longitudinal peak at 3-17 % slip, lateral at 3-10 deg, mu 0.4..1
    for mu in (0.4, 0.55, 0.8):
        assert 0.03 <= peak_slip(T.bx / mu, T.cx, T.ex) <= 0.17
    for mu in (0.55, 0.8, 1.0):
        assert 3.0 <= math.degrees(math.atan(peak_slip(T.by / mu, T.cy, T.ey))) <= 10.0


def test_magic_formula_slope_matches_finite_difference():
    for x in np.linspace(-0.5, 0.5, 41):
        h = 1e-7
        fd = (magic_formula(x + h, 10, 1.9, 1.0, 0.97) - magic_formula(x - h, 10, 1.9, 1.0, 0.97)) / (2 * h)
        assert magic_formula_slope(x, 10, 1.9, 1.0, 0.97) == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_combined_slope_matches_finite_difference():
    rng = np.random.default_rng(0)
    for _ in range(200):
        k, ta, mu = rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3), rng.uniform(0.1, 1.0)
        h = 1e-7
        fp = combined_forces(k + h, ta, 4000.0, mu, *ARGS)[0]
        fm = combined_forces(k - h, ta, 4000.0, mu, *ARGS)[0]
        slope = combined_forces(k, ta, 4000.0, mu, *ARGS)[2]
        assert slope == pytest.approx((fp - fm) / (2 * h), rel=1e-4, abs=1e-3 * 4000)


def test_kamm_circle_holds_by_construction():
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(20000):
        k = rng.uniform(-1.0, 3.0)
        ta = math.tan(rng.uniform(-1.2, 1.2))
        fz, mu = rng.uniform(0.0, 8000.0), rng.uniform(0.05, 1.2)
        fx, fy, _ = combined_forces(k, ta, fz, mu, *ARGS)
        if fz > 0:
            worst = max(worst, math.hypot(fx, fy) / (mu * fz))
    assert worst <= 1.0 + 1e-12
    assert worst > 0.99  # and the circle is reached: the peak is usable


def test_combined_slip_reduces_lateral_force():
    # braking at the longitudinal peak leaves less lateral force than pure cornering
    fz, mu = 3000.0, 0.8
    _, fy_pure, _ = combined_forces(0.0, math.tan(0.05), fz, mu, *ARGS)
    _, fy_comb, _ = combined_forces(-0.1, math.tan(0.05), fz, mu, *ARGS)
    assert 0 < fy_comb < 0.8 * fy_pure


def test_tyre_params_validation_names_field():
    with pytest.raises(ValueError, match=r"TyreParams\.cx = 3.0 .*\[1.0, 2.0\]"):
        TyreParams(cx=3.0)
