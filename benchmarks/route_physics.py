"""Print the route physics figures that tests/envs/test_route_env.py asserts.

    python benchmarks/route_physics.py

* steady cornering: mean yaw rate over u / R well inside a 100 m arc at 50 km/h;
* a 4 % climb of 1000 m at 50 km/h: the extra battery energy over the flat road against
  ``m g dh / eta`` (eta: the drivetrain's efficiency on the climb, wheel energy over battery
  energy), and the work against gravity against ``m g dh``;
* a 6 % descent: the battery energy over the hill (< 0: regenerated) against ``m g dh``.

The car is driven by the ``even`` split (``otd`` gives the same physics).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

import otd_gym  # noqa: F401
from otd_gym.agent_registry import make_agent
from otd_gym.params import G
from otd_gym.physics import vehicle as V
from otd_gym.scenarios.routes import Route


def drive(route: Route, agent: str = "even", **kw: object) -> tuple:
    """Run one episode on ``route`` (env keywords ``kw``); returns the env, the infos (reset
    first) and the state rows."""
    env = gym.make("otd_gym/EVRoute-v0", route=route, **kw).unwrapped
    ag = make_agent(agent, env)
    obs, info = env.reset(seed=0)
    infos, states = [info], [env.core.state[0].copy()]
    while True:
        a, _ = ag.predict(obs, deterministic=True)
        obs, _, te, tr, info = env.step(a)
        infos.append(info)
        states.append(env.core.state[0].copy())
        if te or tr:
            return env, infos, np.array(states)


def hill(grade_pct: float) -> Route:
    s = np.array([0.0, 300.0, 300.01, 1300.0, 1300.01, 1500.0])
    return Route(f"grade{grade_pct:g}", s, np.zeros(6), grade_pct=np.array([0, 0, 1, 1, 0, 0]) * grade_pct,
                 speed_limit_kmh=np.full(6, 50.0))


def over_the_hill(grade_pct: float) -> dict[str, float]:
    env, infos, st = drive(hill(grade_pct))
    stn = np.array([i["station_m"] for i in infos])
    i1, i2 = np.searchsorted(stn, 300.01), np.searchsorted(stn, 1300.0)
    batt = st[:, V.S_E_BATT]
    wheel = batt - st[:, V.S_E_MOTOR] - st[:, V.S_E_GEAR]
    audit = env.energy_audit()
    return {"battery": batt[i2] - batt[i1], "wheel": wheel[i2] - wheel[i1],
            "gravity": st[i2, V.S_E_GRADE] - st[i1, V.S_E_GRADE], "mass": env.core.cfg.vehicle.mass,
            "residual_pct": 100 * audit["residual"] / audit["battery"]}


def main() -> int:
    radius = 100.0
    s = np.array([0.0, 200.0, 200.01, 800.0])
    road = Route("circle", s, np.array([0.0, 0.0, 1 / radius, 1 / radius]), speed_limit_kmh=np.full(4, 50.0))
    _, infos, _ = drive(road)
    st = np.array([i["station_m"] for i in infos])
    r = np.array([i["yaw_rate"] for i in infos])
    u = np.array([i["speed_mps"] for i in infos])
    arc = (st > 300.0) & (st < 700.0)
    print(f"steady cornering R = {radius:g} m at {3.6 * np.mean(u[arc]):.1f} km/h: yaw rate / (u/R) = "
          f"{np.mean(r[arc]) / (np.mean(u[arc]) / radius):.4f} (test: within 3 %)")
    flat, up, down = over_the_hill(0.0), over_the_hill(4.0), over_the_hill(-6.0)
    m = up["mass"]
    dh_up = 1000.0 * math.sin(math.atan(0.04))
    eta = up["wheel"] / up["battery"]
    extra = up["battery"] - flat["battery"]
    print(f"4 % climb, 1000 m at 50 km/h: extra battery energy {extra / 1e3:.1f} kJ vs m g dh / eta = "
          f"{m * G * dh_up / eta / 1e3:.1f} kJ (eta {eta:.3f}; ratio {extra / (m * G * dh_up / eta):.4f}, test: "
          f"within 5 %); work against gravity {up['gravity'] / 1e3:.1f} kJ vs m g dh {m * G * dh_up / 1e3:.1f} kJ")
    dh_down = 1000.0 * math.sin(math.atan(-0.06))
    print(f"6 % descent, 1000 m at 50 km/h: battery {down['battery'] / 1e3:.1f} kJ (< 0: regenerated) vs "
          f"m g dh {m * G * dh_down / 1e3:.1f} kJ")
    print("energy audit residual (battery - kinetic - potential - losses) / battery: "
          + ", ".join(f"{k} {v['residual_pct']:+.2e} %" for k, v in (("flat", flat), ("climb", up), ("descent", down))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
