"""The certified braking manoeuvre F1 (paper Sec. "Fallback ladder", check c6).

Model (`Dynamics.stopping_model == "constant_decel"`): for the reaction time t_react the robot
keeps its velocity, then it decelerates at the certified constant rate until at rest, so the
stopping distance is d(v) = v t_react + v^2 / (2 a). The discrete profile samples the
continuous velocity at the START of each control step; a decreasing speed sampled that way
travels at least d(v) (a left Riemann sum over-estimates), so checking the discrete manoeuvre
checks a superset of the continuous stop.

Two views of the same stop: `braking_actions` is the robot's motion under a stop command, hold
included, which c6 runs through the forward model; `certified_stop` is the command F1 sends,
which decelerates at once, since the robot adds the reaction time itself. Commanding the hold
as well would spend the reaction time twice, and a stop re-issued at every decision (F1 in a
row, each executing only its first h_exec steps) would never get past it.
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


def _profile(speed: np.ndarray, decel: np.ndarray, t_react: float, t: np.ndarray) -> np.ndarray:
    """The braking profile as a fraction of each speed: v(t) / v with v(t) = max(v - decel
    max(t - t_react, 0), 0), for speeds [K, G] braking at decel [G] -> [K, Hb, G]
    (0 where v = 0)."""
    slow = decel * np.maximum(t - t_react, 0.0)[:, None]  # [Hb, G]
    prof = np.maximum(speed[:, None] - slow, 0.0)  # [K, Hb, G]
    return np.divide(prof, speed[:, None], out=np.zeros_like(prof), where=speed[:, None] > 0)


def _horizon(emb: Embodiment, lin: np.ndarray, yaw: np.ndarray, ee: np.ndarray, dt: float,
             t_react: float) -> int:
    """`braking_horizon` from the speeds [K] and a reaction time."""
    lim = emb.limits
    t_stop = max(
        float(
            np.max(stopping_time(np.maximum(lin, ee), lim.brake_decel_mps2, t_react), initial=0.0)
        ),
        float(np.max(stopping_time(yaw, lim.brake_ang_decel_radps2, t_react), initial=0.0)),
    )
    return math.floor(t_stop / dt) + 2  # the last step starts strictly after t_stop


def braking_horizon(emb: Embodiment, base_twist: np.ndarray, ee_vel: np.ndarray, dt: float) -> int:
    """Steps Hb such that the last command (at (Hb - 1) dt > t_stop) is zero for every candidate."""
    return _horizon(emb, _norm(base_twist[:, :2]), np.abs(base_twist[:, 2]), _norm(ee_vel), dt,
                    emb.limits.reaction_time_s)


def braking_actions(
    emb: Embodiment,
    base_twist: np.ndarray,
    ee_vel: np.ndarray,
    dt: float,
    *,
    gripper: np.ndarray | None = None,
    horizon: int | None = None,
    reaction: bool = True,
) -> np.ndarray:
    """The certified stop from velocities base_twist [K, 3] (base frame), ee_vel [K, 3]
    -> [K, Hb, A].

    Linear base and end-effector speeds brake at `brake_decel_mps2`, base yaw rate at
    `brake_ang_decel_radps2`, each after `reaction_time_s` (the robot's motion, as c6 checks
    it; `reaction=False`: at once, the command F1 sends, which that motion dominates step by
    step); end-effector rotation is commanded to zero; the gripper holds its command (`gripper`
    [K], default 0). Channels that are not live for the embodiment are 0. `horizon` fixes Hb
    (default: `braking_horizon`).
    """
    base_twist = np.asarray(base_twist, dtype=np.float64).reshape(-1, 3)
    ee_vel = np.asarray(ee_vel, dtype=np.float64).reshape(-1, 3)
    k = base_twist.shape[0]
    lim = emb.limits
    t_react = lim.reaction_time_s if reaction else 0.0
    lin, yaw, ee = _norm(base_twist[:, :2]), np.abs(base_twist[:, 2]), _norm(ee_vel)  # [K] speeds
    hb = horizon if horizon is not None else _horizon(emb, lin, yaw, ee, dt, t_react)
    # The motion is sampled at the start of each step (it then covers the continuous stop); the
    # command at the end, the speed to reach by then, so that a stop re-issued after every step
    # still slows down.
    t = (np.arange(hb) + (0 if reaction else 1)) * dt  # [Hb]
    decel = np.array([lim.brake_decel_mps2, lim.brake_ang_decel_radps2, lim.brake_decel_mps2])
    ratio = _profile(
        np.stack([lin, yaw, ee], axis=1), decel, t_react, t
    )  # [K, Hb, 3]: base xy, yaw, tool
    out = np.zeros((k, hb, ACTION_DIM))
    if emb.moves_base:  # each velocity scaled along its own direction
        out[..., 0:2] = base_twist[:, None, :2] * ratio[..., 0:1]
        out[..., 2] = base_twist[:, None, 2] * ratio[..., 1]
    out[..., EE_LINEAR] = ee_vel[:, None, :] * ratio[..., 2:3]
    if gripper is not None:
        out[..., GRIPPER] = np.asarray(gripper, dtype=np.float64).reshape(k)[:, None]
    out[..., ~emb.mask] = 0.0
    return out


def certified_stop(emb: Embodiment, state: RobotState, dt: float) -> np.ndarray:
    """Fallback F1: the stop command from the robot's current velocity -> [Hb, A]. It
    decelerates at once; under the robot's reaction time its motion is the manoeuvre that c6
    certified (`braking_actions`, hold included)."""
    return braking_actions(
        emb, np.asarray(state.base_twist)[None], np.asarray(state.ee_vel)[None], dt,
        gripper=np.array([state.gripper]), reaction=False,
    )[0]
