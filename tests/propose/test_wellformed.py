"""Every proposer emits well-formed candidates for every embodiment it applies to."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from _propose_fixtures import SPECS, embodiment, kinematic_forward, observation, start_state
from hypothesis import given, settings
from hypothesis import strategies as st

from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.propose import (
    CEM,
    MPPI,
    CEMConfig,
    Mixture,
    MPPIConfig,
    PolicySampler,
    SamplerConfig,
    SkillConfig,
    SkillLibrary,
    StepPolicy,
)
from jepa_shield.propose.context import tracks_ee
from jepa_shield.propose.prefilter import command_speed_violations
from jepa_shield.types import ACTION_DIM, BASE_TWIST, EE_LINEAR, GRIPPER, Observation, Proposer

H = 12


def goal_seeking(emb: Embodiment) -> StepPolicy:
    """A per-step P-controller toward `obs.goal` (a stand-in for the scripted expert)."""

    def act(obs: Observation) -> np.ndarray:
        state = obs.extras["robot_state"]
        a = np.zeros(ACTION_DIM)
        if tracks_ee(emb):
            a[EE_LINEAR] = np.clip(4.0 * (obs.goal - state.ee_pos), -0.3, 0.3)
            a[GRIPPER] = -1.0
        else:
            a[0] = 0.3
            a[2] = 0.2
        return a

    return StepPolicy(act)


def goal_for(emb: Embodiment) -> np.ndarray:
    state = start_state(emb)
    if tracks_ee(emb):
        return np.asarray(state.ee_pos) + np.array([0.1, 0.05, -0.05])
    return np.array([1.0, 0.5])


MAKERS: dict[str, Callable[[Embodiment], Proposer]] = {
    "sampler": lambda e: PolicySampler(goal_seeking(e), SamplerConfig(horizon=H)),
    "mppi": lambda e: MPPI(goal_seeking(e), MPPIConfig(horizon=H, samples=16, iterations=2),
                           kinematic_forward),
    "cem": lambda e: CEM(goal_seeking(e), CEMConfig(horizon=H, samples=16, iterations=2, elites=4),
                         kinematic_forward),
    "skill": lambda e: SkillLibrary(SkillConfig(horizon=H)),
    "mixture": lambda e: Mixture({
        "sampler": (PolicySampler(goal_seeking(e), SamplerConfig(horizon=H)), 4),
        "mppi": (MPPI(goal_seeking(e), MPPIConfig(horizon=H, samples=16, iterations=1),
                      kinematic_forward), 2),
        "skills": (SkillLibrary(SkillConfig(horizon=H)), 3),
    }),
}  # fmt: skip


@pytest.mark.parametrize("kind", sorted(MAKERS))
def test_well_formed_and_deterministic(kind: str, emb: Embodiment) -> None:
    proposer = MAKERS[kind](emb)
    assert isinstance(proposer, Proposer)
    obs = observation(emb, start_state(emb), goal_for(emb))
    k = 9
    cand = proposer.propose(obs, emb, k, np.random.default_rng(3))
    cand.validate()
    assert cand.actions.shape == (k, H, ACTION_DIM)
    assert cand.actions.dtype == np.float64
    assert np.all(np.isfinite(cand.actions))
    assert np.array_equal(cand.mask, emb.mask) and cand.dt == emb.dt
    assert np.all(cand.actions[..., ~emb.mask] == 0.0)  # dead channels exactly 0
    assert len(cand.source) == k and all(s for s in cand.source)
    assert not np.any(command_speed_violations(cand.actions, emb))  # inside U(e_rob)
    assert np.all(np.abs(cand.actions[..., GRIPPER]) <= 1.0)
    again = proposer.propose(obs, emb, k, np.random.default_rng(3))
    assert np.array_equal(cand.actions, again.actions) and cand.source == again.source
    other = proposer.propose(obs, emb, k, np.random.default_rng(4))
    assert not np.array_equal(cand.actions, other.actions)
    assert np.ptp(cand.actions, axis=0).max() > 0  # candidates differ from each other


def test_source_tags_name_the_proposer(emb: Embodiment) -> None:
    obs = observation(emb, start_state(emb), goal_for(emb))
    cand = MAKERS["mixture"](emb).propose(obs, emb, 9, np.random.default_rng(0))
    assert cand.source[:4] == ("sampler",) * 4
    assert cand.source[4:6] == ("mppi",) * 2
    assert all(s.startswith("skill:") for s in cand.source[6:])


def test_motion_channels_are_used(emb: Embodiment) -> None:
    """Proposals actually move the live motion channels (no all-zero sets)."""
    obs = observation(emb, start_state(emb), goal_for(emb))
    for kind in ("sampler", "skill"):
        cand = MAKERS[kind](emb).propose(obs, emb, 8, np.random.default_rng(1))
        motion = cand.actions[..., EE_LINEAR] if tracks_ee(emb) else cand.actions[..., BASE_TWIST]
        assert np.abs(motion).max() > 0.01, kind


@settings(max_examples=25, deadline=None)
@given(
    name=st.sampled_from(sorted(SPECS)),
    kind=st.sampled_from(["sampler", "skill", "mixture"]),
    k=st.integers(1, 20),
    seed=st.integers(0, 2**32 - 1),
)
def test_any_k_and_seed(name: str, kind: str, k: int, seed: int) -> None:
    emb = embodiment(name)
    obs = observation(emb, start_state(emb), goal_for(emb))
    cand = MAKERS[kind](emb).propose(obs, emb, k, np.random.default_rng(seed))
    cand.validate()
    assert cand.actions.shape == (k, H, ACTION_DIM) and len(cand.source) == k
    assert np.all(np.isfinite(cand.actions)) and np.all(cand.actions[..., ~emb.mask] == 0.0)
    assert not np.any(command_speed_violations(cand.actions, emb))
