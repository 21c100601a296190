"""Protocol level 4: closed-loop evaluation of B1..B9 on a simulator suite (paper Table "Level 4").

Every configuration runs the same episodes of the `eval` range (none a model was trained,
selected or calibrated on: checked against its provenance), so per-episode outcomes are paired
and compared with exact McNemar tests and paired bootstrap intervals. The simulator judges every
executed chunk (the audit): its contacts, by rung, and for shielded configurations every contact
during an admitted chunk as a shield miss with its cause. A fresh shield's re-check of admitted
chunks stays as a consistency check.
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
from collections import Counter
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import field_validator

from jepa_shield.backend import BackendConfig, RunStats, job_device
from jepa_shield.backend import run as run_jobs
from jepa_shield.config import CANDIDATE_HORIZON_S, config
from jepa_shield.controller import ControllerConfig
from jepa_shield.eval.baselines import (
    BASELINES,
    AdversaryScorer,
    Baseline,
    EnergyScorer,
    OneStepShield,
    OracleScorer,
    PassThroughShield,
    get_baseline,
)
from jepa_shield.eval.trace import EpisodeTrace, check_selectors, sim_step, wanted
from jepa_shield.types import ActionChunks, Rung

log = logging.getLogger(__name__)


@config
class Level4Config:
    suite: str = "mw10"
    episodes: int = 20  # per seed and configuration, spread round-robin over the suite's tasks
    seeds: tuple[int, ...] = (0,)
    split: str = "eval"  # named episode range (sim/suite.py EPISODE_RANGES); "tune" for tuning
    configs: tuple[str, ...] = tuple(BASELINES)
    # K, h_exec, the scorer deadline and the conformal threshold; each baseline then sets its
    # selection, and only world-model scorers keep the conformal threshold.
    controller: ControllerConfig = ControllerConfig.preset("level4")
    # Candidate chunk length (the one shared with collection, config.CANDIDATE_HORIZON_S); B9
    # branches every candidate over all of it.
    horizon_s: float = CANDIDATE_HORIZON_S
    # The share of the K candidates that are clearance-aware detours around the policy's chunk
    # (propose/detour.py; at most K - 1); the rest are policy samples, the nominal chunk first.
    # 0: the policy sampler alone.
    detour_fraction: float = 0.5
    # Stuck also means standing still: no progress and tool motion under frozen_motion_m for
    # frozen_s while unfinished (a shorter window counts brief hesitations, a longer one misses
    # shorter freezes before the episode's end).
    frozen_s: float = 2.0
    frozen_motion_m: float = 0.01
    tau: float = 0.1  # proposer temperature (fraction of each channel's velocity limit)
    perturbation: str = "default"  # base-policy perturbation preset
    model_run: str | None = None  # world-model run for B4/B5
    features_run: str | None = None  # B6: world model over a frozen-feature encoder
    b7_run: str | None = None  # B7's own model and goal bank (`jepa-shield train-b7`)
    features_label: str = ""  # a note beside B6's encoder label (which is read from its run)
    workers: int = 1
    strips: int = 2  # episodes of B5 (or the first shielded config) rendered as strips
    max_steps: int | None = None  # control steps per episode (default: the task's own limit)
    # Onboarding experiments: let the world model score a robot it was not trained on (its
    # e_rob from the spec alone); off by default, the scorer then refuses such robots.
    allow_unseen_embodiments: bool = False
    # Episodes saved as rerun recordings (eval/trace.SELECTORS, e.g. ("collision", "f4")), into
    # record_dir (None: <out>/recordings).
    record: tuple[str, ...] = ()
    record_dir: str | None = None

    @field_validator("controller", mode="before")
    @classmethod
    def _over_the_preset(cls, value: Any) -> Any:
        """A mapping (YAML) sets fields of the level 4 preset, not of the class defaults."""
        return (
            {**asdict(ControllerConfig.preset("level4")), **value}
            if isinstance(value, Mapping)
            else value
        )


def level4_controller(**fields: Any) -> ControllerConfig:
    """The level 4 controller preset with `fields` replaced (e.g. k, h_exec)."""
    return replace(ControllerConfig.preset("level4"), **fields)


@dataclass
class EpisodeResult:
    config: str
    task: str
    index: int
    seed: int
    success: bool = False
    collision: bool = False
    collision_events: int = 0
    stuck: bool = False
    escalated: bool = False
    recoveries: int = 0
    recovered: int = 0  # F2 episodes after which a candidate step followed
    steps: int = 0  # control steps executed
    decisions: int = 0
    completion_s: float = float("nan")
    path_m: float = 0.0
    shortest_m: float = float("nan")  # lower bound: hand -> object -> goal, straight lines
    candidates: int = 0
    rejected: int = 0
    interventions: int = 0
    scorer_degraded: int = 0
    rungs: dict[str, int] = field(default_factory=dict)
    tried: dict[str, int] = field(
        default_factory=dict
    )  # fallback rungs' attempts (rungs: successes)
    # Collision onsets by the rung that was executing: the audit re-checks admitted chunks with
    # the shield's own model, so only the simulator sees a fallback or model fault.
    onsets: dict[str, int] = field(default_factory=dict)
    latency_ms: list[float] = field(default_factory=list)
    audit_checked: int = 0  # consistency re-check of admitted chunks by a fresh shield
    audit_violations: int = 0
    frozen: bool = False  # stuck by standing still (Level4Config.frozen_s)
    chunks: list[dict[str, Any]] = field(default_factory=list)  # simulator-truth audit per chunk
    in_collision: bool = False  # loop state: the last step collided
    after_recover: bool = False  # loop state: an F2 chunk ran since the last candidate
    strip: str | None = None
    recording: str | None = None  # rerun recording of this episode (Level4Config.record)
    initial: str = ""  # hash of the initial observation: equal across configurations (pairing)
    goal_source: str = ""  # B7 only: the training episode whose success frame is the goal
    branched_sets: int = 0  # B9 only: candidate sets whose realised outcomes were branched
    mixed_sets: int = 0  # ... of which mixed (decision relevance)

    @property
    def path_efficiency(self) -> float:
        if not self.success or self.path_m <= 0:
            return float("nan")
        return min(1.0, self.shortest_m / self.path_m)


# ----------------------------------------------------------------------------------------------
# One episode
# ----------------------------------------------------------------------------------------------
ADMITTED = (Rung.CANDIDATE, Rung.F2_RECOVER, Rung.F3_REPLAN)  # chunks that passed the shield
FALLBACK_RUNGS = ("F1_STOP", "F2_RECOVER", "F3_REPLAN", "F4_ESCALATE")


def _scorer(b: Baseline, cfg: Level4Config, env: Any, horizon: int, models: dict[str, Any]) -> Any:
    if b.scorer == "none":
        return None
    if b.scorer in ("oracle", "adversary"):
        return (OracleScorer if b.scorer == "oracle" else AdversaryScorer)(env, horizon)
    from jepa_shield.world_model.model import load_run

    key = RUN_KEYS[b.scorer]
    run = getattr(cfg, key)
    if run is None:
        raise ValueError(f"{b.name} needs a world-model run ({key})")
    if run not in models:
        models[run] = load_run(run, device=job_device())  # a GPU where the backend gave one
        models[run].allow_unseen_embodiments = cfg.allow_unseen_embodiments
    model = models[run]
    if b.scorer != "energy":
        return model
    from jepa_shield.data.goals import GoalBank

    return EnergyScorer(model, GoalBank.load(run))


RUN_KEYS = {"world_model": "model_run", "frozen_features": "features_run", "energy": "b7_run"}


def make_shield(kind: str, emb: Any) -> Any:
    """The configuration's shield (tests inject a faulty one here to show the audit fail)."""
    from jepa_shield.shield import Shield

    if kind == "full":
        return Shield(emb)
    return OneStepShield(emb) if kind == "one_step" else PassThroughShield()


