"""World-model training: `jepa-shield train --config configs/cpu-small.yaml --data DIR --out RUN`.

AdamW with linear warm-up and cosine decay, seeded, rich progress bar, metrics to CSV
(`metrics.csv`, one row per logged step and per validation), a checkpoint every `ckpt_every`
steps that a re-run of the same command resumes from (model, optimiser, schedule, step, RNG
state; the data order is a function of (seed, epoch), so a resumed run sees the same batches as
an uninterrupted one). Teacher forcing is annealed linearly from `tf_start` to `tf_end` over
the first `tf_anneal` fraction of training (paper Sec. "Prediction loss").

Under `torchrun` (WORLD_SIZE > 1) the same code runs DistributedDataParallel (gloo on CPU,
nccl on CUDA): every rank reads its own equal-length shard of each epoch's permutation; rank 0
writes metrics and checkpoints.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import yaml
from pydantic import Field
from torch.utils.data import DataLoader, Dataset, Subset
from torch.utils.data._utils.collate import default_collate

from jepa_shield.config import ConfigError, Strict, load
from jepa_shield.train.candidates import candidate_metrics, candidate_outranks
from jepa_shield.train.losses import LossConfig, candidate_loss, total_loss, uses_candidates
from jepa_shield.train.pretrain import PretrainConfig
from jepa_shield.world_model.config import WorldModelConfig, read_yaml
from jepa_shield.world_model.encoders import FeatureCache
from jepa_shield.world_model.model import WorldModel

log = logging.getLogger(__name__)

METRIC_FIELDS = (
    "step", "epoch", "split", "lr", "teacher_forcing", "loss", "pred", "prog", "coll", "stuck",
    "fail", "cal", "rank", "cand_coll", "cand_stuck", "cand_prog", "auroc_coll", "auroc_stuck",
    "auroc_fail", "brier_coll", "cand_auroc_coll", "cand_auroc_pooled", "n",
)  # fmt: skip
# Validation metrics where higher is better (model selection maximises them).
HIGHER_IS_BETTER = (
    "auroc_coll",
    "auroc_stuck",
    "auroc_fail",
    "cand_auroc_coll",
    "cand_auroc_pooled",
)


class TrainConfig(Strict):
    """The `train:` section of a run configuration."""


    lr: float = Field(default=3e-4, gt=0)
    weight_decay: float = Field(default=0.05, ge=0)
    batch_size: int = Field(default=32, gt=0)
    epochs: int = Field(default=5, gt=0)
    max_steps: int | None = Field(default=None, gt=0)  # caps epochs * steps_per_epoch
    warmup_steps: int = Field(default=20, ge=0)
    min_lr_ratio: float = Field(default=0.05, ge=0, le=1)
    grad_clip: float = Field(default=1.0, gt=0)
    seed: int = 0
    tf_start: float = Field(default=1.0, ge=0, le=1)
    tf_end: float = Field(default=0.0, ge=0, le=1)
    tf_anneal: float = Field(default=0.6, gt=0, le=1)
    losses: LossConfig = LossConfig()
    log_every: int = Field(default=10, gt=0)
    ckpt_every: int = Field(default=50, gt=0)
    num_workers: int = Field(default=0, ge=0)
    device: str = "cpu"
    embodiments: tuple[str, ...] = ("sawyer",)  # embodiments the data covers (checked in score)
    no_failure_data: bool = False  # ablation: drop windows of failed episodes
    split_seed: int = 0
    window: dict[str, Any] = Field(
        default_factory=dict
    )  # extra WindowConfig fields for the data helper
    stop_after_steps: int | None = Field(default=None, gt=0)  # simulated interruption (tests)
    rank_sets_per_step: int = Field(
        default=4, gt=0
    )  # recorded candidate sets per step (L_cand, L_rank)
    # Model selection on the validation split (evaluated after every epoch): keep the epoch
    # with the lowest `select_on` as model_best.pt, and stop after `patience` epochs without
    # improvement (None: run every epoch). model.pt is always the last epoch's weights.
    keep_best: bool = False
    # a key of `evaluate` (loss, pred, coll, ..., cand_auroc_coll with candidate sets) or "risk"
    select_on: str = "loss"
    patience: int | None = Field(default=None, gt=0)


class RunConfig(Strict):

    model: WorldModelConfig = WorldModelConfig()
    train: TrainConfig = TrainConfig()
    pretrain: PretrainConfig = PretrainConfig()


def load_run_config(path: str | Path, overrides: dict[str, Any] | None = None) -> RunConfig:
    """A YAML run configuration (or preset name), with optional section-level overrides."""
    data = read_yaml(path)
    for section, fields in (overrides or {}).items():
        data.setdefault(section, {}).update(fields)
    return load(RunConfig, data, str(path))


# ---------------------------------------------------------------------------------------------
# schedules
# ---------------------------------------------------------------------------------------------
def lr_factor(step: int, total: int, warmup: int, min_ratio: float) -> float:
    """Linear warm-up, then cosine decay from 1 to `min_ratio` at `total`."""
    if step < warmup:
        return (step + 1) / warmup
    frac = min(1.0, (step - warmup) / max(1, total - warmup))
    return min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * frac))


def teacher_forcing(step: int, total: int, cfg: TrainConfig) -> float:
    frac = min(1.0, step / max(1.0, cfg.tf_anneal * total))
    return cfg.tf_start + (cfg.tf_end - cfg.tf_start) * frac


# ---------------------------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------------------------
def without_failures(ds: Dataset) -> Dataset:
    """The "no failure data" ablation: only windows of episodes that ended in success."""
    keep = [i for i in range(len(ds)) if float(ds[i]["y_fail"]) < 0.5]  # type: ignore[arg-type]
    log.info("no-failure-data ablation: kept %d of %d windows", len(keep), len(ds))  # type: ignore[arg-type]
    return Subset(ds, keep)


def window_config(cfg: RunConfig) -> Any:
    """The windows a run trains and is evaluated on: exactly the model's context and horizons;
    the rest (stride, end policy, ...) is up to the YAML's `train.window`."""
    from jepa_shield.data.windows import WindowConfig

    m = cfg.model
    horizons = m.horizon_steps(m.dt)
    wfields: dict[str, Any] = {
        "context_frames": m.context_frames,
        "horizon_steps": max(horizons),
        "horizons": horizons,
        "split_seed": cfg.train.split_seed,
        "depth": m.encoder.depth,
        **cfg.train.window,
    }
    return WindowConfig(**wfields)


