"""Writer/reader round trip, the LeRobot v3.0 layout, and the commit protocol's orphan handling."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from _synth import TASKS, make_episode
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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
    for name in ("label.collision", "label.progress", "label.stuck", "label.success", "label.failure",
                 "timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert name in feats
    # Readable by pyarrow alone: two episodes in file 0, global index contiguous over files.
    t0 = pq.read_table(tmp_path / "data/chunk-000/file-000.parquet")
    t1 = pq.read_table(tmp_path / "data/chunk-000/file-001.parquet")
    assert sorted(set(t0.column("episode_index").to_pylist())) == [0, 1]
    idx = t0.column("index").to_pylist() + t1.column("index").to_pylist()
    assert idx == list(range(sum(lengths)))
    img = np.asarray(t0.column("observation.images.corner")[0].as_py(), np.uint8).reshape(8, 8, 3)
    assert np.array_equal(img, make_episode(0).images["corner"][0])
    tasks = pq.read_table(tmp_path / "meta/tasks.parquet").to_pylist()
    assert [t["task"] for t in tasks] == list(TASKS)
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
    assert np.allclose(np.ravel(stats["observation.images.corner"]["mean"]), imgs.reshape(-1, 3).mean(0))
    assert stats["action"]["count"] == [len(states)]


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
        w.commit([make_episode(2, size=16)])
    with pytest.raises(DatasetError, match="already exists"):
        DatasetWriter(tmp_path, INFO)
    assert DatasetReader(tmp_path).episode_indices == [0]


def test_missing_committed_file_is_an_error(tmp_path: Path) -> None:
    _write(tmp_path, [[0]])
    (tmp_path / "data/chunk-000/file-000.parquet").unlink()
    with pytest.raises(DatasetError, match="missing"):
        DatasetReader(tmp_path).load_episode(0)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(lengths=st.lists(st.integers(1, 12), min_size=1, max_size=4), n_sets=st.integers(0, 3))
def test_round_trip_property(tmp_path_factory: pytest.TempPathFactory, lengths: list[int], n_sets: int) -> None:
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
