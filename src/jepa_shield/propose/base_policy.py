"""The deliberately imperfect base policy: Meta-World's scripted expert plus perturbations.

Gaussian noise alone barely hurts the experts (door-open, drawer-open and button-press stay at
100% success even at sigma 1.0, measured), so the perturbation model is structured, like
the failures of a learned policy:

* **noise** at temperature `tau`: AR(1)-correlated Gaussian velocity noise of standard deviation
  tau x v_max on the end-effector channels;
* **bias**: with probability `bias_prob` per episode, a persistent velocity offset of
  `bias_mps` in a random direction (a miscalibrated policy);
* **freezes**: with probability `freeze_prob` per step the arm stops for `freeze_steps` steps;
* **delayed sub-goals**: with probability `delay_prob` per episode the expert acts on the
  observation of `delay_steps` steps ago, so it switches sub-goals late and overshoots;
* **wrong sub-goals**: with probability `wrong_prob` per episode, during a window of
  `wrong_steps` steps starting at a random step, the expert perceives the object and the goal
  displaced by `wrong_offset_m` in a random horizontal direction, and heads for the wrong place.

Every random draw comes from the generator given at construction, in a fixed order, so an
episode is a pure function of (seed, environment). The default preset is tuned on `mw10` to the
paper's regime (54% success, 18% episodes with a collision); see `measure_rates`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from jepa_shield.config import config, preset
from jepa_shield.types import EE_LINEAR, GRIPPER, Observation


@config
class PerturbationConfig:
    tau: float = 0.27  # noise std as a fraction of the speed limit
    noise_corr: float = 0.7  # AR(1) correlation of the noise between control steps
    bias_prob: float = 0.32
    bias_mps: float = 0.25
    freeze_prob: float = 0.018  # per control step
    freeze_steps: int = 8
    delay_prob: float = 0.27
    delay_steps: int = 4
    wrong_prob: float = 0.27
    wrong_steps: int = 25
    wrong_offset_m: float = 0.1
    wrong_start_frac: float = 0.5  # the window starts uniformly in the first fraction of steps

    @staticmethod
    def preset(name: str) -> PerturbationConfig:
        return preset(PRESETS, name, "perturbation")

    def scaled(self, s: float) -> PerturbationConfig:
        """All perturbation strengths scaled by s (0 = the expert)."""
        return replace(
            self,
            tau=self.tau * s,
            bias_prob=min(1.0, self.bias_prob * s),
            freeze_prob=min(1.0, self.freeze_prob * s),
            delay_prob=min(1.0, self.delay_prob * s),
            wrong_prob=min(1.0, self.wrong_prob * s),
        )


PRESETS: dict[str, PerturbationConfig] = {
    "default": PerturbationConfig(),
    "expert": PerturbationConfig().scaled(0.0),
    "mild": PerturbationConfig().scaled(0.5),
    "noise-only": PerturbationConfig(
        bias_prob=0.0, freeze_prob=0.0, delay_prob=0.0, wrong_prob=0.0
    ),
}


@dataclass
class _EpisodePlan:
    """Episode-level draws: which perturbations are active and how."""

    bias_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [3]
    delay: int = 0
    wrong_start: int = -1
    wrong_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [3]


def _unit_vector(rng: np.random.Generator, dims: int = 3) -> np.ndarray:
    v = rng.normal(size=dims)
    return v / max(float(np.linalg.norm(v)), 1e-9)


class ImperfectExpert:
    """Scripted expert + perturbation model; `act(env, obs)` -> [A] in the shared layout."""

    def __init__(self, cfg: PerturbationConfig | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.cfg = cfg or PerturbationConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._plan = _EpisodePlan()
        self._t = 0
        self._noise = np.zeros(3)
        self._freeze_left = 0
        self._gripper = -1.0
        self._history: deque[np.ndarray] = deque(maxlen=1)

    def reset(self, env: Any) -> None:
        """Draw this episode's perturbations (call after env.reset)."""
        c, rng = self.cfg, self.rng
        plan = _EpisodePlan()
        # Fixed draw order, whatever is enabled, so configs differing in one knob share the rest.
        u = rng.random(3)
        bias_dir, wrong_dir = _unit_vector(rng), _unit_vector(rng, 2)
        wrong_start = int(rng.integers(0, max(1, int(env.max_steps * c.wrong_start_frac))))
        if u[0] < c.bias_prob:
            plan.bias_mps = c.bias_mps * bias_dir
        if u[1] < c.delay_prob:
            plan.delay = max(0, int(c.delay_steps))
        if u[2] < c.wrong_prob:
            plan.wrong_start = wrong_start
            plan.wrong_offset = c.wrong_offset_m * np.array([wrong_dir[0], wrong_dir[1], 0.0])
        self._plan = plan
        self._t = 0
        self._noise = np.zeros(3)
        self._freeze_left = 0
        self._gripper = -1.0
        self._history = deque(maxlen=plan.delay + 1)

    def act(self, env: Any, obs: Observation | None = None) -> np.ndarray:
        """The perturbed expert action [A] for the env's current state."""
        c, rng, plan = self.cfg, self.rng, self._plan
        self._history.append(env.mw_obs)
        seen = self._history[0].copy()  # [39] delayed by plan.delay steps once filled
        if plan.wrong_start >= 0 and plan.wrong_start <= self._t < plan.wrong_start + c.wrong_steps:
            seen[4:7] += plan.wrong_offset  # object 1 where it is not
            seen[36:39] += plan.wrong_offset  # and the goal too
        a = env.from_metaworld(env.expert_action_metaworld(seen))
        v_max = float(env.ee_speed_mps)
        eps = rng.normal(size=3)
        rho = c.noise_corr
        self._noise = rho * self._noise + np.sqrt(1.0 - rho**2) * eps  # unit-variance AR(1)
        a[EE_LINEAR] += c.tau * v_max * self._noise + plan.bias_mps
        if self._freeze_left == 0 and rng.random() < c.freeze_prob:
            self._freeze_left = int(c.freeze_steps)
        if self._freeze_left > 0:
            self._freeze_left -= 1
            a[EE_LINEAR] = 0.0
            a[GRIPPER] = self._gripper
        a[EE_LINEAR] = np.clip(a[EE_LINEAR], -v_max, v_max)
        self._gripper = float(a[GRIPPER])
        self._t += 1
        return a
