"""Protocol level 3: action-conditioned prediction and offline reranking (the paper did not
execute this level).

1. Multi-step latent prediction error ||z_hat - z*|| / ||z*|| at each horizon on the test split,
   next to the "copy" baseline that predicts no change (z_hat = z_t), and the same error
   relative to the change ||z* - z_t|| (on which the copy baseline scores exactly 1).
2. Offline reranking: at every recorded candidate set of the test episodes (K proposer chunks
   whose realised outcomes came from snapshot branching), two choices side by side: the model's
   own ranking (J's risk terms alone) and the controller's full J (with the control cost, whose
   deviation-from-nominal term favours the proposer's first candidate), each compared with the
   first candidate, random selection and the oracle, paired over the same sets; the
   within-set AUROC of p_coll (mean over mixed sets, the quantity reranking needs) beside the
   pooled AUROC.

J's weights (`choose_j_weights`) are chosen on the validation split's candidate sets, written
to the run's j_weights.json and its provenance, and used by the controller rule here.
"""

from __future__ import annotations

import csv
import json
import logging
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from jepa_shield.calibrate.metrics import within_set_auroc
from jepa_shield.config import config
from jepa_shield.score import ScoreWeights, realised_cost

log = logging.getLogger(__name__)
# J's risk terms alone: the world model's own ranking, without the control cost whose
# deviation-from-nominal term favours the proposer's first candidate.
RISK_ONLY = ScoreWeights(ctrl=0.0)


J_FILE = "j_weights.json"
# The grid `choose_j_weights` searches: progress keeps weight 1 (J's scale is arbitrary).
J_GRID = {"coll": (0.25, 0.5, 1.0, 2.0, 4.0), "stuck": (0.0, 0.25, 0.5), "u": (0.0, 0.3)}


def run_weights(run_dir: str | Path) -> ScoreWeights:
    """The J weights recorded with a run (its j_weights.json), else the defaults."""
    path = Path(run_dir) / J_FILE
    return (
        ScoreWeights(**json.loads(path.read_text())["weights"]) if path.exists() else ScoreWeights()
    )


@config
class Level3Config:
    split: str = "test"
    batch_size: int = 64
    max_sets: int | None = None  # cap on candidate sets scored (None: all)


def scored_sets(
    model: Any, data_dir: str, episodes: list[int], max_sets: int | None = None
) -> list[tuple[Any, Any, Any, int, int]]:
    """(risk, candidates, recorded sets, set index, episode) of every candidate set of
    `episodes`."""
    from jepa_shield.data.lerobot import DatasetReader
    from jepa_shield.embodiment import load_embodiment
    from jepa_shield.types import ActionChunks, Observation

    reader = DatasetReader(data_dir)
    emb = load_embodiment(reader.info["robot_type"])
    t_c = model.cfg.context_frames
    out: list[tuple[Any, Any, Any, int, int]] = []
    for e in episodes:
        ep = reader.load_episode(e, depth=model.cfg.encoder.depth)
        cs = ep.candidates
        if cs is None:
            continue
        img = next(iter(ep.images.values())) if ep.images else None
        for m in range(cs.n_sets):
            if max_sets is not None and len(out) >= max_sets:
                break
            t = int(cs.frame_index[m])
            ctx = np.clip(np.arange(t - t_c + 1, t + 1), 0, ep.length - 1)
            obs = Observation(
                state=ep.state[t].astype(np.float64),
                rgb=img[ctx] if img is not None else None,
                depth=ep.depth[ctx] if ep.depth is not None else None,
                goal=ep.goal[t].astype(np.float64) if ep.goal is not None else None,
                stamp=t * emb.dt,
            )
            cand = ActionChunks(cs.actions[m].astype(np.float64), emb.dt, emb.mask)
            out.append((model.score(obs, cand, emb), cand, cs, m, e))
    return out


def rerank_sets(model: Any, data_dir: str, episodes: list[int], cfg: Level3Config,
                weights: ScoreWeights = ScoreWeights()) -> dict[str, np.ndarray]:
    """Score every candidate set of `episodes`; realised outcomes of each selection rule."""
    from jepa_shield.score import score_candidates

    rows: dict[str, list[Any]] = {}
    for risk, cand, cs, m, e in scored_sets(model, data_dir, episodes, cfg.max_sets):
        t = int(cs.frame_index[m])
        j_full = score_candidates(
            risk, cand, weights, nominal=cand.actions[0]
        )  # [K] controller's J
        j_risk = score_candidates(risk, cand, RISK_ONLY)  # [K] the model's own ranking
        # No per-candidate failure label: an episode fails once, not a candidate.
        cost = realised_cost(
            cs.collision[m].astype(float), cs.progress[m], cs.stuck[m].astype(float), 0.0
        )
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
        rows.setdefault("p_coll", []).append(risk.p_coll)
        rows.setdefault("y_coll", []).append(cs.collision[m].astype(float))
    return {k: np.asarray(v) for k, v in rows.items()}


