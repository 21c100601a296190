"""The parameterised skill library (paper Sec. "Candidate Action Generation", skill library).

Arm primitives (tool point, embodiments with live end-effector channels): reach, grasp, press,
pull (open), push, retreat, and rotate where the angular channels are live. Base primitives
(wheeled and legged bases, and the base of a mobile manipulator): go_to, turn, back_off, stop.
Each primitive is a polyline or rate profile with sampled parameters (anchor, direction, stroke,
speed), anchored on the goal position and the reported skill targets (context.py); with no
anchor, targets are explored around the tool point / base. Targets are clamped into the
workspace box. Each candidate's source tag is `skill:<primitive>`.

Primitives are generated batched over all candidates that drew them; the loop runs over the
handful of primitive types, never over candidates.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from jepa_shield.config import config, preset
from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.propose.context import goal_position, robot_state, skill_targets, tracks_ee
from jepa_shield.propose.control_space import channel_scale, chunks, clip_to_limits
from jepa_shield.propose.paths import braking_profile, follow_polyline, signed_profile
from jepa_shield.types import (
    ACTION_DIM,
    BASE_TWIST,
    EE_ANGULAR,
    EE_LINEAR,
    GRIPPER,
    ActionChunks,
    InputError,
    Observation,
    RobotState,
)

OPEN, CLOSE = -1.0, 1.0
_UP = np.array([0.0, 0.0, 1.0])

Range = tuple[float, float]


@config
class SkillConfig:
    horizon: int = 20  # control steps
    speed: Range = (0.3, 0.9)  # fraction of the velocity limit
    acc_fraction: float = 0.8  # of the acceleration limit (<= 0.8: see paths.arc_profile)
    anchor_jitter_m: float = 0.01  # std of the noise added to an anchor
    explore_radius_m: float = 0.15  # tool-point targets when no anchor is known
    explore_base_radius_m: float = 1.0  # base targets when no goal is known
    base_goal_jitter_m: float = 0.1  # std of base targets around the goal
    approach_m: Range = (0.03, 0.08)  # pre-grasp height, standoff before press / push
    press_depth_m: Range = (0.01, 0.05)
    stroke_m: Range = (0.05, 0.20)  # push / pull distance
    retreat_m: Range = (0.05, 0.15)
    pull_spread_rad: float = 0.5  # std of the pull direction around "toward the robot"
    turn_rad: Range = (-1.57, 1.57)
    rotate_rad: Range = (-1.0, 1.0)
    back_off_m: Range = (0.1, 0.5)
    brake_fraction: Range = (0.5, 1.0)  # of the braking deceleration, for stop

    @staticmethod
    def preset(name: str) -> SkillConfig:
        return preset(_SKILL_PRESETS, name, "skill library")


_SKILL_PRESETS = {"default": SkillConfig(), "short": SkillConfig(horizon=10)}


@dataclass(frozen=True)
class SkillContext:
    """What the primitives are computed from at one control step."""

    emb: Embodiment
    state: RobotState
    anchors: np.ndarray  # [M, 3] world frame, possibly empty
    goal: np.ndarray | None  # [3] (tool point) or [2] (base)
    cfg: SkillConfig

    @property
    def horizon(self) -> int:
        return self.cfg.horizon

    @property
    def yaw(self) -> float:
        return float(self.state.base_pose[2])

    def forward_dir(self) -> np.ndarray:
        """[3] the base's heading in the world's horizontal plane."""
        return np.array([np.cos(self.yaw), np.sin(self.yaw), 0.0])

    def acc(self, limit: float) -> float:
        return self.cfg.acc_fraction * limit

    def speeds(self, n: int, limit_scale: float, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(*self.cfg.speed, size=n) * limit_scale


def _uniform(rng: np.random.Generator, r: Range, n: int) -> np.ndarray:
    return rng.uniform(r[0], r[1], size=n)


def _horizontal(angle: np.ndarray) -> np.ndarray:
    """[n, 3] unit vectors in the horizontal plane."""
    return np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=-1)


def _clamp_workspace(p: np.ndarray, ctx: SkillContext) -> np.ndarray:
    """[..., 3] world points clamped into the workspace box (a box in the base frame)."""
    lo = np.asarray(ctx.emb.kinematics.workspace_lower)
    hi = np.asarray(ctx.emb.kinematics.workspace_upper)
    x, y, yaw = ctx.state.base_pose
    origin = np.array([x, y, ctx.state.base_z])
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # base -> world
    local = (p - origin) @ rot  # world -> base
    margin = 1e-6
    return np.clip(local, lo + margin, hi - margin) @ rot.T + origin


def _anchor_points(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """[n, 3] targets: a random anchor plus jitter, or points explored around the tool point."""
    anchors = ctx.anchors
    if ctx.goal is not None and ctx.goal.shape[0] == 3:
        anchors = np.concatenate([anchors, ctx.goal[None]])
    if anchors.shape[0]:
        base = anchors[rng.integers(anchors.shape[0], size=n)]
        return base + rng.normal(0.0, ctx.cfg.anchor_jitter_m, size=(n, 3))
    offset = rng.normal(size=(n, 3))
    offset *= (
        ctx.cfg.explore_radius_m * rng.random((n, 1)) / np.linalg.norm(offset, axis=1)[:, None]
    )
    return np.asarray(ctx.state.ee_pos)[None] + offset


# ------------------------------------------------------------------------------------------
# Arm primitives: polylines for the tool point with a gripper command per segment.
# ------------------------------------------------------------------------------------------
def _polyline_chunk(
    ctx: SkillContext,
    waypoints: np.ndarray,  # [n, W, 3] world
    grip: np.ndarray,  # [n, W] command while driving each segment
    grip_final: np.ndarray,  # [n] command once arrived
    rng: np.random.Generator,
) -> np.ndarray:
    n = waypoints.shape[0]
    lim = ctx.emb.limits
    start = np.broadcast_to(np.asarray(ctx.state.ee_pos, dtype=np.float64), (n, 3))
    vmax = ctx.speeds(n, channel_scale(ctx.emb)[EE_LINEAR][0] or 1.0, rng)
    vel, seg, done = follow_polyline(
        start, _clamp_workspace(waypoints, ctx), vmax, ctx.acc(lim.ee_lin_acc), ctx.emb.dt,
        ctx.horizon,
    )  # fmt: skip
    out = np.zeros((n, ctx.horizon, ACTION_DIM))
    out[..., EE_LINEAR] = vel
    out[..., GRIPPER] = np.where(done, grip_final[:, None], np.take_along_axis(grip, seg, 1))
    return out


def _current_grip(ctx: SkillContext, n: int) -> np.ndarray:
    return np.full(n, float(np.clip(ctx.state.gripper, -1.0, 1.0)))


def reach(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """Move the tool point to a target (optionally hovering above it); gripper unchanged."""
    target = (
        _anchor_points(ctx, n, rng) + _UP * _uniform(rng, (0.0, ctx.cfg.approach_m[1]), n)[:, None]
    )
    g = _current_grip(ctx, n)
    return _polyline_chunk(ctx, target[:, None], g[:, None], g, rng)


def grasp(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """Open, go above the target, descend onto it, close."""
    target = _anchor_points(ctx, n, rng)
    above = target + _UP * _uniform(rng, ctx.cfg.approach_m, n)[:, None]
    way = np.stack([above, target], axis=1)
    return _polyline_chunk(ctx, way, np.full((n, 2), OPEN), np.full(n, CLOSE), rng)


def press(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """Closed gripper: stand off from the target, then press through it (forward or down)."""
    target = _anchor_points(ctx, n, rng)
    down = rng.random(n) < 0.5
    direction = np.where(down[:, None], -_UP, ctx.forward_dir())  # [n, 3]
    approach = target - direction * _uniform(rng, ctx.cfg.approach_m, n)[:, None]
    end = target + direction * _uniform(rng, ctx.cfg.press_depth_m, n)[:, None]
    way = np.stack([approach, end], axis=1)
    return _polyline_chunk(ctx, way, np.full((n, 2), CLOSE), np.full(n, CLOSE), rng)


def pull(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """Go to a handle open, close on it, pull it roughly toward the robot (drawers, doors)."""
    handle = _anchor_points(ctx, n, rng)
    angle = ctx.yaw + np.pi + rng.normal(0.0, ctx.cfg.pull_spread_rad, size=n)
    end = handle + _horizontal(angle) * _uniform(rng, ctx.cfg.stroke_m, n)[:, None]
    way = np.stack([handle, end], axis=1)
    grip = np.stack([np.full(n, OPEN), np.full(n, CLOSE)], axis=1)
    return _polyline_chunk(ctx, way, grip, np.full(n, CLOSE), rng)


def push(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """Closed gripper: get behind an object, push it toward the goal (or a random heading)."""
    obj = _anchor_points(ctx, n, rng)
    angle = rng.uniform(-np.pi, np.pi, size=n)
    direction = _horizontal(angle)
    if ctx.goal is not None and ctx.goal.shape[0] == 3:
        to_goal = (ctx.goal - obj) * np.array([1.0, 1.0, 0.0])
        norm = np.linalg.norm(to_goal, axis=1, keepdims=True)
        toward = norm[:, 0] > 1e-3
        direction[toward] = to_goal[toward] / norm[toward]
    approach = obj - direction * _uniform(rng, ctx.cfg.approach_m, n)[:, None]
    end = obj + direction * _uniform(rng, ctx.cfg.stroke_m, n)[:, None]
    way = np.stack([approach, end], axis=1)
    return _polyline_chunk(ctx, way, np.full((n, 2), CLOSE), np.full(n, CLOSE), rng)


def retreat(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """Release and back away: up and toward the robot base."""
    ee = np.asarray(ctx.state.ee_pos, dtype=np.float64)
    d = _uniform(rng, ctx.cfg.retreat_m, n)[:, None]
    end = ee + _UP * d - ctx.forward_dir() * d * rng.random((n, 1))
    return _polyline_chunk(ctx, end[:, None], np.full((n, 1), OPEN), np.full(n, OPEN), rng)


def rotate(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """Turn the tool about the vertical axis by a sampled angle (knobs, valves)."""
    lim = ctx.emb.limits
    angle = _uniform(rng, ctx.cfg.rotate_rad, n)
    rate = ctx.speeds(n, channel_scale(ctx.emb)[EE_ANGULAR][2] or 1.0, rng)
    acc = ctx.acc(lim.ee_ang_vel / max(ctx.emb.dt, 1e-9)) if lim.ee_ang_vel > 0 else 0.0
    out = np.zeros((n, ctx.horizon, ACTION_DIM))
    out[..., EE_ANGULAR.start + 2] = signed_profile(angle, rate, acc, ctx.emb.dt, ctx.horizon)
    out[..., GRIPPER] = _current_grip(ctx, n)[:, None]
    return out


# ------------------------------------------------------------------------------------------
# Base primitives: planar motion of the base (wheeled or legged).
# ------------------------------------------------------------------------------------------
def _base_targets(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """[n, 2] world xy targets near the goal, or explored around the base."""
    here = np.asarray(ctx.state.base_pose[:2], dtype=np.float64)
    if ctx.goal is not None:
        return ctx.goal[:2] + rng.normal(0.0, ctx.cfg.base_goal_jitter_m, size=(n, 2))
    angle = rng.uniform(-np.pi, np.pi, size=n)
    r = ctx.cfg.explore_base_radius_m * np.sqrt(rng.random(n))
    return here + r[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def go_to(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """Drive to an xy target: turn-and-drive pursuit (diff drive) or a straight line (holonomic)."""
    lim, dt, horizon = ctx.emb.limits, ctx.emb.dt, ctx.horizon
    scale = channel_scale(ctx.emb)
    target = _base_targets(ctx, n, rng)
    vmax = ctx.speeds(n, scale[0] or 1.0, rng)
    out = np.zeros((n, horizon, ACTION_DIM))
    if ctx.emb.base_motion == "holonomic":
        here = np.asarray(ctx.state.base_pose[:2], dtype=np.float64)
        start = np.broadcast_to(np.append(here, 0.0), (n, 3))
        way = np.concatenate([target, np.zeros((n, 1))], axis=1)[:, None]
        vel, _, _ = follow_polyline(start, way, vmax, ctx.acc(lim.base_lin_acc), dt, horizon)
        c, s = np.cos(ctx.yaw), np.sin(ctx.yaw)
        out[..., 0] = c * vel[..., 0] + s * vel[..., 1]  # world -> base frame (no turning)
        out[..., 1] = -s * vel[..., 0] + c * vel[..., 1]
        return out
    wmax = scale[2] or 1.0
    pose = np.broadcast_to(np.asarray(ctx.state.base_pose, dtype=np.float64), (n, 3)).copy()
    v = np.zeros(n)
    acc = ctx.acc(lim.base_lin_acc) or np.inf
    for t in range(horizon):  # unicycle pursuit over the horizon, vectorised over candidates
        delta = target - pose[:, :2]
        dist = np.linalg.norm(delta, axis=1)
        err = np.angle(np.exp(1j * (np.arctan2(delta[:, 1], delta[:, 0]) - pose[:, 2])))
        wz = np.clip(err / max(4 * dt, 1e-9), -wmax, wmax) * (dist > 1e-3)
        arrive = np.sqrt(2.0 * acc * dist) if np.isfinite(acc) else dist / dt
        v_goal = np.minimum(vmax, arrive) * np.clip(np.cos(err), 0.0, 1.0)
        v = np.clip(v_goal, v - acc * dt, v + acc * dt)
        out[:, t, 0], out[:, t, 2] = v, wz
        pose[:, 2] += wz * dt
        pose[:, 0] += v * np.cos(pose[:, 2]) * dt
        pose[:, 1] += v * np.sin(pose[:, 2]) * dt
    return out


def turn(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """Turn in place by a sampled angle."""
    lim = ctx.emb.limits
    rate = ctx.speeds(n, channel_scale(ctx.emb)[2] or 1.0, rng)
    out = np.zeros((n, ctx.horizon, ACTION_DIM))
    angle = _uniform(rng, ctx.cfg.turn_rad, n)
    out[..., 2] = signed_profile(angle, rate, ctx.acc(lim.base_ang_acc), ctx.emb.dt, ctx.horizon)
    return out


def back_off(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """Reverse straight back by a sampled distance (the base's retreat)."""
    lim = ctx.emb.limits
    speed = ctx.speeds(n, channel_scale(ctx.emb)[0] or 1.0, rng)
    dist = -_uniform(rng, ctx.cfg.back_off_m, n)
    out = np.zeros((n, ctx.horizon, ACTION_DIM))
    out[..., 0] = signed_profile(dist, speed, ctx.acc(lim.base_lin_acc), ctx.emb.dt, ctx.horizon)
    return out


def stop(ctx: SkillContext, n: int, rng: np.random.Generator) -> np.ndarray:
    """Brake the current base twist to rest at a sampled fraction of the braking deceleration."""
    lim = ctx.emb.limits
    frac = _uniform(rng, ctx.cfg.brake_fraction, n)
    twist = np.asarray(ctx.state.base_twist, dtype=np.float64)
    out = np.zeros((n, ctx.horizon, ACTION_DIM))
    for i, decel in (
        (0, lim.brake_decel_mps2),
        (1, lim.brake_decel_mps2),
        (2, lim.brake_ang_decel_radps2),
    ):
        out[..., BASE_TWIST.start + i] = braking_profile(
            np.full(n, twist[i]), frac * decel, ctx.emb.dt, ctx.horizon
        )
    return out


Primitive = Callable[[SkillContext, int, np.random.Generator], np.ndarray]
ARM_PRIMITIVES: Mapping[str, Primitive] = MappingProxyType({
    "reach": reach, "grasp": grasp, "press": press, "pull": pull, "push": push, "retreat": retreat,
})  # fmt: skip
BASE_PRIMITIVES: Mapping[str, Primitive] = MappingProxyType({
    "go_to": go_to, "turn": turn, "back_off": back_off, "stop": stop,
})  # fmt: skip


def applicable_primitives(emb: Embodiment) -> dict[str, Primitive]:
    """The primitives this embodiment can execute, in a fixed order."""
    prims: dict[str, Primitive] = {}
    if tracks_ee(emb):
        prims.update(ARM_PRIMITIVES)
        if emb.mask[EE_ANGULAR.start + 2]:
            prims["rotate"] = rotate
    if emb.moves_base and np.any(emb.mask[BASE_TWIST]):
        prims.update(BASE_PRIMITIVES)
    return prims


class SkillLibrary:
    """K candidates, each a primitive drawn uniformly from those applicable, with sampled
    parameters. `primitives` restricts the draw (names from ARM_PRIMITIVES / BASE_PRIMITIVES /
    "rotate")."""

    def __init__(
        self,
        config: SkillConfig | None = None,
        primitives: tuple[str, ...] | None = None,
        name: str = "skill",
    ) -> None:
        self.config = config or SkillConfig()
        self.primitives = primitives
        self.name = name

    def propose(
        self, obs: Observation, emb: Embodiment, k: int, rng: np.random.Generator
    ) -> ActionChunks:
        if k < 1:
            raise InputError(f"k: expected at least one candidate, got {k}")
        prims = applicable_primitives(emb)
        if self.primitives is not None:
            prims = {p: f for p, f in prims.items() if p in self.primitives}
        if not prims:
            raise InputError(f"skill library: no applicable primitive for embodiment {emb.name}")
        ctx = SkillContext(emb, robot_state(obs, emb), skill_targets(obs), goal_position(obs, emb),
                           self.config)  # fmt: skip
        names = list(prims)
        drawn = rng.integers(len(names), size=k)  # [K] primitive per candidate
        out = np.zeros((k, self.config.horizon, ACTION_DIM))
        for i, name in enumerate(names):  # over primitive types, batched over candidates
            rows = np.flatnonzero(drawn == i)
            if rows.size:
                out[rows] = prims[name](ctx, rows.size, rng)
        tags = tuple(f"{self.name}:{names[j]}" for j in drawn)
        return chunks(clip_to_limits(out, emb), emb, tags)
