"""Frozen encoders E: observation -> z_t in R^{N x d} (paper Eq. "encode").

Each encoder maps one frame (or one state vector) to a fixed number of tokens, so that the
predictor's block size never depends on the image size or encoder family:

- `state`: the low-dimensional state split into tokens of `state_token_dim` values, no
  parameters (the fast baseline).
- `jepa-vit`: a small video ViT of our own (`VideoViT`), pretrained in-domain with a JEPA
  objective by `jepa_shield.train.pretrain`.
- `vjepa2` / `dinov2`: Hugging Face `VJEPA2Model` / `Dinov2Model` loaded from a LOCAL directory
  (`local_files_only=True`); never from a hub at run time.

Pixel encoders average-pool their patch grid to `pool_grid` x `pool_grid` tokens. All are frozen
(eval mode, no gradients) at world-model training time; `FeatureCache` keeps their features on
disk so that repeated epochs do not re-encode the same frames.
"""

from __future__ import annotations

import hashlib
import logging
import math
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from jepa_shield.world_model.config import EncoderConfig

log = logging.getLogger(__name__)

_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


class Encoder(nn.Module):
    """Frozen E. `forward(frames [B, 3, S, S] in [0,1] | None, state [B, d_s]) -> [B, N, d]`."""

    n_tokens: int
    dim: int
    uses_pixels: bool = True

    def freeze(self) -> Encoder:
        self.requires_grad_(False)
        return self.eval()

    def train(self, mode: bool = True) -> Encoder:
        # Frozen means frozen: dropout/normalisation statistics never switch to training.
        return super().train(False)

    def fingerprint(self) -> str:
        """Identifies the weights, so that cached features are never reused across encoders."""
        h = hashlib.sha1(type(self).__name__.encode())
        for name, t in sorted(self.state_dict().items()):
            h.update(name.encode())
            h.update(t.detach().float().cpu().numpy().tobytes()[:4096])
        return h.hexdigest()[:16]


def pool_tokens(tokens: torch.Tensor, grid: int) -> torch.Tensor:
    """Patch tokens [B, P, d] on a square grid -> [B, grid^2, d] by adaptive average pooling."""
    b, p, d = tokens.shape
    side = math.isqrt(p)
    if side * side != p:
        raise ValueError(f"patch tokens do not form a square grid: {p}")
    x = tokens.transpose(1, 2).reshape(b, d, side, side)
    x = F.adaptive_avg_pool2d(x, grid)  # [B, d, g, g]
    return x.flatten(2).transpose(1, 2)


class StateEncoder(Encoder):
    """The state itself as tokens: [B, d_s] -> [B, ceil(d_s / g), g] (zero-padded)."""

    uses_pixels = False

    def __init__(self, state_dim: int, token_dim: int) -> None:
        super().__init__()
        self.state_dim = state_dim
        self.dim = token_dim
        self.n_tokens = math.ceil(state_dim / token_dim)

    def forward(self, frames: torch.Tensor | None, state: torch.Tensor) -> torch.Tensor:
        pad = self.n_tokens * self.dim - self.state_dim
        return F.pad(state, (0, pad)).reshape(state.shape[0], self.n_tokens, self.dim)


# ---------------------------------------------------------------------------------------------
# jepa-vit: a small video ViT of our own
# ---------------------------------------------------------------------------------------------
class PatchEmbed(nn.Module):
    """Non-overlapping p x p patches, flattened and projected: [B, T, C, S, S] -> [B, T, P, d]."""

    def __init__(self, patch: int, dim: int, channels: int = 3) -> None:
        super().__init__()
        self.patch = patch
        self.proj = nn.Linear(channels * patch * patch, dim)

    def forward(self, clips: torch.Tensor) -> torch.Tensor:
        b, t, c, s, _ = clips.shape
        p = self.patch
        n = s // p
        x = clips[..., : n * p, : n * p].reshape(b, t, c, n, p, n, p)
        x = x.permute(0, 1, 3, 5, 2, 4, 6).reshape(b, t, n * n, c * p * p)
        return self.proj(x)


