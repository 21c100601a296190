"""One control step (paper Algorithm 1).

    propose -> prefilter -> score (world model, bounded time) -> J_k -> shield -> arg-min over the
    admissible set -> execute the first H_exec steps, or the fallback ladder when the set is empty.

Shield dominance is a property of this function's structure, not of the scorer: the executed
action is always (a) a prefix of a candidate the shield admitted, (b) a fallback manoeuvre the
shield admitted, or (c) the certified stop. The scorer's output is only ever used to *order*
candidates (and, through the conformal rule, to remove more of them). A scorer that raises, hangs,
or returns NaN/inf/out-of-range values degrades the step to proposer-plus-shield and is counted.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from jepa_shield.config import config, preset
from jepa_shield.embodiment import Embodiment
from jepa_shield.fallback import FallbackConfig, FallbackLadder, ShieldLike, StepContext
from jepa_shield.score import ScoreWeights, score_candidates
from jepa_shield.types import (
    ActionChunks,
    Decision,
    InputError,
    Observation,
    Proposer,
    RiskEstimate,
    RobotState,
    Rung,
    Scorer,
    ScorerUnavailable,
    ShieldVerdict,
)

log = logging.getLogger(__name__)

Prefilter = Callable[[ActionChunks, Embodiment, RobotState], ActionChunks]


@config
class GateConfig:
    """Uncertainty-gated intervention: the world model arbitrates only when the best candidate's
    u exceeds `u_threshold` or the two best scores are within `margin`; otherwise the proposer's
    preferred admissible candidate executes. Disabled: the model always arbitrates."""

    enabled: bool = False
    u_threshold: float = 0.05
    margin: float = 0.02


@config
class ControllerConfig:
    k: int = 16
    h_exec: int = 1  # control steps executed before replanning (receding horizon)
    weights: ScoreWeights = ScoreWeights()
    gate: GateConfig = GateConfig()
    # Deadline of the scorer call. None runs it inline without one: only for offline scorers
    # that must not run beside the control loop (B9's oracle steps the same simulator).
    scorer_timeout_s: float | None = 0.25
    # Split-conformal rejection rule on p_coll (calibrate/conformal.py); it only removes candidates.
    conformal_threshold: float | None = None
    # "score": arg-min J_k; "proposer": proposer order (B3); "random": random order (B8).
    selection: Literal["score", "proposer", "random"] = "score"
    # An empty admissible set runs the fallback ladder; "stop" executes the certified stop at
    # once (unshielded baselines: a pass-through shield cannot check a fallback manoeuvre).
    on_empty: Literal["ladder", "stop"] = "ladder"
    fallback: FallbackConfig = FallbackConfig()
    log_len: int = 1000

    @staticmethod
    def preset(name: str) -> ControllerConfig:
        """`default`, or `level4`: two control steps per decision and a scorer deadline generous
        enough that a shared CPU in simulation does not turn scorer latency into degraded steps
        (deployment latency is measured by `jepa-shield bench deploy`)."""
        presets = {
            "default": ControllerConfig(),
            "level4": ControllerConfig(h_exec=2, scorer_timeout_s=5.0),
        }
        return preset(presets, name, "controller")


@dataclass(frozen=True)
class StepRecord:
    """The decision log entry of one step (Algorithm 1, last line)."""

    stamp: float
    set_id: int
    decision: Decision
    risk: RiskEstimate | None
    verdict: ShieldVerdict | None
    candidates: ActionChunks | None


@dataclass
class _ScorerRunner:
    """Runs the scorer on a daemon thread with a deadline, so a hung scorer never blocks the tick.

    While a timed-out call is still running, later steps skip the scorer ("busy") instead of
    queueing behind it.
    """

    scorer: Scorer
    _pending: threading.Thread | None = field(default=None, init=False)

    def __call__(
        self, obs: Observation, cand: ActionChunks, emb: Embodiment, timeout_s: float | None
    ) -> tuple[str, RiskEstimate | None]:
        if self._pending is not None and self._pending.is_alive():
            return "busy", None
        box: dict[str, Any] = {}

        def run() -> None:
            try:
                box["risk"] = self.scorer.score(obs, cand, emb)
            except BaseException as e:
                box["error"] = e

        if timeout_s is None:  # inline, no deadline: offline scorers that share the simulator
            run()
        else:
            thread = threading.Thread(target=run, name="scorer", daemon=True)
            thread.start()
            thread.join(timeout_s)
            if thread.is_alive():
                self._pending = thread
                return "timeout", None
        err = box.get("error")
        if isinstance(err, ScorerUnavailable):
            return err.status, None
        if err is not None:
            log.warning("scorer raised %s: %s", type(err).__name__, err)
            return "error", None
        risk = box.get("risk")
        if not isinstance(risk, RiskEstimate):
            return "invalid", None
        try:
            risk.validate(cand.k)
        except InputError as e:
            log.warning("scorer returned an invalid estimate: %s", e)
            return "invalid", None
        return "ok", risk


def proposer_view(obs: Observation, scene: Any) -> Observation:
    """The observation as proposers see it: with the shield's scene in its context, so that
    clearance-aware proposers keep clear of what the shield will reject (propose/context.py)."""
    if scene is None:
        return obs
    from jepa_shield.propose.context import with_context

    return with_context(obs, scene=scene)


class Controller:
    """Algorithm 1 for one embodiment; unshielded baselines pass a shield that admits all."""

    def __init__(
        self,
        emb: Embodiment,
        proposer: Proposer,
        scorer: Scorer | None,
        shield: ShieldLike,
        config: ControllerConfig = ControllerConfig(),
        rng: np.random.Generator | None = None,
        prefilter: Prefilter | None = None,
        escalate: Callable[..., None] | None = None,
    ) -> None:
        self.emb = emb
        self.proposer = proposer
        self.shield = shield
        self.config = config
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.prefilter = prefilter
        self._scorer = _ScorerRunner(scorer) if scorer is not None else None
        self.fallback = FallbackLadder(emb, config.fallback, escalate)
        self.counts: Counter[str] = Counter()
        self.log: deque[StepRecord] = deque(maxlen=config.log_len)
        self._set_id = 0

    # ------------------------------------------------------------------------------------------
    def step(
        self, obs: Observation, state: RobotState, scene: Any, now: float | None = None
    ) -> Decision:
        t0 = time.perf_counter()
        timings: dict[str, float] = {}
        self.fallback.observe(obs)
        self._set_id += 1
        h_exec = self.config.h_exec

        cand = self._propose(proposer_view(obs, scene), state)
        timings["propose"] = _ms(t0)
        if cand is None:
            return self._fall_back(obs, state, scene, now, t0, timings, "skipped", None, None, None)

        t1 = time.perf_counter()
        status, risk = self._score(obs, cand)
        timings["score"] = _ms(t1)
        self.counts[f"scorer_{status}"] += 1

        t2 = time.perf_counter()
        verdict = self._check(state, cand, scene, h_exec, now)
        admissible = verdict.admissible.copy()
        reasons = verdict.reasons
        if risk is not None and self.config.conformal_threshold is not None:
            rejected = risk.p_coll >= self.config.conformal_threshold
            admissible &= ~rejected
            reasons = tuple(
                (*r, "conformal_p_coll") if rej else r
                for r, rej in zip(reasons, rejected, strict=True)
            )
        timings["shield"] = _ms(t2)
        self.counts["candidates"] += cand.k
        self.counts["rejected"] += int(cand.k - admissible.sum())

        if not admissible.any():
            return self._fall_back(obs, state, scene, now, t0, timings, status, cand, risk, verdict)

        scores = (
            score_candidates(risk, cand, self.config.weights, cand.actions[0]) if risk else None
        )
        order = self._order(cand.k, risk, scores, admissible)
        chosen = int(next(i for i in order if admissible[i]))
        preferred = int(np.flatnonzero(admissible)[0])  # the proposer's own admissible choice
        intervened = chosen != preferred
        self.counts["interventions"] += int(intervened)
        executed = cand.actions[chosen, :h_exec].copy()
        self.fallback.record(executed, from_candidate=True)
        timings["total"] = _ms(t0)
        decision = Decision(
            Rung.CANDIDATE, executed, chosen, intervened, status, admissible, scores,
            timings, reasons,
        )  # fmt: skip
        self.counts[Rung.CANDIDATE.name] += 1
        self.log.append(StepRecord(obs.stamp, self._set_id, decision, risk, verdict, cand))
        return decision

    # ------------------------------------------------------------------------------------------
    def _propose(self, obs: Observation, state: RobotState) -> ActionChunks | None:
        try:
            cand = self.proposer.propose(obs, self.emb, self.config.k, self.rng)
            # Our own copy: what the shield checks is exactly what executes.
            actions = np.array(cand.actions, dtype=np.float64, copy=True)
            cand = ActionChunks(actions, cand.dt, np.array(cand.mask, copy=True), self._set_id,
                                tuple(cand.source))  # fmt: skip
            cand.validate()
            if self.prefilter is not None:
                cand = self.prefilter(cand, self.emb, state)
                if cand.k == 0:
                    self.counts["prefilter_empty"] += 1
                    return None
                cand.validate()
        except Exception as e:  # a failing proposer leaves nothing to choose from
            log.warning("proposer failed: %s", e)
            self.counts["proposer_error"] += 1
            return None
        return cand

    def _score(self, obs: Observation, cand: ActionChunks) -> tuple[str, RiskEstimate | None]:
        if self._scorer is None or self.config.selection != "score":
            return "skipped", None
        # The scorer gets its own copy: one that outlives its deadline must not be able to edit
        # the candidates between the shield's check and their execution.
        mine = ActionChunks(
            cand.actions.copy(), cand.dt, cand.mask.copy(), cand.set_id, cand.source
        )
        return self._scorer(obs, mine, self.emb, self.config.scorer_timeout_s)

    def _check(
        self, state: RobotState, cand: ActionChunks, scene: Any, h_exec: int, now: float | None
    ) -> ShieldVerdict:
        try:
            verdict = self.shield.check(state, cand, scene, h_exec, now)
            if np.shape(verdict.passed) != (cand.k, 8):
                raise InputError(f"shield verdict has shape {np.shape(verdict.passed)}")
            return verdict
        except Exception as e:  # the shield is not supposed to raise; if it does, admit nothing
            log.error("shield raised %s: %s", type(e).__name__, e)
            self.counts["shield_error"] += 1
            return ShieldVerdict.reject_all(cand.k, "shield_error")

    def _stop(self, state: RobotState) -> np.ndarray:
        """The certified stop; with a state too broken to brake from, a zero-velocity command."""
        try:
            return self.fallback.stop(state, self.config.h_exec)
        except Exception as e:
            log.error("certified stop failed (%s); commanding zero velocity", e)
            return np.zeros((self.config.h_exec, len(self.emb.mask)))

    def _order(
        self,
        k: int,
        risk: RiskEstimate | None,
        scores: np.ndarray | None,
        admissible: np.ndarray,
    ) -> np.ndarray:
        """Candidate indices in order of preference. Only ever a permutation of 0..K-1."""
        if self.config.selection == "random":
            return self.rng.permutation(k)
        if scores is None or risk is None:
            return np.arange(k)
        by_score = np.argsort(scores, kind="stable")
        gate = self.config.gate
        if not gate.enabled:
            return by_score
        adm_sorted = [i for i in by_score if admissible[i]]
        best = adm_sorted[0]
        close = len(adm_sorted) > 1 and scores[adm_sorted[1]] - scores[best] < gate.margin
        if risk.u[best] > gate.u_threshold or close:
            return by_score
        self.counts["gate_skipped"] += 1
        return np.arange(k)

    def _fall_back(
        self,
        obs: Observation,
        state: RobotState,
        scene: Any,
        now: float | None,
        t0: float,
        timings: dict[str, float],
        status: str,
        cand: ActionChunks | None,
        risk: RiskEstimate | None,
        verdict: ShieldVerdict | None,
    ) -> Decision:
        h_exec = self.config.h_exec
        if self.config.on_empty == "stop":
            rung, executed = Rung.F1_STOP, self._stop(state)
        else:
            try:
                ctx = StepContext(
                    state, scene, self.shield, h_exec, proposer_view(obs, scene), self.proposer,
                    self.config.k, self.rng, now, cand,
                )
                fa = self.fallback.act(ctx)
                rung, executed = fa.rung, fa.actions
            except Exception as e:  # F1 needs nothing but the spec and the state
                log.error("fallback ladder failed (%s); certified stop", e)
                rung, executed = Rung.F1_STOP, self._stop(state)
        if not np.all(np.isfinite(executed)):  # a brake computed from a broken state
            rung, executed = Rung.F1_STOP, np.zeros((h_exec, len(self.emb.mask)))
        # F2 replays only admitted motion: F3's (its set was non-empty), not stops or replays.
        self.fallback.record(executed, from_candidate=rung == Rung.F3_REPLAN)
        self.counts[rung.name] += 1
        timings["total"] = _ms(t0)
        k = cand.k if cand is not None else 0
        decision = Decision(
            rung, executed, None, False, status,
            np.zeros(k, dtype=bool), None, timings,
            verdict.reasons if verdict is not None else (),
        )  # fmt: skip
        self.log.append(StepRecord(obs.stamp, self._set_id, decision, risk, verdict, cand))
        return decision


def _ms(t0: float) -> float:
    return (time.perf_counter() - t0) * 1e3
