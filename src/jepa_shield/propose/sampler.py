"""Policy sampling at temperature tau (paper Sec. "Candidate Action Generation", VLA sampling).

Candidate 0 is the policy's own nominal chunk, verbatim except for dead channels (the
"proposer's first candidate" that baseline B1 executes). Candidates 1..K-1 add temporally
correlated Gaussian noise of standard deviation `tau` x (channel velocity limit) and are then
projected into U(e_rob). At tau = 0 all K candidates equal the nominal chunk (clipped).
"""

from __future__ import annotations

import numpy as np

from jepa_shield.config import config, preset
from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.propose.control_space import (
    channel_scale,
    chunks,
    clip_to_limits,
    correlated_noise,
)
from jepa_shield.propose.policy import Policy, nominal_chunk
from jepa_shield.types import GRIPPER, ActionChunks, InputError, Observation


@config
class SamplerConfig:
    tau: float = 0.1  # noise std as a fraction of each channel's velocity limit
    horizon: int = 20  # control steps (1 s at dt = 0.05 s)
    smoothing: float = 0.8  # AR(1) correlation of the noise between consecutive steps
    gripper_flip_prob: float = 0.0  # chance per candidate to invert the whole gripper command

    @staticmethod
    def preset(name: str) -> SamplerConfig:
        return preset(_SAMPLER_PRESETS, name, "sampler")


_SAMPLER_PRESETS = {
    "default": SamplerConfig(),
    "wide": SamplerConfig(tau=0.3, smoothing=0.7),  # fallback F3: widened temperature
    "short": SamplerConfig(horizon=10),
}


class PolicySampler:
    """K chunks from any policy callable at temperature tau."""

    def __init__(self, policy: Policy, config: SamplerConfig | None = None, name: str = "sampler"):
        self.policy = policy
        self.config = config or SamplerConfig()
        self.name = name
        if self.config.tau < 0:
            raise ValueError(f"tau must be >= 0, got {self.config.tau}")

    def propose(
        self, obs: Observation, emb: Embodiment, k: int, rng: np.random.Generator
    ) -> ActionChunks:
        if k < 1:
            raise InputError(f"k: expected at least one candidate, got {k}")
        cfg = self.config
        mean = nominal_chunk(self.policy, obs, emb, cfg.horizon)  # [H, A]
        return chunks(self.sample(mean, emb, k, rng), emb, self.name)

    def sample(
        self, mean: np.ndarray, emb: Embodiment, k: int, rng: np.random.Generator
    ) -> np.ndarray:
        """[K, H, A] around the nominal chunk `mean` [H, A]; row 0 is `mean` itself."""
        cfg = self.config
        h, a = mean.shape
        sigma = cfg.tau * channel_scale(emb)  # [A]
        sigma[GRIPPER] = 0.0  # the gripper is a discrete decision; flips below, not noise
        noise = correlated_noise(rng, (k - 1, h, a), cfg.smoothing) * sigma  # [K-1, H, A]
        perturbed = mean[None] + noise
        if cfg.gripper_flip_prob > 0:
            flip = rng.random(k - 1) < cfg.gripper_flip_prob  # [K-1]
            perturbed[flip, :, GRIPPER] *= -1.0
        return np.concatenate([mean[None], clip_to_limits(perturbed, emb)], axis=0)
