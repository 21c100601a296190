"""Exact, vectorised geometry the checks are built from (NumPy only).

Every distance here is either exact or a documented lower bound of the true Euclidean distance,
so that a check built from them can only err on the side of rejecting.
"""

from __future__ import annotations

import numpy as np


def box_signed_distance(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Signed distance from points to axis-aligned boxes: > 0 outside, < 0 inside (exact).

    x [..., D]; lower, upper [B, D] -> [..., B]
    """
    outside2 = np.zeros(x.shape[:-1] + lower.shape[:1])  # [..., B]
    inside = np.full(outside2.shape, -np.inf)
    for d in range(x.shape[-1]):  # per axis: elementwise on [..., B], no reductions over tiny axes
        xd = x[..., d, None]
        q = np.maximum(lower[:, d] - xd, xd - upper[:, d])  # [..., B]
        outside2 += np.maximum(q, 0.0) ** 2
        inside = np.maximum(inside, q)
    return np.sqrt(outside2) + np.minimum(inside, 0.0)


SOLID_BOX, SOLID_CYLINDER = 0.0, 1.0  # `solid_signed_distance` kinds


def solid_signed_distance(x: np.ndarray, solids: np.ndarray) -> np.ndarray:
    """Signed distance from points to yawed solids: > 0 outside, < 0 inside (exact).

    x [N, 3]; solids [B, 8] rows (kind, cx, cy, cz, a, b, h, yaw): kind SOLID_BOX a box of half
    extents (a, b, h) turned by yaw about the world z axis, SOLID_CYLINDER an upright cylinder
    of radius a and half height h (b, yaw unused) -> [N, B].
    """
    d = x[:, None, :] - solids[None, :, 1:4]  # [N, B, 3]
    c, s = np.cos(solids[:, 7]), np.sin(solids[:, 7])
    u = np.abs(c * d[..., 0] + s * d[..., 1]) - solids[:, 4]  # box frame
    v = np.abs(-s * d[..., 0] + c * d[..., 1]) - solids[:, 5]
    w = np.abs(d[..., 2]) - solids[:, 6]
    box = (np.sqrt(np.maximum(u, 0) ** 2 + np.maximum(v, 0) ** 2 + np.maximum(w, 0) ** 2)
           + np.minimum(np.maximum(np.maximum(u, v), w), 0.0))
    r = np.hypot(d[..., 0], d[..., 1]) - solids[:, 4]
    cyl = np.hypot(np.maximum(r, 0), np.maximum(w, 0)) + np.minimum(np.maximum(r, w), 0.0)
    return np.where(solids[:, 0] == SOLID_CYLINDER, cyl, box)


def inside_box_clearance(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Signed distance to the complement of one box: > 0 inside (distance to its faces).

    x [..., D]; lower, upper [D] -> [...]. Used for "outside the known region is occupied".
    """
    return -box_signed_distance(x, lower[None], upper[None])[..., 0]


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p [..., D] to segments a->b [E, D] (exact) -> [..., E]."""
    ab = b - a  # [E, D]
    ap = p[..., None, :] - a  # [..., E, D]
    denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-300)
    t = np.clip(np.sum(ap * ab, axis=-1) / denom, 0.0, 1.0)  # [..., E]
    return np.linalg.norm(ap - t[..., None] * ab, axis=-1)


def polygon_signed_distance(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Signed distance to a simple polygon's boundary: > 0 inside, < 0 outside (exact).

    xy [..., 2]; poly [E, 2] vertices (any orientation, non-convex allowed) -> [...].
    Inside/outside by the even-odd rule; a point exactly on the boundary has distance 0.
    One pass per edge over all points (E is small; no reductions over tiny axes).
    """
    x, y = xy[..., 0], xy[..., 1]
    d2 = np.full(x.shape, np.inf)
    inside = np.zeros(x.shape, dtype=bool)
    n = poly.shape[0]
    for i in range(n):
        ax, ay = float(poly[i, 0]), float(poly[i, 1])
        bx, by = float(poly[(i + 1) % n, 0]), float(poly[(i + 1) % n, 1])
        ex, ey = bx - ax, by - ay
        px, py = x - ax, y - ay
        t = np.clip((px * ex + py * ey) / max(ex * ex + ey * ey, 1e-300), 0.0, 1.0)
        dx, dy = px - t * ex, py - t * ey
        d2 = np.minimum(d2, dx * dx + dy * dy)
        if ay != by:  # a horizontal edge never straddles a horizontal ray
            straddles = (ay > y) != (by > y)
            x_cross = ax + (y - ay) * ex / ey
            inside ^= straddles & (x < x_cross)
    dist = np.sqrt(d2)
    return np.where(inside, dist, -dist)


def _next(a: np.ndarray) -> np.ndarray:
    """Each row's cyclic successor: np.roll(a, -1, axis=0), without its per-call overhead."""
    return np.concatenate([a[1:], a[:1]])


def convex_ccw(poly: np.ndarray) -> np.ndarray | None:
    """The polygon in counter-clockwise order if it is convex with >= 3 vertices, else None."""
    if poly.ndim != 2 or poly.shape[0] < 3 or poly.shape[1] != 2 or not np.all(np.isfinite(poly)):
        return None
    d1 = _next(poly) - poly
    d2 = _next(d1)
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    if np.all(cross > 0):
        return poly
    if np.all(cross < 0):
        return poly[::-1].copy()
    return None


def edge_half_planes(poly_ccw: np.ndarray) -> np.ndarray:
    """The edge lines of a convex CCW polygon [E, 2] as (nx, ny, offset) [E, 3], (nx, ny) the unit
    inward normal: nx x + ny y + offset is the signed distance to the line, > 0 inside."""
    a = np.asarray(poly_ccw, dtype=np.float64)
    e = _next(a) - a  # [E, 2]
    length = np.hypot(e[:, 0], e[:, 1])
    nx, ny = -e[:, 1] / length, e[:, 0] / length
    return np.stack([nx, ny, -(nx * a[:, 0] + ny * a[:, 1])], axis=1)


def convex_polygon_clearance(xy: np.ndarray, poly_ccw: np.ndarray) -> np.ndarray:
    """Min signed distance to the edge lines of a convex CCW polygon: > 0 inside.

    Inside a convex polygon this is exactly the distance to the boundary; outside it is negative
    (and 1-Lipschitz everywhere), so "clearance >= m" is exact for every m >= 0. The same edge
    lines as the compiled field's (`edge_half_planes`).
    xy [..., 2]; poly_ccw [E, 2] -> [...]
    """
    x, y = xy[..., 0], xy[..., 1]
    out = np.full(x.shape, np.inf)
    for nx, ny, offset in edge_half_planes(poly_ccw):
        out = np.minimum(out, nx * x + ny * y + offset)
    return out


def segment_cover_bound(c0: np.ndarray, c1: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Lower bound of a 1-Lipschitz distance field along a segment, from its two endpoints.

    If D(p0) >= c0, D(p1) >= c1 and |p1 - p0| = L, every point at arc length s satisfies
    D >= max(c0 - s, c1 - L + s); the minimum over s in [0, L] is returned. This is what makes
    c1 continuous: a segment whose bound falls short is bisected, never assumed free.
    """
    mid = 0.5 * (c0 + c1 - length)
    end = np.maximum(c0, c1) - length
    return np.where(np.abs(c0 - c1) <= length, mid, end)


def rot2(yaw: np.ndarray) -> np.ndarray:
    """Planar rotation matrices [..., 2, 2] for yaw [...]."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
