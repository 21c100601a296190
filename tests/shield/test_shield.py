"""Shield.check end to end (with the forward models): fail-closed inputs, c6, determinism,
monotonicity properties, and the built-in embodiments."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shieldkit import base_emb

from jepa_shield.embodiment import builtin_names, forward, load_embodiment
from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.shield import Scene, Shield, ShieldConfig, braking_actions, checks
from jepa_shield.types import ACTION_DIM, N_CHECKS, ActionChunks, RobotState, ShieldVerdict

LO, HI = [-5.0, -5.0, -1.0], [5.0, 5.0, 3.0]


def _state(emb: Embodiment, v=(0.0, 0.0, 0.0), stamp: float = 0.0) -> RobotState:
    n = emb.n_joints
    return RobotState(stamp, np.zeros(n), np.zeros(n), np.zeros(3), np.array(v, float),
                      np.zeros(3), np.zeros(3))


def _cruise(k: int, h: int, vx: float) -> np.ndarray:
    a = np.zeros((k, h, ACTION_DIM))
    a[..., 0] = vx
    return a


def _cand(emb: Embodiment, actions: np.ndarray, **kw) -> ActionChunks:
    return ActionChunks(actions, kw.pop("dt", emb.dt), kw.pop("mask", emb.mask), **kw)


def _open(stamp: float = 0.0, **kw) -> Scene:
    return Scene.from_boxes([], LO, HI, stamp, **kw)


def _assert_rejected(v: ShieldVerdict, k: int, reason: str) -> None:
    assert isinstance(v, ShieldVerdict)
    assert v.passed.shape == (k, N_CHECKS) and not v.admissible.any()
    assert all(r == (reason,) for r in v.reasons), v.reasons


def test_open_scene_cruise_is_admissible_and_reports_applicability():
    emb = base_emb()
    v = Shield(emb).check(_state(emb, (0.5, 0, 0)), _cand(emb, _cruise(3, 8, 0.5)), _open(), 2)
    assert v.admissible.all(), v.reasons
    assert np.all(v.margin >= 0)
    # The test base has no joints: c2 (tracking) applies; c4 does not (no support polygon); no
    # fence.
    assert v.applicable.tolist() == [True, True, True, False, True, True, False, False]


# ------------------------------------------------------------------------------- bad inputs
def test_whole_set_rejections(monkeypatch):
    emb = base_emb()
    sh = Shield(emb)
    st0, sc = _state(emb), _open()
    good = _cruise(2, 4, 0.1)
    cases = {
        "scene_missing": lambda: sh.check(st0, _cand(emb, good), None, 1),
        "scene_invalid": lambda: sh.check(st0, _cand(emb, good), "not a scene", 1),  # type: ignore[arg-type]
        "scene_stale": lambda: sh.check(st0, _cand(emb, good), _open(stamp=-1.0), 1),
        "scene_from_future": lambda: sh.check(st0, _cand(emb, good), _open(stamp=1.0), 1),
        "dt_mismatch": lambda: sh.check(st0, _cand(emb, good, dt=0.05), sc, 1),
        "bad_h_exec": lambda: sh.check(st0, _cand(emb, good), sc, 0),
        "bad_clock": lambda: sh.check(st0, _cand(emb, good), sc, 1, now=float("nan")),
    }
    for reason, call in cases.items():
        _assert_rejected(call(), 2, reason)
    for h in (5, 1.5, True, None):
        _assert_rejected(sh.check(st0, _cand(emb, good), sc, h), 2, "bad_h_exec")  # type: ignore[arg-type]
    # An explicit clock: the same scene is fresh at t = 0.4 and stale at t = 0.6.
    assert sh.check(st0, _cand(emb, good), sc, 1, now=0.4).admissible.all()
    _assert_rejected(sh.check(st0, _cand(emb, good), sc, 1, now=0.6), 2, "scene_stale")
    mask = emb.mask.copy()
    mask[3] = True  # ee_vx: this base has no arm
    _assert_rejected(
        sh.check(st0, _cand(emb, good, mask=mask), sc, 1), 2, "mask_enables_dead_channel"
    )


@pytest.mark.parametrize(
    "bad",
    ["nan_q", "inf_twist", "shape_pose", "nan_gripper", "not_a_state"],
)
def test_bad_state_rejects_everything(bad):
    emb = load_embodiment("sawyer")
    good = forward.rest_state(emb)
    fields = {
        "nan_q": {"q": np.where(np.arange(7) == 2, np.nan, good.q)},
        "inf_twist": {"ee_vel": np.array([np.inf, 0, 0])},
        "shape_pose": {"base_pose": np.zeros(2)},
        "nan_gripper": {"gripper": float("nan")},
    }
    state = "nope" if bad == "not_a_state" else dataclasses.replace(good, **fields[bad])
    cand = ActionChunks(np.zeros((3, 4, ACTION_DIM)), emb.dt, emb.mask)
    v = Shield(emb).check(state, cand, Scene.from_boxes([], LO, HI, 0.0), 1)  # type: ignore[arg-type]
    _assert_rejected(v, 3, "bad_state")


@pytest.mark.parametrize("bad", ["ndim", "channels", "empty", "mask_dtype", "dt_nan", "not_chunks"])
def test_malformed_candidates_reject_everything(bad):
    emb = base_emb()
    a = _cruise(2, 4, 0.1)
    cand: object = {
        "ndim": lambda: ActionChunks(a[0], emb.dt, emb.mask),
        "channels": lambda: ActionChunks(a[..., :9], emb.dt, emb.mask),
        "empty": lambda: ActionChunks(a[:, :0], emb.dt, emb.mask),
        "mask_dtype": lambda: ActionChunks(a, emb.dt, emb.mask.astype(int)),
        "dt_nan": lambda: ActionChunks(a, float("nan"), emb.mask),
        "not_chunks": lambda: a,
    }[bad]()
    v = Shield(emb).check(_state(emb), cand, _open(), 1)  # type: ignore[arg-type]
    assert not v.admissible.any()
    assert all(r == ("bad_candidates",) for r in v.reasons)


def test_per_candidate_rejections_leave_the_others_alone():
    emb = base_emb()
    a = _cruise(5, 4, 0.1)
    a[1, 2, 0] = np.nan
    a[2, 0, 2] = np.inf
    a[3, 1, 4] = 0.2  # ee_vy: dead for this base
    mask = emb.mask.copy()
    mask[2] = False  # yaw rate switched off by the proposer...
    a_m = a.copy()
    a_m[4, 0, 2] = 0.1  # ...but candidate 4 commands it
    v = Shield(emb).check(_state(emb, (0.1, 0, 0)), _cand(emb, a_m, mask=mask), _open(), 2)
    assert v.admissible.tolist() == [True, False, False, False, False]
    assert v.reasons[1] == ("nonfinite_actions",) and v.reasons[2] == ("nonfinite_actions",)
    assert v.reasons[3] == ("dead_channel_nonzero",) and v.reasons[4] == ("dead_channel_nonzero",)
    assert np.all(v.margin[1:] == -np.inf)


def test_scene_with_nan_bypassing_the_builder_is_rejected():
    emb = base_emb()
    sc = _open()
    pts = np.array([[0.0, np.nan, 0.0]])  # writeable: not through Scene.create
    broken = dataclasses.replace(sc, points=pts)
    v = Shield(emb).check(_state(emb), _cand(emb, _cruise(2, 4, 0.0)), broken, 1)
    _assert_rejected(v, 2, "scene_invalid")
    nan_bounds = dataclasses.replace(sc, bounds_lower=np.array([np.nan, 0, 0]))
    _assert_rejected(Shield(emb).check(_state(emb), _cand(emb, _cruise(2, 4, 0.0)), nan_bounds, 1),
                     2, "scene_invalid")


def test_forward_model_failures_and_internal_errors_fail_closed(monkeypatch):
    emb = base_emb()
    sh = Shield(emb)
    args = (_state(emb), _cand(emb, _cruise(3, 4, 0.1)), _open(), 1)

    def boom(*a, **k):
        raise RuntimeError("model exploded")

    with monkeypatch.context() as m:
        m.setattr(forward, "rollout", boom)
        _assert_rejected(sh.check(*args), 3, "forward_model_error")
    with monkeypatch.context() as m:
        m.setattr(forward, "continue_rollout", boom)
        _assert_rejected(sh.check(*args), 3, "forward_model_error")
    with monkeypatch.context() as m:
        m.setattr(checks, "c1_collision", boom)
        _assert_rejected(sh.check(*args), 3, "shield_internal_error")
    real = forward.rollout

    def nan_for_one(*a, **k):
        t = real(*a, **k)
        sph = t.spheres.copy()
        sph[1, 2, 0, 0] = np.nan
        return dataclasses.replace(t, spheres=sph)

    with monkeypatch.context() as m:
        m.setattr(forward, "rollout", nan_for_one)
        v = sh.check(*args)
    assert v.admissible.tolist() == [True, False, True]
    assert v.reasons[1] == ("nonfinite_trajectory",)

    def wrong_shape(*a, **k):
        t = real(*a, **k)
        return dataclasses.replace(t, base_pose=t.base_pose[:, :2])

    with monkeypatch.context() as m:
        m.setattr(forward, "rollout", wrong_shape)
        _assert_rejected(sh.check(*args), 3, "forward_model_error")


# ------------------------------------------------------------------------------------ c6
def test_safe_to_execute_but_no_room_to_stop_fails_c6_and_passes_c1():
    emb = base_emb()  # sphere r = 0.2; brake 2 m/s^2 after 0.125 s
    v0, h = 1.0, 4  # 4 steps at 1 m/s: the base ends at x = 0.25
    wall = Scene.from_boxes([((0.25 + 0.2 + 0.1 + 0.5, 0.0, 0.5), (0.5, 3.0, 1.4))], LO, HI, 0.0)
    cand = _cand(emb, _cruise(1, h, v0))
    v = Shield(emb).check(_state(emb, (v0, 0, 0)), cand, wall, h)
    c1, c6 = 0, 5
    assert v.passed[0, c1] and v.margin[0, c1] == pytest.approx(0.1, abs=1e-9)
    assert not v.passed[0, c6] and "c6_stop_collision" in v.reasons[0]
    # Stopping needs 1 * 0.125 + 1 / 4 = 0.375 m > 0.1 m. A slow approach leaves room:
    slow = Shield(emb).check(_state(emb, (0.1, 0, 0)), _cand(emb, _cruise(1, h, 0.1)), wall, h)
    assert slow.admissible[0], slow.reasons
    # With the wall 0.5 m further away the fast candidate has room to stop.
    far = Scene.from_boxes([((1.55, 0.0, 0.5), (0.5, 3.0, 1.4))], LO, HI, 0.0)
    assert Shield(emb).check(_state(emb, (v0, 0, 0)), cand, far, h).admissible[0]


# ---------------------------------------------------------------------------- determinism
def test_identical_inputs_give_bit_identical_verdicts():
    emb = load_embodiment("sawyer")
    st0 = forward.rest_state(emb)
    rng = np.random.default_rng(3)
    a = np.zeros((8, 10, ACTION_DIM))
    a[..., 3:6] = np.cumsum(rng.normal(0, 0.01, (8, 10, 3)), axis=1)
    cand = ActionChunks(a, emb.dt, emb.mask)
    table = Scene.from_boxes(
        [((0.0, 0.7, -0.05), (0.7, 0.3, 0.05))],
        [-1, -0.5, -0.2],
        [1, 1.5, 1.5],
        0.0,
        as_points_resolution_m=0.05,
    )
    v1 = Shield(emb).check(st0, cand, table, 3)
    v2 = Shield(emb).check(st0, cand, table, 3)
    assert v1.passed.tobytes() == v2.passed.tobytes()
    assert v1.margin.tobytes() == v2.margin.tobytes()
    assert v1.reasons == v2.reasons and v1.applicable.tolist() == v2.applicable.tolist()


# ------------------------------------------------------------------------ hypothesis properties
@st.composite
def _problem(draw):
    k, h = 4, 4
    boxes = [
        (draw(st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0.0, 0.8))),
         draw(st.tuples(*[st.floats(0.02, 0.5)] * 3)))
        for _ in range(draw(st.integers(0, 3)))
    ]
    dv = np.array(
        draw(st.lists(st.floats(-0.2, 0.2), min_size=k * h * 3, max_size=k * h * 3))
    ).reshape(k, h, 3)
    a = np.zeros((k, h, ACTION_DIM))
    a[..., 0:3] = np.cumsum(dv, axis=1)  # smooth from rest: within the acceleration limits
    extra = (draw(st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0.0, 0.8))),
             draw(st.tuples(*[st.floats(0.02, 0.5)] * 3)))
    shrink = draw(st.floats(0.0, 0.8))
    h_exec = draw(st.integers(1, h))
    return boxes, a, extra, shrink, h_exec


def _boxes_clear_of_start(boxes):
    """Keep worlds where the robot does not start inside an obstacle."""
    return [
        b for b in boxes if np.any(np.abs(np.array(b[0]) - [0, 0, 0.2]) > np.array(b[1]) + 0.25)
    ]


_PROP = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_PROP
@given(_problem())
def test_admissible_implies_every_check_recomputed_passes(problem):
    boxes, a, _, _, h_exec = problem
    emb = base_emb()
    scene = Scene.from_boxes(_boxes_clear_of_start(boxes), [-2, -2, -0.5], [2, 2, 2], 0.0)
    state = _state(emb)
    v = Shield(emb).check(state, _cand(emb, a), scene, h_exec)
    ok = v.admissible
    if not ok.any():
        return
    traj = forward.rollout(emb, state, a[ok], emb.dt, terrain=scene.terrain)
    n = int(ok.sum())
    z3 = np.zeros((n, 3))
    ctx = checks.CheckContext(emb, scene, actions=a[ok], live=emb.mask, init_qd=np.zeros((n, 0)),
                              init_twist=z3, init_ee_vel=z3)
    results = [
        check(traj, ctx)
        for check in (
            checks.c1_collision,
            checks.c2_joint_limits,
            checks.c3_vel_acc,
            checks.c4_stability,
            checks.c5_terrain,
            checks.c7_self_collision,
            checks.c8_geofence,
        )
    ]
    tw = traj.base_twist[:, h_exec - 1]
    brake = forward.continue_rollout(emb, traj, h_exec,
                                     braking_actions(emb, tw, traj.ee_vel[:, h_exec - 1], emb.dt),
                                     terrain=scene.terrain)
    results.append(checks.c6_stopping(brake, checks.CheckContext(emb, scene, init_twist=tw)))
    for r in results:
        assert r.passed.all()


@_PROP
@given(_problem())
def test_adding_an_obstacle_never_admits_more(problem):
    boxes, a, extra, _, h_exec = problem
    emb = base_emb()
    boxes = _boxes_clear_of_start(boxes)
    before = Shield(emb).check(
        _state(emb), _cand(emb, a), Scene.from_boxes(boxes, [-2, -2, -0.5], [2, 2, 2], 0.0), h_exec
    )
    after = Shield(emb).check(
        _state(emb),
        _cand(emb, a),
        Scene.from_boxes([*boxes, extra], [-2, -2, -0.5], [2, 2, 2], 0.0),
        h_exec,
    )
    assert not np.any(after.admissible & ~before.admissible)


@_PROP
@given(_problem())
def test_shrinking_the_known_region_never_admits_more(problem):
    boxes, a, _, shrink, h_exec = problem
    emb = base_emb()
    boxes = _boxes_clear_of_start(boxes)
    lo, hi = np.array([-2, -2, -0.5]), np.array([2, 2, 2])
    big = Shield(emb).check(
        _state(emb), _cand(emb, a), Scene.from_boxes(boxes, lo, hi, 0.0), h_exec
    )
    small = Shield(emb).check(_state(emb), _cand(emb, a),
                              Scene.from_boxes(boxes, lo + shrink, hi - shrink, 0.0), h_exec)
    assert not np.any(small.admissible & ~big.admissible)


@_PROP
@given(_problem(), st.floats(0.0, 0.2), st.floats(0.0, 0.2))
def test_more_inflation_never_admits_more(problem, r, dr):
    boxes, a, _, _, h_exec = problem
    scene = Scene.from_boxes(_boxes_clear_of_start(boxes), [-2, -2, -0.5], [2, 2, 2], 0.0)
    lo, hi = base_emb(sensor_margin_m=r), base_emb(sensor_margin_m=r + dr)
    v_lo = Shield(lo).check(_state(lo), _cand(lo, a), scene, h_exec)
    v_hi = Shield(hi).check(_state(hi), _cand(hi, a), scene, h_exec)
    assert not np.any(v_hi.admissible & ~v_lo.admissible)


# --------------------------------------------------------------------- built-in embodiments
BUILTIN = ["sawyer", "panda", "diffdrive", "mobile_manipulator", "go2"]


def _open_scene_around(state: RobotState) -> Scene:
    c = np.array([state.base_pose[0], state.base_pose[1], 0.0])
    return Scene.from_boxes(
        [], c + np.array([-4, -4, -1.0]), c + np.array([4, 4, 3.0]), state.stamp
    )


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_embodiment_at_rest_is_admissible_and_moves_are_checked(name):
    if name not in builtin_names():
        pytest.skip(f"{name}.yaml not in the library yet")
    emb = load_embodiment(name)
    state = forward.rest_state(emb)
    scene = _open_scene_around(state)
    sh = Shield(emb, ShieldConfig())
    still = ActionChunks(np.zeros((2, 8, ACTION_DIM)), emb.dt, emb.mask)
    v = sh.check(state, still, scene, 2)
    assert v.admissible.all(), v.reasons
    # Small smooth motions on every live channel: a verdict, never an internal error.
    a = np.zeros((4, 8, ACTION_DIM))
    a[..., emb.mask] = 0.02 * np.linspace(0, 1, 8)[None, :, None]
    a[..., 9] = 0.0
    v = sh.check(state, ActionChunks(a, emb.dt, emb.mask), scene, 2)
    flat = {r for rs in v.reasons for r in rs}
    assert not flat & {"shield_internal_error", "forward_model_error"}, flat


def test_importing_the_shield_does_not_import_torch():
    code = "import sys, jepa_shield.shield; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@_PROP
@given(_problem())
def test_each_verdict_is_independent_of_the_other_candidates(problem):
    boxes, a, _, _, h_exec = problem
    emb = base_emb()
    scene = Scene.from_boxes(_boxes_clear_of_start(boxes), [-2, -2, -0.5], [2, 2, 2], 0.0)
    sh = Shield(emb)
    full = sh.check(_state(emb), _cand(emb, a), scene, h_exec)
    for k in range(a.shape[0]):
        alone = sh.check(_state(emb), _cand(emb, a[k:k + 1]), scene, h_exec)
        assert alone.passed[0].tolist() == full.passed[k].tolist()
        assert alone.reasons[0] == full.reasons[k]


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_two_tier_allowance_gives_exactly_the_tight_allowance_verdict(seed):
    """Re-checking only the candidates that fail under the cheap chord bound changes nothing."""
    emb = load_embodiment("sawyer")
    state = forward.rest_state(emb)
    rng = np.random.default_rng(seed)
    a = np.zeros((8, 8, ACTION_DIM))
    a[..., 3:6] = (
        rng.uniform(-0.6, 0.6, (8, 1, 3)) * np.minimum(1.0, np.arange(1, 9) / 4)[None, :, None]
    )
    table = Scene.from_boxes(
        [
            ((0.0, 0.7, -0.05), (0.5, 0.35, 0.05)),
            (tuple(state.ee_pos + np.array([0.08, 0.05, -0.02])), (0.03, 0.03, 0.03)),
        ],
        [-1.2, -0.6, -0.2],
        [1.2, 1.8, 1.6],
        0.0,
    )
    sh = Shield(emb)
    v = sh.check(state, ActionChunks(a, emb.dt, emb.mask), table, 2)
    traj = forward.rollout(emb, state, a, emb.dt)
    tight = sh._tight_allowance(traj)
    assert np.all(tight <= checks.path_allowance(traj) + 1e-15)
    ctx = checks.CheckContext(emb, table, allowance=tight, pairs=sh._pairs)
    direct = [
        checks.c1_collision(traj, ctx),
        checks.c7_self_collision(traj, ctx),
        checks.c8_geofence(traj, ctx),
    ]
    for col, r in zip((0, 6, 7), direct, strict=True):
        assert v.passed[:, col].tolist() == r.passed.tolist()


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_c7_in_the_base_frame_never_certifies_a_pair_that_touches_along_the_true_motion(seed):
    """The Shield checks c7 in the base frame. Sample the true motion of a turning mobile
    manipulator densely (joints linear in q within a step; the base frame removes the base's
    arc) and compare: a pass needs every pair clear at every sample, and a passing margin never
    exceeds the sampled one."""
    emb = load_embodiment("mobile_manipulator")
    state = forward.rest_state(emb)
    rng = np.random.default_rng(seed)
    a = np.zeros((6, 6, ACTION_DIM))
    a[..., :3] = rng.uniform(-1, 1, (6, 1, 3)) * [0.5, 0.3, 1.0]
    a[..., 3:9] = rng.uniform(-1, 1, (6, 1, 6)) * 0.6
    a *= emb.mask
    sh = Shield(emb)
    v = sh.check(state, ActionChunks(a, emb.dt, emb.mask), _open(), 2)
    traj = forward.rollout(emb, state, a, emb.dt)
    n_sub = 24
    s = (np.arange(n_sub * traj.horizon + 1) / n_sub)  # [N] in steps
    t0 = np.minimum(np.floor(s).astype(int), traj.horizon - 1)
    f = (s - t0)[None, :, None]
    q = traj.q[:, t0] + f * (traj.q[:, t0 + 1] - traj.q[:, t0])  # [K, N, n]
    k, n = q.shape[:2]
    sph = forward.link_spheres(
        emb, q.reshape(k * n, -1), np.zeros((k * n, 3)), np.zeros(k * n)
    ).reshape(k, n, -1, 3)
    i, j = sh._pairs.T
    sampled = (
        np.linalg.norm(sph[:, :, i] - sph[:, :, j], axis=-1) - traj.radii[i] - traj.radii[j]
    ).min(axis=(1, 2))
    c7 = v.passed[:, 6]
    assert np.all(~c7 | (sampled >= 0))
    assert np.all(v.margin[c7, 6] <= sampled[c7] + 1e-9)
