"""Policies as proposers see them: a callable that returns one nominal chunk.

A `Policy` is `(obs, emb, horizon) -> [H, A]` in the shared channel layout (SI units). A
chunking policy (a VLA) returns its chunk directly; a per-step policy (the scripted expert, any
`obs -> [A]` controller) is wrapped in `StepPolicy`, which extends its current action over the
horizon.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.types import ACTION_DIM, GRIPPER, InputError, Observation


class Policy(Protocol):
    def __call__(self, obs: Observation, emb: Embodiment, horizon: int) -> np.ndarray: ...


def fit_horizon(chunk: np.ndarray, horizon: int) -> np.ndarray:
    """A policy chunk [H', A] cut or extended (holding its last action) to [horizon, A]."""
    c = np.asarray(chunk, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != ACTION_DIM or c.shape[0] < 1:
        raise InputError(f"policy chunk: expected [H, {ACTION_DIM}], got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise InputError("policy chunk: contains NaN or inf")
    if c.shape[0] >= horizon:
        return c[:horizon].copy()
    pad = np.repeat(c[-1:], horizon - c.shape[0], axis=0)
    return np.concatenate([c, pad], axis=0)


@dataclass
class StepPolicy:
    """Turns a per-step policy `act(obs) -> [A]` into a chunk policy.

    `mode="hold"` repeats the current action for the whole horizon. `mode="decay"` keeps it for
    `hold_s`, then fades the motion channels to 0 with time constant `decay_s`, keeping the
    gripper command: the way a proportional controller (the scripted experts are P-controllers
    toward a sub-goal) slows down as it arrives, instead of a constant velocity that overshoots
    the sub-goal and, over a 1-2 s horizon, leaves the workspace. Choose `hold_s` >= the executed
    prefix (H_exec x dt) and the executed steps are the policy's action unchanged. "decay" is the
    default: over 1 s chunks of the imperfect expert on 53 Meta-World states (five mw10
    episodes, sawyer j1 range relaxed to the robot's), 45% of "decay" chunks passed the
    prefilter against 19% of "hold" chunks (tests/propose/test_metaworld_slow.py).
    `act` is called once per chunk: a stateful policy (freezes, delayed sub-goals) advances once
    per proposal (wrap it in `CachedPolicy` when several proposers share it).
    """

    act: Callable[[Observation], np.ndarray]
    mode: Literal["hold", "decay"] = "decay"
    hold_s: float = 0.1
    decay_s: float = 0.25

    def __call__(self, obs: Observation, emb: Embodiment, horizon: int) -> np.ndarray:
        a = np.asarray(self.act(obs), dtype=np.float64).reshape(-1)
        if a.shape != (ACTION_DIM,):
            raise InputError(f"step policy action: expected [{ACTION_DIM}], got {a.shape}")
        chunk = np.repeat(a[None], horizon, axis=0)  # [H, A]
        if self.mode == "decay":
            t = np.arange(horizon) * emb.dt  # [H] s since the start of the chunk
            fade = np.exp(-np.maximum(t - self.hold_s, 0.0) / self.decay_s)
            chunk[:, :GRIPPER] *= fade[:, None]
        return chunk


@dataclass(frozen=True)
class ZeroPolicy:
    """Hold still, gripper unchanged at `gripper`: the neutral warm start when no policy exists."""

    gripper: float = 0.0

    def __call__(self, obs: Observation, emb: Embodiment, horizon: int) -> np.ndarray:
        chunk = np.zeros((horizon, ACTION_DIM))
        chunk[:, GRIPPER] = self.gripper
        return chunk


def nominal_chunk(policy: Policy, obs: Observation, emb: Embodiment, horizon: int) -> np.ndarray:
    """[H, A] the policy's chunk at exactly `horizon` steps, dead channels zeroed."""
    chunk = fit_horizon(policy(obs, emb, horizon), horizon)
    return np.where(emb.mask, chunk, 0.0)


class CachedPolicy:
    """Calls the wrapped policy once per observation (and horizon), then replays its chunk.

    In a mixture the sampler, MPPI and CEM all ask for the policy's chunk; a stateful policy (the
    imperfect expert advances its noise and freeze state on every call) must be asked once per
    control step so that every source sees the same nominal chunk. The cache holds the last
    observation object itself, so identity comparison cannot confuse it with a new one.
    """

    def __init__(self, policy: Policy) -> None:
        self.policy = policy
        self._obs: Observation | None = None
        self._chunks: dict[int, np.ndarray] = {}

    def __call__(self, obs: Observation, emb: Embodiment, horizon: int) -> np.ndarray:
        if obs is not self._obs:
            self._obs, self._chunks = obs, {}
        if horizon not in self._chunks:
            self._chunks[horizon] = np.array(self.policy(obs, emb, horizon), dtype=np.float64)
        return self._chunks[horizon].copy()
