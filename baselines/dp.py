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

Preview (``horizon_s = H``): the e-horizon reference, no oracle
---------------------------------------------------------------
``DP(env, horizon_s=H)`` (``--agent dp --agent-kwargs horizon_s=20``) is a receding-horizon
DP that knows the trace only as far as a car with an ``H`` s look-ahead would: the part
already driven and the next ``H`` s. Every ``replan_s`` (default 1 s, rounded down to whole
DP steps) at time ``t_r`` it solves the same programme (the same grid, tables, coast arcs
and band, :func:`otd_gym.control.quasistatic.solve_grid`) on the window ``[t_r, t_r + H]``:

* it starts from its own previous plan's speed at ``t_r`` (the trace's first speed at the
  start), to the nearest node;
* it ends on the trace's speed at ``t_r + H`` (the nearest node);
* the band is the regulation band of the trace known at ``t_r`` (within the last second of
  the window it is computed as if the trace held its speed after ``t_r + H``), shrunk by
  ``margin_kmh``;
* the distance constraint of the whole-trace dp, on the window: the price is bisected so
  that the window ends where the trace is at ``t_r + H``, ``(1 + distance_target)`` times
  the trace's distance from its start, less the distance its plans have covered up to
  ``t_r`` (so a lag is made up within the window);
* where the window reaches the trace's end it ends there, as the whole-trace dp does.

The plan is driven (target shift, coast arcs) exactly as the oracle's profile is, until the
next replan. A plan whose window already reached the trace's end is not replanned: nothing
new can be learnt, and the quasi-static model drives its own plan exactly, so the rest of
an optimal plan is the optimal plan of the rest (Bellman). Hence ``H`` at least the trace's
length gives the whole-trace dp, to the bit. ``horizon_s`` is a number in [2, 36000] s; the
cache is not used. Its label is ``dp (preview H s)``, ``oracle`` is False and
``preview_s = H`` (``evaluate`` marks it ``[preview H s]`` in its tables).

