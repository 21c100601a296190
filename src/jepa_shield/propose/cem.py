"""The cross-entropy method over the forward model (Rubinstein 1999), warm-started from the policy.

Each iteration samples N chunks from a diagonal Gaussian (correlated along the horizon), keeps
the `elites` lowest-cost ones and refits mean and std to them, with momentum:

    mean <- m * mean + (1 - m) * mean(elites),   std <- max(m * std + (1 - m) * std(elites), floor)
"""

from __future__ import annotations

from dataclasses import field

import numpy as np

from jepa_shield.config import config, preset
from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.propose.context import ForwardModel, default_forward
from jepa_shield.propose.control_space import chunks, clip_to_limits, correlated_noise
from jepa_shield.propose.objective import ObjectiveConfig
from jepa_shield.propose.optimise import Archive, GoalMode, Problem
from jepa_shield.propose.policy import Policy
from jepa_shield.types import ActionChunks, Observation


@config
class CEMConfig:
    horizon: int = 20  # control steps
    samples: int = 64  # rollouts per iteration (at least k are drawn)
    iterations: int = 4
    elites: int = 8
    sigma: float = 0.15  # initial std, fraction of each channel's velocity limit
    sigma_floor: float = 0.02  # keeps exploring after the elites collapse
    smoothing: float = 0.8
    momentum: float = 0.2
    goal_mode: GoalMode = "observation"  # or "warm_start" (optimise.Problem.build)
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)

    @staticmethod
    def preset(name: str) -> CEMConfig:
        """`default`, or `fast` (2 x 32 rollouts instead of 4 x 64)."""
        presets = {"default": CEMConfig(), "fast": CEMConfig(samples=32, iterations=2, elites=6)}
        return preset(presets, name, "CEM")


class CEM:
    def __init__(
        self,
        policy: Policy | None = None,
        config: CEMConfig | None = None,
        forward: ForwardModel | None = None,
        name: str = "cem",
    ) -> None:
        self.policy = policy
        self.config = config or CEMConfig()
        self.forward = forward
        self.name = name

    def propose(
        self, obs: Observation, emb: Embodiment, k: int, rng: np.random.Generator
    ) -> ActionChunks:
        cfg = self.config
        forward = self.forward or default_forward()
        prob = Problem.build(
            obs, emb, self.policy, cfg.horizon, forward, cfg.objective, cfg.goal_mode
        )
        archive = Archive(k)
        n = max(cfg.samples, k, cfg.elites + 1)
        mean = clip_to_limits(prob.warm, emb)  # [H, A]
        floor = np.broadcast_to(prob.noise_scale(cfg.sigma_floor), mean.shape)
        std = np.broadcast_to(prob.noise_scale(cfg.sigma), mean.shape)  # [H, A]
        m = cfg.momentum
        for _ in range(cfg.iterations):
            eps = correlated_noise(rng, (n - 1, *mean.shape), cfg.smoothing) * std
            u = np.concatenate([mean[None], clip_to_limits(mean[None] + eps, emb)])  # [N, H, A]
            c = prob.cost(u)
            archive.add(u, c)
            elite = u[np.argsort(c, kind="stable")[: cfg.elites]]  # [E, H, A]
            mean = clip_to_limits(m * mean + (1 - m) * elite.mean(axis=0), emb)
            std = np.maximum(m * std + (1 - m) * elite.std(axis=0), floor)
        archive.add(mean[None], prob.cost(mean[None]))
        return chunks(archive.best(), emb, self.name)
