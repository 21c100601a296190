"""The optimisers' objective: progress toward the goal plus smoothness (lower is better).

    cost_k = w_progress * mean_t ||p_t - g|| + w_terminal * ||p_H - g||           (metres)
           + w_smooth * mean_t ||(a_t - a_{t-1}) / s||^2 + w_effort * mean_t ||a_t / s||^2
           + w_prior * mean_t ||(a_t - a_t^warm) / s||^2
           + w_untracked * [model could not track] + w_limits * (fraction of steps that break a
             joint or workspace limit; graded, so the optimisers can climb back to feasibility)
           + w_clearance * mean_t max(0, clearance_m - min_s (d_s,t - r_s - sensor margin))

p_t is the tracked point of the forward model's trajectory (tool point, or base xy), g the goal
position (context.goal_position), s the channel scales (velocity limits), a_{-1} the command the
robot executes now (from its measured velocities). The gripper channel is excluded from the
action terms: it is a discrete choice the forward model does not see. Only the robot's own state,
goal and model enter: no simulator ground truth. The clearance term needs the shield's scene in
the observation's context (context.scene_of): d_s,t is the scene's clearance of sphere s's
centre after step t, so candidates stay `clearance_m` beyond what c1 requires where they can.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jepa_shield.config import config
from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.embodiment.trajectory import Trajectory
from jepa_shield.propose.context import tracked_point
from jepa_shield.propose.control_space import channel_scale, previous_command
from jepa_shield.propose.prefilter import joint_violation_steps, workspace_violation_steps
from jepa_shield.types import GRIPPER, RobotState


@config
class ObjectiveConfig:
    w_progress: float = 1.0  # per metre of mean distance to the goal
    w_terminal: float = 1.0  # per metre of final distance
    w_smooth: float = 0.05  # per squared normalised action change
    w_effort: float = 0.0
    w_prior: float = 0.01  # stay near the warm start (its semantic region)
    w_untracked: float = 1.0
    w_limits: float = 10.0
    w_clearance: float = 20.0  # per metre of mean shortfall (only with a scene in the context)
    clearance_m: float = 0.03  # wanted clearance beyond c1's requirement


def _normalised(actions: np.ndarray, emb: Embodiment) -> np.ndarray:
    """[..., A] actions divided by channel scales; dead channels and the gripper 0."""
    scale = channel_scale(emb)
    scale[GRIPPER] = 0.0
    live = scale > 0
    return np.where(live, actions / np.where(live, scale, 1.0), 0.0)


def goal_distance(traj: Trajectory, emb: Embodiment, goal: np.ndarray) -> np.ndarray:
    """[K, H] distance of the tracked point to the goal after each step."""
    p = tracked_point(traj, emb)[:, 1:]  # [K, H, d]
    return np.linalg.norm(p - goal, axis=-1)


def objective(
    traj: Trajectory,
    actions: np.ndarray,
    emb: Embodiment,
    state: RobotState,
    goal: np.ndarray | None,
    cfg: ObjectiveConfig,
    warm: np.ndarray | None = None,
    scene: Any = None,
) -> np.ndarray:
    """[K] cost of candidates `actions` [K, H, A] whose predicted trajectory is `traj`."""
    an = _normalised(actions, emb)  # [K, H, A]
    prev = _normalised(previous_command(state.ee_vel, state.base_twist), emb)  # [A]
    steps = np.diff(np.concatenate([np.broadcast_to(prev, an[:, :1].shape), an], axis=1), axis=1)
    cost = cfg.w_smooth * np.mean(np.sum(steps**2, axis=-1), axis=1)
    if cfg.w_effort:
        cost += cfg.w_effort * np.mean(np.sum(an**2, axis=-1), axis=1)
    if warm is not None and cfg.w_prior:
        cost += cfg.w_prior * np.mean(np.sum((an - _normalised(warm, emb)) ** 2, axis=-1), axis=1)
    if goal is not None:
        d = goal_distance(traj, emb, goal)  # [K, H]
        cost += cfg.w_progress * d.mean(axis=1) + cfg.w_terminal * d[:, -1]
    q_pos, q_speed = joint_violation_steps(traj, emb)  # [K, H+1], [K, H]
    broken = (q_pos | workspace_violation_steps(traj, emb))[:, 1:] | q_speed  # [K, H]
    cost += cfg.w_untracked * ~np.asarray(traj.tracked, dtype=bool) + cfg.w_limits * broken.mean(1)
    if scene is not None and cfg.w_clearance and traj.spheres.shape[2]:
        short = clearance_shortfall(traj, emb, scene, cfg.clearance_m)  # [K, H]
        cost += cfg.w_clearance * short.mean(axis=1)
    return cost


def clearance_shortfall(traj: Trajectory, emb: Embodiment, scene: Any,
                        want_m: float) -> np.ndarray:
    """[K, H] how far (m) the closest sphere after each step falls short of c1's requirement
    plus want_m (0 where it does not)."""
    k, t1, s, _ = traj.spheres.shape
    c = scene_clearance(scene, traj.spheres[:, 1:].reshape(-1, 3)).reshape(k, t1 - 1, s)
    gap = c - (np.asarray(traj.radii) + emb.sensor_margin_m)  # [K, H, S]
    return np.maximum(0.0, want_m - np.min(gap, axis=-1))


def scene_clearance(scene: Any, x: np.ndarray) -> np.ndarray:
    """[N] `scene.clearance(x [N, 3])`, through the shield's compiled field where the scene has
    one (the same values, 10-20x faster on the thousands of points an optimiser queries)."""
    from jepa_shield.shield import kernels
    from jepa_shield.shield.checks import scene_primitive_field
    from jepa_shield.shield.scene import Scene

    prim = scene_primitive_field(scene) if isinstance(scene, Scene) else None
    if prim is None:
        return np.asarray(scene.clearance(x), dtype=np.float64)
    return np.asarray(kernels.field_values(np.ascontiguousarray(x, dtype=np.float64), prim))
