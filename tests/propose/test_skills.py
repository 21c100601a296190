"""Skill primitives arrive where their parameters say, with the gripper schedule they promise."""

from __future__ import annotations

import numpy as np
import pytest
from _propose_fixtures import embodiment, kinematic_forward, observation, start_state

from jepa_shield.propose import SkillConfig, SkillLibrary, applicable_primitives
from jepa_shield.propose.paths import arc_profile, follow_polyline
from jepa_shield.types import GRIPPER, InputError, RobotState

EXACT = SkillConfig(horizon=60, anchor_jitter_m=0.0, base_goal_jitter_m=0.0)


def _run(name: str, primitive: str, goal, k: int = 8, targets=None, state=None, cfg=EXACT):
    emb = embodiment(name)
    state = state or start_state(emb)
    obs = observation(emb, state, None if goal is None else np.asarray(goal, dtype=float))
    if targets is not None:
        obs.extras["skill_targets"] = np.asarray(targets, dtype=float)
    lib = SkillLibrary(cfg, primitives=(primitive,))
    cand = lib.propose(obs, emb, k, np.random.default_rng(0))
    assert cand.source == (f"skill:{primitive}",) * k
    return emb, state, cand, kinematic_forward(emb, state, cand.actions, emb.dt)


def test_reach_arrives_at_or_above_the_goal() -> None:
    goal = np.array([0.1, 0.6, 0.2])
    emb, _state, cand, traj = _run("test_arm", "reach", goal)
    end = traj.ee_pos[:, -1]
    assert np.allclose(end[:, :2], goal[:2], atol=1e-9)
    assert np.all((end[:, 2] >= goal[2] - 1e-9) & (end[:, 2] <= goal[2] + 0.08 + 1e-9))
    speed = np.linalg.norm(cand.actions[..., 3:6], axis=-1)
    assert speed.max() <= emb.limits.ee_lin_vel + 1e-9
    accel = np.abs(np.diff(speed, axis=1, prepend=0.0)) / emb.dt
    assert accel.max() <= emb.limits.ee_lin_acc + 1e-6


def test_grasp_opens_descends_then_closes() -> None:
    goal = np.array([-0.1, 0.5, 0.1])
    _, _, cand, traj = _run("test_arm", "grasp", goal)
    assert np.allclose(traj.ee_pos[:, -1], goal, atol=1e-9)
    g = cand.actions[..., GRIPPER]
    assert np.all(g[:, 0] == -1.0) and np.all(g[:, -1] == 1.0)
    assert np.all(np.diff(g, axis=1) >= 0)  # closes once, never reopens
    # closing happens only once the tool point is at the target
    first_close = np.argmax(g == 1.0, axis=1)
    at = traj.ee_pos[np.arange(8), first_close]
    assert np.allclose(at, goal, atol=1e-9)


def test_press_goes_through_the_target_closed() -> None:
    goal = np.array([0.0, 0.7, 0.2])
    _, _, cand, traj = _run("test_arm", "press", goal)
    end = traj.ee_pos[:, -1] - goal
    down = end[:, 2] < -1e-6
    forward = end[:, 0] > 1e-6  # the fixed base faces +x
    assert np.all(down ^ forward)
    depth = np.linalg.norm(end, axis=1)
    assert np.all((depth >= 0.01 - 1e-9) & (depth <= 0.05 + 1e-9))
    assert np.all(cand.actions[..., GRIPPER] == 1.0)


def test_pull_and_push_strokes_are_horizontal() -> None:
    goal = np.array([0.0, 0.55, 0.2])
    for prim in ("pull", "push"):
        _, _, cand, traj = _run("test_arm", prim, goal, targets=[[0.1, 0.5, 0.2]])
        dz = traj.ee_pos[:, -1, 2] - np.array([0.2])
        assert np.allclose(dz, 0.0, atol=1e-9), prim
        assert np.all(cand.actions[:, -1, GRIPPER] == 1.0), prim


def test_push_heads_from_the_object_toward_the_goal() -> None:
    obj, goal = np.array([0.1, 0.5, 0.2]), np.array([0.3, 0.5, 0.2])
    cfg = SkillConfig(horizon=60, anchor_jitter_m=0.0)
    emb = embodiment("test_arm")
    obs = observation(emb, start_state(emb), goal)
    obs.extras["skill_targets"] = obj[None]
    lib = SkillLibrary(cfg, primitives=("push",))
    cand = lib.propose(obs, emb, 16, np.random.default_rng(1))
    end = kinematic_forward(emb, start_state(emb), cand.actions, emb.dt).ee_pos[:, -1]
    from_obj = np.isclose(end[:, 1], 0.5) & (end[:, 0] > obj[0])
    assert from_obj.sum() >= 4  # the anchors drawn at the object push along +x


def test_retreat_lifts_and_releases() -> None:
    _emb, state, cand, traj = _run("test_arm", "retreat", None)
    assert np.all(traj.ee_pos[:, -1, 2] > state.ee_pos[2] + 0.04)
    assert np.all(cand.actions[..., GRIPPER] == -1.0)


