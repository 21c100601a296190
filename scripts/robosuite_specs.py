"""Generate the robosuite embodiment specs (robosuite_panda / robosuite_ur5e /
robosuite_panda_omron).

The chain (offsets, axes, ranges) comes from the model robosuite itself composes for the Lift task
(robot MJCF + default gripper + base), read with mujoco through `embodiment.mjcf.joints_from_mjcf`;
the tool point is the default gripper's `grip_site`. Velocity, acceleration and torque limits are
not in MJCF: they are the datasheet numbers below (sources in each YAML).

Collision spheres: per link, the points of its collision geoms (mesh vertices, box and cylinder
surface samples; gripper fingers sampled over their whole travel) get one sphere holding them
all plus `MARGIN_M`, split in two at the median along their principal axis while it is larger
than `max_radius_m` (recursively). tests/embodiment/test_robosuite_specs.py checks every point is
covered at random q.

Run: .venv/bin/python scripts/robosuite_specs.py  (writes src/jepa_shield/embodiment/library/)
"""

from __future__ import annotations

import itertools
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import yaml

from jepa_shield.embodiment import mjcf
from jepa_shield.embodiment.spec import parse_embodiment

LIBRARY = Path(__file__).resolve().parents[1] / "src/jepa_shield/embodiment/library"
MARGIN_M = 0.01  # added to every sphere radius: mesh facets between sampled points
GRIP_SITE = "gripper0_right_grip_site"
PANDA_JOINTS = tuple(f"robot0_joint{i}" for i in range(1, 8))
UR5E_JOINTS = tuple(
    f"robot0_{n}" for n in ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                            "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
)
OMRON_TORSO = "mobilebase0_joint_torso_height"
# robosuite's omron base: the planar joints (forward, side, yaw) sit at (-0.21, 0, 0) in body
# mobilebase0_base; the spec's base frame is placed there, so yaw turns about its origin.
OMRON_YAW_ANCHOR = np.array([-0.21, 0.0, 0.0])


@dataclass
class RobotSpec:
    name: str
    robosuite_robot: str
    joints: tuple[str, ...]
    base_body: str
    root_body: str  # subtree whose collision geoms are covered
    vel: list[float]
    acc: list[float]
    torque: list[float | None]
    header: str
    extra: dict = field(default_factory=dict)
    exclude: tuple[str, ...] = ("fixed_mount0_base",)
    max_radius_m: float = 0.08
    anchor: np.ndarray = field(default_factory=lambda: np.zeros(3))


def composed_model_file(robot: str, out_dir: Path) -> Path:
    """The MJCF robosuite builds for Lift with `robot` (its default gripper and base)."""
    import robosuite

    env = robosuite.make("Lift", robots=robot, has_renderer=False, has_offscreen_renderer=False,
                         use_camera_obs=False, ignore_done=True)
    path = out_dir / f"{robot}.xml"
    path.write_text(env.model.get_xml())
    env.close()
    return path


def _geom_points(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> np.ndarray:
    """World points [P, 3] on geom g's surface (vertices for meshes, samples for primitives)."""
    t = int(m.geom_type[g])
    size = m.geom_size[g]
    if t == mujoco.mjtGeom.mjGEOM_MESH:
        mid = int(m.geom_dataid[g])
        a, n = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
        local = m.mesh_vert[a:a + n].astype(np.float64)
    elif t == mujoco.mjtGeom.mjGEOM_BOX:
        ax = [np.linspace(-s, s, 5) for s in size]
        grid = np.stack(np.meshgrid(*ax, indexing="ij"), -1).reshape(-1, 3)
        local = grid[np.any(np.isclose(np.abs(grid), size), axis=1)]
    elif t in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
        ang = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        r, h = size[0], size[1] + (size[0] if t == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0)
        rim = np.stack([r * np.cos(ang), r * np.sin(ang)], -1)
        local = np.concatenate([np.c_[rim, np.full(32, z)] for z in np.linspace(-h, h, 5)])
    elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
        local = np.array([[0, 0, 0]]) + size[0] * np.vstack([np.eye(3), -np.eye(3)])
    else:
        return np.zeros((0, 3))
    return d.geom_xpos[g] + local @ d.geom_xmat[g].reshape(3, 3).T


def _chain_link_of(m: mujoco.MjModel, chain_ids: list[int], names: tuple[str, ...]) -> dict:
    body_link = {int(m.jnt_bodyid[j]): names[i] for i, j in enumerate(chain_ids)}
    out = {}
    for b in range(m.nbody):
        up, link = b, "base"
        while up != 0:
            if up in body_link:
                link = body_link[up]
                break
            up = int(m.body_parentid[up])
        out[b] = link
    return out


def _in_subtree(m: mujoco.MjModel, b: int, root: int) -> bool:
    while b != 0:
        if b == root:
            return True
        b = int(m.body_parentid[b])
    return root == 0


def link_points(path: Path, r: RobotSpec, samples: int = 5) -> dict[str, np.ndarray]:
    """Collision-geom points per chain link, in that link's joint frame (chain at q = 0),
    with the non-chain joints (gripper fingers) swept over their ranges."""
    m = mujoco.MjModel.from_xml_path(str(path))
    chain_ids = [m.joint(n).id for n in r.joints]
    link_of = _chain_link_of(m, chain_ids, r.joints)
    root = m.body(r.root_body).id
    excluded = [m.body(b).id for b in r.exclude
                if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) >= 0]
    others = [j for j in range(m.njnt) if j not in chain_ids and m.jnt_limited[j]
              and int(m.jnt_type[j]) in (2, 3) and _in_subtree(m, int(m.jnt_bodyid[j]), root)]
    pts: dict[str, list[np.ndarray]] = {}
    d = mujoco.MjData(m)
    for s in np.linspace(0.0, 1.0, samples):
        d.qpos[:] = 0.0
        for j in others:
            lo, hi = m.jnt_range[j]
            d.qpos[m.jnt_qposadr[j]] = lo + s * (hi - lo)
        mujoco.mj_kinematics(m, d)
        frames = dict(zip(r.joints, mjcf._joint_frames(mujoco, m, d, chain_ids), strict=True))
        bid = m.body(r.base_body).id
        rot = d.xmat[bid].reshape(3, 3).copy()
        frames["base"] = mjcf.Frame(d.xpos[bid] + rot @ r.anchor, rot)
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            collides = m.geom_contype[g] != 0 or m.geom_conaffinity[g] != 0
            if (not collides or not _in_subtree(m, b, root)
                    or any(_in_subtree(m, b, e) for e in excluded)):
                continue
            link = link_of[b]
            pts.setdefault(link, []).append(frames[link].inverse_apply(_geom_points(m, d, g)))
    return {k: np.concatenate(v) for k, v in pts.items()}


