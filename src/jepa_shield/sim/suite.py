"""Task suites and the fixed episode list every configuration is evaluated on.

An episode is identified by (suite, task, index); its `seed` is derived from those and the
suite seed alone, and it fixes the initial state (object and goal positions, sampled from the
task's own reset distribution by `initial_state_vector`). Two configurations given the same
`episodes(...)` list therefore run on identical scenes, which is what paired statistics
(McNemar) need.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Meta-World v3 task names without the "-v3" suffix. The four wall tasks give the collision
# class its positives; the other six cover grasping, articulated objects and insertion.
SUITES: dict[str, tuple[str, ...]] = {
    "mw10": (
        "reach-wall",
        "push-wall",
        "pick-place-wall",
        "button-press-wall",
        "pick-place",
        "door-open",
        "drawer-open",
        "window-open",
        "peg-insert-side",
        "button-press",
    ),
    # A small suite for smoke tests and quick demos.
    "mw-wall": ("reach-wall", "push-wall", "pick-place-wall", "button-press-wall"),
}
# mw10 with seeded obstacles beside the nominal path of every episode (sim/clutter.py): scenes
# where some candidates collide and others do not, so that screening can matter.
SUITES["mw10-clutter"] = SUITES["mw10"]
CLUTTER_SUITES: frozenset[str] = frozenset({"mw10-clutter"})
# robosuite suites (sim/robosuite_env.py): one robot each, robosuite's Lift and Lift with a wall
# between the tool's start and the cube. The suite name fixes the robot.
ROBOSUITE_SUITE_ROBOT: dict[str, str] = {"rs-panda": "Panda", "rs-ur5e": "UR5e", "rs-omron": "PandaOmron"}
for _suite in ROBOSUITE_SUITE_ROBOT:
    SUITES[_suite] = ("lift", "lift-obstacle")


@dataclass(frozen=True)
class EpisodeSpec:
    """One evaluation episode: the task, its index within the task, and its seed."""

    suite: str
    task: str  # Meta-World name without "-v3", e.g. "push-wall"
    index: int  # episode index within the task
    seed: int  # fixes the initial state and any randomness of the episode

    @property
    def env_name(self) -> str:
        return f"{self.task}-v3"


def episode_seed(task: str, index: int, seed: int = 0) -> int:
    """A 32-bit seed from (task, index, suite seed), independent of the suite's task order."""
    task_key = [ord(c) for c in task]
    ss = np.random.SeedSequence([seed, index, *task_key])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def episodes(suite: str, n: int, seed: int = 0) -> list[EpisodeSpec]:
    """The first `n` episodes of `suite`, interleaved over its tasks (deterministic).

    Episode i is task i mod T, index i div T, so every prefix is balanced across tasks and
    `episodes(s, n)` is a prefix of `episodes(s, m)` for n <= m.
    """
    if suite not in SUITES:
        raise KeyError(f"unknown suite {suite!r}; known: {sorted(SUITES)}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    tasks = SUITES[suite]
    out = []
    for i in range(n):
        task, index = tasks[i % len(tasks)], i // len(tasks)
        out.append(EpisodeSpec(suite, task, index, episode_seed(task, index, seed)))
    return out


def task_episodes(suite: str, task: str, n: int, seed: int = 0) -> list[EpisodeSpec]:
    """The first `n` episodes of one task of `suite` (same seeds as in `episodes`)."""
    if task not in SUITES.get(suite, ()):
        raise KeyError(f"task {task!r} is not in suite {suite!r}")
    return [EpisodeSpec(suite, task, i, episode_seed(task, i, seed)) for i in range(n)]


def initial_state_vector(
    low: np.ndarray, high: np.ndarray, seed: int, min_xy_separation_m: float = 0.15
) -> np.ndarray:
    """The task's reset vector (object and goal positions) for an episode seed.

    `low`/`high` are the task's own reset box (Meta-World's `_random_reset_space`), so the
    episode distribution is the benchmark's; only the draw is pinned to the seed. Six-element
    vectors are (object xyz, goal xyz): Meta-World's resets loop forever on a frozen vector whose
    halves are closer than 0.15 m (0.1 m for peg-insert-side) in xy, so such draws are rejected
    here, as the benchmark's own resampling would.
    """
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        v = rng.uniform(low, high).astype(np.float64)
        if v.size != 6 or np.linalg.norm(v[:2] - v[3:5]) >= min_xy_separation_m:
            return v
    raise RuntimeError("no initial state with the required object-goal separation")
