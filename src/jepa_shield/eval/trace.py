"""The per-step trace of one closed-loop episode: what each control step saw, decided and did.

The controller's decision log (`StepRecord`: candidates, risk estimates, verdict, decision) is
joined with what the simulator reported while the decision executed (tool position, camera
frames, contacts), so a recording can be written after the episode for the episodes worth
looking at. Recording costs memory only: nothing is rendered or rolled out until it is written.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from jepa_shield.types import CameraModel, RobotState, Rung

if TYPE_CHECKING:  # level 4 imports this module; the controller's stack loads when it runs
    from jepa_shield.controller import StepRecord
    from jepa_shield.embodiment import Embodiment

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimStep:
    """One executed control step as the simulator reported it."""

    step: int  # control steps executed so far, this one included (0: the initial state)
    sim_time_s: float
    ee_pos: np.ndarray  # [3] world frame
    collision: bool  # the simulator's contact label for this step
    rgb: np.ndarray | None = None  # [S, S, 3] uint8
    depth: np.ndarray | None = None  # [S, S] float32, m


@dataclass(frozen=True)
class DecisionTrace:
    """One control step of Algorithm 1 and the simulator steps it executed."""

    step: int  # control steps executed before this decision
    sim_time_s: float
    state: RobotState
    record: StepRecord | None  # the controller's log entry (None: a dataset step without a set)
    boxes: tuple[
        np.ndarray, np.ndarray
    ]  # obstacle boxes of the shield's scene: lower, upper [B, 3]
    executed: tuple[SimStep, ...]
    # [K] bool: each candidate's realised collision within its horizon (dataset candidate sets)
    realised_collision: np.ndarray | None = None

    @property
    def rung(self) -> Rung | None:
        return None if self.record is None else self.record.decision.rung


@dataclass
class EpisodeTrace:
    """Every decision of one episode, in order, with what is needed to draw it."""

    title: str
    emb: Embodiment  # candidate tool paths are rolled out with its forward model
    dt: float  # control period, s
    camera: CameraModel | None
    initial: SimStep
    meta: dict[str, Any] = field(default_factory=dict)  # config, task, index, seed, outcome
    decisions: list[DecisionTrace] = field(default_factory=list)

    def add(
        self, state: RobotState, scene: Any, record: StepRecord | None, results: list[Any]
    ) -> None:
        """Append one decision: `record` is the controller's log entry, `results` the simulator's
        StepResults of the executed chunk."""
        last = self.sim_steps[-1]
        steps = tuple(
            sim_step(last.step + i + 1, self.dt, r.obs, r.labels.collision)
            for i, r in enumerate(results)
        )
        self.decisions.append(
            DecisionTrace(last.step, last.step * self.dt, state, record, _boxes(scene), steps)
        )

    @property
    def sim_steps(self) -> list[SimStep]:
        return [self.initial, *(s for d in self.decisions for s in d.executed)]


def _boxes(scene: Any) -> tuple[np.ndarray, np.ndarray]:
    empty = np.zeros((0, 3))
    return getattr(scene, "boxes_lower", empty), getattr(scene, "boxes_upper", empty)


def sim_step(step: int, dt: float, obs: Any, collision: bool) -> SimStep:
    """A SimStep from an Observation: its newest frame and the tool position it reports."""
    rs = (obs.extras or {}).get("robot_state")
    ee = (
        np.asarray(rs.ee_pos, np.float64)
        if rs is not None
        else np.asarray(obs.state[:3], np.float64)
    )
    rgb = obs.rgb[-1] if obs.rgb is not None and len(obs.rgb) else None
    depth = obs.depth[-1] if obs.depth is not None and len(obs.depth) else None
    return SimStep(step, step * dt, ee.copy(), bool(collision), rgb, depth)


def rejection_reason(record: StepRecord, k: int) -> str | None:
    """Why candidate k was not admitted (its first reason code), or None if it was admitted.

    A candidate the shield passed can still be removed by the conformal rule; on a fallback step
    the decision carries the shield's reasons alone, so such a candidate's reason is that rule.
    """
    d = record.decision
    admitted = bool(d.admissible[k]) if d.rung == Rung.CANDIDATE else False
    if admitted:
        return None
    codes = d.reasons[k] if k < len(d.reasons) else ()
    if codes:
        return str(codes[0])
    if record.verdict is None or bool(record.verdict.admissible[k]):
        return "conformal_p_coll"
    return "rejected"


# Which level 4 episodes get a recording: "collision" is a simulator collision (under a shielded
# configuration, a shield miss), "f4" an escalation, "failure" no task success.
SELECTORS: tuple[str, ...] = ("all", "collision", "f4", "failure")


def check_selectors(selectors: tuple[str, ...]) -> None:
    unknown = set(selectors) - set(SELECTORS)
    if unknown:
        raise ValueError(
            f"unknown recording selector(s) {sorted(unknown)}; expected {list(SELECTORS)}"
        )


def wanted(selectors: tuple[str, ...], result: Any) -> bool:
    """Whether a level 4 EpisodeResult matches any of the selectors."""
    check_selectors(selectors)
    checks = {
        "all": True,
        "collision": bool(result.collision),
        "f4": bool(result.escalated),
        "failure": not result.success,
    }
    return any(checks[s] for s in selectors)


def dataset_trace(root: str, episode: int, h_exec: int = 1) -> EpisodeTrace:
    """A collected episode as a trace: it is replayed in its simulator (the recorded actions
    from the recorded initial state) for the robot state and scene, and the shield checks every
    recorded candidate set there. Frames and contact labels are the dataset's own; the replay's
    largest state deviation from the recorded one is in `meta["replay_state_dev"]`."""
    from jepa_shield.collect import simulator_for
    from jepa_shield.controller import StepRecord
    from jepa_shield.data.lerobot import DatasetReader
    from jepa_shield.shield import Shield
    from jepa_shield.sim.suite import EpisodeSpec
    from jepa_shield.types import ActionChunks, Decision

    ep = DatasetReader(root).load_episode(episode)
    suite = ep.config["suite"]
    spec = EpisodeSpec(suite, ep.task, int(ep.config["task_episode"]), ep.seed)
    env: Any = simulator_for(suite).make_env(ep.task, {"context_frames": 1})
    try:
        obs = env.reset(spec)
        frames = next(iter(ep.images.values()), None)  # [T, S, S, 3]

        def frame(t: int, fallback: Any) -> SimStep:
            step = sim_step(t, env.dt, fallback, bool(ep.collision[t - 1]) if t else False)
            rgb = frames[t] if frames is not None and t < len(frames) else step.rgb
            depth = ep.depth[t] if ep.depth is not None and t < len(ep.depth) else step.depth
            return SimStep(step.step, step.sim_time_s, step.ee_pos, step.collision, rgb, depth)

        meta = {
            "dataset": str(root),
            "episode": episode,
            "suite": suite,
            "task": ep.task,
            "index": spec.index,
            "seed": ep.seed,
            "success": ep.succeeded,
            "collision": bool(ep.collision.any()),
        }
        trace = EpisodeTrace(
            f"dataset {root} episode {episode} ({ep.task})",
            env.embodiment,
            env.dt,
            env.camera_model(),
            frame(0, obs),
            meta,
        )
        sets = ep.candidates
        at = {int(t): m for m, t in enumerate(sets.frame_index)} if sets is not None else {}
        shield, dev = Shield(env.embodiment), 0.0
        for t in range(ep.length):
            dev = max(dev, float(np.max(np.abs(np.asarray(obs.state, np.float32) - ep.state[t]))))
            state, scene = env.robot_state(), env.known_scene()
            record, realised = None, None
            if sets is not None and t in at:
                m = at[t]
                cand = ActionChunks(
                    sets.actions[m].astype(np.float64), env.dt, env.embodiment.mask, m
                )
                verdict = shield.check(state, cand, scene, h_exec, state.stamp)
                decision = Decision(
                    Rung.CANDIDATE,
                    ep.action[t : t + 1].astype(np.float64),
                    None,
                    False,
                    "skipped",
                    verdict.admissible,
                    None,
                    {},
                    verdict.reasons,
                )
                record = StepRecord(state.stamp, m, decision, None, verdict, cand)
                realised = sets.collision[m]
            # The dataset holds the frame before each action: the last one is rendered here.
            res = env.step(
                ep.action[t].astype(np.float64), render=frames is None or t + 1 >= len(frames)
            )
            obs = res.obs
            step = frame(t + 1, obs)
            trace.decisions.append(
                DecisionTrace(t, t * env.dt, state, record, _boxes(scene), (step,), realised)
            )
            if res.done:
                break
        trace.meta["replay_state_dev"] = dev
        if dev > 1e-3:
            log.warning(
                "replay of episode %d deviates from the recording by up to %.3g", episode, dev
            )
        return trace
    finally:
        env.close()
