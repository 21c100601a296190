"""The clutter layer: deterministic per episode, and present in the simulator, the labels, the
known-geometry scene and the depth camera."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from jepa_shield.sim.clutter import (
    CLUTTER_BODY_PREFIX,
    ClutterConfig,
    Obstacle,
    _point_segment_distance,
    sample_clutter,
    swept_hand,
)
from jepa_shield.sim.metaworld_env import MetaWorldEnv, SimConfig
from jepa_shield.sim.suite import SUITES, episodes, task_episodes
from jepa_shield.types import ACTION_DIM, EE_LINEAR, GRIPPER

TASK = "reach-wall"


@pytest.fixture(scope="module")
def env():
    e = MetaWorldEnv(TASK, SimConfig(image_size=64, context_frames=1, camera="corner"))
    yield e
    e.close()


def _ep(i: int = 0):
    return task_episodes("mw10-clutter", TASK, i + 1)[i]


def _obstacle_geoms(env: MetaWorldEnv) -> np.ndarray:
    m = env.model
    names = [m.body(m.geom_bodyid[g]).name for g in range(m.ngeom)]
    return np.array([n.startswith(CLUTTER_BODY_PREFIX) for n in names])


def test_suite_is_mw10_with_the_same_episodes():
    assert SUITES["mw10-clutter"] == SUITES["mw10"]
    a, b = episodes("mw10", 20), episodes("mw10-clutter", 20)
    assert [(e.task, e.index, e.seed) for e in a] == [(e.task, e.index, e.seed) for e in b]


def test_clutter_is_deterministic_and_respects_the_keepouts():
    cfg = ClutterConfig()
    hand, obj, goal = (
        np.array([0, 0.6, 0.2]),
        np.array([0.1, 0.75, 0.02]),
        np.array([-0.1, 0.85, 0.1]),
    )
    scenes = [sample_clutter("push-wall", s, hand, obj, goal, cfg) for s in range(30)]
    assert scenes[3] == sample_clutter("push-wall", 3, hand, obj, goal, cfg)
    assert len({tuple(o.center for o in sc) for sc in scenes}) > 25  # seeds differ
    counts = [len(sc) for sc in scenes]
    assert min(counts) >= 1 and max(counts) <= cfg.n_max
    for sc in scenes:
        for o in sc:
            # Footprint edge to the points, by dense sampling of the footprint's own area.
            u = np.linspace(-1, 1, 41)
            grid = np.stack(np.meshgrid(u, u), -1).reshape(-1, 2) * np.array(o.half_size[:2])
            c, s_ = np.cos(o.yaw_rad), np.sin(o.yaw_rad)
            area = grid @ np.array([[c, s_], [-s_, c]]) + np.array(o.center[:2])
            if o.kind == "cylinder":
                area = area[np.linalg.norm(grid, axis=1) <= o.half_size[0]]
            for p in (hand, obj, goal):
                assert np.min(np.linalg.norm(area - p[:2], axis=1)) >= cfg.keepout_m - 1e-3
            assert o.center[2] == pytest.approx(o.half_size[2])  # stands on the table top
            transport = min(_point_segment_distance(q, obj[:2], goal[:2]) for q in area[::7])
            assert transport >= cfg.transport_clearance_m - 2e-3  # the object can travel
            # the gap is measured from the real hand's footprint along the nominal path
            hand_path = swept_hand([hand[:2], obj[:2], goal[:2]], cfg)
            assert o.footprint_distance(hand_path).min() >= cfg.gap_min_m - 1e-9
    kinds = {o.kind for sc in scenes for o in sc}
    assert kinds == {"box", "cylinder", "wall"}


def test_hand_extent_holds_the_real_hand(env):
    """`hand_extent_m` contains the xy footprint (about body `hand`) of every colliding hand and
    finger geom (mesh vertices, box corners), fingers at both ends of their travel, and is tight
    to within 2 mm."""
    import mujoco

    env.reset(_ep(0))
    m, d = env.model, env.data
    root = m.body("right_l6").id
    geoms = []
    for g in range(m.ngeom):
        b, up = int(m.geom_bodyid[g]), []
        while True:
            up.append(b)
            if b == 0:
                break
            b = int(m.body_parentid[b])
        if root in up and (m.geom_contype[g] or m.geom_conaffinity[g]):
            geoms.append(g)
    assert len(geoms) == 6
    pts = []
    for side in (0, 1):
        for f in ("r_close", "l_close"):
            d.joint(f).qpos[0] = m.joint(f).range[side]
        mujoco.mj_kinematics(m, d)
        for g in geoms:
            rot = d.geom_xmat[g].reshape(3, 3)
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                mid = m.geom_dataid[g]
                v = m.mesh_vert[m.mesh_vertadr[mid]: m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
            else:
                signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
                v = signs * m.geom_size[g]
            pts.append((d.geom_xpos[g] + v @ rot.T - d.body("hand").xpos)[:, :2])
    p = np.concatenate(pts)
    got = np.array([p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()])
    want = np.array(ClutterConfig().hand_extent_m)
    outward = np.array([-1, 1, -1, 1])
    assert np.all(outward * (want - got) >= 0)  # contains
    assert np.all(outward * (want - got) <= 0.002)  # and tight


def test_episode_gives_the_same_scene_and_stock_suite_has_none(env):
    env.reset(_ep(1))
    first = list(env.obstacles)
    env.reset(task_episodes("mw10", TASK, 1)[0])
    assert env.obstacles == [] and not _obstacle_geoms(env).any()
    env.reset(_ep(1))
    assert env.obstacles == first and len(first) > 0


def test_obstacles_are_in_the_simulator_and_the_collision_index(env):
    env.reset(_ep(0))
    sel = _obstacle_geoms(env)
    assert sel.sum() == len(env.obstacles) > 0
    for g, o in zip(np.flatnonzero(sel), env.obstacles, strict=True):
        np.testing.assert_allclose(env.data.geom_xpos[g], o.center, atol=1e-9)
        assert g in env.index.static_geoms  # counted as a collision, not intended, not graze
        assert not env.index.intended[g] and not env.index.graze[g]


def _drive_into(env: MetaWorldEnv, o: Obstacle, steps: int = 40) -> tuple[bool, np.ndarray]:
    """Move the hand above the obstacle, then straight down into it (proportional control)."""
    top = np.array(o.center) + np.array([0, 0, o.half_size[2] + 0.15])
    into = np.array(o.center) + np.array([0, 0, 0.0])
    hit = False
    for target in (top, into):
        for _ in range(steps):
            tcp = np.array(env.env.tcp_center)
            a = np.zeros(ACTION_DIM)
            a[EE_LINEAR] = np.clip(8.0 * (target - tcp), -0.8, 0.8)
            a[GRIPPER] = -1.0
            r = env.step(a, render=False)
            hit |= r.labels.collision and target is into
            if r.done:
                return hit, np.array(env.env.tcp_center)
    return hit, np.array(env.env.tcp_center)


def test_driving_the_hand_into_an_obstacle_is_a_collision(env):
    env.reset(_ep(0))
    tallest = max(env.obstacles, key=lambda o: o.half_size[2])
    hit, tcp = _drive_into(env, tallest)
    assert hit
    assert tcp[2] > tallest.center[2] - 0.02  # blocked on or above it, not through it


def test_obstacles_are_in_the_known_scene(env):
    env.reset(_ep(0))
    scene = env.known_scene()
    centres = np.array([o.center for o in env.obstacles])  # [N, 3]
    inner = np.array([min(o.half_size) for o in env.obstacles])  # [N] centre to nearest face
    above = centres + np.array([[0, 0, 0.25]])
    cluttered = scene.clearance(centres)
    np.testing.assert_array_less(cluttered, -0.5 * inner)
    assert np.all(scene.clearance(above) > 0)
    env.reset(task_episodes("mw10", TASK, 1)[0])  # same episode seed, stock scene
    np.testing.assert_array_less(cluttered, env.known_scene().clearance(centres))


def test_known_scene_holds_the_obstacles_exactly(env):
    """The scene's solids are the clutter geoms as MuJoCo has them: at random points around each
    obstacle the scene's signed distance equals the distance computed in the geom's own frame
    from MuJoCo's pose and size (box or cylinder)."""
    from jepa_shield.shield.geometry import solid_signed_distance

    env.reset(_ep(0))
    m, d = env.model, env.data
    solids = env.known_scene().solids
    rng = np.random.default_rng(0)
    for g, row in zip(np.flatnonzero(_obstacle_geoms(env)), solids, strict=True):
        x = d.geom_xpos[g] + rng.uniform(-0.15, 0.15, (400, 3))
        local = (x - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)  # [N, 3] geom frame
        size = m.geom_size[g]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            q = np.stack(
                [np.hypot(local[:, 0], local[:, 1]) - size[0], np.abs(local[:, 2]) - size[1]], 1
            )
        else:
            q = np.abs(local) - size
        want = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
        np.testing.assert_allclose(solid_signed_distance(x, row[None])[:, 0], want, atol=1e-6)
    assert len(solids) == len(env.obstacles)


def test_depth_camera_sees_the_obstacles(env):
    env.reset(_ep(0))
    pts = env.depth_points()  # [N, 3]
    on = np.zeros(len(pts), dtype=bool)
    for o in env.obstacles:
        c, h = np.array(o.center), np.array(o.half_size)
        r = np.hypot(h[0], h[1]) + 0.01
        near_xy = np.linalg.norm(pts[:, :2] - c[:2], axis=1) <= r
        in_z = (pts[:, 2] >= 0.005) & (pts[:, 2] <= c[2] + h[2] + 0.01)
        on |= near_xy & in_z
    assert on.sum() >= 3
