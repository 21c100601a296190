"""Prediction and calibration metrics for one binary risk head (paper "Metrics", Eq. "ece").

Conventions (binding for every metric here):

- ``y`` is the realised binary outcome (1 = the event happened: collision, stuck, failure), ``p``
  the predicted probability of that event. A candidate is *flagged* (predicted positive) when
  ``p >= threshold``; ties at the threshold are flagged, so a threshold never misses a positive
  whose score equals it.
- Malformed input raises ``ValueError``: empty arrays, mismatched shapes, non-finite or
  out-of-[0, 1] probabilities, labels other than 0/1.
- A metric that is mathematically undefined on well-formed input returns ``nan`` and emits a
  :class:`UndefinedMetricWarning` (so a table over seeds can still be written, with the hole
  visible): AUROC when only one class is present; AUPRC, recall and FNR when there are no
  positives; precision when nothing is flagged. F1 is 0 when precision + recall = 0 and nan when
  either is nan. Brier, NLL and ECE are defined for any non-empty input.
- Tied scores: AUROC counts a tied positive/negative pair as 1/2 (the Mann-Whitney convention,
  as scikit-learn); AUPRC is scikit-learn's average precision, where tied scores form one
  threshold step (no interpolation).

ECE bin-edge rule (``ece``, ``reliability_data``), B bins:

- ``"mass"`` (default, the paper's choice): edges are the empirical quantiles
  ``q_j = numpy.quantile(p, j / B)`` (linear interpolation), j = 0..B. Bin b (1-based) is
  ``[q_{b-1}, q_b)`` for b < B and ``[q_{B-1}, q_B]`` for the last. Assignment is by value, so
  tied scores always share a bin; bins left empty by ties are dropped. Each bin holds about n/B
  examples.
- ``"width"``: edges ``j / B``; bin b is ``[(b-1)/B, b/B)`` and the last is ``[(B-1)/B, 1]``.
  This is the rule of torchmetrics ``binary_calibration_error`` and netcal ``ECE``.

In both, ``conf(B_b)`` is the mean predicted probability in the bin and ``acc(B_b)`` the observed
event frequency (the binary, positive-class reliability diagram), and
``ECE = sum_b |B_b| / n * |acc(B_b) - conf(B_b)|``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import stats
from sklearn.metrics import average_precision_score, roc_auc_score

BinStrategy = Literal["mass", "width"]
DEFAULT_BINS = 15


class UndefinedMetricWarning(UserWarning):
    """A metric is undefined on this (well-formed) input; the value returned is nan."""


def _undefined(name: str, why: str) -> float:
    warnings.warn(
        f"{name} is undefined: {why}; returning nan", UndefinedMetricWarning, stacklevel=3
    )
    return math.nan


def check_binary(y: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate labels and probabilities; returns (y int64 [n], p float64 [n])."""
    y_arr = np.asarray(y)
    p_arr = np.asarray(p, dtype=np.float64)
    if y_arr.ndim != 1 or p_arr.ndim != 1:
        raise ValueError(f"expected 1-D y and p, got shapes {y_arr.shape} and {p_arr.shape}")
    if y_arr.shape != p_arr.shape:
        raise ValueError(f"y and p differ in length: {y_arr.shape[0]} vs {p_arr.shape[0]}")
    if y_arr.size == 0:
        raise ValueError("empty input: at least one example is needed")
    if not np.all(np.isfinite(p_arr)):
        raise ValueError("p contains nan or inf")
    if np.any(p_arr < 0.0) or np.any(p_arr > 1.0):
        raise ValueError(f"p must lie in [0, 1], got range [{p_arr.min()}, {p_arr.max()}]")
    y_num = y_arr.astype(np.float64)
    if not np.all((y_num == 0.0) | (y_num == 1.0)):
        raise ValueError("y must contain only 0/1 (or False/True)")
    return y_num.astype(np.int64), p_arr


# ---------------------------------------------------------------- ranking metrics


def auroc(y: np.ndarray, p: np.ndarray) -> float:
    """Area under the ROC curve; nan (with a warning) when only one class is present."""
    y_, p_ = check_binary(y, p)
    if y_.min() == y_.max():
        return _undefined("AUROC", f"only class {y_[0]} present")
    return float(roc_auc_score(y_, p_))


