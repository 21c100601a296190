"""The compiled shield kernels against the NumPy forms of the same bounds (and brute force)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from shieldkit import arm_emb

from jepa_shield.shield import Heightmap, Scene, checks, kernels


def _brute_force(sph: np.ndarray, radii: np.ndarray, pairs: np.ndarray, bends: np.ndarray,
                 allow: np.ndarray) -> np.ndarray:
    """Every pair, every step: exact point-to-segment distance of the centres' difference, less
    the allowance of each of the two paths that can bend."""
    out = np.full(sph.shape[0], np.inf)
    for k in range(sph.shape[0]):
        for i, j in pairs:
            rel, req = sph[k, :, i] - sph[k, :, j], radii[i] + radii[j]
            out[k] = min(out[k], np.min(np.linalg.norm(rel, axis=1)) - req)
            for t in range(rel.shape[0] - 1):
                d = rel[t + 1] - rel[t]
                u = np.clip(-rel[t] @ d / max(d @ d, 1e-300), 0.0, 1.0)
                out[k] = min(
                    out[k],
                    np.linalg.norm(rel[t] + u * d) - req - (bends[i] + bends[j]) * allow[k, t],
                )
    return out


@settings(max_examples=80, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.integers(1, 4),
    st.integers(0, 10),
    st.integers(2, 9),
    st.integers(1, 4),
    st.booleans(),
)
def test_self_collision_margin_is_the_exact_bound_or_below(
    seed: int, k: int, t: int, s: int, n_groups: int, shuffled: bool
) -> None:
    """Any grouping of the spheres and any order of the pairs: the verdict of brute force."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(-0.5, 0.5, (k, 1, s, 3))
    sph = start + np.cumsum(rng.normal(0, 0.05, (k, t + 1, s, 3)), axis=1)
    radii = rng.uniform(0.02, 0.2, s)
    group = rng.integers(0, n_groups, s).astype(np.intp)
    pairs = np.array([(i, j) for i in range(s) for j in range(i + 1, s)], dtype=np.intp).reshape(
        -1, 2
    )
    order = (
        rng.permutation(len(pairs))
        if shuffled
        else np.lexsort((pairs[:, 1], pairs[:, 0], group[pairs[:, 1]], group[pairs[:, 0]]))
    )
    pairs = np.ascontiguousarray(pairs[order])
    allow = rng.uniform(0, 0.01, (k, t))
    bends = rng.integers(0, 2, s).astype(np.float64)
    got, settled = kernels.self_collision_margin(sph, radii, pairs, group, bends, allow)
    want = _brute_force(sph, radii, pairs, bends, allow)
    # Pass/fail is exact; a margin is never above the exact one (the broad phase may certify
    # with a smaller gap; a failing candidate is settled at its first negative margin).
    np.testing.assert_array_equal(got >= 0, want >= 0)
    assert np.all(got[want >= 0] <= want[want >= 0] + 1e-12)
    # A settled failure fails whatever the allowance, zero included.
    assert np.all(got[settled] < 0)
    assert np.all(_brute_force(sph, radii, pairs, bends, np.zeros_like(allow))[settled] < 0)


# ------------------------------------------------------------------ swept clearance (c1, c8)
def _tracks(
    rng: np.random.Generator, k: int, t: int, s: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    start = rng.uniform(-0.6, 0.6, (k, 1, s, 3))
    centres = start + np.cumsum(rng.normal(0, 0.08, (k, t + 1, s, 3)), axis=1)
    return centres, rng.uniform(0.01, 0.1, s), rng.uniform(0, 0.01, (k, t))


def _assert_same_verdict(got: np.ndarray, want: np.ndarray) -> None:
    """Same pass/fail; identical margin where a candidate passes (failing margins are any
    negative number: the refinement order may settle them on different sub-chords)."""
    np.testing.assert_array_equal(got >= 0, want >= 0)
    ok = want >= 0
    np.testing.assert_allclose(got[ok], want[ok], rtol=0, atol=1e-12)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 4), st.integers(0, 6), st.integers(1, 4),
       st.integers(0, 4), st.integers(1, 10))
