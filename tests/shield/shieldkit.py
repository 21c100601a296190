"""Shared builders for the shield tests: small embodiments and hand-made trajectories.

(Imported by name: pytest puts this directory on sys.path for its test modules.)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jepa_shield.embodiment.spec import Embodiment, parse_embodiment
from jepa_shield.embodiment.trajectory import Trajectory

DT = 0.0625  # exactly representable, so boundary tests are exact in floating point


def base_spec(**over: Any) -> dict[str, Any]:
    """A holonomic test base: one sphere of radius 0.2 at 0.2 m height, square footprint."""
    d: dict[str, Any] = {
        "name": "testbase", "kind": "base", "base_motion": "holonomic", "control": "base_twist",
        "live_channels": ["base_vx", "base_vy", "base_wz"], "dt": DT,
        "geometry": {
            "footprint": [[-0.2, -0.2], [0.2, -0.2], [0.2, 0.2], [-0.2, 0.2]],
            "height": 0.4,
            "spheres": [{"link": "base", "pos": [0.0, 0.0, 0.2], "radius": 0.2}],
        },
        "limits": {
            "base_lin_vel": 2.0, "base_ang_vel": 2.0, "base_lin_acc": 4.0, "base_ang_acc": 4.0,
            "brake_decel_mps2": 2.0, "brake_ang_decel_radps2": 4.0, "reaction_time_s": 0.125,
        },
        "dynamics": {"max_slope_rad": 0.3, "max_step_m": 0.05},
        "sensor_margin_m": 0.0,
    }  # fmt: skip
    d.update(over)
    return d


def legged_spec(**over: Any) -> dict[str, Any]:
    d = base_spec(name="testdog", kind="legged")
    d["geometry"] = dict(
        d["geometry"],
        support_polygon=[[-0.15, -0.1], [0.15, -0.1], [0.15, 0.1], [-0.15, 0.1]],
        base_height_m=0.0,
    )
    d["dynamics"] = {"max_slope_rad": 0.3, "max_step_m": 0.05, "com_height_m": 0.3,
                     "stability_margin_m": 0.02}
    d.update(over)
    return d


def arm_emb(**over: Any) -> Embodiment:
    """A one-joint test arm with exactly representable limits (2 rad/s, 16 rad/s^2)."""
    d: dict[str, Any] = {
        "name": "testarm", "kind": "arm", "control": "ee_twist",
        "live_channels": ["ee_vx", "ee_vy", "ee_vz"], "dt": DT,
        "kinematics": {"joints": [{"name": "j0", "lower": -1.0, "upper": 1.0, "vel_limit": 2.0,
                                   "acc_limit": 16.0}], "ee_offset": [0.3, 0.0, 0.0]},
        "geometry": {"spheres": [{"link": "j0", "pos": [0.3, 0.0, 0.0], "radius": 0.05}]},
        "limits": {"ee_lin_vel": 1.0, "ee_lin_acc": 10.0, "brake_decel_mps2": 2.0,
                   "reaction_time_s": 0.1},
    }  # fmt: skip
    d.update(over)
    return parse_embodiment(d)


def base_emb(**over: Any) -> Embodiment:
    return parse_embodiment(base_spec(**over))


def legged_emb(**over: Any) -> Embodiment:
    return parse_embodiment(legged_spec(**over))


def make_traj(
    spheres: np.ndarray,  # [K, T+1, S, 3]
    radii: np.ndarray | list[float],
    *,
    dt: float = DT,
    base_pose: np.ndarray | None = None,  # [K, T+1, 3]
    base_twist: np.ndarray | None = None,  # [K, T, 3]
    q: np.ndarray | None = None,  # [K, T+1, n]
    qd: np.ndarray | None = None,
    ee_vel: np.ndarray | None = None,
    links: tuple[str, ...] | None = None,
    tracked: np.ndarray | None = None,
) -> Trajectory:
    """A hand-built trajectory; unspecified fields are zero (at rest, at the origin)."""
    spheres = np.asarray(spheres, dtype=np.float64)
    k, t1, s, _ = spheres.shape
    t = t1 - 1
    if q is None:
        q = np.zeros((k, t1, 0))
    return Trajectory(
        dt=dt,
        base_pose=np.zeros((k, t1, 3)) if base_pose is None else np.asarray(base_pose, float),
        base_twist=np.zeros((k, t, 3)) if base_twist is None else np.asarray(base_twist, float),
        base_z=np.zeros((k, t1)),
        q=q,
        qd=(np.diff(q, axis=1) / dt) if qd is None else qd,
        ee_pos=spheres[:, :, 0] if s else np.zeros((k, t1, 3)),
        ee_vel=np.zeros((k, t, 3)) if ee_vel is None else ee_vel,
        spheres=spheres,
        radii=np.asarray(radii, dtype=np.float64),
        sphere_link=links if links is not None else ("base",) * s,
        tracked=np.ones(k, dtype=bool) if tracked is None else tracked,
    )


def line_spheres(start: np.ndarray, end: np.ndarray, steps: int) -> np.ndarray:
    """One sphere moving on a straight line in `steps` steps -> [1, steps+1, 1, 3]."""
    f = np.linspace(0.0, 1.0, steps + 1)[:, None]
    return (np.asarray(start, float) + f * (np.asarray(end, float) - np.asarray(start, float)))[
        None, :, None
    ]
