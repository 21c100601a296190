"""In-domain JEPA pretraining of the `jepa-vit` encoder: `jepa-shield pretrain-encoder`.

Masked latent prediction in the style of I-JEPA / V-JEPA: a tube mask (the same spatial patches
in every frame of a clip) hides `mask_ratio` of the patches; the online encoder sees only the
visible patches, a narrow predictor fills in the latents of the hidden ones, and the loss is the
L1 distance to the layer-normalised latents of an exponential-moving-average target encoder
applied to the full clip, with a stop-gradient on the target branch:

    L = || P(E_online(x_visible), pos_masked) - sg(LN(E_target(x)))_masked ||_1
    theta_target <- m theta_target + (1 - m) theta_online,   m ramped ema_start -> ema_end

With `ema_halflife` the momentum is set relative to the run's length instead: the target's
memory of its random initial weights halves every `ema_halflife` x (steps of the run), so a
short pretraining still ends with a trained target (a fixed 0.996 -> 1 ramp over a few hundred
steps keeps most of the random weights). `world_model_encoder` says which encoder the world
model freezes: the EMA target (I-JEPA's choice) or the online encoder.
Clips are the "frames" of TrainBatch items; half the batches use single frames so that the
encoder also sees the one-frame clips the world model feeds it.
"""

from __future__ import annotations

import copy
import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import torch
import torch.nn.functional as F
from pydantic import Field
from torch import nn
from torch.utils.data import DataLoader, Dataset

from jepa_shield.config import Strict
from jepa_shield.world_model.config import EncoderConfig
from jepa_shield.world_model.encoders import Block, VideoViT, resize

log = logging.getLogger(__name__)


class PretrainConfig(Strict):
    """The `pretrain:` section of a run configuration."""


    epochs: int = Field(default=5, gt=0)
    max_steps: int | None = Field(default=None, gt=0)
    batch_size: int = Field(default=32, gt=0)
    lr: float = Field(default=5e-4, gt=0)
    weight_decay: float = Field(default=0.05, ge=0)
    mask_ratio: float = Field(default=0.6, gt=0, lt=1)
    predictor_dim: int = Field(default=48, gt=0)
    predictor_depth: int = Field(default=2, gt=0)
    predictor_heads: int = Field(default=4, gt=0)
    ema_start: float = Field(default=0.996, ge=0, le=1)
    ema_end: float = Field(default=1.0, ge=0, le=1)
    ema_halflife: float | None = Field(default=None, gt=0, le=1)  # fraction of the run's steps
    world_model_encoder: Literal["target", "online"] = "target"
    single_frame_share: float = Field(default=0.5, ge=0, le=1)
    # VICReg variance hinge (Bardes, Ponce, LeCun, ICLR 2022) on the online encoder's pooled
    # features: keeps every channel's spread across the batch >= 1 against collapse; 0 = off.
    var_weight: float = Field(default=1.0, ge=0)
    seed: int = 0
    device: str = "cpu"


@torch.no_grad()
def ema_update(target: nn.Module, online: nn.Module, momentum: float) -> None:
    """theta_target <- m theta_target + (1 - m) theta_online (parameters only)."""
    for pt, po in zip(target.parameters(), online.parameters(), strict=True):
        pt.mul_(momentum).add_(po.detach(), alpha=1.0 - momentum)


def ema_momentum(step: int, total: int, start: float, end: float) -> float:
    return start + (end - start) * min(1.0, step / max(1, total))


def relative_momentum(total: int, halflife: float) -> float:
    """m with m^(halflife * total) = 1/2: the target's memory halves every that many steps."""
    return float(0.5 ** (1.0 / max(1.0, halflife * total)))


def momentum_schedule(total: int, cfg: PretrainConfig) -> Callable[[int], float]:
    if cfg.ema_halflife is not None:
        m = relative_momentum(total, cfg.ema_halflife)
        return lambda step: m
    return lambda step: ema_momentum(step, total, cfg.ema_start, cfg.ema_end)


