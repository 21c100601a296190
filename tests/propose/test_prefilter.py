"""The prefilter removes exactly the violating candidates, never adds or edits."""

from __future__ import annotations

import numpy as np
from _propose_fixtures import embodiment, kinematic_forward, start_state
from hypothesis import given, settings
from hypothesis import strategies as st

from jepa_shield.propose import prefilter, prefilter_report
from jepa_shield.types import ACTION_DIM, ActionChunks

H = 10


def _cand(actions: np.ndarray, emb) -> ActionChunks:
    return ActionChunks(actions, emb.dt, emb.mask, set_id=7,
                        source=tuple(f"c{i}" for i in range(actions.shape[0])))  # fmt: skip


def _arm_candidates(emb) -> tuple[np.ndarray, np.ndarray]:
    """Hand-made candidates and which of them must be dropped."""
    a = np.zeros((8, H, ACTION_DIM))
    a[0, :, 3] = 0.1  # fine: 5 cm in x
    a[1, :, 3] = 0.9  # command above ee_lin_vel = 0.8
    a[2, :, 4] = 0.7  # 0.35 m in y: joint j1 leaves [-0.3, 0.3] (and the workspace)
    a[3, :, 5] = -0.6  # 0.3 m down: z = 0.025 below workspace z >= 0.05, joint j2 still ok
    a[4, 3, 6] = 0.1  # a dead channel (ee_wx) set
    a[5, 2, 3] = np.nan
    a[6, :, 4] = 0.5  # 0.25 m in y: inside the joint range and the workspace
    a[7, :, 9] = 1.0  # gripper only
    drop = np.array([False, True, True, True, True, True, False, False])
    return a, drop


def test_removes_exactly_the_violating_candidates() -> None:
    emb = embodiment("test_arm")
    state = start_state(emb)
    a, drop = _arm_candidates(emb)
    cand = _cand(a, emb)
    rep = prefilter_report(cand, emb, state, kinematic_forward)
    assert np.array_equal(rep.keep, ~drop)
    assert rep.command_speed[1] and rep.joint_position[2] and rep.workspace[3]
    assert not rep.joint_position[3] and rep.malformed[4] and rep.malformed[5]
    out = prefilter(cand, emb, state, kinematic_forward)
    assert out.k == 3 and out.source == ("c0", "c6", "c7") and out.set_id == 7
    assert np.array_equal(out.actions, a[[0, 6, 7]])  # bit-identical, in order
    out.validate()


def test_joint_speed_limit() -> None:
    emb = embodiment("test_arm").with_overrides(limits={"brake_decel_mps2": 2.0,
                                                        "reaction_time_s": 0.05})  # fmt: skip
    # no ee speed limit now: only the joints' 1.5 m/s can reject
    a = np.zeros((2, H, ACTION_DIM))
    a[0, 0, 3] = 1.4
    a[1, 0, 3] = 1.6
    rep = prefilter_report(_cand(a, emb), emb, start_state(emb), kinematic_forward)
    assert not rep.command_speed.any() and np.array_equal(rep.joint_speed, [False, True])


def test_moving_base_workspace_is_checked_in_the_base_frame() -> None:
    emb = embodiment("test_mobile")
    state = start_state(emb)  # tool point at x = 0.35 m in the base frame
    a = np.zeros((2, 40, ACTION_DIM))
    a[:, :, 0] = 0.6  # the base drives 1.2 m forward
    a[1, :, 3] = -0.5  # candidate 1: the arm moves the tool 1.0 m back relative to the base
    rep = prefilter_report(_cand(a, emb), emb, state, kinematic_forward)
    # In the world frame candidate 0 ends at x = 1.55 (outside a world box [-0.2, 0.9]) and
    # candidate 1 at x = 0.55 (inside); in the base frame it is the other way round.
    assert np.array_equal(rep.workspace, [False, True])


def test_all_dropped_gives_an_empty_set() -> None:
    emb = embodiment("test_arm")
    a = np.zeros((3, H, ACTION_DIM))
    a[..., 3] = 2.0
    out = prefilter(_cand(a, emb), emb, start_state(emb), kinematic_forward)
    assert out.k == 0 and out.actions.shape == (0, H, ACTION_DIM) and out.source == ()
    again = prefilter(out, emb, start_state(emb), kinematic_forward)  # empty in, empty out
    assert again.k == 0


def _violates(a: np.ndarray, emb, state) -> bool:
    """Independent per-candidate reference: the same rules written out longhand."""
    if not np.all(np.isfinite(a)) or np.any(a[:, ~emb.mask] != 0):
        return True
    if np.any(np.linalg.norm(a[:, 3:6], axis=1) > emb.limits.ee_lin_vel + 1e-9):
        return True
    traj = kinematic_forward(emb, state, a[None], emb.dt)
    for j, joint in enumerate(emb.kinematics.joints):
        q = traj.q[0, :, j]
        if q.min() < joint.lower - 1e-9 or q.max() > joint.upper + 1e-9:
            return True
        if np.abs(traj.qd[0, :, j]).max() > joint.vel_limit + 1e-9:
            return True
    lo, hi = emb.kinematics.workspace_lower, emb.kinematics.workspace_upper
    for p in traj.ee_pos[0]:  # fixed base at the origin: base frame == world frame
        if any(p[i] < lo[i] - 1e-9 or p[i] > hi[i] + 1e-9 for i in range(3)):
            return True
    return False


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 12), scale=st.floats(0.1, 1.5))
def test_matches_the_reference_and_only_removes(seed: int, k: int, scale: float) -> None:
    emb = embodiment("test_arm")
    state = start_state(emb)
    rng = np.random.default_rng(seed)
    a = np.zeros((k, H, ACTION_DIM))
    a[..., 3:6] = rng.normal(0.0, scale, size=(k, 1, 3)) + rng.normal(0.0, 0.1, size=(k, H, 3))
    a[..., 9] = rng.uniform(-1, 1, size=(k, H))
    bad = rng.random(k) < 0.1
    a[bad, 0, 0] = 0.3  # some malformed ones
    cand = _cand(a, emb)
    out = prefilter(cand, emb, state, kinematic_forward)
    expected = [i for i in range(k) if not _violates(a[i], emb, state)]
    assert out.source == tuple(f"c{i}" for i in expected)
    assert np.array_equal(out.actions, a[expected])


def test_from_outside_the_workspace_only_moving_further_out_is_dropped() -> None:
    emb = embodiment("test_arm")
    inside = start_state(emb)
    below = type(inside)(**{**inside.__dict__, "ee_pos": np.array([0.0, 0.55, 0.03])})  # z < 0.05
    a = np.zeros((4, H, ACTION_DIM))
    a[1, :, 5] = 0.1  # back up toward the box
    a[2, :, 5] = -0.01  # 5 mm further down
    a[3, :, 3] = 0.1  # sideways at the same (outside) height
    rep = prefilter_report(_cand(a, emb), emb, below, kinematic_forward)
    assert np.array_equal(rep.workspace, [False, False, True, False])
