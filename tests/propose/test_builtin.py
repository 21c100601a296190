"""Proposers on the built-in embodiments, with the real forward model (embodiment/forward.py).

Here the robot state comes from the rest-state fallback (no `robot_state` in the observation),
so the convention's fallback path is exercised too.
"""

from __future__ import annotations

import numpy as np
import pytest

from jepa_shield.embodiment.spec import Embodiment, builtin_names, load_embodiment
from jepa_shield.propose import (
    CEM,
    MPPI,
    CEMConfig,
    MPPIConfig,
    ObjectiveConfig,
    PolicySampler,
    SamplerConfig,
    SkillConfig,
    SkillLibrary,
    ZeroPolicy,
    default_mixture,
    prefilter,
)
from jepa_shield.propose.context import default_forward, tracks_ee
from jepa_shield.propose.optimise import Problem
from jepa_shield.propose.prefilter import command_speed_violations
from jepa_shield.types import ACTION_DIM, ActionChunks, Observation

forward_mod = pytest.importorskip("jepa_shield.embodiment.forward")

H = 10


def _obs(emb: Embodiment) -> Observation:
    rest = forward_mod.rest_state(emb)
    if tracks_ee(emb):
        goal = np.asarray(rest.ee_pos) + np.array([0.08, -0.06, -0.04])
    else:
        goal = np.asarray(rest.base_pose[:2]) + np.array([1.0, 0.5])
    return Observation(state=np.zeros(3), goal=goal)


def _proposers():
    return {
        "sampler": PolicySampler(ZeroPolicy(), SamplerConfig(horizon=H, tau=0.2)),
        "mppi": MPPI(ZeroPolicy(), MPPIConfig(horizon=H, samples=24, iterations=2)),
        "cem": CEM(ZeroPolicy(), CEMConfig(horizon=H, samples=24, iterations=2, elites=4)),
        "skill": SkillLibrary(SkillConfig(horizon=H)),
        "mixture": default_mixture(ZeroPolicy(), horizon=H),
    }


@pytest.mark.parametrize("kind", ["sampler", "mppi", "cem", "skill", "mixture"])
@pytest.mark.parametrize("name", builtin_names())
def test_every_proposer_on_every_builtin(name: str, kind: str) -> None:
    emb = load_embodiment(name)
    obs = _obs(emb)
    proposer = _proposers()[kind]
    cand = proposer.propose(obs, emb, 8, np.random.default_rng(0))
    cand.validate()
    assert cand.actions.shape == (8, H, ACTION_DIM)
    assert np.all(np.isfinite(cand.actions))
    assert np.all(cand.actions[..., ~emb.mask] == 0.0)
    assert np.array_equal(cand.mask, emb.mask) and cand.dt == emb.dt
    assert len(cand.source) == 8 and all(cand.source)
    assert not command_speed_violations(cand.actions, emb).any()
    again = proposer.propose(obs, emb, 8, np.random.default_rng(0))
    assert np.array_equal(cand.actions, again.actions)


@pytest.mark.parametrize("name", builtin_names())
def test_prefilter_on_every_builtin(name: str) -> None:
    emb = load_embodiment(name)
    state = forward_mod.rest_state(emb)
    cand = _proposers()["mixture"].propose(_obs(emb), emb, 16, np.random.default_rng(1))
    kept = prefilter(cand, emb, state)  # only removes: every survivor is an original
    assert kept.k <= cand.k
    assert all(any(np.array_equal(a, b) for b in cand.actions) for a in kept.actions)


@pytest.mark.skipif("sawyer" not in builtin_names(), reason="sawyer.yaml not in the library")
@pytest.mark.parametrize("which", ["mppi", "cem"])
def test_optimisers_improve_a_sawyer_reach(which: str) -> None:
    emb = load_embodiment("sawyer")
    obs = _obs(emb)
    opt = {
        "mppi": MPPI(ZeroPolicy(), MPPIConfig(horizon=20, samples=48, iterations=3)),
        "cem": CEM(ZeroPolicy(), CEMConfig(horizon=20, samples=48, iterations=3)),
    }[which]
    cand = opt.propose(obs, emb, 4, np.random.default_rng(0))
    prob = Problem.build(obs, emb, ZeroPolicy(), 20, default_forward(), ObjectiveConfig())
    warm = prob.cost(prob.warm[None])[0]
    costs = prob.cost(cand.actions)
    assert costs[0] < 0.8 * warm and np.all(np.diff(costs) >= -1e-9)


@pytest.mark.skipif("sawyer" not in builtin_names(), reason="sawyer.yaml not in the library")
def test_prefilter_on_sawyer_drops_a_dive_below_the_workspace() -> None:
    sawyer = load_embodiment("sawyer")
    # Without the controller's clamp (Meta-World's mocap box) a dive leaves the workspace...
    emb = sawyer.with_overrides(
        kinematics={**sawyer.kinematics.model_dump(), "clip_to_workspace": False}
    )
    state = forward_mod.rest_state(emb)
    a = np.zeros((3, 20, ACTION_DIM))
    a[0, :, 3] = 0.05  # 5 cm sideways: fine
    a[1, :, 5] = -0.3  # 30 cm down from z = 0.195: below workspace z >= 0.05
    a[2, :, 3] = 2.0  # above ee_lin_vel
    cand = ActionChunks(a, emb.dt, emb.mask, source=("ok", "dive", "fast"))
    assert prefilter(cand, emb, state).source == ("ok",)
    # ...with it, the tool stops on the box floor and only the speed violation is dropped.
    assert prefilter(cand, sawyer, forward_mod.rest_state(sawyer)).source == ("ok", "dive")
