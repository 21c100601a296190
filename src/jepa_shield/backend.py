"""Where episode-shaped work runs: in this process, in a local process pool, or on a Ray cluster.

A job (an episode, or one task's episodes) is a pure function of its arguments, so every backend
returns the same results; only the order in which they finish differs. A worker builds its state
once (creating a simulator costs about a second) and runs job after job with it.

A worker that dies in the middle of a job (a killed process, a lost node, the out-of-memory
killer) loses that job only: it is queued again and runs on another worker, at most `retries`
times. An exception raised by the job itself is a bug, not a fault of the machine, and ends the
run. Each job's result is handed over exactly once.

Ray joins an existing cluster when `address` or `$RAY_ADDRESS` names one (the cluster then owns
its resources: nothing is passed to it but this package's code and the thread and renderer
settings of this process), and starts a private instance on this machine otherwise.
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import os
import traceback
from collections import Counter, deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, Literal

from jepa_shield.config import config

log = logging.getLogger(__name__)
_UNSET = object()  # a worker's state before its first job

# Settings of this process that decide what a worker computes or how fast: forwarded to Ray
# workers, whose environment is otherwise the one their node was started with.
FORWARDED_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS", "MUJOCO_GL",
                 "PYOPENGL_PLATFORM", "HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE")  # fmt: skip
FORWARDED_PREFIX = "JEPA_SHIELD_"


@config
class BackendConfig:
    """How jobs are spread; never what they compute."""

    kind: Literal["process", "ray"] = "process"
    workers: int = 1  # jobs at once; process with 1: in this process; ray with 0: fill the cluster
    address: str | None = None  # Ray cluster to join; None: $RAY_ADDRESS, else a local instance
    cpus: float = 1.0  # Ray resources per job
    memory_gb: float = 0.0  # 0: no memory request
    gpus: float = 0.0  # per job that asks for one, where the cluster has GPUs
    retries: int = 3  # runs of a job after the first, each after its worker died

    def __post_init__(self) -> None:  # the kind's type is checked by pydantic
        if (
            self.workers < 0
            or self.cpus <= 0
            or self.memory_gb < 0
            or self.gpus < 0
            or self.retries < 0
        ):
            raise ValueError(f"backend: bad values {self}")


@dataclass
class RunStats:
    """What happened to the workers of one run."""

    retried: list[int] = field(default_factory=list)  # job indices run again, once per retry
    workers_lost: int = 0


class WorkerLost(RuntimeError):
    """A job's worker died more often than `retries` allows."""


def run(
    jobs: Sequence[Any],
    setup: Callable[[], Any],
    work: Callable[[Any, Any], Any],
    cfg: BackendConfig,
    stats: RunStats | None = None,
    wants_gpu: Callable[[Any], bool] | None = None,
) -> Iterator[tuple[int, Any]]:
    """Yield (job index, work(state, job)) for every job, in completion order, each exactly
    once; `state = setup()` once per worker. `setup` and `work` must be importable by name
    (module-level functions or partials of them): workers unpickle them."""
    stats = stats if stats is not None else RunStats()
    if not jobs:
        return iter(())
    if cfg.kind == "ray":
        return _run_ray(jobs, setup, work, cfg, stats, wants_gpu or (lambda job: False))
    if cfg.workers <= 1:
        return _run_inline(jobs, setup, work)
    return _run_processes(jobs, setup, work, cfg, stats)


def _run_inline(
    jobs: Sequence[Any], setup: Callable[[], Any], work: Callable[[Any, Any], Any]
) -> Iterator[tuple[int, Any]]:
    state = setup()
    for i, job in enumerate(jobs):
        yield i, work(state, job)


class _Retry:
    """Requeues a job whose worker died, up to `retries` times."""

    def __init__(self, todo: deque[int], cfg: BackendConfig, stats: RunStats) -> None:
        self.todo, self.cfg, self.stats, self.deaths = todo, cfg, stats, Counter[int]()

    def __call__(self, i: int, why: str) -> None:
        self.stats.workers_lost += 1
        self.deaths[i] += 1
        if self.deaths[i] > self.cfg.retries:
            raise WorkerLost(f"job {i}: its worker died {self.deaths[i]} times (last: {why})")
        log.warning("job %d: worker lost (%s); running it again", i, why)
        self.stats.retried.append(i)
        self.todo.appendleft(i)


