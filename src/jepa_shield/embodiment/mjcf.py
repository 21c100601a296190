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


# ------------------------------------------------------------------------------------------------
# Fitted cover: spheres enclosing pieces of the geoms' convex hulls
# ------------------------------------------------------------------------------------------------
def _hull_halfspaces(points: np.ndarray) -> np.ndarray:
    """[F, 4] facets (a, b) of the points' convex hull, a . x + b <= 0 inside, |a| = 1."""
    from scipy.spatial import ConvexHull

    return np.asarray(ConvexHull(points).equations, dtype=np.float64)


def _clip_vertices(halfspaces: np.ndarray) -> np.ndarray | None:
    """Vertices [V, 3] of the bounded polytope {x : a . x + b <= 0}, None if it has no interior."""
    from scipy.optimize import linprog
    from scipy.spatial import HalfspaceIntersection

    a, b = halfspaces[:, :3], halfspaces[:, 3]
    norm = np.linalg.norm(a, axis=1)
    # Chebyshev centre: the deepest interior point, as HalfspaceIntersection needs one.
    res = linprog(np.array([0.0, 0.0, 0.0, -1.0]), A_ub=np.column_stack([a, norm]), b_ub=-b,
                  bounds=[(None, None)] * 3 + [(0.0, None)], method="highs")
    if not res.success or res.x[3] <= 1e-9:
        return None
    return np.asarray(HalfspaceIntersection(halfspaces, res.x[:3]).intersections)


def _enclosing_ball(v: np.ndarray) -> tuple[np.ndarray, float]:
    """A small ball holding the points v [V, 3] (Badoiu-Clarkson iterations): any centre is
    sound, the radius is the largest distance to a point."""
    c = 0.5 * (v.min(axis=0) + v.max(axis=0))
    for i in range(1, 400):
        far = v[np.argmax(np.linalg.norm(v - c, axis=1))]
        c = c + (far - c) / (i + 1)
    return c, float(np.max(np.linalg.norm(v - c, axis=1)))


def _directions(n: int) -> np.ndarray:
    """[n, 3] near-uniform unit vectors (Fibonacci sphere)."""
    i = np.arange(n) + 0.5
    phi, z = np.pi * (3.0 - np.sqrt(5.0)) * i, 1.0 - 2.0 * i / n
    rho = np.sqrt(1.0 - z * z)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)


def hull_cover(points: np.ndarray, axes: np.ndarray, counts: Sequence[int]
               ) -> tuple[np.ndarray, np.ndarray]:
    """Spheres (centres [M, 3], radii [M]) whose union holds the convex hull of `points` [P, 3].

    The hull's bounding box in the frame `axes` [3, 3] (columns: the geom's own axes) is cut into
    counts[0] x counts[1] x counts[2] equal cells; the piece of the hull in each cell (an exact
    convex polytope, from the hull's facets and the cell's faces) gets a ball through all of its
    vertices. Every point of the hull lies in a closed cell whose piece has interior, so the
    balls cover the hull; where the hull is rounder than its box, the pieces and their balls
    shrink with it (unlike `cover_box`, whose balls hold whole cells).
    """
    hull = _hull_halfspaces(points)
    local = points @ axes  # [P, 3] in the cell frame
    lo, hi = local.min(axis=0), local.max(axis=0)
    edges = [np.linspace(lo[i], hi[i], int(counts[i]) + 1) for i in range(3)]
    out_c, out_r = [], []
    for i in range(int(counts[0])):
        for j in range(int(counts[1])):
            for k in range(int(counts[2])):
                c_lo = np.array([edges[0][i], edges[1][j], edges[2][k]])
                c_hi = np.array([edges[0][i + 1], edges[1][j + 1], edges[2][k + 1]])
                cell = np.concatenate([np.column_stack([-axes.T, c_lo]),
                                       np.column_stack([axes.T, -c_hi])])
                verts = _clip_vertices(np.concatenate([hull, cell]))
                if verts is not None:
                    c, r = _enclosing_ball(verts)
                    out_c.append(c)
                    out_r.append(r)
    return np.array(out_c), np.array(out_r)


