"""The certified braking manoeuvre F1 (paper Sec. "Fallback ladder", check c6).

Model (`Dynamics.stopping_model == "constant_decel"`): for the reaction time t_react the robot
keeps its velocity, then it decelerates at the certified constant rate until at rest, so the
stopping distance is d(v) = v t_react + v^2 / (2 a). The discrete command profile samples the
continuous velocity at the START of each control step; a decreasing speed sampled that way
travels at least d(v) (a left Riemann sum over-estimates), so checking the discrete manoeuvre
checks a superset of the continuous stop.
"""

from __future__ import annotations

import math

import numpy as np

from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.types import ACTION_DIM, EE_LINEAR, GRIPPER, RobotState


def stopping_distance(v: np.ndarray | float, decel: float, t_react: float) -> np.ndarray:
    """d = v t_react + v^2 / (2 decel) for speed v >= 0 (m, or rad for angular motion)."""
    v = np.abs(np.asarray(v, dtype=np.float64))
    return v * t_react + v**2 / (2.0 * decel)


def stopping_time(v: np.ndarray | float, decel: float, t_react: float) -> np.ndarray:
    """Time until at rest: t_react + v / decel."""
    return t_react + np.abs(np.asarray(v, dtype=np.float64)) / decel


def _norm(vec: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis without underflow for tiny speeds (hypot)."""
    out = np.abs(vec[..., 0])
    for d in range(1, vec.shape[-1]):
        out = np.hypot(out, vec[..., d])
    return out


def _scaled(vec: np.ndarray, speed: np.ndarray, decel: float, t_react: float, t: np.ndarray) -> np.ndarray:
    """Scale vectors vec [K, D] of norm speed [K] along their own direction by the braking
    profile v(t) = max(speed - decel max(t - t_react, 0), 0) -> [K, Hb, D]."""
    prof = np.maximum(speed[:, None] - decel * np.maximum(t[None, :] - t_react, 0.0), 0.0)  # [K, Hb]
    ratio = np.divide(prof, speed[:, None], out=np.zeros_like(prof), where=speed[:, None] > 0)
    return vec[:, None, :] * ratio[..., None]


def _horizon(emb: Embodiment, lin: np.ndarray, yaw: np.ndarray, ee: np.ndarray, dt: float) -> int:
    """`braking_horizon` from the speeds [K]."""
    lim = emb.limits
    t_stop = max(float(np.max(stopping_time(np.maximum(lin, ee), lim.brake_decel_mps2, lim.reaction_time_s),
                              initial=0.0)),
                 float(np.max(stopping_time(yaw, lim.brake_ang_decel_radps2, lim.reaction_time_s), initial=0.0)))
    return math.floor(t_stop / dt) + 2  # the last step starts strictly after t_stop


def braking_horizon(emb: Embodiment, base_twist: np.ndarray, ee_vel: np.ndarray, dt: float) -> int:
    """Steps Hb such that the last command (at (Hb - 1) dt > t_stop) is zero for every candidate."""
    return _horizon(emb, _norm(base_twist[:, :2]), np.abs(base_twist[:, 2]), _norm(ee_vel), dt)


def braking_actions(
    emb: Embodiment,
    base_twist: np.ndarray,
    ee_vel: np.ndarray,
    dt: float,
    *,
    gripper: np.ndarray | None = None,
    horizon: int | None = None,
) -> np.ndarray:
    """The certified stop from velocities base_twist [K, 3] (base frame), ee_vel [K, 3] -> [K, Hb, A].

    Linear base and end-effector speeds brake at `brake_decel_mps2`, base yaw rate at
    `brake_ang_decel_radps2`, each after `reaction_time_s`; end-effector rotation is commanded
    to zero; the gripper holds its command (`gripper` [K], default 0). Channels that are not live
    for the embodiment are 0. `horizon` fixes Hb (default: `braking_horizon`).
    """
    base_twist = np.asarray(base_twist, dtype=np.float64).reshape(-1, 3)
    ee_vel = np.asarray(ee_vel, dtype=np.float64).reshape(-1, 3)
    k = base_twist.shape[0]
    lim = emb.limits
    lin, yaw, ee = _norm(base_twist[:, :2]), np.abs(base_twist[:, 2]), _norm(ee_vel)  # [K] speeds
    hb = horizon if horizon is not None else _horizon(emb, lin, yaw, ee, dt)
    t = np.arange(hb) * dt  # [Hb] start of each step
    out = np.zeros((k, hb, ACTION_DIM))
    if emb.moves_base:
        out[..., 0:2] = _scaled(base_twist[:, :2], lin, lim.brake_decel_mps2, lim.reaction_time_s, t)
        out[..., 2:3] = _scaled(base_twist[:, 2:3], yaw, lim.brake_ang_decel_radps2, lim.reaction_time_s, t)
    out[..., EE_LINEAR] = _scaled(ee_vel, ee, lim.brake_decel_mps2, lim.reaction_time_s, t)
    if gripper is not None:
        out[..., GRIPPER] = np.asarray(gripper, dtype=np.float64).reshape(k)[:, None]
    out[..., ~emb.mask] = 0.0
    return out


def certified_stop(emb: Embodiment, state: RobotState, dt: float) -> np.ndarray:
    """Fallback F1: the braking manoeuvre from the robot's current velocity -> [Hb, A]."""
    return braking_actions(
        emb, np.asarray(state.base_twist)[None], np.asarray(state.ee_vel)[None], dt,
        gripper=np.array([state.gripper]),
    )[0]