def auprc(y: np.ndarray, p: np.ndarray) -> float:
    """Average precision (area under precision-recall); nan when there are no positives."""
    y_, p_ = check_binary(y, p)
    if y_.sum() == 0:
        return _undefined("AUPRC", "no positives")
    return float(average_precision_score(y_, p_))


# ---------------------------------------------------------------- thresholded metrics


@dataclass(frozen=True)
class BinaryRates:
    """Confusion counts and rates at one threshold (flag when p >= threshold)."""

    threshold: float
    tp: int
    fp: int
    fn: int
    tn: int
    precision: float
    recall: float
    f1: float
    fnr: float


def binary_rates(y: np.ndarray, p: np.ndarray, threshold: float) -> BinaryRates:
    """Precision, recall, F1 and FNR of the rule "flag when p >= threshold"."""
    y_, p_ = check_binary(y, p)
    flag = p_ >= threshold
    pos = y_ == 1
    tp = int(np.sum(flag & pos))
    fp = int(np.sum(flag & ~pos))
    fn = int(np.sum(~flag & pos))
    tn = int(np.sum(~flag & ~pos))
    precision = tp / (tp + fp) if tp + fp else _undefined("precision", "nothing flagged")
    recall = tp / (tp + fn) if tp + fn else _undefined("recall", "no positives")
    if math.isnan(precision) or math.isnan(recall):
        f1 = math.nan
    elif precision + recall == 0.0:
        f1 = 0.0
    else:
        f1 = 2.0 * precision * recall / (precision + recall)
    fnr_value = 1.0 - recall if not math.isnan(recall) else math.nan
    return BinaryRates(float(threshold), tp, fp, fn, tn, precision, recall, f1, fnr_value)


def precision(y: np.ndarray, p: np.ndarray, threshold: float) -> float:
    return binary_rates(y, p, threshold).precision


def recall(y: np.ndarray, p: np.ndarray, threshold: float) -> float:
    return binary_rates(y, p, threshold).recall


def f1(y: np.ndarray, p: np.ndarray, threshold: float) -> float:
    return binary_rates(y, p, threshold).f1


def fnr(y: np.ndarray, p: np.ndarray, threshold: float) -> float:
    """False-negative rate FN / (TP + FN) of "flag when p >= threshold"; nan with no positives."""
    return binary_rates(y, p, threshold).fnr


def threshold_at_recall(y_val: np.ndarray, p_val: np.ndarray, target_recall: float) -> float:
    """The largest threshold whose recall on the validation split is >= ``target_recall``.

    It is the m-th largest positive score with m = ceil(target_recall * n_pos): flagging
    ``p >= threshold`` then catches at least m positives (more when scores tie). Choose it on the
    validation split and report ``fnr(y_test, p_test, threshold)`` on the test split, so that all
    methods are compared at equal caution. Raises ``ValueError`` without positives (no threshold
    can be chosen) or when ``target_recall`` is not in (0, 1].
    """
    y_, p_ = check_binary(y_val, p_val)
    if not 0.0 < target_recall <= 1.0:
        raise ValueError(f"target_recall must lie in (0, 1], got {target_recall}")
    pos_desc = np.sort(p_[y_ == 1])[::-1]
    if pos_desc.size == 0:
        raise ValueError("threshold_at_recall: the validation split has no positives")
    # The epsilon keeps 0.9 * 10 from rounding up to 10 through floating-point error.
    m = max(1, math.ceil(target_recall * pos_desc.size - 1e-9))
    return float(pos_desc[m - 1])


# ---------------------------------------------------------------- proper scores


def brier(y: np.ndarray, p: np.ndarray) -> float:
    """Brier score mean((p - y)^2)."""
    y_, p_ = check_binary(y, p)
    return float(np.mean((p_ - y_) ** 2))


def nll(y: np.ndarray, p: np.ndarray, eps: float = 1e-12) -> float:
    """Mean binary negative log-likelihood (log loss), probabilities clipped to [eps, 1 - eps]."""
    y_, p_ = check_binary(y, p)
    q = np.clip(p_, eps, 1.0 - eps)
    return float(-np.mean(y_ * np.log(q) + (1 - y_) * np.log1p(-q)))


