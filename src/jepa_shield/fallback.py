"""The fallback ladder F1..F4 (paper Sec. "Fallback ladder"): what to do when no candidate is
admissible.

The rungs are evaluated in order until one succeeds:

- F1 safe stop: the embodiment's certified braking manoeuvre, while the tool or the base still
  moves faster than the rest speed (by default the speed the certified brake removes in one
  control step; joint speeds do not count: a redundant arm drifts in its null space long after
  the tool has stopped), for at most `stop_cap` decisions in a row: bringing the robot to rest
  comes first, but a stop that never ends is no progress. It is also the manoeuvre every other
  rung falls back to, so the ladder can always act.
- F2 recover: replay in reverse the motion of admitted candidates (the buffer holds nothing
  else: a reversed stop command is no recovery), towards the most recent state at which the
  admissible set was non-empty; only if that reverse chunk passes the shield.
- F3 replan: different candidates, not more draws from the distribution that just failed: the
  proposer's `widened` set when it offers one, then a detour fan around the failed set's nominal
  chunk (`detour_fan`: K' = replan_factor x K short chunks that side-step in every direction of
  the live motion channels, alone or on top of the nominal motion). Of the admissible ones the
  one whose predicted tool end point lies closest to the nominal's is executed.
- F4 escalate: call the human-teleoperation callback with the logged observation window, and hold
  the certified stop until someone takes over.

Every rung's output either passed the shield (F2, F3) or is the certified stop (F1, F4), so the
ladder never weakens shield dominance. `counts` has every rung's successes under its name and
its attempts under `<name>_tried` (a rung's success rate is their ratio).
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from jepa_shield.config import config
from jepa_shield.embodiment import Embodiment, forward
from jepa_shield.shield.braking import certified_stop
from jepa_shield.types import (
    BASE_TWIST,
    EE_LINEAR,
    GRIPPER,
    ActionChunks,
    Observation,
    Proposer,
    RobotState,
    Rung,
    ShieldVerdict,
)

log = logging.getLogger(__name__)


class ShieldLike(Protocol):
    def check(
        self,
        state: RobotState,
        cand: ActionChunks,
        scene: Any,
        h_exec: int,
        now: float | None = None,
    ) -> ShieldVerdict: ...


EscalateCallback = Callable[[Sequence[Observation]], None]


@config
class FallbackConfig:
    # Tool and base speeds (m/s; base yaw rad/s) below which the robot counts as at rest; None:
    # what the certified brake removes in one control step (brake decel x dt).
    rest_speed: float | None = None
    rest_rate: float | None = None
    stop_cap: int = 4  # F1 decisions in a row before the ladder tries to move again
    recover_steps: int = 8  # length of the reverse replay, control steps
    replan_factor: int = 2  # K' = replan_factor * K
    replan_horizon_factor: float = 0.5  # shorter horizon for F3
    replan_tau_scale: float = 2.0  # wider proposal temperature for a proposer's `widened`
    replan_speed: float = 0.25  # detour fan speed, fraction of each channel's velocity limit
    buffer_len: int = 64  # executed steps kept for F2
    window_len: int = 16  # observations handed to F4


@dataclass(frozen=True)
class StepContext:
    """What the rungs need to know about the control step that found no admissible candidate."""

    state: RobotState
    scene: Any
    shield: ShieldLike
    h_exec: int
    obs: Observation
    proposer: Proposer | None
    k: int
    rng: np.random.Generator
    now: float | None = None
    cand: ActionChunks | None = None  # the set that had no admissible candidate (row 0: nominal)


@dataclass(frozen=True)
class FallbackAction:
    rung: Rung
    actions: np.ndarray  # [h, A], h <= H_exec: exactly what the shield checked
    reasons: tuple[str, ...] = ()


def is_moving(state: RobotState, rest_speed: float, rest_rate: float) -> bool:
    """Tool or base faster than rest_speed (m/s), or base yaw faster than rest_rate (rad/s)."""
    tool = float(np.linalg.norm(state.ee_vel))
    base = float(np.linalg.norm(np.asarray(state.base_twist)[:2]))
    return tool > rest_speed or base > rest_speed or abs(float(state.base_twist[2])) > rest_rate


def detour_fan(nominal: np.ndarray, emb: Embodiment, n: int, speed: float) -> np.ndarray:
    """F3's candidates: n chunks [n, H, A] that side-step from the nominal chunk [H, A].

    Directions: +-each live linear motion channel (tool xyz, base vx/vy) and their pairwise
    diagonals, at `speed` x the channel's velocity limit; each direction alone for the first half
    of the chunk then at rest ("sidestep"), and on top of the nominal motion ("detour"). The
    gripper keeps the nominal command. Deterministic; fewer than n rows if there are fewer
    directions."""
    from jepa_shield.propose.control_space import channel_scale, clip_to_limits

    horizon, a_dim = nominal.shape
    lin = [
        c
        for c in (
            *range(BASE_TWIST.start, BASE_TWIST.start + 2),
            *range(EE_LINEAR.start, EE_LINEAR.stop),
        )
        if emb.mask[c]
    ]
    eye = np.eye(a_dim)
    dirs = [s * eye[c] for c in lin for s in (1.0, -1.0)]
    dirs += [(s * eye[c] + t * eye[d]) / np.sqrt(2) for i, c in enumerate(lin) for d in lin[i + 1:]
             for s in (1.0, -1.0) for t in (1.0, -1.0)]
    scale = channel_scale(emb)
    out = []
    for d in dirs:
        side = np.zeros_like(nominal)
        side[: max(1, horizon // 2)] = d * scale * speed
        out.append(side)
        out.append(nominal + d * scale * speed)
    fan = np.array(out[:n]).reshape(-1, horizon, a_dim)
    fan[..., GRIPPER] = nominal[:, GRIPPER]
    return clip_to_limits(fan, emb)


class FallbackLadder:
    """F1 -> F2 -> F3 -> F4, with per-rung counters. Holds the state buffer F2 replays."""

    def __init__(
        self,
        emb: Embodiment,
        config: FallbackConfig = FallbackConfig(),
        escalate: EscalateCallback | None = None,
    ) -> None:
        self.emb = emb
        self.config = config
        self.escalate_cb = escalate
        self.counts: Counter[str] = Counter()
        self._executed: deque[np.ndarray] = deque(maxlen=config.buffer_len)  # [A] each
        self._since_admissible = 0  # admitted steps since the last non-empty admissible set
        self._window: deque[Observation] = deque(maxlen=config.window_len)
        self._stops = 0  # F1 decisions in a row
        lim = emb.limits
        self.rest_speed = (
            config.rest_speed if config.rest_speed is not None else lim.brake_decel_mps2 * emb.dt
        )
        self.rest_rate = (config.rest_rate if config.rest_rate is not None
                          else lim.brake_ang_decel_radps2 * emb.dt)

    # -- bookkeeping the controller calls every step -------------------------------------------
    def observe(self, obs: Observation) -> None:
        self._window.append(obs)

    def record(self, executed: np.ndarray, from_candidate: bool) -> None:
        """Remember executed motion [h, A] of an admitted candidate (the control step's or
        F3's) for F2; other motion (stops, F2's own replay) is not recorded.

        A candidate was chosen from a non-empty admissible set, so the state it started from is
        the most recent one recovery may return to.
        """
        if not from_candidate:
            return
        self._since_admissible = 0
        self._stops = 0
        for a in executed:
            self._executed.append(np.array(a, dtype=np.float64))
            self._since_admissible += 1

    # -- the ladder ------------------------------------------------------------------------------
    def stop(self, state: RobotState, h_exec: int) -> np.ndarray:
        """The certified stop's first h_exec steps.  -> [h_exec, A]"""
        brake = certified_stop(self.emb, state, self.emb.dt)  # [Hb, A]
        out = np.zeros((h_exec, brake.shape[1]))
        n = min(h_exec, brake.shape[0])
        out[:n] = brake[:n]
        return out

    def act(self, ctx: StepContext) -> FallbackAction:
        self.counts[f"{Rung.F1_STOP.name}_tried"] += 1
        if self._stops < self.config.stop_cap and is_moving(
            ctx.state, self.rest_speed, self.rest_rate
        ):
            self._stops += 1
            return self._count(FallbackAction(Rung.F1_STOP, self.stop(ctx.state, ctx.h_exec)))
        self._stops = 0
        for rung, name in ((self._recover, Rung.F2_RECOVER), (self._replan, Rung.F3_REPLAN)):
            self.counts[f"{name.name}_tried"] += 1
            action = rung(ctx)
            if action is not None:
                return self._count(action)
        self.counts[f"{Rung.F4_ESCALATE.name}_tried"] += 1
        return self._count(self._escalate(ctx.state, ctx.h_exec))

    def _count(self, fa: FallbackAction) -> FallbackAction:
        self.counts[fa.rung.name] += 1
        return fa

    def success_rates(self) -> dict[str, float]:
        """Each rung's successes over its attempts (rungs never tried are left out)."""
        return {r.name: self.counts[r.name] / self.counts[f"{r.name}_tried"]
                for r in (Rung.F1_STOP, Rung.F2_RECOVER, Rung.F3_REPLAN, Rung.F4_ESCALATE)
                if self.counts[f"{r.name}_tried"]}

    def _recover(self, ctx: StepContext) -> FallbackAction | None:
        h_exec = ctx.h_exec
        n = min(self._since_admissible, self.config.recover_steps, len(self._executed))
        if n == 0:
            return None
        past = np.stack(list(self._executed)[-n:])  # [n, A]
        reverse = -past[::-1].copy()
        reverse[:, -1] = past[::-1, -1]  # the gripper keeps its command: reversing it drops things
        chunk = ActionChunks(reverse[None], self.emb.dt, self.emb.mask, source=("recover",))
        verdict = ctx.shield.check(ctx.state, chunk, ctx.scene, min(h_exec, n), ctx.now)
        if not verdict.admissible[0]:
            return None
        steps = min(h_exec, n)
        for _ in range(steps):  # the replayed steps leave the buffer
            self._executed.pop()
        self._since_admissible = max(0, self._since_admissible - steps)
        # Exactly the prefix the shield checked: padding with zeros would be an unchecked stop.
        return FallbackAction(Rung.F2_RECOVER, reverse[:steps].copy())

    def _replan(self, ctx: StepContext) -> FallbackAction | None:
        for cand in (self._widened(ctx), self._fan(ctx)):
            if cand is None:
                continue
            h = max(ctx.h_exec, round(cand.horizon * self.config.replan_horizon_factor))
            h = min(h, cand.horizon)
            short = ActionChunks(cand.actions[:, :h], cand.dt, cand.mask, cand.set_id, cand.source)
            verdict = ctx.shield.check(ctx.state, short, ctx.scene, ctx.h_exec, ctx.now)
            idx = np.flatnonzero(verdict.admissible)
            if idx.size:
                best = idx[0] if cand.source[:1] == ("widened",) else self._closest(ctx, short, idx)
                return FallbackAction(Rung.F3_REPLAN, short.actions[best, :ctx.h_exec].copy())
        return None

    def _widened(self, ctx: StepContext) -> ActionChunks | None:
        """The proposer's own wider set, if it offers one (`widened(scale)` -> a proposer, or
        None); the first admissible candidate in its order executes."""
        widen = getattr(ctx.proposer, "widened", None)
        if not callable(widen):
            return None
        try:
            wide = widen(self.config.replan_tau_scale)
            if wide is None:
                return None
            cand = wide.propose(ctx.obs, self.emb, self.config.replan_factor * ctx.k, ctx.rng)
            cand.validate()
        except Exception as e:  # a failing proposer is one more reason to go on
            log.warning("F3 replan: proposer failed: %s", e)
            return None
        return ActionChunks(cand.actions, cand.dt, cand.mask, cand.set_id, ("widened",) * cand.k)

    def _fan(self, ctx: StepContext) -> ActionChunks | None:
        if ctx.cand is None:
            return None
        nominal = np.asarray(ctx.cand.actions[0], dtype=np.float64)  # [H, A]
        if not np.all(np.isfinite(nominal)):
            return None
        fan = detour_fan(
            nominal, self.emb, self.config.replan_factor * ctx.k, self.config.replan_speed
        )
        if fan.shape[0] == 0:
            return None
        return ActionChunks(np.concatenate([nominal[None], fan]), self.emb.dt, self.emb.mask,
                            source=("nominal",) + ("detour",) * fan.shape[0])

    def _closest(self, ctx: StepContext, cand: ActionChunks, idx: np.ndarray) -> int:
        """The admissible candidate idx whose predicted tool end point is nearest the nominal's
        (row 0): the detour that keeps most of the policy's intended progress."""
        ee = forward.rollout(self.emb, ctx.state, cand.actions, self.emb.dt,
                             terrain=getattr(ctx.scene, "terrain", None)).ee_pos[:, -1]  # [K, 3]
        return int(idx[np.argmin(np.linalg.norm(ee[idx] - ee[0], axis=1))])

    def _escalate(self, state: RobotState, h_exec: int) -> FallbackAction:
        if self.escalate_cb is not None:
            try:
                self.escalate_cb(list(self._window))
            except Exception as e:  # the robot must keep its tick even if the operator link fails
                log.error("F4 escalate callback failed: %s", e)
        return FallbackAction(Rung.F4_ESCALATE, self.stop(state, h_exec), ("escalated",))
