"""A fixed-length numeric embedding of e_rob for the learned model (paper Sec. "Problem
Formulation").

The shield reads the spec exactly; the world model reads this vector. Every feature is a spec
number divided by a documented scale (SCALES: a typical magnitude for robots of this library), so
features are of order one; infinite workspace bounds become 0 with a "bounded" flag; joint
features are padded to MAX_JOINTS with a presence mask. Deterministic: identical specs give
bit-identical vectors.
"""

from __future__ import annotations

import numpy as np

from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.types import CHANNELS

KINDS = ("arm", "base", "mobile_manipulator", "legged")
BASE_MOTIONS = ("fixed", "diffdrive", "holonomic")
CONTROLS = ("ee_twist", "base_twist", "base_and_ee_twist")
MAX_JOINTS = 9  # room for a 7-DoF arm plus two extra joints

# Typical magnitudes: feature = value / scale.
SCALES: dict[str, float] = {
    "dt": 0.1,  # s
    "n_joints": 10.0,
    "angle": np.pi,  # rad: joint range bounds
    "joint_vel": 5.0,  # rad/s
    "joint_acc": 50.0,  # rad/s^2 (simulated arms reach 150)
    "joint_torque": 100.0,  # N m
    "base_lin_vel": 2.0,  # m/s
    "base_ang_vel": 4.0,  # rad/s
    "base_lin_acc": 10.0,  # m/s^2
    "base_ang_acc": 10.0,  # rad/s^2
    "ee_lin_vel": 2.0,  # m/s
    "ee_lin_acc": 50.0,  # m/s^2 (simulated arms reach 100)
    "ee_ang_vel": 4.0,  # rad/s
    "brake_decel": 5.0,  # m/s^2
    "brake_ang_decel": 5.0,  # rad/s^2
    "reaction_time": 0.2,  # s
    "slope": np.pi / 4,  # rad
    "step": 0.2,  # m
    "length": 1.0,  # m: footprint, height, reach, workspace
    "radius": 0.1,  # m: collision spheres
    "n_spheres": 50.0,
    "margin": 0.1,  # m: sensor and stability margins
}

_FIXED_FEATURES = (
    len(KINDS) + len(BASE_MOTIONS) + len(CONTROLS) + len(CHANNELS)
    + 2  # dt, n_joints
    + 7 * MAX_JOINTS  # present, hinge, lower, upper, vel, acc, torque
    + 13  # limits
    + 4  # slope, step, com height, stability margin
    + 10  # footprint extent (2), support extent (2), height, base height, spheres (2),
          # reach, sensor
    + 7  # workspace lower/upper (6) + bounded flag
)  # fmt: skip
EMBEDDING_DIM: int = _FIXED_FEATURES


def _one_hot(value: str, options: tuple[str, ...]) -> list[float]:
    return [1.0 if value == o else 0.0 for o in options]


def _extent(polygon: tuple[tuple[float, float], ...]) -> list[float]:
    """Length and width of a polygon's bounding box (0, 0 if empty)."""
    if not polygon:
        return [0.0, 0.0]
    p = np.asarray(polygon, dtype=np.float64)
    return list((p.max(0) - p.min(0)) / SCALES["length"])


def _joint_block(emb: Embodiment) -> list[float]:
    rows = np.zeros((MAX_JOINTS, 7))
    for i, j in enumerate(emb.kinematics.joints[:MAX_JOINTS]):
        unit = SCALES["angle"] if j.type == "hinge" else SCALES["length"]
        rows[i] = (
            1.0,
            1.0 if j.type == "hinge" else 0.0,
            j.lower / unit,
            j.upper / unit,
            j.vel_limit / SCALES["joint_vel"],
            j.acc_limit / SCALES["joint_acc"],
            (j.torque_limit or 0.0) / SCALES["joint_torque"],
        )
    return list(rows.T.reshape(-1))  # grouped by feature, so joint i is in the same slot


def _reach(emb: Embodiment) -> float:
    """Upper bound of the tool's distance from the arm mount: sum of link offsets (m)."""
    kin = emb.kinematics
    links = sum(float(np.linalg.norm(j.parent_pos)) for j in kin.joints[1:])
    return links + float(np.linalg.norm(kin.ee_offset)) if kin.joints else 0.0


def embed(emb: Embodiment) -> np.ndarray:
    """The embodiment's feature vector: [EMBEDDING_DIM] float32."""
    lim, dyn, geo, kin = emb.limits, emb.dynamics, emb.geometry, emb.kinematics
    s = SCALES
    ws = np.concatenate([np.asarray(kin.workspace_lower), np.asarray(kin.workspace_upper)])
    bounded = bool(np.all(np.isfinite(ws)))
    radii = [sp.radius for sp in geo.spheres]
    feats: list[float] = [
        *_one_hot(emb.kind, KINDS),
        *_one_hot(emb.base_motion, BASE_MOTIONS),
        *_one_hot(emb.control, CONTROLS),
        *(float(m) for m in emb.mask),
        emb.dt / s["dt"],
        emb.n_joints / s["n_joints"],
        *_joint_block(emb),
        lim.base_lin_vel / s["base_lin_vel"],
        lim.base_ang_vel / s["base_ang_vel"],
        lim.base_lin_acc / s["base_lin_acc"],
        lim.base_ang_acc / s["base_ang_acc"],
        lim.ee_lin_vel / s["ee_lin_vel"],
        lim.ee_lin_acc / s["ee_lin_acc"],
        lim.ee_ang_vel / s["ee_ang_vel"],
        lim.brake_decel_mps2 / s["brake_decel"],
        lim.brake_ang_decel_radps2 / s["brake_ang_decel"],
        lim.reaction_time_s / s["reaction_time"],
        # stopping distance from full speed, the quantity c6 actually uses (v t + v^2 / 2a)
        _stop(lim.base_lin_vel, lim.brake_decel_mps2, lim.reaction_time_s) / s["length"],
        _stop(lim.ee_lin_vel, lim.brake_decel_mps2, lim.reaction_time_s) / s["length"],
        float(len(emb.live_channels)) / len(CHANNELS),
        dyn.max_slope_rad / s["slope"],
        dyn.max_step_m / s["step"],
        dyn.com_height_m / s["length"],
        dyn.stability_margin_m / s["margin"],
        *_extent(geo.footprint),
        *_extent(geo.support_polygon),
        geo.height / s["length"],
        geo.base_height_m / s["length"],
        len(radii) / s["n_spheres"],
        (max(radii) if radii else 0.0) / s["radius"],
        _reach(emb) / s["length"],
        emb.sensor_margin_m / s["margin"],
        *(np.where(np.isfinite(ws), ws, 0.0) / s["length"]),
        1.0 if bounded else 0.0,
    ]
    out = np.asarray(feats, dtype=np.float32)
    assert out.shape == (EMBEDDING_DIM,), out.shape  # the layout above and EMBEDDING_DIM agree
    return out


def _stop(v: float, decel: float, t_react: float) -> float:
    return v * t_react + v * v / (2 * decel)