def link_hulls(path: str | Path, joint_names: Sequence[str], link: str, *,
               colliding_only: bool = True) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    """The collision geometry that rides on chain joint `link`, as convex point sets in its frame:
    [(points [P, 3], axes [3, 3], finger)], one per geom, and one per body below a joint outside
    the chain (a finger's slide; finger = True) with all that body's geoms at both ends of the
    joint's range (their swept convex hull). MuJoCo collides meshes through their convex hulls,
    so a hull is exact. `colliding_only`: skip geoms with contype = conaffinity = 0 (visual
    only)."""
    mujoco, model = _load(path)
    ids = _joint_ids(mujoco, model, joint_names)
    chain_body = {int(model.jnt_bodyid[j]): joint_names[i] for i, j in enumerate(ids)}
    (jid,) = [j for i, j in enumerate(ids) if joint_names[i] == link]
    frame = _joint_frames(mujoco, model, _rest_data(mujoco, model), [jid])[0]
    extreme = [mujoco.MjData(model) for _ in range(2)]
    for side, d in enumerate(extreme):
        d.qpos[:] = 0.0
        for j in range(model.njnt):
            if j not in ids and model.jnt_limited[j] and int(model.jnt_type[j]) == _SLIDE:
                d.qpos[model.jnt_qposadr[j]] = model.jnt_range[j][side]
        mujoco.mj_kinematics(model, d)
    groups: dict[tuple[str, int], list[np.ndarray]] = {}
    axes_of: dict[tuple[str, int], np.ndarray] = {}
    for g in range(model.ngeom):
        up = _ancestors(model, int(model.geom_bodyid[g]))
        owner = next((chain_body[b] for b in up if b in chain_body), "base")
        kind = int(model.geom_type[g])
        if owner != link or kind not in (_GEOM_TYPES["mesh"], _GEOM_TYPES["box"]):
            continue
        if colliding_only and not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue
        # Below a slide joint outside the chain: group by the body holding that joint.
        mover = next((b for b in up if any(model.jnt_bodyid[j] == b and j not in ids
                                           for j in range(model.njnt))), None)
        key = ("slide", mover) if mover is not None else ("geom", g)
        for d in extreme:
            rot = d.geom_xmat[g].reshape(3, 3)
            if kind == _GEOM_TYPES["mesh"]:
                m = int(model.geom_dataid[g])
                local = model.mesh_vert[model.mesh_vertadr[m]: model.mesh_vertadr[m]
                                        + model.mesh_vertnum[m]]
            else:
                signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
                local = signs * model.geom_size[g]
            groups.setdefault(key, []).append(frame.inverse_apply(d.geom_xpos[g] + local @ rot.T))
            axes_of.setdefault(key, frame.rot.T @ rot)
    return [(np.concatenate(groups[k]), axes_of[k], k[0] == "slide") for k in groups]


def _hull_surface(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """Samples [N, 3] on the convex hull's surface, every surface point within spacing_m of one."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    out = [hull.points[hull.vertices]]
    for tri in hull.points[hull.simplices]:  # [3, 3]
        longest = np.max(np.linalg.norm(tri - np.roll(tri, 1, 0), axis=1))
        n = max(1, int(np.ceil(longest / spacing_m)))
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        ok = i + j <= n
        w = np.stack([i[ok], j[ok], n - i[ok] - j[ok]], axis=1) / n  # barycentric [M, 3]
        out.append(w @ tri)
    return np.concatenate(out)


@dataclass(frozen=True)
class HullDistance:
    """Upper bounds of the distance to a convex hull: 0 inside its facets, else the distance to
    the nearest of its surface samples (every surface point lies within `spacing_m` of one)."""

    planes: np.ndarray  # [F, 4]
    tree: object  # scipy cKDTree over the surface samples

    @staticmethod
    def of(points: np.ndarray, spacing_m: float = 0.001) -> HullDistance:
        from scipy.spatial import cKDTree

        return HullDistance(_hull_halfspaces(points), cKDTree(_hull_surface(points, spacing_m)))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        d, _ = self.tree.query(x)  # type: ignore[attr-defined]
        return np.where(np.all(x @ self.planes[:, :3].T + self.planes[:, 3] <= 0, axis=1), 0.0, d)


def sphere_excess(centre: np.ndarray, radius: float, dist: HullDistance, n_dirs: int = 4000
                  ) -> float:
    """Upper bound of how far the ball (centre [3], radius) reaches outside a hull (m): over
    `n_dirs` surface directions the distance is bounded by `dist`; between directions the
    distance, being 1-Lipschitz, grows by less than the directions' spacing on the ball,
    radius sqrt(4 pi / n_dirs), which is added in full."""
    d = dist(centre + radius * _directions(n_dirs))
    return float(d.max() + radius * np.sqrt(4.0 * np.pi / n_dirs))


def fitted_spheres(path: str | Path, joint_names: Sequence[str], link: str,
                   counts: Sequence[Sequence[int]], *, colliding_only: bool = True,
                   decimals: int = 4) -> list[Sphere]:
    """A cover of `link`'s collision geometry (`link_hulls`) by `hull_cover` spheres, pruned of
    spheres inside others and rounded conservatively (as `spheres_from_mjcf`). Spheres of a
    finger (a body below a slide joint outside the chain) are `touch` spheres; every sphere
    records its `excess_m` (`sphere_excess` against the hull it covers, rounded up to 0.1 mm)."""
    hulls = link_hulls(path, joint_names, link, colliding_only=colliding_only)
    if len(counts) != len(hulls):
        raise EmbodimentError(f"{link}: {len(hulls)} hulls, {len(counts)} cell counts")
    centres, radii, owner = [], [], []
    for h, ((pts, axes, _), n) in enumerate(zip(hulls, counts, strict=True)):
        c, r = hull_cover(pts, axes, n)
        centres.append(c)
        radii.append(r)
        owner += [h] * len(r)
    c_arr, r_arr = np.concatenate(centres), np.concatenate(radii)
    keep = _prune(c_arr, r_arr, [link] * len(r_arr))
    dist = [HullDistance.of(pts) for pts, _, _ in hulls]
    scale = 10.0**decimals
    out = []
    for i in keep:
        c = np.round(c_arr[i], decimals)
        rad = float(np.ceil((r_arr[i] + np.linalg.norm(c - c_arr[i])) * scale) / scale)
        finger = hulls[owner[i]][2]
        excess = float(np.ceil(sphere_excess(c, rad, dist[owner[i]]) * scale) / scale)
        out.append(Sphere(link=link, pos=(float(c[0]), float(c[1]), float(c[2])), radius=rad,
                          touch=finger, excess_m=excess))
    return out
