"""In-wheel motor: torque envelope, loss map and electrical power (paper §4.2, Fig. 5).

A :class:`MotorModel` holds everything the compiled kernel needs as uniform tables over
motor speed ``w`` [rad/s] (rows) and torque magnitude ``|T|`` [N m] (columns):

* ``envelope[0, :]``: the motoring torque limit ``T_max(w)`` >= 0,
  ``envelope[1, :]``: the generating (regenerative) torque limit magnitude >= 0;
* ``loss[0]``: loss power [W] while motoring, ``loss[1]``: while generating.

Electrical power of one motor is ``P_el = T w + P_loss(|T|, |w|)`` for both signs of the
mechanical power; an idle motor (``T == 0``) draws nothing (spec §6 decision). Losses are
held as power rather than efficiency so that the map stays finite at zero torque or speed.

A model comes from the physical loss model of :class:`otd_gym.params.MotorParams`
(:meth:`MotorModel.from_params`) or from a measured efficiency map in a CSV file with the
header ``speed_rpm,torque_nm,efficiency`` (:meth:`MotorModel.from_csv`). For a map
``P_loss = |P_mech| (1/eta - 1)`` motoring and ``|P_mech| (1 - eta)`` generating, the usual
reading of a motor + inverter efficiency map (ADVISOR's convention).

Reusing a map for a motor of another size (:meth:`MotorModel.scaled`)
---------------------------------------------------------------------
A measured map belongs to its own motor (ADVISOR's PM58: 403 N m, 58 kW; UQM PM32:
58 N m, 33 kW). To drive this car with it, the map is scaled in torque and speed, the
usual way of reusing an efficiency map for another rating. The source's envelope corner,
its peak torque ``T_pk,s = max_w T_max,s(w)`` and its base speed
``w_b,s = P_pk,s / T_pk,s`` with ``P_pk,s = max_w T_max,s(w) w`` [W], and the target's
``T_pk``, ``w_b = P_pk / T_pk`` give the factors

    k_T = T_pk / T_pk,s,   k_w = w_b / w_b,s,   k_P = k_T k_w = P_pk / P_pk,s

and the efficiency at each relative operating point ``(T / T_pk, w / w_b)`` is kept:

    eta(w, T) = eta_s(w / k_w, T / k_T)   <=>   P_loss(w, T) = k_P P_loss,s(w / k_w, T / k_T)

(loss as a fraction of the mechanical power is kept, so the absolute loss scales with the
rating ``k_P``, the no-load loss at ``T -> 0`` included). The envelope is the target's:
``T_pk`` up to ``w_b``, then ``P_pk / w`` up to ``w_max`` (as :meth:`MotorModel.from_params`).
Where a relative point lies beyond the source's tabulated speed or torque the efficiency
of the nearest tabulated edge point is held (loss proportional to ``T w`` there). Points
inside the source's axes but above its own envelope take the source table's values
there (ADVISOR repeats the last in-envelope value along each speed row).

What scaling keeps: the shape of the map relative to the envelope (where the sweet spot
and the poor low-load corner lie), hence the ratio of low-load to high-load loss (the
"idle share", e.g. ``P_loss(0.05 T_pk) / P_loss(0.5 T_pk)`` at one relative speed).
What it does not: the absolute loss, which follows the rating (``k_P``) rather than the
physics of a motor of the new size (copper loss scales with the winding, iron loss with
the lamination volume and frequency, an inverter's fixed loss hardly at all); nor the
source's own envelope shape, top-speed ratio, mass or inertia.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from otd_gym.params import MotorParams

RPM = 2.0 * math.pi / 60.0  # [rad/s per rpm]
_N_SPEED = 121
_N_TORQUE = 61


@dataclass(frozen=True, eq=False)
class MotorModel:
    """Tabulated motor (see module docstring). Build with a ``from_*`` constructor."""

    speed_max: float  # [rad/s] top of the speed axis (envelope is 0 beyond)
    torque_max: float  # [N m] top of the torque axis
    envelope: np.ndarray  # (2, n_speed) [N m]
    loss: np.ndarray  # (2, n_speed, n_torque) [W]
    name: str = "motor"

    def __post_init__(self) -> None:
        ns = self.envelope.shape[1]
        if self.envelope.shape != (2, ns) or self.loss.shape[:2] != (2, ns):
            raise ValueError(
                f"MotorModel tables have inconsistent shapes: envelope {self.envelope.shape}, "
                f"loss {self.loss.shape}; allowed: (2, n_speed) and (2, n_speed, n_torque)"
            )
        if not (np.all(np.isfinite(self.loss)) and np.all(self.loss >= 0.0)):
            raise ValueError("MotorModel.loss must be finite and >= 0")
        if not (np.all(np.isfinite(self.envelope)) and np.all(self.envelope >= 0.0)):
            raise ValueError("MotorModel.envelope must be finite and >= 0")

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def from_params(cls, p: MotorParams | None = None) -> MotorModel:
        """Synthesise the envelope and loss map from the physical loss model."""
        p = p or MotorParams()
        w = np.linspace(0.0, p.max_speed, _N_SPEED)
        t = np.linspace(0.0, p.peak_torque, _N_TORQUE)
        env = np.minimum(p.peak_torque, p.peak_power / np.maximum(w, 1e-9))
        env[-1] = 0.0  # no torque at (and beyond) the top speed
        ww, tt = np.meshgrid(w, t, indexing="ij")
        loss = p.k_copper * tt**2 + p.k_iron * ww**1.5 + p.k_windage * ww**2 + p.p_const
        return cls(
            speed_max=p.max_speed,
            torque_max=p.peak_torque,
            envelope=np.stack([env, env]),
            loss=np.stack([loss, loss]),
            name="synthetic",
        )

    @classmethod
    def from_csv(
        cls, path: str | Path, envelope_path: str | Path | None = None, *, scale_torque: float = 1.0
    ) -> MotorModel:
        """Load a measured map ``speed_rpm,torque_nm,efficiency`` (long form).

        ``envelope_path`` is a CSV ``speed_rpm,max_torque_nm,max_regen_torque_nm``; when it
        is None, ``<stem>_max_torque.csv`` beside the map is used if present, otherwise the
        largest tabulated torque at each speed. Points above the envelope are ignored.
        Negative torques, where present, give the generating side; otherwise the motoring
        map is mirrored. ``scale_torque`` scales every torque (a motor of another size with
        the same efficiency map).
        """
        path = Path(path)
        rows = _read_csv(path, ("speed_rpm", "torque_nm", "efficiency"))
        spd, trq, eta = rows[:, 0], rows[:, 1] * scale_torque, rows[:, 2]
        bad = np.flatnonzero((eta <= 0.0) | (eta > 1.0))
        if bad.size:
            raise ValueError(
                f"{path}: line {bad[0] + 2}: efficiency = {float(eta[bad[0]])!r}; allowed range (0, 1]"
            )
        speeds = np.unique(spd)
        if envelope_path is None:
            cand = path.with_name(path.stem + "_max_torque.csv")
            envelope_path = cand if cand.exists() else None
        if envelope_path is not None:
            e = _read_csv(Path(envelope_path), ("speed_rpm", "max_torque_nm", "max_regen_torque_nm"))
            env_spd, env_m, env_g = e[:, 0], e[:, 1] * scale_torque, np.abs(e[:, 2]) * scale_torque
        else:
            env_spd = speeds
            env_m = np.array([trq[spd == s].max() for s in speeds])
            neg = np.array([-trq[spd == s].min() for s in speeds])
            env_g = np.where(neg > 0, neg, env_m)
        speed_max = float(max(speeds.max(), env_spd.max())) * RPM
        torque_max = float(max(env_m.max(), env_g.max()))
        w = np.linspace(0.0, speed_max, _N_SPEED)
        t = np.linspace(0.0, torque_max, _N_TORQUE)
        env = np.stack(
            [np.interp(w, env_spd * RPM, env_m), np.interp(w, env_spd * RPM, env_g)]
        )
        loss = np.empty((2, _N_SPEED, _N_TORQUE))
        ww, tt = np.meshgrid(w, t, indexing="ij")
        pm = ww * tt
        for side, sign in ((0, 1.0), (1, -1.0)):
            sel = (trq * sign) >= 0.0
            if side == 1 and not np.any(trq < 0.0):
                sel = trq >= 0.0  # mirror the motoring map
            grid_eta = _grid_interp(spd[sel] * RPM, np.abs(trq[sel]), eta[sel], w, t)
            if side == 0:
                loss[side] = pm * (1.0 / grid_eta - 1.0)
            else:
                loss[side] = pm * (1.0 - grid_eta)
        return cls(
            speed_max=speed_max, torque_max=torque_max, envelope=env, loss=loss, name=path.stem
        )

    def scaled(self, peak_torque: float, peak_power: float, max_speed: float,
               name: str | None = None) -> MotorModel:
        """This map on another motor's envelope, efficiency kept at each relative point.

        See the module docstring ("Reusing a map ..."): with ``k_T = T_pk / T_pk,s`` and
        ``k_w = w_b / w_b,s`` (from :func:`envelope_corner` of this model and
        ``w_b = peak_power / peak_torque``), ``P_loss(w, T) = k_T k_w P_loss,s(w / k_w,
        T / k_T)`` on both sides (motoring, generating), the efficiency of the nearest
        tabulated edge being held beyond this model's speed or torque axis.

        Parameters
        ----------
        peak_torque : float
            Target peak torque ``T_pk`` [N m], > 0.
        peak_power : float
            Target peak power ``P_pk`` [W], > 0; base speed ``w_b = P_pk / T_pk`` [rad/s].
        max_speed : float
            Target top speed ``w_max`` [rad/s], >= ``w_b`` (the envelope is 0 there).
        name : str, optional
            Name of the new model (default ``"<name>_scaled"``).

        Returns
        -------
        MotorModel
            Envelope ``min(T_pk, P_pk / w)``, 0 at ``w_max``, on a uniform grid
            ``0..w_max`` x ``0..T_pk``; the loss map as above.
        """
        for arg, val in (("peak_torque", peak_torque), ("peak_power", peak_power),
                         ("max_speed", max_speed)):
            if isinstance(val, bool) or not isinstance(val, (int, float, np.floating)) \
                    or not math.isfinite(val) or val <= 0.0:
                raise ValueError(f"MotorModel.scaled: {arg} = {val!r}; allowed: a finite number > 0")
        base = peak_power / peak_torque
        if base > max_speed:
            raise ValueError(
                f"MotorModel.scaled: base speed peak_power/peak_torque = {base:.6g} rad/s exceeds "
                f"max_speed = {max_speed!r} rad/s; allowed: base speed <= max_speed"
            )
        t_src, wb_src = envelope_corner(self)
        k_t, k_w = peak_torque / t_src, base / wb_src
        w = np.linspace(0.0, float(max_speed), _N_SPEED)
        t = np.linspace(0.0, float(peak_torque), _N_TORQUE)
        env = np.minimum(peak_torque, peak_power / np.maximum(w, 1e-9))
        env[-1] = 0.0
        ww, tt = np.meshgrid(w, t, indexing="ij")
        ws, ts = ww / k_w, tt / k_t  # the corresponding points of this (source) map
        wc, tc = np.minimum(ws, self.speed_max), np.minimum(ts, self.torque_max)
        # beyond the source's axes: loss proportional to T w (the edge efficiency held)
        hold = np.where(wc > 0.0, ws / np.where(wc > 0.0, wc, 1.0), 1.0) * \
            np.where(tc > 0.0, ts / np.where(tc > 0.0, tc, 1.0), 1.0)
        loss = np.stack([k_t * k_w * hold * _table_interp(self.loss[side], self.speed_max,
                                                          self.torque_max, wc, tc)
                         for side in (0, 1)])
        return MotorModel(speed_max=float(max_speed), torque_max=float(peak_torque),
                          envelope=np.stack([env, env]), loss=loss,
                          name=name if name is not None else f"{self.name}_scaled")

    # -- queries (vectorised, for Python callers: figures, the offline SQP) ---------------
    def max_torque(self, speed: np.ndarray | float, generating: bool = False) -> np.ndarray:
        """Envelope torque [N m] at motor speed [rad/s]."""
        w = np.abs(np.asarray(speed, dtype=float))
        return np.interp(w, np.linspace(0, self.speed_max, self.envelope.shape[1]),
                         self.envelope[int(generating)], right=0.0)

    def loss_power(self, torque: np.ndarray | float, speed: np.ndarray | float) -> np.ndarray:
        """Loss power [W] at signed torque [N m] and speed [rad/s]; 0 where T == 0."""
        tq, sp = np.broadcast_arrays(np.asarray(torque, float), np.asarray(speed, float))
        out = np.empty(tq.shape)
        flat_t, flat_w, flat_o = tq.ravel(), sp.ravel(), out.reshape(-1)
        for i in range(flat_t.size):
            flat_o[i] = loss_lookup(self.loss, self.speed_max, self.torque_max,
                                    flat_t[i], flat_w[i])
        return out

    def electrical_power(self, torque: np.ndarray | float, speed: np.ndarray | float) -> np.ndarray:
        """Battery-side power [W] of one motor: ``T w + P_loss``."""
        return np.asarray(torque, float) * np.asarray(speed, float) + self.loss_power(torque, speed)

    def efficiency(self, torque: np.ndarray | float, speed: np.ndarray | float) -> np.ndarray:
        """Efficiency [-]: ``P_mech / P_el`` motoring, ``P_el / P_mech`` generating."""
        pm = np.asarray(torque, float) * np.asarray(speed, float)
        loss = self.loss_power(torque, speed)
        with np.errstate(divide="ignore", invalid="ignore"):
            eta = np.where(pm >= 0, pm / (pm + loss), (-pm - loss) / -pm)
        return np.where(pm == 0, 0.0, eta)


def envelope_corner(model: MotorModel) -> tuple[float, float]:
    """Corner of a motor's motoring envelope: ``(T_pk, w_b)``.

    ``T_pk = max_w T_max(w)`` [N m] and ``w_b = P_pk / T_pk`` [rad/s] with
    ``P_pk = max_w T_max(w) w`` [W] on the model's speed grid: the speed at which the peak
    torque would meet the peak power (for a peak-torque-then-constant-power envelope, its
    knee). A model with no motoring torque raises ``ValueError``.
    """
    w = np.linspace(0.0, model.speed_max, model.envelope.shape[1])
    t_pk = float(model.envelope[0].max())
    p_pk = float((model.envelope[0] * w).max())
    if not (t_pk > 0.0 and p_pk > 0.0):
        raise ValueError(
            f"motor {model.name!r}: motoring envelope peak torque = {t_pk!r} N m, peak power = "
            f"{p_pk!r} W; allowed: both > 0 (the envelope corner is undefined)"
        )
    return t_pk, p_pk / t_pk


def _table_interp(table: np.ndarray, speed_max: float, torque_max: float,
                  w: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of one uniform ``(n_speed, n_torque)`` table at points
    ``0 <= w <= speed_max``, ``0 <= t <= torque_max`` (the T = 0 column included, unlike
    :func:`loss_lookup`, which returns 0 for an idle motor)."""
    ns, nt = table.shape
    fs = np.clip(w / speed_max, 0.0, 1.0) * (ns - 1)
    ft = np.clip(t / torque_max, 0.0, 1.0) * (nt - 1)
    i = np.minimum(fs.astype(int), ns - 2)
    j = np.minimum(ft.astype(int), nt - 2)
    a, c = fs - i, ft - j
    return ((1 - a) * (1 - c) * table[i, j] + a * (1 - c) * table[i + 1, j]
            + (1 - a) * c * table[i, j + 1] + a * c * table[i + 1, j + 1])


