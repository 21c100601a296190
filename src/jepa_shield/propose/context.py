"""What a proposer may know at a control step, read from the observation by fixed conventions.

Proposers see what a robot would know: its current state, the goal, and its own model. They never
read simulator ground truth. The conventions (documented once, here):

- **Robot state.** `obs.extras["robot_state"]` holds the current `RobotState` (the controller and
  the simulator adapter put it there). Without it, proposers fall back to the embodiment's rest
  state (`forward.rest_state(emb)`), which is only meaningful in tests and demos.
- **Goal position.** `obs.extras["goal_pos"]` is a world-frame target for the *tracked point*
  (the tool point for embodiments with live end-effector channels, the base position otherwise):
  [3] m for the tool point, [2] (or more; only x, y are read) for a base. It is the current
  sub-goal when the caller knows one. Without it, the first entries of `obs.goal` are used
  (Meta-World's goal vector starts with the goal position). No goal means no progress term.
- **Skill targets.** `obs.extras["skill_targets"]` ([M, 3] world frame, m): points of interest a
  perception stack reports (handles, buttons, objects). The skill library anchors its primitives
  on them; the goal position is always one of the anchors.
- **Scene.** `obs.extras["scene"]`: the shield's scene (anything with `clearance(x [N, 3]) -> [N]`),
  so that the optimisers' objective can keep candidates clear of what the shield will reject.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.embodiment.trajectory import Trajectory
from jepa_shield.types import EE_LINEAR, InputError, Observation, RobotState

log = logging.getLogger(__name__)

ROBOT_STATE_KEY = "robot_state"
GOAL_KEY = "goal_pos"
SKILL_TARGETS_KEY = "skill_targets"
SCENE_KEY = "scene"

# (emb, state, actions [K, H, A], dt) -> Trajectory; embodiment.forward.rollout by default.
ForwardModel = Callable[[Embodiment, RobotState, np.ndarray, float], Trajectory]


def default_forward() -> ForwardModel:
    """The embodiment's deterministic forward model (imported late: it is another package)."""
    from jepa_shield.embodiment.forward import rollout

    def forward(emb: Embodiment, state: RobotState, actions: np.ndarray, dt: float) -> Trajectory:
        return rollout(emb, state, actions, dt)

    return forward


def robot_state(obs: Observation, emb: Embodiment) -> RobotState:
    """The current robot state by the `extras["robot_state"]` convention, else the rest state."""
    state: Any = obs.extras.get(ROBOT_STATE_KEY)
    if state is None:
        from jepa_shield.embodiment.forward import rest_state

        log.debug("observation carries no robot_state; using the rest state of %s", emb.name)
        return rest_state(emb, stamp=obs.stamp)
    if not isinstance(state, RobotState):
        raise InputError(f"observation.extras[{ROBOT_STATE_KEY!r}]: expected a RobotState")
    state.validate(emb.n_joints)
    return state


def tracks_ee(emb: Embodiment) -> bool:
    """Whether progress is measured at the tool point (live ee channels) or at the base."""
    return bool(np.any(emb.mask[EE_LINEAR]))


def goal_position(obs: Observation, emb: Embodiment) -> np.ndarray | None:
    """World-frame goal of the tracked point: [3] for the tool point, [2] for a base; or None."""
    dim = 3 if tracks_ee(emb) else 2
    raw = obs.extras.get(GOAL_KEY)
    if raw is None:
        raw = obs.goal
    if raw is None:
        return None
    g = np.asarray(raw, dtype=np.float64).reshape(-1)
    if g.shape[0] < dim or not np.all(np.isfinite(g[:dim])):
        raise InputError(f"goal: expected at least {dim} finite entries, got {g.shape[0]}")
    return g[:dim].copy()


def tracked_point(traj: Trajectory, emb: Embodiment) -> np.ndarray:
    """[K, H+1, d] positions of the tracked point (tool point xyz, or base xy)."""
    return traj.ee_pos if tracks_ee(emb) else traj.base_pose[..., :2]


def current_point(state: RobotState, emb: Embodiment) -> np.ndarray:
    """[d] the tracked point now."""
    return np.asarray(state.ee_pos if tracks_ee(emb) else state.base_pose[:2], dtype=np.float64)


def skill_targets(obs: Observation) -> np.ndarray:
    """[M, 3] reported points of interest (world frame), possibly empty."""
    raw = obs.extras.get(SKILL_TARGETS_KEY)
    if raw is None:
        return np.zeros((0, 3))
    t = np.asarray(raw, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(t)):
        raise InputError(f"observation.extras[{SKILL_TARGETS_KEY!r}]: contains NaN or inf")
    return t


def scene_of(obs: Observation) -> Any:
    """The reported scene (an object with a `clearance` method), or None."""
    scene = obs.extras.get(SCENE_KEY)
    if scene is not None and not callable(getattr(scene, "clearance", None)):
        raise InputError(f"observation.extras[{SCENE_KEY!r}]: expected an object with clearance(x)")
    return scene


def with_context(
    obs: Observation,
    state: RobotState | None = None,
    goal_pos: np.ndarray | None = None,
    targets: np.ndarray | None = None,
    scene: Any = None,
) -> Observation:
    """A copy of `obs` whose extras carry the proposer conventions above (others kept)."""
    extras = dict(obs.extras)
    for key, value in (
        (ROBOT_STATE_KEY, state),
        (GOAL_KEY, goal_pos),
        (SKILL_TARGETS_KEY, targets),
        (SCENE_KEY, scene),
    ):
        if value is not None:
            extras[key] = value
    return dataclasses.replace(obs, extras=extras)
