"""An eco speed planner distilled from the ``dp (oracle)``: the speed profile a car can plan
from its electronic horizon.

The ``dp`` reference knows the whole trace and finds the least-energy speed profile inside
the tolerance band. A car knows only what its look-ahead shows (``preview=True``: the
reference speed 0, 0.5, 1, 2, 5, 10 and 20 s ahead and the band's limits 5, 10 and 20 s
ahead). The planner is a small network fitted, by regression, to the dp's offset from the
trace, ``d(t) = v_dp(t + dt) - v_ref(t + dt)``, as a function of those 13 look-ahead
entries alone: it reads the trace, never the car, so a planner's error does not feed back
into what it sees (no drift from states it was not fitted on).

Training data (never the cycles of ``shared/data`` nor the built-in roads): 120 s windows
of NEDC and synthetic 200 s cycles (:func:`otd_gym.scenarios.cycles.random_cycle`), drawn
from seeded resets of ``otd_gym/EVCycle-v0``; each trace's dp solution uses a band shrunk
by :data:`DP_MARGIN_KMH` so that a follower with a small lag stays inside the real band.

At run time (:class:`Planner`):

* ``offset(obs)`` [m/s]: the network's offset, ``SHIFT_MAX * tanh(net(x))``;
* ``guard(obs, shift)``: the target shift limited to the part of the band the look-ahead
  shows, ``min(v_ref(t .. t+1 s)) - w <= v_ref(t) + shift <= max(v_ref(t .. t+1 s)) + w``
  with ``w = 2 km/h - GUARD_MARGIN_KMH`` (from the reference now, 0.5 s and 1 s ahead; the
  band is +-2 km/h around the trace within +-1 s, so this is inside it). Where the car's
  speed ``u`` is already outside that range (``u > v_ref(t) + hi`` or ``u < v_ref(t) + lo``),
  both limits move inside by the excess: the driver then aims that far beyond the range's
  edge on the other side, which doubles its proportional pull-back. Without it the driver's
  overshoot at the end of a hard acceleration (0.8-1.5 m/s^2 on UDDS, WLTC, ARTEMIS urban)
  left the band by 0.02-0.04 km/h. Documented clipping, applied by a residual on a planner
  target (:class:`agents.residual.PlannerTarget`) to the sum of the planner's offset, the
  learned correction and the distance keeper.

``--coast`` fits a second head, a classifier of the dp's coast arcs (all four motors idle,
no battery power) on the same 13 inputs; it is saved in the same file and
:meth:`Planner.coasting` reads it. Coasting is part of the dp's saving: on whole NEDC the
``dp`` takes 3926.24 kJ, and 3952.25 kJ when its profile may not coast (``python -m otd_gym
evaluate --agent dp --agent-kwargs coast_s=0 --env otd_gym/EVCycle-v0 --env-kwargs
preview=true``); OTD's allocation of a small demand energises a motor pair where a coast
leaves all four idle. The committed coast planner (``python -m agents.planner --out
agents/trained/generalist/planner-coast --nedc-windows 120 --random-cycles 120 --coast``,
7.5 min here; its offset head is the committed ``planner``'s, the same fit) drives whole
NEDC at 4056.34 kJ, against 4072.86 kJ for ``planner``, the trace valid
(``python -m otd_gym evaluate --agent planner-coast --env otd_gym/EVCycle-v0 --env-kwargs
preview=true``). A car
coasts (:meth:`Planner.coast`) where the head says so and the coast guard holds: the car at
least :data:`COAST_MARGIN` above the guard's lower limit and below its upper one, the trace
moving now and 1 s ahead, a straight road (``|r_ref|`` and ``|r - r_ref|`` below
:data:`COAST_YAW_RATE`, where no yaw moment is asked of the wheels) and, for a residual on the planner,
a target shift not above the car's speed by more than :data:`COAST_MARGIN` (the speed plan
does not ask for more speed). A coasting car's target is its own speed, so that the
driver's integral does not wind up over the coast.

The agents ``planner`` and ``planner-coast`` (OTD driving this profile, nothing learned) are
:class:`agents.residual.PlannerAgent` and :class:`agents.residual.CoastPlannerAgent`: the
residual's composition with no learned output. This module imports no residual (the
residual reads the planner, never the other way round).

Build the planner (4 minutes here; it is committed with its report)::

    python -m agents.planner --out agents/trained/generalist/planner
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from otd_gym.envs import layout as L

FEATURES = ("speed_ref", "speed_ref_0.5s", "speed_ref_1s", "speed_ref_2s",
            *[f"{kind}_{t:g}s" for kind in ("speed_ref", "band_lo", "band_hi") for t in L.PREVIEW_TIMES_S])
FEATURE_INDEX = np.array([L.obs_index(name) for name in FEATURES])
_NOW = [L.obs_index(n) for n in ("speed_ref", "speed_ref_0.5s", "speed_ref_1s")]
_SCALE_NOW = np.array([float(L.OBS_FIELDS_PREVIEW[j][1]) for j in _NOW])
_U = L.obs_index("speed")
_SCALE_U = float(L.OBS_FIELDS_PREVIEW[_U][1])
_R, _RREF = L.obs_index("yaw_rate"), L.obs_index("yaw_rate_ref")
_SCALE_R, _SCALE_RREF = (float(L.OBS_FIELDS_PREVIEW[j][1]) for j in (_R, _RREF))
SHIFT_MAX = 1.5  # [m/s] largest offset the network gives
DP_MARGIN_KMH = 0.7  # the dp's band shrink for the training profiles
GUARD_MARGIN_KMH = 0.7  # the run-time guard's distance to the band's edge
AGENT_DISTANCE_GAIN = 0.02  # [1/s] the agent ``planner``'s distance keeper
HIDDEN = (64, 64)
DEFAULT_DIR = Path(__file__).resolve().parent / "trained" / "generalist" / "planner"
COAST_DIR = DEFAULT_DIR.parent / "planner-coast"  # the planner with a coast head (``--coast``)
COAST_MARGIN = 0.1  # [m/s] a coast starts only this far above the guard's lower limit
COAST_YAW_RATE = 0.01  # [rad/s] and only on a straight road: |r_ref| and |r - r_ref| below this
FILE = "planner.npz"


def _mlp(weights: list[np.ndarray], x: np.ndarray) -> np.ndarray:
    """A tanh MLP's single output for (normalised) inputs ``x``."""
    n = len(weights) // 2
    for i in range(n):
        x = x @ weights[2 * i].T + weights[2 * i + 1]
        if i < n - 1:
            x = np.tanh(x)
    return x[..., 0]


