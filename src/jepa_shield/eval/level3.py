"""Protocol level 3: action-conditioned prediction and offline reranking (the paper did not
execute this level).

1. Multi-step latent prediction error ||z_hat - z*|| / ||z*|| at each horizon on the test split,
   next to the "copy" baseline that predicts no change (z_hat = z_t).
2. Offline reranking: at every recorded candidate set of the test episodes (K proposer chunks
   whose realised outcomes came from snapshot branching), the scorer's choice is compared with
   the proposer's first candidate, random selection and the oracle, paired over the same sets.
"""

from __future__ import annotations

import csv
import json
import logging
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from jepa_shield.config import config
from jepa_shield.score import realised_cost

log = logging.getLogger(__name__)


@config
class Level3Config:
    split: str = "test"
    batch_size: int = 64
    max_sets: int | None = None  # cap on candidate sets scored (None: all)


def rerank_sets(model: Any, data_dir: str, episodes: list[int], cfg: Level3Config) -> dict[str, np.ndarray]:
    """Score every candidate set of `episodes`; realised outcomes of each selection rule."""
    from jepa_shield.data.lerobot import DatasetReader
    from jepa_shield.embodiment import load_embodiment
    from jepa_shield.score import score_candidates
    from jepa_shield.types import ActionChunks, Observation

    reader = DatasetReader(data_dir)
    emb = load_embodiment(reader.info["robot_type"])
    t_c = model.cfg.context_frames
    rows: dict[str, list[Any]] = {}
    n = 0
    for e in episodes:
        ep = reader.load_episode(e, depth=False)
        cs = ep.candidates
        if cs is None:
            continue
        img = next(iter(ep.images.values())) if ep.images else None
        for m in range(cs.n_sets):
            if cfg.max_sets is not None and n >= cfg.max_sets:
                break
            t = int(cs.frame_index[m])
            ctx = np.clip(np.arange(t - t_c + 1, t + 1), 0, ep.length - 1)
            obs = Observation(
                state=ep.state[t].astype(np.float64),
                rgb=img[ctx] if img is not None else None,
                goal=ep.goal[t].astype(np.float64) if ep.goal is not None else None,
                stamp=t * emb.dt,
            )
            cand = ActionChunks(cs.actions[m].astype(np.float64), emb.dt, emb.mask)
            j = score_candidates(model.score(obs, cand, emb), cand, nominal=cand.actions[0])
            # No per-candidate failure label: an episode fails once, not a candidate.
            cost = realised_cost(cs.collision[m].astype(float), cs.progress[m], cs.stuck[m].astype(float), 0.0)
            picks = {"scorer": int(np.argmin(j)), "first": 0, "oracle": int(np.argmin(cost))}
            for rule, k in picks.items():
                for name in ("collision", "progress", "success", "stuck"):
                    rows.setdefault(f"{rule}_{name}", []).append(getattr(cs, name)[m, k])
            for name in ("collision", "progress", "success", "stuck"):  # random: expectation
                rows.setdefault(f"random_{name}", []).append(float(np.mean(getattr(cs, name)[m])))
            rows.setdefault("mixed", []).append(bool(cs.mixed()[m]))
            rows.setdefault("episode", []).append(e)
            rows.setdefault("frame", []).append(t)
            n += 1
    return {k: np.asarray(v) for k, v in rows.items()}


def _compare(sets: dict[str, np.ndarray], mask: np.ndarray) -> list[list[str]]:
    from jepa_shield.eval.stats import mcnemar_exact, paired_wilcoxon

    out = []
    for name in ("collision", "success", "progress", "stuck"):
        s = sets[f"scorer_{name}"][mask].astype(float)
        f = sets[f"first_{name}"][mask].astype(float)
        r = sets[f"random_{name}"][mask].astype(float)
        o = sets[f"oracle_{name}"][mask].astype(float)
        p_first = p_random = float("nan")  # paired tests need at least two sets
        if s.size >= 2:
            if name == "progress":
                p_first = paired_wilcoxon(s, f).p_value
            else:
                p_first = mcnemar_exact(s.astype(bool), f.astype(bool)).p_value
            p_random = paired_wilcoxon(s, r).p_value
        out.append([name, f"{s.mean():.3f}", f"{f.mean():.3f}", f"{r.mean():.3f}", f"{o.mean():.3f}",
                    f"{p_first:.3g}", f"{p_random:.3g}"])  # fmt: skip
    return out


