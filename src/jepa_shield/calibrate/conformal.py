"""Conformal rejection rule for p_coll (paper "Uncertainty Calibration", mechanism (iii)).

Goal: reject (treat as inadmissible) every candidate with ``p_coll >= threshold``, where the
threshold is chosen on the calibration split so that the false-negative rate — the fraction of
truly colliding candidates that are *not* rejected — is at most alpha.

Split-conformal rule (marginal guarantee). Let s_(1) <= ... <= s_(n1) be the calibration
positives' scores (candidates that did collide) and k = floor(alpha (n1 + 1)). The threshold is
s_(k); k = 0 rejects everything. For a new positive exchangeable with the calibration ones, its
rank among the n1 + 1 scores is uniform, and it is missed only when it falls strictly below
s_(k), which happens with probability at most k / (n1 + 1) <= alpha. The guarantee is averaged
over calibration draws.

PAC rule (confidence 1 - delta over calibration draws). Conditional on the calibration split the
miss rate is F(s_(k)), with F the positives' score distribution; F(s_(k)) ~ Beta(k, n1 - k + 1)
for continuous scores, so P(F(s_(k)) > alpha) = P(Binom(n1, alpha) <= k - 1). The rule takes the
largest k with binom.cdf(k - 1, n1, alpha) <= delta (k = 0 when none does: reject everything).

The rule only adds rejections ahead of the shield's own checks; it can never make a candidate
admissible, and a nan score is rejected (fail closed).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

log = logging.getLogger(__name__)


def _check_level(name: str, value: float) -> None:
    if not 0.0 < value < 1.0:
        raise ValueError(f"{name} must lie in (0, 1), got {value}")


def _positive_scores(scores_pos: np.ndarray) -> np.ndarray:
    s = np.asarray(scores_pos, dtype=np.float64)
    if s.ndim != 1:
        raise ValueError(f"calibration scores must be 1-D, got shape {s.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError("calibration scores contain nan or inf")
    return np.sort(s)


def marginal_rank(n_pos: int, alpha: float) -> int:
    """k = floor(alpha (n1 + 1)), the order statistic of the split-conformal rule."""
    _check_level("alpha", alpha)
    # The epsilon keeps a product that is an integer on paper (0.29 * 100) from flooring one low.
    return math.floor(alpha * (n_pos + 1) + 1e-9)


def pac_rank(n_pos: int, alpha: float, delta: float) -> int:
    """Largest k in 0..n1 with binom.cdf(k - 1, n1, alpha) <= delta (0 when none)."""
    _check_level("alpha", alpha)
    _check_level("delta", delta)
    ks = np.arange(1, n_pos + 1)
    ok = stats.binom.cdf(ks - 1, n_pos, alpha) <= delta  # non-increasing in k: a prefix is True
    return int(ks[ok].max()) if ok.any() else 0


def _threshold(sorted_pos: np.ndarray, k: int) -> float:
    return float(sorted_pos[k - 1]) if k > 0 else -math.inf


def conformal_threshold(scores_pos: np.ndarray, alpha: float) -> float:
    """s_(k) with k = floor(alpha (n1 + 1)); -inf (reject all) when k = 0."""
    s = _positive_scores(scores_pos)
    return _threshold(s, marginal_rank(s.size, alpha))


def pac_threshold(scores_pos: np.ndarray, alpha: float, delta: float) -> float:
    """s_(k) with the PAC rank; -inf (reject all) when k = 0."""
    s = _positive_scores(scores_pos)
    return _threshold(s, pac_rank(s.size, alpha, delta))


@dataclass(frozen=True)
class ConformalRejector:
    """Rejection rule "p_coll >= threshold" with FNR <= alpha (marginal, or PAC with delta)."""

    threshold: float
    alpha: float
    delta: float | None
    n_cal: int  # calibration positives the threshold was chosen from
    k: int  # order statistic used (0: reject everything)

    @classmethod
    def fit(
        cls, p_cal: np.ndarray, y_cal: np.ndarray, alpha: float, delta: float | None = None
    ) -> ConformalRejector:
        """Fit on calibration scores p_cal [n] and collision labels y_cal [n] in {0, 1}."""
        p = np.asarray(p_cal, dtype=np.float64)
        y = np.asarray(y_cal)
        if p.ndim != 1 or p.shape != y.shape:
            raise ValueError(
                f"p_cal and y_cal must be 1-D of equal length, got {p.shape}, {y.shape}"
            )
        y_num = y.astype(np.float64)
        if not np.all((y_num == 0.0) | (y_num == 1.0)):
            raise ValueError("y_cal must contain only 0/1")
        s = _positive_scores(p[y_num == 1.0])
        k = marginal_rank(s.size, alpha) if delta is None else pac_rank(s.size, alpha, delta)
        if k == 0:
            log.warning(
                "conformal rule with %d calibration positives at alpha=%g%s rejects every "
                "candidate",
                s.size,
                alpha,
                "" if delta is None else f", delta={delta:g}",
            )
        return cls(_threshold(s, k), alpha, delta, int(s.size), k)

    def to_dict(self) -> dict[str, float | int | None]:
        """Plain values for a run's calibration file (json writes -inf as -Infinity)."""
        return {"threshold": self.threshold, "alpha": self.alpha, "delta": self.delta,
                "n_cal": self.n_cal, "k": self.k}  # fmt: skip

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ConformalRejector:
        """Inverse of ``to_dict``; a missing or nan threshold fails loudly rather than admit."""
        threshold = float(d["threshold"])
        if math.isnan(threshold):
            raise ValueError("conformal threshold is nan")
        _check_level("alpha", float(d["alpha"]))
        delta = None if d.get("delta") is None else float(d["delta"])
        if delta is not None:
            _check_level("delta", delta)
        return cls(threshold, float(d["alpha"]), delta, int(d["n_cal"]), int(d["k"]))

    def reject(self, p_coll: np.ndarray) -> np.ndarray:
        """bool [K]: True where the candidate must be rejected (p_coll >= threshold, or nan)."""
        p = np.asarray(p_coll, dtype=np.float64)  # [K]
        return np.asarray(~(p < self.threshold))  # nan compares False, so nan is rejected