def speed_excess(obs: np.ndarray) -> np.ndarray:
    """The car's speed above the trace's now, ``u - v_ref(t)`` [m/s], per observation (in the
    observation's own precision)."""
    return obs[..., _U] * _SCALE_U - obs[..., _NOW[0]] * float(_SCALE_NOW[0])  # Python floats keep float32


def guard_bounds(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest target shift [m/s] the guard allows, per observation."""
    v = np.asarray(obs, float)[..., _NOW] * _SCALE_NOW
    w = (2.0 - GUARD_MARGIN_KMH) / 3.6
    return v.min(axis=-1) - w - v[..., 0], v.max(axis=-1) + w - v[..., 0]


#: what the guard and the coast guard read of an observation: its bounds and the car's speed excess
Bounds = tuple[np.ndarray, np.ndarray, np.ndarray]


def bounds(obs: np.ndarray) -> Bounds:
    """``(lo, hi, excess)`` per observation: :func:`guard_bounds` and :func:`speed_excess` of the
    observation in float64, as :meth:`Planner.guard` and :meth:`Planner.coast` read them (computed
    once where one step applies the guard several times)."""
    obs = np.asarray(obs, float)
    return (*guard_bounds(obs), speed_excess(obs))


class Planner:
    """The distilled planner (module docstring): a tanh MLP on :data:`FEATURES`, with an
    optional coast head on the same inputs."""

    def __init__(self, weights: list[np.ndarray], mean: np.ndarray, std: np.ndarray,
                 meta: dict[str, Any] | None = None, coast_weights: list[np.ndarray] | None = None) -> None:
        if len(weights) % 2 or len(weights) < 2:
            raise ValueError(f"planner weights: {len(weights)} arrays; allowed: W, b pairs")
        cw = list(coast_weights or [])
        if len(cw) % 2 or (cw and (cw[0].shape[1] != len(FEATURES) or cw[-1].shape != (1,))):
            raise ValueError(f"planner coast head: {len(cw)} arrays, input width "
                             f"{cw[0].shape[1] if cw else '-'}; allowed: W, b pairs on the {len(FEATURES)} "
                             "look-ahead inputs with one output")
        self.coast_weights = [np.asarray(w, np.float64) for w in cw]
        width = weights[0].shape[1]
        if width != len(FEATURES) or mean.shape != (width,):
            raise ValueError(f"planner input width {width}; allowed: {len(FEATURES)} ({', '.join(FEATURES)})")
        self.weights = [np.asarray(w, np.float64) for w in weights]
        self.mean = np.asarray(mean, np.float64)
        self.std = np.asarray(std, np.float64)
        self.meta = dict(meta or {})

    @classmethod
    def load(cls, path: str | Path = DEFAULT_DIR) -> Planner:
        p = Path(path)
        p = p / FILE if p.is_dir() or p.suffix != ".npz" else p
        if not p.is_file():
            raise FileNotFoundError(f"planner file {str(p)!r} not found; build it with "
                                    f"`python -m agents.planner --out {p.parent}`")
        with np.load(p, allow_pickle=False) as z:
            n = int(z["n_layers"])
            weights = [z[f"{kind}{i}"] for i in range(n) for kind in ("W", "b")]
            meta = json.loads(str(z["meta"])) if "meta" in z else {}
            nc = int(z["n_coast_layers"]) if "n_coast_layers" in z else 0
            coast = [z[f"{kind}{i}"] for i in range(nc) for kind in ("CW", "Cb")]
            return cls(weights, z["mean"], z["std"], meta, coast)

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.mkdir(parents=True, exist_ok=True)
        arrays = {f"{'W' if j % 2 == 0 else 'b'}{j // 2}": w for j, w in enumerate(self.weights)}
        arrays.update({f"{'CW' if j % 2 == 0 else 'Cb'}{j // 2}": w for j, w in enumerate(self.coast_weights)})
        if self.coast_weights:
            arrays["n_coast_layers"] = np.array(len(self.coast_weights) // 2)
        tmp = p / f".{FILE}.tmp.npz"
        np.savez(tmp, n_layers=len(self.weights) // 2, mean=self.mean, std=self.std,
                 meta=json.dumps(self.meta), **arrays)
        tmp.replace(p / FILE)
        return p / FILE

    def features(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        if obs.shape[-1] != L.N_OBS_PREVIEW:
            raise ValueError(f"planner: observation of {obs.shape[-1]} entries; allowed: "
                             f"{L.N_OBS_PREVIEW} (an env made with preview=True)")
        return obs[..., FEATURE_INDEX]

    def offset(self, obs: np.ndarray) -> np.ndarray:
        """The planned offset from the trace [m/s], per observation."""
        x = self.features(obs).astype(np.float64)
        return SHIFT_MAX * np.tanh(_mlp(self.weights, (x - self.mean) / self.std))

    @property
    def has_coast(self) -> bool:
        """Whether the planner has a coast head (built with ``--coast``)."""
        return bool(self.coast_weights)

    def coasting(self, obs: np.ndarray) -> np.ndarray:
        """The coast head's verdict per observation: the dp would coast here (False
        everywhere for a planner without the head)."""
        x = self.features(obs).astype(np.float64)
        if not self.has_coast:
            return np.zeros(np.shape(x)[:-1], np.bool_)
        return _mlp(self.coast_weights, (x - self.mean) / self.std) > 0.0  # the offset's inputs, normalised alike

    def coast(self, obs: np.ndarray, target: np.ndarray | None = None, head: bool = True,
              at: Bounds | None = None) -> np.ndarray:
        """Whether the car coasts (all motors idle) this step, per observation: the head's
        verdict where the coast guard holds (module docstring). ``target`` [m/s]: the target
        shift the car would drive to otherwise; it coasts only where that is not more than
        :data:`COAST_MARGIN` above its own speed (a coast that the speed plan agrees with).
        ``head=False``: the head's verdict is taken as yes (the guard alone decides). ``at``: the
        observation's :func:`bounds`, where the caller has them already."""
        obs = np.asarray(obs, float)
        lo, hi, excess = bounds(obs) if at is None else at
        moving = (obs[..., _NOW[0]] > 0.0) & (obs[..., _NOW[2]] > 0.0)
        straight = ((np.abs(obs[..., _RREF]) * _SCALE_RREF < COAST_YAW_RATE)
                    & (np.abs(obs[..., _R] * _SCALE_R - obs[..., _RREF] * _SCALE_RREF) < COAST_YAW_RATE))
        verdict = self.coasting(obs) if head else np.ones(np.shape(obs)[:-1], np.bool_)
        ok = verdict & moving & straight & (excess > lo + COAST_MARGIN) & (excess < hi)
        if target is not None:
            ok &= np.asarray(target, float) <= excess + COAST_MARGIN
        return ok

    @staticmethod
    def guard(obs: np.ndarray, shift: np.ndarray, at: Bounds | None = None) -> np.ndarray:
        """``shift`` [m/s] limited to the guard (module docstring), per observation (``at``: the
        observation's :func:`bounds`, where the caller has them already)."""
        lo, hi, excess = bounds(obs) if at is None else at
        back = np.minimum(0.0, excess - lo) + np.maximum(0.0, excess - hi)  # < 0 below, > 0 above
        return np.clip(shift, lo - back, hi - back)


