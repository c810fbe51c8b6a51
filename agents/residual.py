"""Residual policies on top of OTD: a policy's structure as a frozen spec of named parts.

The policy sees the env's observation with the OTD action appended (and the extra entries
its parts add) and its outputs correct what OTD is asked to do; OTD (the baseline ``otd``,
reading the same observation, nothing else) still allocates the wheel torques. A policy's
structure is a :class:`PolicySpec`, a frozen dataclass of named parts:

==============  ============================================================================
part            what it does (each a small class below, with its rule and units)
==============  ============================================================================
``target``      where the driver's target speed comes from: :class:`TraceTarget` (the
                trace, the shift limited to the output's range) or :class:`PlannerTarget`
                (the trace plus the distilled eco planner's offset, limited by the
                planner's guard; with ``coast`` its coast head idles the motors)
``outputs``     what each policy output drives and its range, in order:
                :class:`TargetShift` (the driver's target-speed shift, +-scale m/s) and
                :class:`YawGain` (a gain in [0, 1] on the signed yaw-rate error, added to
                the yaw-moment demand OTD allocates: the yaw path)
``keeper``      :class:`DistanceKeeper`: a pull on the target against the distance error,
                optionally with a :class:`Corridor`, and whether the policy sees the error
``hold``        :class:`DecisionHold`: the policy decides every k control steps (every output held)
``turn_hold``   :class:`TurnHold`: in a turn the last target stays (then limited again)
``grip_floor``  :class:`GripFloor`: near the friction limit the target is not below the trace
==============  ============================================================================

:meth:`Residual.act` applies them in one fixed order, every step, per car:

1. ``s = TargetShift(a_0)`` [m/s] (0 without the output);
2. plus the source's offset ``p`` [m/s] (the planner's; none for the trace, or without the
   planner's profile, ``without=("planner",)``);
3. minus the keeper's pull ``g e`` (plus the corridor's) [m/s], ``e`` the distance driven
   minus the trace's so far [m];
4. limited by the source (:meth:`TraceTarget.limit`: ``+-scale``; :meth:`PlannerTarget.limit`:
   the guard, :meth:`agents.planner.Planner.guard`);
5. in a turn, the last step's target (limited again) instead (:class:`TurnHold`);
6. near the friction limit, at least 0 (limited again) (:class:`GripFloor`);
7. where the coast head and its guard say coast (the guard alone without the head,
   ``without=("coast_head",)``), the car's own speed (the driver's integral does not wind up;
   :meth:`agents.planner.Planner.coast`);
8. written as the driver's target shift (``EnvCore.v_offset``; the trace, its band and the
   metrics keep the reference) on the decision steps (:class:`DecisionHold`); it takes effect
   from the driver's next demand and never at a standstill;
9. the yaw-moment demand OTD reads shifted by the yaw gain (:class:`YawGain`);
10. OTD's allocation of the (shifted) demands; a coasting car gets the zero action (all four
    motors idle).

The presets (:data:`PRESETS`, a run's ``config.json`` ``residual_mode``) are the recipes that
are committed and reported; :func:`without` takes hand-made parts (:data:`PARTS`) out of one, the
ablation of ``train.py --residual-without`` (``config.json`` ``residual_without``):

* ``"speed"`` (the ``EVCycle-v0`` specialists): the trace, one output shifting the target by
  ``+-scale`` m/s, held ``hold`` steps (training repeats each decision, :mod:`agents.sb3_vec`):
  a speed target needs no 50 Hz decisions, and a k times shorter horizon in decisions lets the
  learner see what slowing down costs later. A shift in ``Td`` alone is undone by the driver's
  integral action; a shift of its target is not. With ``distance_gain = g > 0`` [1/s] a
  proportional keeper ``- g e`` is added (the sum limited to ``+-scale``) and the policy sees
  ``e / 10 m``: the distance criterion (within 0.5 % of the trace's) is a constraint over the
  whole cycle, which a policy that cannot see its position cannot hold;
* ``"plan+yaw-grip"`` (the generalist, ``agents/trained/generalist/sac_gripnoke-seed*``): the
  coast planner (``agents/trained/generalist/planner-coast``, needs ``preview=True``), output 0
  the target shift ``+-scale`` on top of the planner's offset, output 1 the yaw gain; the
  keeper ``g = distance_gain`` (> 0; the recipe's 0.005) with a corridor of
  :data:`CORRIDOR_FRAC_GRIP` per metre of the trace so far plus :data:`CORRIDOR_M`; the turn hold
  and the grip floor. The policy sees the planner's offset and ``e / 10 m`` as its last two
  entries. The turn hold: a car that slows in a turn
  sideslips more (load moves off the rear axle, and below the speed where the steady-state
  sideslip changes sign a slower car has more of it), and a target that only may not fall
  would keep every upward spike of the policy's output to the turn's end. The grip floor: on
  the mu 0.55 lane change the slowing toward a target set just before the turn, not the yaw
  gain, raised the peak sideslip (``benchmarks/yaw_gain.py`` prints both); the policy may slow
  before and after such a turn, not in it.

:func:`planner_spec` is the agents ``planner`` and ``planner-coast`` (:class:`PlannerAgent`):
the planner's target with its keeper and no learned output, OTD driving the planner's profile.
With every output 0 a preset is OTD on its target; the residual modes that no kept run uses
left the code (``docs/experiments.md`` lists them with the commit that holds them).

OTD acts on every car of a vector env in one call (:meth:`baselines.otd.OTD.predict`, one
compiled loop over the batch), bit-identical to one call per car.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from agents.planner import (
    AGENT_DISTANCE_GAIN,
    COAST_DIR,
    DEFAULT_DIR,
    Bounds,
    Planner,
    bounds,
    speed_excess,
)
from otd_gym.envs import spaces as S
from otd_gym.params import G

YAW_GAIN_MOMENT = 4000.0  # [N m] the yaw gain's moment at full output and error YAW_ERROR_GATE
YAW_ERROR_GATE = 0.02  # [rad/s] yaw-rate error at which the yaw gain acts in full
TURN_YAW_RATE = 0.05  # [rad/s] desired yaw rate from which the turn hold holds the target
GRIP_FRAC = 0.3  # lateral acceleration / (g mu_min) from which the grip floor keeps the trace's speed
CORRIDOR_FRAC_GRIP = 0.004  # the "plan+yaw-grip" corridor's half-width per metre of the trace so far
CORRIDOR_M = 2.0  # [m] and its half-width at the start
CORRIDOR_GAIN = 0.05  # [1/s] the keeper's pull per metre outside the corridor
_MYAW = S.index("yaw_moment_demand")
_MYAW_SCALE = float(S.OBS_FIELDS[_MYAW][1])  # [N m] per observation unit
_RREF = S.index("yaw_rate_ref")
_RREF_SCALE = float(S.OBS_FIELDS[_RREF][1])  # [rad/s] per observation unit
_R = S.index("yaw_rate")
_R_SCALE = float(S.OBS_FIELDS[_R][1])  # [rad/s] per observation unit
_U = S.index("speed")
_U_SCALE = float(S.OBS_FIELDS[_U][1])  # [m/s] per observation unit
_MU = [S.index(f"mu_{w}") for w in S.WHEELS]
_MU_SCALE = float(S.OBS_FIELDS[_MU[0]][1])  # [-] per observation unit


def _yaw_rate_error(obs: np.ndarray) -> np.ndarray:
    """``r_ref - r`` [rad/s], per observation (in the observation's own precision)."""
    return obs[..., _RREF] * _RREF_SCALE - obs[..., _R] * _R_SCALE


def near_grip_limit(obs: np.ndarray, frac: float = GRIP_FRAC) -> np.ndarray:
    """Whether the desired lateral acceleration ``|u r_ref|`` is at least ``frac g mu_min``
    (``mu_min`` the lowest friction under the four wheels), per observation."""
    mu = np.min(obs[..., _MU], axis=-1) * _MU_SCALE
    return np.abs(obs[..., _U] * _U_SCALE * obs[..., _RREF] * _RREF_SCALE) >= frac * G * mu


# -- the parts -----------------------------------------------------------------------------
@dataclass(frozen=True)
class TraceTarget:
    """The driver's target is the trace's speed plus the shift; the shift is limited to
    ``+-limit`` [m/s] (the target-shift output's range, also after the distance keeper)."""

    limit: float

    def limit_shift(self, obs: np.ndarray, shift: np.ndarray, at: Bounds | None = None) -> np.ndarray:
        """``shift`` [m/s] clipped to ``+-limit`` (``at`` is not read)."""
        return np.clip(shift, -self.limit, self.limit)


@dataclass(frozen=True)
class PlannerTarget:
    """The driver's target is the trace's speed plus the eco planner's offset ``p`` [m/s]
    (:class:`agents.planner.Planner`, loaded from ``path``; it reads the look-ahead
    observation, ``preview=True``) plus the shift, limited to the band the look-ahead shows
    (:meth:`agents.planner.Planner.guard`). With ``coast`` the planner must have a coast head,
    and where the head and its guard say coast (:meth:`agents.planner.Planner.coast`) the car
    coasts: all four motors idle, its target its own speed. A planner with a head coasts in
    any case (``coast`` only demands the head)."""

    path: str = str(COAST_DIR)
    coast: bool = True
    use_coast: bool = True  # False: the coast head is not used (the ablation ``without=("coast",)``)
    # False: the head's verdict is taken as yes, so the coast guard alone decides where the car
    # coasts (the ablation ``without=("coast_head",)``)
    coast_head: bool = True
    guard: bool = True  # False: the shift is not limited (the ablation ``without=("guard",)``)
    # False: the planner's offset is neither added to the target nor observed; its guard and
    # coast head (rules on the look-ahead) stay (the ablation ``without=("planner",)``)
    profile: bool = True

    def load(self) -> Planner:
        """The planner, checked for the coast head ``coast`` demands."""
        planner = Planner.load(self.path)
        self.check(planner)
        return planner

    def check(self, planner: Planner) -> None:
        if self.coast and not planner.has_coast:
            raise ValueError(f"residual: the planner has no coast head; allowed: one built with "
                             f"`python -m agents.planner --coast` (default {COAST_DIR})")

    def limit_shift(self, obs: np.ndarray, shift: np.ndarray, at: Bounds | None = None) -> np.ndarray:
        """``shift`` [m/s] limited to the guard (as it is without one); ``at``: the observation's
        :func:`agents.planner.bounds`, where the caller has them already."""
        return Planner.guard(obs, shift, at) if self.guard else shift


@dataclass(frozen=True)
class TargetShift:
    """Policy output -> the driver's target-speed shift ``scale * clip(a, -1, 1)`` [m/s]."""

    scale: float

    def __call__(self, a: np.ndarray) -> np.ndarray:
        return self.scale * np.clip(a, -1.0, 1.0)


@dataclass(frozen=True)
class YawGain:
    """Policy output -> a gain ``k = (1 + clip(a, -1, 1)) / 2`` in [0, 1] on the signed yaw-rate
    error: the yaw-moment demand OTD allocates is raised by ``moment * k * clip((r_ref - r) /
    error_gate, -1, 1)`` [N m]. The policy chooses how much stronger than OTD's own (LQR) yaw
    correction is (none at ``a = -1``), never its sign; where the car tracks the desired yaw
    rate (error 0) the demand stays OTD's."""

    moment: float = YAW_GAIN_MOMENT
    error_gate: float = YAW_ERROR_GATE

    @staticmethod
    def gain(a: np.ndarray) -> np.ndarray:
        return 0.5 * (1.0 + np.clip(a, -1.0, 1.0))

    def shifted(self, obs: np.ndarray, a: np.ndarray) -> np.ndarray:
        """A copy of ``obs`` with the yaw-moment demand raised for output ``a``."""
        out = obs.copy()
        err = _yaw_rate_error(obs)
        out[..., _MYAW] = out[..., _MYAW] + self.moment / _MYAW_SCALE * self.gain(a) * np.clip(
            err / self.error_gate, -1.0, 1.0)
        return out


Output = TargetShift | YawGain  # a policy output and what it drives


@dataclass(frozen=True)
class Corridor:
    """Distances within ``|e| <= frac d_ref + m`` [m] (``d_ref`` the trace's distance so far)
    draw no extra pull; outside, the keeper adds ``gain`` [1/s] times the excess, with ``e``'s
    sign. The distance criterion (within 0.5 % of the trace's) is relative, and so is the
    corridor; a proportional keeper alone lets a policy whose speed output sits below the trace
    settle where the pull balances it."""

    frac: float = CORRIDOR_FRAC_GRIP
    m: float = CORRIDOR_M
    gain: float = CORRIDOR_GAIN

    def pull(self, e: np.ndarray, d_ref: np.ndarray) -> np.ndarray:
        """The corridor's pull [m/s] for distance errors ``e`` and trace distances ``d_ref`` [m]."""
        excess = np.maximum(0.0, np.abs(e) - (self.frac * d_ref + self.m))
        return self.gain * np.sign(e) * excess


@dataclass(frozen=True)
class DistanceKeeper:
    """A pull ``gain * e`` [m/s] subtracted from the target shift, ``e`` the distance driven
    minus the trace's so far [m] (the trace's schedule, as a driver keeps it), plus the
    :class:`Corridor`'s; ``observed``: the policy sees ``e / 10 m`` (clipped to the
    observation's range) as its last entry."""

    gain: float
    corridor: Corridor | None = None
    observed: bool = True

    def pull(self, e: np.ndarray, d_ref: np.ndarray) -> np.ndarray:
        pull = self.gain * e
        if self.corridor is not None:
            pull = pull + self.corridor.pull(e, d_ref)
        return pull


@dataclass(frozen=True)
class DecisionHold:
    """The policy decides every ``k`` control steps (at step indices 0, k, 2k, ... of the
    episode): its outputs are taken there and held in between (the target shift and the
    yaw gain alike), while OTD, the planner's offset and the yaw-rate error the gain
    multiplies still act every step (training repeats each decision k steps alike)."""

    k: int = 1

    def decides(self, kidx: np.ndarray) -> np.ndarray:
        """Whether each car decides at its step index ``kidx``."""
        return np.asarray(kidx) % self.k == 0


@dataclass(frozen=True)
class TurnHold:
    """In a turn (``|r_ref| >= yaw_rate`` [rad/s]) the target shift stays the last step's
    (limited again by the target source)."""

    yaw_rate: float = TURN_YAW_RATE

    def turning(self, obs: np.ndarray) -> np.ndarray:
        return np.abs(obs[..., _RREF] * _RREF_SCALE) >= self.yaw_rate


@dataclass(frozen=True)
class GripFloor:
    """Near the friction limit (``|u r_ref| >= frac g mu_min``, :func:`near_grip_limit`) the
    target shift is at least 0, the trace's own speed (limited again by the target source)."""

    frac: float = GRIP_FRAC

    def near(self, obs: np.ndarray) -> np.ndarray:
        return near_grip_limit(obs, self.frac)

    @staticmethod
    def floor(shift: np.ndarray) -> np.ndarray:
        return np.maximum(shift, 0.0)


@dataclass(frozen=True)
class PolicySpec:
    """A residual policy's structure (module docstring): its named parts, applied by
    :class:`Residual` in the fixed order listed there."""

    name: str
    target: TraceTarget | PlannerTarget
    outputs: tuple[Output, ...]
    keeper: DistanceKeeper | None = None
    hold: DecisionHold = DecisionHold()
    turn_hold: TurnHold | None = None
    grip_floor: GripFloor | None = None

    def __post_init__(self) -> None:
        kinds = [type(o) for o in self.outputs]
        if kinds not in ([], [TargetShift], [TargetShift, YawGain]) or (
                isinstance(self.target, TraceTarget) and not kinds):
            raise ValueError(f"policy spec {self.name!r}: outputs {[k.__name__ for k in kinds]}; allowed: "
                             "[TargetShift], [TargetShift, YawGain], or none on a planner target")
        if not (isinstance(self.hold.k, int) and self.hold.k >= 1) or (self.hold.k > 1 and not kinds):
            raise ValueError(f"residual hold = {self.hold.k!r}; allowed: 1, or an integer >= 1 with a learned "
                             "output (the hold holds the policy's decisions)")

    @property
    def action_size(self) -> int:
        return len(self.outputs)

    @property
    def shift(self) -> TargetShift | None:
        return next((o for o in self.outputs if isinstance(o, TargetShift)), None)

    @property
    def yaw(self) -> YawGain | None:
        return next((o for o in self.outputs if isinstance(o, YawGain)), None)

    @property
    def extra_obs(self) -> int:
        """Entries the policy's observation has after the OTD action: the planner's offset
        (planner target), then the distance error / 10 m (an observed keeper)."""
        return int(isinstance(self.target, PlannerTarget) and self.target.profile) + int(
            self.keeper is not None and self.keeper.observed)


# -- the presets ---------------------------------------------------------------------------
def _speed(scale: float, hold: int, distance_gain: float) -> PolicySpec:
    return PolicySpec("speed", TraceTarget(scale), (TargetShift(scale),),
                      DistanceKeeper(distance_gain) if distance_gain > 0 else None, DecisionHold(hold))


def _plan_yaw_grip(scale: float, hold: int, distance_gain: float) -> PolicySpec:
    return PolicySpec("plan+yaw-grip", PlannerTarget(str(COAST_DIR), coast=True), (TargetShift(scale), YawGain()),
                      DistanceKeeper(distance_gain, Corridor()), DecisionHold(hold), TurnHold(), GripFloor())


#: residual_mode -> the spec of the committed, reported recipe that uses it
PRESETS = {"speed": _speed, "plan+yaw-grip": _plan_yaw_grip}
MODES = tuple(PRESETS)
#: the hand-made parts a spec can be trained and judged without (issue 24's ablation): the
#: distilled planner's speed profile (``planner``: its offset neither added nor observed), its
#: guard and coast head (``coast``: no coasting at all; ``coast_head``: the head's
#: verdict taken as yes, the coast guard alone deciding), the distance keeper (and its
#: observation), the keeper's corridor, the turn hold, the grip floor and the yaw-gain output
PARTS = ("planner", "guard", "coast", "coast_head", "keeper", "corridor", "turn_hold", "grip_floor", "yaw_gain")


def _has(spec: PolicySpec, part: str) -> bool:
    t = spec.target
    return {"planner": isinstance(t, PlannerTarget) and t.profile,
            "guard": isinstance(t, PlannerTarget) and t.guard,
            "coast": isinstance(t, PlannerTarget) and t.use_coast,
            "coast_head": isinstance(t, PlannerTarget) and t.use_coast and t.coast_head,
            "keeper": spec.keeper is not None,
            "corridor": spec.keeper is not None and spec.keeper.corridor is not None,
            "turn_hold": spec.turn_hold is not None,
            "grip_floor": spec.grip_floor is not None,
            "yaw_gain": spec.yaw is not None}[part]


def without(spec: PolicySpec, parts: tuple[str, ...] | list[str]) -> PolicySpec:
    """``spec`` with the hand-made ``parts`` (:data:`PARTS`) taken out, the rest as it is; its
    name says which. A part the spec does not have is a ValueError naming those it has."""
    from dataclasses import replace

    parts = tuple(parts)
    for part in parts:
        if part not in PARTS or not _has(spec, part):
            have = [q for q in PARTS if _has(spec, q)]
            raise ValueError(f"residual without = {part!r}: not a part of {spec.name!r}; allowed: "
                             f"{', '.join(have)}")
        t = spec.target
        if part in ("planner", "guard", "coast", "coast_head"):
            flag = {"planner": "profile", "guard": "guard", "coast": "use_coast", "coast_head": "coast_head"}[part]
            spec = replace(spec, target=replace(t, **{flag: False}))
        elif part == "keeper":
            spec = replace(spec, keeper=None)
        elif part == "corridor":
            spec = replace(spec, keeper=replace(spec.keeper, corridor=None))
        elif part == "yaw_gain":
            spec = replace(spec, outputs=tuple(o for o in spec.outputs if not isinstance(o, YawGain)))
        else:
            spec = replace(spec, **{part: None})
    return replace(spec, name=f"{spec.name} without {'+'.join(parts)}") if parts else spec


def preset(mode: str, scale: float, hold: int = 1, distance_gain: float = 0.0,
           without_parts: tuple[str, ...] | list[str] = ()) -> PolicySpec:
    """The spec of a run's ``residual_mode`` with its scale [m/s], hold [control steps] and
    distance gain [1/s] (``config.json``'s ``residual``, ``residual_hold``,
    ``residual_distance_gain``), less the parts ``without_parts`` (``residual_without``,
    :func:`without`)."""
    if mode not in PRESETS:
        raise ValueError(f"residual mode = {mode!r}; allowed: {', '.join(MODES)} (docs/experiments.md lists "
                         "the removed ones and the commit that has them)")
    if not (isinstance(scale, (int, float)) and 0.0 < float(scale) <= 2.0):
        raise ValueError(f"residual scale = {scale!r}; allowed range (0, 2]")
    if not (isinstance(hold, int) and hold >= 1):
        raise ValueError(f"residual hold = {hold!r}; allowed: an integer >= 1 (control steps per decision)")
    if not (isinstance(distance_gain, (int, float)) and 0.0 <= distance_gain <= 1.0):
        raise ValueError(f"residual distance_gain = {distance_gain!r}; allowed: 0, or in (0, 1] 1/s")
    if mode == "plan+yaw-grip" and distance_gain == 0 and "keeper" not in without_parts:
        raise ValueError("residual distance_gain = 0 for mode 'plan+yaw-grip'; allowed: (0, 1] 1/s, its "
                         "distance keeper's gain (the recipe's 0.005), or the mode without its keeper "
                         "(without_parts=['keeper'], train.py --residual-without keeper)")
    return without(PRESETS[mode](float(scale), hold, float(distance_gain)), without_parts)


def planner_spec(path: str | Path = DEFAULT_DIR, distance_gain: float = AGENT_DISTANCE_GAIN) -> PolicySpec:
    """The agents ``planner`` / ``planner-coast``: OTD on the planner's guarded profile with a
    proportional keeper of ``distance_gain`` [1/s] (0: none), no learned output; a planner with
    a coast head coasts."""
    if not (isinstance(distance_gain, (int, float)) and 0.0 <= distance_gain <= 1.0):
        raise ValueError(f"planner distance_gain = {distance_gain!r}; allowed: [0, 1] 1/s (0: no keeper)")
    return PolicySpec("planner", PlannerTarget(str(path), coast=False), (),
                      DistanceKeeper(float(distance_gain), observed=False))


def residual_observation_space(n_envs: int | None = None, extra: int = 0, n_obs: int | None = None) -> spaces.Box:
    """The policy's observation: the env's ``n_obs`` entries (default: the base table; more
    with the env's look-ahead option), OTD's four actions and ``extra`` entries."""
    n = (len(S.OBS_FIELDS) if n_obs is None else int(n_obs)) + 4 + extra
    shape = (n,) if n_envs is None else (n_envs, n)
    return spaces.Box(-S.OBS_CLIP, S.OBS_CLIP, shape=shape, dtype=np.float32)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.array_equal(a, b))


