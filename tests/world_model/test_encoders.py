"""Frozen encoders: state tokens, our jepa-vit, HF V-JEPA 2 / DINOv2 from local tiny configs
(with networking disabled), pooling, and the disk feature cache."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest
import torch
from _wm_helpers import candidates, make_model, observation, sawyer_like, tiny_config

from jepa_shield.world_model.config import EncoderConfig
from jepa_shield.world_model.encoders import (
    FeatureCache,
    PatchEmbed,
    StateEncoder,
    build_encoder,
    pool_tokens,
)


@pytest.fixture
def no_network(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object, **kwargs: object) -> None:
        raise OSError("network access during a test")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)


def test_state_encoder_tokens_are_the_padded_state() -> None:
    enc = StateEncoder(state_dim=5, token_dim=2)
    s = torch.arange(10.0).reshape(2, 5)
    z = enc(None, s)
    assert z.shape == (2, 3, 2)
    torch.testing.assert_close(z[0].flatten(), torch.tensor([0.0, 1, 2, 3, 4, 0]))


def test_patch_embedding_matches_a_strided_convolution() -> None:
    torch.manual_seed(0)
    pe = PatchEmbed(patch=4, dim=6)
    x = torch.rand(2, 3, 3, 8, 8)  # [B, T, 3, S, S]
    conv = torch.nn.Conv2d(3, 6, kernel_size=4, stride=4)
    conv.weight.data = pe.proj.weight.data.reshape(6, 3, 4, 4)
    conv.bias.data = pe.proj.bias.data
    ref = conv(x.flatten(0, 1)).flatten(2).transpose(1, 2).unflatten(0, (2, 3))
    torch.testing.assert_close(pe(x), ref, rtol=1e-5, atol=1e-5)


def test_pool_tokens_averages_grid_quadrants() -> None:
    t = torch.arange(16.0).reshape(1, 16, 1)  # 4 x 4 grid, row-major
    p = pool_tokens(t, 2)
    torch.testing.assert_close(p.flatten(), torch.tensor([2.5, 4.5, 10.5, 12.5]))


def test_jepa_vit_encoder_is_frozen_and_shaped() -> None:
    cfg = EncoderConfig(kind="jepa-vit", image_size=16, vit_patch=4, vit_dim=16, vit_depth=1,
                        vit_heads=2, pool_grid=2)
    enc = build_encoder(cfg, state_dim=3)
    assert all(not p.requires_grad for p in enc.parameters())
    enc.train()
    assert not enc.training  # frozen encoders never switch to training mode
    z = enc(torch.rand(5, 3, 32, 32), torch.zeros(5, 3))  # resized to 16 x 16
    assert z.shape == (5, 4, 16)


def _tiny_vjepa2(path: Path) -> None:
    from transformers import VJEPA2Config, VJEPA2Model

    cfg = VJEPA2Config(hidden_size=32, num_hidden_layers=2, num_attention_heads=2, mlp_ratio=2.0,
                       crop_size=32, patch_size=8, tubelet_size=2, frames_per_clip=2,
                       pred_hidden_size=16, pred_num_hidden_layers=1, pred_num_attention_heads=2,
                       pred_num_mask_tokens=2)
    VJEPA2Model(cfg).save_pretrained(path)


def _tiny_dinov2(path: Path) -> None:
    from transformers import Dinov2Config, Dinov2Model

    cfg = Dinov2Config(hidden_size=32, num_hidden_layers=2, num_attention_heads=2,
                       intermediate_size=64, image_size=32, patch_size=8)
    Dinov2Model(cfg).save_pretrained(path)


@pytest.mark.parametrize("kind, make", [("vjepa2", _tiny_vjepa2), ("dinov2", _tiny_dinov2)])
def test_hf_encoders_load_from_a_local_directory_offline(
    kind: str, make, tmp_path: Path, no_network: None  # type: ignore[no-untyped-def]
) -> None:
    make(tmp_path / kind)
    enc = build_encoder(EncoderConfig(kind=kind, path=str(tmp_path / kind), pool_grid=2),
                        state_dim=3)
    assert enc.dim == 32 and enc.n_tokens == 4
    z = enc(torch.rand(2, 3, 64, 64), torch.zeros(2, 3))
    assert z.shape == (2, 4, 32) and torch.isfinite(z).all()
    # and as the encoder of a scoring world model
    cfg = tiny_config(encoder={"kind": kind, "path": str(tmp_path / kind), "pool_grid": 2})
    model = make_model(cfg)
    rng = np.random.default_rng(0)
    model.score(observation(cfg, rng, size=24), candidates(3, 40, rng), sawyer_like()).validate(3)
    model.save(tmp_path / "wm.pt")
    assert not any(k.startswith("encoder.") for k in torch.load(tmp_path / "wm.pt")["state"])


def test_hf_encoder_without_local_weights_fails_clearly(tmp_path: Path, no_network: None) -> None:
    with pytest.raises(FileNotFoundError, match="local"):
        build_encoder(EncoderConfig(kind="dinov2", path=str(tmp_path)), state_dim=3)
    with pytest.raises(ValueError, match=r"encoder\.path"):
        build_encoder(EncoderConfig(kind="vjepa2"), state_dim=3)


def test_feature_cache_returns_the_encoder_features_and_hits(tmp_path: Path) -> None:
    cfg = EncoderConfig(kind="jepa-vit", image_size=16, vit_patch=4, vit_dim=16, vit_depth=1,
                        vit_heads=2)
    enc = build_encoder(cfg, state_dim=3)
    cache = FeatureCache(tmp_path, enc)
    x = torch.rand(4, 3, 16, 16)
    s = torch.zeros(4, 3)
    first = cache(x, s)
    again = cache(x[[2, 0]], s[:2])
    torch.testing.assert_close(first, enc(x, s))
    torch.testing.assert_close(again, first[[2, 0]])
    assert (cache.misses, cache.hits) == (4, 2)
    other = FeatureCache(tmp_path, build_encoder(cfg, state_dim=3))  # different random weights
    assert other.root != cache.root
