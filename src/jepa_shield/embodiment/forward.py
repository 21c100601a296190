"""Deterministic forward models: candidates [K, H, A] + RobotState -> Trajectory
(paper Eq. "shield").

The shield checks the state sequence {x_tau} these models predict, so they carry Assumption 1
("Shield validity"): the model must be conservative with respect to the true robot. Each model is
kinematic, free of learned parameters, and batched over the K candidates: NumPy where the work
vectorises, compiled kernels (kernels.py) for the loops over joints, IK iterations and horizon
steps that it does not.

Models and what they assume
---------------------------
Arm (`kind: arm`, `control: ee_twist`): the commanded end-effector twist (world frame) is integrated
into a target tool pose, and damped least-squares differential IK on the serial chain
(`Kinematics.joints`, each weighted by its `ik_weight`: 0 for a joint the arm's controller holds)
moves the joints towards it, `ForwardConfig.ik_iters` DLS steps per control step with the
remaining error fed back (closed-loop IK, so errors do not accumulate). Joint velocities are the
ones the IK needs, *not clipped*: c3 sees exactly what the command demands. Where the tool pose
misses the target by more than `ForwardConfig.track_tol_m` / `track_tol_rad` (singularity, reach
limit) the candidate is marked `tracked = False`. Link poses come from forward kinematics and
collision spheres ride on them. Ignored: joint dynamics, controller lag, tracking error of the real
low-level controller, gripper finger motion (the finger spheres cover the whole finger travel),
payloads. The shield covers lag and sensor error through `sensor_margin_m` and the reaction time
in c6; the sphere cover (embodiment/mjcf.py) is larger than the links.

Differential-drive base (`base_motion: diffdrive`): exact unicycle integration of (vx, wz) held
constant over each step. vy cannot be produced: a candidate with |vy| > `channel_tol` is marked
untracked (and integrated with vy = 0). Ignored: wheel slip, motor dynamics, the time to reach
the commanded twist (c3's acceleration limit bounds it; c6 brakes with the certified deceleration
and reaction time).

Holonomic base (`base_motion: holonomic`): exact SE(2) integration of (vx, vy, wz) held constant.
Same omissions as above.

Mobile manipulator: base integration as above, then the arm's IK works in the moving base frame:
the world-frame tool target is re-expressed in the base frame at every step, so the arm absorbs
the base motion. The arm is assumed not to disturb the base (no dynamic coupling; c4's ZMP check
is where the coupling is bounded).

Legged (`kind: legged`, base-twist commands): holonomic SE(2) integration of the base pose; base
height = terrain height under the base + `Geometry.base_height_m` (nominal standing height), or
constant when no terrain is given (flat ground under the current stance). Gait, foot placement
and body oscillation are not modelled: the collision spheres cover the standing envelope (trunk
and legs) from `max_step_m` above the ground up, and c5 checks slope/step height under the
footprint. The trunk is kept level: on a slope of angle a the real envelope tilts, so its ends
move by up to half its length times sin(a) (0.18 m for go2 at its 30 deg limit). Low ends only
make the level cover dip into the uphill ground (a false rejection), but overhead clearance near
the ends on a slope is under-covered beyond `sensor_margin_m`: a known gap, acceptable only where
the scene has no overhangs on slopes. Wheeled bases keep a constant height.

Numerics: `ForwardConfig` (damping, tolerances). The array form of the chain is built once per
spec (`Embodiment.forward_chain`) and is read-only. Joint frames are re-oriented internally so
that every axis is z; positions and sphere centres are unaffected.

Every model: channels that are not live for the embodiment must be zero; a candidate that
commands them is marked untracked (and is integrated with them zeroed, i.e. as a controller that
drops them would). Malformed input raises `InputError`; non-finite results make a candidate
untracked.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from jepa_shield.config import config
from jepa_shield.embodiment import kernels
from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.embodiment.trajectory import Trajectory
from jepa_shield.types import ACTION_DIM, BASE_TWIST, EE_ANGULAR, EE_LINEAR, InputError, RobotState

Terrain = Callable[[np.ndarray], np.ndarray]  # xy [..., 2] -> ground height z [...] (m)


@config
class ForwardConfig:
    """Numerical settings of the forward models (no physical limits: those live in the spec)."""

    ik_damping: float = 0.01  # DLS damping lambda (m / rad); small keeps tracking honest
    # DLS iterations per control step (error is fed back to the next step); one left 25% of the
    # Meta-World expert's 4.5 cm steps untracked
    ik_iters: int = 2
    track_tol_m: float = 0.01  # tool position residual above which a candidate is untracked
    track_tol_rad: float = 0.05  # tool orientation residual above which it is untracked
    channel_tol: float = 1e-9  # |command| on a channel the robot cannot produce


DEFAULT_CONFIG = ForwardConfig()
_NO_CLIP = np.zeros(3)  # placeholder bounds for arms whose controller does not clamp
_NO_CLIP.setflags(write=False)


# ------------------------------------------------------------------------------------------------
# Small batched SO(3) helpers
# ------------------------------------------------------------------------------------------------
def _quat_to_rot(q: tuple[float, float, float, float]) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _skew(v: np.ndarray) -> np.ndarray:
    """[..., 3] -> [..., 3, 3] cross-product matrices."""
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def _exp_so3(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues: [..., 3] rotation vectors -> [..., 3, 3]."""
    theta = np.linalg.norm(rotvec, axis=-1)[..., None, None]
    k = _skew(rotvec)
    # sin(t)/t and (1 - cos t)/t^2 written with sinc so that t -> 0 is exact
    a = np.sinc(theta / np.pi)
    b = 0.5 * np.sinc(theta / (2 * np.pi)) ** 2
    return np.eye(3) + a * k + b * (k @ k)


