"""The execution backend's process pool: results, completion order, job errors, lost workers."""

from __future__ import annotations

import operator
from pathlib import Path

import pytest

from _toy_datasets import episodes, files, same, toy_cfg
from jepa_shield.backend import BackendConfig, RunStats, WorkerLost, run
from jepa_shield.collect import TOY, collect


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("reference")
    collect(toy_cfg(2), root, workers=1, sim=TOY)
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
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """Every episode's first run kills its worker process mid-episode: each runs again on a
    fresh worker, is committed once, and the dataset is the uninterrupted one."""
    marks = tmp_path / "marks"
    marks.mkdir()
    monkeypatch.setenv("JEPA_SHIELD_TOY_KILL_ONCE", str(marks))
    report = collect(toy_cfg(2), tmp_path / "data", workers=2, sim=TOY)
    assert sorted(report.retried) == [0, 1]  # each episode lost once
    assert len(list(marks.iterdir())) == 2
    assert sorted(report.committed_now) == [0, 1]  # once each
    assert same(episodes(reference), episodes(tmp_path / "data"))
    assert files(reference) == files(tmp_path / "data")  # whatever order they finished in


def test_a_job_whose_workers_keep_dying_ends_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    marks = tmp_path / "marks"
    marks.mkdir()
    monkeypatch.setenv("JEPA_SHIELD_TOY_KILL_ONCE", str(marks))
    with pytest.raises(WorkerLost, match="died 1 times"):
        collect(toy_cfg(1), tmp_path / "data", backend=BackendConfig(workers=2, retries=0), sim=TOY)


def test_bad_backend_settings_are_refused() -> None:
    with pytest.raises(ValueError):
        BackendConfig(kind="slurm")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        BackendConfig(cpus=0)
