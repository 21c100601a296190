"""Tiny run configurations for the training tests."""

from __future__ import annotations

from typing import Any

from jepa_shield.train.trainer import RunConfig


def tiny_run(**train: Any) -> RunConfig:
    model = {
        "encoder": {"kind": "state", "state_token_dim": 4},
        "predictor": {"dim": 32, "depth": 1, "heads": 2, "cond_dim": 32, "dropout": 0.0,
                      "max_blocks": 8},
        "heads": {"hidden": 32, "ensemble": 2, "mc_samples": 1},
        "state_dim": 6, "goal_dim": 2, "emb_dim": 4, "context_frames": 2, "stride": 10,
    }  # fmt: skip
    t = {"lr": 3e-3, "batch_size": 16, "epochs": 2, "warmup_steps": 2, "log_every": 1,
         "ckpt_every": 3, **train}  # fmt: skip
    return RunConfig.model_validate({"model": model, "train": t})
