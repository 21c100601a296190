"""Scripted experts for LIBERO tasks, composed from the BDDL goal and privileged object poses.

The goal's predicates become skills, in order: `Turnon` a stove -> `turn` (grasp its knob, twist
it about its hinge), `In` / `On` -> `place` (grasp the object from above, lift it over everything
on the table, lower it onto / into the target, release), `Close` -> `push` (a drawer along its
slide, a door around its hinge, with closed fingers). A skill whose predicate already holds is
skipped; one that does not hold after its last phase is tried again (`attempts`).

The expert reads the policy observation [39] of `LiberoEnv.policy_obs` (Meta-World's layout:
state [18] with the current skill's object at [4:11], the previous state [18], the skill's target
point [36:39]) plus the static geometry of the skill's objects (bounding boxes in their own
frames, read once per episode), so `ImperfectExpert`'s delayed and displaced observations turn
into late and wrong sub-goals the same way as on the other suites. Its phase within a skill is
its own state (`ExpertState`, copied into the env's snapshots); which skill is current, and
whether a skill succeeded, it asks LIBERO (the goal predicates: privileged, like the poses).

Motion: a P command towards the phase's tool target, capped at `speed_mps`, changing from the
tool's measured velocity by at most `accel_mps2` per second (the arm follows it, and the shield's
c3 accepts it); the tool holds its reset orientation turned about the vertical by the phase's yaw.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import mujoco
import numpy as np

from jepa_shield.sim.libero_goal import GoalPredicate

PLACE, TURN, PUSH = "place", "turn", "push"


@dataclass(frozen=True)
class Skill:
    kind: str  # PLACE, TURN or PUSH
    obj: str  # the object to move, or the fixture / region whose joint to work
    target: str  # PLACE: the region or object to put it in / on; else the same as obj
    pred: GoalPredicate


def plan(preds: tuple[GoalPredicate, ...]) -> tuple[Skill, ...]:
    """Skills for a goal: knobs first (nothing stands on them yet), then placements, then
    closing (a drawer or door closes over what was put inside)."""
    turn = [Skill(TURN, p.args[0], p.args[0], p) for p in preds if p.name == "turnon"]
    place = [Skill(PLACE, p.args[0], p.args[1], p) for p in preds if p.spatial]
    close = [Skill(PUSH, p.args[0], p.args[0], p) for p in preds if p.name == "close"]
    known = {id(s.pred) for s in (*turn, *place, *close)}
    left = [p for p in preds if id(p) not in known]
    if left:
        raise ValueError(f"no skill for goal predicates {left}")
    return (*turn, *place, *close)


@dataclass
class ExpertState:
    skill: int = 0
    phase: int = 0
    steps: int = 0  # control steps in the current phase
    attempts: int = 0
    held: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [3] object - tool when grasped
    yaw0: float = 0.0  # the tool's yaw when it grasped
    turn: float = 0.0  # PLACE: the turn about the vertical that aligns the object with its target

    def copy(self) -> ExpertState:
        return replace(self, held=self.held.copy())


@dataclass(frozen=True)
class Geometry:
    """Static geometry of one skill's object, from the model at the episode's start."""

    half: np.ndarray  # [3] half extents of its collision geoms' box in its own frame, m
    center: np.ndarray  # [3] that box's centre in its own frame, m
    joint: int = -1  # PUSH / TURN: the joint to work (-1: none)
    # A small knob on top, over the centre (a moka pot's lid knob): its centre in the object's
    # frame, grasped where the object is too wide to close across; None where there is none.
    knob: np.ndarray | None = None


def _yaw(q: np.ndarray) -> float:
    w, x, y, z = q
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap(a: float, period: float) -> float:
    """a wrapped to [-period / 2, period / 2)."""
    return float((a + period / 2) % period - period / 2)


@dataclass(frozen=True)
class LiberoExpert:
    """One task's expert: `act(obs [39], hand_rot [3, 3], state, world)` -> action [7]."""

    skills: tuple[Skill, ...]
    hand_rot0: np.ndarray  # [3, 3] the tool's orientation at reset
    finger_axis0: float  # yaw of the fingers' closing axis at reset, rad
    ee_speed_mps: float
    ang_speed_radps: float
    dt: float
    speed_mps: float = 0.2
    accel_mps2: float = 3.0
    kp: float = 8.0  # 1/s
    kr: float = 3.0  # 1/s
    max_ang_radps: float = 1.0
    hover_m: float = 0.06  # above the object's top before descending
    grip_depth_m: float = 0.03  # fingertips below the object's top when grasping
    max_width_m: float = 0.07  # wider than this: grasp the rim, not across the object
    rim_in_m: float = 0.012  # rim grasp: the tool point inside the box's edge
    close_steps: int = 10
    release_steps: int = 8
    tol_m: float = 0.012
    attempts: int = 2
    push_tilt_rad: float = 0.5

    # ------------------------------------------------------------------ motion
    def _move(self, o: np.ndarray, target: np.ndarray, speed: float | None = None) -> np.ndarray:
        """Tool velocity [3] in units of ee_speed_mps towards `target`."""
        cap = self.speed_mps if speed is None else speed
        v_want = self.kp * (target - o[0:3])
        n = float(np.linalg.norm(v_want))
        if n > cap:
            v_want *= cap / n
        v_now = (o[0:3] - o[18:21]) / self.dt
        dv = v_want - v_now
        m = float(np.linalg.norm(dv))
        step = self.accel_mps2 * self.dt
        v = v_now + dv * min(1.0, step / m) if m > 0 else v_want
        return v / self.ee_speed_mps

    def _turn(self, hand_rot: np.ndarray, yaw: float, tilt: np.ndarray | None = None) -> np.ndarray:
        """Angular velocity [3] (units of ang_speed_radps) towards the reset orientation turned
        by `yaw` about the vertical, then by the rotation vector `tilt` [3] (world)."""
        from scipy.spatial.transform import Rotation

        goal = _rot_z(yaw) @ self.hand_rot0
        if tilt is not None:
            goal = Rotation.from_rotvec(tilt).as_matrix() @ goal
        err = Rotation.from_matrix(goal @ hand_rot.T).as_rotvec()
        w = self.kr * err
        w *= min(1.0, self.max_ang_radps / max(float(np.linalg.norm(w)), 1e-12))
        return w / self.ang_speed_radps

    def _yaw_for(self, axis_yaw: float) -> float:
        """The tool yaw (about its reset orientation) that closes the fingers along axis_yaw."""
        return _wrap(axis_yaw - self.finger_axis0, np.pi)

    # ------------------------------------------------------------------ grasp geometry
    def grasp(self, o: np.ndarray, g: Geometry) -> tuple[np.ndarray, float]:
        """(tool point at the grasp [3], closing-axis yaw) for the object pose in o."""
        from scipy.spatial.transform import Rotation

        pos, quat = o[4:7], o[7:11]
        rot = Rotation.from_quat([quat[1], quat[2], quat[3], quat[0]]).as_matrix()
        center = pos + rot @ g.center
        top = center[2] + float(np.abs(rot[2]) @ g.half)
        yaw = _yaw(quat)
        hx, hy = float(g.half[0]), float(g.half[1])
        short = 0.0 if hx <= hy else np.pi / 2  # across the narrower side (own frame)
        width = 2 * min(hx, hy)
        z = top - min(self.grip_depth_m, float(g.half[2]))
        if width <= self.max_width_m:
            return np.array([center[0], center[1], z]), yaw + short
        if g.knob is not None:  # held on the object's axis: it does not swing when lifted
            return pos + rot @ g.knob, yaw
        # Too wide to close across: grasp its wall on the side facing the robot (-x).
        u = np.array([-1.0, 0.0])
        r = float(np.abs(u @ rot[:2, :2]) @ g.half[:2]) - self.rim_in_m
        xy = center[:2] + r * u
        return np.array([xy[0], xy[1], top - 0.02]), float(np.arctan2(u[1], u[0]))

    # ------------------------------------------------------------------ acting
    def act(self, o: np.ndarray, hand_rot: np.ndarray, s: ExpertState, world: Any) -> np.ndarray:
        """Normalised action [7] for observation o [39]; advances s. `world` answers the
        privileged questions (`LiberoEnv`): geometry(skill), holds(pred), and for a placement
        place_z, ceiling and target_axis of the skill's index."""
        while s.skill < len(self.skills) and world.holds(self.skills[s.skill].pred):
            s.skill, s.phase, s.steps, s.attempts = s.skill + 1, 0, 0, 0
        if s.skill >= len(self.skills):  # all done: hold still, open
            return np.concatenate([self._move(o, o[0:3]), self._turn(hand_rot, 0.0), [-1.0]])
        sk = self.skills[s.skill]
        g = world.geometry(sk)
        if sk.kind == PLACE:
            v, yaw, grip, done = self._place(o, s, g, world)
        elif sk.kind == TURN:
            v, yaw, grip, done = self._knob(o, s, g, world)
        else:
            v, yaw, grip, done = self._push(o, s, g, world)
        s.steps += 1
        if done:
            s.phase, s.steps = 0, 0
            s.attempts += 1
            if s.attempts >= self.attempts:  # give up on this one, try the rest
                s.skill, s.attempts = s.skill + 1, 0
        tilt = self._push_tilt(o) if sk.kind == PUSH else None
        a = np.concatenate([v, self._turn(hand_rot, yaw, tilt), [grip]])
        return np.clip(a, -1.0, 1.0)

    def _next(self, s: ExpertState, cond: Any) -> None:
        if cond:
            s.phase, s.steps = s.phase + 1, 0

    def _place(self, o: np.ndarray, s: ExpertState, g: Geometry,
               world: Any) -> tuple[np.ndarray, float, float, bool]:
        tool, obj, goal = o[0:3], o[4:7], o[36:39]
        grasp, axis = self.grasp(o, g)
        yaw = self._yaw_for(axis)
        bottom = obj[2] + (g.center[2] - g.half[2])  # upright: the box's bottom in world z
        carry = world.ceiling(s.skill) + (tool[2] - bottom) if s.phase >= 3 else 0.0
        if s.phase >= 3:  # holding it: turn it to the target's axis on the way
            yaw = s.yaw0 + s.turn
        if s.phase == 0:  # above the grasp point, open
            # Far from it: stay at least as high as now (rise first, never sweep low).
            far = np.linalg.norm(tool[:2] - grasp[:2]) > 0.03
            z = max(grasp[2] + self.hover_m, tool[2]) if far else grasp[2] + self.hover_m
            tgt = np.array([grasp[0], grasp[1], z])
            self._next(s, np.linalg.norm(tool - tgt) < 2 * self.tol_m and s.steps > 3)
            return self._move(o, tgt), yaw, -1.0, False
        if s.phase == 1:  # down to it
            self._next(s, np.linalg.norm(tool - grasp) < self.tol_m or s.steps > 40)
            return self._move(o, grasp, 0.12), yaw, -1.0, False
        if s.phase == 2:  # close
            if s.steps >= self.close_steps:
                s.held = obj - tool
                s.yaw0, s.turn = yaw, self._align(o, g, world.target_axis(s.skill))
                s.phase, s.steps = 3, 0
            return self._move(o, tool, 0.0), yaw, 1.0, False
        if s.phase == 3:  # lift straight up
            tgt = np.array([tool[0], tool[1], carry])
            lost = np.linalg.norm((obj - tool) - s.held) > 0.04
            if lost:
                return self._move(o, tool), yaw, -1.0, True
            self._next(s, tool[2] > carry - 2 * self.tol_m)
            return self._move(o, tgt), yaw, 1.0, False
        if s.phase == 4:  # over the target (the object's origin over the target point)
            off = obj - tool
            tgt = np.array([goal[0] - off[0], goal[1] - off[1], carry])
            lost = np.linalg.norm(off - s.held) > 0.04
            if lost:
                return self._move(o, tool), yaw, -1.0, True
            self._next(s, np.linalg.norm(tool[:2] - tgt[:2]) < self.tol_m)
            return self._move(o, tgt), yaw, 1.0, False
        if s.phase == 5:  # lower until the object rests (or reaches the target point)
            off = obj - tool
            place = world.place_z(s.skill) - (g.center[2] - g.half[2])  # its origin's z there
            tgt = np.array([goal[0] - off[0], goal[1] - off[1], place - off[2]])
            stalled = s.steps > 5 and abs(tool[2] - o[20]) < 0.0015
            self._next(s, tool[2] < tgt[2] + 0.005 or stalled or s.steps > 60)
            return self._move(o, tgt, 0.1), yaw, 1.0, False
        if s.phase == 6:  # release
            self._next(s, s.steps >= self.release_steps)
            return self._move(o, tool, 0.0), yaw, -1.0, False
        # retreat upwards (as far as the arm reaches), then this skill is over
        tgt = np.array([tool[0], tool[1], max(carry, bottom + 0.15)])
        return self._move(o, tgt), yaw, -1.0, tool[2] > tgt[2] - 2 * self.tol_m or s.steps > 40

    @staticmethod
    def _align(o: np.ndarray, g: Geometry, axis: float | None) -> float:
        """The turn [-pi/2, pi/2) that puts the object's long horizontal side along `axis`
        (a slot's long side; None: no turn)."""
        if axis is None:
            return 0.0
        long = _yaw(o[7:11]) + (0.0 if g.half[0] >= g.half[1] else np.pi / 2)
        return _wrap(axis - long, np.pi)

    def _knob(self, o: np.ndarray, s: ExpertState, g: Geometry,
              world: Any) -> tuple[np.ndarray, float, float, bool]:
        tool, knob = o[0:3], o[4:7]
        # On the hinge's axis (the knob body's origin), whatever the fingers close on.
        grasp = np.array([knob[0], knob[1], knob[2] + g.center[2] + g.half[2] - 0.02])
        yaw = self._yaw_for(_yaw(o[7:11]))
        if s.phase == 0:
            tgt = np.array([grasp[0], grasp[1], grasp[2] + self.hover_m])
            self._next(s, np.linalg.norm(tool - tgt) < 2 * self.tol_m and s.steps > 3)
            return self._move(o, tgt), yaw, -1.0, False
        if s.phase == 1:
            self._next(s, np.linalg.norm(tool - grasp) < self.tol_m or s.steps > 40)
            return self._move(o, grasp, 0.1), yaw, -1.0, False
        if s.phase == 2:
            if s.steps >= self.close_steps:
                s.yaw0, s.phase, s.steps = yaw, 3, 0
            return self._move(o, tool, 0.0), yaw, 1.0, False
        if s.phase == 3:  # twist: the knob's joint turns on above 0.5 rad (LIBERO's FlatStove)
            on = world.holds(self.skills[s.skill].pred)
            self._next(s, on or s.steps > 40)
            v = self._move(o, np.array([knob[0], knob[1], tool[2]]), 0.05)
            return v, s.yaw0 + 1.2, 1.0, False
        if s.phase == 4:
            self._next(s, s.steps >= self.release_steps)
            return self._move(o, tool, 0.0), s.yaw0 + 1.2, -1.0, False
        tgt = np.array([tool[0], tool[1], grasp[2] + 0.12])
        up = tool[2] > tgt[2] - 2 * self.tol_m or s.steps > 40
        return self._move(o, tgt), s.yaw0 + 1.2, -1.0, up

    def _push_tilt(self, o: np.ndarray) -> np.ndarray:
        """[3] rotation vector that leans the fingers `push_tilt_rad` into the push direction:
        the wrist and forearm stay back and up, clear of the frame the part closes into."""
        d = o[36:39] - o[4:7]
        d[2] = 0.0
        n = float(np.linalg.norm(d))
        if n < 1e-6:
            return np.zeros(3)
        return self.push_tilt_rad * np.cross(d / n, np.array([0.0, 0.0, 1.0]))

    def _push(self, o: np.ndarray, s: ExpertState, g: Geometry,
              world: Any) -> tuple[np.ndarray, float, float, bool]:
        """Close a drawer or door: the tool, fingers closed, pushes the part's contact point
        (o[4:7]) towards where it is when closed (o[36:39]); both from `world.push_points`."""
        tool, start, end = o[0:3], o[4:7], o[36:39]
        # The hand's long side (along the fingers' closing axis) across the push: the narrow
        # side leads, so the hand stays clear of the face the part closes into.
        yaw = self._yaw_for(float(np.arctan2(end[1] - start[1], end[0] - start[0])) + np.pi / 2)
        if s.phase == 0:  # above the start point, then down to it
            tgt = np.array([start[0], start[1], max(start[2] + 0.08, tool[2])])
            self._next(s, np.linalg.norm(tool[:2] - tgt[:2]) < self.tol_m)
            return self._move(o, tgt), yaw, 1.0, False
        if s.phase == 1:
            self._next(s, np.linalg.norm(tool - start) < self.tol_m or s.steps > 40)
            return self._move(o, start, 0.1), yaw, 1.0, False
        if s.phase == 2:  # push through to the closed point (and a little past it)
            over = end + 0.02 * (end - start) / max(float(np.linalg.norm(end - start)), 1e-6)
            closed = world.holds(self.skills[s.skill].pred)
            self._next(s, closed or s.steps > 80)
            return self._move(o, over, self.ee_speed_mps), yaw, 1.0, False
        back = tool - 0.1 * (end - start) / max(float(np.linalg.norm(end - start)), 1e-6)
        tgt = np.array([back[0], back[1], tool[2] + 0.08])
        return self._move(o, tgt, 0.1), yaw, 1.0, s.steps > 20


