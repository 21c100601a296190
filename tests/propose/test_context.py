"""The observation conventions proposers read: robot state, goal position, skill targets."""

from __future__ import annotations

import numpy as np
import pytest
from _propose_fixtures import embodiment, start_state

from jepa_shield.propose.context import goal_position, robot_state, skill_targets, tracks_ee
from jepa_shield.types import InputError, Observation


def test_goal_from_extras_wins_over_obs_goal() -> None:
    emb = embodiment("test_arm")
    obs = Observation(state=np.zeros(3), goal=np.array([1.0, 2.0, 3.0, 9.0]))
    assert np.array_equal(goal_position(obs, emb), [1.0, 2.0, 3.0])
    obs.extras["goal_pos"] = [0.1, 0.2, 0.3]
    assert np.array_equal(goal_position(obs, emb), [0.1, 0.2, 0.3])
    assert goal_position(Observation(state=np.zeros(3)), emb) is None


def test_base_goal_is_planar() -> None:
    emb = embodiment("test_diffdrive")
    assert not tracks_ee(emb) and tracks_ee(embodiment("test_mobile"))
    obs = Observation(state=np.zeros(3), goal=np.array([1.0, 2.0, 0.5]))
    assert np.array_equal(goal_position(obs, emb), [1.0, 2.0])
    with pytest.raises(InputError):
        goal_position(Observation(state=np.zeros(3), goal=np.array([1.0])), emb)


def test_robot_state_convention() -> None:
    emb = embodiment("test_arm")
    state = start_state(emb)
    assert robot_state(Observation(state=np.zeros(3), extras={"robot_state": state}), emb) is state
    with pytest.raises(InputError):
        robot_state(Observation(state=np.zeros(3), extras={"robot_state": "nope"}), emb)
    bad = type(state)(**{**state.__dict__, "q": np.zeros(5)})  # wrong joint count
    with pytest.raises(InputError):
        robot_state(Observation(state=np.zeros(3), extras={"robot_state": bad}), emb)


def test_skill_targets() -> None:
    assert skill_targets(Observation(state=np.zeros(3))).shape == (0, 3)
    obs = Observation(state=np.zeros(3), extras={"skill_targets": [[0, 0, 1], [1, 1, 1]]})
    assert skill_targets(obs).shape == (2, 3)
    with pytest.raises(InputError):
        skill_targets(Observation(state=np.zeros(3), extras={"skill_targets": [[np.nan] * 3]}))


def test_with_context_sets_the_conventions_and_keeps_other_extras() -> None:
    from jepa_shield.propose import with_context

    emb = embodiment("test_arm")
    state = start_state(emb)
    obs = Observation(state=np.zeros(3), extras={"task": "reach"})
    out = with_context(obs, state, goal_pos=np.array([0.1, 0.5, 0.2]), targets=np.zeros((1, 3)))
    assert out.extras["task"] == "reach" and robot_state(out, emb) is state
    assert np.array_equal(goal_position(out, emb), [0.1, 0.5, 0.2])
    assert skill_targets(out).shape == (1, 3) and "robot_state" not in obs.extras


def test_warm_start_goal_mode_targets_the_policys_endpoint() -> None:
    from _propose_fixtures import kinematic_forward

    from jepa_shield.propose import ObjectiveConfig
    from jepa_shield.propose.optimise import Problem

    emb = embodiment("test_arm")
    state = start_state(emb)

    def policy(obs, emb, horizon):
        chunk = np.zeros((horizon, 10))
        chunk[:, 3] = 0.2
        return chunk

    obs = Observation(state=np.zeros(3), goal=np.zeros(3), extras={"robot_state": state})
    prob = Problem.build(obs, emb, policy, 10, kinematic_forward, ObjectiveConfig(), "warm_start")
    assert np.allclose(prob.goal, np.asarray(state.ee_pos) + np.array([0.1, 0.0, 0.0]))
    plain = Problem.build(obs, emb, policy, 10, kinematic_forward, ObjectiveConfig())
    assert np.array_equal(plain.goal, np.zeros(3))
