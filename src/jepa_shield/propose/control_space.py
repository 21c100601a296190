"""The embodiment's admissible control space U(e_rob) in the shared channel layout.

Proposers emit candidates inside U(e_rob): dead channels exactly 0, speeds within the spec's
velocity limits (linear speeds as vector norms, yaw rate and angular speed as magnitudes), the
gripper command in [-1, 1]. A limit of 0 in the spec on a live channel means "not specified": that
channel is not clipped and its noise scale is 1 (SI unit per second).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.types import ACTION_DIM, BASE_TWIST, EE_ANGULAR, EE_LINEAR, GRIPPER, ActionChunks

_BASE_LIN = slice(0, 2)
_BASE_WZ = 2


def _or_one(x: float) -> float:
    return x if x > 0 else 1.0


def channel_scale(emb: Embodiment) -> np.ndarray:
    """[A] a natural magnitude per channel (its velocity limit), 0 on dead channels."""
    lim = emb.limits
    scale = np.zeros(ACTION_DIM)
    scale[_BASE_LIN] = _or_one(lim.base_lin_vel)
    scale[_BASE_WZ] = _or_one(lim.base_ang_vel)
    scale[EE_LINEAR] = _or_one(lim.ee_lin_vel)
    scale[EE_ANGULAR] = _or_one(lim.ee_ang_vel)
    scale[GRIPPER] = 1.0
    return scale * emb.mask


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """Scale vectors [..., d] down so that their norm is at most `limit` (direction kept)."""
    if limit <= 0:
        return v
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, limit / np.maximum(norm, 1e-12))


def clip_to_limits(actions: np.ndarray, emb: Embodiment) -> np.ndarray:
    """Project actions [..., A] into U(e_rob); dead channels become exactly 0."""
    a = np.array(actions, dtype=np.float64)
    lim = emb.limits
    a[..., _BASE_LIN] = _clip_norm(a[..., _BASE_LIN], lim.base_lin_vel)
    if lim.base_ang_vel > 0:
        a[..., _BASE_WZ] = np.clip(a[..., _BASE_WZ], -lim.base_ang_vel, lim.base_ang_vel)
    a[..., EE_LINEAR] = _clip_norm(a[..., EE_LINEAR], lim.ee_lin_vel)
    a[..., EE_ANGULAR] = _clip_norm(a[..., EE_ANGULAR], lim.ee_ang_vel)
    a[..., GRIPPER] = np.clip(a[..., GRIPPER], -1.0, 1.0)
    return mask_dead(a, emb)


def mask_dead(actions: np.ndarray, emb: Embodiment) -> np.ndarray:
    """Zero the channels that are not live for this embodiment (a copy)."""
    return np.where(emb.mask, actions, 0.0)


def chunks(actions: np.ndarray, emb: Embodiment, source: str | Sequence[str]) -> ActionChunks:
    """Wrap [K, H, A] actions as `ActionChunks` with one source tag per candidate."""
    a = np.ascontiguousarray(mask_dead(np.asarray(actions, dtype=np.float64), emb))
    tags = (source,) * a.shape[0] if isinstance(source, str) else tuple(source)
    return ActionChunks(actions=a, dt=emb.dt, mask=emb.mask, source=tags)


def correlated_noise(
    rng: np.random.Generator, shape: tuple[int, int, int], smoothing: float
) -> np.ndarray:
    """[K, H, A] unit-variance Gaussian noise, AR(1)-correlated along the horizon.

    e_0 = w_0, e_t = beta e_{t-1} + sqrt(1 - beta^2) w_t keeps every step's marginal at N(0, 1)
    while consecutive steps correlate with beta = `smoothing` in [0, 1): smooth perturbations
    of a chunk rather than per-step jitter the robot cannot follow.
    """
    if not 0.0 <= smoothing < 1.0:
        raise ValueError(f"smoothing must lie in [0, 1), got {smoothing}")
    w = rng.standard_normal(shape)  # [K, H, A]
    e = np.empty_like(w)
    e[:, 0] = w[:, 0]
    gain = np.sqrt(1.0 - smoothing**2)
    for t in range(1, shape[1]):  # over the horizon, vectorised over K
        e[:, t] = smoothing * e[:, t - 1] + gain * w[:, t]
    return e


def previous_command(state_ee_vel: np.ndarray, state_base_twist: np.ndarray) -> np.ndarray:
    """[A] the command the robot is executing now, reconstructed from its measured velocities."""
    a = np.zeros(ACTION_DIM)
    a[BASE_TWIST] = state_base_twist
    a[EE_LINEAR] = state_ee_vel
    return a
