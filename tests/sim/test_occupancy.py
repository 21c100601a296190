"""Occupancy for the shield: known geometry vs the depth camera."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("metaworld")



@pytest.fixture(params=["push-wall", "door-open"])
def env(request, sim_env):
    return sim_env(request.param)


def _box_distance(pts: np.ndarray, boxes) -> np.ndarray:
    """[N] distance from each point to the nearest box (0 inside or on it)."""
    lo = np.array([c - h for c, h in boxes])  # [B, 3]
    hi = np.array([c + h for c, h in boxes])
    gap = np.maximum(np.maximum(lo[None] - pts[:, None], 0.0), pts[:, None] - hi[None])
    return np.linalg.norm(gap, axis=-1).min(axis=1)


def test_known_boxes_are_the_static_scene(env):
    exact = env.known_boxes(shrink_graze=False)
    tops = [c[2] + h[2] for c, h in exact if h[0] > 0.5 and h[1] > 0.3]  # the table
    assert tops and min(abs(t) for t in tops) < 1e-3  # table top at z = 0
    boxes = env.known_boxes()  # graze surfaces shrunk: the gripper may reach the table top
    tops = [c[2] + h[2] for c, h in boxes if h[0] > 0.4 and h[1] > 0.3]
    assert tops and min(abs(t + env.cfg.graze_shrink_m) for t in tops) < 1e-3
    tcp = env.env.tcp_center[None]
    assert _box_distance(tcp, boxes)[0] > 0.05  # the hand starts in free space
    obj = env.mw_obs[4:7][None]  # the target (puck / door handle) is not an obstacle...
    assert _box_distance(obj, boxes)[0] > 0.0
    # ...unless asked
    assert _box_distance(obj, env.known_boxes(include_intended=True, shrink_graze=False))[0] == 0.0
    if env.task == "push-wall":
        wall = env.data.xpos[env.model.body("wall").id][None]
        assert _box_distance(wall, boxes)[0] == 0.0


def test_depth_points_lie_on_known_geometry(env):
    pts = env.depth_points()
    assert pts.shape[0] > 500
    dist = _box_distance(pts, env.known_boxes(shrink_graze=False))
    assert np.quantile(dist, 0.99) < 0.02 and dist.max() < 0.05
    # The cloud covers the table top, not only one object.
    assert np.sum(np.abs(pts[:, 2]) < 0.005) > 200


def test_known_scene_distances(env):
    scene = env.known_scene()
    tcp = env.env.tcp_center
    assert scene.clearance(tcp[None])[0] > 0.05
    assert scene.clearance(np.array([[0.0, 0.6, -0.05]]))[0] < 0  # inside the table


def test_graze_surfaces_are_relaxed_for_the_touch_spheres_only(env):
    """Above the table top (a graze surface): the scene every non-touch sphere sees has the
    table at z = 0, the touch scene (fingers, pads) has it graze_shrink_m lower."""
    scene = env.known_scene()
    above = np.array([[0.0, 0.6, 0.01]])  # 1 cm above the table top, away from fixtures
    assert scene.clearance(above)[0] == pytest.approx(0.01, abs=1e-6)
    assert scene.touch is not None
    assert scene.touch.clearance(above)[0] == pytest.approx(0.01 + env.cfg.graze_shrink_m, abs=1e-6)
    assert env.embodiment.touch_mask.sum() > 0 and not env.embodiment.touch_mask.all()
    assert env.known_scene(shrink_graze=False).touch is None


def test_depth_scene_agrees_with_known_scene(env):
    known = env.known_scene(shrink_graze=False)
    seen = env.depth_scene()
    # The occupied depth points are on known geometry (within a few cm); the 1% allowance is
    # for visual meshes of the target (door panel) that its collision geoms do not cover.
    assert seen.points.shape[0] > 500
    assert np.mean(known.clearance(seen.points) < 0.03) > 0.99
    # The robot's own surface is filtered out: no point lies inside the arm's spheres.
    centres, radii = env.self_spheres(with_intended=False)
    gap = np.linalg.norm(seen.points[:, None] - centres[None], axis=-1) - radii  # [P, S]
    assert np.all(gap > 0)
    # Inside the table is never free in the depth scene either.
    assert seen.clearance(np.array([[0.0, 0.6, -0.05]]))[0] < 0
