"""Task suites and the fixed episode list every configuration is evaluated on.

An episode is identified by (suite, task, index); its `seed` is derived from those and the
suite seed alone, and it fixes the initial state (object and goal positions, sampled from the
task's own reset distribution by `initial_state_vector`). Two configurations given the same
`episodes(...)` list therefore run on identical scenes, which is what paired statistics
(McNemar) need.

Every purpose draws its episodes from its own range of per-task indices (`EPISODE_RANGES`):
collection for training (whose dataset is split into train/val/calib/test episodes), a separate
calibration set, tuning (shield, ladder, J's weights) and closed-loop evaluation. Index i of one
range is never index j of another, so no evaluation scene is a training scene by construction;
`data/provenance.py` checks it again on the episodes a model actually saw.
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
ROBOSUITE_SUITE_ROBOT: dict[str, str] = {
    "rs-panda": "Panda",
    "rs-ur5e": "UR5e",
    "rs-omron": "PandaOmron",
}
for _suite in ROBOSUITE_SUITE_ROBOT:
    SUITES[_suite] = ("lift", "lift-obstacle")
# LIBERO-Long (sim/libero_env.py, its own environment: docs/libero.md): LIBERO's libero_10 task
# names in its benchmark order. An episode starts from one of the task's 50 shipped initial
# states (`libero_state`).
LIBERO_SUITES: dict[str, str] = {"libero-10": "libero_10"}  # suite -> LIBERO benchmark
SUITES["libero-10"] = (
    "LIVING_ROOM_SCENE2_put_both_the_alphabet_soup_and_the_tomato_sauce_in_the_basket",
    "LIVING_ROOM_SCENE2_put_both_the_cream_cheese_box_and_the_butter_in_the_basket",
    "KITCHEN_SCENE3_turn_on_the_stove_and_put_the_moka_pot_on_it",
    "KITCHEN_SCENE4_put_the_black_bowl_in_the_bottom_drawer_of_the_cabinet_and_close_it",
    "LIVING_ROOM_SCENE5_put_the_white_mug_on_the_left_plate_and_put_the_yellow_and_white_mug_on_the_right_plate",
    "STUDY_SCENE1_pick_up_the_book_and_place_it_in_the_back_compartment_of_the_caddy",
    "LIVING_ROOM_SCENE6_put_the_white_mug_on_the_plate_and_put_the_chocolate_pudding_to_the_right_of_the_plate",
    "LIVING_ROOM_SCENE1_put_both_the_alphabet_soup_and_the_cream_cheese_box_in_the_basket",
    "KITCHEN_SCENE8_put_both_moka_pots_on_the_stove",
    "KITCHEN_SCENE6_put_the_yellow_and_white_mug_in_the_microwave_and_close_it",
)


RANGE_SIZE = 100_000  # per-task indices per purpose
EPISODE_RANGES: dict[str, int] = {"train": 0, "calibrate": 1, "tune": 2, "eval": 3}
# A LIBERO task ships 50 initial states and no generator of more, so each purpose gets its own
# block of them, [first, end): index i of range r is state first_r + (i - range_start(r)).
LIBERO_STATES = 50
LIBERO_STATE_RANGES: dict[str, tuple[int, int]] = {
    "train": (0, 25), "calibrate": (25, 33), "tune": (33, 38), "eval": (38, 50)}


def range_start(name: str) -> int:
    """The first per-task index of a named episode range."""
    if name not in EPISODE_RANGES:
        raise KeyError(f"unknown episode range {name!r}; known: {list(EPISODE_RANGES)}")
    return EPISODE_RANGES[name] * RANGE_SIZE


def range_of(index: int) -> str:
    """The named range a per-task episode index belongs to."""
    for name, k in EPISODE_RANGES.items():
        if k * RANGE_SIZE <= index < (k + 1) * RANGE_SIZE:
            return name
    raise ValueError(f"episode index {index} is outside every named range")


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


def episodes(suite: str, n: int, seed: int = 0, split: str = "train") -> list[EpisodeSpec]:
    """The first `n` episodes of range `split` of `suite`, interleaved over its tasks.

    Episode i is task i mod T, index range_start(split) + i div T, so every prefix is balanced
    across tasks and `episodes(s, n)` is a prefix of `episodes(s, m)` for n <= m.
    """
    if suite not in SUITES:
        raise KeyError(f"unknown suite {suite!r}; known: {sorted(SUITES)}")
    if not 0 <= n <= RANGE_SIZE * len(SUITES[suite]):
        raise ValueError(f"n must be in [0, {RANGE_SIZE} x tasks], got {n}")
    tasks, first = SUITES[suite], range_start(split)
    out = []
    for i in range(n):
        task, index = tasks[i % len(tasks)], first + i // len(tasks)
        out.append(EpisodeSpec(suite, task, index, _seed(suite, task, index, seed)))
    return out


def libero_state(index: int) -> int:
    """The shipped initial state a LIBERO episode index starts from (its range's own block)."""
    name = range_of(index)
    first, end = LIBERO_STATE_RANGES[name]
    state = first + index - range_start(name)
    if state >= end:
        raise ValueError(
            f"episode index {index}: range {name!r} holds LIBERO states "
            f"{first}..{end - 1} ({end - first} per task), this asks for state {state}"
        )
    return state


def libero_episode(suite: str, task: str, state: int) -> EpisodeSpec:
    """The episode of `task` that starts from shipped state `state` (in the range holding it)."""
    for name, (first, end) in LIBERO_STATE_RANGES.items():
        if first <= state < end:
            index = range_start(name) + state - first
            return EpisodeSpec(suite, task, index, _seed(suite, task, index, 0))
    raise ValueError(f"LIBERO state {state} is outside 0..{LIBERO_STATES - 1}")


def _seed(suite: str, task: str, index: int, seed: int) -> int:
    """The episode seed. A LIBERO scene is its shipped state, so its seed comes from the state
    alone (not the suite seed): one scene, one seed, as `data/provenance.py` identifies them."""
    if suite in LIBERO_SUITES:
        return episode_seed(task, libero_state(index))
    return episode_seed(task, index, seed)


def task_episodes(
    suite: str, task: str, n: int, seed: int = 0, split: str = "train"
) -> list[EpisodeSpec]:
    """The first `n` episodes of one task of `suite` in range `split` (seeds as in `episodes`)."""
    if task not in SUITES.get(suite, ()):
        raise KeyError(f"task {task!r} is not in suite {suite!r}")
    first = range_start(split)
    return [
        EpisodeSpec(suite, task, i, _seed(suite, task, i, seed)) for i in range(first, first + n)
    ]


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