DataDirs = str | Path | Sequence[str | Path]


def data_dirs(data_dir: DataDirs) -> list[str | Path]:
    """One dataset directory or several (pooled) as a list."""
    return [data_dir] if isinstance(data_dir, str | Path) else list(data_dir)


def build_datasets(data_dir: DataDirs, cfg: RunConfig) -> tuple[Dataset, Dataset]:
    """Train/val `WindowDataset`s of a collected dataset (episode splits by the data helper).

    Several directories are pooled (`PooledWindows`): each dataset is split on its own and its
    items carry its own robot's e_rob.
    """
    from jepa_shield.data.windows import PooledWindows, WindowDataset

    wc = window_config(cfg)
    log.info("window configuration: %s", wc)
    dirs = data_dirs(data_dir)
    if len(dirs) == 1:
        return WindowDataset(dirs[0], "train", wc), WindowDataset(dirs[0], "val", wc)
    return PooledWindows(dirs, "train", wc), PooledWindows(dirs, "val", wc)


def data_embodiments(data_dir: DataDirs, mapping: str | None = None) -> tuple[str, ...]:
    """The robot types the datasets were recorded with, in order, without repeats."""
    from jepa_shield.data.lerobot_source import open_dataset

    robots = [str(open_dataset(d, mapping).info["robot_type"]) for d in data_dirs(data_dir)]
    return tuple(dict.fromkeys(robots))