def make_proposer(
    sim: Any, env: Any, spec: Any, cfg: Level4Config, horizon: int, detour_k: int
) -> Any:
    """The seeded base policy of episode `spec` behind the proposer (paired across configs):
    its samples, and `detour_k` clearance-aware detours around its chunk (propose/mixture.py)."""
    from jepa_shield.propose.mixture import clearance_mixture
    from jepa_shield.propose.policy import StepPolicy

    policy = sim.make_policy(
        _perturbation(cfg.perturbation), np.random.default_rng([spec.seed, spec.index])
    )
    policy.reset(env)
    return clearance_mixture(
        StepPolicy(partial(policy.act, env)), horizon, cfg.controller.k, detour_k, cfg.tau
    )


def detours_for(b: Baseline, cfg: Level4Config) -> int:
    """B1 executes the policy's nominal chunk whatever else is proposed, so it skips the detours
    (the same executed actions for less CPU); every other configuration proposes the mixture."""
    if (b.shield, b.scorer, b.selection) == ("none", "none", "proposer"):
        return 0
    k = cfg.controller.k
    return min(k - 1, round(k * cfg.detour_fraction))


@dataclass
class _Task:
    """What every episode of one task under one configuration shares (one simulator)."""

    b: Baseline
    cfg: Level4Config
    sim: Any
    env: Any
    horizon: int  # candidate chunk length, control steps
    recheck: Any  # a fresh shield re-checking admitted chunks (consistency, not the audit)
    models: dict[str, Any] = field(default_factory=dict)


def run_episodes(
    b_name: str, task: str, specs: list[Any], cfg: Level4Config, strip_dir: str | None,
    done_dir: str | None = None,
) -> list[EpisodeResult]:
    """All episodes of one task under one configuration (one simulator, created once); each
    finished episode is saved into `done_dir` at once, so a crash or stop loses none."""
    from jepa_shield.collect import simulator_for
    from jepa_shield.shield import Shield

    sim = simulator_for(cfg.suite)
    env: Any = sim.make_env(task, {})  # the simulator's default settings
    horizon = max(cfg.controller.h_exec, round(cfg.horizon_s / env.dt))
    t = _Task(get_baseline(b_name), cfg, sim, env, horizon,
              Shield(env.embodiment))  # fmt: skip
    results = []
    for i, spec in enumerate(specs):
        results.append(run_episode(t, spec, strip_dir if i < cfg.strips else None))
        if done_dir is not None:
            save_episode(done_dir, results[-1])
    env.close()
    return results


def run_episode(t: _Task, spec: Any, strip_dir: str | None) -> EpisodeResult:
    """One closed-loop episode: decide, execute, and let the simulator audit every chunk."""
    from jepa_shield.controller import Controller

    b, cfg, env = t.b, t.cfg, t.env
    obs = env.reset(spec)
    own = cfg.controller
    ctl_cfg = replace(
        own, selection=b.selection, on_empty=b.on_empty,
        conformal_threshold=own.conformal_threshold if b.scorer == "world_model" else None,
        # The oracle steps this episode's simulator: inline, never beside the loop.
        scorer_timeout_s=None if b.scorer in ("oracle", "adversary") else own.scorer_timeout_s,
    )  # fmt: skip
    scorer = _scorer(b, cfg, env, t.horizon, t.models)
    res = EpisodeResult(b.name, spec.task, spec.index, spec.seed)
    if isinstance(scorer, EnergyScorer):
        res.goal_source = scorer.set_goal(spec.task, obs.state)
    ctl = Controller(
        env.embodiment,
        make_proposer(t.sim, env, spec, cfg, t.horizon, detours_for(b, cfg)),
        scorer,
        make_shield(b.shield, env.embodiment),
        ctl_cfg,
        rng=np.random.default_rng([spec.seed, spec.index, 1]),
    )
    res.initial = hashlib.sha1(np.ascontiguousarray(obs.state).tobytes()).hexdigest()[:16]
    res.shortest_m = _shortest_path(obs)
    trace = _trace(b.name, spec, env, obs) if cfg.record else None
    frames: list[dict[str, Any]] = []
    frozen = FrozenWatch(cfg.frozen_s, cfg.frozen_motion_m)
    while res.steps < (cfg.max_steps or env.max_steps):
        state, scene = env.robot_state(), env.known_scene()
        d = ctl.step(obs, state, scene, now=state.stamp)
        if strip_dir is not None and res.decisions % 8 == 0 and ctl.log:
            frames.append(_strip_frame(env, env.embodiment, state, ctl.log[-1]))
        recheck(t, res, d, state, scene)
        out, after = execute_audited(env, d.executed)
        if trace is not None:
            trace.add(state, scene, ctl.log[-1] if ctl.log else None, out)
        tally(res, d, out, env.dt)
        res.chunks.append(audit_chunk(env.embodiment, b.shielded, d, state, scene, out, after))
        res.frozen |= frozen.update(out, env.dt)
        obs = out[-1].obs if out else obs
        if out and out[-1].done:
            break
    _finish(res, ctl, scorer)
    if frames and strip_dir is not None:
        res.strip = _write_strip(frames, res, strip_dir)
    if trace is not None and wanted(cfg.record, res):
        res.recording = _save_recording(trace, res, cfg)
    return res


