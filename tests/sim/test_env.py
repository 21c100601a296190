"""The Meta-World adapter: action mapping, observations, exact snapshots, camera model."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("metaworld")

from jepa_shield.sim.camera import backproject
from jepa_shield.sim.suite import task_episodes
from jepa_shield.types import ACTION_DIM, EE_LINEAR, GRIPPER


@pytest.fixture
def env(sim_env):
    return sim_env("push-wall")


def _ep(task: str = "push-wall", i: int = 0):
    return task_episodes("mw10", task, i + 1)[i]


def test_control_period_and_speed_read_from_env(env):
    assert env.dt == pytest.approx(0.05)
    assert env.ee_speed_mps == pytest.approx(0.8)
    assert env.max_steps == 125


def test_action_mapping_round_trip(env):
    rng = np.random.default_rng(0)
    a4 = rng.uniform(-1, 1, 4)
    a = env.from_metaworld(a4)
    assert a.shape == (ACTION_DIM,)
    np.testing.assert_allclose(env.to_metaworld(a), a4)
    np.testing.assert_allclose(a[EE_LINEAR], a4[:3] * 0.8)
    assert a[GRIPPER] == a4[3]
    assert np.all(np.delete(a, [3, 4, 5, 9]) == 0)
    with pytest.raises(ValueError):
        env.to_metaworld(np.full(ACTION_DIM, np.nan))


def test_free_space_hand_speed_matches_mapping(env):
    """Commanding 0.4 m/s upward moves the hand at that speed once the weld lag has passed."""
    env.reset(_ep())
    a = np.zeros(ACTION_DIM)
    a[5] = 0.4
    for _ in range(4):  # 0.2 s: past the mocap-following lag
        env.step(a)
    z0 = env.robot_state().ee_pos[2]
    for _ in range(4):
        env.step(a)
    speed = (env.robot_state().ee_pos[2] - z0) / (4 * env.dt)
    assert speed == pytest.approx(0.4, rel=0.05)


def test_observation_layout(env):
    obs = env.reset(_ep())
    obs.validate()
    assert obs.state.shape == (18,) and obs.goal is not None and obs.goal.shape == (3,)
    assert obs.rgb is not None and obs.rgb.shape == (2, 64, 64, 3) and obs.rgb.dtype == np.uint8
    assert obs.depth is not None and obs.depth.shape == (2, 64, 64)
    assert obs.camera is not None and obs.camera.width == 64
    st = env.robot_state()
    st.validate(7)
    np.testing.assert_array_equal(obs.extras["robot_state"].q, st.q)
    targets = obs.extras["skill_targets"]
    assert targets.shape[1] == 3
    np.testing.assert_array_equal(targets[0], obs.state[4:7])
    np.testing.assert_array_equal(targets[-1], obs.goal)
    np.testing.assert_allclose(st.ee_pos, obs.state[:3], atol=1e-9)  # body "hand"


def test_robot_state_matches_the_sawyer_forward_model(env):
    """q in RobotState reproduces the hand position through the embodiment's kinematics."""
    from jepa_shield.embodiment.forward import ee_position

    env.reset(_ep())
    for _ in range(5):
        env.step(env.expert_action())
    st = env.robot_state()
    emb = env.embodiment
    st.validate(emb.n_joints)
    p = ee_position(emb, st.q[None], st.base_pose[None], np.array([st.base_z]))[0]
    np.testing.assert_allclose(p, st.ee_pos, atol=0.005)


def test_reset_is_a_function_of_the_episode(env):
    a = env.reset(_ep(i=1)).state
    b = env.reset(_ep(i=2)).state
    c = env.reset(_ep(i=1)).state
    np.testing.assert_array_equal(a, c)
    assert not np.array_equal(a[4:7], b[4:7])  # object placed elsewhere


