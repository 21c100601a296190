"""Trajectory collection: the imperfect base policy in the simulator, with candidate sets.

Per episode the base policy (scripted expert plus perturbations) runs to the end; every step
records the frame, proprioception, goal, the executed action and the step's labels. Every
`candidate_every` steps the simulator is snapshotted and a candidate set of K chunks of H steps
is recorded together with each chunk's realised outcome, obtained by restoring the snapshot and
executing it (collision, progress, success, stuck within the horizon). The main trajectory is
not disturbed by this: the snapshot is restored and the policy that proposes is a copy.

An episode is a pure function of its episode seed (never of the worker that ran it or of what
that worker ran before), so a dataset is the same for any number of workers and across resumes.
Episodes are committed by the one writer in the main process (see `data/lerobot.py` for why a kill
at any instant leaves a loadable dataset); `resume=True` skips the committed episode indices.
"""

from __future__ import annotations

import copy
import logging
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, is_dataclass
from functools import partial
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np

from jepa_shield.backend import BackendConfig, RunStats
from jepa_shield.backend import run as run_jobs
from jepa_shield.config import CANDIDATE_HORIZON_S, config
from jepa_shield.data.episode import CandidateSets, DatasetError, Episode
from jepa_shield.data.lerobot import DatasetInfo, DatasetWriter
from jepa_shield.propose.base_policy import ImperfectExpert, PerturbationConfig
from jepa_shield.sim import registry as sim_registry
from jepa_shield.sim import toy
from jepa_shield.sim.env import Env
from jepa_shield.types import ACTION_DIM, EE_LINEAR, Observation

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# What the collector needs: a simulator family (sim.registry) and a base policy (propose/);
# tests plug in a small stand-in for both.
# --------------------------------------------------------------------------------------------
class BasePolicy(Protocol):
    """The policy whose episodes are recorded (reads the simulator's privileged state)."""

    def reset(self, env: Any) -> None: ...
    def act(self, env: Any, obs: Observation) -> np.ndarray: ...


class Spec(Protocol):
    @property
    def task(self) -> str: ...
    @property
    def index(self) -> int: ...
    @property
    def seed(self) -> int: ...


@dataclass(frozen=True)
class Simulator:
    """A simulator family plus the base policy that runs in it; module-level functions, so
    workers can unpickle them."""

    make_env: Callable[[str, dict[str, Any]], Env]  # (task, sim settings) -> env
    make_policy: Callable[[dict[str, Any], np.random.Generator], BasePolicy]  # (perturbation, rng)
    episodes: Callable[[str, int, int, str], Sequence[Spec]]  # (suite, n, seed, range) -> specs
    tasks: Callable[[str], tuple[str, ...]]  # suite -> task names
    robot_type: str
    dt: Callable[[dict[str, Any]], float]  # sim settings -> control period, s
    # (perturbation, sim) settings -> the same with every default filled in, so that a resume
    # notices a changed default as well as a changed flag.
    resolve: Callable[[dict[str, Any], dict[str, Any]], dict[str, Any]] | None = None


def expert_policy(perturbation: dict[str, Any], rng: np.random.Generator) -> BasePolicy:
    """The imperfect base policy: the simulator's scripted expert plus perturbations."""
    return ImperfectExpert(PerturbationConfig(**perturbation), rng)


def _resolve(sim_resolve: Callable[[dict[str, Any]], dict[str, Any]], perturbation: dict[str, Any],
             sim: dict[str, Any]) -> dict[str, Any]:
    return {"perturbation": asdict(PerturbationConfig(**perturbation)), "sim": sim_resolve(sim)}


def simulator_for(suite: str) -> Simulator:
    """The simulator that runs `suite` (sim.registry) with the imperfect expert as base policy;
    suite "toy" is the point-mass stand-in of sim/toy.py with its own policy."""
    if suite == toy.SUITE:
        return TOY
    try:
        fam = sim_registry.simulator_for(suite)
    except KeyError as err:
        raise DatasetError(str(err.args[0])) from err
    return Simulator(fam.make_env, expert_policy, fam.episodes, fam.tasks, fam.robot_type, fam.dt,
                     partial(_resolve, fam.resolve))


TOY = Simulator(
    toy.make_env,
    toy.make_policy,
    toy.toy_episodes,
    toy.toy_tasks,
    "sawyer",
    toy.toy_dt,
    toy.toy_resolve,
)