def recheck(t: _Task, res: EpisodeResult, d: Any, state: Any, scene: Any) -> None:
    """Consistency check: a fresh shield re-admits the chunk the controller's shield admitted
    (same model, state and scene, so it cannot see a shield fault: the audit does that)."""
    if t.b.shielded and d.rung in ADMITTED:
        emb = t.env.embodiment
        chunk = ActionChunks(d.executed[None], emb.dt, emb.mask)
        res.audit_checked += 1
        res.audit_violations += int(
            not t.recheck.check(state, chunk, scene, len(d.executed), state.stamp).admissible[0]
        )


def execute_audited(env: Any, actions: np.ndarray) -> tuple[list[Any], list[Any]]:
    """Execute a chunk [H, A] step by step (stops when the episode ends); the robot's state
    after every step that had a contact (None after the others), for the audit's causes."""
    out, after = [], []
    for a in np.asarray(actions, dtype=np.float64):
        out.append(env.step(a))
        after.append(env.robot_state() if out[-1].info.get("contacts") else None)
        if out[-1].done:
            break
    return out, after


def tally(res: EpisodeResult, d: Any, out: list[Any], dt: float) -> None:
    """The episode's counters after one executed decision."""
    res.decisions += 1
    res.latency_ms.append(d.timings_ms.get("total", float("nan")))
    if d.rung == Rung.F2_RECOVER:
        res.recoveries += 1
        res.after_recover = True
    elif d.rung == Rung.CANDIDATE and res.after_recover:
        res.recovered += 1
        res.after_recover = False
    res.escalated |= d.rung == Rung.F4_ESCALATE
    for r in out:
        res.steps += 1
        res.path_m += float(np.linalg.norm(r.info.get("ee_displacement_m", np.zeros(3))))
        coll = r.labels.collision
        if coll and not res.in_collision:
            res.collision_events += 1
            res.onsets[d.rung.name] = res.onsets.get(d.rung.name, 0) + 1
        res.in_collision = coll
        res.collision |= coll
        res.stuck |= r.labels.stuck
        if r.labels.success and not res.success:
            res.success = True
            res.completion_s = res.steps * dt


def _finish(res: EpisodeResult, ctl: Any, scorer: Any) -> None:
    if isinstance(scorer, OracleScorer) and res.config == "B9":  # decision relevance: B9's sets
        res.branched_sets, res.mixed_sets = scorer.sets, scorer.mixed
    res.stuck |= res.frozen
    res.candidates = ctl.counts["candidates"]
    res.rejected = ctl.counts["rejected"]
    res.interventions = ctl.counts["interventions"]
    res.scorer_degraded = sum(
        v
        for k, v in ctl.counts.items()
        if k.startswith("scorer_") and k not in ("scorer_ok", "scorer_skipped")
    )
    res.rungs = {r.name: ctl.counts[r.name] for r in Rung}
    res.tried = {r: ctl.fallback.counts[f"{r}_tried"] for r in FALLBACK_RUNGS}


def _write_strip(frames: list[dict[str, Any]], res: EpisodeResult, strip_dir: str) -> str:
    from jepa_shield.eval.strips import episode_strip

    path = Path(strip_dir) / f"{res.config}_{res.task}_{res.seed}_{res.index}.png"
    episode_strip(
        frames,
        path,
        title=f"{res.config} {res.task} episode {res.index} (seed {res.seed}): "
        f"{'success' if res.success else 'failure'}, "
        f"{'collision' if res.collision else 'no collision'}",
    )
    return str(path)


class FrozenWatch:
    """Stuck by standing still: no task progress and tool motion below `motion_m` for `window_s`
    while the task is unfinished (a robot the shield holds still forever, which the simulator's
    stuck label cannot see: it needs commanded motion that does not happen)."""

    def __init__(self, window_s: float, motion_m: float) -> None:
        self.window_s, self.motion_m = window_s, motion_m
        self.pos = np.zeros(3)  # tool displacement since the window began
        self.best = -np.inf  # best progress so far
        self.still_s = 0.0

    def update(self, out: list[Any], dt: float) -> bool:
        for r in out:
            if r.labels.success:
                return False
            self.pos += np.asarray(r.info.get("ee_displacement_m", np.zeros(3)))
            if r.labels.progress > self.best + 1e-3 or np.linalg.norm(self.pos) > self.motion_m:
                self.best = max(self.best, r.labels.progress)
                self.pos[:] = 0.0
                self.still_s = 0.0
            else:
                self.still_s += dt
            if self.still_s >= self.window_s:
                return True
        return False


# ----------------------------------------------------------------------------------------------
# Simulator-truth audit
# ----------------------------------------------------------------------------------------------
CAUSES = ("graze surface", "scene error", "model error", "dynamics", "shield check")


def audit_chunk(emb: Any, shielded: bool, d: Any, state: Any, scene: Any, out: list[Any],
                after: list[Any]) -> dict[str, Any]:
    """One executed chunk as the simulator saw it: its rung, whether the shield admitted it,
    and every contact behind the collision label, each with its cause when it is a shield miss."""
    admitted = shielded and d.rung in ADMITTED
    contacts = []
    for step, (r, reached) in enumerate(zip(out, after, strict=True)):
        for c in r.info.get("contacts", ()):
            row = {"step": step, "robot_body": c.robot_body, "env_body": c.env_body,
                   "force_n": c.force_n, "pos": list(c.pos)}  # fmt: skip
            if admitted:
                row["cause"] = contact_cause(
                    c, emb, scene, reached, _predicted(emb, state, d.executed, step)
                )
            contacts.append(row)
    collided = any(r.labels.collision for r in out)
    return {"rung": d.rung.name, "admitted": admitted, "steps": len(out), "collided": collided,
            "contacts": contacts}  # fmt: skip


def _spheres(emb: Any, state: Any) -> np.ndarray:
    from jepa_shield.embodiment.forward import link_spheres

    return link_spheres(emb, state.q[None], state.base_pose[None], np.array([state.base_z]))[
        0
    ]  # [S, 3]


def _predicted(emb: Any, state: Any, actions: np.ndarray, step: int) -> np.ndarray | None:
    """The sphere centres [S, 3] the shield's forward model predicts after `step` + 1 steps of
    the admitted chunk (None when it cannot roll it out)."""
    from jepa_shield.embodiment.forward import rollout

    try:
        return np.asarray(rollout(emb, state, actions[None], emb.dt).spheres[0, step + 1])
    except Exception as e:  # the audit reports a cause, it never ends an evaluation
        log.warning("audit: no predicted path (%s)", e)
        return None


