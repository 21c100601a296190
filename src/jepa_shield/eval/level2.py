"""Protocol level 2: frozen-encoder risk prediction (paper Table "Level 2", Figs. "Reliability
diagram" and "ROC and precision-recall").

Per seed, every row is trained on the train split, temperature-scaled on the calibration split,
given its operating threshold (recall 0.90 for p_coll) on the validation split, and reported on
the test split. The splits are by episode and disjoint (data/windows.py).
"""

from __future__ import annotations

import copy
import csv
import json
import logging
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from jepa_shield.config import config

log = logging.getLogger(__name__)

# Row name -> overrides of the run configuration (None: not a trained model).
ROWS: dict[str, dict[str, Any] | None] = {
    "random": None,
    "rule-based": None,
    "single-frame": {"model": {"single_frame": True}},
    "state": {"model": {"encoder": {"kind": "state"}}},
    "no-action": {"model": {"action_conditioning": False}},
    "no-calibration-loss": {"train": {"losses": {"calibration": "none"}}},
    "full": {},
}
DEFAULT_ROWS = tuple(ROWS)
METRICS = ("auroc", "auprc", "f1", "fnr", "brier", "ece")


@config
class Level2Config:
    config: str = "configs/cpu-small.yaml"
    seeds: tuple[int, ...] = (0, 1, 2)
    rows: tuple[str, ...] = DEFAULT_ROWS
    encoder_path: str | None = None  # pretrained jepa-vit checkpoint for the pixel rows
    vjepa2_dir: str | None = None  # local HF weights: adds a "vjepa2" row
    dinov2_dir: str | None = None  # local HF weights: adds a "dinov2" row
    target_recall: float = 0.9
    train_overrides: dict[str, Any] | None = None  # e.g. {"epochs": 1} for quick runs
    batch_size: int = 64


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out.get(k, {}), v) if isinstance(v, dict) else v
    return out


def row_overrides(cfg: Level2Config) -> dict[str, dict[str, Any] | None]:
    rows = {r: ROWS[r] for r in cfg.rows}
    if cfg.vjepa2_dir:
        rows["vjepa2"] = {"model": {"encoder": {"kind": "vjepa2", "path": cfg.vjepa2_dir}}}
    if cfg.dinov2_dir:
        rows["dinov2"] = {"model": {"encoder": {"kind": "dinov2", "path": cfg.dinov2_dir}}}
    return rows


def run_config(cfg: Level2Config, over: dict[str, Any], seed: int) -> Any:
    from jepa_shield.train.trainer import RunConfig
    from jepa_shield.world_model.config import read_yaml

    data = read_yaml(cfg.config)
    if cfg.encoder_path:
        data = _merge(data, {"model": {"encoder": {"path": cfg.encoder_path}}})
    data = _merge(
        data, {"train": {"seed": seed, **(cfg.train_overrides or {})}, "model": {"seed": seed}}
    )
    return RunConfig.model_validate(_merge(data, over))


# ----------------------------------------------------------------------------------------------
def predict(model: Any, ds: Any, batch_size: int) -> dict[str, np.ndarray]:
    """Per-window labels, raw head probabilities, ensemble variance and latent errors."""
    import torch
    from torch.utils.data import DataLoader

    from jepa_shield.world_model.config import HEADS

    model.eval()
    out: dict[str, list[np.ndarray]] = {}
    with torch.no_grad():
        for batch in DataLoader(ds, batch_size=batch_size, shuffle=False):
            res = model(batch, 0.0)
            probs = model.heads.probabilities(res["logits"])  # [M, B, 4]
            mean = probs.mean(0)
            for i, h in enumerate(HEADS):
                out.setdefault(f"p_{h}", []).append(mean[:, i].numpy())
                out.setdefault(f"l_{h}", []).append(res["logits"][..., i].T.numpy())  # [B, M] raw
                out.setdefault(f"var_{h}", []).append(probs[..., i].var(0, unbiased=False).numpy())
            for h in ("coll", "stuck", "fail", "prog"):
                out.setdefault(f"y_{h}", []).append(batch[f"y_{h}"].numpy())
            # Normalised latent error per horizon ||z_hat - z*|| / ||z*|| and the copy baseline.
            zs = res["z_star"].flatten(2)  # [B, n_h, N*d]
            err = (res["z_hat"].flatten(2) - zs).norm(dim=-1) / zs.norm(dim=-1).clamp_min(1e-8)
            out.setdefault("latent_err", []).append(err.numpy())
            z0 = model.encode(
                batch["frames"][:, -1] if model.encoder.uses_pixels else None, batch["state"]
            ).flatten(1)  # [B, N*d]
            copy_err = (z0[:, None] - zs).norm(dim=-1) / zs.norm(dim=-1).clamp_min(1e-8)
            out.setdefault("copy_err", []).append(copy_err.numpy())
            # Unnormalised: the predictor's error and the change ||z* - z_t|| (the copy error).
            out.setdefault("abs_err", []).append(
                (res["z_hat"].flatten(2) - zs).norm(dim=-1).numpy()
            )
            out.setdefault("change", []).append((zs - z0[:, None]).norm(dim=-1).numpy())
            fm = batch.get("future_mask", torch.ones(zs.shape[:2], dtype=torch.bool))
            out.setdefault("future_mask", []).append(fm.float().numpy())
            out.setdefault("episode", []).append(batch["episode"].numpy())
    return {k: np.concatenate(v) for k, v in out.items()}


