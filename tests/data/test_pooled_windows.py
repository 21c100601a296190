"""Pooled windows of several datasets (one per embodiment): each item carries its robot's e_rob,
every dataset is split on its own, and datasets that disagree on the layout are refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _synth import TASKS, make_episode

from jepa_shield.data import DatasetError, DatasetInfo, DatasetWriter
from jepa_shield.data.windows import SPLITS, PooledWindows, WindowConfig, WindowDataset
from jepa_shield.embodiment import load_embodiment
from jepa_shield.embodiment.embedding import embed

CFG = WindowConfig(context_frames=2, horizon_steps=5, horizons=(2, 5))


def write(root: Path, robot: str, n: int, seed: int, fps: float = 20.0) -> Path:
    w = DatasetWriter(root, DatasetInfo(fps=fps, robot_type=robot, tasks=TASKS))
    w.commit([make_episode(i, length=10 + i % 4, seed=seed) for i in range(n)])
    return root


@pytest.fixture(scope="module")
def roots(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("pooled")
    return write(base / "sawyer", "sawyer", 10, seed=1), write(base / "panda", "panda", 8, seed=2)


def test_items_carry_their_own_robots_embedding(roots: tuple[Path, Path]) -> None:
    ds = PooledWindows(list(roots), "train", CFG)
    parts = [WindowDataset(r, "train", CFG) for r in roots]
    assert len(ds) == sum(len(p) for p in parts)
    seen = set()
    for i in range(len(ds)):
        item = ds[i]
        p = int(item["dataset"])
        robot = ("sawyer", "panda")[p]
        assert np.array_equal(item["emb"].numpy(), embed(load_embodiment(robot)))
        seen.add(robot)
    assert seen == {"sawyer", "panda"}
    # The two robots' embeddings differ, so the model can tell their windows apart.
    assert not np.allclose(ds.embeddings["sawyer"], ds.embeddings["panda"])
    # Items are the parts' items, in order, with the dataset index added.
    last = ds[len(parts[0])]
    ref = parts[1][0]
    assert int(last["dataset"]) == 1
    for k, v in ref.items():
        assert np.array_equal(last[k].numpy(), v.numpy()), k


def test_splits_stay_disjoint_within_every_dataset(roots: tuple[Path, Path]) -> None:
    keys = {s: {(int(it["dataset"]), int(it["episode"]))
                for it in PooledWindows(list(roots), s, CFG)}  # type: ignore[arg-type]
            for s in SPLITS}  # fmt: skip
    for a in SPLITS:
        for b in SPLITS:
            if a != b:
                assert not keys[a] & keys[b], (a, b)
    every = set().union(*keys.values())
    assert every == {(0, e) for e in range(10)} | {(1, e) for e in range(8)}
    # Each dataset is split exactly as it would be alone.
    for p, root in enumerate(roots):
        for s in SPLITS:
            alone = set(WindowDataset(root, s, CFG).episodes)  # type: ignore[arg-type]
            assert {e for d, e in keys[s] if d == p} == alone


def test_explicit_embeddings_override_the_specs(roots: tuple[Path, Path]) -> None:
    fake = np.full(embed(load_embodiment("panda")).shape, 0.5, np.float32)
    ds = PooledWindows(list(roots), "test", CFG, embs={"panda": fake})
    assert np.array_equal(ds.embeddings["panda"], fake)
    assert np.array_equal(ds.embeddings["sawyer"], embed(load_embodiment("sawyer")))


def test_mismatched_datasets_are_refused(tmp_path: Path, roots: tuple[Path, Path]) -> None:
    other = tmp_path / "wide"
    w = DatasetWriter(other, DatasetInfo(fps=20.0, robot_type="panda", tasks=TASKS))
    eps = [make_episode(i, length=10) for i in range(6)]
    for ep in eps:
        ep.state = np.concatenate([ep.state, ep.state], axis=1)  # 14-d state, not 7-d
    w.commit(eps)
    with pytest.raises(DatasetError, match="state shape"):
        PooledWindows([roots[0], other], "train", CFG)
    slow = write(tmp_path / "slow", "panda", 6, seed=3, fps=10.0)
    with pytest.raises(DatasetError, match="fps"):
        PooledWindows([roots[0], slow], "train", CFG)
    with pytest.raises(DatasetError, match="no dataset"):
        PooledWindows([], "train", CFG)
