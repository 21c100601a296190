import numpy as np
import pytest

from jepa_shield.score import ScoreWeights, control_cost, score_candidates
from jepa_shield.types import ACTION_DIM, ActionChunks, RiskEstimate


def _risk(k: int, **over: np.ndarray) -> RiskEstimate:
    base = {n: np.zeros(k) for n in ("p_prog", "p_coll", "p_stuck", "p_fail", "u")}
    base.update(over)
    return RiskEstimate(**base)


def _cand(actions: np.ndarray) -> ActionChunks:
    return ActionChunks(actions, 0.05, np.ones(ACTION_DIM, dtype=bool))


def test_score_is_the_papers_linear_cost():
    w = ScoreWeights(prog=2.0, coll=3.0, stuck=5.0, fail=7.0, u=11.0, ctrl=0.0)
    r = _risk(
        2,
        p_prog=np.array([0.5, 0.1]),
        p_coll=np.array([0.1, 0.2]),
        p_stuck=np.array([0.0, 0.3]),
        p_fail=np.array([0.2, 0.0]),
        u=np.array([0.01, 0.02]),
    )
    j = score_candidates(r, _cand(np.zeros((2, 4, ACTION_DIM))), w)
    expected = -2 * r.p_prog + 3 * r.p_coll + 5 * r.p_stuck + 7 * r.p_fail + 11 * r.u
    np.testing.assert_allclose(j, expected)


def test_higher_collision_risk_costs_more_and_progress_less():
    r = _risk(2, p_coll=np.array([0.1, 0.9]))
    j = score_candidates(r, _cand(np.zeros((2, 4, ACTION_DIM))))
    assert j[1] > j[0]
    r = _risk(2, p_prog=np.array([0.9, 0.1]))
    j = score_candidates(r, _cand(np.zeros((2, 4, ACTION_DIM))))
    assert j[0] < j[1]


def test_control_cost_hand_computed():
    a = np.zeros((1, 3, ACTION_DIM))
    a[0, :, 3] = [0.0, 1.0, 0.0]  # second difference of vx: -2
    w = ScoreWeights(jerk=1.0, effort=1.0, deviation=0.0)
    # jerk: mean over the one second difference of 4.0; effort: mean over steps of (0, 1, 0)
    assert control_cost(a, None, w)[0] == pytest.approx(4.0 + 1.0 / 3.0)
    nominal = np.zeros((3, ACTION_DIM))
    w = ScoreWeights(jerk=0.0, effort=0.0, deviation=1.0)
    assert control_cost(a, nominal, w)[0] == pytest.approx(1.0 / 3.0)


def test_smooth_chunk_is_cheaper_than_jerky_one():
    smooth = np.tile(np.linspace(0, 0.2, 8)[None, :, None], (1, 1, ACTION_DIM))
    jerky = smooth.copy()
    jerky[0, ::2] *= -1
    cost = control_cost(np.concatenate([smooth, jerky]))
    assert cost[0] < cost[1]


def test_realised_cost_is_j_on_realised_outcomes_for_arrays_and_tensors() -> None:
    import torch

    from jepa_shield.score import realised_cost

    w = ScoreWeights()
    coll, prog, stuck, fail = (
        np.array([1.0, 0.0]),
        np.array([0.2, 0.1]),
        np.array([0.0, 1.0]),
        np.zeros(2),
    )
    cost = realised_cost(coll, prog, stuck, fail, w)
    assert cost.tolist() == pytest.approx([-w.prog * 0.2 + w.coll, -w.prog * 0.1 + w.stuck])
    as_tensor = realised_cost(*(torch.from_numpy(x) for x in (coll, prog, stuck, fail)), w)
    assert as_tensor.numpy().tolist() == pytest.approx(cost.tolist())
