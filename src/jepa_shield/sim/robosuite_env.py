"""robosuite 1.5 (MuJoCo; Panda, UR5e, PandaOmron) behind the project's Observation / action
protocol.

The adapter implements `sim.env.Env` like `MetaWorldEnv` (reset / step / execute_chunk /
evaluate_branches / snapshot / restore / observation / robot_state / known_scene / render), so
the collector, the controller loop and level 4 run on it unchanged.

Control. One control step is robosuite's policy step at `control_freq` 20 Hz (25 MuJoCo steps of
0.002 s), dt = 0.05 s, with robosuite's default controller: BASIC composite, OSC_POSE arm
("delta" input in the robot base frame: a[0:3] in [-1, 1] moves the OSC goal to the current tool
point + a[0:3] x 0.05 m, a[3:6] rotates it by a[3:6] x 0.5 rad), GRIP gripper (+1 closes). The
OSC goal is re-anchored at the achieved pose every step, so a[0:3] acts as a velocity command:
measured steady-state tool speed 0.25 m/s per unit a (tests/sim/test_robosuite_env.py), which
is `RobosuiteConfig.ee_speed_mps`; the angular scale `ee_ang_speed_radps` is set the same way
(the same 5 x the per-step delta: 0.5 rad x 5 = 2.5 rad/s). The shared layout maps as
a[0:3] = R_base^T v_ee / ee_speed_mps, a[3:6] = R_base^T w_ee / ee_ang_speed_radps (clipped to
[-1, 1]), gripper = gripper. PandaOmron (HYBRID_MOBILE_BASE) adds the torso (held: 0), the
base's normalised joint velocities (base_vx, base_vy in m/s over `base_speed_mps`, base_wz over
`base_ang_speed_radps`, robosuite's actuator ranges; each through the inverse of the simulated
joint's measured command -> twist map (`base_command`: friction creep and dead band), so the
simulated base tops out at 0.75 m/s and 1.33 rad/s) and the mode flag (-1: arm goals from the
achieved pose). With the base moving, the arm is commanded the ee velocity relative to the base.

State vector `Observation.state` (d_s = 18, the Meta-World layout so that one world model pools
both): [0:3] the grip site (tool centre point between the fingertips, world, m), [3] gripper
opening in [0, 1], [4:7] the cube's position, [7:11] its quaternion (w, x, y, z), [11:18] zeros.
`Observation.goal` (d_g = 3): the lift target, the cube's initial xy at `lift_target_m` above the
table top (robosuite's success: cube higher than table + 0.04 m).

The scripted expert (`sim/robosuite_expert.py`) reads a 39-d policy observation in Meta-World's
layout (current 18, previous 18, goal 3; `policy_obs`, alias `mw_obs`) so that `ImperfectExpert`
perturbs it exactly as it perturbs Meta-World's experts.

Tasks: `lift` (robosuite Lift) and `lift-obstacle` (Lift with a fixed wall between the tool's
start and the cube, moved per episode with the cube; `sim/robosuite_tasks.py`).

Rendering: RGB and depth of robosuite's `agentview` camera from a `mujoco.Renderer` the adapter
owns (`sim/camera.py`'s fast settings), not robosuite's camera observations. robosuite's visual
meshes are heavy for a CPU renderer: about 12 control steps/s with 64x64 RGB + depth against
40-100 without (2-core machine under load; scripts/robosuite_measure.py).

Known gap (PandaOmron): the spec's chain includes the torso slide, which the shield's IK may use,
while the adapter holds the torso (its action is 0): predicted torso motion is motion the arm's
joints must make instead.

Known gap (every robot): robosuite's OSC tracks a velocity command with a lag, so when the command
brakes, the tool runs past the commanded path: measured 0.5 / 1.5 / 1.7-2.0 cm at 0.1 / 0.2 /
0.25 m/s (certified braking profile or an abrupt zero, Panda and PandaOmron). The forward models
assume exact tracking and the specs' 1 cm sensor margin does not cover it; with the table's graze
allowance (`graze_drop_m`) the fingertips keep 3.4 mm to the real table top at the lowest tool
height c1 admits, so a fast stop near the table can press the fingers into it.

Snapshots: a full copy of MuJoCo's mjData plus every scalar/array attribute of robosuite's
controllers and grippers (OSC goal, gripper's current action, base goal velocity, torso goal),
the env's timers and this adapter's counters; restore is bit-identical (tested).
"""

from __future__ import annotations

import copy
import logging
from collections import deque
from dataclasses import asdict, dataclass, field
from functools import cached_property, partial
from typing import Any

import mujoco
import numpy as np