def infer_dims(cfg: RunConfig, ds: Dataset) -> RunConfig:
    """The run configuration with d_s, d_g and the embedding size taken from the data (a
    model configured without a goal input, goal_dim 0, keeps none)."""
    item = ds[0]
    dims = {
        "state_dim": int(item["state"].shape[-1]),
        "goal_dim": int(item["goal"].shape[-1]) if cfg.model.goal_dim else 0,
        "emb_dim": int(item["emb"].shape[-1]),
    }
    changed = {k: v for k, v in dims.items() if getattr(cfg.model, k) != v}
    if not changed:
        return cfg
    log.info("model dimensions from the data: %s", changed)
    model = WorldModelConfig.model_validate({**cfg.model.model_dump(), **changed})
    return cfg.model_copy(update={"model": model})


def epoch_batches(n: int, bs: int, seed: int, epoch: int, rank: int, world: int) -> list[list[int]]:
    """This rank's batches of one epoch: a (seed, epoch)-determined permutation, equal shards."""
    gen = torch.Generator().manual_seed(seed * 1_000_003 + epoch)
    perm = torch.randperm(n, generator=gen)
    per_rank = n // world
    shard = perm[rank * per_rank : (rank + 1) * per_rank].tolist()
    return [shard[i : i + bs] for i in range(0, len(shard), bs)]


def to_device(batch: dict[str, torch.Tensor], device: str) -> dict[str, torch.Tensor]:
    return {k: v.to(device) if torch.is_tensor(v) else v for k, v in batch.items()}


# ---------------------------------------------------------------------------------------------
# metrics
# ---------------------------------------------------------------------------------------------
def _auroc(y: np.ndarray, p: np.ndarray) -> float:
    from sklearn.metrics import roc_auc_score

    if len(y) == 0 or y.min() == y.max():  # no labels, or one class only
        return float("nan")
    return float(roc_auc_score(y, p))


@torch.no_grad()
def evaluate(model: WorldModel, ds: Dataset, cfg: RunConfig) -> dict[str, float]:
    """Validation losses (no teacher forcing) and held-out AUROC / Brier of the risk heads."""
    model.eval()
    loader = DataLoader(
        ds,
        batch_size=cfg.train.batch_size,
        shuffle=False,
        num_workers=cfg.train.num_workers,
        generator=torch.Generator(),
    )
    sums: dict[str, float] = {}
    n = 0
    ys: dict[str, list[np.ndarray]] = {h: [] for h in ("coll", "stuck", "fail")}
    ps: dict[str, list[np.ndarray]] = {h: [] for h in ("coll", "stuck", "fail")}
    for raw in loader:
        batch = to_device(raw, cfg.train.device)
        out = model(batch, 0.0)
        loss, terms = total_loss(out, batch, cfg.train.losses)
        b = int(batch["state"].shape[0])
        n += b
        for k, v in {"loss": loss, **terms}.items():
            sums[k] = sums.get(k, 0.0) + float(v) * b
        probs = model.heads.probabilities(out["logits"]).mean(dim=0).cpu().numpy()  # [B, 4]
        mask = batch.get("label_mask")
        for i, h in enumerate(("coll", "stuck", "fail"), start=1):
            known = np.ones(b, bool) if mask is None else mask[:, i].cpu().numpy() > 0
            ys[h].append(batch[f"y_{h}"].cpu().numpy()[known])
            ps[h].append(probs[known, i])
    model.train()
    res = {k: v / max(n, 1) for k, v in sums.items()}
    for h in ys:
        y, p = np.concatenate(ys[h]), np.concatenate(ps[h])
        res[f"auroc_{h}"] = _auroc(y, p)
    y, p = np.concatenate(ys["coll"]), np.concatenate(ps["coll"])
    res["brier_coll"] = float(np.mean((p - y) ** 2)) if len(y) else float("nan")
    res["n"] = float(n)
    return res