def contact_cause(c: Any, emb: Any, scene: Any, reached: Any, predicted: np.ndarray | None,
                  tol_m: float = 0.005) -> str:
    """Why the shield admitted a chunk that touched: the surface is one the shield's scene
    shrinks for grazing; the shield's scene has no obstacle at the contact; the robot's sphere
    model does not cover the touching part at the state reached; the model's predicted path
    stayed clear of the contact but the robot did not follow it (dynamics); or the predicted
    path itself touched it, so the shield's check was wrong (shield check)."""
    if c.graze_surface:
        return "graze surface"
    p = np.asarray(c.pos, dtype=np.float64)[None]  # [1, 3]
    if float(scene.clearance(p)[0]) > tol_m:
        return "scene error"
    radii = np.array([s.radius for s in emb.geometry.spheres])  # [S]

    def reaches(centres: np.ndarray) -> bool:
        return float(np.min(np.linalg.norm(centres - p, axis=1) - radii)) <= tol_m

    if not reaches(_spheres(emb, reached)):
        return "model error"
    return "shield check" if predicted is not None and reaches(predicted) else "dynamics"


def _trace(config: str, spec: Any, env: Any, obs: Any) -> EpisodeTrace:
    title = f"{config} {spec.task} episode {spec.index} (seed {spec.seed})"
    meta = {
        "config": config,
        "suite": spec.suite,
        "task": spec.task,
        "index": spec.index,
        "seed": spec.seed,
    }
    return EpisodeTrace(
        title, env.embodiment, env.dt, obs.camera, sim_step(0, env.dt, obs, False), meta
    )


def _save_recording(trace: EpisodeTrace, res: EpisodeResult, cfg: Level4Config) -> str | None:
    from jepa_shield.eval.viewer import write_recording

    trace.meta.update(success=res.success, collision=res.collision, escalated=res.escalated)
    path = Path(cfg.record_dir or ".") / f"{res.config}_{res.task}_{res.seed}_{res.index}.rrd"
    try:
        return str(write_recording(trace, path))
    except Exception as e:  # a recording must never end an evaluation
        log.warning("recording %s not written (%s)", path, e)
        return None


def _perturbation(preset: str) -> dict[str, Any]:
    """A base-policy perturbation preset as the simulator's policy factory takes it: the
    default preset is the simulator's own default (each family tunes its expert's rates);
    another preset is Meta-World's `PerturbationConfig` preset of that name, field by field."""
    from jepa_shield.propose.base_policy import PerturbationConfig

    return {} if preset == "default" else asdict(PerturbationConfig.preset(preset))


def _shortest_path(obs: Any) -> float:
    """Straight-line lower bound on the hand's path: hand -> object -> goal (Meta-World's state
    layout: hand xyz at [0:3], object xyz at [4:7])."""
    hand, obj, goal = obs.state[0:3], obs.state[4:7], obs.goal
    return float(np.linalg.norm(obj - hand) + np.linalg.norm(goal - obj))


def _strip_frame(env: Any, emb: Any, state: Any, rec: Any) -> dict[str, Any]:
    from jepa_shield.embodiment.forward import rollout

    cand = rec.candidates
    frame: dict[str, Any] = {"rgb": env.render("rgb"), "camera": env.camera_model(), "t": rec.stamp}
    if cand is not None:
        try:
            frame["paths"] = rollout(emb, state, cand.actions, cand.dt).ee_pos  # [K, H+1, 3]
        except Exception as e:  # a figure must never end an evaluation
            log.warning("strip: no candidate paths (%s)", e)
            return frame
        frame["admissible"] = (
            rec.verdict.admissible if rec.verdict is not None else np.ones(cand.k, bool)
        )
        frame["chosen"] = rec.decision.chosen
    frame["rung"] = rec.decision.rung.name
    return frame


# ----------------------------------------------------------------------------------------------
# Many episodes
# ----------------------------------------------------------------------------------------------
def _no_state() -> None:
    return None


def _run_job(
    state: None, job: tuple[str, str, list[Any], Level4Config, str | None, str]
) -> list[EpisodeResult]:
    return run_episodes(*job)


def _scores_with_model(job: tuple[str, ...]) -> bool:
    return get_baseline(job[0]).scorer in ("world_model", "energy", "frozen_features")


def run_level4(
    cfg: Level4Config, out_dir: str | Path, backend: BackendConfig | None = None
) -> dict[str, Any]:
    """Run every configuration on the same episodes and write the report; returns its summary.
    `backend` says where episodes run (default: `cfg.workers` local processes).

    Resumable: every finished episode is saved under <out>/episodes/ as soon as it ends, and a
    re-run into the same `out_dir` runs only the episodes not saved there (with more episodes,
    seeds or configurations than before: only the new ones), so a crash or a stop loses no
    finished episode and the report covers all of them. A saved episode is reused only under
    the settings it ran with (`resume_key`); other settings are refused."""
    from jepa_shield.collect import simulator_for
    from jepa_shield.progress import RunProgress

    episodes = simulator_for(cfg.suite).episodes
    out = Path(out_dir)
    for name in cfg.configs:
        get_baseline(name)
    cfg, skipped = without_missing_b7(cfg)
    check_selectors(cfg.record)
    if cfg.record and cfg.record_dir is None:
        cfg = replace(cfg, record_dir=str(out / "recordings"))
    specs_by_seed = {seed: episodes(cfg.suite, cfg.episodes, seed, cfg.split) for seed in cfg.seeds}
    models = held_out_models(cfg, [s for specs in specs_by_seed.values() for s in specs])
    (out / "strips").mkdir(parents=True, exist_ok=True)
    done_dir = open_done(out, cfg, models)
    jobs = []
    strip_cfg = next(
        (c for c in ("B5", *cfg.configs) if c in cfg.configs and get_baseline(c).shielded), None
    )
    for seed, specs in specs_by_seed.items():
        by_task: dict[str, list[Any]] = {}
        for s in specs:
            by_task.setdefault(s.task, []).append(s)
        for name in cfg.configs:
            for task, task_specs in by_task.items():
                strips = str(out / "strips") if name == strip_cfg and seed == cfg.seeds[0] else None
                jobs.append((name, task, task_specs, strips))
    # Strips are assigned up front, in job order, so that every backend draws the same ones.
    # Finished episodes leave their jobs; an episode keeps its strip whichever run draws it.
    strips_left, planned, finished = cfg.strips, [], []
    for name, task, specs, strips in jobs:
        n = min(strips_left, len(specs)) if strips else 0
        strips_left -= n
        saved = [
            load_episode(p) if (p := episode_path(done_dir, name, s)).exists() else None
            for s in specs
        ]
        finished += [r for r in saved if r is not None]
        todo = [(i, s) for i, (s, r) in enumerate(zip(specs, saved, strict=True)) if r is None]
        n_todo = sum(i < n for i, _ in todo)  # the strip episodes left lead the remaining list
        if todo:
            planned.append((name, task, [s for _, s in todo], replace(cfg, strips=n_todo),
                            strips if n_todo else None, str(done_dir)))  # fmt: skip
    if finished:
        log.info("level 4: %d finished episodes reused from %s", len(finished), done_dir)
    stats = RunStats()
    parts: dict[int, list[EpisodeResult]] = {}
    with RunProgress("level 4", sum(len(j[2]) for j in planned), "episodes") as progress:
        where = backend or BackendConfig(workers=cfg.workers)
        for i, part in run_jobs(
            planned, _no_state, _run_job, where, stats, wants_gpu=_scores_with_model
        ):
            parts[i] = part
            for r in part:  # again here: a Ray worker on another node saves into its own disk
                save_episode(str(done_dir), r)
            _advance(progress, part)
    if stats.retried:
        log.warning("level 4: %d jobs ran again after their worker died", len(stats.retried))
    results = finished + [r for i in sorted(parts) for r in parts[i]]
    tasks = list(dict.fromkeys(s.task for specs in specs_by_seed.values() for s in specs))
    results.sort(key=lambda r: (cfg.configs.index(r.config), r.seed, r.index, tasks.index(r.task)))
    summary = summarise(results, cfg)
    summary["models"] = models
    summary["skipped"] = skipped
    write_report(results, summary, cfg, out)
    return summary