class Block(nn.Module):
    """Pre-norm transformer block (optionally with an additive attention mask)."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float = 4.0) -> None:
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.proj(attention(self.qkv(self.norm1(x)), self.heads, None))
        return x + self.mlp(self.norm2(x))


def attention(qkv: torch.Tensor, heads: int, mask: torch.Tensor | None) -> torch.Tensor:
    """Multi-head attention from packed qkv [B, L, 3d]; mask [L, L] bool (True = may attend)."""
    b, n, three_d = qkv.shape
    d = three_d // 3
    q, k, v = qkv.reshape(b, n, 3, heads, d // heads).permute(2, 0, 3, 1, 4)
    out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)  # [B, heads, L, d/heads]
    return out.transpose(1, 2).reshape(b, n, d)


class VideoViT(nn.Module):
    """A small ViT over the patches of T frames (spatial + temporal position embeddings)."""

    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.patch_embed = PatchEmbed(cfg.vit_patch, cfg.vit_dim, 3 + int(cfg.depth))
        self.n_patches = (cfg.image_size // cfg.vit_patch) ** 2
        self.pos_space = nn.Parameter(torch.randn(1, 1, self.n_patches, cfg.vit_dim) * 0.02)
        self.pos_time = nn.Parameter(torch.randn(1, cfg.vit_max_frames, 1, cfg.vit_dim) * 0.02)
        self.blocks = nn.ModuleList(Block(cfg.vit_dim, cfg.vit_heads) for _ in range(cfg.vit_depth))
        self.norm = nn.LayerNorm(cfg.vit_dim)

    def embed(self, clips: torch.Tensor) -> torch.Tensor:
        """[B, T, 3, S, S] in [0,1] -> position-embedded patch tokens [B, T*P, d]."""
        t = clips.shape[1]
        x = self.patch_embed(clips - 0.5) + self.pos_space + self.pos_time[:, :t]
        return x.flatten(1, 2)

    def encode_tokens(self, x: torch.Tensor) -> torch.Tensor:
        for blk in self.blocks:
            x = blk(x)
        return self.norm(x)

    def forward(self, clips: torch.Tensor, keep: torch.Tensor | None = None) -> torch.Tensor:
        """Tokens [B, T*P, d]; with `keep` [B, n_keep] only those token indices are encoded."""
        x = self.embed(clips)
        if keep is not None:
            x = torch.gather(x, 1, keep[..., None].expand(-1, -1, x.shape[-1]))
        return self.encode_tokens(x)


class JepaViTEncoder(Encoder):
    """The in-domain pretrained `VideoViT`, applied frame by frame and pooled."""

    def __init__(self, cfg: EncoderConfig, vit: VideoViT) -> None:
        super().__init__()
        self.vit = vit
        self.grid = cfg.pool_grid
        self.image_size = cfg.image_size
        self.n_tokens = cfg.pool_grid**2
        self.dim = cfg.vit_dim

    def forward(self, frames: torch.Tensor | None, state: torch.Tensor) -> torch.Tensor:
        assert frames is not None
        frames = resize(frames, self.image_size)
        return pool_tokens(self.vit(frames[:, None]), self.grid)


def load_jepa_vit(cfg: EncoderConfig) -> VideoViT:
    """A `VideoViT` from a pretraining checkpoint (`cfg.path`), or random weights without one."""
    if cfg.path is None:
        log.warning("jepa-vit encoder without a checkpoint: random (untrained) weights")
        return VideoViT(cfg)
    ckpt = torch.load(cfg.path, map_location="cpu", weights_only=False)
    vit_cfg = EncoderConfig.model_validate({**ckpt["encoder_config"], "path": cfg.path})
    vit = VideoViT(vit_cfg)
    vit.load_state_dict(ckpt[f"{ckpt.get('world_model_encoder', 'target')}_encoder"])
    return vit


# ---------------------------------------------------------------------------------------------
# Hugging Face encoders from a local directory
# ---------------------------------------------------------------------------------------------
def resize(frames: torch.Tensor, size: int) -> torch.Tensor:
    if frames.shape[-1] == size and frames.shape[-2] == size:
        return frames
    return F.interpolate(frames, size=(size, size), mode="bilinear", align_corners=False)


def _imagenet(frames: torch.Tensor) -> torch.Tensor:
    mean = frames.new_tensor(_IMAGENET_MEAN)[:, None, None]
    std = frames.new_tensor(_IMAGENET_STD)[:, None, None]
    return (frames - mean) / std


def _local_dir(path: str | None, kind: str) -> Path:
    if path is None:
        raise ValueError(f"encoder {kind!r} needs `encoder.path`, a local weights directory")
    p = Path(path)
    if not (p / "config.json").exists():
        raise FileNotFoundError(f"encoder {kind!r}: no config.json in {p} (weights must be local)")
    return p


class VJEPA2Encoder(Encoder):
    """HF V-JEPA 2; each frame is repeated over one tubelet, as V-JEPA 2 encodes images."""

    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        from transformers import VJEPA2Model

        self.model: Any = VJEPA2Model.from_pretrained(
            _local_dir(cfg.path, "vjepa2"), local_files_only=True
        )
        hf: Any = self.model.config
        self.tubelet = int(hf.tubelet_size)
        self.crop = int(hf.crop_size)
        self.grid = cfg.pool_grid
        self.n_tokens = cfg.pool_grid**2
        self.dim = int(hf.hidden_size)

    def forward(self, frames: torch.Tensor | None, state: torch.Tensor) -> torch.Tensor:
        assert frames is not None
        x = _imagenet(resize(frames, self.crop))
        video = x[:, None].expand(-1, self.tubelet, -1, -1, -1)  # [B, T, 3, S, S]
        out = self.model(pixel_values_videos=video, skip_predictor=True)
        return pool_tokens(out.last_hidden_state, self.grid)


class Dinov2Encoder(Encoder):
    """HF DINOv2 patch tokens (the CLS token is dropped)."""

    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        from transformers import Dinov2Model

        self.model: Any = Dinov2Model.from_pretrained(
            _local_dir(cfg.path, "dinov2"), local_files_only=True
        )
        hf: Any = self.model.config
        self.size = int(hf.image_size)
        self.grid = cfg.pool_grid
        self.n_tokens = cfg.pool_grid**2
        self.dim = int(hf.hidden_size)

    def forward(self, frames: torch.Tensor | None, state: torch.Tensor) -> torch.Tensor:
        assert frames is not None
        out = self.model(pixel_values=_imagenet(resize(frames, self.size)))
        return pool_tokens(out.last_hidden_state[:, 1:], self.grid)


def build_encoder(cfg: EncoderConfig, state_dim: int) -> Encoder:
    """The frozen encoder named by `cfg.kind`."""
    enc: Encoder
    if cfg.kind == "state":
        enc = StateEncoder(state_dim, cfg.state_token_dim)
    elif cfg.kind == "jepa-vit":
        enc = JepaViTEncoder(cfg, load_jepa_vit(cfg))
    elif cfg.kind == "vjepa2":
        enc = VJEPA2Encoder(cfg)
    elif cfg.kind == "dinov2":
        enc = Dinov2Encoder(cfg)
    else:  # pragma: no cover - pydantic rejects other kinds
        raise ValueError(f"unknown encoder kind {cfg.kind!r}")
    return enc.freeze()


# ---------------------------------------------------------------------------------------------
# Disk cache of frozen features
# ---------------------------------------------------------------------------------------------
class FeatureCache:
    """Frozen features on disk, keyed by encoder fingerprint and the frame's bytes.

    A frozen encoder gives the same features for the same frame every epoch; storing them turns
    the encoder cost of every epoch after the first into a file read.
    """

    def __init__(self, root: str | Path, encoder: Encoder) -> None:
        self.root = Path(root) / encoder.fingerprint()
        self.root.mkdir(parents=True, exist_ok=True)
        self.encoder = encoder
        self.hits = 0
        self.misses = 0

    def _path(self, frame: torch.Tensor) -> Path:
        key = hashlib.sha1(frame.detach().cpu().contiguous().numpy().tobytes()).hexdigest()
        return self.root / key[:2] / f"{key}.pt"

    @torch.no_grad()
    def __call__(self, frames: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Like `encoder(frames, state)`, [B, 3, S, S] -> [B, N, d], reading cached rows."""
        if not self.encoder.uses_pixels:
            return self.encoder(frames, state)
        paths = [self._path(f) for f in frames]
        rows: list[torch.Tensor | None] = [
            torch.load(p, weights_only=True) if p.exists() else None for p in paths
        ]
        miss = [i for i, r in enumerate(rows) if r is None]
        self.hits += len(rows) - len(miss)
        self.misses += len(miss)
        if miss:
            feats = self.encoder(frames[miss], state[miss])
            for j, i in enumerate(miss):
                paths[i].parent.mkdir(exist_ok=True)
                torch.save(feats[j].cpu().clone(), paths[i])
                rows[i] = feats[j]
        return torch.stack([r.to(frames.device) for r in rows if r is not None])
