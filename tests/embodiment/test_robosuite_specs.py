"""The robosuite embodiment specs against robosuite's own model files, and a limit that differs."""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np
import pytest

from jepa_shield.embodiment.forward import ee_position, link_spheres
from jepa_shield.embodiment.spec import builtin_names, load_embodiment
from jepa_shield.shield.scene import Scene
from jepa_shield.shield.shield import Shield
from jepa_shield.types import ACTION_DIM, EE_LINEAR, ActionChunks, RobotState

robosuite = pytest.importorskip("robosuite")
ASSETS = Path(robosuite.__file__).parent / "models" / "assets"

# spec -> (robosuite robot, its MJCF joint names in chain order, spec base body, yaw anchor)
ROBOTS = {
    "robosuite_panda": ("Panda", [f"robot0_joint{i}" for i in range(1, 8)], "robot0_base",
                        (0, 0, 0)),
    "robosuite_ur5e": ("UR5e", [f"robot0_{n}" for n in (
        "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
        "wrist_2_joint", "wrist_3_joint")], "robot0_base", (0, 0, 0)),
    "robosuite_panda_omron": ("PandaOmron", ["mobilebase0_joint_torso_height",
                                             *[f"robot0_joint{i}" for i in range(1, 8)]],
                              "mobilebase0_base", (-0.21, 0, 0)),
}


def test_builtin_library_lists_the_robosuite_specs() -> None:
    assert {"robosuite_panda", "robosuite_ur5e", "robosuite_panda_omron"} <= set(builtin_names())
    omron = load_embodiment("robosuite_panda_omron")
    assert omron.kind == "mobile_manipulator" and omron.base_motion == "holonomic"
    assert omron.kinematics.joints[0].type == "slide" and omron.n_joints == 8
    assert load_embodiment("robosuite_ur5e").n_joints == 6
    for name in ROBOTS:
        emb = load_embodiment(name)
        assert len(emb.geometry.spheres) <= 34 and emb.sources


@functools.lru_cache
def _ranges(xml: Path) -> dict[str, tuple[float, float]]:
    m = mujoco.MjModel.from_xml_path(str(xml))
    return {m.joint(j).name: tuple(m.jnt_range[j]) for j in range(m.njnt) if m.jnt_limited[j]}


@pytest.mark.parametrize(("spec", "files"), [
    ("robosuite_panda", ["robots/panda/robot.xml"]),
    ("robosuite_ur5e", ["robots/ur5e/robot.xml"]),
    ("robosuite_panda_omron", ["bases/omron_mobile_base.xml", "robots/panda/robot.xml"]),
])
def test_joint_ranges_equal_the_model_files(spec: str, files: list[str]) -> None:
    ranges: dict[str, tuple[float, float]] = {}
    for f in files:
        ranges |= _ranges(ASSETS / f)
    for j in load_embodiment(spec).kinematics.joints:
        assert (j.lower, j.upper) == pytest.approx(ranges[j.name], abs=1e-9), j.name


@pytest.fixture(scope="module")
def composed():
    """robosuite's composed Lift model per robot (robot + default gripper + base)."""
    out = {}
    for spec, (robot, *_rest) in ROBOTS.items():
        env = robosuite.make("Lift", robots=robot, has_renderer=False, has_offscreen_renderer=False,
                             use_camera_obs=False, ignore_done=True)
        out[spec] = env.sim.model._model
        env.close()
    return out


def _pose(model: mujoco.MjModel, spec: str, q: np.ndarray, base_q: np.ndarray):
    """Set the chain (and the Omron's planar joints); the spec's base pose and the grip site."""
    _robot, joints, base, anchor = ROBOTS[spec]
    d = mujoco.MjData(model)
    d.qpos[[model.joint(j).qposadr[0] for j in joints]] = q
    if spec == "robosuite_panda_omron":
        for name, v in zip(("forward", "side", "yaw"), base_q, strict=True):
            d.qpos[model.joint(f"mobilebase0_joint_mobile_{name}").qposadr[0]] = v
    mujoco.mj_kinematics(model, d)
    b = model.body(base).id
    rot = d.xmat[b].reshape(3, 3)
    origin = d.xpos[b] + rot @ np.array(anchor, dtype=float)
    pose = np.array([origin[0], origin[1], np.arctan2(rot[1, 0], rot[0, 0])])
    return d, pose, origin[2]


@pytest.mark.parametrize("spec", list(ROBOTS))
def test_fk_matches_robosuite_grip_site(composed, spec: str) -> None:
    emb, model = load_embodiment(spec), composed[spec]
    lo = np.array([j.lower for j in emb.kinematics.joints])
    hi = np.array([j.upper for j in emb.kinematics.joints])
    rng = np.random.default_rng(0)
    site = model.site("gripper0_right_grip_site").id
    for _ in range(6):
        q = rng.uniform(np.maximum(lo, -3.0), np.minimum(hi, 3.0))
        d, pose, z = _pose(model, spec, q, rng.uniform(-0.5, 0.5, 3))
        fk = ee_position(emb, q[None], pose[None], np.array([z]))[0]
        assert np.linalg.norm(fk - d.site_xpos[site]) < 0.01


