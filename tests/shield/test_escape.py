"""The escape rule (docs/shield.md): from a state already inside its c1 margin, motion that never
reduces the violated clearance (beyond the stated slack) and heads out of it is admissible;
nothing else changes."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from shieldkit import base_emb

from jepa_shield.embodiment import forward
from jepa_shield.shield import Scene, Shield, ShieldConfig
from jepa_shield.types import ACTION_DIM, ActionChunks, RobotState

EMB = base_emb(sensor_margin_m=0.05)  # one sphere r = 0.2 at 0.2 m height: required 0.25
WALL_X = 1.0  # the wall's face; the sphere centre's clearance is WALL_X - x
H, H_EXEC = 8, 2


def _scene() -> Scene:
    return Scene.from_boxes(
        [([WALL_X + 0.5, 0.0, 0.5], [0.5, 3.0, 0.5])],
        [-4.0, -4.0, -0.1],
        [4.0, 4.0, 2.0],
        0.0,
        flat_ground_z=0.0,
    )


def _state(x: float, vx: float = 0.0) -> RobotState:
    z = np.zeros(0)
    return RobotState(
        0.0, z, z, np.array([x, 0.0, 0.0]), np.array([vx, 0.0, 0.0]), np.zeros(3), np.zeros(3)
    )


def _twists(v: np.ndarray) -> ActionChunks:
    """Constant base twists v [K, 3] held for H steps."""
    a = np.zeros((v.shape[0], H, ACTION_DIM))
    a[:, :, 0:3] = v[:, None]
    return ActionChunks(a, EMB.dt, EMB.mask)


def _clearance(x: np.ndarray) -> np.ndarray:
    return _scene().clearance(
        np.stack([x[..., 0], x[..., 1], np.full(x.shape[:-1], 0.2)], -1).reshape(-1, 3)
    )


def test_inside_the_margin_moving_out_is_admissible_holding_or_moving_in_is_not() -> None:
    shield, state = Shield(EMB), _state(WALL_X - 0.22)  # 3 cm inside the 25 cm requirement
    v = shield.check(
        state,
        _twists(np.array([[-0.2, 0, 0], [0.0, 0, 0], [0.2, 0, 0], [0, 0.2, 0]])),
        _scene(),
        H_EXEC,
    )
    assert v.admissible.tolist() == [True, False, False, False]
    assert "c6_escape_no_progress" in v.reasons[1]  # holding still: safe, but no way out
    assert any(r.startswith("c1") for r in v.reasons[2])  # in: reduces the violated clearance
    off = Shield(EMB, ShieldConfig(escape=False)).check(
        state, _twists(np.array([[-0.2, 0, 0]])), _scene(), H_EXEC
    )
    assert not off.admissible[0]  # without the rule every motion is trapped


def test_admitted_escapes_never_come_closer_and_end_further_out() -> None:
    """Whatever is admitted from inside the margin (500 random starts, some with the centre in
    the wall, and twists within the acceleration limits): along the candidate (sampled 32x finer
    than the shield's states) and its braking the clearance never drops below the start's by more
    than the slack, nor into contact from outside it, and the braked rest state is escape_gain_m
    further out (or clear)."""
    from jepa_shield.shield.braking import braking_actions

    cfg, rng, admitted = ShieldConfig(), np.random.default_rng(0), 0
    shield = Shield(EMB, cfg)
    for _ in range(500):
        gap, v0 = (
            rng.uniform(-0.1, 0.249),
            rng.uniform(-0.5, 0.5),
        )  # the centre may start in the wall
        state = _state(WALL_X - gap, v0)
        cand = _twists(np.array([[v0, 0.0, 0.0]]) + rng.uniform(-0.24, 0.24, (1, 3)))
        if not shield.check(state, cand, _scene(), H_EXEC).admissible[0]:
            continue
        admitted += 1
        c0 = float(_clearance(state.base_pose[None, :2])[0])
        floor = (
            c0 - min(cfg.escape_slack_m, max(0.0, c0 - 0.2)) - 1e-6
        )  # never touching if not touching
        fine = forward.rollout(EMB, state, np.repeat(cand.actions, 32, axis=1), EMB.dt / 32)
        assert _clearance(fine.base_pose[0, :, :2]).min() >= floor
        traj = shield.trajectory(state, cand.actions, _scene())
        stop = braking_actions(
            EMB, traj.base_twist[:, H_EXEC - 1], traj.ee_vel[:, H_EXEC - 1], EMB.dt
        )
        brake = forward.continue_rollout(EMB, traj, H_EXEC, stop)
        rest = brake.base_pose[0, -1, :2]
        assert _clearance(brake.base_pose[0, :, :2]).min() >= floor
        assert _clearance(rest[None])[0] >= min(0.25, c0 + cfg.escape_gain_m) - 1e-9
    assert admitted >= 20, admitted


@settings(max_examples=30, deadline=None)
@given(
    gap=st.floats(0.26, 2.0),
    vx=st.floats(-1.5, 1.5),
    vy=st.floats(-1.5, 1.5),
    wz=st.floats(-1.0, 1.0),
)
def test_outside_every_margin_the_rule_changes_nothing(
    gap: float, vx: float, vy: float, wz: float
) -> None:
    state, cand = _state(WALL_X - gap), _twists(np.array([[vx, vy, wz], [0.0, 0.0, 0.0]]))
    on = Shield(EMB).check(state, cand, _scene(), H_EXEC)
    off = Shield(EMB, ShieldConfig(escape=False)).check(state, cand, _scene(), H_EXEC)
    np.testing.assert_array_equal(on.passed, off.passed)
    np.testing.assert_array_equal(on.margin, off.margin)
    assert on.reasons == off.reasons


def test_a_centre_inside_a_box_escapes_without_going_deeper() -> None:
    """Boxes have an exact signed distance: from 5 cm inside the wall, out is admissible, deeper
    and along the face are not."""
    v = Shield(EMB).check(
        _state(WALL_X + 0.05),
        _twists(np.array([[-0.2, 0, 0], [0.2, 0, 0], [0, 0.2, 0]])),
        _scene(),
        H_EXEC,
    )
    assert v.admissible.tolist() == [True, False, False]


def test_a_centre_inside_sampled_geometry_gets_no_escape() -> None:
    """Point clouds give no signed distance inside: fail closed."""
    pts = Scene.from_boxes(
        [([WALL_X + 0.5, 0.0, 0.5], [0.5, 3.0, 0.5])],
        [-4.0, -4.0, -0.1],
        [4.0, 4.0, 2.0],
        0.0,
        as_points_resolution_m=0.02,
    )
    shield = Shield(EMB)
    assert not shield.check(
        _state(WALL_X + 0.05), _twists(np.array([[-0.2, 0, 0]])), pts, H_EXEC
    ).admissible[0]
    assert shield.check(
        _state(WALL_X - 0.22), _twists(np.array([[-0.2, 0, 0]])), pts, H_EXEC
    ).admissible[0]