from jepa_shield.config import config
from jepa_shield.sim.camera import backproject, fast_renderer, pinhole_camera, render_camera
from jepa_shield.sim.env import BranchOutcome, StepResult, evaluate_branches, execute_chunk
from jepa_shield.sim.labels import (
    CollisionIndex,
    Contact,
    LabelConfig,
    LabelTracker,
    StepLabels,
    TaskRule,
    collision_contacts,
    contact_collision,
    merge_contacts,
)
from jepa_shield.sim.registry import SimFamily
from jepa_shield.sim.suite import ROBOSUITE_SUITE_ROBOT, SUITES, EpisodeSpec, episodes
from jepa_shield.types import (
    ACTION_DIM,
    BASE_TWIST,
    EE_ANGULAR,
    EE_LINEAR,
    GRIPPER,
    CameraModel,
    Observation,
    RobotState,
)

log = logging.getLogger(__name__)

ROBOTS: dict[str, str] = {  # robosuite robot -> embodiment spec
    "Panda": "robosuite_panda",
    "UR5e": "robosuite_ur5e",
    "PandaOmron": "robosuite_panda_omron",
}
_ARM_JOINTS = {
    "Panda": tuple(f"robot0_joint{i}" for i in range(1, 8)),
    "UR5e": tuple(
        f"robot0_{n}"
        for n in (
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
        )
    ),
}
_ARM_JOINTS["PandaOmron"] = ("mobilebase0_joint_torso_height", *_ARM_JOINTS["Panda"])
_BASE_JOINTS = ("mobilebase0_joint_mobile_forward", "mobilebase0_joint_mobile_side",
                "mobilebase0_joint_mobile_yaw")
GRIP_SITE = "gripper0_right_grip_site"
# Where each robot's spec base frame sits: (body, offset in that body's frame). The Omron's planar
# joints are anchored 0.21 m behind its base body's origin (omron_mobile_base.xml).
_BASE_FRAME = {
    "Panda": ("robot0_base", (0.0, 0.0, 0.0)),
    "UR5e": ("robot0_base", (0.0, 0.0, 0.0)),
    "PandaOmron": ("mobilebase0_base", (-0.21, 0.0, 0.0)),
}
LIFT_RULE = TaskRule(intended=("cube_main",), graze=("table",), stages=("reach", "grasp", "move"),
                     reach_tol_m=0.02)


@config
class RobosuiteConfig:
    robot: str = "Panda"  # a key of ROBOTS
    image_size: int = 64  # square RGB / depth images, pixels
    camera: str = "agentview"  # robosuite's view over the table from the front
    render: bool = True
    depth: bool = True
    context_frames: int = 2
    control_freq: int = 20  # Hz, robosuite's policy rate: dt = 0.05 s
    max_steps: int = 160  # control steps per episode (8 s)
    terminate_on_success: bool = True
    # Measured steady-state speeds per unit of robosuite's OSC input (see module docstring).
    ee_speed_mps: float = 0.25
    ee_ang_speed_radps: float = 2.5
    base_speed_mps: float = 1.0  # omron actuator_mobile_forward/side ctrlrange
    base_ang_speed_radps: float = 1.5  # omron actuator_mobile_yaw ctrlrange
    # The planar joints' frictionloss (250 N, 250 N m) against the velocity actuators (kv 1000,
    # 1500): the simulated base's steady twist is not its command. Measured steady-state maps
    # (held command, 8 steps, arm at reset; checked by test_omron_base_tracks_small_twists):
    # (achieved twist grid, actuator command grid), SI, per channel (vx, vy, wz); the adapter
    # commands the interpolated inverse, so the base moves at the twist the shield predicted.
    # The linear joints creep at ~2-4% of a command below their 0.25 m/s dead band and follow
    # it minus 0.25 m/s above; the yaw joint creeps at 48% below ~0.3 rad/s and follows it minus
    # 0.17 rad/s above (a dead band of 250 / 1500 rad/s alone turned small yaw commands into
    # twice the predicted turn).
    base_vx_map: tuple[tuple[float, ...], tuple[float, ...]] = (
        (0.0, 0.0051, 0.0315, 0.0512, 0.1006, 0.150, 0.75),
        (0.0, 0.25, 0.28, 0.30, 0.35, 0.40, 1.0))
    base_vy_map: tuple[tuple[float, ...], tuple[float, ...]] = (
        (0.0, 0.0093, 0.0304, 0.0502, 0.0996, 0.149, 0.75),
        (0.0, 0.25, 0.28, 0.30, 0.35, 0.40, 1.0))
    base_wz_map: tuple[tuple[float, ...], tuple[float, ...]] = (
        (0.0, 0.0048, 0.048, 0.0959, 0.1439, 0.1612, 0.181, 0.2307, 0.4296, 0.8271, 1.33),
        (0.0, 0.01, 0.10, 0.20, 0.30, 0.33, 0.35, 0.40, 0.60, 1.0, 1.5))
    lift_target_m: float = 0.10  # goal height of the cube above the table top
    labels: LabelConfig = field(default_factory=LabelConfig)
    # The shield's known region (outside counts as occupied), world, m. Its floor is below the
    # real one (z = 0): the mobile base stands on the floor and its sphere cover dips under it,
    # and no arm reaches it, so the floor is not an obstacle here.
    scene_bounds_lower: tuple[float, float, float] = (-1.5, -1.0, -0.5)
    scene_bounds_upper: tuple[float, float, float] = (1.0, 1.0, 2.0)
    # The fingers must reach the table top to grasp the 4 cm cube, and the spheres covering them
    # reach up to 4.4 cm below the tool point: the table top enters the shield's known scene with
    # its top face lowered by graze_drop_m (4 of its 5 cm) and its edges pulled in by
    # graze_shrink_m. c1 is that much weaker against the table for every link (as Meta-World's
    # graze surfaces; per-link obstacle sets would remove the weakness).
    graze_shrink_m: float = 0.03
    graze_drop_m: float = 0.04
    max_depth_m: float = 3.0
    seed: int = 0  # robosuite's own generator (cube size at model load)


