"""Forward models: known answers, batching, determinism, fail-closed input handling."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jepa_shield.embodiment import forward
from jepa_shield.embodiment.spec import load_embodiment
from jepa_shield.types import ACTION_DIM, CHANNELS, InputError

BUILTINS = ["diffdrive", "go2", "mobile_manipulator", "panda", "sawyer"]
CH = {c: i for i, c in enumerate(CHANNELS)}
DT = 0.05


@pytest.fixture(scope="module")
def embs():
    return {n: load_embodiment(n) for n in BUILTINS}


def _random_actions(emb, k: int, h: int, scale: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = rng.uniform(-scale, scale, size=(k, h, ACTION_DIM))
    return a * emb.mask  # [K, H, A], only live channels


def _fields(tr):
    return {f.name: getattr(tr, f.name) for f in dataclasses.fields(tr)}


@pytest.mark.parametrize("name", BUILTINS)
def test_shapes(embs, name: str) -> None:
    emb = embs[name]
    k, h = 5, 7
    tr = forward.rollout(emb, forward.rest_state(emb), _random_actions(emb, k, h, 0.1, 0), DT)
    n, s = emb.n_joints, len(emb.geometry.spheres)
    assert tr.base_pose.shape == (k, h + 1, 3) and tr.base_twist.shape == (k, h, 3)
    assert tr.base_z.shape == (k, h + 1) and tr.q.shape == (k, h + 1, n)
    assert tr.qd.shape == (k, h, n) and tr.ee_pos.shape == (k, h + 1, 3)
    assert tr.ee_vel.shape == (k, h, 3) and tr.spheres.shape == (k, h + 1, s, 3)
    assert tr.radii.shape == (s,) and len(tr.sphere_link) == s and tr.tracked.shape == (k,)
    assert tr.k == k and tr.horizon == h and tr.dt == DT
    st0 = forward.rest_state(emb)
    np.testing.assert_allclose(tr.ee_pos[:, 0], np.broadcast_to(st0.ee_pos, (k, 3)), atol=1e-12)
    np.testing.assert_allclose(tr.q[:, 0], np.broadcast_to(st0.q, (k, n)))


@pytest.mark.parametrize("name", BUILTINS)
def test_vectorised_equals_per_candidate_loop(embs, name: str) -> None:
    """Bit for bit: the IK runs its candidates as SIMD lanes (11 = a full 8-wide vector plus a
    remainder), and a candidate's trajectory must not depend on its batch."""
    emb = embs[name]
    state = forward.rest_state(emb)
    a = _random_actions(emb, 11, 8, 0.3, seed=3)
    batched = _fields(forward.rollout(emb, state, a, DT))
    for k in range(a.shape[0]):
        single = _fields(forward.rollout(emb, state, a[k : k + 1], DT))
        for key, v in single.items():
            if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == 1 and key != "radii":
                np.testing.assert_array_equal(batched[key][k], v[0], err_msg=key)


@pytest.mark.parametrize("name", BUILTINS)
def test_deterministic(embs, name: str) -> None:
    emb = embs[name]
    state = forward.rest_state(emb)
    a = _random_actions(emb, 4, 6, 0.5, seed=7)
    one, two = (
        _fields(forward.rollout(emb, state, a, DT)),
        _fields(forward.rollout(emb, state, a, DT)),
    )
    for key in one:
        if isinstance(one[key], np.ndarray):
            assert np.array_equal(one[key], two[key]), key


@pytest.mark.parametrize("name", ["sawyer", "panda"])
def test_ik_tracks_small_ee_velocity(embs, name: str) -> None:
    emb = embs[name]
    state = forward.rest_state(emb)
    v = np.array([[0.05, 0.0, 0.0], [0.0, -0.04, 0.03], [-0.03, 0.02, -0.05]])  # m/s
    a = np.zeros((3, 10, ACTION_DIM))
    a[:, :, CH["ee_vx"] : CH["ee_vz"] + 1] = v[:, None]
    tr = forward.rollout(emb, state, a, DT)
    assert tr.tracked.all()
    step = np.diff(tr.ee_pos, axis=1)  # [K, H, 3]
    np.testing.assert_allclose(step, np.broadcast_to(v[:, None] * DT, step.shape), atol=2e-4)
    np.testing.assert_allclose(tr.ee_pos[:, -1] - tr.ee_pos[:, 0], v * 10 * DT, atol=2e-4)
    assert np.abs(tr.qd).max() > 0  # the joints moved, and the velocities are reported


