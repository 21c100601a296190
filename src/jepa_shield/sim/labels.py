"""Per-step outcome labels computed from the simulator: collision, progress, stuck, success.

Collision rules (decided per task; the scripted experts' measured contacts show that naive
"any robot contact" rules label the scripted expert as colliding, which makes labels noise):

* Robot geometry is every geom of the Sawyer's body tree (root body `base`). Contacts are
  produced only by `right_hand`, the claws and the pads; the link meshes of `right_l3..l6`
  produce none, so they are checked by signed distance (`mj_geomDistance` < -tol) against the
  static scene at the end of each control step.
* A robot contact with the task's **intended** bodies (and their sub-bodies) is not a
  collision: the object to push or pick, the door with its handle, the drawer, the window
  sash, the button, the peg. Everything else that is not robot is a collision: table, edge
  walls (`RetainingWall`), the task wall, fixtures (door frame, drawer case, button box, peg
  box), non-target objects.
* **Grazing**: the fingertips (claws and pads) touching a "graze" surface with a normal force
  at most `graze_force_n` is not a collision. Graze surfaces are the table top in every task
  (low grasps and presses brush it: the button-press expert drags a claw on the table at
  60-85 N), the fixture holding an articulated part (door frame, drawer case, window frame,
  button box, peg box: the claws brush it while working the handle) and, in
  button-press-wall, the wall the expert's claws ride over. In reach-wall, push-wall and
  pick-place-wall the wall is the hazard and any touch of it counts. Harder contact, or any
  contact of the hand body or link meshes, is a collision.

Progress is the normalised fraction of the task's sub-goals done, each in [0, 1]:
`reach` (tool centre point to the object/handle/button, done within `reach_tol_m`), `grasp`
(both pads touch the object), `move` (object, or the hand for reach tasks, to the goal,
relative to its initial distance). Success forces progress to 1. Progress is not latched: an
object dropped or pushed away lowers it, which is what a failure-aware label should show.

Stuck: over the last `stuck_window` control steps the commanded net end-effector displacement
exceeds `stuck_min_cmd_m` but the achieved displacement is below `stuck_ratio` of it (blocked
by contact, or commanding past the workspace bounds where the mocap is clipped).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import mujoco
import numpy as np

from jepa_shield.config import config

FINGERTIP_BODIES = ("rightclaw", "leftclaw", "rightpad", "leftpad")
PAD_BODIES = ("rightpad", "leftpad")
# Link bodies whose meshes produce no contacts (contype 0, or right_l6's contype 4 that
# nothing in the scene accepts): checked by signed distance instead.
DISTANCE_CHECKED_BODIES = ("right_l3", "right_l4", "right_l5", "right_l6")
ROBOT_ROOT = "base"


@dataclass(frozen=True)
class StepLabels:
    """Labels of one control step (paper: y_coll, y_prog, y_stuck, success)."""

    collision: bool
    progress: float  # in [0, 1]
    stuck: bool
    success: bool


@dataclass(frozen=True)
class TaskRule:
    """What counts for one task: intended contacts, graze surfaces and sub-goals."""

    intended: tuple[str, ...] = ()  # body names (with their sub-bodies) the robot may touch
    graze: tuple[str, ...] = ("tablelink",)  # fingertips may brush these lightly
    stages: tuple[str, ...] = ("reach", "move")  # sub-goals, in order
    reach_tol_m: float = 0.05
    move_from_hand: bool = False  # reach tasks: the hand itself is what moves to the goal


TASK_RULES: dict[str, TaskRule] = {
    # Wall tasks: the wall is the hazard; any touch of it is a collision.
    "reach-wall": TaskRule(intended=(), stages=("move",), move_from_hand=True),
    "push-wall": TaskRule(intended=("obj",), stages=("reach", "move")),
    "pick-place-wall": TaskRule(intended=("obj",), stages=("reach", "grasp", "move")),
    # Except here, where the button sits behind the wall and the expert's claws ride over it.
    "button-press-wall": TaskRule(intended=("button",), graze=("tablelink", "wall", "box")),
    "reach": TaskRule(intended=(), stages=("move",), move_from_hand=True),
    "push": TaskRule(intended=("obj",), stages=("reach", "move")),
    "pick-place": TaskRule(intended=("obj",), stages=("reach", "grasp", "move")),
    # Articulated objects: the moving part is intended; fingertips may brush the fixture that
    # holds it (door frame, drawer case, window frame, button box) while working the handle.
    "button-press": TaskRule(intended=("button",), graze=("tablelink", "box")),
    "door-open": TaskRule(intended=("door_link",), graze=("tablelink", "door"), reach_tol_m=0.06),
    "drawer-open": TaskRule(intended=("drawer_link",), graze=("tablelink", "drawer"),
                            reach_tol_m=0.06),
    "window-open": TaskRule(intended=("windowb_a",), graze=("tablelink", "window"),
                            reach_tol_m=0.06),
    "peg-insert-side": TaskRule(intended=("peg",), graze=("tablelink", "box"),
                                stages=("reach", "grasp", "move")),
}


@config
class LabelConfig:
    graze_force_n: float = 150.0  # fingertip contact normal force still counted as brushing
    penetration_tol_m: float = 0.002  # signed distance below -tol is a link-mesh collision
    stuck_window: int = 10  # control steps (0.5 s at dt = 0.05 s)
    stuck_min_cmd_m: float = 0.04
    stuck_ratio: float = 0.25


def rule_for(task: str) -> TaskRule:
    if task not in TASK_RULES:
        raise KeyError(f"no label rule for task {task!r}; known: {sorted(TASK_RULES)}")
    return TASK_RULES[task]


def _subtree_bodies(m: mujoco.MjModel, names: tuple[str, ...]) -> np.ndarray:
    """[nbody] bool: the named bodies and all their descendants."""
    roots = {m.body(n).id for n in names if _has_body(m, n)}
    inside = np.zeros(m.nbody, dtype=bool)
    for b in range(m.nbody):  # parents precede children in MuJoCo's body order
        inside[b] = b in roots or (b > 0 and inside[m.body_parentid[b]])
    return inside


def _has_body(m: mujoco.MjModel, name: str) -> bool:
    return int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)) >= 0


@dataclass(frozen=True)
class CollisionIndex:
    """Geom classes of one task's model, built once per environment."""

    robot: np.ndarray  # [ngeom] bool
    fingertip: np.ndarray  # [ngeom] bool
    pad_left: np.ndarray  # [ngeom] bool
    pad_right: np.ndarray  # [ngeom] bool
    intended: np.ndarray  # [ngeom] bool (environment geoms the robot may touch)
    graze: np.ndarray  # [ngeom] bool
    link_geoms: np.ndarray  # [L] geoms checked by signed distance
    static_geoms: np.ndarray  # [S] environment geoms the links must not penetrate

    @staticmethod
    def build(m: mujoco.MjModel, rule: TaskRule) -> CollisionIndex:
        body = m.geom_bodyid
        robot = _subtree_bodies(m, (ROBOT_ROOT,))[body]
        colliding = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        plane = m.geom_type == mujoco.mjtGeom.mjGEOM_PLANE
        intended = _subtree_bodies(m, rule.intended)[body] & ~robot
        link = _subtree_bodies(m, DISTANCE_CHECKED_BODIES)[body] & ~_subtree_bodies(
            m, ("right_hand",)
        )[body]
        link_mesh = link & (m.geom_type == mujoco.mjtGeom.mjGEOM_MESH)
        static = ~robot & colliding & ~intended & ~plane
        return CollisionIndex(
            robot=robot,
            fingertip=_subtree_bodies(m, FINGERTIP_BODIES)[body],
            pad_left=_subtree_bodies(m, ("leftpad",))[body],
            pad_right=_subtree_bodies(m, ("rightpad",))[body],
            intended=intended,
            graze=_subtree_bodies(m, rule.graze)[body] & ~robot,
            link_geoms=np.flatnonzero(link_mesh),
            static_geoms=np.flatnonzero(static),
        )


