"""Scripted pick-and-lift expert for the robosuite tasks, a pure function of the observation.

Like Meta-World's experts it reads only the 39-d policy observation (hand, gripper opening,
cube, goal; `RobosuiteEnv.policy_obs`) and returns a normalised action, so `ImperfectExpert`'s
delayed and displaced observations turn into late and wrong sub-goals the same way. Sub-goals,
decided from the geometry alone (no internal state):

1. away from the cube: go to the cruise point above it (`cruise_m` over the cube; over the wall's
   top + `clearance_m` in lift-obstacle, rising in place first while still below that height);
2. above it (xy within `align_m`): descend onto it, gripper open;
3. at grasp height: close;
4. closed on it (near it, the fingers no longer moving between the previous and the current
   frame and not fully open): carry it to the goal.

The commanded tool velocity (a P term towards the sub-goal, capped at the env's speed) changes
from the tool's measured velocity (previous -> current frame) by at most `accel_mps2` per second,
as a smooth learned policy's would: the OSC arm follows it, and the shield's c3 accepts it.

Orientation: an angular-velocity term holds the tool's orientation at reset, turned about the
vertical to the cube's nearest face yaw (the cube's yaw is uniform over the circle), so the
fingers close on faces rather than corners.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


def _yaw_of_quat(q: np.ndarray) -> float:
    w, x, y, z = q
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class LiftExpert:
    ee_speed_mps: float  # the env's |a| = 1 speed
    ang_speed_radps: float
    table_top_m: float
    held_opening: float = 0.9  # below this, with the fingers at rest, they hold something
    still_opening: float = 0.004  # fingers at rest: opening change per control step
    obstacle_top_m: float | None = None  # world z of the wall's top
    dt: float = 0.05  # control period, s
    accel_mps2: float = 4.0  # the expert's tool acceleration bound
    kp: float = 10.0  # 1/s, position gain
    kr: float = 2.0  # 1/s, orientation gain
    max_ang_radps: float = 0.6  # turning from rest within one step stays under the wrist's limits
    cruise_m: float = 0.06
    clearance_m: float = 0.08
    align_m: float = 0.015
    grasp_above_m: float = 0.01  # the grasp point above the cube's centre (the pads still hold)
    grasp_tol_m: float = 0.012
    hold_tol_m: float = 0.03

    @staticmethod
    def for_env(env: Any) -> LiftExpert:
        top = env.spec.obstacle_top_m
        return LiftExpert(
            ee_speed_mps=env.cfg.ee_speed_mps,
            ang_speed_radps=env.cfg.ee_ang_speed_radps,
            dt=env.dt,
            table_top_m=env._table_top,
            obstacle_top_m=None if top is None else env._table_top + top,
        )

    def target(self, o: np.ndarray) -> tuple[np.ndarray, float]:
        """(tool target [3], gripper command) for observation o [39]."""
        hand, opening, goal = o[0:3], float(o[3]), o[36:39]
        cube = o[4:7] + np.array([0.0, 0.0, self.grasp_above_m])
        rel = cube - hand
        dxy = float(np.linalg.norm(rel[:2]))
        still = abs(opening - float(o[21])) < self.still_opening
        if np.linalg.norm(rel) < self.hold_tol_m and opening < self.held_opening and still:
            return goal.copy(), 1.0
        if dxy < self.align_m and abs(rel[2]) < self.grasp_tol_m:
            return hand.copy(), 1.0
        if dxy < self.align_m or (dxy < 2 * self.align_m and hand[2] < cube[2] + self.cruise_m):
            return cube.copy(), -1.0
        cruise = cube[2] + self.cruise_m
        if self.obstacle_top_m is not None:
            cruise = max(cruise, self.obstacle_top_m + self.clearance_m)
            if hand[2] < cruise - 0.03:
                return np.array([hand[0], hand[1], cruise]), -1.0
        return np.array([cube[0], cube[1], cruise]), -1.0

    def act(self, o: np.ndarray, hand_rot: np.ndarray, hand_rot0: np.ndarray) -> np.ndarray:
        """Normalised action [7]: ee linear [3], angular [3] (world frame), gripper."""
        from scipy.spatial.transform import Rotation

        o = np.asarray(o, dtype=np.float64)
        tgt, grip = self.target(o)
        v_want = np.clip(self.kp * (tgt - o[0:3]), -self.ee_speed_mps, self.ee_speed_mps)
        # Accelerate from the tool's measured velocity (previous -> current frame) by at most
        # accel_mps2: the command stays within what the arm (and the shield's c3) can follow.
        v_now = (o[0:3] - o[18:21]) / self.dt
        dv = v_want - v_now
        n = float(np.linalg.norm(dv))
        step = self.accel_mps2 * self.dt
        v = (v_now + dv * min(1.0, step / n) if n > 0 else v_want) / self.ee_speed_mps
        # The nearest yaw that puts the fingers on the cube's faces (period 90 degrees).
        face = (_yaw_of_quat(o[7:11]) + np.pi / 4) % (np.pi / 2) - np.pi / 4
        err = Rotation.from_matrix(_rot_z(face) @ hand_rot0 @ hand_rot.T).as_rotvec()  # world
        w = self.kr * err
        w *= min(1.0, self.max_ang_radps / max(float(np.linalg.norm(w)), 1e-12))
        w /= self.ang_speed_radps
        return np.clip(np.concatenate([v, w, [grip]]), -1.0, 1.0)
