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

Scoring rolls K candidates out from ONE observation. The history blocks (every context block
but the current one) carry no action, so they are identical for all K: they run once per
context and their keys/values are broadcast to the candidates (shared-prefix batching, as in
batched sampling from one prompt). The AdaLN modulations of every block are computed in one
pass before the rollout, and so are the MC-dropout masks: one draw per MC sample, shared by
all candidates of that sample (common random numbers), so a candidate's score does not depend
on which other candidates share its batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import torch
import torch.nn.functional as F
from torch import nn

from jepa_shield.world_model.config import PredictorConfig


def dropout(
    x: torch.Tensor, p: float, active: bool, gen: torch.Generator | None, samples: int = 1
) -> torch.Tensor:
    """Inverted dropout. With `gen` (MC-dropout at score time) the mask is drawn per MC sample
    and shared by the rows of that sample: x [S * K, ...] sample-major, mask [S, 1, ...]."""
    if not active or p == 0.0:
        return x
    if gen is None:
        return F.dropout(x, p, training=True)
    keep = torch.rand((samples, 1, *x.shape[1:]), generator=gen, device=x.device) >= p
    return apply_mask(x, keep.to(x.dtype) / (1.0 - p))


def apply_mask(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """x [S * K, ...] times a per-sample mask [S, 1, ...] (broadcast over the K rows)."""
    return (x.unflatten(0, (mask.shape[0], -1)) * mask).flatten(0, 1)


def repeat_groups(x: torch.Tensor, k: int) -> torch.Tensor:
    """[G, ...] -> [G * K, ...], group-major (row g * K + j is a copy of row g); a view when
    G = 1."""
    if k == 1:
        return x
    return x[:, None].expand(x.shape[0], k, *x.shape[1:]).flatten(0, 1)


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
    """How dropout behaves in one forward pass (training, or MC-dropout sampling at score).

    With `gen`, the batch is `samples` MC samples, sample-major, and every mask is drawn per
    sample from `gen` (reproducible, shared by the candidates of a sample)."""

    active: bool = False
    gen: torch.Generator | None = None
    samples: int = 1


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
        mods: torch.Tensor,
        mask: torch.Tensor | None,
        drop: Drop,
        cache: dict[str, torch.Tensor] | None = None,
        drop_masks: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """x [B, nb, N, D] (new blocks); mods [B, nb, 6D] (`modulation` of each block's condition).

        `cache` holds the keys/values of earlier blocks and is extended with these: block
        causality means earlier blocks never change when later ones arrive, so an
        autoregressive rollout processes only its newest block. `drop_masks` [2, S, 1, nb, N, D]
        are pre-drawn MC-dropout masks of the two residual branches (else `drop` decides).
        """
        b, nb, n, d = x.shape
        sh1, sc1, g1, sh2, sc2, g2 = mods[:, :, None].chunk(6, dim=-1)  # [B, nb, 1, D] each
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
        x = x + (1 + g1) * self._drop(a, drop, None if drop_masks is None else drop_masks[0])
        h = self.norm2(x) * (1 + sc2) + sh2
        m = self.mlp(h)
        return x + (1 + g2) * self._drop(m, drop, None if drop_masks is None else drop_masks[1])

    def _drop(self, x: torch.Tensor, drop: Drop, mask: torch.Tensor | None) -> torch.Tensor:
        if mask is not None:
            return apply_mask(x, mask)
        return dropout(x, self.p, drop.active, drop.gen, drop.samples)


class AttentionPool(nn.Module):
    """Tokens [B, N, D] -> [B, D]: one learned query attends over the tokens."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.query = nn.Parameter(torch.zeros(dim))  # zero: starts as the mean
        self.key = nn.Linear(dim, dim)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        k = self.key(self.norm(x))  # [B, N, D]
        w = torch.softmax(k @ self.query / k.shape[-1] ** 0.5, dim=1)  # [B, N]
        return (w[..., None] * x).sum(dim=1)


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
        pool: str = "mean",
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
        if cfg.residual:  # the untrained residual predictor copies z_t: a baseline to improve on
            for out in (self.z_out, self.state_out):
                nn.init.zeros_(out.weight)
                nn.init.zeros_(out.bias)
        self.pool = AttentionPool(d) if pool == "attention" else None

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

    def modulations(self, cond: torch.Tensor) -> list[torch.Tensor]:
        """AdaLN shift/scale/gate of every layer for every block at once: cond [B, T, C] ->
        one [B, T, 6D] per layer (a rollout then never runs a conditioning layer per step)."""
        return [cast(AdaLNBlock, blk).modulation(cond) for blk in self.blocks]

    def dropout_masks(self, drop: Drop, n_blocks: int, device: torch.device) -> torch.Tensor | None:
        """MC-dropout masks of every layer, branch and block of a rollout, drawn at once:
        [depth, 2, S, 1, n_blocks, N, D] (scaled), or None when the pass draws no masks from a
        generator. One draw whose shape depends on neither K nor how the blocks are batched."""
        p = self.cfg.dropout
        if not drop.active or drop.gen is None or p == 0.0:
            return None
        shape = (
            len(self.blocks),
            2,
            drop.samples,
            1,
            n_blocks,
            self.tokens_per_block,
            self.cfg.dim,
        )
        keep = torch.rand(shape, generator=drop.gen, device=device) >= p
        return keep.to(self.pos_block.dtype) / (1.0 - p)

    # -- one pass and the rollout ---------------------------------------------------------
    def run(
        self,
        blocks: torch.Tensor,
        cond: torch.Tensor | None,
        drop: Drop,
        caches: list[dict[str, torch.Tensor]] | None = None,
        n_past: int = 0,
        *,
        mods: list[torch.Tensor] | None = None,
        masks: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """blocks [B, nb, N, D] at positions n_past.., cond [B, nb, C] -> outputs [B, nb, N, D].

        With `caches` (one dict per layer) earlier blocks come from the cache, so only the new
        blocks are computed; without, `blocks` is the whole sequence. `mods` (per layer
        [B, nb, 6D], from `modulations`) replaces `cond`; `masks` [depth, 2, S, 1, nb, N, D]
        are these blocks' pre-drawn dropout masks.
        """
        nb, n = blocks.shape[1], blocks.shape[2]
        if mods is None:
            assert cond is not None, "run needs cond or mods"
            mods = self.modulations(cond)
        x = blocks + self.pos_token + self.pos_block[n_past : n_past + nb, None]
        mask = None if nb == 1 else block_causal_mask(nb, n, x.device, n_past)
        for i, blk in enumerate(self.blocks):
            cache = None if caches is None else caches[i]
            x = blk(x, mods[i], mask, drop, cache, None if masks is None else masks[i])
        return self.norm(x)

    def readout_features(self, h: torch.Tensor) -> torch.Tensor:
        """Output block [B, N, D] -> [B, 3D]: pooled visual tokens, proprio token, goal token.

        The proprio and goal tokens are kept apart rather than averaged into the visual ones,
        so the heads read the predicted robot state directly.
        """
        vis = h[:, : self.n_vis]  # [B, N_vis, D]
        pooled = vis.mean(dim=1) if self.pool is None else self.pool(vis)
        return torch.cat([pooled, h[:, self.n_vis], h[:, self.n_vis + 1]], -1)

    def _context(
        self,
        blocks: list[torch.Tensor],
        k: int,
        mods: list[torch.Tensor],
        masks: torch.Tensor | None,
        drop: Drop,
        caches: list[dict[str, torch.Tensor]],
    ) -> torch.Tensor:
        """Context blocks (each [G, N, D], oldest first) -> output of the current block [G*K, N, D].

        With one candidate per context the context is one pass. With K > 1 the history blocks
        run once per context at batch G and their keys/values are broadcast to the K
        candidates; only the current block, conditioned on each candidate's first action
        chunk, runs at batch G * K.
        """
        n_ctx = len(blocks)

        def sl(lo: int, hi: int, rows: slice = slice(None)) -> dict[str, Any]:
            return {
                "mods": [m[rows, lo:hi] for m in mods],
                "masks": None if masks is None else masks[..., lo:hi, :, :],
            }

        if k == 1:
            return self.run(torch.stack(blocks, 1), None, drop, caches, **sl(0, n_ctx))[:, -1]
        if n_ctx > 1:  # history: rows g * K of the mods are those of context g
            self.run(
                torch.stack(blocks[:-1], 1),
                None,
                drop,
                caches,
                **sl(0, n_ctx - 1, slice(None, None, k)),
            )
            for c in caches:
                c["k"], c["v"] = repeat_groups(c["k"], k), repeat_groups(c["v"], k)
        cur = repeat_groups(blocks[-1], k)[:, None]  # [G*K, 1, N, D]
        return self.run(cur, None, drop, caches, n_ctx - 1, **sl(n_ctx - 1, n_ctx))[:, 0]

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

        ctx_z [G, C, N_vis, d_enc] (oldest first), state [G, d_s], goal [G, d_g]: G contexts;
        actions [G*K, R, stride * A] and emb [G*K, E]: K candidates per context, group-major
        (row g * K + j is candidate j of context g; emb identical within a group). `readout`
        = 1-based rollout steps to return; `targets` maps a rollout step to its stop-gradient
        (z* [B, N_vis, d], s* [B, d_s]) with B = G * K.
        """
        drop = drop or Drop()
        g, n_ctx = ctx_z.shape[:2]
        b, n_roll = actions.shape[:2]
        if b % g:
            raise ValueError(f"rollout: {b} action rows are not a multiple of {g} contexts")
        k = b // g
        goal_tok = self.goal_token(goal)  # [G, D]
        cond = self.conditions(actions, emb, n_ctx, use_action, use_emb)  # [B, n_ctx-1+R, C]
        mods = self.modulations(cond)
        masks = self.dropout_masks(drop, n_ctx - 1 + n_roll, ctx_z.device)
        caches: list[dict[str, torch.Tensor]] = [{} for _ in self.blocks]
        blocks = [
            self.tokens(ctx_z[:, i], state if i == n_ctx - 1 else None, goal_tok)
            for i in range(n_ctx)
        ]
        h = self._context(blocks, k, mods, masks, drop, caches)  # [B, N, D]
        goal_tok = repeat_groups(goal_tok, k)
        z_prev, s_prev = repeat_groups(ctx_z[:, -1], k), repeat_groups(state, k)
        zs, ss, fs = {}, {}, {}
        for r in range(1, n_roll + 1):
            z_hat = self.z_out(h[:, : self.n_vis])  # [B, N_vis, d_enc]
            s_hat = self.state_out(h[:, self.n_vis])  # [B, d_s]
            if self.cfg.residual:  # the change from the previous block
                z_hat, s_hat = z_prev + z_hat, s_prev + s_hat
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
            z_prev, s_prev = z_next, s_next
            j = n_ctx - 1 + r  # position of the new block
            new = self.tokens(z_next, s_next, goal_tok)[:, None]  # [B, 1, N, D]
            step_masks = None if masks is None else masks[..., j : j + 1, :, :]
            h = self.run(
                new, None, drop, caches, j, mods=[m[:, j : j + 1] for m in mods], masks=step_masks
            )[:, 0]
        return Rollout(
            z=torch.stack([zs[r] for r in readout], dim=1),
            state=torch.stack([ss[r] for r in readout], dim=1),
            features=torch.stack([fs[r] for r in readout], dim=1),
        )
