"""One recorded episode and its candidate sets, as plain NumPy arrays.

Row convention (the dataset's time axis is the control step, dt = 1/fps): row t holds the
observation o_t seen *before* acting, the action a_t executed from it, and the labels of the
transition t -> t+1 (collision or stuck during a_t, progress and success after it). So a chunk
a_t..a_{t+H-1} has outcome labels in rows t..t+H-1 ("within (t, t+H]"), and the frame observed
at t+h is row t+h.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jepa_shield.types import ACTION_DIM, decision_relevant


class DatasetError(ValueError):
    """A malformed episode, an inconsistent dataset directory, or an unknown episode/split."""


@dataclass
class CandidateSets:
    """K candidate chunks recorded at M sampled steps, with the outcome each one really had.

    The outcomes come from restoring the simulator snapshot taken at `frame_index` and executing
    each chunk open loop over its horizon.
    """

    frame_index: np.ndarray  # [M] int64, the row at which the set was proposed
    actions: np.ndarray  # [M, K, H, A] float32, shared channel layout
    collision: np.ndarray  # [M, K] bool, any collision within (t, t+H]
    progress: np.ndarray  # [M, K] float32, task progress at t+H (or where the episode ended)
    success: np.ndarray  # [M, K] bool, task success reached within the horizon
    stuck: np.ndarray  # [M, K] bool, stuck within the horizon
    steps: np.ndarray  # [M, K] int64, control steps executed (< H if the episode ended)

    @property
    def n_sets(self) -> int:
        return int(self.frame_index.shape[0])

    def mixed(self, collision_only: bool = False) -> np.ndarray:
        """[M] bool: the set is decision-relevant, some candidates bad within H and some not.

        "Bad" is collision or stuck (collision only with `collision_only`): only at such steps
        can any ranking of the candidates change the outcome.
        """
        return decision_relevant(
            self.collision if collision_only else (self.collision | self.stuck)
        )

    def validate(self) -> None:
        m = self.frame_index.shape[0]
        if (
            self.actions.ndim != 4
            or self.actions.shape[0] != m
            or self.actions.shape[3] != ACTION_DIM
        ):
            raise DatasetError(
                f"candidates.actions: expected [{m}, K, H, {ACTION_DIM}], got {self.actions.shape}"
            )
        k = self.actions.shape[1]
        for name in ("collision", "progress", "success", "stuck", "steps"):
            if getattr(self, name).shape != (m, k):
                raise DatasetError(
                    f"candidates.{name}: expected [{m}, {k}], got {getattr(self, name).shape}"
                )

    @staticmethod
    def empty(k: int, h: int) -> CandidateSets:
        return CandidateSets(
            frame_index=np.zeros(0, np.int64),
            actions=np.zeros((0, k, h, ACTION_DIM), np.float32),
            collision=np.zeros((0, k), bool),
            progress=np.zeros((0, k), np.float32),
            success=np.zeros((0, k), bool),
            stuck=np.zeros((0, k), bool),
            steps=np.zeros((0, k), np.int64),
        )


@dataclass
class Episode:
    """A recorded episode: T control steps of observations, actions and labels."""

    episode_index: int
    task: str
    seed: int
    state: np.ndarray  # [T, d_s] float32
    action: np.ndarray  # [T, A] float32, shared channel layout, SI units
    collision: np.ndarray  # [T] bool
    progress: np.ndarray  # [T] float32 in [0, 1]
    stuck: np.ndarray  # [T] bool
    success: np.ndarray  # [T] bool
    images: dict[str, np.ndarray] = field(default_factory=dict)  # camera -> [T, S, S, 3] uint8
    depth: np.ndarray | None = None  # [T, S, S] float32, metres
    goal: np.ndarray | None = None  # [T, d_g] float32
    candidates: CandidateSets | None = None
    config: dict[str, Any] = field(default_factory=dict)  # perturbation and collection settings
    unlabelled: tuple[str, ...] = ()  # labels no source gave ("collision", ...): zeros, not data

    @property
    def length(self) -> int:
        return int(self.action.shape[0])

    @property
    def succeeded(self) -> bool:
        return bool(self.success.any())

    @property
    def failure(self) -> bool:
        """Episode-level failure label: the episode ended without success."""
        return not self.succeeded

    def validate(self) -> None:
        t = self.length
        if t < 1:
            raise DatasetError(f"episode {self.episode_index}: empty")
        if self.action.shape != (t, ACTION_DIM):
            raise DatasetError(
                f"episode {self.episode_index}: action shape {self.action.shape}, expected ({t}, "
                f"{ACTION_DIM})"
            )
        arrays: dict[str, np.ndarray | None] = {
            "state": self.state, "collision": self.collision, "progress": self.progress,
            "stuck": self.stuck, "success": self.success, "depth": self.depth, "goal": self.goal,
        }  # fmt: skip
        arrays.update({f"images.{c}": v for c, v in self.images.items()})
        for name, arr in arrays.items():
            if arr is not None and arr.shape[0] != t:
                raise DatasetError(
                    f"episode {self.episode_index}: {name} has {arr.shape[0]} rows, expected {t}"
                )
        for name, img in self.images.items():
            if img.ndim != 4 or img.shape[-1] != 3 or img.dtype != np.uint8:
                raise DatasetError(
                    f"episode {self.episode_index}: images.{name} must be [T, H, W, 3] uint8"
                )
        if self.candidates is not None:
            self.candidates.validate()
            if np.any(self.candidates.frame_index >= t) or np.any(self.candidates.frame_index < 0):
                raise DatasetError(
                    f"episode {self.episode_index}: candidate frame_index out of range"
                )

    def equals(self, other: Episode) -> bool:
        """Exact, field-by-field equality (used to check resume and worker-count determinism)."""

        def same(a: Any, b: Any) -> bool:
            if a is None or b is None:
                return a is None and b is None
            return bool(np.array_equal(np.asarray(a), np.asarray(b)))

        fields_equal = all(
            same(getattr(self, f), getattr(other, f))
            for f in (
                "state",
                "action",
                "collision",
                "progress",
                "stuck",
                "success",
                "depth",
                "goal",
            )
        )
        if not fields_equal or self.images.keys() != other.images.keys():
            return False
        if not all(same(self.images[c], other.images[c]) for c in self.images):
            return False
        ca, cb = self.candidates, other.candidates
        if (ca is None) != (cb is None):
            return False
        if ca is not None and cb is not None:
            names = ("frame_index", "actions", "collision", "progress", "success", "stuck", "steps")
            if not all(same(getattr(ca, n), getattr(cb, n)) for n in names):
                return False
        return (self.episode_index, self.task, self.seed) == (
            other.episode_index,
            other.task,
            other.seed,
        )
