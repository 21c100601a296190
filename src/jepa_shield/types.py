"""The shared protocol: what flows between proposer, world model, shield and controller.

Everything here is plain NumPy data with validated shapes, so that every stage (and every user's
own proposer or scorer) meets the others through the same few types. The shield and the
controller never trust these blindly: `validate()` methods raise `InputError` with a message that
names the field, and the control step turns such errors into inadmissible verdicts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, Protocol, runtime_checkable

import numpy as np

# --------------------------------------------------------------------------------------------
# Action channel layout, shared by every embodiment (docs/architecture.md). All SI: m/s, rad/s.
# --------------------------------------------------------------------------------------------
CHANNELS: tuple[str, ...] = (
    "base_vx", "base_vy", "base_wz",          # base twist, base frame
    "ee_vx", "ee_vy", "ee_vz",                # end-effector linear velocity, world frame
    "ee_wx", "ee_wy", "ee_wz",                # end-effector angular velocity, world frame
    "gripper",                                # command in [-1 open, +1 close]
)  # fmt: skip
ACTION_DIM = len(CHANNELS)
BASE_TWIST = slice(0, 3)
EE_LINEAR = slice(3, 6)
EE_ANGULAR = slice(6, 9)
GRIPPER = 9

# The shield's eight checks, in the paper's order (Eq. "shield").
CHECKS: tuple[str, ...] = (
    "c1_collision", "c2_joint_limits", "c3_vel_acc", "c4_stability",
    "c5_terrain", "c6_stopping", "c7_self_collision", "c8_geofence",
)  # fmt: skip
N_CHECKS = len(CHECKS)


class InputError(ValueError):
    """A malformed input (shape, dtype, NaN, unknown name). The message names the field."""


class ScorerUnavailable(RuntimeError):
    """A scorer has no usable result for this step (late, stale, mismatched, link down).

    The control step degrades to proposer-plus-shield and counts `status`.
    """

    def __init__(self, message: str, status: str = "stale") -> None:
        super().__init__(message)
        self.status = status


def _finite(name: str, x: np.ndarray) -> None:
    if not np.all(np.isfinite(x)):
        raise InputError(f"{name}: contains NaN or inf")


def _shape(name: str, x: np.ndarray, ndim: int) -> None:
    if x.ndim != ndim:
        raise InputError(f"{name}: expected {ndim} dimensions, got shape {x.shape}")


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera: OpenCV convention (x right, y down, z forward), depth in metres."""

    intrinsics: np.ndarray  # [3, 3]
    world_from_camera: np.ndarray  # [4, 4]
    width: int
    height: int

    def validate(self) -> None:
        if np.shape(self.intrinsics) != (3, 3) or np.shape(self.world_from_camera) != (4, 4):
            raise InputError("camera: intrinsics must be [3, 3] and world_from_camera [4, 4]")
        _finite("camera.intrinsics", self.intrinsics)
        _finite("camera.world_from_camera", self.world_from_camera)


@dataclass(frozen=True)
class Observation:
    """o_t = {I_t, D_t, s_t, g} (paper Eq. "obs")."""

    state: np.ndarray  # [d_s] proprioception (and, for the `state` encoder, object state)
    rgb: np.ndarray | None = None  # [T_c, H, W, 3] uint8, oldest frame first
    depth: np.ndarray | None = None  # [T_c, H, W] float32, metres
    goal: np.ndarray | None = None  # [d_g] goal vector (waypoint, goal state)
    instruction: str = ""
    camera: CameraModel | None = None
    stamp: float = 0.0  # seconds
    extras: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        _shape("observation.state", np.asarray(self.state), 1)
        _finite("observation.state", np.asarray(self.state, dtype=np.float64))
        if self.rgb is not None:
            if self.rgb.ndim != 4 or self.rgb.shape[-1] != 3:
                raise InputError(f"observation.rgb: expected [T, H, W, 3], got {self.rgb.shape}")
        if self.depth is not None:
            _shape("observation.depth", self.depth, 3)
            if np.any(np.isnan(self.depth)):
                raise InputError("observation.depth: contains NaN")
        if self.goal is not None:
            _finite("observation.goal", np.asarray(self.goal, dtype=np.float64))