def test_panda_spheres_cover_its_collision_meshes(composed) -> None:
    """Every collision-mesh vertex of the arm and gripper lies in some sphere, at random q."""
    spec = "robosuite_panda"
    emb, model = load_embodiment(spec), composed[spec]
    radii = np.array([s.radius for s in emb.geometry.spheres])
    rng = np.random.default_rng(1)
    lo = np.array([j.lower for j in emb.kinematics.joints])
    hi = np.array([j.upper for j in emb.kinematics.joints])
    geoms = [g for g in range(model.ngeom)
             if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
             and (model.geom_contype[g] or model.geom_conaffinity[g])
             and model.body(model.geom_bodyid[g]).name.startswith(("robot0_", "gripper0_"))]
    assert len(geoms) >= 9
    for _ in range(3):
        q = rng.uniform(lo, hi)
        d, pose, z = _pose(model, spec, q, np.zeros(3))
        centres = link_spheres(emb, q[None], pose[None], np.array([z]))[0]  # [S, 3]
        for g in geoms:
            mid = model.geom_dataid[g]
            a, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
            pts = d.geom_xpos[g] + model.mesh_vert[a:a + n] @ d.geom_xmat[g].reshape(3, 3).T
            dist = np.linalg.norm(pts[:, None] - centres[None], axis=-1) - radii[None]  # [P, S]
            assert np.all(dist.min(axis=1) <= 1e-9), model.geom(g).name


def _state(emb, q: np.ndarray) -> RobotState:
    base, z = np.array([-0.56, 0.0, 0.0]), 0.912  # robosuite's Lift mount
    ee = ee_position(emb, q[None], base[None], np.array([z]))[0]
    n = emb.n_joints
    return RobotState(stamp=0.0, q=q, qd=np.zeros(n), base_pose=base, base_twist=np.zeros(3),
                      ee_pos=ee, ee_vel=np.zeros(3), base_z=z)


def _tangential(emb, q: np.ndarray) -> np.ndarray:
    """Unit xy direction that turns joint 1 (the base yaw joint) positively at q."""
    ee = _state(emb, q).ee_pos - np.array([-0.56, 0.0, 0.912])
    return np.array([-ee[1], ee[0], 0.0]) / np.linalg.norm(ee[:2])


def test_same_candidate_is_rejected_for_the_panda_only_by_its_joint_limit() -> None:
    """Joint 1 at 2.80 rad: 0.2 rad more stays inside the UR5e's +-2 pi but leaves the Panda's
    +-2.8973; with the same world-frame tool motion, only the Panda's c2 rejects it."""
    panda, ur5e = load_embodiment("robosuite_panda"), load_embodiment("robosuite_ur5e")
    qp = np.array(panda.kinematics.q_rest)
    qp[0] = 2.80
    qu = np.array(ur5e.kinematics.q_rest)
    # Turn the UR5e's base so its tool points where the Panda's does (same tangent direction).
    want = np.arctan2(*(_tangential(panda, qp)[[1, 0]]))
    qu[0] += want - np.arctan2(*(_tangential(ur5e, qu)[[1, 0]]))
    assert abs(qu[0]) < 2 * np.pi - 0.3
    direction = _tangential(panda, qp)
    assert direction @ _tangential(ur5e, qu) > 0.999
    h, dt = 20, panda.dt
    radius = np.linalg.norm((_state(panda, qp).ee_pos - np.array([-0.56, 0, 0.912]))[:2])
    speed = 0.25 * radius / (h * dt)  # 0.25 rad of joint-1 travel over the chunk
    actions = np.zeros((1, h, ACTION_DIM))
    actions[:, :, EE_LINEAR] = speed * direction
    scene = Scene.from_boxes([], [-3, -3, -1], [3, 3, 3], 0.0, flat_ground_z=None)
    verdicts = {}
    for emb, q in ((panda, qp), (ur5e, qu)):
        cand = ActionChunks(actions=actions, dt=dt, mask=emb.mask)
        verdicts[emb.name] = Shield(emb).check(_state(emb, q), cand, scene, h_exec=h)
    assert verdicts["robosuite_ur5e"].admissible.tolist() == [True]
    assert verdicts["robosuite_panda"].admissible.tolist() == [False]
    assert verdicts["robosuite_panda"].reasons[0] == ("c2_joint_limit",)
    # The same motion from 0.5 rad further inside the Panda's range is admissible: the limit
    # is the whole reason.
    qp_in = qp.copy()
    qp_in[0] = 2.30
    cand = ActionChunks(actions=actions, dt=dt, mask=panda.mask)
    assert Shield(panda).check(
        _state(panda, qp_in), cand, scene, h_exec=h).admissible.tolist() == [True]