# --------------------------------------------------------------------------------------------
# Configuration.
# --------------------------------------------------------------------------------------------
@config
class CandidateConfig:
    """How a candidate set is drawn around the base policy's nominal chunk.

    Candidate 0 is the nominal chunk (a copy of the base policy run H steps ahead on the
    snapshot). "noise": candidates 1..K-1 add to its end-effector velocity a constant offset
    N(0, bias_mps) and AR(1)-smoothed noise N(0, noise_mps) (correlation `smooth`), clipped to
    the speed limit. "rollouts": candidates 1..K-1 are further rollouts of copies of the base
    policy with fresh random streams (its own temperature and perturbations). "sampler": the
    proposer's `PolicySampler` around the nominal chunk (noise of `sampler_tau` x each channel's
    velocity limit, projected into the embodiment's control space), as at deployment.
    """

    mode: Literal["noise", "rollouts", "sampler"] = "noise"
    bias_mps: float = 0.15
    noise_mps: float = 0.2
    smooth: float = 0.8
    max_speed_mps: float = 0.8  # Meta-World's |a| = 1 end-effector speed
    sampler_tau: float = 0.3

    def validate(self) -> None:
        if self.mode not in ("noise", "rollouts", "sampler"):
            raise DatasetError(
                f"CandidateConfig.mode: 'noise', 'rollouts' or 'sampler', got {self.mode!r}"
            )
        if min(self.bias_mps, self.noise_mps, self.max_speed_mps) < 0 or not (0 <= self.smooth < 1):
            raise DatasetError(f"CandidateConfig: bad values {self}")


@config
class CollectConfig:
    """Everything that determines the dataset's content (workers and backend do not)."""

    suite: str = "mw10"
    episodes: int = 20
    seed: int = 0
    split: str = "train"  # the named episode range (sim/suite.py EPISODE_RANGES) drawn from
    candidate_every: int = 20  # control steps between candidate sets; 0: no candidate sets
    k: int = 16
    horizon_s: float = CANDIDATE_HORIZON_S  # shared with level 4 (config.py)
    max_steps: int | None = None  # cap on control steps per episode; None: the env's limit
    perturbation: dict[str, Any] = field(default_factory=dict)  # PerturbationConfig fields
    sim: dict[str, Any] = field(default_factory=lambda: {"context_frames": 1})  # SimConfig fields
    candidates: CandidateConfig = field(default_factory=CandidateConfig)

    def validate(self) -> None:
        if self.episodes < 0 or self.candidate_every < 0 or self.k < 1 or self.horizon_s <= 0 or (
            self.max_steps is not None and self.max_steps < 1
        ):
            raise DatasetError(f"CollectConfig: bad values {self}")
        self.candidates.validate()

    def content(self) -> dict[str, Any]:
        """The settings a resumed run must share with the original (not the episode count)."""
        d = asdict(self)
        d.pop("episodes")
        return d


@dataclass
class EpisodeTiming:
    seconds: float
    policy_steps: int  # control steps of the recorded trajectory
    branch_steps: int  # control steps spent proposing and labelling candidates
    n_candidates: int  # candidates labelled (sets x K)
    branch_seconds: float


@dataclass
class CollectReport:
    out: Path
    committed_now: list[int]
    total_episodes: int
    seconds: float
    policy_steps: int
    branch_steps: int
    success_rate: float
    collision_rate: float
    decision_relevance: dict[str, float | int]
    retried: list[int] = field(default_factory=list)  # episodes run again after their worker died


# --------------------------------------------------------------------------------------------
# One episode.
# --------------------------------------------------------------------------------------------
def _policy_copy(policy: BasePolicy, env: Env) -> BasePolicy:
    """A deep copy of the policy that shares the environment (never copies the simulator)."""
    return copy.deepcopy(policy, memo={id(env): env})


def _rollout(env: Env, policy: BasePolicy, obs: Observation, h: int) -> np.ndarray:
    """The policy's next H actions [H, A] from the current state, zeros after the episode ends."""
    chunk = np.zeros((h, ACTION_DIM))
    for i in range(h):
        chunk[i] = policy.act(env, obs)
        res = env.step(chunk[i], render=False)
        obs = res.obs
        if res.done:
            break
    return chunk


def _rollout_generators(policy: BasePolicy) -> list[str]:
    return [name for name, v in vars(policy).items() if isinstance(v, np.random.Generator)]


