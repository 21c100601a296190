"""A robot's LeRobot keys mapped to jepa-shield's shared layouts (the mapping file, YAML).

One small file per robot says where the joints, the gripper and the camera are in a LeRobot
dataset recorded on it, what its action means, and where its labels come from (docs/lerobot.md
gives the format with an example). Actions are converted to the shared channel layout
(`types.CHANNELS`) through the embodiment's kinematics:

- `ee_twist`: the listed columns are (vx, vy, vz[, wx, wy, wz]) of the tool, times `scale`.
- `joint_velocity`: qd [n] (rad/s); the tool twist is J(q) qd, J by central differences of the
  forward kinematics at the recorded joint positions q_t.
- `joint_position`: targets q* [n] (rad); the commanded motion over one control period,
  qd = (q*_t - q_t) / dt, then as `joint_velocity`.

Twists are in the robot base frame, which is the world frame of a fixed arm at the origin.
The shared state layout (d_s = 18, Meta-World's) gets the tool position from the forward
kinematics (or from `state.ee_position`), the gripper opening in [0, 1], and zeros for objects.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import Field, ValidationError, model_validator

from jepa_shield.config import Strict
from jepa_shield.data.episode import DatasetError
from jepa_shield.types import ACTION_DIM, EE_ANGULAR, EE_LINEAR, GRIPPER

STATE_DIM = 18
LABELS = ("collision", "stuck", "success", "progress")


class Gripper(Strict):
    """A column and its values at fully open and fully closed (mapped linearly, clipped)."""

    index: int = Field(ge=0)
    open: float
    closed: float

    @model_validator(mode="after")
    def _distinct(self) -> Gripper:
        if self.open == self.closed:
            raise ValueError("gripper: open and closed must differ")
        return self

    def fraction_closed(self, column: np.ndarray) -> np.ndarray:
        return np.clip((column - self.open) / (self.closed - self.open), 0.0, 1.0)


class StateMap(Strict):
    key: str = "observation.state"
    joints: tuple[int, ...] = ()  # columns of the joint positions, in the embodiment's order (rad)
    ee_position: tuple[int, int, int] | None = None  # columns of the tool position (m), if recorded
    gripper: Gripper | None = None

    @model_validator(mode="after")
    def _some_position(self) -> StateMap:
        if not self.joints and self.ee_position is None:
            raise ValueError("state: give `joints` or `ee_position`")
        return self


class ActionMap(Strict):
    key: str = "action"
    type: Literal["ee_twist", "joint_velocity", "joint_position"]
    columns: tuple[int, ...]  # the twist's 3 or 6 components, or one per joint
    scale: float = 1.0  # ee_twist only: column units -> m/s and rad/s
    gripper: Gripper | None = None  # command column; open -> -1, closed -> +1


class Labels(Strict):
    """Where each label comes from: "frame:<column>" (per-step, non-zero = true),
    "episode:<column>" (a boolean of meta/episodes, true at the episode's last step),
    "all" / "none" (every episode succeeded / nothing known), or, for progress only,
    "from_success" (a linear ramp to 1 over a successful episode; unknown in a failed one)."""

    success: str = "none"
    progress: str = "from_success"
    collision: str = "none"
    stuck: str = "none"
    function: str | None = None  # "package.module:callable", see docs/lerobot.md


class RobotMapping(Strict):
    embodiment: str  # built-in name or embodiment YAML path
    camera: str | None = None  # image/video feature key; None: the dataset's first
    state: StateMap
    action: ActionMap
    labels: Labels = Labels()

    @staticmethod
    def load(path: str | Path) -> RobotMapping:
        try:
            data = yaml.safe_load(Path(path).read_text())
            return RobotMapping.model_validate(data)
        except (OSError, yaml.YAMLError, ValidationError) as err:
            raise DatasetError(f"mapping file {path}: {err}") from err


def _angular(r1: np.ndarray, r0: np.ndarray) -> np.ndarray:
    """Rotation vectors [N, 3] of r1 r0^T (small rotations: the skew part)."""
    d = np.einsum("nij,nkj->nik", r1, r0)  # [N, 3, 3]
    return 0.5 * np.stack(
        [d[:, 2, 1] - d[:, 1, 2], d[:, 0, 2] - d[:, 2, 0], d[:, 1, 0] - d[:, 0, 1]], axis=1
    )


def joint_to_tool_twist(
    emb: object, q: np.ndarray, qd: np.ndarray, eps: float = 1e-4
) -> np.ndarray:
    """Tool twist [T, 6] (base frame) of joint velocities qd [T, n] at positions q [T, n]."""
    from jepa_shield.embodiment.forward import ee_frame

    p1, r1 = ee_frame(emb, q + eps * qd)  # type: ignore[arg-type]
    p0, r0 = ee_frame(emb, q - eps * qd)  # type: ignore[arg-type]
    return np.concatenate([(p1 - p0) / (2 * eps), _angular(r1, r0) / (2 * eps)], axis=1)


def shared_state(m: RobotMapping, emb: object, state: np.ndarray) -> np.ndarray:
    """[T, d] recorded state -> [T, 18] shared layout (tool position, gripper opening, zeros)."""
    from jepa_shield.embodiment.forward import ee_frame

    out = np.zeros((state.shape[0], STATE_DIM), np.float32)
    if m.state.ee_position is not None:
        out[:, 0:3] = state[:, list(m.state.ee_position)]
    else:
        out[:, 0:3] = ee_frame(emb, joint_positions(m, state))[0]  # type: ignore[arg-type]
    if m.state.gripper is not None:
        out[:, 3] = 1.0 - m.state.gripper.fraction_closed(state[:, m.state.gripper.index])
    return out


def joint_positions(m: RobotMapping, state: np.ndarray) -> np.ndarray:
    return state[:, list(m.state.joints)].astype(np.float64)


def shared_actions(
    m: RobotMapping, emb: object, state: np.ndarray, action: np.ndarray, dt: float
) -> np.ndarray:
    """[T, d_a] recorded actions -> [T, A] shared layout, SI units."""
    a = m.action
    out = np.zeros((action.shape[0], ACTION_DIM), np.float32)
    cols = action[:, list(a.columns)].astype(np.float64)
    if a.type == "ee_twist":
        if len(a.columns) not in (3, 6):
            raise DatasetError(f"mapping: an ee_twist has 3 or 6 columns, got {len(a.columns)}")
        out[:, EE_LINEAR] = a.scale * cols[:, :3]
        if len(a.columns) == 6:
            out[:, EE_ANGULAR] = a.scale * cols[:, 3:]
    else:
        q = joint_positions(m, state)
        if cols.shape[1] != q.shape[1]:
            raise DatasetError(f"mapping: {cols.shape[1]} action columns for {q.shape[1]} joints")
        qd = cols if a.type == "joint_velocity" else (cols - q) / dt
        twist = joint_to_tool_twist(emb, q, qd)  # [T, 6]
        out[:, EE_LINEAR], out[:, EE_ANGULAR] = twist[:, :3], twist[:, 3:]
    if a.gripper is not None:
        out[:, GRIPPER] = 2.0 * a.gripper.fraction_closed(action[:, a.gripper.index]) - 1.0
    return out
