"""The shield rolls out from where the arm's controller is already taking the tool (ee_goal)."""

from __future__ import annotations

import dataclasses

import numpy as np

from jepa_shield.embodiment import forward, load_embodiment
from jepa_shield.shield import Scene, Shield
from jepa_shield.types import GRIPPER, ActionChunks, InputError, RobotState


def _setup() -> tuple[Shield, RobotState, ActionChunks]:
    emb = load_embodiment("sawyer")
    state = forward.rest_state(emb)
    hold = np.zeros((1, 10, len(emb.mask)))
    hold[0, :, GRIPPER] = -1.0
    return Shield(emb), state, ActionChunks(hold, emb.dt, emb.mask)


def _scene(centre: np.ndarray) -> Scene:
    return Scene.from_boxes(
        [(centre.tolist(), [0.02, 0.02, 0.02])], [-1.0, -1.0, -0.5], [1.5, 1.5, 1.5], 0.0
    )


def test_a_goal_inside_an_obstacle_rejects_holding_still() -> None:
    shield, state, hold = _setup()
    box = state.ee_pos + np.array([0.0, 0.12, 0.0])  # 12 cm ahead of the tool, clear of it now
    assert shield.check(state, hold, _scene(box), 2).admissible[0]
    pulled = dataclasses.replace(state, ee_goal=box.copy())  # the weld pulls the hand into it
    v = shield.check(pulled, hold, _scene(box), 2)
    assert not v.admissible[0] and any(r.startswith("c1") for r in v.reasons[0])


def test_the_catch_up_is_not_a_rate_violation_and_the_path_ends_at_the_goal() -> None:
    shield, state, hold = _setup()
    goal = state.ee_pos + np.array([0.0, 0.0, 0.09])  # 9 cm in one step: 1.8 m/s > ee_lin_vel
    pulled = dataclasses.replace(state, ee_goal=goal)
    far = Scene.from_boxes(
        [([0.8, 1.2, 1.2], [0.01, 0.01, 0.01])], [-1.0, -1.0, -0.5], [1.5, 1.5, 1.5], 0.0
    )
    v = shield.check(pulled, hold, far, 2)
    assert v.passed[0, 2], v.reasons  # c3: the candidate commands nothing
    traj = shield.trajectory(pulled, hold.actions, far)
    np.testing.assert_allclose(traj.ee_pos[0, 0], state.ee_pos)  # index 0: where the tool is
    np.testing.assert_allclose(traj.ee_pos[0, -1], goal, atol=2e-3)  # then where it is going


def test_a_malformed_goal_rejects_every_candidate() -> None:
    shield, state, hold = _setup()
    for bad in (np.array([np.nan, 0.0, 0.0]), np.zeros(2)):
        v = shield.check(
            dataclasses.replace(state, ee_goal=bad), hold, _scene(np.array([0.9, 1.2, 1.2])), 2
        )
        assert not v.admissible.any() and v.reasons[0] == ("bad_state",)
    try:
        dataclasses.replace(state, ee_goal=np.zeros(2)).validate(7)
    except InputError as e:
        assert "ee_goal" in str(e)
    else:
        raise AssertionError("a malformed ee_goal validated")
