"""How far the simulated tool strays from the path the shield's forward model predicts.

The shield sweeps the predicted states and inflates every sphere by the spec's `sensor_margin_m`,
so that margin must cover where the real tool goes beyond the predicted path: controller lag,
corner cutting, the motion that continues after the last command. `tool_path_deviation` executes
chunks in the simulator from one snapshot each and measures, for every physics frame of the
chunk and of a hold after it, the distance of the simulated tool point to the predicted path
(the polyline through the predicted tool points, the start state included).

Only chunks the model tracks (the shield rejects the others in c2) and during which the
simulator reports no collision count: a blocked tool leaves any kinematic model's path, and
contacts are c1's business, not the forward model's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from jepa_shield.embodiment import forward
from jepa_shield.shield.braking import braking_actions
from jepa_shield.types import GRIPPER


@dataclass(frozen=True)
class Deviation:
    worst_m: float  # largest distance of a simulated tool point to the predicted path
    median_m: float  # of the per-chunk worst distances
    chunks: int  # chunks measured (tracked by the model, collision-free in the simulator)
    skipped: int  # chunks left out: the simulator saw a collision
    untracked: int  # chunks left out: the forward model cannot track them (c2 rejects those)


def distance_to_path(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each point [N, 3] to the polyline path [M, 3] (M >= 1). -> [N]"""
    a, b = path[:-1], path[1:]  # [M-1, 3] segments
    if a.shape[0] == 0:
        return np.linalg.norm(points - path[0], axis=1)
    ab = b - a
    len2 = np.maximum(np.sum(ab * ab, axis=1), 1e-18)
    t = np.clip(np.einsum("nmd,md->nm", points[:, None] - a[None], ab) / len2, 0.0, 1.0)  # [N, M-1]
    closest = a[None] + t[..., None] * ab[None]  # [N, M-1, 3]
    return np.min(np.linalg.norm(points[:, None] - closest, axis=2), axis=1)


def prefix_and_stop(emb: Any, state: Any, chunks: np.ndarray, h_exec: int) -> np.ndarray:
    """What prefix admission certifies, as one command sequence per candidate: the first h_exec
    steps of chunks [K, H, A], then the certified stop that c6 checks from the predicted state at
    h_exec (`braking_actions` from the predicted velocities). -> [K, h_exec + Hb, A]"""
    traj = forward.rollout(emb, state, chunks[:, :h_exec], emb.dt)
    stop = braking_actions(emb, traj.base_twist[:, -1], traj.ee_vel[:, -1], emb.dt,
                           gripper=chunks[:, h_exec - 1, GRIPPER])
    return np.concatenate([chunks[:, :h_exec], stop], axis=1)


def _simulated_tool(env: Any, chunk: np.ndarray, hold_steps: int) -> tuple[np.ndarray, bool]:
    """Tool points [F, 3] at every Meta-World frame of chunk [H, A] then a hold, and whether any
    frame collided. The caller restores the snapshot."""
    from jepa_shield.sim.labels import contact_collision

    hold = np.zeros((hold_steps, chunk.shape[1]))
    hold[:, GRIPPER] = chunk[-1, GRIPPER]
    points, collided = [], False
    for a in np.concatenate([chunk, hold]):
        a4 = env.to_metaworld(a)
        for _ in range(env.cfg.action_repeat):
            env.env.step(a4)
            points.append(env.robot_state().ee_pos)
            collided |= contact_collision(
                env.model, env.data, env.index, env.cfg.labels.graze_force_n
            )[0]
    return np.array(points), collided


def tool_path_deviation(env: Any, chunks: np.ndarray, use_goal: bool = True,
                        hold_steps: int = 6) -> Deviation:
    """Deviation of the simulated tool from the predicted path, over chunks [K, H, A] each run
    from the env's current state (restored after each). `use_goal=False` rolls out from the tool
    point alone (the controller's committed target ignored)."""
    emb, snap = env.embodiment, env.snapshot()
    worst, skipped, untracked = [], 0, 0
    try:
        for chunk in np.asarray(chunks, dtype=np.float64):
            state = env.robot_state()
            if not use_goal:
                state = replace(state, ee_goal=None)
            traj = forward.rollout(emb, state, chunk[None], emb.dt)
            if not traj.tracked[0]:
                untracked += 1
                continue
            path = traj.ee_pos[0]  # [H+1, 3]
            points, collided = _simulated_tool(env, chunk, hold_steps)
            env.restore(snap)
            if collided:
                skipped += 1
                continue
            worst.append(float(distance_to_path(points, path).max()))
    finally:
        env.restore(snap)
    w = np.array(worst) if worst else np.full(1, np.nan)
    return Deviation(float(w.max()), float(np.median(w)), len(worst), skipped,
                     untracked)