PRESETS: dict[str, RobosuiteConfig] = {
    "default": RobosuiteConfig(),
    "fast": RobosuiteConfig(render=False, depth=False),
    "collect": RobosuiteConfig(context_frames=1),
}


def base_command(twist: np.ndarray, cfg: RobosuiteConfig) -> np.ndarray:
    """The Omron's actuator command [3] (SI) under which the simulated base settles at `twist`
    [3] (vx, vy m/s, wz rad/s; base frame): the measured steady-state maps inverted."""
    tw = np.asarray(twist, dtype=np.float64)
    maps = (cfg.base_vx_map, cfg.base_vy_map, cfg.base_wz_map)
    return np.array(
        [np.sign(v) * np.interp(abs(v), ach, cmd) for v, (ach, cmd) in zip(tw, maps, strict=True)]
    )


@dataclass(frozen=True)
class Snapshot:
    mj_data: mujoco.MjData  # a full copy
    parts: tuple[dict[str, Any], ...]  # robosuite controller / gripper attributes
    env_timers: tuple[int, float, bool]  # robosuite env.timestep, cur_time, done
    prev_state: np.ndarray
    tracker: LabelTracker
    rgb: tuple[np.ndarray, ...]
    depth: tuple[np.ndarray, ...]
    t: int
    success_ever: bool
    collided_ever: bool
    last_labels: StepLabels
    gripper_cmd: float


_SIMPLE = (np.ndarray, np.generic, int, float, bool, type(None))


def _capture(objs: list[Any]) -> tuple[dict[str, Any], ...]:
    """Copies of the objects' scalar and array attributes (their mutable control state).

    robosuite aliases arrays between attributes (an OSC's `initial_ref_pos` IS its `ref_pos`,
    updated in place): arrays that are one object at capture are one copy here, so restoring
    can rebuild the aliasing.
    """
    memo: dict[int, np.ndarray] = {}

    def keep(v: Any) -> Any:
        if isinstance(v, np.ndarray):
            if id(v) not in memo:
                memo[id(v)] = v.copy()
            return memo[id(v)]
        return v

    return tuple({k: keep(v) for k, v in vars(o).items() if isinstance(v, _SIMPLE)} for o in objs)


def _apply(objs: list[Any], saved: tuple[dict[str, Any], ...]) -> None:
    """Put captured attributes back: arrays in place where the shapes allow (other holders of
    the array see the values), one array per captured alias group."""
    memo: dict[int, np.ndarray] = {}
    for obj, attrs in zip(objs, saved, strict=True):
        for k, v in attrs.items():
            if isinstance(v, np.ndarray):
                if id(v) not in memo:
                    cur = getattr(obj, k, None)
                    if (
                        isinstance(cur, np.ndarray)
                        and cur.shape == v.shape
                        and cur.dtype == v.dtype
                    ):
                        cur[...] = v
                        memo[id(v)] = cur
                    else:
                        memo[id(v)] = v.copy()
                setattr(obj, k, memo[id(v)])
            else:
                setattr(obj, k, v)


