"""Candidate proposers Pi: policy sampling, MPPI / CEM, skills, their mixture, the prefilter.

Every proposer implements `types.Proposer.propose(obs, emb, k, rng) -> ActionChunks` in the
shared 10-channel layout (SI units, dead channels 0, `mask = emb.mask`, `dt = emb.dt`, one source
tag per candidate). Conventions for what a proposer reads from the observation (robot state,
goal position, skill targets) are in `propose/context.py`. The imperfect scripted expert lives in
`propose/base_policy.py`; wrap its `act` in `StepPolicy` to sample from it.
"""

from jepa_shield.propose.cem import CEM, CEMConfig
from jepa_shield.propose.context import GOAL_KEY, ROBOT_STATE_KEY, SKILL_TARGETS_KEY, with_context
from jepa_shield.propose.mixture import Mixture, allocate, default_mixture
from jepa_shield.propose.mppi import MPPI, MPPIConfig
from jepa_shield.propose.objective import ObjectiveConfig, objective
from jepa_shield.propose.policy import CachedPolicy, Policy, StepPolicy, ZeroPolicy, fit_horizon
from jepa_shield.propose.prefilter import PrefilterReport, prefilter, prefilter_report
from jepa_shield.propose.sampler import PolicySampler, SamplerConfig
from jepa_shield.propose.skills import SkillConfig, SkillLibrary, applicable_primitives

__all__ = [
    "CEM",
    "GOAL_KEY",
    "MPPI",
    "ROBOT_STATE_KEY",
    "SKILL_TARGETS_KEY",
    "CEMConfig",
    "CachedPolicy",
    "MPPIConfig",
    "Mixture",
    "ObjectiveConfig",
    "Policy",
    "PolicySampler",
    "PrefilterReport",
    "SamplerConfig",
    "SkillConfig",
    "SkillLibrary",
    "StepPolicy",
    "ZeroPolicy",
    "allocate",
    "applicable_primitives",
    "default_mixture",
    "fit_horizon",
    "objective",
    "prefilter",
    "prefilter_report",
    "with_context",
]  # fmt: skip
