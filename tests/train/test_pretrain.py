"""JEPA pretraining of jepa-vit: EMA rule, tube masks, stop-gradient, a short run."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from jepa_shield.train.pretrain import (
    LatentPredictor,
    PretrainConfig,
    ema_momentum,
    ema_update,
    jepa_loss,
    pretrain_encoder,
    tube_mask,
)
from jepa_shield.world_model.config import EncoderConfig
from jepa_shield.world_model.encoders import EncoderConfig as _E
from jepa_shield.world_model.encoders import VideoViT, load_jepa_vit

ENC = EncoderConfig(kind="jepa-vit", image_size=16, vit_patch=4, vit_dim=16, vit_depth=1,
                    vit_heads=2, vit_max_frames=2)


def test_ema_update_rule() -> None:
    t, o = nn.Linear(2, 1), nn.Linear(2, 1)
    with torch.no_grad():
        t.weight.fill_(1.0), t.bias.fill_(0.0), o.weight.fill_(3.0), o.bias.fill_(2.0)
    ema_update(t, o, momentum=0.9)
    torch.testing.assert_close(t.weight, torch.full((1, 2), 0.9 * 1 + 0.1 * 3))
    torch.testing.assert_close(t.bias, torch.full((1,), 0.2))
    torch.testing.assert_close(o.weight, torch.full((1, 2), 3.0))  # online untouched
    assert ema_momentum(0, 10, 0.99, 1.0) == 0.99 and ema_momentum(10, 10, 0.99, 1.0) == 1.0


def test_tube_mask_partitions_patches_identically_in_every_frame() -> None:
    keep, masked = tube_mask(3, 16, 2, 0.75, torch.Generator().manual_seed(0))
    assert keep.shape == (3, 8) and masked.shape == (3, 24)
    for b in range(3):
        allidx = torch.cat([keep[b], masked[b]]).sort().values
        torch.testing.assert_close(allidx, torch.arange(32))
        k0, k1 = keep[b, :4], keep[b, 4:]
        torch.testing.assert_close(k1, k0 + 16)  # same spatial patches in frame 2


def test_target_branch_gets_no_gradient() -> None:
    torch.manual_seed(0)
    online, target = VideoViT(ENC), VideoViT(ENC).requires_grad_(False)
    pred = LatentPredictor(ENC, PretrainConfig(predictor_dim=8, predictor_depth=1,
                                               predictor_heads=2))
    loss = jepa_loss(online, target, pred, torch.rand(2, 2, 3, 16, 16), 0.5, torch.Generator())
    loss.backward()
    assert all(p.grad is None for p in target.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in online.parameters())


class _Frames(torch.utils.data.Dataset):
    def __init__(self, n: int) -> None:
        g = torch.Generator().manual_seed(0)
        base = torch.rand(4, 3, 16, 16, generator=g)  # a few recurring "scenes"
        self.x = [base[i % 4][None].repeat(2, 1, 1, 1)
                  + 0.05 * torch.rand(2, 3, 16, 16, generator=g)
                  for i in range(n)]

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, i: int) -> dict:
        return {"frames": self.x[i]}


def test_short_pretraining_lowers_the_loss_and_saves_the_target(tmp_path: Path) -> None:
    cfg = PretrainConfig(epochs=6, batch_size=8, lr=2e-3, predictor_dim=16, predictor_depth=1,
                         predictor_heads=2, ema_start=0.9, var_weight=0.5)
    path = pretrain_encoder(_Frames(32), ENC, cfg, tmp_path)
    ckpt = torch.load(path, weights_only=False)
    hist = ckpt["loss_history"]
    assert ckpt["feature_spread"] > 0
    assert sum(hist[-4:]) / 4 < sum(hist[:4]) / 4
    vit = load_jepa_vit(_E.model_validate({**ENC.model_dump(), "path": str(path)}))
    for k, v in vit.state_dict().items():
        torch.testing.assert_close(v, ckpt["target_encoder"][k])
    assert any(not torch.equal(ckpt["target_encoder"][k], ckpt["online_encoder"][k])
               for k in ckpt["online_encoder"])


def test_pretrain_config_rejects_bad_fields() -> None:
    with pytest.raises(ValueError, match="mask_ratio"):
        PretrainConfig(mask_ratio=1.5)


def test_variance_hinge_penalises_collapse_only() -> None:
    from jepa_shield.train.pretrain import variance_hinge

    collapsed = torch.ones(16, 8)
    spread = torch.randn(16, 8, generator=torch.Generator().manual_seed(0)) * 3.0
    assert float(variance_hinge(collapsed)) == pytest.approx(1.0 - 0.01, abs=1e-6)
    assert float(variance_hinge(spread)) < 0.05
