"""Clearance-aware detours: multi-start MPPI warm-started from the policy's chunk, one start per
side of its path, so the candidates go around an obstacle instead of jittering along one path.

The policy's chunk moves the tool along d (its predicted displacement in the forward model). The
starts are the chunk plus a sideways step of `offset_m` in M directions perpendicular to d
(horizontal, vertical, and their diagonals: both sides, over and under), ramped in over the first
half of the horizon and held after it. Each start is refined by its own MPPI (softmin over its
own samples) under the optimisers' objective with the shield's scene in the context, so each
keeps `clearance_m` beyond c1's requirement where it can, and progress is measured to where the
policy's own chunk ends (`goal_mode="warm_start"`: the policy's intent, not the final goal).
Starts never share samples, so a start on the left cannot collapse onto one on the right. The
proposer returns each start's best chunk, cheapest start first, then each start's second best,
and so on.

`widened(scale)` is the same search with `scale` x the exploration noise and the sideways step:
fallback F3's replanner (fallback.py), wider and different from the mixed set that just failed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import field

import numpy as np

from jepa_shield.config import config
from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.propose.context import ForwardModel, default_forward, tracked_point, tracks_ee
from jepa_shield.propose.control_space import chunks, clip_to_limits, correlated_noise
from jepa_shield.propose.mppi import softmin_weights
from jepa_shield.propose.objective import ObjectiveConfig
from jepa_shield.propose.optimise import Problem
from jepa_shield.propose.policy import Policy
from jepa_shield.types import BASE_TWIST, EE_LINEAR, ActionChunks, InputError, Observation


@config
class DetourConfig:
    horizon: int = 20  # control steps
    starts: int = 8  # sideways warm starts, at most 8 (see `side_directions`)
    offset_m: float = 0.08  # sideways step of a start from the policy's path (held after H/2)
    samples: int = 12  # MPPI rollouts per start and iteration
    iterations: int = 2
    sigma: float = 0.1  # exploration std, fraction of each channel's velocity limit
    smoothing: float = 0.8  # AR(1) correlation of perturbations along the horizon
    lambda_rel: float = 0.1  # softmin temperature relative to each start's cost range
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)

    def __post_init__(self) -> None:
        bad = min(self.samples - 2, self.iterations - 1, self.offset_m) < 0
        if bad or not 1 <= self.starts <= 8:
            raise ValueError(f"detour: bad values {self}")


def side_directions(d: np.ndarray, n: int) -> np.ndarray:
    """[n, 3] unit directions perpendicular to the motion d [3]: +-horizontal, +-vertical, then
    the four diagonals (for motion that is almost vertical, "horizontal" is world x, "vertical"
    world y)."""
    up = np.array([0.0, 0.0, 1.0])
    norm = float(np.linalg.norm(d))
    u = d / norm if norm > 1e-6 else np.array([1.0, 0.0, 0.0])
    side = np.cross(up, u)
    if np.linalg.norm(side) < 0.2:  # moving (almost) vertically
        side, vert = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    else:
        side /= np.linalg.norm(side)
        vert = np.cross(u, side)
        vert /= np.linalg.norm(vert)
    r = np.sqrt(0.5)
    dirs = [side, -side, vert, -vert, r * (side + vert), r * (side - vert), r * (-side + vert),
            r * (-side - vert)]  # fmt: skip
    return np.array(dirs[:n])


class Detour:
    """M sideways starts around the policy's chunk, each refined by MPPI (see module doc)."""

    def __init__(
        self,
        policy: Policy | None = None,
        config: DetourConfig | None = None,
        forward: ForwardModel | None = None,
        name: str = "detour",
    ) -> None:
        self.policy = policy
        self.config = config or DetourConfig()
        self.forward = forward
        self.name = name

    def widened(self, scale: float) -> Detour:
        """The same search, `scale` x wider (noise and sideways step): fallback F3's replanner."""
        cfg = dataclasses.replace(self.config, sigma=self.config.sigma * scale,
                                  offset_m=self.config.offset_m * scale)  # fmt: skip
        return Detour(self.policy, cfg, self.forward, self.name)

    def propose(
        self, obs: Observation, emb: Embodiment, k: int, rng: np.random.Generator
    ) -> ActionChunks:
        if k < 1:
            raise InputError(f"k: expected at least one candidate, got {k}")
        cfg = self.config
        forward = self.forward or default_forward()
        prob = Problem.build(obs, emb, self.policy, cfg.horizon, forward, cfg.objective,
                             "warm_start")
        means = self.starts(prob)  # [M, H, A]
        m, h, a = means.shape
        n = cfg.samples
        sigma = prob.noise_scale(cfg.sigma)  # [A]
        keep = -(-k // m)  # chunks kept per start
        best_u = np.zeros((m, 0, h, a))
        best_c = np.zeros((m, 0))
        for it in range(cfg.iterations + 1):
            if it < cfg.iterations:
                eps = correlated_noise(rng, (m * (n - 1), h, a), cfg.smoothing) * sigma
                u = np.concatenate([means[:, None], clip_to_limits(
                    means[:, None] + eps.reshape(m, n - 1, h, a), emb)], axis=1)  # [M, N, H, A]
            else:
                u = means[:, None]  # the refined means themselves
            c = prob.cost(u.reshape(-1, h, a)).reshape(m, -1)  # [M, N]
            best_u, best_c = _keep_best(np.concatenate([best_u, u], 1),
                                        np.concatenate([best_c, c], 1), keep)
            if it < cfg.iterations:
                w = np.stack([softmin_weights(ci, cfg.lambda_rel) for ci in c])  # [M, N]
                means = clip_to_limits(np.einsum("mn,mnha->mha", w, u), emb)
        order = np.argsort(best_c[:, 0], kind="stable")  # cheapest start first
        ranked = best_u[order].transpose(1, 0, 2, 3).reshape(-1, h, a)  # rank-major: [keep*M, H, A]
        return chunks(ranked[:k], emb, self.name)

    def starts(self, prob: Problem) -> np.ndarray:
        """[M, H, A] the policy's chunk plus a sideways step per direction."""
        cfg, emb = self.config, prob.emb
        warm = clip_to_limits(prob.warm, emb)  # [H, A]
        h = warm.shape[0]
        ramp = max(1, h // 2)
        step = np.zeros((cfg.starts, h, warm.shape[1]))
        if tracks_ee(emb):  # the tool's linear channels are world-frame velocities
            path = forward_path(prob, warm)  # [H+1, 3]
            step[:, :ramp, EE_LINEAR] = side_directions(path[-1] - path[0], cfg.starts)[:, None]
        else:  # a base steps along its own y axis (a non-holonomic base cannot: vy is dead)
            step = step[: min(cfg.starts, 2)]
            step[:, :ramp, BASE_TWIST.start + 1] = np.array([1.0, -1.0])[: step.shape[0], None]
        return clip_to_limits(warm[None] + step * cfg.offset_m / (ramp * emb.dt), emb)


def forward_path(prob: Problem, actions: np.ndarray) -> np.ndarray:
    """[H+1, d] the tracked point along the forward model's rollout of one chunk [H, A]."""
    traj = prob.forward(prob.emb, prob.state, actions[None], prob.emb.dt)
    return tracked_point(traj, prob.emb)[0]


def _keep_best(u: np.ndarray, c: np.ndarray, keep: int) -> tuple[np.ndarray, np.ndarray]:
    """Per start, the `keep` cheapest chunks of u [M, N, H, A] by cost c [M, N] (cycling
    through them again when a start has fewer than `keep`)."""
    order = np.argsort(c, axis=1, kind="stable")
    idx = order[:, np.arange(keep) % order.shape[1]]  # [M, keep]
    return np.take_along_axis(u, idx[:, :, None, None], 1), np.take_along_axis(c, idx, 1)
