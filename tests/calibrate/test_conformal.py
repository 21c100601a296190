"""Conformal rejection: hand-computed thresholds, FNR <= alpha over calibration draws, PAC."""

import math

import numpy as np
import pytest
from scipy import stats

from jepa_shield.calibrate.conformal import (
    ConformalRejector,
    conformal_threshold,
    marginal_rank,
    pac_rank,
    pac_threshold,
)

POS = np.array([0.3, 0.1, 0.5, 0.9, 0.7])  # sorted: .1 .3 .5 .7 .9, n1 = 5


def test_hand_computed_marginal():
    assert conformal_threshold(POS, 0.2) == pytest.approx(0.1)  # k = floor(1.2) = 1
    assert conformal_threshold(POS, 0.34) == pytest.approx(0.3)  # k = floor(2.04) = 2
    assert conformal_threshold(POS, 0.5) == pytest.approx(0.5)  # k = floor(3.0) = 3
    assert conformal_threshold(POS, 0.1) == -math.inf  # k = floor(0.6) = 0: reject all
    assert marginal_rank(100, 0.29) == 29  # 0.29 * 101 = 29.29
    assert marginal_rank(99, 0.29) == 29  # 0.29 * 100 = 29 on paper, 28.999... in floats


def test_hand_computed_pac():
    # Binom(100, 0.1): P(X <= 4) = 0.0237, P(X <= 5) = 0.0576, so k - 1 = 4.
    assert stats.binom.cdf(4, 100, 0.1) < 0.05 < stats.binom.cdf(5, 100, 0.1)
    assert pac_rank(100, 0.1, 0.05) == 5
    assert marginal_rank(100, 0.1) == 10
    s = np.linspace(0.01, 1.0, 100)
    assert pac_threshold(s, 0.1, 0.05) == pytest.approx(s[4])
    # Too few positives for confidence 0.95 at alpha 0.1: P(Binom(5, .1) = 0) = 0.59 > delta.
    assert pac_rank(5, 0.1, 0.05) == 0
    assert pac_threshold(POS, 0.1, 0.05) == -math.inf


@pytest.mark.parametrize("n1", [10, 50, 200, 1000])
def test_pac_is_never_looser_than_marginal(n1):
    for alpha in (0.05, 0.1, 0.2):
        assert pac_rank(n1, alpha, 0.05) <= marginal_rank(n1, alpha)


def test_rejector_fit_and_reject():
    p_cal = np.array([0.3, 0.05, 0.1, 0.5, 0.02, 0.9, 0.7, 0.2])
    y_cal = np.array([1, 0, 1, 1, 0, 1, 1, 0])  # positives are POS
    r = ConformalRejector.fit(p_cal, y_cal, alpha=0.34)
    assert (r.threshold, r.k, r.n_cal, r.delta) == (pytest.approx(0.3), 2, 5, None)
    np.testing.assert_array_equal(
        r.reject(np.array([np.nan, 0.05, 0.3, 0.31, 0.29])), [True, False, True, True, False]
    )
    everything = ConformalRejector.fit(p_cal, y_cal, alpha=0.1)
    assert everything.k == 0
    assert everything.reject(np.array([0.0, 0.5, 1.0])).all()
    pac = ConformalRejector.fit(p_cal, y_cal, alpha=0.1, delta=0.05)
    assert pac.delta == 0.05 and pac.k == 0


def test_no_positives_rejects_everything():
    r = ConformalRejector.fit(np.array([0.1, 0.2]), np.array([0, 0]), alpha=0.1)
    assert r.n_cal == 0 and r.reject(np.array([0.0])).all()


def test_bad_input():
    with pytest.raises(ValueError, match="alpha"):
        conformal_threshold(POS, 0.0)
    with pytest.raises(ValueError, match="delta"):
        pac_threshold(POS, 0.1, 1.0)
    with pytest.raises(ValueError, match="nan"):
        conformal_threshold(np.array([0.1, np.nan]), 0.1)
    with pytest.raises(ValueError, match="0/1"):
        ConformalRejector.fit(np.array([0.1, 0.2]), np.array([0, 3]), alpha=0.1)


# ------------------------------------------------------------------ guarantees by simulation
# The positives' scores follow Beta(2, 5): the conditional miss rate of a threshold t is exactly
# F(t) = beta.cdf(t), so no test sampling noise enters. N_DRAWS calibration splits each.

N_DRAWS = 4000
ALPHA, DELTA = 0.1, 0.1
SCORE = stats.beta(2.0, 5.0)


def _miss_rates(n1: int, rule, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cal = SCORE.rvs(size=(N_DRAWS, n1), random_state=rng)  # [N_DRAWS, n1]
    thr = np.array([rule(row) for row in cal])
    return SCORE.cdf(thr)  # P(new positive scores below threshold) per draw, [N_DRAWS]


@pytest.mark.parametrize("n1", [19, 50])
def test_marginal_fnr_stays_below_alpha(n1):
    fnr = _miss_rates(n1, lambda s: conformal_threshold(s, ALPHA), seed=n1)
    se = fnr.std(ddof=1) / math.sqrt(N_DRAWS)
    # Theory: E[F(s_(k))] = k / (n1 + 1) <= alpha; 3 standard errors of simulation slack.
    theory = marginal_rank(n1, ALPHA) / (n1 + 1)
    assert fnr.mean() <= ALPHA + 3 * se
    assert abs(fnr.mean() - theory) < 4 * se  # and it is not vacuously conservative


def test_pac_violation_frequency_stays_below_delta():
    n1 = 100
    fnr = _miss_rates(n1, lambda s: pac_threshold(s, ALPHA, DELTA), seed=7)
    violation = np.mean(fnr > ALPHA)
    theory = stats.binom.cdf(pac_rank(n1, ALPHA, DELTA) - 1, n1, ALPHA)
    se = math.sqrt(DELTA * (1 - DELTA) / N_DRAWS)  # binomial s.e. of a frequency near delta
    assert theory <= DELTA
    assert violation <= DELTA + 3 * se
    assert abs(violation - theory) < 4 * se


def test_marginal_guarantee_with_tied_discrete_scores():
    # Scores on an 11-point grid (heavy ties). The rule flags p >= threshold, so a new positive is
    # missed only when it scores strictly below the threshold: P = #grid points below / 11.
    rng = np.random.default_rng(11)
    n1 = 30
    cal = rng.integers(0, 11, size=(N_DRAWS, n1)) / 10.0
    thr = np.array([conformal_threshold(row, ALPHA) for row in cal])
    fnr = np.where(np.isinf(thr), 0.0, np.round(thr * 10) / 11.0)
    se = fnr.std(ddof=1) / math.sqrt(N_DRAWS)
    assert fnr.mean() <= ALPHA + 3 * se


def test_rejector_round_trips_through_json():
    import json

    p_cal = np.array([0.3, 0.05, 0.1, 0.5, 0.02, 0.9, 0.7, 0.2])
    y_cal = np.array([1, 0, 1, 1, 0, 1, 1, 0])
    for r in (
        ConformalRejector.fit(p_cal, y_cal, alpha=0.34),
        ConformalRejector.fit(p_cal, y_cal, alpha=0.1, delta=0.05),  # threshold -inf
    ):
        back = ConformalRejector.from_dict(json.loads(json.dumps(r.to_dict())))
        assert back == r
    with pytest.raises(ValueError, match="nan"):
        ConformalRejector.from_dict({"threshold": float("nan"), "alpha": 0.1, "n_cal": 3, "k": 1})
