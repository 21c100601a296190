"""Meta-World v3 (MuJoCo, Sawyer arm) behind the project's Observation / action protocol.

One control step is `action_repeat` Meta-World steps (4 x frame_skip 5 x 0.0025 s = 0.05 s).
Meta-World's action a in [-1, 1]^4 moves the mocap target by a[:3] * action_scale per env step,
so the shared layout's end-effector velocity maps as a[:3] = v_ee / v_max with
v_max = action_scale / (frame_skip * timestep) = 0.8 m/s (read from the env, not assumed); the
hand follows the mocap through a weld with a lag of about 10 env steps (0.12 s) before it reaches
the commanded speed. a[3] is the gripper command, +1 closes, as in the shared layout.

State vector `Observation.state` (d_s = 18), Meta-World's current-frame observation:
  [0:3]  hand body position (m, world; 4.5 cm above the tool centre point between the pads),
  [3]    gripper opening in [0, 1],
  [4:7]  object 1 position, [7:11] object 1 quaternion (w, x, y, z),
  [11:18] object 2 position + quaternion (zeros where the task has one object).
`Observation.goal` (d_g = 3) is the task's goal position (m, world).

Clutter suites (`suite.CLUTTER_SUITES`, e.g. `mw10-clutter`): `reset` samples the episode's
obstacles (`sim/clutter.py`) and, when they differ from the loaded model's, rebuilds the
Meta-World env on the cluttered MJCF (an env per episode: measured cost in `_use_model`).

The adapter steps `env.unwrapped` directly, so no wrapper counter (TimeLimit, auto-terminate)
drifts when it branches from snapshots; the 500-step limit is enforced here.
"""

from __future__ import annotations

import logging
import warnings
from collections import deque
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from jepa_shield.config import config
from jepa_shield.sim.camera import backproject, fast_renderer, pinhole_camera, render_camera
from jepa_shield.sim.clutter import (
    CLUTTER_BODY_PREFIX,
    ClutterConfig,
    Obstacle,
    cluttered_model_file,
    sample_clutter,
)
from jepa_shield.sim.env import BranchOutcome, StepResult, evaluate_branches, execute_chunk
from jepa_shield.sim.labels import (
    CollisionIndex,
    Contact,
    LabelConfig,
    LabelTracker,
    StepLabels,
    collision_contacts,
    contact_collision,
    merge_contacts,
    penetration_collision,
    penetration_contacts,
    rule_for,
)
from jepa_shield.sim.registry import SimFamily
from jepa_shield.sim.suite import (
    CLUTTER_SUITES,
    SUITES,
    EpisodeSpec,
    episodes,
    initial_state_vector,
)
from jepa_shield.types import ACTION_DIM, EE_LINEAR, GRIPPER, CameraModel, Observation, RobotState

log = logging.getLogger(__name__)

ARM_JOINTS = tuple(f"right_j{i}" for i in range(7))
# Meta-World's fixed cameras whose up vector points down: their renders look upside down.
FLIPPED_CAMERAS = frozenset({"topview", "corner", "corner2", "corner3", "corner4"})