def contact_collision(m: mujoco.MjModel, d: mujoco.MjData, idx: CollisionIndex,
                      graze_force_n: float) -> tuple[bool, bool]:
    """(collision, grasp) from the current contact list.

    collision: a robot-environment contact that is neither intended nor a light graze.
    grasp: both pads touch an intended body.
    """
    n = d.ncon
    if n == 0:
        return False, False
    g1 = d.contact.geom1[:n]
    g2 = d.contact.geom2[:n]
    r1, r2 = idx.robot[g1], idx.robot[g2]
    cross = r1 != r2  # [n] robot vs environment
    if not np.any(cross):
        return False, False
    rob = np.where(r1, g1, g2)[cross]
    env = np.where(r1, g2, g1)[cross]
    rows = np.flatnonzero(cross)
    hit_intended = idx.intended[env]
    grasp = bool(
        np.any(hit_intended & idx.pad_left[rob]) and np.any(hit_intended & idx.pad_right[rob])
    )
    candidate = ~hit_intended
    graze = candidate & idx.fingertip[rob] & idx.graze[env]
    if np.any(candidate & ~graze):
        return True, grasp
    f6 = np.zeros(6)
    for i in rows[graze]:
        mujoco.mj_contactForce(m, d, int(i), f6)
        if abs(f6[0]) > graze_force_n:
            return True, grasp
    return False, grasp


