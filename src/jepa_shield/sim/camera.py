"""Offscreen rendering and the pinhole camera model, shared by the simulator adapters."""

from __future__ import annotations

import mujoco
import numpy as np

from jepa_shield.types import CameraModel


def fast_renderer(model: mujoco.MjModel, size: int) -> mujoco.Renderer:
    """A size x size offscreen renderer with fast settings (measured at 10-20x the
    default frame rate on a CPU renderer: small shadow map, no multisampling, shadows and
    reflections off)."""
    model.vis.quality.shadowsize = 1024
    model.vis.quality.offsamples = 0
    r = mujoco.Renderer(model, size, size)
    r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    return r


def _orient(img: np.ndarray, flip: bool) -> np.ndarray:
    # A 180-degree roll (rows and columns), not a row flip alone: that would mirror the scene
    # and no pinhole camera could have produced it.
    return np.ascontiguousarray(img[::-1, ::-1]) if flip else img


def render_camera(r: mujoco.Renderer, data: mujoco.MjData, cam_id: int, kind: str,
                  flip: bool = False) -> np.ndarray:
    """Camera cam_id now: "rgb" [S, S, 3] uint8, "depth" [S, S] float32 (m) or "segmentation"
    [S, S] int32 geom ids (-1 where no geom); rolled 180 degrees when `flip`."""
    r.update_scene(data, camera=cam_id)
    if kind == "rgb":
        return _orient(r.render(), flip)
    if kind == "depth":
        r.enable_depth_rendering()
        try:
            return _orient(r.render().astype(np.float32), flip)
        finally:
            r.disable_depth_rendering()
    if kind == "segmentation":
        r.enable_segmentation_rendering()
        try:
            seg = r.render()
        finally:
            r.disable_segmentation_rendering()
        ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        return _orient(ids.astype(np.int32), flip)
    raise ValueError(f"render kind must be rgb, depth or segmentation, got {kind!r}")


def pinhole_camera(model: mujoco.MjModel, data: mujoco.MjData, cam_id: int, size: int,
                   flip: bool = False) -> CameraModel:
    """Intrinsics and extrinsics of camera cam_id as rendered (OpenCV convention)."""
    fovy = np.deg2rad(model.cam_fovy[cam_id])
    f = 0.5 * size / np.tan(0.5 * fovy)
    c = 0.5 * (size - 1)  # pixel centres at integer coordinates
    k = np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])
    # MuJoCo cameras look down -z with y up; OpenCV looks down +z with y down.
    r_world_cam = data.cam_xmat[cam_id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    if flip:
        r_world_cam = r_world_cam @ np.diag([-1.0, -1.0, 1.0])
    pose = np.eye(4)
    pose[:3, :3] = r_world_cam
    pose[:3, 3] = data.cam_xpos[cam_id]
    return CameraModel(intrinsics=k, world_from_camera=pose, width=size, height=size)


def backproject(depth: np.ndarray, cam: CameraModel, mask: np.ndarray | None = None) -> np.ndarray:
    """Pixels of a z-depth image [H, W] (m) -> world points [N, 3], OpenCV pinhole model."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    sel = np.ones_like(depth, dtype=bool) if mask is None else mask
    z = depth[sel].astype(np.float64)
    k = cam.intrinsics
    x = (u[sel] - k[0, 2]) / k[0, 0] * z
    y = (v[sel] - k[1, 2]) / k[1, 1] * z
    pts_cam = np.stack([x, y, z], axis=1)  # [N, 3]
    rot, trans = cam.world_from_camera[:3, :3], cam.world_from_camera[:3, 3]
    return pts_cam @ rot.T + trans