def augment(obs: np.ndarray, a_otd: np.ndarray) -> np.ndarray:
    """Observation(s) with the OTD action appended."""
    return np.concatenate([obs, a_otd], axis=-1).astype(np.float32)


# -- the composition -----------------------------------------------------------------------
class Residual:
    """OTD plus a learned correction, structured by a :class:`PolicySpec` (module docstring).

    ``Residual(env, scale, mode, hold, distance_gain, without_parts=...)`` builds the preset
    ``mode`` (:func:`preset`); ``spec=`` gives the spec itself (then ``scale``, ``mode``, ``hold`` and
    ``distance_gain`` are read from it). ``planner``: the planner of a planner target (default:
    the one at the target's path)."""

    def __init__(self, env: Any, scale: float = 0.5, mode: str = "speed", hold: int = 1,
                 distance_gain: float = 0.0, planner: Planner | None = None, *,
                 spec: PolicySpec | None = None, without_parts: tuple[str, ...] | list[str] = ()) -> None:
        from baselines.otd import OTD

        self.spec = spec if spec is not None else preset(mode, scale, hold, distance_gain, without_parts)
        s = self.spec
        self.mode = s.name
        self.scale = s.shift.scale if s.shift is not None else 0.0
        self.hold = s.hold.k
        self.distance_gain = float(distance_gain) if spec is None else (s.keeper.gain if s.keeper else 0.0)
        self.otd = OTD(env)
        self.core = None
        self.planner = None
        self._memo_otd: tuple[np.ndarray, np.ndarray] | None = None
        self._memo_plan: tuple[np.ndarray, np.ndarray] | None = None
        self._held: np.ndarray | None = None  # the outputs of each car's last decision (hold > 1)
        if isinstance(s.target, PlannerTarget):
            if planner is None:
                self.planner = s.target.load()
            else:
                s.target.check(planner)
                self.planner = planner
        self.bind(env)

    def bind(self, env: Any) -> None:
        """Act on ``env`` (the residual writes its target-speed shift into its core)."""
        core = getattr(getattr(env, "unwrapped", env), "core", None)
        self.n_obs = None if core is None else int(core.n_obs)
        self.core = core
        if self.planner is not None and self.n_obs is not None:
            from otd_gym.envs import layout as L

            if self.n_obs != L.N_OBS_PREVIEW:
                raise ValueError(f"residual mode {self.mode!r}: the env observation has {self.n_obs} entries; "
                                 f"allowed: {L.N_OBS_PREVIEW} (make the env with preview=True)")

    @property
    def plan_gain(self) -> float:
        """The keeper's gain [1/s] (0 without a keeper)."""
        return self.spec.keeper.gain if self.spec.keeper is not None else 0.0

    @property
    def action_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(self.spec.action_size,), dtype=np.float32)

    @property
    def extra_obs(self) -> int:
        return self.spec.extra_obs

    def observation_space(self, n_envs: int | None = None) -> spaces.Box:
        return residual_observation_space(n_envs, self.extra_obs, self.n_obs)

    def _distances(self) -> tuple[np.ndarray, np.ndarray]:
        """Distance driven and the trace's so far [m], per car (the core's accumulators)."""
        from otd_gym import metrics as M
        from otd_gym.envs import core as C

        acc = self.core.state[:, C.C_ACC:C.C_ACC + M.N_ACC]
        return acc[:, M.A_DIST], acc[:, M.A_DIST_REF]

    def distance_error(self) -> np.ndarray:
        """Distance driven minus the trace's so far [m], per car (the core's accumulators)."""
        d, d_ref = self._distances()
        return d - d_ref

    def keeper_pull(self) -> np.ndarray:
        """The keeper's pull [m/s] (subtracted from the target shift), per car (0 without one)."""
        d, d_ref = self._distances()
        if self.spec.keeper is None:
            return np.zeros_like(d)
        return self.spec.keeper.pull(d - d_ref, d_ref)

    def _with_distance(self, x: np.ndarray, e: Any) -> np.ndarray:
        """``x`` with the distance error / 10 m appended (``e`` [m] overrides the cars')."""
        e = (self.distance_error() if e is None else np.asarray(e, float)) / 10.0
        e = e.reshape(-1)[0] if x.ndim == 1 else e
        return np.concatenate([x, np.clip(np.atleast_1d(e), -S.OBS_CLIP, S.OBS_CLIP).reshape(
            x.shape[:-1] + (1,))], axis=-1).astype(np.float32)

    def otd_action(self, obs: np.ndarray) -> np.ndarray:
        """OTD's action(s) for observation(s), every car in one call. The last one is kept:
        ``act`` is called with the observation ``observe`` was, and OTD then sees that
        observation again wherever the yaw gain leaves the demand as it is."""
        obs = np.asarray(obs, np.float32)
        if self._memo_otd is not None and _same(self._memo_otd[0], obs):
            return self._memo_otd[1].copy()
        a = self.otd.predict(obs)[0]
        self._memo_otd = (obs.copy(), a.copy())
        return a

    def plan_offset(self, obs: np.ndarray) -> np.ndarray:
        """The planner's offset [m/s] for observation(s). The last one is kept, as OTD's
        action is (:meth:`otd_action`)."""
        obs = np.asarray(obs, np.float32)
        if self._memo_plan is not None and _same(self._memo_plan[0], obs):
            return self._memo_plan[1].copy()
        p = np.asarray(self.planner.offset(obs))
        self._memo_plan = (obs.copy(), p.copy())
        return p

    def observe(self, obs: np.ndarray, e: Any = None) -> np.ndarray:
        """The policy's observation(s): the env's with the OTD action appended, then the
        planner's offset (planner target) and the distance error / 10 m (an observed keeper;
        ``e`` [m] overrides it, for a last observation whose car has been reset already)."""
        x = augment(obs, self.otd_action(obs))
        if self.planner is not None and self.spec.target.profile:
            p = np.asarray(self.plan_offset(obs), np.float32)
            x = np.concatenate([x, p[..., None]], axis=-1).astype(np.float32)
        if self.spec.keeper is not None and self.spec.keeper.observed:
            x = self._with_distance(x, e)
        return x

    def target_shift(self, obs: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Steps 1-7 of the module docstring: the driver's target shift [m/s] and where the
        cars coast (None without a coast head), per observation."""
        s = self.spec
        at = bounds(obs) if self.planner is not None else None  # the guard's reading, once per step

        def limit(sh: np.ndarray) -> np.ndarray:
            return s.target.limit_shift(obs, sh, at)

        shift = self.plan_offset(obs) if self.planner is not None and s.target.profile else None  # 2 (+ 1 below)
        if s.shift is not None:  # 1
            out = s.shift(a[..., 0])
            shift = out if shift is None else shift + out
        if s.keeper is not None:  # 3
            shift = shift - self.keeper_pull().reshape(np.shape(shift))
        shift = limit(shift)  # 4
        if s.turn_hold is not None:
            held = limit(self.core.v_offset.reshape(np.shape(shift)))
            shift = np.where(s.turn_hold.turning(obs), held, shift)
        if s.grip_floor is not None:
            shift = np.where(s.grip_floor.near(obs), limit(s.grip_floor.floor(shift)), shift)
        coast = self.planner.coast(obs, shift, head=s.target.coast_head, at=at) if self.planner is not None \
            and self.planner.has_coast and s.target.use_coast else None
        if coast is not None and np.any(coast):
            # a coasting car's target is its own speed: the driver's error and integral stay
            # at 0 (no wind-up for the demand after the coast)
            shift = np.where(coast, speed_excess(obs), shift)
        return shift, coast

    def act(self, obs: np.ndarray, a_policy: np.ndarray) -> np.ndarray:
        """The action(s) the car receives for env observation(s) and policy output(s)."""
        obs = np.asarray(obs, np.float32)
        a = np.asarray(a_policy, float)
        decide = self.spec.hold.decides(self.core.kidx)
        if self.hold > 1 and a.shape[-1]:  # the outputs of each car's last decision (DecisionHold)
            a2 = np.atleast_2d(a)
            if self._held is None or self._held.shape != a2.shape:
                self._held = a2.copy()
            self._held[decide] = a2[decide]
            a = self._held.reshape(a.shape).copy()
        shift, coast = self.target_shift(obs, a)
        self.core.v_offset[decide] = np.broadcast_to(shift, self.core.v_offset.shape)[decide]
        yaw = self.spec.yaw
        action = self.otd_action(obs if yaw is None else yaw.shifted(obs, a[..., 1]))
        if coast is not None and np.any(coast):
            action = np.where(np.asarray(coast)[..., None], 0.0, action).astype(action.dtype)
        return action


class PlannerAgent:
    """The agent ``planner``: OTD driving the planner's guarded speed profile, nothing learned
    by RL on top (:func:`planner_spec`). It reads the env's observation only and needs the
    look-ahead (``preview=True``).

        python -m otd_gym evaluate --agent planner --env otd_gym/EVCycle-v0 --env-kwargs preview=true

    ``distance_gain`` [1/s]: the distance keeper's gain (:data:`agents.planner.AGENT_DISTANCE_GAIN`,
    the one of the first plan-mode runs). A weaker keeper saves energy on NEDC: with 0.005 whole
    NEDC takes 4059.83 kJ (-1.66 % vs otd, -0.09 % distance) against 4072.86 kJ with 0.02.
    Before the guard pulled an overshooting car back, 0.005 lost the trace on route_urban and
    ARTEMIS motorway 130 and 150 as well as ARTEMIS rural; with the pull-back it keeps ARTEMIS
    motorway 130 (``python -m otd_gym evaluate --agent planner --agent-kwargs
    distance_gain=0.005 --env otd_gym/EVCycle-v0 --env-kwargs
    cycle=../shared/data/cycles/artemis_motorway_130.csv preview=true``), not yet judged on
    every row, so 0.02 stays the default.
    """

    name = "planner"

    def __init__(self, env: Any, path: str | Path = DEFAULT_DIR,
                 distance_gain: float = AGENT_DISTANCE_GAIN) -> None:
        self.path = Path(path)
        self._res = Residual(env, spec=planner_spec(self.path, distance_gain))

    def bind(self, env: Any) -> None:
        self._res.bind(env)

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(obs, np.float32)
        return self._res.act(obs, np.zeros(obs.shape[:-1] + (0,))), state


class CoastPlannerAgent(PlannerAgent):
    """The agent ``planner-coast``: :class:`PlannerAgent` on the planner with a coast head
    (:data:`agents.planner.COAST_DIR`): OTD on the distilled speed profile, all motors idle
    where the head and the coast guard say coast. Nothing learned by RL.

        python -m otd_gym evaluate --agent planner-coast --env otd_gym/EVCycle-v0 --env-kwargs preview=true
    """

    name = "planner-coast"

    def __init__(self, env: Any, path: str | Path = COAST_DIR,
                 distance_gain: float = AGENT_DISTANCE_GAIN) -> None:
        super().__init__(env, path, distance_gain)
        if not self._res.planner.has_coast:
            raise ValueError(f"planner-coast: the planner in {str(self.path)!r} has no coast head; allowed: "
                             "one built with `python -m agents.planner --coast`")


__all__ = ["MODES", "PARTS", "PRESETS", "CoastPlannerAgent", "Corridor", "DecisionHold", "DistanceKeeper", "GripFloor",
           "PlannerAgent", "PlannerTarget", "PolicySpec", "Residual", "TargetShift", "TraceTarget", "TurnHold",
           "YawGain", "near_grip_limit", "planner_spec", "preset",
           "residual_observation_space", "without"]