class ShuffledActions:
    """A window dataset whose action chunks (and their masks) are those of other windows, in a
    seeded permutation: a model that reads the actions predicts worse on it."""

    def __init__(self, ds: Any, seed: int) -> None:
        self.ds = ds
        self.perm = np.random.default_rng(seed).permutation(len(ds))

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int) -> dict[str, Any]:
        other = self.ds[int(self.perm[i])]
        return {**self.ds[i], "actions": other["actions"], "action_mask": other["action_mask"]}


def _raw_auroc(pred: dict[str, np.ndarray]) -> float:
    from jepa_shield.calibrate.metrics import auroc

    y = pred["y_coll"]
    return auroc(y, pred["p_coll"]) if 0 < y.mean() < 1 else float("nan")


def rule_based(ds: Any) -> np.ndarray:
    """A geometric one-step check: 1 if the first commanded step takes the hand out of the
    Sawyer's workspace box or below the table-top clearance, else 0. It knows no obstacles."""
    from jepa_shield.embodiment import load_embodiment
    from jepa_shield.types import EE_LINEAR

    emb = load_embodiment("sawyer")
    lo = np.array(emb.kinematics.workspace_lower)
    hi = np.array(emb.kinematics.workspace_upper)
    p = []
    for i in range(len(ds)):
        item = ds[i]
        hand = item["state"].numpy()[:3]
        nxt = hand + item["actions"].numpy()[0, EE_LINEAR] * emb.dt
        p.append(float(np.any(nxt < lo) or np.any(nxt > hi)))
    return np.asarray(p)


def _calibrate(
    logits_cal: np.ndarray, y_cal: np.ndarray, logits: np.ndarray
) -> tuple[np.ndarray, float]:
    """Temperature of ensemble logits [n, M] fitted on the calibration split, applied to
    `logits`."""
    from jepa_shield.calibrate.temperature import ensemble_probability, fit_ensemble_temperature

    t = 1.0
    if y_cal.min() != y_cal.max():  # with one class no finite temperature exists
        t = fit_ensemble_temperature(logits_cal, y_cal)
    return ensemble_probability(logits, t), t


def calibrate_run(run_dir: str | Path, data_dir: str, alpha: float = 0.1,
                  delta: float | None = None, batch_size: int = 64) -> dict[str, Any]:
    """Fit the run's head temperatures and the conformal p_coll threshold on the calibration
    split; writes temperatures.json (applied by `load_run`) and conformal.json."""
    from jepa_shield.calibrate.conformal import ConformalRejector
    from jepa_shield.calibrate.temperature import ensemble_probability, fit_ensemble_temperature
    from jepa_shield.data.provenance import dataset_episodes, record
    from jepa_shield.train.trainer import load_run_config
    from jepa_shield.world_model.config import HEADS, RISK_HEADS
    from jepa_shield.world_model.model import load_run

    run = Path(run_dir)
    model = load_run(run)
    model.set_temperatures(dict.fromkeys(HEADS, 1.0))
    pred = predict(model, _split(run, data_dir, "calib"), batch_size)
    temps = {}
    for h in RISK_HEADS:  # binary heads only: progress is a regression head, never scaled
        y = pred[f"y_{h}"]
        temps[h] = fit_ensemble_temperature(pred[f"l_{h}"], y) if 0 < y.mean() < 1 else 1.0
    (run / "temperatures.json").write_text(json.dumps(temps, indent=2))
    p_coll = ensemble_probability(pred["l_coll"], temps["coll"])
    rej = ConformalRejector.fit(p_coll, pred["y_coll"], alpha, delta)
    (run / "conformal.json").write_text(json.dumps(rej.to_dict(), indent=2))
    split_seed = load_run_config(run / "config.yaml").train.split_seed
    record(run, "calibrated", {str(data_dir): dataset_episodes(data_dir, "calib", split_seed)})
    return {"temperatures": temps, "conformal": rej.to_dict(), "n_calib": int(p_coll.size),
            "n_pos": int(pred["y_coll"].sum())}  # fmt: skip