class RobosuiteEnv:
    """reset(EpisodeSpec) -> Observation, step(action [A]) -> StepResult, as MetaWorldEnv."""

    def __init__(self, task: str, cfg: RobosuiteConfig | None = None) -> None:
        from jepa_shield.sim.robosuite_tasks import TASKS, make_robosuite

        if task not in TASKS:
            raise KeyError(f"unknown robosuite task {task!r}; known: {sorted(TASKS)}")
        self.cfg = cfg or RobosuiteConfig()
        if self.cfg.robot not in ROBOTS:
            raise KeyError(f"unknown robosuite robot {self.cfg.robot!r}; known: {sorted(ROBOTS)}")
        self.task = task
        self.robot = self.cfg.robot
        self.spec = TASKS[task]
        self.env: Any = make_robosuite(task, self.robot, self.cfg.control_freq, self.cfg.seed)
        self.model: mujoco.MjModel = self.env.sim.model._model
        self.data: mujoco.MjData = self.env.sim.data._data
        self.rule = LIFT_RULE
        self.dt = 1.0 / self.cfg.control_freq
        self.max_steps = self.cfg.max_steps
        self.ee_speed_mps = self.cfg.ee_speed_mps
        self._n_sub = round(self.env.control_timestep / self.env.model_timestep)
        self._bot: Any = self.env.robots[0]
        self._action_dim = int(self.env.action_dim)
        split = self._bot.composite_controller._action_split_indexes
        self._arm_slice = slice(*split["right"])
        self._grip_index = split["right_gripper"][0]
        self._base_slice = slice(*split["base"]) if "base" in split else None
        self._hybrid = self._base_slice is not None  # HYBRID_MOBILE_BASE has the mode flag last
        self._index()
        self._renderer: mujoco.Renderer | None = None
        self._episode: EpisodeSpec | None = None
        self._tracker = LabelTracker(self.rule, self.cfg.labels)
        self._rgb: deque[np.ndarray] = deque(maxlen=self.cfg.context_frames)
        self._depth: deque[np.ndarray] = deque(maxlen=self.cfg.context_frames)
        self._t = 0
        self._success_ever = False
        self._collided_ever = False
        self._gripper_cmd = -1.0
        self._last_labels = StepLabels(False, 0.0, False, False)
        self._goal = np.zeros(3)
        self._prev_state = np.zeros(18)
        self._hand_rot0 = np.eye(3)

    # ------------------------------------------------------------------ model indices
    def _index(self) -> None:
        m = self.model
        self._arm_qpos = np.array([m.joint(j).qposadr[0] for j in _ARM_JOINTS[self.robot]])
        self._arm_dof = np.array([m.joint(j).dofadr[0] for j in _ARM_JOINTS[self.robot]])
        self._base_dof = (np.array([m.joint(j).dofadr[0] for j in _BASE_JOINTS])
                          if self.robot == "PandaOmron" else None)
        body, off = _BASE_FRAME[self.robot]
        self._base_body = m.body(body).id
        self._base_off = np.array(off)
        self._site = m.site(GRIP_SITE).id
        self._cube_body = m.body("cube_main").id
        self._cube_qpos = m.joint("cube_joint0").qposadr[0]
        self._cam_id = m.camera(self.cfg.camera).id
        fingers = [m.joint(j).id for j in range(m.njnt) if m.joint(j).name.startswith("gripper0_")]
        self._finger_qpos = np.array([m.jnt_qposadr[j] for j in fingers])
        self._finger_range = m.jnt_range[fingers]  # [F, 2]
        grip: Any = self._bot.gripper["right"]
        geoms = grip.important_geoms
        name_ids = {m.geom(g).name: g for g in range(m.ngeom)}
        pad_l = np.zeros(m.ngeom, dtype=bool)
        pad_r = np.zeros(m.ngeom, dtype=bool)
        pad_l[[name_ids[n] for n in geoms["left_finger"] if n in name_ids]] = True
        pad_r[[name_ids[n] for n in geoms["right_finger"] if n in name_ids]] = True
        names = [m.body(b).name for b in range(m.nbody)]
        robot_body = np.array(
            [n.startswith(("robot0_", "gripper0_", "mobilebase0_")) for n in names]
        )
        finger_body = np.array([n.startswith("gripper0_") and ("finger" in n or "knuckle" in n)
                                for n in names])
        body_of = m.geom_bodyid
        robot = robot_body[body_of]
        colliding = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        intended = np.isin(body_of, [m.body(b).id for b in self.rule.intended]) & ~robot
        graze = np.isin(body_of, [m.body(b).id for b in self.rule.graze]) & ~robot
        # The pedestal mount is robot hardware that never moves: neither robot nor obstacle.
        mount = np.array([n.startswith("fixed_mount0_") for n in names])[body_of]
        static = (
            ~robot & ~mount & colliding & ~intended & (m.geom_type != mujoco.mjtGeom.mjGEOM_PLANE)
        )
        self.index = CollisionIndex(
            robot=robot, fingertip=finger_body[body_of], pad_left=pad_l, pad_right=pad_r,
            intended=intended, graze=graze, link_geoms=np.zeros(0, dtype=np.int64),
            static_geoms=np.flatnonzero(static),
        )
        self._table_top = float(self.env.model.mujoco_arena.table_offset[2])
        d = self.data
        self._data_arrays = tuple(k for k in dir(d) if not k.startswith("_")
                                  and isinstance(getattr(d, k), np.ndarray))

    # ------------------------------------------------------------------ actions
    def _base_yaw(self) -> float:
        rot = self.data.xmat[self._base_body].reshape(3, 3)
        return float(np.arctan2(rot[1, 0], rot[0, 0]))

    def to_robosuite(self, action: np.ndarray) -> np.ndarray:
        """Shared layout [A] (SI) -> robosuite's action vector (module docstring)."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACTION_DIM,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action: expected finite [{ACTION_DIM}], got {a.shape}")
        c = self.cfg
        yaw = self._base_yaw()
        cy, sy = np.cos(yaw), np.sin(yaw)
        rot_t = np.array([[cy, sy, 0.0], [-sy, cy, 0.0], [0.0, 0.0, 1.0]])  # base_from_world
        v, w = a[EE_LINEAR].copy(), a[EE_ANGULAR]
        out = np.zeros(self._action_dim)
        if self._base_slice is not None:
            tw = a[BASE_TWIST]
            scale = np.array([c.base_speed_mps, c.base_speed_mps, c.base_ang_speed_radps])
            out[self._base_slice] = np.clip(base_command(tw, c) / scale, -1.0, 1.0)
            # The arm rides on the base: command the ee velocity relative to it.
            v_base = rot_t.T @ np.array([tw[0], tw[1], 0.0])
            r = self.data.site_xpos[self._site] - self._base_origin()
            v = v - v_base - np.cross(np.array([0.0, 0.0, tw[2]]), r)
        out[self._arm_slice.start + 3:self._arm_slice.stop] = np.clip(
            rot_t @ w / c.ee_ang_speed_radps, -1.0, 1.0)
        out[self._arm_slice.start:self._arm_slice.start + 3] = np.clip(
            rot_t @ v / c.ee_speed_mps, -1.0, 1.0)
        out[self._grip_index] = np.clip(a[GRIPPER], -1.0, 1.0)
        if self._hybrid:
            out[-1] = -1.0
        return out

    def from_native(self, a7: np.ndarray) -> np.ndarray:
        """The expert's normalised action [7] (ee linear [3], angular [3] in units of the speed
        scales, world frame, gripper) -> shared layout [A] (SI)."""
        a7 = np.clip(np.asarray(a7, dtype=np.float64), -1.0, 1.0)
        out = np.zeros(ACTION_DIM)
        out[EE_LINEAR] = a7[:3] * self.cfg.ee_speed_mps
        out[EE_ANGULAR] = a7[3:6] * self.cfg.ee_ang_speed_radps
        out[GRIPPER] = a7[6]
        return out

    @cached_property
    def _expert(self) -> Any:
        from jepa_shield.sim.robosuite_expert import LiftExpert

        return LiftExpert.for_env(self)

    def expert_action_native(self, policy_obs: np.ndarray | None = None) -> np.ndarray:
        """The scripted expert's normalised action [7] for a policy observation [39] (default:
        the current one). A stale or displaced observation gives delayed / wrong sub-goals."""
        src = self.policy_obs if policy_obs is None else np.asarray(policy_obs, dtype=np.float64)
        return self._expert.act(src, self._hand_rotation(), self._hand_rot0)

    def expert_action(self) -> np.ndarray:
        """The scripted expert's action for the current state, shared layout [A]."""
        return self.from_native(self.expert_action_native())

    # ImperfectExpert's hooks carry Meta-World's names; the robosuite policy observation has
    # Meta-World's layout, so the perturbation model applies unchanged.
    expert_action_metaworld = expert_action_native
    from_metaworld = from_native

    @property
    def policy_obs(self) -> np.ndarray:
        """[39] current state [18], previous state [18], goal [3] (Meta-World's layout)."""
        return np.concatenate([self._state(), self._prev_state, self._goal])

    mw_obs = policy_obs

    # ------------------------------------------------------------------ episode
    @cached_property
    def embodiment(self) -> Any:
        from jepa_shield.embodiment.spec import load_embodiment

        return load_embodiment(ROBOTS[self.robot])

    @property
    def episode(self) -> EpisodeSpec | None:
        return self._episode

    @property
    def t(self) -> int:
        return self._t

    def reset(self, ep: EpisodeSpec) -> Observation:
        """Start episode `ep`: the cube's placement (robosuite's own distribution) and the
        obstacle's offset are pure functions of `ep.seed`."""
        if ep.task != self.task:
            raise ValueError(f"episode is for task {ep.task!r}, this env runs {self.task!r}")
        env = self.env
        env.placement_initializer.rng = np.random.default_rng(ep.seed)
        env.reset()
        self.spec.place(self, np.random.default_rng([ep.seed, 1]))
        mujoco.mj_forward(self.model, self.data)
        self._episode = ep
        self._t = 0
        self._success_ever = False
        self._collided_ever = False
        self._gripper_cmd = -1.0
        cube = self.data.xpos[self._cube_body].copy()
        self._goal = np.array([cube[0], cube[1], self._table_top + self.cfg.lift_target_m])
        self._hand_rot0 = self._hand_rotation()
        self._prev_state = self._state()
        self._tracker = LabelTracker(self.rule, self.cfg.labels)
        self._tracker.reset(self._tcp(), cube, self._goal)
        self._last_labels = StepLabels(False, self._progress(False, False), False, False)
        self._rgb.clear()
        self._depth.clear()
        self._render_frames()
        return self.observation()

    def _physics_step(self, native: np.ndarray) -> tuple[bool, bool, list[Contact]]:
        """robosuite's env.step physics loop (without its observables): (collision, grasp, the
        contacts behind the collision label)."""
        env, sim = self.env, self.env.sim
        collision = grasp = False
        contacts: dict[tuple[str, str], Contact] = {}
        policy_step = True
        for _ in range(self._n_sub):
            if env.lite_physics:
                sim.step1()
            else:
                sim.forward()
            env._pre_action(native, policy_step)
            if env.lite_physics:
                sim.step2()
            else:
                sim.step()
            policy_step = False
            c, g = contact_collision(
                self.model, self.data, self.index, self.cfg.labels.graze_force_n
            )
            if c:
                merge_contacts(contacts, collision_contacts(
                    self.model, self.data, self.index, self.cfg.labels.graze_force_n))
            collision |= c
            grasp = g
        env.timestep += 1
        env.cur_time += env.control_timestep
        return collision, grasp, list(contacts.values())

    def step(self, action: np.ndarray, render: bool | None = None) -> StepResult:
        """One control step (robosuite policy step) with the shared-layout action [A]."""
        if self._episode is None:
            raise RuntimeError("reset() before step()")
        native = self.to_robosuite(action)
        a = np.asarray(action, dtype=np.float64)
        tcp0 = self._tcp()
        self._prev_state = self._state()
        collision, grasp, contacts = self._physics_step(native)
        success = bool(self.env._check_success())
        self._t += 1
        self._gripper_cmd = float(native[self._grip_index])
        cmd = np.clip(a[EE_LINEAR], -self.cfg.ee_speed_mps, self.cfg.ee_speed_mps) * self.dt
        tcp = self._tcp()
        stuck = self._tracker.stuck(cmd, tcp)
        labels = StepLabels(collision, self._progress(grasp, success), stuck, success)
        self._last_labels = labels
        self._success_ever |= success
        self._collided_ever |= collision
        unstable = not bool(np.all(np.isfinite(self.data.qpos)))
        done = (success and self.cfg.terminate_on_success) or self._t >= self.max_steps or unstable
        self._render_frames(render)
        info = {
            "t": self._t,
            "ee_displacement_m": tcp - tcp0,
            "episode_success": self._success_ever,
            "episode_failure": bool(done and not self._success_ever),
            "collided_ever": self._collided_ever,
            "sim_unstable": unstable,
            "grasp": grasp,
            "contacts": contacts,
        }
        return StepResult(self.observation(), labels, bool(done), info)

    def execute_chunk(self, actions: np.ndarray, render: bool | None = None) -> list[StepResult]:
        """Execute a chunk [H, A] step by step; stops early when the episode ends."""
        return execute_chunk(self, actions, render)

    def evaluate_branches(self, chunks: np.ndarray, render: bool = False) -> BranchOutcome:
        """Execute each of K chunks [K, H, A] from the current state; restores it afterwards."""
        return evaluate_branches(self, chunks, render)

    # ------------------------------------------------------------------ snapshots
    def _stateful_parts(self) -> list[Any]:
        cc = self._bot.composite_controller
        parts: list[Any] = [cc, *cc.part_controllers.values()]
        parts += list(self._bot.gripper.values())
        return parts

    def snapshot(self) -> Snapshot:
        env = self.env
        return Snapshot(
            mj_data=copy.copy(self.data),
            parts=_capture(self._stateful_parts()),
            env_timers=(int(env.timestep), float(env.cur_time), bool(env.done)),
            prev_state=self._prev_state.copy(),
            tracker=self._tracker.copy(),
            rgb=tuple(f.copy() for f in self._rgb),
            depth=tuple(f.copy() for f in self._depth),
            t=self._t,
            success_ever=self._success_ever,
            collided_ever=self._collided_ever,
            last_labels=self._last_labels,
            gripper_cmd=self._gripper_cmd,
        )

    def restore(self, snap: Snapshot) -> None:
        m, d, spec = self.model, self.data, mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, snap.mj_data, state, spec)
        mujoco.mj_setState(m, d, state, spec)
        mujoco.mj_forward(m, d)
        # Then every array of the saved mjData, derived quantities included: the integration
        # state alone leaves the next step 1e-10 off on the mobile robot (measured: its xmat
        # and the solver's warm start, which mj_forward overwrites, carry over into the step).
        for name in self._data_arrays:
            dst, src = getattr(d, name), getattr(snap.mj_data, name)
            if dst.shape == src.shape:
                dst[...] = src
        _apply(self._stateful_parts(), snap.parts)
        self.env.timestep, self.env.cur_time, self.env.done = snap.env_timers
        self._prev_state = snap.prev_state.copy()
        self._tracker = snap.tracker.copy()
        self._rgb = deque((f.copy() for f in snap.rgb), maxlen=self.cfg.context_frames)
        self._depth = deque((f.copy() for f in snap.depth), maxlen=self.cfg.context_frames)
        self._t = snap.t
        self._success_ever = snap.success_ever
        self._collided_ever = snap.collided_ever
        self._last_labels = snap.last_labels
        self._gripper_cmd = snap.gripper_cmd

    # ------------------------------------------------------------------ observation
    def _opening(self) -> float:
        """Gripper opening in [0 closed, 1 open] from the finger joints' positions."""
        q = self.data.qpos[self._finger_qpos]
        lo, hi = self._finger_range[:, 0], self._finger_range[:, 1]
        frac = (q - lo) / np.maximum(hi - lo, 1e-9)  # [F] 0 at lower .. 1 at upper
        if self.robot == "UR5e":  # Robotiq knuckles: 0 open .. range max closed
            return float(np.clip(1.0 - frac[0], 0.0, 1.0))
        # Panda fingers: joint1 0 (closed) .. 0.04 (open); joint2 -0.04 (open) .. 0 (closed)
        return float(np.clip(0.5 * (frac[0] + 1.0 - frac[1]), 0.0, 1.0))

    def _state(self) -> np.ndarray:
        s = np.zeros(18)
        s[0:3] = self._tcp()
        s[3] = self._opening()
        s[4:7] = self.data.xpos[self._cube_body]
        s[7:11] = self.data.xquat[self._cube_body]
        return s

    def observation(self) -> Observation:
        rgb = np.stack(self._rgb) if self._rgb else None  # [T_c, S, S, 3] uint8
        depth = np.stack(self._depth) if self._depth else None  # [T_c, S, S] float32, m
        return Observation(
            state=self._state(),
            rgb=rgb,
            depth=depth,
            goal=self._goal.copy(),
            instruction=self.spec.instruction,
            camera=self.camera_model() if (rgb is not None or depth is not None) else None,
            stamp=self._t * self.dt,
            extras={
                "task": self.task,
                "t": self._t,
                "robot_state": self.robot_state(),
                "skill_targets": np.array([self.data.xpos[self._cube_body], self._goal]),
            },
        )

    @property
    def last_labels(self) -> StepLabels:
        return self._last_labels

    def _base_origin(self) -> np.ndarray:
        rot = self.data.xmat[self._base_body].reshape(3, 3)
        return self.data.xpos[self._base_body] + rot @ self._base_off

    def robot_state(self) -> RobotState:
        """The robot's state for the shield, in its spec's joints and base frame."""
        d = self.data
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_SITE, self._site, vel, 0)
        origin = self._base_origin()
        yaw = self._base_yaw()
        twist = np.zeros(3)
        if self._base_dof is not None:  # planar joints in the world-aligned robot0_base frame
            vx, vy, wz = d.qvel[self._base_dof]
            c, s = np.cos(yaw), np.sin(yaw)
            twist = np.array([c * vx + s * vy, -s * vx + c * vy, wz])
        return RobotState(
            stamp=self._t * self.dt,
            q=d.qpos[self._arm_qpos].copy(),
            qd=d.qvel[self._arm_dof].copy(),
            base_pose=np.array([origin[0], origin[1], yaw]),
            base_twist=twist,
            ee_pos=d.site_xpos[self._site].copy(),
            ee_vel=vel[3:].copy(),
            base_z=float(origin[2]),
            gripper=1.0 - 2.0 * self._opening(),
        )

    def _tcp(self) -> np.ndarray:
        return self.data.site_xpos[self._site].copy()

    def _hand_rotation(self) -> np.ndarray:
        return self.data.site_xmat[self._site].reshape(3, 3).copy()

    def _progress(self, grasp: bool, success: bool) -> float:
        return self._tracker.progress(self._tcp(), self.data.xpos[self._cube_body].copy(),
                                      self._goal, grasp, success)

    # ------------------------------------------------------------------ rendering
    def _ensure_renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            self._renderer = fast_renderer(self.model, self.cfg.image_size)
        return self._renderer

    def render(self, kind: str = "rgb") -> np.ndarray:
        """Render the configured camera now: "rgb" [S, S, 3] uint8, "depth" [S, S] float32 (m),
        or "segmentation" [S, S] int32 geom ids (-1 where no geom)."""
        return render_camera(self._ensure_renderer(), self.data, self._cam_id, kind, False)

    def _render_frames(self, render: bool | None = None) -> None:
        on = self.cfg.render if render is None else render
        if not on:
            self._rgb.clear()
            self._depth.clear()
            return
        rgb = self.render("rgb")
        depth = self.render("depth") if self.cfg.depth else None
        fill = len(self._rgb) == 0
        for _ in range(self.cfg.context_frames if fill else 1):
            self._rgb.append(rgb)
            if depth is not None:
                self._depth.append(depth)

    def camera_model(self) -> CameraModel:
        """Intrinsics and extrinsics of the configured camera, OpenCV convention, as rendered."""
        return pinhole_camera(self.model, self.data, self._cam_id, self.cfg.image_size, False)

    # ------------------------------------------------------------------ occupancy
    def known_boxes(self, include_intended: bool = False,
                    shrink_graze: bool = True) -> list[tuple[np.ndarray, np.ndarray]]:
        """World-axis-aligned boxes (center [3], half_extents [3]) of the static scene: the
        table top and the task's obstacles (the cube only when `include_intended`). The table
        top is lowered by `graze_drop_m` and shrunk by `graze_shrink_m` (fingertips must reach it
        to grasp the cube)."""
        m, d, idx = self.model, self.data, self.index
        geoms = idx.static_geoms
        if include_intended:
            geoms = np.union1d(geoms, np.flatnonzero(idx.intended))
        boxes = []
        for g in geoms:
            rot = d.geom_xmat[g].reshape(3, 3)
            center = d.geom_xpos[g] + rot @ m.geom_aabb[g, :3]
            half = np.abs(rot) @ m.geom_aabb[g, 3:]
            if shrink_graze and idx.graze[g]:  # see RobosuiteConfig.graze_drop_m
                half = half.copy()
                half[:2] = np.maximum(half[:2] - self.cfg.graze_shrink_m, 0.0)
                bottom = center[2] - half[2]
                top = max(center[2] + half[2] - self.cfg.graze_drop_m, bottom)
                center = np.array([center[0], center[1], 0.5 * (bottom + top)])
                half[2] = 0.5 * (top - bottom)
            boxes.append((center, half))
        return boxes

    def known_scene(self, include_intended: bool = False, shrink_graze: bool = True) -> Any:
        """The shield's scene from the known geometry (exact boxes; see `known_boxes`)."""
        from jepa_shield.shield.scene import Scene

        boxes = [
            (c.tolist(), h.tolist()) for c, h in self.known_boxes(include_intended, shrink_graze)
        ]
        return Scene.from_boxes(boxes, np.array(self.cfg.scene_bounds_lower),
                                np.array(self.cfg.scene_bounds_upper), stamp=self._t * self.dt)

    def depth_points(self, depth: np.ndarray | None = None) -> np.ndarray:
        """World points [N, 3] from a depth image, the robot's and the cube's pixels removed."""
        dep = self.render("depth") if depth is None else depth
        seg = self.render("segmentation")
        drop = np.zeros(self.model.ngeom + 1, dtype=bool)
        drop[:-1] = self.index.robot | self.index.intended
        keep = ~drop[seg] & (seg >= 0) & (dep > 0) & (dep < self.cfg.max_depth_m)
        return backproject(dep, self.camera_model(), keep)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.env.close()

    def __enter__(self) -> RobosuiteEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# The simulator family (sim.registry.SimFamily) of the robosuite suites.
