"""Power analysis for the exact McNemar test on paired episodes (issue "Power analysis").

Two configurations (e.g. B5 and B3) run the same n episodes. Each pair is discordant in one
direction with probability p10 (A succeeds, B fails) and in the other with p01; pd = p10 + p01.
The exact McNemar test (as statsmodels ``mcnemar(table, exact=True)``) conditions on the number
of discordant pairs d and rejects at level alpha when

    2 * Binom(d, 1/2).cdf(min(n10, n01)) <= alpha,  i.e.  min(n10, n01) <= c_d,

with c_d the largest such count (-1 when none: with few discordant pairs the test cannot reject).

Exact power. D ~ Binom(n, pd) and, given D = d, N10 ~ Binom(d, q) with q = p10 / pd, so

    power(n) = sum_d Binom(n, pd).pmf(d) * [ P(N10 <= c_d) + P(N10 >= d - c_d) ].

The two tails are disjoint because c_d < d / 2 whenever alpha < 1. The pmf is summed over
d within 12 standard deviations of n pd; the mass left out is below 1e-30.

Normal approximation (Connor 1987), with delta = p10 - p01:

    n = ( z_{1-alpha/2} sqrt(pd) + z_{power} sqrt(pd - delta^2) )^2 / delta^2 .

Exact power is a saw-tooth in n (the discreteness of c_d), so "the n that reaches the target" is
defined as the smallest n whose exact power is >= the target; the search runs upward from half
the normal-approximation n (far below the target there; this is checked, and the search restarts
from n = 1 if not). A Monte Carlo simulation of multinomial (n10, n01) draws through the same
test confirms the exact figure.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from jepa_shield.config import config

log = logging.getLogger(__name__)


@config
class PowerConfig:
    """Monte Carlo size and search limits."""

    n_sims: int = 20_000
    n_max: int = 200_000
    seed: int = 0


@dataclass(frozen=True)
class PowerResult:
    """Paired episodes the exact McNemar test needs, with three independent views of it."""

    p10: float
    p01: float
    alpha: float
    target_power: float
    n_exact: int  # smallest n with exact power >= target
    power_exact: float  # exact power at n_exact
    n_normal: int  # Connor (1987) normal approximation, rounded up
    power_exact_at_normal: float  # exact power at n_normal
    power_mc: float  # Monte Carlo power at n_exact
    power_mc_se: float  # its binomial standard error
    n_sims: int


def _check_rates(p10: float, p01: float) -> float:
    if not (0.0 <= p10 <= 1.0 and 0.0 <= p01 <= 1.0 and p10 + p01 <= 1.0):
        raise ValueError(
            f"discordant rates must satisfy p10, p01 >= 0, p10 + p01 <= 1: {p10}, {p01}"
        )
    if p10 + p01 == 0.0:
        raise ValueError("no discordant pairs (p10 = p01 = 0): McNemar's test can never reject")
    return p10 + p01


def _check_level(name: str, value: float) -> None:
    if not 0.0 < value < 1.0:
        raise ValueError(f"{name} must lie in (0, 1), got {value}")


def discordant_rates(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(p10, p01) from a pilot's paired boolean outcomes a [n], b [n] (e.g. per-episode success)."""
    a_, b_ = np.asarray(a), np.asarray(b)
    if a_.ndim != 1 or a_.shape != b_.shape or a_.size == 0:
        raise ValueError(
            f"paired outcomes must be non-empty 1-D of equal length: {a_.shape}, {b_.shape}"
        )
    a_, b_ = a_.astype(bool), b_.astype(bool)
    return float(np.mean(a_ & ~b_)), float(np.mean(~a_ & b_))


def mcnemar_p_values(n10: np.ndarray, n01: np.ndarray) -> np.ndarray:
    """Exact two-sided McNemar p-values, vectorised; the formula of statsmodels' exact test."""
    lo = np.minimum(n10, n01)
    return np.minimum(2.0 * stats.binom.cdf(lo, n10 + n01, 0.5), 1.0)


def rejection_bounds(d: np.ndarray, alpha: float) -> np.ndarray:
    """c_d [len(d)]: the largest c with 2 Binom(d, 1/2).cdf(c) <= alpha (-1 when none)."""
    d = np.asarray(d, dtype=np.int64)
    guess = stats.binom.ppf(alpha / 2.0, d, 0.5).astype(np.int64)
    c = np.full(d.shape, -1, dtype=np.int64)
    # ppf is the smallest c with cdf >= alpha / 2; the bound is it or one below. Testing the
    # neighbours with the test's own comparison keeps decisions identical to mcnemar_p_values.
    for cand in (guess - 1, guess, guess + 1):
        ok = (cand >= 0) & (2.0 * stats.binom.cdf(cand, d, 0.5) <= alpha)
        c = np.where(ok, np.maximum(c, cand), c)
    return c


def mcnemar_power_exact(n: int, p10: float, p01: float, alpha: float = 0.05) -> float:
    """Exact power of the two-sided exact McNemar test with n pairs (module docstring)."""
    pd = _check_rates(p10, p01)
    _check_level("alpha", alpha)
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    sd = math.sqrt(n * pd * (1.0 - pd))
    d = np.arange(
        max(0, math.floor(n * pd - 12 * sd) - 1), min(n, math.ceil(n * pd + 12 * sd) + 1) + 1
    )
    c = rejection_bounds(d, alpha)  # [len(d)]
    q = p10 / pd
    reject_given_d = stats.binom.cdf(c, d, q) + stats.binom.sf(d - c - 1, d, q)
    reject_given_d = np.where(c >= 0, reject_given_d, 0.0)
    return float(np.sum(stats.binom.pmf(d, n, pd) * reject_given_d))


