"""Episode provenance: disjoint named ranges, the record a run keeps, and the refusals."""

from __future__ import annotations

import pytest

from jepa_shield.collect import TOY, CollectConfig, collect
from jepa_shield.data.provenance import (
    EpisodeOverlap,
    check_disjoint_splits,
    dataset_episodes,
    record,
    refuse_overlap,
)
from jepa_shield.sim.suite import EPISODE_RANGES, episodes, range_of


def _collect(out, split="train", seed=0, n=8):
    cfg = CollectConfig(suite="toy", episodes=n, seed=seed, split=split, candidate_every=0,
                        sim={"max_steps": 5})  # fmt: skip
    collect(cfg, out, sim=TOY)
    return out


def test_named_ranges_never_share_a_scene():
    keys = {}
    for name in EPISODE_RANGES:
        specs = episodes("mw10", 50, seed=0, split=name)
        assert {range_of(s.index) for s in specs} == {name}
        keys[name] = {(s.task, s.seed) for s in specs}
    names = list(keys)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert not keys[a] & keys[b], (a, b)
    assert episodes("mw10", 10, split="train") == episodes("mw10", 10)  # the default is train


def test_a_run_refuses_the_episodes_it_was_trained_on(tmp_path):
    data = _collect(tmp_path / "data")
    run = tmp_path / "run"
    run.mkdir()
    (run / "model.pt").write_bytes(b"weights")
    eps = dataset_episodes(data, "train")
    record(run, "trained", {str(data): eps})
    with pytest.raises(EpisodeOverlap, match="was trained on"):
        refuse_overlap(run, [(eps[0]["task"], eps[0]["seed"])], "test")
    test_eps = dataset_episodes(data, "test")
    assert refuse_overlap(run, [(e["task"], e["seed"]) for e in test_eps], "test")["checksum"]
    (run / "model.pt").write_bytes(b"other weights")
    with pytest.raises(EpisodeOverlap, match="checksum mismatch"):
        refuse_overlap(run, [], "test")


def test_a_dataset_whose_test_split_repeats_a_training_scene_is_refused(tmp_path):
    data = _collect(tmp_path / "data", n=8)
    check_disjoint_splits(data)  # one collection: disjoint
    # The same eight scenes committed twice (a second collection over the same range).
    from jepa_shield.data.lerobot import DatasetReader, DatasetWriter

    reader = DatasetReader(data)
    writer = DatasetWriter(data, resume=True)
    copies = []
    for e in reader.episode_indices:
        ep = reader.load_episode(e)
        ep.episode_index = e + 8
        copies.append(ep)
    writer.commit(copies)
    with pytest.raises(EpisodeOverlap, match="repeat a scene"):
        check_disjoint_splits(data)


def test_collection_records_its_range(tmp_path):
    data = _collect(tmp_path / "eval", split="eval", n=4)
    assert {range_of(e["index"]) for s in ("train", "val", "calib", "test")
            for e in dataset_episodes(data, s)} == {"eval"}  # fmt: skip