def _bounding(points: np.ndarray) -> tuple[np.ndarray, float]:
    c = 0.5 * (points.min(axis=0) + points.max(axis=0))
    return c, float(np.max(np.linalg.norm(points - c, axis=1))) + MARGIN_M


def split_spheres(points: np.ndarray, max_radius_m: float,
                  depth: int = 0) -> list[tuple[np.ndarray, float]]:
    """Spheres covering `points` [P, 3]: one about the points' bounding-box centre holding them
    all (+ MARGIN_M), or, while that is larger than `max_radius_m`, the two halves split at the
    median along the points' principal axis, recursively."""
    c, r = _bounding(points)
    if r <= max_radius_m or len(points) < 8 or depth >= 6:
        return [(c, r)]
    centred = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    s = centred @ vt[0]
    cut = float(np.median(s))
    lo, hi = points[s <= cut], points[s > cut]
    if len(lo) == 0 or len(hi) == 0:
        return [(c, r)]
    return split_spheres(lo, max_radius_m, depth + 1) + split_spheres(hi, max_radius_m, depth + 1)


def spheres(path: Path, r: RobotSpec) -> list[dict]:
    out = []
    for link, pts in link_points(path, r).items():
        rmax = r.extra.get("max_radius", {}).get(link, r.max_radius_m)
        for c, rad in split_spheres(pts, rmax):
            out.append({"link": link, "pos": [round(float(v), 4) for v in c],
                        "radius": float(np.ceil((rad + 1e-4) * 1e4) / 1e4)})
    return out


def chain(path: Path, r: RobotSpec) -> tuple[list[dict], list[float]]:
    joints = mjcf.joints_from_mjcf(path, r.joints, vel_limits=r.vel, acc_limits=r.acc,
                                   torque_limits=r.torque, base_body=r.base_body)
    out = [j.model_dump(exclude={"ik_weight"}) for j in joints]  # set in build() where not 1
    out[0]["parent_pos"] = list(np.asarray(out[0]["parent_pos"]) - r.anchor)
    for j, n in zip(out, r.joints, strict=True):
        j["name"] = n.removeprefix("robot0_").removeprefix("mobilebase0_")
        j["parent_pos"] = [round(float(v), 6) for v in j["parent_pos"]]
        j["parent_quat"] = [round(float(v), 9) for v in j["parent_quat"]]
        j["axis"] = [float(v) for v in j["axis"]]
    ee = mjcf.point_in_joint_frame(path, r.joints[-1], "", site=GRIP_SITE)
    return out, [round(float(v), 6) for v in ee]


# The adapter holds them and robosuite's arm controller does not drive them.
HELD_JOINTS = {"joint_torso_height"}