def mcnemar_power_mc(
    n: int, p10: float, p01: float, alpha: float, n_sims: int, rng: np.random.Generator
) -> tuple[float, float]:
    """(power, standard error) by simulating n_sims pilots of n pairs through the exact test."""
    pd = _check_rates(p10, p01)
    counts = rng.multinomial(n, [p10, p01, 1.0 - pd], size=n_sims)  # [n_sims, 3]
    reject = mcnemar_p_values(counts[:, 0], counts[:, 1]) <= alpha  # [n_sims]
    power = float(reject.mean())
    return power, math.sqrt(max(power * (1.0 - power), 1e-12) / n_sims)


def n_normal_approx(p10: float, p01: float, alpha: float = 0.05, power: float = 0.8) -> int:
    """Connor (1987) sample size, rounded up; ``ValueError`` when p10 = p01 (no effect)."""
    pd = _check_rates(p10, p01)
    _check_level("alpha", alpha)
    _check_level("power", power)
    delta = p10 - p01
    if delta == 0.0:
        raise ValueError("p10 = p01: no effect to detect, the required n is unbounded")
    z_a = stats.norm.ppf(1.0 - alpha / 2.0)
    z_b = stats.norm.ppf(power)
    n = (z_a * math.sqrt(pd) + z_b * math.sqrt(pd - delta**2)) ** 2 / delta**2
    return math.ceil(n - 1e-9)


def n_exact(
    p10: float, p01: float, alpha: float = 0.05, power: float = 0.8, n_max: int = 200_000
) -> int:
    """Smallest n whose exact McNemar power is >= ``power`` (module docstring for the search)."""
    start = max(1, n_normal_approx(p10, p01, alpha, power) // 2)
    if mcnemar_power_exact(start, p10, p01, alpha) >= power:
        log.warning("exact power already >= target at n=%d; searching from n=1", start)
        start = 1
    for n in range(start, n_max + 1):
        if mcnemar_power_exact(n, p10, p01, alpha) >= power:
            return n
    raise ValueError(f"power {power} is not reached with n <= n_max = {n_max} pairs")


def required_episodes(
    p10: float,
    p01: float,
    alpha: float = 0.05,
    power: float = 0.8,
    config: PowerConfig | None = None,
) -> PowerResult:
    """Paired episodes for the exact McNemar test: exact n, Connor n, Monte Carlo check at n."""
    cfg = config or PowerConfig()
    n_norm = n_normal_approx(p10, p01, alpha, power)
    n_ex = n_exact(p10, p01, alpha, power, cfg.n_max)
    mc, se = mcnemar_power_mc(n_ex, p10, p01, alpha, cfg.n_sims, np.random.default_rng(cfg.seed))
    return PowerResult(
        p10=p10,
        p01=p01,
        alpha=alpha,
        target_power=power,
        n_exact=n_ex,
        power_exact=mcnemar_power_exact(n_ex, p10, p01, alpha),
        n_normal=n_norm,
        power_exact_at_normal=mcnemar_power_exact(n_norm, p10, p01, alpha),
        power_mc=mc,
        power_mc_se=se,
        n_sims=cfg.n_sims,
    )


def pilot_outcomes(
    frame: pd.DataFrame,
    config_a: str,
    config_b: str,
    outcome: str = "success",
    keys: Sequence[str] = ("seed", "episode"),
    config_column: str = "config",
) -> tuple[np.ndarray, np.ndarray]:
    """Paired outcomes a [n], b [n] of two configurations from a per-episode table.

    ``frame`` has one row per (configuration, episode): a ``config_column``, the pairing ``keys``
    and a boolean ``outcome`` column. Rows are paired on ``keys``; an episode present for only
    one configuration, or listed twice, raises ``ValueError`` (the test needs complete pairs).
    """
    cols = [config_column, *keys, outcome]
    missing = [c for c in cols if c not in frame.columns]
    if missing:
        raise ValueError(f"pilot table lacks columns {missing}")
    sides = []
    for cfg in (config_a, config_b):
        part = frame.loc[frame[config_column] == cfg, [*keys, outcome]]
        if part.empty:
            raise ValueError(f"pilot table has no episodes of {cfg!r}")
        if part.duplicated(list(keys)).any():
            raise ValueError(f"pilot table lists an episode of {cfg!r} twice")
        sides.append(part.set_index(list(keys))[outcome])
    a, b = sides
    if set(a.index) != set(b.index):
        raise ValueError(f"{config_a!r} and {config_b!r} ran different episodes: not paired")
    b = b.loc[a.index]
    return a.to_numpy().astype(bool), b.to_numpy().astype(bool)


def required_episodes_from_pilot(
    a: np.ndarray,
    b: np.ndarray,
    alpha: float = 0.05,
    power: float = 0.8,
    config: PowerConfig | None = None,
) -> PowerResult:
    """``required_episodes`` with (p10, p01) estimated from a pilot's paired outcomes a, b [n]."""
    p10, p01 = discordant_rates(a, b)
    return required_episodes(p10, p01, alpha, power, config)
