"""The Ray backend for real (`make test-ray`): a local instance, and a two-node cluster on
loopback that collects and runs level 4 exactly as the process pool does, and survives losing a
node in the middle of a collection."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from _toy_datasets import episodes, files, same, toy_cfg
from jepa_shield.backend import BackendConfig
from jepa_shield.collect import TOY, CollectConfig, collect
from jepa_shield.data import DatasetError, DatasetReader
from jepa_shield.ray_loopback import LOOPBACK_ENV, LoopbackCluster

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray", reason="the Ray tests need the cluster extra: make test-ray")


@pytest.fixture(scope="module", autouse=True)
def loopback_only() -> Iterator[None]:
    """This process's own Ray instances stay on 127.0.0.1, in a temp dir of their own (short:
    Ray's socket paths below it must fit in 107 characters)."""
    root = tempfile.mkdtemp(prefix="jsray-", dir="/tmp")
    with pytest.MonkeyPatch.context() as mp:
        for k, v in LOOPBACK_ENV.items():
            mp.setenv(k, v)
        mp.setenv("RAY_TMPDIR", root)
        mp.setattr(ray._private.ray_constants, "ENABLE_RAY_CLUSTER", False)  # read at import
        yield
    shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="module")
def cluster() -> Iterator[LoopbackCluster]:
    with LoopbackCluster(nodes=2, cpus=1) as c:
        yield c


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("reference")
    collect(toy_cfg(), root, workers=2, sim=TOY)  # the process pool
    return root


def test_two_nodes_collect_the_same_dataset_as_the_process_pool(
        cluster: LoopbackCluster, reference: Path, tmp_path: Path) -> None:  # fmt: skip
    ray.init(address=cluster.address, log_to_driver=False)
    try:
        nodes = [n for n in ray.nodes() if n["Alive"]]
        assert len(nodes) == 2 and {n["NodeManagerAddress"] for n in nodes} == {"127.0.0.1"}
    finally:
        ray.shutdown()
    # workers=0: as many episodes at once as the cluster's CPUs hold (one per node here).
    report = collect(
        toy_cfg(),
        tmp_path,
        backend=BackendConfig(kind="ray", workers=0, address=cluster.address),
        sim=TOY,
    )
    assert report.retried == [] and sorted(report.committed_now) == list(range(6))
    assert same(episodes(reference), episodes(tmp_path))
    assert files(reference) == files(tmp_path)  # bit-identical, file by file


def test_killed_ray_workers_lose_their_episodes_only(
        cluster: LoopbackCluster, reference: Path, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    marks = tmp_path / "marks"
    marks.mkdir()
    # forwarded to the cluster's workers
    monkeypatch.setenv("JEPA_SHIELD_TOY_KILL_ONCE", str(marks))
    report = collect(
        toy_cfg(),
        tmp_path / "data",
        backend=BackendConfig(kind="ray", workers=2, address=cluster.address),
        sim=TOY,
    )
    assert sorted(report.retried) == list(range(6))
    assert files(reference) == files(tmp_path / "data")


def _running_an_episode(node: int) -> bool:
    """Whether a descendant of this node's process is a Ray worker inside a job."""
    parent, busy = {}, []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            pid, ppid = int(stat.parent.name), int(stat.read_text().rsplit(")", 1)[1].split()[1])
            parent[pid] = ppid
            if b"RayWorker.run" in (stat.parent / "cmdline").read_bytes():
                busy.append(pid)
        except (OSError, ValueError, IndexError):
            continue
    for pid in busy:
        while pid > 1 and pid != node:
            pid = parent.get(pid, 0)
        if pid == node:
            return True
    return False


def _committed(root: Path) -> int:
    try:
        return len(DatasetReader(root))
    except DatasetError:
        return 0


def test_a_node_killed_during_a_collection(tmp_path: Path) -> None:
    """`jepa-shield collect` on two nodes; while the second node runs an episode, it dies (every
    process of it at once). The run completes, each episode committed once, the dataset is
    the process pool's, and the report names the episodes that ran again."""
    out = tmp_path / "data"
    # What the command below collects, on the process pool.
    ref_dir = tmp_path / "reference"
    collect(CollectConfig(suite="toy", episodes=8, candidate_every=5, k=6, horizon_s=0.5,
                          max_steps=20), ref_dir, workers=2, sim=TOY)  # fmt: skip
    # Slow steps (about 6 s an episode): the second node's worker starts while the first node's
    # runs, and must be inside an episode when the node dies.
    with LoopbackCluster(nodes=2, cpus=1, env={"JEPA_SHIELD_TOY_SLEEP_S": "0.03"}) as c:
        cmd = [sys.executable, "-m", "jepa_shield.cli", "collect", "--out", str(out), "--suite",
               "toy", "--episodes", "8", "--candidate-every", "5", "--k", "6", "--horizon-s", "0.5",
               "--max-steps", "20", "--backend", "ray", "--workers", "2",
               "--ray-address", c.address]  # fmt: skip
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=c.env
        )
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(proc.stdout or []), daemon=True)
        reader.start()
        deadline = time.monotonic() + 300
        while (
            not _running_an_episode(c.nodes[1].pid)
            and proc.poll() is None
            and time.monotonic() < deadline
        ):
            time.sleep(0.05)
        assert proc.poll() is None and _committed(out) < 8, (
            "the collection ended before the node could be killed"
        )
        c.kill_node(1)  # while it runs an episode
        assert proc.wait(timeout=300) == 0, "".join(lines)
        reader.join(timeout=10)
    text = "".join(lines)
    retried = next(
        line for line in text.splitlines() if "run again after their worker died" in line
    )
    assert int(retried.split(":")[1].split()[0]) >= 1, text  # the killed node held an episode
    got = episodes(out)
    assert sorted(got) == list(range(8)) and same(episodes(ref_dir), got)
    assert files(ref_dir) == files(out)


