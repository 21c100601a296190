"""The fallback ladder F1..F4 (paper Sec. "Fallback ladder"): what to do when no candidate is
admissible.

The rungs are evaluated in order until one succeeds:

- F1 safe stop: the embodiment's certified braking manoeuvre. It "succeeds" while the robot is
  still moving: bringing it to rest comes before anything else. It is also the manoeuvre every
  other rung falls back to, so the ladder can always act.
- F2 recover: replay the executed actions in reverse, from the state buffer, towards the most
  recent state at which the admissible set was non-empty; only if that reverse chunk passes the
  shield.
- F3 replan: re-invoke the proposer with K' > K, a shorter horizon and a wider temperature; the
  first admissible candidate (proposer order) is executed.
- F4 escalate: call the human-teleoperation callback with the logged observation window, and hold
  the certified stop until someone takes over.

Every rung's output either passed the shield (F2, F3) or is the certified stop (F1, F4), so the
ladder never weakens shield dominance.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from jepa_shield.embodiment import Embodiment
from jepa_shield.shield.braking import certified_stop
from jepa_shield.types import (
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


@dataclass(frozen=True)
class FallbackConfig:
    rest_speed: float = 1e-3  # m/s (or rad/s): below this the robot counts as stopped
    recover_steps: int = 8  # length of the reverse replay, control steps
    replan_factor: int = 2  # K' = replan_factor * K
    replan_horizon_factor: float = 0.5  # shorter horizon for F3
    replan_tau_scale: float = 2.0  # wider proposal temperature for F3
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


@dataclass(frozen=True)
class FallbackAction:
    rung: Rung
    actions: np.ndarray  # [h, A], h <= H_exec: exactly what the shield checked
    reasons: tuple[str, ...] = ()


def is_moving(state: RobotState, rest_speed: float) -> bool:
    speeds = np.concatenate([np.abs(state.base_twist), np.abs(state.ee_vel), np.abs(state.qd)])
    return bool(speeds.size and np.max(speeds) > rest_speed)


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
        self._since_admissible = 0  # executed steps since the last non-empty admissible set
        self._window: deque[Observation] = deque(maxlen=config.window_len)

    # -- bookkeeping the controller calls every step -------------------------------------------
    def observe(self, obs: Observation) -> None:
        self._window.append(obs)

    def record(self, executed: np.ndarray, from_candidate: bool) -> None:
        """Remember executed motion [h, A] for F2 (everything but F2's own replay).

        A candidate was chosen from a non-empty admissible set, so the state it started from is
        the most recent one recovery may return to.
        """
        if from_candidate:
            self._since_admissible = 0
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
        if is_moving(ctx.state, self.config.rest_speed):
            return self._count(FallbackAction(Rung.F1_STOP, self.stop(ctx.state, ctx.h_exec)))
        for rung in (self._recover, self._replan):
            action = rung(ctx)
            if action is not None:
                return self._count(action)
        return self._count(self._escalate(ctx.state, ctx.h_exec))

    def _count(self, fa: FallbackAction) -> FallbackAction:
        self.counts[fa.rung.name] += 1
        return fa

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
        proposer, h_exec = ctx.proposer, ctx.h_exec
        if proposer is None:
            return None
        try:
            widen = getattr(proposer, "widened", None)
            prop = widen(self.config.replan_tau_scale) if callable(widen) else proposer
            cand = prop.propose(ctx.obs, self.emb, self.config.replan_factor * ctx.k, ctx.rng)
            cand.validate()
        except Exception as e:  # a failing proposer is one more reason to escalate
            log.warning("F3 replan: proposer failed: %s", e)
            return None
        h = max(h_exec, round(cand.horizon * self.config.replan_horizon_factor))
        h = min(h, cand.horizon)
        short = ActionChunks(cand.actions[:, :h], cand.dt, cand.mask, cand.set_id, cand.source)
        verdict = ctx.shield.check(ctx.state, short, ctx.scene, h_exec, ctx.now)
        idx = np.flatnonzero(verdict.admissible)
        if idx.size == 0:
            return None
        return FallbackAction(Rung.F3_REPLAN, short.actions[idx[0], :h_exec].copy())

    def _escalate(self, state: RobotState, h_exec: int) -> FallbackAction:
        if self.escalate_cb is not None:
            try:
                self.escalate_cb(list(self._window))
            except Exception as e:  # the robot must keep its tick even if the operator link fails
                log.error("F4 escalate callback failed: %s", e)
        return FallbackAction(Rung.F4_ESCALATE, self.stop(state, h_exec), ("escalated",))