def test_compiled_sweep_equals_numpy_sweep_on_box_scenes(seed, k, t, s, n_boxes, depth) -> None:
    rng = np.random.default_rng(seed)
    centres, req, allow = _tracks(rng, k, t, s)
    lo = rng.uniform(-0.8, 0.6, (n_boxes, 3))
    boxes = [
        (tuple(a + h), tuple(h))
        for a, h in zip(lo, rng.uniform(0.01, 0.3, (n_boxes, 3)), strict=True)
    ]
    scene = Scene.from_boxes(boxes, [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], 0.0)
    cfg = checks.SweepConfig(max_depth=depth, max_refine=50)
    want = checks.swept_margin(centres, req, allow, scene.clearance, cfg)
    prim = checks.scene_primitive_field(scene)
    assert prim is not None
    got, settled = kernels.swept_margin(centres, req, allow, prim, depth, 50)
    _assert_same_verdict(got, want)
    zero = checks.swept_margin(centres, req, np.zeros_like(allow), scene.clearance, cfg)
    assert np.all(got[settled] < 0) and np.all(zero[settled] < 0)  # fails whatever the allowance


def _convex_polygon(rng: np.random.Generator) -> np.ndarray:
    n = int(rng.integers(3, 8))
    angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    angles = (
        angles if np.all(np.diff(angles) > 1e-3) else np.linspace(0, 2 * np.pi, n, endpoint=False)
    )
    r = rng.uniform(0.4, 1.2)
    poly = rng.uniform(-0.2, 0.2, 2) + r * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return poly[::-1] if rng.random() < 0.5 else poly  # either orientation


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 4), st.integers(0, 6), st.integers(1, 4))
def test_compiled_sweep_equals_numpy_sweep_on_fences(seed, k, t, s) -> None:
    rng = np.random.default_rng(seed)
    centres, req, allow = _tracks(rng, k, t, s)
    fences = [_convex_polygon(rng) for _ in range(int(rng.integers(0, 3)))]
    lo = rng.uniform(-0.8, 0.6, (int(rng.integers(0, 3)), 3))
    forbidden = [
        (tuple(a), tuple(a + h)) for a, h in zip(lo, rng.uniform(0.01, 0.3, lo.shape), strict=True)
    ]
    scene = Scene.create(0.0, [-2.0] * 3, [2.0] * 3, geofences=fences, forbidden=forbidden)
    emb = arm_emb(geofence_z=(float(rng.uniform(-1.0, -0.3)), float(rng.uniform(0.3, 1.0))))
    region = checks.FenceRegion.of(emb, scene)
    prim = region.primitive
    assert region.applies and prim is not None
    cfg = checks.SweepConfig()
    want = checks.swept_margin(centres, req, allow, region.field, cfg)
    got, settled = kernels.swept_margin(centres, req, allow, prim, cfg.max_depth, cfg.max_refine)
    _assert_same_verdict(got, want)
    zero = checks.swept_margin(centres, req, np.zeros_like(allow), region.field, cfg)
    assert np.all(got[settled] < 0) and np.all(zero[settled] < 0)  # fails whatever the allowance


def test_non_convex_fence_takes_the_general_path() -> None:
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    scene = Scene.create(0.0, [-3.0] * 3, [3.0] * 3, geofences=[ell])
    emb = arm_emb()
    region = checks.FenceRegion.of(emb, scene)
    assert region.applies and region.primitive is None


def test_work_bound_fails_the_candidate_in_both_forms() -> None:
    """A sweep grazing a box needs many bisections; with a budget of 3 both forms fail it, and
    with the default budget both pass it."""
    scene = Scene.from_boxes([((0.0, 0.0, 0.0), (0.1, 0.1, 0.1))], [-1.0] * 3, [1.0] * 3, 0.0)
    x = np.linspace(-0.5, 0.5, 3)
    centres = np.stack([x, np.full(3, 0.21), np.zeros(3)], axis=-1)[None, :, None]  # [1, 3, 1, 3]
    req, allow = np.array([0.1]), np.zeros((1, 2))
    prim = checks.scene_primitive_field(scene)
    for budget, passes in ((3, False), (20_000, True)):
        cfg = checks.SweepConfig(max_refine=budget)
        want = checks.swept_margin(centres, req, allow, scene.clearance, cfg)
        got, _ = kernels.swept_margin(centres, req, allow, prim, cfg.max_depth, budget)
        assert bool(want[0] >= 0) == bool(got[0] >= 0) == passes


