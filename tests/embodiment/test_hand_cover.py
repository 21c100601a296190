"""The sawyer's fitted hand and finger cover against Meta-World's MuJoCo collision geometry.

Soundness: every sampled point of every colliding geom (mesh hull vertices, hull surface, hull
interior; the fingers anywhere in their travel) lies inside the spec's spheres, at random arm
configurations posed by MuJoCo itself. Tightness: how far the cover reaches outside the real
geometry, per link, printed (`pytest -s`) and checked against what the spec records.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jepa_shield.embodiment import forward
from jepa_shield.embodiment.mjcf import (
    HullDistance,
    _directions,
    fitted_spheres,
    link_hulls,
    spheres_from_mjcf,
)
from jepa_shield.embodiment.spec import load_embodiment

mujoco = pytest.importorskip("mujoco")
metaworld = pytest.importorskip("metaworld")

SAWYER_XML = Path(metaworld.__file__).parent / "assets/sawyer_xyz/sawyer_reach_v3.xml"
NAMES = [f"right_j{i}" for i in range(7)]
HAND = "right_j6"
# Cells per hull (geom axes) of the fitted hand cover: right_l6 mesh, right_hand mesh, the two
# fingers (claw + pad, swept over the slide).
HAND_COUNTS = ((2, 2, 3), (2, 2, 3), (4, 2, 2), (4, 2, 2))
WRIST_COUNTS = ((1, 2, 2),)  # right_l5's mesh (visual only in Meta-World; the real wrist)


@pytest.fixture(scope="module")
def sawyer():
    return load_embodiment("sawyer")


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(SAWYER_XML))


def _hand_geoms(model) -> list[int]:
    hand = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "right_l6")
    out = []
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        up = [b]
        while b:
            b = int(model.body_parentid[b])
            up.append(b)
        colliding = model.geom_contype[g] or model.geom_conaffinity[g]
        if hand in up and colliding and model.geom_type[g] in (mujoco.mjtGeom.mjGEOM_MESH,
                                                               mujoco.mjtGeom.mjGEOM_BOX):
            out.append(g)
    return out


def _geom_samples(model, data, g: int, rng: np.random.Generator) -> np.ndarray:
    """World points of geom g's collision shape: hull vertices, surface and interior samples."""
    from scipy.spatial import ConvexHull

    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        m = model.geom_dataid[g]
        adr = model.mesh_vertadr[m]
        local = model.mesh_vert[adr: adr + model.mesh_vertnum[m]]
    else:
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        local = signs * model.geom_size[g]
    hull = ConvexHull(local)
    tri = hull.points[hull.simplices]  # [F, 3, 3]
    w = rng.dirichlet(np.ones(3), size=(len(tri), 20))  # [F, 20, 3] points on each facet
    surface = np.einsum("fnk,fkd->fnd", w, tri).reshape(-1, 3)
    v = hull.points[hull.vertices]
    inner = rng.dirichlet(np.ones(len(v)) * 0.3, size=500) @ v  # interior, convex combinations
    pts = np.concatenate([v, surface, inner])
    return data.geom_xpos[g] + pts @ data.geom_xmat[g].reshape(3, 3).T


def test_hand_cover_holds_the_mujoco_geometry(sawyer, model) -> None:
    rng = np.random.default_rng(0)
    lo, hi = sawyer.joint_range
    joint = {n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)
             for n in (*NAMES, "r_close", "l_close")}
    fingers = [joint["r_close"], joint["l_close"]]
    geoms = _hand_geoms(model)
    assert len(geoms) == 6  # two meshes, two claws, two pads
    radii = np.array([s.radius for s in sawyer.geometry.spheres])
    data = mujoco.MjData(model)
    for _ in range(4):
        q = rng.uniform(lo, hi)
        data.qpos[:] = 0.0
        for name, v in zip(NAMES, q, strict=True):
            data.qpos[model.jnt_qposadr[joint[name]]] = v
        for f in fingers:  # the fingers anywhere in their travel, ends included
            travel = model.jnt_range[f]
            data.qpos[model.jnt_qposadr[f]] = rng.choice([*travel, rng.uniform(*travel)])
        mujoco.mj_kinematics(model, data)
        centres = forward.link_spheres(sawyer, q[None], np.zeros((1, 3)), np.zeros(1))[0]  # [S, 3]
        pts = np.concatenate([_geom_samples(model, data, g, rng) for g in geoms])
        gap = np.min(np.linalg.norm(pts[:, None] - centres[None], axis=-1) - radii, axis=1)
        assert gap.max() <= 1e-9, f"uncovered hand point, {gap.max() * 1000:.2f} mm outside"


