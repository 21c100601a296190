"""The predictor F: block-causal attention, AdaLN conditioning, rollout shapes."""

from __future__ import annotations

import torch
from _wm_helpers import batch, make_model, tiny_config
from hypothesis import given, settings
from hypothesis import strategies as st

from jepa_shield.world_model.config import PredictorConfig
from jepa_shield.world_model.predictor import Drop, Predictor, block_causal_mask


@given(st.integers(1, 6), st.integers(1, 5))
@settings(max_examples=25, deadline=None)
def test_mask_lets_no_block_see_a_later_block(n_blocks: int, per_block: int) -> None:
    m = block_causal_mask(n_blocks, per_block, torch.device("cpu"))
    blk = torch.arange(n_blocks).repeat_interleave(per_block)
    for q in range(n_blocks * per_block):
        for k in range(n_blocks * per_block):
            assert bool(m[q, k]) == bool(blk[k] <= blk[q])


def _predictor(depth: int = 2) -> Predictor:
    torch.manual_seed(0)
    cfg = PredictorConfig(dim=16, depth=depth, heads=2, cond_dim=8, dropout=0.0, max_blocks=8)
    return Predictor(cfg, n_vis=3, enc_dim=5, state_dim=4, goal_dim=2, action_in=6,
                     emb_dim=3).eval()


def test_perturbing_a_later_block_leaves_earlier_outputs_unchanged() -> None:
    p = _predictor()
    g = torch.Generator().manual_seed(1)
    blocks = torch.randn(2, 5, p.tokens_per_block, 16, generator=g)
    cond = torch.randn(2, 5, 8, generator=g)
    base = p.run(blocks, cond, Drop())
    later = blocks.clone()
    later[:, 3:] += 5.0 * torch.randn(2, 2, p.tokens_per_block, 16, generator=g)
    cond2 = cond.clone()
    cond2[:, 3:] += 1.0
    out = p.run(later, cond2, Drop())
    torch.testing.assert_close(out[:, :3], base[:, :3])
    assert not torch.allclose(out[:, 3:], base[:, 3:])


def test_adaln_action_changes_the_prediction() -> None:
    model = make_model()
    b = batch(model.cfg)
    with torch.no_grad():
        a = model(b)["z_hat"]
        b2 = dict(b, actions=b["actions"] + 1.0)
        c = model(b2)["z_hat"]
    assert not torch.allclose(a, c)
    # the first rollout block depends only on the first chunk: changing later actions only
    b3 = dict(b)
    b3["actions"] = b["actions"].clone()
    b3["actions"][:, 10:] += 1.0
    with torch.no_grad():
        d = model(b3)["z_hat"]
    torch.testing.assert_close(d[:, 0], a[:, 0])  # horizon 0.5 s = block 1 uses steps 0..9
    assert not torch.allclose(d[:, 1], a[:, 1])


def test_ablation_without_action_conditioning_ignores_actions() -> None:
    model = make_model(tiny_config(action_conditioning=False))
    b = batch(model.cfg)
    with torch.no_grad():
        a = model(b)["z_hat"]
        c = model(dict(b, actions=b["actions"] * 3 + 1))["z_hat"]
    torch.testing.assert_close(a, c)


def test_embodiment_conditioning_changes_and_its_ablation_does_not() -> None:
    b = batch(tiny_config())
    for flag, changes in ((True, True), (False, False)):
        model = make_model(tiny_config(embodiment_conditioning=flag))
        with torch.no_grad():
            a = model(b)["logits"]
            c = model(dict(b, emb=b["emb"] + 1))["logits"]
        assert (not torch.allclose(a, c)) == changes


def test_rollout_shapes_at_every_horizon() -> None:
    for kind_cfg in (tiny_config(), tiny_config(stride=5, horizons_s=(0.25, 0.5, 1.0, 2.0),
                                               predictor={"max_blocks": 12})):
        model = make_model(kind_cfg)
        b = batch(kind_cfg, b=4)
        out = model(b)
        n_h = len(kind_cfg.horizons_s)
        n_vis, d = model.encoder.n_tokens, model.encoder.dim
        assert out["z_hat"].shape == (4, n_h, n_vis, d)
        assert out["z_star"].shape == (4, n_h, n_vis, d)
        assert out["s_hat"].shape == (4, n_h, kind_cfg.state_dim)
        assert out["logits"].shape == (kind_cfg.heads.ensemble, 4, 4)
        assert model.readout_blocks(0.05)[-1] == 40 // kind_cfg.stride


def test_teacher_forcing_feeds_targets_back() -> None:
    """With teacher forcing 1, the block after a target is predicted from the target."""
    model = make_model()
    b = batch(model.cfg)
    with torch.no_grad():
        free = model(b, teacher_forcing=0.0)["z_hat"]
        forced = model(b, teacher_forcing=1.0)["z_hat"]
        forced2 = model(dict(b, future_state=b["future_state"] + 1.0), teacher_forcing=1.0)["z_hat"]
    torch.testing.assert_close(free[:, 0], forced[:, 0])  # first block: nothing to force yet
    assert not torch.allclose(free[:, 1], forced[:, 1])
    assert not torch.allclose(forced[:, 1], forced2[:, 1])  # block 2 reads the step-1 target


def test_gpu_paper_predictor_is_about_300m_parameters() -> None:
    from jepa_shield.world_model.config import model_preset

    cfg = model_preset("gpu-paper")
    with torch.device("meta"):
        p = Predictor(cfg.predictor, n_vis=cfg.encoder.pool_grid**2, enc_dim=1024,
                      state_dim=39, goal_dim=3, action_in=cfg.stride * cfg.action_dim, emb_dim=32)
    n = sum(x.numel() for x in p.parameters())
    assert 250e6 < n < 350e6, n


def test_cached_rollout_equals_recomputing_the_whole_sequence() -> None:
    """The key/value cache is exact because of block causality."""
    p = _predictor(depth=2)
    g = torch.Generator().manual_seed(2)
    ctx = torch.randn(3, 2, 3, 5, generator=g)
    state, goal = torch.randn(3, 4, generator=g), torch.randn(3, 2, generator=g)
    actions, emb = torch.randn(3, 4, 6, generator=g), torch.randn(3, 3, generator=g)
    with torch.no_grad():
        fast = p.rollout(ctx, state, goal, actions, emb, readout=(1, 2, 3, 4))
        goal_tok = p.goal_token(goal)
        blocks = [p.tokens(ctx[:, 0], None, goal_tok), p.tokens(ctx[:, 1], state, goal_tok)]
        cond = p.conditions(actions, emb, 2, True, True)
        for r in range(4):
            h = p.run(torch.stack(blocks, 1), cond[:, : len(blocks)], Drop())[:, -1]
            z, s = p.z_out(h[:, :3]), p.state_out(h[:, 3])
            torch.testing.assert_close(fast.z[:, r], z, rtol=1e-4, atol=1e-5)
            torch.testing.assert_close(fast.state[:, r], s, rtol=1e-4, atol=1e-5)
            blocks.append(p.tokens(z, s, goal_tok))
