"""Economy torque allocation (paper §4.2, eqs. 22-28; ``shared/spec/PAPER.md`` §6).

The economy objective (22) is the battery-side input power of the four motors,
``Je = sum_i P_el,i(T_i, n_i)``, with ``P_el`` from
:meth:`otd_gym.physics.motor.MotorModel.electrical_power` (``T n + P_loss``; an idle motor,
``T == 0``, draws nothing). With the same torque on both motors of an axle (24) and the
front share ``p`` of the total motor torque ``T_m = T_d / beta_g`` (23, 25, 26):

    ``T_FL = T_FR = p T_m / 2``,   ``T_RL = T_RR = (1 - p) T_m / 2``,   ``p in [0.5, 1]``,

and with all motors at the same speed ``n`` (slip neglected, the paper's assumption) eq. (28)
``Je(p) = 2 P_el(p T_m / 2, n) + 2 P_el((1 - p) T_m / 2, n)``. ``p = 1`` switches the rear
motors off, which removes their no-load losses: that is why ``p = 1`` wins at low torque and
``p = 0.5`` (the lowest copper loss) at high torque (paper Fig. 6).

Offline table (:func:`economy_split`)
-------------------------------------
``p`` is tabulated over motor speed ``n in [0, speed_max]`` (41 nodes) and the torque
fraction ``f = |T_m| / (4 T_max(n)) in [0, 1]`` (41 nodes), so that the table is
rectangular and the motor envelope (19)/(27) is the same at every speed: each front motor
needs ``p |T_m| / 2 <= T_max`` and each rear one ``(1 - p) |T_m| / 2 <= T_max``, i.e.
``p <= 1 / (2 f)`` and ``p >= 1 - 1 / (2 f)``; on ``[0.5, 1]`` only the first binds
(for ``f > 0.5``), down to ``p = 0.5`` alone at ``f = 1``. In each cell ``Je`` is
minimised over the feasible ``p`` interval: a dense scan (401 points, both ends
included, so the discontinuity of ``Je`` at ``p = 1``, where the rear motors switch off,
is seen) gives a global start, SLSQP (scipy) is run from that start and from both
interval ends, and the best of all evaluated points is kept (ties, which occur because
the loss map is piecewise linear in torque, go to the even split ``p = 0.5``, then to the
upper end). Cells with no torque
(``f = 0`` or ``T_max(n) = 0``) get ``p = 1`` by convention.

Motoring (``T_m n >= 0``) and generating (``T_m n < 0``, regenerative braking) have separate
tables, built with the same logic on the respective side of the loss map and envelope; on
the generating side minimising ``Je`` (negative) maximises the recovered power. The paper
does not consider regeneration; the extension is this project's [decision].

Online (:func:`economy_torques_nb`)
-----------------------------------
``Je`` jumps where ``p`` reaches 1, and the optimal ``p`` is nearly bang-bang (1 or 0.5),
so a bilinear interpolation of ``p`` across the switching line would give an intermediate
``p`` that is worse than both (13 % near standstill). The online step therefore takes as
candidates the bilinear value and the four surrounding node values, clamps each to the
envelope at the actual wheel speeds, and keeps the one of least input power
``sum_i P_el(T_i, n_i)`` on the motor map (20 loss lookups). The bilinear lookup alone is
:func:`economy_p_lookup`.
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numba import njit
from scipy.optimize import minimize

from otd_gym.cache import cache_root, save_npz_atomic
from otd_gym.physics.motor import MotorModel, envelope_lookup, loss_lookup

N_SPEED = 41  # speed nodes of the p table
N_FRAC = 41  # torque-fraction nodes of the p table
N_SCAN = 401  # points of the dense scan over p per cell


@dataclass(frozen=True, eq=False)
class EconomyTable:
    """Offline solution ``p(n, f)`` of eq. (28) and the motor data the online step needs.

    Attributes
    ----------
    speed : ndarray, shape (N_SPEED,)
        Motor-speed nodes ``0 .. speed_max`` [rad/s].
    frac : ndarray, shape (N_FRAC,)
        Torque-fraction nodes ``f = |T_m| / (4 T_max(n))`` in [0, 1] [-].
    p : ndarray, shape (2, N_SPEED, N_FRAC)
        Front share ``p`` in [0.5, 1]; ``p[0]`` motoring, ``p[1]`` generating.
    je : ndarray, shape (2, N_SPEED, N_FRAC)
        Input power ``Je`` [W] at the tabulated ``p`` (negative: power recovered).
    envelope, loss : ndarray
        The motor's tables (:class:`MotorModel`), copied for the compiled online step.
    speed_max, torque_max : float
        The motor's axis ranges [rad/s], [N m].
    """

    speed: np.ndarray
    frac: np.ndarray
    p: np.ndarray
    je: np.ndarray
    envelope: np.ndarray
    loss: np.ndarray
    speed_max: float
    torque_max: float


@njit(cache=True)
def _p_el(loss: np.ndarray, speed_max: float, torque_max: float, t: float, n: float) -> float:
    """Electrical power of one motor [W]: ``T n + P_loss`` (0 when idle), as MotorModel."""
    return t * n + loss_lookup(loss, speed_max, torque_max, t, n)


@njit(cache=True)
def axle_power(loss: np.ndarray, speed_max: float, torque_max: float, tm: float, p: float,
               n: float) -> float:
    """Eq. (28): ``Je(p) = 2 P_el(p T_m/2, n) + 2 P_el((1-p) T_m/2, n)`` [W]."""
    return 2.0 * (_p_el(loss, speed_max, torque_max, p * tm * 0.5, n)
                  + _p_el(loss, speed_max, torque_max, (1.0 - p) * tm * 0.5, n))


@njit(cache=True)
def _scan(loss: np.ndarray, speed_max: float, torque_max: float, tm: float, n: float,
          p_lo: float, p_hi: float, n_scan: int) -> tuple[float, float]:
    """Dense scan of eq. (28) over ``[p_lo, p_hi]`` (both ends included)."""
    best_p = p_hi
    best = axle_power(loss, speed_max, torque_max, tm, p_hi, n)
    for k in range(n_scan - 1):
        p = p_lo + (p_hi - p_lo) * k / (n_scan - 1)
        v = axle_power(loss, speed_max, torque_max, tm, p, n)
        if v < best:
            best = v
            best_p = p
    return best_p, best


def _optimise_cell(model: MotorModel, tm: float, n: float, p_lo: float,
                   p_hi: float) -> tuple[float, float]:
    """Minimise eq. (28) over ``p in [p_lo, p_hi]``: scan, then SLSQP from 3 starts."""
    args = (model.loss, model.speed_max, model.torque_max, tm)
    best_p, best = _scan(*args, n, p_lo, p_hi, N_SCAN)
    if p_hi - p_lo <= 1e-12:
        return p_hi, axle_power(*args, p_hi, n)
    step = (p_hi - p_lo) / (N_SCAN - 1)

    h = 0.1 * step

    def fun(x: np.ndarray) -> float:
        return axle_power(*args, min(max(float(x[0]), p_lo), p_hi), n)

    def jac(x: np.ndarray) -> np.ndarray:  # one-sided differences kept inside the bounds
        a = min(max(float(x[0]), p_lo), p_hi - h)
        return np.array([(axle_power(*args, a + h, n) - axle_power(*args, a, n)) / h])

    for start in dict.fromkeys((best_p, p_lo, p_hi)):  # distinct starts only
        res = minimize(fun, np.array([start]), jac=jac, method="SLSQP", bounds=[(p_lo, p_hi)],
                       options={"ftol": 1e-12, "maxiter": 50})
        p = min(max(float(res.x[0]), p_lo), p_hi)
        v = axle_power(*args, p, n)
        if v < best:
            best, best_p = v, p
    # Ties: the loss map is linear in T between its torque nodes, so Je can be flat in p
    # (both axle torques inside one segment). Among (near-)minimisers prefer the even
    # split, then the upper end (rear off), so the table does not pick arbitrary points.
    tol = 1e-9 * abs(best) + 1e-9
    for p in (p_lo, p_hi):
        v = axle_power(*args, p, n)
        if v <= best + tol:
            return p, v
    return best_p, best


def _build(model: MotorModel) -> EconomyTable:
    speed = np.linspace(0.0, model.speed_max, N_SPEED)
    frac = np.linspace(0.0, 1.0, N_FRAC)
    p = np.ones((2, N_SPEED, N_FRAC))
    je = np.zeros((2, N_SPEED, N_FRAC))
    for side, sign in ((0, 1.0), (1, -1.0)):
        for i, n in enumerate(speed):
            tmax = envelope_lookup(model.envelope, model.speed_max, n, side)
            if tmax <= 0.0:
                continue
            for k, f in enumerate(frac):
                if f == 0.0:
                    continue
                tm = sign * 4.0 * tmax * f
                p_hi = min(1.0, 0.5 / f)
                p[side, i, k], je[side, i, k] = _optimise_cell(model, tm, n, 0.5, p_hi)
    return _table(model, speed=speed, frac=frac, p=p, je=je)


_CACHE: dict[int, tuple[MotorModel, EconomyTable]] = {}
_CACHE_SIZE = 8
# Bump when _build's method changes: the key of every stored table changes with it.
TABLE_FORMAT = 1
# Tables shipped with the package (the default motor's), read-only.
SHIPPED_DIR = Path(__file__).with_name("economy_tables")


def table_key(model: MotorModel) -> str:
    """Hash of everything :func:`_build` reads: the motor's tables and axis ranges, the
    grid sizes and the format version (16 hex digits of a SHA-256).

    The tables enter rounded to float32 (about 7 significant digits): the default motor's
    loss map is computed at import, and the last bits of numpy's vectorised math differ
    between CPUs, so a hash of the float64 bytes would miss the shipped table on a machine
    other than the one that built it. A motor whose tables differ below float32's resolution
    gets the same table; the build's own tie tolerance (1e-9 relative, below) is coarser."""
    h = hashlib.sha256()
    h.update(f"{TABLE_FORMAT}|{N_SPEED}|{N_FRAC}|{N_SCAN}|{float(model.speed_max)!r}|"
             f"{float(model.torque_max)!r}|".encode())
    for a in (model.envelope, model.loss):
        a = np.ascontiguousarray(a, dtype=np.float64).astype(np.float32)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Where built tables are stored: ``economy/`` under :func:`otd_gym.cache.cache_root`
    (``$OTD_GYM_CACHE``, else ``~/.cache/otd_gym``)."""
    return cache_root() / "economy"


def _table_arrays(table: EconomyTable) -> dict[str, np.ndarray]:
    return {"speed": table.speed, "frac": table.frac, "p": table.p, "je": table.je}


def _load_table(path: Path, model: MotorModel) -> EconomyTable | None:
    """The table stored at ``path``, or None when it is absent or does not fit the grid."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrs = {k: np.array(z[k], dtype=np.float64) for k in ("speed", "frac", "p", "je")}
    except (OSError, KeyError, ValueError):
        return None
    if arrs["p"].shape != (2, N_SPEED, N_FRAC) or arrs["je"].shape != arrs["p"].shape:
        return None
    return _table(model, **arrs)