def choose_j_weights(run_dir: str | Path, data_dir: str, split: str = "val") -> dict[str, Any]:
    """J's weights that pick the best realised outcome on `split`'s candidate sets (never test).

    Grid search (`J_GRID`) over the collision, stuck and uncertainty weights of the controller's
    full J; the objective is the mean realised cost (the default weights' risk terms) of the
    picked candidates. Writes j_weights.json and the run's provenance; returns the record.
    """
    from dataclasses import replace
    from itertools import product

    from jepa_shield.data.provenance import dataset_episodes, record
    from jepa_shield.data.windows import WindowDataset
    from jepa_shield.score import score_candidates
    from jepa_shield.train.trainer import load_run_config, window_config
    from jepa_shield.world_model.model import load_run

    model = load_run(run_dir)
    wc = window_config(load_run_config(Path(run_dir) / "config.yaml"))
    sets = scored_sets(model, data_dir, WindowDataset(data_dir, split, wc).episodes)  # type: ignore[arg-type]
    base = ScoreWeights()
    costs = [
        realised_cost(cs.collision[m].astype(float), cs.progress[m], cs.stuck[m].astype(float), 0.0)
        for _, _, cs, m, _ in sets
    ]

    def objective(w: ScoreWeights) -> float:
        picks = [
            int(np.argmin(score_candidates(r, c, w, nominal=c.actions[0]))) for r, c, *_ in sets
        ]
        return (
            float(np.mean([cost[k] for cost, k in zip(costs, picks, strict=True)])) if sets else 0.0
        )

    default_cost = objective(base)
    best, best_cost = base, default_cost
    for c, s, u in product(*J_GRID.values()):  # the defaults stay unless strictly beaten
        w = replace(base, coll=c, stuck=s, u=u)
        if (cost := objective(w)) < best_cost - 1e-9:
            best, best_cost = w, cost
    rec = {"weights": asdict(best), "split": split, "sets": len(sets), "objective": best_cost,
           "default_objective": default_cost, "grid": J_GRID}  # fmt: skip
    (Path(run_dir) / J_FILE).write_text(json.dumps(rec, indent=2))
    eps = {str(data_dir): dataset_episodes(data_dir, split, wc.split_seed)}
    record(run_dir, "selected", eps, j_weights=asdict(best))
    return rec


def latent_errors(pred: dict[str, np.ndarray], horizons: list[str]) -> dict[str, dict[str, float]]:
    """Per horizon, over windows whose horizon exists: mean (and sd) of the predictor's and the
    copy baseline's error relative to ||z*||, and the predictor's summed error over the summed
    change sum ||z_hat - z*|| / sum ||z* - z_t|| (the copy baseline's is 1 by definition)."""
    out = {}
    for i, h in enumerate(horizons):
        ok = pred["future_mask"][:, i] > 0
        if not ok.any():
            out[h] = dict.fromkeys(
                ("predictor", "predictor_sd", "copy", "copy_sd", "vs_change"), float("nan")
            )
            continue
        lat, cp = pred["latent_err"][ok, i], pred["copy_err"][ok, i]
        out[h] = {
            "predictor": float(lat.mean()),
            "predictor_sd": float(lat.std()),
            "copy": float(cp.mean()),
            "copy_sd": float(cp.std()),
            "vs_change": float(
                pred["abs_err"][ok, i].sum() / max(pred["change"][ok, i].sum(), 1e-12)
            ),
        }
    return out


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
        m, c, f, r, o = (
            sets[f"{rule}_{name}"][mask].astype(float)
            for rule in ("model", "controller", "first", "random", "oracle")
        )
        out.append(
            [
                name,
                *(f"{x.mean():.3f}" for x in (m, c, f, r, o)),
                f"{_paired_p(name, m, f):.3g}",
                f"{_paired_p(name, c, f):.3g}",
                f"{_paired_p(name, m, r):.3g}",
            ]
        )
    return out