# ---------------------------------------------------------------- calibration


@dataclass(frozen=True)
class ReliabilityData:
    """Per-bin reliability diagram; bins left empty carry count 0 and nan conf/acc."""

    edges: np.ndarray  # [B + 1] bin edges
    confidence: np.ndarray  # [B] mean predicted probability per bin
    accuracy: np.ndarray  # [B] observed event frequency per bin
    count: np.ndarray  # [B] examples per bin (int64)
    strategy: BinStrategy

    @property
    def ece(self) -> float:
        full = self.count > 0
        w = self.count[full] / self.count.sum()
        return float(np.sum(w * np.abs(self.accuracy[full] - self.confidence[full])))


def bin_edges(
    p: np.ndarray, n_bins: int = DEFAULT_BINS, strategy: BinStrategy = "mass"
) -> np.ndarray:
    """Edges [B + 1] of the module docstring's rule."""
    if n_bins < 1:
        raise ValueError(f"n_bins must be >= 1, got {n_bins}")
    if strategy == "width":
        return np.linspace(0.0, 1.0, n_bins + 1)
    if strategy == "mass":
        return np.quantile(np.asarray(p, dtype=np.float64), np.linspace(0.0, 1.0, n_bins + 1))
    raise ValueError(f"strategy must be 'mass' or 'width', got {strategy!r}")


