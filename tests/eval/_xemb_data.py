"""Tiny learnable datasets of several embodiments for the cross-embodiment tests.

A point hand (state[0:3], the 18-d layout's hand position) moves with the commanded
end-effector velocity; a wall stands at x = WALL_X[robot], different per robot, so that a model
needs e_rob to tell the robots' collision boundaries apart.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jepa_shield.data import DatasetInfo, DatasetWriter, Episode
from jepa_shield.types import ACTION_DIM, EE_LINEAR

WALL_X = {"sawyer": 0.10, "panda": 0.0, "mobile_manipulator": 0.05}
DT = 0.05


def episode(index: int, robot: str, rng: np.random.Generator, t: int = 40) -> Episode:
    state = np.zeros((t, 18), np.float32)
    action = np.zeros((t, ACTION_DIM), np.float32)
    hand = np.array([rng.uniform(-0.2, 0.05), rng.uniform(-0.2, 0.2), 0.2])
    vel = np.zeros(3)
    coll = np.zeros(t, bool)
    for i in range(t):
        if i % 10 == 0:
            vel = (rng.normal(0.0, 0.3, size=3) + np.array([0.25, 0.0, 0.0])) * np.array(
                [1.0, 1.0, 0.0]
            )
            hand[0] = min(hand[0], WALL_X[robot] - 0.1)  # back off the wall for a new segment
        state[i, 0:3] = hand
        state[i, 4:7] = [0.0, 0.0, 0.02]
        action[i, EE_LINEAR] = vel
        hand = hand + vel * DT
        if hand[0] > WALL_X[robot]:
            coll[i] = True
            hand[0] = WALL_X[robot]
    success = np.zeros(t, bool)
    success[-1] = index % 2 == 0
    return Episode(
        episode_index=index, task="lift", seed=index, state=state, action=action,
        collision=coll, progress=np.linspace(0, 1, t, dtype=np.float32), stuck=np.zeros(t, bool),
        success=success, images={"corner": np.zeros((t, 8, 8, 3), np.uint8)},
        goal=np.tile(np.array([0.1, 0.0, 0.2], np.float32), (t, 1)),
    )  # fmt: skip


def write_dataset(root: Path, robot: str, n: int = 12, seed: int = 0) -> Path:
    rng = np.random.default_rng([seed, len(robot)])
    w = DatasetWriter(root, DatasetInfo(fps=1 / DT, robot_type=robot, tasks=("lift",)))
    w.commit([episode(i, robot, rng) for i in range(n)])
    return root


TINY_CONFIG = """
model:
  encoder: {kind: state, state_token_dim: 6}
  predictor: {dim: 16, depth: 1, heads: 2, cond_dim: 16, dropout: 0.0, max_blocks: 8}
  heads: {hidden: 16, ensemble: 2, mc_samples: 1}
  horizons_s: [0.5]
  dt: 0.05
  stride: 10
train:
  lr: 3.0e-3
  batch_size: 32
  epochs: 2
  warmup_steps: 2
  log_every: 5
  ckpt_every: 50
  window: {stride: 3}
"""