@config
class SimConfig:
    image_size: int = 64  # square RGB / depth images, pixels
    camera: str = "corner"
    render: bool = True  # RGB frames in observations
    depth: bool = True  # depth frames in observations
    action_repeat: int = 4  # Meta-World steps per control step
    context_frames: int = 2  # T_c frames kept in Observation.rgb/depth, oldest first
    terminate_on_success: bool = True
    flip_image: bool | None = None  # None: flip the cameras in FLIPPED_CAMERAS
    labels: LabelConfig = field(default_factory=LabelConfig)
    # The shield's known region (outside counts as occupied), world frame, m: the edge walls
    # plus the sawyer's sphere cover over expert runs (x -0.50..0.49, y -0.20..0.92,
    # z -0.05..0.84) with 10-25 cm to spare.
    scene_bounds_lower: tuple[float, float, float] = (-1.0, -0.5, -0.2)
    scene_bounds_upper: tuple[float, float, float] = (1.0, 1.4, 1.3)
    # The gripper must touch the table top and the fixture around an articulated part to do the
    # task (the label rules let fingertips graze them): the spec's touch spheres (fingers and
    # pads) see these surfaces shrunk by this much, every other sphere sees them in full.
    graze_shrink_m: float = 0.03
    max_depth_m: float = 3.0  # depth beyond this is background, not occupancy
    self_margin_m: float = 0.06  # inflation of the robot's spheres when self-filtering depth
    depth_voxel_m: float = 0.03  # free-space carving resolution of the depth scene
    mt1_seed: int = 0  # seed of the MT1 benchmark object (its 50 tasks are not used for resets)
    # Obstacles of the clutter suites (suite.CLUTTER_SUITES) and where their MJCF files go
    # (None: clutter.default_cache_dir()).
    clutter: ClutterConfig = field(default_factory=ClutterConfig)
    clutter_cache_dir: str | None = None


PRESETS: dict[str, SimConfig] = {
    "default": SimConfig(),
    "fast": SimConfig(render=False, depth=False),  # labels and state only
    "collect": SimConfig(context_frames=1),
}


@dataclass(frozen=True)
class Snapshot:
    """Everything that determines the future of an episode, copied."""

    mj_state: np.ndarray  # mjSTATE_INTEGRATION (includes the mocap target)
    path_length: int
    prev_obs: np.ndarray
    last_stable_obs: np.ndarray | None
    sim_exception: bool
    mw_obs: np.ndarray  # [39] last Meta-World observation (the expert's input)
    tracker: LabelTracker
    rgb: tuple[np.ndarray, ...]
    depth: tuple[np.ndarray, ...]
    t: int
    success_ever: bool
    collided_ever: bool
    last_labels: StepLabels
    gripper_cmd: float


