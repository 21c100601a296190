"""Clearance-aware detours (propose/detour.py) and level 4's mixture of them with policy samples."""

from __future__ import annotations

import numpy as np
import pytest

from jepa_shield.embodiment.forward import rest_state, rollout
from jepa_shield.embodiment.spec import load_embodiment
from jepa_shield.propose.context import with_context
from jepa_shield.propose.detour import Detour, DetourConfig, side_directions
from jepa_shield.propose.mixture import Mixture, clearance_mixture
from jepa_shield.propose.objective import scene_clearance
from jepa_shield.propose.sampler import PolicySampler
from jepa_shield.shield import Scene
from jepa_shield.types import ACTION_DIM, EE_LINEAR, InputError, Observation

EMB = load_embodiment("sawyer")
STATE = rest_state(EMB)
P0 = np.asarray(STATE.ee_pos)
AHEAD = np.array([0.0, 1.0, 0.0])  # the policy's direction of travel
SIDE = np.cross([0.0, 0.0, 1.0], AHEAD)
H, K = 20, 16


def straight_policy(obs, emb, horizon):
    """Straight ahead at 0.3 m/s for the whole chunk (30 cm in 1 s)."""
    chunk = np.zeros((horizon, ACTION_DIM))
    chunk[:, EE_LINEAR] = 0.3 * AHEAD
    return chunk


# A tall post 15 cm ahead on the policy's path: going over it is not an option, around it is.
POST = Scene.from_boxes([((P0 + 0.15 * AHEAD).tolist(), [0.03, 0.03, 0.1])],
                        [-3, -3, -3], [3, 3, 3], 0.0)
OBS = with_context(Observation(state=np.zeros(3), extras={"robot_state": STATE}), scene=POST)


def mix(detour_k: int) -> Mixture:
    return clearance_mixture(straight_policy, H, K, detour_k)


def clear_by_side(actions: np.ndarray) -> tuple[int, int]:
    """Candidates whose whole sphere cover stays off the post, passing it on the +side / -side
    (the tool's sideways offset where it passes the post)."""
    traj = rollout(EMB, STATE, actions, EMB.dt)
    radii = np.array([s.radius for s in EMB.geometry.spheres])
    gap = POST.clearance(traj.spheres.reshape(-1, 3)).reshape(traj.spheres.shape[:3]) - radii
    clear = gap.min(axis=(1, 2)) > 0  # [K]
    ee = traj.ee_pos - P0  # [K, H+1, 3]
    at = np.argmin(np.abs(ee @ AHEAD - 0.15), axis=1)  # [K] the step passing the post
    lateral = ee[np.arange(len(at)), at] @ SIDE
    return int(np.sum(clear & (lateral > 0))), int(np.sum(clear & (lateral < 0)))


def test_the_mixture_passes_an_obstacle_on_either_side_where_plain_noise_does_not():
    """Over five draws, the 16-candidate mixture (8 samples + 8 detours) always holds candidates
    that clear the post on its left and on its right; the policy sampler's 16 noisy copies of
    the straight chunk never hold both, and clear it far less often."""
    plain, mixed = mix(0), mix(8)
    n_plain = n_mixed = 0
    for seed in range(5):
        p = clear_by_side(plain.propose(OBS, EMB, K, np.random.default_rng(seed)).actions)
        m = clear_by_side(mixed.propose(OBS, EMB, K, np.random.default_rng(seed)).actions)
        assert min(m) >= 1, (seed, m)
        assert min(p) == 0, (seed, p)
        n_plain, n_mixed = n_plain + sum(p), n_mixed + sum(m)
    assert n_mixed >= 4 * max(1, n_plain), (n_mixed, n_plain)


def test_the_mixture_keeps_the_policys_nominal_chunk_first_and_its_samples():
    mixed = mix(8).propose(OBS, EMB, K, np.random.default_rng(0))
    plain = mix(0).propose(OBS, EMB, K, np.random.default_rng(0))
    assert mixed.source == ("sampler",) * 8 + ("detour",) * 8 and plain.source == ("sampler",) * K
    np.testing.assert_array_equal(mixed.actions[0], straight_policy(OBS, EMB, H))
    assert isinstance(mix(0).parts["sampler"][0], PolicySampler)
    with pytest.raises(InputError, match="detour_k"):
        mix(K)


def test_without_a_scene_the_detours_are_sideways_steps_within_limits():
    obs = Observation(state=np.zeros(3), extras={"robot_state": STATE})
    det = Detour(straight_policy, DetourConfig(horizon=H))
    cand = det.propose(obs, EMB, 8, np.random.default_rng(0))
    cand.validate()
    speed = np.linalg.norm(cand.actions[..., EE_LINEAR], axis=-1)
    assert cand.k == 8 and np.all(speed <= EMB.limits.ee_lin_vel + 1e-9)
    end = rollout(EMB, STATE, cand.actions, EMB.dt).ee_pos[:, -1] - P0  # [8, 3]
    side = end @ SIDE
    assert side.max() > 0.03 and side.min() < -0.03  # they fan out to both sides


def test_side_directions_are_unit_and_perpendicular_to_the_motion():
    for d in (AHEAD, np.array([0.0, 0.0, 1.0]), np.zeros(3), np.array([1.0, 1.0, 0.5])):
        dirs = side_directions(d, 8)
        np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0)
        if np.linalg.norm(d) and abs(d[2]) < 0.9 * np.linalg.norm(d):
            np.testing.assert_allclose(dirs @ d, 0.0, atol=1e-12)
        assert len({tuple(np.round(x, 9)) for x in dirs}) == 8


def test_widened_is_wider_and_a_mixture_widens_only_what_can():
    det = Detour(straight_policy)
    wide = det.widened(2.0)
    assert wide.config.sigma == 2 * det.config.sigma
    assert wide.config.offset_m == 2 * det.config.offset_m
    mixed = mix(8).widened(2.0)
    assert isinstance(mixed, Mixture) and list(mixed.parts) == ["detour"]
    assert mixed.propose(OBS, EMB, 2 * K, np.random.default_rng(0)).k == 2 * K
    assert mix(0).widened(2.0) is None


def test_the_objectives_compiled_clearance_is_the_scenes():
    x = np.random.default_rng(0).uniform(-0.5, 1.0, size=(500, 3)) + P0
    np.testing.assert_allclose(scene_clearance(POST, x), POST.clearance(x), atol=1e-12)