def _table(model: MotorModel, speed: np.ndarray, frac: np.ndarray, p: np.ndarray,
           je: np.ndarray) -> EconomyTable:
    for a in (p, je):
        a.setflags(write=False)
    return EconomyTable(speed=speed, frac=frac, p=p, je=je,
                        envelope=np.ascontiguousarray(model.envelope),
                        loss=np.ascontiguousarray(model.loss),
                        speed_max=float(model.speed_max), torque_max=float(model.torque_max))


def _store_table(path: Path, table: EconomyTable) -> None:
    """Write atomically (a reader never sees half a file); a cache folder that cannot be
    written is reported once as a warning and the table is still used."""
    try:
        save_npz_atomic(path, **_table_arrays(table))
    except OSError as e:
        warnings.warn(f"economy table cache {path.parent} not writable ({e}); the table is "
                      "rebuilt in every process (set OTD_GYM_CACHE to a writable folder)",
                      stacklevel=3)


def stored_table(model: MotorModel) -> EconomyTable:
    """The economy table of ``model`` from the shipped tables or the cache folder, built
    with SLSQP (seconds) and stored there on a miss."""
    name = f"economy_{table_key(model)}.npz"
    for folder in (SHIPPED_DIR, cache_dir()):
        table = _load_table(folder / name, model)
        if table is not None:
            return table
    table = _build(model)
    _store_table(cache_dir() / name, table)
    return table