# --------------------------------------------------------------------------------------------
# Local process pool: one pipe per worker, so the job a dead worker held is known.
# --------------------------------------------------------------------------------------------
def _process_worker(
    setup: Callable[[], Any], work: Callable[[Any, Any], Any], conn: Connection
) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    state: Any = _UNSET
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # the parent is gone: stop, write nothing
            return
        if msg is None:
            return
        i, job = msg
        try:
            if state is _UNSET:
                state = setup()
            conn.send(("ok", i, work(state, job)))
        except Exception:
            conn.send(("error", i, traceback.format_exc()))
            return


def _run_processes(jobs: Sequence[Any], setup: Callable[[], Any], work: Callable[[Any, Any], Any],
                   cfg: BackendConfig, stats: RunStats) -> Iterator[tuple[int, Any]]:
    ctx = mp.get_context("spawn")  # no inherited renderer/GL or torch state in the workers
    todo: deque[int] = deque(range(len(jobs)))
    retry = _Retry(todo, cfg, stats)
    workers: dict[Connection, tuple[Any, list[int | None]]] = {}  # conn -> (process, [job held])

    def start() -> None:
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_process_worker, args=(setup, work, child), daemon=True)
        proc.start()
        child.close()
        workers[parent] = (proc, [None])

    for _ in range(min(cfg.workers, len(jobs))):
        start()
    left = len(jobs)
    try:
        while left:
            for conn, (_, held) in workers.items():
                if held[0] is None and todo:
                    i = todo.popleft()
                    held[0] = i
                    conn.send((i, jobs[i]))
            owner: dict[Any, Connection] = {c: c for c in workers}
            owner.update({proc.sentinel: conn for conn, (proc, _) in workers.items()})
            for conn in {owner[r] for r in wait(list(owner))}:
                proc, held = workers[conn]
                msg = None
                try:
                    if conn.poll():
                        msg = conn.recv()
                except (EOFError, OSError):
                    pass
                if msg is not None:
                    kind, i, payload = msg
                    if kind == "error":
                        raise RuntimeError(f"job {i} failed in a worker:\n{payload}")
                    held[0] = None
                    left -= 1
                    yield i, payload
                elif proc.exitcode is not None or not proc.is_alive():
                    proc.join()
                    conn.close()
                    del workers[conn]
                    if held[0] is not None:
                        retry(held[0], f"worker process exited with code {proc.exitcode}")
                    if todo:
                        start()
    finally:
        for conn in workers:
            conn.close()  # an idle worker sees EOF and exits
        for proc, _ in workers.values():
            proc.join(timeout=2.0)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=5.0)


# --------------------------------------------------------------------------------------------
# Ray: one actor per worker, resources per job; a job goes only to an actor that is placed.
# --------------------------------------------------------------------------------------------
class RayWorker:
    """A Ray actor that holds one worker's state (created with `ray.remote(...)(RayWorker)`)."""

    def __init__(self, setup: Callable[[], Any], work: Callable[[Any, Any], Any]) -> None:
        self.setup, self.work, self.state = setup, work, _UNSET

    def ready(self) -> bool:
        return True

    def run(self, job: Any) -> Any:
        if self.state is _UNSET:
            self.state = self.setup()
        return self.work(self.state, job)


def job_device() -> str | None:
    """'cuda' inside a Ray worker that was given a GPU; None (the model's own device) elsewhere."""
    try:
        import ray
    except ImportError:
        return None
    return "cuda" if ray.is_initialized() and ray.get_gpu_ids() else None


def connect_ray(cfg: BackendConfig) -> bool:
    """Connect this process to Ray (joining a cluster, or starting a local instance); True
    when it was not connected before, and so must disconnect after."""
    try:
        import ray
    except ImportError as err:
        raise RuntimeError(
            "backend 'ray' needs the optional package ray: pip install 'jepa-shield[cluster]'"
        ) from err
    if ray.is_initialized():
        return False
    env = {
        k: v for k, v in os.environ.items() if k in FORWARDED_ENV or k.startswith(FORWARDED_PREFIX)
    }
    address = cfg.address or os.environ.get("RAY_ADDRESS")
    if address:
        # The cluster's nodes may run another copy of this package, or none: ship this one.
        package = str(Path(__file__).parent)
        ray.init(address=address, runtime_env={"py_modules": [package], "env_vars": env},
                 log_to_driver=False, configure_logging=False)  # fmt: skip
    else:
        # "local": a private instance even where another one runs on this machine.
        cpus = math.ceil(cfg.workers * cfg.cpus) if cfg.workers else None
        for attempt in (1, 2, 3):
            try:
                ray.init(address="local", num_cpus=cpus, include_dashboard=False,
                         log_to_driver=False, configure_logging=False,
                         runtime_env={"env_vars": env})  # fmt: skip
                break
            except Exception as err:
                # its raylet waits 15 s for its agents, a loaded machine misses it
                if attempt == 3 or "timed out during startup" not in str(err):
                    raise
                log.warning("the local Ray instance did not start (%s); again", err)
                ray.shutdown()
    return True