@dataclass(frozen=True)
class RobotState:
    """What the shield and the forward models know about the robot at the start of a chunk.

    Fields that do not apply to an embodiment are empty arrays (an arm has no base twist to
    integrate, but its `base_pose` is still where it is mounted).
    """

    stamp: float  # seconds
    q: np.ndarray  # [n_joints] rad (or m for prismatic joints)
    qd: np.ndarray  # [n_joints] rad/s
    base_pose: np.ndarray  # [3] x, y, yaw in the world frame
    base_twist: np.ndarray  # [3] vx, vy, wz in the base frame
    ee_pos: np.ndarray  # [3] world frame
    ee_vel: np.ndarray  # [3] world frame
    base_z: float = 0.0  # height of the base frame above the world origin
    gripper: float = 0.0
    # [3] world: the tool point the arm's low-level controller is already driving to (Meta-World's
    # mocap target), which the tool reaches after a lag whatever is commanded next; None where
    # the controller holds no goal beyond the current command (the tool point itself).
    ee_goal: np.ndarray | None = None

    def validate(self, n_joints: int) -> None:
        fields = (
            ("state.q", self.q, n_joints),
            ("state.qd", self.qd, n_joints),
            ("state.base_pose", self.base_pose, 3),
            ("state.base_twist", self.base_twist, 3),
            ("state.ee_pos", self.ee_pos, 3),
            ("state.ee_vel", self.ee_vel, 3),
        )
        for name, arr, n in fields:
            if np.shape(arr) != (n,):
                raise InputError(f"{name}: expected shape ({n},), got {np.shape(arr)}")
        values = [np.asarray(arr).astype(np.float64, copy=False) for _, arr, _ in fields]
        if not np.all(np.isfinite(np.concatenate(values))):  # one test; then find the field
            for (name, _, _), v in zip(fields, values, strict=True):
                _finite(name, v)
        if not np.isfinite(self.stamp) or not np.isfinite(self.base_z):
            raise InputError("state.stamp/base_z: not finite")
        if self.ee_goal is not None:
            if np.shape(self.ee_goal) != (3,):
                raise InputError(
                    f"state.ee_goal: expected shape (3,), got {np.shape(self.ee_goal)}"
                )
            _finite("state.ee_goal", np.asarray(self.ee_goal, dtype=np.float64))


@dataclass(frozen=True)
class ActionChunks:
    """K candidate chunks of H steps in the shared channel layout (paper Eq. "candidates")."""

    actions: np.ndarray  # [K, H, A] float64, SI units
    dt: float  # control period, seconds
    mask: np.ndarray  # [A] bool, which channels are live for this embodiment
    set_id: int = 0  # identifies this candidate set (edge rankings are matched on it)
    source: tuple[str, ...] = ()  # [K] proposer that produced each candidate, or empty

    @property
    def k(self) -> int:
        return int(self.actions.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.actions.shape[1])

    def validate(self) -> None:
        a = np.asarray(self.actions)
        if a.ndim != 3 or a.shape[2] != ACTION_DIM:
            raise InputError(f"candidates.actions: expected [K, H, {ACTION_DIM}], got {a.shape}")
        if a.shape[0] < 1 or a.shape[1] < 1:
            raise InputError(f"candidates.actions: empty set, shape {a.shape}")
        if np.shape(self.mask) != (ACTION_DIM,) or np.asarray(self.mask).dtype != bool:
            raise InputError(f"candidates.mask: expected bool [{ACTION_DIM}]")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise InputError(f"candidates.dt: expected a positive period, got {self.dt}")
        if self.source and len(self.source) != a.shape[0]:
            raise InputError("candidates.source: one entry per candidate expected")

    def select(self, idx: np.ndarray) -> ActionChunks:
        """The sub-set `idx` (indices into K), keeping the set id."""
        src = tuple(self.source[i] for i in idx) if self.source else ()
        return ActionChunks(self.actions[idx], self.dt, self.mask, self.set_id, src)


