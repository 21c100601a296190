"""The compiled c7 kernel against a brute-force form of the same bound."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from jepa_shield.shield import kernels


def _brute_force(sph: np.ndarray, radii: np.ndarray, pairs: np.ndarray, allow: np.ndarray) -> np.ndarray:
    """Every pair, every step: exact point-to-segment distance of the centres' difference."""
    out = np.full(sph.shape[0], np.inf)
    for k in range(sph.shape[0]):
        for i, j in pairs:
            rel, req = sph[k, :, i] - sph[k, :, j], radii[i] + radii[j]
            out[k] = min(out[k], np.min(np.linalg.norm(rel, axis=1)) - req)
            for t in range(rel.shape[0] - 1):
                d = rel[t + 1] - rel[t]
                u = np.clip(-rel[t] @ d / max(d @ d, 1e-300), 0.0, 1.0)
                out[k] = min(out[k], np.linalg.norm(rel[t] + u * d) - req - 2 * allow[k, t])
    return out


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 4), st.integers(0, 6), st.integers(2, 7))
def test_self_collision_margin_is_the_exact_bound_or_below(seed: int, k: int, t: int, s: int) -> None:
    rng = np.random.default_rng(seed)
    start = rng.uniform(-0.5, 0.5, (k, 1, s, 3))
    sph = start + np.cumsum(rng.normal(0, 0.05, (k, t + 1, s, 3)), axis=1)
    radii = rng.uniform(0.02, 0.2, s)
    pairs = np.array([(i, j) for i in range(s) for j in range(i + 1, s)], dtype=np.intp).reshape(-1, 2)
    allow = rng.uniform(0, 0.01, (k, t))
    got = kernels.self_collision_margin(sph, radii, pairs, allow)
    want = _brute_force(sph, radii, pairs, allow)
    # Pass/fail is exact; a certified margin is never above the exact one (the broad phase may
    # certify with a smaller gap).
    np.testing.assert_array_equal(got >= 0, want >= 0)
    assert np.all(got <= want + 1e-12)
    failing = want < 0
    np.testing.assert_allclose(got[failing], want[failing], atol=1e-12)
