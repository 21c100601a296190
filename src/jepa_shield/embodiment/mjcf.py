"""Import kinematics and conservative collision spheres from an MJCF model (via mujoco).

MJCF carries joint ranges, axes and body offsets but no velocity or acceleration limits: those come
from the robot's spec sheet and are passed in. The sphere cover is built so that every point of
every geom's bounding box lies inside some sphere (Assumption 1, "Shield validity": the shield's
geometry must be conservative with respect to the true robot).

A joint frame here is the frame of the body that holds the joint, moved to the joint's anchor; the
chain's `parent_pos`/`parent_quat` are the fixed transforms between consecutive joint frames at
q = 0, which is exactly what `forward.py` composes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jepa_shield.embodiment.spec import EmbodimentError, Joint, Sphere

_HINGE, _SLIDE = 3, 2  # mjtJoint values
_GEOM_TYPES = {
    "plane": 0,
    "sphere": 2,
    "capsule": 3,
    "ellipsoid": 4,
    "cylinder": 5,
    "box": 6,
    "mesh": 7,
}


@dataclass(frozen=True)
class Frame:
    """A rigid transform: world_from_frame = (pos, rot)."""

    pos: np.ndarray  # [3]
    rot: np.ndarray  # [3, 3]

    def inverse_apply(self, p: np.ndarray) -> np.ndarray:
        """Express world points p [..., 3] in this frame."""
        return (p - self.pos) @ self.rot


def _load(path: str | Path):
    import mujoco  # imported lazily: the shield path never needs it

    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except (ValueError, OSError) as e:
        raise EmbodimentError(f"{path}: cannot load MJCF: {e}") from e
    return mujoco, model


def _mat_to_quat(rot: np.ndarray) -> tuple[float, float, float, float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    q = np.array([w, x, y, z])
    q = q if q[0] >= 0 else -q  # canonical sign, so files are reproducible
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _joint_frames(mujoco, model, data, joint_ids: Sequence[int]) -> list[Frame]:
    frames = []
    for jid in joint_ids:
        body = int(model.jnt_bodyid[jid])
        rot = data.xmat[body].reshape(3, 3).copy()
        frames.append(Frame(data.xpos[body] + rot @ model.jnt_pos[jid], rot))
    return frames


def _joint_ids(mujoco, model, joint_names: Sequence[str]) -> list[int]:
    ids = []
    for name in joint_names:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise EmbodimentError(f"MJCF has no joint named {name!r}")
        if int(model.jnt_type[jid]) not in (_HINGE, _SLIDE):
            raise EmbodimentError(f"joint {name!r}: only hinge and slide joints form a chain")
        ids.append(jid)
    return ids


def _rest_data(mujoco, model):
    data = mujoco.MjData(model)
    data.qpos[:] = 0.0  # q = 0 defines the chain offsets, whatever the model's qpos0 says
    mujoco.mj_kinematics(model, data)
    return data


def _body_frame(mujoco, model, data, body: str) -> Frame:
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    if bid < 0:
        raise EmbodimentError(f"MJCF has no body named {body!r}")
    return Frame(data.xpos[bid].copy(), data.xmat[bid].reshape(3, 3).copy())


def base_frame(path: str | Path, base_body: str = "world") -> Frame:
    """World pose of `base_body` at q = 0."""
    mujoco, model = _load(path)
    return _body_frame(mujoco, model, _rest_data(mujoco, model), base_body)


def joints_from_mjcf(
    path: str | Path,
    joint_names: Sequence[str],
    *,
    vel_limits: Sequence[float],
    acc_limits: Sequence[float],
    torque_limits: Sequence[float | None] | None = None,
    base_body: str = "world",
) -> list[Joint]:
    """A serial chain from MJCF: ranges, axes and the offsets between consecutive joint frames.

    The first joint's `parent_pos`/`parent_quat` are relative to `base_body` (the robot base).
    Velocity/acceleration/torque limits are not in MJCF and must be supplied, one per joint.
    """
    n = len(joint_names)
    torques = list(torque_limits) if torque_limits is not None else [None] * n
    if not (len(vel_limits) == len(acc_limits) == len(torques) == n):
        raise EmbodimentError(f"joints_from_mjcf: expected {n} limits per kind")
    mujoco, model = _load(path)
    ids = _joint_ids(mujoco, model, joint_names)
    data = _rest_data(mujoco, model)
    frames = [_body_frame(mujoco, model, data, base_body), *_joint_frames(mujoco, model, data, ids)]
    joints = []
    for i, jid in enumerate(ids):
        if not model.jnt_limited[jid]:
            raise EmbodimentError(f"joint {joint_names[i]!r} has no range in the MJCF")
        parent, child = frames[i], frames[i + 1]
        rel_rot = parent.rot.T @ child.rot
        rel_pos = parent.inverse_apply(child.pos)
        lo, hi = (float(v) for v in model.jnt_range[jid])
        joints.append(
            Joint(
                name=joint_names[i],
                type="hinge" if int(model.jnt_type[jid]) == _HINGE else "slide",
                parent_pos=(float(rel_pos[0]), float(rel_pos[1]), float(rel_pos[2])),
                parent_quat=_mat_to_quat(rel_rot),
                axis=tuple(float(a) for a in model.jnt_axis[jid]),  # type: ignore[arg-type]
                lower=lo,
                upper=hi,
                vel_limit=float(vel_limits[i]),
                acc_limit=float(acc_limits[i]),
                torque_limit=torques[i],
            )
        )
    return joints


def point_in_joint_frame(
    path: str | Path, joint_name: str, body: str, site: str = ""
) -> np.ndarray:
    """A body origin (or a site) expressed in `joint_name`'s frame at q = 0 (e.g. the tool
    point)."""
    mujoco, model = _load(path)
    (jid,) = _joint_ids(mujoco, model, [joint_name])
    data = _rest_data(mujoco, model)
    (frame,) = _joint_frames(mujoco, model, data, [jid])
    if site:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        if sid < 0:
            raise EmbodimentError(f"MJCF has no site named {site!r}")
        return frame.inverse_apply(data.site_xpos[sid])
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    if bid < 0:
        raise EmbodimentError(f"MJCF has no body named {body!r}")
    return frame.inverse_apply(data.xpos[bid])


# ------------------------------------------------------------------------------------------------
# Conservative sphere cover
# ------------------------------------------------------------------------------------------------
def cover_box(half: np.ndarray, max_cell_half: float) -> tuple[np.ndarray, float]:
    """Spheres covering the box [-half, half] (box frame): centres [M, 3] and one radius.

    The box is split into a grid of equal cells no larger than `max_cell_half` (half-size) along
    each axis; each cell lies inside the sphere through its corners, so the union covers the box.
    """
    half = np.asarray(half, dtype=np.float64)
    counts = np.maximum(1, np.ceil(half / max_cell_half - 1e-9)).astype(int)  # [3]
    cell = half / counts  # [3] cell half-sizes
    axes = [(-half[i] + cell[i] * (2 * np.arange(counts[i]) + 1)) for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return centres, float(np.linalg.norm(cell))


def _ancestors(model, body: int) -> list[int]:
    chain = [body]
    while body != 0:
        body = int(model.body_parentid[body])
        chain.append(body)
    return chain


def _prune(centres: np.ndarray, radii: np.ndarray, links: list[str]) -> np.ndarray:
    """Indices of spheres not contained in another sphere of the same link."""
    keep = []
    for i in range(len(radii)):
        inside = [
            j
            for j in range(len(radii))
            if j != i
            and links[j] == links[i]
            and np.linalg.norm(centres[i] - centres[j]) + radii[i] <= radii[j] + 1e-12
            and (radii[j] > radii[i] or j < i)  # of two identical spheres keep the first
        ]
        if not inside:
            keep.append(i)
    return np.array(keep, dtype=int)


def spheres_from_mjcf(
    path: str | Path,
    joint_names: Sequence[str],
    root_body: str,
    *,
    base_body: str = "world",
    exclude_bodies: Sequence[str] = (),
    geom_types: Sequence[str] = ("mesh", "box"),
    min_cell_half: float = 0.02,
    max_cell_half: float = 0.07,
    decimals: int = 4,
) -> list[Sphere]:
    """Spheres covering every geom's bounding box in the subtree of `root_body`.

    Only geoms of `geom_types` count (MJCF often duplicates a visual mesh with a coarse invisible
    primitive). Each box is cut along its long axes into cells no longer than its second-largest
    half-extent, clamped to [`min_cell_half`, `max_cell_half`], so a long link gets a row of
    spheres and a bulky one a grid of smaller ones.

    Each geom is attached to the nearest chain joint above it ('base' if none). Geoms below a
    joint that is not in the chain (a gripper finger's slide joint) are covered over that joint's
    whole range: the box is stretched along the slide direction. Radii are rounded up and centres
    rounded to `decimals`, with the radius grown by the rounding error, so rounding stays
    conservative.
    """
    mujoco, model = _load(path)
    ids = _joint_ids(mujoco, model, joint_names)
    chain_body = {int(model.jnt_bodyid[j]): joint_names[i] for i, j in enumerate(ids)}
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, root_body)
    if root < 0:
        raise EmbodimentError(f"MJCF has no body named {root_body!r}")
    try:
        wanted = {_GEOM_TYPES[t] for t in geom_types}
    except KeyError as e:
        raise EmbodimentError(f"unknown geom type {e}; expected one of {list(_GEOM_TYPES)}") from e
    excluded = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in exclude_bodies}
    rest = _rest_data(mujoco, model)
    frames = dict(zip(joint_names, _joint_frames(mujoco, model, rest, ids), strict=True))
    frames["base"] = _body_frame(mujoco, model, rest, base_body)
    extreme = [mujoco.MjData(model) for _ in range(2)]  # non-chain joints at lower / upper
    for side, d in enumerate(extreme):
        d.qpos[:] = 0.0
        for j in range(model.njnt):
            if j not in ids and model.jnt_limited[j] and int(model.jnt_type[j]) == _SLIDE:
                d.qpos[model.jnt_qposadr[j]] = model.jnt_range[j][side]
        mujoco.mj_kinematics(model, d)

    centres: list[np.ndarray] = []
    radii: list[float] = []
    links: list[str] = []
    for g in range(model.ngeom):
        body = int(model.geom_bodyid[g])
        up = _ancestors(model, body)
        if root not in up or excluded & set(up) or int(model.geom_type[g]) not in wanted:
            continue
        link = next((chain_body[b] for b in up if b in chain_body), "base")
        frame = frames[link]
        c_geom, half = model.geom_aabb[g][:3], model.geom_aabb[g][3:].copy()
        ends = []
        for d in extreme:
            rot = frame.rot.T @ d.geom_xmat[g].reshape(3, 3)  # geom axes in the link frame
            ends.append(
                (frame.inverse_apply(d.geom_xpos[g] + d.geom_xmat[g].reshape(3, 3) @ c_geom), rot)
            )
        (p0, rot), (p1, _) = ends
        half += np.abs(rot.T @ (p1 - p0)) / 2  # swept over the finger's travel
        cell = min(max(float(np.sort(half)[1]), min_cell_half), max_cell_half)
        local, r = cover_box(half, cell)
        for c in (p0 + p1) / 2 + local @ rot.T:
            centres.append(c)
            radii.append(r)
            links.append(link)
    if not centres:
        raise EmbodimentError(f"no geoms under body {root_body!r}")
    c_arr, r_arr = np.array(centres), np.array(radii)
    keep = _prune(c_arr, r_arr, links)
    scale = 10.0**decimals
    out = []
    for i in keep:
        c = np.round(c_arr[i], decimals)
        r = np.ceil((r_arr[i] + np.linalg.norm(c - c_arr[i])) * scale) / scale
        out.append(
            Sphere(link=links[i], pos=(float(c[0]), float(c[1]), float(c[2])), radius=float(r))
        )
    return out
