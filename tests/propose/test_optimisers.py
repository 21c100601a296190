"""MPPI and CEM improve the objective over their warm start on simple reach tasks."""

from __future__ import annotations

import numpy as np
import pytest
from _propose_fixtures import embodiment, kinematic_forward, observation, start_state

from jepa_shield.config import ConfigError
from jepa_shield.propose import CEM, MPPI, CEMConfig, MPPIConfig, ObjectiveConfig
from jepa_shield.propose.mppi import softmin_weights
from jepa_shield.propose.objective import goal_distance
from jepa_shield.propose.optimise import Archive, Problem
from jepa_shield.types import ACTION_DIM, Observation

H = 15


def away_policy(direction: np.ndarray, channels: slice):
    """A poor warm start: creep the wrong way at constant speed."""

    def policy(obs: Observation, emb, horizon: int) -> np.ndarray:
        chunk = np.zeros((horizon, ACTION_DIM))
        chunk[:, channels] = direction
        return chunk

    return policy


CASES = {
    "arm": ("test_arm", np.array([0.15, 0.1, -0.1]), np.array([-0.1, 0.0, 0.0]), slice(3, 6)),
    "diffdrive": ("test_diffdrive", np.array([1.0, 0.4]), np.array([-0.2, 0.0, 0.0]), slice(0, 3)),
    "mobile": ("test_mobile", np.array([0.3, 0.3, 0.0]), np.array([0.0, 0.0, 0.0]), slice(0, 3)),
}


def _optimisers(policy):
    return {
        "mppi": MPPI(policy, MPPIConfig(horizon=H, samples=48, iterations=4), kinematic_forward),
        "cem": CEM(policy, CEMConfig(horizon=H, samples=48, iterations=4), kinematic_forward),
    }


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("which", ["mppi", "cem"])
def test_improves_over_warm_start(case: str, which: str) -> None:
    name, offset, direction, channels = CASES[case]
    emb = embodiment(name)
    state = start_state(emb)
    here = np.asarray(state.ee_pos) if offset.shape[0] == 3 else np.asarray(state.base_pose[:2])
    goal = here + offset
    policy = away_policy(direction, channels)
    obs = observation(emb, state, goal)
    opt = _optimisers(policy)[which]
    cand = opt.propose(obs, emb, 6, np.random.default_rng(0))
    prob = Problem.build(obs, emb, policy, H, kinematic_forward, ObjectiveConfig())
    warm_cost = prob.cost(prob.warm[None])[0]
    costs = prob.cost(cand.actions)
    assert costs[0] < 0.8 * warm_cost, (costs[0], warm_cost)
    assert np.all(np.diff(costs) >= -1e-9)  # best first
    traj = kinematic_forward(emb, state, cand.actions[:1], emb.dt)
    warm_traj = kinematic_forward(emb, state, prob.warm[None], emb.dt)
    final = goal_distance(traj, emb, goal)[0, -1]
    assert final < goal_distance(warm_traj, emb, goal)[0, -1]
    assert final < np.linalg.norm(offset)  # it moved toward the goal


def test_more_iterations_do_not_hurt_the_best_candidate() -> None:
    emb = embodiment("test_arm")
    state = start_state(emb)
    goal = np.asarray(state.ee_pos) + np.array([0.2, 0.0, 0.0])
    policy = away_policy(np.zeros(3), slice(3, 6))
    obs = observation(emb, state, goal)
    prob = Problem.build(obs, emb, policy, H, kinematic_forward, ObjectiveConfig())
    best = []
    for iters in (1, 6):
        opt = MPPI(policy, MPPIConfig(horizon=H, samples=32, iterations=iters), kinematic_forward)
        best.append(prob.cost(opt.propose(obs, emb, 4, np.random.default_rng(5)).actions[:1])[0])
    assert best[1] <= best[0]