class MetricsCSV:
    """Append-only CSV with a fixed header (resumed runs keep appending); TensorBoard too when
    the `tensorboard` package is installed."""

    def __init__(self, path: Path, enabled: bool) -> None:
        self.path = path
        self.enabled = enabled
        self.tb: Any = None
        if enabled and not path.exists():
            with path.open("w", newline="") as f:
                csv.DictWriter(f, METRIC_FIELDS).writeheader()
        if enabled:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self.tb = SummaryWriter(str(path.parent / "tensorboard"))
            except ImportError:
                self.tb = None

    def write(self, row: dict[str, Any]) -> None:
        if not self.enabled:
            return
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, METRIC_FIELDS, extrasaction="ignore").writerow(row)
        if self.tb is not None:
            for k, v in row.items():
                if k not in ("step", "epoch", "split") and isinstance(v, float | int):
                    self.tb.add_scalar(f"{row['split']}/{k}", v, row["step"])


# ---------------------------------------------------------------------------------------------
# the loop
# ---------------------------------------------------------------------------------------------
def _dist_info() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if torch.cuda.is_available() else "gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def _checkpoint(
    path: Path,
    model: WorldModel,
    opt: torch.optim.Optimizer,
    sched: torch.optim.lr_scheduler.LambdaLR,
    step: int,
    best: dict[str, Any] | None = None,
) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(
        {
            "model": model.state_dict(),
            "opt": opt.state_dict(),
            "sched": sched.state_dict(),
            "step": step,
            "rng": torch.get_rng_state(),
            "best": best or {},
        },
        tmp,
    )
    tmp.replace(path)  # atomic: an interruption mid-write never leaves a torn checkpoint


def train(
    cfg: RunConfig,
    train_ds: Dataset,
    val_ds: Dataset | None,
    out_dir: str | Path,
    resume: bool = True,
) -> dict[str, Any]:
    """Train a `WorldModel` on TrainBatch items; returns a summary (also in `summary.json`)."""
    return fit(cfg, train_ds, val_ds, out_dir, resume)[1]


def _candidate_batch(cand_ds: Dataset, step: int, cfg: TrainConfig) -> dict[str, torch.Tensor]:
    """This step's recorded candidate sets; a function of (seed, step), so resume is exact."""
    gen = torch.Generator().manual_seed(cfg.seed * 7919 + step)
    idx = torch.randint(len(cand_ds), (cfg.rank_sets_per_step,), generator=gen)  # type: ignore[arg-type]
    return to_device(default_collate([cand_ds[int(i)] for i in idx]), cfg.device)


def initial_model(cfg: RunConfig, train_ds: Dataset) -> WorldModel:
    """The model `fit` starts from (seeded by train.seed), with the data's e_rob recorded.
    `cfg` has its dimensions from the data (`infer_dims`)."""
    tc = cfg.train
    torch.manual_seed(tc.seed)
    model = WorldModel(cfg.model, trained_embodiments=tc.embodiments).to(tc.device)
    named = getattr(train_ds, "embeddings", None)  # pooled data: e_rob of every robot in it
    if isinstance(named, dict):
        model.trained_embeddings = {k: np.asarray(v, np.float32) for k, v in named.items()}
    elif len(tc.embodiments) == 1:  # one robot in the data: its e_rob is the batches' "emb"
        emb0 = train_ds[0]["emb"]
        model.trained_embeddings = {
            tc.embodiments[0]: emb0.detach().cpu().numpy().astype(np.float32)
        }
    return model