def economy_split(model: MotorModel | None = None) -> EconomyTable:
    """Offline SQP solution of eq. (28) as a table ``p(n, f)``, cached per motor model.

    Parameters
    ----------
    model : MotorModel, optional
        The motor (default :meth:`MotorModel.from_params`). In a process the table is
        cached on the object's ``id`` (the cache keeps the model object alive, so the id
        stays unique; at most 8 models are kept). Across processes it is stored as an npz
        keyed by :func:`table_key` (a hash of the motor's tables and the grid): the default
        motor's table ships with the package (``economy_tables/``), any other is built with
        SLSQP on first use (seconds) and stored in :func:`cache_dir`.

    Returns
    -------
    EconomyTable
        See the module docstring for the method.
    """
    if model is None:
        model = _default_model()
    hit = _CACHE.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    table = stored_table(model)
    if len(_CACHE) >= _CACHE_SIZE:  # drop the oldest entry
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[id(model)] = (model, table)
    return table


@lru_cache(maxsize=1)
def _default_model() -> MotorModel:
    return MotorModel.from_params()


@njit(cache=True)
def _node(table: np.ndarray, side: int, i: int, k: int) -> float:
    return table[side, i, k]


@njit(cache=True)
def _cell(speed_max: float, ns: int, nf: int, n: float, f: float) -> tuple[int, int, float, float]:
    fs = min(abs(n) / speed_max, 1.0) * (ns - 1)
    ff = min(max(f, 0.0), 1.0) * (nf - 1)
    i = min(int(fs), ns - 2)
    k = min(int(ff), nf - 2)
    return i, k, fs - i, ff - k