def _outer_surface(c: np.ndarray, r: np.ndarray, n_dirs: int = 600
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Samples of the cover's boundary (sphere surface points inside no other sphere) [N, 3]
    and the sphere each belongs to [N]."""
    x = (c[:, None] + r[:, None, None] * _directions(n_dirs)[None]).reshape(-1, 3)
    own = np.repeat(np.arange(len(r)), n_dirs)
    inside = np.linalg.norm(x[:, None] - c[None], axis=-1) < r[None] - 1e-9  # [N, S]
    inside[np.arange(len(x)), own] = False
    keep = ~inside.any(axis=1)
    return x[keep], own[keep]


def test_hand_cover_excess_is_bounded_and_recorded(sawyer) -> None:
    """Per sphere of the fitted hand: how far its free surface reaches outside the link's real
    geometry (the union of its hulls) stays within the spec's recorded `excess_m`. Prints the
    link's worst excess and the cover's reach beside the geometry's along the link axes."""
    hulls = link_hulls(SAWYER_XML, NAMES, HAND)
    dists = [HullDistance.of(p) for p, _, _ in hulls]
    sph = [s for s in sawyer.geometry.spheres if s.link == HAND]
    c = np.array([s.pos for s in sph])
    r = np.array([s.radius for s in sph])
    x, own = _outer_surface(c, r)
    d = np.min(np.stack([f(x) for f in dists]), axis=0)  # [N] upper bound of the distance
    recorded = np.array([s.excess_m for s in sph])
    # 600 directions: up to r * sqrt(4 pi / 600) between samples on the ball, d is 1-Lipschitz
    assert np.all(d <= recorded[own] + 1e-4)
    geo = np.concatenate([p for p, _, _ in hulls])
    print(f"\n{HAND}: {len(sph)} spheres ({sum(s.touch for s in sph)} finger 'touch' spheres), "
          f"worst outward excess {d.max() * 1000:.1f} mm (median over the free surface "
          f"{np.median(d) * 1000:.1f} mm); reach along link x/y/z, cover vs geometry (mm): "
          + ", ".join(f"{a} {(c[:, i] - r).min() * 1e3:.0f}..{(c[:, i] + r).max() * 1e3:.0f} vs "
                      f"{geo[:, i].min() * 1e3:.0f}..{geo[:, i].max() * 1e3:.0f}"
                      for i, a in enumerate("xyz")))
    assert d.max() <= 0.025


@pytest.mark.slow
def test_fitted_cover_reproduces_library(sawyer) -> None:
    """The library's spheres are the arm's generated cover (right_l5's subtree excluded) plus the
    fitted wrist and hand (about 2 minutes: exact polytope pieces of 13k-vertex hulls)."""
    arm = spheres_from_mjcf(SAWYER_XML, NAMES, "right_arm_base_link", base_body="base",
                            exclude_bodies=["right_l5"])
    wrist = fitted_spheres(SAWYER_XML, NAMES, "right_j5", WRIST_COUNTS, colliding_only=False)
    hand = fitted_spheres(SAWYER_XML, NAMES, HAND, HAND_COUNTS)
    want = [s.model_dump() for s in sawyer.geometry.spheres]
    assert [s.model_dump() for s in [*arm, *wrist, *hand]] == want
