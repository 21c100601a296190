"""libero-10 smoke test (sim/libero_env.py): runs in .venv-libero (`make test-libero`).

Every libero_10 task builds and resets from its first shipped initial state; on one task, 20
control steps (the tool driven down into the scene, so contacts must appear), exact snapshot /
branch bit-identity, and one rendered frame with content. Building the ten tasks dominates the
run time (docs/libero.md).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

VENV = Path(__file__).resolve().parents[2] / ".venv-libero"
if importlib.util.find_spec("libero") is None:
    pytest.skip(
        f"LIBERO is not installed in {sys.executable}; "
        + ("run `make test-libero` (runs this file in .venv-libero)" if VENV.is_dir()
           else "`make test-libero` creates .venv-libero and runs this file there"),
        allow_module_level=True,
    )

from jepa_shield.sim.env import evaluate_branches  # noqa: E402
from jepa_shield.sim.registry import simulator_for  # noqa: E402
from jepa_shield.sim.suite import SUITES, task_episodes  # noqa: E402
from jepa_shield.types import ACTION_DIM, EE_LINEAR, GRIPPER  # noqa: E402

SUITE = "libero-10"
TASKS = SUITES[SUITE]


def _make(task: str, **sim: object):
    return simulator_for(SUITE).make_env(task, dict(sim))


@pytest.mark.parametrize("task", TASKS)
def test_task_builds_and_resets_from_its_initial_state(task: str) -> None:
    env = _make(task, render=False)
    try:
        assert env.init_states.shape[0] == 50
        obs = env.reset(task_episodes(SUITE, task, 1)[0])
        # The shipped state is the one set: qpos after reset is the state's qpos block.
        nq = env.model.nq
        assert np.array_equal(env.data.qpos, env.init_states[0][1 : 1 + nq])
        assert obs.state.shape == (18,) and np.all(np.isfinite(obs.state))
        assert env.instruction
        assert not env.last_labels.success  # no task starts solved
    finally:
        env.close()


@pytest.fixture(scope="module")
def env():
    e = _make(TASKS[0], image_size=64)
    e.reset(task_episodes(SUITE, TASKS[0], 1)[0])
    yield e
    e.close()


def _down(n: int) -> np.ndarray:
    a = np.zeros((n, ACTION_DIM))  # [n, A]
    a[:, EE_LINEAR] = (0.0, 0.0, -0.25)  # full speed down (0.25 m/s): the hand meets the table
    a[:, GRIPPER] = 1.0
    return a


def test_steps_then_robot_scene_contacts(env) -> None:
    robot, z0 = env._robot_body, env.observation().state[2]
    results = env.execute_chunk(_down(20), render=False)
    assert len(results) == 20 and not any(r.done for r in results)
    # 20 steps at 0.25 m/s: 0.25 m down (0.2-0.3 m allows for the OSC's lag and overshoot)
    assert 0.2 < z0 - results[-1].obs.state[2] < 0.3
    # The tool starts 0.7 m above the floor: keep going down until the scene stops it.
    results += env.execute_chunk(_down(40), render=False)
    contacts = [c for r in results for c in r.info["contacts"]]
    assert contacts, "the hand was driven 1 m down and touched nothing"
    for c in contacts:  # each pair is one robot body (root robot0_base) and one scene body
        assert robot[env.model.body(c.robot_body).id] and not robot[env.model.body(c.env_body).id]
    assert any(r.labels.collision for r in results)  # pressing on the table at full command
    assert np.all(np.isfinite(env.data.qpos))


def test_branches_are_bit_identical(env) -> None:
    env.reset(task_episodes(SUITE, TASKS[0], 2)[1])
    env.execute_chunk(_down(3), render=False)  # mid-motion: velocities and gripper state nonzero
    chunks = np.zeros((3, 6, ACTION_DIM))  # [K, H, A]
    chunks[:, :, 3] = np.array([0.2, -0.2, 0.0])[:, None]
    chunks[:, :, GRIPPER] = np.array([1.0, -1.0, 1.0])[:, None]
    snap = env.snapshot()

    def run() -> np.ndarray:
        out = []
        for k in range(len(chunks)):
            env.restore(snap)
            env.execute_chunk(chunks[k], render=False)
            out.append(np.concatenate([env.data.qpos, env.data.qvel, [env.env.cur_time]]))
        return np.stack(out)  # [K, nq + nv + 1]

    first, second = run(), run()
    assert np.array_equal(first, second)
    assert not np.array_equal(first[0], first[1])  # the chunks lead to different states
    evaluate_branches(env, chunks)
    env.restore(snap)
    qpos = env.data.qpos.copy()
    out = evaluate_branches(env, chunks)
    assert np.array_equal(env.data.qpos, qpos)  # evaluate_branches leaves the snapshot's state
    assert out.steps.tolist() == [6, 6, 6]


def test_rendered_frame_has_content(env) -> None:
    img = env.render("rgb")
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8
    assert img.std() > 5.0 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50


def test_labels_follow_the_goal_predicates(env) -> None:
    env.reset(task_episodes(SUITE, TASKS[0], 1)[0])
    lab = env.last_labels
    assert 0.0 <= lab.progress < 1.0 and not lab.success and not lab.stuck
    holds = env._goal.holds(env.env)
    assert holds.shape == (len(env._goal.predicates),)
    assert bool(holds.all()) == bool(env.env._check_success())  # the conjunction LIBERO checks


def test_pressing_into_the_table_is_stuck(env) -> None:
    env.reset(task_episodes(SUITE, TASKS[0], 1)[0])
    results = env.execute_chunk(_down(60), render=False)
    # Commanded 0.25 m/s down for 3 s; the table stops the hand after about 1 s.
    assert not any(r.labels.stuck for r in results[:10])
    assert any(r.labels.stuck for r in results[40:])


def _expert_steps(env, n: int) -> np.ndarray:
    for _ in range(n):
        env.step(env.expert_action(), render=False)
    return np.concatenate([env.data.qpos, env.data.qvel])


def test_expert_state_is_part_of_the_snapshot(env) -> None:
    env.reset(task_episodes(SUITE, TASKS[0], 2)[1])
    _expert_steps(env, 30)  # mid-skill: the expert's phase and counters are nonzero
    snap = env.snapshot()
    env.restore(snap)  # restore before every branch, the first included (docs/libero.md)
    first = _expert_steps(env, 15)
    env.restore(snap)
    assert np.array_equal(_expert_steps(env, 15), first)


def test_expert_solves_a_task(env) -> None:
    """The unperturbed expert puts both cans in the basket from shipped state 1 (measured:
    267 steps; docs/results.md has the rates over the states)."""
    from jepa_shield.sim.suite import libero_episode

    env.reset(libero_episode(SUITE, TASKS[0], 1))
    for _ in range(env.max_steps):
        r = env.step(env.expert_action(), render=False)
        if r.done:
            break
    assert r.info["episode_success"] and r.labels.progress == 1.0


def _posed(env, q: np.ndarray):
    """A copy of the env's state with the arm at q (kinematics only)."""
    import mujoco

    d = mujoco.MjData(env.model)
    d.qpos[:] = env.data.qpos
    d.qpos[env._arm_qpos] = q
    mujoco.mj_kinematics(env.model, d)
    return d