def _split(run: Path, data_dir: str, split: str) -> Any:
    from jepa_shield.data.windows import WindowDataset
    from jepa_shield.train.trainer import load_run_config, window_config

    return WindowDataset(data_dir, split, window_config(load_run_config(run / "config.yaml")))  # type: ignore[arg-type]


def evaluate_row(
    name: str, over: dict[str, Any] | None, seed: int, data_dir: str, out_dir: Path,
    cfg: Level2Config,
) -> tuple[dict[str, Any], dict[str, dict[str, np.ndarray]]]:
    """Train (if a model row) and evaluate one row for one seed."""
    from jepa_shield.calibrate.metrics import prediction_metrics
    from jepa_shield.data.provenance import check_disjoint_splits
    from jepa_shield.data.windows import WindowDataset
    from jepa_shield.train.losses import uses_candidates
    from jepa_shield.train.trainer import build_datasets, candidate_sets, fit, window_config
    from jepa_shield.world_model.model import load_run

    base = run_config(cfg, over or {}, seed)
    check_disjoint_splits(data_dir, base.train.split_seed)
    wc = window_config(base)
    splits = {s: WindowDataset(data_dir, s, wc) for s in ("val", "calib", "test")}
    preds: dict[str, dict[str, np.ndarray]] = {}
    if over is None:
        from jepa_shield.calibrate.temperature import logit

        rng = np.random.default_rng(seed)
        for s, ds in splits.items():
            y = np.array([float(ds[i]["y_coll"]) for i in range(len(ds))])
            p = rng.random(len(ds)) if name == "random" else rule_based(ds)
            preds[s] = {"y_coll": y, "p_coll": p, "l_coll": logit(p)[:, None]}
    else:
        run_dir = out_dir / "runs" / f"{name}-seed{seed}"
        train_ds, val_ds = build_datasets(data_dir, base)
        sets: tuple[Any, Any] = (None, None)
        if uses_candidates(base.train.losses):  # the row trains on the candidate sets too
            sets = (candidate_sets(data_dir, base, "train"), candidate_sets(data_dir, base, "val"))
        fit(base, train_ds, val_ds, run_dir, True, *sets)
        model = load_run(run_dir)
        preds = {s: predict(model, ds, cfg.batch_size) for s, ds in splits.items()}
        if name == "full":  # action conditioning: the same windows with each other's actions
            preds["shuffled"] = predict(
                model, ShuffledActions(splits["test"], seed), cfg.batch_size
            )
    cal, t = _calibrate(preds["calib"]["l_coll"], preds["calib"]["y_coll"], preds["test"]["l_coll"])
    val_cal, _ = _calibrate(
        preds["calib"]["l_coll"], preds["calib"]["y_coll"], preds["val"]["l_coll"]
    )
    preds["test"]["p_coll_cal"] = cal
    preds["val"]["p_coll_cal"] = val_cal
    # The operating point comes from the validation split; when it holds no positive (a few
    # held-out episodes can), from the calibration split, which is just as disjoint from test.
    op_split = "val" if preds["val"]["y_coll"].any() else "calib"
    op_p = val_cal if op_split == "val" else _calibrate(
        preds["calib"]["l_coll"], preds["calib"]["y_coll"], preds["calib"]["l_coll"])[0]
    pm = prediction_metrics(
        preds[op_split]["y_coll"], op_p, preds["test"]["y_coll"], cal, cfg.target_recall
    )
    if "shuffled" in preds:
        from jepa_shield.calibrate.metrics import auroc

        y = preds["shuffled"]["y_coll"]
        shuffled = auroc(y, preds["shuffled"]["p_coll"]) if 0 < y.mean() < 1 else float("nan")
    row = {
        "row": name,
        "seed": seed,
        "temperature": t,
        **{k: getattr(pm, k) for k in METRICS},
        "auroc_raw": _raw_auroc(preds["test"]),
        "auroc_shuffled": shuffled if "shuffled" in preds else None,
        "threshold": pm.threshold,
        "threshold_split": op_split,
        "n_test": int(preds["test"]["y_coll"].size),
        "pos_rate_test": float(preds["test"]["y_coll"].mean()),
    }
    return row, preds


