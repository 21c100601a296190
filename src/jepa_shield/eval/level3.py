"""Protocol level 3: action-conditioned prediction and offline reranking (the paper did not
execute this level).

1. Multi-step latent prediction error ||z_hat - z*|| / ||z*|| at each horizon on the test split,
   next to the "copy" baseline that predicts no change (z_hat = z_t).
2. Offline reranking: at every recorded candidate set of the test episodes (K proposer chunks
   whose realised outcomes came from snapshot branching), two choices side by side: the model's
   own ranking (J's risk terms alone) and the controller's full J (with the control cost, whose
   deviation-from-nominal term favours the proposer's first candidate), each compared with the
   first candidate, random selection and the oracle, paired over the same sets.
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
from jepa_shield.score import ScoreWeights, realised_cost

log = logging.getLogger(__name__)
# J's risk terms alone: the world model's own ranking, without the control cost whose
# deviation-from-nominal term favours the proposer's first candidate.
RISK_ONLY = ScoreWeights(ctrl=0.0)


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
            risk = model.score(obs, cand, emb)
            j_full = score_candidates(risk, cand, nominal=cand.actions[0])  # [K] the controller's J
            j_risk = score_candidates(risk, cand, RISK_ONLY)  # [K] the model's own ranking
            # No per-candidate failure label: an episode fails once, not a candidate.
            cost = realised_cost(cs.collision[m].astype(float), cs.progress[m], cs.stuck[m].astype(float), 0.0)
            picks = {"model": int(np.argmin(j_risk)), "controller": int(np.argmin(j_full)), "first": 0,
                     "oracle": int(np.argmin(cost))}  # fmt: skip
            for rule, k in picks.items():
                for name in ("collision", "progress", "success", "stuck"):
                    rows.setdefault(f"{rule}_{name}", []).append(getattr(cs, name)[m, k])
            for name in ("collision", "progress", "success", "stuck"):  # random: expectation
                rows.setdefault(f"random_{name}", []).append(float(np.mean(getattr(cs, name)[m])))
            rows.setdefault("mixed", []).append(bool(cs.mixed()[m]))
            for rule in ("model", "controller"):
                rows.setdefault(f"{rule}_picks_first", []).append(picks[rule] == 0)
            rows.setdefault("episode", []).append(e)
            rows.setdefault("frame", []).append(t)
            n += 1
    return {k: np.asarray(v) for k, v in rows.items()}


def _paired_p(name: str, a: np.ndarray, b: np.ndarray) -> float:
    """Paired test of two selections' realised outcomes over the same sets (nan below two)."""
    from jepa_shield.eval.stats import mcnemar_exact, paired_wilcoxon

    if a.size < 2:
        return float("nan")
    if name == "progress" or not np.all((b == 0) | (b == 1)):
        return paired_wilcoxon(a, b).p_value
    return mcnemar_exact(a.astype(bool), b.astype(bool)).p_value


HEADER = ["outcome", "model (risk terms)", "controller (full J)", "first", "random", "oracle",
          "p model vs first", "p controller vs first", "p model vs random"]  # fmt: skip


def _compare(sets: dict[str, np.ndarray], mask: np.ndarray) -> list[list[str]]:
    out = []
    for name in ("collision", "success", "progress", "stuck"):
        m, c, f, r, o = (sets[f"{rule}_{name}"][mask].astype(float)
                         for rule in ("model", "controller", "first", "random", "oracle"))  # fmt: skip
        out.append([name, *(f"{x.mean():.3f}" for x in (m, c, f, r, o)), f"{_paired_p(name, m, f):.3g}",
                    f"{_paired_p(name, c, f):.3g}", f"{_paired_p(name, m, r):.3g}"])  # fmt: skip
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
    header = HEADER
    rerank_md = "No candidate sets in the test episodes."
    if n_sets:
        all_rows = _compare(sets, np.ones(n_sets, bool))
        summary["rerank_all"] = all_rows
        first = {r: float(sets[f"{r}_picks_first"].mean()) for r in ("model", "controller")}
        summary["picks_first"] = first
        rerank_md = (f"All {n_sets} sets (the first candidate is chosen in {100 * first['model']:.1f}% of "
                     f"them by the model's ranking, {100 * first['controller']:.1f}% by the controller's J):"
                     "\n\n" + markdown_table(header, all_rows))  # fmt: skip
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
are mean realised outcomes of the candidate each rule selects: "model" = arg-min of J's risk
terms alone (the world model's own ranking); "controller" = arg-min of the full J the controller
uses, with the control cost whose deviation-from-nominal term favours the proposer's first
candidate; random = expectation over the set. p-values (paired over the same sets): exact
McNemar (binary outcomes) or Wilcoxon signed-rank (progress, and against random's expectation).

{rerank_md}
"""
    from jepa_shield.eval.html import write_html

    (out / "README.md").write_text(md)
    write_html(out / "README.md")
    return summary