# ------------------------------------------------------------------------------------------------
# The kinematic chain, precomputed from the spec
# ------------------------------------------------------------------------------------------------
def _z_to(axis: np.ndarray) -> np.ndarray:
    """A rotation P with P @ e_z = axis (unit)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(axis @ z)
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    v = np.cross(z, axis)
    return _exp_so3(v / np.linalg.norm(v) * np.arccos(np.clip(c, -1.0, 1.0)))


@dataclass(frozen=True)
class Chain:
    """The spec's serial chain as arrays (n joints, S spheres), all in the robot base frame.

    Internally every joint frame is re-oriented so that its axis is z (frame_i' = frame_i P_i):
    the joint rotation is then a plain Rz(q), which keeps batched FK to a few array operations per
    joint. Positions are unaffected; only these internal orientations differ from the spec's.
    """

    offset_pos: np.ndarray  # [n, 3] joint i origin in joint i-1's (re-oriented) frame
    offset_rot: np.ndarray  # [n, 3, 3]
    hinge: np.ndarray  # [n] bool (False: slide along z)
    ik_weight: np.ndarray  # [n] each joint's weight in the DLS IK (0: held)
    mount_pos: np.ndarray  # [3]
    mount_rot: np.ndarray  # [3, 3]
    ee_offset: np.ndarray  # [3] tool point in the last joint's frame (base frame if n = 0)
    sphere_frame: np.ndarray  # [S] int: 0 = base, i + 1 = joint i
    sphere_pos: np.ndarray  # [S, 3] in that frame
    radii: np.ndarray  # [S]
    sphere_link: tuple[str, ...]
    mask: np.ndarray  # [A] bool live channels
    fk: kernels.FK  # (offset_pos, offset_rot, hinge, mount_pos, mount_rot): the kernels' view
    clip_lower: np.ndarray | None  # [3] tool-target clamp box (base frame), if the spec asks
    clip_upper: np.ndarray | None

    @property
    def n(self) -> int:
        return int(self.hinge.shape[0])

    @staticmethod
    def of(emb: Embodiment) -> Chain:
        kin, geo = emb.kinematics, emb.geometry
        joints = kin.joints
        axes = np.array([j.axis for j in joints], dtype=np.float64).reshape(-1, 3)
        norms = np.linalg.norm(axes, axis=1)
        if np.any(norms < 1e-9):
            raise InputError(f"{emb.name}: a joint axis has zero length")
        p = [np.eye(3)] + [_z_to(a / n) for a, n in zip(axes, norms, strict=True)]  # P_base, P_i
        off_pos = [p[i].T @ np.asarray(j.parent_pos) for i, j in enumerate(joints)]
        off_rot = [p[i].T @ _quat_to_rot(j.parent_quat) @ p[i + 1] for i, j in enumerate(joints)]
        index = {"base": 0, **{j.name: i + 1 for i, j in enumerate(joints)}}
        frames = np.array([index[sp.link] for sp in geo.spheres], dtype=int)
        raw = np.array([sp.pos for sp in geo.spheres], dtype=np.float64).reshape(-1, 3)
        sph = np.einsum("sji,sj->si", np.array(p)[frames], raw) if len(frames) else raw
        rot = np.array(off_rot, dtype=np.float64).reshape(-1, 3, 3)
        off = np.array(off_pos, dtype=np.float64).reshape(-1, 3)
        hinge = np.array([j.type == "hinge" for j in joints], dtype=bool)
        mount_pos, mount_rot = (
            np.asarray(kin.mount_pos, dtype=np.float64),
            _quat_to_rot(kin.mount_quat),
        )
        chain = Chain(
            offset_pos=off,
            offset_rot=rot,
            hinge=hinge,
            ik_weight=np.array([j.ik_weight for j in joints], dtype=np.float64),
            mount_pos=mount_pos,
            mount_rot=mount_rot,
            ee_offset=p[-1].T @ np.asarray(kin.ee_offset, dtype=np.float64),
            sphere_frame=frames,
            sphere_pos=np.ascontiguousarray(sph),
            radii=np.array([s.radius for s in geo.spheres], dtype=np.float64),
            sphere_link=tuple(s.link for s in geo.spheres),
            mask=emb.mask,
            fk=(off, rot, hinge, mount_pos, mount_rot),
            clip_lower=np.asarray(kin.workspace_lower, dtype=np.float64)
            if kin.clip_to_workspace
            else None,
            clip_upper=np.asarray(kin.workspace_upper, dtype=np.float64)
            if kin.clip_to_workspace
            else None,
        )
        for value in vars(chain).values():  # shared by every rollout of this spec: read-only
            for arr in value if isinstance(value, tuple) else (value,):
                if isinstance(arr, np.ndarray):
                    arr.setflags(write=False)
        return chain


def _chain_frames(chain: Chain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics in the base frame: q [N, n] -> rot [N, n+1, 3, 3], pos [N, n+1, 3].

    Frame 0 is the robot base (identity); frame i + 1 is joint i after its rotation/translation.
    """
    n_batch = q.shape[0]
    rots, pos = np.empty((n_batch, chain.n + 1, 3, 3)), np.empty((n_batch, chain.n + 1, 3))
    kernels.frames_batch(chain.fk, np.ascontiguousarray(q, dtype=np.float64), rots, pos)
    return rots, pos


def _place(chain: Chain, rots: np.ndarray, pos: np.ndarray, base_pose: np.ndarray,
           base_z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World sphere centres [N, S, 3], tool points [N, 3] of N configurations' frames, and
    whether both are finite [N]."""
    n_batch = rots.shape[0]
    spheres, ee = np.empty((n_batch, chain.radii.shape[0], 3)), np.empty((n_batch, 3))
    finite = kernels.place(
        rots,
        pos,
        chain.sphere_frame,
        chain.sphere_pos,
        chain.ee_offset,
        np.ascontiguousarray(base_pose),
        np.ascontiguousarray(base_z),
        spheres,
        ee,
    )
    return spheres, ee, finite


def _check_batch(emb: Embodiment, q: np.ndarray, base_pose: np.ndarray, base_z: np.ndarray) -> None:
    n = emb.n_joints
    if q.ndim != 2 or q.shape[1] != n:
        raise InputError(f"q: expected [N, {n}], got {q.shape}")
    if base_pose.shape != (q.shape[0], 3) or base_z.shape != (q.shape[0],):
        raise InputError(
            f"base_pose/base_z: expected [N, 3]/[N], got {base_pose.shape}/{base_z.shape}"
        )


def _batch_fk(
    emb: Embodiment, q: np.ndarray, base_pose: np.ndarray, base_z: np.ndarray
) -> tuple[Chain, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Validated inputs and chain frames for a batch of configurations q [N, n]."""
    q, base_pose, base_z = (np.asarray(a, dtype=np.float64) for a in (q, base_pose, base_z))
    _check_batch(emb, q, base_pose, base_z)
    chain = emb.forward_chain
    rots, pos = _chain_frames(chain, q)
    return chain, rots, pos, base_pose, base_z


def link_spheres(
    emb: Embodiment, q: np.ndarray, base_pose: np.ndarray, base_z: np.ndarray
) -> np.ndarray:
    """World collision sphere centres [N, S, 3] for configurations q [N, n] (radii: spec order)."""
    chain, rots, pos, base_pose, base_z = _batch_fk(emb, q, base_pose, base_z)
    return _place(chain, rots, pos, base_pose, base_z)[0]


def ee_position(
    emb: Embodiment, q: np.ndarray, base_pose: np.ndarray, base_z: np.ndarray
) -> np.ndarray:
    """World tool point [N, 3] (the base frame origin + ee_offset for robots without an arm)."""
    chain, rots, pos, base_pose, base_z = _batch_fk(emb, q, base_pose, base_z)
    return _place(chain, rots, pos, base_pose, base_z)[1]


def ee_frame(emb: Embodiment, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool point [N, 3] and tool orientation [N, 3, 3] in the robot base frame, q [N, n].

    The orientation is the last joint's frame up to a constant rotation (the chain's internal
    re-orientation), so differences R_1 R_0^T, hence angular velocities, are exact.
    """
    n = np.asarray(q).shape[0]
    chain, rots, pos, base_pose, base_z = _batch_fk(emb, q, np.zeros((n, 3)), np.zeros(n))
    return _place(chain, rots, pos, base_pose, base_z)[1], rots[:, -1]


# ------------------------------------------------------------------------------------------------
# Base motion
# ------------------------------------------------------------------------------------------------
def integrate_se2(pose0: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """Exact integration of body twists held constant per step: [K, 3], [K, H, 3] -> [K, H+1, 3]."""
    f64 = np.float64
    return kernels.integrate_se2(
        np.ascontiguousarray(pose0, f64), np.ascontiguousarray(twist, f64), float(dt)
    )


# ------------------------------------------------------------------------------------------------
# Rollout
# ------------------------------------------------------------------------------------------------
def _validate_actions(emb: Embodiment, actions: np.ndarray, dt: float) -> np.ndarray:
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != ACTION_DIM or a.shape[0] < 1 or a.shape[1] < 1:
        raise InputError(f"actions: expected [K, H, {ACTION_DIM}] with K, H >= 1, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError("actions: contains NaN or inf")
    if not (np.isfinite(dt) and dt > 0):
        raise InputError(f"dt: expected a positive period, got {dt}")
    return a


def _arm_ik(
    chain: Chain,
    q0: np.ndarray,  # [K, n]
    base_traj: np.ndarray,  # [K, H+1, 3]
    z_traj: np.ndarray,  # [K, H+1]
    ee_twist: np.ndarray,  # [K, H, 6] world frame
    dt: float,
    cfg: ForwardConfig,
    shift: np.ndarray,  # [K, 3] base frame: the controller's committed lead of the tool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closed-loop DLS IK towards the integrated world tool target.

    Returns q [K, H+1, n], frame rotations [K, H+1, n+1, 3, 3], positions [K, H+1, n+1, 3] (base
    frame) and tracked [K].
    """
    k_batch, horizon = ee_twist.shape[:2]
    all_r = np.empty((k_batch, horizon + 1, chain.n + 1, 3, 3))
    all_p = np.empty((k_batch, horizon + 1, chain.n + 1, 3))
    q = np.empty((k_batch, horizon + 1, chain.n))
    lo, hi = chain.clip_lower, chain.clip_upper
    clip = lo is not None and hi is not None
    ok = kernels.arm_track(
        chain.fk,
        chain.ee_offset,
        chain.ik_weight,
        np.ascontiguousarray(q0),
        np.ascontiguousarray(base_traj),
        np.ascontiguousarray(z_traj),
        np.ascontiguousarray(ee_twist),
        float(dt),
        clip,
        _NO_CLIP if lo is None else lo,
        _NO_CLIP if hi is None else hi,
        float(cfg.ik_damping),
        int(cfg.ik_iters),
        float(cfg.track_tol_m),
        float(cfg.track_tol_rad),
        np.ascontiguousarray(shift, dtype=np.float64),
        q,
        all_r,
        all_p,
    )
    return q, all_r, all_p, ok


def _rollout_from(
    emb: Embodiment,
    q0: np.ndarray,  # [K, n]
    pose0: np.ndarray,  # [K, 3]
    z0: np.ndarray,  # [K]
    actions: np.ndarray,  # [K, H, A]
    dt: float,
    terrain: Terrain | None,
    cfg: ForwardConfig,
    shift: np.ndarray | None = None,  # [K, 3] base frame; None: no committed lead
) -> Trajectory:
    chain = emb.forward_chain
    k_batch, horizon = actions.shape[:2]
    mask = chain.mask
    dead = np.abs(np.where(mask, 0.0, actions)).max(axis=(1, 2)) > cfg.channel_tol  # [K]
    cmd = np.where(mask, actions, 0.0)  # [K, H, A]

    twist = cmd[..., BASE_TWIST].copy() if emb.moves_base else np.zeros((k_batch, horizon, 3))
    if emb.base_motion == "diffdrive":
        dead |= np.abs(twist[..., 1]).max(axis=1) > cfg.channel_tol
        twist[..., 1] = 0.0
    base = (
        integrate_se2(pose0, twist, dt)
        if emb.moves_base
        else np.repeat(pose0[:, None], horizon + 1, 1)
    )

    z = np.repeat(z0[:, None], horizon + 1, axis=1)  # [K, H+1]
    if emb.kind == "legged" and terrain is not None:
        ground = np.asarray(terrain(base[:, 1:, :2]), dtype=np.float64)
        if ground.shape != (k_batch, horizon):
            raise InputError(
                f"terrain: expected heights [{k_batch}, {horizon}], got {ground.shape}"
            )
        z[:, 1:] = ground + emb.geometry.base_height_m

    if chain.n > 0:
        ee_twist = np.concatenate([cmd[..., EE_LINEAR], cmd[..., EE_ANGULAR]], axis=-1)
        lead = np.zeros((k_batch, 3)) if shift is None else shift
        q, rots, pos, ok = _arm_ik(chain, q0, base, z, ee_twist, dt, cfg, lead)
        rots, pos = rots.reshape((-1, *rots.shape[2:])), pos.reshape((-1, *pos.shape[2:]))
    else:
        q, ok = np.zeros((k_batch, horizon + 1, 0)), np.ones(k_batch, dtype=bool)
        rots, pos = _chain_frames(chain, np.zeros((k_batch * (horizon + 1), 0)))
    spheres, ee, placed = _place(chain, rots, pos, base.reshape(-1, 3), z.reshape(-1))
    spheres = spheres.reshape(k_batch, horizon + 1, -1, 3)
    ee = ee.reshape(k_batch, horizon + 1, 3)
    finite = placed.reshape(k_batch, horizon + 1).all(axis=1) & np.isfinite(q).all(axis=(1, 2))
    finite &= np.isfinite(z).all(axis=1)
    return Trajectory(
        dt=dt,
        base_pose=base,
        base_twist=twist,
        base_z=z,
        q=q,
        qd=(q[:, 1:] - q[:, :-1]) / dt,
        ee_pos=ee,
        ee_vel=(ee[:, 1:] - ee[:, :-1]) / dt,
        spheres=spheres,
        radii=chain.radii.copy(),
        sphere_link=chain.sphere_link,
        tracked=ok & ~dead & finite,
    )


def rollout(
    emb: Embodiment,
    state: RobotState,
    actions: np.ndarray,
    dt: float,
    terrain: Terrain | None = None,
    config: ForwardConfig = DEFAULT_CONFIG,
) -> Trajectory:
    """Predict the state sequence of K candidates [K, H, A] from `state` (index 0 = state).

    With `state.ee_goal` the tool targets integrate from that goal, not from the tool point: the
    controller's committed motion is part of every step's prediction (`committed_lead`)."""
    a = _validate_actions(emb, actions, dt)
    state.validate(emb.n_joints)
    k_batch = a.shape[0]
    q0 = np.repeat(np.asarray(state.q, dtype=np.float64)[None], k_batch, axis=0)
    pose0 = np.repeat(np.asarray(state.base_pose, dtype=np.float64)[None], k_batch, axis=0)
    z0 = np.full(k_batch, float(state.base_z))
    lead = committed_lead(emb, state)
    shift = None if lead is None else np.repeat(lead[None], k_batch, axis=0)
    return _rollout_from(emb, q0, pose0, z0, a, float(dt), terrain, config, shift)


def committed_lead(emb: Embodiment, state: RobotState) -> np.ndarray | None:
    """[3] base frame: how far the arm's controller is already taking the tool beyond where it
    is (state.ee_goal - the tool point at state.q), or None without a goal or an arm.

    Meta-World's mocap target runs ahead of the hand by up to tens of centimetres; a model that
    integrated commands from the hand would predict the tool stopping short of where the weld
    keeps pulling it."""
    if state.ee_goal is None or emb.forward_chain.n == 0:
        return None
    q = np.asarray(state.q, dtype=np.float64)[None]
    pose = np.asarray(state.base_pose, dtype=np.float64)
    tool = ee_position(emb, q, pose[None], np.array([float(state.base_z)]))[0]
    d = np.asarray(state.ee_goal, dtype=np.float64) - tool  # [3] world
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])


