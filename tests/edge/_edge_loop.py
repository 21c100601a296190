"""A minimal control loop with the Controller's degradation behaviour, for the fault tests.

Each tick: propose K candidates, check them with a toy shield (per-step speed limit), ask the
scorer inside try/except ScorerUnavailable, execute the best-ranked admissible candidate, the
proposer's first admissible one when degraded, or the stop when none is admissible.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jepa_shield.types import ACTION_DIM, ActionChunks, Observation, Scorer, ScorerUnavailable

SPEED_LIMIT = 1.0  # toy shield: every commanded channel within +-1 (m/s)
K, H = 8, 10


def propose(rng: np.random.Generator, set_id: int, mask: np.ndarray) -> ActionChunks:
    """K candidates; candidate 0 is slow on average (the fake model's favourite) but has one
    step far over the limit, so a ranking that were allowed to admit it would show up."""
    a = rng.uniform(-0.9, 0.9, size=(K, H, ACTION_DIM)) * mask  # [K, H, A]
    a[0] *= 0.01
    a[0, H // 2, 3] = 5.0
    return ActionChunks(a, 0.05, mask, set_id=set_id)


def toy_shield(cand: ActionChunks) -> np.ndarray:
    return np.all(np.abs(cand.actions) <= SPEED_LIMIT, axis=(1, 2))  # [K]


@dataclass
class LoopLog:
    statuses: list[str] = field(default_factory=list)
    elapsed_s: list[float] = field(default_factory=list)
    stamps_used: list[float] = field(default_factory=list)  # obs stamp behind each used ranking
    ticks_at: list[float] = field(default_factory=list)
    executed_admissible: list[bool] = field(default_factory=list)
    chosen: list[int | None] = field(default_factory=list)
    best_ranked: list[bool] = field(default_factory=list)

    @property
    def counts(self) -> Counter[str]:
        return Counter(self.statuses)


def run(
    scorer: Scorer,
    emb: Any,
    n_ticks: int,
    tick_s: float = 0.05,
    seed: int = 0,
    set_every: int = 1,
    on_tick: Callable[[int], None] | None = None,
    log: LoopLog | None = None,
    until: Callable[[LoopLog], bool] | None = None,
) -> LoopLog:
    """`n_ticks` control ticks (or fewer, once `until(log)` holds)."""
    rng = np.random.default_rng(seed)
    log = log or LoopLog()
    cand = propose(rng, len(log.statuses), emb.mask)
    for i in range(n_ticks):
        if on_tick is not None:
            on_tick(i)
        t0 = time.monotonic()
        if i % set_every == 0:
            cand = propose(rng, len(log.statuses) + 1, emb.mask)
        obs = Observation(state=np.zeros(7), stamp=t0)
        admissible = toy_shield(cand)  # [K]
        try:
            risk = scorer.score(obs, cand, emb)
            status = "ok"
        except ScorerUnavailable as e:
            risk, status = None, e.status
        chosen: int | None
        if not admissible.any():
            chosen = None  # certified stop
        elif risk is None:
            chosen = int(np.flatnonzero(admissible)[0])
        else:
            cost = np.where(admissible, risk.p_coll, np.inf)
            chosen = int(np.argmin(cost))
            log.stamps_used.append(float(risk.u[0]))
            log.best_ranked.append(bool(risk.p_coll[chosen] <= risk.p_coll[admissible].min()))
        log.elapsed_s.append(time.monotonic() - t0)
        log.ticks_at.append(t0)
        log.statuses.append(status)
        log.chosen.append(chosen)
        log.executed_admissible.append(chosen is None or bool(admissible[chosen]))
        if until is not None and until(log):
            break
        time.sleep(max(0.0, tick_s - (time.monotonic() - t0)))
    return log


def recovered(n_ok: int = 5) -> Callable[[LoopLog], bool]:
    return lambda log: log.statuses[-n_ok:] == ["ok"] * n_ok