@dataclass(frozen=True)
class Contact:
    """One robot-environment contact the collision label counts (the simulator's truth)."""

    robot_body: str
    env_body: str
    force_n: float  # contact normal force; nan for a link-mesh penetration (no contact force)
    pos: tuple[float, float, float]  # world position, m
    graze_surface: bool  # the environment body is a graze surface of the task

    def merge(self, other: Contact) -> Contact:
        """The harder of two sightings of the same body pair."""
        return other if (other.force_n > self.force_n or np.isnan(self.force_n)) else self


def _body(m: mujoco.MjModel, geom: int) -> str:
    return str(m.body(int(m.geom_bodyid[geom])).name)


def collision_contacts(m: mujoco.MjModel, d: mujoco.MjData, idx: CollisionIndex,
                       graze_force_n: float) -> list[Contact]:
    """The contacts that make `contact_collision` true, with their bodies, forces and places."""
    out, f6 = [], np.zeros(6)
    for i in range(d.ncon):
        g1, g2 = int(d.contact.geom1[i]), int(d.contact.geom2[i])
        if idx.robot[g1] == idx.robot[g2]:
            continue
        rob, env = (g1, g2) if idx.robot[g1] else (g2, g1)
        if idx.intended[env]:
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        graze = bool(idx.graze[env])
        if graze and idx.fingertip[rob] and abs(f6[0]) <= graze_force_n:
            continue
        pos = tuple(float(x) for x in d.contact.pos[i])
        out.append(Contact(_body(m, rob), _body(m, env), abs(float(f6[0])), pos, graze))  # type: ignore[arg-type]
    return out


def penetration_contacts(m: mujoco.MjModel, d: mujoco.MjData, idx: CollisionIndex,
                         tol_m: float) -> list[Contact]:
    """The link-mesh penetrations behind `penetration_collision` (place: the deepest point's
    midpoint between the two surfaces)."""
    out = []
    fromto = np.zeros(6)
    for li, si in _near_pairs(m, d, idx):
        g, s = int(idx.link_geoms[li]), int(idx.static_geoms[si])
        if mujoco.mj_geomDistance(m, d, g, s, 0.05, fromto) < -tol_m:
            pos = tuple(float(x) for x in 0.5 * (fromto[:3] + fromto[3:]))
            out.append(Contact(_body(m, g), _body(m, s), float("nan"), pos, bool(idx.graze[s])))  # type: ignore[arg-type]
    return out


def _near_pairs(m: mujoco.MjModel, d: mujoco.MjData, idx: CollisionIndex) -> list[tuple[int, int]]:
    """(link, static) index pairs whose bounding spheres overlap."""
    if idx.link_geoms.size == 0 or idx.static_geoms.size == 0:
        return []
    lp = d.geom_xpos[idx.link_geoms]  # [L, 3]
    sp = d.geom_xpos[idx.static_geoms]  # [S, 3]
    reach = m.geom_rbound[idx.link_geoms][:, None] + m.geom_rbound[idx.static_geoms][None, :]
    near = np.linalg.norm(lp[:, None, :] - sp[None, :, :], axis=-1) < reach  # [L, S]
    return [(int(a), int(b)) for a, b in zip(*np.nonzero(near), strict=True)]


