"""The scene the shield checks against: occupancy, terrain, geofences, and a timestamp.

The scene is the shield's world estimate, not the learned world model. Its one query that
matters, `clearance(x)`, returns a LOWER BOUND of the distance from x to anything occupied or
unknown (negative inside). Unknown space counts as occupied (Assumption 1 of the paper: free-space
claims must hold, so whatever was not observed free is not free):

- outside the known-region box `[bounds_lower, bounds_upper]`,
- unknown voxels (from a depth image: not seen free in front of a valid depth pixel),
- outside the 2-D occupancy grid's extent and in its occupied/unknown cells,
- points of a point cloud (surface samples) with a `point_slack_m` allowance for the gaps between
  samples, exact axis-aligned boxes, and exact yawed boxes and upright cylinders (`solids`).

A scene is immutable: arrays are copied and made read-only at construction, after validation, so
a verdict can never be computed against a scene that changed (or turned NaN) after it was checked.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from jepa_shield.shield import kernels
from jepa_shield.shield.geometry import (
    SOLID_BOX,
    SOLID_CYLINDER,
    box_signed_distance,
    inside_box_clearance,
    solid_signed_distance,
)
from jepa_shield.types import CameraModel, InputError

_SQRT2 = math.sqrt(2.0)
_SQRT3 = math.sqrt(3.0)


def _frozen(
    name: str,
    x: object,
    shape_tail: tuple[int, ...] | None = None,
    ndim: int | None = None,
    finite: bool = True,
) -> np.ndarray:
    a = np.array(x, dtype=np.float64)  # a copy: the caller's array may change later
    if ndim is not None and a.ndim != ndim:
        raise InputError(f"scene.{name}: expected {ndim} dimensions, got shape {a.shape}")
    if shape_tail is not None and a.shape[a.ndim - len(shape_tail):] != shape_tail:
        raise InputError(f"scene.{name}: expected shape [..., {shape_tail}], got {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        raise InputError(f"scene.{name}: contains NaN or inf")
    a.setflags(write=False)
    return a


def _positive(name: str, v: float) -> float:
    v = float(v)
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"scene.{name}: expected a positive finite number, got {v}")
    return v


# ------------------------------------------------------------------------------------------------
# Grids
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class OccupancyGrid2D:
    """2-D occupancy: cell (iy, ix) covers [x0 + ix r, x0 + (ix+1) r) x [y0 + iy r, ...).

    `occupied` is True for occupied OR unknown cells. Obstacles are infinitely tall columns, so
    their xy distance is a lower bound of the 3-D distance.
    """

    occupied: np.ndarray  # [Ny, Nx] bool
    origin_xy: np.ndarray  # [2] m, lower corner of cell (0, 0)
    resolution_m: float
    edt_m: np.ndarray  # [Ny, Nx] distance from each cell centre to the nearest occupied centre

    @staticmethod
    def create(
        occupied: np.ndarray, origin_xy: Sequence[float], resolution_m: float
    ) -> OccupancyGrid2D:
        occ = np.array(occupied)
        if occ.ndim != 2 or occ.dtype != bool or min(occ.shape) < 1:
            raise InputError(
                f"grid.occupied: expected a non-empty bool [Ny, Nx], got {occ.dtype} {occ.shape}"
            )
        res = _positive("grid.resolution_m", resolution_m)
        edt = (ndimage.distance_transform_edt(~occ) * res if occ.any()
               else np.full(occ.shape, np.inf))
        occ.setflags(write=False)
        edt = np.asarray(edt, dtype=np.float64)
        edt.setflags(write=False)
        return OccupancyGrid2D(occ, _frozen("grid.origin_xy", origin_xy, (2,), 1), res, edt)

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Lower bound of the xy distance to occupied/unknown cells; < 0 outside the grid.
        [N,2]->[N]"""
        ny, nx = self.occupied.shape
        r = self.resolution_m
        upper = self.origin_xy + r * np.array([nx, ny])
        extent = inside_box_clearance(xy, self.origin_xy, upper)
        ix = np.clip(np.floor((xy[:, 0] - self.origin_xy[0]) / r).astype(np.intp), 0, nx - 1)
        iy = np.clip(np.floor((xy[:, 1] - self.origin_xy[1]) / r).astype(np.intp), 0, ny - 1)
        # From the query to its cell centre <= r/sqrt2, from an occupied centre to its cell's
        # edge <= r/sqrt2: the true distance is at least edt - sqrt2 r.
        cells = self.edt_m[iy, ix] - _SQRT2 * r
        return np.minimum(cells, extent)