def _read_csv(path: Path, header: tuple[str, ...]) -> np.ndarray:
    """Read a numeric CSV with exactly this header; errors name the file and line."""
    if not path.is_file():
        raise ValueError(f"motor map file {str(path)!r} does not exist")
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            head = [h.strip() for h in next(reader)]
        except StopIteration:
            raise ValueError(f"{path}: file is empty; expected header {','.join(header)}") from None
        if tuple(head) != header:
            raise ValueError(f"{path}: line 1: header {','.join(head)!r}; expected {','.join(header)!r}")
        out = []
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise ValueError(f"{path}: line {lineno}: {len(row)} fields; expected {len(header)}")
            try:
                vals = [float(c) for c in row]
            except ValueError:
                raise ValueError(f"{path}: line {lineno}: non-numeric value in {row!r}") from None
            if not all(math.isfinite(v) for v in vals):
                raise ValueError(f"{path}: line {lineno}: non-finite value in {row!r}")
            out.append(vals)
    if len(out) < 2:
        raise ValueError(f"{path}: needs at least two data rows, found {len(out)}")
    return np.asarray(out)


def _grid_interp(
    xs: np.ndarray, ys: np.ndarray, vs: np.ndarray, gx: np.ndarray, gy: np.ndarray
) -> np.ndarray:
    """Bilinear interpolation of scattered points on a full rectangular grid (clamped)."""
    ux, uy = np.unique(xs), np.unique(ys)
    table = np.full((ux.size, uy.size), np.nan)
    ix, iy = np.searchsorted(ux, xs), np.searchsorted(uy, ys)
    table[ix, iy] = vs
    if np.isnan(table).any():
        # fill holes along each row with the nearest defined value of that row
        for i in range(ux.size):
            row = table[i]
            ok = ~np.isnan(row)
            if ok.any():
                table[i] = np.interp(uy, uy[ok], row[ok])
        for j in range(uy.size):
            col = table[:, j]
            ok = ~np.isnan(col)
            table[:, j] = np.interp(ux, ux[ok], col[ok])
    # separable interpolation: first along y, then along x
    tmp = np.array([np.interp(gy, uy, table[i]) for i in range(ux.size)])  # (nx, ngy)
    out = np.array([np.interp(gx, ux, tmp[:, j]) for j in range(gy.size)]).T  # (ngx, ngy)
    return out


