"""Known-answer and property tests of the individual checks on hand-built trajectories."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from shieldkit import DT, arm_emb, base_emb, legged_emb, line_spheres, make_traj

from jepa_shield.embodiment import load_embodiment
from jepa_shield.shield import Heightmap, Scene, checks

BIG_LO, BIG_HI = [-5.0, -5.0, -1.0], [5.0, 5.0, 3.0]
THIN_WALL = ((0.0, 0.0, 0.5), (0.005, 0.5, 0.5))  # centre, half extents: 1 cm thick at x = 0


def _scene(boxes=(), **kw):
    return Scene.from_boxes(list(boxes), BIG_LO, BIG_HI, 0.0, **kw)


def _ctx(emb, scene=None, **kw):
    return checks.CheckContext(emb, _scene() if scene is None else scene, **kw)


# ------------------------------------------------------------------------------------------ c1
@pytest.mark.parametrize("as_points", [None, 0.01])
def test_c1_catches_thin_obstacle_between_two_states(as_points):
    scene = _scene([THIN_WALL], as_points_resolution_m=as_points)
    traj = make_traj(line_spheres([-1.0, 0.0, 0.5], [1.0, 0.0, 0.5], 1), [0.05])
    # Neither sampled state is anywhere near the wall: an endpoint-only check would admit it.
    assert np.all(scene.clearance(traj.spheres.reshape(-1, 3)) > 0.5)
    res = checks.c1_collision(traj, _ctx(base_emb(), scene))
    assert not res.passed[0] and res.margin[0] < 0 and res.codes[0] == "c1_collision"


def test_c1_passes_a_path_that_clears_the_obstacle_and_fails_a_grazing_one():
    wall = ((0.0, 0.0, 0.5), (0.005, 0.3, 2.0))  # ends at y = 0.3
    scene = _scene([wall])
    clear = make_traj(line_spheres([-1.0, 0.36, 0.5], [1.0, 0.36, 0.5], 1), [0.05])
    graze = make_traj(line_spheres([-1.0, 0.34, 0.5], [1.0, 0.34, 0.5], 1), [0.05])
    r_clear = checks.c1_collision(clear, _ctx(base_emb(), scene))
    r_graze = checks.c1_collision(graze, _ctx(base_emb(), scene))
    # The margin is a certified lower bound of the true one (0.01 m).
    assert r_clear.passed[0] and 0.0 <= r_clear.margin[0] <= 0.01 + 1e-12
    assert not r_graze.passed[0]


def test_c1_sensor_margin_inflates_the_spheres():
    scene = _scene([((1.0, 0.0, 0.5), (0.1, 0.1, 0.1))])  # face at x = 0.9
    traj = make_traj(line_spheres([0.0, 0.0, 0.5], [0.8, 0.0, 0.5], 4), [0.05])  # 0.05 from face
    assert checks.c1_collision(traj, _ctx(base_emb(sensor_margin_m=0.0499), scene)).passed[0]
    assert not checks.c1_collision(traj, _ctx(base_emb(sensor_margin_m=0.0501), scene)).passed[0]


def test_c1_unknown_space_outside_bounds_counts_as_occupied():
    scene = Scene.from_boxes([], [-1, -1, 0], [1, 1, 1], 0.0)
    inside = make_traj(line_spheres([0, 0, 0.5], [0.5, 0, 0.5], 2), [0.1])
    leaving = make_traj(line_spheres([0, 0, 0.5], [1.2, 0, 0.5], 2), [0.1])
    assert checks.c1_collision(inside, _ctx(base_emb(), scene)).passed[0]
    assert not checks.c1_collision(leaving, _ctx(base_emb(), scene)).passed[0]


def test_c1_fails_closed_without_geometry():
    traj = make_traj(np.zeros((2, 3, 0, 3)), [])
    res = checks.c1_collision(traj, _ctx(base_emb()))
    assert not res.passed.any() and res.codes == ("c1_no_geometry",) * 2


@st.composite
def _world_and_path(draw):
    n_box = draw(st.integers(1, 4))
    boxes = []
    for _ in range(n_box):
        c = draw(st.tuples(*[st.floats(-1.5, 1.5)] * 2, st.floats(0.0, 1.0)))
        h = draw(st.tuples(*[st.floats(0.005, 0.4)] * 3))
        boxes.append((c, h))
    steps = draw(st.integers(1, 5))
    pts = np.array(draw(st.lists(st.tuples(*[st.floats(-2, 2)] * 2, st.floats(0.2, 1.5)),
                                 min_size=steps + 1, max_size=steps + 1)))
    r = draw(st.floats(0.0, 0.3))
    dr = draw(st.floats(0.0, 0.3))
    return boxes, pts, r, dr


@settings(max_examples=60, deadline=None)
@given(_world_and_path(), st.booleans())
def test_c1_rejection_at_inflation_r_stays_a_rejection_at_larger_r(world, as_points):
    boxes, pts, r, dr = world
    scene = _scene(boxes, as_points_resolution_m=0.05 if as_points else None)
    traj = make_traj(pts[None, :, None], [0.05])
    lo = checks.c1_collision(traj, _ctx(base_emb(sensor_margin_m=r), scene))
    hi = checks.c1_collision(traj, _ctx(base_emb(sensor_margin_m=r + dr), scene))
    if not lo.passed[0]:
        assert not hi.passed[0]


@settings(max_examples=25, deadline=None)
@given(_world_and_path())
def test_c1_point_cloud_never_admits_what_exact_boxes_reject(world):
    """The sampled-surface path is conservative w.r.t. the exact solid (lower-bound distances)."""
    boxes, pts, r, _ = world
    traj = make_traj(pts[None, :, None], [0.05])
    emb = base_emb(sensor_margin_m=r)
    exact = checks.c1_collision(traj, _ctx(emb, _scene(boxes)))
    sampled = checks.c1_collision(traj, _ctx(emb, _scene(boxes, as_points_resolution_m=0.05)))
    if not exact.passed[0]:
        # A swept path that ends inside a solid can only be admitted by surface samples if it
        # never crosses a surface; our paths start outside the boxes (checked below) or fail.
        start_inside = _scene(boxes).clearance(pts[:1])[0] < 0
        assert start_inside or not sampled.passed[0]


# ------------------------------------------------------------------------------------------ c2
def test_c2_value_exactly_on_the_joint_limit_passes_beyond_fails():
    emb = load_embodiment("sawyer")
    hi = np.array([j.upper for j in emb.kinematics.joints])
    lo = np.array([j.lower for j in emb.kinematics.joints])
    q = np.repeat(((lo + hi) / 2)[None, None], 3, axis=1)  # [1, 3, n]
    on = q.copy()
    on[0, 2, 3] = hi[3]
    beyond = q.copy()
    beyond[0, 2, 3] = np.nextafter(hi[3], np.inf)
    below = q.copy()
    below[0, 1, 0] = np.nextafter(lo[0], -np.inf)
    s = np.zeros((1, 3, 1, 3))
    r_on = checks.c2_joint_limits(make_traj(s, [0.1], q=on), _ctx(emb))
    assert r_on.passed[0] and r_on.margin[0] == 0.0
    for bad in (beyond, below):
        res = checks.c2_joint_limits(make_traj(s, [0.1], q=bad), _ctx(emb))
        assert not res.passed[0] and res.codes[0] == "c2_joint_limit"


def test_c2_untracked_candidates_fail():
    traj = make_traj(np.zeros((3, 2, 1, 3)), [0.1], tracked=np.array([True, False, True]))
    res = checks.c2_joint_limits(traj, _ctx(base_emb()))
    assert res.passed.tolist() == [True, False, True]
    assert res.codes[1] == "c2_untracked" and res.margin[1] < 0


# ------------------------------------------------------------------------------------------ c3
def _c3(emb, traj, actions=None, init_twist=None, init_qd=None):
    k = traj.k
    a = np.zeros((k, traj.horizon, 10)) if actions is None else actions
    return checks.c3_vel_acc(
        traj,
        _ctx(
            emb,
            actions=a,
            live=emb.mask,
            init_qd=np.zeros((k, emb.n_joints)) if init_qd is None else init_qd,
            init_twist=np.zeros((k, 3)) if init_twist is None else init_twist,
            init_ee_vel=np.zeros((k, 3)),
        ),
    )


def test_c3_velocity_exactly_on_the_limit_passes_beyond_fails():
    emb = base_emb()  # base_lin_vel 2.0, acc 4.0
    s = np.zeros((1, 3, 1, 3))
    init = np.array([[2.0, 0.0, 0.0]])
    on = make_traj(s, [0.1], base_twist=np.array([[[2.0, 0, 0], [2.0, 0, 0]]]))
    beyond = make_traj(
        s, [0.1], base_twist=np.array([[[2.0, 0, 0], [np.nextafter(2.0, 3.0), 0, 0]]])
    )
    r_on = _c3(emb, on, init_twist=init)
    assert r_on.passed[0] and r_on.margin[0] == 0.0
    assert not _c3(emb, beyond, init_twist=init).passed[0]
    # The commanded value counts too, even if the model executed less.
    cmd = np.zeros((1, 2, 10))
    cmd[0, 1, 0] = 2.5
    assert not _c3(emb, on, actions=cmd, init_twist=init).passed[0]


def test_c3_acceleration_from_the_initial_state_on_the_limit_passes_beyond_fails():
    emb = base_emb()  # base_lin_acc 4.0 m/s^2, dt 0.0625: 0.25 m/s per step exactly
    s = np.zeros((1, 2, 1, 3))
    on = make_traj(s, [0.1], base_twist=np.array([[[0.25, 0, 0]]]))
    beyond = make_traj(s, [0.1], base_twist=np.array([[[np.nextafter(0.25, 1.0), 0, 0]]]))
    assert _c3(emb, on).passed[0]
    assert not _c3(emb, beyond).passed[0]
    # The same step from a moving initial state is a small acceleration: passes.
    assert _c3(emb, beyond, init_twist=np.array([[0.2, 0, 0]])).passed[0]


def test_c3_joint_velocity_and_acceleration_limits():
    emb = arm_emb()  # 2 rad/s, 16 rad/s^2: 16 * 0.0625 = 1 rad/s per step, all exact
    vmax = emb.kinematics.joints[0].vel_limit
    amax = emb.kinematics.joints[0].acc_limit
    n = emb.n_joints
    s = np.zeros((1, 2, 1, 3))
    q = np.zeros((1, 2, n))
    init = np.zeros((1, n))
    init[0, 0] = vmax
    qd_on = np.zeros((1, 1, n))
    qd_on[0, 0, 0] = vmax
    traj = make_traj(s, [0.1], q=q, qd=qd_on)
    assert _c3(emb, traj, init_qd=init).passed[0]
    qd_over = qd_on.copy()
    qd_over[0, 0, 0] = np.nextafter(vmax, np.inf)
    assert not _c3(emb, make_traj(s, [0.1], q=q, qd=qd_over), init_qd=init).passed[0]
    acc_on = np.zeros((1, 1, n))
    acc_on[0, 0, 0] = amax * DT
    assert _c3(emb, make_traj(s, [0.1], q=q, qd=acc_on)).passed[0]
    acc_on[0, 0, 0] = np.nextafter(amax * DT, np.inf)
    assert not _c3(emb, make_traj(s, [0.1], q=q, qd=acc_on)).passed[0]


# ------------------------------------------------------------------------------------------ c4
def _zmp_traj(twists):
    tw = np.asarray(twists, float)[None]  # [1, T, 3]
    t = tw.shape[1]
    return make_traj(np.zeros((1, t + 1, 1, 3)), [0.1], base_twist=tw)


def test_c4_zmp_inside_at_constant_velocity_outside_under_hard_braking():
    emb = legged_emb()  # support polygon +-0.15 x +-0.1, com 0.3 m, margin 0.02
    scene = _scene()
    steady = checks.c4_stability(
        _zmp_traj([[1.0, 0, 0]] * 3), _ctx(emb, scene, init_twist=np.array([[1.0, 0, 0]]))
    )
    assert steady.applicable and steady.passed[0]
    assert steady.margin[0] == pytest.approx(0.1 - 0.02)
    # Stopping from 1 m/s in one 0.0625 s step: a = 16 m/s^2, ZMP shift 0.3/9.81*16 = 0.49 m.
    hard = checks.c4_stability(
        _zmp_traj([[0.0, 0, 0]]), _ctx(emb, scene, init_twist=np.array([[1.0, 0, 0]]))
    )
    assert not hard.passed[0] and hard.codes[0] == "c4_zmp"
    # A gentle deceleration (0.25 m/s per step = 4 m/s^2 -> 0.12 m shift) is fine along x (0.15).
    gentle = checks.c4_stability(
        _zmp_traj([[0.75, 0, 0]]), _ctx(emb, scene, init_twist=np.array([[1.0, 0, 0]]))
    )
    assert not gentle.passed[0] or gentle.margin[0] >= 0  # consistent sign
    assert gentle.margin[0] == pytest.approx(min(0.15 - 0.3 / 9.81 * 4.0, 0.1) - 0.02)


def test_c4_centripetal_acceleration_counts():
    emb = legged_emb()
    turning = [[1.0, 0, 2.0]] * 2  # a_y = v w = 2 m/s^2 -> 0.061 m sideways; support half-width 0.1
    res = checks.c4_stability(_zmp_traj(turning), _ctx(emb, init_twist=np.array([[1.0, 0, 2.0]])))
    assert res.margin[0] == pytest.approx(0.1 - 0.3 / 9.81 * 2.0 - 0.02)


def test_c4_does_not_apply_to_fixed_arms():
    res = checks.c4_stability(
        _zmp_traj([[0, 0, 0]]), _ctx(load_embodiment("sawyer"), init_twist=np.zeros((1, 3)))
    )
    assert not res.applicable and res.passed.all()


# ------------------------------------------------------------------------------------------ c5
def _ramp(grad: float, res: float = 0.5, n: int = 12) -> Heightmap:
    x = np.arange(n) * res - 3.0
    z = np.repeat((grad * x)[None], n, axis=0)
    return Heightmap.create(z, (-3.0, -3.0), res)


def test_c5_slope_exactly_on_the_limit_passes_beyond_fails():
    hm = _ramp(0.5)  # heights are exact multiples of 0.25: the gradient is exactly 0.5
    limit = float(np.arctan(0.5))
    assert hm.slope_rad.max() == limit
    pose = np.zeros((1, 3, 3))
    pose[0, :, 0] = [0.0, 0.1, 0.2]
    traj = make_traj(np.zeros((1, 3, 1, 3)), [0.1], base_pose=pose)
    scene = _scene(heightmap=hm)
    on = checks.c5_terrain(
        traj, _ctx(base_emb(dynamics={"max_slope_rad": limit, "max_step_m": 1.0}), scene)
    )
    below = checks.c5_terrain(
        traj,
        _ctx(
            base_emb(dynamics={"max_slope_rad": float(np.nextafter(limit, 0)), "max_step_m": 1.0}),
            scene,
        ),
    )
    assert on.passed[0] and on.margin[0] == 0.0
    assert not below.passed[0] and below.codes[0] == "c5_slope_step"


def test_c5_step_height_and_unknown_terrain():
    z = np.zeros((20, 20))
    z[:, 12:] = 0.1  # a 10 cm step at x = 0.2 (res 0.05, origin -0.4)
    hm = Heightmap.create(z, (-0.4, -0.4), 0.05)
    scene = _scene(heightmap=hm)
    emb = base_emb(
        geometry={
            "footprint": [[-0.05, -0.05], [0.05, -0.05], [0.05, 0.05], [-0.05, 0.05]],
            "spheres": [{"link": "base", "pos": [0, 0, 0.2], "radius": 0.1}],
        }
    )
    pose = np.zeros((1, 2, 3))
    flat = make_traj(np.zeros((1, 2, 1, 3)), [0.1], base_pose=pose)
    pose_step = pose.copy()
    pose_step[0, 1, 0] = 0.3  # crosses the step within one control step
    over = make_traj(np.zeros((1, 2, 1, 3)), [0.1], base_pose=pose_step)
    assert checks.c5_terrain(flat, _ctx(emb, scene)).passed[0]
    assert not checks.c5_terrain(over, _ctx(emb, scene)).passed[0]
    pose_out = pose.copy()
    pose_out[0, 1, 0] = 2.0  # off the map
    off = checks.c5_terrain(
        make_traj(np.zeros((1, 2, 1, 3)), [0.1], base_pose=pose_out), _ctx(emb, scene)
    )
    assert not off.passed[0] and off.codes[0] == "c5_terrain_unknown"
    no_terrain = Scene.from_boxes([], BIG_LO, BIG_HI, 0.0, flat_ground_z=None)
    res = checks.c5_terrain(flat, _ctx(emb, no_terrain))
    assert not res.passed[0] and res.codes[0] == "c5_terrain_unknown"


def test_c5_does_not_apply_to_arms():
    res = checks.c5_terrain(
        make_traj(np.zeros((1, 2, 1, 3)), [0.1]),
        _ctx(
            load_embodiment("sawyer"), Scene.from_boxes([], BIG_LO, BIG_HI, 0.0, flat_ground_z=None)
        ),
    )
    assert not res.applicable and res.passed[0]


# ------------------------------------------------------------------------------------------ c7
def test_c7_non_adjacent_spheres_crossing_between_states_collide():
    emb = load_embodiment("sawyer")
    links = ("base", "right_j2")  # two apart in the chain: checked
    sph = np.zeros((1, 2, 2, 3))
    sph[0, 0] = [[-0.5, 0, 0.5], [0.5, 0, 0.5]]
    sph[0, 1] = [[0.5, 0, 0.5], [-0.5, 0, 0.5]]  # they swap places through each other
    traj = make_traj(sph, [0.05, 0.05], links=links)
    pairs = checks.self_collision_pairs(emb, links)
    assert pairs.tolist() == [[0, 1]]
    res = checks.c7_self_collision(traj, _ctx(emb, pairs=pairs))
    assert not res.passed[0] and res.codes[0] == "c7_self_collision"
    # Adjacent links (and the ignore list) are not checked.
    assert checks.self_collision_pairs(emb, ("right_j1", "right_j2")).shape == (0, 2)
    apart = sph.copy()
    apart[0, 1] = apart[0, 0]
    ok = checks.c7_self_collision(
        make_traj(apart, [0.05, 0.05], links=links), _ctx(emb, pairs=pairs)
    )
    assert ok.passed[0] and ok.margin[0] == pytest.approx(0.9)


# ------------------------------------------------------------------------------------------ c8
def test_c8_geofence_and_forbidden_boxes_are_swept():
    fence = [[-1, -1], [1, -1], [1, 1], [-1, 1]]
    emb = base_emb(geofence=fence)
    inside = make_traj(line_spheres([-0.5, 0, 0.5], [0.5, 0, 0.5], 1), [0.2])
    out = make_traj(line_spheres([-0.5, 0, 0.5], [0.9, 0, 0.5], 1), [0.2])
    assert checks.c8_geofence(inside, _ctx(emb)).passed[0]
    r = checks.c8_geofence(out, _ctx(emb))
    assert not r.passed[0] and r.margin[0] <= -0.1 + 1e-12  # a bound: at most the end state's
    # A thin site-level forbidden box between two states.
    site = Scene.from_boxes([], BIG_LO, BIG_HI, 0.0, forbidden=[((-0.01, -2, -1), (0.01, 2, 3))])
    res = checks.c8_geofence(inside, _ctx(base_emb(), site))
    assert res.applicable and not res.passed[0]
    # No fence, no forbidden region, no height band: not applicable.
    assert not checks.c8_geofence(inside, _ctx(base_emb())).applicable


def test_c8_non_convex_site_geofence():
    l_shape = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    scene = Scene.from_boxes([], BIG_LO, BIG_HI, 0.0, geofences=[l_shape])
    # The straight path from (1.5, 0.5) to (0.5, 1.5) cuts the notch corner at (1, 1).
    cut = make_traj(line_spheres([1.5, 0.5, 0.5], [0.5, 1.5, 0.5], 1), [0.05])
    around = make_traj(
        np.array([[[[1.5, 0.5, 0.5]], [[0.5, 0.5, 0.5]], [[0.5, 1.5, 0.5]]]]), [0.05]
    )
    assert not checks.c8_geofence(cut, _ctx(base_emb(), scene)).passed[0]
    assert checks.c8_geofence(around, _ctx(base_emb(), scene)).passed[0]


# ------------------------------------------------------------------------------------------ c6
def test_c6_braking_path_into_a_wall_fails_clear_path_passes():
    emb = base_emb()
    wall = _scene([((0.6, 0.0, 0.5), (0.05, 2.0, 2.0))])  # face at x = 0.55
    short = make_traj(line_spheres([0.0, 0, 0.2], [0.3, 0, 0.2], 3), [0.2])  # stops at 0.5
    long = make_traj(line_spheres([0.0, 0, 0.2], [0.4, 0, 0.2], 3), [0.2])  # reaches 0.6
    v = np.zeros((1, 3))
    assert checks.c6_stopping(short, _ctx(emb, wall, init_twist=v)).passed[0]
    res = checks.c6_stopping(long, _ctx(emb, wall, init_twist=v))
    assert not res.passed[0] and res.codes[0] == "c6_stop_collision"
    untracked = make_traj(short.spheres, [0.2], tracked=np.array([False]))
    res = checks.c6_stopping(untracked, _ctx(emb, wall, init_twist=v))
    assert not res.passed[0] and res.codes[0] == "c6_stop_untracked"


def test_path_allowance_is_zero_for_pure_translation_and_grows_with_rotation():
    spheres = line_spheres([0, 0, 0.2], [1, 0, 0.2], 2)
    assert np.all(checks.path_allowance(make_traj(spheres, [0.1])) == 0.0)
    pose = np.zeros((1, 3, 3))
    pose[0, :, 2] = [0.0, 0.2, 0.4]
    turning = make_traj(spheres, [0.1], base_pose=pose)
    assert np.all(checks.path_allowance(turning) > 0)


@settings(max_examples=10, deadline=None)
@given(
    _world_and_path(), st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0.0, 1.0))
)
def test_c1_adding_points_never_turns_a_rejection_into_a_pass(world, extra_centre):
    boxes, pts, r, _ = world
    traj = make_traj(pts[None, :, None], [0.05])
    emb = base_emb(sensor_margin_m=r)
    few = checks.c1_collision(traj, _ctx(emb, _scene(boxes, as_points_resolution_m=0.08)))
    more = checks.c1_collision(
        traj,
        _ctx(emb, _scene([*boxes, (extra_centre, (0.1, 0.1, 0.1))], as_points_resolution_m=0.08)),
    )
    assert not (more.passed[0] and not few.passed[0])


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 0.4), st.floats(-0.5, 0.5))
def test_curvature_allowance_bounds_the_true_arc_of_every_sphere(seed, dq_max, dyaw):
    """Linear joint (and yaw) interpolation between two states: every sphere centre stays within
    the allowance of its chord (checked on a fine sub-sampling with the real FK)."""
    from jepa_shield.embodiment import forward

    emb = load_embodiment("mobile_manipulator")
    rng = np.random.default_rng(seed)
    lo = np.array([j.lower for j in emb.kinematics.joints])
    hi = np.array([j.upper for j in emb.kinematics.joints])
    q0 = rng.uniform(lo, hi)
    q1 = np.clip(q0 + rng.uniform(-dq_max, dq_max, q0.shape), lo, hi)
    s = np.linspace(0.0, 1.0, 41)[:, None]
    q = q0 + s * (q1 - q0)  # [N, n]
    pose = np.zeros((41, 3))
    pose[:, 2] = s[:, 0] * dyaw  # turning on the spot: the base origin does not move
    sph = forward.link_spheres(emb, q, pose, np.zeros(41))  # [N, S, 3]
    traj = make_traj(sph[[0, -1]][None], [x.radius for x in emb.geometry.spheres],
                     base_pose=pose[[0, -1]][None], q=q[[0, -1]][None])
    allow = checks.path_allowance(traj)[0, 0]
    chord = sph[0] + s[:, :, None] * (sph[-1] - sph[0])  # [N, S, 3]
    deviation = np.max(np.linalg.norm(sph - chord, axis=-1))
    assert deviation <= allow + 1e-12
    tight = checks.midpoint_allowance(traj, sph[20][None, None])[0, 0]  # s = 1/2 is sample 20
    assert deviation <= tight + 1e-12


@settings(max_examples=30, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-0.5, 0.5), st.floats(-2.0, 2.0))
@example(1.0, 0.0, 2.2250738585e-313)  # a subnormal turn: sin(x) / x loses its precision
def test_midpoint_allowance_bounds_a_turning_base(vx, vy, wz):
    """A holonomic base on its exact constant-twist arc, spheres offset from the origin."""
    from jepa_shield.embodiment import forward

    emb = load_embodiment("go2")
    dt = 0.1
    s = np.linspace(0.0, 1.0, 41)
    poses = np.stack(
        [
            checks.se2_midpoint(np.zeros((1, 1, 3)), np.array([[[vx, vy, wz]]]), 2 * dt * f)[0, 0]
            for f in s
        ]
    )  # the arc at fraction f (half of 2 f dt)
    sph = forward.link_spheres(emb, np.zeros((41, 0)), poses, np.full(41, 0.3))
    traj = make_traj(sph[[0, -1]][None], [x.radius for x in emb.geometry.spheres], dt=dt,
                     base_pose=poses[[0, -1]][None], base_twist=np.array([[[vx, vy, wz]]]))
    mid = forward.link_spheres(emb, np.zeros((1, 0)), checks.se2_midpoint(
        poses[None, :1], np.array([[[vx, vy, wz]]]), dt)[0], np.full(1, 0.3))
    assert np.allclose(mid[0], sph[20])
    chord = sph[0] + s[:, None, None] * (sph[-1] - sph[0])
    deviation = np.max(np.linalg.norm(sph - chord, axis=-1))
    assert deviation <= checks.path_allowance(traj)[0, 0] + 1e-12
    assert deviation <= checks.midpoint_allowance(traj, mid[None])[0, 0] + 1e-12


@settings(max_examples=30, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-2.0, 2.0), st.floats(-3.0, 3.0))
def test_se2_midpoint_is_half_a_step_on_the_arc(v, wz, yaw0):
    """Known answer: from (1, 2, yaw0) at forward speed v and yaw rate wz, half a step of dt
    lands at radius v / wz on the circle: (sin(wz h), 1 - cos(wz h)) v / wz in the start frame."""
    dt, h = 0.1, 0.05
    pose0 = np.array([[[1.0, 2.0, yaw0]]])
    got = checks.se2_midpoint(pose0, np.array([[[v, 0.0, wz]]]), dt)[0, 0]
    if abs(wz) < 1e-12:
        fwd, side = v * h, 0.0
    else:
        fwd, side = v * np.sin(wz * h) / wz, v * (1.0 - np.cos(wz * h)) / wz
    c, s = np.cos(yaw0), np.sin(yaw0)
    np.testing.assert_allclose(
        got, [1.0 + c * fwd - s * side, 2.0 + s * fwd + c * side, yaw0 + wz * h], atol=1e-12
    )


def test_midpoint_allowance_from_a_given_chord_allowance_is_exact():
    """The Shield passes the chord allowance it already has (M/8); M/32 is then its quarter,
    bit for bit."""
    from jepa_shield.embodiment import forward

    emb = load_embodiment("mobile_manipulator")
    rng = np.random.default_rng(4)
    a = rng.uniform(-0.2, 0.2, (5, 6, 10)) * emb.mask
    traj = forward.rollout(emb, forward.rest_state(emb), a, emb.dt)
    mid = traj.spheres[:, 1:] + rng.normal(0, 1e-3, traj.spheres[:, 1:].shape)
    np.testing.assert_array_equal(checks.midpoint_allowance(traj, mid, checks.path_allowance(traj)),
                                  checks.midpoint_allowance(traj, mid))
