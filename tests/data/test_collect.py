"""Collection: determinism across worker counts, candidate sets, crash safety and resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from pydantic import ValidationError

import jepa_shield.collect as collect_mod
from jepa_shield.collect import TOY, CandidateConfig, CollectConfig, collect
from jepa_shield.data import DatasetError, DatasetReader, DatasetWriter
from jepa_shield.data.lerobot import decision_relevance

HERE = Path(__file__).parent
# Seconds per toy step in the killed run: about 0.2 s per episode, slow enough to kill mid-run.
SLOW = {**os.environ, "OMP_NUM_THREADS": "1", "JEPA_SHIELD_TOY_SLEEP_S": "0.001"}


def _cfg(episodes: int = 6, **kw: object) -> CollectConfig:
    base: dict[str, object] = {"suite": "toy", "episodes": episodes, "candidate_every": 5, "k": 6,
                               "horizon_s": 0.5, "sim": {"max_steps": 20}}
    base.update(kw)
    return CollectConfig(**base)  # type: ignore[arg-type]


def _episodes(root: Path) -> dict[int, object]:
    r = DatasetReader(root)
    return {e: r.load_episode(e) for e in r.episode_indices}


def _same(a: dict[int, object], b: dict[int, object]) -> bool:
    return a.keys() == b.keys() and all(a[e].equals(b[e]) for e in a)  # type: ignore[attr-defined]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("reference")
    collect(_cfg(), root, workers=1, sim=TOY)
    return root


def test_dataset_has_labels_candidates_and_relevance(reference: Path) -> None:
    r = DatasetReader(reference)
    assert r.episode_indices == list(range(6))
    assert r.info["fps"] == pytest.approx(20.0)
    ep = r.load_episode(0)
    assert ep.candidates is not None and ep.candidates.actions.shape[1:] == (6, 10, 10)
    assert list(ep.candidates.frame_index) == [t for t in range(5, ep.length, 5)]
    rel = r.info["jepa_shield"]["decision_relevance"]
    assert rel == decision_relevance([r.meta(e) for e in r.episode_indices])
    assert rel["n_sets"] == sum(r.meta(e)["candidates/n_sets"] for e in r.episode_indices)
    assert r.meta(0)["config"] and "camera" not in ep.config  # toy env has no camera model


def _row_order(root: Path) -> list[int]:
    """episode_index of the meta/episodes rows as lerobot reads them (files in path order)."""
    files = sorted((root / "meta/episodes").glob("*/*.parquet"))
    return [e for f in files for e in pq.read_table(f).column("episode_index").to_pylist()]


def test_same_episodes_for_any_worker_count(reference: Path, tmp_path: Path) -> None:
    collect(_cfg(), tmp_path, workers=2, sim=TOY)
    assert _same(_episodes(reference), _episodes(tmp_path))
    assert _row_order(tmp_path) == list(range(6))


def test_out_of_order_finishes_are_committed_in_order(reference: Path, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    in_order = collect_mod.run_jobs

    def shuffled(*args: object, **kw: object) -> object:  # 1, 0, 3, 2, 5, 4
        done = list(in_order(*args, **kw))  # type: ignore[arg-type]
        return iter([done[i ^ 1] for i in range(len(done))])

    monkeypatch.setattr(collect_mod, "run_jobs", shuffled)
    report = collect(_cfg(), tmp_path, sim=TOY)
    assert report.committed_now == list(range(6)) and _row_order(tmp_path) == list(range(6))
    assert _same(_episodes(reference), _episodes(tmp_path))


def test_batched_commits_hold_the_same_episodes(reference: Path, tmp_path: Path) -> None:
    collect(_cfg(), tmp_path, sim=TOY, episodes_per_commit=4)
    assert len(list((tmp_path / "meta/episodes").rglob("file-*.parquet"))) == 2  # 4 + 2 episodes
    assert _same(_episodes(reference), _episodes(tmp_path))


def test_candidate_sets_leave_the_trajectory_untouched(reference: Path, tmp_path: Path) -> None:
    collect(_cfg(candidate_every=0), tmp_path, sim=TOY)
    ref, plain = _episodes(reference), _episodes(tmp_path)
    for e in ref:
        assert np.array_equal(ref[e].action, plain[e].action)  # type: ignore[attr-defined]
        assert np.array_equal(ref[e].state, plain[e].state)  # type: ignore[attr-defined]
        assert plain[e].candidates is None  # type: ignore[attr-defined]


def test_nominal_candidate_is_what_the_policy_does_next(reference: Path) -> None:
    """Candidate 0 is a copy of the base policy run ahead: the executed actions themselves."""
    r = DatasetReader(reference)
    for e in r.episode_indices:
        ep = r.load_episode(e)
        assert ep.candidates is not None
        for m, t in enumerate(ep.candidates.frame_index):
            n = min(10, ep.length - t)
            assert np.allclose(ep.candidates.actions[m, 0, :n], ep.action[t : t + n])
            # The perturbed ones differ from it.
            assert not np.allclose(ep.candidates.actions[m, 1, :n], ep.action[t : t + n])


def test_rollout_candidates(tmp_path: Path) -> None:
    collect(_cfg(episodes=2, candidates=CandidateConfig(mode="rollouts")), tmp_path, sim=TOY)
    ep = DatasetReader(tmp_path).load_episode(0)
    assert ep.candidates is not None
    a = ep.candidates.actions  # [M, K, H, A]
    assert not np.allclose(a[:, 0], a[:, 1])  # fresh random streams give different chunks


def test_sampler_candidates_come_from_the_proposer(tmp_path: Path) -> None:
    from jepa_shield.embodiment import load_embodiment
    from jepa_shield.propose.control_space import clip_to_limits

    collect(
        _cfg(episodes=2, candidates=CandidateConfig(mode="sampler", sampler_tau=0.3)),
        tmp_path,
        sim=TOY,
    )
    ep = DatasetReader(tmp_path).load_episode(0)
    assert ep.candidates is not None
    a = ep.candidates.actions  # [M, K, H, A]
    t = int(ep.candidates.frame_index[0])
    assert np.allclose(a[0, 0, :5], ep.action[t : t + 5])  # row 0: the nominal chunk verbatim
    assert not np.allclose(a[:, 1], a[:, 0])
    emb = load_embodiment("sawyer")
    assert np.allclose(clip_to_limits(a[:, 1:].astype(np.float64), emb), a[:, 1:], atol=1e-6)


@pytest.mark.parametrize(
    "bad", [{"k": 0}, {"horizon_s": 0.0}, {"max_steps": 0}, {"candidate_every": -1}]
)
def test_bad_settings_are_refused(tmp_path: Path, bad: dict[str, object]) -> None:
    with pytest.raises(DatasetError):
        collect(_cfg(**bad), tmp_path, sim=TOY)
    assert not (tmp_path / "meta").exists()


def test_a_mistyped_setting_fails_where_it_is_written() -> None:
    with pytest.raises(ValidationError, match="mode"):
        CandidateConfig(mode="bogus")  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="episodes"):
        _cfg(episodes="many")


def test_resume_refuses_other_settings(reference: Path, tmp_path: Path) -> None:
    collect(_cfg(episodes=2), tmp_path, sim=TOY)
    with pytest.raises(DatasetError, match="different collection settings"):
        collect(_cfg(episodes=4, k=8), tmp_path, resume=True, sim=TOY)
    with pytest.raises(DatasetError, match="different collection settings"):  # a changed default
        collect(_cfg(episodes=4), tmp_path, resume=True, sim=replace(TOY, resolve=_other_defaults))
    with pytest.raises(DatasetError, match="already exists"):
        collect(_cfg(episodes=4), tmp_path, sim=TOY)
    report = collect(_cfg(episodes=4), tmp_path, resume=True, sim=TOY)
    assert report.committed_now == [2, 3] and report.total_episodes == 4


def _other_defaults(perturbation: dict[str, object], sim: dict[str, object]) -> dict[str, object]:
    return {"perturbation": {"tau": 0.5, **perturbation}, "sim": {"max_steps": 30, **sim}}


def _committed(root: Path) -> int:
    try:
        return len(DatasetReader(root))
    except DatasetError:  # info.json not written yet
        return 0


def test_sigkill_then_resume_equals_an_uninterrupted_run(reference: Path, tmp_path: Path) -> None:
    script = [sys.executable, str(HERE / "_collect_script.py"), str(tmp_path), "6", "1"]
    proc = subprocess.Popen([*script, "0"], env=SLOW)
    try:
        deadline = time.monotonic() + 60
        while _committed(tmp_path) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the collector finished before it could be killed"
    # Whatever instant the kill hit, the dataset loads and holds only whole episodes.
    partial = _episodes(tmp_path)
    ref = _episodes(reference)
    assert 2 <= len(partial) < 6
    assert all(partial[e].equals(ref[e]) for e in partial)  # type: ignore[attr-defined]
    subprocess.run([*script, "1"], check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert _same(_episodes(tmp_path), ref)
    assert _row_order(tmp_path) == list(range(6))
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]


def test_crash_at_every_step_of_a_commit(
    reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Fault injection: die at each file rename of a commit; the commit is all or nothing."""
    ref = _episodes(reference)
    real_replace = os.replace
    for crash_at in range(5):  # data, candidates, index, info.json, stats.json
        root = tmp_path / f"crash{crash_at}"
        w = DatasetWriter(root, resume=False, info=_info())
        w.commit([ref[0]])  # type: ignore[list-item]
        calls = {"n": 0}

        def replace(src: str, dst: str, calls: dict[str, int] = calls, at: int = crash_at) -> None:
            if calls["n"] == at:
                raise KeyboardInterrupt("simulated crash")
            calls["n"] += 1
            real_replace(src, dst)

        monkeypatch.setattr(os, "replace", replace)
        with pytest.raises(KeyboardInterrupt):
            w.commit([ref[1]])  # type: ignore[list-item]
        monkeypatch.setattr(os, "replace", real_replace)
        got = _episodes(root)
        assert list(got) == ([0] if crash_at < 3 else [0, 1]), crash_at
        assert all(got[e].equals(ref[e]) for e in got)  # type: ignore[attr-defined]
        w2 = DatasetWriter(root, resume=True)
        if 1 not in w2.committed:
            w2.commit([ref[1]])  # type: ignore[list-item]
        assert _same(_episodes(root), {e: ref[e] for e in (0, 1)})
        assert DatasetReader(root).info["total_episodes"] == 2


def _info():  # type: ignore[no-untyped-def]
    from jepa_shield.data.lerobot import DatasetInfo

    return DatasetInfo(fps=20.0, robot_type="sawyer", tasks=("toy-wall", "toy-open"))