@dataclass(frozen=True)
class Heightmap:
    """Terrain heights z[iy, ix] at nodes (x0 + ix r, y0 + iy r), with slope and step maps.

    `slope_rad` and `step_m` at a node are the worst values over its 3x3 neighbourhood, so the
    nearest-node lookup is conservative for any point of the four cells around that node.
    """

    z: np.ndarray  # [Ny, Nx] m
    origin_xy: np.ndarray  # [2] m, position of node (0, 0)
    resolution_m: float
    slope_rad: np.ndarray  # [Ny, Nx]
    step_m: np.ndarray  # [Ny, Nx] height range over the 3x3 neighbourhood
    grad: np.ndarray  # [Ny, Nx, 2] (dz/dx, dz/dy) at the nodes (central differences)

    @functools.cached_property
    def worst_slope_rad(self) -> float:
        return float(self.slope_rad.max())

    @functools.cached_property
    def worst_step_m(self) -> float:
        return float(self.step_m.max())

    @staticmethod
    def create(z: np.ndarray, origin_xy: Sequence[float], resolution_m: float) -> Heightmap:
        zz = np.array(z, dtype=np.float64)
        if zz.ndim != 2 or min(zz.shape) < 2:
            raise InputError(f"heightmap.z: expected [Ny, Nx] with Ny, Nx >= 2, got {zz.shape}")
        if not np.all(np.isfinite(zz)):
            raise InputError("heightmap.z: contains NaN or inf (mark unknown terrain by cropping)")
        res = _positive("heightmap.resolution_m", resolution_m)
        gy, gx = np.gradient(zz, res)
        slope = ndimage.maximum_filter(np.arctan(np.hypot(gx, gy)), size=3, mode="nearest")
        step = (ndimage.maximum_filter(zz, size=3, mode="nearest")
                - ndimage.minimum_filter(zz, size=3, mode="nearest"))
        grad = np.stack([gx, gy], axis=-1)
        for a in (zz, slope, step, grad):
            a.setflags(write=False)
        return Heightmap(
            zz, _frozen("heightmap.origin_xy", origin_xy, (2,), 1), res, slope, step, grad
        )

    def _nearest(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ny, nx = self.z.shape
        f = (xy - self.origin_xy) / self.resolution_m  # [..., 2]
        ix = np.rint(f[..., 0])
        iy = np.rint(f[..., 1])
        known = (ix >= 0) & (ix <= nx - 1) & (iy >= 0) & (iy <= ny - 1)
        ix = np.clip(np.nan_to_num(ix), 0, nx - 1).astype(np.intp)
        iy = np.clip(np.nan_to_num(iy), 0, ny - 1).astype(np.intp)
        return ix, iy, known

    def lookup(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(slope_rad, step_m, known) at xy [..., 2]; known is False outside the map."""
        ix, iy, known = self._nearest(xy)
        return self.slope_rad[iy, ix], self.step_m[iy, ix], known

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear height at xy [..., 2] (clamped at the map's edge) -> [...]."""
        return self._bilinear(self.z[..., None], xy)[..., 0]

    def gradient(self, xy: np.ndarray) -> np.ndarray:
        """Terrain gradient (dz/dx, dz/dy) at xy [..., 2], bilinear in the node
        gradients -> [..., 2]."""
        return self._bilinear(self.grad, xy)

    def _bilinear(self, grid: np.ndarray, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)
        flat = np.ascontiguousarray(xy.reshape(-1, 2))
        out = kernels.bilinear(grid, self.origin_xy, float(self.resolution_m), flat)
        return out.reshape(*xy.shape[:-1], grid.shape[-1])


@dataclass(frozen=True)
class UnknownVoxels:
    """Voxels not observed free (True = unknown or occupied), voxel (i, j, k) centred at
    origin + (i + 1/2, j + 1/2, k + 1/2) r."""

    unknown: np.ndarray  # [Nx, Ny, Nz] bool
    origin: np.ndarray  # [3] m, lower corner
    resolution_m: float
    edt_m: np.ndarray  # [Nx, Ny, Nz] distance from each centre to the nearest unknown centre

    def clearance(self, x: np.ndarray) -> np.ndarray:
        """Lower bound of the distance to unknown voxels; -inf outside the grid. [N,3]->[N]"""
        r = self.resolution_m
        f = np.floor((x - self.origin) / r)
        shape = np.array(self.unknown.shape)
        inside = np.all((f >= 0) & (f < shape), axis=-1)
        i = np.clip(np.nan_to_num(f), 0, shape - 1).astype(np.intp)
        c = self.edt_m[i[:, 0], i[:, 1], i[:, 2]] - _SQRT3 * r
        return np.where(inside, c, -np.inf)


@dataclass(frozen=True)
class _PointField:
    """Occupied surface points with a coarse lower-bound distance field for fast queries.

    The field stores, at nodes of a global lattice (node i at i r) around the points, min(distance
    to the nearest point, cap) - slack. A query first reads its nearest node (minus the half
    diagonal); only queries the field cannot resolve beyond `exact_radius_m` go to the KD-tree.
    Results are capped at `exact_radius_m`: required clearances (radius + margin + half a chord)
    above it are never certified, which is conservative. Because a node's bound never exceeds the
    KD-tree's, the result is exactly min(distance to the nearest point - slack, exact_radius_m):
    the field only decides where the tree is needed, so adding points can only lower it.
    """

    tree: cKDTree
    slack_m: float
    exact_radius_m: float
    node_lo: np.ndarray  # [3] int lattice index of node (0, 0, 0)
    node_res_m: float
    node_lb: np.ndarray  # [Nx, Ny, Nz] lower bound at nodes

    @staticmethod
    def create(points: np.ndarray, slack_m: float, lower: np.ndarray, upper: np.ndarray,
               node_res_m: float, exact_radius_m: float, max_nodes: int = 400_000) -> _PointField:
        tree = cKDTree(points)
        cap = exact_radius_m + slack_m  # beyond this from every point: clearance >= exact_radius
        # Nodes only where the answer is not simply "far": around the points, inside the bounds.
        lo_w = np.maximum(points.min(axis=0) - cap, lower)
        hi_w = np.minimum(points.max(axis=0) + cap, upper)
        hi_w = np.maximum(hi_w, lo_w)
        r = node_res_m
        while np.prod(np.ceil((hi_w - lo_w) / r) + 3) > max_nodes:
            r *= 1.25  # coarser nodes only loosen the bound (more exact queries), never break it
        half_diag = 0.5 * _SQRT3 * r
        lo = np.floor(lo_w / r).astype(np.int64) - 1
        hi = np.ceil(hi_w / r).astype(np.int64) + 1
        axes = [np.arange(a, b + 1) * r for a, b in zip(lo, hi, strict=True)]
        nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)  # [Nx, Ny, Nz, 3]
        node_cap = cap + 2 * half_diag
        d, _ = tree.query(nodes.reshape(-1, 3), k=1, distance_upper_bound=node_cap)
        lb = (np.minimum(d, node_cap) - slack_m).reshape(nodes.shape[:3])
        lb.setflags(write=False)
        return _PointField(tree, slack_m, exact_radius_m, lo, r, lb)

    def clearance(self, x: np.ndarray) -> np.ndarray:
        """[N, 3] -> [N] lower bound of the distance to the sampled surfaces, capped at
        `exact_radius_m` (a pure, monotone function of x and the point set)."""
        r = self.node_res_m
        big = self.exact_radius_m
        idx = np.rint(x / r) - self.node_lo  # [N, 3]
        shape = np.array(self.node_lb.shape)
        inside = np.all((idx >= 0) & (idx < shape), axis=-1)
        i = np.clip(np.nan_to_num(idx), 0, shape - 1).astype(np.intp)
        # Outside the node block every point is farther than exact_radius + slack.
        lb = np.where(inside, self.node_lb[i[:, 0], i[:, 1], i[:, 2]] - 0.5 * _SQRT3 * r, big)
        near = lb < big
        if np.any(near):
            d, _ = self.tree.query(x[near], k=1, distance_upper_bound=big + self.slack_m)
            exact = np.minimum(d, big + self.slack_m) - self.slack_m
            lb = lb.copy()
            lb[near] = np.maximum(lb[near], exact)
        return np.minimum(lb, big)


# ------------------------------------------------------------------------------------------------
# The scene
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scene:
    """The shield's world: build it with `from_boxes`, `from_points` or `from_depth`."""

    stamp: float  # s, when the underlying observation was taken
    bounds_lower: np.ndarray  # [3] known region; outside counts as occupied
    bounds_upper: np.ndarray  # [3]
    boxes_lower: np.ndarray  # [B, 3] solid obstacles (exact distance)
    boxes_upper: np.ndarray  # [B, 3]
    points: np.ndarray  # [P, 3] occupied surface samples
    point_slack_m: float  # every occupied surface point lies within this of a sample
    grid: OccupancyGrid2D | None
    heightmap: Heightmap | None
    flat_ground_z: float | None  # known flat floor when there is no heightmap; None = unknown
    geofences: tuple[np.ndarray, ...]  # allowed polygons [E, 2] (world xy); inside all of them
    forbidden_lower: np.ndarray  # [F, 3] forbidden boxes (site level)
    forbidden_upper: np.ndarray  # [F, 3]
    unknown: UnknownVoxels | None
    _points: _PointField | None
    # [Y, 8] yawed boxes and upright cylinders (geometry.solid_signed_distance; exact distance)
    solids: np.ndarray
    # The scene as the embodiment's touch spheres (fingertips, pads: `Sphere.touch`) see it:
    # the same, except for graze surfaces they must touch to do the task, which it relaxes
    # (`from_boxes(graze=...)`). None: every sphere sees this scene.
    touch: Scene | None = None

    # -------------------------------------------------------------------------------- queries
    def clearance(self, x: np.ndarray) -> np.ndarray:
        """Lower bound of the distance from x [N, 3] to occupied or unknown space -> [N] (m).

        Where the result is >= 0 it is a lower bound of the true distance; where the point is
        inside an obstacle or outside the known region it is negative (not necessarily minus the
        penetration depth); NaN queries give -inf.
        """
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        lo, hi = self.bounds_lower, self.bounds_upper
        # Distance to the known region's faces: exact inside; outside any negative value will do
        # (only clearances >= 0 are ever certified, see checks.swept_margin).
        c = np.minimum(np.minimum(x[:, 0] - lo[0], hi[0] - x[:, 0]),
                       np.minimum(np.minimum(x[:, 1] - lo[1], hi[1] - x[:, 1]),
                                  np.minimum(x[:, 2] - lo[2], hi[2] - x[:, 2])))
        if self.boxes_lower.shape[0]:
            c = np.minimum(
                c, np.min(box_signed_distance(x, self.boxes_lower, self.boxes_upper), -1)
            )
        if self.solids.shape[0]:
            c = np.minimum(c, np.min(solid_signed_distance(x, self.solids), -1))
        if self.grid is not None:
            c = np.minimum(c, self.grid.clearance(x[:, :2]))
        if self.unknown is not None:
            c = np.minimum(c, self.unknown.clearance(x))
        if self._points is not None:
            c = np.minimum(c, self._points.clearance(x))
        return np.where(np.isnan(c), -np.inf, c)

    def terrain(self, xy: np.ndarray) -> np.ndarray:
        """Ground height at xy [..., 2] -> [...]; usable as `forward.Terrain`."""
        xy = np.asarray(xy, dtype=np.float64)
        if self.heightmap is not None:
            return self.heightmap.height(xy)
        return np.full(xy.shape[:-1], 0.0 if self.flat_ground_z is None else self.flat_ground_z)

    @property
    def terrain_known(self) -> bool:
        return self.heightmap is not None or self.flat_ground_z is not None

    # --------------------------------------------------------------------------- constructors
    @staticmethod
    def create(
        stamp: float,
        bounds_lower: Sequence[float] | np.ndarray,
        bounds_upper: Sequence[float] | np.ndarray,
        *,
        boxes: Sequence[tuple[Sequence[float], Sequence[float]]] = (),
        points: np.ndarray | None = None,
        point_slack_m: float = 0.0,
        grid: OccupancyGrid2D | None = None,
        heightmap: Heightmap | None = None,
        flat_ground_z: float | None = 0.0,
        geofences: Sequence[np.ndarray | Sequence[Sequence[float]]] = (),
        forbidden: Sequence[tuple[Sequence[float], Sequence[float]]] = (),
        unknown: UnknownVoxels | None = None,
        solids: np.ndarray | Sequence[Sequence[float]] = (),
        field_res_m: float = 0.05,
        exact_radius_m: float = 0.6,
    ) -> Scene:
        """Validate every input (shapes, NaN/inf, ordering) and precompute the query structures.

        boxes and forbidden are (lower[3], upper[3]) pairs; raises `InputError` naming the field.
        """
        if not math.isfinite(float(stamp)):
            raise InputError(f"scene.stamp: not finite ({stamp})")
        lo = _frozen("bounds_lower", bounds_lower, (3,), 1)
        hi = _frozen("bounds_upper", bounds_upper, (3,), 1)
        if not np.all(lo < hi):
            raise InputError(f"scene.bounds: lower {lo} must be < upper {hi} on every axis")
        bl, bu = _box_arrays("boxes", boxes)
        fl, fu = _box_arrays("forbidden", forbidden)
        sol = _frozen("solids", np.zeros((0, 8)) if len(solids) == 0 else solids, (8,), 2)
        if np.any(sol[:, 4:7] < 0) or not np.all(np.isin(sol[:, 0], (SOLID_BOX, SOLID_CYLINDER))):
            raise InputError("scene.solids: expected rows (kind 0 box | 1 cylinder, cx, cy, cz, "
                             "a >= 0, b >= 0, h >= 0, yaw)")
        pts = _frozen("points", np.zeros((0, 3)) if points is None else points, (3,), 2)
        slack = float(point_slack_m)
        if not (math.isfinite(slack) and slack >= 0):
            raise InputError(f"scene.point_slack_m: expected >= 0, got {point_slack_m}")
        if flat_ground_z is not None and not math.isfinite(float(flat_ground_z)):
            raise InputError("scene.flat_ground_z: not finite")
        fences = tuple(_frozen(f"geofences[{i}]", g, (2,), 2) for i, g in enumerate(geofences))
        if any(g.shape[0] < 3 for g in fences):
            raise InputError("scene.geofences: each polygon needs >= 3 vertices")
        pf = None
        if pts.shape[0]:
            pf = _PointField.create(pts, slack, lo, hi, _positive("field_res_m", field_res_m),
                                    _positive("exact_radius_m", exact_radius_m))
        return Scene(float(stamp), lo, hi, bl, bu, pts, slack, grid, heightmap,
                     None if flat_ground_z is None else float(flat_ground_z), fences, fl, fu,
                     unknown, pf, sol)

    @staticmethod
    def from_boxes(
        boxes: Sequence[tuple[Sequence[float], Sequence[float]]],
        bounds_lower: Sequence[float] | np.ndarray,
        bounds_upper: Sequence[float] | np.ndarray,
        stamp: float,
        *,
        as_points_resolution_m: float | None = None,
        graze: Sequence[tuple[Sequence[float], Sequence[float]]] = (),
        graze_relax_m: float = 0.0,
        **kwargs: object,
    ) -> Scene:
        """Known geometry: boxes given as (center[3], half_extents[3]).

        By default the boxes are kept as exact solids. With `as_points_resolution_m` their
        surfaces are sampled at that spacing instead (slack = spacing / sqrt 2), which exercises
        the point-cloud path with a known answer.

        `graze`: surfaces the task must touch (table top, a fixture to press), as more
        (center, half_extents) boxes. They are full obstacles in this scene; in its `touch`
        scene, the one the touch spheres are checked against, they are shrunk by
        `graze_relax_m` on every side (the touch spheres may reach that far into them).
        """
        if len(graze):
            relax = float(graze_relax_m)
            if not (math.isfinite(relax) and relax >= 0):
                raise InputError(f"scene.graze_relax_m: expected >= 0, got {graze_relax_m}")
            shrunk = [(c, np.maximum(np.asarray(h, dtype=np.float64) - relax, 0.0).tolist())
                      for c, h in graze]
            main = Scene.from_boxes([*boxes, *graze], bounds_lower, bounds_upper, stamp,
                                    as_points_resolution_m=as_points_resolution_m,
                                    **kwargs)  # type: ignore[arg-type]
            touch = Scene.from_boxes([*boxes, *shrunk], bounds_lower, bounds_upper, stamp,
                                     as_points_resolution_m=as_points_resolution_m,
                                     **kwargs)  # type: ignore[arg-type]
            return replace(main, touch=touch)
        pairs = []
        for i, (c, h) in enumerate(boxes):
            cc = _frozen(f"boxes[{i}].center", c, (3,), 1)
            hh = _frozen(f"boxes[{i}].half_extents", h, (3,), 1)
            if np.any(hh < 0):
                raise InputError(f"scene.boxes[{i}].half_extents: negative {hh}")
            pairs.append((cc - hh, cc + hh))
        if as_points_resolution_m is None:
            return Scene.create(stamp, bounds_lower, bounds_upper, boxes=pairs, **kwargs)  # type: ignore[arg-type]
        res = _positive("as_points_resolution_m", as_points_resolution_m)
        pts = [box_surface_points(lo_, hi_, res) for lo_, hi_ in pairs]
        cloud = np.concatenate(pts) if pts else np.zeros((0, 3))
        return Scene.create(stamp, bounds_lower, bounds_upper, points=cloud,
                            point_slack_m=res / _SQRT2, **kwargs)  # type: ignore[arg-type]

    @staticmethod
    def from_points(points: np.ndarray, bounds_lower: Sequence[float] | np.ndarray,
                    bounds_upper: Sequence[float] | np.ndarray, stamp: float,
                    point_slack_m: float, **kwargs: object) -> Scene:
        """An occupied point cloud (surface samples, each surface point within the slack)."""
        return Scene.create(stamp, bounds_lower, bounds_upper, points=points,
                            point_slack_m=point_slack_m, **kwargs)  # type: ignore[arg-type]

    @staticmethod
    def from_depth(
        depth: np.ndarray,
        camera: CameraModel,
        bounds_lower: Sequence[float] | np.ndarray,
        bounds_upper: Sequence[float] | np.ndarray,
        stamp: float,
        *,
        voxel_m: float = 0.03,
        exclude_spheres: tuple[np.ndarray, np.ndarray] | None = None,
        **kwargs: object,
    ) -> Scene:
        """A depth image [H, W] (metres along the optical axis) from a pinhole camera.

        Valid pixels (finite, > 0) are back-projected to occupied points. A voxel of the known
        region is free only if its centre projects into the image in front of the smallest valid
        depth of the 3x3 pixels around it (by more than its half diagonal); everything else,
        including invalid pixels, the space behind surfaces and outside the view, is unknown.
        `exclude_spheres` (centres [S, 3], radii [S]): the robot's own body, removed from the
        points and marked free (self-filtering).
        """
        camera.validate()
        d = np.array(depth, dtype=np.float64)
        if d.shape != (camera.height, camera.width):
            raise InputError(f"depth: expected [{camera.height}, {camera.width}], got {d.shape}")
        lo = _frozen("bounds_lower", bounds_lower, (3,), 1)
        hi = _frozen("bounds_upper", bounds_upper, (3,), 1)
        if not np.all(lo < hi):
            raise InputError(f"scene.bounds: lower {lo} must be < upper {hi} on every axis")
        res = _positive("voxel_m", voxel_m)
        k = np.asarray(camera.intrinsics, dtype=np.float64)
        fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
        if not (fx > 0 and fy > 0):
            raise InputError("camera.intrinsics: focal lengths must be positive")
        t_wc = np.asarray(camera.world_from_camera, dtype=np.float64)
        valid = np.isfinite(d) & (d > 0)
        excl_c, excl_r = _exclusion(exclude_spheres)

        v, u = np.nonzero(valid)
        z = d[v, u]
        cam_pts = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=-1)  # [P, 3]
        world = cam_pts @ t_wc[:3, :3].T + t_wc[:3, 3]
        keep = np.all((world >= lo) & (world <= hi), axis=-1)
        if excl_c.shape[0]:
            keep &= np.all(np.linalg.norm(world[:, None] - excl_c, axis=-1) > excl_r, axis=-1)
        world = world[keep]
        z_max = float(np.max(z)) if z.size else 0.0
        slack = 0.5 * _SQRT2 * z_max / min(fx, fy)  # half the diagonal pixel footprint

        # Free-space carving: a voxel is free only if seen in front of every nearby surface.
        n = np.ceil((hi - lo) / res).astype(np.intp)
        axes = [lo[i] + (np.arange(n[i]) + 0.5) * res for i in range(3)]
        centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        t_cw = np.linalg.inv(t_wc)
        pc = centres @ t_cw[:3, :3].T + t_cw[:3, 3]
        zc = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uu = np.rint(fx * pc[:, 0] / zc + cx)
            vv = np.rint(fy * pc[:, 1] / zc + cy)
        in_view = (zc > 0) & (uu >= 0) & (uu < camera.width) & (vv >= 0) & (vv < camera.height)
        d_min = ndimage.minimum_filter(np.where(valid, d, 0.0), size=3, mode="constant", cval=0.0)
        ui = np.where(in_view, uu, 0).astype(np.intp)
        vi = np.where(in_view, vv, 0).astype(np.intp)
        half_diag = 0.5 * _SQRT3 * res
        free = in_view & (zc + half_diag < d_min[vi, ui])
        if excl_c.shape[0]:
            free |= np.any(np.linalg.norm(centres[:, None] - excl_c, axis=-1) <= excl_r, axis=-1)
        unknown = ~free.reshape(tuple(n))
        edt = (ndimage.distance_transform_edt(~unknown) * res if unknown.any()
               else np.full(unknown.shape, np.inf))
        edt = np.asarray(edt, dtype=np.float64)
        unknown.setflags(write=False)
        edt.setflags(write=False)
        vox = UnknownVoxels(unknown, lo, res, edt)
        kwargs.setdefault("flat_ground_z", None)  # terrain is not known from one depth image
        return Scene.create(stamp, lo, hi, points=world, point_slack_m=slack, unknown=vox,
                            **kwargs)  # type: ignore[arg-type]


