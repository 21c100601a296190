"""The training objective, paper Eq. (total):

    L = l_pr L_pred + l_pg L_prog + l_c L_coll + l_s L_stuck + l_f L_fail + l_cal L_cal
        + l_rk L_rank

- L_pred (Eq. "lpred"): squared error of the predicted latents to stop-gradient targets,
  sum_h w_h ||z_hat_{t+h} - sg(z*_{t+h})||^2 with w_h = decay^i decaying with the horizon index
  i (plus the same for the proprioceptive token's state). Squared errors are averaged over
  tokens and channels so that the weight does not depend on the latent size.
- L_prog: squared error of sigmoid(progress logit) to the progress label in [0, 1].
- L_coll, L_stuck, L_fail: focal binary cross-entropy (Lin et al., "Focal Loss for Dense Object
  Detection", ICCV 2017): -alpha_t (1 - p_t)^gamma log p_t.
- L_cal: MMCE, the maximum mean calibration error (Kumar, Sarawagi, Jain, "Trainable
  Calibration Measures for Neural Networks from Kernel Mean Embeddings", ICML 2018), a
  differentiable kernel measure of the gap between confidence and correctness:
      MMCE^2 = 1/m^2 sum_ij (c_i - r_i)(c_j - r_j) k(r_i, r_j),   k(r, r') = exp(-|r - r'| / w)
  with r = max(p, 1 - p) the confidence and c = 1[(p > 1/2) == y] the correctness. Switched
  off entirely by `calibration: none` (the "no calibration loss" ablation).
- L_rank (Eq. "rank"): sum over pairs (i outranks j) of max(0, delta - (J_j - J_i)), optional.

Beyond the paper's window losses, the recorded candidate sets (every candidate's real outcome by
snapshot branching) are direct targets of the same heads, per candidate:

    L_cand = l_cc BCE_focal(coll_k) + l_cs BCE_focal(stuck_k) + l_cp (dprog_hat_k - dprog_k)^2

with dprog the progress change over the branch (the set's start progress is shared by its K
candidates, so the change orders them as the end progress does). These are the only targets in
which the action varies while the state does not: what makes the model read the action.
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from pydantic import Field

from jepa_shield.config import Strict
from jepa_shield.score import ScoreWeights, realised_cost
from jepa_shield.world_model.config import HEADS


class LossConfig(Strict):
    """The lambdas of Eq. (total) and the shape parameters of each term."""


    pred: float = Field(default=1.0, ge=0)
    prog: float = Field(default=1.0, ge=0)
    coll: float = Field(default=1.0, ge=0)
    stuck: float = Field(default=1.0, ge=0)
    fail: float = Field(default=1.0, ge=0)
    cal: float = Field(default=0.5, ge=0)
    rank: float = Field(default=0.0, ge=0)
    cand_coll: float = Field(default=0.0, ge=0)  # per-candidate outcome terms (L_cand)
    cand_stuck: float = Field(default=0.0, ge=0)
    cand_prog: float = Field(default=0.0, ge=0)
    calibration: Literal["mmce", "none"] = "mmce"
    mmce_width: float = Field(default=0.4, gt=0)
    focal_gamma: float = Field(default=2.0, ge=0)
    focal_alpha: float | None = Field(default=0.75, ge=0, le=1)  # weight of the positive class
    horizon_decay: float = Field(default=0.7, gt=0, le=1)
    state_weight: float = Field(default=1.0, ge=0)
    rank_margin: float = Field(default=0.1, ge=0)
    # cost weights that order realised outcomes (and predictions) for L_rank, as in Eq. "score"
    # score.ScoreWeights' (prog, coll, stuck, fail) of the realised cost L_rank orders by
    rank_cost: tuple[float, float, float, float] = (1.0, 0.5, 0.25, 0.25)


def horizon_weights(n_h: int, decay: float) -> torch.Tensor:
    """w_h = decay^i for horizon index i = 0..n_h-1 (nearest horizon weighs 1)."""
    return decay ** torch.arange(n_h, dtype=torch.float32)


def prediction_loss(
    z_hat: torch.Tensor,
    z_star: torch.Tensor,
    s_hat: torch.Tensor,
    s_star: torch.Tensor,
    w: torch.Tensor,
    state_weight: float = 1.0,
    valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """sum_h w_h [mean (z_hat - sg z*)^2 + state_weight mean (s_hat - s*)^2].

    z [B, n_h, N, d], s [B, n_h, d_s], w [n_h]; `valid` [B, n_h] bool masks out targets that do
    not exist (a horizon past the end of the episode).
    """
    err = (z_hat - z_star.detach()).pow(2).mean(dim=(2, 3))  # [B, n_h]
    err = err + state_weight * (s_hat - s_star.detach()).pow(2).mean(dim=2)
    if valid is None:
        per_h = err.mean(dim=0)
    else:
        v = valid.to(err.dtype)
        per_h = (err * v).sum(dim=0) / v.sum(dim=0).clamp(min=1.0)  # [n_h]
    return (w.to(per_h) * per_h).sum()


def _mean(loss: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of loss [..., B] over the windows whose label exists (mask [B]; None: all)."""
    if mask is None:
        return loss.mean()
    m = mask.to(loss.dtype).expand_as(loss)
    return (loss * m).sum() / m.sum().clamp(min=1.0)


