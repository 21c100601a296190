"""The certified stop: d = v t_react + v^2 / (2 a), and a discrete profile that covers it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shieldkit import DT, base_emb

from jepa_shield.embodiment import forward
from jepa_shield.shield import braking_actions, braking_horizon, certified_stop, stopping_distance
from jepa_shield.types import RobotState


@pytest.mark.parametrize(("v", "a", "tr"), [(1.0, 2.0, 0.1), (0.0, 1.0, 0.3), (2.5, 5.0, 0.0)])
def test_stopping_distance_formula(v, a, tr):
    assert stopping_distance(v, a, tr) == pytest.approx(v * tr + v * v / (2 * a))


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 2.0), st.floats(-1.0, 1.0))
def test_discrete_braking_travels_at_least_the_continuous_distance_and_stops(v, wz):
    emb = base_emb()  # decel 2 m/s^2, reaction 0.125 s, dt 0.0625
    lim = emb.limits
    acts = braking_actions(emb, np.array([[v, 0.0, wz]]), np.zeros((1, 3)), DT)
    assert np.all(acts[0, -1] == 0.0)  # at rest at the end
    travelled = float(np.sum(acts[0, :, 0]) * DT)
    d = float(stopping_distance(v, lim.brake_decel_mps2, lim.reaction_time_s))
    assert d - 1e-12 <= travelled <= d + v * DT + 1e-12
    speeds = acts[0, :, 0]
    assert np.all(np.diff(speeds) <= 1e-15)  # never speeds up
    n_react = int(np.ceil(lim.reaction_time_s / DT - 1e-9))
    assert np.all(speeds[:n_react] == v)  # full speed during the reaction time


def _moving(v: float) -> RobotState:
    return RobotState(
        0.0, np.zeros(0), np.zeros(0), np.zeros(3), np.array([v, 0, 0]), np.zeros(3), np.zeros(3)
    )


def test_braking_rollout_covers_the_stopping_distance():
    emb = base_emb()
    v = 1.5
    motion = braking_actions(emb, np.array([[v, 0, 0]]), np.zeros((1, 3)), DT)
    assert motion.shape[1] == braking_horizon(emb, np.array([[v, 0, 0]]), np.zeros((1, 3)), DT)
    traj = forward.rollout(emb, _moving(v), motion, DT)
    d = stopping_distance(v, emb.limits.brake_decel_mps2, emb.limits.reaction_time_s)
    assert traj.base_pose[0, -1, 0] >= d - 1e-12
    assert np.all(traj.base_twist[0, -1] == 0.0)


def test_the_stop_command_brakes_at_once_and_the_certified_motion_dominates_it():
    """F1 commands deceleration from its first step; a robot that keeps its velocity for the
    reaction time before following it moves no faster, step by step, than c6's manoeuvre
    (braking_actions), which covers d(v)."""
    emb = base_emb()  # decel 2 m/s^2, reaction 0.125 s = 2 steps of DT
    v = 1.5
    command = certified_stop(emb, _moving(v), DT)[:, 0]  # [Hb']
    np.testing.assert_allclose(command[:3], v - emb.limits.brake_decel_mps2 * DT * np.arange(1, 4))
    motion = braking_actions(emb, np.array([[v, 0, 0]]), np.zeros((1, 3)), DT)[0, :, 0]  # [Hb]
    n_react = round(emb.limits.reaction_time_s / DT)
    assert n_react == 2 and np.all(motion[:n_react] == v)
    delayed = np.concatenate([np.full(n_react, v), command])[: motion.shape[0]]
    assert delayed.shape == motion.shape and np.all(delayed <= motion)
    assert command[-1] == 0.0 and motion[-1] == 0.0


@pytest.mark.parametrize("h_exec", [1, 2, 3])
def test_f1_issued_at_every_decision_comes_to_rest_within_the_stopping_distance(h_exec):
    """The ladder re-plans F1 from the measured velocity at each decision and executes its
    first h_exec steps: the robot must still come to rest, within d(v) (a hold in the command
    would be repeated at each decision and never end)."""
    emb = base_emb()
    v = 1.5
    state, x = _moving(v), 0.0
    for _ in range(40):
        chunk = certified_stop(emb, state, DT)[:h_exec]
        traj = forward.rollout(emb, state, chunk[None], DT)
        x += float(traj.base_pose[0, -1, 0])
        state = _moving(float(traj.base_twist[0, -1, 0]))
    assert state.base_twist[0] == 0.0
    assert x <= stopping_distance(v, emb.limits.brake_decel_mps2, emb.limits.reaction_time_s)


def test_braking_zeroes_dead_channels_and_holds_the_gripper():
    from jepa_shield.embodiment import load_embodiment

    emb = load_embodiment("sawyer")
    acts = braking_actions(emb, np.ones((2, 3)), np.array([[0.5, 0, 0], [0, 0, 0]]), emb.dt,
                           gripper=np.array([1.0, -1.0]))
    assert np.all(acts[..., ~emb.mask] == 0.0)
    assert np.all(acts[0, :, 9] == 1.0) and np.all(acts[1, :, 9] == -1.0)
    assert acts[0, 0, 3] == 0.5 and acts[1, 0, 3] == 0.0