@njit(cache=True)
def economy_p_lookup(p_table: np.ndarray, speed_max: float, side: int, n: float,
                     f: float) -> float:
    """Bilinear lookup of ``p`` at motor speed ``|n|`` [rad/s] and torque fraction ``f``.

    Parameters
    ----------
    p_table : ndarray, shape (2, n_speed, n_frac)
        :attr:`EconomyTable.p`.
    speed_max : float
        Top of the speed axis [rad/s].
    side : int
        0 motoring, 1 generating.
    n, f : float
        Motor speed [rad/s] and ``|T_m| / (4 T_max(n))`` (both clipped to the table).
    """
    i, k, a, b = _cell(speed_max, p_table.shape[1], p_table.shape[2], n, f)
    return ((1 - a) * (1 - b) * p_table[side, i, k] + a * (1 - b) * p_table[side, i + 1, k]
            + (1 - a) * b * p_table[side, i, k + 1] + a * b * p_table[side, i + 1, k + 1])


@njit(cache=True)
def _power4(loss: np.ndarray, speed_max: float, torque_max: float, t: np.ndarray,
            w: np.ndarray) -> float:
    s = 0.0
    for j in range(4):
        s += _p_el(loss, speed_max, torque_max, t[j], w[j])
    return s


@njit(cache=True)
def economy_torques_nb(p_table: np.ndarray, envelope: np.ndarray, loss: np.ndarray,
                       speed_max: float, torque_max: float, td: float,
                       motor_speeds: np.ndarray, beta_g: float) -> np.ndarray:
    """Economy torques FL, FR, RL, RR [N m] for a drive torque ``td`` (eqs. 23-28).

    Parameters
    ----------
    p_table, envelope, loss, speed_max, torque_max
        The fields of an :class:`EconomyTable`.
    td : float
        Desired driving torque at the wheels [N m], ``sum_i T_i beta_g = td`` (23);
        negative for regenerative braking.
    motor_speeds : ndarray, shape (4,)
        Motor speeds [rad/s] (wheel speed times ``beta_g``). The table is read at their
        mean (the paper's single ``n``); the envelope and the final power comparison use
        each motor's own speed.
    beta_g : float
        Reducer ratio [-].

    Returns
    -------
    ndarray, shape (4,)
        ``(p, p, 1-p, 1-p) T_m / 2``. Side: motoring when ``td * mean speed >= 0``,
        otherwise generating. ``p`` is the best (least ``sum P_el``) of the bilinear value
        and the four surrounding nodes (module docstring), each clamped so every motor
        stays within the envelope at its own speed; when ``|T_m|`` exceeds what the
        envelope allows in total, every motor is set to its limit (the sum then falls
        short of ``td``). If the front motors are derated below the rear ones, the clamp
        may take ``p`` below 0.5 to deliver ``td``.
    """
    out = np.zeros(4)
    tm = td / beta_g
    if tm == 0.0:
        return out
    n = 0.25 * (motor_speeds[0] + motor_speeds[1] + motor_speeds[2] + motor_speeds[3])
    side = 0 if tm * n >= 0.0 else 1
    sgn = 1.0 if tm > 0.0 else -1.0
    a_tm = abs(tm)
    tf = min(envelope_lookup(envelope, speed_max, motor_speeds[0], side),
             envelope_lookup(envelope, speed_max, motor_speeds[1], side))
    tr = min(envelope_lookup(envelope, speed_max, motor_speeds[2], side),
             envelope_lookup(envelope, speed_max, motor_speeds[3], side))
    if a_tm >= 2.0 * (tf + tr):  # beyond the envelope: all motors at their limits
        out[0] = out[1] = sgn * tf
        out[2] = out[3] = sgn * tr
        return out
    p_hi = min(1.0, 2.0 * tf / a_tm)
    p_lo = max(0.0, 1.0 - 2.0 * tr / a_tm)
    tmax_n = envelope_lookup(envelope, speed_max, n, side)
    f = a_tm / (4.0 * tmax_n) if tmax_n > 0.0 else 1.0
    ns = p_table.shape[1]
    nf = p_table.shape[2]
    i, k, a, b = _cell(speed_max, ns, nf, n, f)
    cands = np.empty(5)
    cands[0] = economy_p_lookup(p_table, speed_max, side, n, f)
    cands[1] = p_table[side, i, k]
    cands[2] = p_table[side, i + 1, k]
    cands[3] = p_table[side, i, k + 1]
    cands[4] = p_table[side, i + 1, k + 1]
    t = np.empty(4)
    best = np.inf
    for c in range(5):
        p = min(max(cands[c], p_lo), p_hi)
        t[0] = t[1] = sgn * p * a_tm * 0.5
        t[2] = t[3] = sgn * (1.0 - p) * a_tm * 0.5
        v = _power4(loss, speed_max, torque_max, t, motor_speeds)
        if v < best:
            best = v
            out[:] = t
    return out


def economy_torques(table: EconomyTable, td: float, motor_speeds: np.ndarray,
                    beta_g: float) -> np.ndarray:
    """Python wrapper of :func:`economy_torques_nb` taking an :class:`EconomyTable`.

    Parameters
    ----------
    table : EconomyTable
        From :func:`economy_split`.
    td : float
        Desired driving torque at the wheels [N m] (negative: regenerative braking).
    motor_speeds : array_like, shape (4,) or float
        Motor speeds FL, FR, RL, RR [rad/s] (a scalar means all four).
    beta_g : float
        Reducer ratio [-].

    Returns
    -------
    ndarray, shape (4,)
        Motor torques FL, FR, RL, RR [N m].
    """
    w = np.ascontiguousarray(np.broadcast_to(np.asarray(motor_speeds, float), (4,)))
    return economy_torques_nb(table.p, table.envelope, table.loss, table.speed_max,
                              table.torque_max, float(td), w, float(beta_g))
