"""A short world-model training run on a small collected dataset, every loss before and after.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/train_short.py \
        [--data data/local/train-short-mw10-clutter] [--suite mw10-clutter] [--episodes 240] \
        [--config configs/cpu-small.yaml] [--encoder ENC.pt] [--out runs/train-short] \
        [--epochs 8] [--patience 3] [--select-on loss] [--set train.lr=3e-4 ...]

1. Collects `--episodes` episodes of `--suite` into `--data` (no candidate sets; resumes, so an
   existing dataset is reused and only missing episodes are collected).
2. Pretrains the jepa-vit encoder on the train split's frames (unless `--encoder` is given).
3. Evaluates the freshly initialised model (the exact one `fit` starts from) on the train and
   validation splits: every loss term at step 0.
4. Trains (`fit`), evaluating the validation split after every epoch; the epoch with the lowest
   validation `--select-on` is kept (early stopping after `--patience` epochs without
   improvement).
5. Prints every loss term at step 0 and for the kept epoch, on train and validation, the
   held-out collision AUROC and Brier against a constant predictor (AUROC 0.5; Brier of the
   training positive rate), and the same for the test split, which nothing here selects on.

Nothing is asserted: the numbers are printed as they come out.
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from torch.utils.data import Dataset

from jepa_shield.train.trainer import (
    build_datasets,
    evaluate,
    fit,
    infer_dims,
    initial_model,
    pretrain_from_dir,
    run_config_with,
    window_config,
    with_data_embodiments,
)
from jepa_shield.world_model import WorldModel
from jepa_shield.world_model.config import read_yaml

TERMS = ("loss", "pred", "prog", "coll", "stuck", "fail", "cal")


def ensure_dataset(data: Path, suite: str, episodes: int) -> float:
    """Collect the missing episodes (none if the dataset is complete); CPU-seconds spent."""
    from jepa_shield.collect import CollectConfig, collect

    t0 = time.process_time()
    cfg = CollectConfig(suite=suite, episodes=episodes, candidate_every=0)
    r = collect(cfg, data, resume=(data / "meta").exists(), progress=True)
    print(f"data: {r.total_episodes} {suite} episodes in {data} ({len(r.committed_now)} collected "
          f"now); success {r.success_rate:.0%}, collided {r.collision_rate:.0%}")
    return time.process_time() - t0


def with_overrides(config: str, sets: list[str], out: Path) -> Path:
    """The run configuration with `section.field=value` (or `train.losses.field=value`) set."""
    data = read_yaml(config)
    for item in sets:
        key, _, raw = item.partition("=")
        *path, field = key.split(".")
        node = data
        for part in path:
            node = node.setdefault(part, {})
        node[field] = yaml.safe_load(raw)
    out.mkdir(parents=True, exist_ok=True)
    path_out = out / "config_in.yaml"
    path_out.write_text(yaml.safe_dump(data, sort_keys=False))
    return path_out


def positive_rate(ds: Dataset, head: str) -> float:
    return float(np.mean([float(ds[i][f"y_{head}"]) for i in range(len(ds))]))  # type: ignore[arg-type]


def constant_brier(rate: float, ds: Dataset, head: str) -> float:
    """Brier score of always predicting `rate` (the training positive rate)."""
    y = np.array([float(ds[i][f"y_{head}"]) for i in range(len(ds))])  # type: ignore[arg-type]
    return float(np.mean((rate - y) ** 2))


def fmt(v: float) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.4f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/local/train-short-mw10-clutter")
    ap.add_argument("--suite", default="mw10-clutter")
    ap.add_argument("--episodes", type=int, default=240)
    ap.add_argument("--config", default="configs/cpu-small.yaml")
    ap.add_argument("--encoder", default=None, help="jepa-vit checkpoint (default: pretrain one)")
    ap.add_argument("--out", default="runs/train-short")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--patience", type=int, default=3)
    ap.add_argument("--select-on", default="loss")
    ap.add_argument("--set", action="append", default=[], help="section.field=value override")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    out, data = Path(args.out), Path(args.data)
    t_start = time.process_time()

    cpu_collect = ensure_dataset(data, args.suite, args.episodes)
    cfg_path = with_overrides(args.config, args.set, out)
    cfg = run_config_with(cfg_path, args.encoder, epochs=args.epochs)
    t0 = time.process_time()
    if args.encoder is None and cfg.model.encoder.kind == "jepa-vit":
        enc = pretrain_from_dir(cfg, data, out / "encoder")
        cfg = run_config_with(cfg_path, str(enc), epochs=args.epochs)
    cpu_pretrain = time.process_time() - t0
    tc = cfg.train.model_copy(
        update={"keep_best": True, "select_on": args.select_on, "patience": args.patience}
    )
    cfg = with_data_embodiments(cfg.model_copy(update={"train": tc}), data)
    train_ds, val_ds = build_datasets(data, cfg)
    from jepa_shield.data.windows import WindowDataset

    test_ds = WindowDataset(data, "test", window_config(cfg))
    cfg = infer_dims(cfg, train_ds)

    t0 = time.process_time()
    m0 = initial_model(cfg, train_ds)
    before = {"train": evaluate(m0, train_ds, cfg), "val": evaluate(m0, val_ds, cfg)}
    _, summary = fit(cfg, train_ds, val_ds, out / "run", resume=False)
    cpu_train = time.process_time() - t0
    best = summary["best"]
    model = WorldModel.load(out / "run" / "model_best.pt", device=cfg.train.device)
    after = {s: evaluate(model, ds, cfg) for s, ds in
             (("train", train_ds), ("val", val_ds), ("test", test_ds))}

    n_ep = {s: len(getattr(ds, "episodes", [])) for s, ds in
            (("train", train_ds), ("val", val_ds), ("test", test_ds))}
    print(f"\nconfig {args.config} {' '.join(args.set)}; encoder {cfg.model.encoder.kind}; "
          f"windows train {len(train_ds)} / val {len(val_ds)} / test {len(test_ds)} "  # type: ignore[arg-type]
          f"(episodes {n_ep['train']} / {n_ep['val']} / {n_ep['test']})")
    rates = {s: positive_rate(ds, "coll") for s, ds in
             (("train", train_ds), ("val", val_ds), ("test", test_ds))}
    print(f"collision-positive windows: train {rates['train']:.1%}, val {rates['val']:.1%}, "
          f"test {rates['test']:.1%}")
    print(f"trained {summary['step']} of {summary['total']} steps; kept epoch {best['epoch']} "
          f"(step {best['step']}, lowest val {best['metric']} {best['value']:.4f})")
    print("\n| term | train step 0 | train kept | val step 0 | val kept |")
    print("|---|---|---|---|---|")
    for t in TERMS:
        cells = [before["train"][t], after["train"][t], before["val"][t], after["val"][t]]
        print(f"| {t} | " + " | ".join(fmt(c) for c in cells) + " |")
    print("\n| split | coll AUROC | constant | coll Brier | constant (train rate) | "
          "stuck AUROC | fail AUROC |")
    print("|---|---|---|---|---|---|---|")
    for s, ds in (("val", val_ds), ("test", test_ds)):
        r = after[s]
        print(f"| {s}{' (not used for selection)' if s == 'test' else ''} | "
              f"{fmt(r['auroc_coll'])} | 0.5 | {fmt(r['brier_coll'])} | "
              f"{fmt(constant_brier(rates['train'], ds, 'coll'))} | {fmt(r['auroc_stuck'])} | "
              f"{fmt(r['auroc_fail'])} |")
    print(f"\nval coll AUROC at step 0: {fmt(before['val']['auroc_coll'])}; "
          f"per epoch: {epoch_aurocs(out / 'run' / 'metrics.csv')}")
    total = time.process_time() - t_start
    print(f"CPU seconds: collect {cpu_collect:.0f}, pretrain {cpu_pretrain:.0f}, "
          f"evaluate + train {cpu_train:.0f}, total {total:.0f}")


def epoch_aurocs(path: Path) -> str:
    import csv

    rows: list[dict[str, Any]] = [r for r in csv.DictReader(path.open()) if r["split"] == "val"]
    return ", ".join(f"{float(r['auroc_coll']):.3f}" for r in rows)


if __name__ == "__main__":
    main()
