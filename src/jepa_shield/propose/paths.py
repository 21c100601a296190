"""Open-loop motion profiles the skill primitives are built from (batched over candidates).

A primitive is a polyline of waypoints traversed at a trapezoidal speed profile (accelerate at
`acc`, cruise at `vmax`, brake to arrive at rest), turned into per-step velocities. Integrating
the velocities reproduces the sampled positions exactly, so the chunk arrives where the
primitive says it does (in the robot's own kinematic model).
"""

from __future__ import annotations

import numpy as np


def arc_profile(
    length: np.ndarray, vmax: np.ndarray, acc: float, dt: float, horizon: int
) -> np.ndarray:
    """[n, H+1] arc length travelled after each step, from rest; `acc` <= 0 means unlimited.

    Speed changes stay within 1.125 `acc` per step (callers pass a fraction <= 0.8 of the
    acceleration limit, so commands respect the limit).
    """
    n = length.shape[0]
    s = np.zeros((n, horizon + 1))
    v = np.zeros(n)
    for t in range(horizon):  # over the horizon, vectorised over candidates
        remaining = np.maximum(length - s[:, t], 0.0)
        if acc > 0:
            # the largest speed from which steps shrinking by acc*dt still stop within
            # `remaining` (v^2 / 2a + v dt / 2 = remaining): braking stays at ~acc in discrete
            # time (measured at most 1.125 acc, on the final partial step)
            half = 0.5 * acc * dt
            brake = np.sqrt(2.0 * acc * remaining + half * half) - half
            v = np.minimum.reduce([v + acc * dt, vmax, brake])
        else:
            v = np.minimum(vmax, remaining / dt)
        s[:, t + 1] = np.minimum(s[:, t] + v * dt, length)
    return s


def follow_polyline(
    start: np.ndarray,  # [n, 3]
    waypoints: np.ndarray,  # [n, W, 3]
    vmax: np.ndarray,  # [n] m/s
    acc: float,  # m/s^2
    dt: float,
    horizon: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocities [n, H, 3], the segment driven during each step [n, H] (0..W-1) and whether the
    path was already complete at the start of each step [n, H] bool."""
    pts = np.concatenate([start[:, None], waypoints], axis=1)  # [n, W+1, 3]
    seg_len = np.linalg.norm(np.diff(pts, axis=1), axis=-1)  # [n, W]
    cum = np.concatenate([np.zeros((pts.shape[0], 1)), np.cumsum(seg_len, axis=1)], axis=1)
    total = cum[:, -1]  # [n]
    s = arc_profile(total, vmax, acc, dt, horizon)  # [n, H+1]
    w = seg_len.shape[1]
    seg = np.sum(s[:, :, None] > cum[:, None, 1:w], axis=-1)  # [n, H+1] in 0..W-1
    rows = np.arange(pts.shape[0])[:, None]
    frac = (s - cum[rows, seg]) / np.maximum(seg_len[rows, seg], 1e-12)
    pos = pts[rows, seg] + frac[..., None] * (pts[rows, seg + 1] - pts[rows, seg])  # [n, H+1, 3]
    vel = np.diff(pos, axis=1) / dt
    done = s[:, :-1] >= total[:, None] - 1e-12
    return vel, seg[:, 1:], done


def signed_profile(
    amount: np.ndarray, vmax: np.ndarray, acc: float, dt: float, horizon: int
) -> np.ndarray:
    """[n, H] rates that cover the signed `amount` [n] (e.g. a turn angle) from rest."""
    s = arc_profile(np.abs(amount), vmax, acc, dt, horizon)
    return np.sign(amount)[:, None] * np.diff(s, axis=1) / dt


def braking_profile(v0: np.ndarray, decel: np.ndarray, dt: float, horizon: int) -> np.ndarray:
    """[n, H] a rate v0 [n] ramped to 0 at `decel` [n] (> 0), then held at 0."""
    t = (np.arange(horizon) + 1) * dt  # [H]
    mag = np.maximum(np.abs(v0)[:, None] - decel[:, None] * t, 0.0)
    return np.sign(v0)[:, None] * mag