def fit(
    cfg: RunConfig,
    train_ds: Dataset,
    val_ds: Dataset | None,
    out_dir: str | Path,
    resume: bool = True,
    cand_ds: Dataset | None = None,
    val_cand_ds: Dataset | None = None,
) -> tuple[WorldModel, dict[str, Any]]:
    """`train`, also returning this process's model (every DDP rank holds a replica).

    With `cand_ds` (recorded candidate sets, `train.candidates.CandidateSetDataset`) and a
    candidate loss weight > 0 (`losses.cand_*`, `losses.rank`), every step adds the
    per-candidate outcome terms and L_rank over those sets (L_rank then replaces its
    across-windows form). `val_cand_ds` adds within-set AUROC to every validation.

    Writes to `out_dir`: config.yaml, metrics.csv, ckpt_last.pt (resume point), model.pt
    (final `WorldModel.save`), summary.json; with `keep_best`, model_best.pt (the epoch with
    the lowest validation `select_on`, recorded in the summary as "best").
    """
    from jepa_shield.progress import RunProgress

    cfg = infer_dims(cfg, train_ds)
    tc = cfg.train
    rank, world = _dist_info()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if rank == 0:
        (out / "config.yaml").write_text(
            yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)
        )

    model = initial_model(cfg, train_ds)
    if cfg.model.encoder.cache_dir:
        model.feature_fn = FeatureCache(cfg.model.encoder.cache_dir, model.encoder)
    if tc.no_failure_data:
        train_ds = without_failures(train_ds)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=tc.lr, weight_decay=tc.weight_decay)
    n = len(train_ds)  # type: ignore[arg-type]
    spe = math.ceil((n // world) / tc.batch_size)
    if spe == 0:
        raise ValueError(f"training set too small: {n} windows for {world} rank(s)")
    total = tc.epochs * spe if tc.max_steps is None else min(tc.max_steps, tc.epochs * spe)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: lr_factor(s, total, tc.warmup_steps, tc.min_lr_ratio)
    )
    start = 0
    best: dict[str, Any] = {}
    ckpt = out / "ckpt_last.pt"
    if resume and ckpt.exists():
        state = torch.load(ckpt, map_location=tc.device, weights_only=False)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        start = int(state["step"])
        best = dict(state.get("best", {}))
        torch.set_rng_state(state["rng"])
        log.info("resumed from %s at step %d of %d", ckpt, start, total)
    if start == 0:
        torch.manual_seed(tc.seed + 7919 * rank)  # per-rank teacher-forcing / dropout draws
    net: torch.nn.Module = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=True)
    metrics = MetricsCSV(out / "metrics.csv", enabled=rank == 0)
    use_sets = cand_ds is not None and uses_candidates(tc.losses) and len(cand_ds) > 0  # type: ignore[arg-type]
    window_losses = tc.losses.model_copy(update={"rank": 0.0}) if use_sets else tc.losses

    model.train()
    step = start
    last_val: dict[str, float] = {}
    interrupted = False
    with RunProgress("train", total, "steps", completed=start, enabled=rank == 0) as bar:
        while step < total:
            epoch, within = divmod(step, spe)
            batches = epoch_batches(n, tc.batch_size, tc.seed, epoch, rank, world)[within:]
            loader = DataLoader(
                train_ds,
                batch_sampler=batches,
                num_workers=tc.num_workers,
                collate_fn=default_collate,
                generator=torch.Generator(),  # keeps the global RNG (resume) untouched
            )
            for raw in loader:
                batch = to_device(raw, tc.device)
                tf = teacher_forcing(step, total, tc)
                loss, terms = total_loss(net(batch, tf), batch, window_losses)
                if use_sets:
                    assert cand_ds is not None
                    cb = _candidate_batch(cand_ds, step, tc)
                    better = candidate_outranks(cb, tc.losses.rank_cost)
                    c_loss, c_terms = candidate_loss(
                        model.forward_candidates(cb), cb, better, tc.losses
                    )
                    loss, terms = loss + c_loss, {**terms, **c_terms}
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, tc.grad_clip)
                opt.step()
                sched.step()
                step += 1
                bar.advance(1, f"loss {float(loss.detach()):.4f}")
                if step % tc.log_every == 0 or step == total:
                    metrics.write(
                        {
                            "step": step,
                            "epoch": epoch,
                            "split": "train",
                            "lr": sched.get_last_lr()[0],
                            "teacher_forcing": tf,
                            "loss": float(loss.detach()),
                            **{k: float(v.detach()) for k, v in terms.items()},
                        }
                    )
                if rank == 0 and (step % tc.ckpt_every == 0 or step == total):
                    _checkpoint(ckpt, model, opt, sched, step, best)
                interrupted = (
                    tc.stop_after_steps is not None and step - start >= tc.stop_after_steps
                )
                if step >= total or interrupted:
                    break
            if interrupted:  # simulated interruption: leave the checkpoint, no final model
                if rank == 0:
                    _checkpoint(ckpt, model, opt, sched, step, best)
                log.info("stopped after %d steps (stop_after_steps)", step - start)
                return model, {"step": step, "total": total, "interrupted": True}
            if val_ds is not None and (step % spe == 0 or step == total):
                if rank == 0:
                    last_val = evaluate(model, val_ds, cfg)
                    if val_cand_ds is not None and len(val_cand_ds) > 0:  # type: ignore[arg-type]
                        last_val |= candidate_metrics(model, val_cand_ds, tc.batch_size)
                    metrics.write({"step": step, "epoch": epoch, "split": "val", **last_val})
                    log.info(
                        "epoch %d val: %s", epoch, {k: round(v, 4) for k, v in last_val.items()}
                    )
                    if tc.keep_best or tc.patience is not None:
                        best = _select(best, last_val, epoch, step, tc, model, out)
                        _checkpoint(ckpt, model, opt, sched, step, best)
                if tc.patience is not None and _early_stop(best, epoch, tc.patience, world):
                    log.info("early stop after epoch %d (best epoch %d)", epoch, best["epoch"])
                    break
    summary = {
        "step": step,
        "total": total,
        "interrupted": False,
        "world_size": world,
        "n_train": n,
        "params_trainable": sum(p.numel() for p in params),
        "val": last_val,
    }
    if best:
        summary["best"] = best
    if rank == 0:
        model.save(out / "model.pt")
        (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    return model, summary


def _select(
    best: dict[str, Any],
    val: dict[str, float],
    epoch: int,
    step: int,
    tc: TrainConfig,
    model: WorldModel,
    out: Path,
) -> dict[str, Any]:
    """The best epoch so far by validation `select_on` (lowest, or highest for an AUROC);
    saves model_best.pt when it improves. `value` is stored negated for an AUROC.

    "risk" is the sum of the collision, stuck and failure losses: the heads can start to
    overfit while L_pred, which dominates the total, still improves."""
    if tc.select_on == "risk":
        value = float(sum(val[h] for h in ("coll", "stuck", "fail")))
    elif tc.select_on in val:
        value = float(val[tc.select_on]) * (-1 if tc.select_on in HIGHER_IS_BETTER else 1)
    else:
        raise ConfigError(
            f"train.select_on={tc.select_on!r}: expected risk or one of {sorted(val)}"
        )
    if not math.isfinite(value) or (best and not value < best["value"]):
        return best  # nan (e.g. no mixed validation set) never counts as an improvement
    if tc.keep_best:
        model.save(out / "model_best.pt")
    return {"epoch": epoch, "step": step, "value": value, "metric": tc.select_on, "val": val}


def _early_stop(best: dict[str, Any], epoch: int, patience: int, world: int) -> bool:
    """`patience` epochs since the best one (decided on rank 0, broadcast to every rank)."""
    stop = torch.tensor(int(bool(best) and epoch - int(best["epoch"]) >= patience))
    if world > 1:
        dist.broadcast(stop, src=0)
    return bool(stop)


# Ablation name -> the (section, field path, value) settings it changes.
ABLATIONS: dict[str, tuple[tuple[str, str, Any], ...]] = {
    "no_action_cond": (("model", "action_conditioning", False),),
    "no_emb_cond": (("model", "embodiment_conditioning", False),),
    "single_frame": (("model", "single_frame", True),),
    "no_cal_loss": (("losses", "calibration", "none"),),
    "no_failure_data": (("train", "no_failure_data", True),),
    # the world-model extensions, each one switched back to the paper's form
    "no_cand_heads": tuple(("losses", f"cand_{h}", 0.0) for h in ("coll", "stuck", "prog")),
    "no_rank": (("losses", "rank", 0.0),),
    "no_window_heads": tuple(("losses", h, 0.0) for h in ("prog", "coll", "stuck", "fail")),
    "no_residual": (("model", "predictor.residual", False),),
    "no_action_validity": (("model", "predictor.action_validity", False),),
    "mean_pool": (("model", "heads.pool", "mean"),),
    "pooled_tokens": (("model", "encoder.pool_grid", 2),),
    "all_patch_tokens": (("model", "encoder.pool_grid", 8),),
    "with_depth": (("model", "encoder.depth", True),),  # an input added, not removed
}


def run_config_with(
    config: str | Path,
    encoder: str | None = None,
    ablations: Sequence[str] = (),
    epochs: int | None = None,
    device: str | None = None,
) -> RunConfig:
    """A run configuration with the command line's overrides and ablation switches applied."""
    data = read_yaml(config)
    model = data.setdefault("model", {})
    train_s = data.setdefault("train", {})
    if encoder is not None:
        model.setdefault("encoder", {})["path"] = encoder
    for name in ablations:
        if name not in ABLATIONS:
            raise ConfigError(f"unknown ablation {name!r}; expected one of {sorted(ABLATIONS)}")
        for section, path, value in ABLATIONS[name]:
            target = train_s.setdefault("losses", {}) if section == "losses" else data[section]
            *parents, field = path.split(".")
            for key in parents:
                target = target.setdefault(key, {})
            target[field] = value
    if epochs is not None:
        train_s["epochs"] = epochs
    if device is not None:
        model["device"] = device
        train_s["device"] = device
    return load(RunConfig, data, str(config))


def with_data_embodiments(cfg: RunConfig, data_dir: DataDirs) -> RunConfig:
    """`train.embodiments` set to the robots the data was recorded with (the model's scorer
    refuses others), replacing the configuration's list where it names other robots."""
    robots = data_embodiments(data_dir, cfg.train.window.get("mapping"))
    if tuple(cfg.train.embodiments) == robots:
        return cfg
    log.info(
        "train.embodiments %s -> %s (the datasets' robot types)", cfg.train.embodiments, robots
    )
    return cfg.model_copy(update={"train": cfg.train.model_copy(update={"embodiments": robots})})


def train_from_dir(
    cfg: RunConfig, data_dir: DataDirs, out_dir: str | Path, resume: bool = True
) -> dict[str, Any]:
    """`jepa-shield train`: WindowDatasets of DIR's train/val episodes -> a trained run.

    Several directories train one model on their pooled windows (one embodiment each, or more
    datasets of one), every window conditioned on its own robot's e_rob.
    """
    cfg = with_data_embodiments(cfg, data_dir)
    train_ds, val_ds = build_datasets(data_dir, cfg)
    log.info("windows: %d train, %d val", len(train_ds), len(val_ds))  # type: ignore[arg-type]
    untrained = untrained_heads(train_ds)
    if untrained:
        log.warning(
            "no training window has a label for the %s head(s): they stay untrained "
            "(their loss terms are masked out); only their other terms train",
            ", ".join(untrained),
        )
    cand_ds = val_cand_ds = None
    if uses_candidates(cfg.train.losses):
        cand_ds, val_cand_ds = (candidate_sets(data_dir, cfg, s) for s in ("train", "val"))
        log.info(
            "candidate losses over %d recorded sets (%d for validation)",
            len(cand_ds),  # type: ignore[arg-type]
            len(val_cand_ds),  # type: ignore[arg-type]
        )
    summary = fit(cfg, train_ds, val_ds, out_dir, resume, cand_ds, val_cand_ds)[1]
    summary["untrained_heads"] = list(untrained)
    path = Path(out_dir) / "summary.json"
    if path.exists():
        path.write_text(
            json.dumps(
                {**json.loads(path.read_text()), "untrained_heads": list(untrained)}, indent=2
            )
        )
    if _dist_info()[0] == 0:
        record_episodes(out_dir, data_dir, cfg.train.split_seed)
    return summary


def candidate_sets(data_dir: DataDirs, cfg: RunConfig, split: str) -> Dataset:
    """The recorded candidate sets of one split of the datasets (pooled over several)."""
    from torch.utils.data import ConcatDataset

    from jepa_shield.train.candidates import CandidateSetDataset

    wc = window_config(cfg)
    parts = [CandidateSetDataset(d, split, wc) for d in data_dirs(data_dir)]
    return parts[0] if len(parts) == 1 else ConcatDataset(parts)


def record_episodes(out_dir: str | Path, data_dir: DataDirs, split_seed: int) -> None:
    """The run's provenance: the episodes it was trained (train split) and selected (val) on,
    and the J weights the controller scores it with."""
    from dataclasses import asdict

    from jepa_shield.data.provenance import dataset_episodes, record
    from jepa_shield.score import ScoreWeights

    for role, split in (("trained", "train"), ("selected", "val")):
        eps = {str(d): dataset_episodes(d, split, split_seed) for d in data_dirs(data_dir)}
        record(out_dir, role, eps, j_weights=asdict(ScoreWeights()))


def untrained_heads(ds: Dataset) -> tuple[str, ...]:
    """The heads (HEADS order) that no episode of the dataset has a label for."""
    from jepa_shield.data.windows import label_mask
    from jepa_shield.world_model.config import HEADS

    parts = getattr(ds, "parts", [ds])
    masks = [label_mask(ep) for part in parts for ep in getattr(part, "_eps", {}).values()]
    if not masks:
        return ()
    seen = torch.stack(masks).amax(dim=0)  # [4]
    return tuple(h for h, v in zip(HEADS, seen.tolist(), strict=True) if v == 0)


def pretrain_from_dir(cfg: RunConfig, data_dir: str | Path, out_dir: str | Path) -> Path:
    """`jepa-shield pretrain-encoder`: JEPA pretraining on the frames of DIR's train episodes."""
    from jepa_shield.data.windows import WindowConfig, WindowDataset
    from jepa_shield.train.pretrain import pretrain_encoder

    enc = cfg.model.encoder
    wc = WindowConfig(
        context_frames=min(enc.vit_max_frames, max(2, cfg.model.context_frames)),
        horizon_steps=1,
        horizons=(1,),
        split_seed=cfg.train.split_seed,
        stride=int(cfg.train.window.get("stride", 1)),
        depth=enc.depth,
    )
    ds = WindowDataset(data_dir, "train", wc)
    log.info("pretraining on %d clips", len(ds))
    return pretrain_encoder(ds, enc, cfg.pretrain, out_dir)


def evaluate_run(
    run_dir: str | Path, data_dir: str | Path, split: str = "test"
) -> dict[str, float]:
    """Losses, AUROC and Brier of a finished run on one split of a dataset (default: test).

    Adds the positive rate of each label: a constant predictor has AUROC 0.5 and the Brier
    score rate * (1 - rate) at best.
    """
    from jepa_shield.data.windows import WindowDataset

    run = Path(run_dir)
    cfg = RunConfig.model_validate(yaml.safe_load((run / "config.yaml").read_text()))
    ds = WindowDataset(data_dir, split, window_config(cfg))  # type: ignore[arg-type]
    model = WorldModel.load(run / "model.pt", device=cfg.train.device)
    res = evaluate(model, ds, cfg)
    for h in ("coll", "stuck", "fail"):
        res[f"rate_{h}"] = float(np.mean([float(ds[i][f"y_{h}"]) for i in range(len(ds))]))
    return res