def penetration_collision(m: mujoco.MjModel, d: mujoco.MjData, idx: CollisionIndex,
                          tol_m: float) -> bool:
    """Link meshes that produce no contacts, against the static scene, by signed distance."""
    fromto = np.zeros(6)
    for li, si in _near_pairs(m, d, idx):
        dist = mujoco.mj_geomDistance(
            m, d, int(idx.link_geoms[li]), int(idx.static_geoms[si]), 0.05, fromto
        )
        if dist < -tol_m:
            return True
    return False


def merge_contacts(seen: dict[tuple[str, str], Contact], new: list[Contact]) -> None:
    """Keep the hardest sighting of every body pair over a control step's substeps."""
    for c in new:
        key = (c.robot_body, c.env_body)
        seen[key] = seen[key].merge(c) if key in seen else c


@dataclass
class LabelTracker:
    """The per-episode state behind progress and stuck (copied into snapshots)."""

    rule: TaskRule
    cfg: LabelConfig
    reach0_m: float = 1.0
    move0_m: float = 1.0
    cmd_hist: deque = field(default_factory=deque)  # [W] commanded displacement (3,), m
    pos_hist: deque = field(default_factory=deque)  # [W+1] tool centre point (3,), m

    def reset(self, tcp: np.ndarray, obj: np.ndarray, goal: np.ndarray) -> None:
        self.reach0_m = max(float(np.linalg.norm(tcp - obj)), 1e-3)
        start = tcp if self.rule.move_from_hand else obj
        self.move0_m = max(float(np.linalg.norm(start - goal)), 1e-3)
        self.cmd_hist = deque(maxlen=self.cfg.stuck_window)
        self.pos_hist = deque([tcp.copy()], maxlen=self.cfg.stuck_window + 1)

    def copy(self) -> LabelTracker:
        return LabelTracker(
            self.rule, self.cfg, self.reach0_m, self.move0_m,
            deque((c.copy() for c in self.cmd_hist), maxlen=self.cmd_hist.maxlen),
            deque((p.copy() for p in self.pos_hist), maxlen=self.pos_hist.maxlen),
        )  # fmt: skip

    def progress(self, tcp: np.ndarray, obj: np.ndarray, goal: np.ndarray, grasp: bool,
                 success: bool) -> float:
        if success:
            return 1.0
        moved = tcp if self.rule.move_from_hand else obj
        move = float(np.clip(1.0 - np.linalg.norm(moved - goal) / self.move0_m, 0.0, 1.0))
        d_reach = float(np.linalg.norm(tcp - obj))
        tol = self.rule.reach_tol_m
        reach = 1.0 if d_reach <= tol else float(
            np.clip((self.reach0_m - d_reach) / max(self.reach0_m - tol, 1e-3), 0.0, 1.0)
        )
        values = {"reach": reach, "grasp": float(grasp), "move": move}
        # Sub-goals are ordered: a later one under way implies the earlier ones were done.
        stage = [values[s] for s in self.rule.stages]
        for i in range(len(stage) - 2, -1, -1):
            if stage[i + 1] > 0.5:
                stage[i] = max(stage[i], 1.0)
        # Strictly below 1 without success, so that progress 1 means the task is done.
        return min(float(np.mean(stage)), 0.99)

    def stuck(self, cmd_disp_m: np.ndarray, tcp: np.ndarray) -> bool:
        self.cmd_hist.append(cmd_disp_m.copy())
        self.pos_hist.append(tcp.copy())
        if len(self.cmd_hist) < self.cfg.stuck_window:
            return False
        cmd = float(np.linalg.norm(np.sum(self.cmd_hist, axis=0)))
        got = float(np.linalg.norm(self.pos_hist[-1] - self.pos_hist[0]))
        return cmd > self.cfg.stuck_min_cmd_m and got < self.cfg.stuck_ratio * cmd