Cache
-----
Solutions are stored as ``<key>.npz`` under ``cache`` (default ``$OTD_GYM_CACHE/dp`` or
``~/.cache/otd_gym/dp``), the key a hash of the trace, the control step, the grid and
options, the vehicle and the motor tables (:func:`otd_gym.control.quasistatic.problem_key`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from otd_gym import metrics as M
from otd_gym.cache import cache_root, save_npz_atomic
from otd_gym.control import quasistatic as Q
from otd_gym.control.economy import economy_split
from otd_gym.envs import core as C
from otd_gym.physics import vehicle as V


def default_cache_dir() -> Path:
    """``$OTD_GYM_CACHE/dp`` when the variable is set, else ``~/.cache/otd_gym/dp``
    (:func:`otd_gym.cache.cache_root`)."""
    return cache_root() / "dp"


def solve(v_ref: np.ndarray, control_dt: float, vehicle: Any = None, motor: Any = None, regen: bool = True,
          **options: float) -> Q.DPSolution:
    """:func:`otd_gym.control.quasistatic.solve_band` inside the trace's regulation band
    (:func:`otd_gym.metrics.tolerance_band`: +-2 km/h, +-1 s, as the env's metrics judge it)."""
    v_ref = np.asarray(v_ref, float)
    lo, hi = M.tolerance_band(v_ref, float(control_dt))
    return Q.solve_band(v_ref, lo, hi, control_dt, vehicle, motor, regen, **options)


def _number(value: Any) -> float:
    """``value`` as a finite float, else NaN (a bool is no number)."""
    if isinstance(value, bool):
        return math.nan
    try:
        v = float(value)
    except (TypeError, ValueError):
        return math.nan
    return v if math.isfinite(v) else math.nan


@dataclass(eq=False)
class _Preview:
    """A preview agent's plan of one car: the window solution ``sol`` (episode times), its
    start step ``k0`` and the distance covered before it ``d0`` [m], the distance at each
    node ``d_cum`` [m], whether the window reached the trace's end, the known trace it was
    made from when ``k0 == 0`` (``key0``), and the last control step that read it."""

    sol: Q.DPSolution
    k0: int
    d0: float
    d_cum: np.ndarray
    to_end: bool
    key0: bytes
    k_seen: int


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
        (the whole-trace oracle's; a preview agent does not cache)
    horizon_s : None (default): the whole-trace oracle; a number of seconds in [2, 36000]:
        the receding-horizon preview agent that knows the next ``horizon_s`` of the trace
        (module docstring)
    replan_s : the preview agent's replan period [s], in (0, 1], rounded down to whole DP
        steps (``dt_s <= replan_s`` is required)
    """

    name = "dp (oracle)"
    oracle = True
    preview_s: float | None = None

    #: the allowed range of ``horizon_s`` [s] and of ``replan_s`` [s]
    HORIZON_RANGE = (2.0, 36000.0)
    REPLAN_RANGE = (0.0, 1.0)

    def __init__(self, env: Any = None, *, dv_kmh: float = 0.125, dt_s: float = 0.5,
                 margin_kmh: float = 0.1, distance_target: float = 0.0, coast_s: float = 20.0,
                 cache: bool | str | Path = True, horizon_s: float | None = None,
                 replan_s: float = 1.0) -> None:
        self.options = Q.check_options(dv_kmh=dv_kmh, dt_s=dt_s, margin_kmh=margin_kmh,
                                       distance_target=distance_target, coast_s=coast_s)
        if horizon_s is not None:
            lo, hi = self.HORIZON_RANGE
            h = _number(horizon_s)
            if not (lo <= h <= hi):
                raise ValueError(f"dp: horizon_s = {horizon_s!r}; allowed: a number of seconds in [{lo:g}, "
                                 f"{hi:g}] (the look-ahead of the trace), or none for the whole-trace oracle")
            r = _number(replan_s)
            if not (self.REPLAN_RANGE[0] < r <= self.REPLAN_RANGE[1]):
                raise ValueError(f"dp: replan_s = {replan_s!r}; allowed: a number of seconds in "
                                 f"({self.REPLAN_RANGE[0]:g}, {self.REPLAN_RANGE[1]:g}]")
            if self.options["dt_s"] > r + 1e-9:
                raise ValueError(f"dp: dt_s = {dt_s!r} with horizon_s: the plan is replanned every "
                                 f"replan_s = {r:g} s on whole DP steps; allowed: dt_s <= replan_s")
            self.horizon_s: float | None = h
            self.replan_s = r
            self.preview_s = h
            self.oracle = False
            self.name = f"dp (preview {h:g} s)"
        else:
            self.horizon_s = None
            self.replan_s = float(replan_s)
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
        self._pv: list[_Preview | None] = [None] * n
        self._tables: Q.DPTables | None = None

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
        its trace's fingerprint changed; with ``horizon_s``, its current plan
        (:meth:`plan`)."""
        if self.horizon_s is not None:
            return self.plan(k)
        fp = self._fingerprint(k)
        sol = self.solutions[k]
        if sol is None or fp != self._fp[k] or int(self.core.kidx[k]) == 0:
            sol = self.solution(k)
            self._fp[k] = fp
        return sol

    def solution(self, k: int = 0) -> Q.DPSolution:
        """The DP solution of car ``k``'s current trace (solved, or from memory / disk)."""
        if self.horizon_s is not None:
            raise RuntimeError(f"{self.name}: solution() is the whole-trace oracle's; a preview agent "
                               "has plans (plan(k))")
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
        save_npz_atomic(path, **{f: getattr(sol, f) for f in self._FIELDS},
                        **{s: np.float64(getattr(sol, s)) for s in self._SCALARS})

    # -- preview (receding horizon) ---------------------------------------------------------
    def _grid(self) -> tuple[int, float, int, int]:
        """``(sub, dt, n_h, n_r)``: control steps per DP step, the DP step [s], the window and
        the replan period in DP steps."""
        cdt = float(self.core.cfg.control_dt)
        sub = max(1, int(round(self.options["dt_s"] / cdt)))
        dt = sub * cdt
        n_h = max(1, int(round(float(self.horizon_s) / dt)))
        n_r = max(1, int(math.floor(self.replan_s / dt + 1e-9)))
        return sub, dt, n_h, n_r

    def _known(self, k: int, k_r: int) -> tuple[np.ndarray, int, bool]:
        """What car ``k`` knows of its trace at control step ``k_r``: the samples up to
        ``t_r + H`` (or the trace's end, if it comes first), their last index, and whether
        that is the end."""
        sub, _, n_h, _ = self._grid()
        length = int(self.core.length[k])
        k_e = k_r + n_h * sub
        to_end = k_e >= length
        k_e = min(k_e, length)
        return self.core.vref[k, : k_e + 1], k_e, to_end

    def _window_tables(self, n_nodes: int) -> Q.DPTables:
        """The trace-independent tables, grown (by a quarter more) when a window needs
        faster nodes; their entries do not depend on the size."""
        tab = self._tables
        if tab is None or tab.n_nodes < n_nodes:
            cfg = self.core.cfg
            sub, _, _, _ = self._grid()
            car = Q.QuasiStaticCar.from_params(cfg.vehicle, cfg.regen)
            economy = tab.economy if tab is not None else economy_split(cfg.motor)
            grow = n_nodes if tab is None else max(n_nodes, int(math.ceil(1.25 * tab.n_nodes)))
            tab = Q.dp_tables(car, economy, self.options["dv_kmh"] / 3.6, sub, float(cfg.control_dt),
                              self.options["coast_s"], grow)
            self._tables = tab
        return tab

    def _replan(self, k: int, k_r: int, v_start: float, d_start: float) -> _Preview:
        """Solve car ``k``'s window from control step ``k_r`` (a multiple of the DP step) at
        speed ``v_start`` [m/s], its plans having covered ``d_start`` [m] so far."""
        t0 = time.perf_counter()
        cfg = self.core.cfg
        cdt = float(cfg.control_dt)
        sub, dt, _, _ = self._grid()
        opts = self.options
        v_known, k_e, to_end = self._known(k, k_r)
        v_known = np.asarray(v_known, float)
        # the band at k_r..k_e needs the trace within +-1 s of it: the known part only
        w = int(round(1.0 / cdt))
        a = max(0, k_r - w)
        lo, hi = M.tolerance_band(v_known[a:], cdt)
        v_w, lo_w, hi_w, n_k = Q.shrink_band(v_known[k_r:], lo[k_r - a:], hi[k_r - a:], sub,
                                             opts["margin_kmh"] / 3.6)
        dv = opts["dv_kmh"] / 3.6
        i0 = int(round(v_start / dv))
        i_end = int(round(v_w[-1] / dv))
        idx = np.arange(n_k + 1) * sub
        imax = np.floor(hi_w[idx] / dv + 1e-9).astype(np.int64)
        tab = self._window_tables(max(int(imax[1:-1].max()) if n_k > 1 else 0, i0, i_end) + 1)
        # where the trace is at the window's end, from its start (the whole-trace dp's nodes)
        v_all, _, _, _ = Q.shrink_band(v_known, v_known, v_known, sub, 0.0)
        nodes = v_all[:: sub][: k_r // sub + n_k + 1]
        d_trace = float(np.sum(0.5 * (nodes[:-1] + nodes[1:])) * dt)
        target = d_trace * (1.0 + opts["distance_target"]) - d_start
        what = (f"preview window {k_r * cdt:g}-{k_e * cdt:g} s, horizon_s = {self.horizon_s:g}, dv_kmh = "
                f"{opts['dv_kmh']}, dt_s = {opts['dt_s']}, margin_kmh = {opts['margin_kmh']}")
        path = Q.solve_grid(tab, v_w, lo_w, hi_w, n_k, i0, i_end, target, 2e-4, what=what, t0=k_r * cdt)
        v = path.v
        v[0] = v_start  # the plan goes on from the previous one's speed (< dv/2 from the node)
        if to_end:
            v[-1] = v_w[-1]  # the plant ends on the trace, as the whole-trace dp's
        sol = Q.DPSolution(
            t=k_r * cdt + np.arange(n_k + 1) * dt, v=v, v_ref=path.v_ref, lo=path.lo, hi=path.hi,
            coast=path.coast, energy_J=path.energy_J,
            energy_ref_J=Q.trace_energy(tab.car, tab.economy, path.v_ref, dt), distance_m=path.distance_m,
            distance_ref_m=path.distance_ref_m, lam=path.lam, solve_s=time.perf_counter() - t0,
            dv_kmh=opts["dv_kmh"], dt_s=dt, margin_kmh=opts["margin_kmh"])
        key = v_known.tobytes() if k_r == 0 else b""
        return _Preview(sol=sol, k0=k_r, d0=d_start, d_cum=path.d_cum, to_end=to_end, key0=key,
                        k_seen=k_r)

    def plan(self, k: int = 0) -> Q.DPSolution:
        """Car ``k``'s current plan (``horizon_s`` set), replanned at an episode's start and
        every ``replan_s`` until a window reaches the trace's end (module docstring). Its
        times ``t`` are the episode's."""
        if self.horizon_s is None:
            raise RuntimeError("dp (oracle): plan() is the preview agent's (horizon_s); the oracle has "
                               "solution()")
        sub, _, _, n_r = self._grid()
        kidx = int(self.core.kidx[k])
        pv = self._pv[k]
        if kidx == 0:
            # a new episode, unless this is the plan made at its start (same known trace)
            if pv is None or pv.k0 != 0 or pv.key0 != np.asarray(self._known(k, 0)[0], float).tobytes():
                pv = self._replan(k, 0, float(self.core.vref[k, 0]), 0.0)
        elif pv is None or kidx < pv.k_seen:
            # bound in mid-episode (or rewound): start at the last node, on the trace
            k_r = kidx - kidx % sub
            pv = self._replan(k, k_r, float(self.core.vref[k, k_r]), 0.0)
        elif not pv.to_end and kidx >= pv.k0 + n_r * sub:
            k_r = pv.k0 + ((kidx - pv.k0) // (n_r * sub)) * n_r * sub
            m = (k_r - pv.k0) // sub
            pv = self._replan(k, k_r, float(pv.sol.v[m]), pv.d0 + float(pv.d_cum[m]))
        pv.k_seen = kidx
        self._pv[k] = pv
        return pv.sol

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