def reliability_data(
    y: np.ndarray, p: np.ndarray, n_bins: int = DEFAULT_BINS, strategy: BinStrategy = "mass"
) -> ReliabilityData:
    """Per-bin confidence, accuracy and count (bins [a, b), the last closed)."""
    y_, p_ = check_binary(y, p)
    edges = bin_edges(p_, n_bins, strategy)
    # side="right" on the interior edges puts a value equal to an edge into the bin it opens.
    idx = np.searchsorted(edges[1:-1], p_, side="right")  # [n] in 0..B-1
    count = np.bincount(idx, minlength=n_bins).astype(np.int64)
    sum_p = np.bincount(idx, weights=p_, minlength=n_bins)
    sum_y = np.bincount(idx, weights=y_.astype(np.float64), minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        conf = np.where(count > 0, sum_p / count, np.nan)
        acc = np.where(count > 0, sum_y / count, np.nan)
    return ReliabilityData(edges, conf, acc, count, strategy)


def ece(
    y: np.ndarray, p: np.ndarray, n_bins: int = DEFAULT_BINS, strategy: BinStrategy = "mass"
) -> float:
    """Expected calibration error (paper Eq. "ece"), B = 15 equal-mass bins by default."""
    return reliability_data(y, p, n_bins, strategy).ece


# ---------------------------------------------------------------- uncertainty vs error


@dataclass(frozen=True)
class CorrelationResult:
    """Rank and linear correlation of predicted uncertainty with realised error."""

    spearman: float
    spearman_p: float
    pearson: float
    pearson_p: float
    n: int


def uncertainty_error_correlation(u: np.ndarray, error: np.ndarray) -> CorrelationResult:
    """Spearman and Pearson correlation between uncertainty u [n] and realised error [n].

    A usable gate needs a clearly positive rank correlation. Constant u or constant error makes
    the correlation undefined: nan with an :class:`UndefinedMetricWarning`. Fewer than 3 pairs,
    mismatched shapes or non-finite values raise ``ValueError``.
    """
    u_ = np.asarray(u, dtype=np.float64)
    e_ = np.asarray(error, dtype=np.float64)
    if u_.ndim != 1 or u_.shape != e_.shape:
        raise ValueError(f"u and error must be 1-D of equal length, got {u_.shape} and {e_.shape}")
    if u_.size < 3:
        raise ValueError(f"at least 3 (u, error) pairs are needed, got {u_.size}")
    if not (np.all(np.isfinite(u_)) and np.all(np.isfinite(e_))):
        raise ValueError("u and error must be finite")
    if np.ptp(u_) == 0.0 or np.ptp(e_) == 0.0:
        nan = _undefined("correlation", "constant input")
        return CorrelationResult(nan, nan, nan, nan, int(u_.size))
    s = stats.spearmanr(u_, e_)
    r = stats.pearsonr(u_, e_)
    return CorrelationResult(
        float(s.statistic), float(s.pvalue), float(r.statistic), float(r.pvalue), int(u_.size)
    )


# ---------------------------------------------------------------- one head, one table row


@dataclass(frozen=True)
class PredictionMetrics:
    """The paper's Table "Level 2" metrics for one head on the test split.

    The threshold is chosen on the validation split for ``target_recall`` and applied unchanged
    to the test split; precision, recall, F1 and FNR are the test split's at that threshold.
    """

    auroc: float
    auprc: float
    precision: float
    recall: float
    f1: float
    fnr: float
    brier: float
    ece: float
    threshold: float
    target_recall: float
    n_test: int
    n_test_pos: int


def prediction_metrics(
    y_val: np.ndarray,
    p_val: np.ndarray,
    y_test: np.ndarray,
    p_test: np.ndarray,
    target_recall: float = 0.9,
    n_bins: int = DEFAULT_BINS,
    strategy: BinStrategy = "mass",
) -> PredictionMetrics:
    """All level 2 metrics of one head: threshold on (y_val, p_val), metrics on (y_test, p_test).

    A validation split without positives has no recall operating point: the threshold and the
    metrics that need it (precision, recall, F1, FNR) are NaN, with an UndefinedMetricWarning.
    """
    y_, p_ = check_binary(y_test, p_test)
    yv, _ = check_binary(y_val, p_val)
    if yv.sum() == 0:
        nan = _undefined("threshold_at_recall", "the validation split has no positives")
        precision = recall = f1_ = fnr_ = thr = nan
    else:
        thr = threshold_at_recall(y_val, p_val, target_recall)
        rates = binary_rates(y_, p_, thr)
        precision, recall, f1_, fnr_ = rates.precision, rates.recall, rates.f1, rates.fnr
    return PredictionMetrics(
        auroc=auroc(y_, p_),
        auprc=auprc(y_, p_),
        precision=precision,
        recall=recall,
        f1=f1_,
        fnr=fnr_,
        brier=brier(y_, p_),
        ece=ece(y_, p_, n_bins, strategy),
        threshold=thr,
        target_recall=target_recall,
        n_test=int(y_.size),
        n_test_pos=int(y_.sum()),
    )


@dataclass(frozen=True)
class WithinSetAUROC:
    """How well scores order the candidates of each set (the quantity reranking needs)."""

    mean: float  # mean over mixed sets of each set's AUROC (nan without a mixed set)
    pooled: float  # AUROC over all candidates of all sets pooled (nan with one class)
    mixed_sets: int  # sets holding both outcomes, the only ones a ranking can matter in
    sets: int


def within_set_auroc(y: np.ndarray, p: np.ndarray) -> WithinSetAUROC:
    """y [S, K] binary outcomes and p [S, K] scores of S candidate sets of K candidates.

    A set whose candidates all share one outcome has no AUROC and is left out of the mean; the
    pooled AUROC also rewards telling sets apart (the state), which reranking cannot use.
    """
    y, p = np.asarray(y, float), np.asarray(p, float)
    if y.ndim != 2 or y.shape != p.shape:
        raise ValueError(f"within_set_auroc: y, p must be one shape [S, K]: {y.shape}, {p.shape}")
    yb, pf = check_binary(y.ravel(), p.ravel())
    yb, pf = yb.reshape(y.shape), pf.reshape(y.shape)
    mixed = yb.min(axis=1) != yb.max(axis=1)
    per_set = [float(roc_auc_score(yb[i], pf[i])) for i in np.flatnonzero(mixed)]
    mean = float(np.mean(per_set)) if per_set else _undefined("within-set AUROC", "no mixed set")
    pooled = float(roc_auc_score(yb.ravel(), pf.ravel())) if yb.min() != yb.max() else _undefined(
        "pooled AUROC", "one class only")
    return WithinSetAUROC(mean, pooled, int(mixed.sum()), int(y.shape[0]))
