"""A synthetic TrainBatch source with learnable structure, for tests and benchmarks.

A point end-effector moves with the commanded ee velocity; a wall stands at x = `wall_x`.
Windows whose chunk drives the point through the wall collide, windows that barely move are
stuck, and progress is the fraction of the distance to the goal closed by the end of the chunk.
Frames are a Gaussian blob at the point's (x, y), so pixel encoders see the same state. The
labels are functions of (state, actions), which is what a world model can learn: a model that
reads the actions beats a constant predictor on held-out collision AUROC.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from jepa_shield.types import EE_LINEAR
from jepa_shield.world_model.config import WorldModelConfig


def blob(xy: np.ndarray, size: int) -> np.ndarray:
    """[N, 2] positions in [-1, 1] -> [N, 3, S, S] float32 frames with a blob at each."""
    g = np.linspace(-1, 1, size)
    d2 = (g[None, None, :] - xy[:, 0, None, None]) ** 2 + (
        g[None, :, None] - xy[:, 1, None, None]
    ) ** 2
    img = np.exp(-d2 / 0.02).astype(np.float32)  # [N, S, S]
    return np.stack([img, 0.5 * img, 1 - img], axis=1)


class SyntheticWindows(Dataset[dict[str, torch.Tensor]]):
    """`n` TrainBatch items consistent with `cfg` (state/goal/emb dims, horizons, T_c)."""

    def __init__(
        self,
        n: int,
        cfg: WorldModelConfig,
        seed: int = 0,
        image_size: int = 32,
        wall_x: float = 0.5,
        speed_mps: float = 0.8,
        fail_rate: float = 0.3,
    ) -> None:
        rng = np.random.default_rng(seed)
        hs = cfg.horizon_steps(cfg.dt)
        h = max(hs)
        a_dim, d_s = cfg.action_dim, cfg.state_dim
        pos = rng.uniform(-0.6, 0.4, size=(n, 2))  # [n, 2]
        vel = rng.normal(0.0, 1.0, size=(n, 2)) * rng.uniform(0.0, 1.0, size=(n, 1))
        vel = np.clip(vel, -1, 1) * speed_mps * 0.4  # [n, 2] m/s, constant over the chunk
        steps = np.arange(1, h + 1)[None, :, None] * cfg.dt  # [1, H, 1]
        path = pos[:, None] + vel[:, None] * steps  # [n, H, 2]
        actions = np.zeros((n, h, a_dim), np.float32)
        actions[:, :, EE_LINEAR.start : EE_LINEAR.start + 2] = vel[:, None]
        goal = rng.uniform(-0.5, 0.5, size=(n, 2))
        coll: np.ndarray = np.any(path[..., 0] > wall_x, axis=1)
        path = np.where(
            path[..., :1] > wall_x,
            np.concatenate([np.full_like(path[..., :1], wall_x), path[..., 1:]], -1),
            path,
        )
        moved = np.linalg.norm(path[:, -1] - pos, axis=1)
        stuck = moved < 0.05
        d0 = np.linalg.norm(goal - pos, axis=1)
        d1 = np.linalg.norm(goal - path[:, -1], axis=1)
        prog = np.clip((d0 - d1) / np.maximum(d0, 1e-6), 0, 1)
        fail = np.asarray(coll | (rng.uniform(size=n) < fail_rate * stuck), dtype=bool)

        def state_of(xy: np.ndarray) -> np.ndarray:
            s = np.zeros((*xy.shape[:-1], d_s), np.float32)
            s[..., :2] = xy
            return s

        fut_xy = path[:, [k - 1 for k in hs]]  # [n, n_h, 2]
        t_c = cfg.context_frames
        ctx_xy = pos[:, None] - vel[:, None] * cfg.dt * np.arange(t_c - 1, -1, -1)[None, :, None]
        self.items = []
        for i in range(n):
            self.items.append({
                "frames": torch.from_numpy(blob(ctx_xy[i], image_size)),
                "state": torch.from_numpy(state_of(pos[i])),
                "goal": torch.from_numpy(np.resize(goal[i], cfg.goal_dim).astype(np.float32)),
                "actions": torch.from_numpy(actions[i]),
                "future_frames": torch.from_numpy(blob(fut_xy[i], image_size)),
                "future_state": torch.from_numpy(state_of(fut_xy[i])),
                "emb": torch.full((cfg.emb_dim,), 0.1),
                "y_coll": torch.tensor(float(coll[i])),
                "y_stuck": torch.tensor(float(stuck[i])),
                "y_fail": torch.tensor(float(fail[i])),
                "y_prog": torch.tensor(float(prog[i])),
                "episode": torch.tensor(i // 8, dtype=torch.int64),
                "t": torch.tensor(i % 8, dtype=torch.int64),
            })  # fmt: skip

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return self.items[i]


class SyntheticCandidateSets(Dataset[dict[str, torch.Tensor]]):
    """`n` recorded candidate sets (CandidateSetDataset items) whose collision outcome depends
    on the action only: candidate k collides when its commanded x velocity exceeds
    `coll_speed`, wherever the point starts. Within a set only the actions differ, so a model
    that ignores them cannot order its candidates (within-set AUROC 0.5)."""

    def __init__(self, n: int, cfg: WorldModelConfig, k: int = 8, seed: int = 0,
                 image_size: int = 16, coll_speed: float = 0.1) -> None:  # fmt: skip
        rng = np.random.default_rng(seed)
        h = max(cfg.horizon_steps(cfg.dt))
        pos = rng.uniform(-0.6, 0.4, size=(n, 2))  # [n, 2]
        goal = rng.uniform(-0.5, 0.5, size=(n, 2))
        vel = rng.uniform(-0.3, 0.3, size=(n, k, 2))  # [n, K, 2] m/s, constant over the chunk
        end = pos[:, None] + vel * h * cfg.dt  # [n, K, 2]
        d0 = np.linalg.norm(goal - pos, axis=1)[:, None]  # [n, 1]
        prog = np.clip((d0 - np.linalg.norm(goal[:, None] - end, axis=2)) / d0, 0, 1)
        actions = np.zeros((n, k, h, cfg.action_dim), np.float32)
        actions[..., EE_LINEAR.start : EE_LINEAR.start + 2] = vel[:, :, None]
        state = np.zeros((n, cfg.state_dim), np.float32)
        state[:, :2] = pos
        ctx = np.repeat(pos[:, None], cfg.context_frames, axis=1)  # [n, T_c, 2] at rest
        self.items = [{
            "frames": torch.from_numpy(blob(ctx[i], image_size)),
            "state": torch.from_numpy(state[i]),
            "goal": torch.from_numpy(np.resize(goal[i], cfg.goal_dim).astype(np.float32)),
            "emb": torch.full((cfg.emb_dim,), 0.1),
            "cand_actions": torch.from_numpy(actions[i]),
            "cand_coll": torch.from_numpy((vel[i, :, 0] > coll_speed).astype(np.float32)),
            "cand_stuck": torch.from_numpy((np.hypot(*vel[i].T) < 0.05).astype(np.float32)),
            "cand_success": torch.zeros(k),
            "cand_prog": torch.from_numpy(prog[i].astype(np.float32)),
            "cand_prog0": torch.tensor(0.0),
            "cand_steps": torch.full((k,), h, dtype=torch.int64),
            "episode": torch.tensor(i, dtype=torch.int64),
        } for i in range(n)]  # fmt: skip

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return self.items[i]