def propose_candidates(env: Env, policy: BasePolicy, obs: Observation, cfg: CollectConfig, h: int,
                       rng: np.random.Generator) -> np.ndarray:
    """K candidate chunks [K, H, A] around the base policy at the current (snapshotted) state."""
    c, k = cfg.candidates, cfg.k
    snap = env.snapshot()
    chunks = np.zeros((k, h, ACTION_DIM))
    try:
        chunks[0] = _rollout(env, _policy_copy(policy, env), obs, h)
        if c.mode == "rollouts":
            for i in range(1, k):
                env.restore(snap)
                branch = _policy_copy(policy, env)
                for name in _rollout_generators(branch):  # a fresh stream per candidate
                    setattr(branch, name, np.random.default_rng(rng.integers(2**63)))
                chunks[i] = _rollout(env, branch, obs, h)
        elif c.mode == "sampler":
            from jepa_shield.propose.policy import ZeroPolicy
            from jepa_shield.propose.sampler import PolicySampler, SamplerConfig

            sampler = PolicySampler(
                ZeroPolicy(), SamplerConfig(tau=c.sampler_tau, horizon=h, smoothing=c.smooth)
            )
            chunks = sampler.sample(chunks[0], env.embodiment, k, rng)  # [K, H, A]
        else:
            bias = rng.normal(0.0, c.bias_mps, size=(k - 1, 1, 3))  # [K-1, 1, 3]
            white = rng.normal(0.0, c.noise_mps, size=(k - 1, h, 3))  # [K-1, H, 3]
            noise = np.empty_like(white)
            noise[:, 0] = white[:, 0]
            scale = np.sqrt(1.0 - c.smooth**2)  # keeps the AR(1) marginal at noise_mps
            for j in range(1, h):
                noise[:, j] = c.smooth * noise[:, j - 1] + scale * white[:, j]
            chunks[1:] = chunks[0]
            chunks[1:, :, EE_LINEAR] += bias + noise
        chunks[:, :, EE_LINEAR] = np.clip(
            chunks[:, :, EE_LINEAR], -c.max_speed_mps, c.max_speed_mps
        )
    finally:
        env.restore(snap)
    return chunks


def collect_episode(env: Env, spec: Spec, episode_index: int, cfg: CollectConfig,
                    sim: Simulator, camera: str) -> tuple[Episode, EpisodeTiming]:
    """Run one episode of the base policy, with candidate sets every `candidate_every` steps."""
    t0 = time.perf_counter()
    seeds = np.random.SeedSequence(spec.seed).spawn(2)
    policy = sim.make_policy(cfg.perturbation, np.random.default_rng(seeds[0]))
    cand_rng = np.random.default_rng(seeds[1])
    h = max(1, round(cfg.horizon_s / env.dt))
    obs = env.reset(spec)
    policy.reset(env)
    steps = env.max_steps if cfg.max_steps is None else min(cfg.max_steps, env.max_steps)
    rec: dict[str, list[Any]] = {
        n: [] for n in ("state", "goal", "rgb", "depth", "action", "coll", "prog", "stuck", "succ")
    }
    sets: dict[str, list[Any]] = {
        n: [] for n in ("t", "actions", "collision", "progress", "success", "stuck", "steps")
    }
    branch_steps, branch_s = 0, 0.0
    for t in range(steps):
        rec["state"].append(np.asarray(obs.state, np.float32))
        rec["goal"].append(
            np.asarray(obs.goal if obs.goal is not None else np.zeros(0), np.float32)
        )
        if obs.rgb is not None:
            rec["rgb"].append(obs.rgb[-1])
        if obs.depth is not None:
            rec["depth"].append(obs.depth[-1].astype(np.float32))
        if cfg.candidate_every and t > 0 and t % cfg.candidate_every == 0:
            tb = time.perf_counter()
            chunks = propose_candidates(env, policy, obs, cfg, h, cand_rng)  # [K, H, A]
            out = env.evaluate_branches(chunks, render=False)
            for name in ("collision", "progress", "success", "stuck", "steps"):
                sets[name].append(np.asarray(getattr(out, name)))
            sets["t"].append(t)
            sets["actions"].append(chunks.astype(np.float32))
            branch_steps += (
                h
                + int(np.sum(out.steps))
                + (h * (cfg.k - 1) if cfg.candidates.mode == "rollouts" else 0)
            )
            branch_s += time.perf_counter() - tb
        action = np.asarray(policy.act(env, obs), np.float64)
        res = env.step(action)
        rec["action"].append(action.astype(np.float32))
        lab = res.labels
        rec["coll"].append(lab.collision)
        rec["prog"].append(lab.progress)
        rec["stuck"].append(lab.stuck)
        rec["succ"].append(lab.success)
        obs = res.obs
        if res.done:
            break
    n = len(rec["action"])
    candidates = None
    if cfg.candidate_every:
        candidates = CandidateSets.empty(cfg.k, h) if not sets["t"] else CandidateSets(
            frame_index=np.asarray(sets["t"], np.int64),
            actions=np.stack(sets["actions"]),
            collision=np.stack(sets["collision"]).astype(bool),
            progress=np.stack(sets["progress"]).astype(np.float32),
            success=np.stack(sets["success"]).astype(bool),
            stuck=np.stack(sets["stuck"]).astype(bool),
            steps=np.stack(sets["steps"]).astype(np.int64),
        )
    episode_cfg: dict[str, Any] = {
        "suite": cfg.suite, "task": spec.task, "task_episode": int(spec.index),
        "perturbation": cfg.perturbation, "dt_s": env.dt, "horizon_steps": h,
    }  # fmt: skip
    policy_cfg = getattr(policy, "cfg", None)  # the resolved perturbation settings
    if is_dataclass(policy_cfg) and not isinstance(policy_cfg, type):
        episode_cfg["perturbation"] = _jsonable(asdict(policy_cfg))
    sampled = getattr(policy, "episode_config", None)  # this episode's draws, if exposed
    if isinstance(sampled, dict):
        episode_cfg["policy"] = _jsonable(sampled)
    if obs.camera is not None:
        episode_cfg["camera"] = {
            "name": camera,
            "intrinsics": np.asarray(obs.camera.intrinsics).tolist(),
            "world_from_camera": np.asarray(obs.camera.world_from_camera).tolist(),
        }
    ep = Episode(
        episode_index=episode_index,
        task=spec.task,
        seed=int(spec.seed),
        state=np.stack(rec["state"][:n]),
        action=np.stack(rec["action"]),
        collision=np.asarray(rec["coll"], bool),
        progress=np.asarray(rec["prog"], np.float32),
        stuck=np.asarray(rec["stuck"], bool),
        success=np.asarray(rec["succ"], bool),
        images={camera: np.stack(rec["rgb"][:n])} if rec["rgb"] else {},
        depth=np.stack(rec["depth"][:n]) if rec["depth"] else None,
        goal=np.stack(rec["goal"][:n]) if rec["goal"] and rec["goal"][0].size else None,
        candidates=candidates,
        config=episode_cfg,
    )
    n_cand = (candidates.n_sets if candidates is not None else 0) * cfg.k
    return ep, EpisodeTiming(time.perf_counter() - t0, n, branch_steps, n_cand, branch_s)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


