"""The compiled forward-model kernels against plain NumPy forms of the same equations."""

from __future__ import annotations

import numpy as np
import pytest

from jepa_shield.embodiment import forward, kernels
from jepa_shield.embodiment.forward import _quat_to_rot
from jepa_shield.embodiment.spec import load_embodiment, parse_embodiment

ARMS = ["panda", "sawyer", "mobile_manipulator"]


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def _tool(chain, rots: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool point [N, 3] and (internal) orientation [N, 3, 3] in the base frame from chain
    frames."""
    r_last = rots[:, -1]
    return pos[:, -1] + r_last @ chain.ee_offset, r_last


def _spec_fk(emb, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool point and joint origins from the spec's own joint list, homogeneous transforms one
    joint at a time (no re-oriented frames, no kernels)."""
    kin = emb.kinematics
    r, p = _quat_to_rot(kin.mount_quat), np.asarray(kin.mount_pos, dtype=float)
    origins = []
    for j, qj in zip(kin.joints, q, strict=True):
        p = p + r @ np.asarray(j.parent_pos)
        r = r @ _quat_to_rot(j.parent_quat)
        origins.append(p.copy())
        if j.type == "hinge":
            r = r @ _axis_rotation(np.asarray(j.axis, dtype=float), qj)
        else:
            p = p + r @ (np.asarray(j.axis, dtype=float) / np.linalg.norm(j.axis)) * qj
    return p + r @ np.asarray(kin.ee_offset), np.array(origins)


@pytest.mark.parametrize("name", ARMS)
def test_chain_frames_match_the_spec(name: str) -> None:
    emb = load_embodiment(name)
    chain = emb.forward_chain
    rng = np.random.default_rng(0)
    lo = np.array([j.lower for j in emb.kinematics.joints])
    hi = np.array([j.upper for j in emb.kinematics.joints])
    q = rng.uniform(lo, hi, size=(20, emb.n_joints))
    rots, pos = forward._chain_frames(chain, q)
    tool, _ = _tool(chain, rots, pos)
    for k in range(q.shape[0]):
        want_tool, want_origins = _spec_fk(emb, q[k])
        np.testing.assert_allclose(tool[k], want_tool, atol=1e-12)
        np.testing.assert_allclose(pos[k, 1:], want_origins, atol=1e-12)


def _numpy_dls_step(chain, q: np.ndarray, goal_p: np.ndarray, goal_r: np.ndarray,
                    damping: float) -> np.ndarray:
    """One weighted DLS iteration for one configuration, written with NumPy linear algebra."""
    rots, pos = forward._chain_frames(chain, q[None])
    tool, r_tool = _tool(chain, rots, pos)
    m = goal_r @ r_tool[0].T
    err = np.concatenate(
        [
            goal_p - tool[0],
            0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]),
        ]
    )
    z = rots[0, 1:, :, 2]  # [n, 3]
    jv = np.where(chain.hinge[:, None], np.cross(z, tool[0] - pos[0, 1:]), z)
    jw = np.where(chain.hinge[:, None], z, 0.0)
    jac = np.concatenate([jv, jw], axis=1).T  # [6, n]
    w = np.diag(chain.ik_weight)  # joints of weight 0 are held
    return q + w @ jac.T @ np.linalg.solve(jac @ w @ jac.T + damping**2 * np.eye(6), err)


@pytest.mark.parametrize(
    "name", [*ARMS, "robosuite_panda_omron"]
)  # the Omron's torso is a slide joint
def test_arm_ik_iterations_are_dls_steps(name: str) -> None:
    emb = load_embodiment(name)
    chain = emb.forward_chain
    rng = np.random.default_rng(1)
    k, h, iters, damping = 4, 3, 2, 0.01
    q0 = np.asarray(forward.rest_state(emb).q)[None] + rng.normal(0, 0.1, (k, emb.n_joints))
    rots, pos = forward._chain_frames(chain, q0)
    tool, r_tool = _tool(chain, rots, pos)
    goal_p = tool[:, None] + np.cumsum(rng.normal(0, 0.01, (k, h, 3)), axis=1)
    goal_r = np.einsum(
        "khij,kjl->khil",
        np.stack(
            [
                [_axis_rotation(rng.normal(size=3), 0.02 * (t + 1)) for t in range(h)]
                for _ in range(k)
            ]
        ),
        r_tool,
    )
    q = np.empty((k, h + 1, emb.n_joints))
    all_r, all_p = np.empty((k, h + 1, chain.n + 1, 3, 3)), np.empty((k, h + 1, chain.n + 1, 3))
    kernels.arm_ik(
        chain.fk,
        chain.ee_offset,
        chain.ik_weight,
        q0,
        goal_p,
        np.ascontiguousarray(goal_r),
        damping,
        iters,
        q,
        all_r,
        all_p,
    )
    for kk in range(k):
        want = q0[kk]
        for t in range(h):
            for _ in range(iters):
                want = _numpy_dls_step(chain, want, goal_p[kk, t], goal_r[kk, t], damping)
            np.testing.assert_allclose(q[kk, t + 1], want, atol=1e-10)
    ref_r, ref_p = forward._chain_frames(chain, q.reshape(-1, chain.n))
    np.testing.assert_allclose(all_r.reshape(ref_r.shape), ref_r, atol=1e-12)
    np.testing.assert_allclose(all_p.reshape(ref_p.shape), ref_p, atol=1e-12)


