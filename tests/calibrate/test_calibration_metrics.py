"""Metrics: hand-computed cases, degenerate inputs, cross-checks against independent code."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import stats
from sklearn.metrics import brier_score_loss
from torchmetrics.functional.classification import (
    binary_auroc,
    binary_average_precision,
    binary_calibration_error,
)

from jepa_shield.calibrate import metrics as m
from jepa_shield.calibrate.metrics import UndefinedMetricWarning

# ------------------------------------------------------------------ hand-computed


def test_auroc_auprc_hand_computed():
    y = np.array([0, 0, 1, 1])
    p = np.array([0.1, 0.4, 0.35, 0.8])
    assert m.auroc(y, p) == pytest.approx(0.75)
    # Descending: 0.8(+), 0.4(-), 0.35(+), 0.1(-): AP = 0.5 * 1 + 0.5 * 2/3.
    assert m.auprc(y, p) == pytest.approx(0.5 + 0.5 * 2 / 3)


def test_auroc_ties_count_half():
    assert m.auroc(np.array([0, 1]), np.array([0.5, 0.5])) == pytest.approx(0.5)
    # pos 0.5 vs neg 0.2 wins (x2), pos 0.5 vs neg 0.5 ties (x2): (2 + 1) / 4.
    assert m.auroc(np.array([0, 1, 1, 0]), np.array([0.2, 0.5, 0.5, 0.5])) == pytest.approx(0.75)


def test_brier_and_nll_hand_computed():
    y = np.array([0, 1])
    p = np.array([0.2, 0.7])
    assert m.brier(y, p) == pytest.approx((0.04 + 0.09) / 2)
    assert m.nll(y, p) == pytest.approx(-(math.log(0.8) + math.log(0.7)) / 2)


def test_binary_rates_hand_computed():
    y = np.array([1, 1, 0, 1, 0, 0])
    p = np.array([0.9, 0.4, 0.6, 0.5, 0.2, 0.5])
    r = m.binary_rates(y, p, 0.5)  # flagged: 0.9, 0.6, 0.5, 0.5 (ties at the threshold flag)
    assert (r.tp, r.fp, r.fn, r.tn) == (2, 2, 1, 1)
    assert r.precision == pytest.approx(0.5)
    assert r.recall == pytest.approx(2 / 3)
    assert r.f1 == pytest.approx(2 * 0.5 * (2 / 3) / (0.5 + 2 / 3))
    assert r.fnr == pytest.approx(1 / 3)
    assert m.fnr(y, p, 0.5) == pytest.approx(1 / 3)


def test_threshold_at_recall_then_fnr_on_test():
    y_val = np.array([1, 1, 1, 1, 0, 0])
    p_val = np.array([0.9, 0.8, 0.7, 0.6, 0.75, 0.1])
    assert m.threshold_at_recall(y_val, p_val, 0.75) == pytest.approx(0.7)
    assert m.threshold_at_recall(y_val, p_val, 1.0) == pytest.approx(0.6)
    assert m.threshold_at_recall(y_val, p_val, 0.5) == pytest.approx(0.8)
    assert m.threshold_at_recall(y_val, p_val, 0.51) == pytest.approx(0.7)
    thr = m.threshold_at_recall(y_val, p_val, 0.75)
    y_test = np.array([1, 1, 0, 1])
    p_test = np.array([0.65, 0.72, 0.9, 0.71])
    assert m.fnr(y_test, p_test, thr) == pytest.approx(1 / 3)


def test_threshold_at_recall_exact_fraction_does_not_round_up():
    # 0.9 * 10 positives must need 9 of them, not 10.
    p = np.linspace(0.1, 1.0, 10)
    assert m.threshold_at_recall(np.ones(10, dtype=int), p, 0.9) == pytest.approx(p[1])


@settings(max_examples=30, deadline=None)
@given(
    arrays(
        np.float64, st.integers(2, 40), elements=st.sampled_from([0.0, 0.1, 0.25, 0.5, 0.9, 1.0])
    ),
    st.floats(0.05, 1.0),
    st.integers(0, 2**32 - 1),
)
def test_threshold_at_recall_is_the_largest_that_reaches_recall(p, target, seed):
    y = np.random.default_rng(seed).integers(0, 2, p.size)
    y[0] = 1
    thr = m.threshold_at_recall(y, p, target)
    rec = lambda t: np.mean(p[y == 1] >= t)  # noqa: E731
    assert rec(thr) >= target - 1e-12
    higher = p[(y == 1) & (p > thr)]
    if higher.size:
        assert rec(higher.min()) < target


def test_ece_hand_computed_width_and_mass():
    y = np.array([0, 0, 1, 1])
    p = np.array([0.1, 0.2, 0.3, 0.9])
    # width, B=2: [0, .5) holds .1 .2 .3 (conf .2, acc 1/3); [.5, 1] holds .9 (conf .9, acc 1).
    assert m.ece(y, p, 2, "width") == pytest.approx(0.75 * (1 / 3 - 0.2) + 0.25 * 0.1)
    # mass, B=2: median .25; [.1, .25) holds .1 .2 (conf .15, acc 0); [.25, .9] holds .3 .9.
    assert m.ece(y, p, 2, "mass") == pytest.approx(0.5 * 0.15 + 0.5 * 0.4)


def test_bin_edges_rule():
    # A value on an interior edge opens the next bin; 1.0 stays in the last (closed) bin.
    rd = m.reliability_data(np.array([1, 0, 1]), np.array([0.5, 0.0, 1.0]), 2, "width")
    np.testing.assert_array_equal(rd.count, [1, 2])
    np.testing.assert_allclose(rd.confidence, [0.0, 0.75])
    np.testing.assert_allclose(rd.accuracy, [0.0, 1.0])


def test_equal_mass_keeps_ties_together_and_drops_empty_bins():
    p = np.array([0.2] * 6 + [0.8, 0.9])
    y = np.array([0, 0, 0, 1, 0, 0, 1, 1])
    rd = m.reliability_data(y, p, 4, "mass")
    np.testing.assert_allclose(rd.edges, [0.2, 0.2, 0.2, 0.35, 0.9])
    np.testing.assert_array_equal(rd.count, [0, 0, 6, 2])
    assert np.isnan(rd.confidence[0]) and np.isnan(rd.accuracy[1])
    expected = 6 / 8 * abs(1 / 6 - 0.2) + 2 / 8 * abs(1.0 - 0.85)
    assert rd.ece == pytest.approx(expected)


def test_perfectly_calibrated_bins_give_zero_ece():
    p = np.repeat([0.25, 0.75], 4)
    y = np.array([1, 0, 0, 0, 1, 1, 1, 0])
    assert m.ece(y, p, 15, "mass") == pytest.approx(0.0)
    assert m.ece(y, p, 15, "width") == pytest.approx(0.0)


def test_uncertainty_error_correlation():
    u = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    err = np.array([2.0, 4.0, 6.0, 8.0, 11.0])
    r = m.uncertainty_error_correlation(u, err)
    assert r.spearman == pytest.approx(1.0)
    assert r.pearson == pytest.approx(np.corrcoef(u, err)[0, 1])
    assert r.n == 5
    r_neg = m.uncertainty_error_correlation(u, -err)
    assert r_neg.spearman == pytest.approx(-1.0)


# ------------------------------------------------------------------ degenerate input


@pytest.mark.parametrize("fn", [m.auroc])
@pytest.mark.parametrize("y", [np.zeros(5, dtype=int), np.ones(5, dtype=int)])
def test_auroc_one_class_is_nan_with_warning(fn, y):
    with pytest.warns(UndefinedMetricWarning):
        assert math.isnan(fn(y, np.linspace(0, 1, 5)))


def test_all_negative_and_all_positive_sets():
    p = np.array([0.1, 0.5, 0.9])
    neg, pos = np.zeros(3, dtype=int), np.ones(3, dtype=int)
    with pytest.warns(UndefinedMetricWarning):
        assert math.isnan(m.auprc(neg, p))
    assert m.auprc(pos, p) == pytest.approx(1.0)
    with pytest.warns(UndefinedMetricWarning):
        r = m.binary_rates(neg, p, 0.5)
    assert math.isnan(r.recall) and math.isnan(r.fnr) and math.isnan(r.f1)
    assert r.precision == 0.0
    with pytest.raises(ValueError, match="no positives"):
        m.threshold_at_recall(neg, p, 0.9)
    # Proper scores stay defined.
    assert m.brier(neg, p) == pytest.approx(np.mean(p**2))
    assert m.ece(pos, p, 3, "width") == pytest.approx(np.mean(1 - p))


def test_nothing_flagged_precision_nan_and_f1_nan():
    with pytest.warns(UndefinedMetricWarning):
        r = m.binary_rates(np.array([1, 0]), np.array([0.2, 0.3]), 0.9)
    assert math.isnan(r.precision) and r.recall == 0.0 and math.isnan(r.f1) and r.fnr == 1.0


def test_f1_zero_when_everything_flagged_is_wrong():
    r = m.binary_rates(np.array([1, 0]), np.array([0.2, 0.95]), 0.9)
    assert r.precision == 0.0 and r.recall == 0.0 and r.f1 == 0.0


@pytest.mark.parametrize(
    ("y", "p", "match"),
    [
        (np.array([], dtype=int), np.array([]), "empty"),
        (np.array([0, 1]), np.array([0.5]), "differ"),
        (np.array([0, 1]), np.array([0.5, np.nan]), "nan"),
        (np.array([0, 1]), np.array([0.5, 1.2]), r"\[0, 1\]"),
        (np.array([0, 2]), np.array([0.5, 0.2]), "0/1"),
        (np.zeros((2, 2)), np.zeros((2, 2)), "1-D"),
    ],
)
def test_malformed_input_raises(y, p, match):
    for fn in (m.auroc, m.auprc, m.brier, m.ece):
        with pytest.raises(ValueError, match=match):
            fn(y, p)


def test_threshold_at_recall_rejects_bad_target():
    with pytest.raises(ValueError, match="target_recall"):
        m.threshold_at_recall(np.array([1, 0]), np.array([0.5, 0.2]), 0.0)


def test_correlation_degenerate():
    with pytest.warns(UndefinedMetricWarning):
        r = m.uncertainty_error_correlation(np.ones(4), np.arange(4.0))
    assert math.isnan(r.spearman) and math.isnan(r.pearson)
    with pytest.raises(ValueError, match="at least 3"):
        m.uncertainty_error_correlation(np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match="finite"):
        m.uncertainty_error_correlation(np.array([1.0, np.nan, 2.0]), np.ones(3))


# ------------------------------------------------------------------ independent cross-checks


def _random_case(seed: int, n: int, discrete: bool) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    p = rng.random(n)
    if discrete:
        p = np.round(p * 8) / 8  # many ties, values on bin edges
    y = (rng.random(n) < p**1.5).astype(np.int64)
    y[0], y[1] = 0, 1
    return y, p


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 300), st.booleans())
def test_cross_check_auroc_auprc_brier(seed, n, discrete):
    y, p = _random_case(seed, n, discrete)
    # AUROC = Mann-Whitney U / (n1 n0), ties counted half.
    u = stats.mannwhitneyu(p[y == 1], p[y == 0]).statistic
    assert m.auroc(y, p) == pytest.approx(u / (y.sum() * (n - y.sum())))
    yt, pt = torch.tensor(y), torch.tensor(p)
    assert m.auroc(y, p) == pytest.approx(float(binary_auroc(pt, yt)), abs=1e-6)
    assert m.auprc(y, p) == pytest.approx(float(binary_average_precision(pt, yt)), abs=1e-6)
    assert m.brier(y, p) == pytest.approx(brier_score_loss(y, p))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 300), st.booleans())
def test_cross_check_equal_width_ece_with_torchmetrics(seed, n, discrete):
    y, p = _random_case(seed, n, discrete)
    ref = float(binary_calibration_error(torch.tensor(p), torch.tensor(y), n_bins=15, norm="l1"))
    assert m.ece(y, p, 15, "width") == pytest.approx(ref, abs=1e-9)


def test_equal_mass_bins_hold_equal_counts_without_ties():
    p = np.random.default_rng(3).random(150)
    y = (p > 0.5).astype(int)
    rd = m.reliability_data(y, p)  # defaults: 15 equal-mass bins
    assert rd.count.sum() == 150
    assert rd.count.min() >= 9 and rd.count.max() <= 11


def test_prediction_metrics_threshold_from_val_metrics_from_test():
    y_val = np.array([1, 1, 1, 1, 0, 0])
    p_val = np.array([0.9, 0.8, 0.7, 0.6, 0.75, 0.1])
    y_test = np.array([1, 1, 0, 1, 0])
    p_test = np.array([0.65, 0.72, 0.9, 0.71, 0.2])
    r = m.prediction_metrics(y_val, p_val, y_test, p_test, target_recall=0.75)
    assert r.threshold == pytest.approx(0.7)  # from validation, not re-chosen on test
    assert r.fnr == pytest.approx(1 / 3) and r.recall == pytest.approx(2 / 3)
    assert r.precision == pytest.approx(2 / 3)
    assert r.auroc == pytest.approx(m.auroc(y_test, p_test))
    assert r.brier == pytest.approx(m.brier(y_test, p_test))
    assert r.ece == pytest.approx(m.ece(y_test, p_test))
    assert (r.n_test, r.n_test_pos) == (5, 3)


def test_prediction_metrics_without_validation_positives_has_no_operating_point():
    import warnings

    import numpy as np

    from jepa_shield.calibrate.metrics import prediction_metrics

    y_test = np.array([0, 1, 0, 1])
    p_test = np.array([0.1, 0.9, 0.2, 0.8])
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        m = prediction_metrics(np.zeros(3), np.array([0.1, 0.2, 0.3]), y_test, p_test)
    assert np.isnan(m.threshold) and np.isnan(m.f1) and np.isnan(m.fnr)
    assert m.auroc == 1.0 and any("no positives" in str(x.message) for x in w)


def test_within_set_auroc_averages_mixed_sets_only() -> None:
    from jepa_shield.calibrate.metrics import within_set_auroc

    y = np.array([[1, 0, 0], [0, 0, 0], [0, 1, 1]])
    p = np.array([[0.9, 0.1, 0.2], [0.5, 0.5, 0.5], [0.3, 0.2, 0.4]])
    w = within_set_auroc(y, p)
    assert w.mixed_sets == 2 and w.sets == 3
    assert w.mean == pytest.approx((1.0 + 0.5) / 2)  # set 3: one pair of two ordered
    same = within_set_auroc(y, np.tile(p.mean(axis=1, keepdims=True), 3))  # blind to the action
    assert same.mean == pytest.approx(0.5)
    with pytest.raises(ValueError):
        within_set_auroc(y, p[:, :2])