@dataclass(frozen=True)
class RiskEstimate:
    """r_hat = (p_prog, p_coll, p_stuck, p_fail, u) per candidate (paper Eq. "heads")."""

    p_prog: np.ndarray  # [K] in [0, 1]
    p_coll: np.ndarray  # [K] in [0, 1]
    p_stuck: np.ndarray  # [K] in [0, 1]
    p_fail: np.ndarray  # [K] in [0, 1]
    u: np.ndarray  # [K] >= 0

    def validate(self, k: int) -> None:
        for name in ("p_prog", "p_coll", "p_stuck", "p_fail", "u"):
            v = np.asarray(getattr(self, name))
            if v.shape != (k,):
                raise InputError(f"risk.{name}: expected shape ({k},), got {v.shape}")
            _finite(f"risk.{name}", v.astype(np.float64))
        probs = np.stack([self.p_prog, self.p_coll, self.p_stuck, self.p_fail])
        if np.any(probs < 0) or np.any(probs > 1) or np.any(np.asarray(self.u) < 0):
            raise InputError("risk: probabilities must lie in [0, 1] and u must be >= 0")


@dataclass(frozen=True)
class ShieldVerdict:
    """Per-candidate outcome of C_emb = c1 ∧ … ∧ c8."""

    passed: np.ndarray  # [K, 8] bool
    margin: np.ndarray  # [K, 8] float: distance to each limit (>= 0 passes), SI units of the check
    applicable: np.ndarray  # [8] bool: checks that apply to this embodiment (others pass trivially)
    reasons: tuple[tuple[str, ...], ...]  # [K] reason codes of failed checks

    @property
    def admissible(self) -> np.ndarray:
        return np.all(self.passed, axis=1)  # [K]

    @staticmethod
    def reject_all(k: int, reason: str) -> ShieldVerdict:
        """Fail-closed verdict: every candidate inadmissible, with one reason code."""
        return ShieldVerdict(
            passed=np.zeros((k, N_CHECKS), dtype=bool),
            margin=np.full((k, N_CHECKS), -np.inf),
            applicable=np.ones(N_CHECKS, dtype=bool),
            reasons=tuple((reason,) for _ in range(k)),
        )


def decision_relevant(bad: np.ndarray) -> np.ndarray:
    """Decision relevance, the one definition every report uses: a candidate set [..., K] is
    mixed when some candidates turn out bad (collide or get stuck within the candidates' own
    horizon) and some do not; only there can a ranking change the outcome. -> [...] bool"""
    b = np.asarray(bad, dtype=bool)
    return np.asarray(b.any(axis=-1) & ~b.all(axis=-1))


class Rung(IntEnum):
    """Where the executed action came from: a candidate or a fallback rung (paper Sec. fallback)."""

    CANDIDATE = 0
    F1_STOP = 1
    F2_RECOVER = 2
    F3_REPLAN = 3
    F4_ESCALATE = 4


@dataclass(frozen=True)
class Decision:
    """What one control step decided, and why."""

    rung: Rung
    executed: np.ndarray  # [H_exec, A] the actions sent to the robot
    chosen: int | None  # index into the candidate set, None for fallback manoeuvres
    intervened: bool  # the world model changed the choice from the proposer's preference
    scorer_status: str  # "ok", "skipped", "error", "timeout", "invalid", "stale"
    admissible: np.ndarray  # [K] bool
    scores: np.ndarray | None  # [K] J_k, None when no scorer result was used
    timings_ms: dict[str, float] = field(default_factory=dict)
    reasons: tuple[tuple[str, ...], ...] = ()


# --------------------------------------------------------------------------------------------
# The seams between stages (docs/architecture.md). Any proposer, scorer or transport plugs in here.
# --------------------------------------------------------------------------------------------
@runtime_checkable
class Proposer(Protocol):
    def propose(
        self, obs: Observation, emb: Any, k: int, rng: np.random.Generator
    ) -> ActionChunks: ...


@runtime_checkable
class Scorer(Protocol):
    """The learned world model, a remote ranker, or a test double."""

    def score(self, obs: Observation, cand: ActionChunks, emb: Any) -> RiskEstimate: ...
