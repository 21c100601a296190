"""Risk and progress heads R (paper Eq. "heads") and the uncertainty u (Sec. calibration).

R reads the rollout features at every horizon and e_rob: a shared trunk, a per-embodiment
adapter (FiLM from e_rob, so that an embodiment is a point in embedding space rather than a
lookup-table entry), and an ensemble of M small output heads. Each emits four logits
(prog, coll, stuck, fail). Temperatures are buffers, default 1, set by post-hoc calibration
(temperature scaling, Guo et al. 2017) of the binary heads only (progress is a regression head)
and applied only when probabilities are formed.

    u = mean_{risk heads} Var_m[p_m] + alpha * mean_m ||z_hat_m(t+h1) - mean_m z_hat(t+h1)||^2

(variance over head-ensemble members x MC-dropout rollouts; latent disagreement at the first
horizon, per element so that alpha does not depend on the latent size).
"""

from __future__ import annotations

import torch
from torch import nn

from jepa_shield.world_model.config import HEADS, RISK_HEADS, HeadConfig
from jepa_shield.world_model.predictor import Drop, dropout


class EnsembleLinear(nn.Module):
    """M independent linear maps in one einsum: [M, B, i] (or one input [B, i] that every
    member reads, as one [B, i] x [i, M*o] matrix multiply) -> [M, B, o]."""

    def __init__(self, members: int, d_in: int, d_out: int) -> None:
        super().__init__()
        bound = d_in**-0.5
        self.weight = nn.Parameter(torch.empty(members, d_in, d_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.zeros(members, 1, d_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:
            return torch.einsum("bi,mio->mbo", x, self.weight) + self.bias
        return torch.einsum("mbi,mio->mbo", x, self.weight) + self.bias


class RiskHeads(nn.Module):
    """Rollout features [B, n_h, F] + e_rob [B, E] -> logits [M, B, 4] (order of `HEADS`)."""

    temperature: torch.Tensor  # [4] buffer, one per head

    def __init__(self, cfg: HeadConfig, n_horizons: int, feat_dim: int, emb_dim: int, p: float):
        super().__init__()
        self.cfg = cfg
        self.p = p
        h = cfg.hidden
        self.trunk = nn.Sequential(
            nn.LayerNorm(n_horizons * feat_dim), nn.Linear(n_horizons * feat_dim, h), nn.GELU()
        )
        self.adapter = nn.Linear(emb_dim, 2 * h)  # FiLM scale and shift from e_rob
        self.member_hidden = EnsembleLinear(cfg.ensemble, h, h)
        self.member_out = EnsembleLinear(cfg.ensemble, h, len(HEADS))
        self.act = nn.GELU()
        self.register_buffer("temperature", torch.ones(len(HEADS)))

    def forward(
        self,
        features: torch.Tensor,
        emb: torch.Tensor,
        use_emb: bool = True,
        drop: Drop | None = None,
    ) -> torch.Tensor:
        drop = drop or Drop()
        x = self.trunk(features.flatten(1))  # [B, h]
        if use_emb:
            scale, shift = self.adapter(emb).chunk(2, dim=-1)
            x = x * (1 + scale) + shift
        x = dropout(x, self.p, drop.active, drop.gen, drop.samples)  # [B, h]
        return self.member_out(self.act(self.member_hidden(x)))  # [M, B, 4]

    def probabilities(self, logits: torch.Tensor) -> torch.Tensor:
        """Temperature-scaled probabilities, same shape as `logits` [..., 4]."""
        return torch.sigmoid(logits / self.temperature)

    def set_temperatures(self, temps: dict[str, float]) -> None:
        for name, t in temps.items():
            if name not in HEADS:
                raise KeyError(f"unknown head {name!r}; expected one of {HEADS}")
            if not t > 0:
                raise ValueError(f"temperature of {name!r} must be > 0, got {t}")
            if name not in RISK_HEADS and t != 1.0:
                # Temperature scaling calibrates a probability; progress is a regression
                # target, and scaling its logit only distorts the predicted value.
                raise ValueError(f"head {name!r} is a regression head: no temperature (got {t})")
            self.temperature[HEADS.index(name)] = float(t)

    def temperatures(self) -> dict[str, float]:
        return {n: float(self.temperature[i]) for i, n in enumerate(HEADS)}


def uncertainty(probs: torch.Tensor, z_first: torch.Tensor, alpha: float) -> torch.Tensor:
    """u [K] from samples: probs [S, K, 4] (S = members x MC rollouts), z_first [R, K, N, d]."""
    risk = probs[..., [HEADS.index(h) for h in RISK_HEADS]]  # [S, K, 3]
    head_var = risk.var(dim=0, unbiased=False).mean(dim=-1)  # [K]
    dev = z_first - z_first.mean(dim=0, keepdim=True)  # [R, K, N, d]
    latent = dev.pow(2).mean(dim=(2, 3)).mean(dim=0)  # [K]
    return head_var + alpha * latent