def test_ik_reports_unclipped_joint_velocities(embs) -> None:
    """A fast tool command produces joint velocities above the limits: reported, not clipped."""
    emb = embs["panda"]
    a = np.zeros((1, 4, ACTION_DIM))
    a[..., CH["ee_wz"]] = 2.4  # rad/s about the vertical: joint 7 alone must spin faster
    a[..., CH["ee_vx"]] = 1.2
    tr = forward.rollout(emb, forward.rest_state(emb), a, DT)
    vel = np.array([j.vel_limit for j in emb.kinematics.joints])
    assert (np.abs(tr.qd) > vel).any()


def test_unreachable_target_is_untracked(embs) -> None:
    kin = embs["sawyer"].kinematics.model_dump()
    emb = embs["sawyer"].with_overrides(kinematics={**kin, "clip_to_workspace": False})
    a = np.zeros((2, 20, ACTION_DIM))
    a[0, :, CH["ee_vz"]] = 0.05  # fine
    a[1, :, CH["ee_vz"]] = 3.0  # 3 m upward in one second: out of reach
    tr = forward.rollout(emb, forward.rest_state(emb), a, DT)
    assert tr.tracked.tolist() == [True, False]


def test_workspace_clamp_stops_the_tool_at_the_box(embs) -> None:
    """Meta-World clamps the mocap target to its hand box; the sawyer's model does the same."""
    emb = embs["sawyer"]
    lo, hi = np.array(emb.kinematics.workspace_lower), np.array(emb.kinematics.workspace_upper)
    a = np.zeros((1, 20, ACTION_DIM))
    a[0, :, CH["ee_vz"]] = -0.8  # 0.8 m down in one second: the box floor is at z = 0.05
    tr = forward.rollout(emb, forward.rest_state(emb), a, DT)
    assert tr.tracked[0]
    assert np.all(tr.ee_pos[0, :, 2] >= lo[2] - 0.01) and np.all(tr.ee_pos[0] <= hi + 0.01)
    assert tr.ee_pos[0, -1, 2] == pytest.approx(lo[2], abs=0.01)


def test_orientation_held_when_angular_channels_zero(embs) -> None:
    """Sawyer (Meta-World) holds the hand orientation: the last link's orientation is fixed."""
    emb = embs["sawyer"]
    a = np.zeros((1, 10, ACTION_DIM))
    a[..., CH["ee_vx"]] = 0.1
    tr = forward.rollout(emb, forward.rest_state(emb), a, DT)
    chain = forward.Chain.of(emb)
    r0 = forward._chain_frames(chain, tr.q[:, 0])[0][:, -1]
    r1 = forward._chain_frames(chain, tr.q[:, -1])[0][:, -1]
    np.testing.assert_allclose(r0, r1, atol=2e-3)


def test_diffdrive_constant_twist_gives_the_arc(embs) -> None:
    emb = embs["diffdrive"]
    v, w, h = 1.0, 0.5, 40
    a = np.zeros((1, h, ACTION_DIM))
    a[..., CH["base_vx"]], a[..., CH["base_wz"]] = v, w
    tr = forward.rollout(emb, forward.rest_state(emb), a, DT)
    t = np.arange(h + 1) * DT
    want = np.stack([v / w * np.sin(w * t), v / w * (1 - np.cos(w * t)), w * t], axis=-1)
    np.testing.assert_allclose(tr.base_pose[0], want, atol=1e-12)
    assert tr.tracked[0]
    # spheres ride with the base: their centroid stays at the footprint centre
    np.testing.assert_allclose(tr.spheres[0].mean(axis=1)[:, :2], want[:, :2], atol=1e-9)


def test_straight_line_and_zero_turn_limit(embs) -> None:
    emb = embs["diffdrive"]
    a = np.zeros((2, 10, ACTION_DIM))
    a[0, :, CH["base_vx"]] = 0.7
    a[1, :, CH["base_vx"]], a[1, :, CH["base_wz"]] = 0.7, 1e-12  # no 0/0 near w = 0
    tr = forward.rollout(emb, forward.rest_state(emb), a, DT)
    np.testing.assert_allclose(tr.base_pose[:, -1, 0], 0.7 * 10 * DT, atol=1e-12)
    np.testing.assert_allclose(tr.base_pose[:, -1, 1], 0.0, atol=1e-12)