@njit(cache=True)
def loss_lookup(loss: np.ndarray, speed_max: float, torque_max: float,
                torque: float, speed: float) -> float:
    """Bilinear lookup of the loss table [W]; 0 for an idle motor (T == 0)."""
    if torque == 0.0:
        return 0.0
    side = 0 if torque * speed >= 0.0 else 1
    ns = loss.shape[1]
    nt = loss.shape[2]
    fs = min(abs(speed) / speed_max, 1.0) * (ns - 1)
    ft = min(abs(torque) / torque_max, 1.0) * (nt - 1)
    i = min(int(fs), ns - 2)
    j = min(int(ft), nt - 2)
    a = fs - i
    c = ft - j
    return ((1 - a) * (1 - c) * loss[side, i, j] + a * (1 - c) * loss[side, i + 1, j]
            + (1 - a) * c * loss[side, i, j + 1] + a * c * loss[side, i + 1, j + 1])


@njit(cache=True)
def envelope_lookup(envelope: np.ndarray, speed_max: float, speed: float, side: int) -> float:
    """Linear lookup of the torque envelope [N m]; 0 at and beyond the top speed."""
    ns = envelope.shape[1]
    w = abs(speed)
    if w >= speed_max:
        return 0.0
    f = w / speed_max * (ns - 1)
    i = min(int(f), ns - 2)
    a = f - i
    return (1 - a) * envelope[side, i] + a * envelope[side, i + 1]
