"""The cheap conservative prefilter (paper Sec. "Candidate Action Generation", last paragraph).

Before the world model spends K rollouts, candidates that are already clearly inadmissible are
dropped: non-finite or non-zero dead channels, commanded speeds above the spec's velocity
limits, joint positions outside their ranges or joint speeds above their limits along the forward
model's predicted trajectory (the shield's c2 / c3 limits, without margins: the prefilter never
drops a candidate for a joint or speed reason the shield would admit), and a tool point leaving
`kinematics.workspace_*` (a box in the base frame; from a state already outside the box, only
moving further out counts). The shield still checks everything that remains.

The prefilter only removes: the result is `cand.select(kept)`, candidates bit-identical and in
their original order. **Empty result:** when every candidate fails, the result has K = 0
(`actions` of shape [0, H, A], `source == ()`); such a set does not pass
`ActionChunks.validate()` on purpose, and the controller must treat `result.k == 0` like an
empty admissible set and go to the fallback ladder (F1 stop, then F3 replan with a wider
proposer). `prefilter_report` gives the per-candidate reasons.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.embodiment.trajectory import Trajectory
from jepa_shield.propose.context import ForwardModel, default_forward, tracks_ee
from jepa_shield.types import EE_ANGULAR, EE_LINEAR, ActionChunks, RobotState

# Slack for floating-point round-off only: the prefilter must not be stricter than the shield.
TOLERANCE = 1e-9


@dataclass(frozen=True)
class PrefilterReport:
    """Per-candidate reasons, each [K] bool (True = violated)."""

    malformed: np.ndarray  # non-finite actions, or non-zero dead channels
    command_speed: np.ndarray  # commanded twist above the spec's velocity limits
    joint_position: np.ndarray  # predicted q outside [lower, upper]
    joint_speed: np.ndarray  # predicted |qd| above vel_limit
    workspace: np.ndarray  # predicted tool point outside the workspace box

    @property
    def keep(self) -> np.ndarray:
        """[K] bool: candidates that pass every test."""
        return ~(
            self.malformed | self.command_speed | self.joint_position | self.joint_speed
            | self.workspace
        )  # fmt: skip


def _over(x: np.ndarray, limit: float) -> np.ndarray:
    """[K] any step with x [K, H] above a specified (> 0) limit."""
    if limit <= 0:
        return np.zeros(x.shape[0], dtype=bool)
    return np.any(x > limit + TOLERANCE, axis=1)


def command_speed_violations(actions: np.ndarray, emb: Embodiment) -> np.ndarray:
    """[K] commanded speeds (norms of the linear parts, |yaw rate|) above their limits."""
    lim = emb.limits
    return (
        _over(np.linalg.norm(actions[..., 0:2], axis=-1), lim.base_lin_vel)
        | _over(np.abs(actions[..., 2]), lim.base_ang_vel)
        | _over(np.linalg.norm(actions[..., EE_LINEAR], axis=-1), lim.ee_lin_vel)
        | _over(np.linalg.norm(actions[..., EE_ANGULAR], axis=-1), lim.ee_ang_vel)
    )  # fmt: skip


def joint_violation_steps(traj: Trajectory, emb: Embodiment) -> tuple[np.ndarray, np.ndarray]:
    """Per step: q outside its range [K, H+1], |qd| above its limit [K, H] (bool)."""
    joints = emb.kinematics.joints
    k, h = traj.k, traj.horizon
    if not joints:
        return np.zeros((k, h + 1), dtype=bool), np.zeros((k, h), dtype=bool)
    lower = np.array([j.lower for j in joints])  # [n]
    upper = np.array([j.upper for j in joints])
    vmax = np.array([j.vel_limit for j in joints])
    q, qd = traj.q, traj.qd  # [K, H+1, n], [K, H, n]
    pos = np.any((q < lower - TOLERANCE) | (q > upper + TOLERANCE), axis=2)
    speed = np.any(np.abs(qd) > vmax + TOLERANCE, axis=2)
    return pos, speed


def joint_violations(traj: Trajectory, emb: Embodiment) -> tuple[np.ndarray, np.ndarray]:
    """([K] position, [K] speed) violations anywhere along the predicted joint trajectory."""
    pos, speed = joint_violation_steps(traj, emb)
    return np.any(pos, axis=1), np.any(speed, axis=1)


def ee_in_base_frame(traj: Trajectory) -> np.ndarray:
    """[K, H+1, 3] the tool point in the (moving) base frame."""
    x, y, yaw = traj.base_pose[..., 0], traj.base_pose[..., 1], traj.base_pose[..., 2]
    d = traj.ee_pos - np.stack([x, y, traj.base_z], axis=-1)  # [K, H+1, 3]
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2]], -1)


def workspace_excess(traj: Trajectory, emb: Embodiment) -> np.ndarray:
    """[K, H+1] how far (m, largest axis) the tool point is outside the workspace box; 0 inside."""
    lower = np.asarray(emb.kinematics.workspace_lower)
    upper = np.asarray(emb.kinematics.workspace_upper)
    if not tracks_ee(emb) or not (np.any(np.isfinite(lower)) or np.any(np.isfinite(upper))):
        return np.zeros((traj.k, traj.horizon + 1))
    p = ee_in_base_frame(traj)
    return np.max(np.maximum(np.maximum(lower - p, p - upper), 0.0), axis=2)


def workspace_violation_steps(traj: Trajectory, emb: Embodiment) -> np.ndarray:
    """[K, H+1] bool: the tool point is further outside the workspace box than it is now.

    From a state inside the box this is the plain box test. From a state already outside (a
    contact pushed the hand below the box), moving back toward the box is allowed and only
    moving further out is a violation, so that recovery candidates survive.
    """
    excess = workspace_excess(traj, emb)
    return excess > excess[:, :1] + TOLERANCE


def workspace_violations(traj: Trajectory, emb: Embodiment) -> np.ndarray:
    """[K] the tool point leaves the workspace box at some predicted step."""
    return np.any(workspace_violation_steps(traj, emb), axis=1)


def prefilter_report(
    cand: ActionChunks,
    emb: Embodiment,
    state: RobotState,
    forward: ForwardModel | None = None,
) -> PrefilterReport:
    """Evaluate every prefilter test on all K candidates (one batched forward rollout)."""
    a = np.asarray(cand.actions, dtype=np.float64)  # [K, H, A]
    k = a.shape[0]
    finite = np.all(np.isfinite(a), axis=(1, 2))
    dead = np.any(a[..., ~emb.mask] != 0, axis=(1, 2))
    malformed = ~finite | dead
    safe = np.where(finite[:, None, None], a, 0.0)
    speed = command_speed_violations(safe, emb) & finite
    q_pos = np.zeros(k, dtype=bool)
    q_speed = np.zeros(k, dtype=bool)
    work = np.zeros(k, dtype=bool)
    rows = np.flatnonzero(finite)
    if rows.size:
        traj = (forward or default_forward())(emb, state, a[rows], cand.dt)
        q_pos[rows], q_speed[rows] = joint_violations(traj, emb)
        work[rows] = workspace_violations(traj, emb)
    return PrefilterReport(malformed, speed, q_pos, q_speed, work)


def prefilter(
    cand: ActionChunks,
    emb: Embodiment,
    state: RobotState,
    forward: ForwardModel | None = None,
) -> ActionChunks:
    """The candidates that pass every test, unchanged and in order; K may become 0 (see above)."""
    if cand.k == 0:
        return cand
    report = prefilter_report(cand, emb, state, forward)
    return cand.select(np.flatnonzero(report.keep))
