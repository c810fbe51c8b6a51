"""Tests of otd_gym.control.fuzzy (paper §4.3, eqs. 26-28, spec Table 1)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import skfuzzy as fuzz

from otd_gym.control.fuzzy import (
    N_GRID,
    ay_max,
    beta_max,
    fuzzy_table,
    fuzzy_weight,
    fuzzy_weight_lookup,
    mamdani_weight,
)

# spec Table 1, typed in again here (rows |beta/beta_max|, columns |ay/ay_max|)
TABLE1 = [
    "Z  PS PS PM PM",
    "PS PS PM PM PB",
    "PM PM PM PB PB",
    "PB PB PB P  P",
    "P  P  P  P  P",
]
CENTRE = {"Z": 0.0, "PS": 0.25, "PM": 0.5, "PB": 0.75, "P": 1.0}


def _term_centroid(name: str) -> float:
    """Centroid of one output triangle alone, by skfuzzy.defuzz on a fine universe."""
    uni = np.linspace(-0.25, 1.25, 30001)
    c = CENTRE[name]
    mf = fuzz.trimf(uni, [c - 0.25, c, c + 0.25])  # full output triangles
    return float(fuzz.defuzz(uni, mf, "centroid"))


@pytest.mark.parametrize("monotone", [True, False])
def test_rule_centres_give_the_term_centroid(monotone):
    table = fuzzy_table(monotone)
    step = (N_GRID - 1) // 4
    for i, row in enumerate(TABLE1):
        for j, name in enumerate(row.split()):
            expect = _term_centroid(name)
            assert table[i * step, j * step] == pytest.approx(expect, abs=1e-6)
            assert fuzzy_weight_lookup(table, i / 4, j / 4) == pytest.approx(expect, abs=1e-6)
    # full output triangles: w spans [0, 1], 0 (pure economy) far from the limits
    assert table.min() == pytest.approx(0.0, abs=1e-6)
    assert table.max() == pytest.approx(1.0, abs=1e-6)


def test_weight_rises_with_each_input():
    table = fuzzy_table()
    assert np.all(np.diff(table, axis=0) >= 0.0)
    assert np.all(np.diff(table, axis=1) >= 0.0)
    x = np.linspace(0.0, 1.0, 157)
    for fixed in (0.0, 0.13, 0.5, 0.61, 0.9, 1.0):
        w1 = np.array([fuzzy_weight_lookup(table, a, fixed) for a in x])
        w2 = np.array([fuzzy_weight_lookup(table, fixed, b) for b in x])
        assert np.all(np.diff(w1) >= -1e-15) and np.all(np.diff(w2) >= -1e-15)
    assert table[-1, -1] > table[0, 0] + 0.8


def test_raw_mamdani_dips_are_small_and_repair_is_bounded():
    raw, rep = fuzzy_table(False), fuzzy_table(True)
    assert np.diff(raw, axis=0).min() > -0.01 and np.diff(raw, axis=1).min() > -0.01
    assert np.all(rep >= raw - 1e-15)
    assert np.max(rep - raw) < 0.025


def test_lookup_matches_direct_inference_between_nodes():
    raw = fuzzy_table(False)
    rng = np.random.default_rng(3)
    err = max(abs(fuzzy_weight_lookup(raw, a, b) - mamdani_weight(a, b))
              for a, b in rng.random((200, 2)))
    assert err < 0.01


def test_inputs_are_clipped_and_signless():
    table = fuzzy_table()
    assert fuzzy_weight_lookup(table, 3.0, 0.2) == fuzzy_weight_lookup(table, 1.0, 0.2)
    assert fuzzy_weight_lookup(table, -0.3, -0.6) == fuzzy_weight_lookup(table, 0.3, 0.6)


def test_beta_max_and_ay_max():
    assert beta_max(0.0) == pytest.approx(math.radians(10.0))
    assert beta_max(40.0) == pytest.approx(math.radians(3.0))
    assert beta_max(20.0) == pytest.approx(math.radians(10.0 - 7.0 / 4.0))
    assert beta_max(60.0) == pytest.approx(math.radians(1.0))  # floor beyond 47.8 m/s
    assert ay_max(1.0) == pytest.approx(8.0)
    assert ay_max(0.3) == pytest.approx(2.4)


def test_fuzzy_weight_uses_eqs_27_28():
    table = fuzzy_table()
    # beta at half of beta_max(40 m/s) = 1.5 deg, ay at a quarter of 0.5 * 8
    w = fuzzy_weight(math.radians(1.5), -1.0, 40.0, 0.5)
    assert w == pytest.approx(fuzzy_weight_lookup(table, 0.5, 0.25))
    assert w == pytest.approx(0.5, abs=1e-6)  # rule (PM, PS) -> PM
    # the same sideslip is less critical at low speed, where beta_max is larger
    assert fuzzy_weight(math.radians(3.0), 0.0, 5.0, 1.0) < fuzzy_weight(
        math.radians(3.0), 0.0, 40.0, 1.0)
    assert fuzzy_weight(0.0, 0.0, 30.0, 1.0) == pytest.approx(0.0, abs=1e-6)
