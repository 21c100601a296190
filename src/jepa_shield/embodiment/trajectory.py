"""The forward models' output: the state sequence {x_tau} the shield checks (paper Eq. "shield").

Forward models (embodiment/forward.py) turn candidates [K, H, A] into a `Trajectory`; the shield
only ever reads this, never the learned model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """Predicted robot states for K candidates over H steps (index 0 is the current state)."""

    dt: float  # s
    base_pose: np.ndarray  # [K, H+1, 3] x, y, yaw (world)
    base_twist: np.ndarray  # [K, H, 3] vx, vy, wz (base frame), as executed by the model
    base_z: np.ndarray  # [K, H+1] base height (legged: over the heightmap; others constant)
    q: np.ndarray  # [K, H+1, n] joint positions
    qd: np.ndarray  # [K, H, n] joint velocities
    ee_pos: np.ndarray  # [K, H+1, 3] tool point (world)
    ee_vel: np.ndarray  # [K, H, 3]
    spheres: np.ndarray  # [K, H+1, S, 3] collision sphere centres (world)
    radii: np.ndarray  # [S] m
    sphere_link: tuple[str, ...]  # [S] link each sphere belongs to
    tracked: np.ndarray  # [K] bool: the model reproduced the commanded motion (IK converged)

    @property
    def k(self) -> int:
        return int(self.base_pose.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.base_twist.shape[1])

    def prefix(self, h: int) -> Trajectory:
        """The first h steps (states 0..h)."""
        return Trajectory(
            self.dt, self.base_pose[:, : h + 1], self.base_twist[:, :h], self.base_z[:, : h + 1],
            self.q[:, : h + 1], self.qd[:, :h], self.ee_pos[:, : h + 1], self.ee_vel[:, :h],
            self.spheres[:, : h + 1], self.radii, self.sphere_link, self.tracked,
        )  # fmt: skip
