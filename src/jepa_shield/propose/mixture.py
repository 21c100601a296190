"""The proposer mixture Pi (paper Sec. "Candidate action sets"): per-source budgets, one set.

`Mixture({"sampler": (PolicySampler(...), 8), "mppi": (MPPI(...), 4), "skills": (SkillLibrary(),
4)})` asks each source for its budget and concatenates in that order, keeping every candidate's
source tag (a source's own tag, or its mixture name when it gives none). Candidate 0 therefore
comes from the first source with a non-zero budget: put the policy sampler first so that its
nominal chunk stays "the proposer's first candidate" (baseline B1).

When `k` differs from the sum of the budgets (fallback F3 asks for K' > K), budgets scale in
proportion, rounded by largest remainder (ties to the earlier source). Each source draws from its
own child generator, seeded in order from `rng`, so one source's consumption never shifts
another's samples.

`widened(scale)` is the mixture of its sources' own widened searches (the sources without one
are left out; None when none has one): fallback F3's replanner asks for it.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.propose.cem import CEM, CEMConfig
from jepa_shield.propose.context import ForwardModel
from jepa_shield.propose.detour import Detour, DetourConfig
from jepa_shield.propose.mppi import MPPI, MPPIConfig
from jepa_shield.propose.optimise import GoalMode
from jepa_shield.propose.policy import CachedPolicy, Policy
from jepa_shield.propose.sampler import PolicySampler, SamplerConfig
from jepa_shield.propose.skills import SkillConfig, SkillLibrary
from jepa_shield.types import ActionChunks, InputError, Observation, Proposer


def allocate(budgets: list[int], k: int) -> list[int]:
    """Budgets scaled to sum to k (largest remainder; unchanged when they already sum to k)."""
    total = sum(budgets)
    if total <= 0:
        raise InputError("mixture: budgets must sum to a positive number")
    exact = np.asarray(budgets, dtype=np.float64) * k / total
    alloc = np.floor(exact).astype(int)
    order = np.argsort(-(exact - alloc), kind="stable")
    alloc[order[: k - int(alloc.sum())]] += 1
    return [int(a) for a in alloc]


class Mixture:
    def __init__(self, parts: Mapping[str, tuple[Proposer, int]]) -> None:
        if not parts:
            raise InputError("mixture: at least one source is required")
        for name, (_, budget) in parts.items():
            if budget < 0:
                raise InputError(f"mixture: budget of {name!r} must be >= 0, got {budget}")
        self.parts = dict(parts)

    @property
    def budget(self) -> int:
        """K the budgets are written for."""
        return sum(b for _, b in self.parts.values())

    def widened(self, scale: float) -> Mixture | None:
        """The sources' widened searches, same budgets (None: no source has one)."""
        parts = {name: (widen(scale), b) for name, (p, b) in self.parts.items()
                 if b > 0 and callable(widen := getattr(p, "widened", None))}  # fmt: skip
        return Mixture(parts) if parts else None

    def propose(
        self, obs: Observation, emb: Embodiment, k: int, rng: np.random.Generator
    ) -> ActionChunks:
        if k < 1:
            raise InputError(f"k: expected at least one candidate, got {k}")
        names = list(self.parts)
        alloc = allocate([self.parts[n][1] for n in names], k)
        seeds = rng.integers(0, 2**63 - 1, size=len(names))  # child generator per source
        actions: list[np.ndarray] = []
        source: list[str] = []
        for name, n_k, seed in zip(names, alloc, seeds, strict=True):
            if n_k == 0:
                continue
            part = self.parts[name][0].propose(obs, emb, n_k, np.random.default_rng(seed))
            if part.k != n_k:
                raise InputError(f"mixture: {name!r} returned {part.k} candidates, asked {n_k}")
            if actions and part.horizon != actions[0].shape[1]:
                raise InputError(
                    f"mixture: {name!r} has horizon {part.horizon}, expected {actions[0].shape[1]}"
                )
            actions.append(np.asarray(part.actions, dtype=np.float64))
            source.extend(part.source or (name,) * n_k)
        return ActionChunks(np.concatenate(actions), emb.dt, emb.mask, source=tuple(source))


def default_mixture(
    policy: Policy,
    horizon: int = 20,
    budgets: Mapping[str, int] | None = None,
    tau: float = 0.1,
    forward: ForwardModel | None = None,
    goal_mode: GoalMode = "observation",
) -> Mixture:
    """The paper's Pi: policy sampling, a warm-started optimiser, skills (8 / 4 / 4 of K = 16).

    `budgets` keys choose among "sampler", "mppi", "cem", "skills" (in that order). The policy
    is wrapped in `CachedPolicy`, so it is called once per observation however many sources
    use it (the sampler's nominal chunk and the optimisers' warm start are the same chunk).
    `goal_mode="warm_start"` makes the optimisers refine the policy's own endpoint instead of
    heading for the observation's goal (see optimise.Problem.build).
    """
    b = dict(budgets or {"sampler": 8, "mppi": 4, "skills": 4})
    unknown = set(b) - {"sampler", "mppi", "cem", "skills"}
    if unknown:
        raise InputError(f"mixture: unknown source(s) {sorted(unknown)}")

    policy = policy if isinstance(policy, CachedPolicy) else CachedPolicy(policy)
    makers: dict[str, Proposer] = {
        "sampler": PolicySampler(policy, SamplerConfig(tau=tau, horizon=horizon)),
        "mppi": MPPI(policy, MPPIConfig(horizon=horizon, goal_mode=goal_mode), forward),
        "cem": CEM(policy, CEMConfig(horizon=horizon, goal_mode=goal_mode), forward),
        "skills": SkillLibrary(SkillConfig(horizon=horizon)),
    }
    return Mixture({name: (makers[name], b[name]) for name in makers if b.get(name, 0) > 0})


def clearance_mixture(policy: Policy, horizon: int, k: int, detour_k: int, tau: float = 0.1,
                      forward: ForwardModel | None = None) -> Mixture:
    """Level 4's proposer: k - detour_k policy samples at temperature tau (the nominal chunk
    first), then detour_k clearance-aware detours (propose/detour.py) around the same chunk,
    which see the shield's scene through the observation's context. detour_k = 0: the sampler
    alone (the same candidates as `PolicySampler`)."""
    if not 0 <= detour_k < k:
        raise InputError(f"mixture: detour_k must lie in [0, k), got {detour_k} of {k}")
    policy = policy if isinstance(policy, CachedPolicy) else CachedPolicy(policy)
    parts: dict[str, tuple[Proposer, int]] = {
        "sampler": (PolicySampler(policy, SamplerConfig(tau=tau, horizon=horizon)), k - detour_k)}
    if detour_k:
        parts["detour"] = (Detour(policy, DetourConfig(horizon=horizon), forward), detour_k)
    return Mixture(parts)