def test_spec_matches_the_composed_model(env) -> None:
    """libero_panda's FK lands on the simulated grip site and its spheres hold every collision
    mesh vertex of the arm and gripper, at random q."""
    import mujoco

    from jepa_shield.embodiment.forward import ee_position, link_spheres

    emb, m = env.embodiment, env.model
    assert emb.name == "libero_panda"
    st = env.robot_state()
    lo = np.array([j.lower for j in emb.kinematics.joints])
    hi = np.array([j.upper for j in emb.kinematics.joints])
    radii = np.array([s.radius for s in emb.geometry.spheres])
    geoms = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
             and (m.geom_contype[g] or m.geom_conaffinity[g])
             and env._robot_body[m.geom_bodyid[g]]]
    assert len(geoms) >= 9
    rng = np.random.default_rng(0)
    for q in [st.q, *rng.uniform(lo, hi, (3, len(lo)))]:
        d = _posed(env, q)
        args = (q[None], st.base_pose[None], np.array([st.base_z]))
        assert np.linalg.norm(ee_position(emb, *args)[0] - d.site_xpos[env._site]) < 1e-3
        centres = link_spheres(emb, *args)[0]  # [S, 3]
        for g in geoms:
            mid = int(m.geom_dataid[g])
            a, n = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
            pts = d.geom_xpos[g] + m.mesh_vert[a:a + n] @ d.geom_xmat[g].reshape(3, 3).T
            gap = np.linalg.norm(pts[:, None] - centres[None], axis=-1) - radii  # [P, S]
            assert np.all(gap.min(axis=1) <= 1e-6), m.geom(g).name