def _replay(env, actions):
    out = []
    for a in actions:
        r = env.step(a)
        out.append((r.obs.state.copy(), r.obs.rgb.copy(), r.obs.depth.copy(),
                    env.data.qpos.copy(), env.data.qvel.copy(), r.labels, r.done))
    return out


def test_snapshot_replay_is_bit_identical(env):
    env.reset(_ep())
    for _ in range(6):
        env.step(env.expert_action())
    snap = env.snapshot()
    rng = np.random.default_rng(1)
    actions = [env.expert_action() + rng.normal(0, 0.2, ACTION_DIM) for _ in range(12)]
    first = _replay(env, actions)
    env.restore(snap)
    second = _replay(env, actions)
    for x, y in zip(first, second, strict=True):
        for u, v in zip(x[:5], y[:5], strict=True):
            np.testing.assert_array_equal(u, v)
        assert x[5] == y[5] and x[6] == y[6]
    # A different branch really is different (the test could fail).
    env.restore(snap)
    other = _replay(env, [a * 0 for a in actions])
    assert not np.array_equal(other[-1][3], first[-1][3])


def test_execute_chunk_and_branches_restore_state(env):
    env.reset(_ep())
    snap = env.snapshot()
    q0 = env.data.qpos.copy()
    rng = np.random.default_rng(2)
    chunks = rng.normal(0, 0.5, (3, 5, ACTION_DIM))
    out = env.evaluate_branches(chunks)
    np.testing.assert_array_equal(env.data.qpos, q0)
    assert out.steps.tolist() == [5, 5, 5]
    # The branch outcome equals executing that chunk directly from the snapshot.
    env.restore(snap)
    res = env.execute_chunk(chunks[1])
    assert res[-1].labels.progress == out.progress[1]
    assert any(r.labels.collision for r in res) == out.collision[1]


def test_camera_backprojection_hits_the_table(env):
    """Depth pixels of the table top back-project onto z = 0 (the table surface)."""
    env.reset(_ep())
    depth = env.render("depth")
    seg = env.render("segmentation")
    table = np.isin(seg, np.flatnonzero(env.model.geom_bodyid == env.model.body("tablelink").id))
    assert table.sum() > 20
    pts = backproject(depth, env.camera_model(), table)
    inside = (np.abs(pts[:, 0]) < 0.6) & (pts[:, 1] > 0.3) & (pts[:, 1] < 0.9)
    assert inside.sum() > 10
    # Nearly all table-top pixels land on z = 0 (a few see the legs beneath the edge).
    assert np.mean(np.abs(pts[inside, 2]) < 1e-3) > 0.95


def test_camera_projects_the_hand_where_it_is_rendered(env):
    """The tool centre point projects onto pixels the renderer labels as the gripper."""
    env.reset(_ep())
    cam = env.camera_model()
    p = np.append(env.env.tcp_center, 1.0)
    pc = np.linalg.inv(cam.world_from_camera) @ p
    uv = cam.intrinsics @ (pc[:3] / pc[2])
    u, v = round(uv[0]), round(uv[1])
    seg = env.render("segmentation")
    win = seg[max(v - 2, 0): v + 3, max(u - 2, 0): u + 3]
    robot = env.index.robot
    assert np.any(robot[win[win >= 0]])


def test_the_adapter_raises_no_third_party_warning() -> None:
    """gymnasium's passive checker would warn at every reset and step (Meta-World's observations
    leave its declared box), and the scripted experts at most steps far from a sub-goal; the
    adapter builds its envs without the checker and silences only the experts' gain warning."""
    import warnings

    from jepa_shield.sim.metaworld_env import MetaWorldEnv, SimConfig

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = MetaWorldEnv("reach-wall", SimConfig(render=False, depth=False))
        try:
            env.reset(_ep("reach-wall"))
            for _ in range(3):
                env.step(np.zeros(ACTION_DIM))
            for _ in range(10):
                env.step(env.expert_action())
        finally:
            env.close()
    assert [str(w.message) for w in caught] == []