def run_level3(
    data_dir: str, run_dir: str, out_dir: str | Path, cfg: Level3Config = Level3Config()
) -> dict[str, Any]:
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
    refuse_overlap(
        run_dir,
        [(e["task"], e["seed"]) for e in eps],
        f"level 3 on the {cfg.split} split of {data_dir}",
    )
    ds = WindowDataset(data_dir, cfg.split, wc)  # type: ignore[arg-type]
    pred = predict(model, ds, cfg.batch_size)
    horizons = [f"{h:g} s" for h in m.horizons_s]
    lat = latent_errors(pred, horizons)
    lat_rows = [
        [
            h,
            f"{v['predictor']:.3f} ± {v['predictor_sd']:.3f}",
            f"{v['copy']:.3f} ± {v['copy_sd']:.3f}",
            f"{v['vs_change']:.3f}",
        ]
        for h, v in lat.items()
    ]
    weights = run_weights(run_dir)
    sets = rerank_sets(model, data_dir, ds.episodes, cfg, weights)
    n_sets = int(sets["mixed"].size) if sets else 0
    summary: dict[str, Any] = {
        "config": asdict(cfg), "windows": len(ds), "sets": n_sets,
        "latent_error": {h: v["predictor"] for h, v in lat.items()},
        "copy_error": {h: v["copy"] for h, v in lat.items()},
        "latent": lat, "j_weights": asdict(weights),
    }  # fmt: skip
    header = HEADER
    rerank_md = "No candidate sets in the test episodes."
    if n_sets:
        ws = within_set_auroc(sets["y_coll"], np.clip(sets["p_coll"], 0.0, 1.0))
        summary["within_set_auroc_coll"] = asdict(ws)
        all_rows = _compare(sets, np.ones(n_sets, bool))
        summary["rerank_all"] = all_rows
        first = {r: float(sets[f"{r}_picks_first"].mean()) for r in ("model", "controller")}
        summary["picks_first"] = first
        rerank_md = (
            f"Collision AUROC of p_coll within sets (mean over the {ws.mixed_sets} sets with both "
            f"outcomes): {ws.mean:.3f}; pooled over all candidates: {ws.pooled:.3f}.\n\n"
            f"All {n_sets} sets (the first candidate is chosen in {100 * first['model']:.1f}% of "
            f"them by the model's ranking, {100 * first['controller']:.1f}% by the controller's J):"
            "\n\n" + markdown_table(header, all_rows)
        )
        mixed = sets["mixed"]
        if mixed.sum() >= 2:
            mixed_rows = _compare(sets, mixed)
            summary["rerank_mixed"] = mixed_rows
            rerank_md += (
                f"\n\nDecision-relevant (mixed) sets only: {int(mixed.sum())} of {n_sets}:\n\n"
                + markdown_table(header, mixed_rows)
            )
        with open(out / "rerank_sets.csv", "w", newline="") as f:
            w = csv.writer(f)
            keys = sorted(k for k in sets if k not in ("p_coll", "y_coll"))  # per-set columns
            w.writerow(keys)
            w.writerows(zip(*(sets[k] for k in keys), strict=True))
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    md = f"""# Level 3: action-conditioned prediction and offline reranking

Episodes: the {cfg.split} split of `{data_dir}`, {describe_episodes(eps)}. Model: \
{describe(run_dir)}
(none of these episodes is one the model was trained, selected or calibrated on: checked).

Latent prediction error ||z_hat - z*|| / ||z*|| on the {cfg.split} split ({len(ds)} windows),
next to the copy baseline (z_hat = z_t):

{markdown_table(["horizon", "predictor", "copy baseline", "predictor error / change"], lat_rows)}

The last column is sum ||z_hat - z*|| / sum ||z* - z_t|| over the windows: the copy baseline's
is exactly 1, and a predictor below 1 predicts part of what changes. Windows whose horizon lies
past the episode's end are left out.

Offline reranking on recorded candidate sets (realised outcomes from snapshot branching). Columns
are mean realised outcomes of the candidate each rule selects: "model" = arg-min of J's risk
terms alone (the world model's own ranking); "controller" = arg-min of the full J the controller
uses (weights {asdict(weights)}, chosen on the validation split when the run has
j_weights.json), with the control cost whose deviation-from-nominal term favours \
the proposer's first
candidate; random = expectation over the set. p-values (paired over the same sets): exact
McNemar (binary outcomes) or Wilcoxon signed-rank (progress, and against random's expectation).

{rerank_md}
"""
    from jepa_shield.eval.html import write_html

    (out / "README.md").write_text(md)
    write_html(out / "README.md")
    return summary