# ------------------------------------------------------------------------------ curvature
def _numpy_curvature(sph, radii, pose, z, q) -> np.ndarray:
    origin = np.concatenate([pose[..., :2], z[..., None]], axis=-1)
    rho = np.zeros(sph.shape[0])
    if sph.shape[2]:
        rho = (
            2.0 * np.max(np.linalg.norm(sph - origin[:, :, None], axis=-1), axis=(1, 2))
            + radii.max()
        )
        if q.shape[-1]:
            rho = np.maximum(rho, 1.0)
    dq = np.sum(np.abs(np.diff(q, axis=1)), axis=-1) if q.shape[-1] else 0.0
    dyaw = np.abs(np.diff(pose[..., 2], axis=1))
    arc = np.linalg.norm(np.diff(pose[..., :2], axis=1), axis=-1) / np.sinc(dyaw / (2 * np.pi))
    return rho[:, None] * (dq + dyaw) ** 2 + arc * dyaw


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 3), st.integers(0, 7))
def test_curvature_kernel_matches_the_formula(seed, s, n) -> None:
    rng = np.random.default_rng(seed)
    k, t = 3, 5
    pose = np.cumsum(rng.normal(0, 0.1, (k, t + 1, 3)), axis=1)
    pose[0, 2:, 2] = pose[0, 1, 2]  # some steps without a turn
    z, q = rng.uniform(0, 1, (k, t + 1)), np.cumsum(rng.normal(0, 0.1, (k, t + 1, n)), axis=1)
    sph, radii = rng.normal(0, 0.5, (k, t + 1, s, 3)), rng.uniform(0.01, 0.2, s)
    np.testing.assert_allclose(
        kernels.curvature(sph, radii, pose, z, q),
        _numpy_curvature(sph, radii, pose, z, q),
        rtol=1e-12,
        atol=1e-15,
    )


# ------------------------------------------------------------------------------ heightmap
def test_heightmap_interpolation_matches_the_bilinear_formula_and_propagates_nan() -> None:
    rng = np.random.default_rng(5)
    z = rng.uniform(0, 0.3, (6, 9))
    hm = Heightmap.create(z, (-1.0, -0.5), 0.25)
    xy = rng.uniform(-1.5, 2.0, (200, 2))  # inside and outside the map (clamped)
    fx = np.clip((xy[:, 0] + 1.0) / 0.25, 0, 8.0)
    fy = np.clip((xy[:, 1] + 0.5) / 0.25, 0, 5.0)
    x0, y0 = np.minimum(np.floor(fx).astype(int), 7), np.minimum(np.floor(fy).astype(int), 4)
    tx, ty = fx - x0, fy - y0
    want = ((1 - ty) * ((1 - tx) * z[y0, x0] + tx * z[y0, x0 + 1])
            + ty * ((1 - tx) * z[y0 + 1, x0] + tx * z[y0 + 1, x0 + 1]))
    np.testing.assert_allclose(hm.height(xy), want, rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        hm.height(xy.reshape(20, 10, 2)), want.reshape(20, 10), rtol=0, atol=1e-15
    )
    assert hm.gradient(xy).shape == (200, 2)
    assert np.isnan(hm.height(np.array([[np.nan, 0.0]]))[0])
    assert np.all(np.isnan(hm.gradient(np.array([[0.0, np.nan]]))[0]))


# ------------------------------------------------------------------------------------ ZMP
@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 6))
def test_zmp_kernel_matches_the_cart_table_formula(seed, t) -> None:
    rng = np.random.default_rng(seed)
    k, h, dt, g = 4, 0.4, 0.05, checks.GRAVITY_MPS2
    twist, init = rng.normal(0, 0.5, (k, t, 3)), rng.normal(0, 0.5, (k, 3))
    yaw, grad = rng.uniform(-3, 3, (k, t)), rng.normal(0, 0.1, (k, t, 2))
    poly = np.array([[-0.3, -0.2], [0.3, -0.2], [0.3, 0.2], [-0.3, 0.2]])
    dv = np.diff(np.concatenate([init[:, None], twist], axis=1)[..., :2], axis=1) / dt
    acc = np.stack(
        [dv[..., 0] - twist[..., 2] * twist[..., 1], dv[..., 1] + twist[..., 2] * twist[..., 0]], -1
    )
    c, s = np.cos(yaw), np.sin(yaw)
    grad_b = np.stack(
        [c * grad[..., 0] + s * grad[..., 1], -s * grad[..., 0] + c * grad[..., 1]], -1
    )
    zmp = -(h / g) * acc - h * grad_b  # [K, T, 2]
    edges = [
        np.min(
            ((zmp[..., 0] - a[0]) * -(b[1] - a[1]) + (zmp[..., 1] - a[1]) * (b[0] - a[0]))
            / np.hypot(*(b - a)),
            axis=1,
        )
        for a, b in zip(poly, np.roll(poly, -1, 0), strict=True)
    ]
    want = np.min(np.stack(edges), axis=0)
    np.testing.assert_allclose(
        kernels.zmp_margin(twist, init, dt, h, yaw, grad, poly), want, atol=1e-12
    )


