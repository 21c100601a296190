"""MPPI over the embodiment's forward model (Williams et al. 2017), warm-started from the policy.

Each iteration samples N correlated perturbations of the current mean, rolls them out, and moves
the mean to their softmin-weighted average:

    w_i = exp(-(c_i - min c) / (lambda * (median c - min c)))  /  sum_j (...)
    mean <- sum_i w_i U_i

`lambda` is relative to the batch's cost spread, so it needs no retuning per embodiment.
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
class MPPIConfig:
    horizon: int = 20  # control steps
    samples: int = 64  # rollouts per iteration (at least k are drawn)
    iterations: int = 3
    sigma: float = 0.1  # exploration std, fraction of each channel's velocity limit
    smoothing: float = 0.8  # AR(1) correlation of perturbations along the horizon
    lambda_rel: float = 0.1  # softmin temperature relative to the batch's cost range
    goal_mode: GoalMode = "observation"  # or "warm_start" (optimise.Problem.build)
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)

    @staticmethod
    def preset(name: str) -> MPPIConfig:
        """`default`, or `fast` (a third of the rollouts: 2 x 32 instead of 3 x 64)."""
        presets = {"default": MPPIConfig(), "fast": MPPIConfig(samples=32, iterations=2)}
        return preset(presets, name, "MPPI")


def softmin_weights(costs: np.ndarray, lambda_rel: float) -> np.ndarray:
    """[N] normalised MPPI weights; the scale is the gap between the best and the median cost,
    so a few infeasible outliers with huge costs do not flatten the weights of the rest."""
    spread = max(float(np.median(costs) - costs.min()), 1e-12)
    w = np.exp(-(costs - costs.min()) / (lambda_rel * spread))
    return w / w.sum()


class MPPI:
    def __init__(
        self,
        policy: Policy | None = None,
        config: MPPIConfig | None = None,
        forward: ForwardModel | None = None,
        name: str = "mppi",
    ) -> None:
        self.policy = policy
        self.config = config or MPPIConfig()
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
        n = max(cfg.samples, k)
        sigma = prob.noise_scale(cfg.sigma)  # [A]
        mean = clip_to_limits(prob.warm, emb)  # [H, A]
        for _ in range(cfg.iterations):
            eps = correlated_noise(rng, (n - 1, *mean.shape), cfg.smoothing) * sigma
            u = np.concatenate([mean[None], clip_to_limits(mean[None] + eps, emb)])  # [N, H, A]
            c = prob.cost(u)  # [N]
            archive.add(u, c)
            mean = clip_to_limits(
                np.einsum("n,nha->ha", softmin_weights(c, cfg.lambda_rel), u), emb
            )
        archive.add(mean[None], prob.cost(mean[None]))
        return chunks(archive.best(), emb, self.name)
