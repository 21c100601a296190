"""Statistics: hand-computed values and the documented degenerate cases."""

import math

import numpy as np
import pytest
from scipy import stats as sps

from jepa_shield.eval import stats as s

Z = 1.959963984540054  # z_{0.975}


def test_wilson_matches_the_formula():
    k, n = 3, 10
    centre = (k + Z**2 / 2) / (n + Z**2)
    half = Z / (n + Z**2) * math.sqrt(k * (n - k) / n + Z**2 / 4)
    ci = s.wilson(k, n)
    assert (ci.k, ci.n, ci.rate) == (3, 10, 0.3)
    assert ci.low == pytest.approx(centre - half) and ci.high == pytest.approx(centre + half)
    assert ci.low == pytest.approx(0.10779, abs=1e-5) and ci.high == pytest.approx(
        0.60322, abs=1e-5
    )
    assert ci.format(2) == "0.30 [0.11, 0.60]"


def test_wilson_edges():
    zero = s.wilson(0, 20)
    assert zero.low == pytest.approx(0.0, abs=1e-12) and 0.0 < zero.high < 0.2
    full = s.wilson(20, 20)
    assert full.high == pytest.approx(1.0) and 0.8 < full.low < 1.0
    assert s.wilson_from_outcomes(np.array([True, False, True, True])).k == 3
    with pytest.raises(ValueError):
        s.wilson(0, 0)
    with pytest.raises(ValueError):
        s.wilson(5, 3)
    with pytest.raises(ValueError):
        s.wilson(-1, 3)


def test_two_proportion_hand_computed():
    r = s.two_proportion_test(30, 100, 20, 100)
    se = math.sqrt(0.25 * 0.75 * (1 / 100 + 1 / 100))
    assert r.z == pytest.approx(0.1 / se)
    assert r.p_value == pytest.approx(2 * sps.norm.sf(0.1 / se))
    assert r.diff == pytest.approx(0.1)


def test_two_proportion_degenerate():
    r = s.two_proportion_test(0, 50, 0, 40)
    assert (r.z, r.p_value) == (0.0, 1.0)
    r = s.two_proportion_test(50, 50, 40, 40)
    assert (r.z, r.p_value) == (0.0, 1.0)
    with pytest.raises(ValueError):
        s.two_proportion_test(1, 0, 1, 2)


def _pairs(n11: int, n10: int, n01: int, n00: int) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1] * n11 + [1] * n10 + [0] * n01 + [0] * n00, dtype=bool)
    b = np.array([1] * n11 + [0] * n10 + [1] * n01 + [0] * n00, dtype=bool)
    return a, b


def test_mcnemar_exact_hand_computed():
    a, b = _pairs(40, 8, 2, 50)
    r = s.mcnemar_exact(a, b)
    assert (r.n, r.n10, r.n01, r.statistic) == (100, 8, 2, 2.0)
    # 2 * P(Binom(10, 1/2) <= 2) = 2 * (1 + 10 + 45) / 1024
    assert r.p_value == pytest.approx(112 / 1024)
    np.testing.assert_array_equal(s.paired_table(a, b), [[40, 8], [2, 50]])


def test_mcnemar_symmetric_and_degenerate():
    a, b = _pairs(3, 5, 5, 3)
    assert s.mcnemar_exact(a, b).p_value == 1.0
    a, b = _pairs(10, 0, 0, 10)
    r = s.mcnemar_exact(a, b)
    assert (r.n10, r.n01, r.p_value) == (0, 0, 1.0)
    with pytest.raises(ValueError, match="equal length"):
        s.mcnemar_exact(np.ones(3, bool), np.ones(2, bool))
    with pytest.raises(ValueError, match="boolean"):
        s.mcnemar_exact(np.array([0, 2]), np.array([0, 1]))


def test_mean_sd():
    r = s.mean_sd([0.8, 0.9, 1.0])
    assert r.mean == pytest.approx(0.9) and r.sd == pytest.approx(0.1) and r.n == 3
    assert r.format(2) == "0.90 ± 0.10"
    one = s.mean_sd([0.5])
    assert one.mean == 0.5 and math.isnan(one.sd) and one.format(1) == "0.5"
    holes = s.mean_sd([0.8, float("nan"), 1.0])
    assert holes.n == 2 and holes.mean == pytest.approx(0.9)
    empty = s.mean_sd([float("nan")])
    assert empty.n == 0 and empty.format() == "n/a"


def test_paired_wilcoxon_hand_computed():
    a = np.array([1.0, 2.0, -3.0, 4.0, 5.0, 6.0])
    r = s.paired_wilcoxon(a, np.zeros(6))
    # |d| ranks 1..6, negative rank sum 3; subsets of {1..6} with sum <= 3: {}, 1, 2, 3, 1+2.
    assert r.statistic == 3.0
    assert r.p_value == pytest.approx(2 * 5 / 64)
    assert r.mean_diff == pytest.approx(15 / 6)


def test_paired_ttest_hand_computed():
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.0, 0.0, 0.0, 1.0])
    d = a - b
    t = d.mean() / (d.std(ddof=1) / 2.0)
    r = s.paired_ttest(a, b)
    assert r.statistic == pytest.approx(t) and t == pytest.approx(4.7000967)
    assert r.p_value == pytest.approx(2 * sps.t.sf(t, 3))


def test_paired_degenerate():
    x = np.array([1.0, 2.0, 3.0])
    assert s.paired_wilcoxon(x, x).p_value == 1.0
    assert s.paired_ttest(x, x).p_value == 1.0
    shifted = s.paired_ttest(x + 1.0, x)
    assert shifted.p_value == 0.0 and shifted.statistic == math.inf
    with pytest.raises(ValueError):
        s.paired_ttest(np.array([1.0]), np.array([2.0]))
    with pytest.raises(ValueError, match="finite"):
        s.paired_wilcoxon(np.array([1.0, np.nan]), np.array([2.0, 1.0]))


def test_paired_difference_interval_is_centred_on_the_discordant_balance():
    from jepa_shield.eval.stats import paired_difference_ci

    a = np.array([1] * 7 + [0] * 3, bool)  # 7 pairs A only, 3 concordant
    b = np.zeros(10, bool)
    ci = paired_difference_ci(a, b)
    assert ci.diff == pytest.approx(0.7) and ci.low <= 0.7 <= ci.high < 1.0 + 1e-12
    assert ci.low > 0.3  # seven of ten discordant one way: clearly positive
    same = paired_difference_ci(a, a)
    assert (same.diff, same.low, same.high) == (0.0, 0.0, 0.0)
    balanced = paired_difference_ci(np.array([1, 0] * 10, bool), np.array([0, 1] * 10, bool))
    assert balanced.low < 0.0 < balanced.high
    assert paired_difference_ci(a, b) == ci  # deterministic
