"""Policy sampling: nominal first, temperature, correlated noise, policy wrappers."""

from __future__ import annotations

import numpy as np
import pytest
from _propose_fixtures import embodiment, observation, start_state

from jepa_shield.propose import PolicySampler, SamplerConfig, StepPolicy, ZeroPolicy, fit_horizon
from jepa_shield.propose.control_space import channel_scale, clip_to_limits, correlated_noise
from jepa_shield.types import ACTION_DIM, GRIPPER, InputError


def _chunk_policy(chunk: np.ndarray):
    return lambda obs, emb, horizon: chunk


def test_candidate_zero_is_the_nominal_chunk_verbatim() -> None:
    emb = embodiment("test_arm")
    chunk = np.zeros((10, ACTION_DIM))
    chunk[:, 3] = np.linspace(0.0, 0.5, 10)
    chunk[:, GRIPPER] = 1.0
    chunk[:, 0] = 9.0  # a dead channel: zeroed, nothing else touched
    sampler = PolicySampler(_chunk_policy(chunk), SamplerConfig(tau=0.5, horizon=10))
    cand = sampler.propose(observation(emb, start_state(emb)), emb, 6, np.random.default_rng(0))
    expected = chunk.copy()
    expected[:, 0] = 0.0
    assert np.array_equal(cand.actions[0], expected)
    assert not np.allclose(cand.actions[1:], expected)
    assert np.all(cand.actions[:, :, GRIPPER] == 1.0)  # no gripper noise by default


def test_zero_temperature_repeats_the_nominal() -> None:
    emb = embodiment("test_arm")
    chunk = np.zeros((8, ACTION_DIM))
    chunk[:, 4] = 0.2
    sampler = PolicySampler(_chunk_policy(chunk), SamplerConfig(tau=0.0, horizon=8))
    cand = sampler.propose(observation(emb, start_state(emb)), emb, 4, np.random.default_rng(0))
    assert np.array_equal(cand.actions, np.broadcast_to(chunk, cand.actions.shape))


def test_noise_scales_with_tau_and_limits() -> None:
    emb = embodiment("test_arm")
    chunk = np.zeros((20, ACTION_DIM))
    for tau in (0.05, 0.1):
        sampler = PolicySampler(_chunk_policy(chunk), SamplerConfig(tau=tau, horizon=20))
        cand = sampler.propose(
            observation(emb, start_state(emb)), emb, 400, np.random.default_rng(1)
        )
        std = cand.actions[1:, :, 3:6].std()
        # small tau: clipping at the 0.8 m/s limit is negligible, std ~= tau * limit
        assert std == pytest.approx(tau * emb.limits.ee_lin_vel, rel=0.08)


def test_correlated_noise_is_unit_variance_and_smooth() -> None:
    e = correlated_noise(np.random.default_rng(2), (2000, 30, 2), smoothing=0.8)
    assert e.std(axis=(0, 2)) == pytest.approx(np.ones(30), abs=0.06)
    lag1 = np.mean(e[:, 1:] * e[:, :-1])
    assert lag1 == pytest.approx(0.8, abs=0.03)
    white = correlated_noise(np.random.default_rng(2), (2000, 30, 2), smoothing=0.0)
    assert abs(np.mean(white[:, 1:] * white[:, :-1])) < 0.03
    with pytest.raises(ValueError):
        correlated_noise(np.random.default_rng(0), (1, 2, 3), smoothing=1.0)


def test_gripper_flips_only_when_asked() -> None:
    emb = embodiment("test_arm")
    chunk = np.zeros((5, ACTION_DIM))
    chunk[:, GRIPPER] = -1.0
    sampler = PolicySampler(_chunk_policy(chunk), SamplerConfig(horizon=5, gripper_flip_prob=0.5))
    cand = sampler.propose(observation(emb, start_state(emb)), emb, 200, np.random.default_rng(3))
    flipped = np.all(cand.actions[:, :, GRIPPER] == 1.0, axis=1)
    assert not flipped[0] and 0.35 < flipped[1:].mean() < 0.65


def test_fit_horizon_truncates_and_holds_the_last_action() -> None:
    c = np.arange(3 * ACTION_DIM, dtype=float).reshape(3, ACTION_DIM)
    assert np.array_equal(fit_horizon(c, 2), c[:2])
    padded = fit_horizon(c, 5)
    assert padded.shape == (5, ACTION_DIM) and np.array_equal(padded[3:], np.stack([c[2], c[2]]))
    with pytest.raises(InputError):
        fit_horizon(np.zeros((3, 4)), 5)
    with pytest.raises(InputError):
        fit_horizon(np.full((3, ACTION_DIM), np.nan), 5)


def test_step_policy_hold_and_decay() -> None:
    emb = embodiment("test_arm")
    a = np.zeros(ACTION_DIM)
    a[3], a[GRIPPER] = 0.4, 1.0
    obs = observation(emb, start_state(emb))
    held = StepPolicy(lambda o: a, mode="hold")(obs, emb, 6)
    assert np.array_equal(held, np.repeat(a[None], 6, axis=0))
    decayed = StepPolicy(lambda o: a, mode="decay", hold_s=0.1, decay_s=0.1)(obs, emb, 6)
    assert np.all(decayed[:3, 3] == 0.4) and np.all(np.diff(decayed[2:, 3]) < 0)
    assert decayed[3, 3] == pytest.approx(0.4 * np.exp(-0.5))
    assert np.all(decayed[:, GRIPPER] == 1.0)
    default = StepPolicy(lambda o: a)(obs, emb, 6)  # decay after 0.1 s: 3 steps unchanged
    assert np.all(default[:3] == a) and default[5, 3] < 0.4
    with pytest.raises(InputError):
        StepPolicy(lambda o: np.zeros(4))(obs, emb, 6)


def test_zero_policy_and_bad_k() -> None:
    emb = embodiment("test_arm")
    sampler = PolicySampler(ZeroPolicy(gripper=-1.0), SamplerConfig(horizon=4))
    obs = observation(emb, start_state(emb))
    cand = sampler.propose(obs, emb, 1, np.random.default_rng(0))
    assert cand.k == 1 and np.all(cand.actions[0, :, GRIPPER] == -1.0)
    with pytest.raises(InputError):
        sampler.propose(obs, emb, 0, np.random.default_rng(0))


def test_clip_to_limits_projects_into_the_control_space() -> None:
    emb = embodiment("test_mobile")
    a = np.zeros((1, 1, ACTION_DIM))
    a[..., 0:3] = (3.0, 4.0, -5.0)  # base speed 5 m/s, yaw rate -5 rad/s
    a[..., 3:6] = (0.0, 0.0, 2.0)
    a[..., 6] = 1.0  # dead angular channel
    a[..., GRIPPER] = 3.0
    c = clip_to_limits(a, emb)[0, 0]
    assert np.linalg.norm(c[0:2]) == pytest.approx(0.6) and c[0] / c[1] == pytest.approx(0.75)
    assert c[2] == -1.0 and c[5] == pytest.approx(0.5) and c[6] == 0.0 and c[GRIPPER] == 1.0
    assert np.array_equal(channel_scale(emb) > 0, emb.mask)
