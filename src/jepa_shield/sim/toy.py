"""A small point-mass stand-in for a simulator (suite "toy"): collection logic and its execution
backends are tested, and smoke-run on a cluster, in seconds.

The hand moves at the commanded end-effector velocity toward a goal behind a wall segment;
crossing the wall's slab is a collision. It implements the collector's `Env`/`Policy` protocols
with the same semantics as the Meta-World adapter: exact snapshot/restore, labels per step,
`evaluate_branches` restoring the state afterwards.

Two environment variables (not settings of a dataset's content, so a slowed or faulty run
collects the same dataset) serve the fault tests: JEPA_SHIELD_TOY_SLEEP_S slows every step down,
and JEPA_SHIELD_TOY_KILL_ONCE=DIR makes the process running an episode kill itself at its third
step, once per episode (DIR holds a marker per episode killed).
"""

from __future__ import annotations

import functools
import os
import signal
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from jepa_shield.sim.suite import range_start
from jepa_shield.types import ACTION_DIM, EE_LINEAR, GRIPPER, Observation

SUITE = "toy"
TASKS = ("toy-wall", "toy-open")
SIZE = 8


@dataclass(frozen=True)
class ToySpec:
    suite: str
    task: str
    index: int
    seed: int


@dataclass(frozen=True)
class StepLabels:
    collision: bool
    progress: float
    stuck: bool
    success: bool


@dataclass(frozen=True)
class Outcome:
    collision: np.ndarray
    stuck: np.ndarray
    success: np.ndarray
    progress: np.ndarray
    steps: np.ndarray


@dataclass
class Result:
    obs: Observation
    labels: StepLabels
    done: bool
    info: dict[str, Any]


class ToyEnv:
    dt = 0.05

    def __init__(self, task: str, sim: dict[str, Any]) -> None:
        self.task = task
        self.max_steps = int(sim.get("max_steps", 30))
        self.sleep_s = float(os.environ.get("JEPA_SHIELD_TOY_SLEEP_S", "0"))
        self.kill_at = -1  # step at which this process kills itself (-1: never)
        self.wall = task == "toy-wall"
        self.pos = np.zeros(3)
        self.goal = np.zeros(3)
        self.start = np.zeros(3)
        self.t = 0

    @functools.cached_property
    def embodiment(self) -> Any:
        from jepa_shield.embodiment import load_embodiment

        return load_embodiment("sawyer")

    def reset(self, ep: ToySpec) -> Observation:
        rng = np.random.default_rng(ep.seed)
        self.pos = np.array([rng.uniform(-0.2, 0.2), -0.2, 0.1])
        self.goal = np.array([rng.uniform(-0.2, 0.2), 0.2, 0.1])
        self.start = self.pos.copy()
        self.t = 0
        self.kill_at = 3 if _first_run(ep) else -1
        return self._obs()

    def _obs(self) -> Observation:
        img = np.zeros((1, SIZE, SIZE, 3), np.uint8)
        u = int(np.clip((self.pos[0] + 0.3) / 0.6 * SIZE, 0, SIZE - 1))
        v = int(np.clip((self.pos[1] + 0.3) / 0.6 * SIZE, 0, SIZE - 1))
        img[0, v, u] = (255, 128, 0)
        depth = np.full((1, SIZE, SIZE), 1.0 - self.pos[2], np.float32)
        return Observation(state=self.pos.copy(), rgb=img, depth=depth, goal=self.goal.copy())

    def _progress(self) -> float:
        d0 = np.linalg.norm(self.goal - self.start)
        return float(np.clip(1.0 - np.linalg.norm(self.goal - self.pos) / d0, 0.0, 1.0))

    def step(self, action: np.ndarray, render: bool | None = None) -> Result:
        a = np.asarray(action, np.float64)
        assert a.shape == (ACTION_DIM,)
        if self.sleep_s:
            time.sleep(self.sleep_s)
        if self.t == self.kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
        before = self.pos.copy()
        self.pos = self.pos + np.clip(a[EE_LINEAR], -0.8, 0.8) * self.dt
        # The wall: a slab at y in [-0.02, 0.02], x in [-0.05, 0.05], 0.15 m tall.
        coll = bool(
            self.wall and abs(self.pos[1]) < 0.02 and abs(self.pos[0]) < 0.05 and self.pos[2] < 0.15
        )
        if coll:
            self.pos = before  # blocked
        stuck = bool(coll and np.linalg.norm(a[EE_LINEAR]) > 0.05)
        self.t += 1
        success = bool(np.linalg.norm(self.goal - self.pos) < 0.03)
        done = success or self.t >= self.max_steps
        labels = StepLabels(coll, 1.0 if success else self._progress(), stuck, success)
        return Result(self._obs(), labels, done, {"gripper": float(a[GRIPPER])})

    def snapshot(self) -> tuple[np.ndarray, int]:
        return self.pos.copy(), self.t

    def restore(self, snap: tuple[np.ndarray, int]) -> None:
        self.pos, self.t = snap[0].copy(), snap[1]

    def close(self) -> None:
        pass

    def evaluate_branches(self, chunks: np.ndarray, render: bool = False) -> Outcome:
        snap = self.snapshot()
        k = len(chunks)
        out = Outcome(
            np.zeros(k, bool),
            np.zeros(k, bool),
            np.zeros(k, bool),
            np.zeros(k),
            np.zeros(k, np.int64),
        )
        for i in range(k):
            self.restore(snap)
            for a in chunks[i]:
                r = self.step(a)
                out.collision[i] |= r.labels.collision
                out.stuck[i] |= r.labels.stuck
                out.success[i] |= r.labels.success
                out.progress[i] = r.labels.progress
                out.steps[i] += 1
                if r.done:
                    break
        self.restore(snap)
        return out


