"""Tiny world-model configurations and inputs shared by the world-model tests."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch

from jepa_shield.types import ACTION_DIM, ActionChunks, Observation
from jepa_shield.world_model import WorldModel, WorldModelConfig

EMB_DIM = 4


def tiny_config(**over: object) -> WorldModelConfig:
    base: dict = {
        "encoder": {"kind": "state", "state_token_dim": 4},
        "predictor": {"dim": 16, "depth": 1, "heads": 2, "cond_dim": 16, "dropout": 0.1,
                      "max_blocks": 8},
        "heads": {"hidden": 16, "ensemble": 2, "mc_samples": 2},
        "state_dim": 6,
        "goal_dim": 2,
        "emb_dim": EMB_DIM,
        "context_frames": 2,
        "stride": 10,
    }
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            base[k] = {**base[k], **v}
        else:
            base[k] = v
    return WorldModelConfig.model_validate(base)


def fixed_embedder(emb: object) -> np.ndarray:
    return np.full(EMB_DIM, 0.3, dtype=np.float32)


def make_model(cfg: WorldModelConfig | None = None, seed: int = 0) -> WorldModel:
    torch.manual_seed(seed)
    model = WorldModel(cfg or tiny_config(), trained_embodiments=["sawyer"],
                       embedder=fixed_embedder)
    return model.eval()


def sawyer_like(name: str = "sawyer", dt: float = 0.05) -> SimpleNamespace:
    return SimpleNamespace(name=name, dt=dt)


def observation(cfg: WorldModelConfig, rng: np.random.Generator, size: int = 16) -> Observation:
    return Observation(
        state=rng.normal(size=cfg.state_dim),
        rgb=rng.integers(0, 255, size=(cfg.context_frames, size, size, 3), dtype=np.uint8),
        goal=rng.normal(size=cfg.goal_dim),
    )


def candidates(k: int, h: int, rng: np.random.Generator, dt: float = 0.05) -> ActionChunks:
    mask = np.zeros(ACTION_DIM, dtype=bool)
    mask[3:6] = True
    mask[9] = True
    a = np.zeros((k, h, ACTION_DIM))
    a[..., mask] = rng.uniform(-0.5, 0.5, size=(k, h, int(mask.sum())))
    return ActionChunks(actions=a, dt=dt, mask=mask)


def batch(cfg: WorldModelConfig, b: int = 3, size: int = 16,
          seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    n_h = len(cfg.horizons_s)
    h = max(cfg.horizon_steps(cfg.dt))
    return {
        "frames": torch.rand(b, cfg.context_frames, 3, size, size, generator=g),
        "state": torch.randn(b, cfg.state_dim, generator=g),
        "goal": torch.randn(b, cfg.goal_dim, generator=g),
        "actions": torch.randn(b, h, cfg.action_dim, generator=g),
        "future_frames": torch.rand(b, n_h, 3, size, size, generator=g),
        "future_state": torch.randn(b, n_h, cfg.state_dim, generator=g),
        "emb": torch.randn(b, cfg.emb_dim, generator=g),
        "y_coll": torch.tensor([1.0, 0.0, 0.0][:b] + [0.0] * max(0, b - 3)),
        "y_stuck": torch.zeros(b),
        "y_fail": torch.zeros(b),
        "y_prog": torch.full((b,), 0.5),
    }

