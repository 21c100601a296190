"""Episode splits and the TrainBatch windows served to the world model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from _synth import TASKS, make_episode
from hypothesis import given, settings
from hypothesis import strategies as st

from jepa_shield.data import DatasetError, DatasetInfo, DatasetWriter
from jepa_shield.data.windows import SPLITS, WindowConfig, WindowDataset, split_episodes

EMB = np.arange(5, dtype=np.float32)


@given(n=st.integers(0, 300), seed=st.integers(0, 2**31))
@settings(max_examples=60, deadline=None)
def test_splits_are_disjoint_and_cover(n: int, seed: int) -> None:
    s = split_episodes(n, seed)
    assert set(s) == set(SPLITS)
    union = [i for name in SPLITS for i in s[name]]
    assert sorted(union) == list(range(n))  # disjoint (no repeats) and covering
    if n >= 4:
        assert all(s[name] for name in SPLITS)
    if n >= 100:
        assert abs(len(s["train"]) / n - 0.70) < 0.02
        assert abs(len(s["test"]) / n - 0.15) < 0.02
        assert abs((len(s["val"]) + len(s["calib"])) / n - 0.15) < 0.02
    assert s == split_episodes(n, seed)


def test_splits_depend_on_seed() -> None:
    assert split_episodes(50, 0) != split_episodes(50, 1)


@pytest.fixture
def root(tmp_path: Path) -> Path:
    w = DatasetWriter(tmp_path, DatasetInfo(fps=20.0, robot_type="sawyer", tasks=TASKS))
    w.commit([make_episode(i, length=12 + i) for i in range(10)])
    return tmp_path


CFG = WindowConfig(context_frames=3, horizon_steps=5, horizons=(2, 5))


def test_items_match_the_episode(root: Path) -> None:
    ds = WindowDataset(root, "train", CFG, emb=EMB)
    assert len(ds) > 0
    for i in (0, len(ds) // 2, len(ds) - 1):
        item = ds[i]
        e, t = int(item["episode"]), int(item["t"])
        ep = make_episode(e, length=12 + e)
        n = ep.length
        img = ep.images["corner"]
        assert item["frames"].shape == (3, 3, 8, 8) and item["frames"].dtype == torch.float32
        want_ctx = img[[max(t - 2, 0), max(t - 1, 0), t]].transpose(0, 3, 1, 2) / 255.0
        assert np.allclose(item["frames"].numpy(), want_ctx)
        valid = min(5, n - t)
        assert np.array_equal(item["actions"][:valid].numpy(), ep.action[t : t + valid])
        assert not item["actions"][valid:].any()
        assert item["action_mask"].tolist() == [j < valid for j in range(5)]
        fut = [min(t + h, n - 1) for h in (2, 5)]
        assert np.allclose(item["future_frames"].numpy(), img[fut].transpose(0, 3, 1, 2) / 255.0)
        assert np.array_equal(item["future_state"].numpy(), ep.state[fut])
        assert item["future_mask"].tolist() == [t + h <= n - 1 for h in (2, 5)]
        assert item["y_coll"].item() == float(ep.collision[t : t + valid].any())
        assert item["y_stuck"].item() == float(ep.stuck[t : t + valid].any())
        assert item["y_prog"].item() == pytest.approx(float(ep.progress[t + valid - 1]))
        assert item["y_fail"].item() == float(not ep.success.any())
        assert np.array_equal(item["emb"].numpy(), EMB)
        assert np.array_equal(item["goal"].numpy(), ep.goal[t])


def test_splits_do_not_share_episodes(root: Path) -> None:
    eps = {s: {int(x) for x in WindowDataset(root, s, CFG, emb=EMB).index[:, 0]} for s in SPLITS}  # type: ignore[arg-type]
    for a in SPLITS:
        for b in SPLITS:
            if a != b:
                assert not eps[a] & eps[b]
    assert set().union(*eps.values()) == set(range(10))


def test_drop_policy_keeps_only_complete_windows(root: Path) -> None:
    ds = WindowDataset(
        root,
        "train",
        WindowConfig(context_frames=1, horizon_steps=5, horizons=(5,), end_policy="drop"),
        emb=EMB,
    )
    for i in range(len(ds)):
        item = ds[i]
        assert item["action_mask"].all() and item["future_mask"].all()
    pad = WindowDataset(
        root, "train", WindowConfig(context_frames=1, horizon_steps=5, horizons=(5,)), emb=EMB
    )
    assert len(pad) == len(ds) + 5 * len(ds.episodes)


def test_dataloader_batches(root: Path) -> None:
    ds = WindowDataset(root, "train", CFG, emb=EMB)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, shuffle=False)))
    assert batch["frames"].shape == (4, 3, 3, 8, 8)
    assert batch["actions"].shape == (4, 5, 10)
    assert batch["future_state"].shape == (4, 2, 7)
    assert batch["y_coll"].shape == (4,) and batch["t"].dtype == torch.int64


def test_bad_config_is_rejected(root: Path) -> None:
    with pytest.raises(DatasetError, match="horizons"):
        WindowDataset(root, "train", WindowConfig(horizon_steps=5, horizons=(10,)), emb=EMB)
    with pytest.raises(DatasetError, match="split"):
        WindowDataset(root, "everything", CFG, emb=EMB)  # type: ignore[arg-type]
    with pytest.raises(DatasetError, match="camera"):
        WindowDataset(
            root, "train", WindowConfig(camera="nope", horizon_steps=5, horizons=(5,)), emb=EMB
        )


def test_default_embedding_is_the_robots(root: Path) -> None:
    from jepa_shield.embodiment import load_embodiment
    from jepa_shield.embodiment.embedding import EMBEDDING_DIM, embed

    item = WindowDataset(root, "test", CFG)[0]
    assert item["emb"].shape == (EMBEDDING_DIM,)
    assert np.allclose(item["emb"].numpy(), embed(load_embodiment("sawyer")))
