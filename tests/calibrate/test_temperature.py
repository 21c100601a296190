"""Temperature scaling: recovers a known temperature, never changes the ranking, improves
NLL/ECE."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.special import expit

from jepa_shield.calibrate import metrics as m
from jepa_shield.calibrate.temperature import (
    TemperatureConfig,
    apply_temperature,
    fit_temperature,
    fit_temperatures,
    logit,
    scaled_nll,
)


def _overconfident(seed: int, n: int, t_true: float) -> tuple[np.ndarray, np.ndarray]:
    """Labels drawn from sigmoid(z); the head reports t_true * z (over-confident for t_true > 1)."""
    rng = np.random.default_rng(seed)
    z = rng.normal(-1.0, 2.0, n)
    y = (rng.random(n) < expit(z)).astype(np.int64)
    return t_true * z, y


@pytest.mark.parametrize("t_true", [0.5, 3.0])
def test_recovers_known_temperature(t_true):
    logits, y = _overconfident(0, 20_000, t_true)
    t = fit_temperature(logits, y)
    assert t == pytest.approx(t_true, rel=0.06)


def test_lowers_nll_and_ece_on_miscalibrated_head():
    logits, y = _overconfident(1, 5_000, 3.0)
    t = fit_temperature(logits, y)
    before, after = expit(logits), apply_temperature(logits, t)
    assert m.nll(y, after) < m.nll(y, before) - 0.05
    assert m.ece(y, after) < 0.5 * m.ece(y, before)
    assert m.brier(y, after) < m.brier(y, before)


def test_fit_is_the_nll_minimum():
    logits, y = _overconfident(2, 2_000, 2.0)
    t = fit_temperature(logits, y)
    for other in (0.9 * t, 1.1 * t):
        assert scaled_nll(logits, y, t) < scaled_nll(logits, y, other)


@settings(max_examples=30, deadline=None)
@given(
    arrays(np.float64, st.integers(2, 50), elements=st.floats(-30, 30)),
    st.floats(0.05, 20.0),
    st.integers(0, 2**32 - 1),
)
def test_ranking_unchanged(logits, t, seed):
    p = apply_temperature(logits, t)
    # Strict order of every pair preserved (ties stay ties) wherever the float result can
    # resolve it.
    dz = np.sign(logits[:, None] - logits[None, :])
    dp = np.sign(p[:, None] - p[None, :])
    resolvable = np.abs(p[:, None] - p[None, :]) > 0
    np.testing.assert_array_equal(dz[resolvable], dp[resolvable])
    assert np.all(dp[dz == 0] == 0)
    y = np.random.default_rng(seed).integers(0, 2, logits.size)
    y[0], y[1] = 0, 1
    p_raw = expit(logits)
    if (
        np.unique(p_raw).size == np.unique(logits).size
        and np.unique(p).size == np.unique(logits).size
    ):
        assert m.auroc(y, p) == pytest.approx(m.auroc(y, p_raw))


def test_auroc_identical_after_fitted_scaling():
    logits, y = _overconfident(3, 3_000, 4.0)
    t = fit_temperature(logits, y)
    assert m.auroc(y, apply_temperature(logits, t)) == m.auroc(y, expit(logits))


def test_logit_inverts_sigmoid_and_clips():
    p = np.array([0.0, 0.2, 0.5, 0.9, 1.0])
    z = logit(p)
    assert np.all(np.isfinite(z))
    np.testing.assert_allclose(expit(z[1:4]), p[1:4])


def test_bad_input():
    with pytest.raises(ValueError, match="both classes"):
        fit_temperature(np.array([1.0, 2.0]), np.array([1, 1]))
    with pytest.raises(ValueError, match="nan"):
        fit_temperature(np.array([1.0, np.nan]), np.array([0, 1]))
    with pytest.raises(ValueError, match="equal length"):
        fit_temperature(np.array([1.0]), np.array([0, 1]))
    with pytest.raises(ValueError, match="> 0"):
        apply_temperature(np.array([1.0]), 0.0)


def test_bound_is_respected_and_per_head_fit():
    logits, y = _overconfident(4, 2_000, 10.0)
    t = fit_temperature(logits, y, TemperatureConfig(t_min=0.5, t_max=2.0))
    assert t == pytest.approx(2.0, rel=1e-3)
    ts = fit_temperatures({"coll": logits, "fail": logits / 10.0}, {"coll": y, "fail": y})
    assert ts["coll"] == pytest.approx(10.0, rel=0.1)
    assert ts["fail"] == pytest.approx(1.0, rel=0.1)
    with pytest.raises(ValueError, match="different heads"):
        fit_temperatures({"coll": logits}, {"fail": y})


def test_ensemble_temperature_matches_single_member_fit_and_lowers_nll():
    import numpy as np

    from jepa_shield.calibrate.temperature import (
        ensemble_probability,
        fit_ensemble_temperature,
        fit_temperature,
    )

    rng = np.random.default_rng(3)
    z = rng.normal(0, 2, 4000)
    y = (rng.random(4000) < 1 / (1 + np.exp(-z / 2.5))).astype(float)  # true T = 2.5
    t1 = fit_temperature(z, y)
    te = fit_ensemble_temperature(z[:, None], y)
    assert abs(t1 - te) < 1e-3 and 2.0 < te < 3.1
    members = np.stack([z, z + rng.normal(0, 0.3, z.size)], axis=1)
    t = fit_ensemble_temperature(members, y)
    before = ensemble_probability(members, 1.0)
    after = ensemble_probability(members, t)
    nll = lambda p: -np.mean(y * np.log(p) + (1 - y) * np.log1p(-p))  # noqa: E731
    assert nll(after) <= nll(before)