class MetaWorldEnv:
    """Gymnasium-style adapter: reset(EpisodeSpec) -> Observation, step(action [A]) ->
    StepResult."""

    def __init__(self, task: str, cfg: SimConfig | None = None) -> None:
        import gymnasium as gym
        import metaworld  # noqa: F401  (registers the Meta-World environments)
        from metaworld.policies import ENV_POLICY_MAP

        self.task = task
        self.cfg = cfg or SimConfig()
        self.rule = rule_for(task)
        policy_cls: Any = ENV_POLICY_MAP[f"{task}-v3"]
        self._expert = policy_cls()
        self._mt1_tasks: list[Any] | None = None
        self.obstacles: list[Obstacle] = []  # the loaded model's clutter (empty: stock scene)
        self._model_file: Path | None = None  # None: the task's stock MJCF
        self._gym = gym.make("Meta-World/MT1", env_name=f"{task}-v3", seed=self.cfg.mt1_seed,
                             disable_env_checker=True)
        self._load()
        self._renderer: mujoco.Renderer | None = None
        self._episode: EpisodeSpec | None = None
        self._mw_obs = np.zeros(39)
        self._tracker = LabelTracker(self.rule, self.cfg.labels)
        self._rgb: deque[np.ndarray] = deque(maxlen=self.cfg.context_frames)
        self._depth: deque[np.ndarray] = deque(maxlen=self.cfg.context_frames)
        self._t = 0
        self._success_ever = False
        self._collided_ever = False
        self._gripper_cmd = -1.0
        self._last_labels = StepLabels(False, 0.0, False, False)

    def _load(self) -> None:
        """Bind the adapter to `self._gym`'s model: every id and index cached from it."""
        self._gym.reset(seed=self.cfg.mt1_seed)  # sets a task (goal visible) once
        unwrapped: Any = self._gym.unwrapped
        self.env: Any = unwrapped
        self.model: mujoco.MjModel = self.env.model
        self.data: mujoco.MjData = self.env.data
        self.index = CollisionIndex.build(self.model, self.rule)
        self.dt_env = float(self.env.frame_skip * self.model.opt.timestep)  # 0.0125 s
        self.dt = self.dt_env * self.cfg.action_repeat  # control period, 0.05 s
        self.ee_speed_mps = float(self.env.action_scale / self.dt_env)  # |a| = 1 speed, 0.8
        self.max_steps = int(np.ceil(self.env.max_path_length / self.cfg.action_repeat))
        self._arm_qpos = np.array([self.model.joint(j).qposadr[0] for j in ARM_JOINTS])
        self._arm_dof = np.array([self.model.joint(j).dofadr[0] for j in ARM_JOINTS])
        self._hand_id = self.model.body("hand").id
        self._base_id = self.model.body("base").id  # the sawyer spec's base frame
        self._cam_id = self.model.camera(self.cfg.camera).id
        arm_body = np.zeros(self.model.nbody, dtype=bool)
        for b in range(1, self.model.nbody):  # parents precede children
            arm_body[b] = (self.model.body(b).name == "right_arm_base_link"
                           or arm_body[self.model.body_parentid[b]])
        self._arm_geoms = arm_body[self.model.geom_bodyid]  # [ngeom] the moving arm
        flip = self.cfg.flip_image
        self._flip = self.cfg.camera in FLIPPED_CAMERAS if flip is None else flip

    # ------------------------------------------------------------------ clutter
    def _use_model(self, model_file: Path | None, obstacles: list[Obstacle]) -> None:
        """Switch to the stock model (None) or a cluttered MJCF; rebuilds the Meta-World env.

        The env caches model ids at construction, so a new model needs a new env: a subclass of
        the task's env class whose `model_name` is the generated file. Measured on one core:
        a stock reset 9 ms, a clutter reset with the rebuild about 0.2 s (the MJCF is written
        once per scene and cached; the first clutter episode of an adapter also samples the
        MT1 task list, about 1 s, which is reused).
        """
        if model_file == self._model_file:
            return
        import gymnasium as gym
        import metaworld
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS

        name, seed = f"{self.task}-v3", self.cfg.mt1_seed
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._gym.close()
        if model_file is None:
            self._gym = gym.make(
                "Meta-World/MT1", env_name=name, seed=seed, disable_env_checker=True
            )
        else:
            base = ALL_V3_ENVIRONMENTS[name]
            path = str(model_file)
            cls = type(f"Cluttered{base.__name__}", (base,),
                       {"model_name": property(lambda _self: path)})
            if self._mt1_tasks is None:
                self._mt1_tasks = list(metaworld.MT1(name, seed=seed).train_tasks)
            self._gym = metaworld._init_each_env(env_cls=cls, tasks=self._mt1_tasks, seed=seed,
                                                 num_tasks=1)
        self._model_file = model_file
        self.obstacles = list(obstacles)
        self._load()

    def _prepare_scene(self, ep: EpisodeSpec) -> None:
        """Load the model episode `ep` runs on: its suite's clutter, or the stock scene."""
        if ep.suite not in CLUTTER_SUITES:
            self._use_model(None, [])
            return
        self._reset_state(ep)  # the initial positions the obstacles are placed around
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS

        o, hand = self._mw_obs, np.asarray(self.env.hand_init_pos, dtype=np.float64)
        obstacles = sample_clutter(self.task, ep.seed, hand, o[4:7], o[36:39], self.cfg.clutter)
        stock: Any = ALL_V3_ENVIRONMENTS[f"{self.task}-v3"]
        base = str(stock.model_name.fget(self.env))  # the stock MJCF, whichever env is loaded
        cache = Path(self.cfg.clutter_cache_dir) if self.cfg.clutter_cache_dir else None
        self._use_model(cluttered_model_file(base, obstacles, cache), obstacles)

    def _reset_state(self, ep: EpisodeSpec) -> None:
        env = self.env
        space = env._random_reset_space
        env._last_rand_vec = initial_state_vector(space.low, space.high, ep.seed)
        env._freeze_rand_vec = True
        env.seed(int(ep.seed) % (2**31))
        self._mw_obs, _ = env.reset()

    # ------------------------------------------------------------------ actions
    def to_metaworld(self, action: np.ndarray) -> np.ndarray:
        """Shared layout [A] (SI) -> Meta-World [4] in [-1, 1]."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACTION_DIM,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action: expected finite [{ACTION_DIM}], got {a.shape}")
        out = np.empty(4)
        out[:3] = np.clip(a[EE_LINEAR] / self.ee_speed_mps, -1.0, 1.0)
        out[3] = np.clip(a[GRIPPER], -1.0, 1.0)
        return out

    def from_metaworld(self, a4: np.ndarray) -> np.ndarray:
        """Meta-World [4] -> shared layout [A] (SI)."""
        a4 = np.clip(np.asarray(a4, dtype=np.float64), -1.0, 1.0)
        out = np.zeros(ACTION_DIM)
        out[EE_LINEAR] = a4[:3] * self.ee_speed_mps
        out[GRIPPER] = a4[3]
        return out

    def expert_action(self) -> np.ndarray:
        """The scripted expert's action for the current state, shared layout [A]."""
        return self.from_metaworld(self._expert_get_action(self._mw_obs))

    def expert_action_metaworld(self, mw_obs: np.ndarray | None = None) -> np.ndarray:
        """The expert's Meta-World action [4] for `mw_obs` [39] (default: the current one).

        Passing another observation (stale, or with a displaced object/goal) is how the base
        policy's delayed and wrong sub-goals are made.
        """
        src = self._mw_obs if mw_obs is None else np.asarray(mw_obs, dtype=np.float64)
        return np.clip(self._expert_get_action(src), -1.0, 1.0)

    def _expert_get_action(self, mw_obs: np.ndarray) -> np.ndarray:
        # The experts' proportional gains exceed 1 far from a sub-goal and Meta-World warns
        # "Constant(s) may be too high" at every such step; the action is clipped anyway.
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "Constant\\(s\\) may be too high", UserWarning)
            return np.asarray(self._expert.get_action(mw_obs), dtype=np.float64)

    @property
    def mw_obs(self) -> np.ndarray:
        """[39] the last Meta-World observation (current, previous frame, goal)."""
        return self._mw_obs.copy()

    # ------------------------------------------------------------------ episode
    @cached_property
    def embodiment(self) -> Any:
        from jepa_shield.embodiment.spec import load_embodiment

        return load_embodiment("sawyer")

    @property
    def episode(self) -> EpisodeSpec | None:
        return self._episode

    @property
    def t(self) -> int:
        return self._t

    def reset(self, ep: EpisodeSpec) -> Observation:
        """Start episode `ep`: its initial state is a pure function of `ep.seed`."""
        if ep.task != self.task:
            raise ValueError(f"episode is for task {ep.task!r}, this env runs {self.task!r}")
        self._prepare_scene(ep)
        self._reset_state(ep)
        self._episode = ep
        self._t = 0
        self._success_ever = False
        self._collided_ever = False
        self._gripper_cmd = -1.0
        self._tracker = LabelTracker(self.rule, self.cfg.labels)
        self._tracker.reset(*self._geometry())
        self._last_labels = StepLabels(False, self._progress(False, False), False, False)
        self._rgb.clear()
        self._depth.clear()
        self._render_frames()
        return self.observation()

    def step(self, action: np.ndarray, render: bool | None = None) -> StepResult:
        """One control step (action_repeat Meta-World steps) with the shared-layout action [A]."""
        if self._episode is None:
            raise RuntimeError("reset() before step()")
        a4 = self.to_metaworld(action)
        env = self.env
        collision = grasp = success = False
        info: dict[str, Any] = {}
        tcp0 = self._tcp()
        substeps = 0
        contacts: dict[tuple[str, str], Contact] = {}  # what made this step's collision label
        for _ in range(self.cfg.action_repeat):
            if env.curr_path_length >= env.max_path_length:
                break
            self._mw_obs, _, _, _, info = env.step(a4)
            substeps += 1
            c, grasp = contact_collision(
                self.model, self.data, self.index, self.cfg.labels.graze_force_n
            )
            if c:
                merge_contacts(contacts, collision_contacts(
                    self.model, self.data, self.index, self.cfg.labels.graze_force_n))
            collision |= c
            success |= bool(info.get("success", 0.0))
        if penetration_collision(
            self.model, self.data, self.index, self.cfg.labels.penetration_tol_m
        ):
            collision = True
            merge_contacts(contacts, penetration_contacts(
                self.model, self.data, self.index, self.cfg.labels.penetration_tol_m))
        self._t += 1
        self._gripper_cmd = float(a4[3])
        cmd = a4[:3] * env.action_scale * substeps  # [3] commanded mocap displacement, m
        tcp = self._tcp()
        stuck = self._tracker.stuck(cmd, tcp)
        labels = StepLabels(collision, self._progress(grasp, success), stuck, success)
        self._last_labels = labels
        self._success_ever |= success
        self._collided_ever |= collision
        unstable = bool(env._did_see_sim_exception)
        done = (
            (success and self.cfg.terminate_on_success)
            or env.curr_path_length >= env.max_path_length
            or unstable
        )
        self._render_frames(render)
        out_info = {
            "t": self._t,
            "ee_displacement_m": tcp - tcp0,
            "episode_success": self._success_ever,
            "episode_failure": bool(done and not self._success_ever),
            "collided_ever": self._collided_ever,
            "sim_unstable": unstable,
            "contacts": list(contacts.values()),
            "metaworld": info,
        }
        return StepResult(self.observation(), labels, bool(done), out_info)

    def execute_chunk(self, actions: np.ndarray, render: bool | None = None) -> list[StepResult]:
        """Execute a chunk [H, A] step by step; stops early when the episode ends."""
        return execute_chunk(self, actions, render)

    def evaluate_branches(self, chunks: np.ndarray, render: bool = False) -> BranchOutcome:
        """Execute each of K chunks [K, H, A] from the current state; restores it afterwards."""
        return evaluate_branches(self, chunks, render)

    # ------------------------------------------------------------------ snapshots
    def snapshot(self) -> Snapshot:
        m, d, env = self.model, self.data, self.env
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, state, spec)
        last = env._last_stable_obs
        return Snapshot(
            mj_state=state,
            path_length=int(env.curr_path_length),
            prev_obs=np.array(env._prev_obs, copy=True),
            last_stable_obs=None if last is None else np.array(last, copy=True),
            sim_exception=bool(env._did_see_sim_exception),
            mw_obs=self._mw_obs.copy(),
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
        m, d, env = self.model, self.data, self.env
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_setState(m, d, snap.mj_state, spec)
        mujoco.mj_forward(m, d)  # positions, contacts and sites for labels and rendering
        # mj_forward re-solves the constraints and overwrites qacc_warmstart; put the saved
        # warm start back, or the next step differs from the original in the last bits.
        mujoco.mj_setState(m, d, snap.mj_state, spec)
        env.curr_path_length = snap.path_length
        env._prev_obs = snap.prev_obs.copy()
        env._last_stable_obs = None if snap.last_stable_obs is None else snap.last_stable_obs.copy()
        env._did_see_sim_exception = snap.sim_exception
        self._mw_obs = snap.mw_obs.copy()
        self._tracker = snap.tracker.copy()
        self._rgb = deque((f.copy() for f in snap.rgb), maxlen=self.cfg.context_frames)
        self._depth = deque((f.copy() for f in snap.depth), maxlen=self.cfg.context_frames)
        self._t = snap.t
        self._success_ever = snap.success_ever
        self._collided_ever = snap.collided_ever
        self._last_labels = snap.last_labels
        self._gripper_cmd = snap.gripper_cmd

    # ------------------------------------------------------------------ observation
    def observation(self) -> Observation:
        rgb = np.stack(self._rgb) if self._rgb else None  # [T_c, S, S, 3] uint8
        depth = np.stack(self._depth) if self._depth else None  # [T_c, S, S] float32, m
        return Observation(
            state=self._mw_obs[:18].astype(np.float64),
            rgb=rgb,
            depth=depth,
            goal=self._mw_obs[36:39].astype(np.float64),
            instruction=self.task.replace("-", " "),
            camera=self.camera_model() if (rgb is not None or depth is not None) else None,
            stamp=self._t * self.dt,
            # propose.context conventions: the robot's state, and the points of interest a
            # perception stack would report (objects, then the goal). Labels stay out: they
            # are simulator ground truth (StepResult.labels).
            extras={
                "task": self.task,
                "t": self._t,
                "robot_state": self.robot_state(),
                "skill_targets": self._skill_targets(),
            },
        )

    @property
    def last_labels(self) -> StepLabels:
        """The labels of the last step (at reset: progress 0, nothing else)."""
        return self._last_labels

    def _skill_targets(self) -> np.ndarray:
        """[M, 3] object positions Meta-World reports (second object if present), then the goal."""
        o = self._mw_obs
        pts = [o[4:7]] + ([o[11:14]] if np.any(o[11:18] != 0) else []) + [o[36:39]]
        return np.array(pts, dtype=np.float64)

    def robot_state(self) -> RobotState:
        """The Sawyer's state for the shield (embodiment `sawyer`): 7 arm joints, fixed base.

        `ee_pos` is body `hand` (the mocap weld target, Observation.state[:3]), the point the
        sawyer spec's `ee_offset` names; the labels' tool centre point between the pads is
        4.5 cm below it. `ee_goal` is the mocap target itself: the weld keeps pulling the hand
        there (median 3.4 cm ahead under the experts, tens of centimetres when the hand is
        blocked) whatever is commanded next.
        """
        d = self.data
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_BODY, self._hand_id, vel, 0)
        base = d.xpos[self._base_id]
        rot = d.xmat[self._base_id].reshape(3, 3)
        yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
        opening = float(self._mw_obs[3])  # 0 closed .. 1 open
        return RobotState(
            stamp=self._t * self.dt,
            q=d.qpos[self._arm_qpos].copy(),
            qd=d.qvel[self._arm_dof].copy(),
            base_pose=np.array([base[0], base[1], yaw]),
            base_twist=np.zeros(3),
            ee_pos=d.xpos[self._hand_id].copy(),
            ee_vel=vel[3:].copy(),
            base_z=float(base[2]),
            gripper=1.0 - 2.0 * opening,  # [-1 open, +1 closed]
            ee_goal=d.mocap_pos[0].copy(),
        )

    def _tcp(self) -> np.ndarray:
        return np.array(self.env.tcp_center, dtype=np.float64)

    def _geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tool centre point, object 1, goal) for the progress label."""
        return self._tcp(), self._mw_obs[4:7].copy(), self._mw_obs[36:39].copy()

    def _progress(self, grasp: bool, success: bool) -> float:
        tcp, obj, goal = self._geometry()
        return self._tracker.progress(tcp, obj, goal, grasp, success)

    # ------------------------------------------------------------------ rendering
    def _ensure_renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            self._renderer = fast_renderer(self.model, self.cfg.image_size)
        return self._renderer

    def render(self, kind: str = "rgb") -> np.ndarray:
        """Render the configured camera now: "rgb" [S, S, 3] uint8, "depth" [S, S] float32 (m),
        or "segmentation" [S, S] int32 geom ids (-1 where no geom)."""
        return render_camera(self._ensure_renderer(), self.data, self._cam_id, kind, self._flip)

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
        return pinhole_camera(self.model, self.data, self._cam_id, self.cfg.image_size, self._flip)

    # ------------------------------------------------------------------ occupancy
    def known_boxes(
        self, include_intended: bool = False, shrink_graze: bool = True
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """World-axis-aligned boxes (center [3], half_extents [3]) of the static scene.

        Table, edge walls, task wall, fixtures and non-target objects, from their collision
        geoms' bounding boxes; the task's intended objects only when `include_intended`. Graze
        surfaces (table top, fixtures of articulated parts) are shrunk by `graze_shrink_m` when
        `shrink_graze` (as the touch spheres see them, `known_scene`).
        """
        return [(c, np.maximum(h - self.cfg.graze_shrink_m, 0.0) if shrink_graze and graze else h)
                for c, h, graze in self._known_geoms(include_intended)]

    def _known_geoms(self, include_intended: bool, exact_clutter: bool = False
                     ) -> list[tuple[np.ndarray, np.ndarray, bool]]:
        """(center [3], half_extents [3], is a graze surface) of `known_boxes`, unshrunk;
        `exact_clutter`: without the clutter obstacles (`clutter_solids` holds them exactly)."""
        m, d, idx = self.model, self.data, self.index
        geoms = idx.static_geoms
        if include_intended:
            geoms = np.union1d(geoms, np.flatnonzero(idx.intended))
        if exact_clutter:
            geoms = np.array([g for g in geoms if not m.body(m.geom_bodyid[g]).name.startswith(
                CLUTTER_BODY_PREFIX)], dtype=int)
        out = []
        for g in geoms:
            rot = d.geom_xmat[g].reshape(3, 3)
            center_local, half_local = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            out.append((d.geom_xpos[g] + rot @ center_local, np.abs(rot) @ half_local,
                        bool(idx.graze[g])))
        return out

    def depth_points(self, depth: np.ndarray | None = None,
                     keep_intended: bool = False) -> np.ndarray:
        """World points [N, 3] back-projected from a depth image of the configured camera.

        The robot's own pixels are removed (a real arm filters itself out with its kinematic
        model; here the renderer's segmentation stands in for that), and so are the task's
        intended objects unless `keep_intended`, as a perception module tracking the target
        would. Background beyond `max_depth_m` is dropped.
        """
        dep = self.render("depth") if depth is None else depth
        seg = self.render("segmentation")
        drop = np.zeros(self.model.ngeom + 1, dtype=bool)
        drop[:-1] = self.index.robot | (self.index.intended & (not keep_intended))
        keep = ~drop[seg] & (seg >= 0) & (dep > 0) & (dep < self.cfg.max_depth_m)
        pts = backproject(dep, self.camera_model(), keep)  # [N, 3]
        lo, hi = np.array(self.cfg.scene_bounds_lower), np.array(self.cfg.scene_bounds_upper)
        return pts[np.all((pts >= lo) & (pts <= hi), axis=1)]

    def self_spheres(self, with_intended: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Spheres (centres [S, 3], radii [S]) the depth scene must not treat as obstacles.

        The robot: the sawyer spec's link spheres at the current joint angles (the self-model a
        real arm filters its depth with). The intended objects: their geoms' bounding spheres.
        """
        from jepa_shield.embodiment.forward import link_spheres

        emb, st = self.embodiment, self.robot_state()
        centres = link_spheres(emb, st.q[None], st.base_pose[None], np.array([st.base_z]))[0]
        radii = np.array([s.radius for s in emb.geometry.spheres])
        if with_intended:
            sel = self.index.intended & (self.model.geom_rbound > 0)
            centres = np.concatenate([centres, self.data.geom_xpos[sel]])
            radii = np.concatenate([radii, self.model.geom_rbound[sel]])
        return centres, radii

    def known_scene(self, include_intended: bool = False, shrink_graze: bool = True) -> Any:
        """The shield's scene from the known geometry (exact boxes; see `known_boxes`).

        Graze surfaces are full obstacles for every sphere of the spec except its touch spheres
        (fingers and pads), which see them shrunk by `graze_shrink_m` (the scene's `touch`
        scene); `shrink_graze=False`: full obstacles for every sphere. The clutter obstacles are
        exact yawed boxes and cylinders (`clutter_solids`), not their bounding boxes."""
        from jepa_shield.shield.scene import Scene

        geoms = self._known_geoms(include_intended, exact_clutter=True)
        solid = [(c.tolist(), h.tolist()) for c, h, graze in geoms if not (graze and shrink_graze)]
        graze = [(c.tolist(), h.tolist()) for c, h, g in geoms if g and shrink_graze]
        return Scene.from_boxes(
            solid,
            np.array(self.cfg.scene_bounds_lower),
            np.array(self.cfg.scene_bounds_upper),
            stamp=self._t * self.dt,
            graze=graze,
            graze_relax_m=self.cfg.graze_shrink_m,
            solids=self.clutter_solids(),
        )

    def clutter_solids(self) -> np.ndarray:
        """[N, 8] the clutter obstacles as the scene's exact solids: yawed boxes (posts, low walls)
        and upright cylinders, as their MuJoCo geoms are (geometry.solid_signed_distance)."""
        rows = [(1.0 if o.kind == "cylinder" else 0.0, *o.center, *o.half_size,
                 0.0 if o.kind == "cylinder" else o.yaw_rad) for o in self.obstacles]
        return np.array(rows, dtype=np.float64).reshape(-1, 8)

    def depth_scene(self, depth: np.ndarray | None = None) -> Any:
        """The shield's scene from the depth camera alone (plus the robot's self-model).

        Self-filtering: points inside the robot's link spheres (inflated by `self_margin_m`)
        and the intended objects' spheres are removed and that space marked free. Space the
        camera cannot see (behind surfaces, in the arm's own shadow, outside the view) is
        unknown, which the shield treats as occupied: this scene is deliberately conservative.
        """
        from jepa_shield.shield.scene import Scene

        dep = (self.render("depth") if depth is None else depth).astype(np.float64)
        # Arm and target pixels stay valid depth (they carve the free space in front of them);
        # their points are removed by the exclusion spheres, inflated by `self_margin_m` so
        # the mesh surface between sphere cover and skin goes too. Pixels of the robot's
        # fixed body (pedestal, torso, head), which the arm's spheres do not cover, become
        # invalid: that space is unknown, i.e. occupied, which it is.
        seg = self.render("segmentation")
        body = np.zeros(self.model.ngeom + 1, dtype=bool)
        body[:-1] = self.index.robot & ~self._arm_geoms
        dep = np.where(body[seg], 0.0, dep)
        # The room's far walls lie ~100 m away: clip them to `max_depth_m` (beyond the bounds,
        # so they still carve free space in front) to keep the pixel-footprint slack small.
        dep = np.where(dep > self.cfg.max_depth_m, self.cfg.max_depth_m, dep)
        centres, radii = self.self_spheres()
        return Scene.from_depth(
            dep,
            self.camera_model(),
            np.array(self.cfg.scene_bounds_lower),
            np.array(self.cfg.scene_bounds_upper),
            stamp=self._t * self.dt,
            voxel_m=self.cfg.depth_voxel_m,
            exclude_spheres=(centres, radii + self.cfg.self_margin_m),
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._gym.close()

    def __enter__(self) -> MetaWorldEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# The simulator family (sim.registry.SimFamily) of the Meta-World suites.
# --------------------------------------------------------------------------------------------
def _mw_env(task: str, sim: dict[str, Any]) -> MetaWorldEnv:
    return MetaWorldEnv(task, SimConfig(**sim))


def _mw_tasks(suite: str) -> tuple[str, ...]:
    return SUITES[suite]


def _mw_dt(sim: dict[str, Any]) -> float:
    # One Meta-World env step is frame_skip 5 x 0.0025 s; the adapter reports the same.
    return 0.0125 * SimConfig(**sim).action_repeat


def _mw_resolve(sim: dict[str, Any]) -> dict[str, Any]:
    return asdict(SimConfig(**sim))


def family(suite: str) -> SimFamily:
    """The factories for the Meta-World suites (every suite runs the Sawyer)."""
    if suite not in SUITES:
        raise KeyError(f"unknown suite {suite!r}; known: {sorted(SUITES)}")
    return SimFamily("metaworld", _mw_env, episodes, _mw_tasks, "sawyer", _mw_dt, _mw_resolve)
