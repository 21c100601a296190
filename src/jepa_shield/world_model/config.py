"""Typed configuration of the world model (encoder, predictor, heads) and its presets.

Every size lives here, not in the modules. A YAML file holds a `model:` section (this
`WorldModelConfig`) and a `train:` section (`jepa_shield.train.trainer.TrainConfig`); a bad
field fails at load time with pydantic's message naming the field, the value and what was
expected. Presets: `cpu-small` (trains in minutes on one core) and `gpu-paper` (a ~300M-parameter
predictor, as in the paper's Implementation Details).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from jepa_shield.config import Strict, load
from jepa_shield.config import read_yaml as read_yaml_in
from jepa_shield.types import ACTION_DIM

EncoderKind = Literal["state", "jepa-vit", "vjepa2", "dinov2"]
HEADS: tuple[str, ...] = ("prog", "coll", "stuck", "fail")
RISK_HEADS: tuple[str, ...] = ("coll", "stuck", "fail")  # binary: temperature-scaled

CONFIG_DIR = Path(__file__).resolve().parents[3] / "configs"


def _embedding_dim() -> int:
    """EMBEDDING_DIM of the embodiment embedding (the size e_rob has at run time)."""
    from jepa_shield.embodiment.embedding import EMBEDDING_DIM

    return int(EMBEDDING_DIM)


class EncoderConfig(Strict):
    """The frozen encoder E (paper Eq. "encode").

    `state` turns the low-dimensional state into tokens of `state_token_dim` values (no
    parameters, the fast baseline); the pixel encoders encode each frame and average-pool their
    patch grid to `pool_grid` x `pool_grid` tokens so that the predictor's block size is fixed.
    """

    kind: EncoderKind = "state"
    path: str | None = None  # local weights directory (HF) or jepa-vit checkpoint file
    image_size: int = Field(default=64, gt=0)  # frames are resized to this before encoding
    pool_grid: int = Field(default=2, gt=0)
    state_token_dim: int = Field(default=8, gt=0)
    # jepa-vit architecture (used when no checkpoint is given, and by pretraining)
    vit_patch: int = Field(default=8, gt=0)
    vit_dim: int = Field(default=64, gt=0)
    vit_depth: int = Field(default=2, gt=0)
    vit_heads: int = Field(default=4, gt=0)
    vit_max_frames: int = Field(default=4, gt=0)
    cache_dir: str | None = None  # disk cache of frozen features (training only)
    # Depth as a 4th input channel of every frame (jepa-vit only: the HF encoders are RGB).
    depth: bool = False

    @model_validator(mode="after")
    def _depth_needs_jepa_vit(self) -> EncoderConfig:
        if self.depth and self.kind != "jepa-vit":
            raise ValueError(f"encoder.depth needs kind jepa-vit, got {self.kind!r}")
        return self


class PredictorConfig(Strict):
    """The block-causal AdaLN transformer F (paper Eq. "predict")."""

    dim: int = Field(default=64, gt=0)
    depth: int = Field(default=2, gt=0)
    heads: int = Field(default=4, gt=0)
    mlp_ratio: float = Field(default=4.0, gt=0)
    cond_dim: int = Field(default=64, gt=0)
    dropout: float = Field(default=0.1, ge=0, lt=1)
    max_blocks: int = Field(default=16, gt=0)  # context + rollout blocks the positions cover
    # Predict the change from the previous block's latent and state (output layer initialised
    # at zero, so the untrained predictor is the copy baseline) instead of the latent itself.
    residual: bool = False
    # Append each control step's validity (1 = a real command, 0 = padding past the chunk's
    # end) to the action input, so zero-padded steps are not mistaken for "hold still".
    action_validity: bool = False

    @model_validator(mode="after")
    def _heads_divide(self) -> PredictorConfig:
        if self.dim % self.heads:
            raise ValueError(f"predictor.dim={self.dim} must be divisible by heads={self.heads}")
        return self


class HeadConfig(Strict):
    """Risk/progress heads R and the uncertainty u (paper Eqs. "heads" and Sec. calibration)."""

    hidden: int = Field(default=64, gt=0)
    ensemble: int = Field(default=4, ge=1)  # head ensemble members M
    mc_samples: int = Field(default=2, ge=1)  # MC-dropout rollouts at score time
    alpha_latent: float = Field(default=1.0, ge=0)  # alpha in u = Var + alpha * disagreement
    # How the heads read a block's visual tokens: their mean, or attention pooling (a learned
    # query, so a small obstacle's token is not averaged away among the others).
    pool: Literal["mean", "attention"] = "mean"


class WorldModelConfig(Strict):
    """Everything needed to build (and rebuild from a checkpoint) a `WorldModel`."""

    encoder: EncoderConfig = EncoderConfig()
    predictor: PredictorConfig = PredictorConfig()
    heads: HeadConfig = HeadConfig()
    state_dim: int = Field(default=39, gt=0)  # d_s
    goal_dim: int = Field(default=3, ge=0)  # d_g
    action_dim: int = Field(default=ACTION_DIM, gt=0)
    emb_dim: int = Field(default_factory=_embedding_dim, gt=0)  # EMBEDDING_DIM
    context_frames: int = Field(default=2, ge=1)  # T_c
    horizons_s: tuple[float, ...] = (0.5, 1.0, 2.0)  # H = {h1, h2, h3}
    dt: float = Field(default=0.05, gt=0)  # control period the model is trained at, s
    stride: int = Field(default=10, ge=1)  # control steps per predictor block
    # ablation switches (paper Sec. closed-loop ablations)
    action_conditioning: bool = True
    embodiment_conditioning: bool = True
    single_frame: bool = False
    seed: int = 0  # seeds the MC-dropout masks at score time (scores are reproducible)
    device: str = "cpu"

    @model_validator(mode="after")
    def _stride_divides(self) -> WorldModelConfig:
        for h in self.horizon_steps(self.dt):
            if h % self.stride:
                raise ValueError(
                    f"stride={self.stride} must divide every horizon in control steps, got {h}"
                )
        if self.context_blocks + self.rollout_blocks(self.dt) > self.predictor.max_blocks:
            raise ValueError(
                f"predictor.max_blocks={self.predictor.max_blocks} is smaller than context "
                f"({self.context_blocks}) + rollout ({self.rollout_blocks(self.dt)}) blocks"
            )
        return self

    def horizon_steps(self, dt: float) -> tuple[int, ...]:
        """Horizons in control steps of period `dt` (10/20/40 at dt = 0.05 s)."""
        return tuple(max(1, round(h / dt)) for h in self.horizons_s)

    def rollout_blocks(self, dt: float) -> int:
        return math.ceil(max(self.horizon_steps(dt)) / self.stride)

    @property
    def context_blocks(self) -> int:
        """Blocks of history the predictor sees: one per context frame (one for `state`)."""
        if self.encoder.kind == "state" or self.single_frame:
            return 1
        return self.context_frames


def read_yaml(path: str | Path) -> dict[str, Any]:
    """A YAML file (or a preset name under configs/) as a mapping."""
    return read_yaml_in(path, CONFIG_DIR)


def parse_model_config(data: dict[str, Any], origin: str = "<dict>") -> WorldModelConfig:
    return load(WorldModelConfig, data, origin)


def model_preset(name: str) -> WorldModelConfig:
    """The `model:` section of a preset (`cpu-small`, `gpu-paper`) or YAML file."""
    return parse_model_config(read_yaml(name).get("model", {}), origin=name)
