"""Writer/reader round trip, the LeRobot v3.0 layout, and the commit protocol's orphan handling."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from _synth import TASKS, make_episode
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from jepa_shield.data import DatasetError, DatasetInfo, DatasetReader, DatasetWriter

INFO = DatasetInfo(fps=20.0, robot_type="sawyer", tasks=TASKS, extra={"collection": {"k": 4}})


def _write(root: Path, batches: list[list[int]]) -> DatasetWriter:
    w = DatasetWriter(root, INFO)
    for batch in batches:
        w.commit([make_episode(i) for i in batch])
    return w


def test_round_trip_is_exact(tmp_path: Path) -> None:
    _write(tmp_path, [[0], [1, 2], [3]])
    r = DatasetReader(tmp_path)
    assert r.episode_indices == [0, 1, 2, 3]
    for i in range(4):
        assert r.load_episode(i).equals(make_episode(i))
    assert not r.load_episode(0).equals(make_episode(1))


def test_layout_and_info(tmp_path: Path) -> None:
    _write(tmp_path, [[0, 1], [2]])
    info = json.loads((tmp_path / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 20.0
    assert info["total_episodes"] == 3
    lengths = [make_episode(i).length for i in range(3)]
    assert info["total_frames"] == sum(lengths)
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    feats = info["features"]
    assert feats["observation.images.corner"]["shape"] == [8, 8, 3]
    assert feats["action"]["shape"] == [10] and len(feats["action"]["names"]) == 10
    for name in (
        "label.collision",
        "label.progress",
        "label.stuck",
        "label.success",
        "label.failure",
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    ):
        assert name in feats
    # Readable by pyarrow alone: two episodes in file 0, global index contiguous over files.
    t0 = pq.read_table(tmp_path / "data/chunk-000/file-000.parquet")
    t1 = pq.read_table(tmp_path / "data/chunk-000/file-001.parquet")
    assert sorted(set(t0.column("episode_index").to_pylist())) == [0, 1]
    idx = t0.column("index").to_pylist() + t1.column("index").to_pylist()
    assert idx == list(range(sum(lengths)))
    # Frames are lerobot image features: lossless PNGs in a {bytes, path} struct.
    assert feats["observation.images.corner"]["dtype"] == "image"
    png = t0.column("observation.images.corner")[0].as_py()["bytes"]
    img = np.asarray(Image.open(io.BytesIO(png)))
    assert np.array_equal(img, make_episode(0).images["corner"][0])
    depth = np.asarray(t0.column("observation.depth")[0].as_py(), np.float32)  # nested [8][8]
    assert depth.shape == (8, 8) and np.array_equal(depth, make_episode(0).depth[0])
    # The tasks table is indexed by the task string (lerobot looks tasks up with .loc[task]).
    tasks = pd.read_parquet(tmp_path / "meta/tasks.parquet")
    assert list(tasks.index) == list(TASKS) and tasks.loc[TASKS[1]].task_index == 1
    eps = pq.read_table(tmp_path / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in eps] == [0, 1]
    assert eps[0]["success"] is True and eps[1]["failure"] is True
    assert eps[1]["dataset_from_index"] == lengths[0]
    cand = pq.read_table(tmp_path / "candidates/chunk-000/file-000.parquet")
    assert cand.num_rows == 2 * 2 * 4  # 2 episodes x 2 sets x K=4


def test_stats_match_numpy(tmp_path: Path) -> None:
    _write(tmp_path, [[0, 1], [2, 3]])
    stats = json.loads((tmp_path / "meta/stats.json").read_text())
    states = np.concatenate([make_episode(i).state for i in range(4)]).astype(np.float64)
    assert np.allclose(stats["observation.state"]["mean"], states.mean(0), atol=1e-6)
    assert np.allclose(stats["observation.state"]["std"], states.std(0), atol=1e-6)
    assert np.allclose(stats["observation.state"]["min"], states.min(0))
    imgs = np.concatenate([make_episode(i).images["corner"] for i in range(4)]) / 255.0
    assert np.allclose(
        np.ravel(stats["observation.images.corner"]["mean"]), imgs.reshape(-1, 3).mean(0)
    )
    assert stats["action"]["count"] == [len(states)]
    assert np.array(stats["observation.images.corner"]["q50"]).shape == (3, 1, 1)
    info = json.loads((tmp_path / "meta/info.json").read_text())
    # every numeric and boolean feature, index columns too
    assert set(stats) == set(info["features"])
    for name, s in stats.items():
        assert {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"} <= set(
            s
        ), name
    index = np.arange(len(states), dtype=np.float64)
    assert stats["index"]["max"] == [index.max()] and np.isclose(
        stats["index"]["mean"][0], index.mean()
    )
    succ = np.concatenate([make_episode(i).success for i in range(4)])
    assert np.isclose(stats["label.success"]["mean"][0], succ.mean())
    q50 = np.median(make_episode(0).state[:, 0])  # one episode: its own exact quantile
    one = tmp_path / "one"
    _write(one, [[0]])
    assert np.isclose(
        json.loads((one / "meta/stats.json").read_text())["observation.state"]["q50"][0], q50
    )


def test_episodes_must_be_committed_in_order(tmp_path: Path) -> None:
    w = _write(tmp_path, [[0, 1]])
    with pytest.raises(DatasetError, match="out of order"):
        w.commit([make_episode(3)])
    with pytest.raises(DatasetError, match="out of order"):
        w.commit([make_episode(3), make_episode(2)])
    w.commit([make_episode(2), make_episode(3)])
    assert DatasetReader(tmp_path).episode_indices == [0, 1, 2, 3]


def test_depth_is_clipped_to_its_declared_range(tmp_path: Path) -> None:
    ep = make_episode(0)
    ep.depth = ep.depth * 200.0  # the far plane lies ~100 m away
    w = DatasetWriter(
        tmp_path, DatasetInfo(fps=20.0, robot_type="sawyer", tasks=TASKS, depth_max_m=3.0)
    )
    w.commit([ep])
    feat = w.info["features"]["observation.depth"]
    assert feat["info"]["max_m"] == 3.0 and feat["shape"] == [8, 8]
    back = DatasetReader(tmp_path).load_episode(0).depth
    assert back is not None and back.max() == 3.0
    assert np.array_equal(back, np.minimum(ep.depth, 3.0))
    stats = json.loads((tmp_path / "meta/stats.json").read_text())
    assert stats["observation.depth"]["max"] == [3.0]


def test_decision_relevance_counts_mixed_sets(tmp_path: Path) -> None:
    _write(tmp_path, [[0, 1, 2]])
    eps = [make_episode(i) for i in range(3)]
    want = np.mean(np.concatenate([e.candidates.mixed() for e in eps if e.candidates]))
    got = DatasetReader(tmp_path).decision_relevance()
    assert got["n_sets"] == 6 and got["fraction_mixed"] == pytest.approx(want)
    info = json.loads((tmp_path / "meta/info.json").read_text())
    assert info["jepa_shield"]["decision_relevance"]["fraction_mixed"] == pytest.approx(want)


def test_orphans_are_ignored_and_removed_on_resume(tmp_path: Path) -> None:
    _write(tmp_path, [[0], [1]])
    # A crash after the data file landed but before the index file: an orphan data file
    # plus a half-written temporary.
    orphan = tmp_path / "data/chunk-000/file-002.parquet"
    orphan.write_bytes((tmp_path / "data/chunk-000/file-000.parquet").read_bytes())
    (tmp_path / "meta/episodes/chunk-000/file-002.parquet.123.tmp").write_bytes(b"partial")
    r = DatasetReader(tmp_path)
    assert r.episode_indices == [0, 1]
    assert r.load_episode(1).equals(make_episode(1))
    w = DatasetWriter(tmp_path, resume=True)
    assert not orphan.exists()
    assert not list(tmp_path.glob("meta/episodes/chunk-000/*.tmp"))
    assert w.committed == {0, 1}
    w.commit([make_episode(2)])
    r = DatasetReader(tmp_path)
    assert r.episode_indices == [0, 1, 2] and r.load_episode(2).equals(make_episode(2))


def test_refuses_duplicates_unknown_tasks_and_feature_changes(tmp_path: Path) -> None:
    w = _write(tmp_path, [[0]])
    with pytest.raises(DatasetError, match="already"):
        w.commit([make_episode(0)])
    bad = make_episode(1)
    bad.task = "not-a-task"
    with pytest.raises(DatasetError, match="unknown task"):
        w.commit([bad])
    with pytest.raises(DatasetError, match="features"):
        w.commit([make_episode(1, size=16)])
    with pytest.raises(DatasetError, match="already exists"):
        DatasetWriter(tmp_path, INFO)
    assert DatasetReader(tmp_path).episode_indices == [0]


def test_missing_committed_file_is_an_error(tmp_path: Path) -> None:
    _write(tmp_path, [[0]])
    (tmp_path / "data/chunk-000/file-000.parquet").unlink()
    with pytest.raises(DatasetError, match="missing"):
        DatasetReader(tmp_path).load_episode(0)


@settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(lengths=st.lists(st.integers(1, 12), min_size=1, max_size=4), n_sets=st.integers(0, 3))
def test_round_trip_property(
    tmp_path_factory: pytest.TempPathFactory, lengths: list[int], n_sets: int
) -> None:
    root = tmp_path_factory.mktemp("ds")
    eps = [make_episode(i, length=n, n_sets=n_sets) for i, n in enumerate(lengths)]
    w = DatasetWriter(root, INFO)
    w.commit(eps)
    r = DatasetReader(root)
    assert r.total_frames == sum(lengths)
    for ep in eps:
        back = r.load_episode(ep.episode_index)
        if n_sets == 0:  # no candidate rows at all: read back as None
            assert back.candidates is None
            back.candidates = ep.candidates
        assert back.equals(ep)


def test_summary_per_task(tmp_path: Path) -> None:
    from jepa_shield.data.summary import format_summary, summarize

    _write(tmp_path, [[0, 1, 2, 3, 4, 5]])
    s = summarize(tmp_path)
    eps = [make_episode(i) for i in range(6)]
    assert s["all"]["episodes"] == 6 and s[TASKS[0]]["episodes"] == 2
    assert s["all"]["success"] == pytest.approx(np.mean([e.succeeded for e in eps]))
    assert s["all"]["collided"] == pytest.approx(np.mean([e.collision.any() for e in eps]))
    mixed = np.concatenate([e.candidates.mixed() for e in eps if e.candidates])
    assert s["all"]["mixed"] == pytest.approx(mixed.mean()) and s["all"]["sets"] == len(mixed)
    assert "all" in format_summary(s).splitlines()[-1]
