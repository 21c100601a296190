"""Fixtures for the proposer tests: embodiments and a small kinematic forward model.

The double integrates the commanded twists exactly (tool point in the world frame, base by
unicycle or holonomic kinematics) and maps the arm's tool-point displacement (in the base frame)
onto its first joints (q_i = q0_i + dp_i), so joint limits are reachable in tests. It is a test
double for the proposer logic only; `test_builtin.py` runs the real forward model when it exists.
"""

from __future__ import annotations

import numpy as np

from jepa_shield.embodiment.spec import Embodiment, parse_embodiment
from jepa_shield.embodiment.trajectory import Trajectory
from jepa_shield.types import EE_LINEAR, Observation, RobotState

ARM_CH = ("ee_vx", "ee_vy", "ee_vz", "gripper")
BASE_CH = ("base_vx", "base_vy", "base_wz")
LIMITS = {"brake_decel_mps2": 2.0, "reaction_time_s": 0.05}


def _slides(n: int, half_range: float = 0.3) -> list[dict]:
    return [
        {"name": f"j{i}", "type": "slide", "lower": -half_range, "upper": half_range,
         "vel_limit": 1.5, "acc_limit": 20.0}
        for i in range(n)
    ]  # fmt: skip


ARM = {
    "name": "test_arm", "kind": "arm", "control": "ee_twist", "live_channels": ARM_CH, "dt": 0.05,
    "kinematics": {"joints": _slides(3), "workspace_lower": (-0.5, 0.2, 0.05),
                   "workspace_upper": (0.5, 0.9, 0.6)},
    "limits": {**LIMITS, "ee_lin_vel": 0.8, "ee_lin_acc": 8.0},
}  # fmt: skip
ARM_ROT = {
    **ARM, "name": "test_arm_rot",
    "live_channels": (*ARM_CH, "ee_wx", "ee_wy", "ee_wz"),
    "limits": {**LIMITS, "ee_lin_vel": 0.8, "ee_lin_acc": 8.0, "ee_ang_vel": 2.0},
}  # fmt: skip
DIFFDRIVE = {
    "name": "test_diffdrive", "kind": "base", "base_motion": "diffdrive", "control": "base_twist",
    "live_channels": ("base_vx", "base_wz"), "dt": 0.1,
    "limits": {**LIMITS, "base_lin_vel": 1.0, "base_ang_vel": 1.5, "base_lin_acc": 1.0,
               "base_ang_acc": 3.0},
}  # fmt: skip
LEGGED = {
    **DIFFDRIVE, "name": "test_legged", "kind": "legged", "base_motion": "holonomic",
    "live_channels": BASE_CH, "dt": 0.02,
}  # fmt: skip
MOBILE = {
    "name": "test_mobile", "kind": "mobile_manipulator", "base_motion": "holonomic",
    "control": "base_and_ee_twist", "live_channels": (*BASE_CH, *ARM_CH), "dt": 0.05,
    "kinematics": {"joints": _slides(3, 0.6), "workspace_lower": (-0.2, -0.6, 0.1),
                   "workspace_upper": (0.9, 0.6, 1.4)},
    "limits": {**LIMITS, "ee_lin_vel": 0.5, "ee_lin_acc": 4.0, "base_lin_vel": 0.6,
               "base_ang_vel": 1.0, "base_lin_acc": 1.0, "base_ang_acc": 2.0},
}  # fmt: skip
SPECS = {d["name"]: d for d in (ARM, ARM_ROT, DIFFDRIVE, LEGGED, MOBILE)}


def embodiment(name: str) -> Embodiment:
    return parse_embodiment(SPECS[name], origin=name)


def start_state(emb: Embodiment) -> RobotState:
    """A state in the middle of the workspace, at rest."""
    n = emb.n_joints
    lo = np.asarray(emb.kinematics.workspace_lower)
    hi = np.asarray(emb.kinematics.workspace_upper)
    boxed = np.isfinite(lo) & np.isfinite(hi)
    ee = np.where(boxed, (np.where(boxed, lo, 0.0) + np.where(boxed, hi, 0.0)) / 2, 0.0)
    return RobotState(
        stamp=0.0, q=np.zeros(n), qd=np.zeros(n), base_pose=np.zeros(3), base_twist=np.zeros(3),
        ee_pos=ee, ee_vel=np.zeros(3),
    )  # fmt: skip


def observation(emb: Embodiment, state: RobotState, goal: np.ndarray | None = None) -> Observation:
    return Observation(state=np.zeros(4), goal=goal, extras={"robot_state": state})


def kinematic_forward(
    emb: Embodiment, state: RobotState, actions: np.ndarray, dt: float
) -> Trajectory:
    """Exact integration of the commanded twists; see the module docstring."""
    k, h, _ = actions.shape
    pose = np.empty((k, h + 1, 3))
    pose[:, 0] = state.base_pose
    twist = actions[..., 0:3] * emb.mask[0:3]
    for t in range(h):
        yaw = pose[:, t, 2]
        c, s = np.cos(yaw), np.sin(yaw)
        vx, vy, wz = twist[:, t, 0], twist[:, t, 1], twist[:, t, 2]
        pose[:, t + 1, 0] = pose[:, t, 0] + (c * vx - s * vy) * dt
        pose[:, t + 1, 1] = pose[:, t, 1] + (s * vx + c * vy) * dt
        pose[:, t + 1, 2] = yaw + wz * dt
    arm = np.concatenate(
        [np.zeros((k, 1, 3)), np.cumsum(actions[..., EE_LINEAR] * dt, axis=1)], axis=1
    )  # [K, H+1, 3] tool-point displacement by the arm, world frame
    base_shift = np.concatenate(
        [pose[..., :2] - state.base_pose[:2], np.zeros((k, h + 1, 1))], axis=-1
    )
    ee = np.asarray(state.ee_pos) + arm + base_shift
    n = emb.n_joints
    q = np.broadcast_to(np.asarray(state.q, dtype=np.float64), (k, h + 1, n)).copy()
    m = min(n, 3)
    q[..., :m] += arm[..., :m]
    base_z = np.full((k, h + 1), state.base_z)
    return Trajectory(
        dt=dt, base_pose=pose, base_twist=twist, base_z=base_z, q=q, qd=np.diff(q, axis=1) / dt,
        ee_pos=ee, ee_vel=np.diff(ee, axis=1) / dt, spheres=ee[:, :, None, :],
        radii=np.array([0.05]), sphere_link=("base",), tracked=np.ones(k, dtype=bool),
    )  # fmt: skip
