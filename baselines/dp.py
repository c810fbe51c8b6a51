"""``dp (oracle)``: the least-energy speed profile inside the tolerance band, replayed with OTD.

An ORACLE, not a controller a car could run: it knows the whole speed trace in advance.
On binding to a cycle env it solves (or loads from the disk cache) the dynamic programme
of :mod:`otd_gym.control.quasistatic` for the episode's trace: the speed profile that
minimises the battery energy of the quasi-static longitudinal model (road load, effective
mass, the economy split over the four motors, their envelopes and loss map, regeneration
limits) while staying inside the trace's UNECE R83 band (+-2 km/h, +-1 s, shrunk by
``margin_kmh``) and ending at the trace's distance. It then drives that profile in the
full 7-DOF plant: every step it shifts the driver's target speed (``EnvCore.v_offset``,
as the residual "speed" mode does; the trace, its band and the metrics keep the
reference) and returns the OTD's action (:class:`baselines.otd.OTD`) for the driver's
demand. What the plant measures is the replay's energy.

Target shift (the driver of :mod:`otd_gym.control.driver`)
----------------------------------------------------------
The driver's demand for the step after index ``k + 1`` is, per unit ``r_w m_eq`` and
without the road-load feedforward,

    ``a_ref + K_p e + K_i (I + e dt)``,   ``e = v_ref(k+1) + v_o - u``,
    ``a_ref = (v_ref(k+1+L) - v_ref(k+1)) / t_L``  (its lookahead ``t_L = L dt``),

so a plain shift ``v_o = v_dp - v_ref`` would keep the trace's feedforward ``a_ref`` and
the integrator's memory of the trace. The shift is chosen so that the demand equals that
of a driver of the profile itself,

    ``a_dp + K_p (v_dp(k+1) - u) + K_i J``,
    ``a_dp = (v_dp(k+2) - v_dp(k+1)) / dt``,  ``J = int (v_dp - u) dt``,

which gives exactly (``u`` cancels)

    ``v_o = v_dp(k+1) - v_ref(k+1) + [a_dp - a_ref + K_i (J - I)] / (K_p + K_i dt)``.

The driver ignores the shift while the trace stands still now or at its lookahead (it
holds the car); the profile is at rest there too.

Inside a coast arc of the profile (all motors idle on the coast-down, at no battery energy)
the agent returns the zero action instead of the OTD's (an allocation of a zero demand): the
driver's demand there is small but never exactly 0, and any nonzero demand would energise
a motor pair. The shift is still written, so the driver's first demand after the arc aims
at the profile; the integral ``J`` only runs while driving.

Cache
-----
Solutions are stored as ``<key>.npz`` under ``cache`` (default ``$OTD_GYM_CACHE/dp`` or
``~/.cache/otd_gym/dp``), the key a hash of the trace, the control step, the grid and
options, the vehicle and the motor tables (:func:`otd_gym.control.quasistatic.problem_key`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from otd_gym import metrics as M
from otd_gym.control import quasistatic as Q
from otd_gym.envs import core as C
from otd_gym.physics import vehicle as V


def default_cache_dir() -> Path:
    """``$OTD_GYM_CACHE/dp`` when the variable is set, else ``~/.cache/otd_gym/dp``."""
    root = os.environ.get("OTD_GYM_CACHE")
    return (Path(root) if root else Path.home() / ".cache" / "otd_gym") / "dp"


def solve(v_ref: np.ndarray, control_dt: float, vehicle: Any = None, motor: Any = None, regen: bool = True,
          **options: float) -> Q.DPSolution:
    """:func:`otd_gym.control.quasistatic.solve_band` inside the trace's regulation band
    (:func:`otd_gym.metrics.tolerance_band`: +-2 km/h, +-1 s, as the env's metrics judge it)."""
    v_ref = np.asarray(v_ref, float)
    lo, hi = M.tolerance_band(v_ref, float(control_dt))
    return Q.solve_band(v_ref, lo, hi, control_dt, vehicle, motor, regen, **options)


def _trace_envs() -> list[str]:
    """Registered otd_gym ids whose scenario is a speed trace (a drive cycle)."""
    from gymnasium.envs.registration import registry

    return sorted(i for i, spec in registry.items()
                  if i.startswith("otd_gym/") and str(spec.entry_point).endswith(":make_cycle"))


class DP:
    """The ``dp (oracle)`` agent (module docstring).

    Parameters
    ----------
    env : the env to act on (rebound by :meth:`bind`; may be None until then)
    dv_kmh, dt_s, margin_kmh, distance_target, coast_s : the DP's speed and time steps, the
        band's shrink, the aimed distance error and the longest coast arc
        (:func:`otd_gym.control.quasistatic.solve`; checked here)
    cache : a folder for the solutions, True for :func:`default_cache_dir`, or False
    """

    name = "dp (oracle)"
    oracle = True

    def __init__(self, env: Any = None, *, dv_kmh: float = 0.125, dt_s: float = 0.5,
                 margin_kmh: float = 0.1, distance_target: float = 0.0, coast_s: float = 20.0,
                 cache: bool | str | Path = True) -> None:
        self.options = Q.check_options(dv_kmh=dv_kmh, dt_s=dt_s, margin_kmh=margin_kmh,
                                       distance_target=distance_target, coast_s=coast_s)
        if cache is True:
            self.cache_dir: Path | None = default_cache_dir()
        elif cache is False or cache is None:
            self.cache_dir = None
        elif isinstance(cache, (str, Path)):
            self.cache_dir = Path(cache)
        else:
            raise ValueError(f"cache = {cache!r}; allowed: True, False or a folder path")
        self.env: Any = None
        self.core: C.EnvCore | None = None
        self.otd: Any = None
        self.solutions: list[Q.DPSolution | None] = []
        self._keys: list[str | None] = []
        self._memo: dict[str, Q.DPSolution] = {}
        self._j = np.zeros(0)
        self._fp: list[bytes | None] = []
        if env is not None:
            self.bind(env)

    # -- binding and solving --------------------------------------------------------------
    def bind(self, env: Any) -> None:
        """Act on ``env``: its core gets the target shifts; the OTD reads its observations.
        Raises ValueError for an env without a speed trace."""
        from baselines.otd import OTD

        base = getattr(env, "unwrapped", env)
        task = getattr(base, "task", None)
        if task is None or getattr(task, "manoeuvre", None) is not None or not hasattr(base, "core"):
            spec = getattr(base, "spec", None) or getattr(env, "spec", None)
            name = spec.id if spec is not None else type(base).__name__
            raise ValueError(
                f"dp (oracle): env {name!r} has no speed trace (its scenario is "
                f"{type(getattr(task, 'manoeuvre', None) or task).__name__}); a speed trace is "
                f"required; allowed: {', '.join(_trace_envs())}")
        self.env = env
        self.core = base.core
        self.otd = OTD(env)
        n = self.core.n
        self.solutions = [None] * n
        self._keys = [None] * n
        self._fp = [None] * n
        self._j = np.zeros(n)

    def _key(self, k: int) -> tuple[str, np.ndarray]:
        core = self.core
        v_ref = core.vref[k, : int(core.length[k]) + 1].copy()
        cfg = core.cfg
        return Q.problem_key(v_ref, cfg.control_dt, cfg.vehicle, cfg.motor, cfg.regen, **self.options), v_ref

    def _fingerprint(self, k: int) -> bytes:
        """A cheap identity of car ``k``'s trace (its length and every 97th sample), checked
        every step; the full hash is taken only when it changes."""
        n = int(self.core.length[k])
        return n.to_bytes(8, "little") + self.core.vref[k, : n + 1 : 97].tobytes()

    def current(self, k: int) -> Q.DPSolution:
        """Car ``k``'s solution, re-derived (full hash) at an episode's start and whenever
        its trace's fingerprint changed."""
        fp = self._fingerprint(k)
        sol = self.solutions[k]
        if sol is None or fp != self._fp[k] or int(self.core.kidx[k]) == 0:
            sol = self.solution(k)
            self._fp[k] = fp
        return sol

    def solution(self, k: int = 0) -> Q.DPSolution:
        """The DP solution of car ``k``'s current trace (solved, or from memory / disk)."""
        key, v_ref = self._key(k)
        if self._keys[k] == key and self.solutions[k] is not None:
            return self.solutions[k]
        sol = self._memo.get(key) or self._load(key)
        if sol is None:
            cfg = self.core.cfg
            sol = solve(v_ref, cfg.control_dt, cfg.vehicle, cfg.motor, cfg.regen, **self.options)
            self._store(key, sol)
        self._memo[key] = sol
        self.solutions[k], self._keys[k] = sol, key
        return sol

    _FIELDS = ("t", "v", "v_ref", "lo", "hi", "coast")
    _SCALARS = ("energy_J", "energy_ref_J", "distance_m", "distance_ref_m", "lam", "solve_s", "dv_kmh",
                "dt_s", "margin_kmh")

    def _path(self, key: str) -> Path | None:
        return None if self.cache_dir is None else self.cache_dir / f"{key}.npz"

    def _load(self, key: str) -> Q.DPSolution | None:
        path = self._path(key)
        if path is None or not path.is_file():
            return None
        try:
            with np.load(path) as z:
                return Q.DPSolution(**{f: z[f].copy() for f in self._FIELDS},
                                    **{s: float(z[s]) for s in self._SCALARS})
        except (OSError, KeyError, ValueError):
            return None  # a damaged or foreign file: solve again (and overwrite it)

    def _store(self, key: str, sol: Q.DPSolution) -> None:
        path = self._path(key)
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, **{f: getattr(sol, f) for f in self._FIELDS},
                 **{s: np.float64(getattr(sol, s)) for s in self._SCALARS})
        os.replace(tmp, path)  # atomic: a concurrent reader sees the old file or the new one

    # -- acting ---------------------------------------------------------------------------
    def coasting(self, k: int) -> bool:
        """Whether car ``k``'s coming control step lies in one of the profile's coast arcs."""
        sol = self.current(k)
        t = int(self.core.kidx[k]) * self.core.cp[C.CP_DT]
        step = int(np.searchsorted(sol.t, t + 1e-9, side="right")) - 1
        return bool(0 <= step < sol.coast.size and sol.coast[step])

    def target_shift(self, k: int) -> float:
        """The driver's target shift [m/s] for car ``k``'s next demand (module docstring)."""
        core = self.core
        cp, dv = core.cp, core.dv
        dt = cp[C.CP_DT]
        kidx = int(core.kidx[k])
        if kidx == 0:
            self._j[k] = 0.0
        sol = self.current(k)
        st = core.state[k]
        n_col = core.vref.shape[1] - 1
        k1 = min(kidx + 1, n_col)
        look = int(cp[C.CP_LOOK])
        vr1 = core.vref[k, k1]
        vr_ahead = core.vref[k, min(k1 + look, n_col)]
        t_now = kidx * dt
        v_now = float(sol.speed_at(t_now))
        if vr1 <= 0.0 or vr_ahead <= 0.0:
            self._j[k] = 0.0  # the driver holds the car on the trace (and resets its integrator)
            return 0.0
        if not self.coasting(k):  # a coast is open loop: the integral follows the driven parts
            self._j[k] += (v_now - st[V.S_U]) * dt
        v1, v2 = (float(x) for x in sol.speed_at(np.array([t_now + dt, t_now + 2 * dt])))
        kp, ki = dv[2], dv[3]
        a_dp = (v2 - v1) / dt
        a_ref = (vr_ahead - vr1) / cp[C.CP_LOOK_S]
        integ = st[C.C_DRV_I]
        return v1 - vr1 + (a_dp - a_ref + ki * (self._j[k] - integ)) / (kp + ki * dt)

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Set every car's target shift, then return the OTD's action(s) for ``obs`` (zero,
        all motors idle, for a car inside a coast arc of its profile)."""
        if self.core is None:
            raise RuntimeError("dp (oracle): bind(env) first (or construct DP(env))")
        idle = np.zeros(self.core.n, np.bool_)
        for k in range(self.core.n):
            self.core.v_offset[k] = self.target_shift(k)
            idle[k] = self.coasting(k)
        action, state = self.otd.predict(obs)
        if idle.any():
            action = np.array(action, copy=True)
            if action.ndim == 1:
                action[:] = 0.0
            else:
                action[idle] = 0.0
        return action, state


__all__ = ["DP", "default_cache_dir", "solve"]
