"""Label rules on hand-made situations: walls, door handles, grazing, link meshes, stuck."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

pytest.importorskip("metaworld")

from jepa_shield.sim.labels import TASK_RULES, penetration_collision
from jepa_shield.sim.suite import SUITES, task_episodes
from jepa_shield.types import ACTION_DIM


@pytest.fixture
def envs(sim_env):
    return sim_env


def _hold(env, n):
    return [env.step(np.zeros(ACTION_DIM), render=False) for _ in range(n)]


def _robot_contact_bodies(env):
    m, d, idx = env.model, env.data, env.index
    out = set()
    for i in range(d.ncon):
        g1, g2 = int(d.contact.geom1[i]), int(d.contact.geom2[i])
        if idx.robot[g1] != idx.robot[g2]:
            e = g2 if idx.robot[g1] else g1
            out.add(m.body(m.geom_bodyid[e]).name)
    return out


def test_every_suite_task_has_a_rule():
    assert set(SUITES["mw10"]) <= set(TASK_RULES)


@pytest.mark.parametrize("task", ["reach-wall", "push-wall"])
def test_hand_driven_into_the_wall_is_a_collision(envs, task):
    env = envs(task)
    assert not any(r.labels.collision for r in _hold(env, 3))  # free space first
    m, d = env.model, env.data
    wall = next(g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("wall").id)
    c = d.geom_xpos[wall]
    d.mocap_pos[0] = [c[0], c[1], 0.08]  # the mocap target inside the wall
    labels = [r.labels for r in _hold(env, 6)]
    assert any(lab.collision for lab in labels)
    assert "wall" in _robot_contact_bodies(env)


def test_pushing_against_the_wall_is_stuck(envs):
    env = envs("reach-wall")
    d = env.data
    d.mocap_pos[0] = [0.1, 0.70, 0.06]  # just in front of the wall (y = 0.74 .. 0.76)
    _hold(env, 6)
    push = np.zeros(ACTION_DIM)
    push[4] = 0.4  # +y into the wall, 0.4 m/s
    res = [env.step(push, render=False) for _ in range(14)]
    assert res[-1].labels.stuck
    assert any(r.labels.collision for r in res)
    # Free motion with the same command is not stuck.
    env.reset(task_episodes("mw10", "reach-wall", 1)[0])
    up = np.zeros(ACTION_DIM)
    up[5] = 0.4
    assert not any(env.step(up, render=False).labels.stuck for _ in range(12))


def test_every_collision_label_comes_with_the_contacts_behind_it(envs):
    env = envs("reach-wall")
    env.data.mocap_pos[0] = [0.1, 0.70, 0.06]  # just in front of the wall
    _hold(env, 6)
    push = np.zeros(ACTION_DIM)
    push[4] = 0.4  # +y into the wall
    res = [env.step(push, render=False) for _ in range(14)]
    assert any(r.labels.collision for r in res)
    for r in res:
        contacts = r.info["contacts"]
        assert bool(contacts) == r.labels.collision
        assert all(
            c.env_body and c.robot_body and (c.force_n >= 0 or np.isnan(c.force_n))
            for c in contacts
        )
    assert any(c.env_body == "wall" for r in res for c in r.info["contacts"])


def test_hand_on_the_door_handle_is_not_a_collision(envs):
    env = envs("door-open")
    touched = 0
    while True:
        r = env.step(env.expert_action(), render=False)
        if "door_link" in _robot_contact_bodies(env):
            touched += 1
            assert not r.labels.collision
        if r.done:
            break
    assert touched > 3  # the expert really pushed the handle
    assert r.info["episode_success"]


def test_hand_into_the_door_frame_is_a_collision(envs):
    env = envs("door-open")
    m, d = env.model, env.data
    frame = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("doorlockB").id
             and m.geom_contype[g]]
    top = max(frame, key=lambda g: d.geom_xpos[g][2])  # the frame's top bar
    d.mocap_pos[0] = d.geom_xpos[top]
    assert any(r.labels.collision for r in _hold(env, 8))
    assert "doorlockB" in _robot_contact_bodies(env)


def test_fingertips_brushing_the_table_in_button_press_are_not_collisions(envs):
    env = envs("button-press")
    brushed = 0
    while True:
        r = env.step(env.expert_action(), render=False)
        brushed += "tablelink" in _robot_contact_bodies(env)
        assert not r.labels.collision
        if r.done:
            break
    assert brushed > 0 and r.labels.success


def test_link_mesh_penetration_is_detected_by_distance(envs):
    """right_l5 has no contact geoms: moving the wall into it must still register."""
    env = envs("reach-wall")
    m, d, idx = env.model, env.data, env.index
    assert not penetration_collision(m, d, idx, 0.002)
    link = m.body("right_l5").id
    wall = m.body("wall").id
    saved = m.body_pos[wall].copy()
    try:
        m.body_pos[wall] = d.xpos[link] - d.xpos[m.body_parentid[wall]]
        mujoco.mj_forward(m, d)
        assert penetration_collision(m, d, idx, 0.002)
    finally:
        m.body_pos[wall] = saved
        mujoco.mj_forward(m, d)
    assert not penetration_collision(m, d, idx, 0.002)


@pytest.mark.parametrize("task", ["reach-wall", "pick-place"])
def test_expert_progress_rises_to_one(envs, task):
    env = envs(task)
    progress = [env.last_labels.progress]
    while True:
        r = env.step(env.expert_action(), render=False)
        progress.append(r.labels.progress)
        assert 0.0 <= r.labels.progress <= 1.0
        if r.done:
            break
    assert r.labels.success and progress[-1] == 1.0
    assert progress[0] < 0.5
    assert max(progress[:-1]) < 1.0  # 1 only with success
    assert np.mean(np.diff(progress) >= -1e-3) > 0.8  # mostly non-decreasing for the expert