def test_known_scene_covers_the_scene(env) -> None:
    """Every collision geom that is neither robot nor manipulated lies inside the scene's boxes,
    but for the table's top, lowered by graze_drop_m, and the column over the robot's base; at
    rest the robot is admissible in it."""
    import mujoco

    from jepa_shield.shield.shield import Shield
    from jepa_shield.types import ActionChunks

    env.reset(task_episodes(SUITE, TASKS[0], 1)[0])
    m = env.model
    boxes = env.known_boxes()
    lo = np.array([c - h for c, h in boxes])  # [B, 3]
    hi = np.array([c + h for c, h in boxes])
    body = m.geom_bodyid
    scene = [g for g in range(m.ngeom) if (m.geom_contype[g] or m.geom_conaffinity[g])
             and not (env._robot_body[body[g]] or env._mount_body[body[g]]
                      or env._intended_body[body[g]])
             and m.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]
    drop = env.cfg.graze_drop_m
    base, c = env.data.xpos[env._base_body], env.cfg.base_clear_m
    column = (np.r_[base[:2] - c, -np.inf], np.r_[base[:2] + c, base[2] + env.cfg.base_clear_up_m])
    rng = np.random.default_rng(0)
    lowered = 0

    def covered(p: np.ndarray) -> np.ndarray:  # [P] any box holds the point
        return np.any(np.all((lo[None] <= p[:, None] + 1e-9) & (p[:, None] <= hi[None] + 1e-9),
                             axis=-1), axis=1)

    for g in scene:
        glo, ghi = env._geom_box(g)
        pts = rng.uniform(glo, ghi, (200, 3))  # [200, 3] points of the geom's box
        in_column = np.all((column[0] <= pts) & (pts <= column[1]), axis=1)
        miss = ~covered(pts) & ~in_column
        if miss.any():  # only the table top, and there at most graze_drop_m under its top
            assert np.all(pts[miss, 2] >= ghi[2] - drop - 1e-9), m.geom(g).name
            root = int(body[g])
            while m.body_parentid[root] != 0:
                root = int(m.body_parentid[root])
            assert m.body(root).name.endswith("_table"), m.geom(g).name
            lowered += 1
    assert 0 < lowered <= 6  # the table's top geoms
    # The manipulated objects are not obstacles: no box holds the first can's centre.
    can = env.data.xpos[env.env.obj_body_id[env._skills[0].obj]]
    assert not np.any(np.all((lo <= can) & (can <= hi), axis=1))
    emb = env.embodiment
    rest = np.zeros((1, 10, len(emb.mask)))
    v = Shield(emb).check(env.robot_state(), ActionChunks(rest, env.dt, emb.mask),
                          env.known_scene(), h_exec=10)
    assert v.admissible[0], v.reasons