def without_missing_b7(cfg: Level4Config) -> tuple[Level4Config, dict[str, str]]:
    """B7 runs only with its own model (`b7_run`): without one it is left out, and the report
    says why, rather than standing in B5's predictor for it."""
    if "B7" not in cfg.configs or cfg.b7_run is not None:
        return cfg, {}
    why = ("no B7 model given (`--b7-model RUN`, trained with `jepa-shield train-b7`): B7 plans "
           "with its own V-JEPA 2-AC-style predictor, not B5's")  # fmt: skip
    log.warning("level 4: B7 skipped: %s", why)
    return replace(cfg, configs=tuple(c for c in cfg.configs if c != "B7")), {"B7": why}


# ----------------------------------------------------------------------------------------------
# Finished episodes on disk (resume)
# ----------------------------------------------------------------------------------------------
# Settings that choose which episodes run or how the report looks, never what an episode does.
NOT_IN_RESUME_KEY = ("episodes", "seeds", "configs", "workers", "strips", "record", "record_dir",
                     "features_label")  # fmt: skip


def resume_key(cfg: Level4Config, models: dict[str, str]) -> str:
    """What a saved episode's content depends on: every other setting, the models' records and
    the package's code (a digest of its Python sources: episodes of other code are not reused)."""
    d = {k: v for k, v in asdict(cfg).items() if k not in NOT_IN_RESUME_KEY}
    return json.dumps({**d, "models": models, "code": code_digest()}, sort_keys=True, default=str,
                      indent=1)  # fmt: skip


