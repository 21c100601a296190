"""Loss terms of Eq. (total) on hand-computed tiny cases."""

from __future__ import annotations

import math

import pytest
import torch

from jepa_shield.train.losses import (
    LossConfig,
    focal_bce,
    horizon_weights,
    mmce,
    outranks,
    prediction_loss,
    progress_loss,
    rank_loss,
    total_loss,
)


def test_horizon_weights_decay() -> None:
    torch.testing.assert_close(horizon_weights(3, 0.5), torch.tensor([1.0, 0.5, 0.25]))


def test_prediction_loss_hand_case_and_stop_gradient() -> None:
    z_star = torch.zeros(2, 2, 3, 4, requires_grad=True)
    z_hat = torch.zeros(2, 2, 3, 4)
    z_hat[:, 0] = 1.0
    z_hat[:, 1] = 2.0
    z_hat.requires_grad_(True)
    s = torch.zeros(2, 2, 5)
    loss = prediction_loss(z_hat, z_star, s, s, torch.tensor([1.0, 0.5]))
    assert float(loss.detach()) == pytest.approx(1.0 * 1 + 0.5 * 4)
    loss.backward()
    assert z_star.grad is None and z_hat.grad is not None  # the target branch gets no gradient
    s_hat = torch.ones(2, 2, 5)
    with_state = prediction_loss(
        z_hat, z_star, s_hat, s, torch.tensor([1.0, 0.5]), state_weight=2.0
    )
    assert float(with_state.detach()) == pytest.approx(3.0 + 2.0 * (1.0 + 0.5))


def test_prediction_loss_ignores_targets_past_the_episode_end() -> None:
    z_star = torch.zeros(2, 1, 1, 1)
    z_hat = torch.tensor([1.0, 3.0]).reshape(2, 1, 1, 1)
    s = torch.zeros(2, 1, 1)
    valid = torch.tensor([[True], [False]])
    assert float(prediction_loss(z_hat, z_star, s, s, torch.ones(1), valid=valid)) == pytest.approx(
        1.0
    )


def test_focal_bce_hand_values() -> None:
    z, one = torch.zeros(1), torch.ones(1)
    assert float(focal_bce(z, one, gamma=0.0)) == pytest.approx(math.log(2))
    assert float(focal_bce(z, one, gamma=2.0)) == pytest.approx(0.25 * math.log(2))
    assert float(focal_bce(z, one, gamma=2.0, alpha=0.75)) == pytest.approx(0.1875 * math.log(2))
    assert float(focal_bce(z, 0 * one, gamma=2.0, alpha=0.75)) == pytest.approx(
        0.0625 * math.log(2)
    )
    # an easy example (p_t = 0.9) is down-weighted by (1 - 0.9)^2
    lg = torch.tensor([math.log(9.0)])
    assert float(focal_bce(lg, one, gamma=2.0)) == pytest.approx(0.01 * -math.log(0.9), rel=1e-5)


def test_mmce_hand_case() -> None:
    p = torch.tensor([0.8, 0.3], requires_grad=True)
    y = torch.tensor([1.0, 1.0])
    # conf (0.8, 0.7), correct (1, 0), gap (0.2, -0.7), k = exp(-0.1 / 0.4)
    expect = math.sqrt((0.04 + 0.49 + 2 * 0.2 * -0.7 * math.exp(-0.25)) / 4)
    m = mmce(p, y, width=0.4)
    assert float(m.detach()) == pytest.approx(expect, rel=1e-5)
    m.backward()
    assert p.grad is not None and torch.all(p.grad != 0)  # differentiable


def test_mmce_is_small_for_calibrated_and_large_for_overconfident() -> None:
    y = torch.tensor([1.0, 0.0] * 50)
    calibrated = torch.full((100,), 0.5 + 1e-4)  # conf 0.5, correct half the time
    overconfident = torch.where(torch.arange(100) % 4 == 0, 0.99, 0.01)  # 75 % correct at 0.99
    assert float(mmce(calibrated, y)) < 0.01 < float(mmce(overconfident, y))


def test_progress_and_rank_hand_values() -> None:
    assert float(progress_loss(torch.zeros(2), torch.tensor([0.5, 1.0]))) == pytest.approx(0.125)
    better = torch.tensor([[False, True], [False, False]])
    assert float(rank_loss(torch.tensor([0.1, 0.5]), better, 0.1)) == pytest.approx(0.0)
    assert float(rank_loss(torch.tensor([0.3, 0.25]), better, 0.1)) == pytest.approx(0.15)
    assert float(rank_loss(torch.tensor([0.3, 0.25]), ~better & False, 0.1)) == 0.0
    batch = {"y_prog": torch.tensor([0.5, 0.5]), "y_coll": torch.tensor([0.0, 1.0]),
             "y_stuck": torch.zeros(2), "y_fail": torch.zeros(2)}
    assert outranks(batch, (1.0, 0.5, 0.5, 0.5)).tolist() == [[False, True], [False, False]]


