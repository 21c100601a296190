"""Statistics for the evaluation protocol: rates with intervals, paired and unpaired tests.

- ``wilson``: Wilson score interval for a rate k / n (statsmodels ``proportion_confint``).
- ``two_proportion_test``: pooled two-sided z-test of two independent rates (statsmodels); only
  for independent samples, never for two configurations run on the same episodes.
- ``mcnemar_exact``: exact McNemar test on paired binary outcomes (same episodes, two
  configurations), the paired comparison the level 4 protocol uses for B5 vs B3 and B5 vs B4.
- ``paired_difference_ci``: paired bootstrap interval of rate_a - rate_b over the same
  episodes (pairs resampled together), the interval beside McNemar's p.
- ``mean_sd``: mean +- sample sd over seeds.
- ``paired_wilcoxon`` / ``paired_ttest``: paired tests of a continuous outcome measured at the
  same steps under two selections (level 3 reranking).

Degenerate cases return defined values, documented on each function, instead of nan from the
libraries: a test with no information (all outcomes equal, no discordant pairs, all differences
zero) reports statistic 0 and p-value 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps
from statsmodels.stats.contingency_tables import mcnemar
from statsmodels.stats.proportion import proportion_confint, proportions_ztest


@dataclass(frozen=True)
class RateCI:
    """A rate k / n with its confidence interval [low, high]."""

    k: int
    n: int
    rate: float
    low: float
    high: float
    level: float = 0.95

    def format(self, digits: int = 3) -> str:
        return f"{self.rate:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def _count(name: str, value: int) -> int:
    if int(value) != value or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value}")
    return int(value)


def wilson(k: int, n: int, level: float = 0.95) -> RateCI:
    """Wilson score interval of k successes in n trials; ``ValueError`` when n = 0 or k > n."""
    k, n = _count("k", k), _count("n", n)
    if n == 0 or k > n:
        raise ValueError(f"wilson needs 0 <= k <= n and n > 0, got k={k}, n={n}")
    low, high = proportion_confint(k, n, alpha=1.0 - level, method="wilson")
    return RateCI(k, n, k / n, float(low), float(high), level)


def wilson_from_outcomes(outcomes: np.ndarray, level: float = 0.95) -> RateCI:
    """Wilson interval of a boolean outcome vector [n] (e.g. per-episode success)."""
    o = np.asarray(outcomes)
    if o.ndim != 1:
        raise ValueError(f"outcomes must be 1-D, got shape {o.shape}")
    return wilson(int(np.count_nonzero(o)), int(o.size), level)


@dataclass(frozen=True)
class TwoProportionResult:
    """Pooled two-sided z-test of rate_a = k_a / n_a against rate_b = k_b / n_b."""

    rate_a: float
    rate_b: float
    diff: float  # rate_a - rate_b
    z: float
    p_value: float


def two_proportion_test(k_a: int, n_a: int, k_b: int, n_b: int) -> TwoProportionResult:
    """Two-sided pooled z-test (statsmodels ``proportions_ztest``).

    When the pooled rate is 0 or 1 (both groups all-failure or all-success) the test has no
    information: z = 0, p = 1. ``ValueError`` when a group is empty or k > n.
    """
    k_a, n_a, k_b, n_b = (
        _count(s, v) for s, v in (("k_a", k_a), ("n_a", n_a), ("k_b", k_b), ("n_b", n_b))
    )
    if n_a == 0 or n_b == 0 or k_a > n_a or k_b > n_b:
        raise ValueError(f"invalid counts: {k_a}/{n_a} vs {k_b}/{n_b}")
    ra, rb = k_a / n_a, k_b / n_b
    pooled = (k_a + k_b) / (n_a + n_b)
    if pooled in (0.0, 1.0):
        return TwoProportionResult(ra, rb, ra - rb, 0.0, 1.0)
    z, p = proportions_ztest(np.array([k_a, k_b]), np.array([n_a, n_b]))
    return TwoProportionResult(ra, rb, ra - rb, float(z), float(p))


@dataclass(frozen=True)
class McNemarResult:
    """Exact McNemar test on paired outcomes a [n], b [n] (True = event, e.g. success)."""

    n: int  # pairs
    n10: int  # a True, b False
    n01: int  # a False, b True
    statistic: float  # min(n10, n01)
    p_value: float  # two-sided, 2 * Binom(n10 + n01, 1/2).cdf(min) capped at 1


def paired_table(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2x2 table [[both, a only], [b only, neither]] of paired boolean outcomes [n]."""
    a_, b_ = np.asarray(a), np.asarray(b)
    if a_.ndim != 1 or a_.shape != b_.shape or a_.size == 0:
        raise ValueError(
            f"paired outcomes must be non-empty 1-D of equal length: {a_.shape}, {b_.shape}"
        )
    for name, v in (("a", a_), ("b", b_)):
        if not np.all((v == 0) | (v == 1)):
            raise ValueError(f"paired outcome {name} must be boolean / 0-1")
    a_, b_ = a_.astype(bool), b_.astype(bool)
    return np.array(
        [[np.sum(a_ & b_), np.sum(a_ & ~b_)], [np.sum(~a_ & b_), np.sum(~a_ & ~b_)]], dtype=np.int64
    )