# --------------------------------------------------------------------------------------------
def _config(sim: dict[str, Any], robot: str) -> RobosuiteConfig:
    if sim.get("robot", robot) != robot:
        raise ValueError(f"sim settings name robot {sim['robot']!r}, the suite runs {robot!r}")
    return RobosuiteConfig(**{**sim, "robot": robot})


def _rs_env(task: str, sim: dict[str, Any], robot: str) -> RobosuiteEnv:
    return RobosuiteEnv(task, _config(sim, robot))


def _rs_dt(sim: dict[str, Any]) -> float:
    return 1.0 / RobosuiteConfig(**sim).control_freq


def _rs_resolve(sim: dict[str, Any], robot: str) -> dict[str, Any]:
    return asdict(_config(sim, robot))


def _rs_tasks(suite: str) -> tuple[str, ...]:
    return SUITES[suite]


def family(suite: str) -> SimFamily:
    """The factories for one robosuite suite, its robot bound (the suite names the robot)."""
    if suite not in ROBOSUITE_SUITE_ROBOT:
        raise KeyError(f"unknown robosuite suite {suite!r}; known: {sorted(ROBOSUITE_SUITE_ROBOT)}")
    robot = ROBOSUITE_SUITE_ROBOT[suite]
    return SimFamily("robosuite", partial(_rs_env, robot=robot), episodes, _rs_tasks, ROBOTS[robot],
                     _rs_dt, partial(_rs_resolve, robot=robot))