def subtree_box(m: mujoco.MjModel, d: mujoco.MjData, body: int) -> tuple[np.ndarray, np.ndarray]:
    """(center [3], half extents [3]) of the collision geoms of `body`'s subtree, in `body`'s
    frame (a box over each geom's own bounding box)."""
    inside = np.zeros(m.nbody, dtype=bool)
    for b in range(m.nbody):
        inside[b] = b == body or (b > 0 and inside[m.body_parentid[b]])
    colliding = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
    geoms = np.flatnonzero(inside[m.geom_bodyid] & colliding)
    if geoms.size == 0:
        raise ValueError(f"body {m.body(body).name!r} has no collision geoms")
    rot_b, pos_b = d.xmat[body].reshape(3, 3), d.xpos[body]
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for gid in geoms:
        rot = d.geom_xmat[gid].reshape(3, 3)
        c_w = d.geom_xpos[gid] + rot @ m.geom_aabb[gid, :3]
        rel = rot_b.T @ rot  # geom frame -> body frame
        c = rot_b.T @ (c_w - pos_b)
        h = np.abs(rel) @ m.geom_aabb[gid, 3:]
        lo, hi = np.minimum(lo, c - h), np.maximum(hi, c + h)
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


def top_knob(m: mujoco.MjModel, d: mujoco.MjData, body: int, center: np.ndarray,
             max_half_m: float = 0.015, max_off_m: float = 0.03) -> np.ndarray | None:
    """The centre (in `body`'s frame) of the highest collision geom of its subtree when that
    geom is a small knob (horizontal half extents <= max_half_m) over the box's centre."""
    rot_b, pos_b = d.xmat[body].reshape(3, 3), d.xpos[body]
    best, best_top = None, -np.inf
    for gid in range(m.ngeom):
        b = int(m.geom_bodyid[gid])
        while b != 0 and b != body:
            b = int(m.body_parentid[b])
        if b != body or (m.geom_contype[gid] == 0 and m.geom_conaffinity[gid] == 0):
            continue
        rot = d.geom_xmat[gid].reshape(3, 3)
        c = rot_b.T @ (d.geom_xpos[gid] + rot @ m.geom_aabb[gid, :3] - pos_b)
        h = np.abs(rot_b.T @ rot) @ m.geom_aabb[gid, 3:]
        if c[2] + h[2] > best_top:
            best, best_top = (c, h), c[2] + h[2]
    if best is None:
        return None
    c, h = best
    small = bool(np.all(h[:2] <= max_half_m))
    central = float(np.linalg.norm(c[:2] - center[:2])) <= max_off_m
    return c.copy() if small and central else None
