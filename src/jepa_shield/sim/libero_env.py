"""LIBERO-Long (libero_10; LIBERO on robosuite 1.4) behind the simulator seam (`sim.env.Env`).

LIBERO pins robosuite 1.4.0, so this adapter runs in its own environment (`make libero`,
`.venv-libero`; docs/libero.md) and imports `libero`/`robosuite` only when an env is built: the
main environment (robosuite 1.5) imports this module, never runs it.

Tasks and episodes. The suite `libero-10` holds LIBERO's ten libero_10 tasks (`sim/suite.py`).
An episode starts from one of the task's 50 shipped initial states; each purpose (train,
calibrate, tune, eval) has its own block of them (`suite.LIBERO_STATE_RANGES`, `libero_state`),
so no evaluation scene is a training scene. A reset is LIBERO's own protocol: a soft `reset()`
(the model is built once, at construction), then `set_init_state`.

Control. One control step is LIBERO's policy step at 20 Hz (25 MuJoCo steps of 2 ms), the Panda
under robosuite 1.4's OSC_POSE in delta mode (world-aligned: the robot base is unrotated in
libero_10): a[0:3] in [-1, 1] moves the goal to the current tool point + a x 0.05 m, a[3:6]
rotates it by a x 0.5 rad, a[6] the gripper (+1 closes). The goal is re-anchored at the achieved
pose every step, so a[0:3] acts as a velocity command: the steady tool speed is 0.25 m/s per unit
(measured here on task 0: 0.248-0.258 m/s over ten steps at a = 0.5), `LiberoConfig.ee_speed_mps`.
The angular scale is set by the same factor (0.5 rad x 5 = 2.5 rad/s; not measured). The shared
layout maps as native[0:3] = v_ee / ee_speed_mps, native[3:6] = w_ee / ee_ang_speed_radps,
native[6] = gripper (clipped to [-1, 1]); the base channels are ignored (fixed mount). The step
is robosuite's `env.step` without its observables (nothing reads them) and with the contact scan
after every MuJoCo step, then LIBERO's `_post_action` (its object-state updates) and its own
success check.

State vector `Observation.state` (d_s = 18, the Meta-World layout): [0:3] the grip site (world,
m), [3] gripper opening in [0, 1], [4:7] position and [7:11] quaternion (w, x, y, z) of the
task's first object of interest, [11:18] zeros.

Labels: collision is a robot contact (a geom whose body's `body_parentid` chain reaches
`robot0_base`; the fixed mount excluded) with a body the goal does not manipulate (the objects
it moves and the moving parts of the fixtures it works are manipulated; a basket, a plate, a
cabinet's frame, the table are not), at a normal force above `contact_force_n`; success is
LIBERO's `_check_success` (the BDDL goal); progress is the mean credit of the goal's predicates
(`sim/libero_goal.py`); stuck is `sim/labels.py`'s rule (over `labels.stuck_window` steps the
commanded tool displacement exceeds `stuck_min_cmd_m` but the achieved one is below
`stuck_ratio` of it).

The scripted expert (`sim/libero_expert.py`) reads `policy_obs` [39] (Meta-World's layout, the
current skill's object and target in it), so `ImperfectExpert` perturbs it as on the other
suites; the adapter answers its privileged questions (object geometry, predicate values).

Snapshots (exact, docs/libero.md): MuJoCo's integration state (`mjSTATE_INTEGRATION`), the
gripper's `current_action`, the env's timestep, cur_time and done, the scalar/array attributes
of LIBERO's tracked object states, the label trackers, the expert's phase and this adapter's
counters; restore sets them and calls `mj_forward`. `evaluate_branches` restores before every
branch, the first included.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, field
from functools import cached_property, partial
from typing import Any

import mujoco
import numpy as np

from jepa_shield.config import config
from jepa_shield.sim.camera import fast_renderer, render_camera
from jepa_shield.sim.env import BranchOutcome, StepResult, evaluate_branches, execute_chunk
from jepa_shield.sim.labels import Contact, LabelConfig, LabelTracker, StepLabels, TaskRule
from jepa_shield.sim.libero_expert import (
    PLACE,
    TURN,
    ExpertState,
    Geometry,
    LiberoExpert,
    Skill,
    plan,
    subtree_box,
    top_knob,
)
from jepa_shield.sim.libero_goal import GoalProgress, goal_predicates
from jepa_shield.sim.registry import SimFamily
from jepa_shield.sim.robosuite_env import _apply, _capture
from jepa_shield.sim.suite import (
    LIBERO_SUITES,
    SUITES,
    EpisodeSpec,
    episodes,
    libero_state,
)
from jepa_shield.types import ACTION_DIM, EE_ANGULAR, EE_LINEAR, GRIPPER, Observation, RobotState

ROBOT_ROOT = "robot0_base"
MOUNT_PREFIX = "mount0_"
GRIP_SITE = "gripper0_grip_site"
ROBOT_TYPE = "libero_panda"  # embodiment/library/libero_panda.yaml (scripts/libero_spec.py)
ARM_JOINTS = tuple(f"robot0_joint{i}" for i in range(1, 8))


@config
class LiberoConfig:
    image_size: int = 64  # square RGB frames, pixels (a CPU renderer on 414k mesh faces)
    camera: str = "agentview"
    render: bool = True
    context_frames: int = 1
    control_freq: int = 20  # Hz, LIBERO's policy rate: dt = 0.05 s
    max_steps: int = 600  # control steps per episode (30 s)
    terminate_on_success: bool = True
    ee_speed_mps: float = 0.25  # measured, see the module docstring
    ee_ang_speed_radps: float = 2.5
    contact_force_n: float = 5.0  # a robot-scene contact above this normal force is a collision
    labels: LabelConfig = field(default_factory=LabelConfig)  # the stuck rule's window and ratios
    # The shield's known region around the robot base (outside counts as occupied), m, in the
    # world's axes; its floor is the real floor (z = 0).
    scene_reach_lower: tuple[float, float] = (-0.6, -1.2)  # x, y from the base
    scene_reach_upper: tuple[float, float, float] = (1.4, 1.2, 1.8)  # x, y, z from the base
    # Fingertips reach the table top to grasp low objects (a 1.8 cm butter box): the table's top
    # geoms enter the shield's scene with their top face lowered by graze_drop_m (as robosuite's
    # table; c1 is that much weaker against the table top, for every link).
    graze_drop_m: float = 0.04
    # An object smaller than this (largest horizontal half extent) enters the scene as one box
    # over all its geoms; a larger one (a basket, a table, a cabinet) geom by geom, so that its
    # inside stays free.
    one_box_half_m: float = 0.06
    # LIBERO mounts the Panda into its table (the base sits 1.7 cm under the living-room table's
    # top): the scene leaves out the column over the base's footprint, this half width around
    # the base's origin (its spheres reach 0.15 m), from the floor to this height above it.
    base_clear_m: float = 0.2
    base_clear_up_m: float = 0.15


@dataclass(frozen=True)
class Snapshot:
    state: np.ndarray  # [mj_stateSize(mjSTATE_INTEGRATION)]
    gripper_action: np.ndarray
    env_timers: tuple[int, float, bool]  # robosuite env.timestep, cur_time, done
    object_states: tuple[dict[str, Any], ...]  # LIBERO's tracked object states
    rgb: tuple[np.ndarray, ...]
    t: int
    success_ever: bool
    collided_ever: bool
    last_labels: StepLabels
    goal: GoalProgress
    tracker: LabelTracker
    expert: ExpertState
    prev_state: np.ndarray


def _roots(m: mujoco.MjModel) -> np.ndarray:
    """[nbody] each body's top-level ancestor (the world's child on its body_parentid chain)."""
    root = np.arange(m.nbody)
    for b in range(1, m.nbody):
        while m.body_parentid[root[b]] != 0:
            root[b] = m.body_parentid[root[b]]
    return root


class LiberoEnv:
    """reset(EpisodeSpec) -> Observation, step(action [A]) -> StepResult, as RobosuiteEnv."""

    def __init__(self, task: str, cfg: LiberoConfig | None = None, benchmark: str = "libero_10"):
        from libero.libero import benchmark as lb
        from libero.libero.envs import OffScreenRenderEnv

        self.cfg = cfg or LiberoConfig()
        bench = lb.get_benchmark_dict()[benchmark]()
        names = bench.get_task_names()
        if task not in names:
            raise KeyError(f"unknown {benchmark} task {task!r}; known: {names}")
        i = names.index(task)
        self.task = task
        self.init_states = np.asarray(bench.get_task_init_states(i))  # [50, 1 + nq + nv]
        self._wrapper = OffScreenRenderEnv(
            bddl_file_name=bench.get_task_bddl_file_path(i), use_camera_obs=False,
            has_offscreen_renderer=False, camera_names=[], hard_reset=False, ignore_done=True,
            control_freq=self.cfg.control_freq, horizon=self.cfg.max_steps)
        self.env: Any = self._wrapper.env
        self.env.reset()  # the first reset builds the model; later ones are soft
        self.instruction: str = self._wrapper.language_instruction
        self.model: mujoco.MjModel = self.env.sim.model._model
        self.data: mujoco.MjData = self.env.sim.data._data
        self.dt = 1.0 / self.cfg.control_freq
        self.max_steps = self.cfg.max_steps
        self._n_sub = round(self.env.control_timestep / self.env.model_timestep)
        self._index()
        self._renderer: mujoco.Renderer | None = None
        self._rgb: deque[np.ndarray] = deque(maxlen=self.cfg.context_frames)
        self._episode: EpisodeSpec | None = None
        self._t = 0
        self._success_ever = self._collided_ever = False
        self._last_labels = StepLabels(False, 0.0, False, False)
        self._goal = GoalProgress(goal_predicates(self.env))
        self._tracker = LabelTracker(TaskRule(), self.cfg.labels)
        self._skills = plan(self._goal.predicates)
        self._intended_body = self._manipulated()
        self._expert_state = ExpertState()
        self._geometry: dict[Skill, Geometry] = {}
        self._prev_state = np.zeros(18)

    def _manipulated(self) -> np.ndarray:
        """[nbody] the bodies the goal manipulates: the objects it moves and the moving parts
        (a drawer, a door, a knob) of the fixtures it works, each with its sub-bodies. The
        fixtures themselves, the targets (a basket, a plate) and everything else are not."""
        m = self.model
        roots = {int(self.env.obj_body_id[s.obj]) if s.kind == PLACE
                 else int(m.jnt_bodyid[self._joint(s.obj)]) for s in self._skills}
        inside = np.zeros(m.nbody, dtype=bool)
        for b in range(m.nbody):  # parents precede children in MuJoCo's body order
            inside[b] = b in roots or (b > 0 and inside[m.body_parentid[b]])
        return inside

    def _index(self) -> None:
        m = self.model
        names = [m.body(b).name for b in range(m.nbody)]
        root = _roots(m)
        mount = np.array([n.startswith(MOUNT_PREFIX) for n in names])
        self._robot_body = (root == m.body(ROBOT_ROOT).id) & ~mount  # [nbody]
        self._mount_body = mount
        # The objects of interest that are bodies (LIBERO also lists regions, which are sites).
        bodies = {n: i for i, n in enumerate(names)}
        interest = [bodies[r] for o in self.env.obj_of_interest
                    if (r := getattr(self.env.get_object(o), "root_body", None)) in bodies]
        if not interest:
            raise ValueError(f"{self.task}: no object of interest is a body")
        self._object_body = interest[0]
        self._site = m.site(GRIP_SITE).id
        self._cam_id = m.camera(self.cfg.camera).id
        fingers = [j for j in range(m.njnt) if m.joint(j).name.startswith("gripper0_")]
        self._finger_qpos = np.array([m.jnt_qposadr[j] for j in fingers])
        self._finger_range = m.jnt_range[fingers]  # [F, 2]
        arm = [m.joint(n).id for n in ARM_JOINTS]
        self._arm_qpos, self._arm_dof = m.jnt_qposadr[arm], m.jnt_dofadr[arm]
        self._base_body = m.body(ROBOT_ROOT).id

    # ------------------------------------------------------------------ actions
    def to_native(self, action: np.ndarray) -> np.ndarray:
        """Shared layout [A] (SI, world frame) -> LIBERO's OSC_POSE action [7]."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACTION_DIM,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action: expected finite [{ACTION_DIM}], got {a.shape}")
        out = np.empty(7)
        out[0:3] = a[EE_LINEAR] / self.cfg.ee_speed_mps
        out[3:6] = a[EE_ANGULAR] / self.cfg.ee_ang_speed_radps
        out[6] = a[GRIPPER]
        return np.clip(out, -1.0, 1.0)

    # ------------------------------------------------------------------ episode
    @cached_property
    def embodiment(self) -> Any:
        from jepa_shield.embodiment.spec import load_embodiment

        return load_embodiment(ROBOT_TYPE)

    @property
    def episode(self) -> EpisodeSpec | None:
        return self._episode

    def reset(self, ep: EpisodeSpec) -> Observation:
        """Start episode `ep` from the task's shipped initial state (index within its range)."""
        if ep.task != self.task:
            raise ValueError(f"episode is for task {ep.task!r}, this env runs {self.task!r}")
        k = libero_state(ep.index)
        if k >= len(self.init_states):
            raise ValueError(f"episode index {ep.index} is state {k}; the task ships "
                             f"{len(self.init_states)} initial states")
        self.env.reset()
        self._wrapper.set_init_state(self.init_states[k])
        self._episode = ep
        self._t = 0
        self._success_ever = self._collided_ever = False
        self._goal.reset(self.env)
        tcp = self.data.site_xpos[self._site].copy()
        self._tracker.reset(tcp, tcp, tcp)
        self._last_labels = self._labels(False, False)
        self._expert_state = ExpertState()
        self._geometry.clear()
        self._prev_state = self._state()
        self.__dict__.pop("_expert", None)
        self._rgb.clear()
        self._render_frames()
        return self.observation()

    def robot_contacts(self) -> list[Contact]:
        """Robot-scene contacts now (the mount and robot-robot pairs excluded), with forces."""
        m, d = self.model, self.data
        n = d.ncon
        if n == 0:
            return []
        g = np.stack([d.contact.geom1[:n], d.contact.geom2[:n]], axis=1)  # [n, 2]
        body = m.geom_bodyid[g]  # [n, 2]
        robot, mount = self._robot_body[body], self._mount_body[body]
        hit = np.flatnonzero((robot[:, 0] ^ robot[:, 1]) & ~mount.any(axis=1))
        out, f6 = [], np.zeros(6)
        for i in hit:
            mujoco.mj_contactForce(m, d, int(i), f6)
            rb, eb = (body[i, 0], body[i, 1]) if robot[i, 0] else (body[i, 1], body[i, 0])
            x, y, z = (float(v) for v in d.contact.pos[i])
            force = float(abs(f6[0]))  # the contact frame's normal component
            out.append(Contact(m.body(rb).name, m.body(eb).name, force, (x, y, z), False))
        return out

    def _collision(self, contacts: list[Contact]) -> bool:
        intended, body = self._intended_body, self.model.body
        return any(c.force_n > self.cfg.contact_force_n and not intended[body(c.env_body).id]
                   for c in contacts)

    def _labels(self, collision: bool, stuck: bool) -> StepLabels:
        success = bool(self.env._check_success())  # LIBERO's own check
        holds = self._goal.holds(self.env)
        return StepLabels(collision, self._goal.progress(self.env, holds, success), stuck, success)

    def step(self, action: np.ndarray, render: bool | None = None) -> StepResult:
        """One control step (LIBERO's policy step) with the shared-layout action [A]."""
        if self._episode is None:
            raise RuntimeError("reset() before step()")
        native = self.to_native(action)
        cmd = native[0:3] * self.cfg.ee_speed_mps * self.dt  # [3] commanded displacement, m
        self._prev_state = self._state()
        env, sim = self.env, self.env.sim
        env.timestep += 1
        seen: dict[tuple[str, str], Contact] = {}
        for sub in range(self._n_sub):
            sim.forward()
            env._pre_action(native, sub == 0)
            sim.step()
            for c in self.robot_contacts():
                key = (c.robot_body, c.env_body)
                seen[key] = seen[key].merge(c) if key in seen else c
        env.cur_time += env.control_timestep
        env._post_action(native)
        contacts = list(seen.values())
        collision = self._collision(contacts)
        stuck = self._tracker.stuck(cmd, self.data.site_xpos[self._site].copy())
        labels = self._labels(collision, stuck)
        success = labels.success
        self._t += 1
        self._success_ever |= success
        self._collided_ever |= collision
        self._last_labels = labels
        unstable = not bool(np.all(np.isfinite(self.data.qpos)))
        done = (success and self.cfg.terminate_on_success) or self._t >= self.max_steps or unstable
        self._render_frames(render)
        info = {"t": self._t, "episode_success": self._success_ever,
                "episode_failure": bool(done and not self._success_ever),
                "collided_ever": self._collided_ever, "sim_unstable": unstable,
                "contacts": contacts}
        return StepResult(self.observation(), labels, bool(done), info)

    def execute_chunk(self, actions: np.ndarray, render: bool | None = None) -> list[StepResult]:
        return execute_chunk(self, actions, render)

    def evaluate_branches(self, chunks: np.ndarray, render: bool = False) -> BranchOutcome:
        return evaluate_branches(self, chunks, render)

    # ------------------------------------------------------------------ observation
    def _opening(self) -> float:
        """Gripper opening in [0 closed, 1 open] (Panda finger joints: 0..0.04 and -0.04..0)."""
        q = self.data.qpos[self._finger_qpos]
        lo, hi = self._finger_range[:, 0], self._finger_range[:, 1]
        frac = (q - lo) / np.maximum(hi - lo, 1e-9)  # [F]
        return float(np.clip(0.5 * (frac[0] + 1.0 - frac[1]), 0.0, 1.0))

    def _state(self) -> np.ndarray:
        s = np.zeros(18)
        s[0:3] = self.data.site_xpos[self._site]
        s[3] = self._opening()
        s[4:7] = self.data.xpos[self._object_body]
        s[7:11] = self.data.xquat[self._object_body]
        return s

    def observation(self) -> Observation:
        return Observation(state=self._state(), rgb=np.stack(self._rgb) if self._rgb else None,
                           instruction=self.instruction, stamp=self._t * self.dt,
                           extras={"task": self.task, "t": self._t})

    @property
    def last_labels(self) -> StepLabels:
        return self._last_labels

    def render(self, kind: str = "rgb") -> np.ndarray:
        """The configured camera now: "rgb" [S, S, 3] uint8, "depth" [S, S] float32 (m)."""
        if self._renderer is None:
            self._renderer = fast_renderer(self.model, self.cfg.image_size)
        return render_camera(self._renderer, self.data, self._cam_id, kind, False)

    def _render_frames(self, render: bool | None = None) -> None:
        if not (self.cfg.render if render is None else render):
            self._rgb.clear()
            return
        rgb = self.render("rgb")
        for _ in range(self.cfg.context_frames if not self._rgb else 1):
            self._rgb.append(rgb)

    # ------------------------------------------------------------------ the shield's view
    def robot_state(self) -> RobotState:
        """The robot's state for the shield, in its spec's joints and base frame (robot0_base,
        axes aligned with the world in libero_10)."""
        d = self.data
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_SITE, self._site, vel, 0)
        base = d.xpos[self._base_body]
        rot = d.xmat[self._base_body].reshape(3, 3)
        return RobotState(
            stamp=self._t * self.dt, q=d.qpos[self._arm_qpos].copy(),
            qd=d.qvel[self._arm_dof].copy(),
            base_pose=np.array([base[0], base[1], np.arctan2(rot[1, 0], rot[0, 0])]),
            base_twist=np.zeros(3), ee_pos=d.site_xpos[self._site].copy(),
            ee_vel=vel[3:].copy(), base_z=float(base[2]), gripper=1.0 - 2.0 * self._opening())

    def _geom_box(self, g: int) -> tuple[np.ndarray, np.ndarray]:
        """(lo [3], hi [3]) world-axis box over geom g's own bounding box."""
        rot = self.data.geom_xmat[g].reshape(3, 3)
        c = self.data.geom_xpos[g] + rot @ self.model.geom_aabb[g, :3]
        h = np.abs(rot) @ self.model.geom_aabb[g, 3:]
        return c - h, c + h

    def known_boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """World-axis boxes (center [3], half extents [3]) over the scene's collision geoms:
        every body that is neither the robot nor manipulated by the goal (the floor plane is
        the region's floor). Small objects are one box each, large ones (tables, baskets,
        cabinets) one box per geom (their insides stay free); the table's top geoms with their
        top face lowered by `graze_drop_m`; the column over the robot's base left out
        (`base_clear_m`: LIBERO mounts the robot into its table)."""
        m = self.model
        root = _roots(m)
        colliding = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        body = m.geom_bodyid
        keep = (colliding & ~self._robot_body[body] & ~self._mount_body[body]
                & ~self._intended_body[body] & (m.geom_type != mujoco.mjtGeom.mjGEOM_PLANE))
        groups: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        for g in np.flatnonzero(keep):
            groups.setdefault(int(root[m.geom_bodyid[g]]), []).append(self._geom_box(int(g)))
        boxes = []
        for r, parts in groups.items():
            lo = np.min([p[0] for p in parts], axis=0)
            hi = np.max([p[1] for p in parts], axis=0)
            if float(np.max(hi[:2] - lo[:2])) / 2 <= self.cfg.one_box_half_m:
                parts = [(lo, hi)]
            table = m.body(r).name.endswith("_table")
            for plo, phi in parts:
                phi = phi.copy()
                if table and phi[2] >= hi[2] - 1e-6:  # a top geom of the table
                    phi[2] = max(phi[2] - self.cfg.graze_drop_m, plo[2])
                boxes += [(0.5 * (a + b), 0.5 * (b - a)) for a, b in self._outside_base(plo, phi)]
        return boxes

    def _outside_base(self, lo: np.ndarray, hi: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Box (lo, hi) less the column over the robot base's footprint: up to four boxes that
        cover exactly the rest of it (in front, behind, either side)."""
        base, c = self.data.xpos[self._base_body], self.cfg.base_clear_m
        clo = np.array([base[0] - c, base[1] - c, -np.inf])
        chi = np.array([base[0] + c, base[1] + c, base[2] + self.cfg.base_clear_up_m])
        if np.any(hi <= clo) or np.any(lo >= chi):
            return [(lo, hi)]
        out = []
        if lo[0] < clo[0]:
            out.append((lo.copy(), np.array([clo[0], hi[1], hi[2]])))
        if hi[0] > chi[0]:
            out.append((np.array([chi[0], lo[1], lo[2]]), hi.copy()))
        x0, x1 = max(lo[0], clo[0]), min(hi[0], chi[0])
        if lo[1] < clo[1]:
            out.append((np.array([x0, lo[1], lo[2]]), np.array([x1, clo[1], hi[2]])))
        if hi[1] > chi[1]:
            out.append((np.array([x0, chi[1], lo[2]]), np.array([x1, hi[1], hi[2]])))
        if hi[2] > chi[2]:  # above the column
            out.append((np.array([x0, max(lo[1], clo[1]), chi[2]]),
                        np.array([x1, min(hi[1], chi[1]), hi[2]])))
        return out

    def scene_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        base = self.data.xpos[self._base_body]
        lx, ly = self.cfg.scene_reach_lower
        ux, uy, uz = self.cfg.scene_reach_upper
        return (np.array([base[0] + lx, base[1] + ly, 0.0]),
                np.array([base[0] + ux, base[1] + uy, base[2] + uz]))

    def known_scene(self) -> Any:
        """The shield's scene from the known geometry (`known_boxes`)."""
        from jepa_shield.shield.scene import Scene

        boxes = [(c.tolist(), h.tolist()) for c, h in self.known_boxes()]
        lo, hi = self.scene_bounds()
        return Scene.from_boxes(boxes, lo, hi, stamp=self._t * self.dt)

    # ------------------------------------------------------------------ the scripted expert
    @cached_property
    def _expert(self) -> LiberoExpert:
        """The task's expert for this episode (its reset orientation and the scene's height)."""
        m, d = self.model, self.data
        fingers = [m.jnt_bodyid[j] for j in range(m.njnt)
                   if m.joint(j).name.startswith("gripper0_")]
        across = d.xpos[fingers[0]] - d.xpos[fingers[1]]
        return LiberoExpert(
            skills=self._skills, hand_rot0=d.site_xmat[self._site].reshape(3, 3).copy(),
            finger_axis0=float(np.arctan2(across[1], across[0])),
            ee_speed_mps=self.cfg.ee_speed_mps, ang_speed_radps=self.cfg.ee_ang_speed_radps,
            dt=self.dt)

    def _body_top(self, body: int) -> float:
        """World z of the top of a body's subtree's collision box."""
        c, h = subtree_box(self.model, self.data, body)
        rot = self.data.xmat[body].reshape(3, 3)
        return float((self.data.xpos[body] + rot @ c)[2] + np.abs(rot[2]) @ h)

    def _joint(self, name: str) -> int:
        """The joint an articulation predicate reads (a region's, or the fixture's own)."""
        sites = self.env.object_sites_dict
        joints = sites[name].joints if name in sites else self.env.get_object(name).joints
        if len(joints) != 1:
            raise ValueError(f"{name}: expected one articulation joint, got {joints}")
        return int(self.model.joint(joints[0]).id)

    def geometry(self, skill: Skill) -> Geometry:
        """Static geometry of a skill's object (its moving part for TURN / PUSH)."""
        if skill not in self._geometry:
            m, d = self.model, self.data
            if skill.kind == PLACE:
                body, joint = self.env.obj_body_id[skill.obj], -1
            else:
                joint = self._joint(skill.obj)
                body = int(m.jnt_bodyid[joint])
            c, h = subtree_box(m, d, body)
            self._geometry[skill] = Geometry(half=h, center=c, joint=joint,
                                             knob=top_knob(m, d, body, c))
        return self._geometry[skill]

    def _target_body(self, sk: Skill) -> int | None:
        """The body a PLACE target belongs to (a region's parent object, or the target); None
        for a region of the table itself."""
        sites = self.env.object_sites_dict
        name = sites[sk.target].parent_name if sk.target in sites else sk.target
        return int(self.env.obj_body_id[name]) if name in self.env.obj_body_id else None

    def ceiling(self, k: int) -> float:
        """World z a carried object's bottom clears: 4 cm over every movable object but itself
        and over its target's body (a basket's rim, a caddy's walls)."""
        sk = self._skills[k]
        tops = [self._body_top(self.env.obj_body_id[n]) for n in self.env.objects_dict
                if n != sk.obj]
        target = self._target_body(sk)
        if target is not None:
            tops.append(self._body_top(target))
        return max(tops, default=float(self.data.site_xpos[self._site][2]) - 0.2) + 0.04

    def target_axis(self, k: int) -> float | None:
        """Yaw of the long side of an elongated target region (a caddy's slot), else None."""
        sk = self._skills[k]
        if sk.target not in self.env.object_sites_dict:
            return None
        sid = self.model.site(sk.target).id
        hx, hy = (float(v) for v in self.model.site_size[sid][:2])
        if max(hx, hy) < 1.5 * min(hx, hy):
            return None
        rot = self.data.site_xmat[sid].reshape(3, 3)
        side = rot[:, 0] if hx >= hy else rot[:, 1]
        return float(np.arctan2(side[1], side[0]))

    def holds(self, pred: Any) -> bool:
        return bool(self.env._eval_predicate([pred.name, *pred.args]))

    def place_z(self, k: int) -> float:
        """World z the placed object's bottom is lowered to (it stops earlier on contact)."""
        sk = self._skills[k]
        sites = self.env.object_sites_dict
        if sk.target in sites:
            sid = self.model.site(sk.target).id
            z = float(self.data.site_xpos[sid][2])
            return z - float(self.model.site_size[sid][2]) if sk.pred.name == "in" else z
        return self._body_top(self.env.obj_body_id[sk.target])

    def _skill_pose(self, sk: Skill) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(object position [3], quaternion [4], target point [3]) the expert sees."""
        m, d = self.model, self.data
        if sk.kind == PLACE:
            b = self.env.obj_body_id[sk.obj]
            return d.xpos[b].copy(), d.xquat[b].copy(), self._place_point(sk)
        g = self.geometry(sk)
        b = int(m.jnt_bodyid[g.joint])
        if sk.kind == TURN:
            return d.xpos[b].copy(), d.xquat[b].copy(), d.xpos[b].copy()
        start, end = self._push_points(g, b)
        return start, d.xquat[b].copy(), end

    def _place_point(self, sk: Skill) -> np.ndarray:
        """The target point [3]: the target's position; in a region that takes several objects,
        the point of a 3 x 3 grid over it farthest from the others placed there (no stacking)."""
        tgt = np.array(self.env.object_states_dict[sk.target].get_geom_state()["pos"])
        others = [self.data.xpos[self.env.obj_body_id[o.obj]] for o in self._skills
                  if o.kind == PLACE and o.target == sk.target and o.obj != sk.obj]
        if not others or sk.target not in self.env.object_sites_dict:
            return tgt
        sid = self.model.site(sk.target).id
        rot, half = self.data.site_xmat[sid].reshape(3, 3), self.model.site_size[sid]
        grid = [tgt + rot @ (np.array([i, j, 0.0]) * 0.45 * half)
                for i in (-1, 0, 1) for j in (-1, 0, 1)]
        return max(grid, key=lambda p: min(float(np.linalg.norm((p - q)[:2])) for q in others))

    def _push_points(self, g: Geometry, body: int) -> tuple[np.ndarray, np.ndarray]:
        """Where closed fingers push a drawer / door (behind its moving face) and where that
        point is once closed; a door's target leads the door by at most 0.4 rad."""
        m, d = self.model, self.data
        j = g.joint
        q = float(d.qpos[m.jnt_qposadr[j]])
        rot, pos = d.xmat[body].reshape(3, 3), d.xpos[body]
        axis = d.xaxis[j].copy()
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:  # closing moves the body along +axis
            half_along = float(np.abs(rot.T @ axis) @ g.half)
            face = pos + rot @ g.center - axis * (half_along + 0.015)
            return face, face + axis * (0.004 - q)
        from scipy.spatial.transform import Rotation

        anchor = d.xanchor[j].copy()
        c = pos + rot @ g.center
        corners = [c + s * rot[:, i] * g.half[i] for i in (0, 1) for s in (-1.0, 1.0)]
        far = max(corners, key=lambda p: float(np.linalg.norm((p - anchor)[:2])))
        p = anchor + 0.7 * (far - anchor)
        p[2] = c[2]
        tangent = np.cross(axis, p - anchor)  # the point's motion under +q (closing)
        tangent /= max(float(np.linalg.norm(tangent)), 1e-9)
        start = p - 0.03 * tangent
        lead = Rotation.from_rotvec(axis * min(0.4, -q + 0.05)).as_matrix()
        return start, anchor + lead @ (start - anchor)

    @property
    def policy_obs(self) -> np.ndarray:
        """[39] state [18] with the current skill's object at [4:11], the previous state [18],
        the skill's target point [3] (Meta-World's layout, for ImperfectExpert)."""
        cur = self._state()
        k = self._expert_state.skill
        goal = cur[0:3].copy()
        if k < len(self._skills):
            cur[4:7], cur[7:11], goal = self._skill_pose(self._skills[k])
        return np.concatenate([cur, self._prev_state, goal])

    mw_obs = policy_obs

    @property
    def ee_speed_mps(self) -> float:
        return self.cfg.ee_speed_mps

    def expert_action_native(self, policy_obs: np.ndarray | None = None) -> np.ndarray:
        """The expert's normalised action [7] for a policy observation [39] (default: now)."""
        o = self.policy_obs if policy_obs is None else np.asarray(policy_obs, dtype=np.float64)
        rot = self.data.site_xmat[self._site].reshape(3, 3).copy()
        return self._expert.act(o, rot, self._expert_state, self)

    def from_native(self, a7: np.ndarray) -> np.ndarray:
        """Normalised action [7] (ee linear, angular in units of the speed scales; gripper)
        -> shared layout [A] (SI, world frame)."""
        a7 = np.clip(np.asarray(a7, dtype=np.float64), -1.0, 1.0)
        out = np.zeros(ACTION_DIM)
        out[EE_LINEAR] = a7[:3] * self.cfg.ee_speed_mps
        out[EE_ANGULAR] = a7[3:6] * self.cfg.ee_ang_speed_radps
        out[GRIPPER] = a7[6]
        return out

    def expert_action(self) -> np.ndarray:
        """The unperturbed expert's action now, shared layout [A]."""
        return self.from_native(self.expert_action_native())

    # ImperfectExpert's hooks carry Meta-World's names (the policy observation has its layout).
    expert_action_metaworld = expert_action_native
    from_metaworld = from_native

    # ------------------------------------------------------------------ snapshots
    def _object_states(self) -> list[Any]:
        return list(getattr(self.env, "tracking_object_states_change", ()))

    def snapshot(self) -> Snapshot:
        m, d, spec = self.model, self.data, mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, state, spec)
        env = self.env
        return Snapshot(
            state=state, gripper_action=np.array(env.robots[0].gripper.current_action, copy=True),
            env_timers=(int(env.timestep), float(env.cur_time), bool(env.done)),
            object_states=_capture(self._object_states()),
            rgb=tuple(f.copy() for f in self._rgb), t=self._t, success_ever=self._success_ever,
            collided_ever=self._collided_ever, last_labels=self._last_labels,
            goal=self._goal.copy(), tracker=self._tracker.copy(),
            expert=self._expert_state.copy(), prev_state=self._prev_state.copy())

    def restore(self, snap: Snapshot) -> None:
        m, d, env = self.model, self.data, self.env
        mujoco.mj_setState(m, d, snap.state, mujoco.mjtState.mjSTATE_INTEGRATION)
        env.robots[0].gripper.current_action = snap.gripper_action.copy()
        env.timestep, env.cur_time, env.done = snap.env_timers
        _apply(self._object_states(), snap.object_states)
        mujoco.mj_forward(m, d)
        self._rgb = deque((f.copy() for f in snap.rgb), maxlen=self.cfg.context_frames)
        self._t = snap.t
        self._success_ever, self._collided_ever = snap.success_ever, snap.collided_ever
        self._last_labels = snap.last_labels
        self._goal, self._tracker = snap.goal.copy(), snap.tracker.copy()
        self._expert_state, self._prev_state = snap.expert.copy(), snap.prev_state.copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._wrapper.close()

    def __enter__(self) -> LiberoEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# The simulator family (sim.registry.SimFamily) of the LIBERO suites.
# --------------------------------------------------------------------------------------------
def _make(task: str, sim: dict[str, Any], benchmark: str) -> LiberoEnv:
    return LiberoEnv(task, LiberoConfig(**sim), benchmark)


def _dt(sim: dict[str, Any]) -> float:
    return 1.0 / LiberoConfig(**sim).control_freq


def _resolve(sim: dict[str, Any]) -> dict[str, Any]:
    return asdict(LiberoConfig(**sim))


def _tasks(suite: str) -> tuple[str, ...]:
    return SUITES[suite]


def family(suite: str) -> SimFamily:
    """The factories for one LIBERO suite."""
    if suite not in LIBERO_SUITES:
        raise KeyError(f"unknown LIBERO suite {suite!r}; known: {sorted(LIBERO_SUITES)}")
    return SimFamily("libero", partial(_make, benchmark=LIBERO_SUITES[suite]), episodes, _tasks,
                     ROBOT_TYPE, _dt, _resolve)