def tube_mask(
    batch: int, n_patches: int, t: int, ratio: float, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """(keep [B, T*n_keep], masked [B, T*n_mask]) token indices of a tube mask over T frames."""
    n_mask = max(1, min(n_patches - 1, round(ratio * n_patches)))
    order = torch.argsort(torch.rand(batch, n_patches, generator=gen), dim=1)
    frame_off = (torch.arange(t) * n_patches)[None, :, None]  # [1, T, 1]

    def tubes(idx: torch.Tensor) -> torch.Tensor:  # [B, n] spatial -> [B, T*n] token indices
        return (idx[:, None, :] + frame_off).flatten(1)

    return tubes(order[:, n_mask:]), tubes(order[:, :n_mask])


class LatentPredictor(nn.Module):
    """Narrow transformer: visible latents + mask tokens at hidden positions -> their latents."""

    def __init__(self, enc: EncoderConfig, cfg: PretrainConfig) -> None:
        super().__init__()
        n_pos = enc.vit_max_frames * (enc.image_size // enc.vit_patch) ** 2
        d = cfg.predictor_dim
        self.inp = nn.Linear(enc.vit_dim, d)
        self.mask_token = nn.Parameter(torch.zeros(d))
        self.pos = nn.Parameter(torch.randn(n_pos, d) * 0.02)
        self.blocks = nn.ModuleList(
            Block(d, cfg.predictor_heads) for _ in range(cfg.predictor_depth)
        )
        self.norm = nn.LayerNorm(d)
        self.out = nn.Linear(d, enc.vit_dim)

    def forward(self, ctx: torch.Tensor, keep: torch.Tensor, masked: torch.Tensor) -> torch.Tensor:
        """ctx [B, n_keep, d_enc] -> predicted latents [B, n_mask, d_enc] at `masked`."""
        x = torch.cat([self.inp(ctx) + self.pos[keep], self.mask_token + self.pos[masked]], dim=1)
        for blk in self.blocks:
            x = blk(x)
        return self.out(self.norm(x[:, keep.shape[1] :]))


def variance_hinge(features: torch.Tensor, gamma: float = 1.0) -> torch.Tensor:
    """VICReg variance term: mean over channels of relu(gamma - std across the batch). [B, d]."""
    std = torch.sqrt(features.var(dim=0) + 1e-4)
    return F.relu(gamma - std).mean()


def jepa_loss(
    online: VideoViT,
    target: VideoViT,
    predictor: LatentPredictor,
    clips: torch.Tensor,
    ratio: float,
    gen: torch.Generator,
    var_weight: float = 0.0,
) -> torch.Tensor:
    """Masked latent prediction loss of one batch of clips [B, T, 3, S, S]."""
    b, t = clips.shape[:2]
    keep, masked = tube_mask(b, online.n_patches, t, ratio, gen)
    with torch.no_grad():  # stop-gradient on the target branch
        tgt = target(clips)
        tgt = F.layer_norm(tgt, tgt.shape[-1:])
        tgt = torch.gather(tgt, 1, masked[..., None].expand(-1, -1, tgt.shape[-1]))
    ctx = online(clips, keep=keep)  # [B, n_keep, d]
    loss = (predictor(ctx, keep, masked) - tgt).abs().mean()
    if var_weight > 0:
        loss = loss + var_weight * variance_hinge(ctx.mean(dim=1))
    return loss


@torch.no_grad()
def feature_spread(vit: VideoViT, clips: torch.Tensor) -> float:
    """Mean across-sample std of the pooled features: near 0 means a collapsed encoder."""
    return float(vit(clips[:, -1:]).mean(dim=1).std(dim=0).mean())


def _clips(batch: dict[str, torch.Tensor], size: int, max_frames: int) -> torch.Tensor:
    frames = batch["frames"][:, -max_frames:]  # [B, T, 3, S, S]
    b, t = frames.shape[:2]
    return resize(frames.flatten(0, 1), size).unflatten(0, (b, t))


def pretrain_encoder(
    ds: Dataset, enc_cfg: EncoderConfig, cfg: PretrainConfig, out_dir: str | Path
) -> Path:
    """Pretrain a `VideoViT` on the frames of `ds`; writes OUT/encoder.pt and returns its path."""
    from jepa_shield.progress import RunProgress

    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    online = VideoViT(enc_cfg).to(cfg.device)
    target = copy.deepcopy(online).requires_grad_(False)
    predictor = LatentPredictor(enc_cfg, cfg).to(cfg.device)
    params = [*online.parameters(), *predictor.parameters()]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    loader = DataLoader(
        ds,
        batch_size=cfg.batch_size,
        shuffle=True,
        drop_last=False,
        generator=torch.Generator().manual_seed(cfg.seed),
    )
    total = (
        cfg.epochs * len(loader)
        if cfg.max_steps is None
        else min(cfg.max_steps, cfg.epochs * len(loader))
    )
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: 0.5 * (1 + math.cos(math.pi * min(1.0, s / max(1, total))))
    )
    momentum = momentum_schedule(total, cfg)
    history: list[float] = []
    spread = float("nan")
    step = 0
    with RunProgress("pretrain jepa-vit", total, "steps") as bar:
        while step < total:
            for batch in loader:
                clips = _clips(batch, enc_cfg.image_size, enc_cfg.vit_max_frames).to(cfg.device)
                if torch.rand((), generator=gen) < cfg.single_frame_share:
                    clips = clips[:, -1:]
                loss = jepa_loss(
                    online, target, predictor, clips, cfg.mask_ratio, gen, cfg.var_weight
                )
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, 1.0)
                opt.step()
                sched.step()
                ema_update(target, online, momentum(step))
                history.append(float(loss.detach()))
                spread = feature_spread(target, clips) if step % 20 == 0 else spread
                step += 1
                bar.advance(1, f"loss {history[-1]:.4f}")
                if step >= total:
                    break
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "encoder.pt"
    payload: dict[str, Any] = {
        "encoder_config": enc_cfg.model_dump(mode="json"),
        "pretrain_config": cfg.model_dump(mode="json"),
        "target_encoder": target.state_dict(),
        "online_encoder": online.state_dict(),
        "world_model_encoder": cfg.world_model_encoder,
        "loss_history": history,
        "feature_spread": spread,
    }
    torch.save(payload, path)
    log.info(
        "pretrained jepa-vit: %d steps, loss %.4f -> %.4f, target feature spread %.4f, saved %s",
        step,
        history[0],
        history[-1],
        spread,
        path,
    )
    return path
