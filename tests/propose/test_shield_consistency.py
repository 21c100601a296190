"""The prefilter is conservative with respect to the shield: whatever it drops for a joint or
speed reason, the shield's c2 / c3 reject too (so prefiltering never loses an admissible
candidate for those reasons). Run on the built-in embodiments with the real forward model."""

from __future__ import annotations

import numpy as np
import pytest

from jepa_shield.embodiment.spec import builtin_names, load_embodiment
from jepa_shield.propose import PolicySampler, SamplerConfig, ZeroPolicy, prefilter_report
from jepa_shield.types import CHECKS, Observation

forward = pytest.importorskip("jepa_shield.embodiment.forward")
shield_mod = pytest.importorskip("jepa_shield.shield")
scene_mod = pytest.importorskip("jepa_shield.shield.scene")

C2, C3 = CHECKS.index("c2_joint_limits"), CHECKS.index("c3_vel_acc")


@pytest.mark.parametrize("name", builtin_names())
def test_prefilter_drops_only_what_c2_c3_reject(name: str) -> None:
    emb = load_embodiment(name)
    state = forward.rest_state(emb)
    obs = Observation(state=np.zeros(3), extras={"robot_state": state})
    # a wide temperature, so that a good share of candidates break some limit
    cand = PolicySampler(ZeroPolicy(), SamplerConfig(tau=0.5, horizon=20)).propose(
        obs, emb, 48, np.random.default_rng(0)
    )
    rep = prefilter_report(cand, emb, state)
    scene = scene_mod.Scene.from_boxes([], (-50.0, -50.0, -5.0), (50.0, 50.0, 5.0), state.stamp)
    verdict = shield_mod.Shield(emb).check(state, cand, scene, 1, now=state.stamp)
    joint = rep.joint_position | rep.malformed
    assert np.all(~verdict.passed[joint, C2])
    speed = rep.joint_speed | rep.command_speed
    assert np.all(~verdict.passed[speed, C3])
