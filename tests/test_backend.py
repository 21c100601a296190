"""The execution backend's process pool: results, completion order, job errors, lost workers."""

from __future__ import annotations

import operator
from pathlib import Path

import pytest

from jepa_shield.backend import BackendConfig, RunStats, WorkerLost, run
from jepa_shield.collect import TOY, CollectConfig, collect
from jepa_shield.data import DatasetReader


def _cfg(episodes: int = 6) -> CollectConfig:
    return CollectConfig(suite="toy", episodes=episodes, candidate_every=5, k=6, horizon_s=0.5,
                         sim={"max_steps": 20})  # fmt: skip


def _episodes(root: Path) -> dict[int, object]:
    r = DatasetReader(root)
    return {e: r.load_episode(e) for e in r.episode_indices}


def _same(a: dict[int, object], b: dict[int, object]) -> bool:
    return a.keys() == b.keys() and all(a[e].equals(b[e]) for e in a)  # type: ignore[attr-defined]


def _files(root: Path) -> dict[str, bytes]:
    """Every file of a dataset by relative path: equal means bit-identical datasets."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("reference")
    collect(_cfg(2), root, workers=1, sim=TOY)
    return root


@pytest.mark.parametrize("workers", [1, 3])
def test_every_job_once_with_its_index(workers: int) -> None:
    # setup=int gives the state 0; work(0, job) = job: builtins unpickle in any worker.
    jobs = [5, 3, 8, 1, 9]
    out = list(run(jobs, int, operator.add, BackendConfig(workers=workers)))
    assert sorted(i for i, _ in out) == list(range(len(jobs)))
    assert all(jobs[i] == v for i, v in out)


def test_an_exception_in_a_job_ends_the_run_without_a_retry() -> None:
    stats = RunStats()
    with pytest.raises(RuntimeError, match="ZeroDivisionError"):
        list(run([1, 0, 2], int, operator.truediv, BackendConfig(workers=2), stats))
    assert stats.retried == [] and stats.workers_lost == 0


def test_a_killed_worker_loses_its_episode_only(reference: Path, tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """Every episode's first run kills its worker process mid-episode: each runs again on a
    fresh worker, is committed once, and the dataset is the uninterrupted one."""
    marks = tmp_path / "marks"
    marks.mkdir()
    monkeypatch.setenv("JEPA_SHIELD_TOY_KILL_ONCE", str(marks))
    report = collect(_cfg(2), tmp_path / "data", workers=2, sim=TOY)
    assert sorted(report.retried) == [0, 1]  # each episode lost once
    assert len(list(marks.iterdir())) == 2
    assert sorted(report.committed_now) == [0, 1]  # once each
    assert _same(_episodes(reference), _episodes(tmp_path / "data"))
    assert _files(reference) == _files(tmp_path / "data")  # whatever order they finished in


def test_a_job_whose_workers_keep_dying_ends_the_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    marks = tmp_path / "marks"
    marks.mkdir()
    monkeypatch.setenv("JEPA_SHIELD_TOY_KILL_ONCE", str(marks))
    with pytest.raises(WorkerLost, match="died 1 times"):
        collect(_cfg(1), tmp_path / "data", backend=BackendConfig(workers=2, retries=0), sim=TOY)


def test_bad_backend_settings_are_refused() -> None:
    with pytest.raises(ValueError):
        BackendConfig(kind="slurm")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        BackendConfig(cpus=0)