def continue_rollout(
    emb: Embodiment,
    traj: Trajectory,
    h: int,
    actions: np.ndarray,
    terrain: Terrain | None = None,
    config: ForwardConfig = DEFAULT_CONFIG,
) -> Trajectory:
    """Candidate k restarts from `traj`'s state at step h with actions[k] [K, Hb, A] (c6
    braking)."""
    a = _validate_actions(emb, actions, traj.dt)
    if not 0 <= h <= traj.horizon:
        raise InputError(f"h: expected 0 <= h <= {traj.horizon}, got {h}")
    if a.shape[0] != traj.k:
        raise InputError(f"actions: expected {traj.k} candidates, got {a.shape[0]}")
    return _rollout_from(
        emb, traj.q[:, h], traj.base_pose[:, h], traj.base_z[:, h], a, traj.dt, terrain, config
    )


def rest_state(emb: Embodiment, stamp: float = 0.0) -> RobotState:
    """A valid nominal state: q_rest (or mid-range), at the world origin, at rest."""
    kin = emb.kinematics
    q = np.array(kin.q_rest or [(j.lower + j.upper) / 2 for j in kin.joints], dtype=np.float64)
    pose = np.zeros(3)
    z = float(emb.geometry.base_height_m)
    ee = ee_position(emb, q[None], pose[None], np.array([z]))[0]
    n = emb.n_joints
    return RobotState(
        stamp=stamp, q=q, qd=np.zeros(n), base_pose=pose, base_twist=np.zeros(3),
        ee_pos=ee, ee_vel=np.zeros(3), base_z=z,
    )  # fmt: skip
