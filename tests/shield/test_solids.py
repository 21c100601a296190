"""Exact yawed boxes and upright cylinders (scene solids): the NumPy field, the compiled field
and a brute-force distance agree."""

from __future__ import annotations

import numpy as np

from jepa_shield.shield import Scene
from jepa_shield.shield.checks import scene_primitive_field
from jepa_shield.shield.geometry import SOLID_BOX, SOLID_CYLINDER, solid_signed_distance
from jepa_shield.shield.kernels import field_values

SOLIDS = np.array([[SOLID_BOX, 0.2, 0.1, 0.1, 0.05, 0.02, 0.1, 0.6],
                   [SOLID_CYLINDER, -0.2, 0.0, 0.08, 0.03, 0.03, 0.08, 0.0]])


def _surface(row: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Dense points on the solid's surface (world frame) [n, 3]."""
    kind, c, (a, b, h), yaw = row[0], row[1:4], row[4:7], row[7]
    if kind == SOLID_CYLINDER:
        t = rng.uniform(0, 2 * np.pi, n)
        side = np.stack([a * np.cos(t), a * np.sin(t), rng.uniform(-h, h, n)], 1)
        rr = a * np.sqrt(rng.uniform(0, 1, n))
        cap = np.stack([rr * np.cos(t), rr * np.sin(t), rng.choice([-h, h], n)], 1)
        return c + np.concatenate([side, cap])
    p = rng.uniform(-1, 1, (n, 3)) * [a, b, h]
    axis = rng.integers(0, 3, n)
    p[np.arange(n), axis] = np.sign(p[np.arange(n), axis]) * np.array([a, b, h])[axis]
    cy, sy = np.cos(yaw), np.sin(yaw)
    rot = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return c + p @ rot.T


def test_solids_are_exact_and_compiled_alike() -> None:
    rng = np.random.default_rng(0)
    scene = Scene.create(0.0, [-2, -2, -2], [2, 2, 2], solids=SOLIDS)
    prim = scene_primitive_field(scene)
    assert prim is not None
    x = rng.uniform(-0.4, 0.4, (3000, 3))
    np.testing.assert_allclose(field_values(x, prim), scene.clearance(x), atol=1e-12)
    for row in SOLIDS:
        surf = _surface(row, 40000, rng)
        d = solid_signed_distance(x, row[None])[:, 0]
        brute = np.min(np.linalg.norm(x[:, None] - surf[None, ::8], axis=-1), axis=1)
        out = d > 0
        # outside: the exact distance, never above the distance to any surface sample
        assert np.all(d[out] <= brute[out] + 1e-12)
        assert np.max(brute[out] - d[out]) < 0.01  # the samples' spacing
        on = solid_signed_distance(surf[:200], row[None])[:, 0]
        np.testing.assert_allclose(on, 0, atol=1e-12)