def run_level3(data_dir: str, run_dir: str, out_dir: str | Path, cfg: Level3Config = Level3Config()) -> dict[str, Any]:
    from jepa_shield.data.provenance import (
        dataset_episodes,
        describe,
        describe_episodes,
        refuse_overlap,
    )
    from jepa_shield.data.windows import WindowDataset
    from jepa_shield.eval.level2 import predict
    from jepa_shield.eval.level4 import markdown_table
    from jepa_shield.train.trainer import load_run_config, window_config
    from jepa_shield.world_model.model import load_run

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = load_run(run_dir)
    m = model.cfg
    wc = window_config(load_run_config(Path(run_dir) / "config.yaml"))
    eps = dataset_episodes(data_dir, cfg.split, wc.split_seed)
    refuse_overlap(run_dir, [(e["task"], e["seed"]) for e in eps], f"level 3 on the {cfg.split} split of {data_dir}")
    ds = WindowDataset(data_dir, cfg.split, wc)  # type: ignore[arg-type]
    pred = predict(model, ds, cfg.batch_size)
    horizons = [f"{h:g} s" for h in m.horizons_s]
    lat_rows = [
        [h, f"{pred['latent_err'][:, i].mean():.3f} ± {pred['latent_err'][:, i].std():.3f}",
         f"{pred['copy_err'][:, i].mean():.3f} ± {pred['copy_err'][:, i].std():.3f}"]
        for i, h in enumerate(horizons)
    ]  # fmt: skip
    sets = rerank_sets(model, data_dir, ds.episodes, cfg)
    n_sets = int(sets["mixed"].size) if sets else 0
    summary: dict[str, Any] = {
        "config": asdict(cfg), "windows": len(ds), "sets": n_sets,
        "latent_error": {h: float(pred["latent_err"][:, i].mean()) for i, h in enumerate(horizons)},
        "copy_error": {h: float(pred["copy_err"][:, i].mean()) for i, h in enumerate(horizons)},
    }  # fmt: skip
    header = ["outcome", "scorer", "first", "random", "oracle", "p vs first", "p vs random"]
    rerank_md = "No candidate sets in the test episodes."
    if n_sets:
        all_rows = _compare(sets, np.ones(n_sets, bool))
        summary["rerank_all"] = all_rows
        rerank_md = f"All {n_sets} sets:\n\n" + markdown_table(header, all_rows)
        mixed = sets["mixed"]
        if mixed.sum() >= 2:
            mixed_rows = _compare(sets, mixed)
            summary["rerank_mixed"] = mixed_rows
            rerank_md += (f"\n\nDecision-relevant (mixed) sets only: {int(mixed.sum())} of {n_sets}:\n\n"
                          + markdown_table(header, mixed_rows))  # fmt: skip
        with open(out / "rerank_sets.csv", "w", newline="") as f:
            w = csv.writer(f)
            keys = sorted(sets)
            w.writerow(keys)
            w.writerows(zip(*(sets[k] for k in keys), strict=True))
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    md = f"""# Level 3: action-conditioned prediction and offline reranking

Episodes: the {cfg.split} split of `{data_dir}`, {describe_episodes(eps)}. Model: {describe(run_dir)}
(none of these episodes is one the model was trained, selected or calibrated on: checked).

Latent prediction error ||z_hat - z*|| / ||z*|| on the {cfg.split} split ({len(ds)} windows),
next to the copy baseline (z_hat = z_t):

{markdown_table(["horizon", "predictor", "copy baseline"], lat_rows)}

Offline reranking on recorded candidate sets (realised outcomes from snapshot branching). Columns
are mean realised outcomes of the candidate each rule selects; random = expectation over the set.
p-values: exact McNemar (binary outcomes) or Wilcoxon signed-rank (progress) vs the proposer's
first candidate, Wilcoxon vs random.

{rerank_md}
"""
    from jepa_shield.eval.html import write_html

    (out / "README.md").write_text(md)
    write_html(out / "README.md")
    return summary
