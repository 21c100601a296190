"""Power of the exact McNemar test: closed form, brute-force enumeration, Monte Carlo."""

import math

import numpy as np
import pytest
from scipy import stats
from statsmodels.stats.contingency_tables import mcnemar

from jepa_shield.eval import power as pw


def test_connor_closed_form_hand_computed():
    # pd = 0.3, delta = 0.1: (1.959964 * sqrt(0.3) + 0.841621 * sqrt(0.29))^2 / 0.01
    #                      = (1.073516 + 0.453226)^2 / 0.01 = 233.09 -> 234
    assert pw.n_normal_approx(0.2, 0.1, 0.05, 0.8) == 234
    # Symmetric in direction of the effect.
    assert pw.n_normal_approx(0.1, 0.2, 0.05, 0.8) == 234


def test_p_values_match_statsmodels():
    rng = np.random.default_rng(0)
    for n10, n01 in rng.integers(0, 40, size=(50, 2)):
        ref = mcnemar(np.array([[5, n10], [n01, 5]]), exact=True).pvalue
        assert pw.mcnemar_p_values(np.array([n10]), np.array([n01]))[0] == pytest.approx(ref)


def test_rejection_bounds_match_brute_force():
    d = np.arange(0, 80)
    c = pw.rejection_bounds(d, 0.05)
    for di, ci in zip(d, c, strict=True):
        ok = [x for x in range(di + 1) if 2 * stats.binom.cdf(x, di, 0.5) <= 0.05]
        assert ci == (max(ok) if ok else -1)
    assert c[5] == -1 and c[6] == 0  # 2 / 2^6 = 0.031 is the first rejectable table


def test_exact_power_matches_enumeration_through_statsmodels():
    n, p10, p01, alpha = 30, 0.3, 0.1, 0.05
    total = 0.0
    for n10 in range(n + 1):
        for n01 in range(n + 1 - n10):
            prob = stats.multinomial.pmf([n10, n01, n - n10 - n01], n, [p10, p01, 1 - p10 - p01])
            if mcnemar(np.array([[0, n10], [n01, 0]]), exact=True).pvalue <= alpha:
                total += prob
    assert pw.mcnemar_power_exact(n, p10, p01, alpha) == pytest.approx(total, abs=1e-10)


def test_monte_carlo_agrees_with_exact():
    rng = np.random.default_rng(1)
    exact = pw.mcnemar_power_exact(120, 0.15, 0.05, 0.05)
    mc, se = pw.mcnemar_power_mc(120, 0.15, 0.05, 0.05, 20_000, rng)
    assert abs(mc - exact) < 4 * se
    assert 0.2 < exact < 0.95  # a case where the check has teeth


def test_power_increases_with_n():
    ns = [10, 25, 50, 100, 200, 400]
    powers = [pw.mcnemar_power_exact(n, 0.2, 0.1) for n in ns]
    assert np.all(np.diff(powers) > 0)
    assert powers[0] < 0.1 and powers[-1] > 0.95


def test_n_exact_is_the_smallest_reaching_target():
    p10, p01 = 0.35, 0.05
    n = pw.n_exact(p10, p01, 0.05, 0.8)
    assert pw.mcnemar_power_exact(n, p10, p01) >= 0.8
    assert all(pw.mcnemar_power_exact(m, p10, p01) < 0.8 for m in range(1, n))


def test_required_episodes():
    r = pw.required_episodes(0.2, 0.1, 0.05, 0.8, pw.PowerConfig(n_sims=10_000, seed=3))
    assert r.n_normal == 234
    assert r.power_exact >= 0.8 > pw.mcnemar_power_exact(r.n_exact - 1, 0.2, 0.1)
    # The exact test is conservative: it needs more pairs than the normal approximation says.
    assert r.n_exact > r.n_normal and r.power_exact_at_normal < 0.8
    assert abs(r.power_mc - r.power_exact) < 4 * r.power_mc_se
    assert r.power_mc_se == pytest.approx(math.sqrt(r.power_mc * (1 - r.power_mc) / 10_000))


def test_from_pilot_and_degenerate_inputs():
    a = np.array([1, 1, 1, 0, 0, 1, 1, 0, 1, 1], dtype=bool)
    b = np.array([1, 0, 0, 0, 1, 1, 0, 0, 1, 1], dtype=bool)
    assert pw.discordant_rates(a, b) == (0.3, 0.1)
    r = pw.required_episodes_from_pilot(a, b, config=pw.PowerConfig(n_sims=2_000))
    assert r.p10 == 0.3 and r.p01 == 0.1 and r.n_exact > 0
    with pytest.raises(ValueError, match="no effect"):
        pw.required_episodes(0.1, 0.1)
    with pytest.raises(ValueError, match="no discordant"):
        pw.mcnemar_power_exact(10, 0.0, 0.0)
    with pytest.raises(ValueError, match="p10 \\+ p01"):
        pw.n_normal_approx(0.7, 0.5)
    with pytest.raises(ValueError, match="not reached"):
        pw.n_exact(0.2, 0.1, n_max=50)


def test_pilot_outcomes_pairs_on_seed_and_episode():
    import pandas as pd

    frame = pd.DataFrame(
        {
            "config": ["B5", "B5", "B5", "B3", "B3", "B3", "B4"],
            "seed": [0, 0, 1, 1, 0, 0, 0],
            "episode": [0, 1, 0, 0, 1, 0, 0],
            "success": [True, False, True, False, True, False, True],
        }
    )
    a, b = pw.pilot_outcomes(frame, "B5", "B3")
    # B5 rows in order (0,0) (0,1) (1,0); B3 aligned to them: (0,0)=F, (0,1)=T, (1,0)=F.
    np.testing.assert_array_equal(a, [True, False, True])
    np.testing.assert_array_equal(b, [False, True, False])
    with pytest.raises(ValueError, match="not paired"):
        pw.pilot_outcomes(frame, "B5", "B4")
    with pytest.raises(ValueError, match="no episodes"):
        pw.pilot_outcomes(frame, "B5", "B9")
    with pytest.raises(ValueError, match="lacks columns"):
        pw.pilot_outcomes(frame, "B5", "B3", outcome="collision")
    with pytest.raises(ValueError, match="twice"):
        pw.pilot_outcomes(pd.concat([frame, frame.iloc[:1]]), "B5", "B3")


def test_the_power_analysis_uses_the_reports_mcnemar_test():
    from jepa_shield.eval.stats import mcnemar_exact

    for n10 in range(0, 12):
        for n01 in range(0, 12):
            a = np.array([1] * n10 + [0] * n01 + [1, 0], bool)
            b = np.array([0] * n10 + [1] * n01 + [1, 0], bool)
            assert pw.mcnemar_p_values(np.array(n10), np.array(n01)) == pytest.approx(
                mcnemar_exact(a, b).p_value
            )