def test_reach_without_goal_explores_near_the_tool_point() -> None:
    _emb, state, _cand, traj = _run("test_arm", "reach", None)
    d = np.linalg.norm(traj.ee_pos[:, -1] - state.ee_pos, axis=1)
    assert np.all(d <= 0.15 + 0.08 + 1e-9) and np.ptp(d) > 0


def test_targets_are_clamped_into_the_workspace() -> None:
    far = np.array([2.0, 2.0, -1.0])  # outside the box
    emb, _, _, traj = _run("test_arm", "reach", far)
    lo, hi = np.array(emb.kinematics.workspace_lower), np.array(emb.kinematics.workspace_upper)
    assert np.all((traj.ee_pos >= lo - 1e-9) & (traj.ee_pos <= hi + 1e-9))


@pytest.mark.parametrize("name", ["test_diffdrive", "test_legged"])
def test_go_to_reaches_a_base_goal(name: str) -> None:
    goal = np.array([0.8, 0.6])
    cfg = SkillConfig(horizon=int(6.0 / embodiment(name).dt), base_goal_jitter_m=0.0)
    _, _, _, traj = _run(name, "go_to", goal, cfg=cfg)
    assert np.all(np.linalg.norm(traj.base_pose[:, -1, :2] - goal, axis=1) < 0.05)


def test_turn_and_back_off() -> None:
    _, _, cand, traj = _run("test_diffdrive", "turn", None)
    yaw = traj.base_pose[:, -1, 2]
    assert np.all(np.abs(yaw) <= 1.57 + 1e-9) and np.all(cand.actions[:, -1, 2] == 0.0)
    _, _, cand, traj = _run("test_diffdrive", "back_off", None)
    x = traj.base_pose[:, -1, 0]
    assert np.all((x <= -0.1 + 1e-9) & (x >= -0.5 - 1e-9))


def test_stop_brakes_to_rest_within_the_certified_deceleration() -> None:
    emb = embodiment("test_diffdrive")
    moving = RobotState(0.0, np.zeros(0), np.zeros(0), np.zeros(3), np.array([0.8, 0.0, 0.5]),
                        np.zeros(3), np.zeros(3))  # fmt: skip
    _, _, cand, _ = _run("test_diffdrive", "stop", None, state=moving)
    vx, wz = cand.actions[..., 0], cand.actions[..., 2]
    assert np.all(vx[:, -1] == 0) and np.all(wz[:, -1] == 0)
    dv = -np.diff(np.concatenate([np.full((8, 1), 0.8), vx], axis=1), axis=1) / emb.dt
    assert np.all(dv >= -1e-9) and dv.max() <= emb.limits.brake_decel_mps2 + 1e-9


def test_applicable_primitives() -> None:
    arm = set(applicable_primitives(embodiment("test_arm")))
    assert arm == {"reach", "grasp", "press", "pull", "push", "retreat"}
    assert "rotate" in applicable_primitives(embodiment("test_arm_rot"))
    assert set(applicable_primitives(embodiment("test_diffdrive"))) == {
        "go_to", "turn", "back_off", "stop"}  # fmt: skip
    assert set(applicable_primitives(embodiment("test_mobile"))) == arm | {
        "go_to", "turn", "back_off", "stop"}  # fmt: skip
    emb = embodiment("test_diffdrive")
    with pytest.raises(InputError):
        SkillLibrary(primitives=("grasp",)).propose(
            observation(emb, start_state(emb)), emb, 2, np.random.default_rng(0)
        )


def test_rotate_turns_the_tool() -> None:
    _, _, cand, _ = _run("test_arm_rot", "rotate", None)
    angle = cand.actions[..., 8].sum(axis=1) * 0.05
    assert np.all(np.abs(angle) <= 1.0 + 1e-9) and np.all(np.abs(angle) > 0)


def test_paths_integrate_to_their_waypoints() -> None:
    s = arc_profile(np.array([0.3, 0.0]), np.array([0.5, 0.5]), acc=2.0, dt=0.05, horizon=40)
    assert s[0, -1] == pytest.approx(0.3) and np.all(np.diff(s, axis=1) >= 0) and s[1, -1] == 0
    rng = np.random.default_rng(0)
    length, vmax = rng.uniform(0.01, 0.5, 500), rng.uniform(0.1, 0.8, 500)
    v = np.diff(arc_profile(length, vmax, 6.4, 0.05, 80), axis=1) / 0.05
    dv = np.diff(np.pad(v, ((0, 0), (1, 1))), axis=1) / 0.05
    assert np.abs(dv).max() <= 1.125 * 6.4 + 1e-9 and v.max() <= vmax.max() + 1e-9
    start = np.zeros((1, 3))
    way = np.array([[[0.1, 0, 0], [0.1, 0.2, 0], [0.1, 0.2, 0.1]]])
    vel, seg, done = follow_polyline(start, way, np.array([0.4]), 0.0, 0.05, 30)
    path = np.cumsum(vel * 0.05, axis=1)
    assert np.allclose(path[0, -1], way[0, -1]) and done[0, -1] and not done[0, 0]
    assert seg[0, 0] == 0 and set(seg[0]) == {0, 1, 2}