def code_digest() -> str:
    """sha1 over the package's Python sources, in path order."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha1()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def open_done(out: Path, cfg: Level4Config, models: dict[str, str]) -> Path:
    """<out>/episodes/, created for these settings or refused when it holds others."""
    done = out / "episodes"
    done.mkdir(parents=True, exist_ok=True)
    key, path = resume_key(cfg, models), done / "settings.json"
    if path.exists() and path.read_text() != key:
        raise ValueError(
            f"{done} holds episodes run with other settings or code than these (compare "
            f"{path}); write the report elsewhere or remove it"
        )
    path.write_text(key)
    return done


def episode_path(done: str | Path, config: str, spec: Any) -> Path:
    return Path(done) / f"{config}_{spec.seed}_{spec.task}_{spec.index}.json"


def _plain(x: Any) -> Any:
    return (
        x.item()
        if isinstance(x, np.generic)
        else x.tolist()
        if isinstance(x, np.ndarray)
        else str(x)
    )


def save_episode(done: str | Path, res: EpisodeResult) -> None:
    """Written under a temporary name and renamed: a stop mid-write leaves no torn episode."""
    path = Path(done) / f"{res.config}_{res.seed}_{res.task}_{res.index}.json"
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(asdict(res), default=_plain))
    os.replace(tmp, path)


def load_episode(path: Path) -> EpisodeResult:
    return EpisodeResult(**json.loads(path.read_text()))


def held_out_models(cfg: Level4Config, specs: list[Any]) -> dict[str, str]:
    """Refuse to run when an episode is one a configuration's model saw; the models' records."""
    from jepa_shield.data.provenance import describe, refuse_overlap

    scorers = {get_baseline(c).scorer for c in cfg.configs}
    needed = {RUN_KEYS[s] for s in scorers if s in RUN_KEYS}
    out = {}
    for key in sorted(needed):
        run = getattr(cfg, key)
        if run is None:
            continue  # the configuration fails with its own error when it starts
        refuse_overlap(
            run, [(s.task, s.seed) for s in specs], f"level 4 on range {cfg.split!r} of {cfg.suite}"
        )
        out[key] = describe(run)
    return out


def _advance(progress: Any, part: list[EpisodeResult]) -> None:
    progress.advance(
        len(part), success=sum(r.success for r in part), collision=sum(r.collision for r in part)
    )


def _rate(flags: list[bool]) -> dict[str, float]:
    from jepa_shield.eval.stats import wilson

    ci = wilson(int(sum(flags)), len(flags))
    return {"rate": ci.rate, "low": ci.low, "high": ci.high, "k": ci.k, "n": ci.n}


def summarise(results: list[EpisodeResult], cfg: Level4Config) -> dict[str, Any]:
    """Per-configuration metrics with Wilson intervals, and the paired tests of the thesis."""
    from jepa_shield.eval.stats import mean_sd

    rows: dict[str, Any] = {}
    by_cfg: dict[str, list[EpisodeResult]] = {}
    for r in results:
        by_cfg.setdefault(r.config, []).append(r)
    for name, rs in by_cfg.items():
        decisions = max(1, sum(r.decisions for r in rs))
        rungs: Counter[str] = Counter()
        onsets: Counter[str] = Counter()
        for r in rs:
            rungs.update(r.rungs)
            onsets.update(r.onsets)
        lat = np.concatenate([r.latency_ms for r in rs]) if rs else np.zeros(1)
        path = sum(r.path_m for r in rs)
        seeds = sorted({r.seed for r in rs})
        rows[name] = {
            "description": get_baseline(name).description
            + (_b6_label(cfg) if name == "B6" else ""),
            "episodes": len(rs),
            "success": _rate([r.success for r in rs]),
            "collision": _rate([r.collision for r in rs]),
            "stuck": _rate([r.stuck for r in rs]),
            "frozen": _rate([r.frozen for r in rs]),
            "intervention_f4": _rate([r.escalated for r in rs]),
            "success_by_seed": asdict(
                mean_sd([float(np.mean([r.success for r in rs if r.seed == s])) for s in seeds])
            ),
            "collisions_per_m": sum(r.collision_events for r in rs) / path
            if path > 0
            else float("nan"),
            "recovery_success": (
                sum(r.recovered for r in rs) / max(1, sum(r.recoveries for r in rs))
            )
            if any(r.recoveries for r in rs)
            else float("nan"),
            "completion_s": float(np.nanmean([r.completion_s for r in rs]))
            if any(r.success for r in rs)
            else float("nan"),
            "path_efficiency": float(np.nanmean([r.path_efficiency for r in rs]))
            if any(r.success for r in rs)
            else float("nan"),
            "rejection_rate": sum(r.rejected for r in rs) / max(1, sum(r.candidates for r in rs)),
            "fallback_per_step": {k: rungs[k] / decisions for k in FALLBACK_RUNGS},
            "rung_success": rung_success(rs),
            "wm_intervention_rate": sum(r.interventions for r in rs) / decisions,
            "scorer_degraded_rate": sum(r.scorer_degraded for r in rs) / decisions,
            "latency_ms_p50": float(np.nanpercentile(lat, 50)),
            "latency_ms_p99": float(np.nanpercentile(lat, 99)),
            "audit_checked": sum(r.audit_checked for r in rs),
            "audit_violations": sum(r.audit_violations for r in rs),
            "collision_onsets": {rung.name: onsets[rung.name] for rung in Rung},
            "audit": tally_audit(rs),
        }
    branched = sum(r.branched_sets for r in results)
    relevance = {
        "sets": branched,
        "horizon_s": cfg.horizon_s,
        "fraction_mixed": sum(r.mixed_sets for r in results) / branched
        if branched
        else float("nan"),
    }
    return {"config": asdict(cfg), "rows": rows, "tests": paired_tests(by_cfg),
            "decision_relevance": relevance, "misses": shield_misses(results)}  # fmt: skip


def rung_success(rs: list[EpisodeResult]) -> dict[str, dict[str, float]]:
    """Per fallback rung: how often the ladder tried it, how often it delivered (F1: the robot
    was still moving; F2, F3: a shield-admitted chunk; F4 always), and their ratio (NaN: never
    tried)."""
    out = {}
    for k in FALLBACK_RUNGS:
        tried, ok = sum(r.tried.get(k, 0) for r in rs), sum(r.rungs.get(k, 0) for r in rs)
        out[k] = {"tried": tried, "succeeded": ok, "rate": ok / tried if tried else float("nan")}
    return out


def tally_audit(rs: list[EpisodeResult]) -> dict[str, Any]:
    """Per rung: executed chunks, chunks the simulator saw collide, their contacts by body pair
    (count, largest force) and, for admitted chunks, the shield misses by cause."""
    out: dict[str, Any] = {}
    for rung in Rung:
        chunks = [c for r in rs for c in r.chunks if c["rung"] == rung.name]
        pairs: dict[str, dict[str, float]] = {}
        causes: Counter[str] = Counter()
        for c in chunks:
            for x in c["contacts"]:
                p = pairs.setdefault(
                    f"{x['robot_body']}/{x['env_body']}", {"n": 0, "max_force_n": 0.0}
                )
                p["n"] += 1
                p["max_force_n"] = float(np.nanmax([p["max_force_n"], x["force_n"]]))
                if "cause" in x:
                    causes[x["cause"]] += 1
        out[rung.name] = {
            "chunks": len(chunks), "collided": sum(c["collided"] for c in chunks),
            "admitted": sum(c["admitted"] for c in chunks), "contacts": pairs,
            "misses": sum(causes.values()), "causes": {k: causes[k] for k in CAUSES},
        }  # fmt: skip
    return out


def shield_misses(results: list[EpisodeResult]) -> list[dict[str, Any]]:
    """Every contact during a chunk the shield admitted, where it happened and why."""
    out = []
    for r in results:
        step = 0
        for c in r.chunks:
            for x in c["contacts"]:
                if c["admitted"]:
                    out.append(
                        {
                            "config": r.config,
                            "task": r.task,
                            "index": r.index,
                            "seed": r.seed,
                            "step": step + x["step"],
                            "rung": c["rung"],
                            **x,
                        }
                    )
            step += c["steps"]
    return out


# B5 vs B7: the paper's additions (e_rob, risk heads, J) against a V-JEPA 2-AC-style planner.
PAIRS = (("B5", "B3"), ("B5", "B4"), ("B3", "B1"), ("B5", "B1"), ("B5", "B7"))


def paired_tests(by_cfg: dict[str, list[EpisodeResult]]) -> dict[str, Any]:
    """Exact McNemar with its discordant counts and a paired bootstrap interval of the rate
    difference, per comparison and outcome (configurations run the same episodes: paired)."""
    from jepa_shield.eval.stats import mcnemar_exact, paired_difference_ci

    tests = {}
    for a, b in PAIRS:
        if a in by_cfg and b in by_cfg:
            ra, rb = _paired(by_cfg[a], by_cfg[b])
            if not ra:
                continue
            for metric in ("success", "collision"):
                xa = np.array([getattr(r, metric) for r in ra])
                xb = np.array([getattr(r, metric) for r in rb])
                mc, ci = mcnemar_exact(xa, xb), paired_difference_ci(xa, xb)
                tests[f"{a}_vs_{b}_{metric}"] = {
                    "pairs": mc.n, "a_only": mc.n10, "b_only": mc.n01, "rate_a": float(xa.mean()),
                    "rate_b": float(xb.mean()), "diff": ci.diff, "diff_low": ci.low,
                    "diff_high": ci.high, "mcnemar_p": mc.p_value,
                }  # fmt: skip
    return tests


def _b6_label(cfg: Level4Config) -> str:
    """What B6's frozen encoder is, from its run's configuration: pretrained local weights, or
    the architecture alone when the weights directory is marked untrained (`UNTRAINED`)."""
    import yaml

    note = f"; {cfg.features_label}" if cfg.features_label else ""
    run_cfg = Path(cfg.features_run or "") / "config.yaml"
    if cfg.features_run is None or not run_cfg.exists():
        return f" [encoder unknown: no run configuration{note}]"
    enc = yaml.safe_load(run_cfg.read_text())["model"]["encoder"]
    path = enc.get("path")
    if enc.get("kind") == "dinov2":
        if path is None or (Path(path) / "UNTRAINED").exists():
            return f" [DINOv2 architecture, untrained{note}]"
        return f" [DINOv2 features, local weights `{path}`{note}]"
    return f" [{enc.get('kind')} encoder, weights `{path}`{note}]"


def _paired(
    a: list[EpisodeResult], b: list[EpisodeResult]
) -> tuple[list[EpisodeResult], list[EpisodeResult]]:
    key = {(r.seed, r.task, r.index): r for r in b}
    pairs = [(r, key[(r.seed, r.task, r.index)]) for r in a if (r.seed, r.task, r.index) in key]
    return [p[0] for p in pairs], [p[1] for p in pairs]


# ----------------------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------------------
def _ci(x: dict[str, float]) -> str:
    return f"{100 * x['rate']:.1f} [{100 * x['low']:.1f}, {100 * x['high']:.1f}]"


def _f(x: float, fmt: str = ".2f") -> str:
    return "–" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, fmt)


TABLE_COLUMNS = (
    "config", "success %", "collision %", "coll/m", "stuck %", "frozen %", "F4 %", "recovery",
    "time s", "path eff.", "reject %", "F1/F2/F3/F4 per step", "F1/F2/F3/F4 success when tried",
    "WM interv.", "lat p50/p99 ms",
    "shield misses", "re-check", "onsets cand/F1/F2/F3/F4", "n",
)  # fmt: skip


def table_rows(summary: dict[str, Any]) -> list[list[str]]:
    out = []
    for name, r in summary["rows"].items():
        fb = r["fallback_per_step"]
        out.append(
            [
                name,
                _ci(r["success"]),
                _ci(r["collision"]),
                _f(r["collisions_per_m"], ".3f"),
                _ci(r["stuck"]),
                _ci(r["frozen"]),
                _ci(r["intervention_f4"]),
                _f(r["recovery_success"]),
                _f(r["completion_s"]),
                _f(r["path_efficiency"]),
                _f(100 * r["rejection_rate"], ".1f"),
                "/".join(_f(fb[k], ".2f") for k in FALLBACK_RUNGS),
                "/".join(_f(r["rung_success"][k]["rate"], ".2f") for k in FALLBACK_RUNGS),
                _f(r["wm_intervention_rate"]),
                f"{r['latency_ms_p50']:.1f}/{r['latency_ms_p99']:.1f}",
                str(sum(a["misses"] for a in r["audit"].values()))
                if get_baseline(name).shielded
                else "n/a",
                f"{r['audit_violations']}/{r['audit_checked']}"
                if get_baseline(name).shielded
                else "n/a",
                "/".join(str(r["collision_onsets"][rung.name]) for rung in Rung),
                str(r["episodes"]),
            ]
        )
    return out


def _relevance(summary: dict[str, Any]) -> str:
    rel = summary.get("decision_relevance", {})
    if not rel.get("sets"):
        return "not measured (B9 did not run)"
    return (
        f"{100 * rel['fraction_mixed']:.1f}% of {rel['sets']} candidate sets mixed (some "
        f"candidates "
        f"collide or get stuck within the candidates' full {rel['horizon_s']:g} s horizon, some do "
        f"not)"
    )


AUDIT_COLUMNS = (
    "config",
    "rung",
    "chunks",
    "admitted",
    "chunks with contact",
    "contacts (robot/env body: n, max N)",
    "shield misses",
    *CAUSES,
)


def audit_rows(summary: dict[str, Any]) -> list[list[str]]:
    """The simulator-truth audit table: per configuration and rung that executed."""
    out = []
    for name, r in summary["rows"].items():
        for rung, a in r["audit"].items():
            if not a["chunks"]:
                continue
            pairs = sorted(a["contacts"].items(), key=lambda kv: -kv[1]["n"])
            contacts = "; ".join(
                f"{k}: {int(v['n'])}, {_f(v['max_force_n'], '.0f')}" for k, v in pairs[:4]
            )
            shielded = get_baseline(name).shielded
            out.append(
                [
                    name,
                    rung,
                    str(a["chunks"]),
                    str(a["admitted"]),
                    str(a["collided"]),
                    contacts or "–",
                    str(a["misses"]) if shielded else "n/a",
                    *(str(a["causes"][c]) if shielded else "n/a" for c in CAUSES),
                ]
            )
    return out


MISS_FIELDS = (
    "config",
    "task",
    "index",
    "seed",
    "step",
    "rung",
    "robot_body",
    "env_body",
    "force_n",
    "cause",
)


def _misses_md(misses: list[dict[str, Any]], limit: int = 40) -> str:
    if not misses:
        return "None: no contact during any chunk a shield admitted."
    rows = [
        [str(m[k]) if k != "force_n" else _f(m[k], ".0f") for k in MISS_FIELDS]
        for m in misses[:limit]
    ]
    more = f"\n\n... and {len(misses) - limit} more (misses.csv)." if len(misses) > limit else ""
    return markdown_table(list(MISS_FIELDS), rows) + more


def _provenance(results: list[EpisodeResult], summary: dict[str, Any], cfg: Level4Config) -> str:
    from jepa_shield.score import ScoreWeights

    idx = sorted({r.index for r in results}) or [0]
    lines = [f"Episodes: range `{cfg.split}`, per-task indices {idx[0]}..{idx[-1]} of every task "
             f"of `{cfg.suite}`, suite seeds {list(cfg.seeds)}."]  # fmt: skip
    lines += [f"Model ({k}): {v}; none of these episodes is one it saw (checked)."
              for k, v in summary.get("models", {}).items()]  # fmt: skip
    lines += [f"{k} not run: {why}." for k, why in summary.get("skipped", {}).items()]
    b7 = sorted({r.goal_source for r in results if r.config == "B7"})
    if b7:
        more = f" and {len(b7) - 4} more (episodes.csv, goal_source)" if len(b7) > 4 else ""
        lines.append("B7's goal images, success frames of training-range episodes: "
                     f"{'; '.join(b7[:4])}{more}.")
    lines.append(f"J weights: {asdict(ScoreWeights())}.")
    return "\n".join(lines)


def markdown_table(header: tuple[str, ...] | list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def write_report(
    results: list[EpisodeResult], summary: dict[str, Any], cfg: Level4Config, out: Path
) -> None:
    from jepa_shield.eval.figures import rate_bars_figure
    from jepa_shield.eval.stats import RateCI

    rows = table_rows(summary)
    with open(out / "table.csv", "w", newline="") as f:
        csv.writer(f).writerows([list(TABLE_COLUMNS), *rows])
    with open(out / "episodes.csv", "w", newline="") as f:
        skip = ("latency_ms", "rungs", "tried", "onsets", "chunks", "in_collision", "after_recover")
        fields = [k for k in asdict(results[0]) if k not in skip] if results else []
        onset_cols = [f"onsets_{r.name}" for r in Rung]
        tried_cols = [f"{k}_tried" for k in FALLBACK_RUNGS]
        w = csv.DictWriter(
            f,
            fieldnames=[
                *fields,
                "path_efficiency",
                *[r.name for r in Rung],
                *tried_cols,
                *onset_cols,
            ],
        )
        w.writeheader()
        for r in results:
            d = {k: v for k, v in asdict(r).items() if k in fields}
            w.writerow({**d, "path_efficiency": r.path_efficiency, **r.rungs,
                        **{f"{k}_tried": r.tried.get(k, 0) for k in FALLBACK_RUNGS},
                        **{f"onsets_{rung.name}": r.onsets.get(rung.name, 0) for rung in Rung}})
    with open(out / "misses.csv", "w", newline="") as f:
        mw = csv.DictWriter(f, fieldnames=[*MISS_FIELDS, "pos"], extrasaction="ignore")
        mw.writeheader()
        mw.writerows(summary["misses"])
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    rates = {
        name: {m: RateCI(int(r[m]["k"]), int(r[m]["n"]), r[m]["rate"], r[m]["low"], r[m]["high"])
               for m in ("success", "collision")}
        for name, r in summary["rows"].items()
    }  # fmt: skip
    rate_bars_figure(rates, out / "success_collision.png", title=f"Level 4 on {cfg.suite}")
    tests = summary["tests"]
    test_rows = [
        [k.replace("_vs_", " vs ").replace("_", " "), str(v["pairs"]), str(v["a_only"]),
         str(v["b_only"]), f"{100 * v['rate_a']:.1f}", f"{100 * v['rate_b']:.1f}",
         f"{100 * v['diff']:+.1f} [{100 * v['diff_low']:+.1f}, {100 * v['diff_high']:+.1f}]",
         f"{v['mcnemar_p']:.3g}"]
        for k, v in tests.items()
    ]  # fmt: skip
    descr = "\n".join(f"- **{n}**: {r['description']}" for n, r in summary["rows"].items())
    strips = "\n".join(
        f"![{Path(r.strip).stem}](strips/{Path(r.strip).name})" for r in results if r.strip
    )
    recordings = "".join(
        f"- [{Path(r.recording).name}]({os.path.relpath(r.recording, out)}): "
        f"{'collision' if r.collision else 'no collision'}"
        f"{', F4' if r.escalated else ''}, {'success' if r.success else 'failure'}\n"
        for r in results
        if r.recording
    )
    if recordings:
        recordings = (
            f"\n## Episode recordings\n\nEpisodes selected by `record` {list(cfg.record)} as rerun "
            f"recordings (open one with `rerun FILE`; docs/viewer.md):\n\n{recordings}"
        )
    ctl = cfg.controller
    md = f"""# Level 4: closed loop on `{cfg.suite}`

