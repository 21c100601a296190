"""What MPPI and CEM share: the planning problem at one control step and an elite archive.

Both optimisers search chunks over the embodiment's deterministic forward model, warm-started
from the policy's nominal chunk so they search a semantically relevant region (paper Sec.
"Candidate Action Generation", following the warm-start strategy of pi-JEPA). Both return the K
lowest-cost distinct chunks they evaluated, best first, so candidate 0 is never worse under the
objective than the warm start.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.propose.context import (
    ForwardModel,
    goal_position,
    robot_state,
    scene_of,
    tracked_point,
)
from jepa_shield.propose.control_space import channel_scale
from jepa_shield.propose.objective import ObjectiveConfig, objective
from jepa_shield.propose.policy import Policy, ZeroPolicy, nominal_chunk
from jepa_shield.types import GRIPPER, InputError, Observation, RobotState

GoalMode = Literal["observation", "warm_start"]


@dataclass(frozen=True)
class Problem:
    """One control step's planning problem: the robot's state, goal, model and warm start."""

    emb: Embodiment
    state: RobotState
    goal: np.ndarray | None  # [d] or None
    warm: np.ndarray  # [H, A] the policy's nominal chunk
    forward: ForwardModel
    cfg: ObjectiveConfig
    scene: Any = None  # the shield's scene, for the objective's clearance term (None: no term)

    @staticmethod
    def build(
        obs: Observation,
        emb: Embodiment,
        policy: Policy | None,
        horizon: int,
        forward: ForwardModel,
        cfg: ObjectiveConfig,
        goal_mode: GoalMode = "observation",
    ) -> Problem:
        """`goal_mode="observation"`: the goal position of the observation (context.py);
        `"warm_start"`: where the policy's chunk ends in the forward model, so the optimiser
        refines the policy's own intent (useful when the observation's goal is a final goal the
        policy reaches through sub-goals, e.g. an object's target in pick-place)."""
        warm = nominal_chunk(policy or ZeroPolicy(), obs, emb, horizon)
        state = robot_state(obs, emb)
        if goal_mode == "warm_start":
            goal: np.ndarray | None = tracked_point(forward(emb, state, warm[None], emb.dt), emb)[
                0, -1
            ]
        else:
            goal = goal_position(obs, emb)
        return Problem(emb, state, goal, warm, forward, cfg, scene_of(obs))

    def cost(self, actions: np.ndarray) -> np.ndarray:
        """[K] objective of actions [K, H, A] (one batched forward rollout)."""
        traj = self.forward(self.emb, self.state, actions, self.emb.dt)
        return objective(traj, actions, self.emb, self.state, self.goal, self.cfg, self.warm,
                         self.scene)

    def noise_scale(self, fraction: float) -> np.ndarray:
        """[A] exploration std per channel; the gripper keeps the warm start's decision."""
        s = fraction * channel_scale(self.emb)
        s[GRIPPER] = 0.0
        return s


class Archive:
    """The `k` lowest-cost distinct chunks seen so far."""

    def __init__(self, k: int) -> None:
        if k < 1:
            raise InputError(f"k: expected at least one candidate, got {k}")
        self.k = k
        self.actions: np.ndarray | None = None  # [<=k, H, A], best first
        self.costs = np.zeros(0)

    def add(self, actions: np.ndarray, costs: np.ndarray) -> None:
        a = actions if self.actions is None else np.concatenate([self.actions, actions])
        c = np.concatenate([self.costs, costs])
        _, first = np.unique(a.reshape(a.shape[0], -1), axis=0, return_index=True)
        order = first[np.argsort(c[first], kind="stable")][: self.k]
        self.actions, self.costs = a[order], c[order]

    def best(self) -> np.ndarray:
        """[k, H, A]; if fewer than k distinct chunks exist, the best one fills the rest."""
        if self.actions is None:
            raise RuntimeError("archive is empty")
        missing = self.k - self.actions.shape[0]
        if missing <= 0:
            return self.actions
        return np.concatenate([self.actions, np.repeat(self.actions[:1], missing, axis=0)])