def box_surface_points(lower: np.ndarray, upper: np.ndarray, res: float) -> np.ndarray:
    """Samples on the six faces of a box, every surface point within res/sqrt2 of one. [P, 3]"""
    n = np.maximum(np.ceil((upper - lower) / res).astype(np.intp), 1) + 1
    axes = [np.linspace(lower[i], upper[i], n[i]) for i in range(3)]
    out = []
    for ax in range(3):
        others = [i for i in range(3) if i != ax]
        a, b = np.meshgrid(axes[others[0]], axes[others[1]], indexing="ij")
        for val in (lower[ax], upper[ax]):
            p = np.empty((a.size, 3))
            p[:, ax] = val
            p[:, others[0]] = a.ravel()
            p[:, others[1]] = b.ravel()
            out.append(p)
    return np.unique(np.concatenate(out), axis=0)


def _box_arrays(name: str, boxes: Sequence[tuple[Sequence[float], Sequence[float]]]
                ) -> tuple[np.ndarray, np.ndarray]:
    if len(boxes) == 0:
        z = np.zeros((0, 3))
        z.setflags(write=False)
        return z, z
    lo = _frozen(f"{name}.lower", [b[0] for b in boxes], (3,), 2)
    hi = _frozen(f"{name}.upper", [b[1] for b in boxes], (3,), 2)
    if np.any(lo > hi):
        raise InputError(f"scene.{name}: a box has lower > upper")
    return lo, hi


def _exclusion(spheres: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
    if spheres is None:
        return np.zeros((0, 3)), np.zeros(0)
    c = np.asarray(spheres[0], dtype=np.float64).reshape(-1, 3)
    r = np.asarray(spheres[1], dtype=np.float64).reshape(-1)
    if c.shape[0] != r.shape[0] or not (np.all(np.isfinite(c)) and np.all(np.isfinite(r))):
        raise InputError("exclude_spheres: expected finite centres [S, 3] and radii [S]")
    return c, r