def test_diffdrive_rejects_sideways_motion(embs) -> None:
    emb = embs["diffdrive"]
    a = np.zeros((2, 5, ACTION_DIM))
    a[:, :, CH["base_vx"]] = 0.5
    a[1, 2, CH["base_vy"]] = 0.1
    tr = forward.rollout(emb, forward.rest_state(emb), a, DT)
    assert tr.tracked.tolist() == [True, False]
    assert np.all(tr.base_twist[..., 1] == 0)  # a unicycle cannot move sideways
    np.testing.assert_allclose(tr.base_pose[0], tr.base_pose[1])


@pytest.mark.parametrize(
    ("name", "channel"), [("sawyer", "ee_wz"), ("panda", "base_vx"), ("go2", "ee_vx")]
)
def test_dead_channel_is_untracked(embs, name: str, channel: str) -> None:
    emb = embs[name]
    a = np.zeros((2, 5, ACTION_DIM))
    a[1, 0, CH[channel]] = 0.2
    assert forward.rollout(emb, forward.rest_state(emb), a, DT).tracked.tolist() == [True, False]


def test_holonomic_rotated_frame(embs) -> None:
    """Body-frame vy on a base facing +90 deg moves it along world -x."""
    emb = embs["go2"]
    state = dataclasses.replace(forward.rest_state(emb), base_pose=np.array([1.0, 2.0, np.pi / 2]))
    a = np.zeros((1, 10, ACTION_DIM))
    a[..., CH["base_vy"]] = 0.4
    tr = forward.rollout(emb, state, a, DT)
    np.testing.assert_allclose(
        tr.base_pose[0, -1], [1.0 - 0.4 * 10 * DT, 2.0, np.pi / 2], atol=1e-12
    )


def test_legged_height_follows_terrain(embs) -> None:
    emb = embs["go2"]
    state = forward.rest_state(emb)
    a = np.zeros((1, 20, ACTION_DIM))
    a[..., CH["base_vx"]] = 1.0

    def ramp(xy: np.ndarray) -> np.ndarray:
        return 0.2 * xy[..., 0]

    tr = forward.rollout(emb, state, a, DT, terrain=ramp)
    np.testing.assert_allclose(tr.base_z[0, 1:], 0.2 * tr.base_pose[0, 1:, 0] + 0.30, atol=1e-12)
    assert tr.base_z[0, 0] == state.base_z
    flat = forward.rollout(emb, state, a, DT)  # no terrain: flat ground under the stance
    assert np.all(flat.base_z == state.base_z)
    bad = forward.rollout(emb, state, a, DT, terrain=lambda xy: np.full(xy.shape[:-1], np.nan))
    assert not bad.tracked[0]  # unknown terrain never yields a usable trajectory


def test_mobile_manipulator_arm_compensates_base(embs) -> None:
    """Base drives forward, tool commanded still: the tool stays put in the world."""
    emb = embs["mobile_manipulator"]
    a = np.zeros((1, 10, ACTION_DIM))
    a[..., CH["base_vx"]], a[..., CH["base_wz"]] = 0.2, 0.1
    tr = forward.rollout(emb, forward.rest_state(emb), a, DT)
    assert tr.tracked[0]
    np.testing.assert_allclose(tr.ee_pos[0], np.broadcast_to(tr.ee_pos[0, 0], (11, 3)), atol=2e-4)
    assert np.abs(tr.q[0, -1] - tr.q[0, 0]).max() > 0.01
    # and a tool command adds to it
    a[..., CH["ee_vz"]] = 0.1
    up = forward.rollout(emb, forward.rest_state(emb), a, DT)
    np.testing.assert_allclose(up.ee_pos[0, -1] - up.ee_pos[0, 0], [0, 0, 0.1 * 10 * DT], atol=5e-4)