def test_goals_integrate_the_twist_without_clamp() -> None:
    emb = load_embodiment("panda")  # no workspace clamp
    assert emb.forward_chain.clip_lower is None
    rng = np.random.default_rng(2)
    k, h, dt = 3, 5, 0.05
    tool0, rot0 = (
        rng.normal(size=(k, 3)),
        np.stack([_axis_rotation(rng.normal(size=3), 0.3) for _ in range(k)]),
    )
    base = np.zeros((k, h + 1, 3))
    twist = rng.normal(0, 0.3, (k, h, 6))
    goal_p, goal_r = np.empty((k, h, 3)), np.empty((k, h, 3, 3))
    kernels.arm_goals(
        tool0,
        rot0,
        base,
        np.zeros((k, h + 1)),
        twist,
        dt,
        False,
        np.zeros(3),
        np.zeros(3),
        goal_p,
        goal_r,
    )
    np.testing.assert_allclose(
        goal_p, tool0[:, None] + np.cumsum(twist[..., :3] * dt, axis=1), atol=1e-12
    )
    for kk in range(k):
        r = rot0[kk]
        for t in range(h):
            w = twist[kk, t, 3:] * dt
            r = _axis_rotation(w, np.linalg.norm(w)) @ r
            np.testing.assert_allclose(goal_r[kk, t], r, atol=1e-12)


def test_a_joint_of_ik_weight_zero_is_held() -> None:
    """The weighted DLS step leaves a held joint where it is and still tracks with the others."""
    emb = load_embodiment("panda")
    data = emb.model_dump()
    data["kinematics"]["joints"][0]["ik_weight"] = 0.0
    held = parse_embodiment(data)
    state = forward.rest_state(held)
    a = np.zeros((1, 10, 10))
    a[..., 3] = 0.05  # ee_vx: 5 cm/s forwards
    free, fixed = forward.rollout(emb, state, a, emb.dt), forward.rollout(held, state, a, emb.dt)
    assert np.ptp(free.q[0, :, 0]) > 1e-6 or np.ptp(free.q[0, :, 1]) > 1e-6
    np.testing.assert_array_equal(fixed.q[0, :, 0], state.q[0])
    assert fixed.tracked[0]
    np.testing.assert_allclose(
        fixed.ee_pos[0, -1] - fixed.ee_pos[0, 0], [0.05 * 10 * emb.dt, 0, 0], atol=2e-3
    )


def test_se2_integration_is_the_constant_twist_arc() -> None:
    """Constant body twist (vx, vy, w) from pose0: the closed-form arc, for turns from zero
    through tiny (the 1 - cos cancellation) to fast."""
    dt, h = 0.05, 12
    t = np.arange(h + 1) * dt
    for w in (0.0, 1e-9, 1e-4, 0.7, -2.5):
        pose0 = np.array([[0.3, -1.2, 0.4]])
        vx, vy = 0.8, -0.3
        got = kernels.integrate_se2(pose0, np.tile([vx, vy, w], (1, h, 1)), dt)[0]
        s = t if w == 0.0 else np.sin(w * t) / w
        c = np.zeros_like(t) if w == 0.0 else 2 * np.sin(w * t / 2) ** 2 / w  # (1 - cos(w t)) / w
        dx, dy = s * vx - c * vy, c * vx + s * vy
        cy, sy = np.cos(pose0[0, 2]), np.sin(pose0[0, 2])
        want = np.stack(
            [pose0[0, 0] + cy * dx - sy * dy, pose0[0, 1] + sy * dx + cy * dy, pose0[0, 2] + w * t],
            -1,
        )
        np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("name", ARMS)