def run_level2(data_dir: str, out_dir: str | Path, cfg: Level2Config) -> dict[str, Any]:
    from rich.progress import Progress

    from jepa_shield.calibrate.metrics import uncertainty_error_correlation
    from jepa_shield.data.provenance import dataset_episodes, describe_episodes
    from jepa_shield.eval.figures import reliability_figure, roc_pr_figure
    from jepa_shield.eval.level4 import markdown_table
    from jepa_shield.eval.stats import mean_sd

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = row_overrides(cfg)
    results: list[dict[str, Any]] = []
    with open(out / "predictions.csv", "w", newline="") as f, Progress() as progress:
        w = csv.writer(f)
        w.writerow(["row", "seed", "split", "label", "p_raw", "p_calibrated"])
        bar = progress.add_task("level 2 rows", total=len(rows) * len(cfg.seeds))
        for seed in cfg.seeds:
            for name, over in rows.items():
                log.info("level 2: %s, seed %d", name, seed)
                row, preds = evaluate_row(name, over, seed, data_dir, out, cfg)
                results.append(row)
                for split in ("val", "test"):
                    p = preds[split]
                    for y, pr, pc in zip(p["y_coll"], p["p_coll"], p["p_coll_cal"], strict=True):
                        w.writerow([name, seed, split, int(y), f"{pr:.6f}", f"{pc:.6f}"])
                if name == "full" and seed == cfg.seeds[0]:
                    test = preds["test"]
                    reliability_figure(
                        test["y_coll"],
                        test["p_coll"],
                        test["p_coll_cal"],
                        out / "reliability.png",
                        title="p_coll, test split",
                    )
                    if 0 < test["y_coll"].mean() < 1:
                        roc_pr_figure(
                            test["y_coll"],
                            test["p_coll_cal"],
                            out / "roc_pr.png",
                            threshold=row["threshold"] if np.isfinite(row["threshold"]) else None,
                            title="p_coll, test split",
                        )
                    corr = uncertainty_error_correlation(
                        test["var_coll"], np.abs(test["p_coll_cal"] - test["y_coll"])
                    )
                    row["u_error_spearman"] = corr.spearman
                    row["latent_err"] = test["latent_err"].mean(0).tolist()
                    row["copy_err"] = test["copy_err"].mean(0).tolist()
                progress.advance(bar)
    with open(out / "per_seed.csv", "w", newline="") as f:
        keys = ["row", "seed", *METRICS, "temperature", "threshold", "threshold_split", "n_test",
                "pos_rate_test"]
        dw = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        dw.writeheader()
        dw.writerows(results)
    table = []
    for name in rows:
        rs = [r for r in results if r["row"] == name]
        table.append([name, *(mean_sd([r[m] for r in rs]).format() for m in METRICS)])
    header = [
        "row",
        "AUROC",
        "AUPRC",
        "F1",
        f"FNR@recall {cfg.target_recall}",
        "Brier",
        "ECE (15 eq.-mass)",
    ]
    with open(out / "table.csv", "w", newline="") as f:
        csv.writer(f).writerows([header, *table])
    summary = {"config": asdict(cfg), "results": results}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    full = next((r for r in results if r["row"] == "full" and "u_error_spearman" in r), None)
    extra = ""
    if full is not None:
        extra = (
            f"\nUncertainty (ensemble variance of p_coll) vs realised error |p - y|, Spearman "
            f"rho = {full['u_error_spearman']:.3f} (full model, seed {cfg.seeds[0]}).\n"
        )
    shuffle = [(r["auroc_raw"], r["auroc_shuffled"]) for r in results if r["row"] == "full"]
    if shuffle:
        extra += (
            "\nAction shuffle (full model, test windows given each other's action chunks): "
            "collision AUROC "
            + "; ".join(f"{a:.3f} with its own actions, {b:.3f} shuffled" for a, b in shuffle)
            + " (per seed).\n"
        )
    pos = np.mean([r["pos_rate_test"] for r in results])
    test_eps = dataset_episodes(
        data_dir, "test", run_config(cfg, {}, cfg.seeds[0]).train.split_seed
    )
    md = f"""# Level 2: frozen-encoder risk prediction (collision head)

Episodes: the test split of `{data_dir}`, {describe_episodes(test_eps)}; every row is trained,
selected and calibrated on that dataset's other episodes, whose scenes are checked to be disjoint.
Mean ± sd over seeds {list(cfg.seeds)}; test split, {results[0]["n_test"]} windows, positive rate
{100 * pos:.1f}%. Threshold for F1/FNR chosen at recall {cfg.target_recall} on the
{"/".join(sorted({r["threshold_split"] for r in results}))} split (validation, or calibration when
the validation episodes hold no collision); probabilities temperature-scaled on \
the calibration split.

{markdown_table(header, table)}
{extra}
![reliability](reliability.png)

![ROC and precision-recall](roc_pr.png)
"""
    from jepa_shield.eval.html import write_html

    (out / "README.md").write_text(md)
    write_html(out / "README.md")
    return summary
