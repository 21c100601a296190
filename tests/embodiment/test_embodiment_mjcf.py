"""The sawyer spec against Meta-World's own MJCF: chain, forward kinematics, sphere cover."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jepa_shield.embodiment import forward
from jepa_shield.embodiment.mjcf import (
    cover_box,
    joints_from_mjcf,
    point_in_joint_frame,
    spheres_from_mjcf,
)
from jepa_shield.embodiment.spec import EmbodimentError, load_embodiment

mujoco = pytest.importorskip("mujoco")
metaworld = pytest.importorskip("metaworld")

SAWYER_XML = Path(metaworld.__file__).parent / "assets/sawyer_xyz/sawyer_reach_v3.xml"
NAMES = [f"right_j{i}" for i in range(7)]


@pytest.fixture(scope="module")
def sawyer():
    return load_embodiment("sawyer")


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(SAWYER_XML))


def test_chain_matches_mjcf(sawyer) -> None:
    spec = sawyer.kinematics.joints
    lim = [(j.vel_limit, j.acc_limit) for j in spec]
    got = joints_from_mjcf(
        SAWYER_XML, NAMES, vel_limits=[v for v, _ in lim], acc_limits=[a for _, a in lim],
        base_body="base",
    )  # fmt: skip
    # right_j1's upper limit is the robot's (Rethink URDF), not Meta-World's soft -0.5 rad: the
    # simulated arm rests at or past it (see the spec's sources).
    relaxed = {"right_j1": (-3.8, 2.2736)}
    for a, b in zip(got, spec, strict=True):
        assert a.name == b.name and a.type == b.type
        assert relaxed.get(a.name, (a.lower, a.upper)) == (b.lower, b.upper)
        np.testing.assert_allclose(a.axis, b.axis, atol=1e-9)
        np.testing.assert_allclose(a.parent_pos, b.parent_pos, atol=1e-9)
        np.testing.assert_allclose(a.parent_quat, b.parent_quat, atol=1e-8)
    tool = point_in_joint_frame(SAWYER_XML, "right_j6", "hand")
    np.testing.assert_allclose(tool, sawyer.kinematics.ee_offset, atol=1e-9)


def test_unknown_joint_is_an_error() -> None:
    with pytest.raises(EmbodimentError, match="right_j9"):
        joints_from_mjcf(SAWYER_XML, ["right_j9"], vel_limits=[1.0], acc_limits=[1.0])


def _random_configs(emb, model, n: int, seed: int):
    rng = np.random.default_rng(seed)
    lo = np.array([j.lower for j in emb.kinematics.joints])
    hi = np.array([j.upper for j in emb.kinematics.joints])
    q = rng.uniform(lo, hi, size=(n, len(lo)))
    fingers = [
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f) for f in ("r_close", "l_close")
    ]
    qf = np.stack([rng.uniform(*model.jnt_range[f], size=n) for f in fingers], axis=1)
    return q, fingers, qf


def _mj_pose(model, data, q, fingers, qf) -> None:
    data.qpos[:] = 0.0
    for i, name in enumerate(NAMES):
        data.qpos[model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)]] = q[
            i
        ]
    for f, v in zip(fingers, qf, strict=True):
        data.qpos[model.jnt_qposadr[f]] = v
    mujoco.mj_kinematics(model, data)


def test_fk_matches_mujoco(sawyer, model) -> None:
    q, fingers, qf = _random_configs(sawyer, model, 20, seed=0)
    n = len(q)
    ee = forward.ee_position(sawyer, q, np.zeros((n, 3)), np.zeros(n))
    spheres = forward.link_spheres(sawyer, q, np.zeros((n, 3)), np.zeros(n))
    data = mujoco.MjData(model)
    for k in range(n):
        _mj_pose(model, data, q[k], fingers, qf[k])
        np.testing.assert_allclose(ee[k], data.body("hand").xpos, atol=1e-6)
        for s, sph in enumerate(sawyer.geometry.spheres):
            body = "base" if sph.link == "base" else f"right_l{sph.link[-1]}"
            want = data.body(body).xpos + data.body(body).xmat.reshape(3, 3) @ np.array(sph.pos)
            np.testing.assert_allclose(spheres[k, s], want, atol=1e-6)


def _geom_points(model, data, g: int) -> np.ndarray:
    """World points that bound geom g: mesh vertices, or the 8 corners of a box."""
    rot, pos = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g]
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        m = model.geom_dataid[g]
        local = model.mesh_vert[
            model.mesh_vertadr[m] : model.mesh_vertadr[m] + model.mesh_vertnum[m]
        ]
    else:
        half = model.geom_size[g]
        local = (
            np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        )
    return pos + local @ rot.T


def test_spheres_cover_the_arm(sawyer, model) -> None:
    """Assumption 1: every mesh vertex / box corner of the moving arm lies inside the cover
    (Meta-World's arm links collide with nothing, the real arm's do: they are covered too)."""
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "right_arm_base_link")
    geoms = []
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        chain = [b]
        while b:
            b = int(model.body_parentid[b])
            chain.append(b)
        if root in chain and model.geom_type[g] in (
            mujoco.mjtGeom.mjGEOM_MESH,
            mujoco.mjtGeom.mjGEOM_BOX,
        ):
            geoms.append(g)
    assert len(geoms) > 10
    q, fingers, qf = _random_configs(sawyer, model, 6, seed=1)
    n = len(q)
    centres = forward.link_spheres(sawyer, q, np.zeros((n, 3)), np.zeros(n))
    radii = np.array([s.radius for s in sawyer.geometry.spheres])
    data = mujoco.MjData(model)
    for k in range(n):
        _mj_pose(model, data, q[k], fingers, qf[k])
        pts = np.concatenate([_geom_points(model, data, g) for g in geoms])
        gap = np.linalg.norm(pts[:, None] - centres[k][None], axis=-1) - radii  # [P, S]
        assert np.all(gap.min(axis=1) <= 1e-9), f"uncovered point, worst {gap.min(axis=1).max()}"


def test_spheres_from_mjcf_reproduces_library(sawyer) -> None:
    """The arm's generated spheres; the wrist's and hand's are fitted (test_hand_cover.py)."""
    got = spheres_from_mjcf(
        SAWYER_XML, NAMES, "right_arm_base_link", base_body="base", exclude_bodies=["right_l5"]
    )
    arm = [s for s in sawyer.geometry.spheres if s.link not in ("right_j5", "right_j6")]
    assert [(s.link, s.pos, s.radius) for s in got] == [(s.link, s.pos, s.radius) for s in arm]


def test_cover_box_covers_corners_and_interior() -> None:
    rng = np.random.default_rng(0)
    half = np.array([0.3, 0.1, 0.05])
    centres, r = cover_box(half, 0.07)
    pts = rng.uniform(-half, half, size=(2000, 3))
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    pts = np.concatenate([pts, corners])
    assert np.all(np.linalg.norm(pts[:, None] - centres[None], axis=-1).min(axis=1) <= r + 1e-12)
    assert np.all(np.abs(centres) <= half)
