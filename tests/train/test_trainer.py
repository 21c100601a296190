"""The trainer: losses go down, resume equals an uninterrupted run, schedules, ablations,
metrics CSV, the WindowDataset path, and the run directory `load_run` reads."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch
from _train_helpers import tiny_run

from jepa_shield.train.synthetic import SyntheticWindows
from jepa_shield.train.trainer import (
    evaluate,
    load_run_config,
    lr_factor,
    run_config_with,
    teacher_forcing,
    train,
    without_failures,
)
from jepa_shield.world_model import ConfigError, WorldModel, load_run


def _data(cfg, n: int = 96, seed: int = 0) -> SyntheticWindows:  # type: ignore[no-untyped-def]
    return SyntheticWindows(n, cfg.model, seed=seed, image_size=16)


def test_short_training_lowers_every_loss_and_beats_a_constant_predictor(tmp_path: Path) -> None:
    cfg = tiny_run(epochs=6, batch_size=16)
    tr, va = _data(cfg, 160), _data(cfg, 96, seed=1)
    torch.manual_seed(cfg.train.seed)
    before = evaluate(WorldModel(cfg.model), va, cfg)
    summary = train(cfg, tr, va, tmp_path, resume=False)
    after = summary["val"]
    for term in ("loss", "pred", "prog", "coll", "cal"):
        assert after[term] < before[term], (term, before[term], after[term])
    print(f"held-out collision AUROC {after['auroc_coll']:.3f} (constant predictor 0.5)")
    assert after["auroc_coll"] > 0.5
    rows = list(csv.DictReader((tmp_path / "metrics.csv").open()))
    assert {r["split"] for r in rows} == {"train", "val"}
    model = load_run(tmp_path)
    assert model.trained_embodiments == ("sawyer",)


def test_resume_after_interruption_matches_an_uninterrupted_run(tmp_path: Path) -> None:
    cfg = tiny_run(epochs=2, batch_size=16, ckpt_every=4)
    tr = _data(cfg, 80)
    full = train(cfg, tr, None, tmp_path / "full", resume=False)
    cut = cfg.model_copy(update={"train": cfg.train.model_copy(update={"stop_after_steps": 3})})
    first = train(cut, tr, None, tmp_path / "cut", resume=True)
    assert first["interrupted"] and not (tmp_path / "cut" / "model.pt").exists()
    rest = train(cfg, tr, None, tmp_path / "cut", resume=True)
    assert rest["step"] == full["step"] == 10
    a = torch.load(tmp_path / "full" / "model.pt", weights_only=False)["state"]
    b = torch.load(tmp_path / "cut" / "model.pt", weights_only=False)["state"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-6)
    steps = [int(r["step"]) for r in csv.DictReader((tmp_path / "cut" / "metrics.csv").open())]
    assert steps == sorted(steps) and steps[-1] == 10


def test_schedules() -> None:
    assert lr_factor(0, 100, 10, 0.1) == pytest.approx(0.1)
    assert lr_factor(9, 100, 10, 0.1) == pytest.approx(1.0)
    assert lr_factor(10, 100, 10, 0.1) == pytest.approx(1.0)
    assert lr_factor(100, 100, 10, 0.1) == pytest.approx(0.1)
    assert lr_factor(55, 100, 10, 0.0) == pytest.approx(0.5)
    tc = tiny_run(tf_start=1.0, tf_end=0.0, tf_anneal=0.5).train
    assert teacher_forcing(0, 100, tc) == 1.0
    assert teacher_forcing(25, 100, tc) == pytest.approx(0.5)
    assert teacher_forcing(80, 100, tc) == 0.0


def test_ablation_switches_and_config_errors(tmp_path: Path) -> None:
    cfg = run_config_with("cpu-small", encoder="enc.pt",
                          ablations=["no_action_cond", "no_emb_cond", "single_frame",
                                     "no_cal_loss", "no_failure_data"])
    assert cfg.model.encoder.path == "enc.pt"
    assert not cfg.model.action_conditioning and not cfg.model.embodiment_conditioning
    assert cfg.model.single_frame and cfg.model.context_blocks == 1
    assert cfg.train.losses.calibration == "none" and cfg.train.no_failure_data
    with pytest.raises(ConfigError, match="unknown ablation"):
        run_config_with("cpu-small", ablations=["no_brain"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("model:\n  predictor:\n    dim: -3\ntrain:\n  lr: 1e-3\n")
    with pytest.raises(ConfigError, match=r"model\.predictor\.dim"):
        load_run_config(bad)
    bad.write_text("model:\n  stride: 7\n")
    with pytest.raises(ConfigError, match="stride"):
        load_run_config(bad)
    for preset in ("cpu-small", "cpu-state", "gpu-paper"):
        assert load_run_config(preset).model.horizon_steps(0.05) == (10, 20, 40)


def test_no_failure_data_drops_failed_windows() -> None:
    ds = _data(tiny_run(), 64)
    kept = without_failures(ds)
    assert 0 < len(kept) < len(ds)
    assert all(float(kept[i]["y_fail"]) == 0.0 for i in range(len(kept)))


def test_train_from_a_collected_dataset_directory(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """The thin path: WindowDataset of a LeRobot-layout directory -> a run."""
    from jepa_shield.data import CandidateSets, DatasetInfo, DatasetWriter, Episode, windows
    from jepa_shield.train.trainer import train_from_dir
    from jepa_shield.types import ACTION_DIM

    monkeypatch.setattr(windows, "_default_embedding", lambda robot: np.full(4, 0.2, np.float32))
    w = DatasetWriter(tmp_path / "data",
                      DatasetInfo(fps=20.0, robot_type="sawyer", tasks=("reach-wall-v3",)))
    rng = np.random.default_rng(0)
    eps = []
    for i in range(8):
        t = 50
        eps.append(Episode(
            episode_index=i, task="reach-wall-v3", seed=i,
            state=rng.normal(size=(t, 6)).astype(np.float32),
            action=rng.normal(size=(t, ACTION_DIM)).astype(np.float32),
            collision=rng.random(t) < 0.2, progress=np.sort(rng.random(t)).astype(np.float32),
            stuck=rng.random(t) < 0.1, success=np.r_[np.zeros(t - 1, bool), i % 2 == 0],
            images={"corner": rng.integers(0, 256, size=(t, 16, 16, 3), dtype=np.uint8)},
            goal=rng.normal(size=(t, 2)).astype(np.float32),
            candidates=CandidateSets(
                frame_index=np.array([5, 20], np.int64),
                actions=rng.normal(size=(2, 4, 40, ACTION_DIM)).astype(np.float32),
                collision=rng.random((2, 4)) < 0.4, progress=rng.random((2, 4)).astype(np.float32),
                success=np.zeros((2, 4), bool), stuck=rng.random((2, 4)) < 0.3,
                steps=np.full((2, 4), 40, np.int64)),
        ))  # fmt: skip
    w.commit(eps)
    cfg = tiny_run(epochs=1, batch_size=16, window={"stride": 5}, losses={"rank": 0.5})
    summary = train_from_dir(cfg, tmp_path / "data", tmp_path / "run")
    assert summary["step"] >= 1 and (tmp_path / "run" / "model.pt").exists()
    rows = [r for r in csv.DictReader((tmp_path / "run" / "metrics.csv").open())
            if r["split"] == "train"]
    assert all(float(r["rank"]) >= 0 for r in rows)  # L_rank over the recorded candidate sets
    from jepa_shield.data.windows import WindowConfig
    from jepa_shield.train.candidates import CandidateSetDataset

    sets = CandidateSetDataset(tmp_path / "data", "train", WindowConfig(context_frames=2))
    assert len(sets) == 2 * len(sets.windows.episodes)
    item = sets[0]
    assert (item["cand_actions"].shape == (4, 40, ACTION_DIM)
            and item["frames"].shape == (2, 3, 16, 16))


def test_keep_best_saves_the_lowest_validation_epoch_and_patience_stops(tmp_path: Path) -> None:
    """model_best.pt is the epoch with the lowest validation loss (its weights score that
    loss again); patience stops once that many epochs bring no improvement."""
    cfg = tiny_run(epochs=10, batch_size=16, lr=3e-2, keep_best=True, patience=2,
                   ckpt_every=100, log_every=100)
    tr, va = _data(cfg, 32), _data(cfg, 16, seed=1)
    summary = train(cfg, tr, va, tmp_path, resume=False)
    best = summary["best"]
    vals = [float(r["loss"]) for r in csv.DictReader((tmp_path / "metrics.csv").open())
            if r["split"] == "val"]
    assert best["value"] == pytest.approx(min(vals)) and best["metric"] == "loss"
    assert vals.index(min(vals)) == best["epoch"]
    assert len(vals) - 1 - best["epoch"] <= 2  # stopped within `patience` epochs of the best
    stopped_early = summary["step"] < summary["total"]
    assert stopped_early == (len(vals) - 1 - best["epoch"] == 2)
    again = evaluate(WorldModel.load(tmp_path / "model_best.pt"), va, cfg)
    assert again["loss"] == pytest.approx(best["value"], rel=1e-5)


def test_initial_model_is_the_model_fit_starts_from(tmp_path: Path) -> None:
    """The step-0 evaluation of a short run scores exactly the weights training begins with."""
    from jepa_shield.train.trainer import initial_model

    cfg = tiny_run(epochs=1, batch_size=16, lr=1e-12, weight_decay=0.0, warmup_steps=1)
    tr = _data(cfg, 16)
    a = initial_model(cfg, tr).state_dict()
    train(cfg, tr, None, tmp_path, resume=False)  # one step at lr 1e-12 moves nothing visible
    b = torch.load(tmp_path / "model.pt", weights_only=False)["state"]
    for k in b:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-9)


def test_select_on_risk_keeps_the_epoch_with_the_lowest_risk_losses(tmp_path: Path) -> None:
    cfg = tiny_run(epochs=3, batch_size=16, keep_best=True, select_on="risk", log_every=100)
    tr, va = _data(cfg, 32), _data(cfg, 16, seed=1)
    best = train(cfg, tr, va, tmp_path, resume=False)["best"]
    risk = [sum(float(r[h]) for h in ("coll", "stuck", "fail"))
            for r in csv.DictReader((tmp_path / "metrics.csv").open()) if r["split"] == "val"]
    assert len(risk) == 3 and best["epoch"] == int(np.argmin(risk))
    assert best["value"] == pytest.approx(min(risk), rel=1e-6)
