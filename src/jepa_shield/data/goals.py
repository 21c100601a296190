"""B7's goal images: the success frames of a model's own training episodes.

V-JEPA 2-AC plans towards a goal image. An evaluation episode's own goal image would need its
future (the simulator's expert run to the end), so B7 takes it from the data it was trained on:
for each task, every successful episode of the training split, at its first success step. At
evaluation the episode's goal is the one whose initial state is nearest to the episode's own
initial observation (what the robot sees anyway), so a goal shows the same task in a similar
scene, never the evaluated one: goals come from the `train` episode range only (sim/suite.py),
which no evaluation draws from.

The bank lives in the model's run directory (`goals.npz` + `goals.json`, with a checksum of the
arrays that `load` verifies).
"""

from __future__ import annotations

import hashlib
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jepa_shield.data.episode import DatasetError, Episode
from jepa_shield.types import Observation

FILES = ("goals.npz", "goals.json")


@dataclass(frozen=True)
class Goal:
    source: dict[str, Any]  # dataset, episode, task, seed, per-task index, success step
    initial: np.ndarray  # [d_s] the episode's first state: what a goal is matched by
    obs: Observation  # the success step: state [d_s], rgb [T_c, S, S, 3] | None, goal [d_g] | None


def success_goal(ep: Episode, t: int, camera: str | None, context: int) -> Observation:
    """The observation at step `t` of the episode, with the `context` frames up to it."""
    rgb = None
    if ep.images:
        frames = ep.images[camera or next(iter(ep.images))]  # [T, S, S, 3]
        rgb = frames[max(0, t - context + 1): t + 1]
        rgb = np.concatenate([np.repeat(rgb[:1], context - len(rgb), axis=0), rgb])
    goal = ep.goal[t] if ep.goal is not None else None
    return Observation(state=ep.state[t], rgb=rgb, goal=goal)


def collect_goals(data_dirs: list[str | Path], split_seed: int = 0, camera: str | None = None,
                  context: int = 2) -> list[Goal]:
    """Every successful train-split episode of the datasets; refuses an episode outside the
    `train` range, so no goal can be a scene an evaluation range holds."""
    from jepa_shield.data.lerobot import DatasetReader
    from jepa_shield.data.windows import split_episodes
    from jepa_shield.sim.suite import range_of

    goals = []
    for d in data_dirs:
        reader = DatasetReader(d)
        committed = reader.episode_indices
        for p in split_episodes(len(committed), split_seed)["train"]:
            e = committed[p]
            if not reader.meta(e).get("success"):
                continue
            ep = reader.load_episode(e, candidates=False, depth=False)
            index = int(ep.config.get("task_episode", -1))
            if index < 0 or range_of(index) != "train":
                raise DatasetError(f"{d}: episode {e} (per-task index {index}) is not from the "
                                   "'train' range: it cannot supply a goal image")  # fmt: skip
            t = int(np.flatnonzero(ep.success)[0])  # the first success step
            source = {"dataset": str(d), "episode": e, "task": ep.task, "seed": ep.seed,
                      "index": index, "step": t}  # fmt: skip
            obs = success_goal(ep, t, camera, context)
            goals.append(Goal(source, ep.state[0].astype(np.float32), obs))
    return goals


def _arrays(goals: list[Goal]) -> dict[str, np.ndarray]:
    out = {}
    for i, g in enumerate(goals):
        out[f"{i}/initial"] = g.initial
        out[f"{i}/state"] = np.asarray(g.obs.state, np.float32)
        if g.obs.rgb is not None:
            out[f"{i}/rgb"] = g.obs.rgb
        if g.obs.goal is not None:
            out[f"{i}/goal"] = np.asarray(g.obs.goal, np.float32)
    return out


def save(run_dir: str | Path, goals: list[Goal]) -> None:
    buf = io.BytesIO()
    savez: Any = np.savez_compressed  # numpy's stub types **arrays as its own keywords
    savez(buf, **_arrays(goals))
    data = buf.getvalue()
    (Path(run_dir) / FILES[0]).write_bytes(data)
    meta = {"sha256": hashlib.sha256(data).hexdigest(), "goals": [g.source for g in goals]}
    (Path(run_dir) / FILES[1]).write_text(json.dumps(meta, indent=1))


class GoalBank:
    """Per task, the training episodes' success observations; `goal_for` picks one."""

    def __init__(self, goals: list[Goal]) -> None:
        self.by_task: dict[str, list[Goal]] = {}
        for g in goals:
            self.by_task.setdefault(g.source["task"], []).append(g)

    @classmethod
    def load(cls, run_dir: str | Path) -> GoalBank:
        npz, meta_path = (Path(run_dir) / f for f in FILES)
        if not npz.exists() or not meta_path.exists():
            raise DatasetError(f"{run_dir}: no goal bank ({', '.join(FILES)}): train B7's model "
                               "with `jepa-shield train-b7`")  # fmt: skip
        data, meta = npz.read_bytes(), json.loads(meta_path.read_text())
        if hashlib.sha256(data).hexdigest() != meta["sha256"]:
            raise DatasetError(f"{npz}: checksum mismatch (changed since it was written)")
        arr = np.load(io.BytesIO(data))
        goals = []
        for i, source in enumerate(meta["goals"]):
            def get(key: str, i: int = i) -> np.ndarray | None:
                return arr[f"{i}/{key}"] if f"{i}/{key}" in arr.files else None
            obs = Observation(state=arr[f"{i}/state"], rgb=get("rgb"), goal=get("goal"))
            goals.append(Goal(source, arr[f"{i}/initial"], obs))
        return cls(goals)

    def goal_for(self, task: str, initial_state: np.ndarray) -> Goal | None:
        """The success observation of the training episode of `task` whose initial state is
        nearest (L2) to `initial_state`; None when no training episode of it succeeded."""
        cands = self.by_task.get(task, [])
        if not cands:
            return None
        s = np.asarray(initial_state, np.float32)
        dist = [float(np.linalg.norm(g.initial - s)) if g.initial.shape == s.shape else np.inf
                for g in cands]  # fmt: skip
        return cands[int(np.argmin(dist))]

    def describe(self) -> str:
        n = sum(len(v) for v in self.by_task.values())
        return (f"{n} success frames of training-range episodes over {len(self.by_task)} tasks "
                "(per episode: the one whose initial state is nearest)")