def focal_bce(
    logits: torch.Tensor,
    y: torch.Tensor,
    gamma: float = 2.0,
    alpha: float | None = None,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Mean focal binary cross-entropy; gamma = 0 and alpha = None give plain BCE."""
    y = y.to(logits.dtype)
    bce = F.binary_cross_entropy_with_logits(logits, y, reduction="none")
    p = torch.sigmoid(logits)
    p_t = p * y + (1 - p) * (1 - y)
    loss = (1 - p_t).pow(gamma) * bce
    if alpha is not None:
        loss = (alpha * y + (1 - alpha) * (1 - y)) * loss
    return _mean(loss, mask)


def progress_loss(
    logits: torch.Tensor, y: torch.Tensor, mask: torch.Tensor | None = None
) -> torch.Tensor:
    return _mean((torch.sigmoid(logits) - y.to(logits.dtype)).pow(2), mask)


def mmce(probs: torch.Tensor, y: torch.Tensor, width: float = 0.4) -> torch.Tensor:
    """MMCE (Kumar et al. 2018) of binary probabilities probs [B] against labels y [B]."""
    y = y.to(probs.dtype)
    conf = torch.maximum(probs, 1 - probs)  # r_i
    correct = ((probs > 0.5).to(probs.dtype) == y).to(probs.dtype)  # c_i
    gap = correct - conf  # [B]
    kernel = torch.exp(-(conf[:, None] - conf[None, :]).abs() / width)  # [B, B]
    m = probs.shape[0]
    return torch.sqrt((gap[:, None] * gap[None, :] * kernel).sum() / m**2 + 1e-12)


def rank_loss(cost: torch.Tensor, better: torch.Tensor, margin: float) -> torch.Tensor:
    """Mean over pairs with better[i, j] (i outranks j) of max(0, margin - (J_j - J_i)).

    cost J [..., B] (lower is better), better [..., B, B] bool (leading dims: one candidate set
    each). Zero when no pair is ordered.
    """
    hinge = F.relu(margin - (cost[..., None, :] - cost[..., :, None]))  # [..., i, j]
    n = better.sum()
    if n == 0:
        return cost.sum() * 0.0
    return (hinge * better.to(hinge.dtype)).sum() / n


def predicted_cost(probs: torch.Tensor, weights: tuple[float, ...]) -> torch.Tensor:
    """J from probabilities [..., 4] (order `HEADS`), the risk part of Eq. "score": [...]."""
    wp, wc, ws, wf = weights
    return -wp * probs[..., 0] + wc * probs[..., 1] + ws * probs[..., 2] + wf * probs[..., 3]


def candidate_rank_loss(
    logits: torch.Tensor, better: torch.Tensor, cfg: LossConfig
) -> torch.Tensor:
    """L_rank over recorded candidate sets: logits [M, B, K, 4], better [B, K, K]."""
    j = predicted_cost(torch.sigmoid(logits).mean(dim=0), cfg.rank_cost)  # [B, K]
    return rank_loss(j, better, cfg.rank_margin)


def candidate_outcome_loss(
    logits: torch.Tensor, batch: dict[str, torch.Tensor], cfg: LossConfig
) -> dict[str, torch.Tensor]:
    """L_cand's terms over recorded candidate sets: logits [M, B, K, 4], labels [B, K]."""
    col = {h: logits[..., i] for i, h in enumerate(HEADS)}  # [M, B, K] each
    terms = {
        f"cand_{h}": focal_bce(col[h], batch[f"cand_{h}"].expand_as(col[h]), cfg.focal_gamma,
                               cfg.focal_alpha)
        for h in ("coll", "stuck")
    }  # fmt: skip
    start = batch["cand_prog0"][:, None]  # [B, 1] progress when the set was proposed
    change = torch.sigmoid(col["prog"]).mean(dim=0) - start  # [B, K]
    terms["cand_prog"] = (change - (batch["cand_prog"] - start)).pow(2).mean()
    return terms


def candidate_loss(
    logits: torch.Tensor, batch: dict[str, torch.Tensor], better: torch.Tensor, cfg: LossConfig
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The weighted candidate-set terms (L_cand and, with `rank` > 0, L_rank) and each term."""
    terms = candidate_outcome_loss(logits, batch, cfg)
    if cfg.rank > 0:
        terms["rank"] = candidate_rank_loss(logits, better, cfg)
    lam = {"cand_coll": cfg.cand_coll, "cand_stuck": cfg.cand_stuck, "cand_prog": cfg.cand_prog,
           "rank": cfg.rank}  # fmt: skip
    return sum((lam[k] * v for k, v in terms.items()), logits.new_zeros(())), terms


def uses_candidates(cfg: LossConfig) -> bool:
    return max(cfg.rank, cfg.cand_coll, cfg.cand_stuck, cfg.cand_prog) > 0


def window_cost(batch: dict[str, torch.Tensor], weights: tuple[float, ...]) -> torch.Tensor:
    """score.realised_cost of each window's realised outcome, the order L_rank enforces: [B]."""
    return realised_cost(batch["y_coll"].float(), batch["y_prog"].float(), batch["y_stuck"].float(),
                         batch["y_fail"].float(), ScoreWeights(*weights))


def outranks(batch: dict[str, torch.Tensor], weights: tuple[float, ...]) -> torch.Tensor:
    """[B, B] bool: window i's realised outcome is strictly better than window j's."""
    c = window_cost(batch, weights)
    return c[:, None] < c[None, :] - 1e-6


def total_loss(
    out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], cfg: LossConfig
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Eq. (total) from the model outputs (`WorldModel.forward`) and the TrainBatch labels."""
    n_h = out["z_hat"].shape[1]
    w = horizon_weights(n_h, cfg.horizon_decay)
    logits = out["logits"]  # [M, B, 4]
    col = {h: logits[..., i] for i, h in enumerate(HEADS)}  # [M, B] each
    # "label_mask" [B, 4] (HEADS order): a head learns only from windows that have its label.
    mask = batch.get("label_mask")
    known = {h: None if mask is None else mask[:, i] for i, h in enumerate(HEADS)}
    terms: dict[str, torch.Tensor] = {
        "pred": prediction_loss(
            out["z_hat"],
            out["z_star"],
            out["s_hat"],
            out["s_star"],
            w,
            cfg.state_weight,
            batch.get("future_mask"),
        ),
        "prog": progress_loss(col["prog"], batch["y_prog"].expand_as(col["prog"]), known["prog"]),
    }
    for h in ("coll", "stuck", "fail"):
        y = batch[f"y_{h}"].expand_as(col[h])
        terms[h] = focal_bce(col[h], y, cfg.focal_gamma, cfg.focal_alpha, known[h])
    probs = torch.sigmoid(logits).mean(dim=0)  # [B, 4] ensemble mean
    if cfg.calibration == "mmce":
        cal = torch.zeros((), device=probs.device)
        for h in ("coll", "stuck", "fail"):
            m = known[h]
            rows = torch.ones_like(batch[f"y_{h}"], dtype=torch.bool) if m is None else m > 0
            if bool(rows.any()):
                cal = cal + mmce(probs[rows, HEADS.index(h)], batch[f"y_{h}"][rows], cfg.mmce_width)
        terms["cal"] = cal / 3
    if cfg.rank > 0:
        j = predicted_cost(probs, cfg.rank_cost)
        terms["rank"] = rank_loss(j, outranks(batch, cfg.rank_cost), cfg.rank_margin)
    lam = {
        "pred": cfg.pred, "prog": cfg.prog, "coll": cfg.coll, "stuck": cfg.stuck,
        "fail": cfg.fail, "cal": cfg.cal, "rank": cfg.rank,
    }  # fmt: skip
    total = sum((lam[k] * v for k, v in terms.items()), torch.zeros((), device=probs.device))
    return total, terms
