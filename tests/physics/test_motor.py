"""Motor envelope, synthesised loss map (paper Fig. 5 shape), CSV maps."""

from __future__ import annotations

import numpy as np
import pytest

from otd_gym.params import MotorParams, VehicleParams
from otd_gym.physics.motor import RPM, MotorModel

M = MotorModel.from_params()
P = MotorParams()


def test_envelope_peak_torque_then_constant_power():
    w = np.array([10.0, 100.0, P.base_speed * 0.99])
    assert M.max_torque(w) == pytest.approx(np.full(3, P.peak_torque), rel=1e-3)
    w_hi = np.array([300.0, 400.0, 480.0])
    assert M.max_torque(w_hi) * w_hi == pytest.approx(np.full(3, P.peak_power), rel=0.01)
    assert M.max_torque(P.max_speed * 1.01) == 0.0


def test_top_speed_covers_135_kmh():
    v = VehicleParams()
    w_motor = 135 / 3.6 / v.wheel_radius * v.gear_ratio
    assert M.max_torque(w_motor) > 20.0


def test_efficiency_map_has_the_shape_of_fig5():
    w = np.linspace(50, 4000, 80) * RPM
    t = np.linspace(5, 100, 80)
    ww, tt = np.meshgrid(w, t, indexing="ij")
    inside = tt <= M.max_torque(ww)
    eta = M.efficiency(tt, ww)
    assert 0.96 <= eta[inside].max() <= 0.98
    assert np.mean(eta[inside] >= 0.9) > 0.6  # >= 0.9 over most of the working area
    # low speed or low torque: 0.5 - 0.7
    assert 0.5 <= M.efficiency(100.0, 150 * RPM) <= 0.75
    assert 0.5 <= M.efficiency(1.5, 2000 * RPM) <= 0.75


def test_idle_motor_draws_nothing_and_regen_returns_power():
    assert M.electrical_power(0.0, 300.0) == 0.0
    p_gen = M.electrical_power(-50.0, 300.0)
    assert -50.0 * 300.0 < p_gen < 0.0  # returns less than the mechanical power
    p_mot = M.electrical_power(50.0, 300.0)
    assert p_mot > 50.0 * 300.0


def test_motor_params_validation():
    with pytest.raises(ValueError, match="peak_torque"):
        MotorParams(peak_torque=-1.0)
    with pytest.raises(ValueError, match="base speed"):
        MotorParams(peak_power=1e6, max_speed_rpm=1000)


@pytest.mark.parametrize("name", ["advisor_mc_pm58", "advisor_mc_pm32_uqm"])
def test_csv_maps_load(shared_data, name):
    m = MotorModel.from_csv(shared_data / "motors" / f"{name}.csv")
    rows = np.loadtxt(shared_data / "motors" / f"{name}.csv", delimiter=",", skiprows=1)
    env = np.loadtxt(shared_data / "motors" / f"{name}_max_torque.csv", delimiter=",", skiprows=1)
    # envelope taken from the _max_torque file
    assert m.max_torque(env[3, 0] * RPM) == pytest.approx(env[3, 1], rel=1e-3)  # uniform resampling
    # efficiency reproduced at an interior tabulated point inside the envelope
    sel = (rows[:, 0] > 0.3 * rows[:, 0].max()) & (rows[:, 1] > 0) & (rows[:, 2] > 0.5)
    sel &= rows[:, 1] <= np.interp(rows[:, 0], env[:, 0], env[:, 1])
    s, t, e = rows[np.flatnonzero(sel)[len(np.flatnonzero(sel)) // 2]]
    assert m.efficiency(t, s * RPM) == pytest.approx(e, abs=0.01)
    assert m.efficiency(-t, s * RPM) == pytest.approx(e, abs=0.01)


def test_csv_errors_name_the_line(tmp_path):
    bad = tmp_path / "m.csv"
    bad.write_text("speed_rpm,torque_nm,efficiency\n0,0,0.5\n100,10,abc\n")
    with pytest.raises(ValueError, match="line 3"):
        MotorModel.from_csv(bad)
    bad.write_text("speed,torque,eff\n0,0,0.5\n")
    with pytest.raises(ValueError, match="line 1"):
        MotorModel.from_csv(bad)
    bad.write_text("speed_rpm,torque_nm,efficiency\n0,0,0.5\n100,10,1.5\n")
    with pytest.raises(ValueError, match=r"line 3: efficiency = 1.5"):
        MotorModel.from_csv(bad)
