"""The eight checks c1..c8 of C_emb (paper Eq. "shield"), each a pure function over K candidates.

Every check has one signature, `check(traj, ctx) -> CheckResult`: it certifies a forward-model
`Trajectory` (K candidates, states 0..T) against the `CheckContext` of one shield call (the
embodiment spec, the scene, the sweep settings and what the Shield derived from them once) and
returns passed [K], margin [K], per-candidate reason codes and whether the check applies to this
embodiment (checks that do not apply pass trivially). `CHECKS` lists them in order, each with
the trajectory it certifies, so `Shield` runs them in one loop.

Boundary rule (all checks): a candidate passes a check iff its margin is >= 0, where the margin
is "limit minus value" (or clearance minus required clearance). A value exactly ON a limit passes;
anything beyond fails; NaN fails. Margin units: c1, c4, c6, c7, c8 in metres; c2 in the joint's
unit (rad or m); c3 relative ((limit - value) / limit, or -value for a zero limit); c5 the
smaller of the slope margin (rad) and the step margin (m).

Continuity (c1, c8): between consecutive states each sphere centre moves along a path that stays
within `allowance` of the chord joining them (the chord is exact for translation; the curvature
allowance bounds the arc that rotating joints and base yaw add). Along a chord, the
1-Lipschitz distance field is bounded from the two endpoints (`segment_cover_bound`); a chord
whose bound falls short of the required clearance is bisected, up to `max_depth` times, and
whatever is still not certified fails. An obstacle between two sampled states is therefore caught
however thin it is.

Compiled paths (kernels.py): where the field is made of primitives (the known-region box, solid
boxes, convex fences, forbidden boxes, the height band) the sweep runs compiled, depth first, with
the same bound and refinement rule; point clouds, grids and unknown voxels take the NumPy sweep.
c7 and the curvature bound always run compiled. Tests hold each kernel to its NumPy form.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from jepa_shield.config import config
from jepa_shield.embodiment import forward
from jepa_shield.embodiment.spec import Embodiment
from jepa_shield.embodiment.trajectory import Trajectory
from jepa_shield.shield import kernels
from jepa_shield.shield.geometry import (
    box_signed_distance,
    convex_ccw,
    convex_polygon_clearance,
    edge_half_planes,
    polygon_signed_distance,
    rot2,
    segment_cover_bound,
)
from jepa_shield.shield.scene import Scene
from jepa_shield.types import EE_ANGULAR, EE_LINEAR, GRIPPER

GRAVITY_MPS2 = kernels.GRAVITY_MPS2
Field = Callable[[np.ndarray], np.ndarray]  # x [N, 3] -> lower bound of signed clearance [N]


def _sq(x: np.ndarray) -> np.ndarray:
    """Squared norm over the last axis (cheaper than np.linalg.norm for small vectors)."""
    return np.einsum("...i,...i->...", x, x)


def _norm(x: np.ndarray) -> np.ndarray:
    return np.sqrt(_sq(x))


@config
class SweepConfig:
    """How the continuous (swept) checks c1 and c8 refine chords."""

    max_depth: int = 10  # bisections per chord: certified down to 1/1024 of its length
    max_refine: int = 20_000  # bisections per candidate beyond this fail (bounded time)
    curvature_allowance: bool = True  # bound the arc of rotating motion around each chord
    midpoint_fk: bool = True  # Shield: tighten that bound with forward kinematics at mid-step
    compiled: bool = True  # primitive fields (boxes, bounds, convex fences) sweep in kernels.py


@dataclass(frozen=True)
class CheckResult:
    passed: np.ndarray  # [K] bool
    margin: np.ndarray  # [K] float, >= 0 iff passed
    codes: tuple[str, ...]  # [K] reason code of a failed candidate, "" where it passed
    applicable: bool
    # [K] failures that no chord allowance >= 0 could turn into passes (a sampled state is in
    # collision, ...): the Shield's tight-allowance re-check skips them. None: not known.
    settled: np.ndarray | None = None

    @staticmethod
    def of(margin: np.ndarray, code: str, applicable: bool = True,
           override: np.ndarray | None = None, override_code: str = "",
           settled: np.ndarray | None = None) -> CheckResult:
        """passed = margin >= 0 (the boundary rule); `override` [K] forces failures; `settled`
        as in the class."""
        m = np.asarray(margin, dtype=np.float64)
        passed = m >= 0  # NaN compares False: fails
        if override is not None and override.any():
            m = np.where(override, -np.inf, m)
            codes = tuple(override_code if o else "" if p else code
                          for o, p in zip(override.tolist(), passed.tolist(), strict=True))
            return CheckResult(passed & ~override, m, codes, applicable, settled)
        codes = (
            ("",) * m.shape[0]
            if passed.all()
            else tuple("" if p else code for p in passed.tolist())
        )
        return CheckResult(passed, m, codes, applicable, settled)

    @staticmethod
    def trivial(k: int) -> CheckResult:
        """A check that does not apply: passes with infinite margin."""
        return CheckResult(np.ones(k, dtype=bool), np.full(k, np.inf), ("",) * k, False)


@dataclass(frozen=True)
class CheckContext:
    """What the checks read beside the trajectory they certify: one per shield call.

    Fields left None are derived by the check that reads them (the Shield derives each once);
    c3's commanded actions and every initial velocity have no default and must be given. The
    per-candidate fields ([K, ...]) follow the trajectory's candidates (`select`).
    """

    emb: Embodiment
    scene: Scene
    sweep: SweepConfig = SweepConfig()
    allowance: np.ndarray | None = (
        None  # [K, T] chord allowance (c1, c6, c7, c8); None: path_allowance
    )
    escape: Escape | None = None  # the escape rule's requirement (c1, c6); None: the full one
    region: FenceRegion | None = None  # c8's region; None: FenceRegion.of(emb, scene)
    support: np.ndarray | None = None  # c4's CCW support polygon; None: support_polygon(emb)
    pairs: np.ndarray | None = None  # c7's sphere pairs [P, 2]; None: self_collision_pairs
    groups: np.ndarray | None = None  # c7's sphere groups [S]; None: every sphere its own group
    actions: np.ndarray | None = None  # [K, T, A] commanded actions (c3)
    live: np.ndarray | None = None  # [A] live channels (c3); None: the embodiment's mask
    init_qd: np.ndarray | None = None  # [K, n] joint velocities at the first state (c3)
    init_twist: np.ndarray | None = None  # [K, 3] base twist at the first state (c3, c4, c6)
    init_ee_vel: np.ndarray | None = None  # [K, 3] tool velocity at the first state (c3)

    def select(self, idx: np.ndarray, allowance: np.ndarray) -> CheckContext:
        """The context of candidates idx [M] with their allowance [M, T]."""
        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[idx]

        return replace(
            self,
            allowance=allowance,
            actions=pick(self.actions),
            init_qd=pick(self.init_qd),
            init_twist=pick(self.init_twist),
            init_ee_vel=pick(self.init_ee_vel),
        )


def _given(value: np.ndarray | None, name: str) -> np.ndarray:
    """A context field a check cannot derive (fail closed: the Shield rejects on any error)."""
    if value is None:
        raise ValueError(f"CheckContext.{name} is required by this check")
    return value


# ------------------------------------------------------------------------------------------------
# Swept clearance (c1, c8)
# ------------------------------------------------------------------------------------------------
def path_allowance(traj: Trajectory) -> np.ndarray:
    """Bound on how far each sphere's true path strays from its chord in each step -> [K, T].

    Joints move linearly in q within a step (constant joint velocity) and the base turns at a
    constant rate. For a point at distance <= rho from every rotation axis, |d^2p/ds^2| <=
    rho (sum |dq| + |dyaw|)^2 and the base origin's arc adds l |dyaw| (arc length l): a path with
    |p''| <= M stays within M/8 of its chord.
    rho bounds the distance from a sphere centre to every joint origin (the cross terms of the
    second derivative need origins, not just axes): twice the largest sphere distance from the
    base origin plus the largest radius, since every joint origin lies inside the robot's sphere
    cover (Assumption 1). It is at least 1 m per rad so that slide joints (metres, no curvature
    of their own, cross terms |w x a| <= 1) are covered by the same formula. Between states the
    base height is taken as linear (legged robots over rough terrain: covered by c5's step limit
    and the sphere cover of the legs' swing envelope, not by this bound).
    """
    return _curvature(traj) / 8.0


def _curvature(traj: Trajectory) -> np.ndarray:
    """Bound M on |d^2p/ds^2| of every sphere centre within each step, s in [0, 1] -> [K, T].

    M = rho (sum |dq| + |dyaw|)^2 + l |dyaw|: the rotation terms (see `path_allowance` for rho)
    plus the base origin's own arc (arc length l, turn dyaw: |b''| = l |dyaw|).
    """
    f64 = np.float64
    return kernels.curvature(
        np.ascontiguousarray(traj.spheres, f64),
        np.ascontiguousarray(traj.radii, f64),
        np.ascontiguousarray(traj.base_pose, f64),
        np.ascontiguousarray(traj.base_z, f64),
        np.ascontiguousarray(traj.q, f64),
    )


def midpoint_allowance(
    traj: Trajectory, mid_spheres: np.ndarray, chord: np.ndarray | None = None
) -> np.ndarray:
    """A tighter `path_allowance` from the sphere centres at each step's true midpoint -> [K, T].

    mid_spheres [K, T, S, 3]: centres at the configuration half-way through each step (joints
    at their mean, the base half-way along its constant-twist arc). With e(s) the deviation from
    the chord, e(0) = e(1) = 0 and |e''| <= M, the path is within |e(1/2)| of the two half-chords'
    polyline and within M/32 of that: |e| <= |e(1/2)| + M/32 (vs M/8 without the midpoint).
    `chord`: the trajectory's `path_allowance` (M/8) if already computed.
    """
    e_mid = kernels.midpoint_deviation(
        np.ascontiguousarray(traj.spheres, dtype=np.float64),
        np.ascontiguousarray(mid_spheres, dtype=np.float64),
    )  # [K, T]
    quarter_chord = (_curvature(traj) / 8.0 if chord is None else chord) / 4.0  # M/32, exactly
    return e_mid + quarter_chord


def se2_midpoint(pose: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """Pose after half a step of constant body twist (exact SE(2), the forward model's own
    integration): [K, T, 3], [K, T, 3] -> [K, T, 3]."""
    k, t = pose.shape[:2]
    half = forward.integrate_se2(
        pose.reshape(k * t, 3), twist.reshape(k * t, 1, 3), 0.5 * dt
    )  # [K T, 2, 3]
    return half[:, 1].reshape(k, t, 3)


def swept_margin(centres: np.ndarray, req: np.ndarray, allowance: np.ndarray, field: Field,
                 cfg: SweepConfig) -> np.ndarray:
    """Min over states and swept chords of (certified clearance - required) -> [K].

    centres [K, T+1, S, 3]; req [S] required clearance of each sphere's centre; allowance [K, T].
    Broad phase: a sphere's whole motion (states, chords and the allowance around them) lies
    within spread + max allowance of its mean position, so one query there certifies the sweep
    when it is far from everything; only the other (candidate, sphere) tracks are swept in detail.
    """
    k, t1, s, _ = centres.shape
    mean = np.mean(centres, axis=1)  # [K, S, 3]
    spread = np.sqrt(np.max(_sq(centres - mean[:, None]), axis=1))  # [K, S]
    allow_max = np.max(allowance, axis=1) if t1 > 1 else np.zeros(k)  # [K]
    broad = field(mean.reshape(-1, 3)).reshape(k, s) - spread - allow_max[:, None] - req  # [K, S]
    sure = broad >= 0
    margin = np.min(np.where(sure, broad, np.inf), axis=1)  # [K]
    owner, sph = np.nonzero(~sure)
    if owner.size:
        _sweep_tracks(centres[owner, :, sph], req[sph], allowance[owner], owner, margin, field, cfg)
    return margin


def _sweep_tracks(tracks: np.ndarray, req: np.ndarray, allowance: np.ndarray, owner: np.ndarray,
                  margin: np.ndarray, field: Field, cfg: SweepConfig) -> None:
    """Detailed sweep of M sphere tracks [M, T+1, 3] (req [M], allowance [M, T], owner [M] the
    candidate of each); lowers `margin` [K] in place."""
    m_tracks, t1, _ = tracks.shape
    k = margin.shape[0]
    c = field(tracks.reshape(-1, 3)).reshape(m_tracks, t1)  # [M, T+1]
    np.minimum.at(margin, owner, np.min(c - req[:, None], axis=1))  # every sampled state
    if t1 < 2:
        return
    p0, p1 = tracks[:, :-1], tracks[:, 1:]  # [M, T, 3]
    length = _norm(p1 - p0)  # [M, T]
    need = req[:, None] + allowance  # [M, T]
    seg = segment_cover_bound(c[:, :-1], c[:, 1:], length) - need
    np.minimum.at(margin, owner, np.min(np.where(seg >= 0, seg, np.inf), axis=1))
    bad = seg < 0
    if not np.any(bad):
        return
    kk = np.broadcast_to(owner[:, None], bad.shape)[bad]
    a, b = p0[bad], p1[bad]  # [U, 3]
    ca, cb = c[:, :-1][bad], c[:, 1:][bad]
    nd, ln, sb = need[bad], length[bad], seg[bad]
    splits = np.zeros(k, dtype=np.int64)  # bisections so far, per candidate
    for _ in range(cfg.max_depth):
        # Chords whose candidate already failed, or with both ends short of the requirement,
        # are settled: they cannot change a pass/fail outcome that is already a failure.
        hopeless = (np.maximum(ca, cb) < nd) | (margin[kk] < 0)
        if np.any(hopeless):
            np.minimum.at(margin, kk[hopeless], sb[hopeless])
            keep = ~hopeless
            kk, a, b, ca, cb, nd, ln = (
                kk[keep],
                a[keep],
                b[keep],
                ca[keep],
                cb[keep],
                nd[keep],
                ln[keep],
            )
        if kk.size == 0:
            return
        # Bounded work per candidate (not per batch, so no candidate's verdict depends on others).
        splits += np.bincount(kk, minlength=k)
        over = splits > cfg.max_refine
        if np.any(over):
            margin[over] = -np.inf
            keep = ~over[kk]
            kk, a, b, ca, cb, nd, ln = (
                kk[keep],
                a[keep],
                b[keep],
                ca[keep],
                cb[keep],
                nd[keep],
                ln[keep],
            )
            if kk.size == 0:
                return
        mid = 0.5 * (a + b)
        cm = field(mid)
        half = 0.5 * ln
        kk = np.concatenate([kk, kk])
        a, b = np.concatenate([a, mid]), np.concatenate([mid, b])
        ca, cb = np.concatenate([ca, cm]), np.concatenate([cm, cb])
        nd, ln = np.concatenate([nd, nd]), np.concatenate([half, half])
        sb = segment_cover_bound(ca, cb, ln) - nd
        ok = sb >= 0
        np.minimum.at(margin, kk[ok], sb[ok])
        kk, a, b, ca, cb, nd, ln, sb = (
            kk[~ok],
            a[~ok],
            b[~ok],
            ca[~ok],
            cb[~ok],
            nd[~ok],
            ln[~ok],
            sb[~ok],
        )
    if kk.size:
        np.minimum.at(margin, kk, sb)  # not certified at the finest level: fail


PrimitiveField = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def scene_primitive_field(scene: Scene) -> PrimitiveField | None:
    """`scene.clearance` as a primitive field (kernels.py): the known-region box and solid boxes.
    None where the scene has points, a grid or unknown voxels: those take `swept_margin`."""
    if scene._points is not None or scene.grid is not None or scene.unknown is not None:
        return None
    return (np.array(scene.bounds_lower), np.array(scene.bounds_upper), np.array(scene.boxes_lower),
            np.array(scene.boxes_upper), np.zeros((0, 3)), np.array(scene.solids))


def _swept_compiled(centres: np.ndarray, req: np.ndarray, allowance: np.ndarray,
                    field: PrimitiveField, cfg: SweepConfig) -> tuple[np.ndarray, np.ndarray]:
    return kernels.swept_margin(np.ascontiguousarray(centres, dtype=np.float64),
                                np.ascontiguousarray(req, dtype=np.float64),
                                np.ascontiguousarray(allowance, dtype=np.float64), field,
                                int(cfg.max_depth), int(cfg.max_refine))


def _allowance(traj: Trajectory, ctx: CheckContext) -> np.ndarray:
    if ctx.allowance is not None:
        return ctx.allowance
    if ctx.sweep.curvature_allowance:
        return path_allowance(traj)
    return np.zeros((traj.k, traj.horizon))


@dataclass(frozen=True)
class Escape:
    """The escape rule's requirement for one state (see `escape_requirement`)."""

    req: np.ndarray  # [S] required clearance of each sphere centre along the sweep
    inside: np.ndarray  # [S] bool: spheres that start inside their margin (lowered requirement)
    start: np.ndarray  # [S] certified clearance of each sphere centre at the start state
    gain_m: float  # how much further out the braked rest state must leave them
    touch: np.ndarray | None = None  # [S] bool: spheres measured in the scene's touch scene

    def progress(self, spheres_end: np.ndarray, scene: Scene, full: np.ndarray) -> np.ndarray:
        """[K] margin of "heads out": every sphere that started inside its margin ends
        (spheres_end [K, S, 3], the braked rest state) at least gain_m further out, or clear of
        its full requirement full [S]."""
        k = spheres_end.shape[0]
        out = np.full(k, np.inf)
        for idx, sc in sphere_scenes(scene, self.touch, self.inside.shape[0]):
            idx = idx[self.inside[idx]]
            if idx.size:
                end = sc.clearance(spheres_end[:, idx].reshape(-1, 3)).reshape(
                    k, idx.size
                )  # [K, V]
                need = np.minimum(full[idx], self.start[idx] + self.gain_m)  # [V]
                out = np.minimum(out, np.min(end - need, axis=1))
        return out


def sphere_scenes(scene: Scene, touch: np.ndarray | None, n_spheres: int
                  ) -> list[tuple[np.ndarray, Scene]]:
    """The spheres [S] split by the scene each is checked against: (indices, scene) pairs. The
    touch spheres (`touch` [S] bool) see the scene's `touch` scene where it has one (graze
    surfaces relaxed), every other sphere the scene itself (graze surfaces as full obstacles)."""
    every = np.arange(n_spheres)
    if scene.touch is None or touch is None or not np.any(touch):
        return [(every, scene)]
    mask = np.asarray(touch, dtype=bool)
    if mask.all():
        return [(every, scene.touch)]
    return [(every[~mask], scene), (every[mask], scene.touch)]


def escape_requirement(centres0: np.ndarray, radii: np.ndarray, margin_m: float, scene: Scene,
                       slack_m: float, gain_m: float, touch: np.ndarray | None = None) -> Escape:
    """The escape rule: spheres (centres0 [S, 3] at the current state, radii [S]) already inside
    their margin (certified clearance c0 < radius + margin) must keep a clearance of
    c0 - min(slack_m, max(0, c0 - radius)) along the sweep, instead of radius + margin: never
    closer than now by more than slack_m, and never touching (or deeper) if they do not touch
    (are not that deep) now. A centre inside an obstacle (c0 < 0) escapes only where the field is
    the exact signed distance (boxes and the known region's bounds; its value there is minus the
    penetration depth); in a scene with points, grids or unknown voxels it keeps the full
    requirement and the state stays trapped (fail closed). 1e-9 m is given up to the rounding of
    the compiled field against this one. `touch` [S]: the spheres measured in the scene's
    touch scene (`sphere_scenes`)."""
    full = np.asarray(radii, dtype=np.float64) + margin_m  # [S]
    x = np.ascontiguousarray(centres0, dtype=np.float64)
    c0, signed = np.empty(x.shape[0]), np.zeros(x.shape[0], dtype=bool)
    for idx, sc in sphere_scenes(scene, touch, x.shape[0]):
        prim = scene_primitive_field(sc)
        xi = np.ascontiguousarray(x[idx])
        c0[idx] = kernels.field_values(xi, prim) if prim is not None else sc.clearance(xi)
        signed[idx] = prim is not None
    inside = ((c0 >= 0) | signed) & np.isfinite(c0) & (c0 < full)
    dip = np.minimum(slack_m, np.maximum(0.0, c0 - radii))
    req = np.where(inside, c0 - dip - 1e-9, full)
    return Escape(req, inside, c0, gain_m, touch)


def c1_collision(traj: Trajectory, ctx: CheckContext) -> CheckResult:
    """c1: swept spheres, inflated by the sensor margin, stay clear of occupied/unknown space.

    Each sphere centre's required clearance is radius + sensor margin; the escape rule
    (`ctx.escape`) lowers it for spheres already inside their margin (`escape_requirement`).
    The embodiment's touch spheres are checked against the scene's touch scene, the others
    against the scene itself (`sphere_scenes`)."""
    s = traj.spheres.shape[2]
    if s == 0:
        return CheckResult.of(np.full(traj.k, -np.inf), "c1_no_geometry")
    if ctx.escape is not None:
        req = ctx.escape.req
    else:
        req = np.asarray(traj.radii, dtype=np.float64) + ctx.emb.sensor_margin_m  # [S]
    allow = _allowance(traj, ctx)
    # Spheres that do not line up with the spec's: none relaxed (every sphere sees graze in full).
    touch = ctx.emb.touch_mask if ctx.emb.touch_mask.shape == (s,) else None
    margin = np.full(traj.k, np.inf)
    settled: np.ndarray | None = np.zeros(traj.k, dtype=bool)
    for idx, scene in sphere_scenes(ctx.scene, touch, s):
        centres = traj.spheres if idx.size == s else traj.spheres[:, :, idx]  # [K, T+1, S', 3]
        prim = scene_primitive_field(scene) if ctx.sweep.compiled else None
        if prim is None:  # the NumPy sweep does not tell which failures are settled
            margin = np.minimum(margin, swept_margin(centres, req[idx], allow, scene.clearance,
                                                     ctx.sweep))
            settled = None
        else:
            m, st = _swept_compiled(centres, req[idx], allow, prim, ctx.sweep)
            margin = np.minimum(margin, m)
            settled = None if settled is None else settled | st
    return CheckResult.of(margin, "c1_collision", settled=settled)


# ------------------------------------------------------------------------------------------------
# c2, c3: kinematic limits
# ------------------------------------------------------------------------------------------------
def c2_joint_limits(traj: Trajectory, ctx: CheckContext) -> CheckResult:
    """c2: lower <= q <= upper at every state (q is linear between states, so this is exact),
    and the forward model tracked the commanded motion (`tracked`, e.g. IK converged)."""
    emb = ctx.emb
    untracked = ~np.asarray(traj.tracked, dtype=bool)
    if emb.kinematics.joints:
        lo, hi = emb.joint_range
        margin = np.min(np.minimum(traj.q - lo, hi - traj.q), axis=(1, 2))  # [K]
    else:
        margin = np.full(traj.k, np.inf)
    return CheckResult.of(margin, "c2_joint_limit", True, untracked, "c2_untracked")


def c3_vel_acc(traj: Trajectory, ctx: CheckContext) -> CheckResult:
    """c3: joint, end-effector and base velocity and acceleration limits.

    Velocities are checked both as commanded (`ctx.actions` [K, T, A] on the live channels
    `ctx.live` [A]) and as executed by the forward model; accelerations are finite differences
    of the executed velocities, starting from the initial state's velocities (`ctx.init_*`
    [K, D]). The tool's angular rate and the gripper are commanded only (no executed
    counterpart, no acceleration limit). Every group of channels goes through one pass of
    kernels.rate_margin.
    """
    emb = ctx.emb
    lim, k = emb.limits, traj.k
    actions = _given(ctx.actions, "actions")
    live = emb.mask if ctx.live is None else ctx.live
    init_qd, init_twist = _given(ctx.init_qd, "init_qd"), _given(ctx.init_twist, "init_twist")
    init_ee_vel = _given(ctx.init_ee_vel, "init_ee_vel")
    vel: list[np.ndarray] = []  # channel blocks [K, T, d]
    cmd: list[np.ndarray] = []  # [K, T, d]
    init: list[np.ndarray] = []  # [K, d]
    group: list[int] = []  # per channel
    v_lim: list[float] = []  # per group
    a_lim: list[float] = []
    has_acc: list[bool] = []

    def add(
        v: np.ndarray,
        c: np.ndarray,
        v0: np.ndarray,
        groups: list[int],
        vl: list[float],
        al: list[float],
        acc: bool,
    ) -> None:
        vel.append(v)
        cmd.append(c)
        init.append(v0)
        group.extend(len(v_lim) + g for g in groups)
        v_lim.extend(vl)
        a_lim.extend(al)
        has_acc.extend([acc] * len(vl))

    joints = emb.kinematics.joints
    if joints:  # each joint its own group; no commanded joint speeds (the executed ones twice)
        add(traj.qd, traj.qd, init_qd, list(range(len(joints))), [j.vel_limit for j in joints],
            [j.acc_limit for j in joints], True)
    if np.any(live[EE_LINEAR]):
        add(
            traj.ee_vel,
            actions[..., EE_LINEAR],
            init_ee_vel,
            [0, 0, 0],
            [lim.ee_lin_vel],
            [lim.ee_lin_acc],
            True,
        )
    if np.any(live[EE_ANGULAR]):
        ang = actions[..., EE_ANGULAR]
        add(ang, ang, np.zeros((k, 3)), [0, 0, 0], [lim.ee_ang_vel], [0.0], False)
    if live[GRIPPER]:  # |command| <= 1
        grip = actions[..., GRIPPER:GRIPPER + 1]
        add(grip, grip, np.zeros((k, 1)), [0], [1.0], [0.0], False)
    if emb.moves_base:  # planar speed (vx, vy) and yaw rate
        add(
            traj.base_twist,
            actions[..., 0:3],
            init_twist,
            [0, 0, 1],
            [lim.base_lin_vel, lim.base_ang_vel],
            [lim.base_lin_acc, lim.base_ang_acc],
            True,
        )
    if not vel:
        return CheckResult.trivial(k)
    f64 = np.float64
    margin = kernels.rate_margin(
        np.concatenate(vel, axis=2, dtype=f64),
        np.concatenate(cmd, axis=2, dtype=f64),
        np.concatenate(init, axis=1, dtype=f64),
        np.array(group, dtype=np.intp),
        np.array(v_lim, f64),
        np.array(a_lim, f64),
        np.array(has_acc),
        float(traj.dt),
    )
    return CheckResult.of(margin, "c3_vel_acc")


# ------------------------------------------------------------------------------------------------
# c4, c5: stability and terrain
# ------------------------------------------------------------------------------------------------
def stability_applies(emb: Embodiment) -> bool:
    """Legged robots and mobile manipulators always; other moving bases when they declare a
    support polygon and a centre-of-mass height. Fixed arms never (bolted down)."""
    if emb.kind in ("legged", "mobile_manipulator"):
        return True
    return emb.moves_base and bool(emb.geometry.support_polygon) and emb.dynamics.com_height_m > 0


def support_polygon(emb: Embodiment) -> np.ndarray | None:
    """The convex CCW support polygon (stance/wheel contacts; else the footprint), or None."""
    poly = emb.geometry.support_polygon or emb.geometry.footprint
    return convex_ccw(np.asarray(poly, dtype=np.float64)) if poly else None


def c4_stability(traj: Trajectory, ctx: CheckContext) -> CheckResult:
    """c4: the cart-table ZMP (kernels.zmp_margin) stays inside the support polygon by
    `stability_margin_m` at every step, from the base twist `ctx.init_twist` [K, 3] at the first
    state."""
    emb, scene = ctx.emb, ctx.scene
    if not stability_applies(emb):
        return CheckResult.trivial(traj.k)
    init_twist = _given(ctx.init_twist, "init_twist")
    poly = support_polygon(emb) if ctx.support is None else ctx.support
    if poly is None:
        return CheckResult.of(np.full(traj.k, -np.inf), "c4_no_support_polygon")
    if traj.horizon == 0:
        return CheckResult.of(np.full(traj.k, np.inf), "c4_zmp")
    k, t = traj.k, traj.horizon
    xy = traj.base_pose[:, 1:, :2]  # [K, T, 2] where each step ends
    grad = np.zeros((k, t, 2)) if scene.heightmap is None else scene.heightmap.gradient(xy)
    f64 = np.float64
    zmp = kernels.zmp_margin(
        np.ascontiguousarray(traj.base_twist, f64),
        np.ascontiguousarray(init_twist, f64),
        float(traj.dt),
        float(emb.dynamics.com_height_m),
        np.ascontiguousarray(traj.base_pose[:, 1:, 2]),
        np.ascontiguousarray(grad, f64),
        np.ascontiguousarray(poly, f64),
    )
    return CheckResult.of(zmp - emb.dynamics.stability_margin_m, "c4_zmp")


def _footprint_samples(traj: Trajectory, emb: Embodiment, spacing_m: float) -> np.ndarray:
    """Base centre and footprint vertices along the path, sub-sampled -> [K, N, F+1, 2].

    Step (k, t) is cut into n_kt = ceil(travel / spacing) pieces, travel counting the footprint's
    rotation; steps needing fewer pieces than the batch's maximum repeat their last sample, so
    every candidate's samples (and hence its verdict) are independent of the other candidates.
    """
    pose = traj.base_pose  # [K, T+1, 3]
    if traj.horizon:
        radius = emb.footprint_radius
        d = np.diff(pose, axis=1)  # [K, T, 3]
        travel = _norm(d[..., :2]) + radius * np.abs(d[..., 2])  # [K, T]
        n = np.maximum(1, np.ceil(travel / spacing_m)).astype(np.intp)  # [K, T]
        j = np.arange(int(n.max()))
        f = np.minimum(j, n[..., None] - 1) / n[..., None]  # [K, T, N]
        inner = pose[:, :-1, None] + f[..., None] * d[:, :, None]  # [K, T, N, 3]
        pose = np.concatenate([inner.reshape(traj.k, -1, 3), pose[:, -1:]], axis=1)
    pts = np.zeros((1, 2)) if not emb.geometry.footprint else np.concatenate(
        [np.zeros((1, 2)), np.asarray(emb.geometry.footprint, dtype=np.float64)])  # [F+1, 2]
    rot = rot2(pose[..., 2])  # [K, N, 2, 2]
    return pose[..., None, :2] + np.einsum("knij,fj->knfi", rot, pts)


def c5_terrain(traj: Trajectory, ctx: CheckContext) -> CheckResult:
    """c5: slope and step height under the base centre and footprint along the (sub-sampled) path.

    Terrain outside the heightmap is unknown and fails; a scene without a heightmap passes only
    if it declares a known flat floor.
    """
    emb, scene = ctx.emb, ctx.scene
    if not emb.moves_base:
        return CheckResult.trivial(traj.k)
    dyn = emb.dynamics
    hm = scene.heightmap
    if hm is None:
        if scene.flat_ground_z is None:
            return CheckResult.of(np.full(traj.k, -np.inf), "c5_terrain_unknown")
        return CheckResult.of(np.full(traj.k, min(dyn.max_slope_rad, dyn.max_step_m)), "c5_terrain")
    worst_slope, worst_step = hm.worst_slope_rad, hm.worst_step_m
    if worst_slope <= dyn.max_slope_rad and worst_step <= dyn.max_step_m:
        # The whole map is traversable: only "stays on the map" remains. Every footprint sample
        # lies within the footprint radius of a base position on a chord between two states.
        radius = emb.footprint_radius
        lo = hm.origin_xy + radius
        hi = hm.origin_xy + (np.array(hm.z.shape[::-1]) - 1) * hm.resolution_m - radius
        x, y = traj.base_pose[..., 0], traj.base_pose[..., 1]
        if (
            x.min() >= lo[0] and x.max() <= hi[0] and y.min() >= lo[1] and y.max() <= hi[1]
        ):  # NaN: False
            m = min(dyn.max_slope_rad - worst_slope, dyn.max_step_m - worst_step)
            return CheckResult.of(np.full(traj.k, m), "c5_slope_step")
    xy = _footprint_samples(traj, emb, 0.5 * hm.resolution_m)
    slope, step, known = hm.lookup(xy)
    margin = np.min(np.minimum(dyn.max_slope_rad - slope, dyn.max_step_m - step), axis=(1, 2))
    unknown = ~np.all(known, axis=(1, 2))
    return CheckResult.of(margin, "c5_slope_step", True, unknown, "c5_terrain_unknown")


# ------------------------------------------------------------------------------------------------
# c7: self-collision
# ------------------------------------------------------------------------------------------------
def sphere_groups(emb: Embodiment, sphere_link: tuple[str, ...]) -> np.ndarray:
    """[S] each sphere's link as its place in the chain: base 0, joint i i + 1; a link not in the
    chain counts as the tool, after the last joint."""
    chain = ["base"] + [j.name for j in emb.kinematics.joints]
    order = {name: i for i, name in enumerate(chain)}
    return np.array([order.get(link, len(chain)) for link in sphere_link], dtype=np.intp)


def self_collision_pairs(emb: Embodiment, sphere_link: tuple[str, ...]) -> np.ndarray:
    """Sphere index pairs [P, 2] on non-adjacent links, minus `self_collision_ignore`.

    Links one apart in the chain (`sphere_groups`) are adjacent. Each pair lists the sphere
    nearer the base first, and pairs are sorted by link pair, then sphere: the runs c7's kernel
    certifies link against link."""
    group = sphere_groups(emb, sphere_link)
    ignore = {frozenset(p) for p in emb.geometry.self_collision_ignore}
    pairs = []
    for i, li in enumerate(sphere_link):
        for j in range(i + 1, len(sphere_link)):
            lj = sphere_link[j]
            if li == lj or frozenset((li, lj)) in ignore or abs(group[i] - group[j]) <= 1:
                continue
            pairs.append((i, j) if group[i] <= group[j] else (j, i))
    pairs.sort(key=lambda p: (group[p[0]], group[p[1]], p[0], p[1]))
    return np.array(pairs, dtype=np.intp).reshape(-1, 2)


def base_frame(traj: Trajectory) -> Trajectory:
    """The same motion seen from the robot's base: sphere centres in the base frame, the base
    fixed at the origin (q, tracking and velocities unchanged).

    Every sphere is placed through the base pose (x, y, yaw, z), so distances between spheres,
    and hence c7, do not depend on it; in the base frame the motion has no yaw arc, so its
    curvature allowance is the joints' alone, far smaller for a turning mobile base.
    """
    f64 = np.float64
    pose, z = traj.base_pose, traj.base_z  # [K, T+1, 3], [K, T+1]
    local = kernels.to_base_frame(
        np.ascontiguousarray(traj.spheres, f64),
        np.ascontiguousarray(pose, f64),
        np.ascontiguousarray(z, f64),
    )  # [K, T+1, S, 3]
    return Trajectory(
        traj.dt,
        np.zeros_like(pose),
        np.zeros_like(traj.base_twist),
        np.zeros_like(z),
        traj.q,
        traj.qd,
        traj.ee_pos,
        traj.ee_vel,
        local,
        traj.radii,
        traj.sphere_link,
        traj.tracked,
    )


def _bends(traj: Trajectory, on_base: np.ndarray) -> np.ndarray:
    """[S] 0.0 for spheres that are fixed in the trajectory's frame (on_base [S], with a base
    that does not move in it: a fixed arm, or `base_frame`), else 1.0: only moving spheres'
    paths can stray from their chords."""
    pose, z = traj.base_pose, traj.base_z
    still = bool(np.all(pose == pose[:, :1]) and np.all(z == z[:, :1]))
    return np.where(on_base & still, 0.0, 1.0)


def c7_self_collision(traj: Trajectory, ctx: CheckContext) -> CheckResult:
    """c7: non-adjacent link spheres (`ctx.pairs`) never overlap, along the whole motion.

    Distances between spheres do not depend on the frame, so any frame the robot moves
    rigidly in will do; for a moving base the Shield passes `base_frame(traj)`.

    Two centres moving linearly in a step have a linearly moving difference, so the minimum
    distance over the step is exact (point-to-segment); each moving sphere's path may stray
    from its chord by the curvature allowance (`_bends`), so each pair must clear by up to twice
    the allowance more. Bounding balls of each link's and each sphere's motion certify the pairs
    that stay far apart (kernels.self_collision_margin). `ctx.groups` [S]: `sphere_groups`
    (default: every sphere its own group; the same verdict, slower).
    """
    pairs = self_collision_pairs(ctx.emb, traj.sphere_link) if ctx.pairs is None else ctx.pairs
    if pairs.shape[0] == 0:
        return CheckResult.trivial(traj.k)
    allow = _allowance(traj, ctx)  # [K, T]
    groups = ctx.groups
    if groups is None:
        group, on_base = (
            np.arange(traj.spheres.shape[2]),
            np.array([link == "base" for link in traj.sphere_link]),
        )
    else:
        group, on_base = groups, groups == 0  # sphere_groups: the base is group 0
    margin, settled = kernels.self_collision_margin(
        np.ascontiguousarray(traj.spheres, dtype=np.float64),
        np.asarray(traj.radii, dtype=np.float64),
        np.ascontiguousarray(pairs, dtype=np.intp),
        np.ascontiguousarray(group, dtype=np.intp),
        _bends(traj, on_base.astype(bool)),
        np.ascontiguousarray(allow, dtype=np.float64),
    )
    return CheckResult.of(margin, "c7_self_collision", settled=settled)


# ------------------------------------------------------------------------------------------------
# c8: geofence and forbidden regions
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FenceRegion:
    """c8's allowed region: inside every geofence polygon (the embodiment's and the site's),
    inside the height band, outside every forbidden box (the embodiment's and the site's).

    Built once per scene and embodiment (`of`); `field` is its signed distance (> 0 allowed), a
    min of exact signed distances and hence 1-Lipschitz, as the swept check requires. A convex
    fence uses its edge half-planes: exact inside (where a pass needs it) and negative outside.
    """

    fences: tuple[np.ndarray, ...]  # polygons [E, 2], world xy
    convex: tuple[np.ndarray | None, ...]  # the CCW form of each fence that is convex
    lower: np.ndarray  # [F, 3] forbidden boxes
    upper: np.ndarray  # [F, 3]
    z_band: tuple[float, float]
    primitive: (
        PrimitiveField | None
    )  # the same region for kernels.py; None if a fence is not convex

    @staticmethod
    def of(emb: Embodiment, scene: Scene) -> FenceRegion:
        fences = list(scene.geofences)
        if emb.geofence:
            fences.append(np.asarray(emb.geofence, dtype=np.float64))
        lo = np.concatenate(
            [np.array([b.lower for b in emb.forbidden]).reshape(-1, 3), scene.forbidden_lower]
        )
        hi = np.concatenate(
            [np.array([b.upper for b in emb.forbidden]).reshape(-1, 3), scene.forbidden_upper]
        )
        convex = tuple(convex_ccw(p) for p in fences)
        z_band = (float(emb.geofence_z[0]), float(emb.geofence_z[1]))
        return FenceRegion(
            tuple(fences), convex, lo, hi, z_band, _fence_primitive(convex, lo, hi, z_band)
        )

    @property
    def applies(self) -> bool:
        return (
            bool(self.fences) or self.lower.shape[0] > 0 or bool(np.any(np.isfinite(self.z_band)))
        )

    def field(self, x: np.ndarray) -> np.ndarray:
        """Signed distance to leaving the region at x [N, 3] -> [N] (> 0 allowed)."""
        z_lo, z_hi = self.z_band
        c = np.minimum(x[:, 2] - z_lo, z_hi - x[:, 2])
        for poly, cvx in zip(self.fences, self.convex, strict=True):
            if cvx is not None:
                c = np.minimum(c, convex_polygon_clearance(x[:, :2], cvx))
            else:
                c = np.minimum(c, polygon_signed_distance(x[:, :2], poly))
        if self.lower.shape[0]:
            c = np.minimum(c, np.min(box_signed_distance(x, self.lower, self.upper), axis=-1))
        return np.where(np.isnan(c), -np.inf, c)


def _fence_primitive(convex: tuple[np.ndarray | None, ...], lower: np.ndarray, upper: np.ndarray,
                     z_band: tuple[float, float]) -> PrimitiveField | None:
    """A fence region as a primitive field (kernels.py); None if a fence is not convex."""
    if any(c is None for c in convex):
        return None
    planes = [edge_half_planes(c) for c in convex if c is not None]
    return (
        np.array([-np.inf, -np.inf, z_band[0]]),
        np.array([np.inf, np.inf, z_band[1]]),
        np.array(lower),
        np.array(upper),
        np.concatenate(planes) if planes else np.zeros((0, 3)),
        np.zeros((0, 8)),
    )


def c8_geofence(traj: Trajectory, ctx: CheckContext) -> CheckResult:
    """c8: every swept sphere stays inside the geofences and height band, outside forbidden boxes
    (the region `ctx.region`)."""
    region = FenceRegion.of(ctx.emb, ctx.scene) if ctx.region is None else ctx.region
    if not region.applies:
        return CheckResult.trivial(traj.k)
    if traj.spheres.shape[2] == 0:
        return CheckResult.of(np.full(traj.k, -np.inf), "c8_no_geometry")
    cfg = ctx.sweep
    allow = _allowance(traj, ctx)
    req = np.asarray(traj.radii, dtype=np.float64)
    prim = region.primitive if cfg.compiled else None
    if prim is None:
        return CheckResult.of(
            swept_margin(traj.spheres, req, allow, region.field, cfg), "c8_geofence"
        )
    margin, settled = _swept_compiled(traj.spheres, req, allow, prim, cfg)
    return CheckResult.of(margin, "c8_geofence", settled=settled)


# ------------------------------------------------------------------------------------------------
# c6: recursive feasibility of the certified stop
# ------------------------------------------------------------------------------------------------
def c6_stopping(brake: Trajectory, ctx: CheckContext) -> CheckResult:
    """c6: the certified braking manoeuvre from the end of the executed prefix passes c1, c4, c5
    and c8 (and the forward model tracks it); under the escape rule its rest state also lies
    further out (`Escape.progress`).

    `brake` is the braking trajectory (state 0 = the state at h_exec); `ctx.init_twist` [K, 3]
    the base twist at that state, for the deceleration the ZMP sees.
    """
    ctx = replace(ctx, allowance=_allowance(brake, ctx))
    subs = (
        (c1_collision(brake, ctx), "c6_stop_collision"),
        (c4_stability(brake, ctx), "c6_stop_stability"),
        (c5_terrain(brake, ctx), "c6_stop_terrain"),
        (c8_geofence(brake, ctx), "c6_stop_geofence"),
    )
    margin = np.min(np.stack([r.margin for r, _ in subs]), axis=0)
    passed = np.all(np.stack([r.passed for r, _ in subs]), axis=0)
    untracked = ~np.asarray(brake.tracked, dtype=bool)
    ok = passed & ~untracked
    codes = ("",) * brake.k
    if not ok.all():
        codes = tuple(
            "c6_stop_untracked"
            if untracked[kk]
            else next((code for r, code in subs if not r.passed[kk]), "")
            for kk in range(brake.k)
        )
    margin = np.where(~ok & (margin >= 0), -np.inf, margin)
    # Settled where a failure does not depend on the allowance: c4, c5, tracking, or a settled
    # failure of c1 or c8.
    c1, c4, c5, c8 = (r for r, _ in subs)
    settled = untracked | ~c4.passed | ~c5.passed
    for r in (c1, c8):
        if r.settled is not None:
            settled = settled | (r.settled & ~r.passed)
    result = CheckResult(ok, margin, codes, True, settled & ~ok)
    return result if ctx.escape is None else _escape_progress(result, brake, ctx)


def _escape_progress(result: CheckResult, brake: Trajectory, ctx: CheckContext) -> CheckResult:
    """c6 under the escape rule: a stop that passes but leaves a sphere that started inside its
    margin no further out fails ("c6_escape_no_progress"; the rest state does not depend on the
    allowance, so the failure is settled)."""
    assert ctx.escape is not None
    full = np.asarray(brake.radii, dtype=np.float64) + ctx.emb.sensor_margin_m  # [S]
    gain = ctx.escape.progress(brake.spheres[:, -1], ctx.scene, full)  # [K]
    stuck = (gain < 0) & result.passed
    if not stuck.any():
        return result
    codes = tuple(
        "c6_escape_no_progress" if b else c for b, c in zip(stuck, result.codes, strict=True)
    )
    settled = stuck if result.settled is None else result.settled | stuck
    return CheckResult(
        result.passed & ~stuck, np.where(stuck, gain, result.margin), codes, True, settled
    )


# ------------------------------------------------------------------------------------------------
# C_emb: the checks in order, each with the trajectory it certifies
# ------------------------------------------------------------------------------------------------
View = Literal["rollout", "commanded", "body", "brake"]


@dataclass(frozen=True)
class Check:
    """One check of C_emb as the Shield runs it.

    `view`: the trajectory it certifies: "rollout" the candidates' predicted motion, "commanded"
    the motion they command (c3: without a committed goal's catch-up), "body" the rollout seen
    from the base (c7), "brake" the certified stop from the end of the executed prefix (c6).
    `swept`: it reads `ctx.allowance`, so the Shield's two-tier allowance applies to it."""

    run: Callable[[Trajectory, CheckContext], CheckResult]
    view: View = "rollout"
    swept: bool = False


CHECKS: tuple[Check, ...] = (
    Check(c1_collision, swept=True),
    Check(c2_joint_limits),
    Check(c3_vel_acc, "commanded"),
    Check(c4_stability),
    Check(c5_terrain),
    Check(c6_stopping, "brake", swept=True),
    Check(c7_self_collision, "body", swept=True),
    Check(c8_geofence, swept=True),
)
