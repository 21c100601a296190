"""The one check signature: every check c1..c8 is `check(traj, ctx) -> CheckResult`, and the
Shield's verdict is the loop over `checks.CHECKS` on their views."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from jepa_shield.embodiment import forward, load_embodiment
from jepa_shield.shield import Scene, Shield, braking_actions, checks
from jepa_shield.types import ACTION_DIM, N_CHECKS, ActionChunks

H_EXEC = 2


def _problem(name: str, seed: int):
    emb = load_embodiment(name)
    state = forward.rest_state(emb)
    rng = np.random.default_rng(seed)
    scale = np.array([0.4, 0.3, 0.8, *[0.5] * 6, 1.0])
    a = rng.uniform(-1, 1, (6, 6, ACTION_DIM)) * scale * emb.mask  # [K, H, A]
    ee = np.asarray(state.ee_pos)
    scene = Scene.from_boxes([(tuple(ee + np.array([0.1, 0.05, -0.02])), (0.03, 0.03, 0.03))],
                             ee - 2.0, ee + 2.0, 0.0, flat_ground_z=float(state.base_z))
    return emb, state, a, scene


def test_checks_are_c1_to_c8_in_order() -> None:
    assert len(checks.CHECKS) == N_CHECKS
    assert [c.run.__name__[:2] for c in checks.CHECKS] == [f"c{i}" for i in range(1, N_CHECKS + 1)]


@pytest.mark.parametrize("name", ["sawyer", "mobile_manipulator"])
def test_the_verdict_is_each_check_on_its_view_with_the_tight_allowance(name: str) -> None:
    """Running every check directly (one call each, the tight allowance for the swept ones)
    gives the Shield's pass/fail: the loop and its two-tier allowance change nothing."""
    emb, state, a, scene = _problem(name, 3)
    sh = Shield(emb)
    v = sh.check(state, ActionChunks(a, emb.dt, emb.mask), scene, H_EXEC)
    k = a.shape[0]
    traj = forward.rollout(emb, state, a, emb.dt, terrain=scene.terrain)
    rep = lambda x: np.repeat(np.asarray(x, dtype=np.float64)[None], k, 0)  # noqa: E731
    ctx = checks.CheckContext(emb, scene, actions=a, live=emb.mask, init_qd=rep(state.qd),
                              init_twist=rep(state.base_twist), init_ee_vel=rep(state.ee_vel))
    tw = traj.base_twist[:, H_EXEC - 1]
    cmd = braking_actions(emb, tw, traj.ee_vel[:, H_EXEC - 1], emb.dt, gripper=a[:, H_EXEC - 1, -1])
    brake = forward.continue_rollout(emb, traj, H_EXEC, cmd, terrain=scene.terrain)
    body = checks.base_frame(traj) if emb.moves_base else traj
    views = {"rollout": (traj, ctx), "commanded": (traj, ctx), "body": (body, ctx),
             "brake": (brake, checks.CheckContext(emb, scene, init_twist=tw))}
    for n, check in enumerate(checks.CHECKS):
        t, c = views[check.view]
        if check.swept:
            c = replace(c, allowance=sh._tight_allowance(t))
        assert check.run(t, c).passed.tolist() == v.passed[:, n].tolist(), f"c{n + 1}"
    assert not v.passed.all()  # the problem exercises failures


def test_select_gives_the_candidates_own_results() -> None:
    """A check on a subset of candidates (the two-tier re-check) gives those candidates'
    results: the context's per-candidate fields follow the selection."""
    emb, state, a, scene = _problem("mobile_manipulator", 5)
    k = a.shape[0]
    traj = forward.rollout(emb, state, a, emb.dt, terrain=scene.terrain)
    twist = np.random.default_rng(0).uniform(-0.3, 0.3, (k, 3))
    ctx = checks.CheckContext(emb, scene, actions=a, live=emb.mask,
                              init_qd=np.zeros((k, emb.n_joints)), init_twist=twist,
                              init_ee_vel=np.zeros((k, 3)))
    idx = np.array([4, 1])
    allow = checks.path_allowance(traj)
    sub = forward.rollout(emb, state, a[idx], emb.dt, terrain=scene.terrain)
    for check in (checks.c3_vel_acc, checks.c4_stability, checks.c1_collision):
        whole = check(traj, replace(ctx, allowance=allow))
        part = check(sub, ctx.select(idx, allow[idx]))
        assert part.passed.tolist() == whole.passed[idx].tolist()
        assert part.margin.tolist() == whole.margin[idx].tolist()


def test_a_check_without_a_field_it_cannot_derive_raises() -> None:
    """(Inside the Shield any such error rejects the whole set: shield_internal_error.)"""
    emb, state, a, scene = _problem("sawyer", 0)
    traj = forward.rollout(emb, state, a, emb.dt)
    with pytest.raises(ValueError, match="actions"):
        checks.c3_vel_acc(traj, checks.CheckContext(emb, scene))