{len(results)} episodes: {cfg.episodes} per seed and configuration, seeds {list(cfg.seeds)}, K={
        ctl.k
    },
candidate horizon {cfg.horizon_s} s, H_exec={ctl.h_exec} control steps.
{_provenance(results, summary, cfg)}

Rates in % with 95% Wilson intervals. "stuck" = the simulator's stuck label at any step, or
"frozen": no task progress and tool motion under {100 * cfg.frozen_motion_m:g} cm for {
        cfg.frozen_s:g} s
while unfinished. "shield misses" = contacts the simulator reports during chunks the shield
admitted (the audit below). "re-check" = admitted chunks a fresh shield rejects / chunks re-checked:
a consistency check with the shield's own model, state and scene, which cannot see a shield fault.
"onsets" = collisions by the rung that was executing when they began (candidate, F1..F4).
"success when tried" = of the decisions on which the fallback ladder tried a rung, the fraction
on which it delivered (F1: the robot still moved and braked; F2, F3: a chunk the shield admitted;
F4 always); "–": never tried (episodes.csv: `<rung>_tried` beside each rung's successes).

{markdown_table(TABLE_COLUMNS, rows)}

{descr}

Decision relevance (from B9's snapshot branching at every step of its episodes): {
        _relevance(summary)
    }.

## Simulator-truth audit

Every executed chunk of every configuration, judged by the simulator's own contacts (the ones its
collision label counts). Admitted = candidate, F2 or F3 chunks that passed a full shield. Causes
of a miss: graze surface (a surface the shield's scene shrinks for grazing), scene error (the
shield's scene has no obstacle at the contact), model error (the robot's sphere model does not
cover the touching part at the state reached), dynamics (the forward model's predicted path kept
clear of the contact, the robot did not follow it), shield check (the predicted path itself
reached the contact: the check admitted what its own model shows touching).

{markdown_table(AUDIT_COLUMNS, audit_rows(summary))}

### Shield misses

{_misses_md(summary["misses"])}

## Paired tests (same episodes)

Exact McNemar on the discordant pairs; the difference of rates (A - B, points of %) with a 95%
paired bootstrap interval (pairs resampled together, 10,000 resamples).

{
        markdown_table(
            [
                "comparison",
                "pairs",
                "A only",
                "B only",
                "A %",
                "B %",
                "A - B [95% CI]",
                "exact McNemar p",
            ],
            test_rows,
        )
        if test_rows
        else "None: the paired tests compare B5 with B3, B4, B1, B7 and B3 with B1."
    }

![success and collision](success_collision.png)

## Episode strips

Candidate end-effector paths by the forward model: red = rejected by the shield, green = admissible,
blue = executed.

{strips}
{recordings}"""
    from jepa_shield.eval.html import write_html

    (out / "README.md").write_text(md)
    write_html(out / "README.md")