def test_kernels_fail_closed_on_non_finite_input() -> None:
    """NaN or inf centres or allowances fail the candidate (and only it) in every kernel."""
    rng = np.random.default_rng(7)
    centres, req, allow = _tracks(rng, 3, 4, 2)
    scene = Scene.from_boxes([], [-5.0] * 3, [5.0] * 3, 0.0)
    prim = checks.scene_primitive_field(scene)
    pairs = np.array([[0, 1]], dtype=np.intp)
    for poison in (np.nan, np.inf):
        c, a = centres.copy(), allow.copy()
        c[0, 2, 1, 0] = poison
        a[1, 3] = poison
        swept = kernels.swept_margin(c, req, a, prim, 10, 20_000)[0]
        self_col = kernels.self_collision_margin(
            c, np.full(2, 0.01), pairs, np.zeros(2, dtype=np.intp), np.ones(2), a
        )[0]
        for m in (swept, self_col):
            assert m[0] == -np.inf and m[1] == -np.inf and m[2] >= 0

    twist = rng.normal(0, 0.1, (2, 3, 3))
    twist[0, 1, 0] = np.nan
    poly = np.array([[-0.3, -0.2], [0.3, -0.2], [0.3, 0.2], [-0.3, 0.2]])
    zmp = kernels.zmp_margin(
        twist, np.zeros((2, 3)), 0.05, 0.4, np.zeros((2, 3)), np.zeros((2, 3, 2)), poly
    )
    assert zmp[0] == -np.inf and np.isfinite(zmp[1])


# ------------------------------------------------------------ midpoint deviation, base frame
@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 3), st.integers(1, 5), st.integers(0, 4))
def test_midpoint_deviation_is_the_largest_distance_to_the_chord_midpoint(seed, k, t, s) -> None:
    rng = np.random.default_rng(seed)
    sph, mid = rng.normal(size=(k, t + 1, s, 3)), rng.normal(size=(k, t, s, 3))
    want = (
        np.linalg.norm(mid - 0.5 * (sph[:, :-1] + sph[:, 1:]), axis=-1).max(axis=-1)
        if s
        else np.zeros((k, t))
    )
    np.testing.assert_allclose(kernels.midpoint_deviation(sph, mid), want, atol=1e-12)
    if s:  # a NaN anywhere in a step makes its deviation infinite (compiled max would drop it)
        mid[0, 0, -1, 1] = np.nan
        assert kernels.midpoint_deviation(sph, mid)[0, 0] == np.inf


def test_base_frame_keeps_every_distance_and_is_the_fk_at_the_origin() -> None:
    from jepa_shield.embodiment import forward, load_embodiment

    emb = load_embodiment("mobile_manipulator")
    state = forward.rest_state(emb)
    rng = np.random.default_rng(4)
    a = rng.normal(0, 0.3, (3, 6, 10)) * emb.mask
    traj = forward.rollout(emb, state, a, emb.dt)
    assert np.ptp(traj.base_pose[..., 2]) > 0.01  # the base turns
    local = checks.base_frame(traj)
    def dists(x: np.ndarray) -> np.ndarray:
        return np.linalg.norm(x[:, :, :, None] - x[:, :, None], axis=-1)

    np.testing.assert_allclose(dists(local.spheres), dists(traj.spheres), atol=1e-12)
    k, t1 = traj.q.shape[:2]
    at_origin = forward.link_spheres(
        emb, traj.q.reshape(k * t1, -1), np.zeros((k * t1, 3)), np.zeros(k * t1)
    )
    np.testing.assert_allclose(local.spheres, at_origin.reshape(local.spheres.shape), atol=1e-12)
    assert not local.base_pose.any() and not local.base_twist.any()


