"""Admission horizon: the whole candidate, or the executed prefix plus the certified stop."""

from __future__ import annotations

import numpy as np
from shieldkit import base_emb

from jepa_shield.embodiment import forward
from jepa_shield.shield import Scene, Shield, ShieldConfig
from jepa_shield.types import ACTION_DIM, ActionChunks

EMB = base_emb(sensor_margin_m=0.02)
H, H_EXEC = 16, 2


def _cand(vx: np.ndarray) -> ActionChunks:
    """Twists ramping at 2 m/s^2 (within c3) to vx [K] and held."""
    a = np.zeros((vx.shape[0], H, ACTION_DIM))
    dv = np.arange(1, H + 1) * 2.0 * EMB.dt  # [H] speed reached at 2 m/s^2
    ramp = np.minimum(1.0, dv / np.maximum(np.abs(vx[:, None]), 1e-9))
    a[:, :, 0] = vx[:, None] * ramp
    return ActionChunks(a, EMB.dt, EMB.mask)


def _wall(x: float) -> Scene:
    return Scene.from_boxes([([x + 0.5, 0.0, 0.5], [0.5, 3.0, 0.5])], [-4.0, -4.0, -0.1],
                            [4.0, 4.0, 2.0], 0.0, flat_ground_z=0.0)


def test_prefix_admits_what_only_the_unexecuted_tail_would_hit() -> None:
    state = forward.rest_state(EMB)
    cand = _cand(np.array([0.5, 0.0]))  # the tail reaches x = 0.4 m, prefix + stop far less
    scene = _wall(0.22 + 0.02 + 0.3)  # 30 cm ahead of the sphere's required clearance
    full = Shield(EMB).check(state, cand, scene, H_EXEC)
    prefix = Shield(EMB, ShieldConfig(admission="prefix")).check(state, cand, scene, H_EXEC)
    assert full.admissible.tolist() == [False, True]
    assert any(r.startswith("c1") for r in full.reasons[0])
    assert prefix.admissible.tolist() == [True, True]


def test_prefix_still_rejects_a_prefix_or_stop_that_hits_and_bad_tails() -> None:
    state = forward.rest_state(EMB)
    shield = Shield(EMB, ShieldConfig(admission="prefix"))
    close = _wall(0.22 + 0.005)  # the stop from 0.5 m/s runs into it
    assert not shield.check(state, _cand(np.array([0.5])), close, H_EXEC).admissible[0]
    bad = _cand(np.array([0.5]))
    bad.actions[0, -1, 0] = np.nan  # beyond the prefix: still malformed input, still rejected
    v = shield.check(state, bad, _wall(3.0), H_EXEC)
    assert not v.admissible[0] and v.reasons[0] == ("nonfinite_actions",)