# --------------------------------------------------------------------------------------------
# Where episodes run: backend.py (this process, a process pool or Ray), each worker with its envs.
# --------------------------------------------------------------------------------------------
Job = tuple[int, Any]  # (dataset episode index, episode spec)


class _EnvCache:
    """One env per task, created on first use (creating a Meta-World env costs about 1 s)."""

    def __init__(self, sim: Simulator, cfg: CollectConfig) -> None:
        self.sim, self.cfg = sim, cfg
        self.envs: dict[str, Env] = {}

    def run(self, job: Job) -> tuple[Episode, EpisodeTiming]:
        index, spec = job
        env = self.envs.get(spec.task)
        if env is None:
            env = self.envs[spec.task] = self.sim.make_env(spec.task, self.cfg.sim)
        # The image key is the camera the env renders (its own default when the settings name none).
        camera = str(
            getattr(getattr(env, "cfg", None), "camera", self.cfg.sim.get("camera", "corner"))
        )
        return collect_episode(env, spec, index, self.cfg, self.sim, camera)


# --------------------------------------------------------------------------------------------
# The collection run.
# --------------------------------------------------------------------------------------------
def _open_dataset(out: Path, cfg: CollectConfig, sim: Simulator, resume: bool) -> DatasetWriter:
    content = cfg.content()
    if sim.resolve is not None:
        content["resolved"] = sim.resolve(cfg.perturbation, cfg.sim)
    if resume and (out / "meta" / "info.json").exists():
        writer = DatasetWriter(out, resume=True)
        have = writer.info.get("jepa_shield", {}).get("collection")
        if have != _jsonable(content):
            raise DatasetError(
                f"{out}: --resume with different collection settings (dataset: {have}, now: "
                f"{content})"
            )
        return writer
    info = DatasetInfo(
        fps=1.0 / sim.dt(cfg.sim),
        robot_type=sim.robot_type,
        tasks=sim.tasks(cfg.suite),
        depth_max_m=content.get("resolved", {}).get("sim", {}).get("max_depth_m"),
        extra={
            "collection": _jsonable(content),
            "embodiment": sim.robot_type,
            "row_convention": "row t: o_t, a_t, labels of the step t -> t+1",
        },
    )
    return DatasetWriter(out, info)


