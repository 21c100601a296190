"""The mixture: per-source budgets, order, tags, independent child generators."""

from __future__ import annotations

import numpy as np
import pytest
from _propose_fixtures import embodiment, kinematic_forward, observation, start_state
from hypothesis import given
from hypothesis import strategies as st

from jepa_shield.propose import (
    Mixture,
    PolicySampler,
    SamplerConfig,
    SkillConfig,
    SkillLibrary,
    ZeroPolicy,
    allocate,
    default_mixture,
)
from jepa_shield.types import InputError


@given(budgets=st.lists(st.integers(0, 10), min_size=1, max_size=5), k=st.integers(1, 64))
def test_allocate_sums_to_k_and_keeps_exact_budgets(budgets: list[int], k: int) -> None:
    if sum(budgets) == 0:
        with pytest.raises(InputError):
            allocate(budgets, k)
        return
    alloc = allocate(budgets, k)
    assert sum(alloc) == k and all(a >= 0 for a in alloc)
    assert allocate(budgets, sum(budgets)) == budgets
    exact = np.asarray(budgets) * k / sum(budgets)
    assert np.all(np.abs(np.asarray(alloc) - exact) < 1.0)  # proportional up to rounding


def _mixture(tau: float = 0.3, horizon: int = 8) -> Mixture:
    return Mixture({
        "sampler": (PolicySampler(ZeroPolicy(), SamplerConfig(tau=tau, horizon=horizon)), 8),
        "skills": (SkillLibrary(SkillConfig(horizon=horizon)), 4),
    })  # fmt: skip


def test_budgets_order_and_tags() -> None:
    emb = embodiment("test_arm")
    obs = observation(emb, start_state(emb), np.array([0.1, 0.6, 0.3]))
    mix = _mixture()
    assert mix.budget == 12
    cand = mix.propose(obs, emb, 12, np.random.default_rng(0))
    assert cand.source[:8] == ("sampler",) * 8
    assert all(s.startswith("skill:") for s in cand.source[8:])
    assert np.all(cand.actions[0] == 0.0)  # candidate 0: the sampler's nominal (hold still)
    big = mix.propose(obs, emb, 24, np.random.default_rng(0))  # F3: enlarged budget
    assert big.k == 24 and big.source.count("sampler") == 16


def test_one_source_does_not_shift_another() -> None:
    emb = embodiment("test_arm")
    obs = observation(emb, start_state(emb), np.array([0.1, 0.6, 0.3]))
    a = _mixture(tau=0.3).propose(obs, emb, 12, np.random.default_rng(5))
    b = _mixture(tau=0.0).propose(obs, emb, 12, np.random.default_rng(5))
    assert not np.array_equal(a.actions[:8], b.actions[:8])
    assert np.array_equal(a.actions[8:], b.actions[8:])


def test_rejects_mismatched_horizons_and_bad_budgets() -> None:
    emb = embodiment("test_arm")
    obs = observation(emb, start_state(emb))
    mix = Mixture({
        "a": (PolicySampler(ZeroPolicy(), SamplerConfig(horizon=8)), 2),
        "b": (PolicySampler(ZeroPolicy(), SamplerConfig(horizon=9)), 2),
    })  # fmt: skip
    with pytest.raises(InputError):
        mix.propose(obs, emb, 4, np.random.default_rng(0))
    with pytest.raises(InputError):
        Mixture({"a": (PolicySampler(ZeroPolicy()), -1)})
    with pytest.raises(InputError):
        Mixture({})


def test_default_mixture_is_the_papers_split() -> None:
    emb = embodiment("test_arm")
    obs = observation(emb, start_state(emb), np.array([0.1, 0.6, 0.3]))
    mix = default_mixture(ZeroPolicy(), horizon=10, forward=kinematic_forward)
    cand = mix.propose(obs, emb, 16, np.random.default_rng(0))
    cand.validate()
    tags = [s.split(":")[0] for s in cand.source]
    assert tags == ["sampler"] * 8 + ["mppi"] * 4 + ["skill"] * 4
    with pytest.raises(InputError):
        default_mixture(ZeroPolicy(), budgets={"vla": 3})


def test_a_stateful_policy_is_asked_once_per_observation() -> None:
    emb = embodiment("test_arm")
    calls: list[int] = []

    def act(obs):
        calls.append(1)  # a stateful policy: each call would advance it
        a = np.zeros(10)
        a[3] = 0.05 * len(calls)
        return a

    from jepa_shield.propose import StepPolicy

    mix = default_mixture(StepPolicy(act, mode="hold"), horizon=6, forward=kinematic_forward,
                          budgets={"sampler": 2, "mppi": 2, "cem": 2})  # fmt: skip
    obs = observation(emb, start_state(emb), np.array([0.1, 0.6, 0.3]))
    cand = mix.propose(obs, emb, 6, np.random.default_rng(0))
    assert len(calls) == 1 and np.all(cand.actions[0, :, 3] == 0.05)
    mix.propose(obs, emb, 12, np.random.default_rng(1))  # F3 replan on the same observation
    assert len(calls) == 1
    mix.propose(observation(emb, start_state(emb)), emb, 6, np.random.default_rng(0))
    assert len(calls) == 2