def test_optimisers_read_the_robot_state_from_extras() -> None:
    emb = embodiment("test_arm")
    state = start_state(emb)
    goal = np.asarray(state.ee_pos) + np.array([0.1, 0.0, 0.0])
    opt = _optimisers(away_policy(np.zeros(3), slice(3, 6)))["mppi"]
    a = opt.propose(observation(emb, state, goal), emb, 3, np.random.default_rng(0))
    moved = type(state)(**{**state.__dict__, "ee_pos": np.asarray(state.ee_pos) + 0.05})
    b = opt.propose(observation(emb, moved, goal), emb, 3, np.random.default_rng(0))
    assert not np.array_equal(a.actions, b.actions)


def test_softmin_weights() -> None:
    w = softmin_weights(np.array([3.0, 1.0, 2.0, 1.0]), 0.1)
    assert w.sum() == pytest.approx(1.0)
    assert w[1] == pytest.approx(w[3]) and w[1] > w[2] > w[0]
    flat = softmin_weights(np.ones(4), 0.1)  # equal costs: plain average
    assert np.allclose(flat, 0.25)


def test_archive_keeps_the_k_best_distinct() -> None:
    ar = Archive(3)
    a = np.arange(5, dtype=float)[:, None, None] * np.ones((5, 2, ACTION_DIM))
    ar.add(a, np.array([5.0, 1.0, 4.0, 2.0, 3.0]))
    ar.add(a[1:2], np.array([1.0]))  # a duplicate does not take a second slot
    assert np.array_equal(ar.best()[:, 0, 0], [1.0, 3.0, 4.0])
    small = Archive(4)
    small.add(a[:1], np.array([0.0]))
    assert small.best().shape[0] == 4  # padded with the best


def test_presets() -> None:
    assert MPPIConfig.preset("fast").samples < MPPIConfig.preset("default").samples
    assert CEMConfig.preset("fast").iterations < CEMConfig.preset("default").iterations
    with pytest.raises(
        ConfigError, match="unknown MPPI preset 'huge'; known: \\['default', 'fast'\\]"
    ):
        MPPIConfig.preset("huge")


def test_a_scene_in_the_context_steers_the_optimisers_clear_of_obstacles() -> None:
    """A block sits on the straight line from the tool to the goal: with the shield's scene in the
    context the best MPPI and CEM candidates pass it with more clearance than without, and the
    objective's clearance term is 0 far from everything."""
    from jepa_shield.propose.context import with_context
    from jepa_shield.propose.objective import clearance_shortfall
    from jepa_shield.shield import Scene

    emb = embodiment("test_arm")
    state = start_state(emb)
    start = np.asarray(state.ee_pos)
    goal = start + np.array([0.3, 0.0, 0.0])
    block = Scene.from_boxes([((start + np.array([0.15, 0.0, 0.0])).tolist(), [0.02, 0.02, 0.02])],
                             [-3.0, -3.0, -3.0], [3.0, 3.0, 3.0], 0.0)
    policy = away_policy(np.zeros(3), slice(3, 6))
    plain = observation(emb, state, goal)
    aware = with_context(plain, scene=block)
    for name, opt in _optimisers(policy).items():
        closest = []
        for obs in (plain, aware):
            best = opt.propose(obs, emb, 4, np.random.default_rng(0)).actions[:1]
            traj = kinematic_forward(emb, state, best, emb.dt)
            closest.append(block.clearance(traj.spheres[0].reshape(-1, 3)).min())
        assert closest[1] > closest[0] + 0.01, (name, closest)
    far = Scene.from_boxes(
        [([2.5, 2.5, 2.5], [0.01, 0.01, 0.01])], [-3.0, -3.0, -3.0], [3.0, 3.0, 3.0], 0.0
    )
    traj = kinematic_forward(emb, state, np.zeros((2, H, len(emb.mask))), emb.dt)
    np.testing.assert_array_equal(clearance_shortfall(traj, emb, far, 0.03), 0.0)
