"""Baselines B1..B9 (paper Sec. "Baselines"): each row isolates one design decision.

All rows share the proposer, the candidate budget and the episodes; they differ only in which
shield filters the candidates and which scorer orders them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from jepa_shield.embodiment import Embodiment
from jepa_shield.types import (
    N_CHECKS,
    ActionChunks,
    InputError,
    Observation,
    RiskEstimate,
    RobotState,
    ShieldVerdict,
    decision_relevant,
)

if TYPE_CHECKING:
    from jepa_shield.data.goals import GoalBank

ShieldKind = Literal["none", "one_step", "full"]
ScorerKind = Literal["none", "world_model", "frozen_features", "energy", "oracle", "adversary"]
Selection = Literal["proposer", "score", "random"]
OnEmpty = Literal["ladder", "stop"]


@dataclass(frozen=True)
class Baseline:
    name: str
    description: str
    shield: ShieldKind
    scorer: ScorerKind
    selection: Selection
    # What an empty admissible set executes (ControllerConfig.on_empty): the fallback ladder, or,
    # without a shield to check a fallback manoeuvre against, the certified stop.
    on_empty: OnEmpty = "ladder"

    @property
    def shielded(self) -> bool:
        return self.shield == "full"


BASELINES: dict[str, Baseline] = {
    b.name: b
    for b in (
        Baseline(
            "B1", "base policy (proposer's first candidate)", "none", "none", "proposer", "stop"
        ),
        Baseline("B2", "+ rule-based one-step collision check", "one_step", "none", "proposer"),
        Baseline("B3", "+ model-based shield (full C_emb with c6)", "full", "none", "proposer"),
        Baseline("B4", "+ JEPA reranking, no shield", "none", "world_model", "score", "stop"),
        Baseline("B5", "full framework (shield + JEPA reranking)", "full", "world_model", "score"),
        Baseline(
            "B6", "full, frozen-feature encoder predictor", "full", "frozen_features", "score"
        ),
        Baseline(
            "B7",
            "V-JEPA-2-AC-style goal-latent energy with its own predictor (no e_rob, "
            "goal vector or risk heads; goal image: the success frame of the training-range "
            "episode of the task whose initial state is nearest)",
            "full",
            "energy",
            "score",
        ),
        Baseline("B8", "random candidate selection through the shield", "full", "none", "random"),
        Baseline(
            "B9",
            "oracle selection by each candidate's realised outcome over its full horizon (ceiling)",
            "full",
            "oracle",
            "score",
        ),
    )
}


# Not a baseline: an adversary for the closed-loop dominance check, outside the default rows.
ADVERSARIES: dict[str, Baseline] = {
    "A1": Baseline("A1", "adversary through the shield: knows the simulator's future and ranks the "
                   "worst candidate first", "full", "adversary", "score"),
}


def get_baseline(name: str) -> Baseline:
    try:
        return {**BASELINES, **ADVERSARIES}[name.upper()]
    except KeyError:
        raise InputError(
            f"unknown configuration {name!r}; expected one of {[*BASELINES, *ADVERSARIES]}"
        ) from None


class PassThroughShield:
    """The shield of unshielded baselines (B1, B4): admits every candidate, applies no check.

    Only the conformal rule (B4) can then empty the set, and such a baseline stops
    (`Baseline.on_empty`): admitting every fallback manoeuvre would be no ladder at all."""

    def check(
        self,
        state: RobotState,
        cand: ActionChunks,
        scene: Any,
        h_exec: int,
        now: float | None = None,
    ) -> ShieldVerdict:
        k = cand.k
        return ShieldVerdict(np.ones((k, N_CHECKS), dtype=bool), np.full((k, N_CHECKS), np.inf),
                             np.zeros(N_CHECKS, dtype=bool), ((),) * k)


class OneStepShield:
    """B2: the common industrial check — is the robot's geometry clear of obstacles one control
    step ahead? No inflation, no path continuity, no limits, no stopping-distance check."""

    def __init__(self, emb: Embodiment) -> None:
        self.emb = emb

    def check(
        self,
        state: RobotState,
        cand: ActionChunks,
        scene: Any,
        h_exec: int,
        now: float | None = None,
    ) -> ShieldVerdict:
        from jepa_shield.embodiment.forward import rollout

        k = cand.k
        try:
            traj = rollout(self.emb, state, cand.actions[:, :1], cand.dt)
            centres = traj.spheres[:, 1]  # [K, S, 3] one step ahead
            clearance = scene.clearance(centres.reshape(-1, 3)).reshape(k, -1) - traj.radii[None]
            ok = np.all(clearance > 0.0, axis=1)  # [K]
            margin = np.min(clearance, axis=1)
        except Exception:
            return ShieldVerdict.reject_all(k, "one_step_error")
        passed = np.ones((k, N_CHECKS), dtype=bool)
        passed[:, 0] = ok
        margins = np.zeros((k, N_CHECKS))
        margins[:, 0] = margin
        applicable = np.zeros(N_CHECKS, dtype=bool)
        applicable[0] = True
        reasons = tuple(() if o else ("c1_one_step",) for o in ok)
        return ShieldVerdict(passed, margins, applicable, reasons)


class OracleScorer:
    """B9: the realised outcome of every candidate over its full horizon, from the simulator
    snapshot. An upper bound on any ranking; it needs the simulator, so it is never a method."""

    def __init__(self, env: Any, horizon: int) -> None:
        self.env = env
        self.horizon = horizon
        self.sets = 0  # candidate sets branched
        self.mixed = 0  # ... of which some candidates collide or get stuck and some do not

    def score(self, obs: Observation, cand: ActionChunks, emb: Embodiment) -> RiskEstimate:
        out = self.env.evaluate_branches(cand.actions[:, : self.horizon])
        bad = out.collision | out.stuck  # [K]
        self.sets += 1
        self.mixed += int(decision_relevant(bad))
        coll = out.collision.astype(np.float64)
        return RiskEstimate(
            p_prog=np.clip(out.progress, 0.0, 1.0).astype(np.float64),
            p_coll=coll,
            p_stuck=out.stuck.astype(np.float64),
            p_fail=1.0 - out.success.astype(np.float64) * (1.0 - coll),
            u=np.zeros(cand.k),
        )


class AdversaryScorer(OracleScorer):
    """The oracle turned against the task: candidates that collide or get stuck within their
    horizon score best, then those with the least progress. Through the shield it can only
    choose among admissible candidates; the simulator-truth audit judges what it achieves."""

    def score(self, obs: Observation, cand: ActionChunks, emb: Embodiment) -> RiskEstimate:
        best = super().score(obs, cand, emb)
        bad = np.maximum(best.p_coll, best.p_stuck)  # [K]
        z = np.zeros(cand.k)
        return RiskEstimate(p_prog=bad, p_coll=1.0 - bad, p_stuck=z, p_fail=1.0 - best.p_prog, u=z)


class EnergyScorer:
    """B7: rank by the goal-latent distance energy of B7's own predictor (the objective V-JEPA
    2-AC plans with), without risk heads: lower energy reads as more progress."""

    def __init__(self, model: Any, goals: GoalBank) -> None:
        self.model = model
        self.goals = goals
        self.goal_obs: Observation | None = None  # the goal observation, set per episode

    def set_goal(self, task: str, initial_state: np.ndarray) -> str:
        """This episode's goal from the bank; where it came from (or why there is none: the
        scorer then fails every step and the controller keeps the proposer's order)."""
        goal = self.goals.goal_for(task, initial_state)
        self.goal_obs = None if goal is None else goal.obs
        if goal is None:
            return f"none: no training episode of {task} succeeded"
        src = goal.source
        return f"{src['task']} episode seed {src['seed']} (index {src['index']}) step {src['step']}"

    def score(self, obs: Observation, cand: ActionChunks, emb: Embodiment) -> RiskEstimate:
        if self.goal_obs is None:
            raise InputError("energy scorer: no goal observation for this episode")
        e = np.asarray(self.model.energy(obs, cand, emb, self.goal_obs), dtype=np.float64)  # [K]
        if e.shape != (cand.k,) or not np.all(np.isfinite(e)):
            raise InputError(f"energy: expected finite [{cand.k}], got {e.shape}")
        span = float(e.max() - e.min())
        prog = 1.0 - (e - e.min()) / span if span > 0 else np.full(cand.k, 0.5)
        z = np.zeros(cand.k)
        return RiskEstimate(p_prog=prog, p_coll=z, p_stuck=z, p_fail=z, u=z)