def _rows(path: Path, drop: tuple[str, ...]) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(open(path))]


def test_level4_on_two_nodes_matches_the_process_pool(
    cluster: LoopbackCluster, tiny_run: Path, tmp_path: Path
) -> None:
    """Same tables but for the latency columns. The world-model configuration scores against a
    deadline that does not fire (600 s; the tiny model scores in milliseconds): a deadline that
    fires on a slow worker and not on a fast one would change the decisions, so equal tables
    hold only where none fires (scorer_degraded_rate 0 in both)."""
    from jepa_shield.eval.level4 import Level4Config, level4_controller, run_level4

    cfg = Level4Config(episodes=2, configs=("B1", "B3", "B5", "B9"), horizon_s=0.5, max_steps=6,
                       controller=level4_controller(k=4, h_exec=2, scorer_timeout_s=600.0),
                       model_run=str(tiny_run), strips=0, workers=2)  # fmt: skip
    pool = run_level4(cfg, tmp_path / "pool")
    on_ray = run_level4(
        cfg, tmp_path / "ray", BackendConfig(kind="ray", workers=2, address=cluster.address)
    )
    timing = ("latency_ms_p50", "latency_ms_p99")

    def untimed(summary: dict) -> str:  # JSON: a NaN equals a NaN
        rows = {
            n: {k: v for k, v in r.items() if k not in timing} for n, r in summary["rows"].items()
        }
        return json.dumps([rows, summary["tests"], summary["decision_relevance"]], sort_keys=True)

    assert untimed(pool) == untimed(on_ray)
    assert all(r["scorer_degraded_rate"] == 0 for s in (pool, on_ray) for r in s["rows"].values())
    assert _rows(tmp_path / "pool" / "episodes.csv", ()) == _rows(
        tmp_path / "ray" / "episodes.csv", ()
    )
    lat = ("lat p50/p99 ms",)
    assert _rows(tmp_path / "pool" / "table.csv", lat) == _rows(tmp_path / "ray" / "table.csv", lat)


def test_a_job_error_on_ray_ends_the_run(cluster: LoopbackCluster) -> None:
    import operator

    from jepa_shield.backend import RunStats, run

    stats = RunStats()
    with pytest.raises(RuntimeError, match="ZeroDivisionError"):
        list(
            run(
                [1, 0, 2],
                int,
                operator.truediv,
                BackendConfig(kind="ray", workers=2, address=cluster.address),
                stats,
            )
        )
    assert stats.retried == [] and stats.workers_lost == 0


def test_a_local_ray_instance_collects_the_same_dataset(reference: Path, tmp_path: Path) -> None:
    report = collect(toy_cfg(), tmp_path, workers=2, backend="ray", sim=TOY)
    assert not ray.is_initialized()  # the instance it started is gone
    assert report.retried == []
    assert same(episodes(reference), episodes(tmp_path))