def _out_and_batch() -> tuple[dict, dict]:
    g = torch.Generator().manual_seed(0)
    out = {
        "z_hat": torch.randn(4, 3, 2, 2, generator=g),
        "z_star": torch.randn(4, 3, 2, 2, generator=g),
        "s_hat": torch.randn(4, 3, 5, generator=g),
        "s_star": torch.randn(4, 3, 5, generator=g),
        "logits": torch.randn(2, 4, 4, generator=g, requires_grad=True),
    }
    batch = {"y_prog": torch.rand(4, generator=g), "y_coll": torch.tensor([1.0, 0, 0, 1]),
             "y_stuck": torch.tensor([0.0, 1, 0, 0]), "y_fail": torch.tensor([0.0, 0, 1, 1])}
    return out, batch


def test_total_loss_is_the_weighted_sum_and_calibration_switches_off() -> None:
    out, batch = _out_and_batch()
    cfg = LossConfig(rank=0.3, cal=0.5)
    total, terms = total_loss(out, batch, cfg)
    assert set(terms) == {"pred", "prog", "coll", "stuck", "fail", "cal", "rank"}
    lam = {"pred": 1, "prog": 1, "coll": 1, "stuck": 1, "fail": 1, "cal": 0.5, "rank": 0.3}
    assert float(total.detach()) == pytest.approx(
        sum(lam[k] * float(v.detach()) for k, v in terms.items()), rel=1e-6
    )
    _, off = total_loss(out, batch, LossConfig(calibration="none"))
    assert "cal" not in off and "rank" not in off
    total.backward()
    assert out["logits"].grad is not None


def test_rank_loss_over_candidate_sets_hand_case() -> None:
    from jepa_shield.train.candidates import candidate_outranks
    from jepa_shield.train.losses import candidate_rank_loss

    batch = {
        "cand_prog": torch.tensor([[0.5, 0.5, 0.5]]),
        "cand_coll": torch.tensor([[0.0, 1.0, 0.0]]),
        "cand_stuck": torch.tensor([[0.0, 0.0, 1.0]]),
        "cand_success": torch.zeros(1, 3),
    }
    better = candidate_outranks(batch, (1.0, 0.5, 0.25, 0.0))  # costs -0.5, 0.0, -0.25
    assert better[0].tolist() == [[False, True, True], [False, False, False], [False, True, False]]
    # a model that predicts p_coll = 0.5 for all: J equal, every ordered pair pays the margin
    logits = torch.zeros(2, 1, 3, 4)
    assert float(
        candidate_rank_loss(
            logits, better, LossConfig(rank_margin=0.1, rank_cost=(1.0, 0.5, 0.25, 0.0))
        )
    ) == pytest.approx(0.1)
    # batched rank_loss equals the per-set one
    cost = torch.tensor([[0.3, 0.25], [0.1, 0.5]])
    b2 = torch.tensor([[[False, True], [False, False]]] * 2)
    both = float(rank_loss(cost, b2, 0.1))
    assert both == pytest.approx((0.15 + 0.0) / 2)


def test_heads_without_labels_are_not_trained() -> None:
    out, batch = _out_and_batch()
    b = batch["y_coll"].shape[0]
    _, full = total_loss(out, batch, LossConfig())
    ones = torch.ones(b, 4)
    _, same = total_loss(out, {**batch, "label_mask": ones}, LossConfig())
    for k in full:  # an all-ones mask changes nothing
        assert float(same[k].detach()) == pytest.approx(float(full[k].detach()), rel=1e-6), k
    mask = ones.clone()
    mask[:, 1:3] = 0.0  # no collision or stuck labels anywhere (HEADS: prog, coll, stuck, fail)
    mask[: b // 2, 3] = 0.0  # failure known for half the windows only
    total, terms = total_loss(out, {**batch, "label_mask": mask}, LossConfig())
    assert float(terms["coll"].detach()) == 0.0 and float(terms["stuck"].detach()) == 0.0
    half = {k: v[:, b // 2 :] if k == "logits" else v for k, v in out.items()}
    keep = {k: v[b // 2 :] for k, v in batch.items() if k.startswith("y_")}
    want = focal_bce(
        half["logits"][..., 3], keep["y_fail"].expand_as(half["logits"][..., 3]), 2.0, 0.75
    )
    assert float(terms["fail"].detach()) == pytest.approx(float(want.detach()), rel=1e-6)
    total.backward()
    grad = out["logits"].grad
    assert (
        grad is not None
        and float(grad[..., 1:3].abs().sum()) == 0.0
        and float(grad[..., 0].abs().sum()) > 0
    )
