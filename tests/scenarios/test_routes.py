"""Routes: geometry, CSV validation, the trace built from the road, the built-in roads."""

from __future__ import annotations

import math

import numpy as np
import pytest

from otd_gym.scenarios.routes import BUILTIN_ROUTES, Route, load_route, random_route, speed_trace


def circle(radius: float = 50.0) -> Route:
    length = 2 * math.pi * radius
    s = np.array([0.0, length])
    return Route("circle", s, np.full(2, 1.0 / radius), speed_limit_kmh=np.full(2, 50.0))


def test_constant_curvature_closes_a_circle():
    g = circle(50.0).geometry(ds=0.1)
    assert g["psi"][-1] == pytest.approx(2 * math.pi, rel=1e-9)
    assert abs(g["x"][-1]) < 1e-3 and abs(g["y"][-1]) < 1e-3
    assert g["y"].max() == pytest.approx(100.0, rel=1e-4)  # positive curvature turns left: y up to 2 R


def test_grade_integrates_to_elevation():
    s = np.array([0.0, 1000.0])
    r = Route("climb", s, np.zeros(2), grade_pct=np.full(2, 4.0), speed_limit_kmh=np.full(2, 50.0))
    assert r.geometry(1.0)["z"][-1] == pytest.approx(1000.0 * math.sin(math.atan(0.04)), rel=1e-9)


def _csv(tmp_path, text: str):
    f = tmp_path / "road.csv"
    f.write_text(text)
    return f


@pytest.mark.parametrize("text, match", [
    ("distance_m,mu\n0,0.8\n10,0.8\n", r"line 1: missing column curvature_1pm; required: distance_m, curvature_1pm"),
    ("distance_m,curvature_1pm\n0,0\n10,nan\n", r"line 3: curvature_1pm = nan; allowed: a finite number"),
    ("distance_m,curvature_1pm\n0,0\n10,0\n10,0\n", r"line 4: distance_m = 10.0 does not increase"),
    ("distance_m,curvature_1pm\n0,0\n10,0.25\n", r"line 3: curvature_1pm = 0.25; allowed: \|curvature_1pm\| <= 0.2"),
    ("distance_m,curvature_1pm,mu\n0,0,0.8\n10,0,1.5\n", r"line 3: mu = 1.5; allowed: mu in \(0, 1.2\]"),
    ("distance_m,curvature_1pm,mu\n0,0,0\n10,0,0.8\n", r"line 2: mu = 0.0; allowed"),
    ("distance_m,curvature_1pm,grade_pct\n0,0,0\n10,0,-31\n", r"line 3: grade_pct = -31.0; allowed: grade_pct within"),
    ("distance_m,curvature_1pm,slope\n0,0,0\n10,0,1\n", r"unknown column\(s\) slope"),
    ("distance_m,curvature_1pm\n0,0\n10,abc\n", r"line 3: curvature_1pm = 'abc'; allowed: a number"),
])
def test_bad_csv_is_a_named_error(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        Route.from_csv(_csv(tmp_path, text))


def test_csv_round_trip_and_missing_limit_error(tmp_path):
    r = Route.from_csv(_csv(tmp_path, "distance_m,curvature_1pm,mu\n0,0,0.8\n100,0.01,0.5\n"))
    assert r.length_m == 100.0 and r.at("mu", 50.0) == pytest.approx(0.65)
    with pytest.raises(ValueError, match="no speed_limit_kmh column and no cycle"):
        speed_trace(r)


def _trace_on_road(route: Route, **kw):
    cyc = speed_trace(route, **kw)
    t, v = cyc.time_s, cyc.speed_kmh / 3.6
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return cyc, t, v, s


@pytest.mark.parametrize("name", sorted(BUILTIN_ROUTES))
def test_trace_keeps_the_limits_and_covers_the_road(name):
    route = load_route(name)
    cyc, t, v, s = _trace_on_road(route, ay_comfort=2.0, accel=1.0, decel=1.5)
    assert s[-1] == pytest.approx(route.length_m, rel=5e-3)
    kappa = np.abs(route.at("curvature_1pm", s))
    assert np.all(v**2 * kappa <= 2.0 * 1.02 + 1e-9)  # the curvature limit (2 % for the grids)
    limit = np.interp(s, route.distance_m[route.speed_limit_kmh > 0], route.speed_limit_kmh[route.speed_limit_kmh > 0])
    assert np.all(v * 3.6 <= limit + 0.5)
    a = np.diff(v) / np.diff(t)
    assert a.max() <= 1.0 * 1.05 and a.min() >= -1.5 * 1.05
    assert v[0] == 0.0 and v[-1] == 0.0


def test_stops_dwell_at_rest():
    route = load_route("urban")
    n_stops = int(np.sum((route.speed_limit_kmh == 0) & (route.distance_m > 0)))
    assert n_stops >= 2
    cyc, t, v, s = _trace_on_road(route, stop_s=5.0, start_s=2.0)
    still = v < 1e-6
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]]))))[::2] * 0.1
    assert np.sum(runs >= 5.0 - 0.15) >= n_stops


def test_builtin_roads_are_the_families_they_claim():
    urban, rural, motorway = (load_route(n) for n in ("urban", "rural", "motorway"))
    k = np.abs(urban.curvature_1pm[np.abs(urban.curvature_1pm) > 0.01])
    assert k.size and np.all((1 / k >= 12 - 1e-9) & (1 / k <= 25 + 1e-9))
    assert set(urban.speed_limit_kmh) == {0.0, 50.0}
    radii = 1 / np.abs(rural.curvature_1pm[np.abs(rural.curvature_1pm) > 1e-6])
    assert radii.min() >= 80 - 1e-9 and radii.max() <= 400 + 1e-6
    assert set(rural.speed_limit_kmh) <= {70.0, 80.0, 100.0}
    assert rural.mu.min() < 0.8 and np.abs(rural.grade_pct).max() <= 6.0 and np.abs(rural.grade_pct).max() > 1.0
    assert set(motorway.speed_limit_kmh) <= {120.0, 130.0}
    assert (1 / np.abs(motorway.curvature_1pm[np.abs(motorway.curvature_1pm) > 1e-9])).min() > 500


def test_random_routes_are_seeded_and_new():
    a = random_route(np.random.default_rng(7))
    b = random_route(np.random.default_rng(7))
    c = random_route(np.random.default_rng(8))
    assert np.array_equal(a.distance_m, b.distance_m) and np.array_equal(a.curvature_1pm, b.curvature_1pm)
    assert not (a.distance_m.size == c.distance_m.size and np.array_equal(a.curvature_1pm, c.curvature_1pm))
    for name in BUILTIN_ROUTES:
        r = load_route(name)
        assert not (r.distance_m.size == a.distance_m.size and np.allclose(r.distance_m, a.distance_m))


def test_unknown_route_lists_what_is_allowed():
    with pytest.raises(ValueError, match=r"route = 'nowhere'; allowed: \['motorway', 'rural', 'urban'\], 'random'"):
        load_route("nowhere")


def test_random_roads_build_for_every_seed():
    """Every seed gives a road (a rural bend shorter than its 30 m clothoids, e.g. seed 279:
    81.6 m radius over 20.8 degrees, takes half its length as transitions instead of
    raising at reset)."""
    from otd_gym.scenarios.routes import random_route

    for seed in range(1000):
        r = random_route(np.random.default_rng(seed))
        assert np.all(np.diff(r.distance_m) > 0) and np.all(np.abs(r.curvature_1pm) <= 0.2)
    assert random_route(np.random.default_rng(279)).name == "random_rural"
