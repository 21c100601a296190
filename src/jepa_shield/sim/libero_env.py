"""LIBERO-Long (libero_10; LIBERO on robosuite 1.4) behind the simulator seam (`sim.env.Env`).

LIBERO pins robosuite 1.4.0, so this adapter runs in its own environment (`make libero`,
`.venv-libero`; docs/libero.md) and imports `libero`/`robosuite` only when an env is built: the
main environment (robosuite 1.5) imports this module, never runs it.

Tasks and episodes. The suite `libero-10` holds LIBERO's ten libero_10 tasks (`sim/suite.py`).
An episode starts from one of the task's 50 shipped initial states: episode index i within its
named range (`suite.range_of`) is state i, so each range reaches the same 50 states (which of
them serve training and which evaluation is not decided yet; docs/libero.md). A reset is
LIBERO's own protocol: a soft `reset()` (the model is built once, at construction), then
`set_init_state`.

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

Labels (partial; docs/libero.md): collision is a robot contact (a geom whose body's
`body_parentid` chain reaches `robot0_base`; the fixed mount excluded) with a body that is not
one of the task's objects of interest, at a normal force above `contact_force_n`; success is
LIBERO's `_check_success` (the BDDL goal). Progress is success alone (0 or 1) and stuck is never
set: progress from the BDDL predicates and the stuck rule are not built.

Snapshots (exact, docs/libero.md): MuJoCo's integration state (`mjSTATE_INTEGRATION`), the
gripper's `current_action`, the env's timestep, cur_time and done, the scalar/array attributes of
LIBERO's tracked object states, and this adapter's counters; restore sets them and calls
`mj_forward`. `evaluate_branches` restores before every branch, the first included.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass
from functools import cached_property, partial
from typing import Any

import mujoco
import numpy as np

from jepa_shield.config import config
from jepa_shield.sim.camera import fast_renderer, render_camera
from jepa_shield.sim.env import BranchOutcome, StepResult, evaluate_branches, execute_chunk
from jepa_shield.sim.labels import Contact, StepLabels
from jepa_shield.sim.registry import SimFamily
from jepa_shield.sim.robosuite_env import _apply, _capture
from jepa_shield.sim.suite import (
    LIBERO_SUITES,
    SUITES,
    EpisodeSpec,
    episodes,
    range_of,
    range_start,
)
from jepa_shield.types import ACTION_DIM, EE_ANGULAR, EE_LINEAR, GRIPPER, Observation

ROBOT_ROOT = "robot0_base"
MOUNT_PREFIX = "mount0_"
GRIP_SITE = "gripper0_grip_site"
ROBOT_TYPE = "robosuite_panda"  # robosuite's Panda spec; the LIBERO mount is not in it yet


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
        self._intended_body = np.isin(root, interest)  # [nbody]
        self._object_body = interest[0]
        self._site = m.site(GRIP_SITE).id
        self._cam_id = m.camera(self.cfg.camera).id
        fingers = [j for j in range(m.njnt) if m.joint(j).name.startswith("gripper0_")]
        self._finger_qpos = np.array([m.jnt_qposadr[j] for j in fingers])
        self._finger_range = m.jnt_range[fingers]  # [F, 2]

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
        k = ep.index - range_start(range_of(ep.index))
        if k >= len(self.init_states):
            raise ValueError(f"episode index {ep.index}: the task ships {len(self.init_states)} "
                             f"initial states, this is state {k} of range {range_of(ep.index)!r}")
        self.env.reset()
        self._wrapper.set_init_state(self.init_states[k])
        self._episode = ep
        self._t = 0
        self._success_ever = self._collided_ever = False
        success = bool(self.env._check_success())
        self._last_labels = StepLabels(False, float(success), False, success)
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

    def step(self, action: np.ndarray, render: bool | None = None) -> StepResult:
        """One control step (LIBERO's policy step) with the shared-layout action [A]."""
        if self._episode is None:
            raise RuntimeError("reset() before step()")
        native = self.to_native(action)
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
        success = bool(env._check_success())
        collision = self._collision(contacts)
        self._t += 1
        self._success_ever |= success
        self._collided_ever |= collision
        labels = StepLabels(collision, float(success), False, success)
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
            collided_ever=self._collided_ever, last_labels=self._last_labels)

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