def collect(
    cfg: CollectConfig,
    out: str | Path,
    workers: int = 1,
    backend: Literal["process", "ray"] | BackendConfig = "process",
    resume: bool = False,
    sim: Simulator | None = None,
    progress: bool = False,
    episodes_per_commit: int = 1,
) -> CollectReport:
    """Collect `cfg.episodes` episodes into the dataset at `out` (resume: skip committed ones).

    workers <= 1 runs in this process; more use a spawn process pool, or Ray (`backend`; a
    BackendConfig also says where and with what resources), each worker owning its environments.
    Episodes are committed in index order as they finish; an episode whose worker died is run
    again (`CollectReport.retried`) and committed once.
    """
    cfg.validate()
    sim = sim or simulator_for(cfg.suite)
    # Mesa's llvmpipe renderer starts a thread per core by default; next to one collector per
    # core those threads only contend (measured: 64x64 frames 1.5x slower in wall time).
    # Workers inherit this.
    os.environ.setdefault("LP_NUM_THREADS", "1")
    out = Path(out)
    writer = _open_dataset(out, cfg, sim, resume)
    specs = sim.episodes(cfg.suite, cfg.episodes, cfg.seed, cfg.split)
    done = writer.committed
    jobs: list[Job] = [(i, s) for i, s in enumerate(specs) if i not in done]
    log.info("collecting %d episodes into %s (%d already committed)", len(jobs), out, len(done))
    where = (
        backend
        if isinstance(backend, BackendConfig)
        else BackendConfig(kind=backend, workers=workers)
    )
    stats = RunStats()
    stream = run_jobs(jobs, partial(_EnvCache, sim, cfg), _EnvCache.run, where, stats)
    t0 = time.perf_counter()
    report = CollectReport(out, [], 0, 0.0, 0, 0, float("nan"), float("nan"), {})
    # Workers finish out of order; episodes are committed in index order (lerobot finds an
    # episode by its row), so a finished episode waits here until those before it are done.
    finished: dict[int, Episode] = {}
    pending: list[Episode] = []
    with _progress_bar(progress, len(jobs)) as advance:
        for _, (ep, timing) in stream:
            finished[ep.episode_index] = ep
            report.policy_steps += timing.policy_steps
            report.branch_steps += timing.branch_steps
            while len(done) + len(pending) in finished:
                pending.append(finished.pop(len(done) + len(pending)))
            while (
                len(pending) >= episodes_per_commit
            ):  # files of one size: the same layout in any order
                batch, pending = pending[:episodes_per_commit], pending[episodes_per_commit:]
                writer.commit(batch)
                report.committed_now += [e.episode_index for e in batch]
                done = writer.committed
            advance(ep, timing)
        writer.commit(pending)
        report.committed_now += [e.episode_index for e in pending]
    if finished:
        raise DatasetError(
            f"episodes {sorted(finished)} finished, but not all episodes before them"
        )
    rows = writer.index_rows
    report.seconds = time.perf_counter() - t0
    report.total_episodes = len(rows)
    if rows:
        report.success_rate = float(np.mean([r["success"] for r in rows]))
        report.collision_rate = float(np.mean([r["collided"] for r in rows]))
    report.decision_relevance = writer.info["jepa_shield"].get("decision_relevance", {})
    report.retried = [jobs[i][0] for i in stats.retried]
    return report


class _progress_bar:
    """Progress over episodes (progress.RunProgress, or nothing), advanced with each finished
    one."""

    def __init__(self, enabled: bool, total: int) -> None:
        self.enabled, self.total = enabled, total
        self.stats = {"sets": 0, "mixed": 0}

    def __enter__(self) -> Callable[[Episode, EpisodeTiming], None]:
        from jepa_shield.progress import RunProgress

        self.bar = RunProgress("collect", self.total, "episodes", enabled=self.enabled).__enter__()
        return self._advance

    def _advance(self, ep: Episode, timing: EpisodeTiming) -> None:
        s = self.stats
        if ep.candidates is not None:
            s["sets"] += ep.candidates.n_sets
            s["mixed"] += int(ep.candidates.mixed().sum())
        mixed = s["mixed"] / s["sets"] if s["sets"] else float("nan")
        self.bar.advance(
            1, f"mixed sets {mixed:.0%}", success=ep.succeeded, collided=bool(ep.collision.any())
        )

    def __exit__(self, *exc: object) -> None:
        self.bar.__exit__(None, None, None)
