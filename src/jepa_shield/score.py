"""The scoring rule J_k (paper Eq. "score"): a cost, lower is better.

    J_k = -λ_p p_prog + λ_c p_coll + λ_s p_stuck + λ_f p_fail + λ_u u + λ_ctrl c(a)

The score only orders candidates; admissibility is the shield's alone (controller.py).
`realised_cost` is the same rule on what actually happened: the one definition of "which
candidate really did better" for the oracle, level 3 and the ranking losses.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from jepa_shield.types import ActionChunks, RiskEstimate


@dataclass(frozen=True)
class ScoreWeights:
    """The λ vector. Defaults: λ_c = 0.5 and λ_u = 0.3 as in the paper's implementation details."""

    prog: float = 1.0
    coll: float = 0.5
    stuck: float = 0.25
    fail: float = 0.25
    u: float = 0.3
    ctrl: float = 0.05
    # Relative weights of the three parts of c(a).
    jerk: float = 1.0
    effort: float = 0.1
    deviation: float = 1.0


def control_cost(
    actions: np.ndarray, nominal: np.ndarray | None = None, w: ScoreWeights = ScoreWeights()
) -> np.ndarray:
    """c(a) per candidate: jerk + effort + deviation from the nominal path.  -> [K]

    actions: [K, H, A] velocity commands; nominal: [H, A] (the proposer's nominal chunk) or None.
    Jerk is the second difference of the commanded velocity per control step, so the cost is
    independent of dt and comparable across embodiments with different control periods.
    """
    k = actions.shape[0]
    jerk = np.zeros(k)
    if actions.shape[1] >= 3:
        jerk = np.mean(np.sum(np.diff(actions, n=2, axis=1) ** 2, axis=2), axis=1)
    effort = np.mean(np.sum(actions**2, axis=2), axis=1)
    deviation = np.zeros(k)
    if nominal is not None:
        deviation = np.mean(np.sum((actions - nominal[None]) ** 2, axis=2), axis=1)
    return w.jerk * jerk + w.effort * effort + w.deviation * deviation


def score_candidates(
    risk: RiskEstimate,
    cand: ActionChunks,
    weights: ScoreWeights = ScoreWeights(),
    nominal: np.ndarray | None = None,
) -> np.ndarray:
    """J_k for every candidate.  -> [K]"""
    w = weights
    return (
        -w.prog * risk.p_prog
        + w.coll * risk.p_coll
        + w.stuck * risk.p_stuck
        + w.fail * risk.p_fail
        + w.u * risk.u
        + w.ctrl * control_cost(cand.actions, nominal, w)
    )


def realised_cost(collision: Any, progress: Any, stuck: Any, failed: Any,
                  w: ScoreWeights = ScoreWeights()) -> Any:
    """J's risk terms with the realised outcomes in place of the probabilities (the oracle's
    arg-min; L_rank's order). Elementwise on NumPy arrays or torch tensors of any one shape."""
    return -w.prog * progress + w.coll * collision + w.stuck * stuck + w.fail * failed
