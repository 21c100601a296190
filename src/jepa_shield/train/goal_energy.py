"""B7's own model: a V-JEPA 2-AC-style predictor (paper Sec. "Baselines", B7).

The same encoder, predictor architecture, data and trainer as the run configuration it is
derived from, less the paper's additions: no embodiment conditioning (no e_rob in AdaLN), no
goal-vector input (V-JEPA 2-AC conditions on actions and proprioception only; its goal is an
image) and no risk heads in the objective (every head term weighs 0, so the loss is the latent
prediction term alone). B7 plans with the goal-latent energy of this predictor; its goal images
come from the success frames of its training episodes (`data/goals.py`).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from jepa_shield.train.trainer import DataDirs, RunConfig, data_dirs, train_from_dir

log = logging.getLogger(__name__)

HEAD_TERMS = ("prog", "coll", "stuck", "fail", "cal", "rank")


def goal_energy_config(cfg: RunConfig) -> RunConfig:
    """`cfg` less the paper's additions: B7's run configuration."""
    model = cfg.model.model_copy(update={"embodiment_conditioning": False, "goal_dim": 0})
    losses = cfg.train.losses
    zero: dict[str, Any] = {k: 0.0 for k in type(losses).model_fields
                            if k in HEAD_TERMS or k.startswith("cand_")}  # fmt: skip
    losses = losses.model_copy(update={**zero, "calibration": "none"})
    train = cfg.train.model_copy(update={"losses": losses})
    return cfg.model_copy(update={"model": model, "train": train})


def train_goal_energy(cfg: RunConfig, data_dir: DataDirs, out_dir: str | Path,
                      resume: bool = True) -> dict[str, Any]:
    """`jepa-shield train-b7`: train B7's predictor with the trainer, then store its goal
    bank (the training split's success frames) beside it."""
    from jepa_shield.data import goals

    cfg = goal_energy_config(cfg)
    summary = train_from_dir(cfg, data_dir, out_dir, resume=resume)
    camera = cfg.train.window.get("camera")
    bank = goals.collect_goals(data_dirs(data_dir), cfg.train.split_seed, camera,
                               cfg.model.context_frames)
    goals.save(out_dir, bank)
    tasks = sorted({g.source["task"] for g in bank})
    log.info("B7 goal bank: %d success frames over %d tasks", len(bank), len(tasks))
    return {**summary, "goals": len(bank), "goal_tasks": tasks}
