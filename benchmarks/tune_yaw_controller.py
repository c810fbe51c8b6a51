"""Tuning procedure of the LQR yaw-moment controller (run once; the result is fixed).

    python benchmarks/tune_yaw_controller.py

Procedure: on the dry lane change (mu = 0.8, 40 km/h, the paper's Fig. 15 case) run the
real-time OTD with every weight set of the grid below and rank by
``yaw_rate_rmse + 0.05 path_rmse_m`` (yaw tracking first, the path as a
tie-breaker); weight sets whose yaw moment demand stays at its limit (>= 3000 N m) for
more than 10 % of the steps, or whose demand chatters (a sign reversal of more than
1000 N m between two control steps, ever), are excluded; among the sets within 5 % of the
best score the gentlest (smallest ``q_r / r_m``, the LQR's effective gain) wins, for
robustness on the roads and speeds it is not tuned on. The winner is the
default of :class:`otd_gym.control.reference.YawControlParams`; the table printed here is
the record of that choice. The controller is not re-tuned for any other road, speed or
scenario.
"""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np

import otd_gym  # noqa: F401
from otd_gym.agent_registry import make_agent
from otd_gym.control.reference import YawControlParams, lqr_gain_table

Q_R = (1 / 0.05**2, 1 / 0.02**2, 1 / 0.01**2, 1 / 0.005**2, 1 / 0.002**2)
Q_BETA = (0.0, 1 / 0.02**2)
R_M = (1 / 500.0**2, 1 / 1500.0**2, 1 / 4000.0**2, 1 / 10000.0**2)
M_SAT = 3000.0  # [N m] 95 % of the motors' yaw-moment limit at 40 km/h (3150 N m)


def run(ctrl: YawControlParams, mu: float = 0.8) -> dict[str, float]:
    env = gym.make("otd_gym/EVLaneChange-v0", mu=mu)
    core = env.unwrapped.core
    core.gains = np.ascontiguousarray(lqr_gain_table(core.refv, ctrl, core.cfg.control_dt))
    agent = make_agent("otd", env)
    obs, _ = env.reset(seed=0)
    sat = 0
    flips = 0
    n = 0
    m_prev = 0.0
    while True:
        obs, _, te, tr, info = env.step(agent.predict(obs)[0])
        m = info["yaw_moment_demand_Nm"]
        sat += abs(m) >= M_SAT
        flips += (m * m_prev < 0) and abs(m - m_prev) > 1000.0
        m_prev = m
        n += 1
        if te or tr:
            break
    em = info["episode_metrics"]
    return {"yaw": em["yaw_rate_rmse"], "path": em["path_rmse_m"], "sat": sat / n, "chatter": flips / n,
            "energy": em["energy_kJ"], "beta": em["max_abs_sideslip_rad"]}


def main() -> None:
    rows = []
    for qr, qb, rm in itertools.product(Q_R, Q_BETA, R_M):
        ctrl = YawControlParams(q_beta=qb, q_r=qr, r_m=rm)
        res = run(ctrl)
        score = res["yaw"] + 0.05 * res["path"]
        rows.append((score, qr, qb, rm, res))
    rows.sort(key=lambda r: r[0])
    print(f"{'q_r':>9} {'q_beta':>9} {'r_m':>10} {'yaw_rmse':>9} {'path_m':>7} {'sat':>5} {'chat':>5} "
          f"{'E_kJ':>6} {'score':>7}")
    for score, qr, qb, rm, res in rows:
        print(f"{qr:9.0f} {qb:9.0f} {rm:10.3g} {res['yaw']:9.5f} {res['path']:7.3f} {res['sat']:5.2f} "
              f"{res['chatter']:5.3f} {res['energy']:6.2f} {score:7.4f}")
    ok = [r for r in rows if r[4]["sat"] <= 0.10 and r[4]["chatter"] == 0.0] or rows
    # among the sets within 5 % of the best score, the gentlest (smallest q_r / r_m)
    near = [r for r in ok if r[0] <= 1.05 * ok[0][0]]
    best = min(near, key=lambda r: (r[1] / r[3], r[2]))
    print(f"\nchosen: q_r={best[1]:.6g} q_beta={best[2]:.6g} r_m={best[3]:.6g}")
    d = YawControlParams()
    print(f"current default: q_r={d.q_r:.6g} q_beta={d.q_beta:.6g} r_m={d.r_m:.6g}")


if __name__ == "__main__":
    main()
