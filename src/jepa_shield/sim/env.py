"""The simulator seam: what every adapter provides, and the generic step and branch types.

An adapter (Meta-World, robosuite, ...) implements `Env`; `evaluate_branches` executes K
candidate chunks from one exact snapshot on any of them. The registry (`sim/registry.py`) finds
the adapter that runs a suite.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from jepa_shield.types import ACTION_DIM, Observation

if TYPE_CHECKING:  # labels.py imports mujoco; the seam itself must not
    from jepa_shield.sim.labels import StepLabels


class Env(Protocol):
    """A simulator adapter: gymnasium-style stepping plus exact snapshots for branching."""

    dt: float  # control period, s
    max_steps: int

    @property
    def embodiment(self) -> Any: ...

    def reset(self, ep: Any) -> Observation: ...
    def step(self, action: np.ndarray, render: bool | None = None) -> Any: ...
    def snapshot(self) -> Any: ...
    def restore(self, snap: Any) -> None: ...
    def evaluate_branches(self, chunks: np.ndarray, render: bool = False) -> Any: ...
    def close(self) -> None: ...


@dataclass(frozen=True)
class StepResult:
    obs: Observation
    labels: StepLabels
    done: bool
    info: dict[str, Any]


@dataclass(frozen=True)
class BranchOutcome:
    """Realised outcome of K chunks executed from one snapshot (each over its horizon)."""

    collision: np.ndarray  # [K] bool, any collision within the chunk
    stuck: np.ndarray  # [K] bool, any stuck step within the chunk
    success: np.ndarray  # [K] bool, success reached within the chunk
    progress: np.ndarray  # [K] progress at the chunk's last executed step
    steps: np.ndarray  # [K] control steps executed (fewer than H if the episode ended)


def execute_chunk(env: Env, actions: np.ndarray, render: bool | None = None) -> list[StepResult]:
    """Execute a chunk [H, A] on any adapter, step by step; stops early when the episode ends."""
    acts = np.asarray(actions, dtype=np.float64)
    if acts.ndim != 2 or acts.shape[1] != ACTION_DIM:
        raise ValueError(f"actions: expected [H, {ACTION_DIM}], got {acts.shape}")
    results = []
    for a in acts:
        results.append(env.step(a, render=render))
        if results[-1].done:
            break
    return results


def evaluate_branches(env: Env, chunks: np.ndarray, render: bool = False) -> BranchOutcome:
    """Execute each of K chunks [K, H, A] from the adapter's current state (exact snapshot and
    restore between branches); restores it afterwards."""
    chunks = np.asarray(chunks, dtype=np.float64)
    if chunks.ndim != 3:
        raise ValueError(f"chunks: expected [K, H, A], got {chunks.shape}")
    k = chunks.shape[0]
    snap = env.snapshot()
    coll, stuck, succ = (np.zeros(k, dtype=bool) for _ in range(3))
    prog, steps = np.zeros(k), np.zeros(k, dtype=np.int64)
    try:
        for i in range(k):  # physics is sequential: one simulator, one branch at a time
            env.restore(snap)
            res = execute_chunk(env, chunks[i], render=render)
            coll[i] = any(r.labels.collision for r in res)
            stuck[i] = any(r.labels.stuck for r in res)
            succ[i] = any(r.labels.success for r in res)
            prog[i] = res[-1].labels.progress if res else snap.last_labels.progress
            steps[i] = len(res)
    finally:
        env.restore(snap)
    return BranchOutcome(coll, stuck, succ, prog, steps)
