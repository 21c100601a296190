"""Recorded candidate sets as training items for L_rank (paper Eq. "rank").

The collector restores the simulator at a sampled step t and executes K candidate chunks open
loop, recording what each one really did (collision, stuck, progress, success within its
horizon). Within one set every candidate starts from the same state, so the realised outcomes
order the candidates, and the pairwise margin loss teaches the model to rank them the same way
(the motivation of Sudhakar et al.: pairwise supervision from success/failure rollouts is what
lets a critic discriminate the small differences that matter).

Item ("CandidateBatch", batched by the DataLoader):
  "frames" [T_c, 3, S, S], "state" [d_s], "goal" [d_g], "emb" [E] as in TrainBatch;
  "cand_actions" [K, H, A]; "cand_coll", "cand_stuck", "cand_success" [K] float; "cand_prog" [K]
  (progress at the branch's end), "cand_prog0" (progress at t), "cand_steps" [K] int (steps the
  branch ran, < H where the episode ended), "episode".
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from jepa_shield.data.windows import WindowConfig, WindowDataset
from jepa_shield.score import ScoreWeights, realised_cost


class CandidateSetDataset(Dataset[dict[str, torch.Tensor]]):
    """One item per recorded candidate set of the episodes of one split."""

    def __init__(
        self, root: str | Path, split: str, cfg: WindowConfig, emb: np.ndarray | None = None
    ) -> None:
        # The window dataset resolves the split, the camera and the embedding the same way.
        self.windows = WindowDataset(root, split, cfg, emb=emb)  # type: ignore[arg-type]
        self.cfg = cfg
        self.sets: list[tuple[int, int]] = []  # (episode, set index)
        self._cands = {}
        for e in self.windows.episodes:
            c = self.windows.reader.load_candidates(e)
            if c is None:
                continue
            self._cands[e] = c
            self.sets += [(e, m) for m in range(c.n_sets)]

    def __len__(self) -> int:
        return len(self.sets)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        e, m = self.sets[i]
        c = self._cands[e]
        ep = self.windows.episode(e)
        t = int(c.frame_index[m])
        n = ep.length
        ctx = np.clip(np.arange(t - self.cfg.context_frames + 1, t + 1), 0, n - 1)
        goal = ep.goal[t] if ep.goal is not None else np.zeros(0, np.float32)
        return {
            "frames": self.windows.frames(ep, ctx),
            "state": torch.from_numpy(ep.state[t].astype(np.float32)),
            "goal": torch.from_numpy(np.asarray(goal, np.float32)),
            "emb": torch.from_numpy(self.windows.emb),
            "cand_actions": torch.from_numpy(c.actions[m].astype(np.float32)),  # [K, H, A]
            "cand_coll": torch.from_numpy(c.collision[m].astype(np.float32)),
            "cand_stuck": torch.from_numpy(c.stuck[m].astype(np.float32)),
            "cand_success": torch.from_numpy(c.success[m].astype(np.float32)),
            "cand_prog": torch.from_numpy(c.progress[m].astype(np.float32)),
            "cand_prog0": torch.tensor(float(ep.progress[t])),
            "cand_steps": torch.from_numpy(c.steps[m].astype(np.int64)),
            "episode": torch.tensor(e, dtype=torch.int64),
        }


def candidate_outranks(batch: dict[str, torch.Tensor], weights: tuple[float, ...]) -> torch.Tensor:
    """[B, K, K] bool: within each set, candidate i's realised outcome beats candidate j's."""
    # No per-candidate failure label: an episode fails once, not a candidate.
    cost = realised_cost(batch["cand_coll"], batch["cand_prog"], batch["cand_stuck"], 0.0,
                         ScoreWeights(*weights))  # [B, K]
    return cost[..., :, None] < cost[..., None, :] - 1e-6


@torch.no_grad()
def predict_sets(model: Any, ds: Dataset, batch_size: int = 16) -> dict[str, np.ndarray]:
    """Per-candidate predictions of every set of `ds`: "p_<head>" [S, K] (ensemble mean,
    temperature-scaled) next to the realised "cand_<outcome>" [S, K] and "episode" [S]."""
    from torch.utils.data import DataLoader

    from jepa_shield.world_model.config import HEADS

    was_training = model.training
    model.eval()
    out: dict[str, list[np.ndarray]] = {}
    for batch in DataLoader(ds, batch_size=batch_size, shuffle=False):
        batch = {k: v.to(model.device) for k, v in batch.items()}
        probs = model.heads.probabilities(model.forward_candidates(batch)).mean(dim=0)  # [B, K, 4]
        for i, h in enumerate(HEADS):
            out.setdefault(f"p_{h}", []).append(probs[..., i].cpu().numpy())
        for key in ("cand_coll", "cand_stuck", "cand_prog", "cand_prog0", "episode"):
            out.setdefault(key, []).append(batch[key].cpu().numpy())
    model.train(was_training)
    return {k: np.concatenate(v) for k, v in out.items()}


def candidate_metrics(model: Any, ds: Dataset, batch_size: int = 16) -> dict[str, float]:
    """Within-set (mean over mixed sets) and pooled AUROC of p_coll on recorded sets."""
    import warnings

    from jepa_shield.calibrate.metrics import within_set_auroc

    pred = predict_sets(model, ds, batch_size)
    with warnings.catch_warnings():  # a split without a mixed set reports nan, as it should
        warnings.simplefilter("ignore")
        w = within_set_auroc(pred["cand_coll"], pred["p_coll"])
    return {"cand_auroc_coll": w.mean, "cand_auroc_pooled": w.pooled,
            "cand_mixed_sets": float(w.mixed_sets)}  # fmt: skip
