"""Training on pooled datasets of two embodiments: one model, each robot's e_rob recorded, the
scorer accepting exactly those robots (others only with allow_unseen_embodiments)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _train_helpers import tiny_run

from jepa_shield.data import DatasetInfo, DatasetWriter, Episode
from jepa_shield.embodiment import load_embodiment
from jepa_shield.embodiment.embedding import embed
from jepa_shield.types import ACTION_DIM, ActionChunks, InputError, Observation


def write(root: Path, robot: str, n: int, seed: int) -> Path:
    rng = np.random.default_rng(seed)
    w = DatasetWriter(root, DatasetInfo(fps=20.0, robot_type=robot, tasks=("lift",)))
    eps = []
    for i in range(n):
        t = 30
        eps.append(Episode(
            episode_index=i, task="lift", seed=i,
            state=rng.normal(size=(t, 6)).astype(np.float32),
            action=rng.normal(size=(t, ACTION_DIM)).astype(np.float32),
            collision=rng.random(t) < 0.2, progress=np.sort(rng.random(t)).astype(np.float32),
            stuck=rng.random(t) < 0.1, success=np.r_[np.zeros(t - 1, bool), i % 2 == 0],
            images={"corner": rng.integers(0, 256, size=(t, 8, 8, 3), dtype=np.uint8)},
            goal=rng.normal(size=(t, 2)).astype(np.float32),
        ))  # fmt: skip
    w.commit(eps)
    return root


def test_pooled_training_records_both_robots(tmp_path: Path) -> None:
    from jepa_shield.train.trainer import build_datasets, data_embodiments, train_from_dir
    from jepa_shield.world_model import load_run

    dirs = [write(tmp_path / "a", "sawyer", 6, 0), write(tmp_path / "b", "panda", 6, 1)]
    assert data_embodiments(dirs) == ("sawyer", "panda")
    cfg = tiny_run(epochs=1, batch_size=16, window={"stride": 5})
    tr, va = build_datasets(dirs, cfg)
    for ds in (tr, va):
        assert {int(ds[i]["dataset"]) for i in range(len(ds))} == {0, 1}  # type: ignore[arg-type]
    summary = train_from_dir(cfg, dirs, tmp_path / "run")
    assert summary["n_train"] == len(tr)  # type: ignore[arg-type]
    model = load_run(tmp_path / "run")
    assert model.trained_embodiments == ("panda", "sawyer")
    for robot in ("sawyer", "panda"):
        assert np.array_equal(model.trained_embeddings[robot], embed(load_embodiment(robot)))

    obs = Observation(state=np.zeros(6), goal=np.zeros(2), stamp=0.0)
    for robot in ("sawyer", "panda"):
        emb = load_embodiment(robot)
        cand = ActionChunks(np.zeros((3, 10, ACTION_DIM)), emb.dt, emb.mask)
        assert model.score(obs, cand, emb).p_coll.shape == (3,)
    third = load_embodiment("mobile_manipulator")
    cand = ActionChunks(np.zeros((3, 10, ACTION_DIM)), third.dt, third.mask)
    with pytest.raises(InputError, match="trained on"):
        model.score(obs, cand, third)
    model.allow_unseen_embodiments = True  # onboarding: e_rob from the spec alone
    assert np.all(np.isfinite(model.score(obs, cand, third).p_coll))


def test_a_single_dataset_trains_as_its_own_robot(tmp_path: Path) -> None:
    from jepa_shield.train.trainer import train_from_dir
    from jepa_shield.world_model import load_run

    d = write(tmp_path / "p", "panda", 6, 2)
    cfg = tiny_run(epochs=1, batch_size=16, window={"stride": 5})  # config says sawyer
    train_from_dir(cfg, d, tmp_path / "run")
    model = load_run(tmp_path / "run")
    assert model.trained_embodiments == ("panda",)
    assert np.array_equal(model.trained_embeddings["panda"], embed(load_embodiment("panda")))