def mcnemar_exact(a: np.ndarray, b: np.ndarray) -> McNemarResult:
    """Exact McNemar (statsmodels ``mcnemar(table, exact=True)``); no discordant pairs: p = 1."""
    table = paired_table(a, b)
    res = mcnemar(table, exact=True)
    return McNemarResult(
        int(table.sum()),
        int(table[0, 1]),
        int(table[1, 0]),
        float(res.statistic),
        float(res.pvalue),
    )


@dataclass(frozen=True)
class PairedDifference:
    """rate_a - rate_b over n paired outcomes with a paired bootstrap interval [low, high]."""

    n: int
    diff: float
    low: float
    high: float
    level: float = 0.95

    def format(self, digits: int = 3) -> str:
        return f"{self.diff:+.{digits}f} [{self.low:+.{digits}f}, {self.high:+.{digits}f}]"


def paired_difference_ci(a: np.ndarray, b: np.ndarray, level: float = 0.95,
                         n_boot: int = 10_000, seed: int = 0) -> PairedDifference:
    """Percentile interval of mean(a - b) from `n_boot` resamples of the pairs (deterministic in
    `seed`). Only discordant pairs move it, as only they move McNemar; none gives [0, 0]."""
    table = paired_table(a, b)
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)  # [n] in {-1, 0, 1}
    n = d.size
    if table[0, 1] + table[1, 0] == 0:
        return PairedDifference(n, 0.0, 0.0, 0.0, level)
    idx = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))  # [B, n]
    boot = d[idx].mean(axis=1)  # [B]
    lo, hi = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
    return PairedDifference(n, float(d.mean()), float(lo), float(hi), level)


@dataclass(frozen=True)
class MeanSD:
    """Mean and sample standard deviation (ddof = 1) over seeds; sd is nan for a single seed."""

    mean: float
    sd: float
    n: int

    def format(self, digits: int = 3) -> str:
        if math.isnan(self.mean):
            return "n/a"
        if math.isnan(self.sd):
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} ± {self.sd:.{digits}f}"


def mean_sd(values: np.ndarray | list[float]) -> MeanSD:
    """Mean +- sd of the finite values (a seed whose metric is undefined, nan, is left out and
    not counted in n); no finite value gives mean = sd = nan, n = 0."""
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return MeanSD(math.nan, math.nan, 0)
    sd = float(np.std(v, ddof=1)) if v.size > 1 else math.nan
    return MeanSD(float(np.mean(v)), sd, int(v.size))


@dataclass(frozen=True)
class PairedTestResult:
    """Two-sided paired test of a - b over the same units (steps, episodes)."""

    method: str  # "wilcoxon" | "ttest"
    n: int
    mean_diff: float  # mean(a - b)
    statistic: float
    p_value: float


def _paired(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a_ = np.asarray(a, dtype=np.float64)
    b_ = np.asarray(b, dtype=np.float64)
    if a_.ndim != 1 or a_.shape != b_.shape or a_.size < 2:
        raise ValueError(f"paired samples must be 1-D, equal length, >= 2: {a_.shape}, {b_.shape}")
    if not (np.all(np.isfinite(a_)) and np.all(np.isfinite(b_))):
        raise ValueError("paired samples must be finite")
    return a_ - b_  # [n]


def paired_wilcoxon(a: np.ndarray, b: np.ndarray) -> PairedTestResult:
    """Wilcoxon signed-rank test (scipy, zero differences dropped as in Wilcoxon's original).

    All differences zero: statistic 0, p = 1.
    """
    d = _paired(a, b)
    if np.all(d == 0.0):
        return PairedTestResult("wilcoxon", int(d.size), 0.0, 0.0, 1.0)
    res = sps.wilcoxon(d, zero_method="wilcox", alternative="two-sided")
    return PairedTestResult(
        "wilcoxon", int(d.size), float(d.mean()), float(res.statistic), float(res.pvalue)
    )


def paired_ttest(a: np.ndarray, b: np.ndarray) -> PairedTestResult:
    """Paired t-test (scipy ``ttest_rel``). Constant differences: zero gives statistic 0, p = 1;
    a non-zero constant gives statistic +-inf, p = 0 (no variance: the difference is certain)."""
    d = _paired(a, b)
    if np.ptp(d) == 0.0:
        if d[0] == 0.0:
            return PairedTestResult("ttest", int(d.size), 0.0, 0.0, 1.0)
        return PairedTestResult(
            "ttest", int(d.size), float(d[0]), math.copysign(math.inf, d[0]), 0.0
        )
    res = sps.ttest_rel(a, b)
    return PairedTestResult(
        "ttest", int(d.size), float(d.mean()), float(res.statistic), float(res.pvalue)
    )