# Failures of the machine, not of the job: the job runs again elsewhere.
def _lost_errors() -> tuple[type[BaseException], ...]:
    from ray import exceptions as rx

    return (rx.RayActorError, rx.WorkerCrashedError, rx.NodeDiedError, rx.ObjectLostError,
            rx.OutOfMemoryError)  # fmt: skip


def _run_ray(
    jobs: Sequence[Any],
    setup: Callable[[], Any],
    work: Callable[[Any, Any], Any],
    cfg: BackendConfig,
    stats: RunStats,
    wants_gpu: Callable[[Any], bool],
) -> Iterator[tuple[int, Any]]:
    import ray

    connected = connect_ray(cfg)
    lost = _lost_errors()
    slots: dict[Any, bool] = {}  # actor -> whether it is placed and idle
    shape: dict[Any, bool] = {}  # actor -> whether it holds a GPU
    try:
        have = ray.cluster_resources()
        gpus = cfg.gpus if cfg.gpus and have.get("GPU", 0.0) >= cfg.gpus else 0.0
        if cfg.gpus and not gpus:
            log.info("the Ray cluster has no GPU: world-model jobs run on CPUs")
        n = cfg.workers or max(1, int(have.get("CPU", 1.0) // cfg.cpus))
        opts: dict[str, Any] = {"num_cpus": cfg.cpus, "max_restarts": 0, "max_task_retries": 0}
        if cfg.memory_gb:
            opts["memory"] = int(cfg.memory_gb * 2**30)
        actor_cls: Any = ray.remote(RayWorker)
        needs = [bool(gpus) and wants_gpu(job) for job in jobs]
        todo: deque[int] = deque(range(len(jobs)))
        retry = _Retry(todo, cfg, stats)
        pending: dict[Any, tuple[Any, int | None]] = {}  # ref -> (actor, job index; None: probe)
        left, failed_starts = len(jobs), 0
        while left:
            running = [i for _, i in pending.values() if i is not None]
            for g in (False, True):  # actors for the jobs still to run, up to n of each shape
                want = min(n, sum(needs[i] == g for i in (*todo, *running)))
                for _ in range(want - sum(h == g for h in shape.values())):
                    actor = actor_cls.options(**opts, num_gpus=gpus if g else 0).remote(setup, work)
                    shape[actor], slots[actor] = g, False
                    pending[actor.ready.remote()] = (actor, None)
            for actor in [a for a, idle in slots.items() if idle]:
                i = next((i for i in todo if needs[i] == shape[actor]), None)
                if i is None:  # no work of its shape left: free its resources for the others
                    ray.kill(actor)
                    del slots[actor], shape[actor]
                    continue
                todo.remove(i)
                slots[actor] = False
                pending[actor.run.remote(jobs[i])] = (actor, i)
            done, _ = ray.wait(list(pending), num_returns=1)
            actor, i = pending.pop(done[0])
            try:
                value = ray.get(done[0])
            except lost as err:
                ray.kill(actor)
                del slots[actor], shape[actor]
                if i is None:  # an actor that never started
                    stats.workers_lost += 1
                    failed_starts += 1
                    if failed_starts > (cfg.retries + 1) * n:
                        raise WorkerLost(
                            f"{failed_starts} Ray workers died before their first job"
                        ) from err
                else:
                    retry(i, type(err).__name__)
                continue
            except ray.exceptions.RayTaskError as err:
                raise RuntimeError(f"job {i} failed in a Ray worker:\n{err}") from err
            slots[actor] = True
            if i is None:
                failed_starts = 0
            else:
                left -= 1
                yield i, value
    finally:
        for actor in slots:
            ray.kill(actor)
        if connected:
            ray.shutdown()
