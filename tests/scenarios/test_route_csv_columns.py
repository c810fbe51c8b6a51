"""A route CSV names each column once: a column given twice is a named error, not the last one read."""

from __future__ import annotations

import pytest

from otd_gym.evaluate import ConfigError, make_env
from otd_gym.scenarios.routes import Route


@pytest.mark.parametrize("head,says", [
    ("distance_m,curvature_1pm,mu,mu", "line 1: column mu given more than once; allowed: each column once"),
    ("distance_m,distance_m,curvature_1pm,mu,mu", "line 1: columns distance_m, mu given more than once"),
])
def test_a_column_given_twice_is_a_named_error(tmp_path, head, says):
    n = len(head.split(","))
    path = tmp_path / "road.csv"
    path.write_text(f"{head}\n" + ",".join(["0"] * 2 + ["0.55"] * (n - 2)) + "\n"
                    + ",".join(["10"] * (n - 3) + ["0", "0.55", "0.9"]) + "\n")
    with pytest.raises(ValueError, match=says):
        Route.from_csv(path)


def test_the_env_refuses_it_too(tmp_path):
    path = tmp_path / "road.csv"
    path.write_text("distance_m,curvature_1pm,mu,speed_limit_kmh,mu\n0,0,0.55,50,0.9\n500,0,0.55,50,0.9\n")
    with pytest.raises(ConfigError, match="column mu given more than once"):
        make_env("otd_gym/EVRoute-v0", {"route": str(path)})
