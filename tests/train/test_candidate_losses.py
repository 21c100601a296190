"""Per-candidate outcome terms, the loss mix's ablation switches, the relative EMA schedule."""

from __future__ import annotations

import math

import pytest
import torch

from jepa_shield.train.losses import (
    LossConfig,
    candidate_loss,
    candidate_outcome_loss,
    uses_candidates,
)
from jepa_shield.train.pretrain import PretrainConfig, momentum_schedule, relative_momentum
from jepa_shield.train.trainer import ABLATIONS, run_config_with


def _sets(b: int = 2, k: int = 3) -> dict[str, torch.Tensor]:
    return {
        "cand_coll": torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
        "cand_stuck": torch.zeros(b, k),
        "cand_prog": torch.tensor([[0.2, 0.6, 0.5], [0.3, 0.3, 0.9]]),
        "cand_prog0": torch.tensor([0.1, 0.3]),
    }


def test_outcome_terms_are_small_for_right_predictions_and_large_for_wrong_ones() -> None:
    sets = _sets()
    p_prog = sets["cand_prog"].clamp(1e-4, 1 - 1e-4)
    right = torch.stack(
        [
            torch.logit(p_prog),
            12 * (2 * sets["cand_coll"] - 1),
            -12 * torch.ones(2, 3),
            torch.zeros(2, 3),
        ],
        dim=-1,
    )[None]  # [1, B, K, 4]
    wrong = right.clone()
    wrong[..., 1] = -wrong[..., 1]
    good, bad = (candidate_outcome_loss(x, sets, LossConfig()) for x in (right, wrong))
    assert good["cand_prog"] < 1e-6 and good["cand_coll"] < 1e-3
    assert bad["cand_coll"] > 100 * good["cand_coll"]
    off, high = right.clone(), (p_prog + 0.2).clamp(max=1 - 1e-4)  # every change 0.2 too high
    off[..., 0] = torch.logit(high)
    got = float(candidate_outcome_loss(off, sets, LossConfig())["cand_prog"])
    assert math.isclose(got, float(((high - p_prog) ** 2).mean()), rel_tol=1e-4)


def test_loss_mix_weights_each_term_and_rank_joins_only_when_on() -> None:
    logits = torch.randn(2, 2, 3, 4, requires_grad=True)
    better = torch.zeros(2, 3, 3, dtype=torch.bool)
    better[0, 0, 1] = True
    off = LossConfig()
    assert not uses_candidates(off)
    on = LossConfig(cand_coll=2.0, cand_prog=0.5, rank=0.3)
    total, terms = candidate_loss(logits, _sets(), better, on)
    expected = 2.0 * terms["cand_coll"] + 0.5 * terms["cand_prog"] + 0.3 * terms["rank"]
    assert torch.isclose(total, expected)
    total.backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0
    assert "rank" not in candidate_loss(logits, _sets(), better, LossConfig(cand_coll=1.0))[1]


def test_every_ablation_switch_applies_to_the_reference_preset() -> None:
    base = run_config_with("configs/reference.yaml")
    assert base.model.predictor.residual and base.model.heads.pool == "attention"
    assert uses_candidates(base.train.losses)
    for name in ABLATIONS:
        cfg = run_config_with("configs/reference.yaml", ablations=[name])
        assert cfg != base, name
    cfg = run_config_with("configs/reference.yaml", ablations=["no_cand_heads", "no_rank"])
    assert not uses_candidates(cfg.train.losses)
    cfg = run_config_with("configs/reference.yaml", ablations=["no_residual", "mean_pool"])
    assert not cfg.model.predictor.residual and cfg.model.heads.pool == "mean"


def test_relative_ema_halves_the_targets_memory_at_the_stated_fraction() -> None:
    m = relative_momentum(1000, 0.1)
    assert math.isclose(m**100, 0.5, rel_tol=1e-9)
    ramp = momentum_schedule(100, PretrainConfig())
    assert ramp(0) == pytest.approx(0.996) and ramp(100) == pytest.approx(1.0)
    rel = momentum_schedule(100, PretrainConfig(ema_halflife=0.5))
    assert rel(0) == rel(99) == pytest.approx(0.5 ** (1 / 50))
