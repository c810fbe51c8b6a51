"""Residual policies on top of OTD (a documented option, labelled "residual" in reports).

The policy sees the env's observation with the OTD action appended (52 entries). Three
ways to correct OTD (``mode``):

* ``"action"``: a per-wheel correction, ``a = clip(a_otd + scale * a_policy, -1, 1)``;
* ``"axle"``: the same, averaged over each axle's two wheels (FL with FR, RL with RR), so
  the correction carries no yaw moment (on a drive cycle an asymmetric correction yaws the
  car and OTD's yaw controller then spends the torque fighting it);
* ``"demand"``: a one-number policy offsets the driver's torque demand,
  ``Td' = Td + scale * a_policy * Td_scale`` (``Td_scale = 4 T_peak beta_g``), and OTD
  distributes ``Td'``: the policy shapes the speed profile, OTD keeps the allocation;
* ``"speed"``: a one-number policy shifts the driver's target speed by ``scale * a_policy``
  [m/s] (``EnvCore.v_offset``; the trace, its band and the metrics keep the reference): the
  policy chooses where in the tolerance band to drive, the driver (with its integrator)
  follows, and OTD distributes. A shift in ``Td`` alone is undone by the driver's integral
  action; a shift of its target is not. The shift takes effect from the driver's next
  demand (one control step later) and is never applied at a standstill. With ``hold = k``
  the policy decides every k control steps (at step indices 0, k, 2k, ... of the episode;
  the shift is held in between while OTD still acts every step): a speed target needs no
  50 Hz decisions, and a k times shorter horizon in decisions lets the learner see what
  slowing down costs later (training repeats each decision k times, agents.sb3_vec).
  With ``distance_gain = g > 0`` [1/s] a fixed distance keeper is added to the policy's
  shift, ``- g e`` with ``e`` the distance driven minus the trace's so far [m] (the trace's
  schedule, as a driver keeps it), the sum limited to ``+-scale``; the policy sees
  ``e / 10 m`` as a 53rd entry. The distance criterion (within 0.5 % of the trace's) is a
  constraint over the whole cycle, which a policy that cannot see its position cannot hold;
* ``"speed+action"``: both at once, for one controller of every task: the first of five
  outputs shifts the driver's target speed by ``scale * a_0`` [m/s] (as ``"speed"``, decided
  every step), the other four correct OTD's wheel actions by ``ACTION_SCALE * a_i`` (as
  ``"action"``): the policy chooses the speed inside the band and reshapes the torques
  for yaw, OTD still allocates the driver's demand;
* ``"speed+yaw"``: two outputs, the target-speed shift ``scale * a_0`` [m/s] and a shift of
  the yaw-moment demand OTD allocates, ``YAW_SCALE * a_1`` [N m]: the torques stay OTD's
  optimal allocation of the (driver's, corrected) demands, so the policy cannot spend
  energy on wheel torques that fight each other;
* ``"plan+yaw"``: ``"speed+yaw"`` on top of the eco speed planner distilled from the dp
  oracle (:mod:`agents.planner`, read from ``agents/trained/generalist/planner``; it needs
  the look-ahead observation, ``preview=True``): the driver's target shift is
  ``guard(p + scale * a_0 - g e)`` with ``p`` the planner's offset [m/s], ``g`` its distance
  keeper (``distance_gain`` when it is set, else :data:`agents.planner.DISTANCE_GAIN`, the
  gain of the runs recorded without one; ``e`` as above) and the guard the band part
  the look-ahead shows (:meth:`agents.planner.Planner.guard`, documented clipping); output 1
  shifts the yaw-moment demand as in ``"speed+yaw"``. The policy sees ``p`` as an extra
  (last) entry. With both outputs 0 this is OTD driving the planner's speed profile;
* ``"plan+yaw-gated"``: ``"plan+yaw"`` with the yaw-moment shift scaled by
  ``min(1, |r_ref| / YAW_GATE)`` (``r_ref`` the desired yaw rate of the observation,
  :data:`YAW_GATE` [rad/s]): on a straight road the policy cannot yaw the car (a shift there
  makes the driver steer against it, which costs energy), in a manoeuvre it acts in full;
* ``"plan+yaw-errgated"``: ``"plan+yaw-gated"`` with the yaw-moment shift further scaled by
  ``min(1, |r - r_ref| / YAW_ERROR_GATE)`` (``r`` the yaw rate): where OTD already tracks
  the desired yaw rate (a steady curve of a road, errors of 0.0004-0.0012 rad/s) the shift
  shrinks with the error, so the output acts as a gain on it; in a manoeuvre's transients
  (errors of 0.01-0.03 rad/s) it acts in full;
* ``"plan+yaw-coast"``: ``"plan+yaw-errgated"`` on the planner with a coast head
  (``agents/trained/generalist/planner-coast``, :data:`agents.planner.COAST_DIR`): where the
  head and its guard say coast (:meth:`agents.planner.Planner.coast`: a straight road, the
  car inside the guarded band, the target shift not above the car's speed) the wheels get
  the zero action, all four motors idle, as the ``dp``'s coast arcs do; meanwhile the
  driver's target is the car's own speed, so that its integral does not wind up over the
  coast;
* ``"plan+yaw-corridor"``: ``"plan+yaw-coast"`` with the distance kept in a corridor: outside
  ``|e| <= CORRIDOR_FRAC * d_ref + CORRIDOR_M`` (``d_ref`` the trace's distance so far [m])
  the keeper adds ``CORRIDOR_GAIN`` [1/s] times the excess to the proportional pull ``g e``,
  and the policy sees ``e / 10 m`` as a last entry, after the planner's offset. The plan
  modes' proportional keeper alone lets a policy whose speed output sits below the trace
  settle where the pull balances it (0.7-0.8 % short on NEDC for some seeds); the distance
  criterion (within 0.5 % of the trace's) is relative, and so is the corridor;
* ``"plan+yaw-gain"``: ``"plan+yaw-corridor"`` with output 1 a gain on the signed yaw-rate
  error instead of a shift the policy signs: the yaw-moment demand OTD allocates is raised by
  ``YAW_GAIN_MOMENT * (1 + a_1) / 2 * clip((r_ref - r) / YAW_ERROR_GATE, -1, 1)`` [N m], so
  the policy chooses how much stronger than OTD's the yaw correction is (0 at ``a_1 = -1``),
  never its sign, in a curve and on a straight road alike. And in a turn (``|r_ref| >=
  TURN_YAW_RATE``) the target shift is held at the last step's (then guarded again): a car
  that slows in a turn sideslips more (load moves off the rear axle, and below the speed
  where the steady-state sideslip changes sign a slower car has more of it), and a target
  that only may not fall would keep every upward spike of the policy's output to the turn's end;
* ``"plan+yaw-grip"``: ``"plan+yaw-gain"`` with two changes. Near the friction limit (``|u r_ref|
  >= GRIP_FRAC g mu_min``, ``mu_min`` the lowest friction under the four wheels) the target shift
  is at least 0, the trace's own speed (then guarded): in the gain mode the car still slowed
  in a turn toward a lower target set just before it, and on the mu 0.55 lane change that
  slowing, not the yaw gain, raised the peak sideslip (``benchmarks/yaw_gain.py`` prints both);
  the policy may slow before and after such a turn, not in it. And the distance corridor's
  half-width is ``CORRIDOR_FRAC_GRIP`` per metre of the trace so far, still inside the distance
  criterion (within 0.5 % of the trace's).

In every plan mode a planner with a coast head coasts so (the committed ``planner`` has
none; :class:`agents.planner.PlannerAgent` with ``path=`` the coast planner drives it alone).

With ``scale = 0`` every mode is OTD exactly. The OTD is the baseline ``otd`` reading the
same observation (nothing else).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from agents.planner import COAST_DIR, DISTANCE_GAIN, Planner, speed_excess
from otd_gym.envs import spaces as S
from otd_gym.params import G

MODES = ("action", "axle", "demand", "speed", "speed+action", "speed+yaw", "plan+yaw", "plan+yaw-gated",
         "plan+yaw-errgated", "plan+yaw-coast", "plan+yaw-corridor", "plan+yaw-gain", "plan+yaw-grip")
ACTION_SCALE = 0.25  # wheel-action correction per unit output in mode "speed+action"
YAW_SCALE = 1000.0  # [N m] yaw-moment demand shift per unit output in mode "speed+yaw"
YAW_GATE = 0.05  # [rad/s] desired yaw rate at which the gated yaw shift acts in full
YAW_ERROR_GATE = 0.02  # [rad/s] yaw-rate error at which the "errgated" yaw shift acts in full
YAW_GAIN_MOMENT = 4000.0  # [N m] the "gain" mode's yaw-moment shift at full output and error YAW_ERROR_GATE
TURN_YAW_RATE = 0.05  # [rad/s] desired yaw rate from which the "gain" mode holds the target shift
GRIP_FRAC = 0.3  # lateral acceleration / (g mu_min) from which the "grip" mode keeps the target at the trace's
_TD = S.index("driver_torque_demand")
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
PLAN_MODES = ("plan+yaw", "plan+yaw-gated", "plan+yaw-errgated", "plan+yaw-coast", "plan+yaw-corridor",
              "plan+yaw-gain", "plan+yaw-grip")
ERRGATED_MODES = ("plan+yaw-errgated", "plan+yaw-coast", "plan+yaw-corridor")
GAIN_MODES = ("plan+yaw-gain", "plan+yaw-grip")  # the modes whose yaw output is a gain
COAST_MODES = ("plan+yaw-coast", "plan+yaw-corridor", *GAIN_MODES)  # the modes that load the coast planner
CORRIDOR_MODES = ("plan+yaw-corridor", *GAIN_MODES)  # the modes with the distance corridor
CORRIDOR_FRAC = 0.003  # the distance corridor's half-width per metre of the trace so far
CORRIDOR_FRAC_GRIP = 0.004  # and in mode "plan+yaw-grip"
CORRIDOR_M = 2.0  # [m] and its half-width at the start
CORRIDOR_GAIN = 0.05  # [1/s] the keeper's pull per metre outside the corridor


def action_size(mode: str) -> int:
    """Outputs of a residual policy in ``mode``."""
    if mode in PLAN_MODES:
        return 2
    return {"demand": 1, "speed": 1, "speed+action": 5, "speed+yaw": 2}.get(mode, 4)


def extra_entries(mode: str, distance_gain: float = 0.0) -> int:
    """Entries a residual in ``mode`` appends after the OTD action (the distance error with a
    distance keeper in mode "speed", the planner's offset in the plan modes, and the distance
    error after it in the corridor modes)."""
    if mode in CORRIDOR_MODES:
        return 2
    return 1 if (distance_gain > 0 or mode in PLAN_MODES) else 0


def residual_observation_space(n_envs: int | None = None, extra: int = 0, n_obs: int | None = None) -> spaces.Box:
    """The policy's observation: the env's ``n_obs`` entries (default: the base table; more
    with the env's look-ahead option), OTD's four actions and ``extra`` entries."""
    n = (len(S.OBS_FIELDS) if n_obs is None else int(n_obs)) + 4 + extra
    shape = (n,) if n_envs is None else (n_envs, n)
    return spaces.Box(-S.OBS_CLIP, S.OBS_CLIP, shape=shape, dtype=np.float32)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.array_equal(a, b))


def _yaw_rate_error(obs: np.ndarray) -> np.ndarray:
    """``r_ref - r`` [rad/s], per observation (in the observation's own precision)."""
    return obs[..., _RREF] * _RREF_SCALE - obs[..., _R] * _R_SCALE


def near_grip_limit(obs: np.ndarray) -> np.ndarray:
    """Whether the desired lateral acceleration ``|u r_ref|`` is at least ``GRIP_FRAC g mu_min``
    (``mu_min`` the lowest friction under the four wheels), per observation."""
    mu = np.min(obs[..., _MU], axis=-1) * _MU_SCALE
    return np.abs(obs[..., _U] * _U_SCALE * obs[..., _RREF] * _RREF_SCALE) >= GRIP_FRAC * G * mu


def augment(obs: np.ndarray, a_otd: np.ndarray) -> np.ndarray:
    """Observation(s) with the OTD action appended."""
    return np.concatenate([obs, a_otd], axis=-1).astype(np.float32)


class Residual:
    """OTD plus a learned correction (see the module docstring)."""

    def __init__(self, env: Any, scale: float, mode: str = "action", hold: int = 1,
                 distance_gain: float = 0.0, planner: Planner | None = None) -> None:
        """``planner``: the planner of the plan modes (default: the committed one, :meth:`Planner.load`)."""
        from baselines.otd import OTD

        if mode not in MODES:
            raise ValueError(f"residual mode = {mode!r}; allowed: {', '.join(MODES)}")
        if not (0.0 < float(scale) <= 2.0):
            raise ValueError(f"residual scale = {scale!r}; allowed range (0, 2]")
        if not (isinstance(hold, int) and hold >= 1) or (hold > 1 and mode != "speed"):
            raise ValueError(f"residual hold = {hold!r}; allowed: 1, or an integer >= 1 with mode 'speed'")
        if not (isinstance(distance_gain, (int, float)) and 0.0 <= distance_gain <= 1.0) or \
                (distance_gain > 0 and mode not in ("speed", *PLAN_MODES)):
            raise ValueError(f"residual distance_gain = {distance_gain!r}; allowed: 0, or in (0, 1] 1/s "
                             f"with mode 'speed' or {' or '.join(repr(m) for m in PLAN_MODES)}")
        self.otd = OTD(env)
        self.scale = float(scale)
        self.mode = mode
        self.hold = hold
        self.distance_gain = float(distance_gain)
        # the plan modes' distance keeper [1/s]: the run's gain, else the one of the runs recorded without
        self.plan_gain = self.distance_gain if self.distance_gain > 0 else DISTANCE_GAIN
        self.core = None
        self.planner = None
        self._memo_otd: tuple[np.ndarray, np.ndarray] | None = None
        self._memo_plan: tuple[np.ndarray, np.ndarray] | None = None
        if mode in PLAN_MODES:
            self.planner = planner if planner is not None else (
                Planner.load(COAST_DIR) if mode in COAST_MODES else Planner.load())
            if mode in COAST_MODES and not self.planner.has_coast:
                raise ValueError(f"residual mode {mode!r}: the planner has no coast head; allowed: one "
                                 f"built with `python -m agents.planner --coast` (default {COAST_DIR})")
        self.bind(env)

    def bind(self, env: Any) -> None:
        """Act on ``env`` (the "speed" modes write their target-speed shift into its core)."""
        core = getattr(getattr(env, "unwrapped", env), "core", None)
        self.n_obs = None if core is None else int(core.n_obs)
        if self.mode.startswith("speed") or self.mode in PLAN_MODES:
            self.core = core
        if self.planner is not None and self.n_obs is not None:
            from otd_gym.envs import layout as L

            if self.n_obs != L.N_OBS_PREVIEW:
                raise ValueError(f"residual mode {self.mode!r}: the env observation has {self.n_obs} entries; "
                                 f"allowed: {L.N_OBS_PREVIEW} (make the env with preview=True)")

    @property
    def action_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(action_size(self.mode),), dtype=np.float32)

    @property
    def extra_obs(self) -> int:
        return extra_entries(self.mode, self.distance_gain)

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
        """The plan modes' distance keeper [m/s] (subtracted from the target shift), per car:
        ``g e``, in the corridor modes plus ``CORRIDOR_GAIN`` times ``e``'s excess over
        the corridor, with its sign."""
        d, d_ref = self._distances()
        e = d - d_ref
        pull = self.plan_gain * e
        if self.mode in CORRIDOR_MODES:
            frac = CORRIDOR_FRAC_GRIP if self.mode == "plan+yaw-grip" else CORRIDOR_FRAC
            excess = np.maximum(0.0, np.abs(e) - (frac * d_ref + CORRIDOR_M))
            pull = pull + CORRIDOR_GAIN * np.sign(e) * excess
        return pull

    def _with_distance(self, x: np.ndarray, e: Any) -> np.ndarray:
        """``x`` with the distance error / 10 m appended (``e`` [m] overrides the cars')."""
        e = (self.distance_error() if e is None else np.asarray(e, float)) / 10.0
        e = e.reshape(-1)[0] if x.ndim == 1 else e
        return np.concatenate([x, np.clip(np.atleast_1d(e), -S.OBS_CLIP, S.OBS_CLIP).reshape(
            x.shape[:-1] + (1,))], axis=-1).astype(np.float32)

    def otd_action(self, obs: np.ndarray) -> np.ndarray:
        """OTD's action(s) for observation(s). The last one is kept: ``act`` is called with
        the observation ``observe`` was, and in the yaw modes OTD then sees that observation
        again wherever the yaw shift is 0 (the gate shut on a straight road)."""
        obs = np.asarray(obs, np.float32)
        if self._memo_otd is not None and _same(self._memo_otd[0], obs):
            return self._memo_otd[1].copy()
        a = self.otd.predict(obs)[0]
        self._memo_otd = (obs.copy(), a.copy())
        return a

    def plan_offset(self, obs: np.ndarray, e: Any = None) -> np.ndarray:
        """The planner's offset [m/s] for observation(s) (a planner that reads the distance
        lead gets the cars' distance error, or ``e`` [m]). The 13-input planner's last offset
        is kept, as OTD's action is (:meth:`otd_action`)."""
        if self.planner.uses_distance:
            return self.planner.offset(obs, self.distance_error() if e is None else np.asarray(e, float))
        obs = np.asarray(obs, np.float32)
        if self._memo_plan is not None and _same(self._memo_plan[0], obs):
            return self._memo_plan[1].copy()
        p = np.asarray(self.planner.offset(obs))
        self._memo_plan = (obs.copy(), p.copy())
        return p

    def observe(self, obs: np.ndarray, e: Any = None) -> np.ndarray:
        """The policy's observation(s): the env's with the OTD action appended (and the
        distance error / 10 m with a distance keeper; ``e`` [m] overrides it, for a last
        observation whose car has been reset already)."""
        x = augment(obs, self.otd_action(obs))
        if self.planner is not None:
            p = np.asarray(self.plan_offset(obs, e), np.float32)
            x = np.concatenate([x, p[..., None]], axis=-1).astype(np.float32)
            return self._with_distance(x, e) if self.mode in CORRIDOR_MODES else x
        if self.distance_gain > 0:
            x = self._with_distance(x, e)
        return x

    def act(self, obs: np.ndarray, a_policy: np.ndarray) -> np.ndarray:
        """The action(s) the car receives for env observation(s) and policy output(s)."""
        obs = np.asarray(obs, np.float32)
        corr = np.asarray(a_policy, float)
        coast = None
        if self.mode == "speed":
            new = self.scale * np.clip(np.atleast_1d(corr[..., 0]), -1.0, 1.0)
            if self.distance_gain > 0:
                new = np.clip(new - self.distance_gain * self.distance_error(), -self.scale, self.scale)
            decide = self.core.kidx % self.hold == 0
            self.core.v_offset[decide] = np.broadcast_to(new, self.core.v_offset.shape)[decide]
            return self.otd_action(obs)
        if self.mode in ("speed+action", "speed+yaw"):  # output 0: the target-speed shift, every step
            self.core.v_offset[:] = np.broadcast_to(self.scale * np.clip(corr[..., 0], -1.0, 1.0),
                                                    self.core.v_offset.shape)
        if self.mode in PLAN_MODES:
            shift = self.plan_offset(obs) + self.scale * np.clip(corr[..., 0], -1.0, 1.0)
            shift = self.planner.guard(obs, shift - self.keeper_pull().reshape(np.shape(shift)))
            if self.mode in GAIN_MODES:  # in a turn the target shift is held (then guarded)
                turning = np.abs(obs[..., _RREF] * _RREF_SCALE) >= TURN_YAW_RATE
                held = self.planner.guard(obs, self.core.v_offset.reshape(np.shape(shift)))
                shift = np.where(turning, held, shift)
            if self.mode == "plan+yaw-grip":  # near the friction limit: not below the trace's speed
                shift = np.where(near_grip_limit(obs), self.planner.guard(obs, np.maximum(shift, 0.0)), shift)
            coast = self.planner.coast(obs, shift) if self.planner.has_coast else None
            if coast is not None and np.any(coast):
                # a coasting car's target is its own speed: the driver's error and integral stay
                # at 0 (no wind-up for the demand after the coast)
                shift = np.where(coast, speed_excess(obs), shift)
            self.core.v_offset[:] = np.broadcast_to(shift, self.core.v_offset.shape)
        if self.mode == "speed+action":
            a_otd = self.otd_action(obs)
            return np.clip(a_otd + ACTION_SCALE * corr[..., 1:], -1.0, 1.0).astype(np.float32)
        if self.mode in ("speed+yaw", *PLAN_MODES):
            shifted = obs.copy()
            yaw = np.clip(corr[..., 1], -1.0, 1.0)
            if self.mode in ("plan+yaw-gated", *ERRGATED_MODES):
                yaw = yaw * np.minimum(1.0, np.abs(obs[..., _RREF]) * _RREF_SCALE / YAW_GATE)
            if self.mode in ERRGATED_MODES:
                yaw = yaw * np.minimum(1.0, np.abs(_yaw_rate_error(obs)) / YAW_ERROR_GATE)
            if self.mode in GAIN_MODES:
                err = _yaw_rate_error(obs)
                gain = 0.5 * (1.0 + yaw)
                shifted[..., _MYAW] = shifted[..., _MYAW] + YAW_GAIN_MOMENT / _MYAW_SCALE * gain * np.clip(
                    err / YAW_ERROR_GATE, -1.0, 1.0)
            else:
                shifted[..., _MYAW] = shifted[..., _MYAW] + YAW_SCALE / _MYAW_SCALE * yaw
            action = self.otd_action(shifted)
            if self.mode in PLAN_MODES and coast is not None and np.any(coast):
                action = np.where(np.asarray(coast)[..., None], 0.0, action).astype(action.dtype)
            return action
        if self.mode == "demand":
            shifted = obs.copy()
            # Td' = Td + scale a Td_scale, i.e. + scale a in the observation's own units
            shifted[..., _TD] = shifted[..., _TD] + self.scale * corr[..., 0]
            return self.otd_action(shifted)
        a_otd = self.otd_action(obs)
        if self.mode == "axle":
            corr = corr.copy()
            front = 0.5 * (corr[..., 0] + corr[..., 1])
            rear = 0.5 * (corr[..., 2] + corr[..., 3])
            corr[..., 0] = corr[..., 1] = front
            corr[..., 2] = corr[..., 3] = rear
        return np.clip(a_otd + self.scale * corr, -1.0, 1.0).astype(np.float32)
