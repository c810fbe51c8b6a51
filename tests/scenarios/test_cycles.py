"""Drive cycles and manoeuvres."""

from __future__ import annotations

import numpy as np
import pytest

from otd_gym.metrics import tolerance_band
from otd_gym.scenarios.cycles import DriveCycle, load_cycle, nedc, nedc_urban, random_cycle
from otd_gym.scenarios.manoeuvres import LaneChange


def test_nedc_from_r83_breakpoints():
    c = nedc()
    assert c.duration == 1180.0
    assert c.speed_kmh.max() == 120.0
    assert c.distance_km == pytest.approx(11.01, abs=0.02)  # spec: 11.01-11.03 km
    assert nedc_urban().duration == 780.0
    assert load_cycle("nedc_extra_urban").distance_km == pytest.approx(6.96, abs=0.02)


def test_nedc_agrees_with_the_shared_table(shared_data):
    ref = DriveCycle.from_csv(shared_data / "cycles" / "nedc.csv")
    assert ref.distance_km == pytest.approx(nedc().distance_km, abs=0.02)


@pytest.mark.parametrize("name", ["udds", "hwfet", "wltc_3b", "us06", "artemis_urban"])
def test_shared_cycles_load(shared_data, name):
    c = DriveCycle.from_csv(shared_data / "cycles" / f"{name}.csv")
    assert c.duration > 500 and c.distance_km > 4


def test_malformed_csv_names_the_line(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("time_s,speed_kmh\n0,0\n1,5\n2,x\n")
    with pytest.raises(ValueError, match="line 4"):
        DriveCycle.from_csv(p)
    p.write_text("time_s,speed_kmh\n0,0\n1,5\n1,6\n")
    with pytest.raises(ValueError, match="line 4: time_s = 1.0 does not increase"):
        DriveCycle.from_csv(p)
    p.write_text("t,v\n0,0\n")
    with pytest.raises(ValueError, match="line 1"):
        DriveCycle.from_csv(p)
    p.write_text("time_s,speed_kmh\n0,0\n1,-5\n")
    with pytest.raises(ValueError, match="line 3: speed_kmh"):
        DriveCycle.from_csv(p)


def test_window_is_the_same_trace():
    c = nedc()
    w = c.window(100.0, 50.0)
    t = np.linspace(0, 50, 101)
    assert np.allclose(w.speed_at(t), c.speed_at(t + 100.0))
    with pytest.raises(ValueError):
        c.window(1170.0, 50.0)


def test_random_cycles_are_seeded_and_plausible():
    a = random_cycle(np.random.default_rng(3), 300.0)
    b = random_cycle(np.random.default_rng(3), 300.0)
    assert np.array_equal(a.speed_kmh, b.speed_kmh)
    assert a.duration == pytest.approx(300.0)
    acc = np.diff(a.speed_kmh) / 3.6 / np.diff(a.time_s)
    assert np.abs(acc).max() <= 1.5 + 1e-9 and a.speed_kmh.max() <= 130.0


def test_tolerance_band_allows_one_second_and_two_kmh():
    dt = 0.5
    v = np.array([0, 0, 0, 10, 10, 10, 10], float) / 3.6
    lo, hi = tolerance_band(v, dt)
    assert hi[1] * 3.6 == pytest.approx(12.0)  # within 1 s of the step up
    assert lo[4] * 3.6 == pytest.approx(-2.0)
    assert lo[6] * 3.6 == pytest.approx(8.0)


def test_lane_change_steer():
    lc = LaneChange()
    assert lc.steer_at(lc.start + lc.period / 4) == pytest.approx(0.1)
    assert lc.steer_at(lc.start + 3 * lc.period / 4) == pytest.approx(-0.1)
    assert lc.steer_at(0.0) == 0.0 and lc.steer_at(lc.start + lc.period + 0.1) == 0.0
    v, d = lc.profile(0.02)
    assert v.size == 251 and np.all(v == 40 / 3.6)
    with pytest.raises(ValueError, match="speed_kmh"):
        LaneChange(speed_kmh=0.0)


def test_registered_cycle_folder_gives_names(shared_data, monkeypatch):
    from otd_gym.scenarios import cycles as C

    monkeypatch.setattr(C, "CYCLE_DIRS", [])
    with pytest.raises(ValueError, match="known name"):
        load_cycle("udds")
    names = C.register_cycle_dir(shared_data / "cycles")
    assert {"udds", "wltc_3b", "hwfet"} <= set(names)
    c = load_cycle("udds")
    assert c.distance_km == pytest.approx(11.99, abs=0.01)
    assert "udds" in C.available_cycles()
    with pytest.raises(ValueError, match="does not exist"):
        C.register_cycle_dir(shared_data / "no_such_folder")


def test_cycle_folder_from_the_environment(shared_data, monkeypatch):
    from otd_gym.scenarios import cycles as C

    monkeypatch.setattr(C, "CYCLE_DIRS", [])
    monkeypatch.setenv(C.CYCLE_DIR_ENV, str(shared_data / "cycles"))
    assert load_cycle("hwfet").distance_km == pytest.approx(16.51, abs=0.01)


def test_csv_speed_above_250_names_line_and_value(tmp_path):
    f = tmp_path / "fast.csv"
    f.write_text("time_s,speed_kmh\n0,0\n1,300\n")
    with pytest.raises(ValueError, match=r"line 3: speed_kmh = 300.0; allowed: 0 to 250"):
        DriveCycle.from_csv(f)


def test_unknown_cycle_name_says_how_to_load_a_folder():
    with pytest.raises(ValueError, match=r"register_cycle_dir\(FOLDER\) or set OTD_GYM_CYCLE_DIR"):
        load_cycle("no_such_cycle_name")