def test_arm_track_is_goals_then_ik_then_the_tracking_test(name: str) -> None:
    emb = load_embodiment(name)
    chain, cfg = emb.forward_chain, forward.DEFAULT_CONFIG
    rng = np.random.default_rng(3)
    k, h = 6, 5
    q0 = np.asarray(forward.rest_state(emb).q)[None] + rng.normal(0, 0.05, (k, emb.n_joints))
    base = np.zeros((k, h + 1, 3))
    z = np.zeros((k, h + 1))
    twist = rng.normal(0, 0.2, (k, h, 6))
    twist[0] *= 40  # far too fast to track
    q, all_r, all_p = (
        np.empty((k, h + 1, chain.n)),
        np.empty((k, h + 1, chain.n + 1, 3, 3)),
        np.empty((k, h + 1, chain.n + 1, 3)),
    )
    lo = chain.clip_lower if chain.clip_lower is not None else np.zeros(3)
    hi = chain.clip_upper if chain.clip_upper is not None else np.zeros(3)
    clip = chain.clip_lower is not None
    shift = rng.normal(0, 0.01, (k, 3))  # the controller's committed lead of the tool
    ok = kernels.arm_track(
        chain.fk,
        chain.ee_offset,
        chain.ik_weight,
        q0,
        base,
        z,
        twist,
        emb.dt,
        clip,
        lo,
        hi,
        cfg.ik_damping,
        cfg.ik_iters,
        cfg.track_tol_m,
        cfg.track_tol_rad,
        shift,
        q,
        all_r,
        all_p,
    )
    rots, pos = forward._chain_frames(chain, q0)
    tool, tool_rot = _tool(chain, rots, pos)
    tool = tool + shift
    goal_p, goal_r = np.empty((k, h, 3)), np.empty((k, h, 3, 3))
    kernels.arm_goals(
        tool, np.ascontiguousarray(tool_rot), base, z, twist, emb.dt, clip, lo, hi, goal_p, goal_r
    )
    want_q = np.empty_like(q)
    kernels.arm_ik(
        chain.fk,
        chain.ee_offset,
        chain.ik_weight,
        q0,
        goal_p,
        goal_r,
        cfg.ik_damping,
        cfg.ik_iters,
        want_q,
        np.empty_like(all_r),
        np.empty_like(all_p),
    )
    np.testing.assert_array_equal(q, want_q)
    reached, r_tool = _tool(
        chain, all_r[:, 1:].reshape(-1, chain.n + 1, 3, 3), all_p[:, 1:].reshape(-1, chain.n + 1, 3)
    )
    res_p = np.linalg.norm(goal_p - reached.reshape(k, h, 3), axis=-1)
    cos_r = (np.einsum("khij,khij->kh", goal_r, r_tool.reshape(k, h, 3, 3)) - 1) / 2
    want_ok = np.all((res_p <= cfg.track_tol_m) & (cos_r >= np.cos(cfg.track_tol_rad)), axis=1)
    np.testing.assert_array_equal(ok, want_ok)
    assert not ok[0] and ok[1:].any()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_place_flags_configurations_that_are_not_finite(bad: float) -> None:
    """The rollout marks candidates untracked from this flag: a NaN or inf in a configuration's
    frames or in its base pose must clear it, and only its own."""
    emb = load_embodiment("mobile_manipulator")
    chain = emb.forward_chain
    q = np.asarray(forward.rest_state(emb).q)[None].repeat(4, 0)
    rots, pos = forward._chain_frames(chain, q)
    pos[1, -1, 2] = bad  # the last frame carries spheres and the tool
    base, z = (
        np.array([[0.0, 0.0, 0.3], [1.0, 2.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
        np.zeros(4),
    )
    z[2] = bad  # the base height moves every sphere
    base[3, 2] = bad  # and so does its yaw
    spheres, ee, finite = forward._place(chain, rots, pos, base, z)
    assert finite.tolist() == [True, False, False, False]
    assert np.all(np.isfinite(spheres[0])) and np.all(np.isfinite(ee[0]))


def test_place_flags_an_overflowing_configuration() -> None:
    """Finite but huge: the flag's sum overflows, which marks the configuration (fail closed)."""
    emb = load_embodiment("mobile_manipulator")
    chain = emb.forward_chain
    rots, pos = forward._chain_frames(chain, np.asarray(forward.rest_state(emb).q)[None])
    _, _, finite = forward._place(chain, rots, pos, np.array([[1e308, 0.0, 0.0]]), np.zeros(1))
    assert not finite[0]
