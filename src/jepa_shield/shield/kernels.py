"""Compiled loops of the shield's checks (numba, nopython mode; no learned parameters).

Used where the work per candidate is a loop that batched NumPy would spend in call overhead
or in temporaries of size K x pairs x steps. Deterministic: no fastmath, no threads; a
candidate's result depends on its own trajectory only.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _cover_bound(c0: float, c1: float, length: float) -> float:
    """geometry.segment_cover_bound for one segment."""
    if abs(c0 - c1) <= length:
        return 0.5 * (c0 + c1 - length)
    return max(c0, c1) - length


@njit(cache=True)
def self_collision_margin(sph: np.ndarray, radii: np.ndarray, pairs: np.ndarray,
                          allow: np.ndarray) -> np.ndarray:
    """c7's margin [K]: min over sphere pairs and the whole motion of distance - r_i - r_j.

    sph [K, T+1, S, 3] centres, radii [S], pairs [P, 2], allow [K, T] each path's chord
    allowance. Broad phase: a sphere's whole motion lies within its spread of its mean, so a
    pair whose balls stay apart by more than twice the largest allowance is certified by that
    gap. Narrow phase (the others): the centres' difference moves linearly within a step, so the
    minimum distance over the step is a point-to-segment distance, needing 2x the allowance.
    """
    n_cand, t1, n_sph = sph.shape[0], sph.shape[1], sph.shape[2]
    out = np.empty(n_cand)
    centre = np.empty((n_sph, 3))
    spread = np.empty(n_sph)
    rel = np.empty((t1, 3))
    dist = np.empty(t1)
    for k in range(n_cand):
        for s in range(n_sph):
            for a in range(3):
                acc = 0.0
                for t in range(t1):
                    acc += sph[k, t, s, a]
                centre[s, a] = acc / t1
            worst = 0.0
            for t in range(t1):
                d2 = 0.0
                for a in range(3):
                    d2 += (sph[k, t, s, a] - centre[s, a]) ** 2
                worst = max(worst, d2)
            spread[s] = np.sqrt(worst)
        slack = 0.0
        for t in range(t1 - 1):
            slack = max(slack, 2.0 * allow[k, t])
        margin = np.inf
        for p in range(pairs.shape[0]):
            i, j = pairs[p, 0], pairs[p, 1]
            req = radii[i] + radii[j]
            d2 = 0.0
            for a in range(3):
                d2 += (centre[i, a] - centre[j, a]) ** 2
            gap = np.sqrt(d2) - spread[i] - spread[j] - req - slack
            if gap >= 0.0:
                margin = min(margin, gap)
                continue
            exact = np.inf
            for t in range(t1):
                d2 = 0.0
                for a in range(3):
                    rel[t, a] = sph[k, t, i, a] - sph[k, t, j, a]
                    d2 += rel[t, a] ** 2
                dist[t] = np.sqrt(d2)
                exact = min(exact, dist[t] - req)
            for t in range(t1 - 1):
                need = req + 2.0 * allow[k, t]
                du2 = 0.0
                for a in range(3):
                    du2 += (rel[t + 1, a] - rel[t, a]) ** 2
                seg = _cover_bound(dist[t], dist[t + 1], np.sqrt(du2)) - need
                if seg < 0.0:  # the Lipschitz bound does not certify the step: exact distance
                    dot = 0.0
                    for a in range(3):
                        dot += rel[t, a] * (rel[t + 1, a] - rel[t, a])
                    u = min(max(-dot / max(du2, 1e-300), 0.0), 1.0)
                    d2 = 0.0
                    for a in range(3):
                        d2 += (rel[t, a] + u * (rel[t + 1, a] - rel[t, a])) ** 2
                    seg = np.sqrt(d2) - need
                exact = min(exact, seg)
            margin = min(margin, exact)
        out[k] = margin
    return out
