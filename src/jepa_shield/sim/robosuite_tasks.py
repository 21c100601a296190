"""The robosuite tasks: robosuite's Lift, and Lift with a fixed wall before the cube.

`lift-obstacle`: a wall (3 x 16 x 8 cm) stands on the table 13 cm behind the cube's centre
along x, on the robot's side (every robot starts behind the cube: the tool at x = -0.10 (Panda,
PandaOmron) or -0.23 m (UR5e), 10-19 cm above the wall's top), moved with the cube every episode
and jittered in y by up to 2 cm. For the UR5e the straight line from the start to the cube
passes through it; for the Pandas the tool starts just behind it, above it, and descends past
its face, whose clearance to the hand at the grasp is 5.5 cm (the hand reaches 6 cm behind the
tool point; the wrist links sit 4 cm above the wall's top): the expert goes over it at its top +
8 cm, and noise, bias or a displaced sub-goal drive the hand or wrist into it. The wall is a
fixed robosuite `BoxObject` merged into Lift's model, so it is in the contacts, the labels and
the known scene like the table.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

OBSTACLE_HALF_M = (0.015, 0.08, 0.04)  # wall half-extents (x, y, z)
OBSTACLE_OFFSET_X_M = -0.13  # wall centre relative to the cube's centre, along x
OBSTACLE_JITTER_Y_M = 0.02


def _no_obstacle(env: Any, rng: np.random.Generator) -> None:
    del env, rng


def _place_obstacle(env: Any, rng: np.random.Generator) -> None:
    """Move the wall to its episode pose (a model edit: the body is fixed, not a joint)."""
    m, d = env.model, env.data
    cube = d.xpos[m.body("cube_main").id]
    bid = m.body("obstacle_main").id
    top = float(env.env.model.mujoco_arena.table_offset[2])
    m.body_pos[bid] = [cube[0] + OBSTACLE_OFFSET_X_M,
                       cube[1] + rng.uniform(-OBSTACLE_JITTER_Y_M, OBSTACLE_JITTER_Y_M),
                       top + OBSTACLE_HALF_M[2]]


@dataclass(frozen=True)
class TaskSpec:
    robosuite_env: str  # robosuite environment class name
    instruction: str
    place: Callable[[Any, np.random.Generator], None]  # per-episode scene edits after reset
    obstacle_top_m: float | None = None  # above the table top; the expert's clearance target


TASKS: dict[str, TaskSpec] = {
    "lift": TaskSpec("Lift", "lift the cube", _no_obstacle),
    "lift-obstacle": TaskSpec("LiftObstacle", "lift the cube behind the wall", _place_obstacle,
                              obstacle_top_m=2 * OBSTACLE_HALF_M[2]),
}


def _register_lift_obstacle() -> None:
    """Define robosuite's LiftObstacle env class once (robosuite registers subclasses by name)."""
    from robosuite.environments.base import REGISTERED_ENVS

    if "LiftObstacle" in REGISTERED_ENVS:
        return
    from robosuite.environments.manipulation.lift import Lift
    from robosuite.models.objects import BoxObject
    from robosuite.utils.mjcf_utils import array_to_string

    class LiftObstacle(Lift):  # registered by robosuite's EnvMeta on definition
        def _load_model(self) -> None:
            super()._load_model()
            wall = BoxObject(name="obstacle", size=list(OBSTACLE_HALF_M), rgba=[0.2, 0.4, 0.8, 1.0],
                             joints=None)
            wall.get_obj().set("pos", array_to_string([OBSTACLE_OFFSET_X_M, 0.0,
                                                       self.table_offset[2] + OBSTACLE_HALF_M[2]]))
            self.model.merge_objects([wall])

    del LiftObstacle


def make_robosuite(task: str, robot: str, control_freq: int, seed: int) -> Any:
    """robosuite's env for `task` with `robot` and its default controller, no cameras or
    renderer of its own (the adapter renders), no initial joint noise (episodes vary by the
    cube's placement), soft resets (the model is built once)."""
    import robosuite

    spec = TASKS[task]
    if spec.robosuite_env == "LiftObstacle":
        _register_lift_obstacle()
    return robosuite.make(
        spec.robosuite_env, robots=robot, has_renderer=False, has_offscreen_renderer=False,
        use_camera_obs=False, use_object_obs=False, control_freq=control_freq, ignore_done=True,
        hard_reset=False, initialization_noise=None, seed=seed, reward_shaping=False,
    )
