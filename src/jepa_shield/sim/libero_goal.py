"""Progress of a LIBERO episode from its BDDL goal: the goal's predicates, each with partial credit.

A libero_10 goal is a conjunction of predicates over objects, fixtures and their regions (sites):
`In obj region`, `On obj target`, `Turnon stove`, `Close drawer|door`. Each predicate is
evaluated by LIBERO's own `_eval_predicate`, the function its `_check_success` conjoins, so "all
predicates hold" is LIBERO's success. Progress is the mean over the predicates of

* 1 for a predicate that holds;
* for a spatial one (In, On) that does not: `partial` x (1 - d / d0), clipped to [0, partial],
  with d the distance from the object to its target (the region's site or the target body) now
  and d0 at the episode's start: carrying an object towards its place earns credit smoothly,
  dropping it short of the place keeps some, knocking it away loses it;
* for an articulation (Turnon, Close, Open) that does not: 0 (its joint thresholds are the
  object class's own; a half-turned knob is not half done).

Without success progress stays below 1 (at most 0.99), so progress 1 means the task is done,
as for the other suites (`sim/labels.py`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

SPATIAL = frozenset({"in", "on"})
MAX_UNFINISHED = 0.99


@dataclass(frozen=True)
class GoalPredicate:
    name: str  # lower-case BDDL predicate: in, on, turnon, close, open
    args: tuple[str, ...]  # object / fixture / region names

    @property
    def spatial(self) -> bool:
        return self.name in SPATIAL and len(self.args) == 2


def goal_predicates(env: Any) -> tuple[GoalPredicate, ...]:
    """The conjunction `env` (a LIBERO BDDL env) checks for success."""
    goal = env.parsed_problem["goal_state"]
    return tuple(GoalPredicate(str(p[0]).lower(), tuple(str(a) for a in p[1:])) for p in goal)


def _pos(env: Any, name: str) -> np.ndarray:
    """World position of an object, fixture or region (site) by its BDDL name."""
    return np.array(env.object_states_dict[name].get_geom_state()["pos"], dtype=np.float64)


@dataclass
class GoalProgress:
    """Per-episode progress state (d0 per predicate; copied into snapshots)."""

    predicates: tuple[GoalPredicate, ...]
    partial: float = 0.9  # the most an unfinished spatial predicate earns
    d0: np.ndarray | None = None  # [P] start distances (nan for articulations)

    def distances(self, env: Any) -> np.ndarray:
        """[P] object-to-target distance of each spatial predicate (nan otherwise), m."""
        return np.array([float(np.linalg.norm(_pos(env, p.args[0]) - _pos(env, p.args[1])))
                         if p.spatial else np.nan for p in self.predicates])

    def reset(self, env: Any) -> None:
        self.d0 = np.maximum(self.distances(env), 1e-3)

    def holds(self, env: Any) -> np.ndarray:
        """[P] bool, LIBERO's own evaluation of each goal predicate."""
        return np.array([bool(env._eval_predicate([p.name, *p.args])) for p in self.predicates])

    def credit(self, env: Any, holds: np.ndarray) -> np.ndarray:
        """[P] each predicate's credit in [0, 1] (1 where it holds)."""
        if self.d0 is None:
            raise RuntimeError("GoalProgress.reset(env) before credit()")
        near = np.nan_to_num(1.0 - self.distances(env) / self.d0, nan=0.0)
        return np.where(holds, 1.0, self.partial * np.clip(near, 0.0, 1.0))

    def progress(self, env: Any, holds: np.ndarray, success: bool) -> float:
        if success:
            return 1.0
        return min(float(np.mean(self.credit(env, holds))), MAX_UNFINISHED)

    def copy(self) -> GoalProgress:
        return GoalProgress(self.predicates, self.partial,
                            None if self.d0 is None else self.d0.copy())
