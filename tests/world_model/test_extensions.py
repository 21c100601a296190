"""The world-model extensions beyond the paper, each on tiny inputs: the residual predictor, the
action-validity flag for padded steps, attention pooling, no temperature on progress."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from _wm_helpers import batch, candidates, make_model, observation, sawyer_like, tiny_config


def test_untrained_residual_predictor_is_the_copy_baseline() -> None:
    model = make_model(tiny_config(predictor={"residual": True}))
    b = batch(model.cfg)
    out = model(b, 0.0)
    z_t = model.encode(None, b["state"])  # [B, N, d] (state encoder)
    for i in range(out["z_hat"].shape[1]):
        torch.testing.assert_close(out["z_hat"][:, i], z_t)
        torch.testing.assert_close(out["s_hat"][:, i], b["state"])
    plain = make_model(tiny_config())(b, 0.0)["z_hat"]
    assert not torch.allclose(plain[:, 0], z_t)  # the non-residual one starts anywhere


def test_residual_predictor_learns_a_change_from_a_zero_start() -> None:
    model = make_model(tiny_config(predictor={"residual": True, "dropout": 0.0})).train()
    b = batch(model.cfg)
    b["future_state"] = b["state"][:, None].expand_as(b["future_state"]) + 1.0  # a change to learn
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    first = None
    for _ in range(30):
        out = model(b, 0.0)
        loss = (out["s_hat"] - b["future_state"]).pow(2).mean()
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.2 * first  # zero-initialised output, still trained


def _score(model, obs, cand):  # type: ignore[no-untyped-def]
    return model.score(obs, cand, sawyer_like()).p_coll


def test_action_validity_tells_a_short_chunk_from_one_padded_with_zeros() -> None:
    rng = np.random.default_rng(0)
    for validity in (False, True):
        model = make_model(tiny_config(predictor={"action_validity": validity}))
        obs = observation(model.cfg, rng)
        short = candidates(3, 20, rng)  # 1 s of 2 s: the rest is padding
        zeros = np.zeros_like(short.actions)
        padded = type(short)(np.concatenate([short.actions, zeros], 1), short.dt, short.mask)
        same = np.allclose(_score(model, obs, short), _score(model, obs, padded))
        assert same is (not validity)  # without the flag padding reads as "hold still"


def test_training_windows_mark_padded_steps_as_at_deployment() -> None:
    model = make_model(tiny_config(predictor={"action_validity": True}))
    b = batch(model.cfg, b=1)
    h = b["actions"].shape[1]
    b["actions"][:, h // 2 :] = 0.0
    chunks_mask = model.chunk_actions(b["actions"], 4, torch.arange(h)[None] < h // 2)
    chunks_short = model.chunk_actions(b["actions"][:, : h // 2], 4)
    torch.testing.assert_close(chunks_mask, chunks_short)


def test_attention_pooling_starts_as_the_mean_and_is_learnable() -> None:
    mean = make_model(tiny_config(heads={"pool": "mean"}))
    att = make_model(tiny_config(heads={"pool": "attention"}))
    h = torch.randn(2, mean.predictor.tokens_per_block, 16)
    torch.testing.assert_close(
        att.predictor.readout_features(h), mean.predictor.readout_features(h)
    )
    assert att.predictor.pool is not None
    with torch.no_grad():
        att.predictor.pool.query.normal_()
    assert not torch.allclose(att.predictor.readout_features(h), mean.predictor.readout_features(h))


def test_progress_is_a_regression_head_without_temperature() -> None:
    model = make_model()
    model.set_temperatures({"coll": 2.0, "prog": 1.0})
    assert model.temperatures()["coll"] == 2.0
    with pytest.raises(ValueError, match="regression head"):
        model.set_temperatures({"prog": 3.0})


def test_depth_channel_is_read_and_required_when_switched_on() -> None:
    from jepa_shield.types import InputError

    rng = np.random.default_rng(5)
    vit = {"kind": "jepa-vit", "image_size": 16, "vit_patch": 4, "vit_dim": 16, "vit_depth": 1,
           "vit_heads": 2, "depth": True}  # fmt: skip
    model = make_model(tiny_config(encoder=vit))
    obs, cand = observation(model.cfg, rng), candidates(3, 40, rng)
    near = replace(obs, depth=np.full((2, 16, 16), 0.5, np.float32))
    far = replace(obs, depth=np.full((2, 16, 16), 2.5, np.float32))
    assert not np.allclose(_score(model, near, cand), _score(model, far, cand))
    with pytest.raises(InputError, match="depth"):
        model.score(obs, cand, sawyer_like())  # no depth in the observation
    with pytest.raises(ValueError, match="jepa-vit"):
        tiny_config(encoder={"kind": "state", "depth": True})


def test_windows_serve_depth_as_a_fourth_channel(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from jepa_shield.collect import CollectConfig, collect
    from jepa_shield.data.windows import WindowConfig, WindowDataset

    collect(CollectConfig(suite="toy", episodes=4, candidate_every=0, max_steps=12), tmp_path)
    cfg = WindowConfig(horizon_steps=10, horizons=(5, 10))
    rgb = WindowDataset(tmp_path, "train", cfg)[0]
    rgbd = WindowDataset(tmp_path, "train", replace(cfg, depth=True))[0]
    assert rgb["frames"].shape[1] == 3 and rgbd["frames"].shape[1] == 4
    torch.testing.assert_close(rgbd["frames"][:, :3], rgb["frames"])
    assert 0.0 <= float(rgbd["frames"][:, 3].min()) and float(rgbd["frames"][:, 3].max()) <= 1.0