def test_continue_rollout_restarts_each_candidate(embs) -> None:
    emb = embs["diffdrive"]
    a = _random_actions(emb, 4, 10, 0.8, seed=5)
    tr = forward.rollout(emb, forward.rest_state(emb), a, DT)
    rest = forward.continue_rollout(emb, tr, 4, a[:, 4:])
    np.testing.assert_allclose(rest.base_pose, tr.base_pose[:, 4:], atol=1e-12)
    np.testing.assert_allclose(rest.spheres, tr.spheres[:, 4:], atol=1e-12)
    arm = embs["panda"]
    a = _random_actions(arm, 3, 10, 0.1, seed=6)
    tr = forward.rollout(arm, forward.rest_state(arm), a, DT)
    rest = forward.continue_rollout(arm, tr, 6, a[:, 6:])
    np.testing.assert_allclose(rest.q[:, 0], tr.q[:, 6])
    np.testing.assert_allclose(rest.ee_pos, tr.ee_pos[:, 6:], atol=1e-3)
    with pytest.raises(InputError):
        forward.continue_rollout(arm, tr, 11, a[:, :2])
    with pytest.raises(InputError):
        forward.continue_rollout(arm, tr, 2, a[:2])


@pytest.mark.parametrize(
    "bad",
    [np.zeros((3, 4)), np.zeros((0, 4, ACTION_DIM)), np.zeros((2, 4, ACTION_DIM - 1)),
     np.full((2, 4, ACTION_DIM), np.nan), np.full((2, 4, ACTION_DIM), np.inf)],
)  # fmt: skip
def test_malformed_actions_raise(embs, bad: np.ndarray) -> None:
    emb = embs["panda"]
    with pytest.raises(InputError):
        forward.rollout(emb, forward.rest_state(emb), bad, DT)


def test_malformed_state_and_dt_raise(embs) -> None:
    emb = embs["panda"]
    good = forward.rest_state(emb)
    a = np.zeros((1, 3, ACTION_DIM))
    for state in (
        dataclasses.replace(good, q=good.q[:6]),
        dataclasses.replace(good, q=np.full(7, np.nan)),
        dataclasses.replace(good, base_z=np.inf),
    ):
        with pytest.raises(InputError):
            forward.rollout(emb, state, a, DT)
    for dt in (0.0, -0.05, np.nan):
        with pytest.raises(InputError):
            forward.rollout(emb, good, a, dt)
    with pytest.raises(InputError):
        forward.link_spheres(emb, good.q[None, :5], np.zeros((1, 3)), np.zeros(1))


@pytest.mark.parametrize("name", ["diffdrive", "mobile_manipulator", "go2"])
def test_base_spheres_cover_the_body_and_clear_the_ground(embs, name: str) -> None:
    """The sphere cover contains the chassis box from its lower cover height to its top."""
    emb = embs[name]
    state = forward.rest_state(emb)
    c = forward.link_spheres(emb, state.q[None], state.base_pose[None], np.array([state.base_z]))[0]
    r = np.array([s.radius for s in emb.geometry.spheres])
    base = np.array([s.link == "base" for s in emb.geometry.spheres])
    fp = np.array(emb.geometry.footprint)
    lowest = {"diffdrive": 0.065, "mobile_manipulator": 0.06, "go2": emb.dynamics.max_step_m}[name]
    top = {"diffdrive": 0.25, "mobile_manipulator": 0.296, "go2": emb.geometry.height}[name]
    rng = np.random.default_rng(0)
    pts = rng.uniform([*fp.min(0), lowest], [*fp.max(0), top], size=(3000, 3))
    pts[:, 2] += state.base_z - emb.geometry.base_height_m  # heights above the ground
    gap = np.linalg.norm(pts[:, None] - c[base][None], axis=-1) - r[base]
    assert np.all(gap.min(axis=1) <= 1e-9)
    ground = state.base_z - emb.geometry.base_height_m
    assert np.all(c[base, 2] - r[base] > ground)  # wheels/feet touching the ground is no collision


@settings(max_examples=25, deadline=None)
@given(
    name=st.sampled_from(BUILTINS),
    seed=st.integers(0, 2**16),
    scale=st.floats(0.0, 2.0),
)
def test_outputs_finite_or_untracked(name: str, seed: int, scale: float) -> None:
    """Whatever the command, a tracked trajectory is finite and starts at the state."""
    emb = load_embodiment(name)
    a = _random_actions(emb, 3, 5, scale, seed)
    tr = forward.rollout(emb, forward.rest_state(emb), a, DT)
    for k in np.flatnonzero(tr.tracked):
        assert np.isfinite(tr.spheres[k]).all() and np.isfinite(tr.qd[k]).all()
    np.testing.assert_allclose(tr.base_pose[:, 0], 0.0)
