"""Scaling a motor map onto another envelope (MotorModel.scaled, envelope_corner)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from otd_gym.params import MotorParams
from otd_gym.physics.motor import RPM, MotorModel, envelope_corner

P = MotorParams()  # the car's motor: 100 N m to 2387 rpm, then 25 kW to 5000 rpm
SYN = MotorModel.from_params()
# a smaller, slower source: 60 N m, 12 kW (base 1910 rpm), 4000 rpm
SMALL = MotorModel.from_params(
    MotorParams(peak_torque=60.0, peak_power=12e3, max_speed_rpm=4000.0, k_copper=0.3, k_iron=0.05, p_const=60.0)
)


def _scaled(src: MotorModel) -> MotorModel:
    return src.scaled(P.peak_torque, P.peak_power, P.max_speed)


def test_envelope_corner_of_the_synthetic_motor():
    t_pk, w_b = envelope_corner(SYN)
    assert t_pk == pytest.approx(100.0)
    assert w_b == pytest.approx(P.base_speed, rel=0.01)  # 2387 rpm = 250 rad/s


@pytest.mark.parametrize("src", [SMALL, SYN], ids=["small", "same"])
def test_scaled_envelope_is_100nm_to_base_speed_then_25kw(src):
    m = _scaled(src)
    w_lo = np.array([1.0, 100.0, 0.98 * P.base_speed])
    assert m.max_torque(w_lo) == pytest.approx(np.full(3, 100.0), rel=1e-3)
    w_hi = np.linspace(1.05 * P.base_speed, 0.97 * P.max_speed, 7)
    assert m.max_torque(w_hi) * w_hi == pytest.approx(np.full(7, 25e3), rel=0.01)
    assert m.max_torque(P.max_speed * 1.001) == 0.0
    assert m.max_torque(w_lo, generating=True) == pytest.approx(m.max_torque(w_lo))
    assert envelope_corner(m) == pytest.approx((100.0, P.base_speed), rel=0.01)


def test_efficiency_kept_at_corresponding_relative_points():
    m = _scaled(SMALL)
    t_s, wb_s = envelope_corner(SMALL)
    k_t, k_w = 100.0 / t_s, P.base_speed / wb_s
    assert k_t == pytest.approx(100.0 / 60.0)
    # on the new grid's nodes the kept efficiency is exact (both sides of the map)
    w_nodes = np.linspace(0.0, m.speed_max, m.envelope.shape[1])[[10, 40, 70]]
    t_nodes = np.linspace(0.0, m.torque_max, m.loss.shape[2])[[3, 20, 45]]
    ww, tt = np.meshgrid(w_nodes, t_nodes, indexing="ij")
    for sign in (1.0, -1.0):
        new = m.efficiency(sign * tt, ww)
        old = SMALL.efficiency(sign * tt / k_t, ww / k_w)
        assert new == pytest.approx(old, rel=1e-9)
    # between nodes the two bilinear tables agree to well under a point of efficiency
    rng = np.random.default_rng(0)
    w_rel = rng.uniform(0.05, 2.0, 200)  # w / w_b, inside the source's axes (4000 rpm = 2.1 w_b)
    t_rel = rng.uniform(0.05, 1.0, 200) * np.minimum(1.0, 1.0 / w_rel)
    new = m.efficiency(t_rel * 100.0, w_rel * P.base_speed)
    old = SMALL.efficiency(t_rel * t_s, w_rel * wb_s)
    assert np.max(np.abs(new - old)) < 5e-3


def test_absolute_loss_scales_with_the_rating():
    m = _scaled(SMALL)
    t_s, wb_s = envelope_corner(SMALL)
    k_p = 25e3 / (t_s * wb_s)  # P_pk / P_pk,s = 25 kW / 12 kW
    assert k_p == pytest.approx(25e3 / 12e3, rel=0.01)
    # the no-load loss at T -> 0 (column T = 0 of the table) scales with k_P as well
    w_s = 0.5 * wb_s
    idle_src = SMALL.loss[0, :, 0]
    idle_new = np.interp(0.5 * P.base_speed, np.linspace(0, m.speed_max, m.loss.shape[1]), m.loss[0, :, 0])
    idle_src_w = np.interp(w_s, np.linspace(0, SMALL.speed_max, SMALL.loss.shape[1]), idle_src)
    assert idle_new == pytest.approx(k_p * idle_src_w, rel=0.01)

    # the ratio of low-load to half-load loss (the idle share) is unchanged
    def ratio(model: MotorModel, t_pk: float, w: float) -> float:
        return float(model.loss_power(0.05 * t_pk, w) / model.loss_power(0.5 * t_pk, w))

    assert ratio(m, 100.0, 0.5 * P.base_speed) == pytest.approx(ratio(SMALL, t_s, w_s), rel=0.02)


def test_scaling_onto_itself_keeps_the_map():
    m = SYN.scaled(P.peak_torque, P.peak_power, P.max_speed)
    t_s, wb_s = envelope_corner(SYN)
    # the corner on the grid differs from 250 rad/s by the grid step: k_w within 1 %
    w = np.array([100.0, 250.0, 400.0])
    assert m.loss_power(50.0, w) == pytest.approx(SYN.loss_power(50.0, w * wb_s / P.base_speed), rel=1e-6)
    assert m.loss_power(50.0, w) == pytest.approx(SYN.loss_power(50.0, w), rel=0.02)


def test_beyond_the_source_speed_axis_the_edge_efficiency_is_held():
    # a fast target on a slow source: 2 x the source's relative top speed
    src = MotorModel.from_params(dataclasses.replace(P, max_speed_rpm=3000.0))
    m = src.scaled(100.0, 25e3, 8000 * RPM)
    _, wb_s = envelope_corner(src)
    edge = src.speed_max / wb_s * P.base_speed  # the target speed of the source's top speed
    eta_edge = m.efficiency(10.0, edge)
    assert m.efficiency(10.0, 1.5 * edge) == pytest.approx(eta_edge, abs=2e-3)
    assert m.loss_power(10.0, 1.5 * edge) == pytest.approx(1.5 * m.loss_power(10.0, edge), rel=2e-3)


@pytest.mark.parametrize("name", ["advisor_mc_pm58", "advisor_mc_pm32_uqm"])
def test_measured_maps_scale_onto_the_car(shared_data, name):
    src = MotorModel.from_csv(shared_data / "motors" / f"{name}.csv")
    m = _scaled(src)
    assert m.max_torque(0.5 * P.base_speed) == pytest.approx(100.0)
    assert m.max_torque(1.5 * P.base_speed) * 1.5 * P.base_speed == pytest.approx(25e3, rel=0.01)
    t_s, wb_s = envelope_corner(src)
    # a relative point well inside both envelopes keeps the measured efficiency
    w_rel, t_rel = 0.8, 0.5
    assert m.efficiency(t_rel * 100.0, w_rel * P.base_speed) == pytest.approx(
        src.efficiency(t_rel * t_s, w_rel * wb_s), abs=5e-3
    )
    assert 0.85 < m.efficiency(50.0, 0.8 * P.base_speed) < 0.95


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"peak_torque": 0.0}, r"peak_torque = 0.0; allowed: a finite number > 0"),
        ({"peak_torque": -100.0}, "peak_torque = -100.0"),
        ({"peak_power": float("nan")}, "peak_power = nan"),
        ({"max_speed": float("inf")}, "max_speed = inf"),
        ({"max_speed": True}, "max_speed = True"),
        ({"peak_power": "25e3"}, "peak_power = '25e3'"),
        ({"max_speed": 100.0}, r"base speed .* exceeds max_speed = 100.0"),
    ],
)
def test_bad_arguments_are_named(kwargs, match):
    args = {"peak_torque": 100.0, "peak_power": 25e3, "max_speed": P.max_speed, **kwargs}
    with pytest.raises(ValueError, match=match):
        SYN.scaled(**args)


def test_a_motor_without_envelope_has_no_corner():
    dead = MotorModel(
        speed_max=100.0, torque_max=10.0, envelope=np.zeros((2, 5)), loss=np.zeros((2, 5, 3)), name="dead"
    )
    with pytest.raises(ValueError, match="'dead'.*peak torque = 0.0"):
        envelope_corner(dead)
    with pytest.raises(ValueError, match="'dead'"):
        dead.scaled(100.0, 25e3, P.max_speed)