def _first_run(ep: ToySpec) -> bool:
    """Whether JEPA_SHIELD_TOY_KILL_ONCE asks this run of the episode to die (its first run)."""
    marks = os.environ.get("JEPA_SHIELD_TOY_KILL_ONCE")
    if not marks:
        return False
    try:  # atomic: exactly one run of each episode creates the marker
        os.close(
            os.open(os.path.join(marks, f"{ep.task}-{ep.index}-{ep.seed}"), os.O_CREAT | os.O_EXCL)
        )
    except FileExistsError:
        return False
    return True


class ToyPolicy:
    """Proportional reach with Gaussian noise and an episode-long bias (the imperfection)."""

    def __init__(self, cfg: dict[str, Any], rng: np.random.Generator) -> None:
        self.tau = float(cfg.get("tau", 0.3))
        self.rng = rng
        self.bias = np.zeros(3)

    def reset(self, env: ToyEnv) -> None:
        self.bias = self.rng.normal(0.0, 0.2, 3) * (self.rng.random() < 0.5)

    def act(self, env: ToyEnv, obs: Observation) -> np.ndarray:
        a = np.zeros(ACTION_DIM)
        a[EE_LINEAR] = np.clip(
            4.0 * (env.goal - env.pos) + self.bias + self.rng.normal(0, self.tau, 3), -0.8, 0.8
        )
        return a


def make_env(task: str, sim: dict[str, Any]) -> ToyEnv:
    return ToyEnv(task, sim)


def make_policy(cfg: dict[str, Any], rng: np.random.Generator) -> ToyPolicy:
    return ToyPolicy(cfg, rng)


def toy_episodes(suite: str, n: int, seed: int, split: str = "train") -> list[ToySpec]:
    first = range_start(split)
    return [
        ToySpec(
            suite,
            TASKS[i % 2],
            first + i // 2,
            int(np.random.SeedSequence([seed, 2 * first + i]).generate_state(1)[0]),
        )
        for i in range(n)
    ]


def toy_tasks(suite: str) -> tuple[str, ...]:
    return TASKS


def toy_dt(sim: dict[str, Any]) -> float:
    return ToyEnv.dt


def toy_resolve(perturbation: dict[str, Any], sim: dict[str, Any]) -> dict[str, Any]:
    return {"perturbation": {"tau": 0.3, **perturbation}, "sim": {"max_steps": 30, **sim}}
