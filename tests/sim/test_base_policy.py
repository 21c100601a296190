"""The imperfect base policy: deterministic under a seed, perturbations actually perturb."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("metaworld")

from jepa_shield.propose.base_policy import ImperfectExpert, PerturbationConfig
from jepa_shield.propose.rates import policy_rng, run_episode
from jepa_shield.sim.suite import task_episodes


@pytest.fixture
def env(sim_env):
    return sim_env("push-wall")


def _actions(env, policy, spec, n=30):
    obs = env.reset(spec)
    policy.reset(env)
    out = []
    for _ in range(n):
        a = policy.act(env, obs)
        out.append(a)
        r = env.step(a, render=False)
        obs = r.obs
        if r.done:
            break
    return np.array(out), env.data.qpos.copy()


def test_same_seed_same_episode(env):
    spec = task_episodes("mw10", "push-wall", 3)[2]
    cfg = PerturbationConfig(bias_prob=1.0, delay_prob=1.0, wrong_prob=1.0, freeze_prob=0.1)
    a1, q1 = _actions(env, ImperfectExpert(cfg, np.random.default_rng(7)), spec)
    a2, q2 = _actions(env, ImperfectExpert(cfg, np.random.default_rng(7)), spec)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(q1, q2)
    a3, _ = _actions(env, ImperfectExpert(cfg, np.random.default_rng(8)), spec)
    assert not np.array_equal(a1[: len(a3)], a3[: len(a1)])


def test_zero_perturbation_is_the_expert(env):
    spec = task_episodes("mw10", "push-wall", 1)[0]
    obs = env.reset(spec)
    pol = ImperfectExpert(PerturbationConfig.preset("expert"), np.random.default_rng(0))
    pol.reset(env)
    for _ in range(10):
        a = pol.act(env, obs)
        np.testing.assert_allclose(a, env.expert_action())
        obs = env.step(a, render=False).obs


def test_each_perturbation_changes_the_actions(env):
    spec = task_episodes("mw10", "push-wall", 1)[0]
    base, _ = _actions(env, ImperfectExpert(PerturbationConfig.preset("expert")), spec, 20)
    off = PerturbationConfig.preset("expert")
    for knob in ({"tau": 0.3}, {"bias_prob": 1.0}, {"freeze_prob": 1.0},
                 {"delay_prob": 1.0}, {"wrong_prob": 1.0, "wrong_start_frac": 0.0}):
        cfg = PerturbationConfig(**{**off.__dict__, **knob})
        acts, _ = _actions(env, ImperfectExpert(cfg, np.random.default_rng(0)), spec, 20)
        n = min(len(acts), len(base))
        assert not np.allclose(acts[:n], base[:n]), knob


def test_freeze_holds_the_arm(env):
    spec = task_episodes("mw10", "push-wall", 1)[0]
    cfg = PerturbationConfig(tau=0.0, bias_prob=0.0, delay_prob=0.0, wrong_prob=0.0,
                             freeze_prob=1.0, freeze_steps=5)
    acts, _ = _actions(env, ImperfectExpert(cfg, np.random.default_rng(0)), spec, 5)
    assert np.all(acts[:, 3:6] == 0.0)


def test_run_episode_reports_consistent_counts(env):
    spec = task_episodes("mw10", "push-wall", 1)[0]
    res = run_episode(env, ImperfectExpert(PerturbationConfig(), policy_rng(spec)), spec)
    assert 1 <= res.steps <= env.max_steps
    assert res.collided == (res.collision_steps > 0)
    assert 0.0 <= res.final_progress <= 1.0
    assert res.success == (res.final_progress == 1.0)


@pytest.mark.slow
def test_default_preset_is_in_the_papers_regime():
    """About a minute: the tuned preset on mw10 (5 episodes per task) stays near 50-60% success
    and at least 10% collision episodes (measured with 10 per task: 57% / 27%)."""
    from jepa_shield.propose.rates import measure_rates, summarise

    success, collision, n = summarise(measure_rates("mw10", 5, "default"))["all"]
    assert n == 50
    assert 0.40 <= success <= 0.72
    assert collision >= 0.10