def build(r: RobotSpec, path: Path, body: dict) -> dict:
    joints, ee = chain(path, r)
    for j in joints:
        if j["name"] in HELD_JOINTS:
            j["ik_weight"] = 0.0
    sph = spheres(path, r)
    rename = {n: j["name"] for n, j in zip(r.joints, joints, strict=True)}
    for s in sph:
        s["link"] = rename.get(s["link"], s["link"])
    data = dict(body)
    data["kinematics"] = {**body.get("kinematics", {}), "ee_offset": ee, "joints": joints}
    data["geometry"] = {**body.get("geometry", {}), "spheres": sph}
    return data


REST_GAP_M = 0.03  # link pairs whose covers come this close at q_rest may touch


def rest_overlaps(data: dict) -> list[list[str]]:
    """Link pairs whose spheres come within REST_GAP_M at q_rest, plus consecutive links.

    The covers are conservative (1 cm over the meshes): links that nearly touch at rest (the
    Panda's links 3 and 5 across its elbow) overlap under ordinary motion while the meshes do not.
    """
    from jepa_shield.embodiment.forward import link_spheres

    emb = parse_embodiment(data)
    q = np.array(emb.kinematics.q_rest)[None]
    c = link_spheres(emb, q, np.zeros((1, 3)), np.zeros(1))[0]  # [S, 3]
    r = np.array([s.radius for s in emb.geometry.spheres])
    links = [s.link for s in emb.geometry.spheres]
    names = ["base", *(j.name for j in emb.kinematics.joints)]
    pairs = {tuple(sorted(p)) for p in itertools.pairwise(names)}
    close = np.linalg.norm(c[:, None] - c[None], axis=-1) < r[:, None] + r[None] + REST_GAP_M
    for i, j in zip(*np.nonzero(close), strict=True):
        if links[i] != links[j]:
            pairs.add(tuple(sorted((links[i], links[j]))))
    return [list(p) for p in sorted(pairs)]


class _Dumper(yaml.SafeDumper):
    """Block mappings and lists of mappings, flow vectors (as the hand-written specs)."""


_Dumper.add_representer(list, lambda d, v: d.represent_sequence(
    "tag:yaml.org,2002:seq", v, flow_style=all(not isinstance(x, dict | list) for x in v)))


def write(name: str, header: str, data: dict) -> None:
    data["geometry"]["self_collision_ignore"] = rest_overlaps(data)
    parse_embodiment(data, origin=name)  # validate before writing
    text = header.rstrip() + "\n" + yaml.dump(data, Dumper=_Dumper, sort_keys=False, width=100)
    (LIBRARY / f"{name}.yaml").write_text(text)


# --------------------------------------------------------------------------------------------
# Limits and per-robot settings (numbers and their sources).
# --------------------------------------------------------------------------------------------
FRANKA_VEL = [2.175] * 4 + [2.61] * 3  # rad/s, Franka FCI "Limits for Panda"
FRANKA_ACC_DATASHEET = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]  # rad/s^2, ibid.
# The SIMULATED Panda (robosuite_spec_data sources): 3 x the datasheet's joint accelerations.
FRANKA_ACC = [3.0 * a for a in FRANKA_ACC_DATASHEET]
FRANKA_TAU = [87.0] * 4 + [12.0] * 3  # N m, ibid.
UR5E_VEL = [3.1416] * 6  # rad/s: UR5e datasheet, joint speed 180 deg/s for every joint
UR5E_ACC = [40.0] * 6  # rad/s^2: conservative choice, see sources
UR5E_TAU = [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]  # N m: UR e-Series joint sizes 3 and 1


from robosuite_spec_data import SPECS  # noqa: E402  (the YAML bodies: headers, limits, sources)


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        for key, robot, joints, base, root, vel, acc, tau, anchor in (
            ("robosuite_panda", "Panda", PANDA_JOINTS, "robot0_base", "robot0_base",
             FRANKA_VEL, FRANKA_ACC, FRANKA_TAU, np.zeros(3)),
            ("robosuite_ur5e", "UR5e", UR5E_JOINTS, "robot0_base", "robot0_base",
             UR5E_VEL, UR5E_ACC, UR5E_TAU, np.zeros(3)),
            ("robosuite_panda_omron", "PandaOmron", (OMRON_TORSO, *PANDA_JOINTS),
             "mobilebase0_base", "robot0_base", [0.5, *FRANKA_VEL], [5.0, *FRANKA_ACC],
             [None, *FRANKA_TAU], OMRON_YAW_ANCHOR),
        ):
            cfg = SPECS[key]
            spec = RobotSpec(key, robot, joints, base, root, vel, acc, tau, cfg["header"],
                             extra=cfg.get("extra", {}), anchor=anchor,
                             max_radius_m=cfg.get("max_radius_m", 0.08))
            path = composed_model_file(robot, Path(tmp))
            data = build(spec, path, cfg["body"])
            write(key, cfg["header"], data)
            n = len(data["geometry"]["spheres"])
            print(f"{key}: {len(data['kinematics']['joints'])} joints, {n} spheres")
    return 0


if __name__ == "__main__":
    sys.exit(main())
