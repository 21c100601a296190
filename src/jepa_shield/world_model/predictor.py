"""The action-conditioned predictor F (paper Eq. "predict"): a block-causal AdaLN transformer.

The sequence is a run of token blocks, one per time step, each of a fixed size
N = N_vis + 2 (the encoder's tokens, one proprioception token, one goal token). Block j may
attend to blocks <= j only (block-causal). The action chunk of step j and the embodiment
embedding e_rob do not add tokens: they modulate every transformer layer of block j through
adaptive layer norm (AdaLN/FiLM), so the token count per block never grows with the horizon.

One predictor block covers `stride` control steps; its action conditioning is those steps'
actions. The rollout is autoregressive in latent space,
    (z_{t+(j+1)s}, s_{t+(j+1)s}) = F(blocks <= j, a_{t+js : t+(j+1)s}, e_rob),
its prediction appended as the next block, so no decoder and no pixels are ever produced.
With teacher forcing, a predicted block is replaced by the stop-gradient target where one
exists, per sample with probability `teacher_forcing` (annealed to 0 by the trainer).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from jepa_shield.world_model.config import PredictorConfig


def dropout(x: torch.Tensor, p: float, active: bool, gen: torch.Generator | None) -> torch.Tensor:
    """Inverted dropout whose masks come from `gen` (reproducible MC-dropout at score time)."""
    if not active or p == 0.0:
        return x
    if gen is None:
        return F.dropout(x, p, training=True)
    keep = torch.rand(x.shape, generator=gen, device=x.device) >= p
    return x * keep.to(x.dtype) / (1.0 - p)


def block_causal_mask(
    n_blocks: int, tokens_per_block: int, device: torch.device, n_past: int = 0
) -> torch.Tensor:
    """[n_blocks * N, (n_past + n_blocks) * N] bool: True where a query may attend to a key.

    Queries are the tokens of blocks n_past .. n_past + n_blocks - 1, keys those of blocks
    0 .. n_past + n_blocks - 1. A token attends to every token of its own block and of earlier
    blocks, never later ones.
    """
    q = torch.arange(n_past, n_past + n_blocks, device=device).repeat_interleave(tokens_per_block)
    k = torch.arange(n_past + n_blocks, device=device).repeat_interleave(tokens_per_block)
    return q[:, None] >= k[None, :]


@dataclass
class Drop:
    """How dropout behaves in one forward pass (training, or MC-dropout sampling at score)."""

    active: bool = False
    gen: torch.Generator | None = None


class AdaLNBlock(nn.Module):
    """Transformer layer whose norms are shifted/scaled/gated by the block's condition."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, cond_dim: int, p: float) -> None:
        super().__init__()
        self.heads = heads
        self.p = p
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(cond_dim, 6 * dim))

    def forward(
        self,
        x: torch.Tensor,
        cond: torch.Tensor,
        mask: torch.Tensor | None,
        drop: Drop,
        cache: dict[str, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """x [B, nb, N, D] (new blocks); cond [B, nb, C] (one condition per block).

        `cache` holds the keys/values of earlier blocks and is extended with these: block
        causality means earlier blocks never change when later ones arrive, so an
        autoregressive rollout processes only its newest block.
        """
        b, nb, n, d = x.shape
        mods = self.modulation(cond)[:, :, None]  # [B, nb, 1, 6D]
        sh1, sc1, g1, sh2, sc2, g2 = mods.chunk(6, dim=-1)
        h = self.norm1(x) * (1 + sc1) + sh1
        qkv = self.qkv(h).reshape(b, nb * n, 3, self.heads, d // self.heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4)  # [B, heads, L, d/heads] each
        if cache is not None:
            if "k" in cache:
                k = torch.cat([cache["k"], k], dim=2)
                v = torch.cat([cache["v"], v], dim=2)
            cache["k"], cache["v"] = k, v
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        a = self.proj(a.transpose(1, 2).reshape(b, nb, n, d))
        x = x + (1 + g1) * dropout(a, self.p, drop.active, drop.gen)
        h = self.norm2(x) * (1 + sc2) + sh2
        return x + (1 + g2) * dropout(self.mlp(h), self.p, drop.active, drop.gen)


@dataclass
class Rollout:
    """Predictions at the readout blocks (the horizons)."""

    z: torch.Tensor  # [B, n_h, N_vis, d_enc] predicted encoder latents
    state: torch.Tensor  # [B, n_h, d_s] predicted proprioceptive state
    features: torch.Tensor  # [B, n_h, 3D] head input: mean visual token | proprio | goal token


class Predictor(nn.Module):
    """F: context blocks + per-step action chunks + e_rob -> latent rollout."""

    def __init__(
        self,
        cfg: PredictorConfig,
        n_vis: int,
        enc_dim: int,
        state_dim: int,
        goal_dim: int,
        action_in: int,
        emb_dim: int,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.dim
        self.n_vis = n_vis
        self.tokens_per_block = n_vis + 2
        self.z_in = nn.Linear(enc_dim, d)
        self.state_in = nn.Linear(state_dim, d)
        self.goal_in = nn.Linear(max(goal_dim, 1), d)
        self.goal_dim = goal_dim
        self.no_state = nn.Parameter(torch.zeros(d))  # proprio token of history blocks
        self.pos_token = nn.Parameter(torch.randn(self.tokens_per_block, d) * 0.02)
        self.pos_block = nn.Parameter(torch.randn(cfg.max_blocks, d) * 0.02)
        self.action_in = nn.Sequential(
            nn.Linear(action_in, cfg.cond_dim), nn.SiLU(), nn.Linear(cfg.cond_dim, cfg.cond_dim)
        )
        self.emb_in = nn.Linear(emb_dim, cfg.cond_dim)
        self.no_action = nn.Parameter(torch.zeros(cfg.cond_dim))  # history blocks' condition
        self.blocks = nn.ModuleList(
            AdaLNBlock(d, cfg.heads, cfg.mlp_ratio, cfg.cond_dim, cfg.dropout)
            for _ in range(cfg.depth)
        )
        self.norm = nn.LayerNorm(d)
        self.z_out = nn.Linear(d, enc_dim)
        self.state_out = nn.Linear(d, state_dim)

    # -- tokens and conditions ------------------------------------------------------------
    def tokens(
        self, z: torch.Tensor, state: torch.Tensor | None, goal_tok: torch.Tensor
    ) -> torch.Tensor:
        """One block: z [B, N_vis, d_enc], state [B, d_s] | None -> [B, N, D]."""
        b = z.shape[0]
        s_tok = self.state_in(state) if state is not None else self.no_state.expand(b, -1)
        return torch.cat([self.z_in(z), s_tok[:, None], goal_tok[:, None]], dim=1)

    def goal_token(self, goal: torch.Tensor) -> torch.Tensor:
        if self.goal_dim == 0:
            goal = goal.new_zeros(goal.shape[0], 1)
        return self.goal_in(goal)

    def conditions(
        self, actions: torch.Tensor, emb: torch.Tensor, n_ctx: int, use_action: bool, use_emb: bool
    ) -> torch.Tensor:
        """[B, n_ctx - 1 + R, C]: no-action for history blocks, then one per action chunk."""
        b = actions.shape[0]
        act = self.action_in(actions)  # [B, R, C]
        if not use_action:
            act = torch.zeros_like(act)
        hist = self.no_action.expand(b, n_ctx - 1, -1)
        cond = torch.cat([hist, act], dim=1)
        if use_emb:
            cond = cond + self.emb_in(emb)[:, None]
        return cond

    # -- one pass and the rollout ---------------------------------------------------------
    def run(
        self,
        blocks: torch.Tensor,
        cond: torch.Tensor,
        drop: Drop,
        caches: list[dict[str, torch.Tensor]] | None = None,
        n_past: int = 0,
    ) -> torch.Tensor:
        """blocks [B, nb, N, D] at positions n_past.., cond [B, nb, C] -> outputs [B, nb, N, D].

        With `caches` (one dict per layer) earlier blocks come from the cache, so only the new
        blocks are computed; without, `blocks` is the whole sequence.
        """
        nb, n = blocks.shape[1], blocks.shape[2]
        x = blocks + self.pos_token + self.pos_block[n_past : n_past + nb, None]
        mask = None if nb == 1 else block_causal_mask(nb, n, x.device, n_past)
        for i, blk in enumerate(self.blocks):
            x = blk(x, cond, mask, drop, None if caches is None else caches[i])
        return self.norm(x)

    def readout_features(self, h: torch.Tensor) -> torch.Tensor:
        """Output block [B, N, D] -> [B, 3D]: mean visual token, proprio token, goal token.

        The proprio and goal tokens are kept apart rather than averaged into the visual ones,
        so the heads read the predicted robot state directly.
        """
        return torch.cat(
            [h[:, : self.n_vis].mean(dim=1), h[:, self.n_vis], h[:, self.n_vis + 1]], -1
        )

    def rollout(
        self,
        ctx_z: torch.Tensor,
        state: torch.Tensor,
        goal: torch.Tensor,
        actions: torch.Tensor,
        emb: torch.Tensor,
        readout: tuple[int, ...],
        *,
        targets: dict[int, tuple[torch.Tensor, torch.Tensor]] | None = None,
        teacher_forcing: float = 0.0,
        use_action: bool = True,
        use_emb: bool = True,
        drop: Drop | None = None,
    ) -> Rollout:
        """Autoregressive latent rollout over R = actions.shape[1] blocks.

        ctx_z [B, C, N_vis, d_enc] (oldest first), state [B, d_s], goal [B, d_g],
        actions [B, R, stride * A], emb [B, E]; `readout` = 1-based rollout steps to return;
        `targets` maps a rollout step to its stop-gradient (z* [B, N_vis, d], s* [B, d_s]).
        """
        drop = drop or Drop()
        b, n_ctx = ctx_z.shape[:2]
        goal_tok = self.goal_token(goal)
        blocks = [
            self.tokens(ctx_z[:, i], state if i == n_ctx - 1 else None, goal_tok)
            for i in range(n_ctx)
        ]
        cond = self.conditions(actions, emb, n_ctx, use_action, use_emb)  # [B, n_ctx-1+R, C]
        caches: list[dict[str, torch.Tensor]] = [{} for _ in self.blocks]
        h = self.run(torch.stack(blocks, dim=1), cond[:, :n_ctx], drop, caches)[:, -1]
        zs, ss, fs = {}, {}, {}
        n_roll = actions.shape[1]
        for r in range(1, n_roll + 1):
            z_hat = self.z_out(h[:, : self.n_vis])  # [B, N_vis, d_enc]
            s_hat = self.state_out(h[:, self.n_vis])  # [B, d_s]
            if r in readout:
                zs[r], ss[r], fs[r] = z_hat, s_hat, self.readout_features(h)
            if r == n_roll:
                break
            z_next, s_next = z_hat, s_hat
            if targets is not None and r in targets and teacher_forcing > 0:
                use_gt = torch.rand(b, device=h.device) < teacher_forcing  # [B]
                z_star, s_star = targets[r]
                z_next = torch.where(use_gt[:, None, None], z_star, z_hat)
                s_next = torch.where(use_gt[:, None], s_star, s_hat)
            j = n_ctx - 1 + r  # position of the new block
            new = self.tokens(z_next, s_next, goal_tok)[:, None]  # [B, 1, N, D]
            h = self.run(new, cond[:, j : j + 1], drop, caches, n_past=j)[:, 0]
        return Rollout(
            z=torch.stack([zs[r] for r in readout], dim=1),
            state=torch.stack([ss[r] for r in readout], dim=1),
            features=torch.stack([fs[r] for r in readout], dim=1),
        )
