"""Synthetic episodes for the dataset tests: random but reproducible from a seed."""

from __future__ import annotations

import numpy as np

from jepa_shield.data.episode import CandidateSets, Episode
from jepa_shield.types import ACTION_DIM

TASKS = ("reach-wall-v3", "push-wall-v3", "door-open-v3")


def make_episode(index: int, length: int | None = None, size: int = 8, k: int = 4, h: int = 5,
                 n_sets: int = 2, seed: int = 0) -> Episode:
    rng = np.random.default_rng([seed, index])
    t = length if length is not None else int(rng.integers(6, 15))
    success = np.zeros(t, bool)
    if index % 2 == 0:
        success[-1] = True
    sets = CandidateSets(
        frame_index=np.sort(rng.choice(t, size=min(n_sets, t), replace=False)).astype(np.int64),
        actions=rng.normal(size=(min(n_sets, t), k, h, ACTION_DIM)).astype(np.float32),
        collision=rng.random((min(n_sets, t), k)) < 0.3,
        progress=rng.random((min(n_sets, t), k)).astype(np.float32),
        success=rng.random((min(n_sets, t), k)) < 0.2,
        stuck=rng.random((min(n_sets, t), k)) < 0.2,
        steps=rng.integers(1, h + 1, size=(min(n_sets, t), k)).astype(np.int64),
    )
    return Episode(
        episode_index=index,
        task=TASKS[index % len(TASKS)],
        seed=1000 + index,
        state=rng.normal(size=(t, 7)).astype(np.float32),
        action=rng.normal(size=(t, ACTION_DIM)).astype(np.float32),
        collision=rng.random(t) < 0.2,
        progress=np.sort(rng.random(t)).astype(np.float32),
        stuck=rng.random(t) < 0.1,
        success=success,
        images={"corner": rng.integers(0, 256, size=(t, size, size, 3), dtype=np.uint8)},
        depth=rng.random((t, size, size)).astype(np.float32),
        goal=rng.normal(size=(t, 3)).astype(np.float32),
        candidates=sets,
        config={"bias": float(rng.normal()), "index": index},
    )
