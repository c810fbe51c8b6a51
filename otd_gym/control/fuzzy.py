"""Fuzzy weight ``w`` between stability and economy (paper §4.3; ``shared/spec/PAPER.md`` §7).

The OTD minimises ``J = w Js + (1 - w) Je`` (paper eq. 26) with ``w`` from a Mamdani
fuzzy controller:

* inputs ``x1 = |beta / beta_max|`` (sideslip) and ``x2 = |a_y / a_y,max|`` (lateral
  acceleration), with ``beta_max = 10 deg - 7 deg v^2 / (40 m/s)^2`` (eq. 27) and
  ``a_y,max = mu 8 m/s^2`` (eq. 28). Inputs beyond the normalised universe are clipped to
  ``[0, 1]`` (a car past its limit gets the same, maximal, stability weight as one at it);
* five terms Z, PS, PM, PB, P on each input: evenly spaced triangles with centres 0, .25,
  .5, .75, 1 and half-width .25 (the end terms are half triangles: the inputs stop at 0 and
  1). The output terms are full triangles with the same centres on the universe
  ``[-0.25, 1.25]`` [decision], so that a rule centre gives exactly its term's centre and
  ``w`` spans [0, 1]: ``w = 0`` (pure economy) when the car is far from its limits, as
  the paper's "economy mode is only active when the vehicle is stable" asks, and ``w = 1``
  at the limit. (With half triangles on [0, 1] centroid defuzzification would keep ``w``
  in [1/12, 11/12], and 1/12 of stability weight makes the even split beat any economy
  split on a straight road: the economy gain is ~1 % of Je, the stability cost ~2x Js.)
* rules: Table 1 of the spec (rows ``x1``, columns ``x2``), AND = min, implication = min,
  aggregation = max, centroid defuzzification on a 1201-point output universe.

The controller is built once with scikit-fuzzy into a 41 x 41 table on the grid
``x = 0, 0.025, ..., 1`` (:func:`fuzzy_table`, cached) whose nodes include the 25 rule
centres, made monotone in both inputs (a documented repair of Mamdani clipping dips of
<= 0.0093, see :func:`fuzzy_table`), and evaluated online by a compiled bilinear lookup
(:func:`fuzzy_weight_lookup`). Between nodes the lookup differs from direct Mamdani
inference by < 0.01 (interpolation) plus the repair (<= 0.022).

Values at the rule centres. At ``(x1, x2)`` on a centre pair exactly one rule fires, with
strength 1, so ``w`` is the centroid of that rule's output term: Z -> 0, PS -> 0.25,
PM -> 0.5, PB -> 0.75, P -> 1. Straight driving at low sideslip has ``w = 0``.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import skfuzzy as fuzz
from numba import njit

#: Term names, in order of their centres.
TERMS = ("Z", "PS", "PM", "PB", "P")
#: Term centres on the normalised universes.
CENTRES = (0.0, 0.25, 0.5, 0.75, 1.0)

#: Rule base (spec Table 1): RULES[i][j] is the output term for x1 term i and x2 term j.
RULES: tuple[tuple[str, ...], ...] = (
    ("Z", "PS", "PS", "PM", "PM"),
    ("PS", "PS", "PM", "PM", "PB"),
    ("PM", "PM", "PM", "PB", "PB"),
    ("PB", "PB", "PB", "P", "P"),
    ("P", "P", "P", "P", "P"),
)

N_GRID = 41  # table nodes per input; (N_GRID - 1) divisible by 4 puts nodes on the centres
N_OUT = 1201  # points of the output universe (step 1/800: the term centres are nodes)

BETA_MAX_0 = math.radians(10.0)  # [rad] eq. 27 at standstill
BETA_MAX_SLOPE = math.radians(7.0)  # [rad] eq. 27 decrease at 40 m/s
BETA_MAX_V = 40.0  # [m/s] eq. 27 reference speed
BETA_MAX_FLOOR = math.radians(1.0)  # [rad] [decision] eq. 27 is <= 0 above 47.8 m/s
AY_MAX_PER_MU = 8.0  # [m/s^2] eq. 28
MU_FLOOR = 0.01  # [-] floor of mu in eq. 28 (avoids a zero a_y,max)


def term_mf(universe: np.ndarray, k: int) -> np.ndarray:
    """Membership of term ``k`` (0 = Z ... 4 = P) on ``universe`` (a triangle, skfuzzy.trimf)."""
    c = CENTRES[k]
    return fuzz.trimf(universe, [max(c - 0.25, 0.0), c, min(c + 0.25, 1.0)])


def output_universe() -> np.ndarray:
    """Discretised output universe of ``w``: ``N_OUT`` points on [-0.25, 1.25]."""
    return np.linspace(-0.25, 1.25, N_OUT)


def output_mf(universe: np.ndarray, k: int) -> np.ndarray:
    """Membership of output term ``k``: a full triangle centred on ``CENTRES[k]``."""
    c = CENTRES[k]
    return fuzz.trimf(universe, [c - 0.25, c, c + 0.25])


def _aggregate(m1: np.ndarray, m2: np.ndarray, out_mf: list[np.ndarray]) -> np.ndarray:
    """Mamdani inference: rule strength = min, implication = min, aggregation = max."""
    agg = np.zeros_like(out_mf[0])
    for i in range(5):
        for j in range(5):
            strength = min(m1[i], m2[j])
            if strength > 0.0:
                agg = np.fmax(agg, np.fmin(strength, out_mf[TERMS.index(RULES[i][j])]))
    return agg


def mamdani_weight(x1: float, x2: float) -> float:
    """Evaluate the fuzzy controller directly with scikit-fuzzy (slow; for building/tests).

    This is the raw Mamdani result, before the monotone repair of :func:`fuzzy_table`.

    Parameters
    ----------
    x1, x2 : float
        ``|beta/beta_max|`` and ``|a_y/a_y,max|``, clipped to [0, 1].

    Returns
    -------
    float
        Centroid of the aggregated output set, in [0, 1].
    """
    x1 = min(max(float(x1), 0.0), 1.0)
    x2 = min(max(float(x2), 0.0), 1.0)
    in_uni = np.linspace(0.0, 1.0, N_OUT)
    uni = output_universe()
    out_mf = [output_mf(uni, k) for k in range(5)]
    m1 = np.array([fuzz.interp_membership(in_uni, term_mf(in_uni, k), x1) for k in range(5)])
    m2 = np.array([fuzz.interp_membership(in_uni, term_mf(in_uni, k), x2) for k in range(5)])
    return float(fuzz.defuzz(uni, _aggregate(m1, m2, out_mf), "centroid"))


@lru_cache(maxsize=2)
def fuzzy_table(monotone: bool = True) -> np.ndarray:
    """The controller tabulated on the ``N_GRID x N_GRID`` grid of ``(x1, x2)`` (cached).

    Parameters
    ----------
    monotone : bool, optional
        Apply the monotone repair (default). Mamdani min-clipping with centroid
        defuzzification is not monotone: inside a block of cells whose rules all name
        the same term, clipping the (half-)triangles at partial strengths moves the
        centroid, which dips by up to 0.0093 between rule centres (e.g. to 0.903 in the
        all-P block, whose rules say 1). The spec asks for a surface rising with both
        inputs (Fig. 9), so [decision] the table is replaced by its running maximum along
        ``x1`` and then ``x2`` (the smallest table >= the raw one that is monotone in
        both). This changes no rule centre and lifts the dips by at most 0.022 (the all-P
        block becomes exactly 1, as its rules say). ``monotone=False`` gives the raw
        Mamdani table.

    Returns
    -------
    ndarray, shape (N_GRID, N_GRID)
        ``w`` at ``x1 = i / (N_GRID - 1)`` (rows) and ``x2 = j / (N_GRID - 1)`` (columns).
        Read-only.
    """
    grid = np.linspace(0.0, 1.0, N_GRID)
    uni = output_universe()
    out_mf = [output_mf(uni, k) for k in range(5)]
    mem = np.array([term_mf(grid, k) for k in range(5)]).T  # (N_GRID, 5), nodes exact
    table = np.empty((N_GRID, N_GRID))
    for a in range(N_GRID):
        for b in range(N_GRID):
            table[a, b] = fuzz.defuzz(uni, _aggregate(mem[a], mem[b], out_mf), "centroid")
    if monotone:
        table = np.maximum.accumulate(np.maximum.accumulate(table, axis=0), axis=1)
    table.setflags(write=False)
    return table


@njit(cache=True)
def fuzzy_weight_lookup(table: np.ndarray, x1: float, x2: float) -> float:
    """Bilinear lookup of :func:`fuzzy_table` at ``(x1, x2)``, inputs clipped to [0, 1].

    Parameters
    ----------
    table : ndarray, shape (n, n)
        From :func:`fuzzy_table`.
    x1, x2 : float
        ``|beta/beta_max|`` and ``|a_y/a_y,max|`` (absolute values are taken).

    Returns
    -------
    float
        Weight ``w`` of the stability objective in eq. 26.
    """
    n1 = table.shape[0]
    n2 = table.shape[1]
    f1 = min(abs(x1), 1.0) * (n1 - 1)
    f2 = min(abs(x2), 1.0) * (n2 - 1)
    i = min(int(f1), n1 - 2)
    j = min(int(f2), n2 - 2)
    a = f1 - i
    b = f2 - j
    return ((1 - a) * (1 - b) * table[i, j] + a * (1 - b) * table[i + 1, j]
            + (1 - a) * b * table[i, j + 1] + a * b * table[i + 1, j + 1])


@njit(cache=True)
def beta_max(speed: float) -> float:
    """Sideslip limit of eq. (27) [rad]: ``10 deg - 7 deg v^2 / (40 m/s)^2``.

    Floored at ``BETA_MAX_FLOOR`` = 1 deg [decision]: the formula reaches 0 at 47.8 m/s.

    Parameters
    ----------
    speed : float
        CoG speed ``v`` [m/s] (sign ignored).
    """
    r = speed / BETA_MAX_V
    return max(BETA_MAX_0 - BETA_MAX_SLOPE * r * r, BETA_MAX_FLOOR)


@njit(cache=True)
def ay_max(mu: float) -> float:
    """Lateral-acceleration limit of eq. (28) [m/s^2]: ``mu 8 m/s^2`` (mu floored at 0.01)."""
    return max(mu, MU_FLOOR) * AY_MAX_PER_MU


@njit(cache=True)
def fuzzy_weight_nb(table: np.ndarray, beta: float, ay: float, speed: float,
                    mu: float) -> float:
    """Compiled :func:`fuzzy_weight` with the table passed in (for the online controller)."""
    return fuzzy_weight_lookup(table, abs(beta) / beta_max(speed), abs(ay) / ay_max(mu))


def fuzzy_weight(beta: float, ay: float, speed: float, mu: float) -> float:
    """Weight ``w`` of the stability objective (paper §4.3, eqs. 26-28).

    Parameters
    ----------
    beta : float
        Sideslip angle at the CoG [rad].
    ay : float
        Lateral acceleration [m/s^2].
    speed : float
        CoG speed [m/s] (for ``beta_max``, eq. 27).
    mu : float
        Road friction coefficient [-] (for ``a_y,max``, eq. 28).

    Returns
    -------
    float
        ``w`` in [0, 1] (see the module docstring), rising with ``|beta|`` and ``|a_y|``.
    """
    return float(fuzzy_weight_nb(fuzzy_table(), float(beta), float(ay), float(speed),
                                 float(mu)))
