"""Action conditioning is learned: on candidate sets whose collision depends on the action only,
the full model orders each set's candidates, the no-action ablation cannot, and shuffling the
actions within each set undoes the full model's ordering."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from _train_helpers import tiny_run

from jepa_shield.calibrate.metrics import within_set_auroc
from jepa_shield.train.candidates import predict_sets
from jepa_shield.train.synthetic import SyntheticCandidateSets, SyntheticWindows
from jepa_shield.train.trainer import fit

STEPS = 80
LOSSES = {"cand_coll": 1.0, "cand_stuck": 0.5, "cand_prog": 0.5, "rank": 0.2, "cal": 0.0}


def _train(tmp: Path, action_conditioning: bool):  # type: ignore[no-untyped-def]
    cfg = tiny_run(epochs=4, max_steps=STEPS, batch_size=8, rank_sets_per_step=32, losses=LOSSES)
    pred = cfg.model.predictor.model_copy(update={"residual": True, "action_validity": True})
    model = cfg.model.model_copy(
        update={"action_conditioning": action_conditioning, "predictor": pred}
    )
    cfg = cfg.model_copy(update={"model": model})
    windows = SyntheticWindows(64, cfg.model, seed=0)
    sets = SyntheticCandidateSets(256, cfg.model, seed=0)
    model, _ = fit(cfg, windows, None, tmp, resume=False, cand_ds=sets)
    return model


def _auroc(pred: dict[str, np.ndarray]) -> float:
    return within_set_auroc(pred["cand_coll"], pred["p_coll"]).mean


def test_full_model_orders_candidates_by_action_and_the_ablation_cannot(tmp_path: Path) -> None:
    full = _train(tmp_path / "full", True)
    blind = _train(tmp_path / "blind", False)
    test = SyntheticCandidateSets(96, full.cfg, seed=1)  # held out: other states and actions
    auc_full = _auroc(predict_sets(full, test))
    auc_blind = _auroc(predict_sets(blind, test))
    assert auc_full > 0.85, auc_full
    assert abs(auc_blind - 0.5) < 0.05, auc_blind  # identical inputs within a set: ties
    # Shuffle the actions among each set's candidates, labels kept: the ordering is lost.
    gen = torch.Generator().manual_seed(0)
    for item in test.items:
        item["cand_actions"] = item["cand_actions"][torch.randperm(8, generator=gen)]
    auc_shuffled = _auroc(predict_sets(full, test))
    assert auc_shuffled < auc_full - 0.25, (auc_full, auc_shuffled)