def collect(kind: str, seeds: range, margin_kmh: float = DP_MARGIN_KMH,
            log: Any = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Look-ahead features and dp offsets of the traces of ``seeds`` (``kind``: "nedc" for
    120 s NEDC windows, "random" for synthetic 200 s cycles); the env steps with OTD (the
    features depend on the trace only). Returns X, y, the coast labels (the
    coming control step lies in one of the dp profile's coast arcs, as
    :meth:`baselines.dp.DP.coasting` reads them) and the number of traces skipped (no
    feasible dp profile inside the shrunk band)."""
    import gymnasium as gym

    import otd_gym  # noqa: F401  (registers the envs)
    from baselines.dp import DP
    from otd_gym.envs import core as C

    if kind not in ("nedc", "random"):
        raise ValueError(f"kind = {kind!r}; allowed: nedc, random")
    kw = {"cycle": "nedc", "window_s": 120.0} if kind == "nedc" else {"cycle": "random", "window_s": 200.0}
    env = gym.make("otd_gym/EVCycle-v0", preview=True, **kw)
    dp = DP(env, margin_kmh=margin_kmh, cache=False)  # the env's core is kept across resets
    core = env.unwrapped.core
    xs, ys, cs, skipped = [], [], [], 0
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        try:
            sol = dp.solution(0)
        except ValueError:
            skipped += 1
            continue
        n = int(core.length[0])
        dt = float(core.cp[C.CP_DT])
        vref = core.vref[0, : n + 1].copy()
        k1 = np.minimum(np.arange(n) + 1, n)
        target = np.where(vref[k1] > 0.0, sol.speed_at(k1 * dt) - vref[k1], 0.0)
        step = np.searchsorted(sol.t, np.arange(n) * dt + 1e-9, side="right") - 1
        coast = (step >= 0) & (step < sol.coast.size) & sol.coast[np.clip(step, 0, sol.coast.size - 1)]
        coast &= vref[:n] > 0.0  # at a standstill the driver holds the car, whatever the profile
        feats = [obs[FEATURE_INDEX]]
        done = False
        while not done and len(feats) < n:
            obs, _, term, trunc, _ = env.step(dp.otd.predict(obs)[0])
            done = term or trunc
            feats.append(obs[FEATURE_INDEX])
        xs.append(np.array(feats, np.float32))
        ys.append(target[: len(feats)].astype(np.float32))
        cs.append(coast[: len(feats)])
        if log is not None:
            print(f"{kind} seed {seed}: {len(feats)} steps", file=log, flush=True)
    env.close()
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(cs), skipped


def _train_mlp(xn: Any, loss: Any, epochs: int, seed: int, rng: np.random.Generator,
               report: Any) -> tuple[list[np.ndarray], np.ndarray]:
    """Adam on a tanh MLP (:data:`HIDDEN`, one output) over the inputs ``xn`` (a float tensor),
    a tenth of the rows held out: ``loss(out, rows)`` of the output on a minibatch of rows,
    ``report(epoch, out, rows)`` on the held-out rows after each epoch. Returns the weights and
    the held-out rows."""
    import torch
    from torch import nn

    torch.manual_seed(seed)
    layers: list[nn.Module] = []
    width = xn.shape[1]
    for h in HIDDEN:
        layers += [nn.Linear(width, h), nn.Tanh()]
        width = h
    net = nn.Sequential(*layers, nn.Linear(width, 1))
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    idx = rng.permutation(len(xn))
    n_val = len(idx) // 10
    val, train = idx[:n_val], idx[n_val:]
    for ep in range(epochs):
        order = rng.permutation(train)
        for i in range(0, len(order), 1024):
            b = order[i:i + 1024]
            value = loss(net(xn[b])[:, 0], b)
            opt.zero_grad()
            value.backward()
            opt.step()
        with torch.no_grad():
            report(ep, net(xn[val])[:, 0], val)
    return [p.detach().numpy().astype(np.float64) for p in net.parameters()], val


def fit(x: np.ndarray, y: np.ndarray, epochs: int = 15, seed: int = 0, log: Any = None
        ) -> tuple[Planner, dict[str, float]]:
    """Least-squares fit of the planner to (features, offsets); a tenth held out."""
    import torch

    rng = np.random.default_rng(seed)
    mean, std = x.mean(0).astype(np.float64), x.std(0).astype(np.float64) + 1e-3
    xn = torch.tensor((x - mean) / std, dtype=torch.float32)
    yt = torch.tensor(np.clip(y, -SHIFT_MAX, SHIFT_MAX) / SHIFT_MAX, dtype=torch.float32)
    held: dict[str, float] = {}

    def report(ep: int, out: Any, rows: np.ndarray) -> None:
        held["rmse"] = float(SHIFT_MAX * ((torch.tanh(out) - yt[rows]) ** 2).mean().sqrt())
        if log is not None:
            print(f"epoch {ep}: held-out RMSE {held['rmse']:.4f} m/s", file=log, flush=True)

    weights, val = _train_mlp(xn, lambda out, b: ((torch.tanh(out) - yt[b]) ** 2).mean(), epochs, seed, rng,
                              report)
    stats = {"val_rmse_mps": held["rmse"], "target_rms_mps": float(np.sqrt(np.mean(y[val] ** 2))),
             "samples": int(len(xn)), "epochs": int(epochs)}
    return Planner(weights, mean, std), stats


def fit_coast(x: np.ndarray, c: np.ndarray, mean: np.ndarray, std: np.ndarray, epochs: int = 15,
              seed: int = 0, log: Any = None) -> tuple[list[np.ndarray], dict[str, float]]:
    """Fit of the coast head (a tanh MLP on the binary cross-entropy) to (features, coast labels),
    normalised as the offset head's (``mean``, ``std``); a tenth held out. Returns its weights
    and the held-out accuracy, precision and recall."""
    import torch
    from torch import nn

    rng = np.random.default_rng(seed + 1)
    xn = torch.tensor((x - mean) / std, dtype=torch.float32)
    ct = torch.tensor(np.asarray(c, np.float32))
    bce = nn.BCEWithLogitsLoss()
    truth_all = np.asarray(c).astype(bool)
    stats: dict[str, float] = {}

    def report(ep: int, out: Any, rows: np.ndarray) -> None:
        said, truth = (out > 0).numpy(), truth_all[rows]
        stats.update({"coast_accuracy": float(np.mean(said == truth)),
                      "coast_precision": float(np.sum(said & truth) / max(1, np.sum(said))),
                      "coast_recall": float(np.sum(said & truth) / max(1, np.sum(truth))),
                      "coast_share": float(np.mean(truth))})
        if log is not None:
            print(f"coast epoch {ep}: held-out accuracy {stats['coast_accuracy']:.4f}, precision "
                  f"{stats['coast_precision']:.3f}, recall {stats['coast_recall']:.3f}", file=log, flush=True)

    weights, _ = _train_mlp(xn, lambda out, b: bce(out, ct[b]), epochs, seed, rng, report)
    return weights, stats


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m agents.planner", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(DEFAULT_DIR), help="folder for planner.npz and report.json")
    ap.add_argument("--nedc-windows", type=int, default=120, help="NEDC 120 s windows (seeds 0..N-1)")
    ap.add_argument("--random-cycles", type=int, default=200, help="synthetic 200 s cycles (seeds 0..N-1)")
    ap.add_argument("--epochs", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--coast", action="store_true",
                    help="a second head: where the dp coasts (all motors idle); see the module docstring")
    args = ap.parse_args(argv)
    for name, least in (("nedc_windows", 0), ("random_cycles", 0), ("epochs", 1)):
        if getattr(args, name) < least:
            ap.error(f"--{name.replace('_', '-')} = {getattr(args, name)}; allowed: an integer >= {least}")
    if args.nedc_windows + args.random_cycles == 0:
        ap.error("--nedc-windows and --random-cycles are both 0; allowed: at least one trace")
    import torch

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    parts, skipped = [], {}
    for kind, n in (("nedc", args.nedc_windows), ("random", args.random_cycles)):
        if n:
            x, y, c, s = collect(kind, range(n), log=sys.stdout)
            parts.append((x, y, c))
            skipped[kind] = s
    x, y, c = (np.concatenate([p[j] for p in parts]) for j in range(3))
    planner, stats = fit(x, y, args.epochs, args.seed, log=sys.stdout)
    if args.coast:
        planner.coast_weights, coast_stats = fit_coast(x, c, planner.mean, planner.std, args.epochs, args.seed,
                                                       log=sys.stdout)
        stats.update(coast_stats)
    minutes = (time.perf_counter() - t0) / 60.0
    cmd = "python -m agents.planner " + " ".join(argv if argv is not None else sys.argv[1:])
    planner.meta = {"command": cmd.strip(), "nedc_windows": args.nedc_windows,
                    "random_cycles": args.random_cycles, "skipped": skipped, "dp_margin_kmh": DP_MARGIN_KMH,
                    "features": list(FEATURES),
                    "hidden": list(HIDDEN), "coast_head": bool(args.coast), "minutes": round(minutes, 2), **stats}
    path = planner.save(args.out)
    (Path(args.out) / "report.json").write_text(json.dumps(planner.meta, indent=1) + "\n")
    print(f"wrote {path} ({minutes:.1f} min): held-out RMSE {stats['val_rmse_mps']:.3f} m/s "
          f"(the offsets' RMS {stats['target_rms_mps']:.3f} m/s), {stats['samples']} samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())