def test_settled_means_a_failure_no_allowance_can_lift() -> None:
    """c1: a state inside a box is settled; a chord that only fails because of its allowance is
    not. c7: chords closer than the radii are settled; clearance eaten by the allowance is not."""
    scene = Scene.from_boxes([((0.0, 0.0, 0.0), (0.1, 0.1, 0.1))], [-1.0] * 3, [1.0] * 3, 0.0)
    prim = checks.scene_primitive_field(scene)
    through = np.array([[-0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])[
        None, :, None
    ]  # [1, 3, 1, 3]
    past = np.array([[-0.5, 0.2, 0.0], [0.0, 0.2, 0.0], [0.5, 0.2, 0.0]])[
        None, :, None
    ]  # 0.1 from the box
    req = np.array([0.05])
    margin, settled = kernels.swept_margin(
        np.concatenate([through, past]), req, np.array([[0.0, 0.0], [0.08, 0.08]]), prim, 10, 20_000
    )
    assert margin[0] < 0 and settled[0]
    assert (
        margin[1] < 0 and not settled[1]
    )  # 0.1 >= 0.05 at the states; 0.05 + 0.08 > 0.1 on the chords
    pairs, group, bends = (
        np.array([[0, 1]], dtype=np.intp),
        np.array([0, 1], dtype=np.intp),
        np.ones(2),
    )
    a = np.stack([np.linspace(-0.2, 0.2, 3), np.zeros(3), np.zeros(3)], -1)  # [3, 3]
    crossing = np.stack([a, a[::-1]], axis=1)[None]  # [1, 3, 2, 3]: the two centres swap places
    apart = np.stack([a, a + np.array([0.0, 0.11, 0.0])], axis=1)[
        None
    ]  # 0.11 apart, radii 0.05 each
    margin, settled = kernels.self_collision_margin(
        np.concatenate([crossing, apart]),
        np.full(2, 0.05),
        pairs,
        group,
        bends,
        np.full((2, 2), 0.01),
    )
    assert margin[0] < 0 and settled[0]
    assert margin[1] < 0 and not settled[1]  # 0.11 - 0.1 clears the radii, not 2 x 0.01 more


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 3), st.integers(1, 6), st.booleans())
def test_rate_margin_is_the_velocity_and_acceleration_rule(
    seed: int, k: int, t: int, zero_limit: bool
) -> None:
    """Against the rule written in NumPy: a 2-channel norm group and a single channel."""
    rng = np.random.default_rng(seed)
    vel, cmd, init = (
        rng.normal(0, 0.5, (k, t, 3)),
        rng.normal(0, 0.5, (k, t, 3)),
        rng.normal(0, 0.5, (k, 3)),
    )
    v_lim, a_lim, dt = np.array([0.0 if zero_limit else 0.8, 0.6]), np.array([2.0, 3.0]), 0.05
    got = kernels.rate_margin(
        vel, cmd, init, np.array([0, 0, 1], dtype=np.intp), v_lim, a_lim, np.ones(2, bool), dt
    )

    def rel(lim: float, value: np.ndarray) -> np.ndarray:
        return (lim - value) / lim if lim > 0 else -value

    dv = np.diff(np.concatenate([init[:, None], vel], axis=1), axis=1)  # [K, T, 3]
    planar = np.maximum(
        np.linalg.norm(vel[..., :2], axis=-1), np.linalg.norm(cmd[..., :2], axis=-1)
    )
    yaw = np.maximum(np.abs(vel[..., 2]), np.abs(cmd[..., 2]))
    want = np.min(
        np.stack(
            [
                rel(v_lim[0], planar),
                rel(a_lim[0], np.linalg.norm(dv[..., :2], axis=-1) / dt),
                rel(v_lim[1], yaw),
                rel(a_lim[1], np.abs(dv[..., 2]) / dt),
            ]
        ),
        axis=(0, 2),
    )
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    vel[0, 0, 1] = np.nan
    assert (
        kernels.rate_margin(
            vel, cmd, init, np.array([0, 0, 1], dtype=np.intp), v_lim, a_lim, np.ones(2, bool), dt
        )[0]
        == -np.inf
    )


def test_rate_margin_skips_the_acceleration_of_a_commanded_only_group() -> None:
    """has_acc False: only the speed counts, however abrupt the change (tool rate, gripper)."""
    vel = np.array([[[0.0], [0.5]]])  # [1, 2, 1]: a jump of 0.5 in one step of 0.05 s
    args = (
        vel,
        vel,
        np.zeros((1, 1)),
        np.zeros(1, dtype=np.intp),
        np.array([1.0]),
        np.array([1.0]),
    )
    assert (
        kernels.rate_margin(*args, np.array([True]), 0.05)[0] == (1.0 - 10.0) / 1.0
    )  # 10 m/s^2 > 1
    assert kernels.rate_margin(*args, np.array([False]), 0.05)[0] == 0.5  # (1 - 0.5) / 1
